"""``fovmpc animate LOG --out FILE.gif|.mp4``: animate a run log (``run.npz``, ``repro``'s logs) or a hil log."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..viz.animate import AnimationConfig


__all__ = ["add_arguments", "animate_log", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="run log (run.npz, out/repro/logs/*.npz), hil log (hil.lcmlog), or the "
                                          "output folder of a team run (fovmpc run of a [[vehicles]] file)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="animation: .gif, or .mp4 (needs ffmpeg)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    p.add_argument("--speed", type=float, default=1.0, help="run seconds per animation second (default 1: real time)")
    p.add_argument("--start", type=float, default=0.0, metavar="S", help="run time to start at, s (default 0)")
    p.add_argument("--end", type=float, default=None, metavar="S", help="run time to end at, s (default: the end)")
    p.add_argument("--trail", type=float, default=2.0, metavar="S", help="trail of the quadrotor, s (default 2)")
    p.add_argument("--dpi", type=float, default=90.0, help="pixels per inch of the 8 × 4.2 in frame (default 90)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def animate_log(log: Path, out: Path, cfg: AnimationConfig, progress: bool) -> str:
    """Render ``log`` to ``out`` with ``cfg``; returns the one-line report."""
    from ..viz.animate import render
    from ..viz.logfile import load_view

    if log.is_dir():  # a team run: every vehicle's log, the first one's margin and barrier
        views = [load_view(p) for p in _team_logs(log)]
        view, others = views[0], views[1:]
    else:
        view, others = load_view(log), []
    res = render(view, out, cfg, progress=progress, others=others)
    skipped = f", {view.skipped_events} undecodable events of the log skipped" if view.skipped_events else ""
    return (f"wrote {res.path} ({res.frames} frames, {res.size_px[0]}×{res.size_px[1]} px, rendered in "
            f"{res.seconds:.1f} s){skipped}")


def _team_logs(folder: Path) -> list[Path]:
    """The vehicles' logs of a team run's output folder, in the order of its ``summary.json``."""
    import json

    from ..io import check_input_file

    summary = folder / "summary.json"
    if not summary.exists():
        raise ValueError(f"log: {folder} is a folder without summary.json (not the output of a team run)")
    check_input_file(summary, "summary file", max_bytes=1 << 24)
    try:
        names = [str(v["name"]) for v in json.loads(summary.read_text())["vehicles"]]
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"log: {summary} has no vehicles (not the output of a team run)") from None
    paths = [folder / f"{n}.npz" for n in names]
    missing = [p.name for p in paths if not p.exists()]
    if not names or missing:
        raise ValueError(f"log: {folder} lacks the vehicle logs {missing or names!r}")
    return paths


def run(args: argparse.Namespace) -> int:
    from ..viz.animate import AnimationConfig

    cfg = AnimationConfig(fps=args.fps, speed=args.speed, start=args.start, end=args.end, trail_s=args.trail,
                          dpi=args.dpi)
    print(f"fovmpc animate: {animate_log(args.log, args.out, cfg, progress=not args.no_progress)}")
    return 0
