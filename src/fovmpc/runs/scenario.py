"""Scenarios as data: a TOML file per run, Table I as the base, every field overridable.

A scenario file looks like this (every table and key optional; see ``scenarios/*.toml``)::

    name = "fig4_push"
    plant = "linear"            # "model" (Sec. IV: the augmented model itself), "linear", "rotorpy"
    duration = 60.0             # s
    seed = 4

    [initial]                   # position (m) and velocity (m/s); random = true draws as design.md §1
    position = [1.0, -0.5, 17.0]

    [controller]                # fovmpc.controller.ControllerConfig: use_estimator, rate_hz, ...
    use_estimator = false
    [controller.mpc]            # fovmpc.MPCConfig: Table I by default
    line_search = "feasible"

    [noise]                     # sensor noise (or, on the model plant, uniform state noise)
    [disturbance]               # acceleration disturbances, wind, Dryden gusts
    [[pushes]]                  # velocity impulses, or placements near a face (the paper's hand push)
    time = 45.0
    face = "+x"
    margin = 0.07
    speed = 0.09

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

from ..config import FieldOfView, _finite_scalar, _positive, _vector
from ..controller import ControllerConfig

__all__ = [
    "DisturbanceSpec",
    "InitialSpec",
    "MonteCarloSpec",
    "NoiseSpec",
    "PushSpec",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "scenario_from_mapping",
    "SCENARIO_DIR",
]

#: Folder of the scenario files shipped with the package (``scenarios/`` in the repository).
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"

PLANTS = ("model", "linear", "rotorpy")
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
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


def _three(name: str, value: Any) -> tuple[float, float, float]:
    return tuple(float(v) for v in _vector(name, value, 3))  # type: ignore[return-value]


def _nonneg(name: str, value: Any) -> float:
    v = _finite_scalar(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be ≥ 0, got {value!r}")
    return v


@dataclass(frozen=True)
class InitialSpec:
    """Initial position (m) and velocity (m/s); ``random`` draws them as design.md §1 (per run seed)."""

    position: Any = None
    velocity: Any = (0.0, 0.0, 0.0)
    random: bool = False

    def __post_init__(self) -> None:
        if self.position is not None:
            object.__setattr__(self, "position", _three("initial.position", self.position))
        object.__setattr__(self, "velocity", _three("initial.velocity", self.velocity))
        if not isinstance(self.random, bool):
            raise ValueError(f"initial.random must be true or false, got {self.random!r}")


@dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise.

    Parameters
    ----------
    state_uniform : float
        Model plant only: half-width of the uniform noise on each fed-back state component (Sec. IV: 0.5).
    position_std : float
        Gaussian position-fix noise per axis, m (the paper's vision emulation: 0.25).
    position_rate_hz : float
        Position fix rate, Hz.
    accel_std, gyro_std : float
        IMU noise per axis, m/s² and rad/s.
    accel_bias : (3,)
        Constant accelerometer bias in the body frame, m/s².
    attitude_std : float
        White noise on the attitude the autopilot reports (roll, pitch, yaw), rad.
    dropouts : list of [t0, t1]
        Intervals in s with no position fixes.
    """

    state_uniform: float = 0.0
    position_std: float = 0.0
    position_rate_hz: float = 100.0
    accel_std: float = 0.0
    gyro_std: float = 0.0
    accel_bias: Any = (0.0, 0.0, 0.0)
    attitude_std: float = 0.0
    dropouts: Any = ()

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "state_uniform", _nonneg("noise.state_uniform", self.state_uniform))
        s(self, "position_std", _nonneg("noise.position_std", self.position_std))
        s(self, "position_rate_hz", _positive("noise.position_rate_hz", self.position_rate_hz))
        s(self, "accel_std", _nonneg("noise.accel_std", self.accel_std))
        s(self, "gyro_std", _nonneg("noise.gyro_std", self.gyro_std))
        s(self, "accel_bias", _three("noise.accel_bias", self.accel_bias))
        s(self, "attitude_std", _nonneg("noise.attitude_std", self.attitude_std))
        drops = []
        for k, d in enumerate(self.dropouts):
            t0, t1 = (_finite_scalar(f"noise.dropouts[{k}]", v) for v in d) if len(d) == 2 else (None, None)
            if t0 is None or not 0.0 <= t0 < t1:
                raise ValueError(f"noise.dropouts[{k}] must be [t0, t1] with 0 ≤ t0 < t1, got {d!r}")
            drops.append((t0, t1))
        s(self, "dropouts", tuple(drops))


