"""Time-varying problems (docs/design.md §6): per-stage disturbance ω_i and a turning camera, against the oracle,
the NumPy twins and the static case."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig, SolveStatus
from fovmpc.constraints import moving_fov_rows, recentring_gradient
from fovmpc.model import POS
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref
from tests.solver._problems import moving_case, random_state

pytest.importorskip("cvxpy")
from fovmpc.solver.oracle import solve_barrier_cvxpy  # noqa: E402


def _oracle_check(cfg: MPCConfig, mpc: BarrierMPC, x0: np.ndarray, w: np.ndarray, th: np.ndarray) -> float:
    """Solve with both; they must agree on feasibility, and to 1e-6 when feasible. Returns the error."""
    res = mpc.solve(x0, w, heading=th)
    U, X, status = solve_barrier_cvxpy(cfg, x0, w, heading=th)
    if res.status is SolveStatus.INFEASIBLE:  # phase I proved it, on the per-stage rows and ω_i
        assert status != "optimal", status  # Clarabel: "infeasible", or a solver error at the tight settings
        return 0.0
    assert res.status is SolveStatus.SOLVED, res.status
    assert status == "optimal", status
    np.testing.assert_allclose(res.inputs, U, atol=1e-6, rtol=0)
    np.testing.assert_allclose(res.states, X, atol=1e-6, rtol=0)
    G, b = moving_fov_rows(cfg.fov, cfg.reference, th)
    assert (b - np.einsum("ijk,ik->ij", G, res.states[:, POS])).min() > 0.0  # inside the turned view
    return float(max(np.abs(res.inputs - U).max(), np.abs(res.states - X).max()))


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
@pytest.mark.parametrize("edge", [None, 0.05, 0.02])
def test_turning_accelerating_problems_agree_with_clarabel(barrier: str, edge: float | None) -> None:
    """Heading sweeping up to 2 rad/s, reference accelerations up to 3 m/s² (ω_i = −B_d a_ref,i)."""
    cfg = MPCConfig(barrier=barrier)
    rng = np.random.default_rng(1300 + (barrier == "paper") + (0 if edge is None else int(edge * 1000)))
    mpc = BarrierMPC(cfg)
    solved = 0
    for _ in range(6):
        x0, w, th = moving_case(cfg, rng, near_edge=edge)
        _oracle_check(cfg, mpc, x0, w, th)
        solved += mpc.solve(x0, w, heading=th).success
    assert solved >= 4  # the cases are mostly feasible: the agreement is not vacuous


@settings(max_examples=8, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    rate=st.floats(0.0, 2.0),
    acc=st.floats(0.0, 3.0),
    barrier=st.sampled_from(["recentred", "paper"]),
)
def test_hypothesis_time_varying_agrees_with_clarabel(seed: int, rate: float, acc: float, barrier: str) -> None:
    cfg = MPCConfig(barrier=barrier, horizon=6)
    x0, w, th = moving_case(cfg, np.random.default_rng(seed), rate_max=rate, acc_max=acc)
    _oracle_check(cfg, BarrierMPC(cfg), x0, w, th)


def test_recentring_term_turns_with_the_heading(rng) -> None:
    """``_lin`` at stage i is −∇φ_x at stage i's reference on its rotated faces: −μ_x G_iᵀ(1/b)."""
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    _, _, th = moving_case(cfg, rng)
    mpc.solve(np.zeros(9), heading=th)
    G, b = moving_fov_rows(cfg.fov, cfg.reference, th)
    np.testing.assert_allclose(mpc._lin[:, 3:], -cfg.mu_x * np.einsum("ijk,ij->ik", G, 1.0 / b), atol=1e-12)
    _, g_u = recentring_gradient(mpc.f_x, mpc.b_x, mpc.f_u, mpc.b_u, cfg.mu_x, cfg.mu_u)
    np.testing.assert_array_equal(mpc._lin[:, :3], np.tile(-g_u, (cfg.horizon, 1)))
    np.testing.assert_allclose(mpc._G, G, atol=1e-15)
    mpc.solve(np.zeros(9))  # heading None restores the fixed rows exactly
    np.testing.assert_array_equal(mpc._G, np.repeat(mpc.f_x[None, :, POS], cfg.horizon, axis=0))
    np.testing.assert_array_equal(mpc._lin, mpc._lin0)


