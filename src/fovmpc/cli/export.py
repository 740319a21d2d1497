"""``fovmpc export LOG --mcap FILE.mcap``: a run log or a hil log as MCAP for Foxglove."""

from __future__ import annotations

import argparse
from pathlib import Path


__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="run log (run.npz, out/repro/logs/*.npz) or hil log (hil.lcmlog)")
    p.add_argument("--mcap", type=Path, required=True, metavar="FILE", help="MCAP file to write (overwritten)")


def run(args: argparse.Namespace) -> int:
    from ..viz.export import export_mcap

    rep = export_mcap(args.log, args.mcap)
    topics = ", ".join(f"{t} {n}" for t, n in rep.messages.items())
    print(f"fovmpc export: wrote {rep.path} ({rep.kind} log, {rep.source_messages} messages of the source)")
    print(f"  topics: {topics}")
    if rep.skipped:
        bad = ", ".join(f"{c} {n}" for c, n in rep.skipped.items())
        print(f"  skipped {rep.skipped_total} events that do not decode: {bad}")
    return 0
