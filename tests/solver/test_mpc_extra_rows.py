"""Extra per-stage rows on the position error (``solve/control(…, extra_rows=(N, k, 3), extra_b=(N, k))``,
docs/solver.md): the oracle, the kernels against their twins, phase I from a start outside a row, the
problem without rows unchanged bit for bit, and the checks of the arguments."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, FallbackReason, MPCConfig, SolveStatus
from fovmpc.model import POS
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref
from tests.solver._problems import moving_case, random_state

pytest.importorskip("cvxpy")
from fovmpc.solver.oracle import solve_barrier_cvxpy  # noqa: E402


def _near_plan_rows(plan: np.ndarray, k: int, rng: np.random.Generator, gap: tuple[float, float] = (0.02, 0.3),
                    ) -> tuple[np.ndarray, np.ndarray]:
    """k rows per stage whose planes pass ``gap`` m (uniform) beyond the plan's positions ``plan`` (N, 3):
    the plan is strictly inside and the rows push on it (active-ish). Random unit normals, some scaled (a
    row's scale must not matter to the solution's feasibility, only to its weight)."""
    n = plan.shape[0]
    g = rng.normal(size=(n, k, 3))
    g /= np.linalg.norm(g, axis=2, keepdims=True)
    g *= rng.uniform(0.5, 2.0, (n, k, 1))
    b = np.einsum("ijk,ik->ij", g, plan) + rng.uniform(*gap, (n, k)) * np.linalg.norm(g, axis=2)
    return np.ascontiguousarray(g), np.ascontiguousarray(b)


def _oracle_check(cfg: MPCConfig, mpc: BarrierMPC, x0: np.ndarray, rows: np.ndarray, b: np.ndarray,
                  **kw: np.ndarray) -> float:
    """Solve with both; they agree on feasibility, and to 1e-6 when feasible. Returns the error."""
    res = mpc.solve(x0, extra_rows=rows, extra_b=b, **kw)
    U, X, status = solve_barrier_cvxpy(cfg, x0, extra_rows=rows, extra_b=b, **kw)
    if res.status is SolveStatus.INFEASIBLE:
        assert status != "optimal", status
        return 0.0
    assert res.status is SolveStatus.SOLVED, res.status
    assert status == "optimal", status
    np.testing.assert_allclose(res.inputs, U, atol=1e-6, rtol=0)
    np.testing.assert_allclose(res.states, X, atol=1e-6, rtol=0)
    assert (b - np.einsum("ijk,ik->ij", rows, res.states[:, POS])).min() > 0.0  # strictly inside the rows
    return float(max(np.abs(res.inputs - U).max(), np.abs(res.states - X).max()))


@pytest.mark.parametrize("barrier", ["recentred", "paper"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_rows_near_the_plan_agree_with_clarabel(barrier: str, k: int) -> None:
    cfg = MPCConfig(barrier=barrier)
    rng = np.random.default_rng(3000 + 10 * k + (barrier == "paper"))
    mpc, plain = BarrierMPC(cfg, max_extra_rows=3), BarrierMPC(cfg)
    moved = 0
    for j in range(4):
        x0 = random_state(cfg, rng, near_edge=0.05 if j == 3 else None)
        free = plain.solve(x0)
        rows, b = _near_plan_rows(free.states[:, POS], k, rng)
        _oracle_check(cfg, mpc, x0, rows, b)
        moved += np.abs(mpc.solve(x0, extra_rows=rows, extra_b=b).inputs - free.inputs).max() > 1e-2
    assert moved >= 3  # the rows change the plan: the agreement is not vacuous


def test_rows_with_a_turning_camera_tightening_and_targets_agree_with_clarabel() -> None:
    cfg = MPCConfig()
    rng = np.random.default_rng(3050)
    mpc = BarrierMPC(cfg, max_extra_rows=2)
    for _ in range(3):
        x0, w, th = moving_case(cfg, rng, near_edge=0.05)
        u_ref = rng.uniform(-1.0, 1.0, (cfg.horizon, 3))
        free = mpc.solve(x0, w, heading=th, u_ref=u_ref)
        rows, b = _near_plan_rows(free.states[:, POS], 2, rng)
        _oracle_check(cfg, mpc, x0, rows, b, w=w, heading=th, u_ref=u_ref)


@settings(max_examples=10, deadline=None, derandomize=True, database=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.integers(1, 3),
    gap=st.floats(0.01, 1.0),
    barrier=st.sampled_from(["recentred", "paper"]),
)
def test_hypothesis_row_data_agrees_with_clarabel(seed: int, k: int, gap: float, barrier: str) -> None:
    cfg = MPCConfig(barrier=barrier, horizon=6)
    rng = np.random.default_rng(seed)
    x0 = random_state(cfg, rng)
    free = BarrierMPC(cfg).solve(x0)
    rows, b = _near_plan_rows(free.states[:, POS], k, rng, gap=(0.5 * gap, gap))
    _oracle_check(cfg, BarrierMPC(cfg, max_extra_rows=3), x0, rows, b)


def test_set_extra_rows_kernel_and_twin_agree(rng) -> None:
    n, m, k = 10, 6, 3
    G0, b0 = rng.normal(size=(n, m + k, 3)), rng.normal(size=(n, m + k))
    rows, b = rng.normal(size=(n, k, 3)), rng.normal(size=(n, k))
    Ga, ba, Gb, bb = G0.copy(), b0.copy(), G0.copy(), b0.copy()
    assert kn.set_extra_rows(rows, b, m, Ga, ba) == 0 == ref.set_extra_rows(rows, b, m, Gb, bb)
    np.testing.assert_array_equal(Ga, Gb)
    np.testing.assert_array_equal(ba, bb)
    np.testing.assert_array_equal(Ga[:, :m], G0[:, :m])  # the field-of-view rows untouched
    np.testing.assert_array_equal(Ga[:, m:], rows)
    np.testing.assert_array_equal(ba[:, m:], b)
    for code, (r, c) in ((1, (np.where(rows > 1.0, np.nan, rows), b)), (2, (rows, np.where(b > 1.0, np.inf, b))),
                         (3, (np.concatenate([rows[:, :2], np.zeros((n, 1, 3))], axis=1), b))):
        G1, b1 = G0.copy(), b0.copy()
        assert kn.set_extra_rows(r, c, m, G1, b1) == code == ref.set_extra_rows(r, c, m, G1, b1)
        np.testing.assert_array_equal(G1, G0)  # nothing written
        np.testing.assert_array_equal(b1, b0)


@pytest.mark.parametrize("line_search", ["feasible", "paper"])
def test_numba_and_numpy_twins_agree_with_rows(line_search: str) -> None:
    """Solve and the closed-loop step (warm start, restart) with rows, a turning camera and tightening."""
    cfg = MPCConfig(line_search=line_search)
    rng = np.random.default_rng(3100 + (line_search == "paper"))
    nb, npy, plain = (BarrierMPC(cfg, max_extra_rows=3), BarrierMPC(cfg, backend="numpy", max_extra_rows=3),
                      BarrierMPC(cfg))
    for j in range(4):
        x0, w, th = moving_case(cfg, rng, near_edge=0.05 if j % 2 else None)
        rows, b = _near_plan_rows(plain.solve(x0, w, heading=th).states[:, POS], 1 + j % 3, rng)
        a, c = (mpc.solve(x0, w, heading=th, extra_rows=rows, extra_b=b) for mpc in (nb, npy))
        assert a.status == c.status and a.iterations == c.iterations
        np.testing.assert_allclose(a.inputs, c.inputs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.states, c.states, rtol=1e-12, atol=1e-12)
    for mpc in (nb, npy):
        mpc.reset()
    x = random_state(cfg, np.random.default_rng(3110))
    tighten = np.full(6, 0.05)
    for t in range(12):
        rows, b = _near_plan_rows(plain.solve(x).states[:, POS], 1 + t % 3, rng, gap=(0.1, 0.4))
        kw = dict(extra_rows=rows, extra_b=b, tighten=tighten if t % 4 == 1 else None)
        a, c = nb.control(x, **kw), npy.control(x, **kw)
        assert a.reason == c.reason and a.solve.status == c.solve.status
        np.testing.assert_allclose(a.u, c.u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.solve.states, c.solve.states, rtol=1e-12, atol=1e-12)
        x = nb.advance(x, a.u)


def _control_run(mpc: BarrierMPC, seed: int, rows_at: set[int] | None = None) -> list[np.ndarray]:
    """A closed loop with changing options (tightening, heading, target, a shove that needs phase I) and,
    at the steps in ``rows_at``, a solve with extra rows in between; the raw outputs of every step."""
    cfg = mpc.config
    rng, rows_rng = np.random.default_rng(seed), np.random.default_rng(seed + 1)
    x = random_state(cfg, rng)
    out = []
    for t in range(16):
        if rows_at and t in rows_at:  # a call with rows, then without: nothing of it may remain
            r = rows_rng.normal(size=(cfg.horizon, 2, 3))
            mpc.solve(x, extra_rows=r, extra_b=np.einsum("ijk,k->ij", r, x[POS]) + 1.0)
        opts = {}
        if t % 5 == 1:
            opts["tighten"] = np.full(6, 0.05)
        if t % 7 == 2:
            opts["heading"] = moving_case(cfg, rng)[2]
        if t % 6 == 3:
            opts["u_ref"] = rng.uniform(-1, 1, 3)
        xin = x.copy()
        if t == 9:
            xin[0] += 6.0  # outside the view: phase I, recovery
        res = mpc.control(xin, rng.uniform(-0.1, 0.1, 9), **opts)
        out.append(np.concatenate([res.u, res.solve.inputs.ravel(), res.solve.states.ravel(),
                                   res.solve.duals.ravel(), [res.solve.residual, res.solve.iterations,
                                                                   int(res.solve.status), int(res.reason)]]))
        x = mpc.advance(x, res.u)
        s = mpc.solve(x0 := random_state(cfg, rng, near_edge=0.05))
        out.append(np.concatenate([s.inputs.ravel(), s.states.ravel(), x0]))
    return out


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("preset", ["default", "paper", "highs"])
def test_without_rows_the_solver_is_unchanged_bit_for_bit(backend: str, preset: str) -> None:
    """Room for extra rows (m_max = 3), unused or used and then cleared, changes nothing: the same outputs
    to the bit as m_max = 0 (whose arithmetic is the solver's before extra rows)."""
    cfg = {"default": MPCConfig(), "paper": MPCConfig.paper(), "highs": MPCConfig(phase1="highs")}[preset]
    runs = [_control_run(BarrierMPC(cfg, backend, max_extra_rows=mx), 3200, rows) for mx, rows in
            ((0, None), (3, None), (3, {2, 9, 10}))]
    for other in runs[1:]:
        assert len(other) == len(runs[0])
        for a, b in zip(runs[0], other):
            np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))


