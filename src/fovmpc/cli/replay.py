"""``fovmpc replay LOG --out DIR``: re-run the controller on a recorded log (:mod:`fovmpc.realtime.replay`),
write ``DIR/replay.json``."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..io import atomic_write_json, check_output_dir
from ..realtime.logs import read_log
from ..realtime.replay import REPLAY_NAME, replay
from ..realtime.settings import read_text

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``replay`` sub-command's arguments."""
    parser.add_argument("log", metavar="LOG", help="LCM log written by fovmpc hil (or any logger of these channels)")
    parser.add_argument("--out", required=True, metavar="DIR", help=f"output directory ({REPLAY_NAME})")
    parser.add_argument("--config", metavar="FILE", help="controller settings instead of the logged ones")
    parser.add_argument("--session", type=int, metavar="UTIME", help="controller session to replay (default: all)")
    parser.add_argument("--tol", type=float, metavar="X",
                        help="exit with status 1 if a command differs by more than X")


def run(args: argparse.Namespace) -> int:
    """``fovmpc replay``: write ``DIR/replay.json``; 0, or 1 if ``--tol`` is exceeded."""
    if args.tol is not None and not args.tol >= 0:
        raise ValueError(f"--tol must be ≥ 0, got {args.tol!r}")
    rec = read_log(args.log)
    text = read_text(args.config) if args.config else None
    sessions = [args.session] if args.session is not None else rec.sessions()
    if not sessions:
        raise ValueError(f"{args.log}: no controller telemetry (FOVMPC_TELEMETRY) to replay")
    results = [replay(rec, s, text) for s in sessions]
    worst = max(r.max_abs_diff_command for r in results)
    report: dict[str, Any] = {
        "log": str(Path(args.log).resolve()),
        "max_abs_diff_command": worst,
        "ticks": sum(r.ticks for r in results),
        "compared": sum(r.compared for r in results),
        "undecodable": dict(sorted(rec.undecodable.items())),
        "sessions": [asdict(r) for r in results],
    }
    out = Path(args.out)
    out = check_output_dir(out)
    atomic_write_json(out / REPLAY_NAME, report)
    print(
        f"replayed {report['ticks']} ticks ({report['compared']} compared) in "
        f"{sum(r.replay_time_s for r in results):.2f} s: max |Δcommand| = {worst:.3g}"
    )
    skipped = sum(rec.undecodable.values())
    if skipped:
        print(f"skipped {skipped} undecodable message(s): {dict(sorted(rec.undecodable.items()))}")
    print(f"report: {out / REPLAY_NAME}")
    if args.tol is not None and worst > args.tol:
        return 1
    return 0
