"""Scenarios as data: a TOML file per run, Table I as the base, every field overridable.

A scenario file looks like this (every table and key optional; see ``scenarios/*.toml``)::

    name = "fig4_push"
    plant = "linear"            # "model" (Sec. IV: the augmented model itself), "linear", "rotorpy"
    duration = 60.0             # s
    seed = 4

    [initial]                   # position (m) and velocity (m/s); random = true draws as docs/design.md §1
    position = [1.0, -0.5, 17.0]

    [controller]                # fovmpc.controller.ControllerConfig: use_estimator, rate_hz, ...
    use_estimator = false
    [controller.mpc]            # fovmpc.MPCConfig: the flight defaults; preset = "paper": MPCConfig.paper()
    line_search = "feasible"

    [noise]                     # sensor noise (or, on the model plant, uniform state noise)
    [disturbance]               # acceleration disturbances, wind, Dryden gusts
    [[pushes]]                  # velocity impulses, or placements near a face (the paper's hand push)
    time = 45.0
    face = "+x"
    margin = 0.07
    speed = 0.09

    [realtime]                  # only for the real-time simulator node (fovmpc hil): rate_hz, aero,
                                # initial_yaw, fix_covariance, camera_fov, robot_rate_hz
    [rotorpy]                   # RotorPy's integration, offline and in hil: physics_dt (5 ms), method, initial_step

    [robot]                     # a ground robot that drives (docs/design.md §6; fovmpc.world.spec.RobotSpec)
    path = "figure_eight"       # figure_eight, rectangle_with_stops, straight_with_braking, sharp_turns,
                                # random_drive
    fixes = "world"             # "world" (motion capture + odometry) or "camera" (the robot's camera)
    camera_offset = [0.0, 0.0, 0.3]
    [robot.path_params]         # the path's keyword arguments: speed, radius, turn_rate, ...
    [robot.limits]              # v_max, a_max, a_brake, omega_max
    [robot.odometry]            # noise on the robot's readings
    [robot.camera]              # the camera as position sensor (fixes = "camera")
    [controller.prediction]     # predictor = "static" | "odometry" | "plan", timeout_s, jump checks

    [camera]                    # the camera in the loop (docs/vision.md; fovmpc.world.spec.VisionSpec):
    calibration = "paper"       # "paper", "lab", a ROS/OpenCV calibration file (relative: to this file),
                                # or [camera.intrinsics] fx, fy, cx, cy, width, height, distortion
    tag_size = 0.4              # m; tag_id, tag_family, fps, exposure, read_noise, latency, refine
    [camera.render]             # renderer options: gain, glare, occlusion, motion_blur, ...

``plant`` and the ``[initial]``, ``[noise]``, ``[disturbance]``, ``[[pushes]]``, ``[realtime]``, ``[rotorpy]``, ``[robot]``
and ``[camera]`` tables are the run's world (:class:`fovmpc.world.spec.WorldSpec`); the builder (:func:`fovmpc.world.build.build_world`) turns
it into plant, sensors and pushes for ``fovmpc run`` and ``fovmpc hil`` alike.

A file with ``[[vehicles]]`` is a team (several quadrotors in one view; docs/teams.md): it loads as a
:class:`TeamScenario`, each vehicle with its own reference, initial state, pushes and noise, all under the one
field of view and the ``[separation]`` settings::

    name = "swarm_three"
    plant = "rotorpy"
    duration = 20.0
    seed = 30                   # vehicle i runs with seed + i (its own sensor and disturbance streams)

    [separation]                # fovmpc.separation.SeparationConfig: d_min, reach, max_neighbours,
    d_min = 0.6                 # share_rate_hz, latency_s, stale_s, ...

    [[vehicles]]
    name = "a"
    reference = [1.2, 0.0, 17.0]
    [vehicles.initial]          # as [initial] (default: at the reference)
    [[vehicles.pushes]]         # as [[pushes]]
    [vehicles.noise]            # over the scenario's [noise]

Unknown keys are errors that name the file, the line and the key.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..checks import boolean, from_mapping, known_keys, positive, positive_int, seed, vector
from ..config import FieldOfView
from ..controller import ControllerConfig
from ..separation import SeparationConfig
from ..world.build import World
from ..world.build import build_world as _build_world
from ..world.spec import (
    DisturbanceSpec,
    InitialSpec,
    NoiseSpec,
    PushSpec,
    RealtimeSpec,
    RotorPySpec,
    RobotSpec,
    VisionSpec,
    WorldSpec,
)

__all__ = [
    "MonteCarloSpec",
    "Scenario",
    "ScenarioError",
    "TeamScenario",
    "TeamScenarioError",
    "VehicleSpec",
    "load_scenario",
    "merge_tables",
    "scenario_from_mapping",
    "SCENARIO_DIR",
]

#: Folder of the scenario files shipped with the package (``scenarios/`` in the repository).
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"

#: Monte Carlo arms: (line search, restart, what to fly when no strictly feasible trajectory exists).
#: The paper's line search never runs phase I, so its recovery setting has no effect.
ARMS = {
    "paper_no_restart": ("paper", False, "plan"),
    "paper_restart": ("paper", True, "plan"),
    "feasible_restart": ("feasible", True, "plan"),
    "feasible_restart_recovery": ("feasible", True, "phase1"),
    "feasible_no_restart": ("feasible", False, "plan"),
}


class ScenarioError(ValueError):
    """A bad scenario file: the message names the file, the line (when known), the field and the value."""


class TeamScenarioError(ValueError, AttributeError):
    """A team scenario where one vehicle's is needed (:meth:`TeamScenario.__getattr__`): a ``ValueError`` for the
    CLI's one-line report, an ``AttributeError`` for ``hasattr``."""


