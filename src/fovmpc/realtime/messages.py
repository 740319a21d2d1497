"""Conversions between the LCM message types (:mod:`fovmpc.realtime.fovmpc_lcm`) and the project's
dataclasses (:class:`~fovmpc.sensors.base.PositionFix`, :class:`~fovmpc.sensors.base.ImuReading`,
:class:`~fovmpc.sensors.base.RobotReading`, :class:`~fovmpc.vehicle.base.AttitudeCommand`).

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

from ..separation import SharedPlan
from ..sensors.base import FRAMES, ImuReading, PositionFix, RobotReading
from ..vehicle.base import AttitudeCommand, VehicleState
from ..vehicle.ground_robot import RobotState
from .fovmpc_lcm import (
    attitude_command_t,
    camera_frame_t,
    camera_trigger_t,
    controller_config_t,
    controller_telemetry_t,
    imu_t,
    lockstep_tick_t,
    plan_t,
    position_fix_t,
    robot_state_t,
    sim_truth_t,
)

__all__ = [
    "CHANNEL_CAMERA",
    "CHANNEL_CAMERA_TRIGGER",
    "CHANNEL_COMMAND",
    "CHANNEL_CONFIG",
    "CHANNEL_IMU",
    "CHANNEL_PLAN",
    "CHANNEL_POSITION",
    "CHANNEL_ROBOT",
    "CHANNEL_TELEMETRY",
    "CHANNEL_TICK",
    "CHANNEL_TRUTH",
    "CHANNEL_TYPES",
    "Channels",
    "FUTURE_TOLERANCE_US",
    "NO_SOLVE",
    "CommandInfo",
    "DECODE_ERRORS",
    "Inbox",
    "Rejections",
    "base_channel",
    "check_message",
    "command_from_lcm",
    "command_info",
    "command_to_lcm",
    "decode",
    "decoder",
    "encoded_size",
    "fix_from_frame",
    "fix_from_lcm",
    "fix_to_lcm",
    "imu_from_lcm",
    "imu_to_lcm",
    "plan_from_lcm",
    "plan_to_lcm",
    "robot_from_lcm",
    "robot_to_lcm",
    "trigger_to_lcm",
    "monotonic_utime",
    "s_to_utime",
    "utime_to_s",
    "vehicle_channel",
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
CHANNEL_ROBOT = "FOVMPC_ROBOT"
"""The driving ground robot's readings (odometry, optional plan), :class:`robot_state_t`."""

CHANNEL_TICK = "FOVMPC_TICK"
"""Lockstep ticks (``--clock lockstep``: the simulator → the controller), :class:`lockstep_tick_t`."""

CHANNEL_CAMERA = "FOVMPC_CAMERA"
"""The camera node's frames (detection, fix, optional JPEG), :class:`camera_frame_t`."""
CHANNEL_CAMERA_TRIGGER = "FOVMPC_CAMERA_TRIGGER"
"""The simulator's trigger of the camera node (the truth at a frame's capture), :class:`camera_trigger_t`."""

CHANNEL_PLAN = "FOVMPC_PLAN"
"""A team's shared plans (every controller node publishes, every one takes its neighbours'), :class:`plan_t`; one
channel for the team, the publisher in the message's ``vehicle``."""

CHANNEL_TYPES: dict[str, Any] = {
    CHANNEL_POSITION: position_fix_t,
    CHANNEL_IMU: imu_t,
    CHANNEL_COMMAND: attitude_command_t,
    CHANNEL_TELEMETRY: controller_telemetry_t,
    CHANNEL_TRUTH: sim_truth_t,
    CHANNEL_CONFIG: controller_config_t,
    CHANNEL_ROBOT: robot_state_t,
    CHANNEL_TICK: lockstep_tick_t,
    CHANNEL_CAMERA: camera_frame_t,
    CHANNEL_CAMERA_TRIGGER: camera_trigger_t,
    CHANNEL_PLAN: plan_t,
}
"""The message type of each channel."""

VEHICLE_SEP = "."
"""A team vehicle's channels are the single vehicle's with ``.<vehicle id>`` appended (``FOVMPC_COMMAND.1``):
:func:`vehicle_channel`, :func:`base_channel`."""
MAX_VEHICLES = 1024
"""Vehicle ids are ``0 … MAX_VEHICLES − 1`` (a plan or a channel naming another is refused)."""


