"""The ground robot simulated beside the plant: readings (odometry noise, plan), camera fixes."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.config import FieldOfView
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario
from fovmpc.vehicle.base import VehicleState
from fovmpc.world.robot import RobotWorld
from fovmpc.world.spec import RobotSpec
from tests.vehicle.test_ground_robot import assert_plan_is_the_ghosts

C_REF = np.array([0.0, 0.0, 17.0])


def world(spec: RobotSpec, plan: bool = True, seeds: tuple[int, int, int] = (1, 2, 3)) -> RobotWorld:
    return RobotWorld(spec, FieldOfView(), C_REF, 10, 0.1, plan, *seeds)


def vehicle(t: float, p: np.ndarray) -> VehicleState:
    return VehicleState(time=t, position=np.asarray(p, dtype=float), velocity=np.zeros(3), acceleration=np.zeros(3),
                        rotation=np.eye(3), angular_rate=np.zeros(3))


def test_reading_is_truth_without_noise_and_carries_the_plan() -> None:
    rw = world(RobotSpec(path="figure_eight", camera_offset=(0.1, 0.0, 0.3)))
    for _ in range(150):
        rw.step(0.01)
    r = rw.reading()
    st = rw.state()
    assert r.time == st.time and r.heading == st.heading and r.speed == st.speed
    np.testing.assert_array_equal(r.position, st.position)
    assert r.plan_headings is not None and r.plan_headings.shape == (10,)
    assert r.plan_accelerations is not None and r.plan_accelerations.shape == (10, 3)
    np.testing.assert_allclose(rw.reference_position(), rw.to_world(C_REF))
    pose, p_c, p_ref = rw.poses()  # the per-step log's one-rotation form: the same numbers
    assert (pose.time, pose.heading, pose.speed) == (st.time, st.heading, st.speed)
    np.testing.assert_array_equal(p_c, rw.camera_position())
    np.testing.assert_array_equal(p_ref, rw.reference_position())
    np.testing.assert_allclose(rw.camera_frame(rw.reference_position()), C_REF, atol=1e-12)
    assert world(RobotSpec(), plan=False).reading().plan_headings is None


def test_odometry_noise_is_seeded() -> None:
    spec = RobotSpec(odometry={"position_std": 0.1, "heading_std": 0.05, "speed_std": 0.1})
    a, b, c = world(spec), world(spec), world(spec, seeds=(1, 9, 3))
    ra, rb, rc = a.reading(), b.reading(), c.reading()
    assert ra.heading == rb.heading and ra.heading != rc.heading and ra.heading != 0.0
    a.reset()
    assert a.reading().heading == ra.heading


def test_camera_fix_is_in_the_camera_frame_and_missing_outside() -> None:
    rw = world(RobotSpec(path="sharp_turns", fixes="camera", camera={"latency": 0.0, "std": 0.0, "std_per_m": 0.0}))
    for _ in range(100):
        rw.step(0.01)
    t = rw.state().time
    c = np.array([0.5, -0.5, 17.0])
    fix = rw.camera_fix(vehicle(t, rw.to_world(c)))
    assert fix is not None and fix.frame == "camera"
    np.testing.assert_allclose(fix.position, c, atol=1e-12)
    rw.step(0.1)
    outside = rw.to_world(np.array([5.0, 0.0, 17.0]))  # |x| > 0.2 z
    assert rw.camera_fix(vehicle(rw.state().time, outside)) is None
    with pytest.raises(ValueError, match="world-frame"):
        world(RobotSpec()).camera_fix(vehicle(0.0, C_REF))


ROBOT_SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("robot_*.toml"))


@pytest.mark.parametrize("name", ROBOT_SCENARIOS)
def test_published_plan_is_the_robots_own_motion_on_the_shipped_paths(name: str) -> None:
    """The scalar plan equals a copy of the robot stepped over the horizon (1e-12) on every packaged robot
    scenario's path, limits and camera mounting, every 25th control step of the run (the envelope's base at its
    fastest speed and turn rate too)."""
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml")
    specs = [sc.robot]
    if name == "robot_envelope":
        specs.append(load_scenario(SCENARIO_DIR / f"{name}.toml",
                                   {"robot": {"path_params": {"speed": 10.0, "turn_rate": 3.0}}}).robot)
    for spec in specs:
        assert spec is not None
        rw = RobotWorld(spec, sc.mpc.fov, sc.mpc.reference, sc.mpc.horizon, sc.mpc.dt, True, sc.seed, 2, 3)
        for k in range(sc.steps):
            if k % 25 == 0:
                assert_plan_is_the_ghosts(rw.robot, sc.mpc.horizon, sc.mpc.dt)
            rw.step(sc.control_period)
