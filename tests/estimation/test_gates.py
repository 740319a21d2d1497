"""Input gates: χ² innovation test, time checks, re-acquisition, IMU plausibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fovmpc.controller import Controller, ControllerConfig
from fovmpc.estimation.gates import FixGate, GateConfig, ImuGate, chi2_3_threshold
from fovmpc.estimation.kalman import KalmanFilter
from fovmpc.sensors.base import ImuReading, PositionFix

G = 9.81


@given(st.floats(1e-9, 0.5))
def test_chi2_threshold_matches_scipy(p: float) -> None:
    from scipy.stats import chi2

    assert chi2_3_threshold(p) == pytest.approx(chi2.isf(p, 3), rel=1e-9)


def test_default_threshold_is_five_and_a_half_sigma() -> None:
    assert GateConfig().nis_threshold == pytest.approx(30.66, abs=0.01)


@pytest.mark.parametrize(("field", "value"), [("nis_probability", 0.0), ("nis_probability", 1.0),
                                              ("max_fix_age_s", -1.0), ("imu_stuck_samples", 1),
                                              ("reacquire_fixes", 0), ("enabled", 1)])
def test_config_is_validated(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"GateConfig.{field}"):
        GateConfig(**{field: value})


def test_time_checks() -> None:
    g = FixGate()
    assert g.check_time(1.0, 1.0) is None
    g.passed(1.0)
    assert g.check_time(1.0, 1.01) == "out-of-order"
    assert g.check_time(0.99, 1.01) == "out-of-order"
    assert g.check_time(1.2, 1.01) == "future"
    assert g.check_time(1.05, 1.5) == "stale"
    assert g.refused == {"out-of-order": 2, "future": 1, "stale": 1}
    assert FixGate(GateConfig(enabled=False)).check_time(100.0, 0.0) is None


def test_kalman_gate_refuses_without_touching_the_state() -> None:
    kf = KalmanFilter(position=[0.0, 0.0, 17.0])
    kf.predict(np.zeros(3), 0.01)
    x, P = kf.state, kf.P
    assert not kf.update([5.0, 0.0, 17.0], 1e-6 * np.eye(3), nis_gate=30.0)  # 5 m, claiming 1 mm
    assert kf.gated == 1 and kf.gated_nis > 30.0 and kf.updates == 0
    np.testing.assert_array_equal(kf.state, x)
    np.testing.assert_array_equal(kf.P, P)
    assert kf.update([0.1, 0.0, 17.0], nis_gate=30.0)
    # the gate does not change what a passing fix does
    ref = KalmanFilter(position=[0.0, 0.0, 17.0])
    ref.predict(np.zeros(3), 0.01)
    ref.update([0.1, 0.0, 17.0])
    np.testing.assert_array_equal(kf.state, ref.state)
    assert kf.nis == ref.nis


def _imu(t: float, f: tuple[float, float, float] = (0.0, 0.0, G), att: tuple[float, float, float] = (0.0, 0.0, 0.0)):  # type: ignore[no-untyped-def]
    return t, np.array(f), np.zeros(3), np.array(att)


def test_imu_range_rate_and_stuck(rng: np.random.Generator) -> None:
    g = ImuGate()
    t = 0.0
    for _ in range(5):
        t += 0.01
        assert g.check(*_imu(t, tuple(np.array([0, 0, G]) + 0.05 * rng.standard_normal(3)))) is None
    t += 0.01
    assert g.check(*_imu(t, (0.0, 0.0, 1000.0))) == "range"
    t += 0.01
    assert g.check(*_imu(t, (0.0, 0.0, G + 60.0))) == "rate"  # in range, but a 60 m/s² jump in 10 ms
    # a stuck accelerometer: the same reading again is refused from the second one on
    t += 0.01
    assert g.check(*_imu(t, (0.0, 0.0, 0.0))) is None
    for _ in range(10):
        t += 0.01
        assert g.check(*_imu(t, (0.0, 0.0, 0.0))) == "stuck"
    assert g.check(*_imu(t, (0.0, 0.0, G))) == "out-of-order"
    assert g.refused == {"range": 1, "rate": 1, "stuck": 10, "out-of-order": 1}


def test_imu_rate_refusals_end_after_the_reacquire_time() -> None:
    g = ImuGate(GateConfig(imu_reacquire_s=0.05))
    assert g.check(*_imu(0.0)) is None
    results = [g.check(*_imu(0.01 * k, (0.0, 0.0, G + 60.0 + 1e-3 * k))) for k in range(1, 10)]
    assert results[:5] == ["rate"] * 5 and results[6:] == [None] * 3


def _hover(ctl: Controller, t: float, p: np.ndarray, cov: np.ndarray | None = None):  # type: ignore[no-untyped-def]
    imu = ImuReading(t, np.array([0.0, 0.0, G]) + 1e-4 * math.sin(97 * t), np.zeros(3), np.zeros(3))
    return ctl.step(t, PositionFix(t, p, cov), imu)


def test_a_real_jump_is_reacquired_and_the_integral_is_frozen_meanwhile() -> None:
    ctl = Controller(ControllerConfig(rate_hz=100.0))
    ref = np.array([0.0, 0.0, 17.0])
    ctl.reset(ref)
    for k in range(200):  # settle
        _hover(ctl, 0.01 * k, ref)
    integral = ctl.builder.integral
    jumped = ref + np.array([2.0, 0.0, 0.0])
    outs = [_hover(ctl, 2.0 + 0.01 * k, jumped) for k in range(150)]
    refused = [o.fix_gated for o in outs]
    first_ok = refused.index(False)
    cfg = GateConfig()
    assert first_ok == pytest.approx(cfg.reacquire_s / 0.01, abs=2)
    assert all(refused[:first_ok])
    assert ctl.fix_gate.reacquisitions == 1
    np.testing.assert_allclose(outs[first_ok].position_estimate, jumped, atol=1e-9)
    # frozen while gated (the safe mode holds it too)
    np.testing.assert_array_equal(outs[first_ok - 1].state[[2, 5, 8]], integral)
    assert not any(o.fix_gated for o in outs[first_ok:])


def test_a_spoofed_single_fix_changes_nothing() -> None:
    ref = np.array([0.0, 0.0, 17.0])
    a, b = Controller(), Controller()
    a.reset(ref)
    b.reset(ref)
    for k in range(100):
        t = 0.01 * k
        p = ref + 0.01 * math.sin(k)
        oa = _hover(a, t, p)
        ob = _hover(b, t, p + (np.array([5.0, 0, 0]) if k == 50 else 0.0), 1e-6 * np.eye(3) if k == 50 else None)
    assert b.fix_gate.refused == {"innovation": 1}
    np.testing.assert_allclose(ob.position_estimate, oa.position_estimate, atol=0.02)


def _settled(seed: int = 0) -> tuple[Controller, np.ndarray]:
    ctl = Controller(ControllerConfig(rate_hz=100.0))
    ref = np.array([0.0, 0.0, 17.0])
    ctl.reset(ref)
    for k in range(200):
        _hover(ctl, 0.01 * k, ref)
    return ctl, ref


def test_a_2m_step_in_the_fixes_is_followed_within_reacquire_s() -> None:
    """The fixes jump by 2 m and stay (a relocalisation): refused at first, the estimate is on them within
    ``reacquire_s`` (plus a fix), counted once."""
    ctl, ref = _settled()
    cfg = ctl.fix_gate.config
    jumped = ref + np.array([0.0, 2.0, 0.0])
    outs = [_hover(ctl, 2.0 + 0.01 * k, jumped) for k in range(int(cfg.reacquire_s / 0.01) + 2)]
    assert outs[0].fix_gated and outs[0].position_estimate[1] < 0.1
    np.testing.assert_allclose(outs[-1].position_estimate, jumped, atol=1e-6)
    assert ctl.fix_gate.reacquisitions == 1 and ctl.kf.reacquisitions == 1


def test_a_single_1e6_m_outlier_is_refused_and_not_followed() -> None:
    ctl, ref = _settled()
    before = ctl.kf.position
    out = _hover(ctl, 2.0, ref + np.array([1e6, -1e6, 1e6]))
    assert out.fix_gated
    outs = [_hover(ctl, 2.01 + 0.01 * k, ref) for k in range(200)]  # longer than reacquire_s
    assert ctl.fix_gate.refused == {"innovation": 1}
    assert ctl.fix_gate.reacquisitions == 0
    assert max(np.abs(o.position_estimate - ref).max() for o in outs) < 1e-3
    np.testing.assert_allclose(out.position_estimate, before, atol=1e-3)


def test_a_burst_of_scattered_outliers_is_not_a_jump() -> None:
    """1.5 s of fixes scattered over ±100 m never agree with each other: nothing is re-acquired."""
    ctl, ref = _settled()
    rng = np.random.default_rng(3)
    outs = [_hover(ctl, 2.0 + 0.01 * k, ref + rng.uniform(-100, 100, 3)) for k in range(150)]
    assert all(o.fix_gated for o in outs)
    assert ctl.fix_gate.reacquisitions == 0
    assert np.abs(outs[-1].position_estimate - ref).max() < 0.5


def test_reacquisition_follows_a_moving_vehicle_and_leaves_out_an_outlier() -> None:
    """After a jump the vehicle moves at 0.5 m/s (the prediction, flying a hover IMU, does not know): the
    re-acquired position and velocity are those of the fixes, and the 1e6 m outlier among them (the newest
    fix at the moment of the reset) is left out of the fit."""
    ctl, ref = _settled()
    cfg = ctl.fix_gate.config
    v = np.array([0.5, 0.0, -0.2])
    n = int(cfg.reacquire_s / 0.01) + 1
    outs = []
    for k in range(n + 1):
        t = 2.0 + 0.01 * k
        p = ref + np.array([3.0, 0.0, 0.0]) + v * (t - 2.0)
        if k == n - 1:
            p = p + 1e6
        outs.append(_hover(ctl, t, p))
    assert ctl.fix_gate.reacquisitions == 1
    t_end = 2.0 + 0.01 * n
    np.testing.assert_allclose(outs[-1].position_estimate, ref + [3.0, 0.0, 0.0] + v * (t_end - 2.0), atol=0.01)
    np.testing.assert_allclose(outs[-1].velocity_estimate, v, atol=0.05)


def test_fit_fixes_needs_most_fixes_to_agree() -> None:
    from fovmpc.estimation.gates import fit_fixes

    t = np.linspace(-1.0, 0.0, 11)
    p = np.outer(t, [1.0, 0.0, 0.0]) + [0.0, 0.0, 17.0]
    var = np.full(11, 1e-4)
    found = fit_fixes(t, p, var, 0.0, 30.7, 5)
    assert found is not None and found.fixes == 11
    np.testing.assert_allclose(found.position, [0.0, 0.0, 17.0], atol=1e-12)
    np.testing.assert_allclose(found.velocity, [1.0, 0.0, 0.0], atol=1e-9)
    scattered = p.copy()
    scattered[::2] += 50.0 * (1 + np.arange(6))[:, None]  # 6 of 11 apart: no majority agrees
    assert fit_fixes(t, scattered, var, 0.0, 30.7, 5) is None
