"""``fovmpc bench``: the solver against OSQP, DAQP and cvxpy + Clarabel (the measurements are in
:mod:`fovmpc.bench`).

BLAS is limited to one thread: through ``threadpoolctl`` when installed, else the command re-runs itself
in a child process with the single-thread environment (:data:`fovmpc.threads.SINGLE_THREAD_ENV`) set
before NumPy is imported.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from typing import Any

from ..bench import format_table, write_outputs
from ..bench.env import CHILD_FLAG, needs_child
from ..threads import single_thread_env

__all__ = ["add_arguments", "main", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``fovmpc bench``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--out", default="bench-results", metavar="DIR", help="output folder (default %(default)s)")
    parser.add_argument("--steps", type=int, default=None, help="closed-loop steps of the main run (default 2000, "
                        "300 with --quick)")
    parser.add_argument("--quick", action="store_true", help="small sizes everywhere (a smoke run)")
    parser.add_argument("--seed", type=int, default=0, help="seed of noise and disturbance (default %(default)s)")
    parser.add_argument("--horizons", default=None, metavar="N,N,…",
                        help="horizons of the scaling section (default 10,20,50,100,200)")
    parser.add_argument("--workers", type=int, default=0, help="Monte Carlo processes (default: every core)")
    parser.add_argument("--clarabel-calls", type=int, default=None, help="cvxpy + Clarabel calls (default 20)")
    parser.add_argument("--no-plot", action="store_true", help="skip bench.png")


def _sizes_from_args(args: argparse.Namespace) -> Any:
    import dataclasses

    from ..bench.common import BenchSizes

    sizes = BenchSizes.quick() if args.quick else BenchSizes()
    changes: dict[str, Any] = {"mc_workers": int(args.workers)}
    if args.steps is not None:
        if args.steps < 2:
            raise ValueError(f"--steps must be at least 2, got {args.steps}")
        changes["steps"] = int(args.steps)
    if args.horizons:
        try:
            hs = tuple(int(h) for h in str(args.horizons).split(",") if h.strip())
        except ValueError:
            raise ValueError(f"--horizons must be a comma-separated list of integers, got {args.horizons!r}") from None
        if not hs or min(hs) < 1:
            raise ValueError(f"--horizons must list positive integers, got {args.horizons!r}")
        changes["horizons"] = hs
    if args.clarabel_calls is not None:
        if args.clarabel_calls < 1:
            raise ValueError(f"--clarabel-calls must be at least 1, got {args.clarabel_calls}")
        changes["clarabel_calls"] = int(args.clarabel_calls)
    return dataclasses.replace(sizes, **changes)


def _argv(args: argparse.Namespace) -> list[str]:
    out = ["--out", str(args.out), "--seed", str(args.seed), "--workers", str(args.workers)]
    if args.steps is not None:
        out += ["--steps", str(args.steps)]
    if args.quick:
        out.append("--quick")
    if args.horizons:
        out += ["--horizons", str(args.horizons)]
    if args.clarabel_calls is not None:
        out += ["--clarabel-calls", str(args.clarabel_calls)]
    if args.no_plot:
        out.append("--no-plot")
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``fovmpc bench``; 0 on success, 1 when our answers disagree with the reference beyond 1e-8.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser prepared with :func:`add_arguments`.
    """
    sizes = _sizes_from_args(args)  # validate before any work
    if needs_child():
        env = single_thread_env()
        env[CHILD_FLAG] = "1"
        print("fovmpc bench: re-running with BLAS limited to one thread", file=sys.stderr, flush=True)
        return subprocess.call([sys.executable, "-m", "fovmpc", "bench", *_argv(args)], env=env)
    from ..bench.runner import run_bench

    def log(msg: str) -> None:
        print(f"  … {msg}", file=sys.stderr, flush=True)

    result = run_bench(sizes, seed=int(args.seed), log=log)
    paths = write_outputs(result, args.out, plot=not args.no_plot)
    print(format_table(result))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    acc = result.get("accuracy", {})
    return 0 if acc.get("ok", True) else 1


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (the same as ``fovmpc bench``)."""
    parser = argparse.ArgumentParser(prog="fovmpc bench", description="benchmark the solver against OSQP, DAQP and cvxpy + Clarabel")
    add_arguments(parser)
    return run(parser.parse_args(argv))
