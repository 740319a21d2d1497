"""``fovmpc simulate``: the Sec. IV simulation on the linear model (Fig. 3)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from ..config import MPCConfig
from ..model import POS
from .linear import ModelRun, run_model


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/simulate"), help="output folder (default: %(default)s)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated time in s (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--noise", type=float, default=0.5, help="half-width of the uniform state noise (default: %(default)s)")
    p.add_argument("--disturbance", type=float, default=1.0,
                   help="half-width of the uniform acceleration disturbance, m/s² (default: %(default)s)")
    p.add_argument("--line-search", choices=("feasible", "paper"), default="feasible")
    p.add_argument("--no-restart", action="store_true", help="switch the restart mechanism off")


def summarize(run: ModelRun, config: MPCConfig) -> dict:
    """The one-screen numbers of a run."""
    t = run.solve_time_s * 1e6
    pos = run.true_state[1:, POS] + config.reference
    return {
        "steps": int(run.inputs.shape[0]),
        "violation_steps": run.violation_steps,
        "failed_solves": run.failed_solves,
        "fallbacks": int(run.fallback.sum()),
        "max_barrier": float(np.nanmax(run.barrier)) if np.isfinite(run.barrier).any() else None,
        "min_margin_m": float(np.min(config.fov.margin(pos))),
        "iterations_median": float(np.median(run.iterations)),
        "solver": {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99))},
    }


def run(args: argparse.Namespace) -> int:
    from .. import plots

    if not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration!r}")
    config = dataclasses.replace(MPCConfig.paper(), line_search=args.line_search, restart=not args.no_restart)
    steps = int(round(args.duration / config.dt))
    result = run_model(config, steps, seed=args.seed, noise=args.noise, disturbance=args.disturbance)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "run.npz", **{f.name: getattr(result, f.name) for f in dataclasses.fields(result)})
    pos = result.true_state[:, POS] + config.reference
    plots.path_3d(pos, config.fov, out / "path.png", "Sec. IV simulation: path inside the field of view")
    plots.barrier_history(result.time, result.barrier, out / "barrier.png")
    summary = summarize(result, config)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"fovmpc simulate: {summary['steps']} steps of {config.dt} s, seed {args.seed}")
    print(f"  steps outside the field of view: {summary['violation_steps']}")
    print(f"  solver failures: {summary['failed_solves']}    fallbacks: {summary['fallbacks']}")
    print(f"  smallest margin to the boundary: {summary['min_margin_m']:.3f} m    max barrier: {summary['max_barrier']:.2f}")
    print(f"  solve time: median {summary['solver']['median_us']:.0f} µs, p99 {summary['solver']['p99_us']:.0f} µs"
          f"    iterations (median): {summary['iterations_median']:.0f}")
    print(f"  wrote {out / 'path.png'}, {out / 'barrier.png'}, {out / 'run.npz'}, {out / 'summary.json'}")
    return 0
