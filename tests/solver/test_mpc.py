"""BarrierMPC behaviour: input checks, statuses, the paper's line search, warm start and restart."""

import numpy as np
import pytest

from fovmpc import BarrierMPC, FallbackReason, Guess, MPCConfig, SolveStatus
from fovmpc.solver import kernels as kn
from fovmpc.config import PAPER_Q_DIAG
from tests.solver._problems import random_state

#: The paper's weights, which the Fig. 2 and warm-start tests below were calibrated on (MPCConfig's default is
#: the flight weights since issue 29).
PAPER_Q = np.diag(np.tile(PAPER_Q_DIAG, 3))


@pytest.mark.parametrize(
    "x0, match",
    [
        (np.zeros(8), r"x0 must have shape \(9,\)"),
        (np.full(9, np.nan), "x0 must be finite"),
        (np.r_[np.zeros(8), np.inf], "x0 must be finite"),
        ([[0.0] * 9], r"x0 must have shape \(9,\)"),
    ],
)
def test_bad_state_is_rejected(x0, match):
    mpc = BarrierMPC()
    with pytest.raises(ValueError, match=match):
        mpc.solve(x0)
    with pytest.raises(ValueError, match=match):
        mpc.control(x0)


def test_bad_disturbance_and_guess_are_rejected():
    mpc = BarrierMPC()
    with pytest.raises(ValueError, match="w must be finite"):
        mpc.control(np.zeros(9), np.r_[np.nan, np.zeros(8)])
    with pytest.raises(ValueError, match="w must have shape"):
        mpc.solve(np.zeros(9), np.zeros(3))
    with pytest.raises(ValueError, match="guess must hold"):
        mpc.solve(np.zeros(9), guess=Guess(np.zeros((3, 3)), np.zeros((3, 9))))
    with pytest.raises(ValueError, match="backend"):
        BarrierMPC(backend="cuda")  # type: ignore[arg-type]


def test_result_shapes_and_status():
    cfg = MPCConfig(horizon=7)
    res = BarrierMPC(cfg).solve(np.r_[1.0, 0.2, 0, -0.5, 0, 0, 0.3, 0, 0])
    assert res.inputs.shape == (7, 3) and res.states.shape == (7, 9) and res.duals.shape == (7, 9)
    assert res.status is SolveStatus.SOLVED and res.success
    assert 0 < res.iterations <= cfg.max_iter and res.residual <= cfg.tol
    assert isinstance(res.status.message, str)


def test_solution_satisfies_dynamics_and_constraints(rng):
    mpc = BarrierMPC()
    for _ in range(10):
        x0 = random_state(mpc.config, rng)
        w = np.zeros(9)
        w[[1, 4, 7]] = rng.uniform(-0.1, 0.1, 3)
        res = mpc.solve(x0, w)
        x = x0
        for i in range(mpc.N):
            x = mpc.model.step(x, res.inputs[i], w)
            np.testing.assert_allclose(res.states[i], x, atol=1e-9)
        assert kn.strictly_inside(res.inputs, res.states, mpc._G, mpc._bx, mpc._ubox)


def test_no_strictly_feasible_point_is_reported_quickly():
    mpc = BarrierMPC()
    x0 = np.zeros(9)
    x0[0] = 0.995 * 17 * 0.2
    x0[1] = 1.5  # 1.5 m/s outward at 0.5 % from the face: x_1 is outside whatever u_0 is
    res = mpc.solve(x0)
    assert res.status is SolveStatus.INFEASIBLE
    assert res.iterations == 0 and res.phase1


def test_paper_line_search_takes_undefined_step_and_reports_non_finite():
    """Algorithm 1 to the letter: an out-of-domain trial makes ‖ρ‖ NaN, the comparison is false, the
    step is taken, and the outer loop ends with a NaN residual."""
    cfg = MPCConfig(line_search="paper")
    x0 = np.zeros(9)
    x0[0] = 0.995 * 17 * 0.2
    x0[1] = 0.3
    mpc = BarrierMPC(cfg)
    res = mpc.solve(x0)
    assert res.status is SolveStatus.NON_FINITE and np.isnan(res.residual)
    assert np.isfinite(res.states).all()  # the iterate is finite, only outside the domain
    assert not kn.strictly_inside(res.inputs, res.states, mpc._G, mpc._bx, mpc._ubox)
    # the feasible line search solves the very same problem
    ok = BarrierMPC(MPCConfig()).solve(x0)
    assert ok.status is SolveStatus.SOLVED


