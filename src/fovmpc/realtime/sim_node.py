"""The RotorPy simulator as an LCM node, paced in real time.

The node flies the world of a scenario file — the same file ``fovmpc run`` reads, built by the same
builder (:func:`fovmpc.world.build.build_world`, with the ``[realtime]`` table's physics step, rate,
aerodynamics and camera-FOV fixes): the same plant disturbances, sensor models, seeds and pushes (impulses
and hand pushes) as offline.

Step ``k`` is released at ``t0 + k·T`` on the monotonic clock (absolute deadlines); simulated time is
``k·T``, so simulated and wall time never drift apart. At each release, as in the offline loop
(:func:`fovmpc.runs.loop.vehicle_step`):

1. the pushes of ``[k·T, (k+1)·T)`` act on the plant; its state is measured and the fix and IMU sample are
   published at once, stamped ``t0 + k·T`` (their measurement instant);
2. the newest acceptable command received since the last step is latched (before the first one: level
   attitude, hover thrust); commands are checked on arrival (:class:`~fovmpc.realtime.messages.Inbox`:
   undecodable, non-finite, out of range, and — with a key — unsigned, mis-signed or replayed ones are
   refused and counted). When no command was accepted for ``FailsafeConfig.timeout_s`` the simulated
   bridge brakes to a hover on its own, and descends after ``descend_after_s``
   (:mod:`fovmpc.vehicle.failsafe`). The true state is published on ``FOVMPC_TRUTH``;
3. the plant is advanced to ``(k + 1)·T`` with the latched command (zero-order hold), and the driving ground
   robot with it.

With a ``[robot]`` the robot drives beside the plant, as offline: its reading (odometry, and its plan when the
controller predicts with ``plan``) is published on ``FOVMPC_ROBOT`` with the step's measurements, stamped with
its time, at ``realtime.robot_rate_hz`` (default every step; after skipped releases at the next step, and
the next one a full robot period after it);
camera-frame fixes go out with ``camera_frame`` set; the truth carries the robot's pose and ``inside_fov`` is
judged in the moving camera frame.

When the node is late, the releases already past are skipped and the plant catches up with the held command,
one step of ``T`` per missed release (never one long step: RotorPy's integration diverges on those), so
simulated time stays equal to wall time since ``t0``; beyond ``max_catchup`` missed releases (0.1 s) the node
declares an overrun, counts it and re-anchors its clock instead (the missed time is not simulated).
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

from ..runs.log import RunLog
from ..runs.loop import run_info, run_vehicle
from ..runs.scenario import Scenario
from ..sensors.camera import camera_frame
from ..sensors.faults import SensorFault, apply_fix_faults, apply_imu_faults, apply_robot_faults
from ..vehicle.attitude import euler_zyx
from ..vehicle.base import GRAVITY, AttitudeCommand
from ..vehicle.failsafe import Failsafe, FailsafeConfig, FailsafeState
from ..vision.render import camera_frame_state
from ..world.build import World, vision_sensor
from ..world.spec import VisionSpec
from ..world.vision_sensor import FrameClock, VisionSensor, robot_pose
from . import messages as msgs
from .clock import Release, Ticker
from .lockstep import CLOCKS, RESEND_S, LockstepStopped, LockstepTimeout, RemoteController, sim_utime
from .fovmpc_lcm import attitude_command_t, sim_truth_t
from .signing import Signer, Verifier
from .transport import Bus

__all__ = ["MAX_CATCHUP", "RemoteVision", "SimNode", "SimNodeStats", "build_sim_world"]

MAX_CATCHUP = 10
"""Skipped releases a late real-time simulator integrates (0.1 s at 100 Hz); later is an overrun."""


@dataclass(frozen=True)
class SimNodeStats:
    """What a simulator node did.

    Attributes
    ----------
    steps : int
        Releases run.
    deadline_misses : int
        Steps that ended after the next release, plus skipped releases.
    commands : int
        Commands received.
    rejected_commands : int
        Commands refused on arrival (undecodable, non-finite, out of range, unsigned, mis-signed, replayed).
    violation_steps : int
        Steps whose true position was not strictly inside the field of view.
    failsafe_steps : int
        Steps flown on the bridge's own failsafe command (braking or descending).
    catchup_steps : int
        Steps of ``dt`` integrated for skipped releases (late, within ``max_catchup`` steps).
    overruns : int
        Times the node was more than ``max_catchup`` steps late: the missed time was not simulated, the clock
        was re-anchored (simulated time then lags wall time since the start by what was lost).
    rejected_telemetry : int
        Lockstep: controller telemetry refused on arrival (undecodable, unsigned, mis-signed, replayed).
    """

    steps: int
    deadline_misses: int
    commands: int
    rejected_commands: int
    violation_steps: int
    failsafe_steps: int = 0
    catchup_steps: int = 0
    overruns: int = 0
    rejected_telemetry: int = 0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if getattr(self, name) < 0:
                raise ValueError(f"SimNodeStats.{name} must be ≥ 0, got {getattr(self, name)!r}")


def build_sim_world(scenario: Scenario, clock: str = "realtime") -> World:
    """The world the node flies.

    ``clock="lockstep"``: exactly ``fovmpc run``'s (the scenario's plant and ``[rotorpy]`` settings; the
    ``[realtime]`` table is not used). ``"realtime"``: a RotorPy scenario is built for real time (its
    ``[realtime]`` physics step, aerodynamics, initial yaw and camera-FOV fixes); a linear-plant one flies its
    linear plant as offline (cheap enough to keep pace on a loaded machine)."""
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
    realtime = clock == "realtime" and scenario.plant != "linear"
    return scenario.build_world(realtime=realtime)


class SimNode:
    """The simulator node.

    Parameters
    ----------
    url : str
        LCM URL.
    scenario : Scenario
        Its world (``[realtime]`` included); its controller's field of view decides ``inside_fov`` of the
        truth messages and, with ``realtime.camera_fov``, whether a fix exists.
    key : bytes, optional
        Bus key: fixes and IMU samples are signed, commands must be (:mod:`fovmpc.realtime.signing`).
    faults : tuple of SensorFault
        Sensor faults to inject (times in s of simulated time).
    failsafe : FailsafeConfig, optional
        The simulated bridge's command timeout (real time only).
    clock : {"realtime", "lockstep"}
        ``"lockstep"``: :meth:`run` is the offline loop with the controller over the bus
        (:mod:`fovmpc.realtime.lockstep`).
    timeout_s : float
        s of wall time a lockstep tick waits for the controller's answer before the run ends.
    max_catchup : int
        Real time: the most skipped releases a late node integrates (each at ``dt``, with the held command);
        later than that is an overrun (:class:`SimNodeStats`).
    camera_node : bool
        The camera node (:mod:`fovmpc.realtime.camera_node`) renders the ``[camera]``'s frames: this node
        publishes no fixes of its own; it triggers the camera at its rate with the true state
        (``FOVMPC_CAMERA_TRIGGER``), and in lockstep takes each frame's fix from the node's answer
        (:class:`RemoteVision`). In real time no frame is triggered in a ``[noise] dropouts`` window (offline
        the frame is taken and its fix dropped); the sensor faults on fixes (``--fault``) do not reach the
        camera's fixes there (in lockstep they do, as offline).
    monotonic_ns : callable
        ns of the monotonic clock (:func:`time.monotonic_ns`; a test makes the node late with another).
    """

    def __init__(self, url: str, scenario: Scenario, key: bytes | None = None,
                 faults: tuple[SensorFault, ...] = (), failsafe: FailsafeConfig | None = None,
                 clock: str = "realtime", timeout_s: float = 10.0, max_catchup: int = MAX_CATCHUP,
                 monotonic_ns: Callable[[], int] = time.monotonic_ns, camera_node: bool = False) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"SimNode.scenario must be a Scenario, got {scenario!r}")
        if clock not in CLOCKS:
            raise ValueError(f"SimNode.clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if clock == "lockstep" and scenario.plant == "model":
            raise ValueError("SimNode: the model plant has no sensors to publish; use plant = 'linear' or 'rotorpy'")
        if camera_node and scenario.world.camera is None:
            raise ValueError(f"--camera-node: scenario {scenario.name!r} has no [camera] table")
        self.camera_node = bool(camera_node)
        self.clock = clock
        self.timeout_s = timeout_s
        if isinstance(max_catchup, bool) or not isinstance(max_catchup, int) or max_catchup < 0:
            raise ValueError(f"SimNode.max_catchup must be an integer ≥ 0, got {max_catchup!r}")
        self.max_catchup = max_catchup
        self._clock = monotonic_ns
        self.record: RunLog | None = None
        """The lockstep run's record (``fovmpc run``'s :class:`~fovmpc.runs.log.RunLog`), after :meth:`run`."""
        self.url = url
        self.scenario = scenario
        self.fov = scenario.mpc.fov
        self.period_ns = int(round(1e9 / scenario.realtime.rate_hz / 1000.0)) * 1000
        self.inbox = msgs.Inbox(Verifier(key))
        self._signer = None if key is None else Signer(key, os.getpid() & 0x7FFFFFFF or 1)
        self.faults = tuple(faults)
        self.failsafe = Failsafe(failsafe)
        self._raw: deque[bytes] = deque(maxlen=4)
        self._commands = 0

    def _on_command(self, channel: str, data: bytes) -> None:
        self._commands += 1
        if self.inbox.plausible(channel, data):
            self._raw.append(data)  # checked at the next step (bounded work whatever arrives)

    def _take(self) -> attitude_command_t | None:
        got = None
        while self._raw:
            data = self._raw.pop()
            if got is None:
                got = self.inbox.receive(msgs.CHANNEL_COMMAND, data)
        return got

    def _encode(self, channel: str, msg: object) -> bytes:
        return msg.encode() if self._signer is None else self._signer.sign(channel, msg)  # type: ignore[attr-defined]

    def run(self, stop: Callable[[], bool], duration_s: float | None = None, bus: Bus | None = None) -> SimNodeStats:
        """Run until ``stop()`` is true (checked at least once a period) or for ``duration_s`` s (on ``bus``,
        default a new one on ``url``). In lockstep: the scenario's steps (``duration_s``: s of simulated time
        instead of the scenario's duration), then :attr:`record` holds the run's record.

        Raises
        ------
        LockstepTimeout
            Lockstep: the controller did not answer a tick within ``timeout_s``.
        """
        sc = self.scenario
        lc = Bus(self.url) if bus is None else bus
        if self.clock == "lockstep":
            return self._run_lockstep(stop, duration_s, lc)
        lc.subscribe(msgs.CHANNEL_COMMAND, self._on_command)
        pump = lc.pump

        warm = build_sim_world(sc)
        warm.plant.step(AttitudeCommand(0.0, 0.0, 0.0, GRAVITY), self.period_ns * 1e-9)  # imports, caches
        world = build_sim_world(sc)
        clock = None
        frames = 0
        dropouts = sc.noise.dropouts
        if self.camera_node:  # the camera node renders: no frames here, a trigger per frame instead
            clock = FrameClock(world.vision.camera.fps if world.vision is not None else 30.0)
            world = dataclasses.replace(world, vision=None)
        plant = world.plant
        robot = world.robot
        robot_every = sc.realtime.robot_every
        robot_period_s = robot_every * self.period_ns * 1e-9
        next_robot_tick = 0  # in whole ticks: float times would round the due test either way
        last_robot_tick: int | None = None  # the tick of the last robot reading (the faults' span, below)
        with_cov = sc.realtime.fix_covariance and sc.noise.position_std > 0.0
        gc.collect()
        gc.freeze()

        period = self.period_ns
        dt = period * 1e-9
        hover = AttitudeCommand(0.0, 0.0, 0.0, GRAVITY)
        held, held_utime = hover, 0
        last_ok_ns: int | None = None  # when the last command was accepted
        failsafe_steps = violations = steps = plant_us = 0
        fs_state = FailsafeState.FRESH
        ticker = Ticker(period, start_ns=(self._clock() // 1000 + 1000) * 1000, clock=self._clock)
        t0_us = ticker.t0_ns // 1000
        end_ns = None if duration_s is None else ticker.t0_ns + int(duration_s * 1e9)
        k_plant = 0  # steps of dt integrated: the plant is at k_plant·dt
        catchup_steps = overruns = 0

        while not stop():
            release = ticker.release_ns  # a flood of commands never runs the callbacks past the release
            rel = ticker.wait(lambda timeout_s: pump(timeout_s, 64, release))
            if stop() or (end_ns is not None and rel.release_ns >= end_ns):
                break
            missed = rel.tick - k_plant
            if missed > self.max_catchup:  # too far behind to catch up: an overrun, the clock is re-anchored
                overruns += 1
                ticker.reanchor(missed)
                t0_us = ticker.t0_ns // 1000
                rel = Release(ticker.tick, ticker.release_ns, rel.start_ns)
            elif missed > 0:  # releases were skipped: every missed step at dt with the held command
                for j in range(k_plant, rel.tick):
                    world.begin_step(j * dt, dt)
                    plant.step(held, dt)
                    world.end_step(dt)
                catchup_steps += missed
            # a fault at a time whose release was skipped hits the first reading after it (SensorFault.active
            # over the span since the last reading), not none
            span = dt * (missed + 1) if 0 < missed <= self.max_catchup else dt
            k_plant = rel.tick + 1  # after this release's step
            t_sim = rel.tick * dt
            # 1. the step's pushes, then the measurements, at once
            state = world.begin_step(t_sim, dt)
            utime = t0_us + rel.tick * (period // 1000)
            fix, reading = world.sense(state)
            if self.faults:
                fix = apply_fix_faults(fix, t_sim, span, self.faults)
                reading = apply_imu_faults(reading, t_sim, span, self.faults)
            if clock is not None:
                fix = None  # the camera node's fixes only
                t_frame = float(state.time)
                if clock.due(t_frame) and not any(a <= t_frame < b for a, b in dropouts):  # fovmpc run's frame grid
                    tm = msgs.trigger_to_lcm(frames, utime, state, None if robot is None else robot.state())
                    lc.publish(msgs.CHANNEL_CAMERA_TRIGGER, self._encode(msgs.CHANNEL_CAMERA_TRIGGER, tm))
                    frames += 1
            if fix is not None:
                m = msgs.fix_to_lcm(fix)
                m.utime = t0_us + msgs.s_to_utime(fix.time)
                if not with_cov and not m.camera_frame:  # a camera's fixes keep their range-dependent covariance
                    m.has_covariance = False
                    m.covariance = [0.0] * 9
                lc.publish(msgs.CHANNEL_POSITION, self._encode(msgs.CHANNEL_POSITION, m))
            im = msgs.imu_to_lcm(reading)
            im.utime = utime
            lc.publish(msgs.CHANNEL_IMU, self._encode(msgs.CHANNEL_IMU, im))
            if robot is not None and rel.tick >= next_robot_tick:  # due (releases may have been skipped)
                next_robot_tick = rel.tick + robot_every  # never closer than the rate, even after a late one
                rr = robot.reading()
                if self.faults:
                    late = last_robot_tick is not None and rel.tick - last_robot_tick > robot_every
                    rr = apply_robot_faults(rr, t_sim, (rel.tick - last_robot_tick) * dt if late else robot_period_s,
                                            self.faults)
                last_robot_tick = rel.tick
                if rr is not None:
                    rm = msgs.robot_to_lcm(rr)
                    rm.utime = t0_us + rm.utime
                    lc.publish(msgs.CHANNEL_ROBOT, self._encode(msgs.CHANNEL_ROBOT, rm))
            # 2. latch the newest acceptable command (else the failsafe's), publish the truth
            latest = self._take()
            if latest is not None and latest.utime != held_utime:
                held, held_utime = msgs.command_from_lcm(latest), latest.utime
                last_ok_ns = rel.start_ns
                fs_state = FailsafeState.FRESH
            elif last_ok_ns is not None:
                fs_state = self.failsafe.state((rel.start_ns - last_ok_ns) * 1e-9)
                if fs_state != FailsafeState.FRESH:
                    held = self.failsafe.command(fs_state, state.velocity, float(euler_zyx(state.rotation)[2]))
                    failsafe_steps += 1
            seen = state.position if robot is None else robot.camera_frame(state.position)
            inside = bool(self.fov.contains(seen))
            violations += int(not inside)
            tr = sim_truth_t()
            tr.utime = utime
            tr.sim_time = float(t_sim)
            tr.step = rel.tick
            tr.position = [float(v) for v in state.position]
            tr.velocity = [float(v) for v in state.velocity]
            tr.attitude = [float(v) for v in euler_zyx(state.rotation)]
            tr.command_utime = held_utime if held is not hover else 0
            tr.inside_fov = inside
            tr.deadline_misses = ticker.misses
            tr.release_delay_us = rel.delay_ns // 1000
            tr.plant_step_us = plant_us
            tr.commands_rejected = self.inbox.rejections.total(msgs.CHANNEL_COMMAND)
            tr.failsafe = int(fs_state)
            if robot is not None:
                rs = robot.state()
                tr.has_robot = True
                tr.camera_position = [float(v) for v in robot.camera_position()]
                tr.camera_heading = float(rs.heading)
                tr.robot_position = [float(v) for v in rs.position]
                tr.reference_position = [float(v) for v in robot.reference_position()]
            lc.publish(msgs.CHANNEL_TRUTH, tr.encode())
            # 3. advance to the next release
            t_plant = time.perf_counter_ns()
            plant.step(held, dt)
            plant_us = (time.perf_counter_ns() - t_plant) // 1000
            world.end_step(dt)
            steps += 1
            ticker.complete()
        return SimNodeStats(
            steps=steps,
            deadline_misses=ticker.misses,
            catchup_steps=catchup_steps,
            overruns=overruns,
            commands=self._commands,
            rejected_commands=self.inbox.rejections.total(msgs.CHANNEL_COMMAND),
            violation_steps=violations,
            failsafe_steps=failsafe_steps,
        )

    # ------------------------------------------------------------------ lockstep
    def _run_lockstep(self, stop: Callable[[], bool], duration_s: float | None, lc: Bus) -> SimNodeStats:
        """``fovmpc run``'s loop (:func:`~fovmpc.runs.loop.run_vehicle`) with the controller over the bus."""
        sc = self.scenario
        if duration_s is not None:
            try:
                sc = dataclasses.replace(sc, duration=float(duration_s))
            except ValueError as exc:  # shorter than one control period, longer than the step limit: name the option
                raise ValueError(f"--duration: {exc}") from None
        world = build_sim_world(sc, "lockstep")
        if self.camera_node:
            camera = vision_sensor(sc.world, sc.seed, RemoteVision, bus=lc, inbox=self.inbox, encode=self._encode,
                                   timeout_s=self.timeout_s, stop=stop)
            world = dataclasses.replace(world, vision=camera)
        robot = world.robot
        remote = RemoteController(lc, sc.controller, self.inbox, self._encode, self.timeout_s, stop)
        counts = {"violations": 0, "steps": 0}
        dt = sc.control_period
        pose = [robot.poses() if robot is not None else None]  # the robot's at the step being observed

        def observe(k: int, state: Any, fix: Any, out: Any, after: Any) -> None:
            now = pose[0]
            seen = state.position if now is None else camera_frame(state.position, now[1], now[0].heading)
            inside = bool(self.fov.contains(seen))
            counts["violations"] += int(not inside)
            counts["steps"] += 1
            tr = sim_truth_t()
            tr.utime = sim_utime(k * dt)
            tr.sim_time = float(k * dt)
            tr.step = k
            tr.position = [float(v) for v in state.position]
            tr.velocity = [float(v) for v in state.velocity]
            tr.attitude = [float(v) for v in euler_zyx(state.rotation)]
            tr.command_utime = sim_utime(k * dt)
            tr.inside_fov = inside
            tr.commands_rejected = self.inbox.rejections.total(msgs.CHANNEL_COMMAND)
            tr.telemetry_rejected = self.inbox.rejections.total(msgs.CHANNEL_TELEMETRY)
            if now is not None:
                rs, cam_p, ref_p = now
                tr.has_robot = True
                tr.camera_position = [float(v) for v in cam_p]
                tr.camera_heading = float(rs.heading)
                tr.robot_position = [float(v) for v in rs.position]
                tr.reference_position = [float(v) for v in ref_p]
                pose[0] = robot.poses()  # it has driven the step: the next step's poses
            lc.publish(msgs.CHANNEL_TRUTH, tr.encode())

        self.record = run_vehicle(sc, world, run_info(sc, sc.seed), remote, faults=self.faults, observer=observe)
        return SimNodeStats(steps=counts["steps"], deadline_misses=0, commands=remote.commands,
                            rejected_commands=self.inbox.rejections.total(msgs.CHANNEL_COMMAND),
                            violation_steps=counts["violations"],
                            rejected_telemetry=self.inbox.rejections.total(msgs.CHANNEL_TELEMETRY))


