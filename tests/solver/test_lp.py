"""Phase I's LP: the numba interior point method against its NumPy twin and against HiGHS."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.model import discrete_model
from fovmpc.solver import kernels as kn
from fovmpc.solver import lp
from fovmpc.solver.phase1 import PhaseOne

from tests.solver._problems import moving_case


def _case(rng: np.random.Generator, mpc: BarrierMPC, spread: float, per_stage_w: bool, turn: bool):
    """A random phase-I problem: ``(x0, w, G, bx)``; ``spread`` scales how far outside the FOV x0 may be."""
    cfg, n = mpc.config, mpc.N
    x0 = np.zeros(9)
    x0[[0, 3, 6]] = rng.normal(0.0, spread, 3)
    x0[[1, 4, 7]] = rng.normal(0.0, spread, 3)
    x0[[2, 5, 8]] = rng.normal(0.0, 0.5, 3)
    w = rng.normal(0.0, 0.02, (n, 9)) if per_stage_w else rng.normal(0.0, 0.02, 9)
    if turn:
        _, _, heading = moving_case(cfg, rng)
        mpc._set_heading(heading)
    else:
        mpc._set_heading(None)
    bx = mpc.b_x[None, :] - rng.uniform(0.0, 0.3, (n, mpc._m))  # tightened faces, per stage
    return x0, w, mpc._G.copy(), np.ascontiguousarray(bx)


def _margins(mpc: BarrierMPC, x0, w, U, G, bx):
    """Per stage and row ``(b_ij − g_ijᵀ p_{i+1}) / ‖g_ij‖`` (N, m), from a simulation of ``U``."""
    model = mpc.model
    x = x0.copy()
    out = np.empty(bx.shape)
    for i in range(mpc.N):
        x = model.A @ x + model.B @ U[i] + (w if w.ndim == 1 else w[i])
        out[i] = (bx[i] - G[i] @ x[[0, 3, 6]]) / np.linalg.norm(G[i], axis=1)
    return out


def _check_against_highs(mpc: BarrierMPC, x0, w, G, bx) -> None:
    cfg, n = mpc.config, mpc.N
    args = (mpc.model, n, mpc._G0[0], mpc.b_x, cfg.u_min, cfg.u_max)
    ours, highs = PhaseOne(*args, method="ipm"), PhaseOne(*args, method="highs")
    Uo, Uh = np.zeros((n, 3)), np.zeros((n, 3))
    fo, so = ours.solve(x0, w, Uo, bx, G)
    fh, sh = highs.solve(x0, w, Uh, bx, G)
    assert so and sh
    assert ours.last_t == pytest.approx(highs.last_t, abs=1e-7)
    assert np.all(Uo >= cfg.u_min) and np.all(Uo <= cfg.u_max)
    worst = _margins(mpc, x0, w, Uo, G, bx).min()
    box = np.minimum(Uo - cfg.u_min, cfg.u_max - Uo).min()
    if highs.last_t > 1e-6:
        assert fo and fh
        assert worst > 0.0 and box > 0.0  # strictly feasible
        assert min(worst, box) == pytest.approx(highs.last_t, abs=1e-7)
    elif highs.last_t < -1e-6:
        assert not fo and not fh
        # the least violating plan: its worst violation is HiGHS's optimum
        assert -worst == pytest.approx(-highs.last_t, abs=1e-7)
        assert -_margins(mpc, x0, w, Uh, G, bx).min() == pytest.approx(-worst, abs=1e-7)


@pytest.mark.parametrize("per_stage_w", [False, True], ids=["held-w", "stage-w"])
@pytest.mark.parametrize("turn", [False, True], ids=["fixed", "turning"])
def test_ipm_matches_highs_seeded(per_stage_w, turn):
    rng = np.random.default_rng(7 + 2 * per_stage_w + turn)
    mpc = BarrierMPC(MPCConfig())
    seen = set()
    for spread in (0.3, 1.0, 3.0, 3.0, 6.0, 10.0):
        x0, w, G, bx = _case(rng, mpc, spread, per_stage_w, turn)
        _check_against_highs(mpc, x0, w, G, bx)
        u = PhaseOne(mpc.model, mpc.N, mpc._G0[0], mpc.b_x, mpc.config.u_min, mpc.config.u_max)
        u.solve(x0, w, np.zeros((mpc.N, 3)), bx, G)
        seen.add(u.last_t > 0)
    assert seen == {True, False}  # both branches exercised


@settings(max_examples=25, deadline=None, derandomize=True, database=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 30), spread=st.floats(0.05, 8.0),
       per_stage_w=st.booleans(), turn=st.booleans())
def test_hypothesis_ipm_matches_highs(seed, n, spread, per_stage_w, turn):
    mpc = BarrierMPC(MPCConfig(horizon=n))
    x0, w, G, bx = _case(np.random.default_rng(seed), mpc, spread, per_stage_w, turn)
    _check_against_highs(mpc, x0, w, G, bx)


def _both(mpc: BarrierMPC, x0, w, G, bx, max_iter):
    cfg, n = mpc.config, mpc.N
    sl = lp.lag_response(mpc.model.A, mpc.model.B, n)
    ubox = np.vstack([cfg.u_min, cfg.u_max])
    t_max = 0.25 * float((cfg.u_max - cfg.u_min).min())
    w = np.ascontiguousarray(np.broadcast_to(w, (n, 9)))
    out = []
    for f in (lp.ipm, lp.ipm_numpy):
        U, oi, of = np.zeros((n, 3)), np.zeros(2, np.int64), np.zeros(2)
        f(x0, w, U, mpc.model.A, sl, G, bx, ubox, t_max, max_iter, 0, np.zeros(lp.workspace_size(n, G.shape[1])), oi, of)
        out.append((U, oi, of))
    return out


@pytest.mark.parametrize("max_iter", [1, 3, 5])
def test_ipm_twin_iterates(max_iter):
    """The first iterates of the kernel and its NumPy twin agree to 1e-12. Near convergence the normal
    equations become ill-conditioned (ratios z/s of 1e±10) and, on a non-unique optimal face, the two
    arithmetic orders drift apart in the plan (1e-11 at iteration 6, 1e-3 at the end on these cases)
    while agreeing on t* and on the plan's margin (the next test)."""
    rng = np.random.default_rng(3)
    mpc = BarrierMPC(MPCConfig())
    for k in range(6):
        x0, w, G, bx = _case(rng, mpc, 3.0, k % 2 == 0, k % 3 == 0)
        (Ua, ia, fa), (Ub, ib, fb) = _both(mpc, x0, w, G, bx, max_iter)
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_allclose(Ua, Ub, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(fa, fb, rtol=0.0, atol=1e-12)


def test_ipm_twin_converged():
    rng = np.random.default_rng(4)
    mpc = BarrierMPC(MPCConfig())
    for k in range(8):
        x0, w, G, bx = _case(rng, mpc, 4.0, k % 2 == 0, k % 3 == 0)
        (Ua, ia, fa), (Ub, ib, fb) = _both(mpc, x0, w, G, bx, lp.MAX_ITER)
        assert ia[0] > 0 and ia[0] == ib[0]
        assert fa[0] == pytest.approx(fb[0], abs=1e-12)
        assert fa[1] == pytest.approx(fb[1], abs=1e-9)


def test_ipm_failure_is_reported(monkeypatch):
    """An LP that does not converge is ``solved = False`` (never a plan from an unfinished iteration)."""
    mpc = BarrierMPC(MPCConfig())
    x0, w, G, bx = _case(np.random.default_rng(5), mpc, 4.0, False, False)
    ph = PhaseOne(mpc.model, mpc.N, mpc._G0[0], mpc.b_x, mpc.config.u_min, mpc.config.u_max)
    monkeypatch.setattr(lp, "MAX_ITER", 2)
    U = np.full((mpc.N, 3), 0.25)
    assert ph.solve(x0, w, U, bx, G) == (False, False)
    assert np.all(U == 0.25) and np.isnan(ph.last_t)


def test_non_finite_data_fails_the_lp():
    mpc = BarrierMPC(MPCConfig())
    x0, w, G, bx = _case(np.random.default_rng(6), mpc, 1.0, False, False)
    bx[2, 1] = np.nan
    ph = PhaseOne(mpc.model, mpc.N, mpc._G0[0], mpc.b_x, mpc.config.u_min, mpc.config.u_max)
    assert ph.solve(x0, w, np.zeros((mpc.N, 3)), bx, G) == (False, False)


def test_lag_response_and_bad_model():
    model = discrete_model(0.1)
    s = lp.lag_response(model.A, model.B, 4)
    np.testing.assert_allclose(s, [0.005, 0.015, 0.025, 0.035], rtol=1e-12)
    B = model.B.copy()
    B[3, 0] = 0.1  # couples the x input into the y position
    with pytest.raises(ValueError, match="axis blocks"):
        lp.lag_response(model.A, B, 4)


def test_phase1_setting_is_validated():
    with pytest.raises(ValueError, match="MPCConfig.phase1"):
        MPCConfig(phase1="simplex")
    model = discrete_model(0.1)
    with pytest.raises(ValueError, match="phase1"):
        PhaseOne(model, 3, np.eye(3), np.ones(3), -np.ones(3), np.ones(3), method="simplex")


def test_ipm_twin_survives_ill_conditioned_normal_equations():
    """Near convergence the normal matrix can lose definiteness to rounding (``np.linalg.cholesky``
    raised on one of these cases); both keep the pivot safeguard and converge to the same t*."""
    rng = np.random.default_rng(1)
    mpc = BarrierMPC(MPCConfig())
    for k, spread in enumerate(np.tile([0.3, 1.0, 2.0, 4.0, 8.0], 8)):
        x0, w, G, bx = _case(rng, mpc, spread, k % 2 == 0, k % 3 == 0)
        (_, ia, fa), (_, ib, fb) = _both(mpc, x0, w, G, bx, lp.MAX_ITER)
        assert ia[0] > 0 and ib[0] > 0
        assert fa[0] == pytest.approx(fb[0], abs=1e-10)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_an_lp_failure_is_a_status_not_a_recovery(backend):
    """The controller sees a failed phase-I LP as status INFEASIBLE with the restart fallback (the paper's
    stale plan or hover), never a recovery input from an unfinished LP; nothing is raised."""
    from fovmpc.solver.status import FallbackReason, SolveStatus

    mpc = BarrierMPC(MPCConfig(), backend=backend)
    mpc.control(np.zeros(9))
    x = np.zeros(9)
    x[0], x[1] = 4.0, 0.5  # outside the field of view, moving outward: phase I runs
    mpc._ipar[kn.I_LP_ITER] = 2  # the closed-loop step's phase-I iteration cap (lp.MAX_ITER)
    res = mpc.control(x)
    assert res.solve.status is SolveStatus.INFEASIBLE and res.solve.phase1
    assert res.fallback and res.reason is not FallbackReason.RECOVERY
    mpc._ipar[kn.I_LP_ITER] = lp.MAX_ITER
    res = mpc.control(x)
    assert res.reason is FallbackReason.RECOVERY and res.u[0] < -0.9 * 5.0  # the LP solved: steer back


def test_a_stalled_dual_residual_still_gives_the_strictly_feasible_plan():
    """Three extra rows near a plan (tests/solver/test_mpc_extra_rows.py, a case hypothesis found): the
    optimum is a degenerate vertex, the dual residual stalls near 1e-9 while the gap and the primal
    residual converge; the cap then returns the plan (strictly feasible, t* as HiGHS's) instead of a
    failure, in the kernel and in its twin."""
    from tests.solver._problems import random_state
    from tests.solver.test_mpc_extra_rows import _near_plan_rows

    cfg = MPCConfig(horizon=6)
    rng = np.random.default_rng(1229)
    x0 = random_state(cfg, rng)
    free = BarrierMPC(cfg).solve(x0)
    rows, b = _near_plan_rows(free.states[:, [0, 3, 6]], 3, rng, gap=(0.0625, 0.125))
    mpc = BarrierMPC(cfg, max_extra_rows=3)
    mpc.solve(x0, extra_rows=rows, extra_b=b)  # sets the active rows (N, 6 + 3, 3)
    G, bx = mpc._G.copy(), mpc._bx.copy()
    highs = PhaseOne(mpc.model, mpc.N, mpc._G0[0], mpc.b_x, cfg.u_min, cfg.u_max, method="highs")
    assert highs.solve(x0, np.zeros(9), np.zeros((mpc.N, 3)), bx, G) == (True, True)
    (Ua, ia, fa), (Ub, ib, fb) = _both(mpc, x0, np.zeros(9), G, bx, lp.MAX_ITER)
    for oi, of in ((ia, fa), (ib, fb)):
        assert oi[0] == lp.MAX_ITER  # the cap ended it, and it counts
        assert of[1] > lp.FEASIBLE_MARGIN
        assert of[0] == pytest.approx(highs.last_t, abs=1e-5)


# --- the warm start (MPCConfig.phase1_warm) -------------------------------------------------------------


def _drift(mpc: BarrierMPC, rng: np.random.Generator, steps: int):
    """A seeded sequence of related phase-I problems: a state outside (or near) the field of view that
    drifts by a step of the model each call, as consecutive recoveries see it."""
    x = np.zeros(9)
    x[[0, 3, 6]] = rng.normal(0.0, 3.0, 3)
    x[[1, 4, 7]] = rng.normal(0.0, 2.0, 3)
    out = []
    for _ in range(steps):
        out.append(x.copy())
        x = mpc.model.A @ x + mpc.model.B @ rng.uniform(-1.0, 1.0, 3)
    return out


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_warm_start_gives_the_cold_answer(backend):
    """On random sequences (infeasible and feasible starts), the warm-started LP has the cold one's t*, the
    same verdict, inputs in the box and the properties the recovery relies on (margin = t* when
    strictly feasible; the worst violation = −t* when not)."""
    rng = np.random.default_rng(11)
    mpc = BarrierMPC(MPCConfig())
    cfg, n = mpc.config, mpc.N
    args = (mpc.model, n, mpc._G0[0], mpc.b_x, cfg.u_min, cfg.u_max)
    cold, warm = PhaseOne(*args, backend=backend), PhaseOne(*args, backend=backend, warm=True)
    w = np.zeros(9)
    starts, verdicts = [], set()
    for seq in range(4):
        for x0 in _drift(mpc, rng, 6):
            Uc, Uw = np.zeros((n, 3)), np.zeros((n, 3))
            fc, sc = cold.solve(x0, w, Uc)
            fw_, sw = warm.solve(x0, w, Uw)
            assert sc and sw and fc == fw_
            assert warm.last_t == pytest.approx(cold.last_t, abs=1e-9)
            assert np.all(Uw >= cfg.u_min) and np.all(Uw <= cfg.u_max)
            worst = _margins(mpc, x0, w, Uw, mpc._G, np.ascontiguousarray(np.broadcast_to(mpc.b_x, (n, mpc._m))))
            box = np.minimum(Uw - cfg.u_min, cfg.u_max - Uw).min()
            if cold.last_t > 1e-6:
                assert min(worst.min(), box) == pytest.approx(cold.last_t, abs=1e-7)
            elif cold.last_t < -1e-6:
                assert -worst.min() == pytest.approx(-cold.last_t, abs=1e-7)
            starts.append(warm.last_start)
            verdicts.add(fc)
        warm.reset()
    assert verdicts == {True, False}
    assert starts.count(lp.START_WARM) >= 12  # the warm start was used, not only the fallback


def test_warm_start_twin_iterates():
    """From the same stored iterate, the kernel's warm start and its NumPy twin agree: the same iterations and
    start, t* to 1e-12, the plan's margin to 1e-9, and the iterate each stores for the next call (an early,
    well-centred one: the warm start's first iterates) to 1e-12."""
    rng = np.random.default_rng(12)
    mpc = BarrierMPC(MPCConfig())
    cfg, n = mpc.config, mpc.N
    sl = lp.lag_response(mpc.model.A, mpc.model.B, n)
    ubox = np.vstack([cfg.u_min, cfg.u_max])
    t_max = 0.25 * float((cfg.u_max - cfg.u_min).min())
    w = np.zeros((n, 9))
    G = np.ascontiguousarray(mpc._G)
    bx = np.ascontiguousarray(np.broadcast_to(mpc.b_x, (n, mpc._m)))
    xs = _drift(mpc, rng, 6)
    fw0 = np.zeros(lp.workspace_size(n, G.shape[1]))
    U, oi, of = np.zeros((n, 3)), np.zeros(2, np.int64), np.zeros(2)
    lp.ipm(xs[0], w, U, mpc.model.A, sl, G, bx, ubox, t_max, lp.MAX_ITER, 1, fw0, oi, of)
    assert fw0[-1] == 1.0 and oi[1] == lp.START_COLD
    nstore = 2 + (3 * n + 1) + G.shape[0] * G.shape[1] + 12 * n + 1
    for x0 in xs[1:]:
        out = []
        for f in (lp.ipm, lp.ipm_numpy):
            fw = fw0.copy()
            U, oi, of = np.zeros((n, 3)), np.zeros(2, np.int64), np.zeros(2)
            f(x0, w, U, mpc.model.A, sl, G, bx, ubox, t_max, lp.MAX_ITER, 1, fw, oi, of)
            out.append((oi, of, fw[-nstore:]))
        (ia, fa, sa), (ib, fb, sb) = out
        np.testing.assert_array_equal(ia, ib)
        assert ia[1] == lp.START_WARM
        assert fa[0] == pytest.approx(fb[0], abs=1e-12)
        assert fa[1] == pytest.approx(fb[1], abs=1e-9)
        np.testing.assert_allclose(sa, sb, rtol=1e-12, atol=1e-12)
        fw0 = fw  # the twin's store, for the next state


def test_warm_start_takes_fewer_iterations_on_a_sequence_of_recoveries():
    """Deterministic (seeded, iteration counts): over sequences of consecutive recoveries the warm start takes
    fewer interior point iterations on average than the cold one, and never fails."""
    rng = np.random.default_rng(13)
    mpc = BarrierMPC(MPCConfig())
    cfg, n = mpc.config, mpc.N
    args = (mpc.model, n, mpc._G0[0], mpc.b_x, cfg.u_min, cfg.u_max)
    cold, warm = PhaseOne(*args), PhaseOne(*args, warm=True)
    ic, iw = [], []
    for seq in range(6):
        warm.reset()
        for x0 in _drift(mpc, rng, 8):
            assert cold.solve(x0, np.zeros(9), np.zeros((n, 3)))[1]
            assert warm.solve(x0, np.zeros(9), np.zeros((n, 3)))[1]
            ic.append(cold.last_iterations)
            iw.append(warm.last_iterations)
    assert np.mean(iw) <= np.mean(ic) - 1.0, (np.mean(iw), np.mean(ic))


def test_warm_phase_one_in_the_controller_resets():
    """BarrierMPC with phase1_warm: the closed-loop kernel warm-starts consecutive phase-I LPs, and a reset
    controller repeats a new one's calls bit for bit (the store is forgotten). (Across backends the
    recovery plans may differ on a non-unique optimal face, as with the cold start: the twins are compared
    on the LP above.)"""
    cfg = MPCConfig(phase1_warm=True)
    rng = np.random.default_rng(14)
    a = BarrierMPC(cfg)
    states = _drift(a, rng, 6)
    ua, lps = [], []
    for x in states:
        ra = a.control(x, np.zeros(9))
        ua.append(ra.u.copy())
        lps.append(a.last_lp if ra.solve.phase1 else None)
    assert any(p is not None and p[1] == lp.START_WARM for p in lps)
    a.reset()
    for x, u, p in zip(states, ua, lps):
        r = a.control(x, np.zeros(9))
        np.testing.assert_array_equal(r.u, u)
        if p is not None:
            assert a.last_lp == p


def test_phase1_warm_is_validated():
    with pytest.raises(ValueError, match="phase1_warm"):
        MPCConfig(phase1_warm="yes")
