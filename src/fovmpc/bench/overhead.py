"""Section ``overhead``: the Python cost of one closed-loop call (validation, kernel dispatch, result).

Controllers replay the same recorded states from the same reset, each through one path: the numba
kernel of the checking path called directly (``kernel_call``: the packed call), the compiled entry that a
call without options takes (``fast_call``: the step, the broadcast of ``w`` and the clip in one numba call),
:meth:`BarrierMPC.control_into` and :meth:`BarrierMPC.control`. Each path is timed over the whole replay (one clock pair per
repetition, so the timer's own cost is not in the per-call numbers); the solver work is identical, so
the differences are the Python path. Input validation is timed the same way on its own.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, timed_gc

__all__ = ["overhead_section"]


def overhead_section(config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any) -> dict[str, Any]:
    """Per-call cost of each path, median over ``sizes.overhead_repeats`` replays.

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
    rec : LoopRecord
        The ``closed_loop`` section's record (its fed-back states are replayed).
    log : callable
    """
    steps = min(sizes.profile_steps, rec.measured.shape[0])
    states = [np.ascontiguousarray(x) for x in rec.measured[:steps]]
    log(f"overhead: kernel / control_into / control, {steps} states x {sizes.overhead_repeats} repeats")
    mpc = BarrierMPC(config)
    step, args = mpc.kernel_call  # the kernel call control() makes (kernels.control_packed on packed buffers)
    _, w0 = mpc.normalise_inputs(np.zeros(9), None)
    entry, entry_args = mpc.fast_call
    w9 = np.zeros(9)
    u = np.empty(3)

    def kernel() -> None:
        for x in states:
            step(x, w0, *args)

    def fast() -> None:
        for x in states:
            entry(x, w9, u, *entry_args)

    def into() -> None:
        for x in states:
            mpc.control_into(u, x)

    def full() -> None:
        for x in states:
            mpc.control(x)

    def check() -> None:
        for x in states:
            mpc.normalise_inputs(x, None)

    clock = time.perf_counter_ns
    paths = {"kernel": kernel, "entry": fast, "control_into": into, "control": full}
    times: dict[str, list[float]] = {k: [] for k in (*paths, "validation")}
    for name, f in paths.items():  # untimed: JIT, caches
        mpc.reset()
        f()
    timed_gc()
    for _ in range(sizes.overhead_repeats):
        for name, f in paths.items():
            mpc.reset()
            t0 = clock()
            f()
            times[name].append((clock() - t0) / steps / 1e3)
        t0 = clock()
        check()
        times["validation"].append((clock() - t0) / steps / 1e3)
    med = {k: float(np.median(v)) for k, v in times.items()}
    phase1 = bool(rec.phase1[:steps].any())
    return {
        "steps": steps,
        "repeats": sizes.overhead_repeats,
        "kernel_us": med["kernel"],
        "control_into_us": med["control_into"],
        "control_us": med["control"],
        "entry_us": med["entry"],
        "control_into_over_entry_us": med["control_into"] - med["entry"],
        "validation_us": med["validation"],
        "python_path_control_us": med["control"] - med["kernel"],
        "python_path_control_into_us": med["control_into"] - med["kernel"],
        "result_build_us": med["control"] - med["control_into"],
        "replay_has_phase1": phase1,
        "note": "per call, median over repeats of (replay wall time / calls); entry = the compiled entry of a call "
        "without options (what control_into and control take); python_path = path - kernel "
        "(validation, kernel dispatch through the method, result); result_build = control - control_into "
        "(the snapshot copy and the two result objects, less control_into's copy of u)"
        + ("; the replay includes phase-I steps, which the kernel path does not finish" if phase1 else ""),
    }