def test_unused_room_does_not_matter(rng) -> None:
    """k rows with room for 3 give the answers of k rows with room for k, bit for bit."""
    cfg = MPCConfig()
    x0 = random_state(cfg, rng)
    free = BarrierMPC(cfg).solve(x0)
    rows, b = _near_plan_rows(free.states[:, POS], 2, rng)
    a = BarrierMPC(cfg, max_extra_rows=3).solve(x0, extra_rows=rows, extra_b=b)
    c = BarrierMPC(cfg, max_extra_rows=2).solve(x0, extra_rows=rows, extra_b=b)
    np.testing.assert_array_equal(a.inputs, c.inputs)
    np.testing.assert_array_equal(a.states, c.states)


def test_rows_are_not_recentred_and_live_in_the_data_group(rng) -> None:
    """The linear term is the construction's with rows set; the rows sit after the field-of-view rows of
    every stage in the data group's ``G``/``bx`` (the active prefix), with k in ``ipar``."""
    cfg = MPCConfig()
    mpc, fresh = BarrierMPC(cfg, max_extra_rows=3), BarrierMPC(cfg, max_extra_rows=3)
    x0 = random_state(cfg, rng)
    rows, b = _near_plan_rows(fresh.solve(x0).states[:, POS], 2, rng)
    mpc.solve(x0, extra_rows=rows, extra_b=b, heading=np.full(cfg.horizon, 0.3))
    lay, data = mpc.layout, mpc.problem.data
    assert lay.capacity == 9 and lay.data["G"].shape == (cfg.horizon, 9, 3)
    assert mpc.problem.ipar[kn.I_XROWS] == 2 and mpc.problem.ipar[kn.I_XMAX] == 3
    n, m = cfg.horizon, 6
    G = lay.data.view(data, "G").reshape(-1)[: n * (m + 2) * 3].reshape(n, m + 2, 3)
    bx = lay.data.view(data, "bx").reshape(-1)[: n * (m + 2)].reshape(n, m + 2)
    np.testing.assert_array_equal(G[:, m:], rows)
    np.testing.assert_array_equal(bx[:, m:], b)
    np.testing.assert_array_equal(bx[:, :m], np.broadcast_to(mpc.b_x, (n, m)))
    turned = BarrierMPC(cfg)
    turned.solve(x0, heading=np.full(cfg.horizon, 0.3))
    np.testing.assert_array_equal(G[:, :m], turned.layout.data.view(turned.problem.data, "G"))
    np.testing.assert_array_equal(lay.data.view(data, "lin"), turned.layout.data.view(turned.problem.data, "lin"))
    # the objective counts the rows with their plain barrier
    res = mpc.solve(x0, extra_rows=rows, extra_b=b)
    s = b - np.einsum("ijk,ik->ij", rows, res.states[:, POS])
    mpc_none = BarrierMPC(cfg)
    assert mpc.objective(x0, res) == pytest.approx(mpc_none.objective(x0, res) - cfg.mu_x * np.log(s).sum(),
                                                   rel=1e-12)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("phase1", ["ipm", "highs"])
