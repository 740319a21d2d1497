"""The compiled entry of a call without options (``kernels.fast_entry``, ``BarrierMPC.fast_call``): the same bits
as the checking path and as its NumPy twin, the same one-line errors, and never taken while an earlier call's
options are still in the problem data."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.bench.loop import face_pushes
from fovmpc.runs.model_plant import run_model
from fovmpc.solver import kernels as kn
from fovmpc.solver import reference as ref
from fovmpc.solver.batch import BatchedMPC
from tests.solver._problems import random_state

CONFIGS = {
    "default": MPCConfig(),
    "paper": MPCConfig.paper(),
    "bench": MPCConfig.paper(barrier="recentred", warm_start="sensitivity", phase1_warm=True),
    "highs": MPCConfig(phase1="highs", horizon=8),
}


def _states(cfg: MPCConfig, steps: int = 160, seed: int = 3) -> np.ndarray:
    """Fed-back states of a Sec. IV loop pushed toward the faces (the bench's ``active`` pushes: phase I,
    recovery and the restart mechanism all happen)."""
    return run_model(cfg, steps, seed, noise=0.5, disturbance=1.0, pushes=face_pushes(cfg, steps)).mpc_state


def _read_only(x: np.ndarray) -> np.ndarray:
    y = x.copy()
    y.flags.writeable = False  # not the entry's argument type: the checking path
    return y


@pytest.mark.parametrize("name", CONFIGS)
def test_the_entry_gives_the_checking_paths_bits(name):
    """control_into and control through the compiled entry equal, bit for bit, the same calls through the checking
    path (a read-only state is not the entry's argument type), over a pushed loop with phase I steps; the entry
    was taken (``fast_call``) and the clipped flags agree."""
    cfg = CONFIGS[name]
    X = _states(cfg)
    fast, slow = BarrierMPC(cfg), BarrierMPC(cfg)
    rfast, rslow = BarrierMPC(cfg), BarrierMPC(cfg)
    u0, u1 = np.empty(3), np.empty(3)
    w = np.zeros(9)
    phase1 = 0
    for k, x in enumerate(X):
        assert fast.fast_call[0] is not None and rfast.fast_call[0] is not None
        x = np.ascontiguousarray(x)
        r0 = fast.control_into(u0, x, w if k % 2 else None)
        r1 = slow.control_into(u1, _read_only(x), w if k % 2 else None)
        assert r0 == r1 and np.array_equal(u0, u1) and fast.last_clipped == slow.last_clipped, k
        assert (fast.last_status, fast.last_iterations) == (slow.last_status, slow.last_iterations), k
        c0, c1 = rfast.control(x), rslow.control(_read_only(x))
        assert np.array_equal(c0.solve._snap, c1.solve._snap, equal_nan=True), k
        assert (c0.reason, c0.plan_age, c0.clipped, c0.solve.status, c0.solve.iterations, c0.solve.phase1) == (
            c1.reason, c1.plan_age, c1.clipped, c1.solve.status, c1.solve.iterations, c1.solve.phase1), k
        assert np.array_equal(c0.u, u0), k
        assert fast.last_phase1 == slow.last_phase1 == c0.solve.phase1, k
        phase1 += c0.solve.phase1
    assert phase1 > 0  # the loop exercised phase I (handed back to Python with "highs")


@pytest.mark.parametrize("name", ["default", "bench"])
def test_the_entry_equals_its_numpy_twin(name):
    """``kernels.fast_entry`` and ``reference.control_fast`` on copies of the same packed buffers, step by step over
    a pushed loop, agree on the code, the integer buffer and the floats (1e-12) — but on steps that ran phase I,
    whose LP twin agrees on t* but not always on the plan (tests/solver/test_lp.py)."""
    cfg = CONFIGS[name]
    X = _states(cfg, steps=100)
    a = BarrierMPC(cfg)
    entry, (fb, ib, off) = a.fast_call
    assert entry is not None and BarrierMPC(cfg, backend="numpy").fast_call[0] is None
    iw0 = int(off[5])  # iwork's first entry: iw[0], the step ran phase I
    fo = a.kernel_call[1][2]
    o = fo[kn.PACKED_FLOAT.index("fw")] + kn.gain_offset(a.N, a.f_x.shape[0])
    ua, ub = np.empty(3), np.empty(3)
    compared = 0
    for k, x in enumerate(X):
        x = np.ascontiguousarray(x)
        w = np.zeros(9) if k % 3 else np.full(9, 0.01)
        fb2, ib2 = fb.copy(), ib.copy()
        ca = entry(x, w, ua, fb, ib, off)
        cb = ref.control_fast(x, w, ub, fb2, ib2, off)
        assert ca == cb and ca >= 0, k
        if ib[iw0] == 1 or ib2[iw0] == 1:
            continue
        compared += 1
        np.testing.assert_array_equal(ib, ib2)
        np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-12)
        for sl in (slice(0, fo[1]), slice(fo[2], None), slice(o, o + 27 * a.N)):  # snap, after fw, the gains
            np.testing.assert_allclose(fb[sl], fb2[sl], rtol=1e-12, atol=1e-12)  # (the twin keeps only those in fw)
    assert compared > 50


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), held=st.booleans())
def test_entry_and_twin_agree_on_random_states(seed, held):
    """From a fresh and from a warm controller, on random states and disturbances, the entry and its twin agree."""
    cfg = CONFIGS["default"]
    rng = np.random.default_rng(seed)
    a, b = BarrierMPC(cfg), BarrierMPC(cfg, backend="numpy")
    entry, args_a = a.fast_call
    ua, ub = np.empty(3), np.empty(3)
    for _ in range(3):
        x = random_state(cfg, rng)
        w = rng.normal(0.0, 0.05, 9) if held else np.zeros(9)
        assert entry(x, w, ua, *args_a) == ref.control_fast(x, w, ub, *b.fast_call[1])
        np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-12)


def test_calls_with_options_and_after_them_equal_the_checking_path(rng):
    """Calls with a heading, a tightening, an input target, extra rows or an elapsed time write their options and
    take the entry; the plain calls after them restore the nominal data first; every input equals, bit for bit, a
    controller's that always takes the checking path (read-only states). A call that fails half-way (a valid
    heading, an invalid tightening) leaves nothing behind that the next plain call does not undo."""
    cfg = MPCConfig(horizon=8)
    a, b = BarrierMPC(cfg, max_extra_rows=1), BarrierMPC(cfg, max_extra_rows=1)
    ua, ub = np.empty(3), np.empty(3)
    n = cfg.horizon
    options = [dict(heading=np.linspace(0.0, 0.3, n)), dict(tighten=np.full(a.f_x.shape[0], 0.05)),
               dict(u_ref=np.array([0.1, -0.2, 0.3])), dict(elapsed=0.07),
               dict(extra_rows=np.tile([1.0, 0.0, 0.0], (n, 1, 1)), extra_b=np.full((n, 1), 2.0)),
               dict(heading=np.full(n, 0.1), u_ref=np.array([0.0, 0.1, 0.0]), elapsed=0.05)]
    for opt in options:
        for kw in (opt, {}, {}):
            x = random_state(cfg, rng)
            w = np.full(9, 0.01) if rng.random() < 0.5 else None
            assert a.control_into(ua, x, w, **kw) == b.control_into(ub, _read_only(x), w, **kw), opt
            assert np.array_equal(ua, ub), opt
            assert a.fast_call[0] is not None and b.fast_call[0] is None, opt
            c0, c1 = a.control(x, **kw), b.control(_read_only(x), **kw)
            assert np.array_equal(c0.solve._snap, c1.solve._snap, equal_nan=True), opt
    with pytest.raises(ValueError, match="tighten must be finite"):
        a.control_into(ua, x, heading=np.full(n, 0.2), tighten=np.full(a.f_x.shape[0], np.nan))
    with pytest.raises(ValueError, match="tighten must be finite"):
        b.control_into(ub, _read_only(x), heading=np.full(n, 0.2), tighten=np.full(a.f_x.shape[0], np.nan))
    x = random_state(cfg, rng)
    assert a.control_into(ua, x) == b.control_into(ub, _read_only(x)) and np.array_equal(ua, ub)
    ra, rb = a.solve(x, heading=np.full(n, 0.1)), b.solve(x, heading=np.full(n, 0.1))  # solve's options count too
    assert np.array_equal(ra.inputs, rb.inputs)
    x = random_state(cfg, rng)
    assert a.control_into(ua, x) == b.control_into(ub, _read_only(x)) and np.array_equal(ua, ub)


@pytest.mark.parametrize("call", ["control", "control_into"])
@pytest.mark.parametrize("x, w, u, match", [
    (np.zeros(8), None, np.empty(3), r"x0 must have shape \(9,\), got shape \(8,\)"),
    (np.zeros(9), np.zeros(8), np.empty(3), r"w must have shape \(9,\) or \(10, 9\), got shape \(8,\)"),
    (np.full(9, np.nan), None, np.empty(3), "x0 must be finite"),
    (np.zeros(9), np.full(9, np.inf), np.empty(3), "w must be finite"),
    (np.zeros(9), None, np.empty(2), r"u_out must have shape \(3,\), got shape \(2,\)"),
])
def test_bad_arguments_of_the_entrys_types_get_the_checking_paths_errors(call, x, w, u, match):
    """Arrays of the entry's types but the wrong length, or not finite, are the checking path's one-line errors;
    the controller then goes on as a fresh one would."""
    if call == "control" and u.shape != (3,):
        return
    mpc, fresh = BarrierMPC(), BarrierMPC()
    with pytest.raises(ValueError, match=match):
        mpc.control(x, w) if call == "control" else mpc.control_into(u, x, w)
    x0 = np.zeros(9)
    x0[2] = 0.3
    assert np.array_equal(mpc.control(x0).solve._snap, fresh.control(x0).solve._snap, equal_nan=True)


def test_a_batch_member_never_takes_the_entry():
    """Bound to a batch's buffers the template controller runs the checking path (the entry's buffers are its own);
    the batch still equals separate controllers."""
    cfg = MPCConfig(horizon=8)
    bm = BatchedMPC(cfg, 3)
    member = bm.member(1)
    assert member.fast_call[0] is None
    X = np.stack([random_state(cfg, np.random.default_rng(k)) for k in range(3)])
    u = bm.control(X).copy()
    single = [BarrierMPC(cfg) for _ in range(3)]
    for k in range(3):
        assert np.array_equal(single[k].control(X[k]).u, u[k])


def test_arrays_the_entry_refuses_switch_the_controller_to_the_checking_path(rng):
    """A per-stage ``w`` (N, 9) or a list goes to the checking path without trying the entry (the controller keeps
    the entry); a strided or read-only state makes numba refuse it once, and the controller then stays on the
    checking path; the inputs equal a controller's that never took the entry, bit for bit."""
    cfg = MPCConfig(horizon=8)
    a = BarrierMPC(cfg)
    ua, ub = np.empty(3), np.empty(3)
    x = random_state(cfg, rng)
    a.control_into(ua, x, np.zeros((cfg.horizon, 9)))
    a.control_into(ua, x.tolist())
    assert a.fast_call[0] is not None
    big = np.zeros((9, 2))
    big[:, 0] = random_state(cfg, rng)
    a.control_into(ua, big[:, 0])  # strided: refused by the entry's dispatch
    assert a.fast_call[0] is None
    ref_mpc = BarrierMPC(cfg)
    ref_mpc.control_into(ub, x, np.zeros((cfg.horizon, 9)))
    ref_mpc.control_into(ub, x.tolist())
    ref_mpc.control_into(ub, np.ascontiguousarray(big[:, 0]))
    for _ in range(3):
        x = random_state(cfg, rng)
        assert a.control_into(ua, x) == ref_mpc.control_into(ub, _read_only(x)) and np.array_equal(ua, ub)