@dataclass(frozen=True)
class MonteCarloSpec:
    """Monte Carlo settings: ``runs`` random initial states, each arm (line search, restart) on the same seeds.

    ``batched``: the runs of a task advance together in one numba call
    (:func:`fovmpc.runs.batched.run_model_batch`): the model plant without pushes only (else a ValueError).
    Its plant moves with the solver's own stage update, so the runs agree with the separate runs to
    round-off, not bit for bit; off by default (the shipped reproduction keeps its exact numbers).

    ``lanes``: with ``batched``, the task's Newton solves run on lanes of this width, on one thread
    (``run_model_batch(..., lanes=...)``, :mod:`fovmpc.solver.lanes`: the same results to 1e-12, about 1.2–1.4×
    the steps per core; docs/performance.md, "Batched across lanes"). Default: not set (the threaded batch).
    """

    runs: int = 30
    arms: Any = ("paper_no_restart", "paper_restart", "feasible_restart")
    chain_steps: int = 10
    batched: bool = False
    lanes: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "runs", positive_int("montecarlo.runs", self.runs))
        arms = tuple(self.arms)
        for a in arms:
            if a not in ARMS:
                raise ValueError(f"montecarlo.arms: unknown arm {a!r}; known: {', '.join(ARMS)}")
        object.__setattr__(self, "arms", arms)
        object.__setattr__(self, "chain_steps", positive_int("montecarlo.chain_steps", self.chain_steps))
        object.__setattr__(self, "batched", boolean("montecarlo.batched", self.batched))
        if self.lanes is not None:
            object.__setattr__(self, "lanes", positive_int("montecarlo.lanes", self.lanes))
            if not self.batched:
                raise ValueError(f"montecarlo.lanes needs montecarlo.batched = true, got lanes = {self.lanes}")


_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:+-]{0,127}")
MAX_STEPS = 1_000_000
"""The most control steps one run may take (its log is about 200 bytes a step)."""

