"""Settings of the LCM nodes, read from TOML.

- The controller node (``--config FILE``) reads the file's ``[controller]`` table as a
  :class:`~fovmpc.controller.ControllerConfig` (absent: defaults), so a scenario file serves as its
  configuration too.
- The simulator node (``--scenario FILE``) takes a :class:`SimConfig` either from a scenario file
  (:mod:`fovmpc.runs.scenario`: ``[initial]``, ``[noise]``, ``[disturbance]``, ``[[pushes]]``, ``seed``;
  :func:`sim_config_from_scenario`), or, when the file has a ``[hil]`` table, from that table (which may
  sit beside a ``[controller]`` table and nothing else).

Unknown keys raise ``ValueError`` naming the file and the key.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import _finite_scalar, _positive, _vector, config_from_mapping

__all__ = [
    "SimConfig",
    "controller_config_from_text",
    "read_text",
    "sim_config_from_scenario",
    "sim_config_from_text",
]


def read_text(path: str | Path) -> str:
    """The text of a settings file (``FileNotFoundError`` names the path)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such settings file: {p}")
    return p.read_text(encoding="utf-8")


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: invalid TOML: {exc}") from None
    return data


def controller_config_from_text(text: str, where: str = "config"):  # type: ignore[no-untyped-def]
    """:class:`~fovmpc.controller.ControllerConfig` from the ``[controller]`` table of TOML ``text``
    (``""`` or no such table: the defaults)."""
    from ..controller import ControllerConfig

    data = _parse(text, where)
    table = data.get("controller", {})
    try:
        return ControllerConfig.from_mapping(table, "controller")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def _bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def _nonneg(name: str, value: Any) -> float:
    out = _finite_scalar(name, value)
    if out < 0.0:
        raise ValueError(f"{name} must be ≥ 0, got {value!r}")
    return out


def _seed(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def _pairs(name: str, value: Any, width: int) -> tuple[tuple[float, ...], ...]:
    try:
        rows = [tuple(_finite_scalar(f"{name}[{i}]", x) for x in row) for i, row in enumerate(value)]
    except TypeError:
        raise ValueError(f"{name} must be a list of {width}-element lists, got {value!r}") from None
    for i, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"{name}[{i}] must have {width} elements, got {list(row)!r}")
    return tuple(rows)


