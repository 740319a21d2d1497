"""The moving reference of a driving robot: reference, prediction, checks of the readings, camera fixes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc.estimation.moving_reference import MovingReference, PredictionConfig
from fovmpc.sensors.base import PositionFix, RobotReading
from fovmpc.vehicle.ground_robot import GroundRobot, RobotPath, Segment, rotation_z

C_REF = np.array([0.0, 0.0, 17.0])
OFFSET = np.array([0.2, -0.1, 0.3])


def reading_of(robot: GroundRobot, plan: bool = False, n: int = 10) -> RobotReading:
    st_ = robot.state()
    heads = accs = None
    if plan:
        _, heads, accs = robot.plan(n, 0.1)
    return RobotReading(st_.time, st_.position, st_.heading, st_.speed, st_.turn_rate, st_.accel,
                        robot.camera_offset, heads, accs)


def circling(speed: float = 1.5, turn: float = 0.8) -> GroundRobot:
    r = GroundRobot(RobotPath((Segment(100.0, speed, turn),)), camera_offset=OFFSET, start=(1.0, -2.0, 0.4))
    for _ in range(200):  # up to speed, then constant speed and turn rate
        r.step(0.01)
    return r


def mref(predictor: str = "odometry", **kw: float) -> MovingReference:
    return MovingReference(PredictionConfig(predictor=predictor, **kw), C_REF, 10, 0.1)


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="prediction.predictor.*'kalman'"):
        PredictionConfig(predictor="kalman")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="prediction.timeout_s"):
        PredictionConfig(timeout_s=0.0)


def test_reference_is_the_camera_point_and_its_rate() -> None:
    robot = circling()
    m = mref()
    assert m.update(reading_of(robot), robot.state().time)
    p, v, th = m.reference(robot.state().time)
    st_ = robot.state()
    np.testing.assert_allclose(p, robot.camera_position() + rotation_z(st_.heading) @ C_REF, atol=1e-12)
    np.testing.assert_allclose(v, robot.camera_velocity(), atol=1e-12)  # c_ref on the axis: ṗ_ref = ṗ_c
    assert th == pytest.approx(st_.heading)


def test_reference_extrapolates_exactly_at_constant_commands() -> None:
    robot = circling()
    m = mref()
    t0 = robot.state().time
    m.update(reading_of(robot), t0)
    for _ in range(30):
        robot.step(0.01)
    p, v, th = m.reference(t0 + 0.3)
    np.testing.assert_allclose(p, robot.camera_position() + C_REF, atol=1e-9)
    np.testing.assert_allclose(v, robot.camera_velocity(), atol=1e-9)
    assert math.cos(th - robot.state().heading) == pytest.approx(1.0, abs=1e-12)


def test_predictors() -> None:
    robot = circling()
    t = robot.state().time
    for kind in ("static", "odometry", "plan"):
        m = mref(kind)
        m.update(reading_of(robot, plan=True), t)
        pred = m.prediction(t)
        assert m.predictor_used == kind
        assert pred.headings.shape == (10,) and pred.accelerations.shape == (10, 3)
        if kind == "static":
            np.testing.assert_array_equal(pred.accelerations, 0.0)
            np.testing.assert_allclose(pred.headings, robot.state().heading)
        else:  # constant commands: CTRV and the plan agree (both the camera's mean stage accelerations)
            _, heads, accs = robot.plan(10, 0.1)
            np.testing.assert_allclose(pred.accelerations, accs, atol=1e-9)
            np.testing.assert_allclose(np.cos(pred.headings - heads), 1.0, atol=1e-12)
            # a rigid body turning at ω about its turning centre: the camera's acceleration is ω²·(its distance)
            s0 = robot.state()
            centre = s0.position + rotation_z(s0.heading) @ np.array([0.0, 1.5 / 0.8, 0.0])
            r = np.linalg.norm((robot.camera_position() - centre)[:2])
            assert np.linalg.norm(pred.accelerations[0]) == pytest.approx(0.8**2 * r, rel=1e-3)


def test_bad_readings_are_counted_rejections() -> None:
    robot = circling()
    t = robot.state().time
    m = mref("plan", timeout_s=0.5)
    good = reading_of(robot, plan=True)
    assert m.update(good, t)
    before = m.reference(t)
    bad = [
        (RobotReading(t + 0.01, np.array([np.nan, 0.0, 0.0]), 0.0, 1.0, 0.0), "nonfinite"),
        (RobotReading(t + 0.01, good.position, math.inf, 1.0, 0.0), "nonfinite"),
        (RobotReading(t + 0.01, good.position[:2], good.heading, 1.0, 0.0), "nonfinite"),  # wrong shape
        (RobotReading(t - 0.01, good.position, good.heading, 1.0, 0.0), "time"),  # back in time
        (RobotReading(t + 5.0, good.position, good.heading, 1.0, 0.0), "time"),  # from the future
        (RobotReading(t + 0.01, good.position, good.heading + 1.0, 1.5, 0.8), "jump"),  # heading jump
        (RobotReading(t + 0.01, good.position + 3.0, good.heading, 1.5, 0.8), "jump"),  # position jump
    ]
    for k, (r, why) in enumerate(bad):
        assert not m.update(r, t + 0.02)
        assert m.rejected_by[why] == sum(1 for _, w in bad[: k + 1] if w == why)
    for a, b in zip(m.reference(t), before):
        np.testing.assert_array_equal(a, b)  # nothing bad got in
    assert m.rejected == len(bad)
    # a plan of the wrong length: the reading is kept, its plan is not, the step predicts with odometry
    robot.step(0.01)
    short = reading_of(robot, plan=True, n=5)
    assert m.update(short, t + 0.02)
    assert m.rejected_by["plan"] == 1
    pred = m.prediction(t + 0.02)
    assert m.predictor_used == "odometry" and np.all(np.isfinite(pred.accelerations))
    # a repeat of the same time stamp is ignored, not counted
    assert not m.update(short, t + 0.02) and m.rejected == len(bad) + 1


def test_a_jump_is_taken_after_the_timeout() -> None:
    robot = circling()
    t = robot.state().time
    m = mref(timeout_s=0.5)
    r = reading_of(robot)
    m.update(r, t)
    jumped = RobotReading(t + 1.0, r.position + 2.0, r.heading + 2.0, 0.0, 0.0)
    assert m.update(jumped, t + 1.0)  # the last accepted one is older than timeout_s: re-acquisition
    assert m.age(t + 1.0) == 0.0


def test_camera_fix_to_world() -> None:
    robot = circling()
    m = mref()
    t0 = robot.state().time
    m.update(reading_of(robot), t0)
    p0, th0 = robot.camera_position(), robot.state().heading
    robot.step(0.01)
    m.update(reading_of(robot), t0 + 0.01)
    c = np.array([0.5, -1.0, 17.2])
    cov = np.diag([0.01, 0.04, 0.09])
    w = m.to_world(PositionFix(time=t0, position=c, covariance=cov, frame="camera"))
    assert w is not None and w.frame == "world"
    R = rotation_z(th0)
    np.testing.assert_allclose(w.position, p0 + R @ c, atol=1e-12)
    np.testing.assert_allclose(w.covariance, R @ cov @ R.T, atol=1e-15)
    # halfway between two readings: interpolated pose
    mid = m.to_world(PositionFix(time=t0 + 0.005, position=np.zeros(3), frame="camera"))
    assert mid is not None
    np.testing.assert_allclose(mid.position, 0.5 * (p0 + robot.camera_position()), atol=1e-12)
    assert m.to_world(PositionFix(time=t0 - 5.0, position=c, frame="camera")) is None  # older than the history


def test_camera_fix_to_world_adds_the_pose_noise() -> None:
    """With the odometry's noise configured, the mapped covariance is R Σ Rᵀ + σ_p² (x, y) + σ_θ² w wᵀ, and
    Monte Carlo over noisy poses agrees with it."""
    robot = circling()
    cfg = PredictionConfig(pose_position_std=0.01, pose_heading_std=0.002)
    m = MovingReference(cfg, np.array([0.0, 0.0, 17.0]), 10, 0.1)
    t0 = robot.state().time
    m.update(reading_of(robot), t0)
    th0 = robot.state().heading
    c = np.array([0.5, -1.0, 17.2])
    cov = np.diag([1e-6, 4e-6, 9e-4])
    w = m.to_world(PositionFix(time=t0, position=c, covariance=cov, frame="camera"))
    assert w is not None
    rng = np.random.default_rng(0)
    n = 20000
    th = th0 + 0.002 * rng.standard_normal(n)
    pts = np.stack([rotation_z(a) @ c for a in th]) + np.column_stack([0.01 * rng.standard_normal((n, 2)), np.zeros(n)])
    emp = np.cov(pts.T) + rotation_z(th0) @ cov @ rotation_z(th0).T
    np.testing.assert_allclose(w.covariance, emp, atol=3e-6)
    assert w.covariance[0, 0] > 1e-4  # the heading's 2 mrad at 1.1 m off-axis and the 1 cm ground noise


def test_no_reading_no_reference() -> None:
    m = mref()
    assert not m.active and m.age(0.0) == math.inf
    assert m.to_world(PositionFix(0.0, np.zeros(3), frame="camera")) is None
    with pytest.raises(ValueError, match="no robot reading"):
        m.reference(0.0)


finite_or_not = st.one_of(st.floats(-10, 10), st.sampled_from([math.nan, math.inf, -math.inf]))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.05, 0.1), finite_or_not, finite_or_not, finite_or_not, finite_or_not),
                min_size=1, max_size=25))
def test_whatever_arrives_the_reference_stays_finite(steps: list[tuple[float, float, float, float, float]]) -> None:
    m = mref("plan")
    t = 0.0
    for dt, x, th, v, w in steps:
        t += dt
        m.update(RobotReading(t, np.array([x, 0.0, 0.0]), th, v, w), max(t, 0.0))
        if m.active:
            p, vel, h = m.reference(max(t, 0.0) + 0.01)
            pred = m.prediction(max(t, 0.0) + 0.01)
            assert np.all(np.isfinite(p)) and np.all(np.isfinite(vel)) and math.isfinite(h)
            assert np.all(np.isfinite(pred.headings)) and np.all(np.isfinite(pred.accelerations))


def test_when_readings_stop_the_plan_gives_way_to_odometry_then_the_reference_goes_stale() -> None:
    """Readings stop: ``live_s`` later the plan (made for the last reading's time) is no longer used — the
    prediction is the odometry one from the last reading — and ``timeout_s`` later the robot is stale."""
    from fovmpc.estimation.moving_reference import RobotRegime

    robot = circling()
    m = mref("plan", live_s=0.1, timeout_s=0.5)
    t0 = robot.state().time
    assert m.regime(t0) is RobotRegime.NONE
    assert m.update(reading_of(robot, plan=True), t0)
    odo = mref("odometry")
    odo.update(reading_of(robot), t0)
    for age, regime, used in ((0.0, RobotRegime.LIVE, "plan"), (0.09, RobotRegime.LIVE, "plan"),
                              (0.11, RobotRegime.ODOMETRY, "odometry"), (0.49, RobotRegime.ODOMETRY, "odometry"),
                              (0.51, RobotRegime.STALE, "odometry")):
        assert m.regime(t0 + age) is regime, age
        pred = m.prediction(t0 + age)
        assert m.predictor_used == used, age
        if used == "odometry":
            ref = odo.prediction(t0 + age)
            np.testing.assert_array_equal(pred.headings, ref.headings)
            np.testing.assert_array_equal(pred.accelerations, ref.accelerations)
    for _ in range(60):
        robot.step(0.01)
    t1 = robot.state().time
    assert m.update(reading_of(robot, plan=True), t1)  # after the timeout a reading is taken as it is
    assert m.regime(t1) is RobotRegime.LIVE
    m.prediction(t1)
    assert m.predictor_used == "plan"


def test_live_s_is_at_most_the_timeout() -> None:
    with pytest.raises(ValueError, match="prediction.live_s must be ≤ prediction.timeout_s"):
        PredictionConfig(live_s=0.6, timeout_s=0.5)
    with pytest.raises(ValueError, match="prediction.live_s"):
        PredictionConfig(live_s=-1.0)