def vehicle_channel(channel: str, vehicle: int | None) -> str:
    """Vehicle ``vehicle``'s copy of ``channel`` (``FOVMPC_COMMAND`` → ``FOVMPC_COMMAND.1``); ``channel`` itself
    for None (a vehicle alone)."""
    if vehicle is None:
        return channel
    if isinstance(vehicle, bool) or not isinstance(vehicle, (int, np.integer)) or not 0 <= vehicle < MAX_VEHICLES:
        raise ValueError(f"vehicle must be an integer in 0..{MAX_VEHICLES - 1}, got {vehicle!r}")
    return f"{channel}{VEHICLE_SEP}{int(vehicle)}"


def base_channel(channel: str) -> str:
    """The channel a vehicle's channel copies (``FOVMPC_COMMAND.1`` → ``FOVMPC_COMMAND``); any other name as it
    is. What decides a message's type and checks; the signature covers the whole name, so a message signed for
    one vehicle is refused on another's channel."""
    base, sep, tail = channel.rpartition(VEHICLE_SEP)
    if sep and tail.isdigit() and tail.isascii() and len(tail) <= 4 and base in CHANNEL_TYPES:
        return base
    return channel


class Channels:
    """The channel names of one vehicle, computed once (``vehicle`` None: the single vehicle's own names;
    :func:`vehicle_channel`). Attributes ``position``, ``imu``, ``command``, ``telemetry``, ``truth``, ``config``,
    ``robot``, ``tick``; the team's plans share one channel, :data:`CHANNEL_PLAN`."""

    __slots__ = ("vehicle", "position", "imu", "command", "telemetry", "truth", "config", "robot", "tick")

    def __init__(self, vehicle: int | None = None) -> None:
        self.vehicle = vehicle
        self.position = vehicle_channel(CHANNEL_POSITION, vehicle)
        self.imu = vehicle_channel(CHANNEL_IMU, vehicle)
        self.command = vehicle_channel(CHANNEL_COMMAND, vehicle)
        self.telemetry = vehicle_channel(CHANNEL_TELEMETRY, vehicle)
        self.truth = vehicle_channel(CHANNEL_TRUTH, vehicle)
        self.config = vehicle_channel(CHANNEL_CONFIG, vehicle)
        self.robot = vehicle_channel(CHANNEL_ROBOT, vehicle)
        self.tick = vehicle_channel(CHANNEL_TICK, vehicle)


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
    """:class:`PositionFix` → :class:`position_fix_t` (``time`` in s → ``utime`` in µs; ``frame ==
    "camera"`` → ``camera_frame``)."""
    msg = position_fix_t()
    msg.utime = s_to_utime(fix.time)
    msg.position = _vec("PositionFix.position", fix.position, 3)
    if fix.frame not in FRAMES:
        raise ValueError(f"PositionFix.frame must be one of {', '.join(FRAMES)}, got {fix.frame!r}")
    msg.camera_frame = fix.frame == "camera"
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
    return PositionFix(time=utime_to_s(msg.utime), position=np.array(msg.position, dtype=float), covariance=cov,
                       frame="camera" if msg.camera_frame else "world")


def fix_from_frame(msg: camera_frame_t, time: float | None = None) -> PositionFix | None:
    """The fix of a camera frame (None when nothing was detected); ``time`` s (default ``utime * 1e-6``)."""
    if not msg.detected:
        return None
    return PositionFix(time=utime_to_s(msg.utime) if time is None else float(time),
                       position=np.array(msg.position, dtype=float),
                       covariance=np.array(msg.covariance, dtype=float).reshape(3, 3),
                       frame="camera" if msg.camera_frame else "world")


