"""Settings of the LCM nodes, read from TOML.

- The controller node (``--config FILE``) reads the file's ``[controller]`` table as a
  :class:`~fovmpc.controller.ControllerConfig` (absent: defaults).
- The simulator node (``--scenario FILE``) reads the file's ``[hil]`` table as a :class:`SimConfig`
  (absent: defaults).

Other top-level tables are left to their owners (a scenario file can serve both nodes); a top-level key
that is not a table, and an unknown key inside ``[controller]`` or ``[hil]``, raise ``ValueError``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import _finite_scalar, _positive, _vector, config_from_mapping

__all__ = ["SimConfig", "controller_config_from_text", "read_text", "sim_config_from_text"]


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
    loose = sorted(k for k, v in data.items() if not isinstance(v, Mapping))
    if loose:
        raise ValueError(f"{where}: top-level key(s) {', '.join(map(repr, loose))} must be inside a table such as [controller] or [hil]")
    return data


def controller_config_from_text(text: str, where: str = "config"):  # type: ignore[no-untyped-def]
    """:class:`~fovmpc.controller.ControllerConfig` from the ``[controller]`` table of TOML ``text``
    (``""`` or no such table: the defaults)."""
    from ..controller import ControllerConfig

    data = _parse(text, where)
    table = data.get("controller", {})
    return ControllerConfig.from_mapping(table, f"{where}: [controller]")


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


@dataclass(frozen=True, eq=False)
class SimConfig:
    """The simulator node: RotorPy plant, sensors and disturbances, paced in real time.

    Parameters
    ----------
    rate_hz : float
        Hz: plant step, position-fix and IMU rate (the paper's motion capture and IMU: 100 Hz).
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
    fix_covariance : bool
        Fixes carry their covariance ``position_std² I`` (else the filter uses its own).
    camera_fov : bool
        Fixes only while the vehicle is strictly inside ``MPCConfig().fov`` (a camera instead of motion
        capture).
    accel_std : float
        m/s², accelerometer noise std.
    gyro_std : float
        rad/s, gyro noise std.
    attitude_std : float
        rad, noise std of the reported roll, pitch, yaw.
    wind : array_like, shape (3,)
        m/s, steady wind (camera frame).
    disturbance : float
        m/s², amplitude ``d`` of a piecewise-constant acceleration disturbance ``U[−d, d]³`` (0: none).
    disturbance_period : float
        s, hold time of each disturbance draw.
    seed : int
        Seeds: fixes ``seed``, IMU ``seed + 1``, disturbance ``seed + 2``.
    """

    rate_hz: float = 100.0
    physics_dt: float = 0.005
    aero: bool = True
    initial_position: Any = (1.0, -1.0, 17.5)
    initial_velocity: Any = (0.0, 0.0, 0.0)
    initial_yaw: float = 0.0
    position_std: float = 0.001
    fix_covariance: bool = True
    camera_fov: bool = False
    accel_std: float = 0.05
    gyro_std: float = 0.005
    attitude_std: float = 0.002
    wind: Any = (0.0, 0.0, 0.0)
    disturbance: float = 0.0
    disturbance_period: float = 0.1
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
        s(self, "fix_covariance", _bool("SimConfig.fix_covariance", self.fix_covariance))
        if self.fix_covariance and self.position_std == 0.0:
            raise ValueError("SimConfig.fix_covariance needs position_std > 0 m (a zero covariance is singular)")
        s(self, "camera_fov", _bool("SimConfig.camera_fov", self.camera_fov))
        s(self, "accel_std", _nonneg("SimConfig.accel_std", self.accel_std))
        s(self, "gyro_std", _nonneg("SimConfig.gyro_std", self.gyro_std))
        s(self, "attitude_std", _nonneg("SimConfig.attitude_std", self.attitude_std))
        s(self, "wind", _vector("SimConfig.wind", self.wind, 3))
        s(self, "disturbance", _nonneg("SimConfig.disturbance", self.disturbance))
        s(self, "disturbance_period", _positive("SimConfig.disturbance_period", self.disturbance_period))
        s(self, "seed", _seed("SimConfig.seed", self.seed))

    @property
    def period_s(self) -> float:
        """``1 / rate_hz`` in s."""
        return 1.0 / self.rate_hz

    def to_toml(self) -> str:
        """This configuration as a ``[hil]`` TOML table (round-trips through :func:`sim_config_from_text`)."""
        lines = ["[hil]"]
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)):
                text = "true" if v else "false"
            elif isinstance(v, np.ndarray):
                text = "[" + ", ".join(repr(float(x)) for x in v) + "]"
            elif isinstance(v, int):
                text = str(v)
            else:
                text = repr(float(v))
            lines.append(f"{name} = {text}")
        return "\n".join(lines) + "\n"


def sim_config_from_text(text: str, where: str = "scenario") -> SimConfig:
    """:class:`SimConfig` from the ``[hil]`` table of TOML ``text`` (no such table: defaults)."""
    data = _parse(text, where)
    return config_from_mapping(SimConfig, data.get("hil", {}), f"{where}: [hil]")