def test_paper_mode_uses_the_guess_as_given():
    cfg = MPCConfig(line_search="paper")
    mpc = BarrierMPC(cfg)
    g = mpc.cold_guess()
    bad = Guess(g.inputs, g.states.copy())
    bad.states[4, 0] = 10.0  # outside: no hidden repair, so the very first residual is NaN
    res = mpc.solve(np.zeros(9), guess=bad)
    assert res.status is SolveStatus.NON_FINITE and res.iterations == 0
    np.testing.assert_array_equal(res.states, bad.states)
    # the feasible variant repairs it by forward simulation
    assert BarrierMPC().solve(np.zeros(9), guess=bad).status is SolveStatus.SOLVED


def _push_loop(cfg: MPCConfig, steps: int = 30, push_at: int = 5, x_start: float = 3.0, v_push: float = 2.6):
    """Hover 3 m from the centre, then a push to v_push m/s toward the x face (no noise)."""
    mpc = BarrierMPC(cfg)
    x = np.zeros(9)
    x[0] = x_start
    statuses, kept_guess, results = [], [], []
    for k in range(steps):
        if k == push_at:
            x[1] = v_push
        before = mpc.warm_guess
        res = mpc.control(x)
        after = mpc.warm_guess
        statuses.append(res.solve.status)
        kept_guess.append(
            before is not None and np.array_equal(before.inputs, after.inputs) and np.array_equal(before.states, after.states)
        )
        results.append(res)
        x = mpc.model.step(x, res.u)
    return np.array(statuses), np.array(kept_guess), results


def test_fig2_chain_of_failures_without_restart():
    statuses, _, results = _push_loop(MPCConfig(Q=PAPER_Q, line_search="paper", restart=False))
    failed = np.nonzero(statuses != SolveStatus.SOLVED)[0]
    assert failed.size and failed[0] == 5
    assert np.all(statuses[5:] != SolveStatus.SOLVED), "every call after the first failure fails"
    assert np.all(statuses[:5] == SolveStatus.SOLVED)
    assert all(np.isfinite(r.u).all() for r in results)


def test_fig2_restart_does_not_inherit_the_failed_guess():
    statuses, kept, results = _push_loop(MPCConfig(Q=PAPER_Q, line_search="paper", restart=True))
    failed = statuses != SolveStatus.SOLVED
    assert failed[5]
    # on every failure the stored guess is the one from the last success, not the failed iterate
    assert np.all(kept[failed]) and not np.any(kept[~failed][1:])
    r5 = results[5]
    assert r5.fallback and r5.reason is FallbackReason.SOLVER_FAILED and r5.plan_age == 1
    np.testing.assert_array_equal(r5.u, results[4].solve.inputs[1])
    if failed[6]:
        np.testing.assert_array_equal(results[6].u, results[4].solve.inputs[2])


def test_feasible_line_search_survives_the_same_push():
    statuses, _, results = _push_loop(MPCConfig())
    assert np.all(statuses == SolveStatus.SOLVED)
    assert not any(r.fallback for r in results)


def test_restart_plan_runs_out_and_holds_last_stage():
    mpc = BarrierMPC(MPCConfig(horizon=3, recovery="plan"))
    mpc.control(np.zeros(9))
    plan = mpc.control(np.zeros(9)).solve.inputs.copy()
    far = np.zeros(9)
    far[0] = 50.0  # far outside: infeasible
    ages = []
    for k in range(5):
        res = mpc.control(far)
        assert res.fallback and res.solve.status is SolveStatus.INFEASIBLE
        ages.append(res.plan_age)
        np.testing.assert_array_equal(res.u, plan[min(k + 1, 2)])
    assert ages == [1, 2, 3, 4, 5]


def test_no_plan_yet_applies_hover():
    mpc = BarrierMPC(MPCConfig(recovery="plan"))
    far = np.zeros(9)
    far[0] = 50.0
    res = mpc.control(far)
    assert res.fallback and res.reason is FallbackReason.NO_PLAN
    np.testing.assert_array_equal(res.u, [0, 0, 0])


