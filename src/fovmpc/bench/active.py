"""Section ``active``: a closed loop with hand pushes toward the faces of the field of view, so the
constraints are active and the QP peers iterate (the ``closed_loop`` section's simulation has none).

Our warm :meth:`BarrierMPC.control` runs the Sec. IV loop with :func:`~fovmpc.bench.loop.face_pushes`;
OSQP and DAQP replay its fed-back states. A step counts as *active* where the QP's unconstrained
minimiser is not strictly feasible (some constraint is active at the QP's solution); the medians are
reported over all steps, over the active ones, and over the active ones where the QP is feasible (DAQP
solved it): a push released at the face moving outward can leave no feasible plan, and then our solver
runs phase I (a linear program) and flies the recovery plan while the QP peers report infeasibility.
The active steps are also split into feasible and infeasible ones (``active_infeasible_steps``).
The latencies are those of a replay of the loop's states in which ours (from a fresh controller: the
same calls, checked) and the peers take turns (:func:`~fovmpc.bench.loop.interleaved_replays`), so the
machine's drift does not decide the ratios; ``loop_median_us`` is the loop's own timing of ours.

Where the QP is infeasible our step is phase I's recovery; its peer there is OSQP on the soft-constrained
QP (:class:`~fovmpc.bench.qp.OsqpSoftMPC`, ``osqp_soft``: the field of view softened by slacks with an L1
penalty), which also returns an input on every step; it takes the same turns. ``phase1_lp`` counts the
interior point iterations per phase-I LP on the loop's states, cold and warm (``MPCConfig.phase1_warm``),
in an untimed replay of each.

The loop is flown twice in the same run, once per phase-I implementation (``MPCConfig.phase1``: the
compiled interior point method and SciPy's HiGHS), each replayed by the peers; the section's top-level
numbers are those of ``config.phase1``, and ``by_phase1`` holds both.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, CpuWall, latency_stats, status_counts, timed_gc, warm_ours, warm_peer
from .qp import SOFT_L1, SOFT_L2, DaqpMPC, OsqpMPC, OsqpSoftMPC, unconstrained_optimum

__all__ = ["KICKS", "PHASE1_METHODS", "active_section", "lp_iterations"]

#: The pushes of the section (:func:`~fovmpc.bench.loop.face_pushes`): every 20 steps (2 s) the hand carries
#: the vehicle over 0.3 s to 0.3 m from a face (+x, +y, −x, −y in turn), released at 1.5 m/s outward.
KICKS = {"period": 20, "margin": 0.3, "speed": 1.5, "duration": 0.3}
#: The phase-I implementations the section compares (``MPCConfig.phase1``).
PHASE1_METHODS = ("ipm", "highs")


def active_section(
    config: MPCConfig, sizes: BenchSizes, seed: int, log: Any
) -> tuple[dict[str, Any], dict[str, NDArray[np.int64]]]:
    """Ours and the QP peers on a closed loop whose constraints are active (see the module docstring).

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
        ``active_steps`` closed-loop steps.
    seed : int
    log : callable

    Returns
    -------
    section : dict
        The loop with ``config.phase1``, and ``by_phase1``: for each of :data:`PHASE1_METHODS`, the medians
        of ours and the peers over all, active, active-feasible and active-infeasible steps, and the
        ratios (the peers replay that implementation's loop).
    samples : dict
        Per-call latencies in ns (``config.phase1``'s loop): ``active_ours``, ``active_osqp``,
        ``active_daqp``, ``active_osqp_soft``.
    """
    result, samples = _section(config, sizes, seed, log)
    by: dict[str, Any] = {}
    for method in PHASE1_METHODS:
        r = result if method == config.phase1 else _section(dataclasses.replace(config, phase1=method), sizes,
                                                             seed, log)[0]
        keys = ("active_steps", "active_feasible_steps", "active_infeasible_steps")
        by[method] = {
            "qp_active_steps": r["qp_active_steps"], "qp_active_feasible_steps": r["qp_active_feasible_steps"],
            "phase1_calls": r["ours"]["phase1_calls"], "ratios": r["ratios"],
            **{who: {"median_us": r[who]["median_us"],
                     **{k: r[who][k]["median_us"] for k in keys if k in r[who]}}
               for who in ("ours", "daqp", "osqp", "osqp_soft")},
        }
    result["phase1"] = config.phase1
    result["by_phase1"] = by
    return result, samples


def lp_iterations(config: MPCConfig, rec: lp.LoopRecord) -> dict[str, Any]:
    """Interior point iterations per phase-I LP on the states of the loop ``rec``, with the cold and the
    warm start (``config`` with ``phase1_warm`` False and True; untimed replays from fresh controllers:
    the iteration counts do not depend on the machine).

    Returns
    -------
    dict
        ``cold`` and ``warm``: ``calls``, ``median``, ``mean`` and ``max`` iterations per LP (both starts'
        where a warm one fell back); ``warm_started`` and ``warm_fell_back``: how the warm replay's LPs
        started (:data:`fovmpc.solver.lp.START_WARM`, ``START_WARM_FAILED``).
    """
    out: dict[str, Any] = {}
    starts: list[int] = []
    for name, warm in (("cold", False), ("warm", True)):
        mpc = BarrierMPC(dataclasses.replace(config, phase1_warm=warm))
        its: list[int] = []
        for x, w in zip(rec.measured, rec.w_model):
            if mpc.control(x, w).solve.phase1:
                k, start = mpc.last_lp
                its.append(k)
                if warm:
                    starts.append(start)
        a = np.asarray(its, dtype=float)
        out[name] = {"calls": int(a.size), "median": float(np.median(a)) if a.size else float("nan"),
                     "mean": float(a.mean()) if a.size else float("nan"), "max": int(a.max()) if a.size else 0}
    st = np.asarray(starts, dtype=np.int64)
    out["warm_started"] = int((st == 1).sum())
    out["warm_fell_back"] = int((st == 2).sum())
    return out


def _section(
    config: MPCConfig, sizes: BenchSizes, seed: int, log: Any
) -> tuple[dict[str, Any], dict[str, NDArray[np.int64]]]:
    """:func:`active_section` for one phase-I implementation (``config.phase1``)."""
    steps = sizes.active_steps
    log(f"active constraints (phase I: {config.phase1}): ours, {steps} steps with pushes toward the faces, then "
        f"OSQP, OSQP on the soft QP and DAQP")
    warm_ours(config, sizes.warmup, seed)
    timed_gc()
    with CpuWall() as cw:
        rec = lp.closed_loop(BarrierMPC(config), steps, seed, pushes=lp.face_pushes(config, steps, **KICKS))
    _, inactive = unconstrained_optimum(DaqpMPC(config).qp, rec.measured, rec.w_model)
    act = ~inactive
    margin = config.fov.margin(rec.true_states[:, [0, 3, 6]] + config.reference)

    for factory in (lambda: OsqpMPC(config), lambda: OsqpSoftMPC(config), lambda: DaqpMPC(config)):
        warm_peer(factory, rec.measured, rec.w_model, sizes.warmup)
    # ours and the peers taking turns on the loop's states, so that the machine's drift hits them alike;
    # ours' latencies are those of its turns
    timed_gc()
    turns, same = lp.turns_with_peers(config, rec, soft=True)
    replays = {"osqp": turns["osqp"], "daqp": turns["daqp"], "osqp_soft": turns["osqp_soft"]}
    feas = act & replays["daqp"].ok
    infeas = act & ~replays["daqp"].ok

    def stats(lat: np.ndarray, its: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {**latency_stats(lat), "iterations_mean": float(its.mean())}
        for key, mask in (("active_steps", act), ("active_feasible_steps", feas), ("active_infeasible_steps", infeas)):
            if mask.any():
                out[key] = {**latency_stats(lat[mask]), "iterations_mean": float(its[mask].mean())}
        return out

    result: dict[str, Any] = {
        "steps": steps,
        "qp_active_steps": int(act.sum()),
        "qp_active_feasible_steps": int(feas.sum()),
        "qp_active_infeasible_steps": int(infeas.sum()),
        "pushes": {"period_steps": KICKS["period"], "margin_m": KICKS["margin"], "speed_m_s": KICKS["speed"],
                   "duration_s": KICKS["duration"]},
        "ours": {**stats(turns["ours"].latency_ns, rec.iterations), "fallbacks": int(rec.fallback.sum()),
                 "loop_median_us": float(np.median(rec.latency_ns)) / 1e3,
                 "same_inputs_as_loop": same,
                 "phase1_calls": int(rec.phase1.sum()), "phase1_calls_active_feasible": int(rec.phase1[feas].sum()),
                 "phase1_method": config.phase1,
                 "status": status_counts(rec.status),
                 "min_true_fov_margin_m": float(margin.min()), "cpu_over_wall": cw.ratio},
    }
    samples = {"active_ours": turns["ours"].latency_ns}
    for name, r in replays.items():
        samples[f"active_{name}"] = r.latency_ns
        result[name] = {**stats(r.latency_ns, r.iterations), "failed": int((~r.ok).sum()), "status": r.statuses}
    if config.phase1 == "ipm":
        result["phase1_lp"] = lp_iterations(config, rec)
    result["osqp_soft"]["penalty"] = {"l1_per_m": SOFT_L1, "l2_per_m2": SOFT_L2}
    o, d, q = result["ours"], result["daqp"], result["osqp"]
    result["ratios"] = {
        "median_ours_over_daqp": o["median_us"] / d["median_us"],
        "median_ours_over_osqp": o["median_us"] / q["median_us"],
    }
    if act.any():
        result["ratios"]["active_median_ours_over_daqp"] = o["active_steps"]["median_us"] / d["active_steps"]["median_us"]
        result["ratios"]["active_median_ours_over_osqp"] = o["active_steps"]["median_us"] / q["active_steps"]["median_us"]
        result["ratios"]["active_median_ours_over_osqp_soft"] = (
            o["active_steps"]["median_us"] / result["osqp_soft"]["active_steps"]["median_us"])
    for key, mask in (("active_feasible", feas), ("active_infeasible", infeas)):
        if mask.any():
            for peer, st in (("daqp", d), ("osqp", q), ("osqp_soft", result["osqp_soft"])):
                result["ratios"][f"{key}_median_ours_over_{peer}"] = (
                    o[f"{key}_steps"]["median_us"] / st[f"{key}_steps"]["median_us"])
    return result, samples
