"""Per-stage input targets (``control(…, u_ref=(N, 3))``, docs/design.md §6): the kernel and its twin, the
oracle, the closed loop's twins, and the problem without a target unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig, SolveStatus
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref
from fovmpc.solver.mpc import UREF_MARGIN
from tests.solver._problems import moving_case, random_state


def _targets(cfg: MPCConfig, rng: np.random.Generator, margin: float = UREF_MARGIN) -> np.ndarray:
    """Per-stage targets (N, 3) uniform inside the input box shrunk by ``margin`` of its width."""
    width = cfg.u_max - cfg.u_min
    lo, hi = cfg.u_min + margin * width, cfg.u_max - margin * width
    return rng.uniform(lo, hi, (cfg.horizon, 3))


@pytest.mark.parametrize("recentred", [True, False])
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_set_input_target_kernel_and_twin_agree(recentred: bool, seed: int) -> None:
    cfg = MPCConfig()
    rng = np.random.default_rng(seed)
    uref = _targets(cfg, rng, margin=1e-3)
    R2 = np.diag(rng.uniform(0.1, 4.0, 3))
    R2[0, 1] = R2[1, 0] = 0.05 * rng.uniform(-1, 1)  # dense weights too
    ubox = np.vstack([cfg.u_min, cfg.u_max])
    a, b = rng.normal(size=(cfg.horizon, 6)), None
    b = a.copy()
    assert kn.set_input_target(uref, R2, ubox, 0.6, recentred, a)
    assert ref.set_input_target(uref, R2, ubox, 0.6, recentred, b)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # what it is: −(2R r + ∇φ_u(r)), the position columns untouched
    grad = ubox[1] - uref, uref - ubox[0]
    want = -(uref @ R2.T + (0.6 * (1.0 / grad[0] - 1.0 / grad[1]) if recentred else 0.0))
    np.testing.assert_allclose(a[:, :3], want, rtol=1e-13, atol=1e-13)
    bad = uref.copy()
    bad[3, 1] = np.nan
    before = a.copy()
    assert not kn.set_input_target(bad, R2, ubox, 0.6, recentred, a)
    assert not ref.set_input_target(bad, R2, ubox, 0.6, recentred, b)
    np.testing.assert_array_equal(a, before)


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
def test_without_a_target_the_problem_is_unchanged(barrier: str) -> None:
    """No ``u_ref``: the construction's linear term (bit for bit), after a target too; ``u_ref = 0`` per stage
    is the recentred barrier's own centre (the reference, ``u = 0``) bit for bit."""
    cfg = MPCConfig(barrier=barrier)
    rng = np.random.default_rng(1300 + (barrier == "paper"))
    fresh, mpc = BarrierMPC(cfg), BarrierMPC(cfg)
    lin0 = fresh.problem.data.copy()
    x0 = random_state(cfg, rng)
    a = fresh.solve(x0)
    mpc.solve(x0, u_ref=_targets(cfg, rng))
    b = mpc.solve(x0)  # the target cleared
    np.testing.assert_array_equal(mpc.problem.data, lin0)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.states, b.states)
    c = mpc.solve(x0, u_ref=np.zeros((cfg.horizon, 3)))
    np.testing.assert_array_equal(mpc.layout.data.view(mpc.problem.data, "lin"),
                                  mpc.layout.data.view(lin0, "lin"))
    np.testing.assert_array_equal(a.inputs, c.inputs)
    np.testing.assert_array_equal(a.states, c.states)


def test_a_held_target_equals_the_same_target_per_stage() -> None:
    cfg = MPCConfig()
    rng = np.random.default_rng(1310)
    mpc = BarrierMPC(cfg)
    x0 = random_state(cfg, rng)
    r = rng.uniform(-1.0, 1.0, 3)
    a = mpc.solve(x0, u_ref=r)
    b = mpc.solve(x0, u_ref=np.tile(r, (cfg.horizon, 1)))
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.states, b.states)


