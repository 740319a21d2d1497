"""Sensor faults: what a broken or lying sensor delivers, applied to the readings of a healthy one.

Used by the closed-loop fault tests and by the simulator node's fault injection (``fovmpc hil --fault``).
A :class:`SensorFault` is active for ``start ≤ t < start + duration`` (a zero duration: the one reading at
or after ``start``). Kinds:

=============  =====================================================================================
``offset-fix`` fixes displaced by ``value`` m along x (with the sensor's own covariance)
``scale-fix``  fixes multiplied by ``value`` (e.g. 1000: millimetres sent as metres)
``tight-fix``  fixes displaced by ``value`` m along x, claiming a covariance of 10⁻⁶ m² (a confident lie)
``nan-fix``    fixes with NaN positions
``drop-fix``   no fixes
``stale-fix``  fixes stamped ``value`` s in the past
``spike-imu``  specific force + ``value`` m/s² along z
``stuck-imu``  the specific force reads exactly ``value`` m/s² (default 0) on every axis
``nan-imu``    NaN specific force
``drop-robot`` no ground-robot readings (the robot's messages stop)
``nan-robot``  robot readings with a NaN pose
``jump-robot`` robot readings with the heading off by ``value`` rad
``cut-plan``   robot readings with a plan of ``value`` stages (shorter than the horizon)
``back-robot`` robot readings stamped ``value`` s in the past (time going back)
=============  =====================================================================================
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .base import ImuReading, PositionFix, RobotReading

__all__ = ["DEFAULT_VALUES", "FIX_FAULTS", "IMU_FAULTS", "ROBOT_FAULTS", "SensorFault", "apply_fix_faults",
           "apply_imu_faults", "apply_robot_faults"]

FIX_FAULTS = ("offset-fix", "scale-fix", "tight-fix", "nan-fix", "drop-fix", "stale-fix")
IMU_FAULTS = ("spike-imu", "stuck-imu", "nan-imu")
ROBOT_FAULTS = ("drop-robot", "nan-robot", "jump-robot", "cut-plan", "back-robot")
DEFAULT_VALUES = {"offset-fix": 5.0, "scale-fix": 1000.0, "tight-fix": 5.0, "stale-fix": 0.5, "spike-imu": 1000.0,
             "stuck-imu": 0.0, "nan-fix": 0.0, "drop-fix": 0.0, "nan-imu": 0.0, "drop-robot": 0.0, "nan-robot": 0.0,
             "jump-robot": 1.0, "cut-plan": 3.0, "back-robot": 0.3}


@dataclass(frozen=True)
class SensorFault:
    """One fault of a position sensor or an IMU.

    Parameters
    ----------
    kind : str
        One of :data:`FIX_FAULTS`, :data:`IMU_FAULTS` or :data:`ROBOT_FAULTS`.
    start : float
        s, when it begins (≥ 0).
    duration : float
        s (≥ 0; 0: a single reading).
    value : float, optional
        The kind's magnitude (see the module docstring); default per kind.
    """

    kind: str
    start: float
    duration: float = 0.0
    value: float | None = None

    def __post_init__(self) -> None:
        kinds = FIX_FAULTS + IMU_FAULTS + ROBOT_FAULTS
        if self.kind not in kinds:
            raise ValueError(f"SensorFault.kind must be one of {', '.join(kinds)}, got {self.kind!r}")
        for name in ("start", "duration"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"SensorFault.{name} must be a finite number ≥ 0 s, got {v!r}")
        v = DEFAULT_VALUES[self.kind] if self.value is None else self.value
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"SensorFault.value must be a finite number, got {v!r}")
        if self.kind == "cut-plan" and (v < 0 or v != int(v)):
            raise ValueError(f"SensorFault.value of cut-plan must be a whole number of stages ≥ 0, got {v!r}")
        object.__setattr__(self, "value", float(v))

    def active(self, t: float, dt: float) -> bool:
        """Whether a reading at ``t`` s (readings every ``dt`` s) is affected."""
        if self.duration > 0.0:
            return self.start <= t < self.start + self.duration
        return self.start <= t < self.start + dt


def apply_fix_faults(fix: PositionFix | None, t: float, dt: float, faults: tuple[SensorFault, ...]) -> PositionFix | None:
    """The fix a faulty sensor delivers at ``t`` s instead of ``fix``."""
    if fix is None:
        return None
    for f in faults:
        if f.kind not in FIX_FAULTS or not f.active(t, dt):
            continue
        v = float(f.value)  # type: ignore[arg-type]  # set by __post_init__
        p = np.array(fix.position, dtype=float)
        if f.kind == "drop-fix":
            return None
        if f.kind == "nan-fix":
            fix = dataclasses.replace(fix, position=np.full(3, np.nan))
        elif f.kind == "scale-fix":
            fix = dataclasses.replace(fix, position=p * v)
        elif f.kind in ("offset-fix", "tight-fix"):
            p[0] += v
            cov = 1e-6 * np.eye(3) if f.kind == "tight-fix" else fix.covariance
            fix = dataclasses.replace(fix, position=p, covariance=cov)
        elif f.kind == "stale-fix":
            fix = dataclasses.replace(fix, time=fix.time - v)
    return fix


def apply_imu_faults(imu: ImuReading, t: float, dt: float, faults: tuple[SensorFault, ...]) -> ImuReading:
    """The sample a faulty IMU delivers at ``t`` s instead of ``imu``."""
    for f in faults:
        if f.kind not in IMU_FAULTS or not f.active(t, dt):
            continue
        v = float(f.value)  # type: ignore[arg-type]
        if f.kind == "spike-imu":
            sf = np.array(imu.specific_force, dtype=float)
            sf[2] += v
        elif f.kind == "stuck-imu":
            sf = np.full(3, v)
        else:
            sf = np.full(3, np.nan)
        imu = dataclasses.replace(imu, specific_force=sf)
    return imu


def apply_robot_faults(reading: RobotReading | None, t: float, dt: float,
                       faults: tuple[SensorFault, ...]) -> RobotReading | None:
    """The reading a faulty ground robot delivers at ``t`` s instead of ``reading`` (None: none)."""
    if reading is None:
        return None
    for f in faults:
        if f.kind not in ROBOT_FAULTS or not f.active(t, dt):
            continue
        v = float(f.value)  # type: ignore[arg-type]
        if f.kind == "drop-robot":
            return None
        if f.kind == "nan-robot":
            reading = dataclasses.replace(reading, position=np.full(3, np.nan))
        elif f.kind == "jump-robot":
            reading = dataclasses.replace(reading, heading=reading.heading + v)
        elif f.kind == "cut-plan":
            n = int(v)
            if reading.plan_headings is not None and reading.plan_accelerations is not None:
                reading = dataclasses.replace(reading, plan_headings=np.asarray(reading.plan_headings)[:n],
                                              plan_accelerations=np.asarray(reading.plan_accelerations)[:n])
        else:  # back-robot
            reading = dataclasses.replace(reading, time=reading.time - v)
    return reading
