"""``fovmpc sweep SPEC.toml --out DIR [--scheduler URL] [--workers N] [--resume]``: many runs per cell on Dask."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..lazy import optional_import
from ..runs.engine import ENV_SCHEDULER, Engine, EngineConfig

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", type=Path, help="sweep spec (TOML; see sweeps/)")
    p.add_argument("--out", type=Path, required=True, help="output folder (rows, cells.parquet/.csv, figures)")
    p.add_argument("--scheduler", default=None,
                   help=f"address of an existing Dask scheduler, tcp://HOST:PORT (default: ${ENV_SCHEDULER}, else "
                        "an embedded cluster)")
    p.add_argument("--workers", type=int, default=None, help="workers of the embedded cluster (default: one per core; 1: in this process, no cluster)")
    p.add_argument("--resume", action="store_true", help="finish a sweep in --out: run only the tasks not yet written")
    p.add_argument("--runs", type=int, default=None, help="runs per cell (default: the spec's)")
    p.add_argument("--seed", type=int, default=None, help="base seed (default: the spec's)")
    p.add_argument("--no-figures", action="store_true", help="skip rates.png and tradeoff.png")


def run(args: argparse.Namespace) -> int:
    """Validate the spec and the engine settings, then run the missing tasks."""
    optional_import("pyarrow", "sweep", "fovmpc sweep")
    from tqdm import tqdm

    from ..runs.sweep import load_sweep, plan_note, run_sweep

    if args.runs is not None and args.runs <= 0:
        raise ValueError(f"--runs must be positive, got {args.runs!r}")
    spec = load_sweep(args.spec, runs=args.runs, seed=args.seed)
    config = EngineConfig.from_env(args.scheduler, args.workers)
    t0 = time.perf_counter()
    print(f"fovmpc sweep {spec.name}: {plan_note(spec)}", flush=True)
    with Engine(config) as eng:
        print(f"  engine: {eng.describe()}", flush=True)
        bar: list[tqdm] = []

        def started(tasks: int, runs: int, done: int) -> None:
            print(f"  {tasks} tasks ({runs} runs) to run, {done} already done", flush=True)
            bar.append(tqdm(total=runs, unit="run", desc=spec.name, dynamic_ncols=True,
                            disable=not sys.stderr.isatty()))

        def tick(n: int, cells_done: int) -> None:
            bar[0].update(n)
            bar[0].set_postfix_str(f"cells {cells_done}/{len(spec.cells)}", refresh=False)

        try:
            res = run_sweep(spec, args.out, eng, resume=args.resume, progress=tick, on_start=started,
                            figures=not args.no_figures)
        finally:
            if bar:
                bar[0].close()
    elapsed = time.perf_counter() - t0
    print(f"fovmpc sweep {spec.name}: ran {res.tasks_run} tasks (skipped {res.tasks_skipped} done) in {elapsed:.0f} s; "
          f"wrote {args.out}/ (runs/, cells.parquet, cells.csv{'' if args.no_figures else ', rates.png, tradeoff.png'})")
    return 0
