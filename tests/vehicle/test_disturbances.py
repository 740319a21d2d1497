"""Disturbance models: Dryden gusts, acceleration disturbances."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fovmpc.vehicle.disturbances import (
    AccelerationModel,
    AccelerationSum,
    ConstantAcceleration,
    ConstantWind,
    DrydenGust,
    ForcePulse,
    NoAcceleration,
    NoWind,
    UniformAcceleration,
    WindModel,
    dryden_low_altitude,
)



def _series(g: DrydenGust, duration: float) -> np.ndarray:
    """The gust on its own grid, shape (n, 3)."""
    ts = np.arange(0.0, duration, g.sample_dt)
    return np.array([g.gust(t) for t in ts])


def _autocorr(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.mean(x[:-lag] * x[lag:]) / x.var())


@pytest.mark.parametrize("seed", [0, 1])
def test_dryden_sigma_matches_within_10_percent(seed: int) -> None:
    sigma = np.array([1.5, 1.0, 0.5])
    g = DrydenGust(sigma=sigma, length_scale=(10.0, 10.0, 4.0), airspeed=5.0, seed=seed, sample_dt=0.02)
    w = _series(g, 4000.0)  # 2000 and more correlation times per axis
    ratio = w.std(axis=0) / sigma
    np.testing.assert_allclose(ratio, 1.0, atol=0.10)
    assert np.all(np.abs(w.mean(axis=0)) < 0.15 * sigma)


def test_dryden_starts_stationary() -> None:
    """The burn-in removes the start-up transient: at t = 0 the gust already has the requested σ."""
    sigma = np.array([1.0, 0.6, 0.3])
    first = np.array(
        [DrydenGust(sigma, (10.0, 10.0, 5.0), airspeed=5.0, seed=s, sample_dt=0.02).gust(0.0) for s in range(200)]
    )
    np.testing.assert_allclose(first.std(axis=0) / sigma, 1.0, atol=0.2)


def test_dryden_correlation_matches_the_shaping_filters() -> None:
    """Longitudinal: ρ(τ) = e^{−τ/T}; lateral/vertical: ρ(τ) = (1 − τ/(2T)) e^{−τ/T}."""
    g = DrydenGust(sigma=(1.0, 1.0, 1.0), length_scale=(10.0, 10.0, 5.0), airspeed=5.0, seed=3, sample_dt=0.02)
    w = _series(g, 4000.0)
    T = g.time_constants
    np.testing.assert_allclose(T, [2.0, 2.0, 1.0])
    for i in range(3):
        for tau_over_T in (0.5, 1.0, 2.0):
            lag = int(round(tau_over_T * T[i] / g.sample_dt))
            expected = math.exp(-tau_over_T) * (1.0 if i == 0 else 1.0 - 0.5 * tau_over_T)
            assert _autocorr(w[:, i], lag) == pytest.approx(expected, abs=0.06), (i, tau_over_T)
    # the spectrum falls off above the corner frequency 1/(2πT): most power below it
    x = w[:, 0] - w[:, 0].mean()
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, g.sample_dt)
    corner = 1.0 / (2.0 * math.pi * T[0])
    assert power[f < corner].sum() > 0.4 * power.sum()
    assert power[f > 20.0 * corner].sum() < 0.05 * power.sum()


def test_dryden_is_a_pure_function_of_time_and_seed() -> None:
    kw = dict(sigma=(1.0, 0.8, 0.4), length_scale=(20.0, 20.0, 8.0), airspeed=4.0, seed=11)
    a = DrydenGust(**kw)
    b = DrydenGust(**kw)
    late = a.gust(300.013)  # out of order: generates several chunks first
    early = a.gust(1.234)
    np.testing.assert_array_equal(b.gust(1.234), early)
    np.testing.assert_array_equal(b.gust(300.013), late)
    np.testing.assert_array_equal(a.gust(1.234), early)
    c = DrydenGust(**{**kw, "seed": 12})
    assert not np.allclose(c.gust(1.234), early)
    # replace() re-validates and gives the same realisation
    np.testing.assert_array_equal(dataclasses.replace(a).gust(1.234), early)


def test_dryden_wind_adds_the_mean_and_interpolates() -> None:
    g = DrydenGust(sigma=(1.0, 1.0, 1.0), length_scale=(10.0, 10.0, 10.0), airspeed=2.0, mean=(2.0, 0.0, 0.0))
    assert isinstance(g, WindModel)
    np.testing.assert_allclose(g.wind(3.0), g.gust(3.0) + [2.0, 0.0, 0.0])
    mid = g.gust(3.005)
    np.testing.assert_allclose(mid, 0.5 * (g.gust(3.0) + g.gust(3.01)), atol=1e-12)


def test_dryden_zero_sigma_is_calm() -> None:
    g = DrydenGust(sigma=(0.0, 0.0, 0.0), length_scale=(10.0, 10.0, 10.0), airspeed=2.0)
    np.testing.assert_array_equal(g.gust(5.0), 0.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(sigma=(-1.0, 1.0, 1.0)), "sigma"),
        (dict(sigma=(1.0, 1.0)), "sigma"),
        (dict(length_scale=(0.0, 1.0, 1.0)), "length_scale"),
        (dict(airspeed=0.0), "airspeed"),
        (dict(sample_dt=2.0), "sample_dt"),
        (dict(seed=-1), "seed"),
        (dict(mean=(np.nan, 0.0, 0.0)), "mean"),
    ],
)
def test_dryden_validation_names_the_field(kwargs: dict, field: str) -> None:
    base = dict(sigma=(1.0, 1.0, 1.0), length_scale=(10.0, 10.0, 10.0), airspeed=2.0)
    with pytest.raises(ValueError, match=f"DrydenGust.{field}"):
        DrydenGust(**{**base, **kwargs})


def test_dryden_rejects_negative_time() -> None:
    g = DrydenGust(sigma=(1.0, 1.0, 1.0), length_scale=(10.0, 10.0, 10.0), airspeed=2.0)
    with pytest.raises(ValueError, match="t must be ≥ 0"):
        g.wind(-0.1)


def test_dryden_low_altitude_formulas() -> None:
    sigma, L = dryden_low_altitude(17.0, 7.7)
    h_ft = 17.0 / 0.3048
    base = 0.177 + 0.000823 * h_ft
    assert L[2] == pytest.approx(17.0)
    assert L[0] == L[1] == pytest.approx(h_ft / base**1.2 * 0.3048)
    assert sigma[2] == pytest.approx(0.77)
    assert sigma[0] == sigma[1] == pytest.approx(0.77 / base**0.4)
    assert sigma[0] > sigma[2]
    with pytest.raises(ValueError, match="height"):
        dryden_low_altitude(400.0, 5.0)


def test_constant_and_null_models() -> None:
    w = ConstantWind((2.0, -1.0, 0.0))
    assert isinstance(w, WindModel) and isinstance(NoWind(), WindModel)
    np.testing.assert_allclose(w.wind(12.0), [2.0, -1.0, 0.0])
    np.testing.assert_allclose(NoWind().wind(1.0), 0.0)
    a = ConstantAcceleration((0.1, 0.2, 0.3))
    assert isinstance(a, AccelerationModel) and isinstance(NoAcceleration(), AccelerationModel)
    np.testing.assert_allclose(a.acceleration(5.0), [0.1, 0.2, 0.3])
    s = AccelerationSum((a, ForcePulse(1.0, 0.5, (1.0, 0.0, 0.0))))
    np.testing.assert_allclose(s.acceleration(1.2), [1.1, 0.2, 0.3])
    np.testing.assert_allclose(s.acceleration(2.0), [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="ConstantWind.velocity"):
        ConstantWind((1.0, 2.0))
    with pytest.raises(ValueError, match=r"AccelerationSum.terms\[0\]"):
        AccelerationSum((object(),))  # type: ignore[arg-type]


def test_uniform_acceleration_is_held_bounded_and_uniform() -> None:
    d = UniformAcceleration(low=(-1.0, -1.0, -1.0), high=(1.0, 1.0, 1.0), period=0.1, seed=5)
    ks = np.arange(20000)
    draws = np.array([d.acceleration(0.1 * k + 0.05) for k in ks])
    assert draws.min() >= -1.0 and draws.max() <= 1.0
    np.testing.assert_allclose(draws.std(axis=0), 1.0 / math.sqrt(3.0), rtol=0.03)
    np.testing.assert_allclose(draws.mean(axis=0), 0.0, atol=0.02)
    # held over each period, fresh at the next
    np.testing.assert_array_equal(d.acceleration(0.301), d.acceleration(0.399))
    assert not np.allclose(d.acceleration(0.399), d.acceleration(0.401))
    np.testing.assert_array_equal(UniformAcceleration(period=0.1, seed=5).acceleration(123.45), d.acceleration(123.45))
    with pytest.raises(ValueError, match="UniformAcceleration.low"):
        UniformAcceleration(low=(1.0, 0.0, 0.0), high=(0.0, 1.0, 1.0))


def test_force_pulse_is_active_on_its_window() -> None:
    p = ForcePulse(time=2.0, duration=0.5, accel=(0.0, 3.0, 0.0))
    np.testing.assert_array_equal(p.acceleration(1.999), 0.0)
    np.testing.assert_array_equal(p.acceleration(2.0), [0.0, 3.0, 0.0])
    np.testing.assert_array_equal(p.acceleration(2.499), [0.0, 3.0, 0.0])
    np.testing.assert_array_equal(p.acceleration(2.5), 0.0)
    with pytest.raises(ValueError, match="ForcePulse.duration"):
        ForcePulse(time=1.0, duration=0.0, accel=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="ForcePulse.time"):
        ForcePulse(time=-1.0, duration=1.0, accel=(1.0, 0.0, 0.0))
