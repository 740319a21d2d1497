"""LanesMPC (Algorithm 1 on lanes) equals K separate BarrierMPC.control calls; its NumPy twin agrees."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.runs.batched import run_model_batch
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref
from fovmpc.solver.batch import BatchedMPC
from fovmpc.solver.lanes import LanesMPC, LaneWorkspace, lanes_supported
from fovmpc.solver.lanes_riccati import LANES
from tests.solver._problems import random_state

BENCH = MPCConfig.paper(barrier="recentred", warm_start="sensitivity", phase1_warm=True)  # fovmpc bench's


def _pushed(cfg, rng, x, t, k):
    """Every 25 steps (shifted per problem) a push: the state put near an x/y face, moving outward."""
    if (t + 7 * k) % 25 != 0:
        return x
    y = random_state(cfg, rng, near_edge=rng.uniform(0.002, 0.05))
    y[1] = np.sign(y[0] + cfg.reference[0] + 1e-9) * rng.uniform(0.5, 2.0)  # outward: constraints active
    return y


def _assert_same(lm, r, k):
    np.testing.assert_allclose(lm.u[k], r.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lm.planned[k], r.solve.inputs[0], rtol=0, atol=1e-12)
    assert (int(r.solve.status), r.solve.iterations, r.solve.backtracks, int(r.reason), r.plan_age) == (
        lm.status[k], lm.iterations[k], lm.backtracks[k], lm.reason[k], lm.plan_age[k])


@pytest.mark.parametrize("lanes", [3, LANES])  # LANES: the generated Riccati stage (lanes_riccati)
@pytest.mark.parametrize("cfg", [
    BENCH,
    MPCConfig(horizon=8, warm_start="sensitivity"),
    MPCConfig(horizon=8),  # the library default's weights, the LQR warm start
])
def test_closed_loop_equals_separate_controllers(cfg, lanes, rng):
    """A closed loop of 150 steps with pushes toward the faces: inputs, plans, statuses, iterations,
    backtracks, fallback reasons and plan ages of every problem as K separate controllers'; K = 7 on 3 lanes
    (the last block half full), so lanes finish at different iterations and are refilled; and on LANES lanes
    (one block, most lanes idle)."""
    K = 7
    lm = LanesMPC(cfg, K, lanes=lanes)
    assert lm.unsupported is None
    singles = [BarrierMPC(cfg) for _ in range(K)]
    dyn = lm.layout.data.view(lm.problem.data, "dyn")
    X = np.stack([random_state(cfg, rng) for _ in range(K)])
    seen_status, seen_reason, seen_iters, phase1 = set(), set(), set(), 0
    for t in range(150):
        X = np.stack([_pushed(cfg, rng, X[k], t, k) for k in range(K)])
        W = np.zeros((K, 9))
        W[:, [1, 4, 7]] = rng.uniform(-0.1, 0.1, (K, 3))
        U = lm.control(X, W).copy()
        for k in range(K):
            r = singles[k].control(X[k], W[k])
            _assert_same(lm, r, k)
            seen_status.add(int(r.solve.status))
            seen_reason.add(int(r.reason))
            seen_iters.add(r.solve.iterations)
            phase1 += int(r.solve.phase1)
        Xn = np.empty_like(X)
        for k in range(K):
            ref.simulate(X[k], W[k][None, :], U[k][None, :], dyn, Xn[k : k + 1])
        X = Xn
    assert len(seen_iters) >= 3  # lanes diverge: different iteration counts in one block
    assert len(seen_status) >= 1 and kn.S_SOLVED in seen_status


def test_phase1_and_fallbacks_equal_separate_controllers(rng):
    """States leaving the field of view (phase I in the kernel, the recovery plan, the restart mechanism)
    next to easy ones, a problem sitting a step out now and then (test_batch's pattern), both warm starts."""
    for cfg in (BENCH, MPCConfig(horizon=8, warm_start="lqr", phase1_warm=True),
                MPCConfig(horizon=8, phase1="highs")):  # phase I handed back to Python (BatchedMPC.finish)
        K = 5
        lm = LanesMPC(cfg, K, lanes=2 if cfg.phase1 == "highs" else LANES)
        singles = [BarrierMPC(cfg) for _ in range(K)]
        reasons = set()
        for t in range(14):
            X0 = np.stack([random_state(cfg, rng) for _ in range(K)])
            X0[0] = random_state(cfg, rng, near_edge=0.004)
            X0[0, 1] = 2.0
            X0[3, 4] = -2.5 if t % 2 else 0.0
            active = np.ones(K, dtype=bool)
            active[t % K] = t % 3 != 0
            lm.control(X0, active=active)
            for k in np.flatnonzero(active):
                r = singles[k].control(X0[k])
                _assert_same(lm, r, k)
                reasons.add(int(r.reason))
        assert len(reasons) >= 2
        g = lm.member(0).warm_guess
        assert g is not None and np.array_equal(g.inputs, singles[0].warm_guess.inputs)


def test_numpy_twin_matches_numba(rng):
    cfg = BENCH
    a, b = LanesMPC(cfg, 5, lanes=LANES), LanesMPC(cfg, 5, backend="numpy", lanes=2)
    for t in range(8):
        X0 = np.stack([random_state(cfg, rng) for _ in range(5)])
        if t % 3 == 0:
            X0[1, 1] = 2.0  # phase I
        np.testing.assert_allclose(a.control(X0), b.control(X0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.planned, b.planned, rtol=0, atol=1e-12)
        for attr in ("status", "iterations", "backtracks", "reason"):
            assert np.array_equal(getattr(a, attr), getattr(b, attr)), attr


def test_lanes_match_batched_on_the_same_problems_whatever_the_lane_count(rng):
    """1, 4, 16 and LANES lanes (more lanes than problems) give the batch's results."""
    cfg = BENCH
    K = 6
    ref_b = BatchedMPC(cfg, K)
    lms = [LanesMPC(cfg, K, lanes=L) for L in (1, 4, 16, LANES)]
    for _ in range(10):
        X0 = np.stack([random_state(cfg, rng, near_edge=0.01 if k % 2 else None) for k in range(K)])
        u = ref_b.control(X0).copy()
        for lm in lms:
            np.testing.assert_allclose(lm.control(X0), u, rtol=0, atol=1e-12)
            assert np.array_equal(lm.iterations, ref_b.iterations)
            assert np.array_equal(lm.backtracks, ref_b.backtracks)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), edge=st.floats(0.001, 0.2), wscale=st.floats(0.0, 0.3))
