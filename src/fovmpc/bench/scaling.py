"""Section ``scaling``: median time per call against the horizon N, ours and OSQP's.

Per N: the seeded closed loop is run once (its iterations, phase-I calls and fallbacks), then ours, from a
fresh controller (the loop's calls again, checked), and OSQP take turns on its recorded states
(:func:`~fovmpc.bench.loop.interleaved_replays`): both are timed over the same stretch of time, so a drift
of the machine's speed between them does not enter their ratio or the t(N = 100) / t(N = 10) ratio.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, latency_stats, timed_gc, warm_ours, warm_peer
from .qp import OsqpMPC

__all__ = ["scaling_section"]


def scaling_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    for n in sizes.horizons:
        cfg = dataclasses.replace(config, horizon=int(n))
        log(f"scaling: N={n}, {sizes.scaling_steps} steps (the loop, then ours and OSQP taking turns on its states)")
        warm_ours(cfg, min(sizes.warmup, 10), seed)
        rec = lp.closed_loop(BarrierMPC(cfg), sizes.scaling_steps, seed)
        factory = lambda cfg=cfg: OsqpMPC(cfg)  # noqa: E731
        warm_peer(factory, rec.measured, rec.w_model, min(sizes.warmup, 10))
        timed_gc()
        turns = lp.interleaved_replays({"ours": lp.ours_as_peer(BarrierMPC(cfg)), "osqp": factory()}, rec.measured,
                                       rec.w_model)
        ours_ns, r = turns["ours"].latency_ns, turns["osqp"]
        same = bool(np.array_equal(turns["ours"].u0, rec.applied))
        rows.append(
            {
                "N": int(n),
                "ours": {**latency_stats(ours_ns), "iterations_mean": float(rec.iterations.mean()),
                         "fallbacks": int(rec.fallback.sum()), "phase1_calls": int(rec.phase1.sum()),
                         "median_us_without_phase1": float(np.median(ours_ns[~rec.phase1]) / 1e3)
                         if (~rec.phase1).any() else None,
                         "same_inputs_as_loop": same, "loop_median_us": float(np.median(rec.latency_ns) / 1e3)},
                "osqp": {**latency_stats(r.latency_ns), "iterations_mean": float(r.iterations.mean()),
                         "failed": int((~r.ok).sum())},
            }
        )
    out: dict[str, Any] = {
        "timing": f"ours and OSQP in turns of {lp.INTERLEAVE_BLOCK} calls on each N's recorded states",
        "N": [r["N"] for r in rows],
        "ours_median_us": [r["ours"]["median_us"] for r in rows],
        "osqp_median_us": [r["osqp"]["median_us"] for r in rows],
        "ours_p99_us": [r["ours"]["p99_us"] for r in rows],
        "osqp_p99_us": [r["osqp"]["p99_us"] for r in rows],
        "ours_iterations_mean": [r["ours"]["iterations_mean"] for r in rows],
        "ours_phase1_fraction": [r["ours"]["phase1_calls"] / r["ours"]["n"] for r in rows],
        "ours_median_us_without_phase1": [r["ours"]["median_us_without_phase1"] for r in rows],
        "osqp_iterations_mean": [r["osqp"]["iterations_mean"] for r in rows],
        "rows": rows,
    }
    by_n = {r["N"]: r for r in rows}
    for who in ("ours", "osqp"):
        if 10 in by_n and 100 in by_n:
            out[f"{who}_t100_over_t10"] = by_n[100][who]["median_us"] / by_n[10][who]["median_us"]
            if who == "ours" and by_n[100]["ours"]["median_us_without_phase1"] is not None:
                out["ours_t100_over_t10_without_phase1"] = (
                    by_n[100]["ours"]["median_us_without_phase1"] / by_n[10]["ours"]["median_us_without_phase1"]
                )
        if len(rows) >= 2:
            ln = np.log([r["N"] for r in rows])
            lt = np.log([r[who]["median_us"] for r in rows])
            out[f"{who}_loglog_slope"] = float(np.polyfit(ln, lt, 1)[0])
        # ours: from the calls without phase I (the LP is not a Newton iteration)
        key = "median_us_without_phase1" if who == "ours" else "median_us"
        per_stage = [
            None if r[who][key] is None else r[who][key] / max(r[who]["iterations_mean"], 1e-12) / r["N"]
            for r in rows
        ]
        out[f"{who}_us_per_iteration_per_stage"] = per_stage
    return out
