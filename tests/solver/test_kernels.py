"""The numba kernels against their NumPy twins, and the Newton step against a dense KKT solve."""

import numpy as np
import pytest

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref

from tests.solver._problems import random_state, workspace_args


def _point(mpc: BarrierMPC, rng: np.random.Generator):
    """A strictly feasible, dynamically inconsistent point with random multipliers."""
    n = mpc.N
    cfg = mpc.config
    U = rng.uniform(0.6 * cfg.u_min, 0.6 * cfg.u_max, (n, 3))
    X = np.stack([random_state(cfg, rng) for _ in range(n)])
    V = rng.normal(0, 1, (n, 9))
    x0 = random_state(cfg, rng)
    w = rng.normal(0, 0.01, (n, 9))  # per-stage disturbance ω_i
    return x0, w, U, X, V


def _buffers(n, m):
    return [np.empty((n, 3)), np.empty((n, 9)), np.empty((n, 9)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, m))]


CONFIGS = [
    MPCConfig(),
    MPCConfig(barrier="paper"),
    MPCConfig(horizon=4, mu_x=1.0, mu_u=0.1),
    MPCConfig(horizon=17, Q=np.eye(9) + 0.1, dt=0.05),
]
IDS = ["table1", "table1-paper", "N4", "denseQ"]


@pytest.mark.parametrize("cfg", CONFIGS, ids=IDS)
def test_evaluate_twin(cfg, rng):
    mpc = BarrierMPC(cfg)
    dyn, Q2, R2, G, bx, ubox, lin = workspace_args(mpc)
    for _ in range(5):
        x0, w, U, X, V = _point(mpc, rng)
        a, b = _buffers(mpc.N, 6), _buffers(mpc.N, 6)
        ra = kn.evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, cfg.mu_x, cfg.mu_u, *a)
        rb = ref.evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, cfg.mu_x, cfg.mu_u, *b)
        assert ra == pytest.approx(rb, rel=1e-13)
        for p, q in zip(a, b):
            np.testing.assert_allclose(p, q, rtol=1e-12, atol=1e-12)


def test_evaluate_is_nan_outside_domain(rng):
    mpc = BarrierMPC()
    cfg = mpc.config
    dyn, Q2, R2, G, bx, ubox, lin = workspace_args(mpc)
    x0, w, U, X, V = _point(mpc, rng)
    for which in ("state", "input"):
        Xb, Ub = X.copy(), U.copy()
        if which == "state":
            Xb[3, 0] = 5.0  # beyond the x face
        else:
            Ub[2, 1] = cfg.u_max[1] + 1e-9
        for k in (kn, ref):
            buf = _buffers(mpc.N, 6)
            res = k.evaluate(x0, w, Ub, Xb, V, dyn, Q2, R2, G, bx, ubox, lin, cfg.mu_x, cfg.mu_u, *buf)
            assert np.isnan(res)
            assert not kn.strictly_inside(Ub, Xb, G, bx, ubox)
            assert not ref.strictly_inside(Ub, Xb, G, bx, ubox)


def _dense_kkt(mpc: BarrierMPC, slo, shi, sx):
    """Φ and M of Eq. (11), assembled densely in the decision order z = [u_0, x_1, …, u_{N−1}, x_N]."""
    n = mpc.N
    cfg = mpc.config
    A, B = mpc.model.A, mpc.model.B
    nz = 12 * n
    phi = np.zeros((nz, nz))
    M = np.zeros((9 * n, nz))
    f_x = mpc.f_x
    for i in range(n):
        iu, ix = 12 * i, 12 * i + 3
        phi[iu : iu + 3, iu : iu + 3] = 2 * cfg.R + cfg.mu_u * np.diag(1 / slo[i] ** 2 + 1 / shi[i] ** 2)
        phi[ix : ix + 9, ix : ix + 9] = 2 * cfg.Q + cfg.mu_x * f_x.T @ np.diag(1 / sx[i] ** 2) @ f_x
        M[9 * i : 9 * i + 9, iu : iu + 3] = -B
        M[9 * i : 9 * i + 9, ix : ix + 9] = np.eye(9)
        if i > 0:
            M[9 * i : 9 * i + 9, ix - 12 : ix - 3] = -A
    return phi, M


