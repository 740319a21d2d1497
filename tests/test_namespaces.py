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
    ],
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