@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 40))
def test_set_heading_twin(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    a, g0 = rng.normal(size=(6, 3)), rng.normal(size=3)
    th = rng.uniform(-10.0, 10.0, n)
    outs = []
    for k in (kn, ref):
        G, lin = np.zeros((n, 6, 3)), np.zeros((n, 6))
        assert k.set_heading(a, g0, th, G, lin)
        outs.append((G, lin))
    np.testing.assert_allclose(outs[0][0], outs[1][0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(outs[0][1], outs[1][1], rtol=1e-12, atol=1e-12)
    assert np.all(outs[0][1][:, :3] == 0.0)  # only the position part is written
    bad = th.copy()
    bad[-1] = np.nan
    for k in (kn, ref):
        G = np.zeros((n, 6, 3))
        assert not k.set_heading(a, g0, bad, G, np.zeros((n, 6)))
        assert not G.any()


@pytest.mark.parametrize("line_search", ["feasible", "paper"])
def test_time_varying_solve_and_control_twin(line_search: str, rng) -> None:
    """The numba kernels and their NumPy twins on per-stage data: one solve and a short closed loop."""
    cfg = MPCConfig(line_search=line_search)
    nb, npy = BarrierMPC(cfg), BarrierMPC(cfg, backend="numpy")
    for j in range(6):
        x0, w, th = moving_case(cfg, rng, near_edge=0.05 if j % 2 else None)
        a, b = nb.solve(x0, w, heading=th), npy.solve(x0, w, heading=th)
        assert a.status == b.status and a.iterations == b.iterations
        np.testing.assert_allclose(a.inputs, b.inputs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.states, b.states, rtol=1e-12, atol=1e-12)
        ca, cb = nb.control(x0, w, heading=th), npy.control(x0, w, heading=th)
        assert ca.reason == cb.reason
        np.testing.assert_allclose(ca.u, cb.u, rtol=1e-12, atol=1e-12)


def test_held_w_is_its_per_stage_repetition_and_zero_heading_is_none(rng) -> None:
    """A (9,) w gives exactly the answers of its (N, 9) repetition, and heading all-zero those of None,
    for solve and for a closed loop (warm start and restart logic included)."""
    for barrier in ("recentred", "paper"):
        cfg = MPCConfig(barrier=barrier)
        runs = [BarrierMPC(cfg) for _ in range(3)]
        zero = np.zeros(cfg.horizon)
        for j in range(12):
            x0 = random_state(cfg, rng, near_edge=0.03 if j % 3 == 0 else None)
            w = np.zeros(9)
            w[[1, 4, 7]] = rng.uniform(-0.05, 0.05, 3)
            rows = np.tile(w, (cfg.horizon, 1))
            s = [runs[0].solve(x0, w), runs[1].solve(x0, rows), runs[2].solve(x0, w, heading=zero)]
            c = [runs[0].control(x0, w), runs[1].control(x0, rows), runs[2].control(x0, w, heading=zero)]
            for k in (1, 2):
                assert s[k].status == s[0].status and s[k].iterations == s[0].iterations
                np.testing.assert_array_equal(s[k].inputs, s[0].inputs)
                np.testing.assert_array_equal(s[k].states, s[0].states)
                assert c[k].reason == c[0].reason
                np.testing.assert_array_equal(c[k].u, c[0].u)
                np.testing.assert_array_equal(c[k].solve.inputs, c[0].solve.inputs)


def test_closed_loop_with_a_turning_accelerating_camera_stays_inside() -> None:
    """The warm start shifts with the moving data: a robot turning at 1.5 rad/s and accelerating at
    2 m/s² (its reference enters as ω_i), the linear model flown in its error state; every step
    solves from the shifted guess (no phase I after the first) and every predicted state is inside the
    view turned to its own stage's heading."""
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    n, dt = cfg.horizon, cfg.dt
    B = mpc.model.B
    rate = 1.5
    x = np.zeros(9)
    phase1 = 0
    for k in range(40):
        t = dt * (k + np.arange(1, n + 1))
        th = rate * t
        a_ref = 2.0 * np.stack([np.cos(th), np.sin(th), np.zeros(n)], axis=1)  # accelerating along its heading
        w = -a_ref @ B.T
        r = mpc.control(x, w, heading=th)
        assert not r.fallback, r.reason
        phase1 += r.solve.phase1
        G, b = moving_fov_rows(cfg.fov, cfg.reference, th)
        assert (b - np.einsum("ijk,ik->ij", G, r.solve.states[:, POS])).min() > 0.0
        x = mpc.model.step(x, r.u, w[0])
    assert phase1 == 0


def test_bad_w_and_heading_are_one_line_errors() -> None:
    mpc = BarrierMPC()
    n = mpc.N
    x0 = np.zeros(9)
    with pytest.raises(ValueError, match=r"w must have shape \(9,\) or \(10, 9\), got shape \(10, 8\)"):
        mpc.solve(x0, np.zeros((n, 8)))
    with pytest.raises(ValueError, match=r"w must have shape .* got shape \(11, 9\)"):
        mpc.control(x0, np.zeros((n + 1, 9)))
    w = np.zeros((n, 9))
    w[4, 2] = np.inf
    for call in (mpc.solve, mpc.control):
        with pytest.raises(ValueError, match="w must be finite"):
            call(x0, w)
    with pytest.raises(ValueError, match=r"heading must have shape \(10,\), got shape \(9,\)"):
        mpc.solve(x0, heading=np.zeros(n - 1))
    with pytest.raises(ValueError, match=r"heading must have shape \(10,\), got shape \(\)"):
        mpc.control(x0, heading=0.3)
    with pytest.raises(ValueError, match="heading must be finite"):
        mpc.control(x0, heading=np.r_[np.zeros(n - 1), np.nan])
    with pytest.raises(ValueError, match="heading must be an array of angles"):
        mpc.solve(x0, heading=["north"] * n)
    # a rejected heading leaves the controller usable with the fixed view
    assert mpc.solve(x0).success


def test_phase_one_on_turning_rows_and_per_stage_w() -> None:
    """Starts 1 % from a face, moving out fast, with the camera turning: the tracked guesses leave the
    view, so phase I (its LP built on the per-stage rows and ω_i) supplies the start or proves that none
    exists; both outcomes agree with Clarabel (the paper's weights, on which the start was calibrated)."""
    cfg = MPCConfig(Q=np.tile([1.0, 1.0, 0.1], 3))
    mpc = BarrierMPC(cfg)
    rng = np.random.default_rng(5)
    seen = {SolveStatus.SOLVED: 0, SolveStatus.INFEASIBLE: 0}
    for _ in range(200):
        x0, w, th = moving_case(cfg, rng, near_edge=0.01)
        x0[[1, 4]] *= 3.0
        res = mpc.solve(x0, w, heading=th)
        if not res.phase1 or seen.get(res.status, 2) >= 2:
            continue
        seen[res.status] += 1
        _oracle_check(cfg, mpc, x0, w, th)
        if min(seen.values()) >= 2:
            break
    assert seen == {SolveStatus.SOLVED: 2, SolveStatus.INFEASIBLE: 2}
