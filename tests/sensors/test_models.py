"""Sensor models read only a VehicleState."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fovmpc.config import FieldOfView
from fovmpc.sensors.base import ImuReading, PositionFix
from fovmpc.sensors.models import ImuSensor, PositionSensor, noise_std_from_density
from fovmpc.vehicle.attitude import rotation_zyx
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand, VehicleState
from fovmpc.vehicle.linear_plant import LinearPlant


def _state(t: float, p: tuple[float, float, float] = (0.0, 0.0, 17.0), **kw: np.ndarray) -> VehicleState:
    return VehicleState(
        time=t,
        position=np.array(p),
        velocity=kw.get("velocity", np.zeros(3)),
        acceleration=kw.get("acceleration", np.zeros(3)),
        rotation=kw.get("rotation", np.eye(3)),
        angular_rate=kw.get("angular_rate", np.zeros(3)),
    )


def test_position_sensor_slower_than_the_loop() -> None:
    sensor = PositionSensor(std=0.0, rate_hz=5.0)
    fixes = [sensor.measure(_state(0.1 * k)) for k in range(20)]  # 10 Hz loop, t accumulates round-off
    got = [k for k, f in enumerate(fixes) if f is not None]
    assert got == list(range(0, 20, 2))
    for k in got:
        fix = fixes[k]
        assert isinstance(fix, PositionFix)
        assert fix.time == pytest.approx(0.1 * k)
        np.testing.assert_array_equal(fix.position, [0.0, 0.0, 17.0])


def test_position_sensor_faster_than_the_loop_reports_every_call() -> None:
    sensor = PositionSensor(std=0.001, rate_hz=100.0)
    fixes = [sensor.measure(_state(k * 0.1)) for k in range(10)]
    assert all(f is not None for f in fixes)
    assert [round(f.time, 9) for f in fixes if f is not None] == [round(0.1 * k, 9) for k in range(10)]
    # the same call twice at one time yields one fix
    assert sensor.measure(_state(0.9)) is None


def test_position_sensor_dropouts_and_field_of_view() -> None:
    sensor = PositionSensor(std=0.0, rate_hz=10.0, dropouts=[(0.5, 0.8), (1.5, 1.6)])
    fixes = [sensor.measure(_state(0.1 * k)) for k in range(20)]
    lost = [k for k, f in enumerate(fixes) if f is None]
    assert lost == [5, 6, 7, 15]
    assert sensor.in_dropout(0.55) and not sensor.in_dropout(0.8)
    cam = PositionSensor(std=0.0, rate_hz=10.0, fov=FieldOfView())
    assert cam.measure(_state(0.0, (0.0, 0.0, 17.0))) is not None
    assert cam.measure(_state(0.1, (4.0, 0.0, 17.0))) is None  # |x| > 0.2·z
    assert cam.measure(_state(0.2, (0.0, 0.0, 20.0))) is None  # above z_max
    assert PositionSensor(fov={"z_max": 21.0}).measure(_state(0.0, (0.0, 0.0, 20.0))) is not None


def test_position_noise_statistics_and_seeding() -> None:
    std = np.array([0.01, 0.02, 0.05])
    sensor = PositionSensor(std=std, rate_hz=100.0, seed=4)
    fixes = [sensor.measure(_state(0.01 * k)) for k in range(20000)]
    err = np.array([f.position for f in fixes if f is not None]) - [0.0, 0.0, 17.0]
    assert err.shape == (20000, 3)
    np.testing.assert_allclose(err.std(axis=0), std, rtol=0.03)
    assert np.all(np.abs(err.mean(axis=0)) < 0.05 * std)
    np.testing.assert_allclose(fixes[0].covariance, np.diag(std**2))
    again = PositionSensor(std=std, rate_hz=100.0, seed=4)
    np.testing.assert_array_equal(again.measure(_state(0.0)).position, fixes[0].position)
    sensor.reset()
    np.testing.assert_array_equal(sensor.measure(_state(0.0)).position, fixes[0].position)


def test_noise_density_convention() -> None:
    """RotorPy: σ = density · √(rate / 2)."""
    np.testing.assert_allclose(noise_std_from_density(0.0005, 100.0), 0.0005 * math.sqrt(50.0))
    s = PositionSensor.from_noise_density(0.0005, 200.0, seed=1)
    np.testing.assert_allclose(s.std, 0.0005 * 10.0)
    assert s.rate_hz == 200.0
    imu = ImuSensor.from_noise_density(0.038, 0.01, 500.0)
    np.testing.assert_allclose(imu.accel_std, 0.038 * math.sqrt(250.0))
    np.testing.assert_allclose(imu.gyro_std, 0.01 * math.sqrt(250.0))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(std=-0.1), "std"),
        (dict(rate_hz=0.0), "rate_hz"),
        (dict(dropouts=[(1.0, 0.5)]), r"dropouts\[0\]"),
        (dict(dropouts=[(1.0,)]), r"dropouts\[0\]"),
        (dict(seed=1.5), "seed"),
        (dict(fov="wide"), "fov"),
    ],
)
def test_position_sensor_validation(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"PositionSensor.{field}"):
        PositionSensor(**kwargs)


def test_imu_reads_the_state_exactly_without_noise() -> None:
    R = rotation_zyx(0.1, -0.2, 0.7)
    acc = np.array([0.5, -0.3, 0.2])
    s = _state(1.25, rotation=R, acceleration=acc, angular_rate=np.array([0.01, 0.02, 0.3]))
    r = ImuSensor().measure(s)
    assert isinstance(r, ImuReading)
    assert r.time == 1.25
    np.testing.assert_allclose(r.specific_force, s.specific_force_body, atol=1e-12)
    np.testing.assert_allclose(r.angular_rate, [0.01, 0.02, 0.3])
    np.testing.assert_allclose(r.attitude, [0.1, -0.2, 0.7], atol=1e-12)


def test_imu_on_the_linear_plant() -> None:
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3), yaw=0.3)
    imu = ImuSensor()
    np.testing.assert_allclose(imu.measure(plant.state()).specific_force, [0.0, 0.0, GRAVITY], atol=1e-12)
    cmd = AttitudeCommand(roll=0.15, pitch=0.0, yaw_rate=0.0, thrust_acc=12.0)
    plant.step(cmd, 0.1)
    r = imu.measure(plant.state())
    # an accelerometer on a rigid body reads the thrust alone: (0, 0, a_b) in the body frame
    np.testing.assert_allclose(r.specific_force, [0.0, 0.0, 12.0], atol=1e-12)
    np.testing.assert_allclose(r.attitude, [0.15, 0.0, 0.3], atol=1e-12)


def test_imu_noise_and_bias() -> None:
    imu = ImuSensor(accel_std=0.1, gyro_std=(0.01, 0.02, 0.03), accel_bias=(0.05, 0.0, -0.05), attitude_std=0.002, seed=9)
    s = _state(0.0)
    rs = [imu.measure(s) for _ in range(20000)]
    f = np.array([r.specific_force for r in rs])
    w = np.array([r.angular_rate for r in rs])
    att = np.array([r.attitude for r in rs])
    np.testing.assert_allclose(f.mean(axis=0), [0.05, 0.0, GRAVITY - 0.05], atol=0.005)
    np.testing.assert_allclose(f.std(axis=0), 0.1, rtol=0.03)
    np.testing.assert_allclose(w.std(axis=0), [0.01, 0.02, 0.03], rtol=0.03)
    np.testing.assert_allclose(att.std(axis=0), 0.002, rtol=0.03)
    imu.reset()
    np.testing.assert_array_equal(imu.measure(s).specific_force, rs[0].specific_force)
    with pytest.raises(ValueError, match="ImuSensor.accel_std"):
        ImuSensor(accel_std=(0.1, 0.1))
    with pytest.raises(ValueError, match="ImuSensor.gyro_bias"):
        ImuSensor(gyro_bias=(0.0, math.inf, 0.0))
