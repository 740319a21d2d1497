"""Delayed fixes: a fix fused at its capture time after it arrived equals the filter that had it then."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc.estimation.delayed import DelayedFusion
from fovmpc.estimation.kalman import KalmanConfig, KalmanFilter

DT = 0.01
CFG = KalmanConfig(position_std=0.05, accel_std=0.5)


def _inputs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    a = rng.normal(0.0, 1.0, (n, 3))
    z = np.array([0.3, -0.2, 17.0]) + rng.normal(0.0, 0.1, (n, 3))
    return a, z


def _cov(rng: np.random.Generator) -> np.ndarray:
    m = rng.normal(0.0, 0.05, (3, 3))
    return m @ m.T + 1e-3 * np.eye(3)


def _oracle(a: np.ndarray, fixes: dict[int, list[tuple[np.ndarray, np.ndarray]]], n: int) -> KalmanFilter:
    """The filter that fuses each fix at its capture step (stamp k·DT) right after that step's prediction."""
    kf = KalmanFilter(CFG, [0.0, 0.0, 17.0])
    for k in range(1, n + 1):
        kf.predict(a[k], DT)
        for z, R in fixes.get(k, []):
            assert kf.update(z, R)
    return kf


@pytest.mark.parametrize("seed", range(5))
def test_delayed_update_equals_update_at_capture_time(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 80
    a, z = _inputs(rng, n + 1)
    latency = 4  # steps, 40 ms: the fix of step k arrives at step k + 4
    captures = list(range(3, n - latency, 3))
    fixes = {k: [(z[k], _cov(rng))] for k in captures}
    oracle = _oracle(a, fixes, n)

    kf = KalmanFilter(CFG, [0.0, 0.0, 17.0])
    d = DelayedFusion(kf, horizon_s=0.1, max_entries=32)
    for k in range(1, n + 1):
        d.predict(a[k], DT, k * DT)
        c = k - latency
        if c in fixes:
            (zc, R), = fixes[c]
            assert d.update(zc, R, math.inf, c * DT)
    assert d.delayed == len(captures)
    np.testing.assert_allclose(kf.state, oracle.state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kf.P, oracle.P, rtol=0, atol=1e-12)
    assert kf.updates == oracle.updates


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), lat=st.lists(st.integers(0, 9), min_size=5, max_size=12))
def test_mixed_latencies_and_fixes_fused_in_between(seed: int, lat: list[int]) -> None:
    """Fixes with different latencies (a late one arriving after a newer one was fused): every fix still ends
    up at its capture step, the stored later fixes are re-fused on the re-run."""
    rng = np.random.default_rng(seed)
    n = 60
    a, z = _inputs(rng, n + 1)
    caps = sorted(rng.choice(np.arange(2, n - 10), size=len(lat), replace=False).tolist())
    fixes: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {k: [(z[k], _cov(rng))] for k in caps}
    arrivals: dict[int, list[int]] = {}
    for k, l in zip(caps, lat):
        arrivals.setdefault(k + l, []).append(k)
    oracle = _oracle(a, fixes, n)
    kf = KalmanFilter(CFG, [0.0, 0.0, 17.0])
    d = DelayedFusion(kf, horizon_s=0.2, max_entries=64)
    for k in range(1, n + 1):
        d.predict(a[k], DT, k * DT)
        for c in sorted(arrivals.get(k, [])):
            (zc, R), = fixes[c]
            assert d.update(zc, R, math.inf, c * DT)
    np.testing.assert_allclose(kf.state, oracle.state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kf.P, oracle.P, rtol=0, atol=1e-12)


def test_capture_between_steps_splits_the_step() -> None:
    """A capture time between two predictions: the re-run equals a filter that predicted to the capture
    time, fused, and predicted the rest of the step with the same input."""
    rng = np.random.default_rng(7)
    a, z = _inputs(rng, 30)
    R = _cov(rng)
    t_c = 10.4 * DT
    oracle = KalmanFilter(CFG, [0.0, 0.0, 17.0])
    kf = KalmanFilter(CFG, [0.0, 0.0, 17.0])
    d = DelayedFusion(kf, horizon_s=0.1)
    for k in range(1, 21):
        if k == 11:
            oracle.predict(a[k], t_c - 10 * DT)
            oracle.update(z[0], R)
            oracle.predict(a[k], 11 * DT - t_c)
        else:
            oracle.predict(a[k], DT)
        d.predict(a[k], DT, k * DT)
        if k == 15:
            assert d.update(z[0], R, math.inf, t_c)
    np.testing.assert_allclose(kf.state, oracle.state, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kf.P, oracle.P, rtol=0, atol=1e-12)


def test_not_delayed_is_the_ordinary_update() -> None:
    rng = np.random.default_rng(3)
    a, z = _inputs(rng, 5)
    ref = KalmanFilter(CFG)
    kf = KalmanFilter(CFG)
    d = DelayedFusion(kf)
    for k in range(1, 5):
        ref.predict(a[k], DT)
        ref.update(z[k])
        d.predict(a[k], DT, k * DT)
        d.update(z[k], None, math.inf, k * DT + 0.002)  # a clock a little ahead: now
    assert np.array_equal(kf.state, ref.state) and np.array_equal(kf.P, ref.P)
    assert d.delayed == 0


def test_history_is_bounded_and_old_fixes_are_refused() -> None:
    kf = KalmanFilter(CFG)
    d = DelayedFusion(kf, horizon_s=0.05, max_entries=8)
    for k in range(1, 200):
        d.predict(np.zeros(3), DT, k * DT)
        assert d.entries <= 8
    assert d.oldest >= 199 * DT - 0.05 - DT - 1e-9
    before = kf.state
    assert not d.update([0.0, 0.0, 1.0], None, math.inf, 199 * DT - 0.2)
    assert d.too_old == 1
    assert np.array_equal(kf.state, before)


def test_a_gated_delayed_fix_leaves_the_estimate() -> None:
    kf = KalmanFilter(CFG, [0.0, 0.0, 17.0])
    d = DelayedFusion(kf, horizon_s=0.1)
    for k in range(1, 10):
        d.predict(np.zeros(3), DT, k * DT)
    x, P = kf.state, kf.P
    assert not d.update([5.0, 0.0, 17.0], 1e-4 * np.eye(3), 30.0, 6 * DT)
    assert kf.gated == 1 and d.delayed == 0
    assert np.array_equal(kf.state, x) and np.array_equal(kf.P, P)


def test_bad_arguments() -> None:
    kf = KalmanFilter(CFG)
    with pytest.raises(ValueError, match="horizon_s"):
        DelayedFusion(kf, horizon_s=0.0)
    with pytest.raises(ValueError, match="max_entries"):
        DelayedFusion(kf, max_entries=1)
    with pytest.raises(ValueError, match="kf"):
        DelayedFusion("kf")  # type: ignore[arg-type]
