"""The recentred barrier (Wills & Heath 2004): the reference is the unconstrained optimum, the oracle
agrees with the same linear term, and near a face it is the paper's barrier plus a bounded term."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc import BarrierMPC, MPCConfig, SolveStatus
from fovmpc.constraints import fov_constraints, input_constraints, recentring_gradient
from fovmpc.model import POS
from tests.solver._problems import random_state


def test_reference_is_the_optimum_only_when_recentred() -> None:
    x0 = np.zeros(9)
    rec = BarrierMPC(MPCConfig(barrier="recentred")).solve(x0)
    assert rec.status is SolveStatus.SOLVED
    np.testing.assert_allclose(rec.inputs, 0.0, atol=1e-9)
    np.testing.assert_allclose(rec.states, 0.0, atol=1e-9)
    pap = BarrierMPC(MPCConfig(barrier="paper")).solve(x0)
    # the paper's barrier pulls toward its analytic centre: up (the pyramid is wider there)
    assert pap.status is SolveStatus.SOLVED and pap.states[-1, 6] > 0.05


def test_linear_term_is_minus_the_barrier_gradient_at_the_reference() -> None:
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    f_x, b_x = fov_constraints(cfg.fov, cfg.reference)
    f_u, b_u = input_constraints(cfg.u_min, cfg.u_max)
    g_x, g_u = recentring_gradient(f_x, b_x, f_u, b_u, cfg.mu_x, cfg.mu_u)
    # against a central difference of φ_x + φ_u at 0
    h = 1e-6
    phi_x = lambda x: -cfg.mu_x * np.log(b_x - f_x @ x).sum()  # noqa: E731
    phi_u = lambda u: -cfg.mu_u * np.log(b_u - f_u @ u).sum()  # noqa: E731
    num_x = np.array([(phi_x(h * e) - phi_x(-h * e)) / (2 * h) for e in np.eye(9)])
    num_u = np.array([(phi_u(h * e) - phi_u(-h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(g_x, num_x, atol=1e-6)
    np.testing.assert_allclose(g_u, num_u, atol=1e-6)
    np.testing.assert_array_equal(mpc._lin[:, 3:], np.tile(-g_x[POS], (cfg.horizon, 1)))
    np.testing.assert_array_equal(mpc._lin[:, :3], np.tile(-g_u, (cfg.horizon, 1)))
    assert not BarrierMPC(MPCConfig(barrier="paper"))._lin.any()


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
def test_numpy_twin_agrees_in_closed_loop(barrier: str, rng: np.random.Generator) -> None:
    cfg = MPCConfig(barrier=barrier)
    a, b = BarrierMPC(cfg), BarrierMPC(cfg, backend="numpy")
    x = random_state(cfg, rng, near_edge=0.03)
    for _ in range(8):
        ra, rb = a.control(x), b.control(x)
        assert ra.solve.iterations == rb.solve.iterations
        np.testing.assert_allclose(ra.solve.inputs, rb.solve.inputs, rtol=1e-12, atol=1e-12)
        x = a.model.step(x, ra.u) + rng.uniform(-0.02, 0.02, 9)


def test_bad_barrier_is_rejected() -> None:
    with pytest.raises(ValueError, match="MPCConfig.barrier must be 'recentred' or 'paper', got 'centred'"):
        MPCConfig(barrier="centred")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="recentring needs the reference strictly inside"):
        recentring_gradient(np.eye(3), np.array([1.0, 0.0, 1.0]), np.eye(3), np.ones(3), 1.0, 1.0)


def test_input_target_makes_the_reference_the_optimum_under_a_steady_disturbance() -> None:
    """With ``w = B_d d`` and ``u_ref = −d`` the plan holds the reference exactly (offset-free); without
    the target the optimum leaves the reference downwind; ``u_ref=None`` restores the plain cost."""
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    d = np.array([0.8, -0.4, -0.9])
    w = mpc.model.B @ d
    x0 = np.zeros(9)
    res = mpc.control(x0, w, u_ref=-d).solve
    assert res.status is SolveStatus.SOLVED
    np.testing.assert_allclose(res.inputs, np.tile(-d, (cfg.horizon, 1)), atol=1e-9)
    np.testing.assert_allclose(res.states, 0.0, atol=1e-9)
    mpc.reset()
    plain = mpc.control(x0, w).solve
    assert plain.status is SolveStatus.SOLVED
    # R on u itself: the plan lets the disturbance push it (along +x for d_x > 0)
    assert plain.states[-1, 0] > 0.05
    np.testing.assert_array_equal(mpc._lin, BarrierMPC(cfg)._lin)


def test_input_target_is_clipped_and_validated() -> None:
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    res = mpc.control(np.zeros(9), u_ref=[100.0, -100.0, 0.0])
    assert res.solve.status is SolveStatus.SOLVED
    assert np.all(res.u <= cfg.u_max) and np.all(res.u >= cfg.u_min)
    with pytest.raises(ValueError, match="u_ref"):
        mpc.control(np.zeros(9), u_ref=[np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="u_ref"):
        mpc.control(np.zeros(9), u_ref=[0.0, 0.0])
