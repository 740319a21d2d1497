"""The MPC 9-state: layout, the integral against the model's third row and the exact integral."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.estimation.state import MPCStateBuilder
from fovmpc.model import INT, POS, VEL, discrete_model

REF = np.array([0.0, 0.0, 17.0])


def test_layout_and_first_call() -> None:
    b = MPCStateBuilder(REF)
    x = b.update([1.0, -2.0, 18.0], [0.1, 0.2, 0.3], 0.01)
    np.testing.assert_array_equal(x[POS], [1.0, -2.0, 1.0])
    np.testing.assert_array_equal(x[VEL], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(x[INT], 0.0)  # no previous estimate: nothing to integrate yet
    np.testing.assert_array_equal(x, [1.0, 0.1, 0.0, -2.0, 0.2, 0.0, 1.0, 0.3, 0.0])


def test_matches_the_model_third_row_with_zero_input() -> None:
    """With u = 0 the model is exact for a constant velocity, and so is the builder, for any steps."""
    rng = np.random.default_rng(3)
    b = MPCStateBuilder(REF)
    p = np.array([1.0, -0.5, 16.5])
    v = np.array([0.3, -0.2, 0.1])
    x_model = b.update(p, v, 0.0)
    for _ in range(200):
        dt = float(rng.uniform(0.005, 0.02))
        p = p + dt * v
        x_model = discrete_model(dt).step(x_model, np.zeros(3))
        x = b.update(p, v, dt)
        np.testing.assert_allclose(x, x_model, atol=1e-12)


def test_integral_of_a_constant_acceleration_trajectory() -> None:
    """The dropped dt³/6·a term is all that separates the builder from ∫ e dt."""
    dt, n = 0.01, 1000
    a = np.array([0.5, -0.2, 0.1])
    p0, v0 = np.array([1.0, 0.0, 17.5]), np.array([-0.2, 0.3, 0.0])
    b = MPCStateBuilder(REF)
    for k in range(n + 1):
        t = k * dt
        x = b.update(p0 + v0 * t + 0.5 * a * t * t, v0 + a * t, dt)
    T = n * dt
    exact = (p0 - REF) * T + v0 * T**2 / 2 + a * T**3 / 6
    np.testing.assert_allclose(x[INT], exact, atol=n * dt**3 / 6 * np.abs(a).max() + 1e-12)
    np.testing.assert_allclose(x[INT] + n * dt**3 / 6 * a, exact, atol=1e-10)


def test_anti_windup_clamp_and_reset() -> None:
    b = MPCStateBuilder(REF, integral_limit=0.5)
    for _ in range(300):
        x = b.update([1.0, -1.0, 17.0], np.zeros(3), 0.01)
    np.testing.assert_allclose(x[INT], [0.5, -0.5, 0.0])
    b2 = MPCStateBuilder(REF, integral_limit=[0.1, 1.0, 1.0])
    for _ in range(300):
        x = b2.update([1.0, -1.0, 17.0], np.zeros(3), 0.01)
    np.testing.assert_allclose(x[INT], [0.1, -1.0, 0.0])
    b.reset()
    np.testing.assert_array_equal(b.integral, 0.0)
    np.testing.assert_array_equal(b.update([2.0, 0, 17], np.zeros(3), 0.01)[INT], 0.0)
    b.reset([0.2, 0.0, -0.1])
    np.testing.assert_array_equal(b.integral, [0.2, 0.0, -0.1])


def test_hold_freezes_the_integral() -> None:
    b = MPCStateBuilder(REF)
    b.update([1.0, 0, 17], np.zeros(3), 0.0)
    b.update([1.0, 0, 17], np.zeros(3), 0.1)
    before = b.integral.copy()
    x = b.hold([3.0, 0, 17], np.zeros(3))
    np.testing.assert_array_equal(x[INT], before)
    assert x[POS][0] == 3.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda b: b.update([np.nan, 0, 0], np.zeros(3), 0.01), "position must be finite"),
        (lambda b: b.update(np.zeros(3), np.zeros(2), 0.01), "velocity must have shape"),
        (lambda b: b.update(np.zeros(3), np.zeros(3), -0.01), "dt must be"),
        (lambda b: b.update(np.zeros(3), np.zeros(3), float("nan")), "dt must be finite"),
    ],
)
def test_bad_input_names_the_argument(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call(MPCStateBuilder(REF))


def test_constructor_validation() -> None:
    with pytest.raises(ValueError, match="reference"):
        MPCStateBuilder([0.0, 0.0])
    with pytest.raises(ValueError, match="integral_limit"):
        MPCStateBuilder(REF, integral_limit=0.0)
    with pytest.raises(ValueError, match="integral_limit"):
        MPCStateBuilder(REF, integral_limit=[1.0, -1.0, 1.0])