@dataclass(frozen=True)
class DisturbanceSpec:
    """External disturbances.

    Parameters
    ----------
    uniform_accel : float
        Half-width (m/s²) of a uniform acceleration disturbance redrawn every ``uniform_period`` s
        (Sec. IV: 1.0, redrawn every model step).
    uniform_period : float
        s; default: the MPC model step.
    constant_accel : (3,)
        Constant acceleration disturbance, m/s².
    feedback : {"none", "previous"}
        Model plant only: what the MPC is told of ω (nothing, or last step's ``B_d w``).
    wind : (3,)
        Mean wind, m/s (RotorPy plant).
    gust_sigma : (3,)
        Dryden turbulence σ per axis, m/s (RotorPy plant); zeros: no gusts.
    gust_length_scale : (3,)
        Dryden length scales, m.
    """

    uniform_accel: float = 0.0
    uniform_period: float | None = None
    constant_accel: Any = (0.0, 0.0, 0.0)
    feedback: str = "none"
    wind: Any = (0.0, 0.0, 0.0)
    gust_sigma: Any = (0.0, 0.0, 0.0)
    gust_length_scale: Any = (200.0, 200.0, 50.0)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "uniform_accel", _nonneg("disturbance.uniform_accel", self.uniform_accel))
        if self.uniform_period is not None:
            s(self, "uniform_period", _positive("disturbance.uniform_period", self.uniform_period))
        s(self, "constant_accel", _three("disturbance.constant_accel", self.constant_accel))
        if self.feedback not in ("none", "previous"):
            raise ValueError(f"disturbance.feedback must be 'none' or 'previous', got {self.feedback!r}")
        s(self, "wind", _three("disturbance.wind", self.wind))
        sig = _three("disturbance.gust_sigma", self.gust_sigma)
        if min(sig) < 0:
            raise ValueError(f"disturbance.gust_sigma must be ≥ 0, got {list(sig)!r}")
        s(self, "gust_sigma", sig)
        ls = _three("disturbance.gust_length_scale", self.gust_length_scale)
        if min(ls) <= 0:
            raise ValueError(f"disturbance.gust_length_scale must be positive, got {list(ls)!r}")
        s(self, "gust_length_scale", ls)


@dataclass(frozen=True)
class PushSpec:
    """A push at ``time`` s: a velocity impulse ``delta_v`` (m/s), or the paper's hand push of Fig. 4:
    the vehicle is carried over ``duration`` s (a smooth cubic path) to ``margin`` m from ``face`` and
    released there moving outward at ``speed`` m/s."""

    time: float
    delta_v: Any = None
    face: str | None = None
    margin: float | None = None
    speed: float = 0.0
    duration: float = 1.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "time", _nonneg("time", self.time))
        if (self.delta_v is None) == (self.face is None):
            raise ValueError(f"a push needs either delta_v or face (with margin and speed), got delta_v={self.delta_v!r}, face={self.face!r}")
        if self.delta_v is not None:
            s(self, "delta_v", _three("delta_v", self.delta_v))
        else:
            if self.face not in FACES:
                raise ValueError(f"face must be one of {', '.join(FACES)}, got {self.face!r}")
            if self.margin is None:
                raise ValueError("margin is required with face (distance in m from that face)")
            m = _finite_scalar("margin", self.margin)
            if m <= 0.0:
                raise ValueError(f"margin must be positive: the push would land outside the field of view, got {self.margin!r}")
            s(self, "margin", m)
            s(self, "speed", _nonneg("speed", self.speed))
            s(self, "duration", _positive("duration", self.duration))


