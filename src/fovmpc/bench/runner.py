"""The measurements of ``fovmpc bench``: one process, one run, one ``bench.json``.

Sections (all times per call, from ``perf_counter_ns`` around the call):

- ``closed_loop``: our warm-started :meth:`BarrierMPC.control` over the seeded Sec. IV simulation, and
  the peers on the same fed-back states: OSQP (sparse hard-constrained QP, warm start), DAQP (condensed
  dense QP, warm active set), cvxpy + Clarabel on the barrier problem (a few calls); cold variants.
- ``scaling``: median per call against the horizon N, ours and OSQP's.
- ``fixed_iteration``: ``tol = 0, max_iter = k``; cost per Newton iteration.
- ``monte_carlo``: closed-loop steps per second over all cores (one process and one BarrierMPC per core).
- ``accuracy``: our numba closed loop against the NumPy-backend reference (must agree to 1e-8); each
  peer's first input against ours and against each other.
- ``profile``: where our time goes (Python call path against the numba kernel).
"""

from __future__ import annotations

import cProfile
import dataclasses
import gc
import importlib.metadata
import io
import math
import multiprocessing as mp
import os
import platform
import pstats
import time
from collections.abc import Sequence
from queue import Empty
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..model import NU, NX
from ..runs.model_plant import random_initial_state
from ..solver import BarrierMPC, SolveStatus
from . import loop as lp
from .qp import OSQP_SETTINGS, DaqpMPC, OsqpMPC

__all__ = ["BLAS_ENV", "BenchSizes", "run_bench", "latency_stats"]

F = NDArray[np.float64]

#: Environment variables that pin BLAS / OpenMP to one thread.
BLAS_ENV: tuple[str, ...] = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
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
        Steps of the profile section.
    warmup : int
        Untimed calls before each timed section.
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
    warmup: int = 30

    @classmethod
    def quick(cls, steps: int = 300) -> BenchSizes:
        """A fast run (a few seconds of measurement) for smoke tests and CI."""
        return cls(
            steps=steps, scaling_steps=100, fixed_iterations=(1, 2, 4), fixed_steps=200, clarabel_calls=5,
            mc_steps=1000, mc_episode=250, profile_steps=200, warmup=10,
        )


# ---------------------------------------------------------------------------------------------- helpers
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


def _int_stats(v: NDArray[np.int64]) -> dict[str, float]:
    v = np.asarray(v)
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p99": float(np.percentile(v, 99)),
        "max": int(v.max()),
        "histogram": {str(int(k)): int(c) for k, c in zip(*np.unique(v, return_counts=True))},
    }


def _status_counts(status: NDArray[np.int64]) -> dict[str, int]:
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


def blas_state() -> dict[str, Any]:
    """How BLAS is limited to one thread in this process: threadpoolctl if installed, else environment."""
    env = {k: os.environ.get(k) for k in BLAS_ENV}
    try:
        import threadpoolctl  # noqa: F401

        method = "threadpoolctl"
    except ImportError:
        method = "environment" if all(v == "1" for v in env.values()) else "none (environment not set)"
    return {"method": method, "environment": env}


def _u0_diff(a: F, b: F, mask: NDArray[np.bool_] | None = None) -> dict[str, float | int]:
    """Max and median ‖a − b‖_∞ per row over rows where both are finite (and ``mask``)."""
    d = np.max(np.abs(a - b), axis=1)
    good = np.isfinite(d)
    if mask is not None:
        good &= mask
    if not good.any():
        return {"n": 0, "max": float("nan"), "median": float("nan")}
    return {"n": int(good.sum()), "max": float(d[good].max()), "median": float(np.median(d[good]))}


def _warm_peer(factory: Any, measured: F, w: F, n: int) -> None:
    """Untimed calls on a throwaway instance (load code paths, caches)."""
    peer = factory()
    for k in range(min(n, measured.shape[0])):
        peer.solve(measured[k], w[k])


def _warm_ours(config: MPCConfig, n: int, seed: int) -> None:
    mpc = BarrierMPC(config)
    lp.closed_loop(mpc, n, seed + 1000)


def _timed_gc() -> None:
    gc.collect()


class _CpuWall:
    """Process CPU time over wall time of a block: well below 1 means the process was descheduled
    (other load on the machine), so its latencies are inflated."""

    def __enter__(self) -> _CpuWall:
        self._w = time.perf_counter()
        self._c = time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall_s = time.perf_counter() - self._w
        self.cpu_s = time.process_time() - self._c

    @property
    def ratio(self) -> float:
        return self.cpu_s / self.wall_s if self.wall_s > 0 else float("nan")


