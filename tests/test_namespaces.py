"""Public namespaces: every exported name resolves, lazy names stay lazy, and ``import fovmpc`` is light."""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

import fovmpc

SRC = Path(fovmpc.__file__).parent

#: What the issue asks each namespace to export (at least).
REQUIRED = {
    "fovmpc": [
        "Controller",
        "ControllerConfig",
        "PositionFix",
        "ImuReading",
        "AttitudeCommand",
        "load_scenario",
        "run_scenario",
        "RunLog",
        "BarrierMPC",
        "MPCConfig",
        "FieldOfView",
        "SolveStatus",
        "Scenario",
        "scenario_from_mapping",
        "build_world",
        "RobotReading",
        "KalmanConfig",
    ],
    "fovmpc.runs": [
        "Scenario",
        "load_scenario",
        "run_scenario",
        "RunLog",
        "run_montecarlo",
        "RunStats",
        "load_sweep",
        "run_sweep",
        "Engine",
        "EngineConfig",
    ],
    "fovmpc.realtime": [
        "run_hil",
        "ControllerNode",
        "SimNode",
        "replay",
        "CommandInfo",
        "position_fix_t",
        "imu_t",
        "robot_state_t",
        "attitude_command_t",
        "controller_telemetry_t",
    ],
    "fovmpc.paper": ["reproduce", "write_report", "compare_barriers", "compare_laws"],
    "fovmpc.vehicle": [
        "acceleration_to_attitude",
        "attitude_to_acceleration",
        "AttitudeLimits",
        "AttitudeCommand",
        "VehicleState",
        "LinearPlant",
        "RotorPyPlant",
    ],
    "fovmpc.sensors": ["PositionFix", "ImuReading", "PositionSensor", "ImuSensor"],
    "fovmpc.estimation": ["KalmanFilter", "KalmanConfig", "DisturbanceEstimator", "MPCStateBuilder"],
}

#: Heavy or optional dependencies that ``import fovmpc`` must not load.
HEAVY = ("rotorpy", "lcm", "cvxpy", "matplotlib", "scipy.signal", "fovmpc.runs")


@pytest.mark.parametrize("package", sorted(REQUIRED))
def test_required_names_are_exported(package: str) -> None:
    mod = importlib.import_module(package)
    missing = sorted(set(REQUIRED[package]) - set(mod.__all__))
    assert not missing, f"{package}.__all__ lacks {missing}"


@pytest.mark.parametrize("package", sorted(REQUIRED))
def test_every_name_in_all_resolves(package: str) -> None:
    mod = importlib.import_module(package)
    assert len(set(mod.__all__)) == len(mod.__all__), f"{package}.__all__ has duplicates"
    for name in mod.__all__:
        if name == "RotorPyPlant":
            pytest.importorskip("rotorpy")
        obj = getattr(mod, name)
        assert obj is not None
        assert name in dir(mod)


def test_exports_are_the_defining_objects() -> None:
    from fovmpc.controller import Controller
    from fovmpc.runs.scenario import load_scenario
    from fovmpc.vehicle.attitude import acceleration_to_attitude, attitude_to_acceleration

    assert fovmpc.Controller is Controller and fovmpc.load_scenario is load_scenario
    import fovmpc.vehicle as vehicle

    assert vehicle.acceleration_to_attitude is acceleration_to_attitude  # the old path still works
    assert vehicle.attitude_to_acceleration is attitude_to_acceleration
    assert fovmpc.AttitudeCommand is vehicle.AttitudeCommand

    import fovmpc.realtime as realtime
    import fovmpc.runs as runs
    from fovmpc.estimation.kalman import KalmanConfig
    from fovmpc.realtime.hil import run_hil
    from fovmpc.realtime.messages import CommandInfo
    from fovmpc.runs.montecarlo import run_montecarlo
    from fovmpc.runs.scenario import Scenario, scenario_from_mapping
    from fovmpc.runs.sweep import run_sweep
    from fovmpc.sensors.base import RobotReading
    from fovmpc.world.build import build_world

    assert fovmpc.Scenario is Scenario is runs.Scenario and fovmpc.scenario_from_mapping is scenario_from_mapping
    assert fovmpc.build_world is build_world and fovmpc.RobotReading is RobotReading
    assert fovmpc.KalmanConfig is KalmanConfig
    assert runs.run_montecarlo is run_montecarlo and runs.run_sweep is run_sweep
    assert realtime.run_hil is run_hil and realtime.CommandInfo is CommandInfo


def test_unknown_names_raise_attribute_error() -> None:
    import fovmpc.vehicle as vehicle

    with pytest.raises(AttributeError, match="module 'fovmpc' has no attribute 'nope'"):
        fovmpc.nope  # noqa: B018
    with pytest.raises(AttributeError, match="fovmpc.vehicle"):
        vehicle.nope  # noqa: B018


def test_import_fovmpc_stays_light() -> None:
    code = (
        "import json, sys, fovmpc, fovmpc.vehicle, fovmpc.sensors, fovmpc.estimation; "
        f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert json.loads(out.stdout) == []


def test_one_module_of_a_package_does_not_load_its_public_face() -> None:
    """``fovmpc.runs`` and ``fovmpc.realtime`` export their main names lazily: a scenario file or the
    messages alone do not load the Monte Carlo (numba kernels, Dask), the sweeps or the hil session."""
    code = (
        "import json, sys, fovmpc.runs.scenario, fovmpc.realtime.messages; "
        "print(json.dumps([m for m in ('fovmpc.runs.montecarlo', 'fovmpc.runs.sweep', 'fovmpc.runs.batched', "
        "'distributed', 'fovmpc.realtime.hil', 'fovmpc.realtime.controller_node') if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert json.loads(out.stdout) == []


def test_lazy_names_load_on_first_use() -> None:
    code = (
        "import json, sys, fovmpc; before = 'fovmpc.runs.loop' in sys.modules; fovmpc.RunLog; "
        "print(json.dumps([before, 'fovmpc.runs.loop' in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert json.loads(out.stdout) == [False, True]



def _public_definitions(tree: ast.Module) -> list[str]:
    names = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
    return [n for n in names if not n.startswith("_")]


def test_every_module_with_public_definitions_declares_all() -> None:
    missing = []
    for path in sorted(SRC.rglob("*.py")):
        if "fovmpc_lcm" in path.parts or path.name == "__main__.py":  # generated LCM types; entry points
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        targets = [t for n in tree.body if isinstance(n, ast.Assign) for t in n.targets]
        targets += [n.target for n in tree.body if isinstance(n, ast.AnnAssign)]
        declared = any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets)
        if not declared and _public_definitions(tree):
            missing.append(str(path.relative_to(SRC)))
    assert not missing, f"modules without __all__: {missing}"
