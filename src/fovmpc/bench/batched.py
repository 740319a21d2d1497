"""Section ``batched``: closed-loop steps per second per core of the batched Sec. IV model-plant loop
(:func:`fovmpc.runs.batched.run_model_batch`), K = 1, 16, 256 runs at once, on one numba thread and on
all of them, against the same loop through :func:`fovmpc.runs.model_plant.run_model` (one Python call per
step) in the same process.

Per core = steps / wall time / the threads that can work (``min(K, threads)``: the batched loop runs K
problems, so K = 1 uses one thread whatever numba's setting). Each row also has the process CPU time per
step, which other load on the machine inflates less than wall time (it still counts cache and
scheduler effects), and the ratio of either to ``run_model``'s measured the same way.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from ..config import MPCConfig
from ..runs.batched import run_model_batch
from ..runs.model_plant import random_initial_state, run_model
from .common import BenchSizes, CpuWall, timed_gc

__all__ = ["batched_section", "SCALED_TARGET"]

#: The issue's goal, 200 k batched steps/s per core where ``run_model`` made 27 k: as a ratio to
#: ``run_model`` in the same run (absolute rates differ by machine).
SCALED_TARGET = 200e3 / 27e3


def _row(config: MPCConfig, K: int, steps: int, threads: int, rng: np.random.Generator, log: Any) -> dict[str, Any]:
    x0 = np.stack([random_initial_state(config, rng) for _ in range(K)])
    seeds = [int(s) for s in rng.integers(0, 2**31, K)]
    cores = min(K, threads)
    log(f"batched: K={K}, {steps} steps each, {cores} numba thread(s)")
    timed_gc()
    with CpuWall() as cw:
        runs = run_model_batch(config, steps, seeds, x0=x0, threads=threads)
    total = K * steps
    return {
        "K": int(K), "threads": cores, "steps": total, "wall_s": cw.wall_s, "cpu_s": cw.cpu_s,
        "steps_per_s": total / cw.wall_s, "steps_per_s_per_core": total / cw.wall_s / cores,
        "cpu_us_per_step": cw.cpu_s / total * 1e6,
        "iterations_mean": float(np.mean([r.iterations.mean() for r in runs])),
        "phase1_calls": int(sum(r.phase1.sum() for r in runs)),
        "fallbacks": int(sum(r.fallback.sum() for r in runs)),
    }


def batched_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    """Throughput of the batched loop for each K in ``sizes.batch_sizes``, 1 thread and all threads.

    Each K: ``K`` runs of ``sizes.batch_steps`` steps from random initial states (design.md §1),
    Sec. IV noise and disturbance; timed once after an untimed warm-up run (the same states and draws
    for both thread counts). ``run_model`` is timed before and after the batched rows (the mean is
    the reference), so that load changing during the section shows as the two disagreeing.

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
    seed : int
    log : callable

    Returns
    -------
    dict
        ``rows`` (all threads) and ``rows_1_thread``, one per K: steps/s per core, CPU µs per step,
        ratios to ``run_model``; ``run_model_steps_per_s`` and ``run_model_cpu_us_per_step``;
        ``best_steps_per_s_per_core`` (over every row, both thread counts: each is per core) and
        ``best_row`` (its K and threads), ``best_over_run_model``, ``scaled_target_steps_per_s`` (the goal on this
        machine, :data:`SCALED_TARGET` × ``run_model``; the plot draws it) and ``scaled_target_met`` (best ≥
        that).
    """
    threads = numba.get_num_threads()
    steps = sizes.batch_steps
    run_model_batch(config, 5, [seed, seed + 1])  # JIT cache load, phase-I set-up
    n_single = min(steps, 2000)

    def single() -> tuple[float, float]:
        log(f"batched: the same loop through run_model, {n_single} steps (one Python call per step)")
        run_model(config, 10, seed)
        timed_gc()
        with CpuWall() as cw:
            run_model(config, n_single, seed, x0=random_initial_state(config, np.random.default_rng(seed + 56)))
        return n_single / cw.wall_s, cw.cpu_s / n_single * 1e6

    before = single()
    tables: dict[int, list[dict[str, Any]]] = {}
    for th in sorted({1, threads}):
        rng = np.random.default_rng(seed + 55)  # the same runs for every thread count
        tables[th] = [_row(config, int(K), steps, th, rng, log) for K in sizes.batch_sizes]
    after = single()
    rate = 0.5 * (before[0] + after[0])
    cpu_us = 0.5 * (before[1] + after[1])
    for rows in tables.values():
        for r in rows:
            r["over_run_model"] = r["steps_per_s_per_core"] / rate
            r["cpu_over_run_model"] = cpu_us / r["cpu_us_per_step"]
    rows = tables[threads]
    # every row is per core (divided by the threads that could work), the 1-thread ones too
    best_row = max((r for t in tables.values() for r in t), key=lambda r: r["steps_per_s_per_core"])
    best = best_row["steps_per_s_per_core"]
    return {
        "threads": threads,
        "rows": rows,
        "rows_1_thread": tables[1],
        "run_model_steps_per_s": rate,
        "run_model_steps_per_s_before_after": [before[0], after[0]],
        "run_model_cpu_us_per_step": cpu_us,
        "best_steps_per_s_per_core": best,
        "best_row": {"K": best_row["K"], "threads": best_row["threads"]},
        "best_over_run_model": best / rate,
        "scaled_target": SCALED_TARGET,
        "scaled_target_steps_per_s": SCALED_TARGET * rate,
        "scaled_target_met": bool(best / rate >= SCALED_TARGET),
        "note": "wall time of run_model_batch (draws, kernel, phase-I steps in Python, RunLogs); per core = "
        "divided by min(K, numba threads); cpu = process CPU time (all threads) per step",
    }
