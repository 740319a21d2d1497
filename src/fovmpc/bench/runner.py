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
- ``overhead``: the Python cost of one call (kernel alone, ``control_into``, ``control``, validation).
- ``active``: hand pushes to the faces, so the constraints are active and the QP peers iterate.
- ``batched``: closed-loop steps per second per core of the batched model-plant loop, K = 1, 16, 256.
- ``time_varying``: a turning camera and an accelerating reference (per-stage ``w`` and ``heading``)
  against the static call, interleaved.
- ``extra_rows``: one vehicle's step with three neighbours' half-spaces per stage (``extra_rows``)
  against the single-vehicle step, interleaved.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import MPCConfig
from .accuracy import accuracy_section
from .active import active_section
from .batched import batched_section
from .closed_loop import closed_loop_section
from .extra_rows import extra_rows_section
from .common import (CLARABEL_DEFAULTS, SCHEMA, BenchSizes, cpu_times, machine_busy, machine_info, own_cpu_s,
                     to_json)
from .env import blas_state
from .fixed_iteration import fixed_iteration_section
from .monte_carlo import monte_carlo_section
from .overhead import overhead_section
from .profile import profile_section
from .qp import OSQP_SETTINGS
from .scaling import scaling_section
from .time_varying import time_varying_section

__all__ = ["BenchSizes", "SECTIONS", "run_bench", "to_json"]

#: Every section, in the order they run (``closed_loop`` always runs: the others replay its states).
SECTIONS: tuple[str, ...] = ("closed_loop", "overhead", "accuracy", "active", "scaling", "fixed_iteration",
                             "batched", "monte_carlo", "profile", "time_varying", "extra_rows")


def run_bench(
    sizes: BenchSizes | None = None,
    config: MPCConfig | None = None,
    seed: int = 0,
    log: Any = None,
    sections: Sequence[str] = SECTIONS,
) -> dict[str, Any]:
    """Run the benchmark in this process and return the ``bench.json`` content (with raw samples).

    Parameters
    ----------
    sizes : BenchSizes, optional
        Default: the full run (2 000 steps).
    config : MPCConfig, optional
        Default: :meth:`MPCConfig.paper` (Table I, N = 10, ``Q = (1, 1, 0.1)``) with the recentred barrier the
        benchmarks were measured with (docs/performance.md) and ``warm_start="sensitivity"`` (the measured
        opt-in start; the library default ``"lqr"`` keeps the shipped runs' exact numbers).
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
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise ValueError(f"sections must be among {list(SECTIONS)}, got {unknown}")
    config = config if config is not None else MPCConfig.paper(barrier="recentred", warm_start="sensitivity",
                                                                  phase1_warm=True)
    log = log if log is not None else (lambda msg: None)
    t_start = time.perf_counter()
    cpu0 = cpu_times()
    own0 = own_cpu_s()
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
        il = cl["interleaved"]  # the same calls taking turns: what the targets use (see _targets)
        result["ratios"].update({
            "interleaved_median_ours_over_daqp": il["ours"]["median_us"] / il["daqp"]["median_us"],
            "interleaved_median_ours_over_osqp": il["ours"]["median_us"] / il["osqp"]["median_us"],
            "interleaved_p99_ours_over_osqp": il["ours"]["p99_us"] / il["osqp"]["p99_us"],
            "interleaved_p99_median_over_turns_ours_over_osqp": il["ours"]["p99_median_over_turns_us"]
            / il["osqp"]["p99_median_over_turns_us"],
        })
        if "overhead" in sections:
            result["overhead"] = overhead_section(config, sizes, rec, log)
        if "accuracy" in sections:
            result["accuracy"] = accuracy_section(config, sizes, seed, rec, extra, log)
        if "active" in sections:
            result["active"], more = active_section(config, sizes, seed, log)
            samples.update(more)
        if "scaling" in sections:
            result["scaling"] = scaling_section(config, sizes, seed, log)
        if "fixed_iteration" in sections:
            result["fixed_iteration"] = fixed_iteration_section(config, sizes, rec, log)
        if "batched" in sections:
            result["batched"] = batched_section(config, sizes, seed, log)
        if "monte_carlo" in sections:
            result["monte_carlo"] = monte_carlo_section(config, sizes, seed, log)
        if "profile" in sections:
            try:
                result["profile"] = profile_section(config, sizes, rec, log)
            except Exception as exc:  # private solver internals may change under the lead's work
                result["profile"] = {"error": f"{type(exc).__name__}: {exc}"}
        if "time_varying" in sections:
            result["time_varying"] = time_varying_section(config, sizes, rec, log)
        if "extra_rows" in sections:
            result["extra_rows"] = extra_rows_section(config, sizes, rec, log)
        result["targets"] = _targets(result)
        result["machine"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
        result["machine"]["during_run"] = machine_busy(cpu0, cpu_times(), own_cpu_s() - own0)
        result["elapsed_s"] = time.perf_counter() - t_start
        result["samples_us"] = {k: (np.asarray(v, dtype=float) / 1e3).round(3).tolist() for k, v in samples.items()}
        return result
    finally:
        if limiter is not None:
            limiter.restore_original_limits()


def _targets(result: dict[str, Any]) -> dict[str, bool | None]:
    """The goals of the speed issue, from this run's ratios (None where a section did not run); the warm
    step's from the interleaved replay of the closed-loop section (ours, DAQP and OSQP taking turns)."""
    r = result["ratios"]
    sc = result.get("scaling", {})
    act = result.get("active", {}).get("ratios", {})
    bt = result.get("batched", {})
    xr = result.get("extra_rows", {})
    t_ratio = sc.get("ours_t100_over_t10")
    a_daqp = act.get("active_median_ours_over_daqp", act.get("median_ours_over_daqp"))
    a_osqp = act.get("active_median_ours_over_osqp", act.get("median_ours_over_osqp"))

    def le(v: float | None, bound: float) -> bool | None:
        return None if v is None else bool(v <= bound)

    return {
        "median_ours_le_daqp": le(r["interleaved_median_ours_over_daqp"], 1.0),
        "median_ours_le_0.1_osqp": le(r["interleaved_median_ours_over_osqp"], 0.1),
        "p99_ours_le_0.2_osqp": le(r["interleaved_p99_ours_over_osqp"], 0.2),
        "active_ours_le_0.5_daqp": le(a_daqp, 0.5),
        "active_ours_le_0.1_osqp": le(a_osqp, 0.1),
        "active_feasible_ours_le_2_daqp": le(act.get("active_feasible_median_ours_over_daqp"), 2.0),
        "active_infeasible_ours_le_0.5_osqp_soft": le(act.get("active_infeasible_median_ours_over_osqp_soft"), 0.5),
        "batched_ge_200k_steps_per_s_per_core": None if not bt else bool(bt["best_steps_per_s_per_core"] >= 2e5),
        "t100_over_t10_le_8": le(t_ratio, 8.0),
        "reference_agreement_le_1e-8": result.get("accuracy", {}).get("ok"),
        "extra_rows_step_le_1.5_single": le(xr.get("median_rows_over_single"), 1.5),
        "fixed_work_le_4us": le(result.get("fixed_iteration", {}).get("overhead_us"), 4.0),
    }
