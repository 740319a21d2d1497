"""BarrierMPC.solve against cvxpy + Clarabel on the same barrier problem (log expressed exactly)."""

import zlib

import numpy as np
import pytest

from fovmpc import BarrierMPC, FieldOfView, MPCConfig, SolveStatus
from fovmpc.solver.oracle import solve_barrier_cvxpy
from tests.solver._problems import random_state

pytest.importorskip("cvxpy")

_PQ = np.tile([1.0, 1.0, 0.1], 3)  # the paper's weights (MPCConfig's default is the flight weights since issue 29)
CASES = {
    "table1": MPCConfig(Q=_PQ),
    "flight": MPCConfig(),
    "wide_fov_N5": MPCConfig(Q=_PQ, horizon=5, fov=FieldOfView(0.35, 0.3, 10.0, 20.0)),
    "narrow_fov_N15": MPCConfig(Q=_PQ, horizon=15, fov=FieldOfView(0.15, 0.25, 16.5, 18.5)),
    "small_mu": MPCConfig(Q=_PQ, mu_x=1.0, mu_u=0.05),
    "large_mu_N25": MPCConfig(Q=_PQ, horizon=25, mu_x=40.0, mu_u=3.0, dt=0.05),
    "dense_QR": MPCConfig(Q=np.eye(9) + 0.2 * np.ones((9, 9)), R=[[2, 0.3, 0], [0.3, 1, 0.1], [0, 0.1, 1.5]]),
}


def _agree(cfg: MPCConfig, x0: np.ndarray, w: np.ndarray, tol: float = 1e-6) -> None:
    res = BarrierMPC(cfg).solve(x0, w)
    assert res.status == SolveStatus.SOLVED, res.status
    U, X, status = solve_barrier_cvxpy(cfg, x0, w)
    assert status == "optimal", status
    np.testing.assert_allclose(res.inputs, U, atol=tol, rtol=0)
    np.testing.assert_allclose(res.states, X, atol=tol, rtol=0)


@pytest.mark.parametrize("name", list(CASES))
def test_interior_states_agree_with_clarabel(name):
    cfg = CASES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(4):
        x0 = random_state(cfg, rng)
        w = np.zeros(9)
        w[[0, 1, 3, 4, 6, 7]] = rng.uniform(-0.01, 0.01, 6)
        _agree(cfg, x0, w)


@pytest.mark.parametrize("name", ["table1", "narrow_fov_N15", "small_mu"])
@pytest.mark.parametrize("edge", [0.05, 0.02])
def test_near_boundary_states_agree_with_clarabel(name, edge):
    cfg = CASES[name]
    rng = np.random.default_rng(int(edge * 1000) + len(name))
    for _ in range(3):
        _agree(cfg, random_state(cfg, rng, near_edge=edge), np.zeros(9))


def test_half_percent_from_edge_moving_outward_is_solved():
    """0.5 % from the x face, moving outward: the zero guess stalls the infeasible-start iteration;
    the feasible solver must reach tolerance and agree with the oracle."""
    cfg = MPCConfig()
    x0 = np.zeros(9)
    x0[0] = 0.995 * 17.0 * 0.2
    x0[1] = 0.1
    res = BarrierMPC(cfg).solve(x0)
    assert res.status == SolveStatus.SOLVED and res.residual <= cfg.tol
    U, X, status = solve_barrier_cvxpy(cfg, x0)
    assert status == "optimal"
    np.testing.assert_allclose(res.inputs, U, atol=1e-6)
    np.testing.assert_allclose(res.states, X, atol=1e-6)