@pytest.mark.parametrize("cfg", CONFIGS, ids=IDS)
def test_direction_solves_the_kkt_system(cfg, rng):
    mpc = BarrierMPC(cfg)
    n = mpc.N
    dyn, Q2, R2, G, bx, ubox, lin = workspace_args(mpc)
    x0, w, U, X, V = _point(mpc, rng)
    ru, rx, rp, slo, shi, sx = buf = _buffers(n, 6)
    kn.evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, cfg.mu_x, cfg.mu_u, *buf)
    out_nb = [np.zeros((n, 3)), np.zeros((n, 9)), np.zeros((n, 9))]
    out_np = [np.zeros((n, 3)), np.zeros((n, 9)), np.zeros((n, 9))]
    work = [np.zeros((n, 3, 9)), np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((9, 9)), np.zeros((9, 9)), np.zeros(96)]
    kn.direction(dyn, Q2, R2, G, cfg.mu_x, cfg.mu_u, slo, shi, sx, ru, rx, rp, *out_nb, *work)
    ref.direction(dyn, Q2, R2, G, cfg.mu_x, cfg.mu_u, slo, shi, sx, ru, rx, rp, *out_np)
    for p, q in zip(out_nb, out_np):
        np.testing.assert_allclose(p, q, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(q).max()))
    # independent check: the dense KKT system of Eq. (11)
    phi, M = _dense_kkt(mpc, slo, shi, sx)
    kkt = np.block([[phi, M.T], [M, np.zeros((9 * n, 9 * n))]])
    rd = np.concatenate([np.concatenate([ru[i], rx[i]]) for i in range(n)])
    rhs = -np.concatenate([rd, rp.reshape(-1)])
    sol = np.linalg.solve(kkt, rhs)
    dz = np.concatenate([np.concatenate([out_nb[0][i], out_nb[1][i]]) for i in range(n)])
    scale = np.abs(sol).max()
    np.testing.assert_allclose(dz, sol[: 12 * n], atol=1e-9 * scale)
    np.testing.assert_allclose(out_nb[2].reshape(-1), sol[12 * n :], atol=1e-9 * scale)


def test_simulate_twin(rng):
    mpc = BarrierMPC(MPCConfig(horizon=12))
    U = rng.normal(0, 1, (12, 3))
    x0 = rng.normal(0, 1, 9)
    w = rng.normal(0, 0.1, (12, 9))
    a, b = np.empty((12, 9)), np.empty((12, 9))
    kn.simulate(x0, w, U, mpc._dyn, a)
    ref.simulate(x0, w, U, mpc._dyn, b)
    np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)
    x = x0
    for i in range(12):
        x = mpc.model.step(x, U[i], w[i])
        np.testing.assert_allclose(a[i], x, atol=1e-13)


@pytest.mark.parametrize("line_search", ["feasible", "paper"])
@pytest.mark.parametrize("near", [None, 0.02])
def test_newton_twin(line_search, near, rng):
    cfg = MPCConfig(line_search=line_search)
    nb, npy = BarrierMPC(cfg), BarrierMPC(cfg, backend="numpy")
    for _ in range(4):
        x0 = random_state(cfg, rng, near_edge=near)
        w = np.zeros(9)
        w[[1, 4, 7]] = rng.uniform(-0.05, 0.05, 3)
        a, b = nb.solve(x0, w), npy.solve(x0, w)
        assert a.status == b.status and a.iterations == b.iterations and a.backtracks == b.backtracks
        np.testing.assert_allclose(a.inputs, b.inputs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.states, b.states, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.duals, b.duals, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(b.duals).max()))


