"""PX4 offboard and ArduPilot GUIDED_NOGPS over MAVLink (pymavlink): the link on the companion's side.

What it sends, following the documents it cites (``docs/autopilots.md`` has the whole list):

- ``HEARTBEAT`` at 1 Hz as an onboard controller (``MAV_TYPE_ONBOARD_CONTROLLER``, ``MAV_AUTOPILOT_INVALID``;
  PX4 User Guide, "Offboard Mode": offboard needs an active MAVLink connection to a companion or GCS);
- ``COMMAND_LONG`` ``MAV_CMD_SET_MESSAGE_INTERVAL`` for ``ATTITUDE_QUATERNION``, ``LOCAL_POSITION_NED`` (or
  ``ODOMETRY`` instead of both) and ``HIGHRES_IMU`` (MAVLink Microservices, "Message Interval Protocol");
- ``SET_ATTITUDE_TARGET`` with ``type_mask = 7`` (``ATTITUDE_TARGET_TYPEMASK_BODY_{ROLL,PITCH,YAW}_RATE_IGNORE``:
  the quaternion and the thrust are used, the body rates ignored; MAVLink common message set,
  ``SET_ATTITUDE_TARGET``, ``ATTITUDE_TARGET_TYPEMASK``): ``q`` rotates local NED into body FRD, ``thrust`` is
  normalised 0..1. A non-finite or zero quaternion is never sent (PX4 ignores it and it would not count as
  proof of life), the thrust is clamped to [0, 1]; both are counted;
- ``MAV_CMD_DO_SET_MODE`` with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``: PX4's custom main mode 6 (OFFBOARD;
  PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``: ``custom_mode`` carries the main mode in bits
  16–23 and the sub mode in bits 24–31), ArduPilot Copter's mode 20 (GUIDED_NOGPS; ArduPilot "Copter Commands
  in Guided Mode", Copter flight mode numbers);
- ``MAV_CMD_COMPONENT_ARM_DISARM`` (only when asked) and ``MAV_CMD_NAV_LAND``.

What it receives is checked before anything uses it: undecodable bytes (``BAD_DATA``: CRC, length, with a key
unsigned or mis-signed), a wrong system id, non-finite or implausible values are refused and counted by
reason (:attr:`MavlinkLink.rejected`); nothing arriving stops the link.

MAVLink 2 signing (MAVLink "Message Signing"): with a 32-byte key every message sent is signed and unsigned or
badly signed input is refused.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..checks import finite_scalar, positive
from ..lazy import optional_import
from .frames import matrix_from_quaternion

__all__ = [
    "ARDUPILOT_GUIDED_NOGPS",
    "ARDUPILOT_LAND",
    "AUTOPILOTS",
    "BootClock",
    "ImuSample",
    "MavlinkConfig",
    "MavlinkLink",
    "PX4_MAIN_OFFBOARD",
    "PX4_MAIN_POSCTL",
    "Telemetry",
    "TYPE_MASK_ATTITUDE_THRUST",
    "mavutil",
    "px4_custom_mode",
    "px4_main_mode",
]

F = NDArray[np.float64]

AUTOPILOTS = ("px4", "ardupilot")
#: PX4 custom main modes (px4_custom_mode.h).
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_LAND = 6
#: ArduPilot Copter mode numbers.
ARDUPILOT_LOITER = 5
ARDUPILOT_LAND = 9
ARDUPILOT_GUIDED_NOGPS = 20
#: body roll, pitch and yaw rates ignored (1 | 2 | 4): attitude quaternion and thrust used.
TYPE_MASK_ATTITUDE_THRUST = 7

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_NAV_LAND = 21
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MSG_ATTITUDE_QUATERNION = 31
MSG_LOCAL_POSITION_NED = 32
MSG_HIGHRES_IMU = 105
MSG_ODOMETRY = 331
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
POSITION_SOURCES = ("local_position_ned", "odometry")


def mavutil() -> Any:
    """pymavlink's ``mavutil`` with the MAVLink 2 common dialect (imported on first use: an optional extra)."""
    os.environ.setdefault("MAVLINK20", "1")  # pymavlink reads it on import: MAVLink 2 framing (signing needs it)
    return optional_import("pymavlink.mavutil", "mavlink", "the MAVLink bridge")


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's ``custom_mode`` word: the main mode in bits 16–23, the sub mode in bits 24–31."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def px4_main_mode(custom_mode: int) -> int:
    """The main mode of PX4's ``custom_mode`` word (bits 16–23)."""
    return (int(custom_mode) >> 16) & 0xFF


