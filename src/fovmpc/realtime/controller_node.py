"""The controller as an LCM node: fixed-rate :meth:`Controller.step` on the monotonic clock.

Per tick ``k`` (released at ``t0 + k·T``, absolute deadlines, :class:`~fovmpc.realtime.clock.Ticker`):

1. the newest position fix, the newest IMU sample and the newest ground-robot reading that arrived since
   tick ``k − 1`` (each may be missing) are taken;
2. ``Controller.step(tick_utime · 1e-6, fix, imu, robot)`` runs (at tick 0, ``Controller.reset(first fix, 0)``
   first; a first fix in the camera frame of a driving robot is mapped into the world with the first robot
   reading, so the node waits for both);
3. the command is published on ``FOVMPC_COMMAND``, then the tick's telemetry on ``FOVMPC_TELEMETRY``.
   The telemetry names the inputs of the tick (the fix's, the IMU sample's and the robot reading's
   ``utime``), so a log is enough to re-run the controller exactly (:mod:`fovmpc.realtime.replay`).

A tick whose command is published after the next release is a deadline miss; after an overrun of more
than one period the past releases are skipped and counted as misses. The clock starts at the first fix:
``t0 = first fix's utime + phase`` (rounded up by whole periods to the future), so with a sensor at the
same rate each fix is consumed ``phase`` after it was taken. Safe mode on a fix timeout is the
:class:`~fovmpc.controller.Controller`'s own. The configuration is published on ``FOVMPC_CONFIG`` at
start-up and once a second.

A driving ground robot (``FOVMPC_ROBOT``): each tick's telemetry says which robot regime the tick was in
(:class:`~fovmpc.estimation.moving_reference.RobotRegime`: none yet, live prediction, odometry from the last
reading once the readings stop, stale → the controller brakes after ``prediction.timeout_s``), the age of the
last accepted reading, and what was refused — on arrival by reason (undecodable, non-finite, out of range,
future, signature) and by the controller's checks (non-finite, time going back, jumps, plans of the wrong
length).
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..constraints import barrier_of
from ..controller import Controller, ControllerConfig, ControllerOutput
from ..estimation.moving_reference import REJECTIONS, RobotRegime
from ..sensors.base import ImuReading, PositionFix, RobotReading
from ..vehicle.ground_robot import rotation_z
from . import messages as msgs
from .clock import Ticker
from .lockstep import CLOCKS, UtimeBuckets
from .plans import PLAN_WAIT_S, PlanBook
from .fovmpc_lcm import (attitude_command_t, controller_config_t, controller_telemetry_t, imu_t, position_fix_t,
                         robot_state_t)
from .signing import Signer, Verifier
from .transport import Bus

__all__ = ["ROBOT_COUNTS", "ControllerNode", "ControllerNodeStats", "first_position", "telemetry_message", "warm_up"]


@dataclass(frozen=True)
class ControllerNodeStats:
    """What a controller node did.

    Attributes
    ----------
    ticks : int
        Ticks run (commands published).
    deadline_misses : int
        Ticks that ended after their deadline, plus skipped ticks.
    skipped : int
        Releases skipped after overruns.
    fixes : int
        Fixes received.
    fixes_superseded : int
        Fixes and IMU samples never looked at because a newer one arrived before the tick (coalesced).
    safe_mode_ticks : int
        Ticks in safe mode.
    rejected : int
        Messages refused on arrival (all channels; :class:`~fovmpc.realtime.messages.Inbox`).
    gated : int
        Fixes and IMU samples refused by the controller's gates.
    robot_received : int
        Ground-robot messages received.
    robot_refused : int
        Robot messages refused on arrival plus readings and plans the controller refused.
    robot_stale_ticks : int
        Ticks with the robot's readings stale (the controller braking for want of them).
    plans_accepted, plans_refused : int
        A team's vehicle: neighbours' plans taken, and refused (:mod:`fovmpc.realtime.plans`).
    neighbours_silent : int
        A team's vehicle: times a neighbour's due plan did not come.
    """

    ticks: int
    deadline_misses: int
    skipped: int
    fixes: int
    fixes_superseded: int
    safe_mode_ticks: int
    rejected: int = 0
    gated: int = 0
    robot_received: int = 0
    robot_refused: int = 0
    robot_stale_ticks: int = 0
    plans_accepted: int = 0
    plans_refused: int = 0
    neighbours_silent: int = 0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if getattr(self, name) < 0:
                raise ValueError(f"ControllerNodeStats.{name} must be ≥ 0, got {getattr(self, name)!r}")


def warm_up(config: ControllerConfig, steps: int = 5) -> None:
    """Run a throw-away :class:`Controller` for ``steps`` steps so that the compiled kernels are loaded
    before the first real tick (the first call of a numba kernel costs 0.1–1 s, or a compile); then as many
    with a ground robot's readings (a robot standing at the origin), for the moving reference's path."""
    ref = np.asarray(config.mpc.reference, dtype=float)
    g = config.limits.g
    n = config.mpc.horizon
    for with_robot in (False, True):
        ctl = Controller(config)
        ctl.reset(ref)
        for k in range(steps):
            t = k * config.period_s
            robot = None
            if with_robot:
                robot = RobotReading(t, np.zeros(3), 0.0, 0.0, 0.0, plan_headings=np.zeros(n),
                                     plan_accelerations=np.zeros((n, 3)))
            ctl.step(t, PositionFix(t, ref + 0.01), ImuReading(t, np.array([0.0, 0.0, g]), np.zeros(3), np.zeros(3)),
                     robot)


class _Barrier:
    """``φ_x(x) + φ_u(u)`` of Eq. (7) for the telemetry."""

    def __init__(self, config: ControllerConfig) -> None:
        self.mpc = config.mpc

    def __call__(self, out: ControllerOutput) -> float:
        return float(barrier_of(self.mpc, out.state, out.u))


ROBOT_COUNTS = ("robot_received", "robot_rejected_decode", "robot_rejected_nonfinite", "robot_rejected_range",
                "robot_rejected_future", "robot_rejected_signature",
                *(f"robot_refused_{r}" for r in REJECTIONS))
"""The robot counters of :class:`controller_telemetry_t`, in the order :func:`telemetry_message` takes them."""

_ARRIVAL_REASONS = {"decode": "decode", "unknown-channel": "decode", "non-finite": "nonfinite", "range": "range",
                    "future": "future", "unsigned": "signature", "bad-signature": "signature",
                    "replayed": "signature", "stale-signature": "signature"}


def telemetry_message(
    out: ControllerOutput,
    *,
    utime: int,
    session: int,
    tick: int,
    tick_utime: int,
    fix_utime: int,
    imu_utime: int,
    fix_receive_utime: int,
    reset: tuple[np.ndarray, np.ndarray] | None,
    step_time_us: int,
    release_delay_us: int,
    barrier: float,
    deadline_misses: int,
    counts: tuple[int, int, int, int, int, int] = (0, 0, 0, 0, 0, 0),
    robot_utime: int = 0,
    robot_regime: RobotRegime = RobotRegime.NONE,
    robot_age: float = math.nan,
    robot_counts: tuple[int, ...] = (0,) * len(ROBOT_COUNTS),
) -> controller_telemetry_t:
    """Fill a :class:`controller_telemetry_t` from one :class:`ControllerOutput` (times in µs; ``robot_counts``
    in the order of :data:`ROBOT_COUNTS`)."""
    m = controller_telemetry_t()
    m.utime = int(utime)
    m.session = int(session)
    m.tick = int(tick)
    m.tick_utime = int(tick_utime)
    m.fix_utime = int(fix_utime)
    m.imu_utime = int(imu_utime)
    m.fix_receive_utime = int(fix_receive_utime)
    m.reset = reset is not None
    if reset is not None:
        m.reset_position = [float(v) for v in reset[0]]
        m.reset_velocity = [float(v) for v in reset[1]]
    ctl = out.control
    if ctl is None:
        m.solver_status = msgs.NO_SOLVE
        m.iterations = 0
        m.solve_time_us = 0
        m.fallback = False
    else:
        m.solver_status = int(ctl.solve.status)
        m.iterations = int(ctl.solve.iterations)
        m.solve_time_us = int(round(ctl.solve.solve_time_s * 1e6))
        m.fallback = bool(ctl.fallback)
    m.step_time_us = int(step_time_us)
    m.release_delay_us = int(release_delay_us)
    m.barrier = float(barrier)
    m.safe_mode = bool(out.safe_mode)
    m.regime = int(out.regime)
    m.tightening = float(out.tightening_m)
    m.clipped = ctl is not None and bool(ctl.clipped)
    m.fix_age = float(out.fix_age_s)
    m.u = [float(v) for v in out.u]
    m.position_estimate = [float(v) for v in out.position_estimate]
    m.velocity_estimate = [float(v) for v in out.velocity_estimate]
    d = np.zeros(9)
    d[: np.size(out.disturbance)] = np.ravel(out.disturbance)[:9]
    m.disturbance = [float(v) for v in d]
    m.mpc_state = [float(v) for v in np.ravel(out.state)[:9]]
    m.separation_rows = int(out.separation_rows)
    m.separation_recovering = int(out.separation_recovering)
    m.deadline_misses = int(deadline_misses)
    (m.rejected_fix, m.rejected_imu, m.gated_fix, m.gated_imu, m.reacquisitions, m.coalesced) = (int(c) for c in counts)
    m.robot_utime = int(robot_utime)
    m.robot_regime = int(robot_regime)
    m.robot_age = float(robot_age) if math.isfinite(robot_age) else math.nan
    if len(robot_counts) != len(ROBOT_COUNTS):
        raise ValueError(f"robot_counts must have {len(ROBOT_COUNTS)} entries, got {len(robot_counts)}")
    for name, c in zip(ROBOT_COUNTS, robot_counts):
        setattr(m, name, int(c))
    m.signature = bytes(6)  # unsigned until a Signer fills it
    return m


def first_position(fix: PositionFix, robot: robot_state_t | None) -> np.ndarray:
    """m, the world position of the node's first fix (for ``Controller.reset``): a camera-frame fix ``c`` is
    ``p_c + R_z(θ) c`` with the pose ``p_c = (x, y, 0) + R_z(θ) d``, ``θ`` of the robot's reading ``robot``
    (its time, not the fix's: a guess the filter corrects).

    Raises
    ------
    ValueError
        A camera-frame fix without a robot reading.
    """
    c = np.array(fix.position, dtype=float)
    if fix.frame != "camera":
        return c
    if robot is None:
        raise ValueError("a camera-frame fix needs a robot reading to be placed in the world")
    R = rotation_z(float(robot.heading))
    return np.array([robot.x, robot.y, 0.0]) + R @ (np.array(robot.camera_offset, dtype=float) + c)


class ControllerNode:
    """The controller node.

    Parameters
    ----------
    url : str
        LCM URL (:func:`~fovmpc.realtime.transport.check_url`).
    config : ControllerConfig
    config_text : str
        The settings file's text, published on ``FOVMPC_CONFIG`` for replays (``""``: defaults).
    phase_s : float
        s between a fix's time stamp and the tick that consumes it (sets ``t0``), ``0 ≤ phase_s < T``.
        Default half a period at 100 Hz: a fix may take up to 5 ms from the sensor to this node and still
        be used by the next tick.
    key : bytes, optional
        The bus key (:mod:`fovmpc.realtime.signing`): fixes, IMU samples, robot readings and lockstep ticks
        must be signed with it; commands and telemetry are signed. None: signing off.
    clock : {"realtime", "lockstep"}
        ``"realtime"``: ticks on the monotonic clock (above). ``"lockstep"``: one tick per
        :class:`~fovmpc.realtime.fovmpc_lcm.lockstep_tick_t` from the simulator, at its simulated time, with
        exactly the readings it names (:mod:`fovmpc.realtime.lockstep`); no wall clock decides anything.
    vehicle : int, optional
        A team's vehicle (docs/teams.md "Over the bus"; lockstep only): this node's channels are vehicle
        ``vehicle``'s (:class:`~fovmpc.realtime.messages.Channels`), its controller has that id, it publishes its
        plan on ``FOVMPC_PLAN`` and steps with its neighbours' (:mod:`fovmpc.realtime.plans`). ``config`` must
        have ``separation``.
    team_size : int
        Vehicles in the team (with ``vehicle``).

    Notes
    -----
    Flood-proof loop: the LCM callbacks only keep the raw bytes of the newest few messages per channel;
    at each tick the newest one that passes the checks (:class:`~fovmpc.realtime.messages.Inbox`) is
    used and the older ones are dropped unread (counted as coalesced), so the work per tick is bounded
    whatever arrives.
    """

    _KEEP = 4  # raw messages kept per channel between ticks

    def __init__(self, url: str, config: ControllerConfig, config_text: str = "", phase_s: float = 0.005,
                 key: bytes | None = None, clock: str = "realtime", vehicle: int | None = None,
                 team_size: int = 1) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"ControllerNode.clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if vehicle is not None and clock != "lockstep":
            raise ValueError("ControllerNode.vehicle: a team's controller node runs with clock 'lockstep' (the "
                             "real-time team is not built)")
        if vehicle is not None and config.separation is None:
            raise ValueError("ControllerNode.vehicle needs ControllerConfig.separation (a team scenario's)")
        self.ch = msgs.Channels(vehicle)
        self.vehicle = vehicle
        self.clock = clock
        self.url = url
        self.config = config
        self.config_text = config_text
        self.period_ns = int(round(1e9 / config.rate_hz / 1000.0)) * 1000  # whole µs
        if not 0.0 <= phase_s < self.period_ns * 1e-9:
            raise ValueError(f"phase_s must be in [0, {self.period_ns * 1e-9:g}) s, got {phase_s!r}")
        self.phase_ns = int(round(phase_s * 1e6)) * 1000
        self.inbox = msgs.Inbox(Verifier(key))
        self._signer = None if key is None else Signer(key, os.getpid() & 0x7FFFFFFF or 1)
        self._fix_raw: deque[tuple[bytes, int]] = deque(maxlen=self._KEEP)
        self._imu_raw: deque[tuple[bytes, int]] = deque(maxlen=self._KEEP)
        self._robot_raw: deque[tuple[bytes, int]] = deque(maxlen=self._KEEP)
        self._robots = 0
        self._fixes = 0
        self._superseded = 0
        self.plans: PlanBook | None = None
        if vehicle is not None and config.separation is not None:
            self.plans = PlanBook(vehicle, team_size, config.separation, config.period_s, self.inbox)

    # ------------------------------------------------------------------ LCM callbacks (raw bytes only)
    def _on_fix(self, channel: str, data: bytes) -> None:
        self._fixes += 1
        if not self.inbox.plausible(channel, data):
            return
        if len(self._fix_raw) == self._KEEP:
            self._superseded += 1
        self._fix_raw.append((data, msgs.monotonic_utime()))

    def _on_imu(self, channel: str, data: bytes) -> None:
        if not self.inbox.plausible(channel, data):
            return
        if len(self._imu_raw) == self._KEEP:
            self._superseded += 1
        self._imu_raw.append((data, 0))

    def _on_robot(self, channel: str, data: bytes) -> None:
        self._robots += 1
        if not self.inbox.plausible(channel, data):
            return
        if len(self._robot_raw) == self._KEEP:
            self._superseded += 1
        self._robot_raw.append((data, 0))

    def _take(self, raw: deque[tuple[bytes, int]], channel: str) -> tuple[Any, int]:
        """The newest acceptable message of ``raw`` (and when it arrived), newest first, at most
        ``_KEEP`` checks; empties ``raw``."""
        got, rx = None, 0
        while raw:
            data, when = raw.pop()
            if got is None:
                got = self.inbox.receive(channel, data)
                rx = when
            else:
                self._superseded += 1
        return got, rx

    def _config_message(self, session: int) -> bytes:
        m = controller_config_t()
        m.utime = msgs.monotonic_utime()
        m.session = session
        m.rate_hz = float(self.config.rate_hz)
        m.toml = self.config_text
        return m.encode()

    # ------------------------------------------------------------------ main loop
    def run(self, stop: Callable[[], bool], duration_s: float | None = None,
            on_ready: Callable[[], None] | None = None, bus: Bus | None = None) -> ControllerNodeStats:
        """Run until ``stop()`` is true (checked at least once a period) or for ``duration_s`` s of ticks.

        Parameters
        ----------
        stop : callable
            Returns True to end the loop (e.g. set by a SIGINT/SIGTERM handler).
        duration_s : float, optional
            s after the first tick to stop by itself.
        on_ready : callable, optional
            Called once the node is warmed up and subscribed.
        bus : Bus, optional
            The bus to use (default: a new one on ``url``); e.g. one ``memq://`` bus shared with the test that
            feeds the node.
        """
        lc = Bus(self.url) if bus is None else bus
        if self.clock == "lockstep":
            return self._run_lockstep(stop, lc, on_ready)
        session = msgs.monotonic_utime()
        lc.subscribe(self.ch.position, self._on_fix)
        lc.subscribe(self.ch.imu, self._on_imu)
        lc.subscribe(self.ch.robot, self._on_robot)
        pump = lc.pump

        warm_up(self.config)
        controller = Controller(self.config)
        barrier = _Barrier(self.config)
        gc.collect()
        gc.freeze()  # what exists now is never scanned again: shorter collections in the loop

        config_bytes = self._config_message(session)
        lc.publish(self.ch.config, config_bytes)
        next_config_ns = time.monotonic_ns() + 1_000_000_000
        if on_ready is not None:
            on_ready()

        # ---- wait for the first acceptable fix (and, for a camera-frame one, the first robot reading)
        first_fix: position_fix_t | None = None
        first_robot: robot_state_t | None = None
        first_rx = 0
        while first_fix is None or (first_fix.camera_frame and first_robot is None):
            if stop():
                return self._stats(None, 0, 0, controller)
            pump(0.05)
            if self._fix_raw:
                got, rx = self._take(self._fix_raw, self.ch.position)
                if got is not None:
                    first_fix, first_rx = got, rx
            if self._robot_raw:
                got_robot = self._take(self._robot_raw, self.ch.robot)[0]
                if got_robot is not None:
                    first_robot = got_robot
            if time.monotonic_ns() >= next_config_ns:
                lc.publish(self.ch.config, self._config_message(session))
                next_config_ns += 1_000_000_000
        period = self.period_ns
        t0 = first_fix.utime * 1000 + self.phase_ns
        now = time.monotonic_ns()
        if t0 <= now:
            t0 += ((now - t0) // period + 1) * period
        ticker = Ticker(period, start_ns=t0)
        end_ns = None if duration_s is None else t0 + int(duration_s * 1e9)
        ticks = 0
        safe_ticks = 0
        stale_ticks = 0
        mref = controller.robot
        last_fix_utime = 0
        zero3 = np.zeros(3)
        first = True

        while not stop():
            release = ticker.release_ns  # a flood never runs the callbacks past the release (Bus.pump)
            rel = ticker.wait(lambda timeout_s: pump(timeout_s, 64, release))
            if stop() or (end_ns is not None and rel.release_ns >= end_ns):
                break
            fix_msg, fix_rx = self._take(self._fix_raw, self.ch.position)
            imu_msg, _ = self._take(self._imu_raw, self.ch.imu)
            robot_msg, _ = self._take(self._robot_raw, self.ch.robot)
            if first and fix_msg is None:  # the first tick starts from the first acceptable fix
                fix_msg, fix_rx = first_fix, first_rx
            if first and robot_msg is None:
                robot_msg = first_robot
            tick_utime = rel.release_ns // 1000
            fix = msgs.fix_from_lcm(fix_msg) if fix_msg is not None else None
            imu = msgs.imu_from_lcm(imu_msg) if imu_msg is not None else None
            robot = msgs.robot_from_lcm(robot_msg) if robot_msg is not None else None
            reset = None
            if first:
                if fix is None:  # unreachable: the wait above ends with a fix pending and nothing clears it
                    raise RuntimeError("controller node: no position fix at the first tick")
                reset = (first_position(fix, robot_msg), zero3.copy())
                controller.reset(reset[0], reset[1])
                first = False
            now_s = msgs.utime_to_s(tick_utime)
            t_step = time.perf_counter_ns()
            out = controller.step(now_s, fix, imu, robot)
            step_us = (time.perf_counter_ns() - t_step) // 1000
            regime = mref.regime(now_s)
            stale_ticks += int(regime is RobotRegime.STALE)
            if fix_msg is not None:
                last_fix_utime = fix_msg.utime
            status = msgs.NO_SOLVE if out.control is None else int(out.control.solve.status)
            cmd_utime = msgs.monotonic_utime()
            info = msgs.CommandInfo(
                utime=cmd_utime, fix_utime=last_fix_utime, tick=rel.tick, session=session,
                status=status, safe_mode=out.safe_mode,
            )
            cmd_msg = msgs.command_to_lcm(out.command, info)
            signer = self._signer
            lc.publish(self.ch.command,
                       cmd_msg.encode() if signer is None else signer.sign(self.ch.command, cmd_msg))
            ticker.complete(cmd_utime * 1000)
            ticks += 1
            safe_ticks += int(out.safe_mode)
            tele = telemetry_message(
                out,
                utime=msgs.monotonic_utime(),
                session=session,
                tick=rel.tick,
                tick_utime=tick_utime,
                fix_utime=0 if fix_msg is None else fix_msg.utime,
                imu_utime=0 if imu_msg is None else imu_msg.utime,
                fix_receive_utime=0 if fix_msg is None else fix_rx,
                reset=reset,
                step_time_us=step_us,
                release_delay_us=rel.delay_ns // 1000,
                barrier=barrier(out),
                deadline_misses=ticker.misses,
                counts=self._counts(controller),
                robot_utime=0 if robot_msg is None else robot_msg.utime,
                robot_regime=regime,
                robot_age=mref.age(now_s),
                robot_counts=self._robot_counts(controller),
            )
            self._publish_telemetry(lc, tele)
            if time.monotonic_ns() >= next_config_ns:
                lc.publish(self.ch.config, self._config_message(session))
                next_config_ns += 1_000_000_000
        return self._stats(ticker, ticks, safe_ticks, controller, stale_ticks)

    # ------------------------------------------------------------------ lockstep
    def _run_lockstep(self, stop: Callable[[], bool], lc: Bus,
                      on_ready: Callable[[], None] | None) -> ControllerNodeStats:
        """One tick per tick message of the simulator (:mod:`fovmpc.realtime.lockstep`), until ``stop()``."""
        session = msgs.monotonic_utime()  # an id: a restarted node is a new session
        buckets = {ch: UtimeBuckets() for ch in (self.ch.position, self.ch.imu, self.ch.robot)}
        ticks_raw: deque[bytes] = deque(maxlen=self._KEEP)

        def keep(channel: str, data: bytes) -> None:
            if channel == self.ch.position:
                self._fixes += 1
            elif channel == self.ch.robot:
                self._robots += 1
            if self.inbox.plausible(channel, data):
                buckets[channel].add(data)

        def keep_tick(channel: str, data: bytes) -> None:
            if self.inbox.plausible(channel, data):
                ticks_raw.append(data)

        for ch in buckets:
            lc.subscribe(ch, keep)
        lc.subscribe(self.ch.tick, keep_tick)
        book = self.plans
        if book is not None:
            lc.subscribe(msgs.CHANNEL_PLAN, book.on_plan)
        warm_up(self.config)
        controller = Controller(self.config, vehicle_id=0 if self.vehicle is None else self.vehicle)
        barrier = _Barrier(self.config)
        lc.publish(self.ch.config, self._config_message(session))
        next_config_ns = time.monotonic_ns() + 1_000_000_000
        if on_ready is not None:
            on_ready()
        mref = controller.robot
        last_tick = -1
        last_answer: tuple[attitude_command_t, controller_telemetry_t] | None = None
        ticks = safe_ticks = stale_ticks = 0
        last_fix_utime = 0
        while not stop():
            lc.pump(0.05)
            if time.monotonic_ns() >= next_config_ns:  # for a recorder that joins late (not for the loop)
                lc.publish(self.ch.config, self._config_message(session))
                next_config_ns += 1_000_000_000
            while ticks_raw:
                tk = self.inbox.receive(self.ch.tick, ticks_raw.popleft())
                if tk is None:
                    continue
                if tk.tick == last_tick and last_answer is not None:  # the simulator asks again: same answer
                    self._publish_command(lc, last_answer[0])  # signed again: a new sequence number
                    self._publish_telemetry(lc, last_answer[1])
                    continue
                if tk.tick <= last_tick and not tk.reset:
                    continue  # an old tick (a replay that passed without signing): never stepped twice
                fix_msg = self._named(buckets[self.ch.position], self.ch.position, tk.fix_utime)
                imu_msg = self._named(buckets[self.ch.imu], self.ch.imu, tk.imu_utime)
                robot_msg = self._named(buckets[self.ch.robot], self.ch.robot, tk.robot_utime)
                fix = imu = robot = None
                if fix_msg is not None:
                    fix = dataclasses.replace(msgs.fix_from_lcm(fix_msg), time=float(tk.fix_time))
                    last_fix_utime = fix_msg.utime
                if imu_msg is not None:
                    imu = dataclasses.replace(msgs.imu_from_lcm(imu_msg), time=float(tk.imu_time))
                if robot_msg is not None:
                    robot = dataclasses.replace(msgs.robot_from_lcm(robot_msg), time=float(tk.robot_time))
                reset = None
                if tk.reset:
                    reset = (np.array(tk.reset_position, dtype=float), np.array(tk.reset_velocity, dtype=float))
                    controller.reset(reset[0], reset[1], time=float(tk.reset_time))
                now_s = float(tk.time)
                if book is None:
                    t_step = time.perf_counter_ns()
                    out = controller.step(now_s, fix, imu, robot)
                    step_us = (time.perf_counter_ns() - t_step) // 1000
                else:
                    nbs = self._await_plans(lc, book, int(tk.tick), now_s, stop)
                    t_step = time.perf_counter_ns()
                    out = controller.step(now_s, fix, imu, robot, neighbours=nbs)
                    step_us = (time.perf_counter_ns() - t_step) // 1000
                    if book.shares(int(tk.tick)):  # before the command: the bus delivers it before the next tick
                        self._publish_plan(lc, controller, tk)
                regime = mref.regime(now_s)
                stale_ticks += int(regime is RobotRegime.STALE)
                status = msgs.NO_SOLVE if out.control is None else int(out.control.solve.status)
                info = msgs.CommandInfo(utime=tk.utime, fix_utime=last_fix_utime, tick=tk.tick, session=session,
                                        status=status, safe_mode=out.safe_mode)
                cmd_msg = msgs.command_to_lcm(out.command, info)
                self._publish_command(lc, cmd_msg)
                tele = telemetry_message(
                    out, utime=tk.utime, session=session, tick=tk.tick, tick_utime=tk.utime,
                    fix_utime=0 if fix_msg is None else fix_msg.utime,
                    imu_utime=0 if imu_msg is None else imu_msg.utime,
                    fix_receive_utime=0 if fix_msg is None else tk.utime,
                    reset=reset, step_time_us=step_us, release_delay_us=0, barrier=barrier(out),
                    deadline_misses=0, counts=self._counts(controller),
                    robot_utime=0 if robot_msg is None else robot_msg.utime, robot_regime=regime,
                    robot_age=mref.age(now_s), robot_counts=self._robot_counts(controller),
                )
                self._publish_telemetry(lc, tele)
                last_tick, last_answer = tk.tick, (cmd_msg, tele)
                ticks += 1
                safe_ticks += int(out.safe_mode)
        self._superseded = sum(b.dropped for b in buckets.values())
        return ControllerNodeStats(
            ticks=ticks, deadline_misses=0, skipped=0, fixes=self._fixes, fixes_superseded=self._superseded,
            safe_mode_ticks=safe_ticks, rejected=self.inbox.rejections.total(),
            gated=sum(self._counts(controller)[2:4]), robot_received=self._robots,
            robot_refused=self.inbox.rejections.total(self.ch.robot) + controller.robot.rejected,
            robot_stale_ticks=stale_ticks,
            plans_accepted=0 if book is None else book.accepted,
            plans_refused=self.inbox.rejections.total(msgs.CHANNEL_PLAN),
            neighbours_silent=0 if book is None else book.silent_events,
        )

    def _await_plans(self, lc: Bus, book: PlanBook, k: int, t: float, stop: Callable[[], bool]) -> list[Any]:
        """The neighbours' plans for tick ``k`` (time ``t`` s): the due ones waited for up to
        :data:`~fovmpc.realtime.plans.PLAN_WAIT_S` s, the neighbours whose plan does not come marked silent."""
        book.drain()
        missing = book.missing(k, t)
        if missing:
            end = time.monotonic() + PLAN_WAIT_S
            while missing and time.monotonic() < end and not stop():
                lc.pump(0.01)
                book.drain()
                missing = book.missing(k, t)
            book.mark_silent(missing)
        return book.neighbours(k, t)

    def _publish_plan(self, lc: Bus, controller: Controller, tk: Any) -> None:
        m = msgs.plan_to_lcm(controller.shared_plan, int(tk.utime), int(tk.tick), float(tk.time))
        signer = self._signer
        lc.publish(msgs.CHANNEL_PLAN, m.encode() if signer is None else signer.sign(msgs.CHANNEL_PLAN, m))

    def _named(self, bucket: UtimeBuckets, channel: str, utime: int) -> Any:
        """The first acceptable message stamped ``utime`` (newest first), or None (``utime`` 0: none)."""
        if utime == 0:
            return None
        for data in bucket.take(utime):
            got = self.inbox.receive(channel, data)
            if got is not None:
                return got
        return None

    def _publish_command(self, lc: Bus, cmd_msg: attitude_command_t) -> None:
        signer = self._signer
        lc.publish(self.ch.command,
                   cmd_msg.encode() if signer is None else signer.sign(self.ch.command, cmd_msg))

    def _publish_telemetry(self, lc: Bus, tele: controller_telemetry_t) -> None:
        signer = self._signer
        lc.publish(self.ch.telemetry,
                   tele.encode() if signer is None else signer.sign(self.ch.telemetry, tele))

    def _robot_counts(self, controller: Controller) -> tuple[int, ...]:
        """The robot counters in the order of :data:`ROBOT_COUNTS`."""
        arrival = dict.fromkeys(("decode", "nonfinite", "range", "future", "signature"), 0)
        for reason, n in self.inbox.rejections.by_channel.get(self.ch.robot, {}).items():
            arrival[_ARRIVAL_REASONS.get(reason, "decode")] += n
        return (self._robots, *arrival.values(), *(controller.robot.rejected_by[r] for r in REJECTIONS))

    def _counts(self, controller: Controller) -> tuple[int, int, int, int, int, int]:
        rej = self.inbox.rejections
        return (rej.total(self.ch.position), rej.total(self.ch.imu),
                controller.fix_gate.total_refused + controller.fix_rejected,
                controller.imu_gate.total_refused + controller.imu_rejected,
                controller.fix_gate.reacquisitions, self._superseded)

    def _stats(self, ticker: Ticker | None, ticks: int, safe_ticks: int,
               controller: Controller, robot_stale_ticks: int = 0) -> ControllerNodeStats:
        return ControllerNodeStats(
            ticks=ticks,
            deadline_misses=0 if ticker is None else ticker.misses,
            skipped=0 if ticker is None else ticker.skipped,
            fixes=self._fixes,
            fixes_superseded=self._superseded,
            safe_mode_ticks=safe_ticks,
            rejected=self.inbox.rejections.total(),
            gated=sum(self._counts(controller)[2:4]),
            robot_received=self._robots,
            robot_refused=self.inbox.rejections.total(self.ch.robot) + controller.robot.rejected,
            robot_stale_ticks=robot_stale_ticks,
        )
