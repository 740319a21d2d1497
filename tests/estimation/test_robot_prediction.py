"""Predictors of the moving field of view: static, odometry (CTRV) and the robot's plan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fovmpc.estimation.robot_prediction import (
    RobotOdometry,
    predict_odometry,
    predict_plan,
    predict_static,
)
from fovmpc.vehicle.ground_robot import GroundRobot, RobotLimits, RobotPath, Segment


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