@dataclass(frozen=True, eq=False)
class SimConfig:
    """The simulator node: RotorPy plant, sensors and disturbances, paced in real time.

    Parameters
    ----------
    rate_hz : float
        Hz: the plant's step, the IMU rate and the pace of the loop (the paper's IMU: 100 Hz).
    physics_dt : float
        s, RotorPy's internal step (inner loop); 5 ms (200 Hz) keeps a step well inside the 10 ms period on a
        small machine (2 ms costs about 4.5 ms per 10 ms of flight there).
    aero : bool
        RotorPy's aerodynamic wrenches.
    initial_position : array_like, shape (3,)
        m, camera frame; should be inside the field of view.
    initial_velocity : array_like, shape (3,)
        m/s.
    initial_yaw : float
        rad.
    position_std : float
        m, std of the fix noise per axis (motion capture: 1 mm).
    position_rate_hz : float
        Hz, fix rate (≤ ``rate_hz``; the paper's motion capture: 100 Hz).
    fix_covariance : bool
        Fixes carry their covariance ``position_std² I`` (when ``position_std > 0``); else the filter uses
        its own.
    camera_fov : bool
        Fixes only while the vehicle is strictly inside ``MPCConfig().fov`` (a camera instead of motion
        capture).
    dropouts : sequence of (t0, t1)
        s of simulated time (since the node started) without fixes.
    accel_std : float
        m/s², accelerometer noise std.
    gyro_std : float
        rad/s, gyro noise std.
    attitude_std : float
        rad, noise std of the reported roll, pitch, yaw.
    accel_bias : array_like, shape (3,)
        m/s², constant accelerometer bias (body frame).
    wind : array_like, shape (3,)
        m/s, mean wind (camera frame).
    gust_sigma : array_like, shape (3,)
        m/s, Dryden turbulence σ per axis on top of ``wind`` (zeros: none).
    gust_length_scale : array_like, shape (3,)
        m, Dryden length scales.
    disturbance : float
        m/s², half-width ``d`` of a piecewise-constant acceleration disturbance ``U[−d, d]³`` (0: none).
    disturbance_period : float
        s, hold time of each disturbance draw.
    constant_accel : array_like, shape (3,)
        m/s², a constant acceleration disturbance.
    pushes : sequence of (t, Δv_x, Δv_y, Δv_z)
        Velocity impulses: s of simulated time, m/s.
    seed : int
        Master seed; the plant, fix and IMU streams get independent child seeds
        (:func:`fovmpc.runs.loop.seeds_for`, as in ``fovmpc run``).
    """

    rate_hz: float = 100.0
    physics_dt: float = 0.005
    aero: bool = True
    initial_position: Any = (1.0, -1.0, 17.5)
    initial_velocity: Any = (0.0, 0.0, 0.0)
    initial_yaw: float = 0.0
    position_std: float = 0.001
    position_rate_hz: float = 100.0
    fix_covariance: bool = True
    camera_fov: bool = False
    dropouts: Any = ()
    accel_std: float = 0.05
    gyro_std: float = 0.005
    attitude_std: float = 0.002
    accel_bias: Any = (0.0, 0.0, 0.0)
    wind: Any = (0.0, 0.0, 0.0)
    gust_sigma: Any = (0.0, 0.0, 0.0)
    gust_length_scale: Any = (200.0, 200.0, 50.0)
    disturbance: float = 0.0
    disturbance_period: float = 0.1
    constant_accel: Any = (0.0, 0.0, 0.0)
    pushes: Any = ()
    seed: int = 0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "rate_hz", _positive("SimConfig.rate_hz", self.rate_hz))
        s(self, "physics_dt", _positive("SimConfig.physics_dt", self.physics_dt))
        if self.physics_dt > 1.0 / self.rate_hz:
            raise ValueError(f"SimConfig.physics_dt must be ≤ 1/rate_hz = {1.0 / self.rate_hz:g} s, got {self.physics_dt!r}")
        s(self, "aero", _bool("SimConfig.aero", self.aero))
        s(self, "initial_position", _vector("SimConfig.initial_position", self.initial_position, 3))
        s(self, "initial_velocity", _vector("SimConfig.initial_velocity", self.initial_velocity, 3))
        s(self, "initial_yaw", _finite_scalar("SimConfig.initial_yaw", self.initial_yaw))
        s(self, "position_std", _nonneg("SimConfig.position_std", self.position_std))
        s(self, "position_rate_hz", _positive("SimConfig.position_rate_hz", self.position_rate_hz))
        if self.position_rate_hz > self.rate_hz:
            raise ValueError(
                f"SimConfig.position_rate_hz must be ≤ rate_hz = {self.rate_hz:g} Hz, got {self.position_rate_hz!r}"
            )
        s(self, "fix_covariance", _bool("SimConfig.fix_covariance", self.fix_covariance))
        s(self, "camera_fov", _bool("SimConfig.camera_fov", self.camera_fov))
        drops = _pairs("SimConfig.dropouts", self.dropouts, 2)
        for i, (t0, t1) in enumerate(drops):
            if not 0.0 <= t0 < t1:
                raise ValueError(f"SimConfig.dropouts[{i}] must satisfy 0 ≤ t0 < t1 (s), got {[t0, t1]!r}")
        s(self, "dropouts", drops)
        s(self, "accel_std", _nonneg("SimConfig.accel_std", self.accel_std))
        s(self, "gyro_std", _nonneg("SimConfig.gyro_std", self.gyro_std))
        s(self, "attitude_std", _nonneg("SimConfig.attitude_std", self.attitude_std))
        s(self, "accel_bias", _vector("SimConfig.accel_bias", self.accel_bias, 3))
        s(self, "wind", _vector("SimConfig.wind", self.wind, 3))
        s(self, "gust_sigma", _vector("SimConfig.gust_sigma", self.gust_sigma, 3))
        if np.any(self.gust_sigma < 0.0):
            raise ValueError(f"SimConfig.gust_sigma must be ≥ 0 m/s, got {self.gust_sigma.tolist()!r}")
        s(self, "gust_length_scale", _vector("SimConfig.gust_length_scale", self.gust_length_scale, 3))
        if np.any(self.gust_length_scale <= 0.0):
            raise ValueError(f"SimConfig.gust_length_scale must be positive (m), got {self.gust_length_scale.tolist()!r}")
        s(self, "disturbance", _nonneg("SimConfig.disturbance", self.disturbance))
        s(self, "disturbance_period", _positive("SimConfig.disturbance_period", self.disturbance_period))
        s(self, "constant_accel", _vector("SimConfig.constant_accel", self.constant_accel, 3))
        pushes = _pairs("SimConfig.pushes", self.pushes, 4)
        for i, row in enumerate(pushes):
            if row[0] < 0.0:
                raise ValueError(f"SimConfig.pushes[{i}] time must be ≥ 0 s, got {row[0]!r}")
        s(self, "pushes", tuple(sorted(pushes)))
        s(self, "seed", _seed("SimConfig.seed", self.seed))

    @property
    def period_s(self) -> float:
        """``1 / rate_hz`` in s."""
        return 1.0 / self.rate_hz

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists, floats), for JSON."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = [list(r) for r in v]
            out[name] = v
        return out

    def to_toml(self) -> str:
        """This configuration as a ``[hil]`` TOML table (round-trips through :func:`sim_config_from_text`)."""

        def fmt(v: Any) -> str:
            if isinstance(v, (bool, np.bool_)):
                return "true" if v else "false"
            if isinstance(v, int):
                return str(v)
            if isinstance(v, (list, tuple)):
                return "[" + ", ".join(fmt(x) for x in v) + "]"
            return repr(float(v))

        lines = ["[hil]"] + [f"{k} = {fmt(v)}" for k, v in self.to_dict().items()]
        return "\n".join(lines) + "\n"


