"""Section ``batched``: closed-loop steps per second per core of the batched Sec. IV model-plant loop
(:func:`fovmpc.runs.batched.run_model_batch`), K = 1, 16, 256 runs at once, against the same loop
through :func:`fovmpc.runs.model_plant.run_model` (one Python call per step) in the same process.
"""

from __future__ import annotations

import time
from typing import Any

import numba
import numpy as np

from ..config import MPCConfig
from ..runs.batched import run_model_batch
from ..runs.model_plant import random_initial_state, run_model
from .common import BenchSizes, timed_gc

__all__ = ["batched_section"]


def batched_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    """Throughput of the batched loop for each K in ``sizes.batch_sizes``.

    Each K: ``K`` runs of ``sizes.batch_steps`` steps from random initial states (design.md §1),
    Sec. IV noise and disturbance; timed once after an untimed warm-up run. Steps per second per core
    = K · steps / wall time / numba threads used.

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
    seed : int
    log : callable
    """
    threads = numba.get_num_threads()
    steps = sizes.batch_steps
    rng = np.random.default_rng(seed + 55)
    run_model_batch(config, 5, [seed, seed + 1])  # JIT cache load, phase-I set-up
    rows = []
    for K in sizes.batch_sizes:
        x0 = np.stack([random_initial_state(config, rng) for _ in range(K)])
        seeds = [int(s) for s in rng.integers(0, 2**31, K)]
        log(f"batched: K={K}, {steps} steps each, {threads} numba threads")
        timed_gc()
        t0 = time.perf_counter()
        runs = run_model_batch(config, steps, seeds, x0=x0)
        wall = time.perf_counter() - t0
        total = K * steps
        rows.append({
            "K": int(K), "steps": total, "wall_s": wall, "steps_per_s": total / wall,
            "steps_per_s_per_core": total / wall / threads,
            "iterations_mean": float(np.mean([r.iterations.mean() for r in runs])),
            "phase1_calls": int(sum(r.phase1.sum() for r in runs)),
            "fallbacks": int(sum(r.fallback.sum() for r in runs)),
        })
    n_single = min(steps, 2000)
    log(f"batched: the same loop through run_model, {n_single} steps (one Python call per step)")
    run_model(config, 10, seed)
    timed_gc()
    t0 = time.perf_counter()
    run_model(config, n_single, seed, x0=random_initial_state(config, rng))
    single = n_single / (time.perf_counter() - t0)
    best = max(r["steps_per_s_per_core"] for r in rows)
    return {
        "threads": threads,
        "rows": rows,
        "run_model_steps_per_s": single,
        "best_steps_per_s_per_core": best,
        "best_over_run_model": best / single,
        "note": "wall time of run_model_batch (draws, kernel, phase-I steps in Python, RunLogs); "
        "per core = divided by numba's thread count",
    }
