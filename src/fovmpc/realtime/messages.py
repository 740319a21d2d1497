"""Conversions between the LCM message types (:mod:`fovmpc.realtime.fovmpc_lcm`) and the project's
dataclasses (:class:`~fovmpc.sensors.base.PositionFix`, :class:`~fovmpc.sensors.base.ImuReading`,
:class:`~fovmpc.vehicle.base.AttitudeCommand`).

Time base
---------
Every ``utime`` is an integer number of microseconds of the host's monotonic clock (``CLOCK_MONOTONIC``,
:func:`monotonic_utime`), which all processes on one host share, so that a latency is a plain difference
of two stamps taken in two processes. Inside the controller a time is ``utime * 1e-6`` seconds
(:func:`utime_to_s`); this conversion is the same in the live node and in a replay, so both hand
bit-identical times to :meth:`Controller.step`. ``0`` means "none".
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..sensors.base import ImuReading, PositionFix
from ..vehicle.base import AttitudeCommand
from .fovmpc_lcm import (
    attitude_command_t,
    controller_config_t,
    controller_telemetry_t,
    imu_t,
    position_fix_t,
    sim_truth_t,
)

__all__ = [
    "CHANNEL_COMMAND",
    "CHANNEL_CONFIG",
    "CHANNEL_IMU",
    "CHANNEL_POSITION",
    "CHANNEL_TELEMETRY",
    "CHANNEL_TRUTH",
    "CHANNEL_TYPES",
    "NO_SOLVE",
    "CommandInfo",
    "command_from_lcm",
    "command_info",
    "command_to_lcm",
    "decode",
    "decoder",
    "fix_from_lcm",
    "fix_to_lcm",
    "imu_from_lcm",
    "imu_to_lcm",
    "monotonic_utime",
    "s_to_utime",
    "utime_to_s",
]

F = NDArray[np.float64]

CHANNEL_POSITION = "FOVMPC_POSITION"
"""Position fixes, :class:`position_fix_t`."""
CHANNEL_IMU = "FOVMPC_IMU"
"""IMU samples, :class:`imu_t`."""
CHANNEL_COMMAND = "FOVMPC_COMMAND"
"""Attitude-thrust commands, :class:`attitude_command_t`."""
CHANNEL_TELEMETRY = "FOVMPC_TELEMETRY"
"""Controller telemetry (one per tick), :class:`controller_telemetry_t`."""
CHANNEL_TRUTH = "FOVMPC_TRUTH"
"""The simulator's true state, :class:`sim_truth_t`."""
CHANNEL_CONFIG = "FOVMPC_CONFIG"
"""The controller's configuration, :class:`controller_config_t`."""

CHANNEL_TYPES: dict[str, Any] = {
    CHANNEL_POSITION: position_fix_t,
    CHANNEL_IMU: imu_t,
    CHANNEL_COMMAND: attitude_command_t,
    CHANNEL_TELEMETRY: controller_telemetry_t,
    CHANNEL_TRUTH: sim_truth_t,
    CHANNEL_CONFIG: controller_config_t,
}
"""The message type of each channel."""

NO_SOLVE = -1
"""``status`` of a command (and ``solver_status`` of telemetry) when no solve ran."""


class _Decodable(Protocol):
    @staticmethod
    def decode(data: bytes) -> Any: ...


def monotonic_utime() -> int:
    """Now on the host's monotonic clock, in µs."""
    return time.monotonic_ns() // 1000


def utime_to_s(utime: int) -> float:
    """µs → s, exactly as the controller node and the replay convert (``utime * 1e-6``)."""
    return int(utime) * 1e-6


def s_to_utime(t: float) -> int:
    """s → µs, rounded to the nearest µs (the inverse of :func:`utime_to_s` on µs grids)."""
    if not math.isfinite(t):
        raise ValueError(f"time must be finite, got {t!r}")
    return int(round(t * 1e6))


def _vec(name: str, value: ArrayLike, n: int) -> list[float]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} elements, got shape {np.shape(value)}")
    return [float(v) for v in arr]


def fix_to_lcm(fix: PositionFix) -> position_fix_t:
    """:class:`PositionFix` → :class:`position_fix_t` (``time`` in s → ``utime`` in µs)."""
    msg = position_fix_t()
    msg.utime = s_to_utime(fix.time)
    msg.position = _vec("PositionFix.position", fix.position, 3)
    if fix.covariance is None:
        msg.has_covariance = False
        msg.covariance = [0.0] * 9
    else:
        msg.has_covariance = True
        msg.covariance = _vec("PositionFix.covariance", fix.covariance, 9)
    return msg


def fix_from_lcm(msg: position_fix_t) -> PositionFix:
    """:class:`position_fix_t` → :class:`PositionFix` (``time = utime * 1e-6`` s)."""
    cov = np.array(msg.covariance, dtype=float).reshape(3, 3) if msg.has_covariance else None
    return PositionFix(time=utime_to_s(msg.utime), position=np.array(msg.position, dtype=float), covariance=cov)