def trigger_to_lcm(k: int, utime: int, vehicle: VehicleState, robot: RobotState | None) -> camera_trigger_t:
    """The camera node's trigger of frame ``k`` captured at ``vehicle.time`` s (``utime`` µs), with the true state
    of the vehicle and of the robot carrying the camera (None: the camera at the origin)."""
    m = camera_trigger_t()
    m.utime = int(utime)
    m.time = float(vehicle.time)
    m.frame = int(k)
    m.position = [float(v) for v in vehicle.position]
    m.velocity = [float(v) for v in vehicle.velocity]
    m.rotation = [float(v) for v in np.asarray(vehicle.rotation, dtype=float).reshape(9)]
    if robot is not None:
        m.has_robot = True
        m.robot_position = [float(v) for v in robot.position]
        m.robot_heading = float(robot.heading)
        m.robot_speed = float(robot.speed)
        m.robot_turn_rate = float(robot.turn_rate)
    m.signature = _UNSIGNED
    return m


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


def robot_to_lcm(reading: RobotReading) -> robot_state_t:
    """:class:`RobotReading` → :class:`robot_state_t` (``position[2]`` is not sent: the ground point is on the
    ground; a plan goes as ``n_plan`` stages of headings and accelerations).

    Raises
    ------
    ValueError
        A field of the wrong shape (``position``/``camera_offset`` not (3,), the plan's headings (M,) and
        accelerations (M, 3) not given together or of different lengths).
    """
    msg = robot_state_t()
    msg.utime = s_to_utime(reading.time)
    pos = _vec("RobotReading.position", reading.position, 3)
    msg.x, msg.y = pos[0], pos[1]
    msg.heading = float(reading.heading)
    msg.speed = float(reading.speed)
    msg.turn_rate = float(reading.turn_rate)
    msg.accel = float(reading.accel)
    msg.camera_offset = _vec("RobotReading.camera_offset", reading.camera_offset, 3)
    heads, accs = reading.plan_headings, reading.plan_accelerations
    if (heads is None) != (accs is None):
        raise ValueError("RobotReading: plan_headings and plan_accelerations come together")
    if heads is None:
        msg.n_plan, msg.plan_headings, msg.plan_accelerations = 0, [], []
    else:
        h = np.asarray(heads, dtype=float)
        a = np.asarray(accs, dtype=float)
        if h.ndim != 1 or a.shape != (h.size, 3):
            raise ValueError(f"RobotReading: the plan must be headings (M,) and accelerations (M, 3), got shapes "
                             f"{np.shape(heads)} and {np.shape(accs)}")
        msg.n_plan = int(h.size)
        msg.plan_headings = [float(v) for v in h]
        msg.plan_accelerations = [[float(v) for v in row] for row in a]
    msg.signature = _UNSIGNED
    return msg


