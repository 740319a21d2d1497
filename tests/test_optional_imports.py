"""The package with its optional extras absent: every module imports, and each optional feature fails with
one line naming the extra to install.

What this emulates, and what it does not. The extras' packages are installed in the test environment; a
child interpreter is started with a :data:`sys.meta_path` finder in front of every other one that raises
``ModuleNotFoundError`` (as Python does for an absent package, ``name`` set) for each top-level module of
every distribution listed in ``pyproject.toml``'s extras but not in the core dependencies, plus
:data:`ALWAYS_ABSENT`. So an ``import`` of any of them, at any depth, fails exactly as it would on a
machine with only the core installed. It does not emulate: their installed metadata
(``importlib.metadata.version("rotorpy")`` still answers), ``importlib.util.find_spec(name)`` (raises here
instead of returning ``None``), the absence of what those packages pull in (their own dependencies stay
importable), or child processes the package starts (fresh interpreters without the finder, so the hil
processes and ``fovmpc bench``'s re-run in a child are not exercised here). Each case runs in the same
child; the child reports JSON, and the tests below check it.

Two static checks cover what the child cannot reach: no module imports an extra's package outside
:func:`fovmpc.lazy.optional_import` (a bare ``import`` would defeat the deferred import and the message),
and each ``optional_import(module, extra, …)`` names an extra that really installs ``module``.
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import tomllib
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

import pytest

import fovmpc

PACKAGE = Path(fovmpc.__file__).resolve().parent
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"

#: Distribution → the top-level module it provides, where the two names differ beyond ``-`` → ``_``.
MODULE_OF = {
    "foxglove-sdk": "foxglove",
    "protobuf": "google.protobuf",
    "pytest-xdist": "xdist",
    "import-linter": "importlinter",
    "opencv-python": "cv2",
    "opencv-python-headless": "cv2",
    "opencv-contrib-python-headless": "cv2",
    "pyyaml": "yaml",
}
#: A requirement's extra that installs another distribution whose module the package imports.
BRINGS = {"dask[distributed]": ("distributed",)}
#: Absent in every case even before their extras exist in ``pyproject.toml`` (camera and vehicle bridges).
ALWAYS_ABSENT = ("cv2", "pymavlink", "cflib")

MESSAGE = re.compile(r"^(?P<feature>.+) needs (?P<package>\S+): pip install 'fovmpc\[(?P<extra>[a-z0-9_-]+)\]'$")


def _dists(req: str) -> set[str]:
    """The distributions a requirement line installs: its own, and those of :data:`BRINGS`."""
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?", req)
    assert m is not None, f"unreadable requirement {req!r} in pyproject.toml"
    name = m.group(1).lower().replace("_", "-")
    out = {name}
    for extra in (m.group(2) or "[]")[1:-1].split(","):
        out.update(BRINGS.get(f"{name}[{extra.strip()}]", ()))
    return out


def _module_of(dist: str) -> str:
    return MODULE_OF.get(dist, dist.replace("-", "_"))


@cache
def _project() -> dict[str, Any]:
    return tomllib.loads(PYPROJECT.read_text())["project"]


@cache
def extras() -> dict[str, frozenset[str]]:
    """Extra → every distribution it installs, self-references (``fovmpc[a,b]``) resolved."""
    raw: dict[str, list[str]] = _project()["optional-dependencies"]

    def resolve(name: str, seen: frozenset[str]) -> frozenset[str]:
        out: set[str] = set()
        for req in raw[name]:
            m = re.match(r"\s*fovmpc\[([^\]]+)\]", req)
            if m is None:
                out |= _dists(req)
                continue
            for sub in m.group(1).split(","):
                sub = sub.strip()
                assert sub in raw, f"extra {name!r} refers to an unknown extra {sub!r}"
                if sub not in seen:
                    out |= resolve(sub, seen | {sub})
        return frozenset(out)

    return {name: resolve(name, frozenset({name})) for name in raw}


@cache
def core() -> frozenset[str]:
    return frozenset().union(*(_dists(r) for r in _project()["dependencies"]))


@cache
def absent_modules() -> tuple[str, ...]:
    """Top-level modules of every extra's distribution that the core does not bring, and :data:`ALWAYS_ABSENT`."""
    dists = set().union(*extras().values()) - core()
    return tuple(sorted({_module_of(d) for d in dists} | set(ALWAYS_ABSENT)))


def _extras_providing(module: str) -> set[str]:
    top = module.split(".")[0]
    return {name for name, dists in extras().items() if any(_module_of(d).split(".")[0] == top for d in dists)}