def test_phase_one_from_a_start_outside_a_row(backend: str, phase1: str) -> None:
    """At rest 1 m off the reference in x, with the half-space e_x ≥ 0.8 from stage 5 on: the tracked start
    heads for the reference and leaves it, so phase I (its LP with the extra rows) supplies a start; the
    answer agrees with Clarabel. With e_x ≥ 3 from stage 0 nothing is feasible: phase I proves it and the
    closed loop flies the least violating plan (towards the plane)."""
    cfg = MPCConfig(phase1=phase1)
    n = cfg.horizon
    mpc = BarrierMPC(cfg, backend, max_extra_rows=1)
    x0 = np.zeros(9)
    x0[0] = 1.0
    rows = np.zeros((n, 1, 3))
    rows[:, 0, 0] = -1.0
    b = np.where(np.arange(n) >= 5, -0.8, 10.0)[:, None]
    res = mpc.solve(x0, extra_rows=rows, extra_b=b)
    assert res.phase1 and res.status is SolveStatus.SOLVED
    assert res.states[:, 0].min() > 0.8 - 1e-12 or (res.states[5:, 0] > 0.8).all()
    _oracle_check(cfg, mpc, x0, rows, b)
    far = np.full((n, 1), -3.0)
    bad = mpc.solve(x0, extra_rows=rows, extra_b=far)
    assert bad.phase1 and bad.status is SolveStatus.INFEASIBLE
    step = mpc.control(x0, extra_rows=rows, extra_b=far)
    assert step.reason is FallbackReason.RECOVERY and step.solve.phase1
    assert step.u[0] > 1.0  # the least violating plan accelerates towards the plane
    ok = mpc.control(x0, extra_rows=rows, extra_b=b)
    assert ok.reason is FallbackReason.NONE and ok.solve.phase1 and ok.solve.status is SolveStatus.SOLVED
    assert (b - np.einsum("ijk,ik->ij", rows, ok.solve.states[:, POS])).min() > 0.0