@dataclass(frozen=True)
class MavlinkConfig:
    """Settings of :class:`MavlinkLink`.

    Parameters
    ----------
    autopilot : {"px4", "ardupilot"}
    target_system, target_component : int
        The autopilot's ids (messages from another system are refused).
    source_system, source_component : int
        Ours (default 255/191: a ground station system id, ``MAV_COMP_ID_ONBOARD_COMPUTER``).
    stream_hz : float
        Rate asked for each telemetry stream, Hz.
    position_source : {"local_position_ned", "odometry"}
        ``LOCAL_POSITION_NED`` + ``ATTITUDE_QUATERNION``, or ``ODOMETRY`` (pose and velocity in one message;
        ``frame_id`` must be ``MAV_FRAME_LOCAL_NED``, velocities in ``MAV_FRAME_LOCAL_NED`` or
        ``MAV_FRAME_BODY_FRD`` as ``child_frame_id`` says).
    key : bytes, optional
        32-byte MAVLink 2 signing key.
    max_messages_per_poll : int
        Bound on the work of one :meth:`MavlinkLink.poll` whatever arrives.
    """

    autopilot: Literal["px4", "ardupilot"] = "px4"
    target_system: int = 1
    target_component: int = 1
    source_system: int = 255
    source_component: int = 191
    stream_hz: float = 100.0
    position_source: Literal["local_position_ned", "odometry"] = "local_position_ned"
    key: bytes | None = None
    max_messages_per_poll: int = 500

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"MavlinkConfig.autopilot must be one of {', '.join(AUTOPILOTS)}, got {self.autopilot!r}")
        for name in ("target_system", "target_component", "source_system", "source_component"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 255:
                raise ValueError(f"MavlinkConfig.{name} must be an integer in [0, 255], got {v!r}")
        object.__setattr__(self, "stream_hz", positive("MavlinkConfig.stream_hz", self.stream_hz))
        if self.position_source not in POSITION_SOURCES:
            raise ValueError(f"MavlinkConfig.position_source must be one of {', '.join(POSITION_SOURCES)}, got "
                             f"{self.position_source!r}")
        if self.key is not None and (not isinstance(self.key, bytes) or len(self.key) != 32):
            raise ValueError(f"MavlinkConfig.key must be 32 bytes, got {type(self.key).__name__} of length "
                             f"{len(self.key) if isinstance(self.key, (bytes, str)) else '?'}")
        if not isinstance(self.max_messages_per_poll, int) or self.max_messages_per_poll < 1:
            raise ValueError(f"MavlinkConfig.max_messages_per_poll must be a positive integer, got "
                             f"{self.max_messages_per_poll!r}")


@dataclass(frozen=True)
class ImuSample:
    """One accepted ``HIGHRES_IMU``: body FRD specific force (m/s²) and rates (rad/s), local receive time (s)."""

    time: float
    specific_force_frd: F
    angular_rate_frd: F


@dataclass
class Telemetry:
    """The newest accepted telemetry; times are the local monotonic receive times in s (None: never).

    ``position_stamp`` is the position's measurement time: the vehicle's ``time_boot_ms`` mapped onto the local
    clock through the smallest receive delay seen so far (:class:`BootClock`), so that a velocity differenced
    from fixes does not see the link's jitter; it is never later than the receive time.
    """

    position_ned: F | None = None
    velocity_ned: F | None = None
    position_time: float | None = None
    position_stamp: float | None = None
    quaternion: F | None = None
    attitude_time: float | None = None
    imu: ImuSample | None = None
    heartbeat_time: float | None = None
    custom_mode: int | None = None
    base_mode: int = 0
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)
    position_seq: int = 0
    params: dict[str, float] = field(default_factory=dict)

    @property
    def armed(self) -> bool:
        """The vehicle's last heartbeat said armed."""
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


