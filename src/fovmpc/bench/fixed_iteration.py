"""Section ``fixed_iteration``: ``tol = 0, max_iter = k``; the cost of one Newton iteration."""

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
    rows = []
    for k in sizes.fixed_iterations:
        cfg = dataclasses.replace(config, tol=0.0, max_iter=int(k))
        mpc = BarrierMPC(cfg)
        for j in range(min(sizes.warmup, steps)):
            mpc.control(rec.measured[j])
        mpc.reset()
        lat = np.empty(steps, dtype=np.int64)
        its = np.empty(steps, dtype=np.int64)
        bts = np.empty(steps, dtype=np.int64)
        st = np.empty(steps, dtype=np.int64)
        u = np.empty((steps, NU))
        clock = time.perf_counter_ns
        timed_gc()
        for j in range(steps):
            t0 = clock()
            r = mpc.control(rec.measured[j])
            t1 = clock()
            lat[j] = t1 - t0
            its[j] = r.solve.iterations
            bts[j] = r.solve.backtracks
            st[j] = int(r.solve.status)
            u[j] = r.u
        rows.append(
            {
                "max_iter": int(k),
                **latency_stats(lat),
                "iterations_mean": float(its.mean()),
                "backtracks_mean": float(bts.mean()),
                "status": status_counts(st),
                "median_us_per_iteration_taken": float(np.median(lat / np.maximum(its, 1)) / 1e3),
                "max_abs_u_vs_converged": float(np.max(np.abs(u - rec.applied[:steps]))),
            }
        )
    # fit only where the line search does not yet backtrack after convergence (see note)
    clean = [r for r in rows if r["backtracks_mean"] < 0.5]
    it = np.array([r["iterations_mean"] for r in clean])
    med = np.array([r["median_us"] for r in clean])
    out: dict[str, Any] = {"rows": rows, "N": config.horizon}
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
