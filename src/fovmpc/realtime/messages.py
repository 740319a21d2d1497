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
import struct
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
    "FUTURE_TOLERANCE_US",
    "NO_SOLVE",
    "CommandInfo",
    "DECODE_ERRORS",
    "Inbox",
    "Rejections",
    "check_message",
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

_UNSIGNED = bytes(6)  # the generated classes default to b"", which would encode a short message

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
    msg.signature = _UNSIGNED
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
    msg.signature = _UNSIGNED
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
    msg.signature = _UNSIGNED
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
        The payload is not of the channel's type (fingerprint mismatch, or the wrong size for a
        fixed-size type: LCM's decoder would take a short byte array silently).
    """
    cls: _Decodable = CHANNEL_TYPES[channel]
    size = _SHAPES[channel][1]
    if size is not None and len(data) != size:
        raise ValueError(f"a {channel} message is {size} bytes, got {len(data)}")
    return cls.decode(data)


def decoder(channel: str) -> Callable[[bytes], Any]:
    """The ``decode`` function of ``channel``'s message type."""
    return CHANNEL_TYPES[channel].decode  # type: ignore[no-any-return]


# ---------------------------------------------------------------------------------------------- input checks

FUTURE_TOLERANCE_US = 50_000
"""µs: a fix or IMU sample stamped later than this after the receiver's clock is refused (``future``)."""
POSITION_LIMIT_M = 1.0e4
"""m: a fix component beyond this is refused (``range``); the gates refuse what is merely implausible."""
COVARIANCE_LIMIT_M2 = 1.0e8
"""m²: a fix covariance entry beyond this is refused (``range``)."""
ANGLE_LIMIT_RAD = 4.0 * math.pi
"""rad: attitude angles beyond this are refused (``range``)."""
TILT_LIMIT_RAD = 0.5 * math.pi
"""rad: a commanded roll or pitch beyond this is refused (``range``)."""
YAW_RATE_LIMIT = 20.0
"""rad/s: a commanded yaw rate beyond this is refused (``range``)."""
THRUST_LIMIT = 100.0
"""m/s²: a commanded thrust acceleration outside ``[0, THRUST_LIMIT]`` is refused (``range``)."""

DECODE_ERRORS = (ValueError, struct.error, UnicodeDecodeError, IndexError, TypeError, OverflowError, EOFError)


def _finite(values: Any) -> bool:
    return all(math.isfinite(v) for v in values)


def check_message(channel: str, msg: Any) -> str | None:
    """Why a decoded message of ``channel`` must be refused (``"non-finite"``, ``"range"``), or None.

    Only what no sensor or controller can send is refused here (NaN/inf, a time stamp ≤ 0, a covariance
    that is not symmetric positive semi-definite, angles or positions beyond physical limits); whether a
    reading is *plausible* is for the gates (:mod:`fovmpc.estimation.gates`).
    """
    if channel == CHANNEL_POSITION:
        if not (_finite(msg.position) and (not msg.has_covariance or _finite(msg.covariance))):
            return "non-finite"
        if msg.utime <= 0 or max(abs(v) for v in msg.position) > POSITION_LIMIT_M:
            return "range"
        if msg.has_covariance:
            c = msg.covariance
            if max(abs(v) for v in c) > COVARIANCE_LIMIT_M2:
                return "range"
            r = np.array(c, dtype=float).reshape(3, 3)
            if not np.allclose(r, r.T, rtol=1e-9, atol=1e-12):
                return "range"
            if np.linalg.eigvalsh(0.5 * (r + r.T)).min() < -1e-12 * max(1.0, float(np.abs(r).max())):
                return "range"
        return None
    if channel == CHANNEL_IMU:
        if not (_finite(msg.specific_force) and _finite(msg.angular_rate) and _finite(msg.attitude)):
            return "non-finite"
        if msg.utime <= 0 or max(abs(v) for v in msg.attitude) > ANGLE_LIMIT_RAD:
            return "range"
        return None
    if channel == CHANNEL_COMMAND:
        if not _finite((msg.roll, msg.pitch, msg.yaw_rate, msg.thrust)):
            return "non-finite"
        if (msg.utime <= 0 or abs(msg.roll) > TILT_LIMIT_RAD or abs(msg.pitch) > TILT_LIMIT_RAD
                or abs(msg.yaw_rate) > YAW_RATE_LIMIT or not 0.0 <= msg.thrust <= THRUST_LIMIT):
            return "range"
        return None
    return None


