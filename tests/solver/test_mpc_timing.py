"""Time, not calls: the warm start and the restart fallback advance by the time elapsed between calls;
identical to the paper's one stage per call when calls come every dT. Also the per-call tightening."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, FallbackReason, MPCConfig, SolveStatus, discrete_model
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref
from tests.solver._problems import random_state


def _stored(rng: np.random.Generator, n: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return rng.normal(size=(n, 3)), rng.normal(size=(n, 9)), rng.normal(size=9)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(s=st.one_of(st.sampled_from([0.0, 0.1, 1.0, 2.0, 9.0, 10.0, 12.5]), st.floats(0.0, 15.0)))
def test_shift_guess_kernel_matches_its_twin(s: float) -> None:
    SU, SX, SX0 = _stored(np.random.default_rng(7))
    a = [np.zeros((10, 3)), np.zeros((10, 9)), np.zeros(9)]
    b = [np.zeros((10, 3)), np.zeros((10, 9)), np.zeros(9)]
    kn.shift_guess(s, SU, SX, SX0, *a)
    ref.shift_guess(s, SU, SX, SX0, *b)
    for p, q in zip(a, b):
        np.testing.assert_allclose(p, q, rtol=1e-12, atol=1e-12)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(s=st.one_of(st.sampled_from([0.0, 0.5, 1.0, 9.0, 12.5]), st.floats(0.0, 15.0)))
def test_shift_gains_kernel_matches_its_twin_and_shifts_by_a_stage(s: float) -> None:
    SK = np.random.default_rng(10).normal(size=(10, 3, 9))
    a, b = np.zeros_like(SK), np.zeros_like(SK)
    kn.shift_gains(s, SK, a)
    ref.shift_gains(s, SK, b)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    kn.shift_gains(1.0, SK, a)
    np.testing.assert_array_equal(a, np.concatenate([SK[1:], SK[-1:]]))


def test_shift_by_one_stage_is_the_papers_shift_exactly() -> None:
    SU, SX, SX0 = _stored(np.random.default_rng(8))
    GU, GX, GX0 = np.zeros((10, 3)), np.zeros((10, 9)), np.zeros(9)
    kn.shift_guess(1.0, SU, SX, SX0, GU, GX, GX0)
    np.testing.assert_array_equal(GU, np.vstack([SU[1:], SU[-1:]]))
    np.testing.assert_array_equal(GX, np.vstack([SX[1:], SX[-1:]]))
    np.testing.assert_array_equal(GX0, SX[0])


def test_fractional_shift_interpolates_between_stages() -> None:
    SU, SX, SX0 = _stored(np.random.default_rng(9))
    GU, GX, GX0 = np.zeros((10, 3)), np.zeros((10, 9)), np.zeros(9)
    kn.shift_guess(0.25, SU, SX, SX0, GU, GX, GX0)
    np.testing.assert_allclose(GU[:-1], 0.75 * SU[:-1] + 0.25 * SU[1:], rtol=1e-14)
    np.testing.assert_array_equal(GU[-1], SU[-1])  # beyond the horizon: hold the last stage
    np.testing.assert_allclose(GX0, 0.75 * SX0 + 0.25 * SX[0], rtol=1e-14)
    np.testing.assert_allclose(GX[:-1], 0.75 * SX[:-1] + 0.25 * SX[1:], rtol=1e-14)
    np.testing.assert_array_equal(GX[-1], SX[-1])
    kn.shift_guess(0.0, SU, SX, SX0, GU, GX, GX0)
    np.testing.assert_array_equal(GU, SU)
    np.testing.assert_array_equal(GX, SX)


@pytest.mark.parametrize("line_search", ["feasible", "paper"])
def test_calls_every_dt_reproduce_the_per_call_shift(line_search: str, rng: np.random.Generator) -> None:
    cfg = MPCConfig(line_search=line_search)
    a, b, c = BarrierMPC(cfg), BarrierMPC(cfg), BarrierMPC(MPCConfig(line_search=line_search, shift="stage"))
    x = random_state(cfg, rng)
    for _ in range(15):
        ra, rb, rc = a.control(x), b.control(x, elapsed=cfg.dt), c.control(x, elapsed=0.01)
        np.testing.assert_array_equal(ra.solve.inputs, rb.solve.inputs)
        np.testing.assert_array_equal(ra.solve.inputs, rc.solve.inputs)  # "stage" ignores elapsed
        x = a.model.step(x, ra.u) + rng.uniform(-0.05, 0.05, 9)


def test_the_warm_start_is_the_stored_plan_shifted_by_elapsed_time() -> None:
    mpc = BarrierMPC()
    x0 = np.r_[1.0, 0.3, 0, 0.5, -0.2, 0, 0.2, 0, 0]
    first = mpc.control(x0).solve
    g = [np.zeros((10, 3)), np.zeros((10, 9)), np.zeros(9)]
    ref.shift_guess(0.1, first.inputs, first.states, x0, *g)
    x1 = discrete_model(0.01).step(x0, first.inputs[0])
    mpc.control(x1, elapsed=0.01)
    np.testing.assert_allclose(mpc._GU, g[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(mpc._GX, g[1], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_100hz_fallback_replays_the_plan_at_its_own_pace(backend: str) -> None:
    """A 100 Hz loop whose solver is made to fail for 0.3 s (the state it is given is infeasible): the
    input at time t after the last good plan is that plan's input for t, u_⌊t/dT⌋ — not one stage per call."""
    cfg = MPCConfig(recovery="plan")
    mpc = BarrierMPC(cfg, backend=backend)
    plant = discrete_model(0.01)
    x = np.r_[2.0, 0.5, 0.0, -1.0, 0.2, 0.0, 0.5, -0.3, 0.0]
    plan = None
    for _ in range(20):  # settle into the warm-started loop
        res = mpc.control(x, elapsed=0.01)
        assert not res.fallback
        plan = res.solve.inputs.copy()
        x = plant.step(x, res.u)
    bad = x.copy()
    bad[0] = 50.0  # far outside the field of view: no strictly feasible trajectory
    applied = []
    for j in range(30):
        res = mpc.control(bad, elapsed=0.01)
        assert res.fallback and res.reason is FallbackReason.SOLVER_FAILED
        assert res.solve.status is SolveStatus.INFEASIBLE and res.plan_age == j + 1
        applied.append(res.u)
        x = plant.step(x, res.u)
    t = 0.01 * np.arange(1, 31)
    stage = np.floor(t / cfg.dt + 1e-9).astype(int)
    np.testing.assert_array_equal(np.array(applied), plan[stage])
    assert stage[-1] == 3  # 0.3 s into a 1 s plan (one stage per call would have run off its end)
    res = mpc.control(x, elapsed=0.01)  # the real state again: a fresh plan
    assert not res.fallback and res.solve.status is SolveStatus.SOLVED


