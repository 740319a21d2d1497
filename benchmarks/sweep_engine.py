"""Dask engine benchmark: per-task scheduling cost and closed-loop runs/s on 1 and 2 workers, in one run.

    python benchmarks/sweep_engine.py [--runs 80] [--chunk 20] [--out bench-results]

What it measures (wall clock, on whatever else the machine is doing — compare the numbers of one run,
not across runs):

* per-task cost: an embedded cluster with one worker runs ``--noop`` empty tasks; wall time per task
  (submission, scheduling, result transfer: everything a chunk pays besides its runs);
* runs/s: the same ``--runs`` Fig. 2 Monte Carlo runs (the scenario's four arms, 30 s each, chunks of
  ``--chunk``) on an embedded cluster of 1 worker, then of 2 workers; each cluster is warmed up first (one
  chunk per worker: imports and the numba cache load are paid once per worker, not per task);
* the overhead fraction: per-task cost / (chunk × seconds per run on one worker).

Writes ``sweep_engine.json`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from fovmpc.runs.engine import Engine, EngineConfig
from fovmpc.runs.montecarlo import Chunk, chunks_for, run_cells, run_chunk
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def _noop(x: int) -> int:
    return x


def _cells():
    sc = load_scenario(SCENARIO_DIR / "fig2_montecarlo.toml")
    return [sc.with_arm(a) for a in sc.montecarlo.arms], sc.seed


def _runs_per_s(workers: int, runs: int, chunk: int) -> dict[str, float]:
    cells, seed = _cells()
    per_cell = max(1, runs // len(cells))
    with Engine(EngineConfig(workers=workers, dashboard=False)) as eng:
        # warm-up: one short chunk per worker (imports, numba cache), not timed
        warm = [Chunk(i, cells[i % len(cells)], seed + 1, 0, 1) for i in range(workers)]
        list(eng.as_completed(run_chunk, warm))
        chunks = chunks_for(cells, per_cell, seed, chunk)
        t0 = time.perf_counter()
        res = run_cells(eng, chunks)
        wall = time.perf_counter() - t0
    n = sum(len(v) for v in res.values())
    return {"workers": workers, "runs": n, "tasks": len(chunks), "wall_s": wall, "runs_per_s": n / wall}


def _task_cost(noop: int) -> float:
    with Engine(EngineConfig(workers=1, dashboard=False)) as eng:
        eng.map(_noop, list(range(20)))  # warm-up
        t0 = time.perf_counter()
        eng.map(_noop, list(range(noop)))
        return (time.perf_counter() - t0) / noop


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=80, help="closed-loop runs per cluster size")
    p.add_argument("--chunk", type=int, default=20, help="runs per task")
    p.add_argument("--noop", type=int, default=300, help="empty tasks for the per-task cost")
    p.add_argument("--out", type=Path, default=Path("bench-results"))
    a = p.parse_args()
    task_s = _task_cost(a.noop)
    one = _runs_per_s(1, a.runs, a.chunk)
    two = _runs_per_s(2, a.runs, a.chunk)
    run_s = 1.0 / one["runs_per_s"]
    res = {
        "per_task_s": task_s,
        "one_worker": one,
        "two_workers": two,
        "speedup_2_vs_1": two["runs_per_s"] / one["runs_per_s"],
        "overhead_fraction_at_chunk": task_s / (a.chunk * run_s),
        "chunk": a.chunk,
    }
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "sweep_engine.json").write_text(json.dumps(res, indent=2) + "\n")
    print(f"per-task cost {1e3 * task_s:.2f} ms; one run {run_s:.3f} s on one worker; "
          f"overhead at {a.chunk} runs/task {100 * res['overhead_fraction_at_chunk']:.2f} %")
    print(f"1 worker {one['runs_per_s']:.2f} runs/s, 2 workers {two['runs_per_s']:.2f} runs/s: "
          f"{res['speedup_2_vs_1']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