class Rejections:
    """Messages refused, per channel and reason (``decode``, ``unknown-channel``, ``non-finite``,
    ``range``, ``future``, ``unsigned``, ``bad-signature``, ``replayed``, ``stale-signature``)."""

    def __init__(self) -> None:
        self.by_channel: dict[str, dict[str, int]] = {}

    def add(self, channel: str, reason: str) -> None:
        """Count one refused message."""
        per = self.by_channel.setdefault(channel, {})
        per[reason] = per.get(reason, 0) + 1

    def total(self, channel: str | None = None) -> int:
        """Refused messages on ``channel`` (None: on every channel)."""
        if channel is None:
            return sum(sum(d.values()) for d in self.by_channel.values())
        return sum(self.by_channel.get(channel, {}).values())

    def as_dict(self) -> dict[str, dict[str, int]]:
        """``{channel: {reason: count}}`` (copies, sorted)."""
        return {ch: dict(sorted(d.items())) for ch, d in sorted(self.by_channel.items())}


class Inbox:
    """The one way a node takes a message off the bus: decode, check, verify; refusals are counted.

    Parameters
    ----------
    verifier : Verifier, optional
        Signature checks (:class:`~fovmpc.realtime.signing.Verifier`) for the signed channels; default: off.
    future_tolerance_us : int
        A fix or IMU sample stamped later than this after now is refused as ``future``.
    """

    def __init__(self, verifier: Any = None, future_tolerance_us: int = FUTURE_TOLERANCE_US) -> None:
        self.verifier = verifier
        self.future_tolerance_us = int(future_tolerance_us)
        self.rejections = Rejections()

    def plausible(self, channel: str, data: bytes) -> bool:
        """A cheap first look (fingerprint and size, no decoding) for a node's LCM callback; a message
        that fails it is counted as ``decode`` (or ``unknown-channel``) and need not be kept."""
        shape = _SHAPES.get(channel)
        if shape is None:
            self.rejections.add(channel, "unknown-channel")
            return False
        fingerprint, size = shape
        if data[:8] != fingerprint or (size is not None and len(data) != size):
            self.rejections.add(channel, "decode")
            return False
        return True

    def receive(self, channel: str, data: bytes) -> Any | None:
        """The decoded message, or None (and counted) if it is refused. Never raises on bad input."""
        cls = CHANNEL_TYPES.get(channel)
        if cls is None:
            self.rejections.add(channel, "unknown-channel")
            return None
        size = _SHAPES[channel][1]
        if size is not None and len(data) != size:  # LCM's decoder takes a short byte array silently
            self.rejections.add(channel, "decode")
            return None
        try:
            msg = cls.decode(data)
        except DECODE_ERRORS:
            self.rejections.add(channel, "decode")
            return None
        reason = check_message(channel, msg)
        if reason is None and channel in (CHANNEL_POSITION, CHANNEL_IMU):
            if msg.utime > monotonic_utime() + self.future_tolerance_us:
                reason = "future"
        if reason is None and self.verifier is not None and hasattr(msg, "signature"):
            reason = self.verifier.check(channel, msg)
        if reason is not None:
            self.rejections.add(channel, reason)
            return None
        return msg


def _shape(cls: Any) -> tuple[bytes, int | None]:
    """Fingerprint and encoded size of a message type (None: variable size)."""
    fp = cls._get_packed_fingerprint()
    if "string" in cls.__typenames__:
        return fp, None
    m = cls()
    if hasattr(m, "signature"):
        m.signature = _UNSIGNED
    return fp, len(m.encode())


_SHAPES: dict[str, tuple[bytes, int | None]] = {ch: _shape(cls) for ch, cls in CHANNEL_TYPES.items()}