@dataclass(frozen=True, eq=False)
class Scenario:
    """One run (or one Monte Carlo study) as data. See the module docstring for the file format.

    Parameters
    ----------
    name, description : str
    duration : float
        s, positive.
    seed : int
        The run's seed (split into child seeds by :func:`fovmpc.world.build.seeds_for`).
    controller : ControllerConfig
    world : WorldSpec
        Plant, initial state, noise, disturbances, pushes and the ``[realtime]`` settings; read through the
        properties ``plant``, ``initial``, ``noise``, ``disturbance``, ``pushes``, ``realtime``.
    montecarlo : MonteCarloSpec, optional
    """

    name: str = "scenario"
    description: str = ""
    duration: float = 60.0
    seed: int = 0
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    world: WorldSpec = field(default_factory=WorldSpec)
    montecarlo: MonteCarloSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _PLAIN_NAME.fullmatch(self.name):
            raise ValueError(f"name must be a plain name (letters, digits, _ . : + -; no path), got {self.name!r}")
        if isinstance(self.duration, bool):
            raise ValueError(f"duration must be a number of seconds, got {self.duration!r}")
        if not isinstance(self.world, WorldSpec):
            raise ValueError(f"world must be a WorldSpec, got {self.world!r}")
        d = positive("duration", self.duration)
        object.__setattr__(self, "duration", d)
        object.__setattr__(self, "seed", seed("seed", self.seed))
        if self.steps < 1:
            raise ValueError(f"duration must be at least one control period ({self.control_period:g} s), "
                             f"got {self.duration!r}")
        if self.steps > MAX_STEPS:
            raise ValueError(
                f"duration must be at most {MAX_STEPS * self.control_period:g} s ({MAX_STEPS} control steps of "
                f"{self.control_period:g} s), got {self.duration!r}"
            )
        fov: FieldOfView = self.controller.mpc.fov
        if self.initial.position is not None and not fov.contains(self.initial.position):
            raise ValueError(f"initial.position must be inside the field of view, got {list(self.initial.position)!r}")
        for k, p in enumerate(self.pushes):
            if _push_end(p) > d:
                raise ValueError(f"pushes[{k}].time must end within the duration ({d} s), got {p.time!r}")
        if self.montecarlo is not None and self.montecarlo.batched and (self.plant != "model" or self.pushes):
            what = f"plant = {self.plant!r}" if self.plant != "model" else f"{len(self.pushes)} pushes"
            raise ValueError(f"montecarlo.batched runs the model plant without pushes only, got {what}")

    @property
    def plant(self) -> str:
        """``world.plant``."""
        return self.world.plant

    @property
    def initial(self) -> InitialSpec:
        """``world.initial``."""
        return self.world.initial

    @property
    def noise(self) -> NoiseSpec:
        """``world.noise``."""
        return self.world.noise

    @property
    def disturbance(self) -> DisturbanceSpec:
        """``world.disturbance``."""
        return self.world.disturbance

    @property
    def pushes(self) -> tuple[PushSpec, ...]:
        """``world.pushes``."""
        return self.world.pushes

    @property
    def realtime(self) -> RealtimeSpec:
        """``world.realtime``."""
        return self.world.realtime

    @property
    def robot(self) -> RobotSpec | None:
        """``world.robot`` (None: the camera stands at the origin)."""
        return self.world.robot

    def with_world(self, **changes: Any) -> Scenario:
        """This scenario with fields of its world replaced (``plant=``, ``disturbance=``, …)."""
        return dataclasses.replace(self, world=dataclasses.replace(self.world, **changes))

    @property
    def mpc(self):  # noqa: ANN201 - MPCConfig
        """The MPC settings (``controller.mpc``)."""
        return self.controller.mpc

    @property
    def control_period(self) -> float:
        """Control step in s: the model step on the model plant, ``1 / controller.rate_hz`` otherwise."""
        return self.mpc.dt if self.plant == "model" else self.controller.period_s

    @property
    def steps(self) -> int:
        """Number of control steps."""
        return int(round(self.duration / self.control_period))

    def initial_position(self) -> np.ndarray:
        """The initial position in m (the reference when not given)."""
        return np.array(self.mpc.reference if self.initial.position is None else self.initial.position, dtype=float)

    def build_world(self, seed: int | None = None, *, realtime: bool = False) -> World:
        """This scenario's world (:func:`fovmpc.world.build.build_world`) for ``seed`` (default: the
        scenario's), given the controller's settings the world uses: the MPC config, ``limits.g``, and
        whether the robot publishes its plan (the ``plan`` predictor). ``realtime``: the simulator node's."""
        c = self.controller
        return _build_world(self.world, c.mpc, self.seed if seed is None else seed, g=c.limits.g,
                            publish_plan=c.prediction.predictor == "plan", realtime=realtime)

    def with_duration(self, duration: float) -> Scenario:
        """The first ``duration`` s of this scenario (``--duration`` of ``fovmpc hil``): the pushes that would end
        after it are left out, as they never happen in the shorter run.

        Raises
        ------
        ValueError
            ``duration`` shorter than one control period or beyond the step limit.
        """
        keep = tuple(p for p in self.pushes if _push_end(p) <= duration)
        return dataclasses.replace(self, duration=duration, world=dataclasses.replace(self.world, pushes=keep))

    def with_predictor(self, predictor: str) -> Scenario:
        """This scenario with the ground robot predicted by ``predictor`` (``[controller.prediction]``); the
        name gets ``":<predictor>"``."""
        pred = dataclasses.replace(self.controller.prediction, predictor=predictor)
        return dataclasses.replace(self, name=f"{self.name}:{predictor}",
                                   controller=dataclasses.replace(self.controller, prediction=pred))

    def with_arm(self, arm: str) -> Scenario:
        """This scenario with the line search, restart and recovery of a Monte Carlo arm."""
        ls, restart, recovery = ARMS[arm]
        mpc = dataclasses.replace(self.mpc, line_search=ls, restart=restart, recovery=recovery)
        return dataclasses.replace(self, name=f"{self.name}:{arm}", controller=dataclasses.replace(self.controller, mpc=mpc))