def test_module_names_match_the_installed_distributions() -> None:
    """The module blocked for each distribution is the one it really installs (where it is installed)."""
    provides = metadata.packages_distributions()
    wrong = []
    for dist in sorted(set().union(*extras().values()) - core()):
        top = _module_of(dist).split(".")[0]
        installed_as = {m for m, ds in provides.items() if dist in {d.lower().replace("_", "-") for d in ds}}
        if installed_as and top not in installed_as:
            wrong.append(f"{dist}: blocked as {top!r}, installs {sorted(installed_as)} (fix MODULE_OF)")
    assert not wrong, wrong


# ------------------------------------------------------------------------------------- the child

CHILD = r'''
import contextlib, importlib, importlib.abc, io, json, pkgutil, sys, tempfile, traceback
from pathlib import Path

ABSENT = tuple(json.loads(sys.argv[1]))


class Absent(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        for a in ABSENT:
            if name == a or name.startswith(a + "."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, Absent())
preloaded = sorted(m for m in sys.modules if any(m == a or m.startswith(a + ".") for a in ABSENT))
import numpy as np
import fovmpc

failed = {}
names = []
for info in pkgutil.walk_packages(fovmpc.__path__, "fovmpc.", onerror=lambda n: None):
    names.append(info.name)
for name in names:
    try:
        importlib.import_module(name)
    except BaseException as exc:
        failed[name] = "".join(traceback.format_exception_only(type(exc), exc)).strip()

tmp = Path(tempfile.mkdtemp())
run_log = tmp / "run.npz"
np.savez(run_log, x=np.zeros(1))
lcm_log = tmp / "hil.lcmlog"
lcm_log.write_bytes(bytes.fromhex("EDA1DA01") + bytes(64))


def library():
    from fovmpc.config import MPCConfig
    cfg = MPCConfig.paper()
    x0 = np.array([3.0, 0.4, 0.0, 0.5, 0.0, 0.0, 0.2, 0.0, 0.0])
    from fovmpc.vehicle.rotorpy_plant import RotorPyPlant
    from fovmpc.baselines.se3 import ClippedSE3
    from fovmpc.solver.oracle import solve_barrier_cvxpy
    from fovmpc.bench.qp import OsqpMPC, DaqpMPC, solve_qp_cvxpy
    from fovmpc.runs.sweep import read_rows
    from fovmpc.realtime.transport import open_lcm
    from fovmpc.realtime.logs import LogRecorder, read_log
    from fovmpc.viz.lcmlog import read_events
    from fovmpc.viz.export import export_mcap, foxglove_layout
    from fovmpc.vision.camera import Camera, read_camera
    from fovmpc.vision.detect import TagDetector, pupil_detector
    from fovmpc.vision.render import Renderer
    from fovmpc.vision.tag import TagSpec
    ros = tmp / "camera_info.yaml"
    ros.write_text("image_width: 640\n")
    from fovmpc.bridges.mavlink import MavlinkLink
    from fovmpc.viz.live import LiveView
    from fovmpc.bridges.crazyflie import cflib_modules
    return {
        "cflib_modules": lambda: cflib_modules(),
        "RotorPyPlant()": lambda: RotorPyPlant(),
        "ClippedSE3(...)": lambda: ClippedSE3([0.0, 0.0, 17.0], [-5.0] * 3, [5.0] * 3),
        "solve_barrier_cvxpy": lambda: solve_barrier_cvxpy(cfg, x0),
        "OsqpMPC": lambda: OsqpMPC(cfg),
        "DaqpMPC": lambda: DaqpMPC(cfg),
        "solve_qp_cvxpy": lambda: solve_qp_cvxpy(cfg, x0),
        "read_rows": lambda: read_rows(tmp),
        "open_lcm": lambda: open_lcm("memq://"),
        "LogRecorder": lambda: LogRecorder(tmp / "rec.lcmlog"),
        "read_log": lambda: read_log(lcm_log),
        "read_events": lambda: read_events(lcm_log),
        "export_mcap": lambda: export_mcap(run_log, tmp / "out.mcap"),
        "foxglove_layout": lambda: foxglove_layout(),
        "Renderer(...)": lambda: Renderer(Camera.lab(), TagSpec()),
        "TagDetector(...)": lambda: TagDetector(Camera.lab(), TagSpec()),
        "read_camera (ROS)": lambda: read_camera(ros),
        "pupil_detector": lambda: pupil_detector("tag36h11"),
        "MavlinkLink": lambda: MavlinkLink("udpout:127.0.0.1:9"),
        "LiveView(...)": lambda: LiveView(port=0),
    }


CLI = {
    "fovmpc sweep": ["sweep", "sweeps/fig2.toml", "--out", str(tmp / "sweep")],
    "fovmpc repro": ["repro", "--out", str(tmp / "repro"), "--runs", "1"],
    "fovmpc export": ["export", str(run_log), "--mcap", str(tmp / "cli.mcap")],
    "fovmpc replay": ["replay", str(lcm_log), "--out", str(tmp / "replay")],
    "fovmpc run rotorpy": ["run", "rotorpy_push.toml", "--out", str(tmp / "run")],
    "fovmpc detect": ["detect", str(tmp), "--camera", str(tmp / "camera_info.yaml"), "--tag-size", "0.1",
                      "--out", str(tmp / "detect")],
    "fovmpc vision-map": ["vision-map", "lab", "--tag-size", "0.1", "--out", str(tmp / "map")],
    "fovmpc run (camera in the loop)": ["run", "lab_vision.toml", "--plant", "linear", "--out", str(tmp / "vis")],
    "fovmpc fly": ["fly", "--autopilot", "px4", "--scenario", "hil.toml", "--duration", "1", "--out", str(tmp / "fly")],
    "fovmpc fly crazyflie": ["fly", "--autopilot", "crazyflie", "--scenario", "hil.toml", "--duration", "1",
                             "--link", "radio://0/80/2M", "--position-lcm", "memq://", "--out", str(tmp / "flycf")],
}

cases = {}
try:
    table = library()
except BaseException as exc:
    table = {}
    cases["<importing the features>"] = {"type": type(exc).__name__, "message": str(exc)}
for key, fn in table.items():
    try:
        fn()
    except BaseException as exc:
        cases[key] = {"type": type(exc).__name__, "message": str(exc)}
    else:
        cases[key] = {"type": None, "message": ""}
cases["export_mcap"]["wrote"] = (tmp / "out.mcap").exists()

from fovmpc.cli import main
from fovmpc.runs.scenario import SCENARIO_DIR
CLI["fovmpc run rotorpy"][1] = str(SCENARIO_DIR / "rotorpy_push.toml")
CLI["fovmpc fly"][4] = str(SCENARIO_DIR / "hil.toml")
CLI["fovmpc run (camera in the loop)"][1] = str(SCENARIO_DIR / "lab_vision.toml")
CLI["fovmpc fly crazyflie"][4] = str(SCENARIO_DIR / "hil.toml")
cli = {}
for key, argv in CLI.items():
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
        except BaseException as exc:
            rc = "raised " + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    cli[key] = {"rc": rc, "stderr": err.getvalue()}

print(json.dumps({"preloaded": preloaded, "modules": names, "failed": failed, "cases": cases, "cli": cli}))
'''


