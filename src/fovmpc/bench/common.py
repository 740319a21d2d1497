"""What every section of ``fovmpc bench`` shares: sizes, latency statistics, machine facts, JSON."""

from __future__ import annotations

import dataclasses
import gc
import importlib.metadata
import math
import os
import platform
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..solver import BarrierMPC, SolveStatus
from . import loop as lp

__all__ = ["BenchSizes", "CLARABEL_DEFAULTS", "CpuWall", "REFERENCE_TOL", "SCHEMA", "latency_stats", "machine_info",
           "to_json"]

F = NDArray[np.float64]

#: The accuracy the numba kernels must reach against the NumPy reference backend, in m/s².
REFERENCE_TOL = 1e-8


#: Clarabel's own default tolerances (used for the timed "general-purpose convex solver" peer).
CLARABEL_DEFAULTS: dict[str, float] = dict(tol_gap_abs=1e-8, tol_gap_rel=1e-8, tol_feas=1e-8, tol_ktratio=1e-6)


SCHEMA = "fovmpc-bench/1"



@dataclasses.dataclass(frozen=True)
class BenchSizes:
    """How much to measure.

    Parameters
    ----------
    steps : int
        Closed-loop steps of the main N = 10 run (and of every replay on it).
    horizons : sequence of int
        Horizons of the scaling section.
    scaling_steps : int
        Closed-loop steps per horizon in the scaling section.
    fixed_iterations : sequence of int
        ``max_iter`` values of the fixed-iteration section.
    fixed_steps : int
        Steps per ``max_iter`` value.
    clarabel_calls : int
        Calls of cvxpy + Clarabel (each tens of ms).
    mc_workers : int
        Processes of the Monte Carlo throughput run (default: every core).
    mc_steps : int
        Closed-loop steps per worker.
    mc_episode : int
        Steps per Monte Carlo episode (a fresh random initial state each).
    profile_steps : int
        Steps of the profile and overhead sections.
    time_varying_steps : int
        Steps of the time-varying section (each of its three controllers).
    extra_rows_steps : int
        Steps of the extra-rows section (each of its three controllers).
    warmup : int
        Untimed calls before each timed section.
    active_steps : int
        Closed-loop steps of the section with active constraints.
    batch_sizes : sequence of int
        K values of the batched-throughput section.
    batch_steps : int
        Steps per run in the batched-throughput section.
    overhead_repeats : int
        Replays per path in the overhead section.
    batch_repeats : int
        Timed repeats of each batched row, each paired with a ``run_model`` run just before it.
    """

    steps: int = 2000
    horizons: tuple[int, ...] = (10, 20, 50, 100, 200)
    scaling_steps: int = 400
    fixed_iterations: tuple[int, ...] = (1, 2, 3, 4, 6, 8)
    fixed_steps: int = 1000
    clarabel_calls: int = 20
    mc_workers: int = 0
    mc_steps: int = 10000
    mc_episode: int = 500
    profile_steps: int = 1000
    time_varying_steps: int = 1000
    extra_rows_steps: int = 1000
    warmup: int = 30
    active_steps: int = 1000
    batch_sizes: tuple[int, ...] = (1, 16, 256)
    batch_steps: int = 500
    overhead_repeats: int = 15
    batch_repeats: int = 3

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            low = 0 if f.name == "mc_workers" else 1
            if not vals or any(isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < low for x in vals):
                raise ValueError(f"BenchSizes.{f.name} must be {'a tuple of ' if isinstance(v, tuple) else ''}"
                                 f"integers ≥ {low}, got {v!r}")

    @classmethod
    def quick(cls, steps: int = 300) -> BenchSizes:
        """A fast run (a few seconds of measurement) for smoke tests and CI."""
        return cls(
            steps=steps, scaling_steps=100, fixed_iterations=(1, 2, 4), fixed_steps=200, clarabel_calls=5,
            mc_steps=1000, mc_episode=250, profile_steps=200, time_varying_steps=200, extra_rows_steps=200, warmup=10,
            active_steps=200, batch_steps=100, overhead_repeats=5, batch_repeats=1,
        )


