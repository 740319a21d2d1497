"""The ground robot: exact unicycle arcs, limits, braking, the camera's motion and the published plan."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc.vehicle.ground_robot import (
    GroundRobot,
    RobotLimits,
    RobotPath,
    Segment,
    figure_eight,
    random_drive,
    rectangle_with_stops,
    sharp_turns,
    straight_with_braking,
)


def drive(robot: GroundRobot, T: float, dt: float) -> list:
    return [robot.step(dt) for _ in range(int(round(T / dt)))]


def ghost_plan(robot: GroundRobot, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plan as it was first written: a copy of the robot stepped over the horizon, its camera velocity
    differenced (the reference the scalar :meth:`GroundRobot.plan` must reproduce)."""
    ghost = copy.deepcopy(robot)
    v_prev = ghost.camera_velocity()
    times, heads, accs = [], [], []
    for _ in range(horizon):
        s = ghost.step(dt)
        v = ghost.camera_velocity(s)
        times.append(s.time)
        heads.append(s.heading)
        accs.append((v - v_prev) / dt)
        v_prev = v
    return np.array(times), np.array(heads), np.array(accs)


def assert_plan_is_the_ghosts(robot: GroundRobot, horizon: int, dt: float) -> None:
    before = robot.state()
    for got, want in zip(robot.plan(horizon, dt), ghost_plan(robot, horizon, dt)):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    after = robot.state()  # planning does not move the robot
    assert (after.time, after.heading, after.speed) == (before.time, before.heading, before.speed)
    np.testing.assert_array_equal(after.position, before.position)


def test_constant_turn_is_a_circle_of_radius_v_over_omega() -> None:
    v, w = 1.0, 0.5
    robot = GroundRobot(RobotPath((Segment(100.0, v, w),)), RobotLimits(a_max=1e6))
    states = drive(robot, 20.0, 0.05)[1:]  # after the first step the speed is v
    p0 = states[0]
    centre = p0.position[:2] + (v / w) * np.array([-math.sin(p0.heading), math.cos(p0.heading)])
    r = [np.linalg.norm(s.position[:2] - centre) for s in states]
    np.testing.assert_allclose(r, v / w, rtol=0, atol=1e-12)


def test_path_does_not_depend_on_the_step_when_commands_change_on_the_grid() -> None:
    path = RobotPath((Segment(1.0, 1.0, 0.3), Segment(1.0, 0.5, -0.7), Segment(1.0, 1.5, 0.0)))
    a = GroundRobot(path, RobotLimits(a_max=1e6, a_brake=1e6))
    b = GroundRobot(path, RobotLimits(a_max=1e6, a_brake=1e6))
    sa = drive(a, 3.0, 0.1)[-1]
    sb = drive(b, 3.0, 0.01)[-1]
    np.testing.assert_allclose(sa.position, sb.position, atol=1e-9)
    assert sa.heading == pytest.approx(sb.heading, abs=1e-12)


@given(seed=st.integers(0, 2**31 - 1), dt=st.sampled_from([0.01, 0.02, 0.1]))
def test_limits_hold_on_random_drives(seed: int, dt: float) -> None:
    lim = RobotLimits(v_max=1.2, a_max=1.5, a_brake=2.5, omega_max=0.8)
    robot = GroundRobot(random_drive(seed, duration=20.0, speed=3.0, turn_rate=2.0), lim)
    prev = robot.state()
    for s in drive(robot, 20.0, dt):
        assert 0.0 <= s.speed <= lim.v_max + 1e-12
        assert abs(s.turn_rate) <= lim.omega_max
        assert -lim.a_brake - 1e-9 <= (s.speed - prev.speed) / dt <= lim.a_max + 1e-9
        assert np.all(np.isfinite(s.position))
        prev = s


def test_braking_stops_within_the_braking_distance() -> None:
    lim = RobotLimits(v_max=2.0, a_max=2.0, a_brake=2.0)
    robot = GroundRobot(straight_with_braking(speed=2.0, cruise=5.0, hold=5.0), lim)
    states = drive(robot, 10.0, 0.01)
    at_brake = min(states, key=lambda s: abs(s.time - 5.0))
    stopped = [s for s in states if s.time > 5.0 and s.speed == 0.0]
    assert stopped, "the robot never stopped"
    travelled = stopped[0].position[0] - at_brake.position[0]
    assert travelled == pytest.approx(2.0**2 / (2 * 2.0), abs=0.03)
    assert stopped[0].time - at_brake.time == pytest.approx(1.0, abs=0.02)