def test_warm_start_is_the_shift():
    mpc = BarrierMPC(MPCConfig(Q=PAPER_Q))
    x0 = np.r_[1.0, 0.3, 0, 0.5, -0.2, 0, 0.2, 0, 0]
    res = mpc.control(x0)
    g = mpc.warm_guess
    np.testing.assert_array_equal(g.inputs[:-1], res.solve.inputs[1:])
    np.testing.assert_array_equal(g.inputs[-1], res.solve.inputs[-1])
    np.testing.assert_array_equal(g.states[:-1], res.solve.states[1:])
    # warm start pays: fewer iterations than the cold solve at the next state
    x1 = mpc.model.step(x0, res.u)
    warm = mpc.control(x1).solve.iterations
    cold = BarrierMPC(MPCConfig(Q=PAPER_Q)).solve(x1).iterations
    assert warm < cold
    mpc.reset()
    assert mpc.warm_guess is None


def test_fixed_iteration_mode():
    x0 = np.r_[2.0, 0.5, 0, 1.0, 0, 0, 0.5, 0, 0]
    res = BarrierMPC(MPCConfig(Q=PAPER_Q, tol=0.0, max_iter=2)).solve(x0)
    assert res.status is SolveStatus.MAX_ITER and res.iterations == 2 and res.residual > 1e-12
    # past convergence it stops at the floating-point floor instead of backtracking for nothing
    mpc = BarrierMPC(MPCConfig(Q=PAPER_Q, tol=0.0, max_iter=12))
    res = mpc.solve(x0)
    assert res.status is SolveStatus.SOLVED and res.residual <= kn.RESIDUAL_FLOOR
    assert res.iterations < 12 and res.backtracks <= 2
    two = BarrierMPC(MPCConfig(Q=PAPER_Q, tol=0.0, max_iter=2))
    two.control(np.zeros(9))
    ctl = two.control(x0)
    assert ctl.solve.status is SolveStatus.MAX_ITER
    assert not ctl.fallback  # a strictly feasible fixed-iteration plan is accepted


def test_numpy_backend_matches_numba_in_closed_loop(rng):
    a, b = BarrierMPC(), BarrierMPC(backend="numpy")
    x = random_state(a.config, rng)
    for _ in range(15):
        ra, rb = a.control(x), b.control(x)
        np.testing.assert_allclose(ra.u, rb.u, rtol=1e-12, atol=1e-12)
        x = a.model.step(x, ra.u) + rng.uniform(-0.02, 0.02, 9)


@pytest.mark.parametrize("line_search, restart", [("paper", False), ("paper", True), ("feasible", True), ("feasible", False)])
def test_control_kernel_twin_through_failures(line_search, restart):
    """The numba control step (prepare → Newton → restart) against its NumPy twin, failures included."""
    cfg = MPCConfig(line_search=line_search, restart=restart)
    sa, _, ra = _push_loop(cfg, steps=20)
    mpc_np = BarrierMPC(cfg, backend="numpy")
    x = np.zeros(9)
    x[0] = 3.0
    for k in range(20):
        if k == 5:
            x[1] = 2.6
        rb = mpc_np.control(x)
        assert rb.solve.status == sa[k] and rb.reason == ra[k].reason and rb.plan_age == ra[k].plan_age
        np.testing.assert_allclose(rb.u, ra[k].u, rtol=1e-12, atol=1e-12)
        x = mpc_np.model.step(x, rb.u)


def test_recovery_steers_back_with_inputs_in_bounds():
    """Outside the field of view no strictly feasible trajectory exists; the recovery input is the first
    of the least violating trajectory: inside the input box and pushing back toward the inside."""
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    mpc.control(np.zeros(9))
    for x_out, axis, sign in ((4.0, 0, -1), (-4.0, 0, 1)):
        x = np.zeros(9)
        x[3 * axis] = x_out
        x[3 * axis + 1] = 0.5 * np.sign(x_out)  # and still moving outward
        res = mpc.control(x)
        assert res.solve.status is SolveStatus.INFEASIBLE and res.solve.phase1
        assert res.fallback and res.reason is FallbackReason.RECOVERY
        assert np.all(res.u >= cfg.u_min - 1e-9) and np.all(res.u <= cfg.u_max + 1e-9)
        assert sign * res.u[axis] > 0.9 * 5.0  # full inward acceleration on the violated axis
    # the paper's fallback instead replays the stale plan
    plan = BarrierMPC(MPCConfig(recovery="plan"))
    first = plan.control(np.zeros(9))
    res = plan.control(x)
    assert res.reason is FallbackReason.SOLVER_FAILED
    np.testing.assert_array_equal(res.u, first.solve.inputs[1])


