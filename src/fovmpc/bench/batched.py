"""Section ``batched``: closed-loop steps per second per core of the batched Sec. IV model-plant loop
(:func:`fovmpc.runs.batched.run_model_batch`), K = 1, 16, 256 runs at once, on one numba thread and on
all of them, against the same loop through :func:`fovmpc.runs.model_plant.run_model` (one Python call per
step) in the same process.

Per core = steps / wall time / the threads that can work (``min(K, threads)``: the batched loop runs K
problems, so K = 1 uses one thread whatever numba's setting). Each row also has the process CPU time per
step, which other load on the machine inflates less than wall time (it still counts cache and
scheduler effects), and the ratio of either to ``run_model``'s measured the same way.

The machine is shared, and its speed drifts by up to 2× within minutes. So each row is timed
``BenchSizes.batch_repeats`` times, each time right after a ``run_model`` run of its own, and a row's
ratio is the median of those paired ratios (``over_run_model``); its rate is that of its fastest repeat.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from ..config import MPCConfig
from ..runs.batched import run_model_batch
from ..runs.model_plant import random_initial_state, run_model
from ..solver.lanes_riccati import LANES as GEN_LANES
from .common import BenchSizes, CpuWall, timed_gc

__all__ = ["batched_section", "LANES", "SCALED_TARGET"]

#: The project's goal, 200 k batched steps/s per core where ``run_model`` made 27 k: as a ratio to
#: ``run_model`` in the same run (absolute rates differ by machine).
SCALED_TARGET = 200e3 / 27e3

#: The lane width of the section's lanes rows (:func:`run_model_batch` with ``lanes=``, one thread): the
#: width of the generated Riccati stage, the fastest (docs/performance.md "Batched across lanes").
LANES = GEN_LANES


def _row(config: MPCConfig, K: int, steps: int, threads: int, rng: np.random.Generator, single: Any,
         repeats: int, log: Any, lanes: int | None = None) -> dict[str, Any]:
    x0 = np.stack([random_initial_state(config, rng) for _ in range(K)])
    seeds = [int(s) for s in rng.integers(0, 2**31, K)]
    cores = 1 if lanes is not None else min(K, threads)
    how = f"on {lanes} lanes" if lanes is not None else f"{cores} numba thread(s)"
    log(f"batched: K={K}, {steps} steps each, {how}, {repeats} repeat(s) after run_model")
    total = K * steps
    reps = []
    for _ in range(repeats):
        ref_rate, ref_cpu_us = single()
        timed_gc()
        with CpuWall() as cw:
            runs = run_model_batch(config, steps, seeds, x0=x0, threads=threads, lanes=lanes)
        reps.append((cw.wall_s, cw.cpu_s, ref_rate, ref_cpu_us))
    best = min(reps, key=lambda r: r[0])
    return {
        "K": int(K), "threads": cores, "lanes": lanes, "steps": total, "repeats": repeats, "wall_s": best[0], "cpu_s": best[1],
        "steps_per_s": total / best[0], "steps_per_s_per_core": total / best[0] / cores,
        "cpu_us_per_step": best[1] / total * 1e6,
        # each repeat against the run_model run just before it; the median of those ratios
        "over_run_model": float(np.median([total / w / cores / rr for w, _, rr, _ in reps])),
        "cpu_over_run_model": float(np.median([rc / (c / total * 1e6) for _, c, _, rc in reps])),
        "steps_per_s_per_core_repeats": [total / w / cores for w, _, _, _ in reps],
        "run_model_steps_per_s_paired": [r[2] for r in reps],
        "run_model_cpu_us_paired": [r[3] for r in reps],
        "iterations_mean": float(np.mean([r.iterations.mean() for r in runs])),
        "phase1_calls": int(sum(r.phase1.sum() for r in runs)),
        "fallbacks": int(sum(r.fallback.sum() for r in runs)),
    }


def batched_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    """Throughput of the batched loop for each K in ``sizes.batch_sizes``, 1 thread and all threads.

    Each K: ``K`` runs of ``sizes.batch_steps`` steps from random initial states (docs/design.md §1),
    Sec. IV noise and disturbance (the same states and draws for both thread counts), timed
    ``sizes.batch_repeats`` times, each right after a ``run_model`` run (one Python call per step) of
    the same length: the ratio of each pair is taken while the machine runs at one speed, and the
    spread of the ``run_model`` runs (``run_model_steps_per_s_range``) shows how much that speed moved
    during the section.

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
    seed : int
    log : callable

    Returns
    -------
    dict
        ``rows`` (all threads) and ``rows_1_thread``, one per K: steps/s per core (fastest repeat), CPU µs
        per step, ratios to ``run_model`` (median over the repeats of each against its paired run);
        ``run_model_steps_per_s`` and ``run_model_cpu_us_per_step`` (medians of the paired runs) and
        ``run_model_steps_per_s_range``;
        ``best_row`` (K and threads of the row with the highest ratio, over both thread counts: each row is
        per core), its ``best_steps_per_s_per_core`` and ``best_over_run_model``; ``scaled_target_steps_per_s``
        (the goal on this machine, :data:`SCALED_TARGET` × ``run_model``; the plot draws it) and
        ``scaled_target_met`` (the best ratio ≥ :data:`SCALED_TARGET`); ``rows_lanes``, the same runs on
        :data:`LANES` lanes (one thread, :mod:`fovmpc.solver.lanes`), with ``lanes``, ``best_lanes_row``,
        ``best_lanes_steps_per_s_per_core``, ``best_lanes_over_run_model`` and ``lanes_scaled_target_met``
        (the ``best_*`` keys above stay over the thread rows).
    """
    threads = numba.get_num_threads()
    steps = sizes.batch_steps
    run_model_batch(config, 5, [seed, seed + 1])  # JIT cache load, phase-I set-up
    n_single = min(steps, 2000)

    def single() -> tuple[float, float]:
        run_model(config, 10, seed)
        timed_gc()
        with CpuWall() as cw:
            run_model(config, n_single, seed, x0=random_initial_state(config, np.random.default_rng(seed + 56)))
        return n_single / cw.wall_s, cw.cpu_s / n_single * 1e6

    tables: dict[int, list[dict[str, Any]]] = {}
    for th in sorted({1, threads}):
        rng = np.random.default_rng(seed + 55)  # the same runs for every thread count
        tables[th] = [_row(config, int(K), steps, th, rng, single, sizes.batch_repeats, log)
                      for K in sizes.batch_sizes]
    rng = np.random.default_rng(seed + 55)  # the same runs again, their solves on lanes
    run_model_batch(config, 5, [seed, seed + 1], lanes=LANES)  # JIT cache load
    lanes_rows = [_row(config, int(K), steps, 1, rng, single, sizes.batch_repeats, log, lanes=LANES)
                  for K in sizes.batch_sizes]
    rows = tables[threads]
    every = [r for t in tables.values() for r in t]
    best_lanes = max(lanes_rows, key=lambda r: r["over_run_model"])
    paired = [v for r in every for v in r["run_model_steps_per_s_paired"]]
    rate = float(np.median(paired))
    cpu_us = float(np.median([v for r in every for v in r["run_model_cpu_us_paired"]]))
    # every row is per core (divided by the threads that could work), the 1-thread ones too
    best_row = max(every, key=lambda r: r["over_run_model"])
    best = best_row["steps_per_s_per_core"]
    return {
        "threads": threads,
        "rows": rows,
        "rows_1_thread": tables[1],
        "run_model_steps_per_s": rate,
        "run_model_steps_per_s_range": [min(paired), max(paired)],
        "run_model_cpu_us_per_step": cpu_us,
        "best_steps_per_s_per_core": best,
        "best_row": {"K": best_row["K"], "threads": best_row["threads"]},
        "best_over_run_model": best_row["over_run_model"],
        "scaled_target": SCALED_TARGET,
        "scaled_target_steps_per_s": SCALED_TARGET * rate,
        "scaled_target_met": bool(best_row["over_run_model"] >= SCALED_TARGET),
        "lanes": LANES,
        "rows_lanes": lanes_rows,
        "best_lanes_row": {"K": best_lanes["K"], "lanes": LANES},
        "best_lanes_steps_per_s_per_core": best_lanes["steps_per_s_per_core"],
        "best_lanes_over_run_model": best_lanes["over_run_model"],
        "lanes_scaled_target_met": bool(best_lanes["over_run_model"] >= SCALED_TARGET),
        "note": "wall time of run_model_batch (draws, kernel, phase-I steps in Python, RunLogs); per core = "
        "divided by min(K, numba threads); cpu = process CPU time (all threads) per step",
    }