@pytest.fixture(scope="module")
def child() -> dict[str, Any]:
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(absent_modules())],
        capture_output=True, text=True, timeout=600, cwd=PYPROJECT.parent,
        env={**os.environ, "PYTHONPATH": str(PACKAGE.parent)},
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


#: Library case → the extra its message must name.
LIBRARY = {
    "RotorPyPlant()": "rotorpy",
    "ClippedSE3(...)": "rotorpy",
    "solve_barrier_cvxpy": "oracle",
    "OsqpMPC": "bench",
    "DaqpMPC": "bench",
    "solve_qp_cvxpy": "bench",
    "read_rows": "sweep",
    "open_lcm": "lcm",
    "LogRecorder": "lcm",
    "read_log": "lcm",
    "read_events": "lcm",
    "export_mcap": "viz",
    "foxglove_layout": "viz",
    "Renderer(...)": "vision",
    "TagDetector(...)": "vision",
    "read_camera (ROS)": "vision",
    "pupil_detector": "apriltags",
    "MavlinkLink": "mavlink",
    "LiveView(...)": "viz",
    "cflib_modules": "crazyflie",
}
#: Command case → the extra its one line must name.
COMMANDS = {
    "fovmpc sweep": "sweep",
    "fovmpc repro": "repro",
    "fovmpc export": "viz",
    "fovmpc replay": "lcm",
    "fovmpc run rotorpy": "rotorpy",
    "fovmpc detect": "vision",
    "fovmpc vision-map": "vision",
    "fovmpc run (camera in the loop)": "vision",
    "fovmpc fly": "mavlink",
    "fovmpc fly crazyflie": "crazyflie",
}