def _cpu_times() -> list[int] | None:
    """The aggregate ``cpu`` line of /proc/stat (jiffies), or None off Linux."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            return [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _machine_busy(start: list[int] | None, end: list[int] | None, own_cpu_s: float) -> dict[str, float] | None:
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


# ---------------------------------------------------------------------------------------------- sections
def _closed_loop_section(
    config: MPCConfig, sizes: BenchSizes, seed: int, log: Any
) -> tuple[dict[str, Any], dict[str, Any], lp.LoopRecord, dict[str, NDArray[np.int64]]]:
    log(f"closed loop: ours, {sizes.steps} steps, N={config.horizon}")
    _warm_ours(config, sizes.warmup, seed)
    mpc = BarrierMPC(config)
    _timed_gc()
    with _CpuWall() as cw:
        rec = lp.closed_loop(mpc, sizes.steps, seed)
    meas, wm = rec.measured, rec.w_model
    samples: dict[str, NDArray[np.int64]] = {"ours": rec.latency_ns}
    out: dict[str, Any] = {}
    margin = config.fov.margin(rec.true_states[:, [0, 3, 6]] + config.reference)
    out["ours"] = {
        **latency_stats(rec.latency_ns),
        "iterations": _int_stats(rec.iterations),
        "backtracks_mean": float(rec.backtracks.mean()),
        "status": _status_counts(rec.status),
        "fallbacks": int(rec.fallback.sum()),
        "phase1_calls": int(rec.phase1.sum()),
        "min_true_fov_margin_m": float(np.min(margin)),
        "cpu_over_wall": cw.ratio,
        "call": "BarrierMPC.control(x) (warm start + restart mechanism)",
    }

    peers: dict[str, tuple[Any, str]] = {
        "osqp": (lambda: OsqpMPC(config), f"OSQP warm start, {OSQP_SETTINGS}"),
        "osqp_default_eps": (
            lambda: OsqpMPC(config, eps_abs=1e-3, eps_rel=1e-3),
            "OSQP warm start at the library defaults eps_abs = eps_rel = 1e-3",
        ),
        "daqp": (lambda: DaqpMPC(config), "DAQP Model, condensed dense QP, warm active set, default settings"),
        "osqp_cold": (lambda: OsqpMPC(config, warm_starting=False), "OSQP, warm_starting=False"),
        "daqp_cold": (lambda: DaqpMPC(config, warm=False), "DAQP Model, active set reset every call"),
    }
    replays: dict[str, lp.ReplayRecord] = {}
    for name, (factory, desc) in peers.items():
        log(f"closed loop: {name} on the same {sizes.steps} fed-back states")
        _warm_peer(factory, meas, wm, sizes.warmup)
        peer = factory()
        _timed_gc()
        with _CpuWall() as cw:
            r = lp.replay(peer.solve, meas, wm)
        replays[name] = r
        samples[name] = r.latency_ns
        out[name] = {
            **latency_stats(r.latency_ns),
            "iterations": _int_stats(r.iterations),
            "status": r.statuses,
            "failed": int((~r.ok).sum()),
            "cpu_over_wall": cw.ratio,
            "solver_reported_median_us": float(np.nanmedian(r.internal_s) * 1e6)
            if np.isfinite(r.internal_s).any() else None,
            "call": desc,
        }

    log(f"closed loop: ours cold (zero guess) on the same {sizes.steps} states")
    cold = BarrierMPC(config)
    for k in range(min(sizes.warmup, sizes.steps)):
        cold.solve(meas[k])
    lat = np.empty(sizes.steps, dtype=np.int64)
    its = np.empty(sizes.steps, dtype=np.int64)
    st = np.empty(sizes.steps, dtype=np.int64)
    ph1 = 0
    u_cold = np.empty((sizes.steps, NU))
    clock = time.perf_counter_ns
    _timed_gc()
    with _CpuWall() as cw:
        for k in range(sizes.steps):
            t0 = clock()
            s = cold.solve(meas[k])
            t1 = clock()
            lat[k] = t1 - t0
            its[k] = s.iterations
            st[k] = int(s.status)
            ph1 += s.phase1
            u_cold[k] = s.inputs[0]
    samples["ours_cold"] = lat
    out["ours_cold"] = {
        **latency_stats(lat),
        "iterations": _int_stats(its),
        "status": _status_counts(st),
        "phase1_calls": int(ph1),
        "cpu_over_wall": cw.ratio,
        "call": "BarrierMPC.solve(x) (no guess: hover inputs, reference states)",
    }

    # ---- cvxpy + Clarabel on the barrier problem: timed at Clarabel's defaults, checked at tight settings
    from ..solver.oracle import solve_barrier_cvxpy

    nc = min(sizes.clarabel_calls, sizes.steps)
    log(f"closed loop: cvxpy + Clarabel, {nc} calls")
    lat_c = np.empty(nc, dtype=np.int64)
    u_c = np.full((sizes.steps, NU), np.nan)
    stat_c: dict[str, int] = {}
    solve_barrier_cvxpy(config, meas[0], wm[0], **CLARABEL_DEFAULTS)  # warm-up (imports)
    for k in range(nc):
        t0 = clock()
        U, _, status = solve_barrier_cvxpy(config, meas[k], wm[k], **CLARABEL_DEFAULTS)
        t1 = clock()
        lat_c[k] = t1 - t0
        stat_c[status] = stat_c.get(status, 0) + 1
    u_tight = np.full((sizes.steps, NU), np.nan)
    for k in range(nc):
        U, _, status = solve_barrier_cvxpy(config, meas[k], wm[k])
        if status == "optimal":
            u_tight[k] = U[0]
        U, _, status = solve_barrier_cvxpy(config, meas[k], wm[k], **CLARABEL_DEFAULTS)
        if status == "optimal":
            u_c[k] = U[0]
    samples["clarabel"] = lat_c
    out["clarabel"] = {
        **latency_stats(lat_c),
        "status": stat_c,
        "call": "fovmpc.solver.oracle.solve_barrier_cvxpy (cvxpy canonicalisation + Clarabel, default "
        "tolerances); the general-purpose convex solver peer",
    }

    extra = {
        "replays": replays,
        "u_cold": u_cold,
        "u_clarabel": u_c,
        "u_clarabel_tight": u_tight,
    }
    return out, extra, rec, samples


def _accuracy_section(
    config: MPCConfig, sizes: BenchSizes, seed: int, rec: lp.LoopRecord, extra: dict[str, Any], log: Any
) -> dict[str, Any]:
    log(f"accuracy: NumPy-backend reference closed loop, {sizes.steps} steps")
    ref = lp.closed_loop(BarrierMPC(config, backend="numpy"), sizes.steps, seed)
    du = float(np.max(np.abs(rec.applied - ref.applied)))
    dplan = float(np.nanmax(np.abs(rec.planned - ref.planned)))
    dx = float(np.max(np.abs(rec.true_states - ref.true_states)))
    out: dict[str, Any] = {
        "max_abs_u_ours_minus_reference": du,
        "max_abs_planned_u0_ours_minus_reference": dplan,
        "max_abs_state_ours_minus_reference": dx,
        "iterations_equal": bool(np.array_equal(rec.iterations, ref.iterations)),
        "fallbacks_equal": bool(np.array_equal(rec.fallback, ref.fallback)),
        "tolerance": REFERENCE_TOL,
        "ok": bool(du <= REFERENCE_TOL),
        "reference": "the same seeded closed loop with BarrierMPC(config, backend='numpy')",
    }
    # ---- peers' first inputs
    replays: dict[str, lp.ReplayRecord] = extra["replays"]
    planned = np.where(rec.fallback[:, None], np.nan, rec.planned)
    daqp_qp = DaqpMPC(config).qp
    # the unconstrained optimum of the QP: where it is strictly feasible, no constraint is active
    inactive = np.zeros(rec.measured.shape[0], dtype=bool)
    u_unc = np.empty((rec.measured.shape[0], NU))
    Hinv = np.linalg.inv(daqp_qp.H)
    for k in range(rec.measured.shape[0]):
        f, d = daqp_qp.linear(rec.measured[k], rec.w_model[k])
        U = -Hinv @ f
        u_unc[k] = U[:NU]
        inactive[k] = bool(
            np.all(U > daqp_qp.lb + 1e-6) and np.all(U < daqp_qp.ub - 1e-6) and np.all(daqp_qp.C @ U < d - 1e-6)
        )
    o, dq = replays["osqp"].u0, replays["daqp"].u0
    out["qp_constraints_inactive_steps"] = int(inactive.sum())
    out["osqp_vs_daqp_u0"] = _u0_diff(o, dq)
    out["osqp_vs_unconstrained_qp_u0_where_inactive"] = _u0_diff(o, u_unc, inactive)
    out["daqp_vs_unconstrained_qp_u0_where_inactive"] = _u0_diff(dq, u_unc, inactive)
    out["osqp_cold_vs_osqp_u0"] = _u0_diff(replays["osqp_cold"].u0, o)
    out["osqp_default_eps_vs_daqp_u0"] = _u0_diff(replays["osqp_default_eps"].u0, dq)
    out["ours_vs_osqp_u0_where_inactive"] = _u0_diff(planned, o, inactive)
    out["ours_vs_osqp_u0_all"] = _u0_diff(planned, o)
    out["ours_vs_osqp_note"] = (
        "different problems: the barrier weights (mu_x = 10, mu_u = 0.6) are not small, so the barrier "
        "optimum differs from the hard QP's even where no constraint is active; see ours_small_mu_vs_qp"
    )
    # ours with tiny barrier weights must approach the QP where it has no active constraint
    idx = np.flatnonzero(inactive)[:50]
    small = BarrierMPC(dataclasses.replace(config, mu_x=1e-6, mu_u=1e-6, max_iter=200))
    u_small = np.full((rec.measured.shape[0], NU), np.nan)
    for k in idx:
        s = small.solve(rec.measured[k], rec.w_model[k])
        if s.success:
            u_small[k] = s.inputs[0]
    out["ours_small_mu_vs_qp_u0"] = {
        **_u0_diff(u_small, dq, inactive),
        "mu_x": 1e-6,
        "mu_u": 1e-6,
        "note": "BarrierMPC.solve with mu_x = mu_u = 1e-6 against DAQP on states where the QP has no active "
        "constraint: the same problem in the limit mu -> 0",
    }
    out["ours_cold_vs_ours_warm_u0"] = _u0_diff(extra["u_cold"], planned)
    out["clarabel_tight_vs_ours_u0"] = _u0_diff(extra["u_clarabel_tight"], planned)
    out["clarabel_default_vs_ours_u0"] = _u0_diff(extra["u_clarabel"], planned)
    return out


def _scaling_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    for n in sizes.horizons:
        cfg = dataclasses.replace(config, horizon=int(n))
        log(f"scaling: N={n}, {sizes.scaling_steps} steps (ours, then OSQP on the same states)")
        _warm_ours(cfg, min(sizes.warmup, 10), seed)
        mpc = BarrierMPC(cfg)
        _timed_gc()
        rec = lp.closed_loop(mpc, sizes.scaling_steps, seed)
        factory = lambda cfg=cfg: OsqpMPC(cfg)  # noqa: E731
        _warm_peer(factory, rec.measured, rec.w_model, min(sizes.warmup, 10))
        peer = factory()
        _timed_gc()
        r = lp.replay(peer.solve, rec.measured, rec.w_model)
        rows.append(
            {
                "N": int(n),
                "ours": {**latency_stats(rec.latency_ns), "iterations_mean": float(rec.iterations.mean()),
                         "fallbacks": int(rec.fallback.sum()), "phase1_calls": int(rec.phase1.sum()),
                         "median_us_without_phase1": float(np.median(rec.latency_ns[~rec.phase1]) / 1e3)
                         if (~rec.phase1).any() else None},
                "osqp": {**latency_stats(r.latency_ns), "iterations_mean": float(r.iterations.mean()),
                         "failed": int((~r.ok).sum())},
            }
        )
    out: dict[str, Any] = {
        "N": [r["N"] for r in rows],
        "ours_median_us": [r["ours"]["median_us"] for r in rows],
        "osqp_median_us": [r["osqp"]["median_us"] for r in rows],
        "ours_p99_us": [r["ours"]["p99_us"] for r in rows],
        "osqp_p99_us": [r["osqp"]["p99_us"] for r in rows],
        "ours_iterations_mean": [r["ours"]["iterations_mean"] for r in rows],
        "ours_phase1_fraction": [r["ours"]["phase1_calls"] / r["ours"]["n"] for r in rows],
        "ours_median_us_without_phase1": [r["ours"]["median_us_without_phase1"] for r in rows],
        "osqp_iterations_mean": [r["osqp"]["iterations_mean"] for r in rows],
        "rows": rows,
    }
    by_n = {r["N"]: r for r in rows}
    for who in ("ours", "osqp"):
        if 10 in by_n and 100 in by_n:
            out[f"{who}_t100_over_t10"] = by_n[100][who]["median_us"] / by_n[10][who]["median_us"]
            if who == "ours" and by_n[100]["ours"]["median_us_without_phase1"] is not None:
                out["ours_t100_over_t10_without_phase1"] = (
                    by_n[100]["ours"]["median_us_without_phase1"] / by_n[10]["ours"]["median_us_without_phase1"]
                )
        if len(rows) >= 2:
            ln = np.log([r["N"] for r in rows])
            lt = np.log([r[who]["median_us"] for r in rows])
            out[f"{who}_loglog_slope"] = float(np.polyfit(ln, lt, 1)[0])
        # ours: from the calls without phase I (the LP is not a Newton iteration)
        key = "median_us_without_phase1" if who == "ours" else "median_us"
        per_stage = [
            None if r[who][key] is None else r[who][key] / max(r[who]["iterations_mean"], 1e-12) / r["N"]
            for r in rows
        ]
        out[f"{who}_us_per_iteration_per_stage"] = per_stage
    return out


def _fixed_iteration_section(
    config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any
) -> dict[str, Any]:
    steps = min(sizes.fixed_steps, rec.measured.shape[0])
    log(f"fixed iterations: k in {list(sizes.fixed_iterations)}, {steps} replayed states each")
    rows = []
    for k in sizes.fixed_iterations:
        cfg = dataclasses.replace(config, tol=0.0, max_iter=int(k))
        mpc = BarrierMPC(cfg)
        for j in range(min(sizes.warmup, steps)):
            mpc.control(rec.measured[j])
        mpc.reset()
        lat = np.empty(steps, dtype=np.int64)
        its = np.empty(steps, dtype=np.int64)
        bts = np.empty(steps, dtype=np.int64)
        st = np.empty(steps, dtype=np.int64)
        u = np.empty((steps, NU))
        clock = time.perf_counter_ns
        _timed_gc()
        for j in range(steps):
            t0 = clock()
            r = mpc.control(rec.measured[j])
            t1 = clock()
            lat[j] = t1 - t0
            its[j] = r.solve.iterations
            bts[j] = r.solve.backtracks
            st[j] = int(r.solve.status)
            u[j] = r.u
        rows.append(
            {
                "max_iter": int(k),
                **latency_stats(lat),
                "iterations_mean": float(its.mean()),
                "backtracks_mean": float(bts.mean()),
                "status": _status_counts(st),
                "median_us_per_iteration_taken": float(np.median(lat / np.maximum(its, 1)) / 1e3),
                "max_abs_u_vs_converged": float(np.max(np.abs(u - rec.applied[:steps]))),
            }
        )
    # fit only where the line search does not yet backtrack after convergence (see note)
    clean = [r for r in rows if r["backtracks_mean"] < 0.5]
    it = np.array([r["iterations_mean"] for r in clean])
    med = np.array([r["median_us"] for r in clean])
    out: dict[str, Any] = {"rows": rows, "N": config.horizon}
    if len(clean) >= 2 and np.ptp(it) > 0:
        slope, icpt = np.polyfit(it, med, 1)
        out["per_iteration_us"] = float(slope)
        out["overhead_us"] = float(icpt)
        out["fit"] = (
            "median_us = overhead_us + per_iteration_us * iterations_mean, least squares over the max_iter "
            f"values {[r['max_iter'] for r in clean]} (those with backtracks_mean < 0.5)"
        )
    out["note"] = (
        "tol = 0 never converges by tolerance: once the residual is at rounding level the residual line "
        "search cannot decrease it and backtracks up to max_backtrack times per iteration (backtracks_mean); "
        "those rows cost more per iteration and are left out of the fit"
    )
    return out


def _mc_worker(
    seed: int, steps: int, episode: int, config_dict: dict[str, Any], barrier: Any, queue: Any
) -> None:
    """One Monte Carlo process: warm up, wait for the others, run closed-loop episodes, report."""
    import numpy as _np  # noqa: F401  (imported after the BLAS environment was set by the parent)

    from ..config import config_from_mapping

    cfg = config_from_mapping(MPCConfig, config_dict, "bench")
    mpc = BarrierMPC(cfg)
    lp.closed_loop(mpc, 20, seed + 7)
    rng = np.random.default_rng(seed)
    barrier.wait()
    t0 = time.monotonic_ns()
    done = 0
    fallbacks = 0
    phase1 = 0
    k = 0
    while done < steps:
        n = min(episode, steps - done)
        mpc.reset()
        rec = lp.closed_loop(mpc, n, int(rng.integers(2**31)), x_init=random_initial_state(cfg, rng))
        fallbacks += int(rec.fallback.sum())
        phase1 += int(rec.phase1.sum())
        done += n
        k += 1
    t1 = time.monotonic_ns()
    queue.put({"seed": seed, "steps": done, "episodes": k, "t0": t0, "t1": t1, "fallbacks": fallbacks,
               "phase1": phase1})


def _monte_carlo_run(config: MPCConfig, workers: int, sizes: BenchSizes, seed: int) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(workers)
    queue = ctx.Queue()
    cfg_dict = config.to_dict()
    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    for k in BLAS_ENV:  # spawned children read these before they import numpy
        os.environ[k] = "1"
    try:
        procs = [
            ctx.Process(
                target=_mc_worker, args=(seed + 101 * i, sizes.mc_steps, sizes.mc_episode, cfg_dict, barrier, queue)
            )
            for i in range(workers)
        ]
        for p in procs:
            p.start()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    results: list[dict[str, Any]] = []
    deadline = time.monotonic() + 1800.0
    while len(results) < workers:
        try:
            results.append(queue.get(timeout=1.0))
        except Empty:
            dead = [p for p in procs if p.exitcode not in (None, 0)]
            if dead or time.monotonic() > deadline:
                for p in procs:
                    if p.is_alive():
                        p.terminate()
                why = f"exit codes {[p.exitcode for p in procs]}" if dead else "timeout"
                raise RuntimeError(
                    f"Monte Carlo worker failed ({why}); when calling run_bench from a script, guard it "
                    "with `if __name__ == '__main__':` (spawn start method)"
                ) from None
    for p in procs:
        p.join(timeout=60)
    t0 = min(r["t0"] for r in results)
    t1 = max(r["t1"] for r in results)
    steps = sum(r["steps"] for r in results)
    wall = (t1 - t0) / 1e9
    return {
        "workers": workers,
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "per_worker_steps_per_s": [r["steps"] / ((r["t1"] - r["t0"]) / 1e9) for r in results],
        "fallbacks": sum(r["fallbacks"] for r in results),
        "phase1_calls": sum(r["phase1"] for r in results),
    }


def _monte_carlo_section(config: MPCConfig, sizes: BenchSizes, seed: int, log: Any) -> dict[str, Any]:
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    workers = sizes.mc_workers if sizes.mc_workers > 0 else cores
    log(f"Monte Carlo throughput: 1 process, then {workers} processes, {sizes.mc_steps} steps each")
    one = _monte_carlo_run(config, 1, sizes, seed)
    allc = _monte_carlo_run(config, workers, sizes, seed) if workers > 1 else one
    return {
        "single_process": one,
        "all_cores": allc,
        "steps_per_s": allc["steps_per_s"],
        "parallel_efficiency": allc["steps_per_s"] / (workers * one["steps_per_s"]),
        "episode_steps": sizes.mc_episode,
        "initial_states": "x, y ~ U[-3, 3] m, z ~ U[17, 19] m, v ~ U[-1, 1] m/s, redrawn until inside",
        "note": "each process: its own BarrierMPC, Sec. IV noise and disturbance, spawn start method, BLAS "
        "limited to one thread through the environment; wall time from the first start to the last end "
        "after a common barrier (process start-up and JIT cache load excluded)",
    }


def _profile_section(config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any) -> dict[str, Any]:
    """Our call path against direct calls of the numba kernels with the same arguments.

    Two controllers replay the recorded states in lock step: ``A`` through :meth:`BarrierMPC.control`,
    ``B`` through direct kernel calls on its own buffers (``kernels.control_step`` when the solver has
    it, the arguments :meth:`BarrierMPC.control` passes). Before each step of ``B``, the start that
    ``kernels.prepare`` builds from B's stored guess is copied and ``kernels.newton`` is timed on it
    alone. This reads private buffers of :class:`BarrierMPC`: when they change, the section reports
    the error instead of numbers.
    """
    from numba import njit

    from ..solver import kernels as kn

    steps = min(sizes.profile_steps, rec.measured.shape[0])
    log(f"profile: BarrierMPC.control against the numba kernels, {steps} steps")
    A = BarrierMPC(config)
    B = BarrierMPC(config)
    n = config.horizon
    U, X, V = np.zeros((n, NU)), np.zeros((n, NX)), np.zeros((n, NX))
    Xs = np.zeros((n, NX))
    Us = np.zeros((n, NU))
    w0 = B._zero_w
    fw, iw = np.zeros_like(B._fw), np.zeros_like(B._iw)
    oi, of = np.zeros_like(B._out_i), np.zeros_like(B._out_f)
    par, ipar = B._par, B._ipar
    ipar0 = ipar.copy()
    ipar0[kn.I_MAX_ITER] = 0
    has_step = hasattr(kn, "control_step") and hasattr(kn, "prepare")

    @njit(cache=False)
    def noop17(a, b, c, d, e, f, g, h, i, j, k, l, m, nn, o, p, q):  # noqa: E741
        return 0

    @njit(cache=False)
    def noop25(a, b, c, d, e, f, g, h, i, j, k, l, m, nn, o, p, q, r, s, t, u, v, x, y, z):  # noqa: E741
        return 0

    args17 = (w0, w0, U, X, V, B._dyn, B._Q2, B._R2, B._G, B._bx, B._ubox, par, ipar, fw, iw, oi, of)
    noop17(*args17)
    noop25(*args17, w0, w0, w0, w0, w0, w0, w0, w0)

    step_args = B._step_args

    def step_b(x0: F) -> int:
        kn.control_step(x0, w0, *step_args)
        return int(B._out_i[kn.O_STATUS])

    for j in range(min(sizes.warmup, steps)):
        A.control(rec.measured[j])
        B.control(rec.measured[j])
    A.reset()
    B.reset()
    clock = time.perf_counter_ns
    t_ctrl = np.empty(steps, dtype=np.int64)
    t_step = np.full(steps, -1, dtype=np.int64)
    t_prep = np.full(steps, -1, dtype=np.int64)
    t_newt = np.full(steps, -1, dtype=np.int64)
    t_newt0 = np.full(steps, -1, dtype=np.int64)
    t_n17 = np.empty(steps, dtype=np.int64)
    t_n25 = np.empty(steps, dtype=np.int64)
    it_n = np.full(steps, -1, dtype=np.int64)
    it_c = np.empty(steps, dtype=np.int64)
    same = 0
    compared = 0
    _timed_gc()
    for j in range(steps):
        x0 = rec.measured[j]
        if has_step:
            if B._mem[kn.M_PENDING]:  # build B's guess as control_step would (shift of the stored solution)
                kn.shift_guess(par[kn.P_SHIFT], B._SU, B._SX, B._SX0, B._GU, B._GX, B._GX0)
                B._mem[kn.M_PENDING] = 0
            use = bool(B._mem[kn.M_HAS_GUESS] == 1)
            t0 = clock()
            code = kn.prepare(x0, w0, U, X, V, B._GU, B._GX, B._GX0, use, B.u_hover, B._uin, B._dyn, B._Kfb,
                              B._G, B._bx, B._ubox, B._paper, Us, Xs)
            t1 = clock()
            t_prep[j] = t1 - t0
            if code == 0:
                U0, X0 = U.copy(), X.copy()
                t0 = clock()
                kn.newton(x0, w0, U, X, V, B._dyn, B._Q2, B._R2, B._G, B._bx, B._ubox, B._lin, par, ipar0, fw, iw, oi, of)
                t1 = clock()
                t_newt0[j] = t1 - t0
                np.copyto(U, U0)
                np.copyto(X, X0)
                V[:] = 0.0
                t0 = clock()
                kn.newton(x0, w0, U, X, V, B._dyn, B._Q2, B._R2, B._G, B._bx, B._ubox, B._lin, par, ipar, fw, iw, oi, of)
                t1 = clock()
                t_newt[j] = t1 - t0
                it_n[j] = oi[kn.O_ITER]
                t0 = clock()
                code_b = step_b(x0)
                t1 = clock()
                t_step[j] = t1 - t0
                if code_b < 0:  # cannot happen after prepare() said 0, but stay in lock step
                    B.control(x0)
            else:
                B.control(x0)  # phase I: the Python path (the kernel changed nothing)
        t0 = clock()
        noop17(*args17)
        t1 = clock()
        t_n17[j] = t1 - t0
        t0 = clock()
        noop25(*args17, w0, w0, w0, w0, w0, w0, w0, w0)
        t1 = clock()
        t_n25[j] = t1 - t0
        t0 = clock()
        r = A.control(x0)
        t1 = clock()
        t_ctrl[j] = t1 - t0
        it_c[j] = r.solve.iterations
        if t_newt[j] >= 0:
            compared += 1
            same += bool(np.array_equal(U, r.solve.inputs) and np.array_equal(B._u_out, r.u))
    ok = t_newt >= 0

    def med(a: NDArray[np.int64]) -> float:
        return float(np.median(a) / 1e3) if a.size else float("nan")

    ctrl = med(t_ctrl[ok]) if ok.any() else med(t_ctrl)
    kern_step = med(t_step[ok]) if ok.any() else float("nan")
    newt = med(t_newt[ok]) if ok.any() else float("nan")
    per_it = (t_newt[ok] - t_newt0[ok]) / np.maximum(it_n[ok], 1)
    # cProfile of the Python path (profiler overhead inflates the absolute numbers; the ranking is the point)
    A.reset()
    prof = cProfile.Profile()
    prof.enable()
    for j in range(steps):
        A.control(rec.measured[j])
    prof.disable()
    ps = pstats.Stats(prof, stream=io.StringIO())
    top = []
    for (file, line, fn), (_cc, nc, tt, ct, _) in sorted(ps.stats.items(), key=lambda kv: -kv[1][2])[:12]:  # type: ignore[attr-defined]
        top.append(
            {"function": f"{os.path.basename(file)}:{line}:{fn}", "calls": int(nc),
             "tottime_us_per_step": tt / steps * 1e6, "cumtime_us_per_step": ct / steps * 1e6}
        )
    return {
        "steps": steps,
        "kernel_steps_compared": int(compared),
        "kernel_same_answer_fraction": float(same / compared) if compared else float("nan"),
        "kernel_iterations_equal_fraction": float(np.mean(it_n[ok] == it_c[ok])) if ok.any() else float("nan"),
        "control_median_us": ctrl,
        "control_step_kernel_median_us": kern_step,
        "newton_kernel_median_us": newt,
        "newton_kernel_zero_iterations_median_us": med(t_newt0[ok]) if ok.any() else float("nan"),
        "newton_per_iteration_median_us": float(np.median(per_it) / 1e3) if ok.any() else float("nan"),
        "newton_iterations_mean": float(it_n[ok].mean()) if ok.any() else float("nan"),
        "prepare_kernel_median_us": med(t_prep[t_prep >= 0]) if (t_prep >= 0).any() else float("nan"),
        "numba_dispatch_17_args_median_us": med(t_n17),
        "numba_dispatch_25_args_median_us": med(t_n25),
        "python_path_median_us": ctrl - kern_step,
        "outside_newton_median_us": ctrl - newt,
        "newton_share_of_control": newt / ctrl if ctrl > 0 else float("nan"),
        "cprofile_top_tottime": top,
        "note": "python_path = control - control_step kernel (input checks, result copies, dataclasses); "
        "outside_newton = control - newton kernel (adds prepare: clip + forward simulation + interior "
        "check, and the restart check + warm-start shift); dispatch = a no-op njit call with as many array "
        "arguments",
    }


# ---------------------------------------------------------------------------------------------- entry
def run_bench(
    sizes: BenchSizes | None = None,
    config: MPCConfig | None = None,
    seed: int = 0,
    log: Any = None,
    sections: Sequence[str] = ("closed_loop", "accuracy", "scaling", "fixed_iteration", "monte_carlo", "profile"),
) -> dict[str, Any]:
    """Run the benchmark in this process and return the ``bench.json`` content (with raw samples).

    Parameters
    ----------
    sizes : BenchSizes, optional
        Default: the full run (2 000 steps).
    config : MPCConfig, optional
        Default: :meth:`MPCConfig.paper` (Table I, N = 10).
    seed : int
        Seed of the closed loop's noise and disturbance.
    log : callable, optional
        ``log(message)`` for progress (default: silent).
    sections : sequence of str
        Subset to run; ``closed_loop`` always runs (the others replay its states).

    Returns
    -------
    dict
        JSON-serialisable results; ``result["samples_us"]`` holds the per-call latencies for plots.
    """
    sizes = sizes if sizes is not None else BenchSizes()
    config = config if config is not None else MPCConfig.paper()
    log = log if log is not None else (lambda msg: None)
    t_start = time.perf_counter()
    cpu0 = _cpu_times()
    own0 = _own_cpu_s()
    limiter = None
    try:
        from threadpoolctl import threadpool_limits

        limiter = threadpool_limits(limits=1)
    except ImportError:
        pass
    try:
        result: dict[str, Any] = {
            "schema": SCHEMA,
            "machine": machine_info(),
            "blas": blas_state(),
            "settings": {
                "seed": seed,
                "sizes": dataclasses.asdict(sizes),
                "config": config.to_dict(),
                "controller_disturbance": "omega = 0 (Sec. IV: no disturbance estimate)",
                "osqp": dict(OSQP_SETTINGS),
                "daqp": "daqp.Model defaults (warm start from the previous active set)",
                "clarabel_timed": CLARABEL_DEFAULTS,
                "timer": "time.perf_counter_ns around each call; gc enabled, collected before each section",
            },
        }
        cl, extra, rec, samples = _closed_loop_section(config, sizes, seed, log)
        result["closed_loop"] = cl
        o, p = cl["ours"], cl["osqp"]
        result["ratios"] = {
            "median_ours_over_osqp": o["median_us"] / p["median_us"],
            "p99_ours_over_osqp": o["p99_us"] / p["p99_us"],
            "max_ours_over_osqp": o["max_us"] / p["max_us"],
            "median_ours_over_osqp_default_eps": o["median_us"] / cl["osqp_default_eps"]["median_us"],
            "p99_ours_over_osqp_default_eps": o["p99_us"] / cl["osqp_default_eps"]["p99_us"],
            "median_ours_over_daqp": o["median_us"] / cl["daqp"]["median_us"],
            "p99_ours_over_daqp": o["p99_us"] / cl["daqp"]["p99_us"],
            "median_ours_over_clarabel": o["median_us"] / cl["clarabel"]["median_us"],
            "median_ours_cold_over_osqp_cold": cl["ours_cold"]["median_us"] / cl["osqp_cold"]["median_us"],
            "p99_ours_cold_over_osqp_cold": cl["ours_cold"]["p99_us"] / cl["osqp_cold"]["p99_us"],
        }
        if "accuracy" in sections:
            result["accuracy"] = _accuracy_section(config, sizes, seed, rec, extra, log)
        if "scaling" in sections:
            result["scaling"] = _scaling_section(config, sizes, seed, log)
        if "fixed_iteration" in sections:
            result["fixed_iteration"] = _fixed_iteration_section(config, sizes, rec, log)
        if "monte_carlo" in sections:
            result["monte_carlo"] = _monte_carlo_section(config, sizes, seed, log)
        if "profile" in sections:
            try:
                result["profile"] = _profile_section(config, sizes, rec, log)
            except Exception as exc:  # private solver internals may change under the lead's work
                result["profile"] = {"error": f"{type(exc).__name__}: {exc}"}
        sc = result.get("scaling", {})
        t_ratio = sc.get("ours_t100_over_t10")
        result["targets"] = {
            "median_ours_le_half_osqp": bool(result["ratios"]["median_ours_over_osqp"] <= 0.5),
            "p99_ours_le_osqp": bool(result["ratios"]["p99_ours_over_osqp"] <= 1.0),
            "t100_over_t10_le_12": None if t_ratio is None else bool(t_ratio <= 12.0),
            "reference_agreement_le_1e-8": result.get("accuracy", {}).get("ok"),
        }
        result["machine"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
        result["machine"]["during_run"] = _machine_busy(cpu0, _cpu_times(), _own_cpu_s() - own0)
        result["elapsed_s"] = time.perf_counter() - t_start
        result["samples_us"] = {k: (np.asarray(v, dtype=float) / 1e3).round(3).tolist() for k, v in samples.items()}
        return result
    finally:
        if limiter is not None:
            limiter.restore_original_limits()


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

