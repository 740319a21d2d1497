"""The Crazyflie bridge over cflib: the controller's attitude command as ``commander.send_setpoint``.

cflib's ``Commander.send_setpoint(roll, pitch, yawrate, thrust)`` (cflib ``crazyflie/commander.py``) takes
degrees, degrees, degrees per second and an integer thrust command 0..65535, and packs
``struct.pack('<fffH', roll, -pitch, yawrate, thrust)`` on CRTP port 3 (COMMANDER; Bitcraze "CRTP — Commander"
port documentation). The signs, against fovmpc's Eq. (1) (Z-Y-X Euler angles, FLU body, z up):

- roll: the same (positive: right side down, the vehicle accelerates towards −y);
- pitch: the same (cflib's positive pitch is nose down, forward: cflib negates it and the firmware's legacy
  pitch is positive nose up, the two flips cancel), so positive θ accelerates towards +x in both;
- yaw rate: opposite. The firmware inverts the legacy rate input (``crtp_commander_rpyt.c``:
  ``setpoint->attitudeRate.yaw = -values->yaw``, "legacy rate input is inverted"), so cflib's positive yaw rate
  turns clockwise seen from above; fovmpc's ψ̇ is counter-clockwise: ``yawrate° = −degrees(ψ̇)``.

Thrust: a calibrated map (:class:`CrazyflieThrust`) from the body-z thrust acceleration ``a_b`` to the command:
per motor force ``F = a_b · m / 4``, and the command solves the motor's identified force curve
``F(c) = k2 c² + k1 c + k0`` (N per motor against the command; default: the Crazyflie 2.0 identification of
J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter", ETH Zürich 2015). A wrong mass or
curve is corrected online as for the autopilots: the map goes through the *force fraction* ``n = F / F(65535)``,
which is linear in thrust, so :class:`~fovmpc.bridges.frames.HoverThrustEstimator` estimates the hover fraction.

The Crazyflie's own safety, which the bridge respects:

- the thrust is locked after connecting until one setpoint with thrust 0 is sent (:meth:`CrazyflieBridge.unlock`);
- the commander's watchdog: without setpoints for 1 s the attitude is levelled, for 2 s the motors stop
  (cflib / firmware "commander" documentation; the exact constants, ``COMMANDER_WDT_TIMEOUT_STABILIZE`` and
  ``COMMANDER_WDT_TIMEOUT_SHUTDOWN``, vary between firmware versions — check yours). The bridge therefore sends
  at the control rate, never gaps of more than a few periods.

Our failsafe ladder on the Crazyflie: brake = level at the estimated hover thrust (:meth:`CrazyflieBridge.brake`),
land = a descent at a fixed sink rate on the vehicle's vertical velocity (:meth:`CrazyflieBridge.descend`), then
zero thrust and ``send_notify_setpoint_stop`` (:meth:`CrazyflieBridge.stop`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..checks import finite_scalar, positive
from ..lazy import optional_import
from ..vehicle.attitude import rotation_zyx
from ..vehicle.base import GRAVITY, AttitudeCommand
from .frames import ENU_NED, FLU_FRD, HoverThrustEstimator, quaternion_from_matrix
from .mavlink import ImuSample, Telemetry

__all__ = ["CRAZYFLIE_2_0_CURVE", "CrazyflieBridge", "CrazyflieLink", "CrazyflieThrust", "LOG_ATTITUDE_ACC", "LOG_GYRO",
           "THRUST_COMMAND_MAX", "cflib_modules"]

#: The largest thrust command cflib accepts.
THRUST_COMMAND_MAX = 65535
#: Force per motor (N) against the thrust command: ``(k2, k1, k0)``, Crazyflie 2.0 (Förster 2015).
CRAZYFLIE_2_0_CURVE: tuple[float, float, float] = (2.130295e-11, 1.032633e-6, 5.484560e-4)


@dataclass(frozen=True)
class CrazyflieThrust:
    """Body-z thrust acceleration ↔ the Crazyflie's thrust command, through the identified motor curve.

    Parameters
    ----------
    mass_kg : float
        Take-off mass, kg (Crazyflie 2.x with battery: about 0.027-0.032).
    curve : tuple (k2, k1, k0)
        Force per motor in N at command ``c``: ``k2 c² + k1 c + k0``, increasing on [0, 65535].
    motors : int
    g : float
        m/s².
    """

    mass_kg: float = 0.027
    curve: tuple[float, float, float] = CRAZYFLIE_2_0_CURVE
    motors: int = 4
    g: float = GRAVITY

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", positive("CrazyflieThrust.mass_kg", self.mass_kg))
        object.__setattr__(self, "g", positive("CrazyflieThrust.g", self.g))
        k2, k1, k0 = (finite_scalar(f"CrazyflieThrust.curve[{i}]", v) for i, v in enumerate(self.curve))
        if k2 < 0 or k1 < 0 or (k2 == 0 and k1 == 0):
            raise ValueError(f"CrazyflieThrust.curve must increase with the command (k2, k1 ≥ 0, not both 0), got "
                             f"{self.curve!r}")
        object.__setattr__(self, "curve", (k2, k1, k0))
        if not isinstance(self.motors, int) or self.motors < 1:
            raise ValueError(f"CrazyflieThrust.motors must be a positive integer, got {self.motors!r}")
        if not self.force(THRUST_COMMAND_MAX) * self.motors > self.mass_kg * self.g:
            raise ValueError(f"CrazyflieThrust: full thrust ({self.force(THRUST_COMMAND_MAX) * self.motors:.3f} N) "
                             f"cannot lift mass_kg={self.mass_kg!r}")

    def force(self, command: float) -> float:
        """Force per motor in N at ``command`` (0..65535, real-valued)."""
        k2, k1, k0 = self.curve
        c = finite_scalar("command", command)
        return (k2 * c + k1) * c + k0

    @property
    def force_max(self) -> float:
        """Force per motor at full command, N."""
        return self.force(THRUST_COMMAND_MAX)

    @property
    def hover_fraction(self) -> float:
        """The hover force as a fraction of full force (the configured ``n_hover`` of the linear map)."""
        return self.mass_kg * self.g / (self.motors * self.force_max)

    def command_of_fraction(self, fraction: float) -> float:
        """The (real-valued) command that gives the force fraction ``fraction`` of full force, clamped to
        [0, 65535] (a fraction below the curve's zero-command force gives 0)."""
        n = finite_scalar("fraction", fraction)
        f = min(max(n, 0.0), 1.0) * self.force_max
        k2, k1, k0 = self.curve
        if f <= k0:
            return 0.0
        if k2 == 0.0:
            c = (f - k0) / k1
        else:  # the root of k2 c² + k1 c + (k0 − f) = 0 that is ≥ 0, in the cancellation-free form
            c = 2.0 * (f - k0) / (k1 + math.sqrt(k1 * k1 + 4.0 * k2 * (f - k0)))
        return min(max(c, 0.0), float(THRUST_COMMAND_MAX))

    def fraction_of_command(self, command: float) -> float:
        """The force fraction of ``command``."""
        return self.force(command) / self.force_max

    def command(self, thrust_acc: float, hover_fraction: float | None = None) -> int:
        """The integer thrust command for the body-z acceleration ``thrust_acc`` (m/s²), with the hover fraction
        ``hover_fraction`` (default: the calibrated one; pass the online estimate)."""
        h = self.hover_fraction if hover_fraction is None else positive("hover_fraction", hover_fraction)
        n = h * finite_scalar("thrust_acc", thrust_acc) / self.g
        return int(round(self.command_of_fraction(n)))


class CrazyflieBridge:
    """Attitude commands to a connected cflib ``Crazyflie`` (anything with a cflib ``commander``).

    Parameters
    ----------
    crazyflie : cflib.crazyflie.Crazyflie
        Connected (or, in tests, built on a link object).
    thrust : CrazyflieThrust, optional
    estimator : HoverThrustEstimator, optional
        Online hover fraction (default: one starting at the calibrated fraction).
    max_tilt_deg : float
        Roll and pitch are clipped to ±this, degrees.

    Attributes
    ----------
    sent : int
        Setpoints sent.
    refused : int
        Commands not sent (non-finite).
    """

    def __init__(self, crazyflie: Any, thrust: CrazyflieThrust | None = None,
                 estimator: HoverThrustEstimator | None = None, max_tilt_deg: float = 30.0) -> None:
        self.cf = crazyflie
        self.thrust = thrust if thrust is not None else CrazyflieThrust()
        self.hover = estimator if estimator is not None else HoverThrustEstimator(
            min(max(self.thrust.hover_fraction, 0.1), 0.9), g=self.thrust.g)
        self.max_tilt_deg = positive("CrazyflieBridge.max_tilt_deg", max_tilt_deg)
        self.unlocked = False
        self.sent = 0
        self.refused = 0
        self.last_command = 0

    def unlock(self) -> None:
        """The zero-thrust setpoint that unlocks the thrust after connecting."""
        self.cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        self.unlocked = True
        self.sent += 1
        self.last_command = 0

    def send(self, command: AttitudeCommand) -> bool:
        """Send ``command`` (Eq. (1)'s roll, pitch, yaw rate, thrust acceleration); ``False`` if refused
        (non-finite) or still locked (:meth:`unlock` first)."""
        vals = (command.roll, command.pitch, command.yaw_rate, command.thrust_acc)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) or not self.unlocked:
            self.refused += 1
            return False
        lim = self.max_tilt_deg
        roll = min(max(math.degrees(command.roll), -lim), lim)
        pitch = min(max(math.degrees(command.pitch), -lim), lim)
        yawrate = -math.degrees(command.yaw_rate)  # cflib's positive yaw rate is clockwise
        c = self.thrust.command(command.thrust_acc, self.hover.hover_thrust)
        self.cf.commander.send_setpoint(roll, pitch, yawrate, c)
        self.sent += 1
        self.last_command = c
        return True

    def send_fraction(self, command: AttitudeCommand, fraction: float) -> bool:
        """Send ``command``'s roll, pitch and yaw rate with the thrust of the force fraction ``fraction`` (what
        :class:`~fovmpc.bridges.frames.ThrustMap` gives ``fovmpc fly`` from its own hover estimate); ``False`` if
        refused (non-finite) or still locked."""
        vals = (command.roll, command.pitch, command.yaw_rate, fraction)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) or not self.unlocked:
            self.refused += 1
            return False
        lim = self.max_tilt_deg
        roll = min(max(math.degrees(command.roll), -lim), lim)
        pitch = min(max(math.degrees(command.pitch), -lim), lim)
        c = int(round(self.thrust.command_of_fraction(fraction)))
        self.cf.commander.send_setpoint(roll, pitch, -math.degrees(command.yaw_rate), c)
        self.sent += 1
        self.last_command = c
        return True

    def brake(self) -> bool:
        """Level attitude at the estimated hover thrust (the ladder's brake stage)."""
        return self.send(AttitudeCommand(0.0, 0.0, 0.0, self.thrust.g))

    def descend(self, vertical_velocity: float, sink_rate: float = 0.3, gain: float = 2.0) -> bool:
        """Level, thrust for a sink at ``sink_rate`` m/s on the measured vertical velocity (m/s, up)."""
        vz = finite_scalar("vertical_velocity", vertical_velocity)
        a = self.thrust.g + gain * (-positive("sink_rate", sink_rate) - vz)
        return self.send(AttitudeCommand(0.0, 0.0, 0.0, max(a, 0.0)))

    def observe(self, specific_force_z: float, dt: float) -> bool:
        """Fold an IMU sample (FLU body-z specific force, m/s²) into the hover estimate, with the force fraction
        of the command in effect."""
        return self.hover.update(self.thrust.fraction_of_command(self.last_command), specific_force_z, dt)

    def stop(self) -> None:
        """Zero thrust, then hand the setpoint priority back (``send_notify_setpoint_stop``)."""
        self.cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        self.cf.commander.send_notify_setpoint_stop()
        self.sent += 1
        self.last_command = 0


