"""Unconstrained limit: with μ tiny and the constraints far away, the barrier MPC is finite-horizon LQR."""

import numpy as np
import pytest

from fovmpc import BarrierMPC, FieldOfView, MPCConfig, SolveStatus


def lqr_plan(A, B, Q, R, x0, n):
    """Finite-horizon LQR for Σ x_{i+1}'Q x_{i+1} + u_i'R u_i by the backward Riccati recursion."""
    P = Q.copy()
    gains = []
    for _ in range(n):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        gains.append(K)
        P = Q + A.T @ P @ (A - B @ K)
    gains.reverse()
    x, us, xs = x0, [], []
    for K in gains:
        u = -K @ x
        x = A @ x + B @ u
        us.append(u)
        xs.append(x)
    return np.array(us), np.array(xs)


@pytest.mark.parametrize("horizon", [1, 5, 10, 30])
def test_matches_lqr(horizon, rng):
    cfg = MPCConfig(
        horizon=horizon,
        mu_x=1e-10,
        mu_u=1e-10,
        fov=FieldOfView(tan_half_x=5.0, tan_half_y=5.0, z_min=1.0, z_max=1e4),
        u_min=(-1e4, -1e4, -1e4),
        u_max=(1e4, 1e4, 1e4),
        Q=np.diag(rng.uniform(0.5, 2.0, 9)),
        R=np.diag(rng.uniform(0.5, 2.0, 3)),
        tol=1e-10,
    )
    mpc = BarrierMPC(cfg)
    for _ in range(3):
        x0 = rng.normal(0, 1, 9)
        res = mpc.solve(x0)
        assert res.status == SolveStatus.SOLVED
        us, xs = lqr_plan(mpc.model.A, mpc.model.B, cfg.Q, cfg.R, x0, horizon)
        np.testing.assert_allclose(res.inputs, us, atol=1e-7)
        np.testing.assert_allclose(res.states, xs, atol=1e-7)