def test_recovery_brings_a_vehicle_back_from_outside():
    """A closed loop started 0.5 m outside the x face returns inside within a second with recovery on,
    and stays out with the paper's fallback (which replays the hover input: no plan yet)."""
    def fly(recovery):
        mpc = BarrierMPC(MPCConfig(recovery=recovery))
        x = np.zeros(9)
        x[0] = 17 * 0.2 + 0.5
        inside = []
        for _ in range(20):
            x = mpc.model.step(x, mpc.control(x).u)
            inside.append(mpc.config.fov.contains(x[[0, 3, 6]] + mpc.config.reference))
        return np.array(inside)

    back = fly("phase1")
    assert back[10:].all()
    assert not fly("plan").any()


def test_barrier_method_equals_the_constraint_function() -> None:
    """``BarrierMPC.barrier(x, u)`` (and ``constraints.barrier_of``) is Eq. (7)'s φ_x + φ_u, row by row, NaN outside."""
    from fovmpc import BarrierMPC, MPCConfig
    from fovmpc.constraints import barrier_of, barrier_value, fov_constraints, input_constraints

    cfg = MPCConfig()
    mpc = BarrierMPC(cfg)
    rng = np.random.default_rng(3)
    x = np.zeros((50, 9))
    x[:, [0, 3, 6]] = rng.uniform(-4, 3, (50, 3))
    u = rng.uniform(-6, 8, (50, 3))
    f_x, b_x = fov_constraints(cfg.fov, cfg.reference)
    f_u, b_u = input_constraints(cfg.u_min, cfg.u_max)
    want = barrier_value(x, u, f_x, b_x, f_u, b_u, cfg.mu_x, cfg.mu_u)
    got = mpc.barrier(x, u)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    assert np.isnan(want).any() and np.isfinite(want).any()
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-15)
    np.testing.assert_allclose(barrier_of(cfg, x, u), got, rtol=1e-15, equal_nan=True)


def test_control_u_is_always_inside_the_input_box_and_says_when_clipped():
    """Issue 11: the paper's line search without restart leaves the barrier's domain and its raw input can
    be outside the box; ``control().u`` is clipped into it and ``clipped`` says so."""
    cfg = MPCConfig(line_search="paper", restart=False)
    _, _, results = _push_loop(cfg)
    for r in results:
        assert np.all(r.u >= cfg.u_min) and np.all(r.u <= cfg.u_max)
        raw = r.solve.inputs[0]
        outside = bool(np.any(raw < cfg.u_min) or np.any(raw > cfg.u_max))
        if not r.fallback:
            assert r.clipped == outside
            if r.clipped:
                np.testing.assert_array_equal(r.u, np.clip(raw, cfg.u_min, cfg.u_max))
    assert any(r.clipped for r in results)
    # the default solver never needs it
    _, _, good = _push_loop(MPCConfig())
    assert not any(r.clipped for r in good)


def test_results_are_safe_to_hold_and_immutable(rng):
    mpc = BarrierMPC()
    r1 = mpc.control(random_state(mpc.config, rng))
    u1, plan1 = r1.u.copy(), r1.solve.inputs.copy()
    r2 = mpc.control(random_state(mpc.config, rng))
    assert not np.array_equal(r2.u, u1)
    np.testing.assert_array_equal(r1.u, u1)  # the next call did not touch the held result
    np.testing.assert_array_equal(r1.solve.inputs, plan1)
    assert r1.solve.inputs[0].tolist() == r1.u.tolist() and r1.solve.states.shape == (mpc.N, 9)
    with pytest.raises(AttributeError, match="immutable"):
        r1.u = np.zeros(3)
    with pytest.raises(AttributeError, match="immutable"):
        r1.solve.iterations = 0
    s = mpc.solve(random_state(mpc.config, rng))
    held = s.inputs.copy()
    mpc.control(random_state(mpc.config, rng))
    np.testing.assert_array_equal(s.inputs, held)


