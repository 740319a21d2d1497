"""``fovmpc animate LOG --out FILE.gif|.mp4``: animate a run log (``run.npz``, ``repro``'s logs) or a hil log."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..viz.animate import AnimationConfig


__all__ = ["add_arguments", "animate_log", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=Path, help="run log (run.npz, out/repro/logs/*.npz) or hil log (hil.lcmlog)")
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

    view = load_view(log)
    res = render(view, out, cfg, progress=progress)
    skipped = f", {view.skipped_events} undecodable events of the log skipped" if view.skipped_events else ""
    return (f"wrote {res.path} ({res.frames} frames, {res.size_px[0]}×{res.size_px[1]} px, rendered in "
            f"{res.seconds:.1f} s){skipped}")


def run(args: argparse.Namespace) -> int:
    from ..viz.animate import AnimationConfig

    cfg = AnimationConfig(fps=args.fps, speed=args.speed, start=args.start, end=args.end, trail_s=args.trail,
                          dpi=args.dpi)
    print(f"fovmpc animate: {animate_log(args.log, args.out, cfg, progress=not args.no_progress)}")
    return 0
