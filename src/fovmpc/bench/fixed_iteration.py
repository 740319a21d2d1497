"""Section ``fixed_iteration``: ``tol = 0, max_iter = k``; the cost of one Newton iteration.

One controller per k replays the closed-loop section's states; the controllers take turns
(:data:`~fovmpc.bench.loop.INTERLEAVE_BLOCK` calls each, in order of k), so the fit of time against
iterations compares calls made over the same stretch of time (timed one k after another, a drift of the
machine's speed once gave the fit a negative slope).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..model import NU
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, latency_stats, status_counts, timed_gc

__all__ = ["fixed_iteration_section"]


def fixed_iteration_section(
    config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any
) -> dict[str, Any]:
    steps = min(sizes.fixed_steps, rec.measured.shape[0])
    log(f"fixed iterations: k in {list(sizes.fixed_iterations)}, {steps} replayed states each")
    ks = [int(k) for k in sizes.fixed_iterations]
    mpcs = {k: BarrierMPC(dataclasses.replace(config, tol=0.0, max_iter=k)) for k in ks}
    for mpc in mpcs.values():  # untimed: code paths, caches
        for j in range(min(sizes.warmup, steps)):
            mpc.control(rec.measured[j])
        mpc.reset()
    lat = {k: np.empty(steps, dtype=np.int64) for k in ks}
    its = {k: np.empty(steps, dtype=np.int64) for k in ks}
    bts = {k: np.empty(steps, dtype=np.int64) for k in ks}
    st = {k: np.empty(steps, dtype=np.int64) for k in ks}
    u = {k: np.empty((steps, NU)) for k in ks}
    clock = time.perf_counter_ns
    timed_gc()
    for a in range(0, steps, lp.INTERLEAVE_BLOCK):
        for k in ks:
            mpc, lk, ik, bk, sk, uk = mpcs[k], lat[k], its[k], bts[k], st[k], u[k]
            for j in range(a, min(a + lp.INTERLEAVE_BLOCK, steps)):
                t0 = clock()
                r = mpc.control(rec.measured[j])
                t1 = clock()
                lk[j] = t1 - t0
                ik[j] = r.solve.iterations
                bk[j] = r.solve.backtracks
                sk[j] = int(r.solve.status)
                uk[j] = r.u
    rows = []
    for k in ks:
        rows.append(
            {
                "max_iter": k,
                **latency_stats(lat[k]),
                "iterations_mean": float(its[k].mean()),
                "backtracks_mean": float(bts[k].mean()),
                "status": status_counts(st[k]),
                "median_us_per_iteration_taken": float(np.median(lat[k] / np.maximum(its[k], 1)) / 1e3),
                "max_abs_u_vs_converged": float(np.max(np.abs(u[k] - rec.applied[:steps]))),
            }
        )
    # fit only where the line search does not yet backtrack after convergence (see note)
    clean = [r for r in rows if r["backtracks_mean"] < 0.5]
    it = np.array([r["iterations_mean"] for r in clean])
    med = np.array([r["median_us"] for r in clean])
    out: dict[str, Any] = {"rows": rows, "N": config.horizon,
                           "timing": f"the max_iter values in turns of {lp.INTERLEAVE_BLOCK} calls"}
    if len(clean) >= 2 and np.ptp(it) > 0:
        slope, icpt = np.polyfit(it, med, 1)
        out["per_iteration_us"] = float(slope)
        out["overhead_us"] = float(icpt)
        out["fit"] = (
            "median_us = overhead_us + per_iteration_us * iterations_mean, least squares over the max_iter "
            f"values {[r['max_iter'] for r in clean]} (those with backtracks_mean < 0.5)"
        )
    out["note"] = (
        "tol = 0 never converges by tolerance: once the residual is at rounding level the residual line "
        "search cannot decrease it and backtracks up to max_backtrack times per iteration (backtracks_mean); "
        "those rows cost more per iteration and are left out of the fit"
    )
    return out
