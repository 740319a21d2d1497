"""Section ``fixed_iteration``: ``tol = 0, max_iter = k``; the cost of one Newton iteration.

One controller per k replays the closed-loop section's states through :meth:`BarrierMPC.control_into` (the hot
path, as the closed-loop section's turns), so the fit's per-call part is the fixed work of that call; the controllers take turns
(:func:`~fovmpc.bench.loop.interleaved_replays`, in order of k), so the fit of time against
iterations compares calls made over the same stretch of time (timed one k after another, a drift of the
machine's speed once gave the fit a negative slope).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..solver import BarrierMPC, FallbackReason
from . import loop as lp
from .common import BenchSizes, latency_stats, status_counts, timed_gc
from .qp import QPSolution

__all__ = ["fixed_iteration_section"]


class _Counted:
    """Ours (:func:`~fovmpc.bench.loop.ours_as_peer`), also keeping each call's backtracks and status code,
    which the benchmark's record does not hold (``report`` runs outside the clock)."""

    def __init__(self, mpc: BarrierMPC) -> None:
        self._mpc = mpc
        self._ours = lp.ours_as_peer(mpc)
        self.call = self._ours.call
        self.backtracks: list[int] = []
        self.status: list[int] = []
        self.phase1: list[bool] = []

    def report(self, r: FallbackReason) -> QPSolution:
        self.backtracks.append(self._mpc.last_backtracks)
        self.status.append(int(self._mpc.last_status))
        self.phase1.append(self._mpc.last_phase1)
        return self._ours.report(r)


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
    peers = {k: _Counted(mpc) for k, mpc in mpcs.items()}
    timed_gc()
    turns = lp.interleaved_replays(peers, rec.measured[:steps], rec.w_model[:steps])
    rows = []
    for k in ks:
        t, bts = turns[k], np.array(peers[k].backtracks)
        no_p1 = ~np.array(peers[k].phase1, dtype=bool)
        rows.append(
            {
                "max_iter": k,
                **latency_stats(t.latency_ns),
                "iterations_mean": float(t.iterations.mean()),
                "phase1_calls": int((~no_p1).sum()),
                "median_us_without_phase1": float(np.median(t.latency_ns[no_p1]) / 1e3) if no_p1.any() else None,
                "iterations_mean_without_phase1": float(t.iterations[no_p1].mean()) if no_p1.any() else None,
                "backtracks_mean": float(bts.mean()),
                "status": status_counts(np.array(peers[k].status)),
                "median_us_per_iteration_taken": float(np.median(t.latency_ns / np.maximum(t.iterations, 1)) / 1e3),
                "max_abs_u_vs_converged": float(np.max(np.abs(t.u0 - rec.applied[:steps]))),
            }
        )
    # fit only where the line search does not yet backtrack after convergence (see note)
    clean = [r for r in rows if r["backtracks_mean"] < 0.5 and r["median_us_without_phase1"] is not None]
    it = np.array([r["iterations_mean_without_phase1"] for r in clean])
    med = np.array([r["median_us_without_phase1"] for r in clean])
    out: dict[str, Any] = {"rows": rows, "N": config.horizon,
                           "timing": f"the max_iter values in turns of {lp.INTERLEAVE_BLOCK} calls"}
    if len(clean) >= 2 and np.ptp(it) > 0:
        slope, icpt = np.polyfit(it, med, 1)
        out["per_iteration_us"] = float(slope)
        out["overhead_us"] = float(icpt)
        out["fit"] = (
            "median_us = overhead_us + per_iteration_us * iterations_mean over the calls that did not run phase I "
            "(with few iterations the plans are poorer and more starts need the LP, whose cost is not the call's "
            "fixed work), least squares over the max_iter values "
            f"{[r['max_iter'] for r in clean]} (those with backtracks_mean < 0.5)"
        )
        it_all = np.array([r["iterations_mean"] for r in clean])
        med_all = np.array([r["median_us"] for r in clean])
        if np.ptp(it_all) > 0:
            slope_all, icpt_all = np.polyfit(it_all, med_all, 1)
            out["all_calls"] = {"per_iteration_us": float(slope_all), "overhead_us": float(icpt_all)}
    out["note"] = (
        "tol = 0 never converges by tolerance: once the residual is at rounding level the residual line "
        "search cannot decrease it and backtracks up to max_backtrack times per iteration (backtracks_mean); "
        "those rows cost more per iteration and are left out of the fit"
    )
    return out
