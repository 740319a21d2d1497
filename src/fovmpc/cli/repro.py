"""``fovmpc repro``: reproduce the paper (:func:`fovmpc.paper.repro.reproduce`) and print the headline numbers."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..runs.engine import ENV_SCHEDULER
from ..paper.repro import ROTORPY_RUNS, SINGLE_RUNS, reproduce
from ..runs.scenario import SCENARIO_DIR

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``repro`` sub-command's arguments."""
    p.add_argument("--out", type=Path, default=Path("out/repro"), help="output folder (default: %(default)s)")
    p.add_argument("--runs", type=int, default=None, help="Monte Carlo runs per arm (default: the scenario's, 100)")
    p.add_argument("--seed", type=int, default=None, help="base seed of every run (default: each scenario's own)")
    p.add_argument("--workers", "--jobs", dest="workers", type=int, default=None,
                   help="workers of the embedded Dask cluster (default: one per core; 1: in this process)")
    p.add_argument("--scheduler", default=None,
                   help=f"an existing Dask scheduler, tcp://HOST:PORT (default: ${ENV_SCHEDULER}, else embedded)")
    p.add_argument("--scenarios", type=Path, default=SCENARIO_DIR, help="folder of the scenario files")
    p.add_argument("--no-rotorpy", action="store_true", help="skip the RotorPy runs")
    p.add_argument("--no-sweep", action="store_true", help="skip the disturbance-strength sweep")
    p.add_argument("--no-vision", action="store_true",
                   help="skip the camera in the loop (Fig. 5 with the camera, the detection map of Fig. 8)")
    p.add_argument("--no-robot", action="store_true",
                   help="skip the moving ground robot (its runs, Fig. 6 and the envelope of Fig. 7)")
    p.add_argument("--no-team", action="store_true",
                   help="skip the team runs (several quadrotors in one view: swarm_three, swarm_swap)")


def run(args: argparse.Namespace) -> int:
    """``fovmpc repro``: write everything into ``--out``, print the headline numbers; 0."""
    t_start = time.perf_counter()
    out: Path = args.out
    summary = reproduce(out, runs=args.runs, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                        folder=args.scenarios, rotorpy=not args.no_rotorpy, sweep=not args.no_sweep,
                        robot=not args.no_robot, vision=not args.no_vision, team=not args.no_team)
    elapsed = time.perf_counter() - t_start
    mc = summary["montecarlo"]
    print(f"fovmpc repro: wrote {out}/ (summary.json, report.md, figures, logs) in {elapsed:.0f} s")
    for arm, row in mc.items():
        if not isinstance(row, dict):
            continue
        print(f"  {arm:18s} runs ending in a chain of failures {row['failed_runs']:3d}/{mc['runs']}, failed solves "
              f"{row['failed_solves']:5d}, steps outside {row['violation_steps']:5d}")
    for key, _ in SINGLE_RUNS + ROTORPY_RUNS:
        if key not in summary:
            continue
        s = summary[key]
        extra = f", position RMS error {s['position_rms_error_m']:.3f} m" if "position_rms_error_m" in s else ""
        print(f"  {key:18s} steps outside {s['violation_steps']}, failed solves {s['failed_solves']}, "
              f"smallest margin {s['min_margin_m']:.3f} m{extra}")
    print(f"  solver: median {summary['solver']['median_us']:.0f} µs, p99 {summary['solver']['p99_us']:.0f} µs per step")
    return 0