def _check_message(text: str, extra: str) -> None:
    assert "\n" not in text.strip(), f"not one line: {text!r}"
    m = MESSAGE.match(text.strip())  # "fovmpc run: RotorPyPlant needs …" reads as feature "fovmpc run: RotorPyPlant"
    assert m is not None, f"not the one-line 'X needs P: pip install ...' message: {text!r}"
    assert m["extra"] == extra, f"names extra {m['extra']!r}, expected {extra!r}: {text!r}"
    assert m["extra"] in extras(), f"names an extra pyproject.toml does not have: {text!r}"


def test_the_extras_are_really_absent_in_the_child(child: dict[str, Any]) -> None:
    assert child["preloaded"] == [], f"imported before the finder was installed: {child['preloaded']}"
    assert len(child["modules"]) > 50  # the walk found the package


def test_every_module_imports_without_the_extras(child: dict[str, Any]) -> None:
    assert child["failed"] == {}, "\n".join(f"{k}: {v}" for k, v in child["failed"].items())


@pytest.mark.parametrize("case", sorted(LIBRARY))
def test_an_optional_feature_fails_with_one_line_naming_the_extra(child: dict[str, Any], case: str) -> None:
    got = child["cases"][case]
    assert got["type"] == "MissingExtra", f"{case}: {got}"
    _check_message(got["message"], LIBRARY[case])
    if case == "export_mcap":
        assert not got["wrote"], "export_mcap opened its output before finding the extra missing"


@pytest.mark.parametrize("case", sorted(COMMANDS))
def test_a_command_prints_one_line_and_exits_2(child: dict[str, Any], case: str) -> None:
    got = child["cli"][case]
    assert got["rc"] == 2, f"{case}: exit status {got['rc']!r}, stderr {got['stderr']!r}"
    assert "Traceback" not in got["stderr"]
    line = got["stderr"].strip()
    assert line.startswith("fovmpc "), line
    _check_message(line, COMMANDS[case])


def test_the_library_cases_cover_every_extra_the_package_imports() -> None:
    """Each extra named by an ``optional_import`` call site has at least one case above."""
    named = {extra for _, extra, _ in _call_sites()}
    assert named <= set(LIBRARY.values()) | set(COMMANDS.values()), sorted(named - set(LIBRARY.values()))


# ------------------------------------------------------------------------------------ static checks


def _type_checking_only(tree: ast.Module) -> set[int]:
    """Line numbers of the statements inside ``if TYPE_CHECKING:`` blocks."""
    lines: set[int] = set()
    for node in tree.body:  # module level only: where the package puts them
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                lines.update(range(sub.lineno, (sub.end_lineno or sub.lineno) + 1))
    return lines


@cache
def _scan() -> tuple[tuple[tuple[str, str], ...], tuple[tuple[str, str, str], ...]]:
    """One walk over the package's source: ``(where, imported module)`` of every absolute import outside
    ``if TYPE_CHECKING:``, and ``(module, extra, where)`` of every ``optional_import("module", "extra", …)``
    call with literal names."""
    imports, calls = [], []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        rel = path.relative_to(PACKAGE.parent)
        guarded = _type_checking_only(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import) and node.lineno not in guarded:
                imports += [(f"{rel}:{node.lineno}", a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.lineno not in guarded:
                imports.append((f"{rel}:{node.lineno}", node.module))
            elif (isinstance(node, ast.Call) and len(node.args) >= 2
                  and getattr(node.func, "id", getattr(node.func, "attr", None)) == "optional_import"):
                mod, extra = node.args[0], node.args[1]
                if isinstance(mod, ast.Constant) and isinstance(extra, ast.Constant):
                    calls.append((mod.value, extra.value, f"{rel}:{node.lineno}"))
    return tuple(imports), tuple(calls)


def _call_sites() -> tuple[tuple[str, str, str], ...]:
    return _scan()[1]


def test_no_module_imports_an_extra_outside_optional_import() -> None:
    absent = absent_modules()
    bad = [f"{where}: import {name} (use fovmpc.lazy.optional_import)" for where, name in _scan()[0]
           if any(name == a or name.startswith(a + ".") for a in absent)]
    assert not bad, "\n".join(bad)


def test_each_optional_import_names_an_extra_that_installs_the_module() -> None:
    sites = _call_sites()
    assert len(sites) > 10
    wrong = [f"{where}: optional_import({mod!r}, {extra!r}) but {mod!r} comes with {sorted(_extras_providing(mod))}"
             for mod, extra, where in sites if extra not in _extras_providing(mod)]
    assert not wrong, "\n".join(wrong)
