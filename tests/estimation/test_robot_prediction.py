"""Predictors of the moving field of view: static, odometry (CTRV) and the robot's plan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc.estimation.robot_prediction import (
    RobotOdometry,
    plan_with_lever,
    predict_odometry,
    predict_plan,
    predict_static,
)
from fovmpc.vehicle.ground_robot import GroundRobot, RobotLimits, RobotPath, Segment, rotation_z


@given(v=st.floats(0.0, 2.0), w=st.floats(-2.0, 2.0), dx=st.floats(-0.5, 0.5), dy=st.floats(-0.5, 0.5))
def test_odometry_equals_the_plan_while_speed_and_turn_rate_hold(v: float, w: float, dx: float, dy: float) -> None:
    robot = GroundRobot(RobotPath((Segment(100.0, v, w),)), RobotLimits(a_max=1e6, omega_max=5.0),
                        camera_offset=(dx, dy, 0.5))
    robot.step(0.01)
    robot.step(0.01)
    s = robot.state()
    _, heads, accs = robot.plan(15, 0.1)
    pred = predict_odometry(RobotOdometry(s.time, s.heading, s.speed, s.turn_rate, 0.0), 15, 0.1, (dx, dy, 0.5))
    np.testing.assert_allclose(np.unwrap(pred.headings), np.unwrap(heads), atol=1e-9)
    np.testing.assert_allclose(pred.accelerations, accs, atol=1e-9)


def test_odometry_braking_stops_at_zero_speed() -> None:
    pred = predict_odometry(RobotOdometry(0.0, 0.0, 1.0, 0.0, -2.0), 10, 0.1)
    v = 1.0 + np.cumsum(pred.accelerations[:, 0]) * 0.1
    assert v.min() == pytest.approx(0.0, abs=1e-12)  # never backwards
    np.testing.assert_allclose(pred.accelerations[5:], 0.0, atol=1e-12)


def test_static_ignores_the_motion() -> None:
    pred = predict_static(RobotOdometry(1.0, 0.7, 2.0, 1.0, 1.0), 8)
    np.testing.assert_array_equal(pred.headings, 0.7)
    np.testing.assert_array_equal(pred.accelerations, 0.0)


def test_bad_plans_and_odometry_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"headings must have shape \(N ≥ 10,\)"):
        predict_plan(np.zeros(5), np.zeros((10, 3)), 10)
    with pytest.raises(ValueError, match="accelerations must have shape"):
        predict_plan(np.zeros(10), np.zeros((10, 2)), 10)
    with pytest.raises(ValueError, match="finite"):
        predict_plan(np.full(10, np.nan), np.zeros((10, 3)), 10)
    with pytest.raises(ValueError, match="RobotOdometry.heading"):
        RobotOdometry(0.0, float("nan"), 1.0, 0.0)


def _reference_accelerations(make_robot, c_ref: np.ndarray, t0: float, horizon: int, dt: float,
                             h: float = 1e-5) -> np.ndarray:
    """The reference's mean acceleration over each stage from t0, ``(ṗ_ref(t_{i+1}) − ṗ_ref(t_i)) / dt``, with
    ``ṗ_ref`` by central differences of ``p_ref(t) = p_c(t) + R_z(θ(t)) c_ref`` on the robot's own motion
    (exact arcs: a fresh robot from ``make_robot()`` stepped to ``t ± h``)."""
    vel = np.empty((horizon + 1, 3))
    for k in range(horizon + 1):
        r = make_robot()
        ends = []
        for step in (t0 + k * dt - h, 2.0 * h):
            s = r.step(step)
            ends.append(r.camera_position(s) + rotation_z(s.heading) @ c_ref)
        vel[k] = (ends[1] - ends[0]) / (2.0 * h)
    return (vel[1:] - vel[:-1]) / dt


@settings(max_examples=25, deadline=None)
@given(v=st.floats(0.2, 2.0), w=st.floats(-2.0, 2.0), cx=st.floats(-3.0, 3.0), cy=st.floats(-3.0, 3.0),
       a_max=st.floats(0.5, 2.0))
def test_off_axis_reference_accelerations_match_finite_differences(v: float, w: float, cx: float, cy: float,
                                                                   a_max: float) -> None:
    """An off-axis ``c_ref``: the plan (speeding up within the horizon) and the odometry (speed and turn rate
    held) carry the rotation terms of ``R_z(θ) c_ref`` (centripetal and tangential), against finite
    differences of ``p_ref(t)``; without them the plan misses ω²|c_ref| and more."""
    n, dt, t0 = 10, 0.1, 0.5
    d = (0.2, -0.1, 0.3)
    c_ref = np.array([cx, cy, 17.0])

    def robot(a: float) -> GroundRobot:
        return GroundRobot(RobotPath((Segment(100.0, v, w),)), RobotLimits(a_max=a, omega_max=5.0), camera_offset=d)

    # the plan: starting from rest at a_max, so the speed changes inside the horizon for small a_max
    r = robot(a_max)
    s = r.step(t0)
    _, heads, accs = r.plan(n, dt)
    odo = RobotOdometry(s.time, s.heading, s.speed, s.turn_rate, s.accel)
    want = _reference_accelerations(lambda: robot(a_max), c_ref, t0, n, dt)
    got = plan_with_lever(predict_plan(heads, accs, n), odo, dt, c_ref)
    np.testing.assert_allclose(got.accelerations, want, atol=2e-4)
    np.testing.assert_array_equal(got.headings, heads)
    if np.hypot(cx, cy) * w * w > 0.05:  # the lever's own centripetal part is visible: the bare plan misses it
        assert np.abs(accs - want).max() > 0.01
    # the odometry (speed and turn rate held: the robot at speed already)
    r = robot(1e6)
    s = r.step(t0)
    odo = RobotOdometry(s.time, s.heading, s.speed, s.turn_rate, 0.0)
    pred = predict_odometry(odo, n, dt, np.asarray(d) + c_ref)
    np.testing.assert_allclose(pred.accelerations, _reference_accelerations(lambda: robot(1e6), c_ref, t0, n, dt),
                               atol=2e-4)


def test_an_on_axis_reference_leaves_the_plan_as_it_is() -> None:
    plan = predict_plan(np.linspace(0.0, 1.0, 10), np.ones((10, 3)), 10)
    assert plan_with_lever(plan, RobotOdometry(0.0, 0.0, 1.0, 1.0), 0.1, (0.0, 0.0, 17.0)) is plan
