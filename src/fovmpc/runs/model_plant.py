"""The Sec. IV loop: the augmented model (2) as the plant (:class:`~fovmpc.world.model_plant.ModelPlant`),
its noisy state fed straight to :meth:`BarrierMPC.control`, the result written as a :class:`RunLog`.

Each step ``k``: the step's pushes act on the plant, the controller is given ``y_k = x_k + n_k``, computes
``u_k``, and the plant moves as ``x_{k+1} = A_d x_k + B_d u_k + B_d w_k`` (docs/design.md §1).
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..checks import positive_int
from ..config import MPCConfig
from ..model import NX, POS, VEL
from ..solver import BarrierMPC
from ..world.model_plant import ModelPlant, random_initial_state
from ..world.pushes import PushSchedule
from .log import RunInfo, RunLog

F = NDArray[np.float64]

__all__ = ["model_log", "random_initial_state", "run_model", "run_model_plant"]


def run_model_plant(
    plant: ModelPlant,
    mpc: BarrierMPC,
    steps: int,
    info: RunInfo,
    pushes: PushSchedule | None = None,
    disturbance_feedback: Literal["none", "previous"] = "none",
) -> RunLog:
    """Run the Sec. IV closed loop on ``plant`` for ``steps`` steps of ``mpc.config.dt``.

    Parameters
    ----------
    plant : ModelPlant
        Advanced in place.
    mpc : BarrierMPC
        Used as given (its warm start included).
    steps : int
    info : RunInfo
        The log's metadata.
    pushes : PushSchedule, optional
        Applied to the true state at the start of each step (before sensing).
    disturbance_feedback : {"none", "previous"}
        What the controller is told of ``ω``: nothing, or last step's ``B_d w_{k−1}`` (what Eq. (8)
        would measure), held over the horizon.

    Returns
    -------
    RunLog
        With the optional ``planned``, ``backtracks``, ``phase1``, ``disturbance`` and ``true_state``.
    """
    steps = positive_int("steps", steps)
    if disturbance_feedback not in ("none", "previous"):
        raise ValueError(f"disturbance_feedback must be 'none' or 'previous', got {disturbance_feedback!r}")
    config = mpc.config
    dt = config.dt
    B = plant.B
    xs = np.empty((steps + 1, NX))
    xs[0] = plant.x
    meas = np.empty((steps, NX))
    ws = np.empty((steps, 3))
    us = np.empty((steps, 3))
    status = np.empty(steps, dtype=np.int64)
    iters = np.empty(steps, dtype=np.int64)
    tsolve = np.empty(steps)
    fb = np.empty(steps, dtype=bool)
    planned = np.empty((steps, 3))
    backtracks = np.empty(steps, dtype=np.int64)
    phase1 = np.empty(steps, dtype=bool)
    told = np.zeros((steps, 3))
    w_prev = np.zeros(3)
    feedback = disturbance_feedback == "previous"
    for k in range(steps):
        if pushes is not None and pushes.apply(plant, k * dt, dt):
            xs[k] = plant.x
        y = plant.sense()
        w_model = None
        if feedback:
            w_model = B @ w_prev
            told[k] = w_prev
        t0 = time.perf_counter_ns()
        res = mpc.control(y, w_model)
        tsolve[k] = (time.perf_counter_ns() - t0) * 1e-9
        plant.step(res.u)
        w = plant.last_disturbance
        xs[k + 1] = plant.x
        meas[k] = y
        ws[k] = w
        us[k] = res.u
        status[k] = res.solve.status
        iters[k] = res.solve.iterations
        fb[k] = res.fallback
        planned[k] = res.solve.inputs[0]
        backtracks[k] = res.solve.backtracks
        phase1[k] = res.solve.phase1
        w_prev = w
    return model_log(mpc, xs, meas, ws, us, status, iters, tsolve, fb, planned, backtracks, phase1, told, info,
                     () if pushes is None else pushes.times)


def model_log(
    mpc: BarrierMPC, xs: F, meas: F, ws: F, us: F, status: NDArray[np.int64], iters: NDArray[np.int64], tsolve: F,
    fb: NDArray[np.bool_], planned: F, backtracks: NDArray[np.int64], phase1: NDArray[np.bool_], told: F,
    info: RunInfo, events: tuple[float, ...] = (),
) -> RunLog:
    """The :class:`RunLog` of one model-plant loop's per-step arrays (also the batched loop's).

    Parameters
    ----------
    mpc : BarrierMPC
        Its config (reference, field of view) and barrier.
    xs : ndarray, shape (K + 1, 9)
        True error states, row ``k + 1`` after step ``k``.
    meas : ndarray, shape (K, 9)
        The fed-back states.
    ws, us, planned, told : ndarray, shape (K, 3)
        Disturbances (m/s²), applied inputs (m/s²), first planned inputs, the disturbance the controller was told.
    status, iters, backtracks : ndarray, shape (K,), int
    tsolve : ndarray, shape (K,)
        s, solve wall time per step.
    fb, phase1 : ndarray, shape (K,), bool
    info : RunInfo
    events : tuple of float
        s, push times.
    """
    config = mpc.config
    steps = us.shape[0]
    ref = np.asarray(config.reference, dtype=float)
    barrier = mpc.barrier(xs[1:], us)
    return RunLog(
        time=np.arange(steps) * config.dt,
        true_position=xs[:-1, POS] + ref,
        true_velocity=xs[:-1][:, VEL],
        measured=meas[:, POS] + ref,
        estimate_position=meas[:, POS] + ref,
        estimate_velocity=meas[:, VEL],
        mpc_state=meas,
        input=us,
        command=np.full((steps, 4), np.nan),
        disturbance_estimate=told,
        status=status,
        iterations=iters,
        solve_time_s=tsolve,
        barrier=np.asarray(barrier, dtype=float),
        fallback=fb,
        safe_mode=np.zeros(steps, dtype=bool),
        margin_m=np.asarray(config.fov.margin(xs[1:, POS] + ref), dtype=float),
        info=info,
        events=events,
        planned=planned,
        backtracks=backtracks,
        phase1=phase1,
        disturbance=ws,
        true_state=xs,
    )


def run_model(
    config: MPCConfig,
    steps: int,
    seed: int,
    x0: F | None = None,
    noise: float = 0.5,
    disturbance: float = 1.0,
    disturbance_feedback: Literal["none", "previous"] = "none",
    backend: Literal["numba", "numpy"] = "numba",
    pushes: PushSchedule | None = None,
    mpc: BarrierMPC | None = None,
) -> RunLog:
    """The Sec. IV closed loop from its parameters (a :class:`ModelPlant` seeded with ``seed``).

    Parameters
    ----------
    config : MPCConfig
    steps : int
    seed : int
        Seeds the noise and disturbance draws (``numpy.random.default_rng``).
    x0 : ndarray (9,), optional
        Initial true state (default: the reference, all zeros).
    noise : float
        Half-width of the uniform noise on each fed-back state component.
    disturbance : float
        Half-width (m/s²) of the uniform acceleration disturbance.
    disturbance_feedback : {"none", "previous"}
    backend : {"numba", "numpy"}
    pushes : PushSchedule, optional
    mpc : BarrierMPC, optional
        The controller, used as given (its warm start included); default a new one of ``config`` and
        ``backend``.
    """
    plant = ModelPlant(config, seed, noise=noise, disturbance=disturbance, x0=x0)
    if mpc is None:
        mpc = BarrierMPC(config, backend=backend)
    info = RunInfo(fov=config.fov, control_dt=config.dt, model_dt=config.dt, estimator=False, plant="model",
                   scenario="sec4", seed=int(seed))
    return run_model_plant(plant, mpc, steps, info, pushes, disturbance_feedback)