def test_hypothesis_one_step_equals_batched(seed, edge, wscale):
    rng = np.random.default_rng(seed)
    cfg = BENCH
    K = 4
    X0 = np.stack([random_state(cfg, rng, near_edge=edge if k % 2 else None) for k in range(K)])
    W = np.zeros((K, 9))
    W[:, [1, 4, 7]] = rng.uniform(-wscale, wscale, (K, 3))
    a, b = BatchedMPC(cfg, K), LanesMPC(cfg, K, lanes=LANES)
    for _ in range(3):  # the warm start of the second and third steps too
        np.testing.assert_allclose(b.control(X0, W), a.control(X0, W), rtol=0, atol=1e-12)
        assert np.array_equal(a.iterations, b.iterations) and np.array_equal(a.status, b.status)


def test_unsupported_configuration_runs_the_batch_path(rng):
    Q = np.diag(np.tile([1.0, 1.0, 0.1], 3))
    Q[0, 1] = Q[1, 0] = 0.05  # coupled weights
    for cfg, why in ((MPCConfig.paper(line_search="paper"), "line search"), (MPCConfig(Q=Q), "non-diagonal")):
        assert why in lanes_supported(BarrierMPC(cfg).problem.ipar)
        lm, bm = LanesMPC(cfg, 3), BatchedMPC(cfg, 3)
        assert why in lm.unsupported
        for _ in range(3):
            X0 = np.stack([random_state(cfg, rng) for _ in range(3)])
            assert np.array_equal(lm.control(X0), bm.control(X0))


def test_run_model_batch_on_lanes_equals_the_batch_path():
    seeds = [3, 4, 5, 6, 7]
    x0 = np.zeros((5, 9))
    x0[:, 1] = [0.0, 1.5, -1.5, 0.5, 2.5]  # some runs start pushed
    a = run_model_batch(BENCH, 120, seeds, x0=x0, disturbance_feedback="previous")
    for lanes in (2, LANES):
        _same_runs(a, run_model_batch(BENCH, 120, seeds, x0=x0, disturbance_feedback="previous", lanes=lanes))


def _same_runs(a, b):
    for ra, rb in zip(a, b):
        np.testing.assert_allclose(rb.input, ra.input, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rb.planned, ra.planned, rtol=0, atol=1e-12)
        for name in ("status", "iterations", "backtracks", "phase1", "fallback"):
            assert np.array_equal(getattr(ra, name), getattr(rb, name)), name


def test_bad_lane_counts():
    with pytest.raises(ValueError, match="lanes"):
        LanesMPC(BENCH, 3, lanes=0)
    with pytest.raises(ValueError, match="lanes"):
        run_model_batch(BENCH, 3, [1], lanes=0)
    with pytest.raises(ValueError, match="lanes"):
        LaneWorkspace(10, 4, -1)


def test_bad_input_names_the_problem():
    lm = LanesMPC(BENCH, 3, lanes=2)
    X0 = np.zeros((3, 9))
    lm.control(X0)
    X0[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"problem 1: x0 must be finite"):
        lm.control(X0)