def imu_to_lcm(imu: ImuReading) -> imu_t:
    """:class:`ImuReading` → :class:`imu_t`."""
    msg = imu_t()
    msg.utime = s_to_utime(imu.time)
    msg.specific_force = _vec("ImuReading.specific_force", imu.specific_force, 3)
    msg.angular_rate = _vec("ImuReading.angular_rate", imu.angular_rate, 3)
    msg.attitude = _vec("ImuReading.attitude", imu.attitude, 3)
    return msg


def imu_from_lcm(msg: imu_t) -> ImuReading:
    """:class:`imu_t` → :class:`ImuReading`."""
    return ImuReading(
        time=utime_to_s(msg.utime),
        specific_force=np.array(msg.specific_force, dtype=float),
        angular_rate=np.array(msg.angular_rate, dtype=float),
        attitude=np.array(msg.attitude, dtype=float),
    )


@dataclass(frozen=True)
class CommandInfo:
    """What an :class:`attitude_command_t` carries besides the :class:`AttitudeCommand`.

    Attributes
    ----------
    utime : int
        µs, when the command was published.
    fix_utime : int
        µs, the newest fix the command is based on (0: none).
    tick : int
        Controller tick index, ≥ 0.
    session : int
        µs, start time of the controller node that sent the command (0: unknown).
    status : int
        Solver status (:class:`~fovmpc.solver.status.SolveStatus`), or :data:`NO_SOLVE`.
    safe_mode : bool
    """

    utime: int
    fix_utime: int
    tick: int
    session: int = 0
    status: int = NO_SOLVE
    safe_mode: bool = False

    def __post_init__(self) -> None:
        for name in ("utime", "fix_utime", "tick", "session", "status"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"CommandInfo.{name} must be an integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.utime < 0 or self.fix_utime < 0 or self.session < 0:
            raise ValueError(
                f"CommandInfo utimes must be ≥ 0 µs, got utime={self.utime}, fix_utime={self.fix_utime}, "
                f"session={self.session}"
            )
        if self.tick < 0:
            raise ValueError(f"CommandInfo.tick must be ≥ 0, got {self.tick!r}")
        if not -128 <= self.status <= 127:
            raise ValueError(f"CommandInfo.status must fit in int8, got {self.status!r}")
        object.__setattr__(self, "safe_mode", bool(self.safe_mode))

    @property
    def latency_us(self) -> int | None:
        """µs from the fix to the command's publication (None without a fix)."""
        return self.utime - self.fix_utime if self.fix_utime > 0 else None


def command_to_lcm(command: AttitudeCommand, info: CommandInfo) -> attitude_command_t:
    """:class:`AttitudeCommand` (+ :class:`CommandInfo`) → :class:`attitude_command_t`.

    ``thrust_acc`` (m/s²) goes to ``thrust``.
    """
    msg = attitude_command_t()
    msg.utime = info.utime
    msg.fix_utime = info.fix_utime
    msg.session = info.session
    msg.tick = info.tick
    msg.roll = float(command.roll)
    msg.pitch = float(command.pitch)
    msg.yaw_rate = float(command.yaw_rate)
    msg.thrust = float(command.thrust_acc)
    msg.saturated = bool(command.saturated)
    msg.status = info.status
    msg.safe_mode = info.safe_mode
    return msg


def command_from_lcm(msg: attitude_command_t) -> AttitudeCommand:
    """:class:`attitude_command_t` → :class:`AttitudeCommand`."""
    return AttitudeCommand(
        roll=float(msg.roll),
        pitch=float(msg.pitch),
        yaw_rate=float(msg.yaw_rate),
        thrust_acc=float(msg.thrust),
        saturated=bool(msg.saturated),
    )


def command_info(msg: attitude_command_t) -> CommandInfo:
    """The :class:`CommandInfo` part of an :class:`attitude_command_t`."""
    return CommandInfo(
        utime=msg.utime,
        fix_utime=msg.fix_utime,
        tick=msg.tick,
        session=msg.session,
        status=msg.status,
        safe_mode=msg.safe_mode,
    )


def decode(channel: str, data: bytes) -> Any:
    """Decode ``data`` received on one of this package's channels.

    Raises
    ------
    KeyError
        ``channel`` is not one of :data:`CHANNEL_TYPES`.
    ValueError
        The payload is not of the channel's type (fingerprint mismatch).
    """
    cls: _Decodable = CHANNEL_TYPES[channel]
    return cls.decode(data)


def decoder(channel: str) -> Callable[[bytes], Any]:
    """The ``decode`` function of ``channel``'s message type."""
    return CHANNEL_TYPES[channel].decode  # type: ignore[no-any-return]
