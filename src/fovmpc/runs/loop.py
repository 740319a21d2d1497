"""Run a scenario: sensors → estimation → MPC → attitude mapping → vehicle, with the plant closing the loop.

The world of the run (plant, sensors, pushes, initial state) comes from the one builder
(:func:`fovmpc.world.build.build_world`); the record is a :class:`~fovmpc.runs.log.RunLog` (schema and
summary keys there). Two steps exist, one per kind of plant:

- the model plant (Sec. IV): :func:`fovmpc.runs.model_plant.run_model_plant`, the noisy state straight to
  the MPC;
- a vehicle (linear, RotorPy): :func:`vehicle_step` — pushes, sensing, ``Controller.step``, the plant's
  step — the same world objects the real-time simulator node steps (:mod:`fovmpc.realtime.sim_node`).
  :func:`run_vehicle` is the loop over it that records the :class:`~fovmpc.runs.log.RunLog`; the lockstep
  simulator node runs this very function with a controller on the other side of the bus
  (:class:`~fovmpc.realtime.sim_node.RemoteController`), which is why ``fovmpc hil --clock lockstep`` gives
  ``fovmpc run``'s record bit for bit.

With a driving ground robot (``[robot]``) the same step also hands the controller the robot's reading and
drives the robot beside the plant; the log's margin, barrier and the summary's ``violation_steps`` are then in
the camera frame of the moving robot, and the log carries the robot's pose per step (``camera_position``,
``camera_heading``, ``robot_position``, ``reference_position``). :func:`run_robot` runs a robot scenario with a
chosen predictor.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ..controller import Controller, ControllerOutput
from ..model import NX, POS, VEL
from ..sensors.camera import camera_frame
from ..sensors.faults import SensorFault, apply_fix_faults, apply_imu_faults, apply_robot_faults
from ..solver import BarrierMPC
from ..world.build import World
from .log import STATUS_SAFE_MODE, RunInfo, RunLog
from .model_plant import run_model_plant
from .scenario import Scenario

__all__ = ["ControllerLike", "RunLog", "StepObserver", "VehicleRecorder", "run_info", "run_robot", "run_scenario",
           "run_vehicle", "timed_run", "vehicle_step"]


class ControllerLike(Protocol):
    """What :func:`vehicle_step` and :func:`run_vehicle` need of a controller: :class:`Controller` itself, or
    a stand-in that asks one over the bus (:class:`fovmpc.realtime.sim_node.RemoteController`)."""

    def reset(self, position: Any, velocity: Any = None, time: float | None = None) -> None:
        """Start from ``position`` (3,) m and ``velocity`` (3,) m/s at ``time`` s."""

    def step(self, t: float, fix: Any, imu: Any, robot: Any = None) -> ControllerOutput:
        """One control step at ``t`` s."""

    def barrier(self, x: Any, u: Any) -> Any:
        """``φ_x(x) + φ_u(u)`` of Eq. (7), rows of ``x`` (K, 9) and ``u`` (K, 3)."""


StepObserver = Callable[[int, Any, Any, ControllerOutput, Any], None]
"""``observer(k, state, fix, out, after)`` after step ``k``: the state the sensors saw, the fix handed over (or
None), the controller's output and the plant's state after the step."""


def run_info(scenario: Scenario, seed: int) -> RunInfo:
    """The metadata of a run of ``scenario`` with ``seed``."""
    return RunInfo(
        fov=scenario.mpc.fov,
        control_dt=scenario.control_period,
        model_dt=scenario.mpc.dt,
        estimator=scenario.plant != "model" and scenario.controller.use_estimator,
        plant=scenario.plant,
        scenario=scenario.name,
        seed=int(seed),
    )


def run_scenario(
    scenario: Scenario,
    seed: int | None = None,
    progress: Callable[[int], None] | None = None,
    faults: tuple[SensorFault, ...] = (),
) -> RunLog:
    """Run ``scenario`` once (``seed`` overrides ``scenario.seed``); ``progress(k)`` after each step; ``faults``:
    sensor faults applied to the readings (:mod:`fovmpc.sensors.faults`; vehicle plants), as the simulator
    node applies them."""
    seed = scenario.seed if seed is None else seed
    world = scenario.build_world(seed)
    info = run_info(scenario, seed)
    if scenario.plant == "model":
        if faults:
            raise ValueError("run_scenario: sensor faults need a vehicle plant (linear or rotorpy), got 'model'")
        mpc = BarrierMPC(scenario.mpc)
        return run_model_plant(world.plant, mpc, scenario.steps, info, world.pushes if scenario.pushes else None,
                               scenario.disturbance.feedback)  # type: ignore[arg-type]
    return run_vehicle(scenario, world, info, Controller(scenario.controller), progress, faults)


def timed_run(job: tuple[str, Scenario]) -> tuple[str, RunLog, float]:
    """Run ``job = (key, scenario)`` (an engine task): ``(key, log, CPU seconds of the run in its process)``."""
    key, sc = job
    c0 = _time.process_time()
    log = run_scenario(sc)
    return key, log, _time.process_time() - c0


def vehicle_step(world: World, ctrl: ControllerLike, t: float, dt: float,
                 state: Any = None, faults: tuple[SensorFault, ...] = (), *,
                 neighbours: Any = None) -> tuple[Any, Any, ControllerOutput, float]:
    """One control step on a vehicle plant: the step's pushes, the sensors (with ``faults`` applied: what a
    faulty sensor delivers at ``t``), ``Controller.step`` and the plant's step of ``dt`` s with the command
    (``state``: the plant's state now if the caller has it, see :meth:`~fovmpc.world.build.World.begin_step`).
    ``neighbours``: the other vehicles' shared plans for ``Controller.step`` (a team run,
    :mod:`fovmpc.runs.team`; None: a vehicle alone).

    Returns
    -------
    state : VehicleState
        The true state the sensors saw (after the pushes).
    fix : PositionFix or None
    out : ControllerOutput
    elapsed : float
        s, wall time of ``Controller.step``.
    """
    st = world.begin_step(t, dt, state)
    fix, imu = world.sense(st)
    reading = world.robot_reading()
    if faults:
        fix = apply_fix_faults(fix, t, dt, faults)
        imu = apply_imu_faults(imu, t, dt, faults)
        reading = apply_robot_faults(reading, t, dt, faults)
    t0 = _time.perf_counter()
    if neighbours is None:
        out = ctrl.step(t, fix, imu, reading)
    else:
        out = ctrl.step(t, fix, imu, reading, neighbours=neighbours)  # type: ignore[call-arg]
    elapsed = _time.perf_counter() - t0
    world.plant.step(out.command, dt)
    world.end_step(dt)
    return st, fix, out, elapsed


def run_vehicle(sc: Scenario, world: World, info: RunInfo, ctrl: ControllerLike,
                progress: Callable[[int], None] | None = None, faults: tuple[SensorFault, ...] = (),
                observer: StepObserver | None = None) -> RunLog:
    """The loop of a vehicle run: ``sc.steps`` calls of :func:`vehicle_step` from ``world``'s initial state
    (``ctrl`` is reset to it at time 0), recorded as a :class:`RunLog`.

    Parameters
    ----------
    sc : Scenario
        Its MPC configuration, control period and number of steps.
    world : World
        Built for ``sc`` (:func:`~fovmpc.world.build.build_world`), not stepped yet.
    info : RunInfo
    ctrl : ControllerLike
        A fresh :class:`Controller` of ``sc.controller``, or a stand-in for one.
    progress : callable, optional
        ``progress(k)`` after each step.
    faults : tuple of SensorFault
        Applied to the readings (:func:`vehicle_step`).
    observer : StepObserver, optional
        Called after each step (the lockstep simulator publishes its truth from it).
    """
    ctrl.reset(world.initial_position, world.initial_velocity, time=0.0)
    dt = sc.control_period
    rec = VehicleRecorder(sc, world)
    after = None  # the plant's state after the last step: the next step's state unless a push acts
    for k in range(rec.steps):
        rec.before_step(k)
        st, fix, out, elapsed = vehicle_step(world, ctrl, k * dt, dt, after, faults)
        after = world.plant.state()
        if observer is not None:
            observer(k, st, fix, out, after)
        rec.record(k, st, fix, out, after, elapsed)
        if progress is not None:
            progress(k)
    return rec.finish(ctrl, info)


class VehicleRecorder:
    """The record of one vehicle's run, filled step by step (:func:`run_vehicle`, and every vehicle of a
    team run, :func:`fovmpc.runs.team.run_team`): arrays allocated once for ``sc.steps`` steps.

    Parameters
    ----------
    sc : Scenario
        Its MPC configuration and number of steps.
    world : World
        The vehicle's world (its robot and camera, when it has them, are recorded too).
    """

    def __init__(self, sc: Scenario, world: World) -> None:
        self.cfg = sc.mpc
        self.world = world
        self.dt = sc.control_period
        self.steps = n = sc.steps
        self.log = {k: np.full((n, 3), np.nan) for k in ("tp", "tv", "meas", "ep", "ev", "u", "dist")}
        self.mpc_state = np.full((n, NX), np.nan)
        self.command = np.full((n, 4), np.nan)
        self.status = np.zeros(n, dtype=np.int64)
        self.iters = np.zeros(n, dtype=np.int64)
        self.tsolve = np.zeros(n)
        self.fallback = np.zeros(n, dtype=bool)
        self.safe = np.zeros(n, dtype=bool)
        self.regime = np.zeros(n, dtype=np.int64)
        self.p_after = np.zeros((n, 3))
        self.sep_rows = np.zeros(n, dtype=np.int64)
        self.robot = robot = world.robot
        if robot is not None:
            self.cam_p = np.zeros((n, 3))
            self.cam_h = np.zeros(n)
            self.rob_p = np.zeros((n, 3))
            self.ref_p = np.zeros((n, 3))
            self.c_after = np.zeros((n, 3))
        self.vision = vision = world.vision
        if vision is not None:
            self.v_frames = np.zeros(n, dtype=np.int64)
            self.v_fixes = np.zeros(n, dtype=np.int64)
            self.v_lat = np.full(n, np.nan)
            self.v_err = np.full(n, np.nan)
            self.v_sec = np.zeros(n)
        self._poses = robot.poses() if robot is not None else None

    def before_step(self, k: int) -> None:
        """Before step ``k``: the robot's poses now."""
        if self._poses is not None:
            rs, self.cam_p[k], self.ref_p[k] = self._poses
            self.cam_h[k] = rs.heading
            self.rob_p[k] = rs.position

    def record(self, k: int, st: Any, fix: Any, out: ControllerOutput, after: Any, elapsed: float) -> None:
        """Step ``k``: the state the sensors saw, the fix, the controller's output, the plant's state after the
        step and the controller's wall time (s)."""
        log = self.log
        robot, vision = self.robot, self.vision
        if robot is not None:
            # the robot has driven the same step: its poses now are the next step's, and its camera sees the
            # position after the step (RobotWorld.camera_frame with the camera's origin of the poses)
            self._poses = poses = robot.poses()
            self.c_after[k] = camera_frame(after.position, poses[1], poses[0].heading)
        if vision is not None:
            vs = vision.step
            self.v_frames[k], self.v_fixes[k], self.v_lat[k], self.v_err[k], self.v_sec[k] = (
                vs.frames, vs.fixes, vs.latency_s, vs.error_m, vs.seconds)
        log["tp"][k] = st.position
        log["tv"][k] = st.velocity
        if fix is not None:
            log["meas"][k] = fix.position  # in the fix's frame (camera-frame fixes: c)
        log["ep"][k] = out.position_estimate
        log["ev"][k] = out.velocity_estimate
        log["u"][k] = out.u
        log["dist"][k] = out.disturbance[VEL] / self.cfg.dt
        self.mpc_state[k] = out.state
        c = out.command
        self.command[k] = (c.roll, c.pitch, c.yaw_rate, c.thrust_acc)
        if out.control is None:
            self.status[k] = STATUS_SAFE_MODE
            self.tsolve[k] = elapsed
        else:
            self.status[k] = int(out.control.solve.status)
            self.iters[k] = out.control.solve.iterations
            self.tsolve[k] = out.control.solve.solve_time_s
            self.fallback[k] = out.control.fallback
        self.safe[k] = out.safe_mode
        self.regime[k] = int(out.regime)
        self.p_after[k] = after.position
        self.sep_rows[k] = getattr(out, "separation_rows", 0)

    def finish(self, ctrl: ControllerLike, info: RunInfo) -> RunLog:
        """The :class:`RunLog` of the recorded steps (``ctrl`` scores the barrier)."""
        cfg, n, log = self.cfg, self.steps, self.log
        robot, vision = self.robot, self.vision
        x_after = np.zeros((n, NX))
        seen = self.p_after if robot is None else self.c_after  # the position after the step in the camera frame
        x_after[:, POS] = seen - cfg.reference
        barrier = ctrl.barrier(x_after, log["u"])
        extra: dict[str, Any] = {}
        if robot is not None:
            extra = {"camera_position": self.cam_p, "camera_heading": self.cam_h, "robot_position": self.rob_p,
                     "reference_position": self.ref_p}
        if vision is not None:
            extra.update(vision_frames=self.v_frames, vision_fixes=self.v_fixes, fix_latency_s=self.v_lat,
                         fix_error_m=self.v_err, vision_time_s=self.v_sec)
        return RunLog(
            time=np.arange(n) * self.dt,
            true_position=log["tp"],
            true_velocity=log["tv"],
            measured=log["meas"],
            estimate_position=log["ep"],
            estimate_velocity=log["ev"],
            mpc_state=self.mpc_state,
            input=log["u"],
            command=self.command,
            disturbance_estimate=log["dist"],
            status=self.status,
            iterations=self.iters,
            solve_time_s=self.tsolve,
            barrier=np.asarray(barrier, dtype=float),
            fallback=self.fallback,
            safe_mode=self.safe,
            margin_m=np.asarray(cfg.fov.margin(seen), dtype=float),
            info=info,
            events=self.world.pushes.times,
            regime=self.regime,
            **extra,
        )