def test_targets_are_clipped_validated_and_stored_in_the_data_group() -> None:
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    r = np.zeros((cfg.horizon, 3))
    r[:, 0] = 100.0
    r[4, 2] = -100.0
    res = mpc.control(np.zeros(9), u_ref=r)
    assert res.solve.status is SolveStatus.SOLVED
    stored = mpc.layout.data.view(mpc.problem.data, "uref")
    width = cfg.u_max - cfg.u_min
    np.testing.assert_allclose(stored[:, 0], cfg.u_max[0] - UREF_MARGIN * width[0])
    assert stored[4, 2] == pytest.approx(cfg.u_min[2] + UREF_MARGIN * width[2])
    for bad, match in (([[0.0, 0.0, 0.0]] * (cfg.horizon - 1), "shape"), ("fast", "u_ref"),
                       (np.full((cfg.horizon, 3), np.nan), "finite")):
        with pytest.raises(ValueError, match=match):
            mpc.control(np.zeros(9), u_ref=bad)
    mpc.control(np.zeros(9))
    np.testing.assert_array_equal(stored, 0.0)  # cleared


@pytest.mark.parametrize("line_search", ["feasible", "paper"])
def test_per_stage_targets_numba_and_numpy_twins_agree(line_search: str) -> None:
    cfg = MPCConfig(line_search=line_search)
    rng = np.random.default_rng(1320 + (line_search == "paper"))
    nb, npy = BarrierMPC(cfg), BarrierMPC(cfg, backend="numpy")
    for j in range(5):
        x0, w, th = moving_case(cfg, rng, near_edge=0.05 if j % 2 else None)
        r = _targets(cfg, rng) * 0.5
        a, b = nb.solve(x0, w, heading=th, u_ref=r), npy.solve(x0, w, heading=th, u_ref=r)
        assert a.status == b.status and a.iterations == b.iterations
        np.testing.assert_allclose(a.inputs, b.inputs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.states, b.states, rtol=1e-12, atol=1e-12)
        ca, cb = nb.control(x0, w, heading=th, u_ref=r), npy.control(x0, w, heading=th, u_ref=r)
        assert ca.reason == cb.reason
        np.testing.assert_allclose(ca.u, cb.u, rtol=1e-12, atol=1e-12)


def test_a_target_equal_to_the_reference_acceleration_follows_it() -> None:
    """A reference that accelerates (``ω_i = −B_d a_i``), the target ``u_ref,i = a_i``: from the reference the
    plan is the reference itself (error 0 at every stage); without the target it trails (the input costs)."""
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    a = np.zeros((cfg.horizon, 3))
    a[:, 0] = np.linspace(0.5, 2.0, cfg.horizon)
    a[:, 1] = -1.0
    w = -a @ mpc.model.B.T
    res = mpc.solve(np.zeros(9), w, u_ref=a)
    assert res.status is SolveStatus.SOLVED
    np.testing.assert_allclose(res.inputs, a, atol=1e-9)
    np.testing.assert_allclose(res.states, 0.0, atol=1e-9)
    plain = mpc.solve(np.zeros(9), w)
    assert np.abs(plain.states[:, 0]).max() > 0.05


pytest.importorskip("cvxpy")
from fovmpc.solver.oracle import solve_barrier_cvxpy  # noqa: E402


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), moving=st.booleans())
def test_per_stage_targets_agree_with_clarabel(barrier: str, seed: int, moving: bool) -> None:
    """Random per-stage targets inside the (shrunk) input box, on fixed and turning, accelerating problems."""
    cfg = MPCConfig(barrier=barrier)
    rng = np.random.default_rng(seed)
    mpc = BarrierMPC(cfg)
    if moving:
        x0, w, th = moving_case(cfg, rng)
    else:
        x0, w, th = random_state(cfg, rng), None, None
        x0[[0, 3, 6]] *= 0.5
    r = _targets(cfg, rng)
    res = mpc.solve(x0, w, heading=th, u_ref=r)
    U, X, status = solve_barrier_cvxpy(cfg, x0, w, heading=th, u_ref=r)
    if res.status is SolveStatus.INFEASIBLE:
        assert status != "optimal", status
        return
    assert res.status is SolveStatus.SOLVED, res.status
    assert status == "optimal", status
    np.testing.assert_allclose(res.inputs, U, atol=1e-6, rtol=0)
    np.testing.assert_allclose(res.states, X, atol=1e-6, rtol=0)
