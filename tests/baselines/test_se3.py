"""The clipped SE3 baseline: RotorPy's own SE3Control position loop, gravity removed, clipped to the box."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rotorpy")

from fovmpc.baselines import ClippedSE3  # noqa: E402

U_MIN, U_MAX = np.array([-5.0, -5.0, -5.0]), np.array([5.0, 5.0, 7.0])
REF = np.array([0.0, 0.0, 17.0])


def test_inside_the_box_it_is_rotorpys_pd_law() -> None:
    se3 = ClippedSE3(REF, U_MIN, U_MAX)
    p, v = REF + [0.1, -0.2, 0.05], np.array([0.05, 0.1, -0.02])
    expected = -se3.se3.kp_pos * (p - REF) - se3.se3.kd_pos * v  # RotorPy's gains, its F_des / m − g e_z
    np.testing.assert_allclose(se3.acceleration(p, v), expected, atol=1e-12)
    np.testing.assert_allclose(se3.acceleration(REF, np.zeros(3)), 0.0, atol=1e-12)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_output_is_always_inside_the_box(dp: list[float], v: list[float]) -> None:
    u = ClippedSE3(REF, U_MIN, U_MAX).acceleration(REF + np.array(dp), np.array(v))
    assert np.all(u >= U_MIN) and np.all(u <= U_MAX)


def test_bad_shapes_are_rejected() -> None:
    with pytest.raises(ValueError, match="must have shape"):
        ClippedSE3([0.0, 17.0], U_MIN, U_MAX)
