"""``fovmpc fly``: the controller on a real autopilot's telemetry, its commands as the autopilot's setpoints.

One :class:`FlightSession` per flight, over a :class:`~fovmpc.bridges.mavlink.MavlinkLink`:

1. **Connect**: heartbeats at 1 Hz until the autopilot's heartbeat arrives (``connect_timeout_s``), then the
   telemetry streams are requested (``MAV_CMD_SET_MESSAGE_INTERVAL``) and awaited.
   On ArduPilot ``GUID_OPTIONS`` is read (``PARAM_REQUEST_READ``) and the flight refused without bit 3.
2. **Pre-stream**: setpoints at the control rate for ``pre_stream_s`` (≥ 1 s: PX4 enables offboard control
   only after receiving the setpoint signal for more than a second) before the mode is requested.
3. **Mode**: OFFBOARD / GUIDED_NOGPS requested every 0.5 s until the heartbeat shows it (``mode_timeout_s``,
   else the flight ends: "the vehicle refused the mode"); ``arm=True`` then arms (never without it).
4. **Control**, each tick on absolute deadlines: the newest telemetry → :class:`~fovmpc.sensors.base.PositionFix`
   and :class:`~fovmpc.sensors.base.ImuReading` in fovmpc's frame (:mod:`fovmpc.bridges.frames`) →
   :meth:`Controller.step <fovmpc.controller.Controller.step>` → the attitude quaternion (yaw rate integrated
   into a yaw setpoint) and the normalised thrust from the *estimated* hover thrust → ``SET_ATTITUDE_TARGET``.

The failsafe ladder on our side (:class:`Ladder`), on the age of the newest position and attitude telemetry:

- ``FRESH``: age ≤ ``timeout_s``: the controller flies;
- ``BRAKE``: age > ``timeout_s``: level attitude at the yaw setpoint and the estimated hover thrust (the
  controller's estimate would drift on nothing); temporary: fresh telemetry resumes control by itself (the
  controller restarts from that telemetry's position and velocity);
- ``LAND``: age > ``land_after_s``: ``MAV_CMD_NAV_LAND`` is sent (re-sent each second until the heartbeat
  shows a mode other than the control mode), no setpoints any more; only an explicit :meth:`Ladder.reenter`
  resumes (``fovmpc fly`` never does it by itself: the flight ends with a reason).

At the end of a flight in the control mode the vehicle is handed back with a mode request: PX4 Hold
(AUTO.LOITER), ArduPilot LOITER (if it is refused, the vehicle's own stream-loss failsafe acts:
``COM_OF_LOSS_T`` / ``GUID_TIMEOUT``).

Every transition is logged (``summary["bridge"]["transitions"]``) and counted. The vehicle leaving the control
mode on its own (its offboard-loss failsafe, a pilot's switch) ends the flight with a reason.

Before any setpoint the first position fixes must lie ``start_margin_m`` inside the field of view (a wrong
camera pose is refused). The camera's pose is ``config.frame`` or, with a :class:`~fovmpc.bridges.robot.RobotFrame`,
the robot's newest ``robot_state_t`` at every tick (older than ``robot_timeout_s``: brake). With ``log_path`` the
flight's LCM log is written (:mod:`fovmpc.bridges.lcmlog`). The link is a :class:`~fovmpc.bridges.mavlink.MavlinkLink`
or a :class:`~fovmpc.bridges.crazyflie.CrazyflieLink` (the same methods).

The :class:`~fovmpc.runs.log.RunLog` has one row per controlled tick, as ``fovmpc run`` writes: its
``true_position``/``true_velocity`` are the autopilot's own estimate (a flight has no other truth), so
``violation_steps`` and the margins are judged on that estimate.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from ..checks import boolean, finite_scalar, positive
from ..controller import Controller
from ..model import NX, POS, VEL
from ..runs.log import STATUS_SAFE_MODE, RunInfo, RunLog
from ..runs.scenario import Scenario
from ..sensors.base import ImuReading, PositionFix
from ..vehicle.base import AttitudeCommand
from ..realtime import messages as msgs
from .frames import HoverEstimatorConfig, HoverThrustEstimator, LocalFrame, YawSetpoint, flu_frd
from .crazyflie import CrazyflieLink
from .lcmlog import FlightRecorder
from .mavlink import MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE, MavlinkLink
from .robot import RobotFrame

__all__ = ["FlightResult", "FlightSession", "FlyConfig", "FlyError", "Ladder", "LadderState", "percentile_ms"]


class FlyError(ValueError):
    """The flight could not start or could not go on: one line, for the CLI."""


class LadderState(IntEnum):
    """The failsafe ladder's states (module docstring)."""

    FRESH = 0
    BRAKE = 1
    LAND = 2