class BootClock:
    """The vehicle's boot time (s) → the local monotonic clock: ``local = boot + offset`` with ``offset`` the
    smallest ``receive − boot`` seen (the least-delayed message bounds the true offset from above). A boot time
    that goes back (the vehicle rebooted) starts over.

    Attributes
    ----------
    offset : float or None
        s.
    """

    def __init__(self) -> None:
        self.offset: float | None = None
        self._last_boot = -math.inf

    def local(self, boot_s: float, received: float) -> float:
        """The local time of a message stamped ``boot_s`` (vehicle s) and received at ``received`` (local s)."""
        if boot_s < self._last_boot - 1.0:
            self.offset = None
        self._last_boot = boot_s
        d = received - boot_s
        if self.offset is None or d < self.offset:
            self.offset = d
        return boot_s + self.offset


_IMU_MAX_ACCEL = 160.0  # m/s², ±16 g: beyond it a sample is not believed
_IMU_MAX_RATE = 35.0  # rad/s, ±2000 °/s
_MAX_POSITION = 1e5  # m


class MavlinkLink:
    """The companion's MAVLink link to one autopilot.

    Parameters
    ----------
    url : str
        As pymavlink's ``mavlink_connection`` takes it: ``udpout:127.0.0.1:14540``, ``udpin:0.0.0.0:14550``,
        ``tcp:HOST:PORT``, a serial device (``/dev/ttyACM0,921600``).
    config : MavlinkConfig, optional
    clock : callable, optional
        Monotonic seconds (default ``time.monotonic``).

    Attributes
    ----------
    telemetry : Telemetry
    rejected : Counter
        Refused input by reason (``bad_data``, ``sysid``, ``nonfinite``, ``implausible``, ``zero_quaternion``,
        ``error``).
    sent : Counter
        Messages sent by kind (``setpoint``, ``heartbeat``, ``command``).
    refused_setpoints : int
        Setpoints not sent (non-finite or zero quaternion, non-finite thrust).
    clamped_thrust : int
        Setpoints whose thrust was clamped into [0, 1].
    """

    def __init__(self, url: str, config: MavlinkConfig | None = None, clock: Any = None) -> None:
        self.config = cfg = config if config is not None else MavlinkConfig()
        if not isinstance(url, str) or not url:
            raise ValueError(f"link URL must be a non-empty string, got {url!r}")
        self.url = url
        self.clock = clock if clock is not None else time.monotonic
        mu = mavutil()
        try:
            self.conn = mu.mavlink_connection(url, source_system=cfg.source_system,
                                              source_component=cfg.source_component, dialect="common",
                                              autoreconnect=True)
        except Exception as exc:  # a bad device or a port in use: one line
            raise ValueError(f"link {url!r}: {exc}") from None
        self.mav = self.conn.mav
        self.mav.robust_parsing = True
        if cfg.key is not None:
            self.conn.setup_signing(cfg.key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
        self.telemetry = Telemetry()
        self.rejected: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self.refused_setpoints = 0
        self.clamped_thrust = 0
        self.boot_clock = BootClock()
        self._t0 = self.clock()

    # ------------------------------------------------------------------ sending
    def _boot_ms(self) -> int:
        return int((self.clock() - self._t0) * 1000.0) & 0xFFFFFFFF

    def send_heartbeat(self) -> None:
        """One ``HEARTBEAT`` as an onboard controller."""
        self.mav.heartbeat_send(18, 8, 0, 0, 4)  # MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, ACTIVE
        self.sent["heartbeat"] += 1

    def command(self, command: int, *params: float) -> None:
        """One ``COMMAND_LONG`` to the autopilot (up to 7 params, the rest 0)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.config.target_system, self.config.target_component, int(command), 0, *p)
        self.sent["command"] += 1

    def request_streams(self, hz: float | None = None) -> None:
        """Ask for ATTITUDE_QUATERNION, LOCAL_POSITION_NED (or ODOMETRY) and HIGHRES_IMU at ``hz`` (default
        ``stream_hz``)."""
        rate = positive("stream rate", self.config.stream_hz if hz is None else hz)
        interval_us = 1e6 / rate
        ids = (MSG_ODOMETRY, MSG_HIGHRES_IMU) if self.config.position_source == "odometry" else (
            MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED, MSG_HIGHRES_IMU)
        for msg_id in ids:
            self.command(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    def request_control_mode(self) -> None:
        """Ask for the mode that takes attitude setpoints: PX4 OFFBOARD, ArduPilot GUIDED_NOGPS."""
        if self.config.autopilot == "px4":
            self.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD, 0)
        else:
            self.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_GUIDED_NOGPS)

    def request_hold_mode(self) -> None:
        """Hand the vehicle back at the end of a flight: PX4 Hold (AUTO.LOITER), ArduPilot LOITER."""
        if self.config.autopilot == "px4":
            self.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)
        else:
            self.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_LOITER)

    def arm(self) -> None:
        """``MAV_CMD_COMPONENT_ARM_DISARM`` param1 = 1 (call it only on the user's explicit request)."""
        self.command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def request_param(self, name: str) -> None:
        """``PARAM_REQUEST_READ`` of one parameter by name (the answer lands in ``telemetry.params``)."""
        if not isinstance(name, str) or not 0 < len(name) <= 16:
            raise ValueError(f"parameter name must be 1-16 characters, got {name!r}")
        self.mav.param_request_read_send(self.config.target_system, self.config.target_component, name.encode(), -1)
        self.sent["command"] += 1

    def land(self) -> None:
        """``MAV_CMD_NAV_LAND`` (land where the vehicle is)."""
        self.command(MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan)

    def send_attitude(self, q: Any, thrust: float, command: Any = None) -> bool:
        """One ``SET_ATTITUDE_TARGET`` (quaternion NED → FRD ``(w, x, y, z)``, normalised thrust; ``command``, the
        Eq. (1) command it came from, is for links that take angles and is not used here).

        Returns ``False`` and sends nothing for a non-finite or zero quaternion or a non-finite thrust
        (counted in ``refused_setpoints``); a thrust outside [0, 1] is clamped (counted in ``clamped_thrust``).
        """
        try:
            qa = np.asarray(q, dtype=float).reshape(4)
            n = float(np.linalg.norm(qa))
            th = float(thrust)
        except (TypeError, ValueError):
            self.refused_setpoints += 1
            return False
        if not (np.all(np.isfinite(qa)) and math.isfinite(th)) or not n > 0.5:
            self.refused_setpoints += 1
            return False
        qa = qa / n
        if not 0.0 <= th <= 1.0:
            self.clamped_thrust += 1
            th = min(max(th, 0.0), 1.0)
        self.mav.set_attitude_target_send(self._boot_ms(), self.config.target_system, self.config.target_component,
                                          TYPE_MASK_ATTITUDE_THRUST, [float(x) for x in qa], 0.0, 0.0, 0.0, th)
        self.sent["setpoint"] += 1
        return True

    # ------------------------------------------------------------------ receiving
    def in_control_mode(self) -> bool:
        """The vehicle's last heartbeat reports the attitude-setpoint mode (OFFBOARD / GUIDED_NOGPS)."""
        cm = self.telemetry.custom_mode
        if cm is None:
            return False
        if self.config.autopilot == "px4":
            return px4_main_mode(cm) == PX4_MAIN_OFFBOARD
        return cm == ARDUPILOT_GUIDED_NOGPS

    def poll(self) -> int:
        """Read what has arrived (at most ``max_messages_per_poll``); returns the number accepted."""
        accepted = 0
        for _ in range(self.config.max_messages_per_poll):
            try:
                msg = self.conn.recv_msg()
            except Exception:  # a malformed packet pymavlink could not even frame: counted, never raised
                self.rejected["error"] += 1
                continue
            if msg is None:
                break
            try:
                accepted += self._accept(msg, self.clock())
            except Exception:
                self.rejected["error"] += 1
        return accepted

    def _unit_quaternion(self, q: Any) -> F | None:
        """``q`` (4,) normalised, or None (counted in ``rejected``) when non-finite or of a norm outside
        (0.5, 1.5): an attitude no autopilot sends."""
        q = np.asarray(q, dtype=float)
        if not np.all(np.isfinite(q)):
            self.rejected["nonfinite"] += 1
            return None
        n = float(np.linalg.norm(q))
        if not 0.5 < n < 1.5:
            self.rejected["zero_quaternion"] += 1
            return None
        return q / n

    def _accept(self, msg: Any, now: float) -> int:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.rejected["bad_data"] += 1
            return 0
        if msg.get_srcSystem() != self.config.target_system:
            self.rejected["sysid"] += 1
            return 0
        tm = self.telemetry
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() != self.config.target_component:
                return 0  # another component of the vehicle (a camera, a gimbal): not the autopilot's mode
            tm.heartbeat_time = now
            tm.custom_mode = int(msg.custom_mode)
            tm.base_mode = int(msg.base_mode)
        elif kind == "ATTITUDE_QUATERNION":
            q = self._unit_quaternion([msg.q1, msg.q2, msg.q3, msg.q4])
            if q is None:
                return 0
            tm.quaternion = q
            tm.attitude_time = now
        elif kind == "LOCAL_POSITION_NED":
            v = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz], dtype=float)
            if not np.all(np.isfinite(v)):
                self.rejected["nonfinite"] += 1
                return 0
            if np.any(np.abs(v) > _MAX_POSITION):
                self.rejected["implausible"] += 1
                return 0
            tm.position_ned, tm.velocity_ned = v[:3], v[3:]
            tm.position_time = now
            tm.position_stamp = self.boot_clock.local(int(msg.time_boot_ms) * 1e-3, now)
            tm.position_seq += 1
        elif kind == "ODOMETRY":
            if int(msg.frame_id) != MAV_FRAME_LOCAL_NED or int(msg.child_frame_id) not in (MAV_FRAME_LOCAL_NED,
                                                                                         MAV_FRAME_BODY_FRD):
                self.rejected["frame"] += 1
                return 0
            v = np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz], dtype=float)
            if not np.all(np.isfinite(v)):
                self.rejected["nonfinite"] += 1
                return 0
            q = self._unit_quaternion(msg.q)
            if q is None:
                return 0
            if np.any(np.abs(v) > _MAX_POSITION):
                self.rejected["implausible"] += 1
                return 0
            vel = v[3:]
            if int(msg.child_frame_id) == MAV_FRAME_BODY_FRD:  # body FRD velocity → NED with the pose's attitude
                vel = matrix_from_quaternion(q) @ vel
            tm.position_ned, tm.velocity_ned, tm.quaternion = v[:3], vel, q
            tm.position_time = tm.attitude_time = now
            tm.position_stamp = self.boot_clock.local(int(msg.time_usec) * 1e-6, now)
            tm.position_seq += 1
        elif kind == "HIGHRES_IMU":
            a = np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
            w = np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(w))):
                self.rejected["nonfinite"] += 1
                return 0
            if np.any(np.abs(a) > _IMU_MAX_ACCEL) or np.any(np.abs(w) > _IMU_MAX_RATE):
                self.rejected["implausible"] += 1
                return 0
            tm.imu = ImuSample(now, a, w)
        elif kind == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            value = float(msg.param_value)
            if not math.isfinite(value):
                self.rejected["nonfinite"] += 1
                return 0
            tm.params[name.rstrip("\x00")] = value
        elif kind == "COMMAND_ACK":
            tm.acks[int(msg.command)] = (int(msg.result), now)
        else:
            return 0
        return 1

    def ack(self, command: int, since: float) -> int | None:
        """The result of the newest ``COMMAND_ACK`` for ``command`` received after ``since`` (s), or None."""
        got = self.telemetry.acks.get(int(command))
        if got is None or got[1] < finite_scalar("since", since):
            return None
        return got[0]

    def close(self) -> None:
        """Close the connection."""
        try:
            self.conn.close()
        except Exception:  # pragma: no cover - closing a socket twice
            pass
