"""``fovmpc hil``: the controller and the RotorPy simulator as separate processes over LCM
(:mod:`fovmpc.realtime.hil`); prints the headline figures."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from types import FrameType
from typing import Any

from ..realtime.hil import SUMMARY_NAME, HilError, run_hil
from ..realtime.transport import JavaMissing, LcmError, TcpServiceError, find_java
from . import CliError

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hil`` sub-command's arguments."""
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of control (default: the scenario's duration)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (log, summary.json)")
    parser.add_argument("--port", type=int, metavar="P", help="TCP service port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--scenario", metavar="FILE",
                        help="scenario file for the simulator (default: scenarios/hil.toml); its [controller] "
                             "table configures the controller unless --config is given")
    parser.add_argument("--config", metavar="FILE", help="controller settings (TOML, [controller] table)")


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    """``fovmpc hil``: run, print the headline figures, 0 on success."""
    if args.port is not None and not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port!r}")
    if find_java() is None:
        raise CliError("java not found: LCM's TCP service needs a Java runtime (install a JRE, e.g. .ci/java.sh)")
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM unwinds through the finally blocks
    try:
        summary = run_hil(args.duration, args.out, port=args.port, scenario=args.scenario, config=args.config)
    except (HilError, JavaMissing, LcmError, TcpServiceError) as exc:
        raise CliError(str(exc)) from None
    finally:
        signal.signal(signal.SIGTERM, previous)

    def f(v: Any, fmt: str = ".2f") -> str:
        return "n/a" if v is None else format(v, fmt)

    rt = summary["realtime"]
    print(f"fovmpc hil: {summary['scenario']}, {summary['steps']} ticks")
    print(
        f"  commands {rt['commands']}, deadline misses {rt['deadline_misses']}, "
        f"period jitter p99 {f(rt['period_jitter_ms_p99'])} ms, "
        f"latency p50 {f(rt['latency_ms_p50'])} ms / p99 {f(rt['latency_ms_p99'])} ms"
    )
    print(f"  steps outside the field of view: {summary['violation_steps']}    smallest margin: "
          f"{f(summary['min_margin_m'], '.3f')} m    failed solves: {summary['failed_solves']}")
    print(f"  log: {rt['log']}")
    print(f"  summary: {Path(args.out) / SUMMARY_NAME}")
    return 0
