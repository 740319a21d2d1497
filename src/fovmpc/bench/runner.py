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
- ``time_varying``: a turning camera and an accelerating reference (per-stage ``w`` and ``heading``)
  against the static call, interleaved.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import MPCConfig
from .accuracy import accuracy_section
from .closed_loop import closed_loop_section
from .common import BenchSizes, CLARABEL_DEFAULTS, SCHEMA, _cpu_times, _machine_busy, _own_cpu_s, blas_state, machine_info
from .fixed_iteration import fixed_iteration_section
from .monte_carlo import monte_carlo_section
from .profile import profile_section
from .qp import OSQP_SETTINGS
from .scaling import scaling_section
from .time_varying import time_varying_section

__all__ = ["run_bench", "to_json"]


def run_bench(
    sizes: BenchSizes | None = None,
    config: MPCConfig | None = None,
    seed: int = 0,
    log: Any = None,
    sections: Sequence[str] = (
        "closed_loop", "accuracy", "scaling", "fixed_iteration", "monte_carlo", "profile", "time_varying",
    ),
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
        cl, extra, rec, samples = closed_loop_section(config, sizes, seed, log)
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
            result["accuracy"] = accuracy_section(config, sizes, seed, rec, extra, log)
        if "scaling" in sections:
            result["scaling"] = scaling_section(config, sizes, seed, log)
        if "fixed_iteration" in sections:
            result["fixed_iteration"] = fixed_iteration_section(config, sizes, rec, log)
        if "monte_carlo" in sections:
            result["monte_carlo"] = monte_carlo_section(config, sizes, seed, log)
        if "profile" in sections:
            try:
                result["profile"] = profile_section(config, sizes, rec, log)
            except Exception as exc:  # private solver internals may change under the lead's work
                result["profile"] = {"error": f"{type(exc).__name__}: {exc}"}
        if "time_varying" in sections:
            result["time_varying"] = time_varying_section(config, sizes, rec, log)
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