def sim_config_from_scenario(scenario: Any, **overrides: Any) -> SimConfig:
    """:class:`SimConfig` of a :class:`~fovmpc.runs.scenario.Scenario` (its ``plant`` is ignored: the
    simulator node always flies RotorPy).

    The initial state (or its random draw), the sensor noise and dropouts, the disturbances, the
    velocity-impulse pushes and the seed carry over. ``overrides`` replace fields (e.g. ``physics_dt``).

    Raises
    ------
    ValueError
        For a "hand push" (``face = …``) push, which the real-time simulator does not perform.
    """
    from ..runs.loop import initial_state

    sc = scenario
    p0, v0 = initial_state(sc, sc.seed)
    pushes = []
    for k, p in enumerate(sc.pushes):
        if p.delta_v is None:
            raise ValueError(f"pushes[{k}]: the simulator node supports velocity impulses (delta_v) only, got face={p.face!r}")
        pushes.append((p.time, *p.delta_v))
    d, n = sc.disturbance, sc.noise
    kwargs: dict[str, Any] = dict(
        initial_position=p0,
        initial_velocity=v0,
        position_std=n.position_std,
        position_rate_hz=n.position_rate_hz,
        dropouts=n.dropouts,
        accel_std=n.accel_std,
        gyro_std=n.gyro_std,
        wind=d.wind,
        gust_sigma=d.gust_sigma,
        gust_length_scale=d.gust_length_scale,
        disturbance=d.uniform_accel,
        disturbance_period=d.uniform_period if d.uniform_period is not None else sc.mpc.dt,
        constant_accel=d.constant_accel,
        pushes=tuple(pushes),
        seed=sc.seed,
        attitude_std=n.attitude_std,
        accel_bias=n.accel_bias,
    )
    kwargs.update(overrides)
    return SimConfig(**kwargs)


_HIL_TOP = {"hil", "controller"}


def sim_config_from_text(text: str, where: str = "scenario") -> SimConfig:
    """:class:`SimConfig` from TOML ``text``: its ``[hil]`` table if it has one, else the file as a scenario
    (:func:`sim_config_from_scenario`)."""
    data = _parse(text, where)
    if "hil" in data:
        extra = sorted(set(data) - _HIL_TOP)
        if extra:
            raise ValueError(f"{where}: a file with a [hil] table may have only [hil] and [controller]; got {', '.join(map(repr, extra))}")
        try:
            return config_from_mapping(SimConfig, data["hil"], "[hil]")
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    from ..runs.scenario import scenario_from_mapping

    try:
        return sim_config_from_scenario(scenario_from_mapping(data))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None
