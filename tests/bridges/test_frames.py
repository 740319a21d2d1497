"""Frame and thrust conversions: round trips to 1e-12 and Eq. (1)'s attitude in NED/FRD to 1e-9."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc.bridges.frames import (
    HoverEstimatorConfig,
    HoverThrustEstimator,
    LocalFrame,
    ThrustMap,
    YawSetpoint,
    flu_frd,
    matrix_from_quaternion,
    quaternion_from_matrix,
)
from fovmpc.vehicle.attitude import AttitudeLimits, acceleration_to_attitude, rotation_zyx
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand

finite = st.floats(-100.0, 100.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
frames = st.builds(LocalFrame, vec3, angle)


@settings(max_examples=200, deadline=None)
@given(frames, vec3)
def test_positions_and_vectors_round_trip(frame: LocalFrame, p: tuple[float, float, float]) -> None:
    np.testing.assert_allclose(frame.position_from_ned(frame.position_to_ned(p)), p, atol=1e-12, rtol=0)
    np.testing.assert_allclose(frame.position_to_ned(frame.position_from_ned(p)), p, atol=1e-12, rtol=0)
    np.testing.assert_allclose(frame.vector_from_ned(frame.vector_to_ned(p)), p, atol=1e-12, rtol=0)
    np.testing.assert_allclose(flu_frd(flu_frd(p)), p, atol=0, rtol=0)


@settings(max_examples=200, deadline=None)
@given(frames, angle, st.floats(-1.5, 1.5), angle)
def test_attitude_round_trips(frame: LocalFrame, roll: float, pitch: float, yaw: float) -> None:
    C = rotation_zyx(roll, pitch, yaw)
    q = frame.quaternion_to_ned(C)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[0] >= 0.0
    np.testing.assert_allclose(frame.quaternion_from_ned(q), C, atol=1e-12, rtol=0)
    np.testing.assert_allclose(quaternion_from_matrix(matrix_from_quaternion(q)), q, atol=1e-12, rtol=0)
    r, p, y = frame.euler_from_ned(q)
    np.testing.assert_allclose(rotation_zyx(r, p, y), C, atol=1e-12, rtol=0)


def test_enu_heading_zero_is_the_documented_map() -> None:
    """heading 0: W is ENU at the camera; NED = (y, x, −z); a level vehicle facing east (W yaw 0) has NED yaw
    +π/2, and FRD's forward is W's x."""
    f = LocalFrame((1.0, 2.0, -3.0), 0.0)
    np.testing.assert_array_equal(f.position_to_ned([10.0, 20.0, 30.0]), [21.0, 12.0, -33.0])
    R = f.rotation_to_ned(np.eye(3))
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)  # forward → east
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-15)  # FRD down → NED down
    q = f.quaternion_to_ned(np.eye(3))
    np.testing.assert_allclose(q, [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(frames, st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 7)), angle, angle)
def test_command_quaternion_is_eq1_attitude(frame: LocalFrame, u: tuple[float, float, float], yaw: float,
                                            yaw_sp: float) -> None:
    """The quaternion sent is Eq. (1)'s attitude: its FRD −z (the thrust direction) in NED is M·C_gb e_z, and
    thrust_acc along it realises u + g e_z, to 1e-9."""
    cmd = acceleration_to_attitude(u, yaw_sp, yaw_sp, AttitudeLimits())
    q = frame.command_quaternion(cmd, yaw_sp)
    R = matrix_from_quaternion(q)
    C = rotation_zyx(cmd.roll, cmd.pitch, yaw_sp)
    np.testing.assert_allclose(R, frame.rotation @ C @ np.diag([1.0, -1.0, -1.0]), atol=1e-9, rtol=0)
    thrust_ned = R @ np.array([0.0, 0.0, -cmd.thrust_acc])
    want = frame.vector_to_ned(np.asarray(u) + [0.0, 0.0, GRAVITY])
    if not cmd.saturated:
        np.testing.assert_allclose(thrust_ned, want, atol=1e-9, rtol=0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.05, 0.95), st.floats(0.0, 1.0), st.floats(0.0, 40.0))
def test_thrust_map_round_trips(hover: float, n: float, a: float) -> None:
    m = ThrustMap(hover)
    assert abs(m.to_normalised(m.to_acceleration(n)) - n) <= 1e-12
    assert abs(m.to_acceleration(m.to_normalised(a)) - a) <= 1e-12 * max(1.0, a)
    assert m.to_normalised(GRAVITY) == pytest.approx(hover, abs=1e-15)


def test_quaternion_refuses_zero_and_nan() -> None:
    with pytest.raises(ValueError, match="zero"):
        matrix_from_quaternion([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="quaternion"):
        matrix_from_quaternion([1.0, math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="hover_thrust"):
        ThrustMap(1.2)


def test_hover_estimator_converges_from_20_percent_wrong() -> None:
    """The vehicle hovers at n_true = 0.5; configured 0.6 (20 % wrong). With the thrust the vehicle gets and the
    specific force it produces (f = g n / n_true, noisy), the estimate converges to 0.5; NaN and absurd samples
    are refused and counted, and the estimate stays inside its bounds."""
    rng = np.random.default_rng(3)
    est = HoverThrustEstimator(0.6, HoverEstimatorConfig(time_constant_s=0.5))
    n_true = 0.5
    for k in range(1000):  # 10 s at 100 Hz, thrust wandering around hover
        n = est.hover_thrust * (1.0 + 0.2 * math.sin(0.01 * k))
        f = GRAVITY * n / n_true + rng.normal(0.0, 0.3)
        assert est.update(n, f, 0.01)
    assert abs(est.hover_thrust - n_true) < 0.01
    assert not est.update(math.nan, GRAVITY, 0.01)
    assert not est.update(0.5, math.inf, 0.01)
    assert not est.update(0.5, 1000.0, 0.01)
    assert not est.update(0.5, GRAVITY, -1.0)
    assert est.rejected == 4
    for _ in range(2000):  # a vehicle that needs 0.99 to hover: the estimate stops at the bound
        est.update(0.99, GRAVITY * 0.5, 0.01)
    assert est.hover_thrust == est.config.highest


def test_yaw_setpoint_integrates_and_is_bounded() -> None:
    y = YawSetpoint(max_lead=0.5)
    y.reset(3.0)
    assert y.advance(1.0, 0.2) == pytest.approx(3.2 - 2 * math.pi)  # wrapped
    y.reset(0.0)
    for _ in range(100):
        y.advance(1.0, 0.1, measured_yaw=0.0)  # the vehicle does not turn
    assert y.yaw == pytest.approx(0.5)
    with pytest.raises(ValueError, match="yaw_rate"):
        y.advance(math.nan, 0.1)


def test_command_with_nan_is_refused() -> None:
    with pytest.raises(ValueError):
        LocalFrame().command_quaternion(AttitudeCommand(math.nan, 0.0, 0.0, 9.81), 0.0)
