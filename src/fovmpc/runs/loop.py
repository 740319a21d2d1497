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

__all__ = ["ControllerLike", "RunLog", "StepObserver", "run_info", "run_robot", "run_scenario", "run_vehicle",
           "timed_run", "vehicle_step"]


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
                 state: Any = None, faults: tuple[SensorFault, ...] = ()) -> tuple[Any, Any, ControllerOutput, float]:
    """One control step on a vehicle plant: the step's pushes, the sensors (with ``faults`` applied: what a
    faulty sensor delivers at ``t``), ``Controller.step`` and the plant's step of ``dt`` s with the command
    (``state``: the plant's state now if the caller has it, see :meth:`~fovmpc.world.build.World.begin_step`).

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
    out = ctrl.step(t, fix, imu, reading)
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
    cfg = sc.mpc
    fov = cfg.fov
    ctrl.reset(world.initial_position, world.initial_velocity, time=0.0)
    dt = sc.control_period
    n = sc.steps
    log = {k: np.full((n, 3), np.nan) for k in ("tp", "tv", "meas", "ep", "ev", "u", "dist")}
    mpc_state = np.full((n, NX), np.nan)
    command = np.full((n, 4), np.nan)
    status = np.zeros(n, dtype=np.int64)
    iters = np.zeros(n, dtype=np.int64)
    tsolve = np.zeros(n)
    fallback = np.zeros(n, dtype=bool)
    safe = np.zeros(n, dtype=bool)
    regime = np.zeros(n, dtype=np.int64)
    p_after = np.zeros((n, 3))
    robot = world.robot
    if robot is not None:
        cam_p = np.zeros((n, 3))
        cam_h = np.zeros(n)
        rob_p = np.zeros((n, 3))
        ref_p = np.zeros((n, 3))
        c_after = np.zeros((n, 3))
    vision = world.vision
    if vision is not None:
        v_frames = np.zeros(n, dtype=np.int64)
        v_fixes = np.zeros(n, dtype=np.int64)
        v_lat = np.full(n, np.nan)
        v_err = np.full(n, np.nan)
        v_sec = np.zeros(n)
    after = None  # the plant's state after the last step: the next step's state unless a push acts
    poses = robot.poses() if robot is not None else None
    for k in range(n):
        t = k * dt
        if poses is not None:
            rs, cam_p[k], ref_p[k] = poses
            cam_h[k] = rs.heading
            rob_p[k] = rs.position
        st, fix, out, elapsed = vehicle_step(world, ctrl, t, dt, after, faults)
        after = world.plant.state()
        if observer is not None:
            observer(k, st, fix, out, after)
        if robot is not None:
            # the robot has driven the same step: its poses now are the next step's, and its camera sees the
            # position after the step (RobotWorld.camera_frame with the camera's origin of the poses)
            poses = robot.poses()
            c_after[k] = camera_frame(after.position, poses[1], poses[0].heading)
        if vision is not None:
            vs = vision.step
            v_frames[k], v_fixes[k], v_lat[k], v_err[k], v_sec[k] = vs.frames, vs.fixes, vs.latency_s, vs.error_m, vs.seconds
        log["tp"][k] = st.position
        log["tv"][k] = st.velocity
        if fix is not None:
            log["meas"][k] = fix.position  # in the fix's frame (camera-frame fixes: c)
        log["ep"][k] = out.position_estimate
        log["ev"][k] = out.velocity_estimate
        log["u"][k] = out.u
        log["dist"][k] = out.disturbance[VEL] / cfg.dt
        mpc_state[k] = out.state
        c = out.command
        command[k] = (c.roll, c.pitch, c.yaw_rate, c.thrust_acc)
        if out.control is None:
            status[k] = STATUS_SAFE_MODE
            tsolve[k] = elapsed
        else:
            status[k] = int(out.control.solve.status)
            iters[k] = out.control.solve.iterations
            tsolve[k] = out.control.solve.solve_time_s
            fallback[k] = out.control.fallback
        safe[k] = out.safe_mode
        regime[k] = int(out.regime)
        p_after[k] = after.position
        if progress is not None:
            progress(k)
    x_after = np.zeros((n, NX))
    seen = p_after if robot is None else c_after  # the position after the step in the camera frame
    x_after[:, POS] = seen - cfg.reference
    barrier = ctrl.barrier(x_after, log["u"])
    extra: dict[str, Any] = {}
    if robot is not None:
        extra = {"camera_position": cam_p, "camera_heading": cam_h, "robot_position": rob_p,
                 "reference_position": ref_p}
    if vision is not None:
        extra.update(vision_frames=v_frames, vision_fixes=v_fixes, fix_latency_s=v_lat, fix_error_m=v_err,
                     vision_time_s=v_sec)
    return RunLog(
        time=np.arange(n) * dt,
        true_position=log["tp"],
        true_velocity=log["tv"],
        measured=log["meas"],
        estimate_position=log["ep"],
        estimate_velocity=log["ev"],
        mpc_state=mpc_state,
        input=log["u"],
        command=command,
        disturbance_estimate=log["dist"],
        status=status,
        iterations=iters,
        solve_time_s=tsolve,
        barrier=np.asarray(barrier, dtype=float),
        fallback=fallback,
        safe_mode=safe,
        margin_m=np.asarray(fov.margin(seen), dtype=float),
        info=info,
        events=world.pushes.times,
        regime=regime,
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