@dataclass(frozen=True, eq=False)
class VehicleSpec:
    """One vehicle of a team (a ``[[vehicles]]`` entry).

    Parameters
    ----------
    name : str
        A plain name, unique in the team.
    reference : array_like, shape (3,)
        Its hover reference, m (the MPC's ``reference``; strictly inside the field of view).
    initial : InitialSpec
        Its initial state (default: at rest at its reference).
    pushes : tuple of PushSpec
        Its pushes.
    noise : NoiseSpec or None
        Its sensor noise (None: the scenario's ``[noise]``; a ``[vehicles.noise]`` table is read over it).
    """

    name: str
    reference: Any
    initial: InitialSpec = field(default_factory=InitialSpec)
    pushes: tuple[PushSpec, ...] = ()
    noise: NoiseSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _PLAIN_NAME.fullmatch(self.name):
            raise ValueError(f"name must be a plain name (letters, digits, _ . : + -), got {self.name!r}")
        object.__setattr__(self, "reference", vector("reference", self.reference, 3))
        if not isinstance(self.initial, InitialSpec):
            raise ValueError(f"initial must be an InitialSpec, got {self.initial!r}")
        if self.noise is not None and not isinstance(self.noise, NoiseSpec):
            raise ValueError(f"noise must be a NoiseSpec, got {self.noise!r}")
        object.__setattr__(self, "pushes", tuple(sorted(self.pushes, key=lambda q: q.time)))


@dataclass(frozen=True, eq=False)
class TeamScenario:
    """Several vehicles in one view (a scenario file with ``[[vehicles]]``; docs/teams.md).

    Parameters
    ----------
    base : Scenario
        What the vehicles share: name, duration, seed, controller, plant, noise, disturbance, ``[rotorpy]``
        (its initial state and pushes are unused: each vehicle has its own).
    vehicles : tuple of VehicleSpec
        At least one; references at least ``separation.d_min`` apart.
    separation : SeparationConfig
    """

    base: Scenario
    vehicles: tuple[VehicleSpec, ...]
    separation: SeparationConfig = field(default_factory=SeparationConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.base, Scenario):
            raise ValueError(f"base must be a Scenario, got {self.base!r}")
        if not isinstance(self.separation, SeparationConfig):
            raise ValueError(f"separation must be a SeparationConfig, got {self.separation!r}")
        vs = tuple(self.vehicles)
        if not vs or not all(isinstance(v, VehicleSpec) for v in vs):
            raise ValueError(f"vehicles must be one or more [[vehicles]] tables, got {self.vehicles!r}")
        object.__setattr__(self, "vehicles", vs)
        names = [v.name for v in vs]
        for k, nm in enumerate(names):
            if nm in names[:k]:
                raise ValueError(f"vehicles[{k}].name must be unique in the team, got {nm!r}")
        b = self.base
        if b.plant == "model":
            raise ValueError("plant must be 'linear' or 'rotorpy' for a team (the model plant has no sensors), "
                             "got 'model'")
        if b.robot is not None and b.robot.path == "random_drive":
            raise ValueError("robot.path: a team shares one robot, and each vehicle's world drives its own copy; "
                             "'random_drive' would differ between them (its path seed is the vehicle's), got "
                             "'random_drive'")
        for what, bad in (("camera", b.world.camera is not None),
                          ("montecarlo", b.montecarlo is not None), ("controller.separation",
                                                                    b.controller.separation is not None)):
            if bad:
                raise ValueError(f"{what}: not supported in a team scenario ([[vehicles]]); remove it")
        d = self.separation.d_min
        for i, vi in enumerate(vs):
            for j in range(i):
                gap = float(np.linalg.norm(vi.reference - vs[j].reference))
                if gap < d:
                    raise ValueError(f"vehicles[{i}].reference must be at least separation.d_min = {d:g} m from "
                                     f"vehicles[{j}]'s, got {vi.reference.tolist()!r} ({gap:.3g} m)")
        for i in range(len(vs)):
            try:
                self.vehicle_scenario(i)
            except ValueError as exc:
                raise ValueError(f"vehicles[{i}].{exc}") from None

    @property
    def name(self) -> str:
        """The team's name."""
        return self.base.name

    def __getattr__(self, attr: str) -> Any:
        """A single-vehicle attribute asked of a team (a command that flies one vehicle given a team file):
        a one-line :class:`TeamScenarioError`, which the CLI reports (exit 2) and ``hasattr`` reads as absent."""
        if attr.startswith("__") or attr in ("base", "vehicles", "separation"):
            raise AttributeError(attr)
        raise TeamScenarioError(f"{self.base.name} is a team scenario ([[vehicles]]): `fovmpc run` runs it; this "
                                f"takes a single-vehicle scenario (it asked for {attr!r})")

    @property
    def plant(self) -> str:
        """``base.plant``."""
        return self.base.plant

    @property
    def steps(self) -> int:
        """Control steps of the run (every vehicle steps in lock)."""
        return self.base.steps

    @property
    def control_period(self) -> float:
        """s, the common control step."""
        return self.base.control_period

    def vehicle_scenario(self, i: int, seed: int | None = None) -> Scenario:
        """Vehicle ``i``'s own scenario: the shared settings with its reference (``controller.mpc.reference``),
        ``[separation]`` (``controller.separation``), initial state, pushes and noise, named
        ``<team>:<vehicle>`` and seeded ``seed + i`` (``seed``: default the team's)."""
        v = self.vehicles[i]
        b = self.base
        mpc = dataclasses.replace(b.mpc, reference=tuple(v.reference))
        ctrl = dataclasses.replace(b.controller, mpc=mpc, separation=self.separation)
        world = dataclasses.replace(b.world, initial=v.initial, pushes=v.pushes,
                                    noise=b.noise if v.noise is None else v.noise)
        return dataclasses.replace(b, name=f"{b.name}:{v.name}", seed=(b.seed if seed is None else seed) + i,
                                   controller=ctrl, world=world)

    def with_duration(self, duration: float) -> TeamScenario:
        """The first ``duration`` s (pushes ending later are left out)."""
        keep = tuple(dataclasses.replace(v, pushes=tuple(p for p in v.pushes if _push_end(p) <= duration))
                     for v in self.vehicles)
        return dataclasses.replace(self, base=dataclasses.replace(self.base, duration=duration), vehicles=keep)