def test_a_stored_plan_outside_the_new_rows_is_not_the_start(rng) -> None:
    """The warm start must be strictly inside this call's rows: a row that cuts the stored plan sends the
    step to phase I (in the kernel), and its plan is inside the row."""
    cfg = MPCConfig()
    n = cfg.horizon
    mpc = BarrierMPC(cfg, max_extra_rows=1)
    x = np.zeros(9)
    x[0] = 0.5
    first = mpc.control(x)
    assert first.solve.status is SolveStatus.SOLVED
    rows = np.zeros((n, 1, 3))
    rows[:, 0, 0] = -1.0
    b = np.full((n, 1), -0.45)  # e_x ≥ 0.45: the stored plan heads below it
    assert (first.solve.states[:, 0] < 0.45).any()
    x1 = mpc.advance(x, first.u)
    step = mpc.control(x1, extra_rows=rows, extra_b=b)
    assert step.solve.phase1 and step.solve.status is SolveStatus.SOLVED and step.reason is FallbackReason.NONE
    assert step.solve.states[:, 0].min() > 0.45


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_bad_rows_are_one_line_errors_and_leave_no_rows(backend: str, rng) -> None:
    cfg = MPCConfig()
    n = cfg.horizon
    mpc, fresh = BarrierMPC(cfg, backend, max_extra_rows=2), BarrierMPC(cfg, backend)
    x0 = random_state(cfg, rng)
    good_r, good_b = _near_plan_rows(fresh.solve(x0).states[:, POS], 2, rng)
    nan_r = good_r.copy()
    nan_r[3, 1, 2] = np.nan
    inf_b = good_b.copy()
    inf_b[0, 0] = np.inf
    zero_r = good_r.copy()
    zero_r[4, 0] = 0.0
    cases = [
        (good_r[:-1], good_b[:-1], "extra_rows must have shape"),
        (np.zeros((n, 3, 3)) + 1.0, np.zeros((n, 3)), "max_extra_rows = 2"),
        (good_r[:, :, :2], good_b, "extra_rows must have shape"),
        (good_r, good_b[:, :1], "extra_b must have shape"),
        (nan_r, good_b, "extra_rows must be finite"),
        (good_r, inf_b, "extra_b must be finite"),
        (zero_r, good_b, "extra_rows must be finite and nonzero"),
        (good_r, None, "extra_rows needs extra_b"),
        (None, good_b, "extra_b needs extra_rows"),
        ("north", good_b, "extra_rows must be an array"),
        (good_r, {"b": 1}, "extra_b must be an array"),
    ]
    for r, c, match in cases:
        for call in (mpc.solve, mpc.control):
            mpc.solve(x0, extra_rows=good_r, extra_b=good_b)  # rows set before the bad call
            with pytest.raises(ValueError, match=match) as e:
                call(x0, extra_rows=r, extra_b=c)
            assert "\n" not in str(e.value)
            assert mpc.problem.ipar[kn.I_XROWS] == 0  # no rows left
    # after the errors the controller still works, and without rows it is the plain one, bit for bit
    a, c = mpc.solve(x0), fresh.solve(x0)
    np.testing.assert_array_equal(a.inputs, c.inputs)
    np.testing.assert_array_equal(a.states, c.states)
    with pytest.raises(ValueError, match="max_extra_rows = 0"):
        fresh.solve(x0, extra_rows=good_r, extra_b=good_b)
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="max_extra_rows must be an integer"):
            BarrierMPC(cfg, max_extra_rows=bad)


def test_control_into_takes_the_rows_too(rng) -> None:
    cfg = MPCConfig()
    a, c = BarrierMPC(cfg, max_extra_rows=2), BarrierMPC(cfg, max_extra_rows=2)
    x = random_state(cfg, rng)
    rows, b = _near_plan_rows(BarrierMPC(cfg).solve(x).states[:, POS], 2, rng)
    u = np.zeros(3)
    for _ in range(5):
        reason = a.control_into(u, x, extra_rows=rows, extra_b=b)
        res = c.control(x, extra_rows=rows, extra_b=b)
        assert reason is res.reason
        np.testing.assert_array_equal(u, res.u)
        x = a.advance(x, u)
