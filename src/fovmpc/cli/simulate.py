"""``fovmpc simulate``: the Sec. IV simulation on the linear model (Fig. 3), i.e. ``scenarios/fig3_simulation.toml``
with its noise, disturbance, duration and solver settings as options."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..io import atomic_write_json, check_output_dir, mark_incomplete
from ..runs.loop import run_scenario
from ..runs.scenario import SCENARIO_DIR, load_scenario

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/simulate"), help="output folder (default: %(default)s)")
    p.add_argument("--duration", type=float, default=60.0, help="simulated time in s (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--noise", type=float, default=0.5, help="half-width of the uniform state noise (default: %(default)s)")
    p.add_argument("--disturbance", type=float, default=1.0,
                   help="half-width of the uniform acceleration disturbance, m/s² (default: %(default)s)")
    p.add_argument("--line-search", choices=("feasible", "paper"), default="feasible")
    p.add_argument("--no-restart", action="store_true", help="switch the restart mechanism off")


def run(args: argparse.Namespace) -> int:
    from .. import plots

    if not args.duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration!r}")
    over: dict[str, Any] = {
        "duration": args.duration,
        "seed": args.seed,
        "noise": {"state_uniform": args.noise},
        "disturbance": {"uniform_accel": args.disturbance},
        "controller": {"mpc": {"line_search": args.line_search, "restart": not args.no_restart}},
    }
    sc = load_scenario(SCENARIO_DIR / "fig3_simulation.toml", over)
    log = run_scenario(sc)
    out: Path = args.out
    out = check_output_dir(out)
    mark_incomplete(out / "summary.json")
    log.save(out / "run.npz")
    plots.path_3d(log.true_position, sc.mpc.fov, out / "path.png", "Sec. IV simulation: path inside the field of view")
    plots.barrier_history(log.time, log.barrier, out / "barrier.png")
    s = log.summary()
    atomic_write_json(out / "summary.json", s, sort_keys=True)
    barrier = "undefined (left the field of view)" if s["max_barrier"] is None else f"{s['max_barrier']:.2f}"
    print(f"fovmpc simulate: {s['steps']} steps of {sc.control_period} s, seed {sc.seed}")
    print(f"  steps outside the field of view: {s['violation_steps']}")
    print(f"  solver failures: {s['failed_solves']}    fallbacks: {s['fallbacks']}")
    print(f"  smallest margin to the boundary: {s['min_margin_m']:.3f} m    max barrier: {barrier}")
    print(f"  solve time: median {s['solver']['median_us']:.0f} µs, p99 {s['solver']['p99_us']:.0f} µs"
          f"    iterations (median): {s['iterations_median']:.0f}")
    print(f"  wrote {out / 'path.png'}, {out / 'barrier.png'}, {out / 'run.npz'}, {out / 'summary.json'}")
    return 0