def robot_from_lcm(msg: robot_state_t) -> RobotReading:
    """:class:`robot_state_t` → :class:`RobotReading` (``time = utime * 1e-6`` s; no plan when ``n_plan == 0``)."""
    heads = accs = None
    if msg.n_plan > 0:
        heads = np.array(msg.plan_headings, dtype=float)
        accs = np.array(msg.plan_accelerations, dtype=float).reshape(-1, 3)
    return RobotReading(
        time=utime_to_s(msg.utime),
        position=np.array([msg.x, msg.y, 0.0]),
        heading=float(msg.heading),
        speed=float(msg.speed),
        turn_rate=float(msg.turn_rate),
        accel=float(msg.accel),
        camera_offset=np.array(msg.camera_offset, dtype=float),
        plan_headings=heads,
        plan_accelerations=accs,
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


def plan_to_lcm(plan: SharedPlan, utime: int, tick: int, publish_time: float) -> plan_t:
    """:class:`~fovmpc.separation.SharedPlan` → :class:`plan_t` (``plan.positions`` (N + 1, 3) m → ``n`` rows).

    Parameters
    ----------
    plan : SharedPlan
    utime : int
        µs, the publication stamp (lockstep: :func:`~fovmpc.realtime.lockstep.sim_utime` of the tick).
    tick : int
        The tick after which it is published (-1: the mission's start position, before tick 0).
    publish_time : float
        s, the publication time exactly (lockstep: the tick's simulated time; the delivery rule compares it).
    """
    m = plan_t()
    m.utime = int(utime)
    m.vehicle = int(plan.vehicle)
    m.tick = int(tick)
    m.publish_time = float(publish_time)
    m.time = float(plan.time)
    m.dt = float(plan.dt)
    m.sigma = float(plan.sigma)
    m.n = int(plan.positions.shape[0])
    m.positions = [[float(v) for v in row] for row in plan.positions]
    m.signature = _UNSIGNED
    return m


def plan_from_lcm(msg: plan_t) -> SharedPlan:
    """:class:`plan_t` → :class:`~fovmpc.separation.SharedPlan` (a message :func:`check_message` passed)."""
    return SharedPlan(int(msg.vehicle), float(msg.time), float(msg.dt),
                      np.array(msg.positions, dtype=float).reshape(-1, 3), float(msg.sigma))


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
    channel = base_channel(channel)
    cls: _Decodable = CHANNEL_TYPES[channel]
    size = _SHAPES[channel][1]
    if size is not None and len(data) != size:
        raise ValueError(f"a {channel} message is {size} bytes, got {len(data)}")
    msg = cls.decode(data)
    if size is None and len(msg.encode()) != len(data):  # LCM's decoder ignores trailing bytes
        raise ValueError(f"a {channel} message of {len(data)} bytes has trailing bytes")
    return msg


def decoder(channel: str) -> Callable[[bytes], Any]:
    """The ``decode`` function of ``channel``'s message type."""
    return CHANNEL_TYPES[base_channel(channel)].decode  # type: ignore[no-any-return]


# ---------------------------------------------------------------------------------------------- input checks

FUTURE_TOLERANCE_US = 50_000
"""µs: a fix, IMU sample or robot reading stamped later than this after the receiver's clock is refused (``future``)."""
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
ROBOT_SPEED_LIMIT = 50.0
"""m/s: a ground robot's speed beyond this is refused (``range``)."""
ROBOT_TURN_RATE_LIMIT = 20.0
"""rad/s: a ground robot's turn rate beyond this is refused (``range``)."""
ROBOT_ACCEL_LIMIT = 100.0
"""m/s²: a ground robot's tangential or planned acceleration beyond this is refused (``range``)."""
ROBOT_OFFSET_LIMIT_M = 10.0
"""m: a camera offset component beyond this is refused (``range``)."""
MAX_PLAN = 1000
"""Stages: a robot plan longer than this is refused (``range``); one shorter than the controller's horizon is
the controller's to refuse (:class:`~fovmpc.estimation.moving_reference.MovingReference`, ``plan``)."""

MAX_PLAN_POINTS = 1001
"""Points: a shared plan longer than this is refused (``range``; a plan has the horizon + 1)."""
PLAN_DT_LIMIT_S = 10.0
"""s: a shared plan's stage step outside ``(0, PLAN_DT_LIMIT_S]`` is refused (``range``)."""
PLAN_SIGMA_LIMIT_M = 100.0
"""m: a shared plan's ``sigma`` outside ``[0, PLAN_SIGMA_LIMIT_M]`` is refused (``range``)."""
PLAN_TIME_LIMIT_S = 1.0e7
"""s: a shared plan's times beyond this (about four months) are refused (``range``)."""

MAX_IMAGE_PX = 16384
"""px: a camera frame wider or taller than this is refused (``range``)."""

DECODE_ERRORS = (ValueError, struct.error, UnicodeDecodeError, IndexError, TypeError, OverflowError, EOFError)


def _finite(values: Any) -> bool:
    return all(math.isfinite(v) for v in values)


def check_message(channel: str, msg: Any) -> str | None:
    """Why a decoded message of ``channel`` must be refused (``"non-finite"``, ``"range"``), or None.

    Only what no sensor or controller can send is refused here (NaN/inf, a time stamp ≤ 0, a covariance
    that is not symmetric positive semi-definite, angles, positions, robot speeds and rates beyond physical
    limits, a robot plan longer than :data:`MAX_PLAN`); whether a reading is *plausible* is for the gates
    (:mod:`fovmpc.estimation.gates`; a robot reading's heading jumps, time stamps going back and plans shorter
    than the horizon: :class:`~fovmpc.estimation.moving_reference.MovingReference`).
    """
    channel = base_channel(channel)
    if channel == CHANNEL_PLAN:
        return _check_plan(msg)
    if channel == CHANNEL_POSITION:
        return _check_fix(msg.utime, msg.position, msg.covariance if msg.has_covariance else None)
    if channel == CHANNEL_CAMERA:
        if not (_finite(msg.corners) and _finite((msg.reprojection_px,))):
            return "non-finite"
        if (not 0 < msg.width <= MAX_IMAGE_PX or not 0 < msg.height <= MAX_IMAGE_PX or msg.jpeg_size != len(msg.jpeg)
                or min(msg.frames, msg.fixes, msg.bad_frames, msg.bad_inputs) < 0):
            return "range"
        if not msg.detected:
            return None if msg.utime > 0 else "range"
        return _check_fix(msg.utime, msg.position, msg.covariance)
    if channel == CHANNEL_CAMERA_TRIGGER:
        values = (*msg.position, *msg.velocity, *msg.rotation, *msg.robot_position, msg.robot_heading, msg.robot_speed,
                  msg.robot_turn_rate, msg.time)
        if not _finite(values):
            return "non-finite"
        if (msg.utime <= 0 or max(abs(v) for v in (*msg.position, *msg.robot_position)) > POSITION_LIMIT_M
                or max(abs(v) for v in msg.rotation) > 1.0 + 1e-6 or abs(msg.robot_heading) > ANGLE_LIMIT_RAD
                or abs(msg.robot_speed) > ROBOT_SPEED_LIMIT or abs(msg.robot_turn_rate) > ROBOT_TURN_RATE_LIMIT):
            return "range"
        return None
    if channel == CHANNEL_IMU:
        if not (_finite(msg.specific_force) and _finite(msg.angular_rate) and _finite(msg.attitude)):
            return "non-finite"
        if msg.utime <= 0 or max(abs(v) for v in msg.attitude) > ANGLE_LIMIT_RAD:
            return "range"
        return None
    if channel == CHANNEL_ROBOT:
        plan_acc = [v for row in msg.plan_accelerations for v in row]
        if not (_finite((msg.x, msg.y, msg.heading, msg.speed, msg.turn_rate, msg.accel)) and _finite(msg.camera_offset)
                and _finite(msg.plan_headings) and _finite(plan_acc)):
            return "non-finite"
        if (msg.utime <= 0 or max(abs(msg.x), abs(msg.y)) > POSITION_LIMIT_M or abs(msg.heading) > ANGLE_LIMIT_RAD
                or abs(msg.speed) > ROBOT_SPEED_LIMIT or abs(msg.turn_rate) > ROBOT_TURN_RATE_LIMIT
                or abs(msg.accel) > ROBOT_ACCEL_LIMIT or max(abs(v) for v in msg.camera_offset) > ROBOT_OFFSET_LIMIT_M
                or not 0 <= msg.n_plan <= MAX_PLAN or len(msg.plan_headings) != msg.n_plan
                or len(msg.plan_accelerations) != msg.n_plan
                or any(abs(v) > ANGLE_LIMIT_RAD for v in msg.plan_headings)
                or any(abs(v) > ROBOT_ACCEL_LIMIT for v in plan_acc)):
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


def _check_plan(msg: plan_t) -> str | None:
    """Why a shared plan must be refused (``non-finite``, ``range``: a shape, a vehicle id, a step, a sigma or a
    position no controller sends), or None."""
    rows = msg.positions
    if len(rows) != msg.n or any(len(r) != 3 for r in rows):
        return "range"
    if not (_finite((msg.time, msg.publish_time, msg.dt, msg.sigma)) and all(_finite(r) for r in rows)):
        return "non-finite"
    if (msg.utime <= 0 or not 0 <= msg.vehicle < MAX_VEHICLES or not 1 <= msg.n <= MAX_PLAN_POINTS or msg.tick < -1
            or not 0.0 < msg.dt <= PLAN_DT_LIMIT_S or not 0.0 <= msg.sigma <= PLAN_SIGMA_LIMIT_M
            or max(abs(msg.time), abs(msg.publish_time)) > PLAN_TIME_LIMIT_S
            or max(abs(v) for r in rows for v in r) > POSITION_LIMIT_M):
        return "range"
    return None


def _check_fix(utime: int, position: Any, covariance: Any | None) -> str | None:
    """Why a fix (its stamp, position and covariance or None) must be refused, or None."""
    if not (_finite(position) and (covariance is None or _finite(covariance))):
        return "non-finite"
    if utime <= 0 or max(abs(v) for v in position) > POSITION_LIMIT_M:
        return "range"
    if covariance is not None:
        if max(abs(v) for v in covariance) > COVARIANCE_LIMIT_M2:
            return "range"
        r = np.array(covariance, dtype=float).reshape(3, 3)
        if not np.allclose(r, r.T, rtol=1e-9, atol=1e-12):
            return "range"
        if np.linalg.eigvalsh(0.5 * (r + r.T)).min() < -1e-12 * max(1.0, float(np.abs(r).max())):
            return "range"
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
        A fix, IMU sample or robot reading stamped later than this after now is refused as ``future``.
    """

    def __init__(self, verifier: Any = None, future_tolerance_us: int = FUTURE_TOLERANCE_US) -> None:
        self.verifier = verifier
        self.future_tolerance_us = int(future_tolerance_us)
        self.rejections = Rejections()
        self.examined = 0
        """Messages taken through :meth:`receive` (decoded and checked): what a flood costs a node."""

    def plausible(self, channel: str, data: bytes) -> bool:
        """A cheap first look (fingerprint and size, no decoding) for a node's LCM callback; a message
        that fails it is counted as ``decode`` (or ``unknown-channel``) and need not be kept."""
        shape = _SHAPES.get(base_channel(channel))
        if shape is None:
            self.rejections.add(channel, "unknown-channel")
            return False
        fingerprint, size = shape
        if data[:8] != fingerprint or (size is not None and len(data) != size) or len(data) > _MAX_BYTES:
            self.rejections.add(channel, "decode")
            return False
        return True

    def receive(self, channel: str, data: bytes) -> Any | None:
        """The decoded message, or None (and counted) if it is refused. Never raises on bad input."""
        self.examined += 1
        base = base_channel(channel)
        cls = CHANNEL_TYPES.get(base)
        if cls is None:
            self.rejections.add(channel, "unknown-channel")
            return None
        size = _SHAPES[base][1]
        if size is not None and len(data) != size:  # LCM's decoder takes a short byte array silently
            self.rejections.add(channel, "decode")
            return None
        try:
            msg = decode(channel, data)
        except DECODE_ERRORS:
            self.rejections.add(channel, "decode")
            return None
        reason = check_message(base, msg)
        if reason is None and base in (CHANNEL_POSITION, CHANNEL_IMU, CHANNEL_ROBOT, CHANNEL_CAMERA, CHANNEL_PLAN):
            if msg.utime > monotonic_utime() + self.future_tolerance_us:
                reason = "future"
        if reason is None and self.verifier is not None and hasattr(msg, "signature"):
            reason = self.verifier.check(channel, msg)
        if reason is not None:
            self.rejections.add(channel, reason)
            return None
        return msg


_MAX_BYTES = 1 << 20
"""Bytes: a message longer than this is refused at the first look (``decode``; the largest is a robot state
with a :data:`MAX_PLAN`-stage plan, about 32 kB, or a controller configuration)."""


def _shape(cls: Any) -> tuple[bytes, int | None]:
    """Fingerprint and encoded size of a message type (None: variable size, a string or a variable array)."""
    fp = cls._get_packed_fingerprint()
    variable = any(isinstance(d, str) for dims in cls.__dimensions__ if dims for d in dims)
    if "string" in cls.__typenames__ or variable:
        return fp, None
    m = cls()
    if hasattr(m, "signature"):
        m.signature = _UNSIGNED
    return fp, len(m.encode())


_SHAPES: dict[str, tuple[bytes, int | None]] = {ch: _shape(cls) for ch, cls in CHANNEL_TYPES.items()}


def encoded_size(cls: Any) -> int | None:
    """Bytes of every encoding of the LCM type ``cls``, or None for a variable-size one (a string or a
    variable-length array). LCM's decoder takes a short fixed-size byte array (a cut signature) silently, so a
    reader of raw bytes compares their length with this first."""
    return _shape(cls)[1]
