"""RotorPyPlant: the real RotorPy 3.0.0 Hummingbird (no mocks)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from fovmpc.config import FieldOfView
from fovmpc.sensors.models import ImuSensor
from fovmpc.vehicle.disturbances import ConstantWind, ForcePulse
from fovmpc.vehicle.attitude import acceleration_to_attitude
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand, Plant
from fovmpc.vehicle.rotorpy_plant import RotorPyPlant

REF = np.array([0.0, 0.0, 17.0])
LEVEL = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=GRAVITY)


def _pd_hover(plant: RotorPyPlant, seconds: float, dt: float = 0.02) -> np.ndarray:
    """Fly a PD acceleration law → acceleration_to_attitude → plant; return the position errors (n, 3)."""
    errors = []
    for _ in range(int(round(seconds / dt))):
        s = plant.state()
        u = -4.0 * (s.position - REF) - 3.0 * s.velocity
        plant.step(acceleration_to_attitude(u, yaw_des=0.0, yaw=s.yaw), dt)
        errors.append(plant.state().position - REF)
    return np.array(errors)


def test_import_is_lazy_and_torch_free() -> None:
    code = (
        "import sys\n"
        "import fovmpc.vehicle.rotorpy_plant as m\n"
        "assert 'rotorpy' not in sys.modules, 'rotorpy imported eagerly'\n"
        "m.RotorPyPlant()\n"
        "assert 'rotorpy' in sys.modules\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_hover_10_s_with_pd_law_stays_within_half_a_metre() -> None:
    plant = RotorPyPlant()
    assert isinstance(plant, Plant)
    plant.reset(REF + np.array([0.2, -0.15, 0.1]), np.array([0.2, 0.1, 0.0]))
    err = np.linalg.norm(_pd_hover(plant, 10.0), axis=1)
    assert err.max() < 0.5
    assert err[-50:].max() < 0.02  # settled over the last second
    s = plant.state()
    assert s.time == pytest.approx(10.0)
    # an ideal IMU on the settled vehicle reads (0, 0, g)
    np.testing.assert_allclose(ImuSensor().measure(s).specific_force, [0.0, 0.0, GRAVITY], atol=0.02)


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (math.sqrt(0.5), -math.sqrt(0.5), 0.0)])
def test_constant_wind_drags_the_vehicle_downwind(direction: tuple[float, float, float]) -> None:
    d = np.array(direction)
    wind = 2.0 * d
    plant = RotorPyPlant(wind=ConstantWind(wind))
    plant.reset(REF, np.zeros(3))
    acc = []
    for _ in range(10):  # 0.2 s, level, thrust = weight
        plant.step(LEVEL, 0.02)
        acc.append(plant.state().acceleration)
    a = np.mean(acc, axis=0)
    a_h = a[:2]
    along = float(a_h @ d[:2])
    drag = plant.mass * along
    assert drag > 0.2  # N; RotorPy's rotor H-force + parasitic drag: about 0.45 N at 2 m/s
    assert np.linalg.norm(a_h - along * d[:2]) < 1e-6 * max(1.0, along)  # in the wind direction
    np.testing.assert_allclose(plant.wind_velocity, wind)

    still = RotorPyPlant(wind=ConstantWind(wind), aero=False)
    still.reset(REF, np.zeros(3))
    for _ in range(10):
        still.step(LEVEL, 0.02)
    np.testing.assert_allclose(still.state().acceleration, 0.0, atol=1e-6)


def test_push_changes_velocity() -> None:
    plant = RotorPyPlant()
    plant.reset(REF, np.zeros(3))
    plant.step(LEVEL, 0.02)
    plant.push(np.array([1.0, 0.0, -0.5]))
    np.testing.assert_allclose(plant.state().velocity, [1.0, 0.0, -0.5], atol=1e-9)
    x0 = plant.state().position
    for _ in range(5):
        plant.step(LEVEL, 0.02)
    s = plant.state()
    moved = s.position - x0
    assert 0.08 < moved[0] < 0.1 + 1e-9  # coasts at ~1 m/s (drag slows it slightly)
    assert moved[2] == pytest.approx(-0.05, abs=0.005)


def test_force_pulse_changes_velocity_by_accel_times_duration() -> None:
    plant = RotorPyPlant(disturbance=ForcePulse(time=0.1, duration=0.1, accel=(0.0, 3.0, 0.0)), aero=False)
    plant.reset(REF, np.zeros(3))
    for _ in range(15):
        plant.step(LEVEL, 0.02)
    np.testing.assert_allclose(plant.state().velocity, [0.0, 0.3, 0.0], atol=1e-6)


def test_yaw_rate_command_turns_the_vehicle() -> None:
    plant = RotorPyPlant()
    plant.reset(REF, np.zeros(3), yaw=0.2)
    cmd = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.5, thrust_acc=GRAVITY)
    for _ in range(50):  # 1 s
        plant.step(cmd, 0.02)
    assert plant.commanded_yaw == pytest.approx(0.7)
    assert plant.state().yaw == pytest.approx(0.7, abs=0.05)


def test_leaving_the_field_of_view_does_not_crash() -> None:
    plant = RotorPyPlant()
    plant.reset(REF, np.array([2.0, 0.0, 0.0]))
    tilt = 0.6
    cmd = AttitudeCommand(roll=0.0, pitch=tilt, yaw_rate=0.0, thrust_acc=0.9 * GRAVITY / math.cos(tilt))
    for _ in range(25):  # 1.5 s at 60 ms
        plant.step(cmd, 0.06)
    s = plant.state()
    assert not FieldOfView().contains(s.position)
    for arr in (s.position, s.velocity, s.acceleration, s.rotation, s.angular_rate):
        assert np.all(np.isfinite(arr))


def _fly(plant: RotorPyPlant, seconds: float = 2.0) -> np.ndarray:
    """States (n, 13): position, velocity, quaternion, body rates of a PD flight from an offset start."""
    plant.reset(REF + np.array([0.3, -0.2, 0.15]), np.array([0.4, 0.0, -0.2]))
    _pd_hover(plant, seconds, dt=0.01)
    s = plant._s  # noqa: SLF001 - the whole RotorPy state, to compare attitudes and rates too
    return np.concatenate([s["x"], s["v"], s["q"], s["w"]])


def test_whole_step_first_trial_matches_solve_ivps_own_choice() -> None:
    """``initial_step = "physics"`` only changes RK45's first trial step (its error control stays): the flight
    is the one solve_ivp's own initial-step estimate gives, to its tolerance, and the trial is the step."""
    whole, auto = RotorPyPlant(), RotorPyPlant(initial_step="auto")
    a, b = _fly(whole), _fly(auto)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)
    assert whole._vehicle.integrator_kwargs["first_step"] == pytest.approx(0.005)  # noqa: SLF001
    assert "first_step" not in auto._vehicle.integrator_kwargs  # noqa: SLF001
    # an explicit first_step in integrator_kwargs is kept
    own = RotorPyPlant(integrator_kwargs={"method": "RK45", "first_step": 1e-3})
    _fly(own, 0.05)
    assert own._vehicle.integrator_kwargs["first_step"] == 1e-3  # noqa: SLF001