def run_robot(scenario: Scenario | str, predictor: str | None = None, seed: int | None = None,
              duration: float | None = None, plant: str | None = None,
              progress: Callable[[int], None] | None = None) -> RunLog:
    """Run a ground-robot scenario once with a chosen predictor (the entry point for figures and sweeps).

    Parameters
    ----------
    scenario : Scenario or str
        A scenario with a ``[robot]`` table, or the name of a packaged one (``"robot_figure8"``) or a path.
    predictor : {"static", "odometry", "plan"}, optional
        Overrides ``[controller.prediction] predictor``; the log's scenario name gets ``":<predictor>"``.
    seed : int, optional
        Overrides the scenario's seed.
    duration : float, optional
        s, overrides the scenario's duration.
    plant : {"linear", "rotorpy"}, optional
        Overrides the scenario's plant.
    progress : callable, optional
        ``progress(k)`` after each step.

    Raises
    ------
    ValueError
        The scenario has no ``[robot]``, or a bad override.
    """
    import dataclasses

    sc = _resolve(scenario)
    if sc.robot is None:
        raise ValueError(f"run_robot: scenario {sc.name!r} has no [robot] table")
    if predictor is not None:
        sc = sc.with_predictor(predictor)
    if duration is not None:
        sc = dataclasses.replace(sc, duration=duration)
    if plant is not None:
        sc = sc.with_world(plant=plant)
    return run_scenario(sc, seed, progress)


def _resolve(scenario: Scenario | str) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    from pathlib import Path

    from .scenario import SCENARIO_DIR, load_scenario

    path = Path(scenario)
    if not path.suffix and not path.exists():
        path = SCENARIO_DIR / f"{scenario}.toml"
    return load_scenario(path)
