"""BatchedMPC: K problems in one numba call equal K separate BarrierMPC.control calls, bit for bit."""

import numpy as np
import pytest

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.solver.batch import BatchedMPC, parallel_over
from tests.solver._problems import random_state


def _states(cfg, rng, K):
    X = np.stack([random_state(cfg, rng) for _ in range(K)])
    X[0] = random_state(cfg, rng, near_edge=0.004)
    X[0, 1] = 2.0  # leaving the field of view: phase I, recovery and the restart mechanism
    return X


@pytest.mark.parametrize(
    "backend, cfg",
    [
        ("numba", MPCConfig.paper(horizon=8)),
        ("numpy", MPCConfig.paper(horizon=8)),
        ("numba", MPCConfig(horizon=8, warm_start="sensitivity")),  # recentred barrier, time shift, gains
        ("numba", MPCConfig(horizon=8, phase1_warm=True)),  # each problem's own stored phase-I iterate
    ],
)
def test_batch_equals_separate_controllers(backend, cfg, rng):
    K = 5
    bm = BatchedMPC(cfg, K, backend=backend)
    singles = [BarrierMPC(cfg, backend=backend) for _ in range(K)]
    reasons = set()
    for t in range(12):
        X0 = _states(cfg, rng, K)
        W = np.zeros((K, 9))
        W[:, [1, 4, 7]] = rng.uniform(-0.05, 0.05, (K, 3))
        active = np.ones(K, dtype=bool)
        active[t % K] = t % 3 != 0  # now and then one problem sits a step out
        U = bm.control(X0, W, active=active).copy()
        for k in range(K):
            if not active[k]:
                continue
            r = singles[k].control(X0[k], W[k])
            assert np.array_equal(r.u, U[k])
            assert np.array_equal(r.solve.inputs[0], bm.planned[k])
            assert (int(r.solve.status), r.solve.iterations, int(r.reason), r.plan_age) == (
                bm.status[k], bm.iterations[k], bm.reason[k], bm.plan_age[k])
            reasons.add(int(r.reason))
    assert len(reasons) >= 2  # the fallback path was exercised, not only fresh plans
    g = bm.member(2).warm_guess
    assert g is not None and np.array_equal(g.inputs, singles[2].warm_guess.inputs)


def test_numba_batch_matches_numpy_twin(rng):
    cfg = MPCConfig(warm_start="sensitivity")
    a, b = BatchedMPC(cfg, 4), BatchedMPC(cfg, 4, backend="numpy")
    for _ in range(6):
        X0 = np.stack([random_state(cfg, rng) for _ in range(4)])
        np.testing.assert_allclose(a.control(X0), b.control(X0), rtol=0, atol=1e-12)
        assert np.array_equal(a.iterations, b.iterations)


def test_bad_input_names_the_problem():
    bm = BatchedMPC(MPCConfig.paper(), 3)
    X0 = np.zeros((3, 9))
    X0[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"problem 1: x0 must be finite"):
        bm.control(X0)
    with pytest.raises(ValueError, match=r"X0 must have shape \(3, 9\)"):
        bm.control(np.zeros((2, 9)))
    with pytest.raises(ValueError, match=r"active must have shape \(3,\)"):
        bm.control(np.zeros((3, 9)), active=[True])
    with pytest.raises(ValueError, match="K must be a positive integer"):
        BatchedMPC(MPCConfig.paper(), 0)
    with pytest.raises(ValueError, match="problem index"):
        bm.reset(3)


def test_per_stage_disturbance_equals_separate_controllers(rng):
    """W (K, N, 9), the per-stage ω_i of issue 13, bit for bit as separate control(x, w) calls with (N, 9) w;
    and a camera heading is not a batch option (the problems share the rows)."""
    cfg = MPCConfig(horizon=6, warm_start="sensitivity")
    K = 3
    bm = BatchedMPC(cfg, K)
    singles = [BarrierMPC(cfg) for _ in range(K)]
    for _ in range(8):
        X0 = _states(cfg, rng, K)
        W = np.zeros((K, cfg.horizon, 9))
        W[:, :, [1, 4, 7]] = rng.uniform(-0.1, 0.1, (K, cfg.horizon, 3))
        U = bm.control(X0, W).copy()
        for k in range(K):
            r = singles[k].control(X0[k], W[k])
            assert np.array_equal(r.u, U[k]) and r.solve.iterations == bm.iterations[k]
    with pytest.raises(ValueError, match=r"W must have shape \(3, 9\) or \(3, 6, 9\)"):
        bm.control(X0, np.zeros((3, 5, 9)))
    with pytest.raises(ValueError, match="heading is not supported"):
        bm.control(X0, heading=np.zeros(6))


@pytest.mark.parametrize("K, threads, used", [(1, 2, 1), (3, 2, 2), (3, 1, 1)])
def test_parallel_over_caps_threads_and_restores_numba(K, threads, used):
    import numba

    before = numba.get_num_threads()
    cap = min(threads, numba.config.NUMBA_NUM_THREADS)
    with parallel_over(K, cap) as n:
        assert n == min(used, cap) == numba.get_num_threads()
        assert numba.get_parallel_chunksize() == 1
    assert numba.get_num_threads() == before and numba.get_parallel_chunksize() == 0


def test_batch_result_does_not_depend_on_threads(rng):
    """On 1 or 2 numba threads: the same bits (each problem's arithmetic is its own)."""
    import numba

    cfg = MPCConfig(horizon=8, warm_start="sensitivity")
    X = [_states(cfg, rng, 6) for _ in range(5)]
    out = []
    for th in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        numba.set_num_threads(th)
        bm = BatchedMPC(cfg, 6)
        out.append(np.stack([np.concatenate([bm.control(x).copy(), bm.iterations[:, None].copy()], axis=1) for x in X]))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert all(np.array_equal(o, out[0]) for o in out)


def test_batch_reset_forgets_the_stored_phase_one_iterate():
    """With phase1_warm each problem warm-starts its own phase-I LPs; a reset problem repeats a new
    controller's calls bit for bit (with the stale store kept, the first calls differ: checked)."""
    from tests.solver.test_lp import _drift

    cfg = MPCConfig(horizon=8, phase1_warm=True)
    rng = np.random.default_rng(21)
    bm = BatchedMPC(cfg, 2)
    template = BarrierMPC(cfg)
    a, b = _drift(template, rng, 5), _drift(template, rng, 5)
    seq = [np.stack([x, y]) for x, y in zip(a, b)]
    first = [bm.control(X0).copy() for X0 in seq]
    assert 3 in list(bm.status)  # INFEASIBLE: phase I's recovery
    store = bm.layout.work.view(bm.buffers.work, "lpfw").copy()
    bm.reset()
    again = [bm.control(X0).copy() for X0 in seq]
    assert all(np.array_equal(p, q) for p, q in zip(first, again))
    bm.reset()
    bm.layout.work.view(bm.buffers.work, "lpfw")[...] = store  # a stale store: the warm start differs
    stale = [bm.control(X0).copy() for X0 in seq]
    assert not all(np.array_equal(p, q) for p, q in zip(first, stale))