def test_default_integration_flies_as_rotorpys_own_at_2_ms() -> None:
    """The defaults (5 ms inner-loop step, RK23, the whole step first) against RotorPy's own RK45 at a 2 ms
    step: the same PD flight to a few millimetres; RK23 against RK45 at the same step closer still."""
    a = _fly(RotorPyPlant())
    b = _fly(RotorPyPlant(physics_dt=0.002, method="RK45", initial_step="auto"))
    c = _fly(RotorPyPlant(method="RK45"))
    assert np.abs(a[:3] - b[:3]).max() < 5e-3 and np.abs(a[3:6] - b[3:6]).max() < 1e-2
    assert np.abs(a[:3] - c[:3]).max() < np.abs(c[:3] - b[:3]).max()


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="physics_dt"):
        RotorPyPlant(physics_dt=0.0)
    with pytest.raises(ValueError, match="initial_step must be 'physics' or 'auto', got 'rk4'"):
        RotorPyPlant(initial_step="rk4")
    with pytest.raises(ValueError, match="method must be one of 'RK23', 'RK45', 'DOP853', got 'BDF'"):
        RotorPyPlant(method="BDF")
    with pytest.raises(ValueError, match="integrator_kwargs must be a mapping"):
        RotorPyPlant(integrator_kwargs=[("method", "RK45")])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown key"):
        RotorPyPlant(params={"mas": 1.0})
    plant = RotorPyPlant()
    with pytest.raises(ValueError, match="thrust_acc"):
        plant.step(AttitudeCommand(0.0, 0.0, 0.0, math.nan), 0.02)
