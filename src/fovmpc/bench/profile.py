"""Section ``profile``: where our time goes (the Python call path against direct numba kernel calls)."""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..model import NU, NX
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, timed_gc

__all__ = ["profile_section"]

F = NDArray[np.float64]


def profile_section(config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any) -> dict[str, Any]:
    """Our call path against direct calls of the numba kernels with the same arguments.

    Two controllers replay the recorded states in lock step: ``A`` through :meth:`BarrierMPC.control`,
    ``B`` through direct kernel calls on its own buffers (``kernels.control_step`` when the solver has
    it, the arguments :meth:`BarrierMPC.control` passes). Before each step of ``B``, the start that
    ``kernels.prepare`` builds from B's stored guess is copied and ``kernels.newton`` is timed on it
    alone. B's arrays are read through its public layout (:attr:`BarrierMPC.layout`, :attr:`BarrierMPC.buffers`,
    :attr:`BarrierMPC.problem`).
    """
    from numba import njit

    from ..solver import kernels as kn

    steps = min(sizes.profile_steps, rec.measured.shape[0])
    log(f"profile: BarrierMPC.control against the numba kernels, {steps} steps")
    A = BarrierMPC(config)
    B = BarrierMPC(config)
    n = config.horizon
    U, X, V = np.zeros((n, NU)), np.zeros((n, NX)), np.zeros((n, NX))
    Xs = np.zeros((n, NX))
    Us = np.zeros((n, NU))
    lay = B.layout
    v = (lay.work.views(B.buffers.work) | lay.iwork.views(B.buffers.iwork) | lay.state.views(B.buffers.state)
         | lay.istate.views(B.buffers.istate) | lay.data.views(B.problem.data))
    u_out = lay.snapshot.view(v["snap"], "u")
    _, w0 = B.normalise_inputs(np.zeros(NX), None)
    fw, iw = np.zeros_like(v["fw"]), np.zeros_like(v["iw"])
    oi, of = np.zeros_like(v["out_i"]), np.zeros(1)
    par, ipar = B.problem.par, B.problem.ipar
    mem = v["mem"]
    paper = config.line_search == "paper"
    data = tuple(v[k] for k in ("dyn", "Q2", "R2", "G", "bx", "ubox"))
    ipar0 = ipar.copy()
    ipar0[kn.I_MAX_ITER] = 0
    has_step = hasattr(kn, "control_step") and hasattr(kn, "prepare")

    @njit(cache=False)
    def noop17(a, b, c, d, e, f, g, h, i, j, k, l, m, nn, o, p, q):  # noqa: E741
        return 0

    @njit(cache=False)
    def noop25(a, b, c, d, e, f, g, h, i, j, k, l, m, nn, o, p, q, r, s, t, u, v, x, y, z):  # noqa: E741
        return 0

    args17 = (w0, w0, U, X, V, *data, par, ipar, fw, iw, oi, of)
    noop17(*args17)
    noop25(*args17, w0, w0, w0, w0, w0, w0, w0, w0)

    step_fn, step_args = B.kernel_call  # the kernel call control() makes

    def step_b(x0: F) -> int:
        step_fn(x0, w0, *step_args)
        return int(v["out_i"][kn.O_STATUS])

    for j in range(min(sizes.warmup, steps)):
        A.control(rec.measured[j])
        B.control(rec.measured[j])
    A.reset()
    B.reset()
    clock = time.perf_counter_ns
    t_ctrl = np.empty(steps, dtype=np.int64)
    t_step = np.full(steps, -1, dtype=np.int64)
    t_prep = np.full(steps, -1, dtype=np.int64)
    t_newt = np.full(steps, -1, dtype=np.int64)
    t_newt0 = np.full(steps, -1, dtype=np.int64)
    t_n17 = np.empty(steps, dtype=np.int64)
    t_n25 = np.empty(steps, dtype=np.int64)
    it_n = np.full(steps, -1, dtype=np.int64)
    it_c = np.empty(steps, dtype=np.int64)
    same = 0
    compared = 0
    timed_gc()
    for j in range(steps):
        x0 = rec.measured[j]
        if has_step:
            if mem[kn.M_PENDING]:  # build B's guess as control_step would (shift of the stored solution)
                kn.shift_guess(par[kn.P_SHIFT], v["SU"], v["SX"], v["SX0"], v["GU"], v["GX"], v["GX0"])
                mem[kn.M_PENDING] = 0
                if ipar[kn.I_WARM] == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1:
                    kn.shift_gains(par[kn.P_SHIFT], v["SK"], v["GK"])
            use = bool(mem[kn.M_HAS_GUESS] == 1)
            use_gk = bool(ipar[kn.I_WARM] == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1)
            t0 = clock()
            code = kn.prepare(x0, w0, U, X, V, v["GU"], v["GX"], v["GX0"], use, v["hover"], v["uin"], v["dyn"],
                              v["Kfb"], v["GK"], use_gk, v["G"], v["bx"], v["ubox"], paper, Us, Xs)
            t1 = clock()
            t_prep[j] = t1 - t0
            if code == 0:
                U0, X0 = U.copy(), X.copy()
                t0 = clock()
                kn.newton(x0, w0, U, X, V, *data, v["lin"], par, ipar0, fw, iw, oi, of)
                t1 = clock()
                t_newt0[j] = t1 - t0
                np.copyto(U, U0)
                np.copyto(X, X0)
                V[:] = 0.0
                t0 = clock()
                kn.newton(x0, w0, U, X, V, *data, v["lin"], par, ipar, fw, iw, oi, of)
                t1 = clock()
                t_newt[j] = t1 - t0
                it_n[j] = oi[kn.O_ITER]
                t0 = clock()
                code_b = step_b(x0)
                t1 = clock()
                t_step[j] = t1 - t0
                if code_b < 0:  # cannot happen after prepare() said 0, but stay in lock step
                    B.control(x0)
            else:
                B.control(x0)  # phase I: the Python path (the kernel changed nothing)
        t0 = clock()
        noop17(*args17)
        t1 = clock()
        t_n17[j] = t1 - t0
        t0 = clock()
        noop25(*args17, w0, w0, w0, w0, w0, w0, w0, w0)
        t1 = clock()
        t_n25[j] = t1 - t0
        t0 = clock()
        r = A.control(x0)
        t1 = clock()
        t_ctrl[j] = t1 - t0
        it_c[j] = r.solve.iterations
        if t_newt[j] >= 0:
            compared += 1
            same += bool(np.array_equal(U, r.solve.inputs) and np.array_equal(u_out, r.u))
    ok = t_newt >= 0

    def med(a: NDArray[np.int64]) -> float:
        return float(np.median(a) / 1e3) if a.size else float("nan")

    ctrl = med(t_ctrl[ok]) if ok.any() else med(t_ctrl)
    kern_step = med(t_step[ok]) if ok.any() else float("nan")
    newt = med(t_newt[ok]) if ok.any() else float("nan")
    per_it = (t_newt[ok] - t_newt0[ok]) / np.maximum(it_n[ok], 1)
    # cProfile of the Python path (profiler overhead inflates the absolute numbers; the ranking is the point)
    A.reset()
    prof = cProfile.Profile()
    prof.enable()
    for j in range(steps):
        A.control(rec.measured[j])
    prof.disable()
    ps = pstats.Stats(prof, stream=io.StringIO())
    top = []
    for (file, line, fn), (_cc, nc, tt, ct, _) in sorted(ps.stats.items(), key=lambda kv: -kv[1][2])[:12]:  # type: ignore[attr-defined]
        top.append(
            {"function": f"{os.path.basename(file)}:{line}:{fn}", "calls": int(nc),
             "tottime_us_per_step": tt / steps * 1e6, "cumtime_us_per_step": ct / steps * 1e6}
        )
    return {
        "steps": steps,
        "kernel_steps_compared": int(compared),
        "kernel_same_answer_fraction": float(same / compared) if compared else float("nan"),
        "kernel_iterations_equal_fraction": float(np.mean(it_n[ok] == it_c[ok])) if ok.any() else float("nan"),
        "control_median_us": ctrl,
        "control_step_kernel_median_us": kern_step,
        "newton_kernel_median_us": newt,
        "newton_kernel_zero_iterations_median_us": med(t_newt0[ok]) if ok.any() else float("nan"),
        "newton_per_iteration_median_us": float(np.median(per_it) / 1e3) if ok.any() else float("nan"),
        "newton_iterations_mean": float(it_n[ok].mean()) if ok.any() else float("nan"),
        "prepare_kernel_median_us": med(t_prep[t_prep >= 0]) if (t_prep >= 0).any() else float("nan"),
        "numba_dispatch_17_args_median_us": med(t_n17),
        "numba_dispatch_25_args_median_us": med(t_n25),
        "python_path_median_us": ctrl - kern_step,
        "outside_newton_median_us": ctrl - newt,
        "newton_share_of_control": newt / ctrl if ctrl > 0 else float("nan"),
        "cprofile_top_tottime": top,
        "note": "python_path = control - control_step kernel (input checks, result copies, dataclasses); "
        "outside_newton = control - newton kernel (adds prepare: clip + forward simulation + interior "
        "check, and the restart check + warm-start shift); dispatch = a no-op njit call with as many array "
        "arguments",
    }