def test_bad_elapsed_and_tighten_are_rejected() -> None:
    mpc = BarrierMPC()
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="elapsed must be a finite time ≥ 0 s"):
            mpc.control(np.zeros(9), elapsed=bad)
    with pytest.raises(ValueError, match=r"tighten must have shape \(6,\) or \(10, 6\)"):
        mpc.control(np.zeros(9), tighten=np.zeros(5))
    with pytest.raises(ValueError, match="tighten must be finite and ≥ 0"):
        mpc.control(np.zeros(9), tighten=-np.ones(6))


def test_tightening_holds_until_given_again_or_cleared() -> None:
    mpc = BarrierMPC()
    t = np.full(6, 0.2)
    res = mpc.control(np.zeros(9), tighten=t)
    np.testing.assert_allclose(mpc.tightening, np.tile(t, (10, 1)), rtol=1e-14)
    assert (mpc.b_x - t - res.solve.states @ mpc.f_x.T).min() > 0.0
    mpc.control(np.zeros(9))
    np.testing.assert_array_equal(mpc.tightening, 0.0)
    per_stage = np.linspace(0.0, 0.5, 10)[:, None] * np.ones(6)
    res = mpc.control(np.zeros(9), tighten=per_stage)
    assert res.solve.status is SolveStatus.SOLVED
    np.testing.assert_allclose(mpc.tightening, per_stage)
