"""BarrierMPC against cvxpy + Clarabel with the recentred barrier, the paper's, and a tightened field of view."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc import BarrierMPC, MPCConfig, SolveStatus
from fovmpc.solver.oracle import solve_barrier_cvxpy
from tests.solver._problems import random_state

pytest.importorskip("cvxpy")


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
@pytest.mark.parametrize("edge", [None, 0.03])
def test_both_barriers_agree_with_clarabel(barrier: str, edge: float | None) -> None:
    cfg = MPCConfig(barrier=barrier)
    rng = np.random.default_rng(1200 + (0 if edge is None else 1) + (2 if barrier == "paper" else 0))
    for _ in range(3):
        x0 = random_state(cfg, rng, near_edge=edge)
        res = BarrierMPC(cfg).solve(x0)
        assert res.status is SolveStatus.SOLVED
        U, X, status = solve_barrier_cvxpy(cfg, x0)
        assert status == "optimal"
        np.testing.assert_allclose(res.inputs, U, atol=1e-6, rtol=0)
        np.testing.assert_allclose(res.states, X, atol=1e-6, rtol=0)


def test_tightened_faces_agree_with_clarabel() -> None:
    """``control(…, tighten=t)`` solves the problem with ``b_x − t`` (the recentring term unchanged)."""
    cfg = MPCConfig()
    rng = np.random.default_rng(1210)
    mpc = BarrierMPC(cfg)
    tighten = np.array([0.3, 0.1, 0.2, 0.05, 0.15, 0.25])
    for _ in range(3):
        x0 = random_state(cfg, rng)
        x0[[0, 3, 6]] *= 0.5
        mpc.reset()
        res = mpc.control(x0, tighten=tighten).solve
        assert res.status is SolveStatus.SOLVED
        U, X, status = solve_barrier_cvxpy(cfg, x0, tighten=tighten)
        assert status == "optimal"
        np.testing.assert_allclose(res.inputs, U, atol=1e-6, rtol=0)
        np.testing.assert_allclose(res.states, X, atol=1e-6, rtol=0)
        slack = mpc.b_x - tighten - res.states @ mpc.f_x.T
        assert slack.min() > 0.0


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
def test_input_target_agrees_with_clarabel(barrier: str) -> None:
    """``control(…, u_ref=r)``: cost ``(u − r)ᵀR(u − r)``, the recentred input barrier flat at ``r``."""
    cfg = MPCConfig(barrier=barrier)
    rng = np.random.default_rng(1220 + (barrier == "paper"))
    mpc = BarrierMPC(cfg)
    for _ in range(3):
        x0 = random_state(cfg, rng)
        x0[[0, 3, 6]] *= 0.5
        u_ref = rng.uniform(-1.5, 1.5, 3)
        w = mpc.model.B @ -u_ref
        mpc.reset()
        res = mpc.control(x0, w, u_ref=u_ref).solve
        assert res.status is SolveStatus.SOLVED
        U, X, status = solve_barrier_cvxpy(cfg, x0, w, u_ref=u_ref)
        assert status == "optimal"
        np.testing.assert_allclose(res.inputs, U, atol=1e-6, rtol=0)
        np.testing.assert_allclose(res.states, X, atol=1e-6, rtol=0)
