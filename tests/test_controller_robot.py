"""The controller with a driving ground robot: the moving reference, the per-stage data it hands the MPC, the
checks on the robot's readings, camera-frame fixes (docs/design.md §6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fovmpc.controller import Controller, ControllerConfig, Regime
from fovmpc.model import POS, VEL
from fovmpc.sensors.base import ImuReading, PositionFix, RobotReading
from fovmpc.vehicle.ground_robot import GroundRobot, RobotPath, Segment, rotation_z

G = 9.81
DT = 0.01
REF = np.array([0.0, 0.0, 17.0])


def imu(t: float) -> ImuReading:
    return ImuReading(t, np.array([0.0, 0.0, G]), np.zeros(3), np.zeros(3))


def reading(robot: GroundRobot, plan: bool = False) -> RobotReading:
    s = robot.state()
    heads = accs = None
    if plan:
        _, heads, accs = robot.plan(10, 0.1)
    return RobotReading(s.time, s.position, s.heading, s.speed, s.turn_rate, s.accel, robot.camera_offset, heads,
                        accs)


def turning_robot() -> GroundRobot:
    r = GroundRobot(RobotPath((Segment(100.0, 1.5, 0.8),)), camera_offset=(0.0, 0.0, 0.3), start=(2.0, 1.0, 0.3))
    for _ in range(150):
        r.step(DT)
    return r


def controller(predictor: str = "odometry", **kw: object) -> Controller:
    return Controller(ControllerConfig(prediction={"predictor": predictor}, **kw))


def test_no_robot_is_the_paper_setting() -> None:
    a, b = Controller(), Controller()
    for k in range(20):
        t = k * DT
        fix = PositionFix(t, REF + [0.1, 0.0, 0.0])
        oa, ob = a.step(t, fix, imu(t)), b.step(t, fix, imu(t), None)
        np.testing.assert_array_equal(oa.u, ob.u)
        assert oa.reference_position is None and oa.camera_heading is None and oa.predictor is None


def test_a_robot_standing_at_the_origin_changes_nothing() -> None:
    """Readings of a robot at rest at the origin (static predictor): the same commands as without readings."""
    a, b = Controller(), controller("static")
    still = RobotReading(0.0, np.zeros(3), 0.0, 0.0, 0.0)
    for k in range(30):
        t = k * DT
        fix = PositionFix(t, REF + [0.4, -0.2, 0.3])
        oa = a.step(t, fix, imu(t))
        ob = b.step(t, fix, imu(t), RobotReading(t, still.position, 0.0, 0.0, 0.0))
        np.testing.assert_allclose(ob.u, oa.u, atol=1e-9)
        np.testing.assert_allclose(ob.state, oa.state, atol=1e-12)
    assert ob.predictor == "static"


def test_state_is_relative_to_the_moving_reference() -> None:
    robot = turning_robot()
    t = robot.state().time
    ctrl = controller("odometry")
    p_c = robot.camera_position()
    ref = p_c + rotation_z(robot.state().heading) @ REF
    p = ref + np.array([0.3, -0.2, 0.1])
    ctrl.reset(p, robot.camera_velocity(), time=t)
    out = ctrl.step(t, PositionFix(t, p), imu(t), reading(robot))
    np.testing.assert_allclose(out.reference_position, ref, atol=1e-12)
    np.testing.assert_allclose(out.state[POS], [0.3, -0.2, 0.1], atol=1e-9)
    np.testing.assert_allclose(out.state[VEL], 0.0, atol=1e-9)  # moving with the reference
    assert out.camera_heading == pytest.approx(robot.state().heading)
    # the per-stage disturbance handed to the MPC: ω_i = −B_d a_ref,i
    pred = ctrl.robot.prediction(t)
    np.testing.assert_allclose(ctrl._w_stages, -pred.accelerations @ ctrl.mpc.model.B.T, atol=1e-15)
    assert np.linalg.norm(pred.accelerations[0]) > 0.5  # it turns: centripetal acceleration


def test_plan_predictor_uses_the_plan_and_falls_back() -> None:
    robot = turning_robot()
    t = robot.state().time
    ctrl = controller("plan")
    ctrl.reset(robot.camera_position() + REF, robot.camera_velocity(), time=t)
    out = ctrl.step(t, PositionFix(t, robot.camera_position() + REF), imu(t), reading(robot, plan=True))
    assert out.predictor == "plan"
    robot.step(DT)
    out = ctrl.step(t + DT, None, imu(t + DT), reading(robot))  # no plan this time
    assert out.predictor == "odometry" and ctrl.robot.rejected == 0


def _bad(kind: str, robot: GroundRobot) -> RobotReading:
    r = reading(robot, plan=True)
    if kind == "nan_pose":
        return RobotReading(r.time, np.array([np.nan, 0.0, 0.0]), r.heading, r.speed, r.turn_rate)
    if kind == "nan_heading":
        return RobotReading(r.time, r.position, math.nan, r.speed, r.turn_rate)
    if kind == "heading_jump":
        return RobotReading(r.time, r.position, r.heading + 2.0, r.speed, r.turn_rate)
    if kind == "short_plan":
        return RobotReading(r.time, r.position, r.heading, r.speed, r.turn_rate, r.accel, r.camera_offset,
                            r.plan_headings[:4], r.plan_accelerations[:4])
    if kind == "nan_plan":
        h = r.plan_headings.copy()
        h[3] = np.nan
        return RobotReading(r.time, r.position, r.heading, r.speed, r.turn_rate, r.accel, r.camera_offset, h,
                            r.plan_accelerations)
    if kind == "time_back":
        return RobotReading(r.time - 0.5, r.position, r.heading, r.speed, r.turn_rate)
    raise AssertionError(kind)


@pytest.mark.parametrize(
    ("kind", "reason"),
    [("nan_pose", "nonfinite"), ("nan_heading", "nonfinite"), ("heading_jump", "jump"), ("short_plan", "plan"),
     ("nan_plan", "plan"), ("time_back", "time")],
)
def test_bad_robot_data_is_a_counted_rejection_never_a_nan_command(kind: str, reason: str) -> None:
    robot = turning_robot()
    ctrl = controller("plan")
    t = robot.state().time
    p = robot.camera_position() + REF
    ctrl.reset(p, robot.camera_velocity(), time=t)
    ctrl.step(t, PositionFix(t, p), imu(t), reading(robot, plan=True))
    for k in range(1, 6):
        robot.step(DT)
        tk = t + k * DT
        p = robot.camera_position() + REF
        out = ctrl.step(tk, PositionFix(tk, p), imu(tk), _bad(kind, robot))
        assert np.all(np.isfinite(out.u)) and all(
            math.isfinite(v) for v in (out.command.roll, out.command.pitch, out.command.thrust_acc))
        assert np.all(np.isfinite(out.state))
    assert ctrl.robot.rejected_by[reason] == 5
    assert ctrl.robot.rejected == 5


def test_robot_silence_brakes_then_recovers() -> None:
    robot = turning_robot()
    ctrl = controller("odometry", dropout_limit_s=5.0)
    t0 = robot.state().time
    p = robot.camera_position() + REF
    ctrl.reset(p, robot.camera_velocity(), time=t0)
    regimes = []
    for k in range(100):
        t = t0 + k * DT
        silent = 20 <= k < 80
        out = ctrl.step(t, PositionFix(t, p), imu(t), None if silent else reading(robot))
        regimes.append((out.regime, out.robot_stale))
        robot.step(DT)
    assert all(r == (Regime.TRACKING, False) for r in regimes[:20])
    assert all(r == (Regime.TRACKING, False) for r in regimes[20:70])  # within timeout_s = 0.5 s: extrapolated
    assert all(r == (Regime.BRAKING, True) for r in regimes[71:80])
    assert regimes[85] == (Regime.TRACKING, False)


def test_camera_frame_fixes() -> None:
    robot = turning_robot()
    t = robot.state().time
    ctrl = controller("odometry", kalman={"position_std": 0.01})
    th = robot.state().heading
    c = np.array([0.5, -0.3, 17.2])
    p = robot.camera_position() + rotation_z(th) @ c
    ctrl.reset(p + 1.0, robot.camera_velocity(), time=t)
    # no robot reading yet: the camera fix cannot be placed in the world
    out = ctrl.step(t, PositionFix(t, c, np.eye(3) * 1e-4, frame="camera"), imu(t))
    assert ctrl.fix_rejected == 1
    out = ctrl.step(t + DT, PositionFix(t, c, np.eye(3) * 1e-4, frame="camera"), imu(t + DT), reading(robot))
    assert ctrl.fix_rejected == 1
    np.testing.assert_allclose(out.position_estimate, p, atol=0.05)  # fused in the world frame
    with pytest.raises(ValueError, match="fix.frame must be one of"):
        ctrl.step(t + 2 * DT, PositionFix(t, c, frame="body"), imu(t + 2 * DT))


@pytest.mark.parametrize("name", ["robot_turn", "robot_stop_go"])
def test_input_targets_remove_the_lag_behind_a_driving_robot(name: str) -> None:
    """``prediction.input_target``: the input cost centred per stage on the robot's predicted acceleration
    (``u_ref,i = a_ref,i``) against the same run with the cost on ``u`` (linear plant, the plan predictor,
    8 s): the tracking error at most half (measured 20 s: 0.048 / 0.330 m and 0.038 / 0.469 m)."""
    import dataclasses

    from fovmpc.runs.loop import run_robot
    from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario

    base = load_scenario(SCENARIO_DIR / f"{name}.toml").with_predictor("plan")
    rms = {}
    for target in (False, True):
        c = base.controller
        pred = dataclasses.replace(c.prediction, input_target=target)
        sc = dataclasses.replace(base, controller=dataclasses.replace(c, prediction=pred))
        s = run_robot(sc, duration=8.0, plant="linear").summary()
        assert s["violation_steps"] == 0 and s["failed_solves"] == 0
        rms[target] = s["tracking_rms_m"]
    assert rms[True] < 0.5 * rms[False], rms