#: Keys of a ``[[vehicles]]`` entry.
_VEHICLE_KEYS = {f.name for f in dataclasses.fields(VehicleSpec)}


def team_from_mapping(data: Mapping[str, Any]) -> TeamScenario:
    """Build a :class:`TeamScenario` from a parsed TOML table with ``[[vehicles]]`` (errors name the field)."""
    for key in ("initial", "pushes"):
        if key in data:
            raise ValueError(f"{key}: give it per vehicle in a team ([[vehicles]] {key}), got a top-level {key}")
    vehicles = data["vehicles"]
    if not isinstance(vehicles, list) or not vehicles or not all(isinstance(v, Mapping) for v in vehicles):
        raise ValueError(f"vehicles must be an array of tables ([[vehicles]]), got {vehicles!r}")
    sep_data = data.get("separation", {})
    sep = from_mapping(SeparationConfig, sep_data, "separation")
    rest = {k: v for k, v in data.items() if k not in ("vehicles", "separation")}
    base = scenario_from_mapping(rest)
    base_noise = data.get("noise", {})
    specs = []
    for k, v in enumerate(vehicles):
        unknown = sorted(set(v) - _VEHICLE_KEYS)
        if unknown:
            raise ValueError(f"vehicles[{k}]: unknown key(s) {', '.join(map(repr, unknown))}; known: "
                             f"{', '.join(sorted(_VEHICLE_KEYS))}")
        if "name" not in v or "reference" not in v:
            raise ValueError(f"vehicles[{k}] needs a name and a reference, got keys {sorted(v)!r}")
        kw: dict[str, Any] = {"name": v["name"], "reference": v["reference"]}
        try:
            if "initial" in v:
                kw["initial"] = from_mapping(InitialSpec, v["initial"], "initial")
            if "noise" in v:
                if not isinstance(v["noise"], Mapping):
                    raise ValueError(f"noise must be a table, got {v['noise']!r}")
                kw["noise"] = from_mapping(NoiseSpec, merge_tables(base_noise, v["noise"]), "noise")
            if "pushes" in v:
                kw["pushes"] = _pushes(v["pushes"])
            specs.append(VehicleSpec(**kw))
        except ValueError as exc:
            raise ValueError(f"vehicles[{k}].{exc}") from None
    return TeamScenario(base, tuple(specs), sep)


