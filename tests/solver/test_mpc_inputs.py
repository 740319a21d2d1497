"""Any array layout reaches the compiled kernels as the one layout they are compiled for (no compilation
at run time, the same bits), and wrong argument types are TypeErrors naming the parameter."""

import numpy as np
import pytest

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.solver import kernels as kn
from fovmpc.solver.batch import BatchedMPC, control_batch
from fovmpc.solver.mpc import ArgumentTypeError
from tests.solver._problems import random_state


def _layouts(x: np.ndarray) -> dict[str, object]:
    """``x`` (9,) as a strided view, from a Fortran-ordered array, read-only, float32 and a list."""
    big = np.zeros((9, 3))
    big[:, 1] = x
    fortran = np.asfortranarray(np.tile(x, (2, 1)))
    ro = x.copy()
    ro.flags.writeable = False
    return {"strided": big[:, 1], "fortran": fortran[0], "readonly": ro, "float32": x.astype(np.float32),
            "list": x.tolist()}


def _signatures() -> int:
    return sum(len(f.signatures) for f in (kn.fast_entry(), kn.control_packed, kn.control_step, kn.prepare, kn.newton, kn.set_heading,
                                           kn.simulate, control_batch))


@pytest.fixture(scope="module")
def cfg():
    return MPCConfig(horizon=8)


def test_any_layout_gives_the_same_bits_and_compiles_nothing(cfg, rng):
    """control, control_into and solve on strided, Fortran, read-only, float32 and list states (and per-stage
    ``w``, ``heading``) equal the contiguous float64 calls bit for bit, and no new kernel signature appears."""
    ref, other = BarrierMPC(cfg), BarrierMPC(cfg)
    x = random_state(cfg, rng)
    ref.control(x)
    other.control(x)  # both warm; every kernel compiled for the contiguous layout
    ref.solve(x, heading=np.zeros(cfg.horizon))
    other.solve(x, heading=np.zeros(cfg.horizon))
    ref.advance(x, np.zeros(3))
    before = _signatures()
    u = np.empty(3)
    for _ in range(3):
        x = random_state(cfg, rng).astype(np.float32).astype(np.float64)  # float32 holds it exactly
        w = rng.normal(0.0, 0.01, (cfg.horizon, 9))
        wf = np.asfortranarray(w)
        th = np.linspace(0.0, 0.2, cfg.horizon)
        th_strided = np.repeat(th, 2)[::2]
        for name, xa in _layouts(x).items():
            r0, r1 = ref.control(x), other.control(xa)
            assert np.array_equal(r0.solve._snap, r1.solve._snap), name
            assert (r0.reason, r0.solve.status, r0.solve.iterations) == (r1.reason, r1.solve.status,
                                                                        r1.solve.iterations), name
            r0, r1 = ref.control(x, w, heading=th), other.control(xa, wf, heading=th_strided)
            assert np.array_equal(r0.solve._snap, r1.solve._snap), name
            s0, s1 = ref.solve(x, w[0]), other.solve(xa, np.repeat(w[0], 2)[::2])
            assert np.array_equal(s0.inputs, s1.inputs) and s0.iterations == s1.iterations, name
            reason = other.control_into(u, xa)
            r0 = ref.control(x)
            assert reason is r0.reason and np.array_equal(u, r0.u), name
            assert np.array_equal(ref.advance(x, r0.u), other.advance(xa, np.repeat(r0.u, 2)[::2])), name
    r0, r1 = ref.control(np.zeros(9)), other.control(np.zeros(9, dtype=np.int64))  # an integer state
    assert np.array_equal(r0.solve._snap, r1.solve._snap)
    assert _signatures() == before


def test_a_batch_takes_any_layout_without_compiling(cfg, rng):
    bm, bm2 = BatchedMPC(cfg, 3), BatchedMPC(cfg, 3)
    X = np.stack([random_state(cfg, rng) for _ in range(3)])
    bm.control(X)
    bm2.control(X)
    before = _signatures()
    X = np.stack([random_state(cfg, rng) for _ in range(3)])
    Xf = np.asfortranarray(X)
    Xf.flags.writeable = False
    active = np.ones(6, dtype=bool)[::2]
    assert np.array_equal(bm.control(X).copy(), bm2.control(Xf, active=active))
    assert _signatures() == before


@pytest.mark.parametrize("bad", ["abc", None, {"x": 1.0}, ["a"] * 9, object()])
def test_wrong_types_are_type_errors_naming_the_parameter(bad, cfg):
    mpc = BarrierMPC(cfg)
    x = np.zeros(9)
    calls = {
        "x0": lambda: mpc.control(bad),
        "u_out": lambda: mpc.control_into(bad, x),
        "w": lambda: mpc.control(x, bad),
        "heading": lambda: mpc.control(x, heading=bad),
        "u_ref": lambda: mpc.control(x, u_ref=bad),
        "tighten": lambda: mpc.control(x, tighten=bad),
        "elapsed": lambda: mpc.control(x, elapsed=bad),
        "guess": lambda: mpc.solve(x, guess=bad),
    }
    for name, call in calls.items():
        if bad is None and name not in ("x0", "u_out"):
            continue  # None is these parameters' default
        with pytest.raises(TypeError) as exc:  # never AttributeError: a TypeError that names the parameter
            call()
        assert isinstance(exc.value, ArgumentTypeError) and str(exc.value).startswith(name), (name, exc.value)
        with pytest.raises(ValueError):  # and a ValueError for callers that catch bad input as one
            call()
    # the controller is still usable
    assert mpc.control(x).solve.success


@pytest.mark.parametrize("name, call, match", [
    ("x0", lambda m: m.control(np.zeros((3, 3))), r"x0 must have shape \(9,\), got shape \(3, 3\)"),
    ("w", lambda m: m.control(np.zeros(9), np.zeros((8, 8))), r"w must have shape \(9,\) or \(8, 9\), got shape \(8, 8\)"),
    ("heading", lambda m: m.control(np.zeros(9), heading=np.zeros(7)), r"heading must have shape \(8,\), got shape \(7,\)"),
    ("u_out", lambda m: m.control_into(np.zeros(4), np.zeros(9)), r"u_out must have shape \(3,\), got shape \(4,\)"),
    ("tighten", lambda m: m.control(np.zeros(9), tighten=np.zeros(5)), r"tighten must have shape \(6,\) or \(8, 6\)"),
])
def test_wrong_shapes_are_value_errors_naming_the_parameter_and_shape(name, call, match, cfg):
    mpc = BarrierMPC(cfg)
    with pytest.raises(ValueError, match=match) as exc:
        call(mpc)
    assert not isinstance(exc.value, TypeError)
