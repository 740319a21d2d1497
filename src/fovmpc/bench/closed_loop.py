"""Section ``closed_loop``: our warm closed loop over the seeded Sec. IV simulation, the peers on the same
fed-back states (OSQP, DAQP, cold variants) and cvxpy + Clarabel on the barrier problem."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..model import NU
from ..solver import BarrierMPC
from . import loop as lp
from .common import (CLARABEL_DEFAULTS, BenchSizes, CpuWall, int_stats, latency_stats, status_counts, timed_gc,
                     warm_ours, warm_peer)
from .qp import OSQP_SETTINGS, DaqpMPC, OsqpMPC

__all__ = ["closed_loop_section"]


def closed_loop_section(
    config: MPCConfig, sizes: BenchSizes, seed: int, log: Any
) -> tuple[dict[str, Any], dict[str, Any], lp.LoopRecord, dict[str, NDArray[np.int64]]]:
    log(f"closed loop: ours, {sizes.steps} steps, N={config.horizon}")
    warm_ours(config, sizes.warmup, seed)
    mpc = BarrierMPC(config)
    timed_gc()
    with CpuWall() as cw:
        rec = lp.closed_loop(mpc, sizes.steps, seed)
    meas, wm = rec.measured, rec.w_model
    samples: dict[str, NDArray[np.int64]] = {"ours": rec.latency_ns}
    out: dict[str, Any] = {}
    margin = config.fov.margin(rec.true_states[:, [0, 3, 6]] + config.reference)
    out["ours"] = {
        **latency_stats(rec.latency_ns),
        "iterations": int_stats(rec.iterations),
        "backtracks_mean": float(rec.backtracks.mean()),
        "status": status_counts(rec.status),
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
        warm_peer(factory, meas, wm, sizes.warmup)
        peer = factory()
        timed_gc()
        with CpuWall() as cw:
            r = lp.replay(peer, meas, wm)
        replays[name] = r
        samples[name] = r.latency_ns
        out[name] = {
            **latency_stats(r.latency_ns),
            "iterations": int_stats(r.iterations),
            "status": r.statuses,
            "failed": int((~r.ok).sum()),
            "cpu_over_wall": cw.ratio,
            "solver_reported_median_us": float(np.nanmedian(r.internal_s) * 1e6)
            if np.isfinite(r.internal_s).any() else None,
            "call": desc,
        }

    # the same three again, taking turns in blocks: the machine's drift then hits all of them alike
    log(f"closed loop: ours, DAQP and OSQP taking turns on the same {sizes.steps} states "
        f"({lp.INTERLEAVE_BLOCK} calls each)")
    timed_gc()
    turns, same = lp.turns_with_peers(config, rec)
    out["interleaved"] = {
        **{name: {**latency_stats(r.latency_ns), "p99_median_over_turns_us": lp.percentile_over_turns(r.latency_ns, 99)}
           for name, r in turns.items()},
        "block": lp.INTERLEAVE_BLOCK,
        "ours_same_inputs_as_loop": same,
        "call": "ours (BarrierMPC.control from a fresh start), DAQP and OSQP (warm, as above) in turns of "
        f"{lp.INTERLEAVE_BLOCK} calls on the loop's recorded states",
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
    timed_gc()
    with CpuWall() as cw:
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
        "iterations": int_stats(its),
        "status": status_counts(st),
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
