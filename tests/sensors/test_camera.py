"""The robot's camera as a sensor: camera-frame fixes, range-dependent noise, latency, no fix when unseen."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fovmpc.config import FieldOfView
from fovmpc.sensors.camera import CameraSensor, camera_frame
from fovmpc.vehicle.base import VehicleState
from fovmpc.vehicle.ground_robot import RobotState


def vehicle(t: float, p) -> VehicleState:
    return VehicleState(time=t, position=np.asarray(p, float), velocity=np.zeros(3), rotation=np.eye(3),
                        angular_rate=np.zeros(3), acceleration=np.zeros(3))


def robot(t: float, heading: float) -> RobotState:
    return RobotState(t, np.zeros(3), heading, 0.0, 0.0, 0.0)


def test_camera_frame_rotates_by_the_heading() -> None:
    c = camera_frame([1.0, 0.0, 17.0], [0.0, 0.0, 0.0], math.pi / 2)
    np.testing.assert_allclose(c, [0.0, -1.0, 17.0], atol=1e-15)


def test_fixes_are_late_noisy_with_range_and_absent_outside() -> None:
    cam = CameraSensor(fov=FieldOfView(), std=0.01, std_per_m=0.01, rate_hz=10.0, latency=0.25, seed=3)
    got = []
    for k in range(101):
        t = k * 0.01
        p = [0.5, 0.0, 17.0] if t < 0.5 else [10.0, 0.0, 17.0]  # outside from 0.5 s
        fix = cam.measure(vehicle(t, p), robot(t, 0.0), [0.0, 0.0, 0.0])
        if fix is not None:
            got.append((t, fix))
    # frames at 0.0 … 0.4 s are inside and delivered 0.25 s later; later frames are outside: none
    assert [round(f.time, 6) for _, f in got] == [0.0, 0.1, 0.2, 0.3, 0.4]
    assert all(t_del == pytest.approx(f.time + 0.25, abs=0.011) for t_del, f in got)
    sig = 0.01 + 0.01 * math.hypot(0.5, 17.0)
    np.testing.assert_allclose(got[0][1].covariance, np.eye(3) * sig**2)


def test_noise_statistics_match_sigma() -> None:
    cam = CameraSensor(std=0.02, std_per_m=0.0, rate_hz=100.0, latency=0.0, seed=11)
    errs = []
    for k in range(4000):
        t = k * 0.01
        fix = cam.measure(vehicle(t, [0.2, -0.1, 17.5]), robot(t, 0.3), [0.0, 0.0, 0.0])
        errs.append(fix.position - camera_frame([0.2, -0.1, 17.5], [0, 0, 0], 0.3))
    assert np.std(np.array(errs), axis=0) == pytest.approx([0.02] * 3, rel=0.05)


def test_dropout_probability_and_bad_settings() -> None:
    cam = CameraSensor(rate_hz=100.0, latency=0.0, dropout_probability=0.3, seed=5)
    n = sum(cam.measure(vehicle(k * 0.01, [0, 0, 17]), robot(k * 0.01, 0.0), [0, 0, 0]) is not None for k in range(5000))
    assert n / 5000 == pytest.approx(0.7, abs=0.03)
    with pytest.raises(ValueError, match="camera.dropout_probability"):
        CameraSensor(dropout_probability=1.0)
    with pytest.raises(ValueError, match="camera.latency"):
        CameraSensor(latency=-0.1)
