"""Lockstep over the bus (``--clock lockstep``): the simulator waits for the controller's answer to every tick.

As in PX4's SITL and AirSim, simulated time advances only when the controller has answered, so a run does not
depend on the machine's speed: it may go faster or slower than real time, and it gives ``fovmpc run``'s record
bit for bit. Per tick ``k`` (simulated time ``t = k·T``):

1. the simulator runs the offline loop's own step (:func:`fovmpc.runs.loop.vehicle_step`, inside
   :func:`fovmpc.runs.loop.run_vehicle`): the step's pushes, the sensors, the sensor faults; the controller it
   calls is a :class:`RemoteController`, which publishes the tick's fix, IMU sample and robot reading stamped
   with simulated time, then a :class:`~fovmpc.realtime.fovmpc_lcm.lockstep_tick_t` naming them (with their
   exact times in s, and at tick 0 the state to reset to);
2. the controller node (:meth:`~fovmpc.realtime.controller_node.ControllerNode.run`, ``clock="lockstep"``)
   takes exactly the messages the tick names, runs ``Controller.step`` at the tick's time and publishes the
   command and the telemetry of tick ``k``, both signed (the telemetry carries what the run's record holds:
   a third party's would corrupt it);
3. the simulator waits for both, each verified (refusals counted per channel; no wall clock decides anything:
   only a watchdog, ``timeout_s``, ends the run when no answer comes — the controller died), and steps the
   plant with the command.

Time stamps: every ``utime`` of a lockstep run is simulated time, ``LOCKSTEP_EPOCH_US + round(t·10⁶)`` µs (the
epoch keeps ``0`` meaning "none"); modelled latencies are in simulated time (a command acts on the step it
answers, as offline). The controller is handed the exact floats of the offline loop (the tick message carries
them), so the two runs agree to the last bit.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from ..constraints import barrier_of
from ..controller import ControllerConfig, ControllerOutput, Regime
from ..sensors.base import ImuReading, PositionFix, RobotReading
from ..solver import ControlResult, FallbackReason, SolveResult, SolveStatus
from . import messages as msgs
from .fovmpc_lcm import attitude_command_t, controller_telemetry_t, lockstep_tick_t
from .transport import Bus

__all__ = ["CLOCKS", "LOCKSTEP_EPOCH_US", "LockstepStopped", "LockstepTimeout", "RemoteController", "UtimeBuckets",
           "peek_utime", "sim_utime"]

CLOCKS = ("realtime", "lockstep")
"""The two clocks of the real-time nodes and ``fovmpc hil``."""
LOCKSTEP_EPOCH_US = 1_000_000
"""µs, the ``utime`` of simulated time 0 in a lockstep run."""
RESEND_S = 1.0
"""s without an answer after which the simulator publishes a tick again (a controller that subscribed late)."""


class LockstepTimeout(RuntimeError):
    """No answer from the controller within the timeout (it died, or never came up)."""


class LockstepStopped(RuntimeError):
    """The simulator was asked to stop while it waited for an answer."""


def sim_utime(t: float) -> int:
    """µs, the ``utime`` of simulated time ``t`` s in a lockstep run."""
    return LOCKSTEP_EPOCH_US + msgs.s_to_utime(t)


def peek_utime(data: bytes) -> int | None:
    """The ``utime`` of an encoded fix, IMU sample, robot reading or tick (the first field, after the 8-byte
    fingerprint), without decoding the rest; None when too short."""
    if len(data) < 16:
        return None
    return int.from_bytes(data[8:16], "big", signed=True)


class UtimeBuckets:
    """Raw messages of one channel kept by their ``utime`` (peeked, not decoded), for the lockstep controller:
    at each tick it takes the one message the tick names. Bounded: ``stamps`` newest stamps, ``per_stamp``
    newest messages each (replays of one message share its stamp); older ones are dropped unread and counted.
    """

    def __init__(self, stamps: int = 8, per_stamp: int = 2) -> None:
        self.stamps = int(stamps)
        self.per_stamp = int(per_stamp)
        self._by: dict[int, deque[bytes]] = {}
        self.dropped = 0

    def add(self, data: bytes) -> None:
        """Keep ``data`` under its stamp (one without a readable stamp is dropped)."""
        u = peek_utime(data)
        if u is None:
            self.dropped += 1
            return
        q = self._by.get(u)
        if q is None:
            if len(self._by) >= self.stamps:
                oldest = min(self._by)
                if u < oldest:  # older than everything kept: never the one a tick will name
                    self.dropped += 1
                    return
                self.dropped += len(self._by.pop(oldest))
            q = self._by[u] = deque(maxlen=self.per_stamp)
        elif len(q) == q.maxlen:
            self.dropped += 1
        q.append(data)

    def take(self, utime: int) -> list[bytes]:
        """The messages stamped ``utime``, newest first; every message stamped ``≤ utime`` is forgotten."""
        got = list(reversed(self._by.pop(utime, ())))
        for u in [u for u in self._by if u < utime]:
            self.dropped += len(self._by.pop(u))
        return got

    def __len__(self) -> int:
        return sum(len(q) for q in self._by.values())


def output_from_messages(t: float, cmd: attitude_command_t, tele: controller_telemetry_t) -> ControllerOutput:
    """The :class:`ControllerOutput` of a remote tick, from its command and telemetry (what a run record
    reads: the command, the input, the estimates, the MPC state, the disturbance estimate, the solve's status,
    iterations, time and fallback, safe mode, regime; the solve's plan is not sent)."""
    u = np.array(tele.u, dtype=float)
    control = None
    if tele.solver_status != msgs.NO_SOLVE:
        solve = SolveResult(np.zeros((0, 3)), np.zeros((0, 9)), np.zeros((0, 9)), SolveStatus(tele.solver_status),
                            int(tele.iterations), math.nan, 0, tele.solve_time_us * 1e-6)
        # the telemetry says whether, not why: a fallback is reported as a failed solve
        reason = FallbackReason.SOLVER_FAILED if tele.fallback else FallbackReason.NONE
        control = ControlResult(u, solve, bool(tele.fallback), reason, 0, bool(tele.clipped))
    return ControllerOutput(
        time=float(t),
        command=msgs.command_from_lcm(cmd),
        u=u,
        control=control,
        position_estimate=np.array(tele.position_estimate, dtype=float),
        velocity_estimate=np.array(tele.velocity_estimate, dtype=float),
        state=np.array(tele.mpc_state, dtype=float),
        disturbance=np.array(tele.disturbance, dtype=float),
        fix_age_s=float(tele.fix_age),
        safe_mode=bool(tele.safe_mode),
        regime=Regime(int(tele.regime)),
        tightening_m=float(tele.tightening),
        separation_rows=int(tele.separation_rows),
        separation_recovering=int(tele.separation_recovering),
    )


class RemoteController:
    """The controller on the other side of the bus, for the offline loop (:func:`fovmpc.runs.loop.run_vehicle`).

    Parameters
    ----------
    bus : Bus
        Subscribed here to commands and telemetry.
    config : ControllerConfig
        The controller's settings (its MPC scores the record's barrier, as offline).
    inbox : Inbox
        Checks the commands (signature, range) and the telemetry (signature) and counts refusals per channel.
    encode : callable
        ``encode(channel, msg) -> bytes`` (signs when the bus is signed).
    timeout_s : float
        s of wall time to wait for an answer before :class:`LockstepTimeout`.
    stop : callable, optional
        Returns True to give up waiting (:class:`LockstepStopped`).
    channels : Channels, optional
        The vehicle's channels (a team's vehicle, :class:`~fovmpc.realtime.messages.Channels`; default the single
        vehicle's).
    """

    _KEEP = 16  # raw messages kept per channel while waiting (others are dropped unread)

    def __init__(self, bus: Bus, config: ControllerConfig, inbox: msgs.Inbox, encode: Callable[[str, Any], bytes],
                 timeout_s: float = 10.0, stop: Callable[[], bool] | None = None,
                 channels: msgs.Channels | None = None) -> None:
        if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"RemoteController.timeout_s must be a positive number of s, got {timeout_s!r}")
        self.bus = bus
        self.config = config
        self.inbox = inbox
        self.encode = encode
        self.timeout_s = float(timeout_s)
        self.stop = stop if stop is not None else (lambda: False)
        self.ch = channels if channels is not None else msgs.Channels()
        self._cmd_raw: deque[bytes] = deque(maxlen=self._KEEP)
        self._tele_raw: deque[bytes] = deque(maxlen=self._KEEP)
        self._reset: tuple[np.ndarray, np.ndarray, float] | None = None
        self.tick = 0
        self.commands = 0
        self.resends = 0
        self.wait_s = 0.0
        """s of wall time spent waiting for the controller's answers."""
        bus.subscribe(self.ch.command, self._on_command)
        bus.subscribe(self.ch.telemetry, self._on_telemetry)

    def _on_command(self, channel: str, data: bytes) -> None:
        self.commands += 1
        if self.inbox.plausible(channel, data):
            self._cmd_raw.append(data)

    def _on_telemetry(self, channel: str, data: bytes) -> None:
        if self.inbox.plausible(channel, data):
            self._tele_raw.append(data)

    # ------------------------------------------------------------------ ControllerLike
    def reset(self, position: Any, velocity: Any = None, time: float | None = None) -> None:
        """Sent with the next tick: the controller resets to ``position`` (3,) m, ``velocity`` (3,) m/s at
        ``time`` s (default 0)."""
        v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
        self._reset = (np.asarray(position, dtype=float).copy(), v.copy(), 0.0 if time is None else float(time))

    def barrier(self, x: Any, u: Any) -> Any:
        """``φ_x(x) + φ_u(u)`` of Eq. (7) with the controller's MPC settings."""
        return barrier_of(self.config.mpc, x, u)

    def step(self, t: float, fix: PositionFix | None, imu: ImuReading | None,
             robot: RobotReading | None = None) -> ControllerOutput:
        """Publish tick ``k``'s readings and the tick message; wait for the controller's command and
        telemetry of tick ``k``.

        Raises
        ------
        LockstepTimeout
            No answer within ``timeout_s`` s.
        LockstepStopped
            ``stop()`` became true while waiting.
        """
        k = self.tick
        tick = self._tick_message(k, t, fix, imu, robot)
        self._publish(tick, fix, imu, robot)
        start = time.monotonic()
        deadline = start + self.timeout_s
        resend = start + RESEND_S
        cmd: attitude_command_t | None = None
        tele: controller_telemetry_t | None = None
        while True:
            while self._cmd_raw and cmd is None:
                got = self.inbox.receive(self.ch.command, self._cmd_raw.popleft())
                if got is not None and got.tick == k:
                    cmd = got
            if cmd is not None:
                while self._tele_raw and tele is None:
                    # checked as the commands are: a third party's telemetry (unsigned, forged, replayed) is
                    # refused and counted, never written into the run's record
                    m = self.inbox.receive(self.ch.telemetry, self._tele_raw.popleft())
                    if m is not None and m.tick == k and m.session == cmd.session:
                        tele = m
            if cmd is not None and tele is not None:
                break
            now = time.monotonic()
            if self.stop():
                raise LockstepStopped(f"stopped while waiting for the answer to tick {k}")
            if now >= deadline:
                raise LockstepTimeout(f"lockstep: no answer from the controller to tick {k} (t = {t:.3f} s) within "
                                      f"{self.timeout_s:g} s; is the controller node running?")
            if now >= resend:  # a controller that was not listening yet: publish the tick again
                self._publish(tick, fix, imu, robot)
                self.resends += 1
                resend = now + RESEND_S
            self.bus.pump(min(0.05, deadline - now))
        self.wait_s += time.monotonic() - start
        self.tick += 1
        self._reset = None
        return output_from_messages(t, cmd, tele)

    # ------------------------------------------------------------------ messages
    def _tick_message(self, k: int, t: float, fix: PositionFix | None, imu: ImuReading | None,
                      robot: RobotReading | None) -> lockstep_tick_t:
        m = lockstep_tick_t()
        m.utime = sim_utime(t)
        m.tick = k
        m.time = float(t)
        m.fix_utime, m.fix_time = (0, 0.0) if fix is None else (sim_utime(fix.time), float(fix.time))
        m.imu_utime, m.imu_time = (0, 0.0) if imu is None else (sim_utime(imu.time), float(imu.time))
        m.robot_utime, m.robot_time = (0, 0.0) if robot is None else (sim_utime(robot.time), float(robot.time))
        m.reset = self._reset is not None
        if self._reset is not None:
            m.reset_position = [float(v) for v in self._reset[0]]
            m.reset_velocity = [float(v) for v in self._reset[1]]
            m.reset_time = self._reset[2]
        m.signature = bytes(6)
        return m

    def _publish(self, tick: lockstep_tick_t, fix: PositionFix | None, imu: ImuReading | None,
                 robot: RobotReading | None) -> None:
        bus, enc, ch = self.bus, self.encode, self.ch
        if fix is not None:
            fm = msgs.fix_to_lcm(fix)
            fm.utime = tick.fix_utime
            bus.publish(ch.position, enc(ch.position, fm))
        if imu is not None:
            im = msgs.imu_to_lcm(imu)
            im.utime = tick.imu_utime
            bus.publish(ch.imu, enc(ch.imu, im))
        if robot is not None:
            rm = msgs.robot_to_lcm(robot)
            rm.utime = tick.robot_utime
            bus.publish(ch.robot, enc(ch.robot, rm))
        bus.publish(ch.tick, enc(ch.tick, tick))
