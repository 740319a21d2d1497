"""A vehicle to fly against: a scenario's world (linear or RotorPy) behind a MAVLink endpoint that behaves as
the documented autopilot does (``fovmpc node sim --mavlink URL --autopilot px4|ardupilot``).

No PX4 or ArduPilot SITL installs from the package registries, so this is the stand-in that lets ``fovmpc fly``
run end to end over real MAVLink bytes. The rules it implements, each from the document it cites
(``docs/autopilots.md`` lists them with the parameters):

PX4 (PX4 User Guide, "Offboard Mode"; PX4-Autopilot ``px4_custom_mode.h``):

- ``HEARTBEAT`` at 1 Hz, ``MAV_AUTOPILOT_PX4``, ``custom_mode`` = main mode in bits 16–23, sub mode in 24–31
  (POSCTL 3; OFFBOARD 6; AUTO 4 with LOITER 3 (Hold) or LAND 6);
- streams only what was asked with ``MAV_CMD_SET_MESSAGE_INTERVAL``, at the interval asked (``ATTITUDE_QUATERNION``,
  ``LOCAL_POSITION_NED``, ``HIGHRES_IMU``, ``ODOMETRY`` with a LOCAL_NED pose and a BODY_FRD velocity);
- OFFBOARD is accepted only when valid setpoints have streamed at > 2 Hz (no gap over 0.5 s) for at least 1 s
  ("PX4 enables offboard control only after receiving the signal for more than a second"); otherwise the
  ``MAV_CMD_DO_SET_MODE`` is answered ``MAV_RESULT_TEMPORARILY_REJECTED`` and the mode stays;
- a ``SET_ATTITUDE_TARGET`` with a zero or non-finite quaternion or thrust, or for another system, is ignored
  and is no proof of life;
- in OFFBOARD, no valid setpoint for ``COM_OF_LOSS_T`` (default 1 s) → the offboard-loss failsafe
  (``COM_OBL_RC_ACT`` default: Position mode, a position hold here);
- ``MAV_CMD_NAV_LAND`` → AUTO.LAND, sinking at ``MPC_LAND_SPEED`` (0.7 m/s); on the ground it disarms.

ArduPilot Copter (ArduPilot "Copter Commands in Guided Mode"; parameters ``GUID_OPTIONS``, ``GUID_TIMEOUT``):

- ``HEARTBEAT`` with ``MAV_AUTOPILOT_ARDUPILOTMEGA``, ``custom_mode`` = the Copter mode number (LOITER 5,
  LAND 9, GUIDED_NOGPS 20);
- GUIDED_NOGPS takes ``SET_ATTITUDE_TARGET``; ``thrust`` is a normalised thrust only with ``GUID_OPTIONS``
  bit 3 (value 8), otherwise a climb-rate demand (0.5: hold altitude, 0/1: full descent/climb rate);
- no attitude target for ``GUID_TIMEOUT`` (default 3 s): level attitude and zero climb rate (a level hover).

Both answer ``PARAM_REQUEST_READ`` for their parameters (PX4: ``COM_OF_LOSS_T``, ``MPC_THR_HOVER``; ArduPilot:
``GUID_OPTIONS``, ``GUID_TIMEOUT``, ``MOT_THST_HOVER``). Both: arming is refused while the vehicle is landed in a
mode that needs a setpoint stream and none arrives;
``MAV_CMD_COMPONENT_ARM_DISARM`` on an armed vehicle is accepted. The vehicle starts armed and hovering at the
scenario's initial state in its hold mode (POSCTL / LOITER): the usual hand-over, a pilot took off and a
companion takes over. Scenario time (pushes, ``cuts``) starts when the vehicle first enters the control mode.

The plant is stepped by the wall time that actually elapsed (exactly for the linear plant, in RotorPy's
physics sub-steps for RotorPy), so a starved process takes longer steps instead of falling behind.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..checks import nonneg, positive
from ..runs.scenario import Scenario
from ..vehicle.attitude import AttitudeLimits, acceleration_to_attitude, euler_zyx, wrap_angle
from ..vehicle.base import GRAVITY, AttitudeCommand
from ..world.build import World
from .frames import LocalFrame, flu_frd
from .mavlink import (
    ARDUPILOT_GUIDED_NOGPS,
    ARDUPILOT_LAND,
    ARDUPILOT_LOITER,
    AUTOPILOTS,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MSG_ATTITUDE_QUATERNION,
    MSG_HIGHRES_IMU,
    MSG_LOCAL_POSITION_NED,
    MSG_ODOMETRY,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_LOITER,
    mavutil,
    px4_custom_mode,
)

__all__ = ["MavlinkVehicle", "VehicleParams", "VehicleStats", "parse_cuts"]

_RESULT_ACCEPTED, _RESULT_TEMPORARILY_REJECTED, _RESULT_DENIED, _RESULT_UNSUPPORTED = 0, 1, 2, 3
_STREAM_GAP_S = 0.5  # > 2 Hz: no gap longer than this
_OFFBOARD_PROOF_S = 1.0  # PX4: the signal for more than a second before OFFBOARD
_LAND_SPEED = 0.7  # m/s, PX4 MPC_LAND_SPEED default
_CLIMB_RATE_MAX = 2.5  # m/s, ArduPilot's climb-rate interpretation of thrust (PILOT_SPEED_UP-like)
_TRACE_MAX = 200_000


def parse_cuts(text: str) -> tuple[tuple[float, float], ...]:
    """``"START:DURATION,..."`` (s of scenario time) → telemetry cuts; ``""`` → none."""
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            a, b = part.split(":")
            start, dur = float(a), float(b)
        except ValueError:
            raise ValueError(f"--cut: expected START:DURATION in s, got {part!r}") from None
        out.append((nonneg("--cut start", start), positive("--cut duration", dur)))
    return tuple(out)


@dataclass(frozen=True)
class VehicleParams:
    """The simulated autopilot's parameters.

    Parameters
    ----------
    autopilot : {"px4", "ardupilot"}
    hover_thrust : float
        The vehicle's *true* normalised hover thrust (the controller's configured one may be wrong).
    com_of_loss_t : float
        PX4 ``COM_OF_LOSS_T``, s.
    guid_options : int
        ArduPilot ``GUID_OPTIONS`` (bit 3, value 8: thrust is thrust).
    guid_timeout : float
        ArduPilot ``GUID_TIMEOUT``, s.
    physics_dt : float
        s, the loop's period (streams are sent on this grid).
    cuts : tuple of (start, duration)
        s of scenario time: windows in which the vehicle sends nothing (a downlink cut; it keeps receiving).
    corrupt : tuple of (start, duration)
        s of scenario time: windows in which its telemetry is garbage instead (NaN positions, zero quaternions,
        absurd IMU samples, and raw noise bytes), heartbeats unchanged.
    frame : LocalFrame
        Where the camera (fovmpc's origin) sits in the vehicle's local NED frame.
    system_id, component_id : int
    start_armed : bool
        Start armed and hovering (default); ``False``: disarmed, the plant held at its initial state until armed
        (a simulation convenience: a vehicle "on a stand").
    """

    autopilot: Literal["px4", "ardupilot"] = "px4"
    hover_thrust: float = 0.5
    com_of_loss_t: float = 1.0
    guid_options: int = 8
    guid_timeout: float = 3.0
    physics_dt: float = 0.005
    cuts: tuple[tuple[float, float], ...] = ()
    corrupt: tuple[tuple[float, float], ...] = ()
    frame: LocalFrame = field(default_factory=LocalFrame)
    system_id: int = 1
    component_id: int = 1
    start_armed: bool = True

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"VehicleParams.autopilot must be one of {', '.join(AUTOPILOTS)}, got {self.autopilot!r}")
        h = positive("VehicleParams.hover_thrust", self.hover_thrust)
        if h >= 1.0:
            raise ValueError(f"VehicleParams.hover_thrust must be in (0, 1), got {self.hover_thrust!r}")
        for name in ("com_of_loss_t", "guid_timeout", "physics_dt"):
            object.__setattr__(self, name, positive(f"VehicleParams.{name}", getattr(self, name)))
        if not isinstance(self.guid_options, int) or self.guid_options < 0:
            raise ValueError(f"VehicleParams.guid_options must be a non-negative integer, got {self.guid_options!r}")
        if not isinstance(self.frame, LocalFrame):
            raise ValueError(f"VehicleParams.frame must be a LocalFrame, got {self.frame!r}")


@dataclass(frozen=True)
class VehicleStats:
    """What the vehicle saw (written as JSON by ``fovmpc node sim --mavlink ... --stats FILE``).

    Attributes
    ----------
    ticks : int
    setpoints : int
        Valid ``SET_ATTITUDE_TARGET`` received.
    refused_setpoints : int
        Ignored ones (zero / non-finite quaternion or thrust, another target).
    bad_packets : int
        Undecodable input (CRC, length, signature).
    time_outside_s : float
        s the true position was not strictly inside the field of view while in the control mode (a land or a
        hold after a failsafe is not scored).
    outside_ticks : int
    modes : list
        ``[t, custom_mode]`` at each change (t: s since the vehicle started).
    events : list
        ``[t, text]``: offboard accepted/refused, failsafes, land, arming.
    cuts : list
        ``[t_start, t_end]`` of each telemetry cut actually applied (s since start).
    entered_s : float or None
        When the control mode was first entered (s since start).
    trace : list
        ``[t, qw, qx, qy, qz, thrust]`` per valid setpoint (s since start).
    """

    ticks: int
    setpoints: int
    refused_setpoints: int
    bad_packets: int
    time_outside_s: float
    outside_ticks: int
    modes: list[Any]
    events: list[Any]
    cuts: list[Any]
    entered_s: float | None
    trace: list[Any]

    def to_dict(self) -> dict[str, Any]:
        """The stats as plain JSON types."""
        return dataclasses.asdict(self)

    def write(self, path: str | Path) -> None:
        """Write :meth:`to_dict` as JSON."""
        Path(path).write_text(json.dumps(self.to_dict()))


class MavlinkVehicle:
    """The simulated autopilot (see the module docstring).

    Parameters
    ----------
    url : str
        pymavlink URL to listen on (``udpin:127.0.0.1:14540``; it answers the last sender).
    scenario : Scenario
        Its world: plant (``linear`` or ``rotorpy``), sensors, pushes, initial state; the controller's field of
        view scores the flight.
    params : VehicleParams, optional
    key : bytes, optional
        MAVLink 2 signing key (sign what is sent, refuse unsigned input).
    clock : callable, optional
        Monotonic seconds.
    """

    def __init__(self, url: str, scenario: Scenario, params: VehicleParams | None = None, key: bytes | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"MavlinkVehicle.scenario must be a Scenario, got {scenario!r}")
        if scenario.plant not in ("linear", "rotorpy"):
            raise ValueError(f"the MAVLink vehicle flies the linear or the RotorPy plant, got plant={scenario.plant!r}")
        self.scenario = scenario
        self.params = p = params if params is not None else VehicleParams()
        self.clock = clock if clock is not None else time.monotonic
        mu = mavutil()
        try:
            self.conn = mu.mavlink_connection(url, source_system=p.system_id, source_component=p.component_id,
                                              dialect="common")
        except Exception as exc:
            raise ValueError(f"--mavlink {url!r}: {exc}") from None
        self.mav = self.conn.mav
        self.mav.robust_parsing = True
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
        self.g = scenario.controller.limits.g
        self.limits = AttitudeLimits.from_input_bounds((-5.0, -5.0, -5.0), (5.0, 5.0, 7.0), self.g)

    # ------------------------------------------------------------------ modes
    def _hold_mode(self) -> int:
        return px4_custom_mode(PX4_MAIN_POSCTL) if self.params.autopilot == "px4" else ARDUPILOT_LOITER

    def _control_mode(self) -> int:
        return px4_custom_mode(PX4_MAIN_OFFBOARD) if self.params.autopilot == "px4" else ARDUPILOT_GUIDED_NOGPS

    def _land_mode(self) -> int:
        return px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND) if self.params.autopilot == "px4" else ARDUPILOT_LAND

    def _mode_from_request(self, param1: float, param2: float, param3: float) -> int | None:
        if not int(param1) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.params.autopilot == "px4":
            return px4_custom_mode(int(param2), int(param3))
        return int(param2)

    def _params(self) -> dict[str, float]:
        """The parameters it answers ``PARAM_REQUEST_READ`` for (integers as their float value, as ArduPilot)."""
        p = self.params
        if p.autopilot == "px4":
            return {"COM_OF_LOSS_T": p.com_of_loss_t, "MPC_THR_HOVER": p.hover_thrust}
        return {"GUID_OPTIONS": float(p.guid_options), "GUID_TIMEOUT": p.guid_timeout, "MOT_THST_HOVER": p.hover_thrust}

    # ------------------------------------------------------------------ the loop
    def run(self, stop: Callable[[], bool], duration_s: float | None = None) -> VehicleStats:
        """Fly until ``stop()`` or for ``duration_s`` s of wall time; returns the statistics."""
        p, sc = self.params, self.scenario
        world: World = sc.build_world(realtime=sc.plant == "rotorpy")
        plant, frame, fov = world.plant, p.frame, sc.mpc.fov
        robot = world.robot
        t0 = self.clock()
        armed = bool(p.start_armed)
        mode = self._hold_mode()
        hold_p = np.array(world.initial_position, dtype=float)
        intervals: dict[int, float] = {}
        next_due: dict[int, float] = {}
        next_hb = 0.0
        sp_q: np.ndarray | None = None
        sp_thrust = 0.0
        last_sp: float | None = None
        stream_since: float | None = None
        entered: float | None = None
        counts: Counter[str] = Counter()
        modes: list[Any] = [[0.0, mode]]
        events: list[Any] = []
        cut_log: list[Any] = []
        trace: list[Any] = []
        outside_time = 0.0
        outside_ticks = ticks = 0
        t_plant = 0.0
        yaw_sp = 0.0
        fix_pos: np.ndarray | None = None
        imu: Any = None
        in_cut = False
        rng = np.random.default_rng(sc.seed)

        def event(t: float, text: str) -> None:
            events.append([round(t, 6), text])

        def set_mode(t: float, new: int, why: str) -> None:
            nonlocal mode
            if new != mode:
                mode = new
                modes.append([round(t, 6), new])
                event(t, why)

        def ack(cmd: int, result: int, sysid: int, compid: int) -> None:
            if not in_cut:
                self.mav.command_ack_send(cmd, result, 0, 0, sysid, compid)

        while not stop():
            now = self.clock()
            t = now - t0
            if duration_s is not None and t >= duration_s:
                break
            # ---- inputs
            for _ in range(1000):
                try:
                    msg = self.conn.recv_msg()
                except Exception:
                    counts["bad"] += 1
                    continue
                if msg is None:
                    break
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    counts["bad"] += 1
                elif kind == "SET_ATTITUDE_TARGET":
                    q = np.array(msg.q, dtype=float)
                    th = float(msg.thrust)
                    ok = msg.target_system in (0, p.system_id) and np.all(np.isfinite(q)) and math.isfinite(th) \
                        and np.linalg.norm(q) > 0.5 and not msg.type_mask & 128
                    if not ok:
                        counts["refused"] += 1
                        continue
                    counts["setpoints"] += 1
                    if last_sp is None or t - last_sp > _STREAM_GAP_S:
                        stream_since = t
                    last_sp = t
                    sp_q, sp_thrust = q / np.linalg.norm(q), th
                    if len(trace) < _TRACE_MAX:
                        trace.append([round(t, 6), *[float(x) for x in sp_q], th])
                elif kind == "PARAM_REQUEST_READ":
                    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
                    name = name.rstrip("\x00")
                    table = self._params()
                    if name in table and not in_cut and msg.target_system in (0, p.system_id):
                        self.mav.param_value_send(name.encode(), table[name], 9, len(table),
                                                  sorted(table).index(name))  # MAV_PARAM_TYPE_REAL32
                elif kind == "COMMAND_LONG":
                    if msg.target_system not in (0, p.system_id):
                        continue
                    cmd, src, comp = int(msg.command), msg.get_srcSystem(), msg.get_srcComponent()
                    if cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
                        mid, iv = int(msg.param1), float(msg.param2)
                        if mid in (MSG_ATTITUDE_QUATERNION, MSG_LOCAL_POSITION_NED, MSG_HIGHRES_IMU, MSG_ODOMETRY) \
                                and math.isfinite(iv):
                            if iv < 0:
                                intervals.pop(mid, None)
                            else:
                                intervals[mid] = max(iv * 1e-6, p.physics_dt) if iv > 0 else 0.02
                                next_due[mid] = t
                            ack(cmd, _RESULT_ACCEPTED, src, comp)
                        else:
                            ack(cmd, _RESULT_UNSUPPORTED, src, comp)
                    elif cmd == MAV_CMD_DO_SET_MODE:
                        want = self._mode_from_request(msg.param1, msg.param2, msg.param3)
                        if want is None:
                            ack(cmd, _RESULT_UNSUPPORTED, src, comp)
                        elif want == self._control_mode():
                            streaming = last_sp is not None and t - last_sp <= _STREAM_GAP_S
                            proven = streaming and stream_since is not None and t - stream_since >= _OFFBOARD_PROOF_S
                            if p.autopilot == "px4" and not proven:
                                ack(cmd, _RESULT_TEMPORARILY_REJECTED, src, comp)
                                event(t, "offboard refused: no setpoint stream > 2 Hz for 1 s")
                            else:  # disarmed too: PX4 arms in offboard once the stream runs
                                ack(cmd, _RESULT_ACCEPTED, src, comp)
                                set_mode(t, want, "control mode accepted")
                                if entered is None:
                                    entered = t
                                _, _, yaw_sp = euler_zyx(plant.state().rotation)
                        elif want in (self._hold_mode(), self._land_mode()) or (
                                p.autopilot == "px4" and want == px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)):
                            ack(cmd, _RESULT_ACCEPTED, src, comp)
                            hold_p = np.array(plant.state().position, dtype=float)
                            set_mode(t, want, f"mode {want} on request")
                        else:
                            ack(cmd, _RESULT_UNSUPPORTED, src, comp)
                    elif cmd == MAV_CMD_NAV_LAND:
                        ack(cmd, _RESULT_ACCEPTED, src, comp)
                        set_mode(t, self._land_mode(), "land commanded")
                    elif cmd == MAV_CMD_COMPONENT_ARM_DISARM:
                        if float(msg.param1) == 1.0:
                            if armed:
                                ack(cmd, _RESULT_ACCEPTED, src, comp)
                            elif mode == self._control_mode() and (last_sp is None or t - last_sp > _STREAM_GAP_S):
                                ack(cmd, _RESULT_DENIED, src, comp)
                                event(t, "arming refused: no setpoint stream")
                            else:
                                armed = True
                                ack(cmd, _RESULT_ACCEPTED, src, comp)
                                event(t, "armed")
                        else:
                            armed = False
                            ack(cmd, _RESULT_ACCEPTED, src, comp)
                            event(t, "disarmed on request")
                    else:
                        ack(cmd, _RESULT_UNSUPPORTED, src, comp)
            # ---- the autopilot's own failsafes
            sp_age = math.inf if last_sp is None else t - last_sp
            if mode == self._control_mode() and p.autopilot == "px4" and sp_age > p.com_of_loss_t:
                hold_p = np.array(plant.state().position, dtype=float)
                set_mode(t, self._hold_mode(), "offboard lost (COM_OF_LOSS_T): position hold")
            # ---- the command the inner loop flies
            state = plant.state()
            roll, pitch, yaw = euler_zyx(state.rotation)
            if mode == self._control_mode() and sp_q is not None and sp_age <= (
                    p.guid_timeout if p.autopilot == "ardupilot" else p.com_of_loss_t):
                r_c, p_c, yaw_c = frame.euler_from_ned(sp_q)
                if p.autopilot == "px4" or p.guid_options & 8:
                    a_b = self.g * min(max(sp_thrust, 0.0), 1.0) / p.hover_thrust
                else:  # ArduPilot without GUID_OPTIONS bit 3: thrust is a climb-rate demand
                    vz_want = (min(max(sp_thrust, 0.0), 1.0) - 0.5) * 2.0 * _CLIMB_RATE_MAX
                    a_b = (self.g + 2.0 * (vz_want - state.velocity[2])) / max(math.cos(r_c) * math.cos(p_c), 0.3)
                rate = float(np.clip(4.0 * wrap_angle(yaw_c - yaw), -2.0, 2.0))
                cmd = AttitudeCommand(r_c, p_c, rate, a_b)
            elif mode == self._control_mode():  # ArduPilot GUID_TIMEOUT: level, zero climb rate
                a = np.array([0.0, 0.0, float(np.clip(-2.0 * state.velocity[2], -3.0, 3.0))])
                c = acceleration_to_attitude(a, yaw, yaw, self.limits)
                cmd = AttitudeCommand(0.0, 0.0, 0.0, c.thrust_acc)
            else:  # hold or land: the autopilot's own position loop
                target_v = np.zeros(3)
                err = state.position - hold_p
                if mode == self._land_mode():
                    err[2] = 0.0
                    target_v[2] = -_LAND_SPEED
                a = np.clip(-1.0 * err - 2.0 * (state.velocity - target_v), -3.0, 3.0)
                cmd = acceleration_to_attitude(a, yaw_sp if mode == self._control_mode() else yaw, yaw, self.limits)
            if mode == self._land_mode() and state.position[2] <= 0.05:
                if armed:
                    armed = False
                    event(t, "landed: disarmed")
            # ---- advance the plant to t
            dt = t - t_plant
            if armed and dt > 0.0:
                ts = None if entered is None else t_plant - entered
                if ts is not None and ts >= 0.0:
                    state = world.begin_step(ts, dt)
                plant.step(cmd, dt)
                if ts is not None and ts >= 0.0:
                    world.end_step(dt)
                if entered is not None and mode == self._control_mode():
                    after = plant.state()
                    seen = after.position if robot is None else robot.camera_frame(after.position)
                    if not fov.contains(seen):
                        outside_time += dt
                        outside_ticks += 1
            t_plant = t
            ticks += 1
            # ---- telemetry
            ts_now = None if entered is None else t - entered
            cut_now = ts_now is not None and any(a <= ts_now < a + d for a, d in p.cuts)
            if cut_now and not in_cut:
                cut_log.append([round(t, 6), None])
            if in_cut and not cut_now:
                cut_log[-1][1] = round(t, 6)
            in_cut = cut_now
            bad = ts_now is not None and any(a <= ts_now < a + d for a, d in p.corrupt)
            if bad and not in_cut:
                counts["corrupted"] += 1
                self.conn.write(bytes(rng.integers(0, 256, 40, dtype=np.uint8)))
            if not in_cut:
                st = plant.state()
                fix, imu = world.sense(st)
                if fix is not None:
                    fix_pos = np.asarray(fix.position, dtype=float)
                boot_ms = int(t * 1000.0) & 0xFFFFFFFF
                if t >= next_hb:
                    next_hb = t + 1.0
                    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
                    self.mav.heartbeat_send(2, 12 if p.autopilot == "px4" else 3, base, mode, 4)
                for mid, iv in intervals.items():
                    if t < next_due[mid]:
                        continue
                    next_due[mid] = max(next_due[mid] + iv, t)
                    if bad:  # well-framed messages with bad values
                        if mid == MSG_ATTITUDE_QUATERNION:
                            self.mav.attitude_quaternion_send(boot_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                        elif mid == MSG_LOCAL_POSITION_NED:
                            self.mav.local_position_ned_send(boot_ms, math.nan, 0.0, math.inf, 0.0, 0.0, 0.0)
                        elif mid == MSG_HIGHRES_IMU:
                            self.mav.highres_imu_send(int(t * 1e6), 0.0, 0.0, 1e9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                      0.0, 0.0, 0.0, 0.0, 0b111111)
                        continue
                    if mid == MSG_ATTITUDE_QUATERNION:
                        q = frame.quaternion_to_ned(st.rotation)
                        w = flu_frd(st.angular_rate)
                        self.mav.attitude_quaternion_send(boot_ms, *[float(x) for x in q], *[float(x) for x in w])
                    elif mid == MSG_LOCAL_POSITION_NED and fix_pos is not None:
                        pn = frame.position_to_ned(fix_pos)
                        vn = frame.vector_to_ned(st.velocity)
                        self.mav.local_position_ned_send(boot_ms, *[float(x) for x in pn], *[float(x) for x in vn])
                    elif mid == MSG_ODOMETRY and fix_pos is not None:  # LOCAL_NED pose, BODY_FRD velocity
                        q = frame.quaternion_to_ned(st.rotation)
                        pn = frame.position_to_ned(fix_pos)
                        vb = frame.rotation_to_ned(st.rotation).T @ frame.vector_to_ned(st.velocity)
                        w = flu_frd(st.angular_rate)
                        self.mav.odometry_send(int(t * 1e6), 1, 12, *[float(x) for x in pn], [float(x) for x in q],
                                               *[float(x) for x in vb], *[float(x) for x in w], [math.nan] * 21,
                                               [math.nan] * 21)
                    elif mid == MSG_HIGHRES_IMU and imu is not None:
                        f = flu_frd(imu.specific_force)
                        w = flu_frd(imu.angular_rate)
                        self.mav.highres_imu_send(int(t * 1e6), *[float(x) for x in f], *[float(x) for x in w],
                                                  0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111)
            # ---- sleep to the next tick
            rest = p.physics_dt - (self.clock() - now)
            if rest > 0:
                time.sleep(rest)
        if in_cut and cut_log:
            cut_log[-1][1] = round(self.clock() - t0, 6)
        try:
            self.conn.close()
        except Exception:  # pragma: no cover
            pass
        return VehicleStats(ticks=ticks, setpoints=counts["setpoints"], refused_setpoints=counts["refused"],
                            bad_packets=counts["bad"], time_outside_s=round(outside_time, 6),
                            outside_ticks=outside_ticks, modes=modes, events=events, cuts=cut_log,
                            entered_s=None if entered is None else round(entered, 6), trace=trace)