@pytest.mark.parametrize("cold, use_gk", [(False, False), (True, False), (False, True)])
def test_track_twin_and_convergence(cold, use_gk, rng):
    mpc = BarrierMPC(MPCConfig(horizon=30))
    n = 30
    Ug = rng.uniform(-1, 1, (n, 3))
    Xg = np.stack([random_state(mpc.config, rng) for _ in range(n)]) * 0.1
    x0 = random_state(mpc.config, rng)
    xg0 = x0 + rng.normal(0, 0.3, 9)
    GK = np.repeat(-mpc._Kfb[None], n, axis=0) * rng.uniform(0.5, 1.5, (n, 1, 1))  # stage-varying gains
    outs = []
    for k in (kn, ref):
        Uo, Xo = np.zeros((n, 3)), np.zeros((n, 9))
        k.track(x0, np.zeros((n, 9)), Ug, Xg, xg0, cold, mpc.u_hover, mpc._uin, mpc._dyn, mpc._Kfb, GK, use_gk, Uo, Xo)
        outs.append((Uo, Xo))
    np.testing.assert_allclose(outs[0][0], outs[1][0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(outs[0][1], outs[1][1], rtol=1e-12, atol=1e-12)
    Uo, Xo = outs[0]
    # dynamically consistent, inputs inside the box
    x = x0
    for i in range(n):
        x = mpc.model.step(x, Uo[i])
        np.testing.assert_allclose(Xo[i], x, atol=1e-12)
    assert np.all(Uo >= mpc._uin[0]) and np.all(Uo <= mpc._uin[1])
    if cold:  # the LQR law brings position and velocity toward the reference (3 s here)
        pv = [0, 1, 3, 4, 6, 7]
        assert np.linalg.norm(Xo[-1, pv]) < 0.5 * np.linalg.norm(x0[pv])


def test_long_horizon_closed_loop_rarely_needs_phase_one():
    """Tracking the shifted guess keeps the start inside where plain forward simulation drifts out."""
    from fovmpc.runs.model_plant import run_model

    meas = run_model(MPCConfig(), 200, seed=0).mpc_state
    mpc = BarrierMPC(MPCConfig(horizon=100))
    phase1 = sum(mpc.control(y).solve.phase1 for y in meas)
    assert phase1 == 0


@pytest.mark.parametrize("cfg", [CONFIGS[0], CONFIGS[2]], ids=["table1", "N4"])
def test_diagonal_weights_skip_exact_zeros(cfg, rng):
    """evaluate and direction with ``diag`` (the zero products of diagonal Q, R skipped) equal the general
    loops bit for bit, and BarrierMPC sets the flag only for diagonal weights."""
    mpc = BarrierMPC(cfg)
    assert mpc._ipar[kn.I_DIAG] == 1
    assert BarrierMPC(CONFIGS[3])._ipar[kn.I_DIAG] == 0  # a full Q takes the general loops
    dyn, Q2, R2, G, bx, ubox, lin = workspace_args(mpc)
    n = mpc.N
    for _ in range(5):
        x0, w, U, X, V = _point(mpc, rng)
        a, b = _buffers(n, 6), _buffers(n, 6)
        ra = kn.evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, cfg.mu_x, cfg.mu_u, *a, True)
        rb = kn.evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, cfg.mu_x, cfg.mu_u, *b, False)
        assert ra == rb
        for p, q in zip(a, b):
            np.testing.assert_array_equal(p, q)
        out = [[np.empty((n, 3)), np.empty((n, 9)), np.empty((n, 9))] for _ in range(2)]
        work = [[np.empty((n, 3, 9)), np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((9, 9)), np.empty((9, 9)),
                 np.empty(96)] for _ in range(2)]
        ru, rx, rp, slo, shi, sx = a
        for o, wk, diag in zip(out, work, (True, False)):
            kn.direction(dyn, Q2, R2, G, cfg.mu_x, cfg.mu_u, slo, shi, sx, ru, rx, rp, *o, *wk, diag)
        for p, q in zip(out[0] + work[0][:1], out[1] + work[1][:1]):
            np.testing.assert_array_equal(p, q)


def _closed_loop_calls(steps: int, rng: np.random.Generator):
    """Seeded per-step arguments of ``control``: states near the faces and outside one, a per-stage or held ``w``, a
    time-based shift, face tightening and a turning camera now and then."""
    cfg = MPCConfig(horizon=8)
    calls = []
    for k in range(steps):
        x = random_state(cfg, rng, near_edge=0.05 if k % 7 == 3 else -0.05 if k % 13 == 6 else None)
        kw: dict = {}
        if k % 3 == 1:
            kw["w"] = rng.normal(0, 0.01, (8, 9))
        elif k % 3 == 2:
            kw["w"] = rng.normal(0, 0.01, 9)
        if k % 4 == 1:
            kw["elapsed"] = float(rng.uniform(0.5, 2.5) * cfg.dt)
        if k % 5 == 2:
            kw["tighten"] = rng.uniform(0.0, 0.05, (8, 6))
        if k % 6 == 4:
            kw["heading"] = np.linspace(0.0, 0.3, 8)
        calls.append((x, kw))
    return cfg, calls