def latency_stats(lat_ns: NDArray[np.int64]) -> dict[str, float]:
    """Median, p90, p99, max, mean and min of per-call latencies, in µs."""
    us = np.asarray(lat_ns, dtype=float) / 1e3
    return {
        "n": int(us.size),
        "median_us": float(np.median(us)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(us.max()),
        "mean_us": float(us.mean()),
        "min_us": float(us.min()),
    }


def int_stats(v: NDArray[np.int64]) -> dict[str, float]:
    v = np.asarray(v)
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p99": float(np.percentile(v, 99)),
        "max": int(v.max()),
        "histogram": {str(int(k)): int(c) for k, c in zip(*np.unique(v, return_counts=True))},
    }


def status_counts(status: NDArray[np.int64]) -> dict[str, int]:
    vals, counts = np.unique(status, return_counts=True)
    return {SolveStatus(int(s)).name: int(c) for s, c in zip(vals, counts)}


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def source_revision() -> dict[str, Any] | None:
    """Git commit of the measured ``fovmpc`` source and whether its solver has uncommitted changes."""
    import subprocess

    from .. import __file__ as pkg_file

    where = os.path.dirname(os.path.abspath(pkg_file))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "solver"], cwd=where, capture_output=True, text=True, timeout=10
        )
        return {"commit": head.stdout.strip(), "solver_dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return None


def machine_info() -> dict[str, Any]:
    """CPU model, core counts, Python and library versions."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        usable = os.cpu_count() or 1
    return {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "versions": {
            d: _version(d) for d in ("fovmpc", "numpy", "scipy", "numba", "osqp", "daqp", "cvxpy", "clarabel")
        },
        "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "source": source_revision(),
    }


def u0_diff(a: F, b: F, mask: NDArray[np.bool_] | None = None) -> dict[str, float | int]:
    """Max and median ‖a − b‖_∞ per row over rows where both are finite (and ``mask``)."""
    d = np.max(np.abs(a - b), axis=1)
    good = np.isfinite(d)
    if mask is not None:
        good &= mask
    if not good.any():
        return {"n": 0, "max": float("nan"), "median": float("nan")}
    return {"n": int(good.sum()), "max": float(d[good].max()), "median": float(np.median(d[good]))}


def warm_peer(factory: Any, measured: F, w: F, n: int) -> None:
    """Untimed calls on a throwaway instance (load code paths, caches)."""
    peer = factory()
    for k in range(min(n, measured.shape[0])):
        peer.solve(measured[k], w[k])


def warm_ours(config: MPCConfig, n: int, seed: int) -> None:
    mpc = BarrierMPC(config)
    lp.closed_loop(mpc, n, seed + 1000)


def timed_gc() -> None:
    gc.collect()


class CpuWall:
    """Process CPU time over wall time of a block: well below 1 means the process was descheduled
    (other load on the machine), so its latencies are inflated."""

    def __enter__(self) -> CpuWall:
        self._w = time.perf_counter()
        self._c = time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall_s = time.perf_counter() - self._w
        self.cpu_s = time.process_time() - self._c

    @property
    def ratio(self) -> float:
        return self.cpu_s / self.wall_s if self.wall_s > 0 else float("nan")


def cpu_times() -> list[int] | None:
    """The aggregate ``cpu`` line of /proc/stat (jiffies), or None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            return [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def machine_busy(start: list[int] | None, end: list[int] | None, own_cpu_s: float) -> dict[str, float] | None:
    """Share of all CPUs' time that was busy, busy with other processes than this run (and its joined
    children), and stolen by the hypervisor, during the run."""
    if start is None or end is None:
        return None
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    d = [b - a for a, b in zip(start, end)]
    total = sum(d[:8]) or 1
    busy = total - (d[3] + d[4])
    return {
        "busy_fraction": busy / total,
        "other_processes_busy_fraction": max(busy / hz - own_cpu_s, 0.0) / (total / hz),
        "steal_fraction": d[7] / total if len(d) > 7 else 0.0,
    }


def _finite(x: Any) -> Any:
    """JSON-safe: NaN and infinities to None, NumPy scalars to Python."""
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    return x


def to_json(result: dict[str, Any]) -> dict[str, Any]:
    """``result`` with NaN as ``null`` and NumPy scalars as Python numbers (strict JSON)."""
    return _finite(result)
