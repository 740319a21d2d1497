"""Closed-loop steps per second of the Sec. IV model-plant loop for K runs at once: the batched path
(``run_model_batch``, one numba thread) against the same runs with their solves on lanes
(``run_model_batch(..., lanes=L)``), timed in turns in one process, so that both see the same load.

    python benchmarks/lanes_throughput.py --K 256 --steps 200 --lanes 16,32,64 --repeats 5

Prints the load average before and after, each turn's rates and the median ratio per lane width, and
checks that the two paths gave the same iterations and inputs (to 1e-12). See docs/performance.md,
"Batched across lanes".
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from fovmpc import MPCConfig
from fovmpc.runs.batched import run_model_batch
from fovmpc.runs.model_plant import random_initial_state


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--lanes", default="16,32,64")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args()
    numba.set_num_threads(1)
    cfg = MPCConfig.paper(barrier="recentred", warm_start="sensitivity", phase1_warm=True)  # fovmpc bench's
    widths = [int(x) for x in a.lanes.split(",")]
    rng = np.random.default_rng(a.seed)
    x0 = np.stack([random_initial_state(cfg, rng) for _ in range(a.K)])
    seeds = [int(s) for s in rng.integers(0, 2**31, a.K)]
    run_model_batch(cfg, 5, seeds[:2], x0=x0[:2], threads=1)  # compile / cache load
    for L in widths:
        run_model_batch(cfg, 5, seeds[:2], x0=x0[:2], lanes=L)
    print("load before:", os.getloadavg())
    total = a.K * a.steps
    ratios: dict[int, list[float]] = {L: [] for L in widths}
    cpu_ratios: dict[int, list[float]] = {L: [] for L in widths}
    rates: dict[object, list[float]] = {None: [], **{L: [] for L in widths}}
    for rep in range(a.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        base = run_model_batch(cfg, a.steps, seeds, x0=x0, threads=1)
        wb, cb = time.perf_counter() - t0, time.process_time() - c0
        rates[None].append(total / wb)
        line = [f"batched {total / wb / 1e3:.1f} k/s"]
        for L in widths:
            t0, c0 = time.perf_counter(), time.process_time()
            runs = run_model_batch(cfg, a.steps, seeds, x0=x0, lanes=L)
            wl, cl = time.perf_counter() - t0, time.process_time() - c0
            du = max(float(np.abs(p.input - q.input).max()) for p, q in zip(base, runs))
            same = all(np.array_equal(p.iterations, q.iterations) for p, q in zip(base, runs))
            ratios[L].append(wb / wl)
            cpu_ratios[L].append(cb / cl)
            rates[L].append(total / wl)
            line.append(f"L={L} {total / wl / 1e3:.1f} k/s ({wb / wl:.2f}x wall, {cb / cl:.2f}x CPU; max |du| "
                        f"{du:.1e}, same iterations {same})")
        print(f"turn {rep}: " + " | ".join(line), flush=True)
    print("load after:", os.getloadavg())
    print(f"batched: best {max(rates[None]) / 1e3:.1f} k steps/s")
    for L in widths:
        print(f"L={L}: best {max(rates[L]) / 1e3:.1f} k steps/s; median lanes / batched over {a.repeats} turns "
              f"{float(np.median(ratios[L])):.2f}x wall, {float(np.median(cpu_ratios[L])):.2f}x CPU")


if __name__ == "__main__":
    main()