@pytest.mark.parametrize("warm", ["lqr", "sensitivity"])
def test_packed_step_equals_the_argument_list_step(warm, rng):
    """control_packed (BarrierMPC's call: six arguments) equals control_step with its 35 arrays, bit for
    bit, in every buffer, through shifts, tightening, headings, per-stage w and the rare phase-I step."""
    cfg, calls = _closed_loop_calls(40, rng)
    cfg = MPCConfig(horizon=8, warm_start=warm)
    a, b = BarrierMPC(cfg), BarrierMPC(cfg)
    assert a._step[0] is kn.control_packed
    b._step = (kn.control_step, b._step_args)  # the same buffers, passed one by one
    for x, kw in calls:
        ra, rb = a.control(x, **kw), b.control(x, **kw)
        np.testing.assert_array_equal(ra.solve._snap, rb.solve._snap)
        assert (ra.reason, ra.plan_age, ra.solve.status, ra.solve.iterations) == (
            rb.reason, rb.plan_age, rb.solve.status, rb.solve.iterations)
        for name in ("_fw", "_mem", "_fmem", "_SU", "_SX", "_SK", "_GK", "_PLAN", "_out_i"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize("recovery", ["phase1", "plan"])
def test_phase_one_in_the_kernel_equals_the_python_path(recovery):
    """control_step runs phase I itself (kernels.phase_one: lp.ipm, then Algorithm 1, the restart mechanism
    and the recovery plan); handing the step back to BarrierMPC._finish_step instead (ipar[I_PHASE1] = 0,
    the path of phase1="highs") gives the same results, bit for bit, on a loop with pushes through the faces."""
    from fovmpc.bench import loop as lp_loop
    from fovmpc.bench.active import KICKS

    flown = MPCConfig(warm_start="sensitivity")  # the states of the bench's active loop, replayed by both
    rec = lp_loop.closed_loop(BarrierMPC(flown), 120, 0, pushes=lp_loop.face_pushes(flown, 120, **KICKS))
    cfg = MPCConfig(warm_start="sensitivity", recovery=recovery)
    a, b = BarrierMPC(cfg), BarrierMPC(cfg)
    b._ipar[kn.I_PHASE1] = 0
    ran = 0
    reasons = set()
    for x in rec.measured:
        ra, rb = a.control(x), b.control(x)
        np.testing.assert_array_equal(ra.solve._snap, rb.solve._snap)
        assert (ra.reason, ra.plan_age, ra.solve.status, ra.solve.iterations, ra.solve.phase1) == (
            rb.reason, rb.plan_age, rb.solve.status, rb.solve.iterations, rb.solve.phase1)
        for name in ("_mem", "_fmem", "_SU", "_SX", "_SK", "_PLAN"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        ran += ra.solve.phase1
        reasons.add(ra.reason.name)
    assert ran >= 10  # the pushes make phase I run, and (below) find no strictly feasible plan
    if recovery == "phase1":
        assert "RECOVERY" in reasons
    else:
        assert "RECOVERY" not in reasons and "SOLVER_FAILED" in reasons


def test_packed_step_twin_and_layout(rng):
    """reference.control_packed on a copy of the packed buffers agrees with the kernel to 1e-12, and the
    packed shapes are those of the controller's buffer layout."""
    cfg, calls = _closed_loop_calls(12, rng)
    mpc = BarrierMPC(cfg)
    shapes = kn.packed_shapes(mpc.N, mpc._m)
    assert all(shapes[name] == shape for name, (shape, _) in mpc._state_layout().items())
    step, (fb, ib, fo, io) = mpc._step
    for x, kw in calls:
        if "w" in kw or "heading" in kw or "tighten" in kw:
            continue  # the plain step: the twin reads the same problem data
        fb2, ib2 = fb.copy(), ib.copy()
        w0 = mpc._zero_W
        step(x, w0, fb, ib, fo, io)
        ref.control_packed(x, w0, fb2, ib2, fo, io)
        if ib[io[0]] == 1 or ib2[io[0]] == 1:  # iw[0]: the step ran phase I, whose LP twin agrees on t* but
            continue  # not always on the plan (a non-unique optimal face; tests/solver/test_lp.py)
        np.testing.assert_array_equal(ib, ib2)
        o = fo[kn.PACKED_FLOAT.index("fw")] + kn.gain_offset(mpc.N, mpc._m)  # the twin keeps only the gains in fw
        for sl in (slice(0, fo[1]), slice(fo[2], None), slice(o, o + 27 * mpc.N)):  # snap, after fw, gains
            np.testing.assert_allclose(fb[sl], fb2[sl], rtol=1e-12, atol=1e-12)


def test_views_are_reshapes_of_the_same_memory():
    """kernels.view2 / view3 (the hot path's views without numba's reshape helper) give the arrays that
    reshape gives, on the same memory: a write through the view lands in the buffer."""
    from numba import njit

    @njit(cache=False)
    def both(buf, off, a, b, c):
        v2 = kn.view2(buf, off, a, b)
        v3 = kn.view3(buf, off, a, b, c)
        r2 = buf[off : off + a * b].reshape((a, b))
        r3 = buf[off : off + a * b * c].reshape((a, b, c))
        v2[a - 1, b - 1] += 0.5
        return v2.copy(), r2.copy(), v3.copy(), r3.copy()

    buf = np.arange(200.0)
    for off, a, b, c in ((0, 3, 9, 2), (7, 10, 3, 5), (13, 1, 1, 1), (50, 4, 6, 3)):
        before = buf.copy()
        v2, r2, v3, r3 = both(buf, off, a, b, c)
        np.testing.assert_array_equal(v2, r2)
        np.testing.assert_array_equal(v3, r3)
        assert v2.shape == (a, b) and v3.shape == (a, b, c)
        assert buf[off + a * b - 1] == before[off + a * b - 1] + 0.5
        assert np.array_equal(np.delete(buf, off + a * b - 1), np.delete(before, off + a * b - 1))
    ib = np.arange(30, dtype=np.int64)
    np.testing.assert_array_equal(both(ib, 2, 3, 4, 2)[0], ib[2:14].reshape(3, 4))