@pytest.mark.parametrize("config", [MPCConfig(), MPCConfig.paper()])
def test_control_into_equals_control(config, rng):
    """The allocation-free call gives the same inputs, reasons, statuses and iterations as control, with
    the time-based shift, face tightening, per-stage disturbance and camera heading of the call passed
    through."""
    u = np.empty(3)
    lean, full = BarrierMPC(config), BarrierMPC(config)
    x = random_state(config, rng)
    n = config.horizon
    w_rows = np.zeros((n, 9))
    w_rows[:, [1, 4, 7]] = 0.02 * np.linspace(-1, 1, n)[:, None]
    calls = [(x, None, None, None, None), (x + 0.01, None, 0.05, None, None),
             (x - 0.02, None, 0.25, np.full(6, 0.1), None), (x, w_rows, None, None, np.linspace(0, 0.2, n)),
             (x, w_rows[0], None, None, None)]
    for y, w, elapsed, tighten, heading in calls:
        reason = lean.control_into(u, y, w, elapsed=elapsed, tighten=tighten, heading=heading)
        r = full.control(y, w, elapsed=elapsed, tighten=tighten, heading=heading)
        assert reason is r.reason and np.array_equal(u, r.u)
        assert lean.last_iterations == r.solve.iterations and lean.last_status is r.solve.status
    with pytest.raises(ValueError, match="elapsed"):
        lean.control_into(u, x, elapsed=-1.0)


def test_advance_is_the_model_step(rng):
    mpc = BarrierMPC()
    x, u, om = rng.normal(size=9), rng.normal(size=3), rng.normal(size=9)
    np.testing.assert_allclose(mpc.advance(x, u, om), mpc.model.A @ x + mpc.model.B @ u + om, rtol=0, atol=1e-14)
    np.testing.assert_allclose(mpc.advance(x, u), mpc.model.A @ x + mpc.model.B @ u, rtol=0, atol=1e-14)


def test_sensitivity_start_saves_iterations_and_keeps_the_answer():
    """Tracking the shifted plan with the last solve's Riccati gains lands closer to the new optimum than
    the LQR tracking: fewer Newton iterations (seeded, deterministic), the same inputs to the tolerance."""
    from fovmpc.runs.model_plant import run_model

    meas = run_model(MPCConfig(), 150, seed=4).mpc_state
    runs = {}
    for mode in ("lqr", "sensitivity"):
        mpc = BarrierMPC(MPCConfig(warm_start=mode))
        res = [mpc.control(y) for y in meas]
        runs[mode] = (np.array([r.u for r in res]), np.array([r.solve.iterations for r in res]))
        assert all(r.solve.success for r in res)
    np.testing.assert_allclose(runs["sensitivity"][0], runs["lqr"][0], rtol=0, atol=1e-7)
    assert runs["sensitivity"][1].mean() < runs["lqr"][1].mean() - 0.2


def test_stored_gains_are_the_riccati_gains_shifted_with_the_plan(rng):
    mpc = BarrierMPC(MPCConfig(warm_start="sensitivity"))
    x = random_state(mpc.config, rng)
    mpc.control(x)
    K = mpc._K.copy()
    assert mpc._mem[kn.M_HAS_GAIN] == 1 and np.isfinite(K).all() and np.abs(K).max() > 0
    np.testing.assert_array_equal(mpc._SK, K)
    mpc.control(x, elapsed=mpc.config.dt)  # one stage later: the gains move with the plan
    np.testing.assert_array_equal(mpc._GK[:-1], K[1:])
    np.testing.assert_array_equal(mpc._GK[-1], K[-1])
    with pytest.raises(ValueError, match="MPCConfig.warm_start"):
        MPCConfig(warm_start="cold")


@pytest.mark.parametrize("shift", ["time", "stage"])
def test_sensitivity_start_numpy_twin_in_closed_loop(shift, rng):
    cfg = MPCConfig(warm_start="sensitivity", shift=shift)
    a, b = BarrierMPC(cfg), BarrierMPC(cfg, backend="numpy")
    x = random_state(cfg, rng)
    for k in range(12):
        y = x + rng.normal(0, 0.05, 9)
        ra, rb = a.control(y, elapsed=0.05 * (1 + k % 3)), b.control(y, elapsed=0.05 * (1 + k % 3))
        assert ra.reason is rb.reason and ra.solve.iterations == rb.solve.iterations
        np.testing.assert_allclose(ra.u, rb.u, rtol=0, atol=1e-12)
        x = a.advance(x, ra.u)
