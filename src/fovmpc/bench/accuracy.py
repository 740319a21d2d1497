"""Section ``accuracy``: our numba closed loop against the NumPy reference backend (1e-8), and each peer's
first input against ours and against each other."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..model import NU
from ..solver import BarrierMPC
from . import loop as lp
from .common import REFERENCE_TOL, BenchSizes, u0_diff
from .qp import DaqpMPC, unconstrained_optimum

__all__ = ["accuracy_section"]


def accuracy_section(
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
    u_unc, inactive = unconstrained_optimum(daqp_qp, rec.measured, rec.w_model)
    o, dq = replays["osqp"].u0, replays["daqp"].u0
    out["qp_constraints_inactive_steps"] = int(inactive.sum())
    out["osqp_vs_daqp_u0"] = u0_diff(o, dq)
    out["osqp_vs_unconstrained_qp_u0_where_inactive"] = u0_diff(o, u_unc, inactive)
    out["daqp_vs_unconstrained_qp_u0_where_inactive"] = u0_diff(dq, u_unc, inactive)
    out["osqp_cold_vs_osqp_u0"] = u0_diff(replays["osqp_cold"].u0, o)
    out["osqp_default_eps_vs_daqp_u0"] = u0_diff(replays["osqp_default_eps"].u0, dq)
    out["ours_vs_osqp_u0_where_inactive"] = u0_diff(planned, o, inactive)
    out["ours_vs_osqp_u0_all"] = u0_diff(planned, o)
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
        **u0_diff(u_small, dq, inactive),
        "mu_x": 1e-6,
        "mu_u": 1e-6,
        "note": "BarrierMPC.solve with mu_x = mu_u = 1e-6 against DAQP on states where the QP has no active "
        "constraint: the same problem in the limit mu -> 0",
    }
    out["ours_cold_vs_ours_warm_u0"] = u0_diff(extra["u_cold"], planned)
    out["clarabel_tight_vs_ours_u0"] = u0_diff(extra["u_clarabel_tight"], planned)
    out["clarabel_default_vs_ours_u0"] = u0_diff(extra["u_clarabel"], planned)
    return out