class RemoteVision(VisionSensor):
    """The scenario's camera for the lockstep simulator, its frames taken by the camera node over the bus.

    :meth:`measure` (the frame clock and the delivery ``latency`` later, in simulated time) is the offline
    sensor's; :meth:`take` publishes the frame's trigger and waits for the node's ``camera_frame_t`` of the same
    stamp (verified; refusals counted in ``inbox``), resending the trigger every second without an answer.

    Build it with :func:`fovmpc.world.build.vision_sensor` (``cls=RemoteVision``), as ``fovmpc run``'s camera.

    Parameters
    ----------
    spec : VisionSpec
    mount_offset : array_like, shape (3,)
    moving : bool
    seed : int
        As :class:`~fovmpc.world.vision_sensor.VisionSensor`'s.
    bus : Bus
    inbox : Inbox
    encode : callable
        ``encode(channel, msg) -> bytes`` (signs when the bus is signed).
    timeout_s : float
        s of wall time to wait for an answer before :class:`~fovmpc.realtime.lockstep.LockstepTimeout`.
    stop : callable, optional
        Returns True to give up waiting (:class:`~fovmpc.realtime.lockstep.LockstepStopped`).
    """

    def __init__(self, spec: VisionSpec, mount_offset: Any = (0.0, 0.0, 0.0), moving: bool = False, seed: int = 0, *,
                 bus: Bus, inbox: msgs.Inbox, encode: Callable[[str, Any], bytes], timeout_s: float = 10.0,
                 stop: Callable[[], bool] | None = None) -> None:
        super().__init__(spec, mount_offset, moving=moving, seed=seed)
        self.bus = bus
        self.inbox = inbox
        self.encode = encode
        self.timeout_s = float(timeout_s)
        self.stop = stop if stop is not None else (lambda: False)
        self.frames = 0
        self.answers = 0
        self.resends = 0
        self._raw: deque[bytes] = deque(maxlen=16)
        bus.subscribe(msgs.CHANNEL_CAMERA, self._on_frame)

    def _on_frame(self, channel: str, data: bytes) -> None:
        if self.inbox.plausible(channel, data):
            self._raw.append(data)

    def take(self, vehicle: VehicleState, robot: RobotState | None = None) -> tuple[PositionFix | None, float]:
        """Trigger the camera node at ``vehicle.time`` and wait for its frame.

        Raises
        ------
        LockstepTimeout
            No answer within ``timeout_s`` s.
        LockstepStopped
            ``stop()`` became true while waiting.
        """
        t = float(vehicle.time)
        utime = sim_utime(t)
        trig = msgs.trigger_to_lcm(self.frames, utime, vehicle, robot)
        self.bus.publish(msgs.CHANNEL_CAMERA_TRIGGER, self.encode(msgs.CHANNEL_CAMERA_TRIGGER, trig))
        self.frames += 1
        start = time.monotonic()
        deadline, resend = start + self.timeout_s, start + RESEND_S
        while True:
            while self._raw:
                m = self.inbox.receive(msgs.CHANNEL_CAMERA, self._raw.popleft())
                if m is not None and m.utime == utime and m.frame >= 0:
                    self.answers += 1
                    fix = msgs.fix_from_frame(m, t)
                    if fix is None:
                        return None, math.nan
                    if fix.frame != self.frame:  # the node's camera is not this scenario's
                        self.inbox.rejections.add(msgs.CHANNEL_CAMERA, "range")
                        return None, math.nan
                    pose, motion = robot_pose(robot)
                    c = camera_frame_state(self.camera, vehicle.position, vehicle.velocity, vehicle.rotation, pose,
                                           **motion)[0]
                    return fix, float(np.linalg.norm(fix.position - c))
            now = time.monotonic()
            if self.stop():
                raise LockstepStopped(f"stopped while waiting for the camera's frame at t = {t:.3f} s")
            if now >= deadline:
                raise LockstepTimeout(f"lockstep: no frame from the camera node for t = {t:.3f} s within "
                                      f"{self.timeout_s:g} s; is the camera node running (fovmpc node camera)?")
            if now >= resend:  # signed anew: the same bytes again would be refused as a replay
                self.bus.publish(msgs.CHANNEL_CAMERA_TRIGGER, self.encode(msgs.CHANNEL_CAMERA_TRIGGER, trig))
                self.resends += 1
                resend = now + RESEND_S
            self.bus.pump(min(0.05, deadline - now))

