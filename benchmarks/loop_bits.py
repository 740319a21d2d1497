"""Save the vehicle loop's run logs, or compare them with saved ones bit for bit.

A change that is meant to make the vehicle loop cheaper must not move a single bit of its logs. This script
runs a fixed set of scenarios (the linear plant with and without a ground robot, each robot predictor, and a
short RotorPy run), and either saves every log as NPZ or compares every array of every log with the saved ones
(same dtype, same shape, same bytes: -0.0 against 0.0 and NaN payloads count). ``solve_time_s`` is wall time
and is left out.

Usage::

    python benchmarks/loop_bits.py save DIR      # before the change (e.g. on main)
    python benchmarks/loop_bits.py compare DIR   # after it; exit status 1 on any difference
    python benchmarks/loop_bits.py compare DIR --only fig5_noisy,robot_envelope
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fovmpc.runs.log import RunLog
from fovmpc.runs.loop import run_robot, run_scenario
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario

#: fields that are wall time, not arithmetic
_WALL = ("solve_time_s",)


def _scenario(name: str, duration: float | None = None) -> Callable[[], RunLog]:
    def run() -> RunLog:
        sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
        if duration is not None:
            sc = dataclasses.replace(sc, duration=duration)
        return run_scenario(sc)

    return run


def _robot(name: str, predictor: str) -> Callable[[], RunLog]:
    return lambda: run_robot(name, predictor=predictor, plant="linear")


CASES: dict[str, Callable[[], RunLog]] = {
    "robot_envelope": _scenario("robot_envelope"),
    "fig5_noisy": _scenario("fig5_noisy"),
    "fig4_push": _scenario("fig4_push"),
    **{f"robot_turn_linear_{p}": _robot("robot_turn", p) for p in ("static", "odometry", "plan")},
    "rotorpy_gusts_2s": _scenario("rotorpy_gusts", 2.0),
}


def arrays(log: RunLog) -> dict[str, np.ndarray]:
    """Every array of ``log`` (metadata as arrays too), wall-time fields left out."""
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(log):
        v = getattr(log, f.name)
        if f.name in _WALL or v is None:
            continue
        if f.name == "info":
            out.update({k: np.asarray(x) for k, x in v.to_npz().items()})
        else:
            out[f.name] = np.asarray(v, dtype=float) if f.name == "events" else np.asarray(v)
    return out


def differences(saved: dict[str, np.ndarray], now: dict[str, np.ndarray]) -> list[str]:
    """What differs between two logs' arrays (empty: bit-identical)."""
    bad = []
    for k in sorted(set(saved) | set(now)):
        if k not in saved or k not in now:
            bad.append(f"{k}: present in only one log")
            continue
        a, b = saved[k], now[k]
        if a.dtype != b.dtype or a.shape != b.shape:
            bad.append(f"{k}: dtype/shape {a.dtype}{a.shape} vs {b.dtype}{b.shape}")
        elif a.tobytes() != b.tobytes():
            if a.dtype.kind == "f":
                d = np.abs(a - b)
                first = np.argwhere(~((a == b) | (np.isnan(a) & np.isnan(b))))
                where = tuple(first[0]) if len(first) else "bits only (-0.0 or NaN payload)"
                bad.append(f"{k}: differs, max |diff| {np.nanmax(d):.3g}, first at {where}")
            else:
                bad.append(f"{k}: differs")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("save", "compare"))
    ap.add_argument("dir", type=Path)
    ap.add_argument("--only", default="", help="comma-separated case names (default: all)")
    a = ap.parse_args(argv)
    names = [n for n in a.only.split(",") if n] or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    a.dir.mkdir(parents=True, exist_ok=True)
    failed = 0
    for name in names:
        now = arrays(CASES[name]())
        path = a.dir / f"{name}.npz"
        if a.mode == "save":
            np.savez(path, **now)
            print(f"saved {name}: {len(now)} arrays")
            continue
        with np.load(path) as z:
            saved = {k: z[k] for k in z.files}
        bad = differences(saved, now)
        failed += bool(bad)
        print(f"{name}: " + ("bit-identical" if not bad else "DIFFERS\n  " + "\n  ".join(bad)))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
