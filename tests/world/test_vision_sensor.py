"""The camera in the loop as a sensor: frames on the frame clock, fixes stamped at capture, delivered after
the latency, in the frame the controller expects, close to the truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cv2")

from fovmpc.sensors.camera import camera_frame  # noqa: E402
from fovmpc.vehicle.base import VehicleState  # noqa: E402
from fovmpc.vehicle.ground_robot import RobotState  # noqa: E402
from fovmpc.vision.camera import rotation_z  # noqa: E402
from fovmpc.world.spec import VisionSpec  # noqa: E402
from fovmpc.world.vision_sensor import VisionSensor  # noqa: E402


def _state(t: float, p: np.ndarray, yaw: float = 0.0) -> VehicleState:
    z = np.zeros(3)
    return VehicleState(time=t, position=p, velocity=np.array([0.5, 0.0, 0.0]), acceleration=z,
                        rotation=rotation_z(yaw), angular_rate=z)


def test_fixes_are_stamped_at_capture_and_delivered_after_the_latency() -> None:
    spec = VisionSpec(calibration="lab", latency=0.03, tag_size=0.15)
    s = VisionSensor(spec, seed=1)
    dt = 0.01
    got = []
    for k in range(40):
        t = k * dt
        p = np.array([0.1 + 0.5 * t, -0.05, 3.0])
        fix = s.measure(_state(t, p, 0.3))
        due = {int(math.ceil(j * 100 / 60 - 1e-9)) for j in range(25)}  # the steps at or after k / 60 s
        assert s.step.frames == (1 if k in due else 0)
        if fix is not None:
            got.append((t, fix, p))
            assert s.step.latency_s == pytest.approx(t - fix.time)
    assert len(got) >= 20
    for t, fix, _ in got:
        assert fix.frame == "world"
        assert t - fix.time >= 0.03 - 1e-9 and t - fix.time < 0.03 + 0.01 + 1e-9
        truth = np.array([0.1 + 0.5 * fix.time, -0.05, 3.0])
        assert np.linalg.norm(fix.position - truth) < 0.01 * 3.0  # ≤ 1 % of range
        assert fix.covariance.shape == (3, 3) and np.all(np.linalg.eigvalsh(fix.covariance) > 0)
    assert s.stats["frames"] == 24  # 60 Hz over 0.4 s, one frame at the first step at or after k / 60
    assert s.stats["fixes"] == s.stats["frames_with_fix"] > 0


def test_camera_on_a_turning_robot_gives_camera_frame_fixes() -> None:
    spec = VisionSpec(calibration="paper", latency=0.0, tag_size=0.4)
    offset = (0.2, 0.0, 0.3)
    s = VisionSensor(spec, offset, moving=True, seed=2)
    robot = RobotState(time=0.0, position=np.array([2.0, -1.0, 0.0]), heading=0.7, speed=1.0, turn_rate=0.3,
                       accel=0.0)
    p_c = robot.position + rotation_z(robot.heading) @ np.array(offset)
    p = p_c + rotation_z(robot.heading) @ np.array([0.8, -0.5, 17.0])
    fix = s.measure(_state(0.0, p, 1.0), robot)
    assert fix is not None and fix.frame == "camera"
    c = camera_frame(p, p_c, robot.heading)
    assert np.linalg.norm(fix.position - c) < 0.01 * 17.0
    assert s.step.error_m == pytest.approx(float(np.linalg.norm(fix.position - c)))


def test_no_fix_when_the_vehicle_is_out_of_the_image() -> None:
    s = VisionSensor(VisionSpec(calibration="lab", latency=0.0, tag_size=0.15), seed=3)
    fix = s.measure(_state(0.0, np.array([3.0, 0.0, 3.0])))  # 45° off the axis: outside the image
    assert fix is None and s.step.frames == 1 and s.step.fixes == 0
    assert math.isnan(s.step.error_m)