@dataclass(frozen=True)
class FlyConfig:
    """Settings of :class:`FlightSession`.

    Parameters
    ----------
    hover_thrust : float
        Configured normalised hover thrust (the estimator's start), in (0, 1).
    timeout_s : float
        s of telemetry age before the brake stage.
    land_after_s : float
        s of telemetry age before the land command (> ``timeout_s``).
    connect_timeout_s, telemetry_timeout_s, mode_timeout_s : float
        s to wait for the first heartbeat, for the first telemetry, for the control mode.
    pre_stream_s : float
        s of setpoints before the mode request (≥ 1).
    arm : bool
        Arm the vehicle (``MAV_CMD_COMPONENT_ARM_DISARM``) once in the control mode.
    frame : LocalFrame
        The camera's pose in the autopilot's local NED frame.
    stream_hz : float, optional
        Telemetry rate requested (default: the control rate).
    hover : HoverEstimatorConfig
    start_margin_m : float
        m, the first position fixes must lie this far inside the field of view (``FieldOfView.margin``), else
        the flight is refused before any setpoint (a wrong camera origin or heading).
    start_fixes : int
        How many first fixes the start-up check judges.
    robot_timeout_s : float
        s of robot-state age (``--robot-lcm``) before the brake stage.
    """

    hover_thrust: float = 0.5
    timeout_s: float = 0.1
    land_after_s: float = 2.0
    connect_timeout_s: float = 10.0
    telemetry_timeout_s: float = 5.0
    mode_timeout_s: float = 5.0
    pre_stream_s: float = 1.2
    arm: bool = False
    frame: LocalFrame = field(default_factory=LocalFrame)
    stream_hz: float | None = None
    hover: HoverEstimatorConfig = field(default_factory=HoverEstimatorConfig)
    start_margin_m: float = 0.1
    start_fixes: int = 3
    robot_timeout_s: float = 0.25

    def __post_init__(self) -> None:
        s = object.__setattr__
        h = positive("FlyConfig.hover_thrust", self.hover_thrust)
        if h >= 1.0:
            raise ValueError(f"FlyConfig.hover_thrust must be in (0, 1), got {self.hover_thrust!r}")
        for name in ("timeout_s", "land_after_s", "connect_timeout_s", "telemetry_timeout_s", "mode_timeout_s",
                     "pre_stream_s"):
            s(self, name, positive(f"FlyConfig.{name}", getattr(self, name)))
        if self.land_after_s <= self.timeout_s:
            raise ValueError(f"FlyConfig.land_after_s must exceed timeout_s ({self.timeout_s!r} s), got "
                             f"{self.land_after_s!r}")
        if self.pre_stream_s < 1.0:
            raise ValueError(f"FlyConfig.pre_stream_s must be at least 1 s (PX4 needs the stream for more than a "
                             f"second before OFFBOARD), got {self.pre_stream_s!r}")
        s(self, "arm", boolean("FlyConfig.arm", self.arm))
        if self.stream_hz is not None:
            s(self, "stream_hz", positive("FlyConfig.stream_hz", self.stream_hz))
        s(self, "start_margin_m", finite_scalar("FlyConfig.start_margin_m", self.start_margin_m))
        if not isinstance(self.start_fixes, int) or isinstance(self.start_fixes, bool) or self.start_fixes < 1:
            raise ValueError(f"FlyConfig.start_fixes must be a positive integer, got {self.start_fixes!r}")
        s(self, "robot_timeout_s", positive("FlyConfig.robot_timeout_s", self.robot_timeout_s))
        if not isinstance(self.frame, LocalFrame):
            raise ValueError(f"FlyConfig.frame must be a LocalFrame, got {self.frame!r}")


