"""Eq. (8) with gravity explicit: world acceleration, exact cases, low-pass, a constant push recovered."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fovmpc.estimation.disturbance import DisturbanceEstimator, world_acceleration
from fovmpc.model import discrete_model
from fovmpc.sensors.base import ImuReading
from fovmpc.vehicle.attitude import acceleration_to_attitude, rotation_zyx

G = 9.81


def imu(f: np.ndarray, attitude: tuple[float, float, float], t: float = 0.0) -> ImuReading:
    return ImuReading(time=t, specific_force=np.asarray(f, float), angular_rate=np.zeros(3), attitude=np.array(attitude))


def test_world_acceleration_hover_and_tilted() -> None:
    np.testing.assert_allclose(world_acceleration(imu([0, 0, G], (0, 0, 1.2))), 0.0, atol=1e-15)
    # pitched 30° holding altitude: f = (0, 0, g / cos 30°) → a = (g tan 30°, 0, 0)
    th = math.radians(30)
    a = world_acceleration(imu([0, 0, G / math.cos(th)], (0, th, 0)))
    np.testing.assert_allclose(a, [G * math.tan(th), 0, 0], atol=1e-14)
    # free fall: the accelerometer reads zero
    np.testing.assert_allclose(world_acceleration(imu([0, 0, 0], (0.3, 0.2, 0.1))), [0, 0, -G], atol=1e-15)
    # another g
    np.testing.assert_allclose(world_acceleration(imu([0, 0, 10], (0, 0, 0)), g=10.0), 0.0, atol=1e-15)


def test_exact_command_gives_zero_disturbance_and_model_b() -> None:
    rng = np.random.default_rng(1)
    est = DisturbanceEstimator(0.1)
    B = discrete_model(0.1).B
    np.testing.assert_array_equal(est.B_d, B)
    for _ in range(20):
        u = rng.uniform([-5, -5, -5], [5, 5, 7])
        yaw = rng.uniform(-3, 3)
        cmd = acceleration_to_attitude(u, 0.0, yaw)
        R = rotation_zyx(cmd.roll, cmd.pitch, yaw)
        f = np.array([0.0, 0.0, cmd.thrust_acc])  # what a perfect vehicle's accelerometer reads
        w = est.update((f, R), u, 0.01)
        np.testing.assert_allclose(w, 0.0, atol=1e-12)
    d = np.array([0.3, -0.2, 0.1])
    w = est.update(imu(R.T @ (u + d + [0, 0, G]), (cmd.roll, cmd.pitch, yaw)), u, 0.01)
    # ω = B_d(0.1) d: built for the model step, not the 0.01 s sample interval
    np.testing.assert_allclose(w, B @ d, atol=1e-12)
    np.testing.assert_allclose(est.acceleration, d, atol=1e-12)
    np.testing.assert_allclose(est.omega, w, atol=0)


def test_tuple_and_imu_reading_agree() -> None:
    att = (0.1, -0.2, 0.7)
    f = np.array([0.5, -0.4, 10.3])
    a, b = DisturbanceEstimator(0.1), DisturbanceEstimator(0.1)
    wa = a.update(imu(f, att), [0.1, 0.2, 0.3], 0.01)
    wb = b.update((f, rotation_zyx(*att)), [0.1, 0.2, 0.3], 0.01)
    np.testing.assert_array_equal(wa, wb)


def test_low_pass_is_the_exact_first_order_response() -> None:
    tau, dt = 0.5, 0.01
    est = DisturbanceEstimator(0.1, time_constant=tau)
    d = np.array([1.0, -2.0, 0.5])
    f = d + [0, 0, G]  # level, u = 0
    for n in range(1, 101):
        est.update((f, np.eye(3)), np.zeros(3), dt)
    np.testing.assert_allclose(est.acceleration, d * (1 - math.exp(-100 * dt / tau)), rtol=1e-12)
    est.reset()
    np.testing.assert_array_equal(est.acceleration, 0.0)
    np.testing.assert_array_equal(est.omega, 0.0)


def test_constant_push_recovered_within_10_percent() -> None:
    """Random commands, attitude from Eq. (1), a constant push, noisy IMU; estimate after settling."""
    rng = np.random.default_rng(5)
    dt, tau = 0.01, 1.0
    push = np.array([0.8, -0.5, 0.3])
    est = DisturbanceEstimator(0.1, time_constant=tau)
    u_prev = np.zeros(3)
    roll = pitch = 0.0
    yaw = 0.2
    errs = []
    for k in range(1500):  # 15 s
        # the vehicle flew u_prev (through its attitude) plus the push over the last interval
        a_true = u_prev + push
        R = rotation_zyx(roll, pitch, yaw)
        f = R.T @ (a_true + [0, 0, G]) + rng.normal(0.0, 0.3, 3)
        att_meas = np.array([roll, pitch, yaw]) + rng.normal(0.0, math.radians(0.2), 3)
        est.update(imu(f, tuple(att_meas), k * dt), u_prev, dt)
        if k * dt > 5.0 * tau:  # settled: e^{-5} of the initial error left
            errs.append(np.linalg.norm(est.acceleration - push) / np.linalg.norm(push))
        # next command
        u_prev = rng.uniform([-2, -2, -2], [2, 2, 2])
        cmd = acceleration_to_attitude(u_prev, 0.0, yaw)
        roll, pitch = cmd.roll, cmd.pitch
    errs = np.array(errs)
    assert errs.max() < 0.10
    assert errs.mean() < 0.05


def test_raw_estimate_without_filter_is_noise_free_exact() -> None:
    est = DisturbanceEstimator(0.05)
    d = np.array([0.2, 0.4, -0.6])
    u = np.array([1.0, 0.0, -1.0])
    est.update(((u + d + [0, 0, G]), np.eye(3)), u, 0.02)
    np.testing.assert_allclose(est.acceleration, d, atol=1e-14)
    np.testing.assert_allclose(est.omega, discrete_model(0.05).B @ d, atol=1e-15)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda e: e.update((np.zeros(3), np.eye(3)), [np.nan, 0, 0], 0.01), "u_prev must be finite"),
        (lambda e: e.update((np.zeros(3), np.eye(3)), [0, 0], 0.01), "u_prev must have shape"),
        (lambda e: e.update((np.zeros(2), np.eye(3)), np.zeros(3), 0.01), "specific_force must have shape"),
        (lambda e: e.update((np.zeros(3), np.eye(2)), np.zeros(3), 0.01), "rotation must have shape"),
        (lambda e: e.update(imu([np.nan, 0, 0], (0, 0, 0)), np.zeros(3), 0.01), "imu.specific_force must be finite"),
        (lambda e: e.update(imu([0, 0, G], (np.nan, 0, 0)), np.zeros(3), 0.01), "imu.attitude must be finite"),
        (lambda e: e.update((np.zeros(3), np.eye(3)), np.zeros(3), 0.0), "dt must be positive"),
        (lambda e: e.update(42, np.zeros(3), 0.01), "measurement must be"),
    ],
)
def test_bad_input_names_the_argument(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call(DisturbanceEstimator(0.1, time_constant=0.2))


def test_constructor_validation() -> None:
    with pytest.raises(ValueError, match="dt_model"):
        DisturbanceEstimator(0.0)
    with pytest.raises(ValueError, match="time_constant"):
        DisturbanceEstimator(0.1, time_constant=-1.0)
    with pytest.raises(ValueError, match="g must"):
        DisturbanceEstimator(0.1, g=float("nan"))