def cflib_modules() -> tuple[Any, Any, Any]:
    """cflib's ``Crazyflie``, ``SyncCrazyflie`` and ``LogConfig`` classes (imported on first use: an optional
    extra)."""
    cf = optional_import("cflib.crazyflie", "crazyflie", "the Crazyflie bridge")
    sync = optional_import("cflib.crazyflie.syncCrazyflie", "crazyflie", "the Crazyflie bridge")
    log = optional_import("cflib.crazyflie.log", "crazyflie", "the Crazyflie bridge")
    return cf.Crazyflie, sync.SyncCrazyflie, log.LogConfig


#: cflib log blocks of :class:`CrazyflieLink`: attitude and accelerometer in one (6 floats, 24 of the 26 bytes
#: a log packet carries), the gyro in another.
LOG_ATTITUDE_ACC = ("stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw", "acc.x", "acc.y", "acc.z")
LOG_GYRO = ("gyro.x", "gyro.y", "gyro.z")
_MAX_ACC_G = 16.0
_MAX_GYRO_DEG_S = 2000.0


class CrazyflieLink:
    """A Crazyflie as ``fovmpc fly``'s vehicle link (the interface of :class:`~fovmpc.bridges.mavlink.MavlinkLink`
    that :class:`~fovmpc.bridges.fly.FlightSession` uses).

    - Position: the Crazyflie reports none over the radio; the fixes come from LCM (``FOVMPC_POSITION``,
      :class:`~fovmpc.bridges.robot.PositionSource`: the robot's camera node or a motion-capture bridge), the
      velocity is differenced from consecutive fixes (their ``utime``) and low-passed.
    - Attitude and IMU: cflib's log subsystem (``LogConfig``): ``stabilizer.roll/pitch/yaw`` (degrees; the
      firmware logs the legacy pitch, nose up positive, so ``θ = −pitch``), ``acc.x/y/z`` (g, body FLU) and
      ``gyro.x/y/z`` (°/s), at the control rate (cflib takes periods in 10 ms steps, at least 10 ms). The
      Crazyflie's yaw is taken to be in the position source's world frame (ENU of the local frame): true when
      the motion capture's pose is fed to the Crazyflie's estimator (``extpos``/``extpose``); check it.
    - "Arming": the thrust lock. :meth:`arm` sends the zero-thrust setpoint that unlocks it (only with
      ``fovmpc fly --arm``); before it every setpoint is held back.
    - The control "mode" is ours alone (:meth:`request_control_mode` takes it at once): the Crazyflie has no mode
      to refuse; the first setpoint takes priority over its high-level commander.
    - Land (our ladder's last stage): a level descent at ``sink_rate`` m/s on the differenced vertical velocity
      (open loop at 90 % of the estimated hover thrust when the fixes are gone) for at most ``land_time_s``,
      then zero thrust and ``send_notify_setpoint_stop``; sent from :meth:`poll` each tick.
    - Hand-back at the end (:meth:`request_hold_mode`): ``send_notify_setpoint_stop``, so the high-level
      commander takes over (it holds a hover only with the Crazyflie's own position estimate); without it the
      commander watchdog levels after ~1 s and stops the motors after ~2 s.

    Parameters
    ----------
    crazyflie : cflib.crazyflie.Crazyflie
        Connected: its log TOC downloaded (``SyncCrazyflie`` does it on a real radio link).
    positions : PositionSource
    frame : callable
        The camera's current :class:`~fovmpc.bridges.frames.LocalFrame` (for camera-frame fixes).
    url : str
        The cflib URI, for messages.
    thrust : CrazyflieThrust, optional
    clock : callable, optional
        Monotonic seconds (the fixes' ``utime`` are this clock in µs).
    """

    def __init__(self, crazyflie: Any, positions: Any, frame: Any, url: str = "radio://",
                 thrust: CrazyflieThrust | None = None, clock: Any = None, max_tilt_deg: float = 30.0,
                 sink_rate: float = 0.3, land_time_s: float = 10.0) -> None:
        self.cf = crazyflie
        self.positions = positions
        self.frame = frame
        self.url = url
        self.clock = clock if clock is not None else time.monotonic
        self.bridge = CrazyflieBridge(crazyflie, thrust, max_tilt_deg=max_tilt_deg)
        self.config = _CrazyflieConfig()
        self.telemetry = Telemetry(heartbeat_time=self.clock(), custom_mode=0)
        self.rejected: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self.refused_setpoints = 0
        self.clamped_thrust = 0
        self.sink_rate = positive("CrazyflieLink.sink_rate", sink_rate)
        self.land_time_s = positive("CrazyflieLink.land_time_s", land_time_s)
        self._lock = threading.Lock()
        self._att: tuple[float, tuple[float, ...]] | None = None
        self._gyro: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._in_mode = False
        self._landing_since: float | None = None
        self._landed = False
        self._blocks: list[Any] = []
        self._seq = -1
        self._last_fix: tuple[float, Any] | None = None
        self._vel: Any = None
        self._last_imu_t: float | None = None

    # ------------------------------------------------------------------ telemetry
    def request_streams(self, hz: float | None = None) -> None:
        """Start the two log blocks at ``hz`` (default 100 Hz; the period rounded to cflib's 10 ms steps)."""
        if self._blocks:
            return
        LogConfig = cflib_modules()[2]
        period_ms = max(10, int(round(1000.0 / positive("stream rate", 100.0 if hz is None else hz) / 10.0)) * 10)
        for name, names in (("fovmpc_att_acc", LOG_ATTITUDE_ACC), ("fovmpc_gyro", LOG_GYRO)):
            lc = LogConfig(name=name, period_in_ms=period_ms)
            for var in names:
                lc.add_variable(var, "float")
            self.cf.log.add_config(lc)
            lc.data_received_cb.add_callback(self._on_log)
            lc.start()
            self._blocks.append(lc)

    def _on_log(self, timestamp: int, data: dict[str, float], logconf: Any) -> None:
        """cflib's callback (its receive thread): one log packet, checked here, taken over in :meth:`poll`."""
        try:
            if logconf.name == "fovmpc_gyro":
                g = tuple(float(data[k]) for k in LOG_GYRO)
                if not all(math.isfinite(v) and abs(v) <= _MAX_GYRO_DEG_S for v in g):
                    self.rejected["implausible"] += 1
                    return
                with self._lock:
                    self._gyro = g
                return
            v = tuple(float(data[k]) for k in LOG_ATTITUDE_ACC)
        except (KeyError, TypeError, ValueError):
            self.rejected["error"] += 1
            return
        if not all(math.isfinite(x) for x in v):
            self.rejected["nonfinite"] += 1
            return
        if any(abs(x) > _MAX_ACC_G for x in v[3:]) or any(abs(x) > 360.0 for x in v[:3]):
            self.rejected["implausible"] += 1
            return
        with self._lock:
            self._att = (self.clock(), v)

    def poll(self) -> int:
        """Take over the newest log data and position fix (and, while landing, send the descent)."""
        tm = self.telemetry
        accepted = 0
        with self._lock:
            att, gyro = self._att, self._gyro
            self._att = None
        if att is not None:
            t, (r, p, y, ax, ay, az) = att
            R = rotation_zyx(math.radians(r), -math.radians(p), math.radians(y))  # legacy pitch: nose up
            tm.quaternion = quaternion_from_matrix(ENU_NED @ R @ FLU_FRD)
            tm.attitude_time = t
            f_flu = np.array([ax, ay, az]) * GRAVITY
            w_flu = np.radians(np.array(gyro))
            if self._last_imu_t is not None:  # the link's own hover estimate, for the descent
                self.bridge.observe(float(f_flu[2]), t - self._last_imu_t)
            self._last_imu_t = t
            tm.imu = ImuSample(t, FLU_FRD @ f_flu + 0.0, FLU_FRD @ w_flu + 0.0)
            accepted += 1
        self.positions.poll()
        src = self.positions
        if src.seq != self._seq and src.latest is not None:
            self._seq = src.seq
            p_ned = src.position_ned(self.frame())
            stamp = src.latest.utime * 1e-6
            if self._last_fix is not None and stamp > self._last_fix[0]:
                v = (p_ned - self._last_fix[1]) / (stamp - self._last_fix[0])
                self._vel = v if self._vel is None else 0.5 * self._vel + 0.5 * v
            self._last_fix = (stamp, p_ned)
            tm.position_ned = p_ned
            tm.velocity_ned = self._vel if self._vel is not None else np.zeros(3)
            tm.position_time = src.received
            tm.position_stamp = stamp
            tm.position_seq += 1
            accepted += 1
        if self._landing_since is not None and not self._landed:
            self._land_tick()
        return accepted

    # ------------------------------------------------------------------ commands
    def send_heartbeat(self) -> None:
        """Nothing: the radio link has no heartbeat (cflib's link watchdog and the setpoint stream are its signs
        of life)."""

    def request_control_mode(self) -> None:
        """Take control: the Crazyflie has no mode to refuse."""
        self._in_mode = True
        self.telemetry.custom_mode = 1

    def in_control_mode(self) -> bool:
        """True from :meth:`request_control_mode` until a land."""
        return self._in_mode

    def arm(self) -> None:
        """The zero-thrust setpoint that unlocks the thrust (only on the user's ``--arm``)."""
        self.bridge.unlock()
        self.sent["setpoint"] += 1
        self.telemetry.base_mode |= 128

    def ack(self, command: int, since: float) -> int | None:
        """No command acknowledgements on this link."""
        return None

    def send_attitude(self, q: Any, thrust: float, command: AttitudeCommand | None = None) -> bool:
        """``commander.send_setpoint`` of ``command``'s roll, pitch, yaw rate with the thrust of the force fraction
        ``thrust`` (clamped to [0, 1], counted); ``q`` is not used (the Crazyflie takes angles). Held back
        (``False``, not counted as refused) while the thrust is locked."""
        if not self.bridge.unlocked or self._landing_since is not None:
            return False
        if command is None or not math.isfinite(thrust):
            self.refused_setpoints += 1
            return False
        if not 0.0 <= thrust <= 1.0:
            self.clamped_thrust += 1
            thrust = min(max(thrust, 0.0), 1.0)
        if not self.bridge.send_fraction(command, thrust):
            self.refused_setpoints += 1
            return False
        self.sent["setpoint"] += 1
        return True

    def land(self) -> None:
        """Start the descent (module docstring); :meth:`poll` sends it each tick."""
        if self._landing_since is None:
            self._landing_since = self.clock()
            self._in_mode = False
            self.telemetry.custom_mode = 2
            self.sent["command"] += 1

    def _land_tick(self) -> None:
        now = self.clock()
        tm = self.telemetry
        fresh = tm.position_time is not None and now - tm.position_time < 0.2 and tm.velocity_ned is not None
        if now - self._landing_since > self.land_time_s:
            self.bridge.stop()
            self._landed = True
            return
        if not self.bridge.unlocked:
            self._landed = True
            return
        hover = self.bridge.hover.hover_thrust
        if fresh:
            vz_up = -float(tm.velocity_ned[2])  # type: ignore[index]
            a = GRAVITY + 2.0 * (-self.sink_rate - vz_up)
        else:
            a = 0.9 * GRAVITY
        self.bridge.send_fraction(AttitudeCommand(0.0, 0.0, 0.0, 0.0), hover * max(a, 0.0) / GRAVITY)
        self.sent["setpoint"] += 1

    def request_hold_mode(self) -> None:
        """Hand back: ``send_notify_setpoint_stop`` (the high-level commander takes over)."""
        self.cf.commander.send_notify_setpoint_stop()
        self.sent["command"] += 1

    def request_param(self, name: str) -> None:  # pragma: no cover - ArduPilot only
        raise NotImplementedError("the Crazyflie link reads no parameters")

    @property
    def landed(self) -> bool:
        """The descent ended with zero thrust and the setpoint stop."""
        return self._landed

    def close(self) -> None:
        """Stop the log blocks (the caller closes the cflib link)."""
        for lc in self._blocks:
            try:
                lc.stop()
            except Exception:  # pragma: no cover - a link already gone
                pass


@dataclass(frozen=True)
class _CrazyflieConfig:
    """What :class:`~fovmpc.bridges.fly.FlightSession` reads of a link's configuration."""

    autopilot: str = "crazyflie"
    target_system: int = 0