class Ladder:
    """The failsafe ladder on the telemetry age (module docstring); LAND is sticky until :meth:`reenter`.

    Parameters
    ----------
    timeout_s, land_after_s : float
        s.
    """

    def __init__(self, timeout_s: float, land_after_s: float) -> None:
        self.timeout_s = positive("Ladder.timeout_s", timeout_s)
        self.land_after_s = positive("Ladder.land_after_s", land_after_s)
        self.state = LadderState.FRESH
        self.transitions: list[dict[str, Any]] = []
        self.counts: Counter[str] = Counter()

    def update(self, t: float, age_s: float, robot_stale: bool = False) -> LadderState:
        """The state at time ``t`` (s) with telemetry ``age_s`` s old (NaN/inf: none); ``robot_stale``: the
        camera's pose (the robot's state) is too old, which brakes but never lands by itself."""
        if self.state == LadderState.LAND:
            return self.state
        if not age_s <= self.land_after_s:  # NaN, inf or too old
            new = LadderState.LAND
        elif age_s > self.timeout_s or robot_stale:
            new = LadderState.BRAKE
        else:
            new = LadderState.FRESH
        if new != self.state:
            cause = "fresh" if new == LadderState.FRESH else (
                "robot" if new == LadderState.BRAKE and robot_stale and age_s <= self.timeout_s else "telemetry")
            self._move(t, new, age_s, cause)
        return self.state

    def reenter(self, t: float) -> None:
        """The explicit re-entry after a land: back to ``FRESH`` (the next update judges the age again)."""
        if self.state == LadderState.LAND:
            self._move(t, LadderState.FRESH, math.nan, "reenter")

    def _move(self, t: float, new: LadderState, age_s: float, cause: str) -> None:
        self.transitions.append({"t": round(float(t), 6), "from": self.state.name.lower(), "to": new.name.lower(),
                                 "telemetry_age_s": None if not math.isfinite(age_s) else round(float(age_s), 6),
                                 "cause": cause})
        self.counts[f"{self.state.name.lower()}->{new.name.lower()}"] += 1
        self.state = new


def _got(value: Any) -> Any:
    """``value``, which the connection phase guarantees (raises :class:`FlyError` if it is missing)."""
    if value is None:
        raise FlyError("telemetry missing after the connection phase")
    return value


