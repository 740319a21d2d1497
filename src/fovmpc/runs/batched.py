"""The Sec. IV model-plant loop (:func:`fovmpc.runs.model_plant.run_model`) for K runs at once.

K independent runs (their own seed, initial state, noise, disturbance, warm start and restart memory)
advance together in one numba call, parallel over the runs: a step costs the solve and the plant
update, no Python. The plant moves with the solver's own stage update (:meth:`BarrierMPC.advance`,
:func:`fovmpc.solver.kernels.simulate`), so run ``k`` equals, bit for bit, the loop of separate
:meth:`BarrierMPC.control` calls driven by that update with the same draws (tested). Against
:func:`run_model`, whose :class:`~fovmpc.world.model_plant.ModelPlant` moves as NumPy's
``A @ x + B @ u + B @ w`` (kept as it is: the shipped reproduction depends on its last bits), the two
plant updates round differently in the last bit, so runs agree to round-off (tested to 1e-9 over a short
run), not bit for bit. ``solve_time_s`` is the batch's wall time shared equally between its steps.

The random draws are those of ``run_model``: per run ``numpy.random.default_rng(seed)``, per step nine
noise components then three disturbance components, ``U[−a, a]`` each.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Literal

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from ..checks import nonneg, positive_int
from ..config import MPCConfig
from ..model import NU, NX
from ..solver import kernels as kn
from ..solver import reference as ref
from ..solver import lanes as ln
from ..solver.batch import BatchedMPC, parallel_over
from ..solver.layout import DATA_OFF, WorkspaceLayout
from .log import RunInfo, RunLog
from .model_plant import model_log

__all__ = ["run_model_batch", "model_plant_batch", "model_plant_lanes", "record_step"]

F = NDArray[np.float64]
I64 = NDArray[np.int64]


@njit(**kn.JIT)
def record_step(t, x, u, wd, dyn, snap, out_i, us, planned, status, iters, backtracks, reason, omega, xnext):
    """After the step-``t`` solve: log it and move the plant, ``x⁺ = A x + B u + B w`` (the solver's
    stage update, :func:`fovmpc.solver.kernels.simulate`).

    Shapes: x, xnext (9,) the state before and after; u (1, 3) work; wd (3,) the disturbance ``w``;
    ``snap`` the problem's snapshot buffer; ``out_i`` (4,); logs us, planned (T, 3), status, iters,
    backtracks, reason (T,); omega (1, 9) work.
    """
    for k in range(3):
        u[0, k] = snap[k]
        us[t, k] = snap[k]
        planned[t, k] = snap[4 + k]
    status[t] = out_i[kn.O_STATUS]
    iters[t] = out_i[kn.O_ITER]
    backtracks[t] = out_i[kn.O_BACKTRACK]
    reason[t] = out_i[3]
    for r in range(9):
        omega[0, r] = dyn[3, r % 3] * wd[r // 3]
    kn.advance_stage(x, omega, u, dyn, kn.view2(xnext, 0, 1, 9), 0)


@njit(**kn.JIT)
def _sense(t, feedback, xs, noise, dist, dyn, y, wm1, wm, told):
    """Measured state ``y = x_t + n_t`` and the disturbance the controller is told: ``ω = B_d w_{t−1}``
    (``feedback``) or zeros (``wm1`` (9,)), held over its horizon (every row of ``wm`` (N, 9))."""
    for r in range(9):
        y[r] = xs[t, r] + noise[t, r]
        wm1[r] = 0.0
    if feedback and t > 0:
        for k in range(3):
            told[t, k] = dist[t - 1, k]
        for r in range(9):
            wm1[r] = dyn[3, r % 3] * dist[t - 1, r // 3]
    for i in range(wm.shape[0]):
        for r in range(9):
            wm[i, r] = wm1[r]


@njit(**dict(kn.JIT, parallel=True))
def model_plant_batch(start, feedback, xs, noise, dist, Y, WM1, WM, told, us, planned, status, iters, backtracks, reason,
                      pause, uwork, omega, phase1, work, iwork, state, istate, data, par, ipar):
    """Advance run ``k`` from step ``start[k]`` until its end or until a step needs the caller.

    Shapes (K runs, T steps): start, pause (K,) int; xs (K, T + 1, 9) true states (row 0 given);
    noise (K, T, 9), dist (K, T, 3) the draws; Y, WM1 (K, 9) the last measured state and told
    disturbance, WM (K, N, 9) the latter in every stage; told (K, T, 3); logs us, planned (K, T, 3),
    status, iters, backtracks, reason (K, T); uwork (K, 1, 3), omega (K, 1, 9) work; phase1 (K, T) bool, set
    where the step ran phase I (in the kernel: ``iw[0]``); then the stacked controller groups and the shared
    problem of :func:`fovmpc.solver.batch.control_batch` (:mod:`fovmpc.solver.layout`). ``pause[k]`` is T when run ``k`` is done,
    else the step whose solve the caller must finish (phase I or a non-finite state).
    """
    K = xs.shape[0]
    T = noise.shape[1]
    n = WM.shape[1]
    m = kn.rows_of(data, n)
    dyn = kn.axis_dynamics(data, n)
    for k in prange(K):
        pause[k] = T
        snap, iw, out_i = kn.step_outputs(work[k], iwork[k], n, m)
        for t in range(start[k], T):
            _sense(t, feedback, xs[k], noise[k], dist[k], dyn, Y[k], WM1[k], WM[k], told[k])
            kn.control_step(Y[k], WM[k], work[k], iwork[k], state[k], istate[k], data, par, ipar)
            phase1[k, t] = iw[0] == 1
            if out_i[kn.O_STATUS] < 0:
                pause[k] = t
                break
            record_step(t, xs[k, t], uwork[k], dist[k, t], dyn, snap, out_i, us[k], planned[k], status[k],
                        iters[k], backtracks[k], reason[k], omega[k], xs[k, t + 1])


@njit(**kn.JIT)
def model_plant_lanes(start, feedback, xs, noise, dist, Y, WM1, WM, told, us, planned, status, iters, backtracks,
                      reason, pause, uwork, omega, phase1, work, iwork, state, istate, data, par, ipar, offs, fb, lo,
                      ib, queue, flags, tk):
    """:func:`model_plant_batch` with the Newton solves on lanes (:mod:`fovmpc.solver.lanes`): every step of
    the loop senses each running run, runs its step up to the solve (:func:`~fovmpc.solver.lanes.lane_pre`),
    solves all of them on lanes (:func:`~fovmpc.solver.lanes.newton_lanes`), finishes each step
    (:func:`~fovmpc.solver.lanes.lane_post`) and moves each plant. Each run's operations are those of
    :func:`model_plant_batch` in the same order (its neighbours only share the lanes). Arguments as
    :func:`model_plant_batch`'s, then the lanes' offsets and block workspace (``offs``, ``fb``, ``lo``, ``ib``,
    :class:`~fovmpc.solver.lanes.LaneWorkspace`), ``queue`` (K,), ``flags`` (2, K) and ``tk`` (K,) int work.
    One thread (the lanes are the parallelism).
    """
    K = xs.shape[0]
    T = noise.shape[1]
    n = WM.shape[1]
    m = kn.rows_of(data, n)
    dyn = kn.axis_dynamics(data, n)
    hover, uin, dyn_, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = ln.data_views(data, ipar, offs, n)
    running = 0
    for k in range(K):
        pause[k] = T
        tk[k] = start[k]
        if tk[k] < T:
            running += 1
    while running > 0:
        nq = 0
        for k in range(K):
            flags[0, k] = ln.PRE_HAND_BACK
            t = tk[k]
            if t >= T or pause[k] < T:
                continue
            _sense(t, feedback, xs[k], noise[k], dist[k], dyn, Y[k], WM1[k], WM[k], told[k])
            code, rec = ln.lane_pre(Y[k], WM[k], work[k], iwork[k], state[k], istate[k], data, par, ipar, offs)
            snap, iw, out_i = kn.step_outputs(work[k], iwork[k], n, m)
            phase1[k, t] = iw[0] == 1
            if code == ln.PRE_HAND_BACK:
                pause[k] = t
                running -= 1
                continue
            flags[0, k] = code
            flags[1, k] = 1 if rec else 0
            if code == ln.PRE_NEWTON:
                queue[nq] = k
                nq += 1
        ln.newton_lanes(queue, nq, Y, WM, work, iwork, dyn_, Q2, R2, G, bx, ubox, lin, par, ipar, offs, fb, lo, ib)
        for k in range(K):
            if flags[0, k] == ln.PRE_HAND_BACK:
                continue
            t = tk[k]
            ln.lane_post(Y[k], work[k], iwork[k], state[k], istate[k], data, par, ipar, offs, n, flags[1, k] == 1)
            snap, iw, out_i = kn.step_outputs(work[k], iwork[k], n, m)
            record_step(t, xs[k, t], uwork[k], dist[k, t], dyn, snap, out_i, us[k], planned[k], status[k],
                        iters[k], backtracks[k], reason[k], omega[k], xs[k, t + 1])
            tk[k] = t + 1
            if tk[k] >= T:
                running -= 1


def _model_plant_numpy(start, feedback, xs, noise, dist, Y, WM1, WM, told, us, planned, status, iters, backtracks, reason,
                       pause, uwork, omega, phase1, work, iwork, state, istate, data, par, ipar) -> None:
    """Twin of :func:`model_plant_batch` on the NumPy kernels (the runs one after the other)."""
    lay = _layout(WM.shape[1], data)
    snap, iw, out_i = lay.work.view(work, "snap"), lay.iwork.view(iwork, "iw"), lay.iwork.view(iwork, "out_i")
    dyn = lay.data.view(data, "dyn")
    b = dyn[3]
    T = noise.shape[1]
    for k in range(xs.shape[0]):
        pause[k] = T
        for t in range(int(start[k]), T):
            Y[k] = xs[k, t] + noise[k, t]
            WM1[k] = 0.0
            if feedback and t > 0:
                told[k, t] = dist[k, t - 1]
                WM1[k] = np.repeat(dist[k, t - 1], 3) * np.tile(b, 3)
            WM[k] = WM1[k]
            ref.control_step(Y[k], WM[k], work[k], iwork[k], state[k], istate[k], data, par, ipar)
            phase1[k, t] = iw[k, 0] == 1
            if out_i[k, kn.O_STATUS] < 0:
                pause[k] = t
                break
            _record_numpy(t, k, xs, dist, dyn, snap, out_i, us, planned, status, iters, backtracks, reason)


def _layout(n: int, data: F) -> WorkspaceLayout:
    """The layout of a problem of horizon ``n`` whose ``data`` group is given (its rows from its length)."""
    c = DATA_OFF[-1]
    return WorkspaceLayout(n, (data.shape[0] - c[0] * n - c[2]) // (c[1] * n))


def _record_numpy(t, k, xs, dist, dyn, snap, out_i, us, planned, status, iters, backtracks, reason) -> None:
    """Twin of :func:`record_step`."""
    us[k, t] = snap[k, :3]
    planned[k, t] = snap[k, 4:7]
    status[k, t], iters[k, t], backtracks[k, t], reason[k, t] = out_i[k]
    omega = np.repeat(dist[k, t], 3) * np.tile(dyn[3], 3)
    ref.simulate(xs[k, t], omega[None, :], snap[k, None, :3], dyn, xs[k, t + 1 : t + 2])


def run_model_batch(
    config: MPCConfig,
    steps: int,
    seeds: Sequence[int],
    x0: ArrayLike | None = None,
    noise: float = 0.5,
    disturbance: float = 1.0,
    disturbance_feedback: Literal["none", "previous"] = "none",
    backend: Literal["numba", "numpy"] = "numba",
    threads: int | None = None,
    infos: Sequence[RunInfo] | None = None,
    lanes: int | None = None,
) -> list[RunLog]:
    """K = ``len(seeds)`` runs of the Sec. IV closed loop, advanced together.

    Parameters
    ----------
    config : MPCConfig
    steps : int
        Steps of ``config.dt`` per run.
    seeds : sequence of int
        One seed per run (``numpy.random.default_rng(seed)``, as :func:`run_model`).
    x0 : array_like, shape (K, 9) or (9,), optional
        Initial true states (default: the reference, zeros).
    noise, disturbance : float
        Half-widths of the uniform measurement noise and acceleration disturbance (m/s²).
    disturbance_feedback : {"none", "previous"}
        As for :func:`run_model`.
    backend : {"numba", "numpy"}
        ``"numpy"``: the NumPy twins (slow; the reference).
    threads : int, optional
        At most this many numba threads for the parallel loop (default: numba's current setting; never
        more than K; numba's setting is restored afterwards).
    infos : sequence of RunInfo, optional
        The logs' metadata, one per run (default: :func:`run_model`'s, with ``seeds[k]``).
    lanes : int, optional
        Solve on lanes of this width (:mod:`fovmpc.solver.lanes`, :func:`model_plant_lanes`: one thread,
        the K Newton solves vectorised across the runs; ``threads`` is then not used). The results equal
        the default path's to 1e-12 (the same iterations, statuses and fallbacks). Default None: the
        problems in parallel over numba's threads (:func:`model_plant_batch`). A configuration the lanes do
        not implement (:func:`fovmpc.solver.lanes.lanes_supported`) and ``backend="numpy"`` take that path.

    Returns
    -------
    list of RunLog
        Run ``k`` as :func:`run_model` with ``seeds[k]`` and ``x0[k]`` would return it (to round-off, see
        the module docstring); ``solve_time_s`` holds the batch's wall time divided by ``K · steps``.
    """
    steps = positive_int("steps", steps)
    seeds = [int(s) for s in seeds]
    K = len(seeds)
    if K == 0:
        raise ValueError("seeds must hold at least one seed, got none")
    noise = nonneg("noise", noise)
    disturbance = nonneg("disturbance", disturbance, "m/s²")
    if infos is not None and len(infos) != K:
        raise ValueError(f"infos must hold one RunInfo per seed ({K}), got {len(infos)}")
    if disturbance_feedback not in ("none", "previous"):
        raise ValueError(f"disturbance_feedback must be 'none' or 'previous', got {disturbance_feedback!r}")
    if threads is not None and not 1 <= int(threads) <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads must be in [1, {numba.config.NUMBA_NUM_THREADS}], got {threads!r}")
    if lanes is not None:
        lanes = positive_int("lanes", lanes)
    bm = BatchedMPC(config, K, backend=backend)
    T = int(steps)
    xs = np.zeros((K, T + 1, NX))
    if x0 is not None:
        x0a = np.asarray(x0, dtype=np.float64)
        if x0a.shape not in ((NX,), (K, NX)) or not np.isfinite(x0a).all():
            raise ValueError(f"x0 must be finite of shape (9,) or ({K}, 9), got shape {x0a.shape}")
        xs[:, 0] = x0a
    # the draws of run_model: uniform(low, high) is low + (high − low)·random(), nine then three a step
    raw = np.stack([np.random.default_rng(s).random((T, NX + 3)) for s in seeds])
    nz = -noise + (noise - -noise) * raw[:, :, :NX]
    dist = -disturbance + (disturbance - -disturbance) * raw[:, :, NX:]
    nz, dist = np.ascontiguousarray(nz), np.ascontiguousarray(dist)
    Y, WM1, WM = np.zeros((K, NX)), np.zeros((K, NX)), np.zeros((K, bm.N, NX))
    told = np.zeros((K, T, 3))
    us, planned = np.zeros((K, T, NU)), np.zeros((K, T, NU))
    status, iters, backtracks, reason = (np.zeros((K, T), dtype=np.int64) for _ in range(4))
    phase1 = np.zeros((K, T), dtype=bool)
    start = np.zeros(K, dtype=np.int64)
    pause = np.zeros(K, dtype=np.int64)
    uwork, omega = np.zeros((K, 1, NU)), np.zeros((K, 1, NX))
    feedback = disturbance_feedback == "previous"
    kern = model_plant_batch if backend == "numba" else _model_plant_numpy
    logs = (told, us, planned, status, iters, backtracks, reason, pause, uwork, omega, phase1)
    t0 = time.perf_counter()
    bm.prepare_step()  # one stage per step, the nominal faces
    on_lanes = lanes is not None and backend == "numba" and ln.lanes_supported(bm.problem.ipar) is None
    if on_lanes:
        lws = ln.LaneWorkspace(bm.N, bm.layout.rows, lanes)
        extra = (ln.offsets_of(bm.layout), lws.fbuf, lws.offsets, lws.ibuf, lws.ensure_queue(K),
                 np.zeros((2, K), dtype=np.int64), np.zeros(K, dtype=np.int64))
    lay = bm.layout
    snap, out_i = lay.work.view(bm.buffers.work, "snap"), lay.iwork.view(bm.buffers.iwork, "out_i")
    dyn = lay.data.view(bm.problem.data, "dyn")
    while True:
        if on_lanes:
            model_plant_lanes(start, feedback, xs, nz, dist, Y, WM1, WM, *logs, *bm.buffers, *bm.problem, *extra)
        else:
            with parallel_over(K, threads):
                kern(start, feedback, xs, nz, dist, Y, WM1, WM, *logs, *bm.buffers, *bm.problem)
        back = np.flatnonzero(pause < T)
        if back.size == 0:
            break
        active = np.zeros(K, dtype=bool)
        active[back] = True
        bm.finish(Y, WM, active, WM1)  # phase I (the kernel left these problems untouched)
        for k in back:
            t = int(pause[k])
            phase1[k, t] = True
            if backend == "numba":
                record_step(t, xs[k, t], uwork[k], dist[k, t], dyn, snap[k], out_i[k], us[k], planned[k], status[k],
                            iters[k], backtracks[k], reason[k], omega[k], xs[k, t + 1])
            else:
                _record_numpy(t, k, xs, dist, dyn, snap, out_i, us, planned, status, iters, backtracks, reason)
            start[k] = t + 1
        start[pause >= T] = T
    wall = time.perf_counter() - t0
    tsolve = np.full(T, wall / (K * T))
    tpl = bm.template
    logs_out = []
    for k in range(K):
        info = infos[k] if infos is not None else RunInfo(
            fov=bm.config.fov, control_dt=bm.config.dt, model_dt=bm.config.dt, estimator=False, plant="model",
            scenario="sec4", seed=seeds[k])
        logs_out.append(model_log(tpl, xs[k], np.ascontiguousarray(xs[k, :T] + nz[k]), dist[k], us[k], status[k],
                                  iters[k], tsolve.copy(), reason[k] != 0, planned[k], backtracks[k], phase1[k],
                                  told[k], info))
    return logs_out
