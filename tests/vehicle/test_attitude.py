"""Eq. (1) both ways: rotation conventions, hover, hand-computed tilts, saturation, round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from fovmpc.vehicle.attitude import (
    AttitudeLimits,
    acceleration_to_attitude,
    attitude_to_acceleration,
    euler_zyx,
    rotation_zyx,
    wrap_angle,
)

G = 9.81
LIM = AttitudeLimits()
angles = st.floats(-math.pi, math.pi, allow_nan=False)


# ---------------------------------------------------------------------- rotations
@given(angles, st.floats(-1.5, 1.5), angles)
def test_rotation_matches_scipy_intrinsic_zyx(roll: float, pitch: float, yaw: float) -> None:
    R = rotation_zyx(roll, pitch, yaw)
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-14)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


@given(angles, st.floats(-1.5, 1.5), angles)
def test_euler_inverts_rotation(roll: float, pitch: float, yaw: float) -> None:
    r, p, y = euler_zyx(rotation_zyx(roll, pitch, yaw))
    assert p == pytest.approx(pitch, abs=1e-12)
    assert wrap_angle(r - roll) == pytest.approx(0.0, abs=1e-12)
    assert wrap_angle(y - yaw) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_euler_gimbal_lock_reproduces_the_matrix(pitch: float) -> None:
    R = rotation_zyx(0.3, pitch, 0.7)
    r, p, y = euler_zyx(R)
    assert y == 0.0 and p == pytest.approx(pitch)
    np.testing.assert_allclose(rotation_zyx(r, p, y), R, atol=1e-12)


def test_euler_rejects_bad_matrices() -> None:
    with pytest.raises(ValueError, match="R must have shape"):
        euler_zyx(np.eye(2))
    with pytest.raises(ValueError, match="R must be finite"):
        euler_zyx(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="rotation matrix"):
        euler_zyx(2.0 * np.eye(3))
    with pytest.raises(ValueError, match="rotation matrix"):
        euler_zyx(np.diag([1.0, 1.0, -1.0]))


# ---------------------------------------------------------------------- limits
def test_default_limits_are_the_table_i_derivation() -> None:
    assert LIM.thrust_min == pytest.approx(G - 5.0, abs=1e-12)
    assert LIM.thrust_max == pytest.approx(math.sqrt(25 + 25 + (G + 7) ** 2), abs=1e-12)
    assert LIM.max_tilt == pytest.approx(math.atan2(math.sqrt(50.0), G - 5.0), abs=1e-12)
    same = AttitudeLimits.from_input_bounds((-5, -5, -5), (5, 5, 7))
    assert (same.max_tilt, same.thrust_min, same.thrust_max) == (LIM.max_tilt, LIM.thrust_min, LIM.thrust_max)


def test_from_input_bounds_box_straddling_hover_and_overrides() -> None:
    lim = AttitudeLimits.from_input_bounds((-2, -1, 1), (3, 1, 2), g=10.0, yaw_gain=2.0)
    # nearest point of t-box [−2,3]×[−1,1]×[11,12] to the origin: (0, 0, 11); farthest corner (3, ±1, 12)
    assert lim.thrust_min == pytest.approx(11.0)
    assert lim.thrust_max == pytest.approx(math.sqrt(9 + 1 + 144))
    assert lim.max_tilt == pytest.approx(math.atan2(math.hypot(3, 1), 11.0))
    assert lim.yaw_gain == 2.0 and lim.g == 10.0


def test_every_corner_of_the_mpc_box_is_exact() -> None:
    for ux in (-5.0, 5.0):
        for uy in (-5.0, 5.0):
            for uz in (-5.0, 7.0):
                cmd = acceleration_to_attitude([ux, uy, uz], 0.0, 0.4)
                back = attitude_to_acceleration(cmd.roll, cmd.pitch, 0.4, cmd.thrust_acc)
                np.testing.assert_allclose(back, [ux, uy, uz], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_tilt": 0.0}, "max_tilt"),
        ({"max_tilt": 2.0}, "max_tilt"),
        ({"max_tilt": float("nan")}, "max_tilt"),
        ({"thrust_min": -1.0}, "thrust_min"),
        ({"thrust_max": 3.0}, "thrust_max"),
        ({"yaw_gain": 0.0}, "yaw_gain"),
        ({"max_yaw_rate": -1.0}, "max_yaw_rate"),
        ({"g": "x"}, "g"),
    ],
)
def test_limits_validation_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"AttitudeLimits.{field}"):
        AttitudeLimits(**kwargs)


def test_from_input_bounds_rejects_downward_thrust() -> None:
    with pytest.raises(ValueError, match=r"u_min\[2\]"):
        AttitudeLimits.from_input_bounds((-5, -5, -10), (5, 5, 7))
    with pytest.raises(ValueError, match="u_min must be below u_max"):
        AttitudeLimits.from_input_bounds((5, -5, -5), (5, 5, 7))


# ---------------------------------------------------------------------- the mapping
@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5])
def test_hover_is_level_with_g(yaw: float) -> None:
    cmd = acceleration_to_attitude(np.zeros(3), yaw, yaw)
    assert (cmd.roll, cmd.pitch, cmd.yaw_rate, cmd.thrust_acc, cmd.saturated) == (0.0, 0.0, 0.0, G, False)


@pytest.mark.parametrize(
    ("u", "yaw", "roll", "pitch", "thrust"),
    [
        # t = (g, 0, g): lean forward 45°
        ((G, 0.0, 0.0), 0.0, 0.0, math.pi / 4, G * math.sqrt(2)),
        # t = (0, g, g): C_gb e_z = (0, −sin φ, cos φ) → φ = −45°
        ((0.0, G, 0.0), 0.0, -math.pi / 4, 0.0, G * math.sqrt(2)),
        # heading +y (ψ = 90°): an x acceleration is a roll: (sψ sφ, −cψ sφ, cφ) = (sφ, 0, cφ)
        ((G, 0.0, 0.0), math.pi / 2, math.pi / 4, 0.0, G * math.sqrt(2)),
        # t = (3, 0, 4)·(g/4): pitch atan(3/4), |t| = 5g/4
        ((0.75 * G, 0.0, 0.0), 0.0, 0.0, math.atan2(3.0, 4.0), 1.25 * G),
        # climb only
        ((0.0, 0.0, 2.0), 0.3, 0.0, 0.0, G + 2.0),
    ],
)
def test_hand_computed_tilts(u: tuple, yaw: float, roll: float, pitch: float, thrust: float) -> None:
    cmd = acceleration_to_attitude(u, yaw, yaw)
    assert cmd.roll == pytest.approx(roll, abs=1e-14)
    assert cmd.pitch == pytest.approx(pitch, abs=1e-14)
    assert cmd.thrust_acc == pytest.approx(thrust, abs=1e-12)
    assert not cmd.saturated


def test_roll_and_pitch_both_hand_computed() -> None:
    # ψ = 0, φ = −30°, θ = 20°: C_gb e_z = (sθ cφ, −sφ, cθ cφ)
    phi, theta, a_b = -math.radians(30), math.radians(20), 12.0
    t = a_b * np.array([math.sin(theta) * math.cos(phi), -math.sin(phi), math.cos(theta) * math.cos(phi)])
    cmd = acceleration_to_attitude(t - [0, 0, G], 0.0, 0.0)
    assert (cmd.roll, cmd.pitch, cmd.thrust_acc) == pytest.approx((phi, theta, a_b), abs=1e-13)


def tilt_within(roll: float, pitch: float) -> float:
    return math.acos(min(1.0, math.cos(roll) * math.cos(pitch)))


@given(
    st.floats(-LIM.max_tilt, LIM.max_tilt),
    st.floats(-LIM.max_tilt, LIM.max_tilt),
    angles,
    st.floats(LIM.thrust_min, LIM.thrust_max),
)
def test_round_trip_attitude_acceleration_attitude(roll: float, pitch: float, yaw: float, thrust: float) -> None:
    assume(tilt_within(roll, pitch) < LIM.max_tilt - 1e-9)
    u = attitude_to_acceleration(roll, pitch, yaw, thrust)
    cmd = acceleration_to_attitude(u, yaw, yaw)
    assert not cmd.saturated
    assert abs(cmd.roll - roll) < 1e-12
    assert abs(cmd.pitch - pitch) < 1e-12
    assert abs(cmd.thrust_acc - thrust) < 1e-12
    assert cmd.yaw_rate == 0.0


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 7), angles)
def test_round_trip_acceleration_attitude_acceleration(ux: float, uy: float, uz: float, yaw: float) -> None:
    cmd = acceleration_to_attitude([ux, uy, uz], 0.0, yaw)
    assert not cmd.saturated
    back = attitude_to_acceleration(cmd.roll, cmd.pitch, yaw, cmd.thrust_acc)
    np.testing.assert_allclose(back, [ux, uy, uz], rtol=0, atol=1e-12)


def test_round_trip_over_seeded_random_inputs() -> None:
    rng = np.random.default_rng(7)
    u = rng.uniform([-5, -5, -5], [5, 5, 7], size=(2000, 3))
    yaw = rng.uniform(-math.pi, math.pi, size=2000)
    worst = 0.0
    for ui, yi in zip(u, yaw):
        cmd = acceleration_to_attitude(ui, 0.0, yi)
        back = attitude_to_acceleration(cmd.roll, cmd.pitch, yi, cmd.thrust_acc)
        worst = max(worst, float(np.abs(back - ui).max()))
    assert worst < 1e-12


# ---------------------------------------------------------------------- saturation
def test_too_much_tilt_is_clipped_keeping_heading_and_vertical_thrust() -> None:
    u = np.array([20.0, 10.0, 0.0])
    cmd = acceleration_to_attitude(u, 0.0, 0.0)
    assert cmd.saturated
    assert tilt_within(cmd.roll, cmd.pitch) == pytest.approx(LIM.max_tilt, abs=1e-12)
    got = attitude_to_acceleration(cmd.roll, cmd.pitch, 0.0, cmd.thrust_acc)
    t_got, t_want = got + [0, 0, G], u + [0, 0, G]
    # same heading, vertical thrust not below the request
    assert math.atan2(t_got[1], t_got[0]) == pytest.approx(math.atan2(t_want[1], t_want[0]), abs=1e-12)
    assert t_got[2] >= t_want[2] - 1e-12


def test_thrust_limits() -> None:
    up = acceleration_to_attitude([0.0, 0.0, 20.0], 0.0, 0.0)
    assert up.saturated and up.thrust_acc == LIM.thrust_max and (up.roll, up.pitch) == (0.0, 0.0)
    low = acceleration_to_attitude([0.0, 0.0, -8.0], 0.0, 0.0)
    assert low.saturated and low.thrust_acc == LIM.thrust_min and (low.roll, low.pitch) == (0.0, 0.0)


def test_downward_thrust_is_saturated() -> None:
    down = acceleration_to_attitude([0.0, 0.0, -15.0], 0.0, 0.0)
    assert down.saturated and down.thrust_acc == LIM.thrust_min and (down.roll, down.pitch) == (0.0, 0.0)
    side = acceleration_to_attitude([3.0, 0.0, -15.0], 0.0, 0.0)  # t_z < 0, leaning to +x
    assert side.saturated and side.thrust_acc == LIM.thrust_min
    assert side.roll == pytest.approx(0.0, abs=1e-15) and side.pitch == pytest.approx(LIM.max_tilt)


def test_saturated_command_is_the_nearest_achievable_thrust() -> None:
    """The saturation is the Euclidean projection onto {tilt ≤ max_tilt, thrust_min ≤ ‖t‖ ≤ thrust_max}."""
    rng = np.random.default_rng(11)
    # dense sample of the achievable set
    n = 40000
    tilt = np.arccos(rng.uniform(math.cos(LIM.max_tilt), 1.0, n))
    az = rng.uniform(-math.pi, math.pi, n)
    r = rng.uniform(LIM.thrust_min, LIM.thrust_max, n)
    ach = r[:, None] * np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], axis=1)
    for _ in range(60):
        t = rng.normal(0.0, 15.0, 3)
        cmd = acceleration_to_attitude(t - [0, 0, G], 0.0, 0.0)
        got = attitude_to_acceleration(cmd.roll, cmd.pitch, 0.0, cmd.thrust_acc) + [0, 0, G]
        best = np.linalg.norm(ach - t, axis=1).min()
        assert np.linalg.norm(got - t) <= best + 1e-9


# ---------------------------------------------------------------------- yaw law
def test_yaw_law_is_proportional_wrapped_and_clipped() -> None:
    lim = AttitudeLimits(yaw_gain=2.0, max_yaw_rate=0.5)
    assert acceleration_to_attitude(np.zeros(3), 0.1, 0.0, lim).yaw_rate == pytest.approx(0.2)
    # across ±π: ψ_des − ψ = 6.2 rad wraps to 6.2 − 2π
    small = acceleration_to_attitude(np.zeros(3), 3.1, -3.1, lim)
    assert small.yaw_rate == pytest.approx(2.0 * (6.2 - 2 * math.pi))
    big = acceleration_to_attitude(np.zeros(3), -1.0, 1.0, lim)
    assert big.yaw_rate == -0.5 and not big.saturated  # the yaw-rate clip is not a tilt/thrust limit
    # roll/pitch are computed for the current yaw, not the desired one
    a = acceleration_to_attitude([1.0, 0.0, 0.0], 1.0, 0.0)
    assert a.roll == pytest.approx(0.0, abs=1e-15) and a.pitch > 0


def test_wrap_angle() -> None:
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-0.25) == pytest.approx(-0.25)


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: acceleration_to_attitude([np.nan, 0, 0], 0.0, 0.0), "u"),
        (lambda: acceleration_to_attitude([0, 0], 0.0, 0.0), "u"),
        (lambda: acceleration_to_attitude("abc", 0.0, 0.0), "u"),
        (lambda: acceleration_to_attitude(np.zeros(3), np.nan, 0.0), "yaw_des"),
        (lambda: acceleration_to_attitude(np.zeros(3), 0.0, np.inf), "yaw"),
        (lambda: attitude_to_acceleration(np.nan, 0.0, 0.0, G), "roll"),
        (lambda: attitude_to_acceleration(0.0, 0.0, 0.0, None), "thrust_acc"),
        (lambda: rotation_zyx(0.0, np.nan, 0.0), "pitch"),
    ],
)
def test_bad_input_names_the_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name} must"):
        call()


def test_thrust_on_the_range_edge_is_not_saturated() -> None:
    # found by hypothesis: a command built at exactly thrust_min comes back a few ulps below it
    u = attitude_to_acceleration(0.0, 0.59375, 0.0, LIM.thrust_min)
    cmd = acceleration_to_attitude(u, 0.0, 0.0)
    assert not cmd.saturated and abs(cmd.pitch - 0.59375) < 1e-12
    low = acceleration_to_attitude(attitude_to_acceleration(0.0, 0.2, 0.0, 0.9 * LIM.thrust_min), 0.0, 0.0)
    assert low.saturated and low.thrust_acc == LIM.thrust_min
