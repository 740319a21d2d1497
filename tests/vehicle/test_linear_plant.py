"""LinearPlant: ideal inner loop + exact double integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fovmpc.vehicle.disturbances import ConstantAcceleration, ForcePulse, UniformAcceleration
from fovmpc.vehicle.attitude import AttitudeLimits, acceleration_to_attitude, euler_zyx
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand, Plant
from fovmpc.vehicle.linear_plant import LinearPlant

HOVER = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=GRAVITY)


def test_is_a_plant_and_resets_level() -> None:
    plant = LinearPlant()
    assert isinstance(plant, Plant)
    plant.reset(np.array([0.5, -0.2, 17.0]), np.array([0.1, 0.0, -0.3]), yaw=0.4)
    s = plant.state()
    assert s.time == 0.0
    np.testing.assert_allclose(s.position, [0.5, -0.2, 17.0])
    np.testing.assert_allclose(s.velocity, [0.1, 0.0, -0.3])
    np.testing.assert_allclose(s.acceleration, 0.0)
    assert s.yaw == pytest.approx(0.4)
    np.testing.assert_allclose(s.specific_force_body, [0.0, 0.0, GRAVITY], atol=1e-12)


def test_hover_command_holds_still() -> None:
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    for _ in range(100):
        plant.step(HOVER, 0.1)
    s = plant.state()
    np.testing.assert_allclose(s.position, [0.0, 0.0, 17.0], atol=1e-9)
    assert s.time == pytest.approx(10.0)


def test_attitude_mapping_round_trip_is_the_double_integrator(rng: np.random.Generator) -> None:
    """acceleration_to_attitude → LinearPlant realises u exactly: p += v dt + ½u dt², v += u dt."""
    plant = LinearPlant()
    p = np.array([1.0, -1.0, 17.5])
    v = np.array([0.3, -0.2, 0.1])
    plant.reset(p, v, yaw=0.7)
    dt = 0.1
    limits = AttitudeLimits()
    for _ in range(50):
        s = plant.state()
        u = rng.uniform([-5.0, -5.0, -5.0], [5.0, 5.0, 7.0])
        cmd = acceleration_to_attitude(u, yaw_des=0.0, yaw=s.yaw, limits=limits)
        assert not cmd.saturated
        plant.step(cmd, dt)
        p = p + v * dt + 0.5 * u * dt**2
        v = v + u * dt
        s = plant.state()
        np.testing.assert_allclose(s.position, p, atol=1e-10)
        np.testing.assert_allclose(s.velocity, v, atol=1e-10)
        np.testing.assert_allclose(s.acceleration, u, atol=1e-12)
        roll, pitch, _ = euler_zyx(s.rotation)
        assert roll == pytest.approx(cmd.roll, abs=1e-12)
        assert pitch == pytest.approx(cmd.pitch, abs=1e-12)


def test_yaw_integrates_the_yaw_rate() -> None:
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3), yaw=0.1)
    cmd = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.5, thrust_acc=GRAVITY)
    for _ in range(10):
        plant.step(cmd, 0.1)
    s = plant.state()
    assert s.yaw == pytest.approx(0.1 + 0.5 * 1.0)
    np.testing.assert_allclose(s.angular_rate, [0.0, 0.0, 0.5], atol=1e-12)
    # level, pure yaw: no translation
    np.testing.assert_allclose(s.position, [0.0, 0.0, 17.0], atol=1e-12)


def test_disturbance_is_added_per_step() -> None:
    dt = 0.1
    dist = UniformAcceleration(period=dt, seed=7)
    plant = LinearPlant(disturbance=dist)
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    v = np.zeros(3)
    for k in range(30):
        plant.step(HOVER, dt)
        w = dist.acceleration(k * dt + 0.5 * dt)
        np.testing.assert_allclose(plant.last_disturbance, w)
        np.testing.assert_allclose(plant.state().acceleration, w, atol=1e-12)
        v = v + w * dt
    np.testing.assert_allclose(plant.state().velocity, v, atol=1e-12)


def test_constant_acceleration_disturbance_integrates_exactly() -> None:
    plant = LinearPlant(disturbance=ConstantAcceleration((0.2, -0.1, 0.05)))
    plant.reset(np.zeros(3), np.zeros(3))
    for _ in range(20):
        plant.step(HOVER, 0.05)
    np.testing.assert_allclose(plant.state().position, 0.5 * np.array([0.2, -0.1, 0.05]) * 1.0**2, atol=1e-12)


def test_force_pulse_on_the_step_grid_gives_accel_times_duration() -> None:
    pulse = ForcePulse(time=0.3, duration=0.2, accel=(2.0, 0.0, -1.0))
    plant = LinearPlant(disturbance=pulse)
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    vx = []
    t = 0.0
    for _ in range(10):
        plant.step(HOVER, 0.1)
        t += 0.1
        vx.append(plant.state().velocity[0])
    # zero before 0.3 s, ramps over [0.3, 0.5), then constant 2·0.2 = 0.4 m/s
    np.testing.assert_allclose(vx[:3], 0.0)
    assert vx[3] == pytest.approx(0.2)
    np.testing.assert_allclose(vx[4:], 0.4)
    assert plant.state().velocity[2] == pytest.approx(-0.2)


def test_push_changes_velocity_instantly() -> None:
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    plant.step(HOVER, 0.1)
    plant.push(np.array([1.0, -0.5, 0.0]))
    s = plant.state()
    np.testing.assert_allclose(s.velocity, [1.0, -0.5, 0.0])
    np.testing.assert_allclose(s.position, [0.0, 0.0, 17.0])
    plant.step(HOVER, 0.1)
    np.testing.assert_allclose(plant.state().position, [0.1, -0.05, 17.0], atol=1e-12)


def test_tilted_thrust_accelerates_sideways() -> None:
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3), yaw=0.5 * math.pi)
    theta = 0.2
    cmd = AttitudeCommand(roll=0.0, pitch=theta, yaw_rate=0.0, thrust_acc=GRAVITY / math.cos(theta))
    plant.step(cmd, 0.1)
    # pitch forward with the nose along +y (yaw = 90°): accelerates along +y
    np.testing.assert_allclose(plant.state().acceleration, [0.0, GRAVITY * math.tan(theta), 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("field", "value"), [("roll", math.nan), ("pitch", math.inf), ("yaw_rate", math.nan), ("thrust_acc", math.nan)]
)
def test_non_finite_command_is_rejected(field: str, value: float) -> None:
    plant = LinearPlant()
    kwargs = dict(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=GRAVITY)
    kwargs[field] = value
    with pytest.raises(ValueError, match=field):
        plant.step(AttitudeCommand(**kwargs), 0.1)


def test_bad_arguments_are_rejected() -> None:
    plant = LinearPlant()
    with pytest.raises(ValueError, match="dt"):
        plant.step(HOVER, 0.0)
    with pytest.raises(ValueError, match="position"):
        plant.reset(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="delta_v"):
        plant.push(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="disturbance"):
        LinearPlant(disturbance=object())  # type: ignore[arg-type]