@dataclass(frozen=True)
class MonteCarloSpec:
    """Monte Carlo settings: ``runs`` random initial states, each arm (line search, restart) on the same seeds."""

    runs: int = 30
    arms: Any = ("paper_no_restart", "paper_restart", "feasible_restart")
    chain_steps: int = 10

    def __post_init__(self) -> None:
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs <= 0:
            raise ValueError(f"montecarlo.runs must be a positive integer, got {self.runs!r}")
        arms = tuple(self.arms)
        for a in arms:
            if a not in ARMS:
                raise ValueError(f"montecarlo.arms: unknown arm {a!r}; known: {', '.join(ARMS)}")
        object.__setattr__(self, "arms", arms)
        if isinstance(self.chain_steps, bool) or not isinstance(self.chain_steps, int) or self.chain_steps <= 0:
            raise ValueError(f"montecarlo.chain_steps must be a positive integer, got {self.chain_steps!r}")


@dataclass(frozen=True, eq=False)
class Scenario:
    """One run (or one Monte Carlo study) as data. See the module docstring for the file format."""

    name: str = "scenario"
    description: str = ""
    plant: str = "linear"
    duration: float = 60.0
    seed: int = 0
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    initial: InitialSpec = field(default_factory=InitialSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    pushes: tuple[PushSpec, ...] = ()
    montecarlo: MonteCarloSpec | None = None

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        d = _finite_scalar("duration", self.duration)
        if d <= 0.0:
            raise ValueError(f"duration must be positive, got {self.duration!r}")
        object.__setattr__(self, "duration", d)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        fov: FieldOfView = self.controller.mpc.fov
        if self.initial.position is not None and not fov.contains(self.initial.position):
            raise ValueError(f"initial.position must be inside the field of view, got {list(self.initial.position)!r}")
        for k, p in enumerate(self.pushes):
            end = p.time + (p.duration if p.face is not None else 0.0)
            if end > d:
                raise ValueError(f"pushes[{k}].time must end within the duration ({d} s), got {p.time!r}")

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

    def with_arm(self, arm: str) -> Scenario:
        """This scenario with the line search, restart and recovery of a Monte Carlo arm."""
        ls, restart, recovery = ARMS[arm]
        mpc = dataclasses.replace(self.mpc, line_search=ls, restart=restart, recovery=recovery)
        return dataclasses.replace(self, name=f"{self.name}:{arm}", controller=dataclasses.replace(self.controller, mpc=mpc))


_TABLES: dict[str, type] = {
    "initial": InitialSpec,
    "noise": NoiseSpec,
    "disturbance": DisturbanceSpec,
    "montecarlo": MonteCarloSpec,
}
_TOP = {f.name for f in dataclasses.fields(Scenario)}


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
            cls = _TABLES[key]
            if not isinstance(value, Mapping):
                raise ValueError(f"{key} must be a table, got {value!r}")
            names = {f.name for f in dataclasses.fields(cls)}
            bad = sorted(set(value) - names)
            if bad:
                raise ValueError(f"{key}: unknown key(s) {', '.join(map(repr, bad))}; known: {', '.join(sorted(names))}")
            kwargs[key] = cls(**value)
        elif key == "pushes":
            pushes = []
            names = {f.name for f in dataclasses.fields(PushSpec)}
            for k, p in enumerate(value):
                bad = sorted(set(p) - names)
                if bad:
                    raise ValueError(f"pushes[{k}]: unknown key(s) {', '.join(map(repr, bad))}; known: {', '.join(sorted(names))}")
                try:
                    pushes.append(PushSpec(**p))
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"pushes[{k}].{exc}") from None
            kwargs[key] = tuple(sorted(pushes, key=lambda q: q.time))
        else:
            kwargs[key] = value
    return Scenario(**kwargs)


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read a scenario file; ``overrides`` (a nested mapping) replace fields after reading.

    Raises
    ------
    ScenarioError
        One line: ``FILE:LINE: field: problem, got value``.
    FileNotFoundError
    """
    p = Path(path)
    text = p.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    if overrides:
        data = _merge(data, overrides)
    try:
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


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out