def _pushes(value: Any) -> tuple[PushSpec, ...]:
    """``[[pushes]]`` tables as PushSpecs in time order."""
    pushes = []
    if not isinstance(value, list) or not all(isinstance(p, Mapping) for p in value):
        raise ValueError(f"pushes must be an array of tables ([[pushes]]), got {value!r}")
    for k, p in enumerate(value):
        known_keys(PushSpec, p, f"pushes[{k}]")
        try:
            pushes.append(PushSpec(**p))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"pushes[{k}].{exc}") from None
    return tuple(sorted(pushes, key=lambda q: q.time))


def _push_end(p: PushSpec) -> float:
    """s, when a push is over: its time, plus the carry of a hand push."""
    return p.time + (p.duration if p.face is not None else 0.0)


_TABLES: dict[str, type] = {
    "initial": InitialSpec,
    "noise": NoiseSpec,
    "disturbance": DisturbanceSpec,
    "realtime": RealtimeSpec,
    "rotorpy": RotorPySpec,
    "montecarlo": MonteCarloSpec,
    "robot": RobotSpec,
    "camera": VisionSpec,
}
#: Keys of a scenario file that describe the world (the rest are the scenario's own).
_WORLD = ("plant", "initial", "noise", "disturbance", "pushes", "realtime", "rotorpy", "robot", "camera")
_TOP = ({f.name for f in dataclasses.fields(Scenario)} - {"world"}) | set(_WORLD)


def _line_of(text: str, key: str) -> int | None:
    """First line (1-based) where ``key`` is assigned or opens a table."""
    pat = re.compile(rf"^\s*(\[\[?\s*[\w.]*\b{re.escape(key)}\b[\w.]*\s*\]\]?|{re.escape(key)}\s*=)")
    for i, line in enumerate(text.splitlines(), 1):
        if pat.search(line):
            return i
    return None


def scenario_from_mapping(data: Mapping[str, Any]) -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML table (errors name the field, not the file)."""
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ValueError(f"unknown key(s) {', '.join(map(repr, unknown))}; known: {', '.join(sorted(_TOP))}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key == "controller":
            kwargs[key] = ControllerConfig.from_mapping(value, "controller")
        elif key in _TABLES:
            kwargs[key] = from_mapping(_TABLES[key], value, key)
        elif key == "pushes":
            kwargs[key] = _pushes(value)
        else:
            kwargs[key] = value
    world = WorldSpec(**{k: kwargs.pop(k) for k in _WORLD if k in kwargs})
    return Scenario(world=world, **kwargs)


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario | TeamScenario:
    """Read a scenario file; ``overrides`` (a nested mapping) replace fields after reading. A file with
    ``[[vehicles]]`` gives a :class:`TeamScenario`.

    Raises
    ------
    ScenarioError
        One line: ``FILE:LINE: field: problem, got value``.
    FileNotFoundError
    """
    from ..io import check_input_file

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no such scenario file: {p}")
    check_input_file(p, "scenario file", max_bytes=1 << 20)  # a FIFO or a directory is refused, not read
    text = p.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    if overrides:
        data = merge_tables(data, overrides)
    cam = data.get("camera")
    if isinstance(cam, Mapping) and isinstance(cam.get("calibration"), str):
        from ..world.spec import CAMERA_PRESETS

        cal = cam["calibration"]
        if cal not in CAMERA_PRESETS and cal and not Path(cal).is_absolute():
            # a calibration file next to the scenario file
            data = {**data, "camera": {**cam, "calibration": str(p.parent / cal)}}
    try:
        if "vehicles" in data:
            return team_from_mapping(data)
        return scenario_from_mapping(data)
    except (TypeError, ValueError) as exc:
        msg = str(exc).splitlines()[0]
        if "unknown key" in msg:
            m = re.search(r"'([A-Za-z_]\w*)'", msg)
        else:
            m = re.match(r"(?:[\w\[\]]+\.)*([A-Za-z_]\w*)", msg)
        line = _line_of(text, m.group(1)) if m else None
        where = f"{p}:{line}" if line else f"{p}"
        raise ScenarioError(f"{where}: {msg}") from None


def merge_tables(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in, table by table (a nested mapping in both is merged, anything else in
    ``over`` replaces): how a scenario file's overrides (``load_scenario(path, overrides)``) and a sweep's
    ``set`` and grid keys apply. Neither argument is modified."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge_tables(out[k], v)
        else:
            out[k] = v
    return out