def test_figure_eight_and_rectangle_close_their_loops() -> None:
    fast = RobotLimits(a_max=1e6, a_brake=1e6, omega_max=10.0)
    eight = GroundRobot(figure_eight(speed=1.0, radius=2.0), fast)
    period = eight.path.period
    end = drive(eight, period, 0.01)[-1]
    np.testing.assert_allclose(end.position[:2], [0.0, 0.0], atol=0.02)
    square = GroundRobot(rectangle_with_stops(speed=1.0, side=4.0, stop=0.5, turn_rate=1.0), fast)
    states = drive(square, 4 * square.path.period, 0.01)
    np.testing.assert_allclose(states[-1].position[:2], [0.0, 0.0], atol=0.05)
    assert max(s.position[0] for s in states) == pytest.approx(4.0, abs=0.05)
    turns = GroundRobot(sharp_turns(speed=1.0, leg=2.0, turn_rate=2.0), fast)
    headings = [s.heading for s in drive(turns, turns.path.period / 2, 0.005)]
    assert max(headings) == pytest.approx(math.pi / 2, abs=0.02)


def test_camera_velocity_is_the_derivative_of_its_position_with_an_offset() -> None:
    robot = GroundRobot(RobotPath((Segment(50.0, 1.0, 0.6),)), RobotLimits(a_max=1e6), camera_offset=(0.4, -0.2, 0.3))
    robot.step(0.01)
    h = 1e-4
    s0 = robot.state()
    p0 = robot.camera_position()
    robot.step(h)
    p1 = robot.camera_position()
    np.testing.assert_allclose((p1 - p0) / h, robot.camera_velocity(s0), atol=1e-3)
    assert p0[2] == pytest.approx(0.3)


def test_plan_is_the_robots_own_future() -> None:
    path = sharp_turns(speed=1.5, leg=1.0, turn_rate=2.0)
    robot = GroundRobot(path, camera_offset=(0.2, 0.0, 0.0))
    drive(robot, 0.73, 0.01)
    times, heads, accs = robot.plan(20, 0.1)
    v0 = robot.camera_velocity()
    vel = []
    for i in range(20):
        s = robot.step(0.1)
        assert s.time == pytest.approx(times[i])
        assert s.heading == pytest.approx(heads[i], abs=1e-12)
        vel.append(robot.camera_velocity(s))
    # the mean accelerations integrate to the camera's velocity at every stage end
    np.testing.assert_allclose(v0 + np.cumsum(accs, axis=0) * 0.1, np.array(vel), atol=1e-12)


@given(seed=st.integers(0, 2**31 - 1), ox=st.floats(-0.5, 0.5), oy=st.floats(-0.5, 0.5),
       dt=st.sampled_from([0.01, 0.02, 0.1]), steps=st.integers(0, 300))
@settings(max_examples=40, deadline=None)
def test_plan_equals_stepping_a_copy_on_random_drives(seed: int, ox: float, oy: float, dt: float, steps: int) -> None:
    robot = GroundRobot(random_drive(seed, duration=8.0, speed=3.0, turn_rate=2.5),
                        RobotLimits(v_max=2.5, a_max=1.5, a_brake=3.0, omega_max=2.0), camera_offset=(ox, oy, 0.3),
                        start=(1.0, -2.0, 0.4))
    drive(robot, steps * 0.01, 0.01)
    assert_plan_is_the_ghosts(robot, 12, dt)


def test_plan_rejects_a_bad_horizon_or_stage() -> None:
    robot = GroundRobot(figure_eight())
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="horizon"):
            robot.plan(bad, 0.1)  # type: ignore[arg-type]
    for bad_dt in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="dt"):
            robot.plan(5, bad_dt)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"v_max": 0.0}, "robot.v_max"), ({"a_max": float("nan")}, "robot.a_max"), ({"omega_max": -1}, "robot.omega_max")],
)
def test_bad_limits_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RobotLimits(**kwargs)


def test_bad_paths_and_steps_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="segments must not be empty"):
        RobotPath(())
    with pytest.raises(ValueError, match="segment.speed"):
        Segment(1.0, -1.0)
    robot = GroundRobot(figure_eight())
    with pytest.raises(ValueError, match="dt must be a positive"):
        robot.step(float("nan"))
    with pytest.raises(ValueError, match="horizon"):
        robot.plan(0, 0.1)