def percentile_ms(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (s) in ms, rounded to 0.01 ms (None: no values)."""
    return round(float(np.percentile(np.asarray(values) * 1e3, q)), 2) if values else None


@dataclass(frozen=True)
class FlightResult:
    """A finished flight.

    Attributes
    ----------
    log : RunLog
        One row per controlled tick.
    summary : dict
        ``log.summary()`` plus ``bridge`` (setpoint rate, latency, failsafe transitions, rejections) and
        ``realtime`` with ``fovmpc hil``'s key names (:mod:`fovmpc.realtime.logs`): ``commands``, ``ticks``,
        ``deadline_misses`` (releases skipped), ``deadline_miss_fraction``, ``period_jitter_ms_p99``/``max``
        (between setpoints sent), ``latency_ms_p50``/``p99``/``max`` (the fix's measurement time → setpoint sent,
        through :class:`~fovmpc.bridges.mavlink.BootClock`), ``step_time_ms_p99``.
    reason : str or None
        Why the flight ended early (None: it ran its duration).
    """

    log: RunLog
    summary: dict[str, Any]
    reason: str | None


class FlightSession:
    """One flight of a scenario's controller on a MAVLink autopilot.

    Parameters
    ----------
    link : MavlinkLink
    scenario : Scenario
        Its controller (rate, MPC, estimator) and field of view; its world is the real one.
    config : FlyConfig, optional
    clock : callable, optional
        Monotonic seconds (the link's clock by default; the log's ``utime`` are this clock in µs, the hil's time
        base when it is ``time.monotonic``).
    log_path : path, optional
        Write the flight's LCM log there (:mod:`fovmpc.bridges.lcmlog`; needs the ``lcm`` extra).
    config_text : str
        The controller settings as TOML (the scenario file's text) for the log's ``FOVMPC_CONFIG``.
    robot : RobotFrame, optional
        The camera's pose from the robot's ``robot_state_t`` (moving robot); default: ``config.frame``.
    """

    def __init__(self, link: MavlinkLink | CrazyflieLink, scenario: Scenario, config: FlyConfig | None = None,
                 clock: Callable[[], float] | None = None, log_path: str | os.PathLike[str] | None = None,
                 config_text: str = "", robot: RobotFrame | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"FlightSession.scenario must be a Scenario, got {scenario!r}")
        self.link = link
        self.scenario = scenario
        self.config = config if config is not None else FlyConfig()
        self.clock = clock if clock is not None else link.clock
        self.g = scenario.controller.limits.g
        self.log_path = log_path
        self.config_text = str(config_text)
        self.robot = robot
        self.recorder: FlightRecorder | None = None
        self.ladder = Ladder(self.config.timeout_s, self.config.land_after_s)
        self.hover = HoverThrustEstimator(self.config.hover_thrust, self.config.hover, self.g)
        # built and run once before the link is touched: the first call compiles the solver's kernels, which
        # must not happen while telemetry ages
        self.controller = Controller(scenario.controller)
        ref = scenario.mpc.reference
        self.controller.reset(ref, time=0.0)
        self.controller.step(0.0, PositionFix(0.0, np.array(ref, dtype=float)), None)

    @property
    def frame(self) -> LocalFrame:
        """The camera's pose in the autopilot's local frame now: the robot's newest state, else the static one."""
        if self.robot is not None and self.robot.latest is not None:
            got = self.robot.frame
            if got is not None:
                return got
        return self.config.frame

    def _poll(self) -> None:
        self.link.poll()
        if self.robot is not None:
            self.robot.poll()

    # ------------------------------------------------------------------ phases
    def _wait(self, what: str, done: Callable[[], bool], timeout_s: float, stop: Callable[[], bool]) -> None:
        end = self.clock() + timeout_s
        next_hb = 0.0
        while not done():
            now = self.clock()
            if stop():
                raise FlyError(f"stopped while waiting for {what}")
            if now >= end:
                raise FlyError(f"no {what} from system {self.link.config.target_system} on {self.link.url} "
                               f"within {timeout_s:g} s")
            if now >= next_hb:
                self.link.send_heartbeat()
                next_hb = now + 1.0
            self._poll()
            time.sleep(0.01)

    def connect(self, stop: Callable[[], bool] = lambda: False) -> None:
        """Heartbeats until the autopilot answers, then streams requested and awaited (raises :class:`FlyError`)."""
        c = self.config
        tm = self.link.telemetry
        self._wait("heartbeat", lambda: tm.heartbeat_time is not None, c.connect_timeout_s, stop)
        rate = c.stream_hz if c.stream_hz is not None else self.scenario.controller.rate_hz
        self.link.request_streams(rate)
        t_req = self.clock()

        def ready() -> bool:
            if self.clock() - t_req > 1.0 and tm.position_time is None:  # a lost request: ask again
                self.link.request_streams(rate)
            return tm.position_time is not None and tm.attitude_time is not None and tm.imu is not None

        self._wait("telemetry (LOCAL_POSITION_NED, ATTITUDE_QUATERNION, HIGHRES_IMU)", ready,
                   c.telemetry_timeout_s, stop)
        if self.robot is not None:
            self._wait(f"robot state (robot_state_t on {self.robot.channel}, {self.robot.url})",
                       lambda: self.robot is not None and self.robot.latest is not None, c.telemetry_timeout_s, stop)
        self._check_start_position(stop)
        if self.link.config.autopilot == "ardupilot":
            self._check_guid_options(stop)
        if not tm.armed and not c.arm:
            raise FlyError("the vehicle is disarmed: arm it yourself, or pass --arm (fovmpc fly never arms on its own)")

    def _check_start_position(self, stop: Callable[[], bool]) -> None:
        """The first ``start_fixes`` position fixes must lie ``start_margin_m`` inside the field of view (in
        fovmpc's frame, through the camera's pose): else a wrong ``--origin-ned``/``--heading`` (or robot pose)
        would have the controller fly the vehicle out of view. Raises :class:`FlyError` before any setpoint."""
        c, tm = self.config, self.link.telemetry
        fov = self.scenario.mpc.fov
        seen: list[Any] = []
        last = [-1]

        def enough() -> bool:
            if tm.position_seq != last[0] and tm.position_ned is not None:
                last[0] = tm.position_seq
                seen.append(self.frame.position_from_ned(tm.position_ned))
            return len(seen) >= c.start_fixes

        self._wait(f"{c.start_fixes} position fixes", enough, c.telemetry_timeout_s, stop)
        for p in seen:
            m = float(fov.margin(p))
            if not m >= c.start_margin_m:
                where = ", ".join(f"{v:.2f}" for v in p)
                raise FlyError(f"the vehicle is not inside the field of view at the start: position ({where}) m "
                               f"in fovmpc's frame, margin {m:.2f} m < {c.start_margin_m:g} m; check the camera's "
                               f"pose (--origin-ned, --heading, --robot-lcm)")

    def _check_guid_options(self, stop: Callable[[], bool]) -> None:
        """ArduPilot reads ``SET_ATTITUDE_TARGET.thrust`` as a climb rate unless ``GUID_OPTIONS`` bit 3 is set:
        read it and refuse to fly without it (ArduPilot sends integer parameters as their float value)."""
        params = self.link.telemetry.params
        asked = [0.0]

        def got() -> bool:
            if self.clock() - asked[0] > 0.5:
                self.link.request_param("GUID_OPTIONS")
                asked[0] = self.clock()
            return "GUID_OPTIONS" in params

        self._wait("GUID_OPTIONS parameter", got, self.config.telemetry_timeout_s, stop)
        value = int(params["GUID_OPTIONS"])
        if not value & 8:
            raise FlyError(f"GUID_OPTIONS={value} on the vehicle: set bit 3 (add 8) so that SET_ATTITUDE_TARGET's "
                           f"thrust is read as thrust, not as a climb rate")

    def fly(self, duration_s: float, stop: Callable[[], bool] = lambda: False) -> FlightResult:
        """Connect (if not yet), pre-stream, take the mode and fly for ``duration_s`` s of control."""
        duration_s = positive("duration", duration_s)
        if self.link.telemetry.position_time is None:
            self.connect(stop)
        return self._loop(duration_s, stop)

    # ------------------------------------------------------------------ the loop
    def _sensors(self, last_seq: int, last_imu: float | None, any_imu: bool = False) -> tuple[Any, Any, float]:
        """The new fix and IMU sample in fovmpc's frame (None: nothing new; ``any_imu``: the newest sample even
        if it was handed over before, for a controller just reset), and the measured yaw (rad, W). Times are on
        the link's clock, rounded to µs as the log's ``utime`` (the log hands a replay the same floats)."""
        tm, frame = self.link.telemetry, self.frame
        fix = None
        if tm.position_seq != last_seq and tm.position_ned is not None and tm.position_time is not None:
            stamp = tm.position_stamp if tm.position_stamp is not None else tm.position_time
            fix = msgs.fix_from_lcm(msgs.fix_to_lcm(PositionFix(time=stamp,
                                                                position=frame.position_from_ned(tm.position_ned))))
        imu = None
        if tm.quaternion is None:
            raise FlyError("no ATTITUDE_QUATERNION received yet (call connect() first)")
        attitude = np.array(frame.euler_from_ned(tm.quaternion))
        if tm.imu is not None and (any_imu or tm.imu.time != last_imu):
            imu = msgs.imu_from_lcm(msgs.imu_to_lcm(ImuReading(
                time=tm.imu.time, specific_force=flu_frd(tm.imu.specific_force_frd),
                angular_rate=flu_frd(tm.imu.angular_rate_frd), attitude=attitude)))
        return fix, imu, float(attitude[2])

    def _loop(self, duration_s: float, stop: Callable[[], bool]) -> FlightResult:
        sc, c, link = self.scenario, self.config, self.link
        tm = link.telemetry
        ctrl = self.controller
        period = sc.controller.period_s
        fov = sc.mpc.fov
        n_max = int(math.ceil((duration_s + c.pre_stream_s + c.mode_timeout_s + 1.0) / period)) + 1
        rows: dict[str, list[Any]] = {k: [] for k in ("t", "tp", "tv", "meas", "ep", "ev", "state", "u", "cmd",
                                                      "dist", "status", "iters", "tsolve", "fallback", "safe",
                                                      "regime")}
        yaw_sp = YawSetpoint()
        t0 = self.clock()
        _, _, yaw0 = self._sensors(-1, None)
        yaw_sp.reset(yaw0)
        rec = None
        if self.log_path is not None:
            rec = self.recorder = FlightRecorder(self.log_path, self.config_text, sc.controller.rate_hz,
                                                 msgs.s_to_utime(t0))
        last_fix_utime = 0
        need_reset = True
        last_seq, last_imu_t = -1, None
        last_thrust: float | None = None
        latencies: list[float] = []
        stamp_latencies: list[float] = []
        step_times: list[float] = []
        send_times: list[float] = []
        skipped = ticks = 0
        sent_controlled = 0
        reason: str | None = None
        entered_at: float | None = None
        mode_requested_at: float | None = None
        next_mode_req = c.pre_stream_s
        armed_sent = False
        next_hb = 0.0
        next_land = 0.0
        last_t = 0.0
        rejected_modes: Counter[int] = Counter()
        k = 0
        while k < n_max and not stop():
            release = t0 + k * period
            now = self.clock()
            if now < release:
                time.sleep(release - now)
            now = self.clock()
            if now - release > period:  # late: skip the releases already past
                k_now = int((now - t0) / period)
                skipped += k_now - k
                k = k_now
            k += 1
            ticks += 1
            t = now - t0
            tick_utime = msgs.s_to_utime(now)
            t_ctrl = msgs.utime_to_s(tick_utime)  # the controller's time: the log's, to the µs
            self._poll()
            if now >= t0 + next_hb:
                link.send_heartbeat()
                next_hb = t + 1.0
            pos_t = tm.position_time if tm.position_time is not None else -math.inf
            att_t = tm.attitude_time if tm.attitude_time is not None else -math.inf
            age = now - min(pos_t, att_t)
            robot_stale = self.robot is not None and not self.robot.age(now) <= c.robot_timeout_s
            state = self.ladder.update(t, age, robot_stale)
            frame = self.frame
            if rec is not None:
                rec.config(tick_utime)
                if self.robot is not None:
                    for m in self.robot.take():
                        rec.robot(m)
                if tm.position_ned is not None and tm.velocity_ned is not None and tm.quaternion is not None:
                    p_w = frame.position_from_ned(tm.position_ned)
                    rec.truth(utime=tick_utime, tick=k - 1, position=p_w,
                              velocity=frame.vector_from_ned(tm.velocity_ned), attitude=frame.euler_from_ned(tm.quaternion), inside=bool(fov.contains(p_w)),
                              command_utime=0, failsafe=int(state), deadline_misses=skipped)
            # ---- mode and arming
            in_mode = link.in_control_mode()
            if entered_at is None:
                if in_mode:
                    entered_at = t
                elif t >= next_mode_req:
                    if mode_requested_at is None:
                        mode_requested_at = t
                    result = link.ack(MAV_CMD_DO_SET_MODE, t0 + next_mode_req - 0.5)
                    if result is not None and result != 0:
                        rejected_modes[result] += 1
                    if t - mode_requested_at > c.mode_timeout_s:
                        what = "OFFBOARD" if link.config.autopilot == "px4" else "GUIDED_NOGPS"
                        got = f"; MAV_RESULT {', '.join(map(str, sorted(rejected_modes)))}" if rejected_modes else ""
                        reason = f"the vehicle refused {what} for {c.mode_timeout_s:g} s{got}"
                        break
                    link.request_control_mode()
                    next_mode_req = t + 0.5
            elif not in_mode and state == LadderState.FRESH:
                reason = f"the vehicle left the control mode by itself (custom_mode={tm.custom_mode})"
                break
            if entered_at is not None and c.arm and not armed_sent and not tm.armed:
                link.arm()
                armed_sent = True
            if entered_at is not None and armed_sent and not tm.armed:
                res = link.ack(MAV_CMD_COMPONENT_ARM_DISARM, t0)
                if res is not None and res != 0:
                    reason = f"the vehicle refused to arm (MAV_RESULT {res})"
                    break
            if entered_at is not None and t - entered_at >= duration_s:
                break
            # ---- the ladder
            dt = t - last_t
            last_t = t
            if state == LadderState.LAND:
                if t >= next_land and (in_mode or next_land == 0.0):
                    link.land()
                    next_land = t + 1.0
                if reason is None:
                    what = "the descent started" if link.config.autopilot == "crazyflie" else "MAV_CMD_NAV_LAND sent"
                    reason = (f"telemetry lost for more than {c.land_after_s:g} s: {what}; "
                              f"control resumes only on an explicit re-entry")
                need_reset = True
                continue
            fresh_imu = tm.imu is not None and tm.imu.time != last_imu_t
            fix, imu, yaw_meas = self._sensors(last_seq, last_imu_t,
                                               any_imu=need_reset and state != LadderState.BRAKE)
            if fresh_imu and imu is not None and tm.imu is not None:
                if last_thrust is not None and last_imu_t is not None:
                    self.hover.update(last_thrust, imu.specific_force[2], tm.imu.time - last_imu_t)
                last_imu_t = tm.imu.time
            if state == LadderState.BRAKE:
                sent_cmd = AttitudeCommand(0.0, 0.0, 0.0, self.g)
                q = frame.command_quaternion(sent_cmd, yaw_sp.advance(0.0, dt))
                thrust = self.hover.hover_thrust
                need_reset = True
                out = None
            else:
                if fix is not None:
                    last_seq = tm.position_seq
                reset = None
                if need_reset:  # start (or restart after a brake) from the telemetry itself
                    reset = (frame.position_from_ned(_got(tm.position_ned)),
                             frame.vector_from_ned(_got(tm.velocity_ned)))
                    # as the hil's controller node and the replay reset (the first step's time; the yaw is the
                    # IMU sample's, which this tick hands over)
                    ctrl.reset(reset[0], reset[1], yaw=yaw_meas)
                    yaw_sp.reset(yaw_meas)
                    need_reset = False
                fix_utime = imu_utime = 0
                if rec is not None:
                    if fix is not None:
                        fix_utime, fix = rec.fix(fix)
                    if imu is not None:
                        imu_utime, imu = rec.imu(imu)
                elif fix is not None:
                    fix_utime = msgs.s_to_utime(fix.time)
                if fix_utime:
                    last_fix_utime = fix_utime
                t_step = self.clock()
                out = ctrl.step(t_ctrl, fix, imu)
                step_s = self.clock() - t_step
                if entered_at is not None:
                    step_times.append(step_s)
                if rec is not None:
                    rec.step(out, tick=k - 1, tick_utime=tick_utime, fix_utime=fix_utime, imu_utime=imu_utime,
                             fix_receive_utime=msgs.s_to_utime(tm.position_time) if fix_utime and tm.position_time
                             else 0, reset=reset, step_time_us=int(step_s * 1e6),
                             release_delay_us=int(max(now - release, 0.0) * 1e6),
                             barrier=float(ctrl.barrier(out.state, out.u)), deadline_misses=skipped,
                             counts=(0, 0, ctrl.fix_gate.total_refused + ctrl.fix_rejected,
                                     ctrl.imu_gate.total_refused + ctrl.imu_rejected, ctrl.fix_gate.reacquisitions, 0),
                             last_fix_utime=last_fix_utime)
                cmd = sent_cmd = out.command
                q = frame.command_quaternion(cmd, yaw_sp.advance(cmd.yaw_rate, dt, yaw_meas))
                thrust = self.hover.thrust_map().to_normalised(cmd.thrust_acc)
            if link.send_attitude(q, thrust, sent_cmd):
                last_thrust = min(max(thrust, 0.0), 1.0)
                if entered_at is not None:
                    sent_controlled += 1
                    t_sent = self.clock()
                    send_times.append(t_sent)
                    if tm.position_time is not None and state == LadderState.FRESH:
                        latencies.append(t_sent - tm.position_time)  # age of the fix it was computed from, at send
                        if tm.position_stamp is not None:
                            stamp_latencies.append(t_sent - tm.position_stamp)
            if entered_at is None:
                continue
            # ---- the log row
            rows["t"].append(t - entered_at)
            rows["tp"].append(frame.position_from_ned(_got(tm.position_ned)))
            rows["tv"].append(frame.vector_from_ned(_got(tm.velocity_ned)))
            rows["meas"].append(fix.position if fix is not None else np.full(3, np.nan))
            if out is None:
                nan3 = np.full(3, np.nan)
                rows["ep"].append(nan3)
                rows["ev"].append(nan3)
                rows["state"].append(np.full(NX, np.nan))
                rows["u"].append(np.zeros(3))
                rows["cmd"].append(np.array([0.0, 0.0, 0.0, self.g * thrust / self.hover.hover_thrust]))
                rows["dist"].append(nan3)
                rows["status"].append(STATUS_SAFE_MODE)
                rows["iters"].append(0)
                rows["tsolve"].append(0.0)
                rows["fallback"].append(False)
                rows["safe"].append(True)
                rows["regime"].append(2)
            else:
                cm = out.command
                rows["ep"].append(out.position_estimate)
                rows["ev"].append(out.velocity_estimate)
                rows["state"].append(out.state)
                rows["u"].append(out.u)
                rows["cmd"].append(np.array([cm.roll, cm.pitch, cm.yaw_rate, cm.thrust_acc]))
                rows["dist"].append(out.disturbance[VEL] / sc.mpc.dt)
                if out.control is None:
                    rows["status"].append(STATUS_SAFE_MODE)
                    rows["iters"].append(0)
                    rows["tsolve"].append(0.0)
                    rows["fallback"].append(False)
                else:
                    rows["status"].append(int(out.control.solve.status))
                    rows["iters"].append(int(out.control.solve.iterations))
                    rows["tsolve"].append(float(out.control.solve.solve_time_s))
                    rows["fallback"].append(bool(out.control.fallback))
                rows["safe"].append(bool(out.safe_mode))
                rows["regime"].append(int(out.regime))
        if rec is not None:
            rec.close()
        if reason is None and entered_at is None:
            reason = "stopped before the vehicle entered the control mode"
        if entered_at is not None and self.ladder.state != LadderState.LAND:
            link.request_hold_mode()  # hand back: Hold / LOITER (else the vehicle's own stream-loss failsafe acts)
        log = self._runlog(rows, ctrl, fov)
        controlled_s = (last_t - entered_at) if entered_at is not None else 0.0
        rate = sent_controlled / controlled_s if controlled_s > 0 else 0.0
        bridge = {
            "autopilot": link.config.autopilot,
            "control_rate_hz": sc.controller.rate_hz,
            "setpoint_rate_hz": round(rate, 2),
            "setpoint_rate_fraction": round(rate / sc.controller.rate_hz, 4),
            "setpoints_sent": int(link.sent["setpoint"]),
            "setpoints_refused": int(link.refused_setpoints),
            "thrust_clamped": int(link.clamped_thrust),
            "command_latency_p50_ms": percentile_ms(latencies, 50),
            "command_latency_p99_ms": percentile_ms(latencies, 99),
            "controlled_s": round(controlled_s, 3),
            "entered_control_mode_s": None if entered_at is None else round(entered_at, 3),
            "hover_thrust_configured": c.hover_thrust,
            "hover_thrust_estimate": round(self.hover.hover_thrust, 4),
            "hover_samples_rejected": int(self.hover.rejected),
            "failsafe": {"transitions": self.ladder.transitions, "counts": dict(self.ladder.counts),
                         "brake_ticks": int(sum(1 for s in rows["regime"] if s == 2))},
            "rejected_input": dict(link.rejected),
            "mode_refusals": {str(k_): v for k_, v in rejected_modes.items()},
            "reason": reason,
            "lcm_log": None if rec is None else {"path": str(rec.path), "events": rec.counts},
            "robot": None if self.robot is None else {"url": self.robot.url, "accepted": self.robot.accepted,
                                                       "rejected": self.robot.rejected},
        }
        jitter = list(np.abs(np.diff(send_times) - period)) if len(send_times) > 1 else []
        realtime = {  # the names of fovmpc hil's summary (fovmpc.realtime.logs)
            "commands": sent_controlled,
            "ticks": ticks,
            "deadline_misses": skipped,
            "deadline_miss_fraction": round(skipped / (ticks + skipped), 4) if ticks + skipped else 0.0,
            "period_jitter_ms_p99": percentile_ms(jitter, 99),
            "period_jitter_ms_max": round(max(jitter) * 1e3, 2) if jitter else None,
            "latency_ms_p50": percentile_ms(stamp_latencies, 50),
            "latency_ms_p99": percentile_ms(stamp_latencies, 99),
            "latency_ms_max": round(max(stamp_latencies) * 1e3, 2) if stamp_latencies else None,
            "step_time_ms_p99": percentile_ms(step_times, 99),
        }
        return FlightResult(log=log, summary={**log.summary(), "bridge": bridge, "realtime": realtime}, reason=reason)

    def _runlog(self, rows: dict[str, list[Any]], ctrl: Controller, fov: Any) -> RunLog:
        sc = self.scenario
        n = len(rows["t"])

        def arr(key: str, shape: tuple[int, ...], dtype: Any = float) -> Any:
            return np.array(rows[key], dtype=dtype).reshape((n, *shape)) if n else np.zeros((0, *shape), dtype)

        tp = arr("tp", (3,))
        u = arr("u", (3,))
        x = np.zeros((n, NX))
        x[:, POS] = tp - sc.mpc.reference
        info = RunInfo(fov=fov, control_dt=sc.controller.period_s, model_dt=sc.mpc.dt,
                       estimator=sc.controller.use_estimator, plant=self.link.config.autopilot, scenario=sc.name,
                       seed=sc.seed)
        return RunLog(
            time=arr("t", ()), true_position=tp, true_velocity=arr("tv", (3,)), measured=arr("meas", (3,)),
            estimate_position=arr("ep", (3,)), estimate_velocity=arr("ev", (3,)), mpc_state=arr("state", (NX,)),
            input=u, command=arr("cmd", (4,)), disturbance_estimate=arr("dist", (3,)),
            status=arr("status", (), np.int64), iterations=arr("iters", (), np.int64), solve_time_s=arr("tsolve", ()),
            barrier=np.asarray(ctrl.mpc.barrier(x, u), dtype=float).reshape(n),
            fallback=arr("fallback", (), bool), safe_mode=arr("safe", (), bool),
            margin_m=np.asarray(fov.margin(tp), dtype=float).reshape(n), info=info, regime=arr("regime", (), np.int64),
        )
