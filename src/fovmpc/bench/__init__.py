"""``fovmpc bench``: our solver against OSQP, DAQP and cvxpy + Clarabel on the paper's problem.

Measurement only: one process, one run, ``bench.json`` + ``bench.png`` in ``--out``, a table on stdout.
BLAS is limited to one thread: through ``threadpoolctl`` when installed, else the command re-runs itself
in a child process with ``OPENBLAS_NUM_THREADS = OMP_NUM_THREADS = MKL_NUM_THREADS = 1`` set before
NumPy is imported (the Monte Carlo worker processes always get that environment).

Library use::

    from fovmpc.bench import BenchSizes, run_bench
    result = run_bench(BenchSizes.quick())
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from ..threads import SINGLE_THREAD_ENV

__all__ = ["BenchSizes", "add_arguments", "format_table", "main", "run", "run_bench", "write_outputs"]

_CHILD_FLAG = "FOVMPC_BENCH_CHILD"
_BLAS_ENV = tuple(SINGLE_THREAD_ENV)  # the package's one list of thread-count variables


def __getattr__(name: str) -> Any:
    # keep ``import fovmpc.bench`` (done by the CLI for every command) free of the heavy imports
    if name in ("BenchSizes", "run_bench"):
        from . import runner

        return getattr(runner, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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

    from .runner import BenchSizes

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


def _needs_child() -> bool:
    """Whether BLAS can only be pinned to one thread by re-running in a fresh process."""
    if os.environ.get(_CHILD_FLAG) == "1":
        return False
    try:
        import threadpoolctl  # noqa: F401

        return False
    except ImportError:
        pass
    return not all(os.environ.get(k) == "1" for k in _BLAS_ENV)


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


def format_table(result: dict[str, Any]) -> str:
    """The summary table printed by ``fovmpc bench``.

    Parameters
    ----------
    result : dict
        Output of :func:`run_bench`.
    """
    cl = result["closed_loop"]
    osqp = cl["osqp"]
    lines = [
        f"fovmpc bench — N = {result['settings']['config']['horizon']}, {cl['ours']['n']} closed-loop steps, "
        f"{result['machine']['cpu_model']}",
        f"{'solver':<34}{'median µs':>11}{'p90 µs':>10}{'p99 µs':>10}{'max µs':>11}{'iter':>7}"
        f"{'med/OSQP':>10}{'p99/OSQP':>10}",
    ]
    names = [
        ("ours", "ours, warm (BarrierMPC.control)"),
        ("osqp", "OSQP, warm, eps 1e-4"),
        ("osqp_default_eps", "OSQP, warm, eps 1e-3 (defaults)"),
        ("daqp", "DAQP, warm (condensed)"),
        ("ours_cold", "ours, cold (solve, no guess)"),
        ("osqp_cold", "OSQP, cold"),
        ("daqp_cold", "DAQP, cold"),
        ("clarabel", "cvxpy + Clarabel (barrier)"),
    ]
    for key, label in names:
        if key not in cl:
            continue
        s = cl[key]
        it = s.get("iterations", {}).get("mean")
        its = f"{it:7.2f}" if it is not None else f"{'':>7}"
        lines.append(
            f"{label:<34}{s['median_us']:11.1f}{s['p90_us']:10.1f}{s['p99_us']:10.1f}{s['max_us']:11.1f}{its}"
            f"{s['median_us'] / osqp['median_us']:10.3f}{s['p99_us'] / osqp['p99_us']:10.3f}"
        )
    sc = result.get("scaling")
    if sc:
        lines.append("")
        lines.append(f"{'N':>6}{'ours µs':>11}{'OSQP µs':>11}{'ours/OSQP':>11}{'ours iter':>11}{'phase I':>9}"
                     f"{'ours w/o phase I µs':>21}")
        for n, a, b, it, ph, a1 in zip(sc["N"], sc["ours_median_us"], sc["osqp_median_us"], sc["ours_iterations_mean"],
                                       sc["ours_phase1_fraction"], sc["ours_median_us_without_phase1"]):
            a1s = f"{a1:21.1f}" if a1 is not None else f"{'—':>21}"
            lines.append(f"{n:>6}{a:11.1f}{b:11.1f}{a / b:11.3f}{it:11.2f}{ph:9.0%}{a1s}")
        if "ours_t100_over_t10" in sc:
            extra = sc.get("ours_t100_over_t10_without_phase1")
            extra_s = f" ({extra:.2f} without the phase-I calls)" if extra is not None else ""
            lines.append(f"t(100)/t(10): ours {sc['ours_t100_over_t10']:.2f}{extra_s}, OSQP {sc['osqp_t100_over_t10']:.2f}")
    fx = result.get("fixed_iteration")
    if fx and "per_iteration_us" in fx:
        lines.append(f"fixed iterations: {fx['per_iteration_us']:.2f} µs per Newton iteration + "
                     f"{fx['overhead_us']:.2f} µs per call")
    mc = result.get("monte_carlo")
    if mc:
        lines.append(f"Monte Carlo: {mc['steps_per_s']:.0f} steps/s on {mc['all_cores']['workers']} processes "
                     f"({mc['single_process']['steps_per_s']:.0f} on one; efficiency {mc['parallel_efficiency']:.2f})")
    pr = result.get("profile")
    if pr and "error" not in pr:
        lines.append(f"profile: control {pr['control_median_us']:.1f} µs = newton kernel "
                     f"{pr['newton_kernel_median_us']:.1f} µs + Python path {pr['python_path_median_us']:.1f} µs")
    tv = result.get("time_varying")
    if tv:
        lines.append(f"time-varying: static {tv['static']['median_us']:.1f} µs, static with (N, 9) w "
                     f"{tv['static_rows']['median_us']:.1f} µs, turning {tv['rate_rad_s']:g} rad/s + "
                     f"{tv['accel_m_s2']:g} m/s² {tv['moving']['median_us']:.1f} µs (median; "
                     f"×{tv['median_moving_over_static']:.2f} of static)")
    acc = result.get("accuracy")
    if acc:
        lines.append(f"max |u_ours − u_reference(numpy)| = {acc['max_abs_u_ours_minus_reference']:.2e} "
                     f"({'ok' if acc['ok'] else 'FAIL'}, tol {acc['tolerance']:.0e})")
    t = result["targets"]
    lines.append("targets: " + ", ".join(f"{k} {'yes' if v else ('n/a' if v is None else 'NO')}" for k, v in t.items()))
    return "\n".join(lines)


def write_outputs(result: dict[str, Any], out: str | Path, plot: bool = True) -> dict[str, Path]:
    """Write ``bench.json`` (and ``bench.png``) into ``out``.

    Parameters
    ----------
    result : dict
        Output of :func:`run_bench`.
    out : str or Path
        Folder, created if missing.
    plot : bool
        Also draw ``bench.png``.

    Returns
    -------
    dict
        ``{"json": path, "png": path}`` (``png`` only when plotted).
    """
    from .runner import to_json

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {"json": folder / "bench.json"}
    from ..io import atomic_write_text

    atomic_write_text(paths["json"], json.dumps(to_json(result), indent=1, allow_nan=False) + "\n")
    if plot:
        from .plot import plot_bench

        paths["png"] = plot_bench(result, folder / "bench.png")
    return paths


def run(args: argparse.Namespace) -> int:
    """Run ``fovmpc bench``; 0 on success, 1 when our answers disagree with the reference beyond 1e-8.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed by a parser prepared with :func:`add_arguments`.
    """
    sizes = _sizes_from_args(args)  # validate before any work
    if _needs_child():
        env = dict(os.environ)
        env.update({k: "1" for k in _BLAS_ENV})
        env[_CHILD_FLAG] = "1"
        print("fovmpc bench: re-running with BLAS limited to one thread", file=sys.stderr, flush=True)
        return subprocess.call([sys.executable, "-m", "fovmpc.bench", *_argv(args)], env=env)
    from .runner import run_bench

    def log(msg: str) -> None:
        print(f"  … {msg}", file=sys.stderr, flush=True)

    result = run_bench(sizes, seed=int(args.seed), log=log)
    paths = write_outputs(result, args.out, plot=not args.no_plot)
    print(format_table(result))
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    acc = result.get("accuracy", {})
    return 0 if acc.get("ok", True) else 1


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m fovmpc.bench``)."""
    parser = argparse.ArgumentParser(prog="fovmpc bench", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))
