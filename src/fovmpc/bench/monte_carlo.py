"""Section ``monte_carlo``: closed-loop steps per second over all cores (one process and one BarrierMPC
per core, each its own Python loop)."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from queue import Empty
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..runs.model_plant import random_initial_state
from ..solver import BarrierMPC
from ..threads import single_threaded_environ
from . import loop as lp
from .common import BenchSizes

__all__ = ["monte_carlo_section"]


def _mc_worker(
    seed: int, steps: int, episode: int, config_dict: dict[str, Any], barrier: Any, queue: Any
) -> None:
    """One Monte Carlo process: warm up, wait for the others, run closed-loop episodes, report."""
    import numpy as _np  # noqa: F401  (imported after the BLAS environment was set by the parent)

    from ..config import config_from_mapping

    cfg = config_from_mapping(MPCConfig, config_dict, "bench")
    mpc = BarrierMPC(cfg)
    lp.closed_loop(mpc, 20, seed + 7)
    rng = np.random.default_rng(seed)
    barrier.wait()
    t0 = time.monotonic_ns()
    done = 0
    fallbacks = 0
    phase1 = 0
    k = 0
    while done < steps:
        n = min(episode, steps - done)
        mpc.reset()
        rec = lp.closed_loop(mpc, n, int(rng.integers(2**31)), x_init=random_initial_state(cfg, rng))
        fallbacks += int(rec.fallback.sum())
        phase1 += int(rec.phase1.sum())
        done += n
        k += 1
    t1 = time.monotonic_ns()
    queue.put({"seed": seed, "steps": done, "episodes": k, "t0": t0, "t1": t1, "fallbacks": fallbacks,
               "phase1": phase1})


def _monte_carlo_run(config: MPCConfig, workers: int, sizes: BenchSizes, seed: int) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(workers)
    queue = ctx.Queue()
    cfg_dict = config.to_dict()
    with single_threaded_environ():  # spawned children read these before they import numpy
        procs = [
            ctx.Process(
                target=_mc_worker, args=(seed + 101 * i, sizes.mc_steps, sizes.mc_episode, cfg_dict, barrier, queue)
            )
            for i in range(workers)
        ]
        for p in procs:
            p.start()
    results: list[dict[str, Any]] = []
    deadline = time.monotonic() + 1800.0
    while len(results) < workers:
        try:
            results.append(queue.get(timeout=1.0))
        except Empty:
            dead = [p for p in procs if p.exitcode not in (None, 0)]
            if dead or time.monotonic() > deadline:
                for p in procs:
                    if p.is_alive():
                        p.terminate()
                why = f"exit codes {[p.exitcode for p in procs]}" if dead else "timeout"
                raise RuntimeError(
                    f"Monte Carlo worker failed ({why}); when calling run_bench from a script, guard it "
                    "with `if __name__ == '__main__':` (spawn start method)"
                ) from None
    for p in procs:
        p.join(timeout=60)
    t0 = min(r["t0"] for r in results)
    t1 = max(r["t1"] for r in results)
    steps = sum(r["steps"] for r in results)
    wall = (t1 - t0) / 1e9
    return {
        "workers": workers,
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "per_worker_steps_per_s": [r["steps"] / ((r["t1"] - r["t0"]) / 1e9) for r in results],
        "fallbacks": sum(r["fallbacks"] for r in results),
        "phase1_calls": sum(r["phase1"] for r in results),
    }


def monte_carlo_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    workers = sizes.mc_workers if sizes.mc_workers > 0 else cores
    log(f"Monte Carlo throughput: 1 process, then {workers} processes, {sizes.mc_steps} steps each")
    one = _monte_carlo_run(config, 1, sizes, seed)
    allc = _monte_carlo_run(config, workers, sizes, seed) if workers > 1 else one
    return {
        "single_process": one,
        "all_cores": allc,
        "steps_per_s": allc["steps_per_s"],
        "parallel_efficiency": allc["steps_per_s"] / (workers * one["steps_per_s"]),
        "episode_steps": sizes.mc_episode,
        "initial_states": "x, y ~ U[-3, 3] m, z ~ U[17, 19] m, v ~ U[-1, 1] m/s, redrawn until inside",
        "note": "each process: its own BarrierMPC, Sec. IV noise and disturbance, spawn start method, BLAS "
        "limited to one thread through the environment; wall time from the first start to the last end "
        "after a common barrier (process start-up and JIT cache load excluded)",
    }
