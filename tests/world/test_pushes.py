"""The one push schedule: impulses and hand pushes, on any plant, in the right steps."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc import FieldOfView
from fovmpc.sensors.models import ImuSensor
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand
from fovmpc.vehicle.linear_plant import LinearPlant
from fovmpc.world.model_plant import ModelPlant
from fovmpc.world.pushes import PushSchedule, place_near_face
from fovmpc.world.spec import FACES, PushSpec
from fovmpc import MPCConfig

HOVER = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=GRAVITY)


@pytest.mark.parametrize("face, axis", [("+x", 0), ("-x", 0), ("+y", 1), ("-y", 1), ("+z", 2), ("-z", 2)])
def test_hand_push_lands_at_margin_moving_out(face: str, axis: int) -> None:
    fov = FieldOfView()
    p0, v0 = np.array([0.3, -0.2, 17.2]), np.array([0.1, 0.05, -0.02])
    push = PushSpec(time=1.0, face=face, margin=0.07, speed=0.09)
    p, v = place_near_face(p0, v0, fov, push)
    assert fov.margin(p) == pytest.approx(0.07, abs=1e-12)
    others = [k for k in range(3) if k != axis]
    np.testing.assert_array_equal(p[others], p0[others])  # moved along the face's axis only
    a, c = fov.halfspaces()
    row = FACES.index(face)
    n = a[row] / np.linalg.norm(a[row])
    assert n @ v == pytest.approx(0.09)


def test_hand_push_that_would_land_outside_is_an_error() -> None:
    fov = FieldOfView()
    with pytest.raises(ValueError, match="does not land inside"):
        # the +x face at 0.07 m would put the vehicle closer than that to the z_min face
        place_near_face(np.array([0.0, 0.0, 16.03]), np.zeros(3), fov, PushSpec(time=0.0, face="+x", margin=0.07))
    with pytest.raises(ValueError, match="hand push"):
        place_near_face(np.zeros(3), np.zeros(3), fov, PushSpec(time=0.0, delta_v=(1.0, 0.0, 0.0)))


def test_impulses_fall_in_the_right_steps_despite_round_off() -> None:
    pushes = [PushSpec(time=1.0, delta_v=(0.0, 1.0, 0.0), model="kinematic"),
              PushSpec(time=0.3, delta_v=(1.0, 0.0, 0.0), model="kinematic"),
              PushSpec(time=0.7, delta_v=(0.0, 0.0, -1.0), model="kinematic")]
    schedule = PushSchedule(pushes, FieldOfView())
    assert schedule.times == (0.3, 0.7, 1.0)
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    dt = 0.1
    t = 0.0  # accumulated, as a loop would: 0.30000000000000004, 0.7999999999999999, …
    acted = []
    velocity = []
    for k in range(15):
        if schedule.apply(plant, t, dt):
            acted.append(k)
        plant.step(HOVER, dt)
        t += dt
        velocity.append(plant.state().velocity)
    assert acted == [3, 7, 10]
    v = np.array(velocity)
    np.testing.assert_allclose(v[2], 0.0)
    np.testing.assert_allclose(v[3], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(v[7], [1.0, 0.0, -1.0])
    np.testing.assert_allclose(v[14], [1.0, 1.0, -1.0])


def test_two_impulses_in_one_step_both_apply() -> None:
    schedule = PushSchedule([PushSpec(time=0.5, delta_v=(1.0, 0.0, 0.0), model="kinematic"),
                             PushSpec(time=0.51, delta_v=(0.0, 2.0, 0.0), model="kinematic")], FieldOfView())
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    assert schedule.apply(plant, 0.5, 0.1)
    np.testing.assert_allclose(plant.state().velocity, [1.0, 2.0, 0.0])


@pytest.mark.parametrize("make", ["linear", "model"])
def test_kinematic_hand_push_carries_along_a_smooth_path_and_releases_at_the_margin(make: str) -> None:
    """The same schedule drives the vehicle plant and the model plant: the hand moves the vehicle along a
    cubic path (no jump) and lets go at the margin, moving outward at the speed."""
    fov = FieldOfView()
    push = PushSpec(time=0.2, face="+x", margin=0.07, speed=0.09, duration=1.0, model="kinematic")
    schedule = PushSchedule([push], fov)
    cfg = MPCConfig()
    if make == "linear":
        plant = LinearPlant()
        plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
        dt = 0.01
    else:
        plant = ModelPlant(cfg, seed=0, noise=0.0, disturbance=0.0)
        dt = cfg.dt
    xs = []
    for k in range(int(round(1.5 / dt))):
        schedule.apply(plant, k * dt, dt)
        xs.append(np.array(plant.state().position))
        if make == "linear":
            plant.step(HOVER, dt)
        else:
            plant.step(np.zeros(3))
    xs = np.array(xs)
    k_release = int(round(1.2 / dt))
    assert fov.margin(xs[k_release]) == pytest.approx(0.07, abs=1e-9)
    # no jump: a cubic path's peak speed is 1.5 × distance / duration (3.36 m in 1 s here)
    assert np.max(np.abs(np.diff(xs[:, 0]))) < 1.6 * 3.36 * dt
    assert xs[k_release - 1, 0] < xs[k_release, 0]


def test_schedule_validation() -> None:
    with pytest.raises(ValueError, match=r"PushSchedule.pushes\[0\]"):
        PushSchedule([(0.5, (1.0, 0.0, 0.0))], FieldOfView())  # type: ignore[list-item]
    with pytest.raises(ValueError, match="time"):
        PushSpec(time=-0.5, delta_v=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="delta_v"):
        PushSpec(time=0.5, delta_v=(1.0, 0.0))
    with pytest.raises(ValueError, match="push model"):
        PushSpec(time=0.5, delta_v=(1.0, 0.0, 0.0), model="teleport")
    with pytest.raises(ValueError, match="contact"):
        PushSpec(time=0.5, delta_v=(1.0, 0.0, 0.0), contact=0.0)


IDEAL_IMU = ImuSensor()  # noiseless: the specific force C_gbᵀ(p̈ + g e_z) itself


def _fly(plant: object, schedule: PushSchedule, dt: float, steps: int, command: AttitudeCommand = HOVER):
    """Step ``plant`` under ``schedule`` as the loop does (pushes, sensing, plant step); per step the IMU's
    specific force (of the step before) and the external force the schedule set."""
    sf, ext, vel = [], [], []
    for k in range(steps):
        schedule.apply(plant, k * dt, dt)  # type: ignore[arg-type]
        ext.append(schedule.external)
        plant.step(command, dt)  # type: ignore[attr-defined]
        st = plant.state()  # type: ignore[attr-defined]
        sf.append(IDEAL_IMU.measure(st).specific_force)
        vel.append(st.velocity)
    return np.array(sf), np.array(ext), np.array(vel)


def test_force_impulse_is_delta_v_over_its_contact_and_the_imu_measures_it() -> None:
    """An impulse acts as the force m·delta_v/contact over its contact time: the velocity gains exactly
    delta_v, and the accelerometer reads that force per unit mass on top of the hover's g."""
    dv = np.array([1.0, 0.0, -0.5])
    schedule = PushSchedule([PushSpec(time=0.3, delta_v=dv, contact=0.05)], FieldOfView())
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    dt = 0.01
    sf, ext, vel = _fly(plant, schedule, dt, 50)
    on = np.flatnonzero(np.any(ext != 0.0, axis=1))
    assert on.tolist() == [30, 31, 32, 33, 34]  # 0.05 s of contact from the step the push falls in
    np.testing.assert_allclose(ext[on], np.tile(dv / 0.05, (5, 1)), atol=1e-9)
    np.testing.assert_allclose(sf[on], np.tile(dv / 0.05 + [0.0, 0.0, GRAVITY], (5, 1)), atol=1e-9)
    np.testing.assert_allclose(sf[:30], np.tile([0.0, 0.0, GRAVITY], (30, 1)), atol=1e-12)
    np.testing.assert_allclose(vel[-1], dv, atol=1e-12)  # delta_v is the whole impulse


def test_force_impulse_shorter_than_a_step_is_spread_over_it_on_the_model_plant() -> None:
    """The Sec. IV plant (dT = 0.1 s): a 0.05 s contact falls in one step, as its mean force; the step's
    unmodelled acceleration (what Eq. (8) would measure) includes it."""
    cfg = MPCConfig()
    dv = np.array([0.0, 0.6, 0.0])
    plant = ModelPlant(cfg, seed=0, noise=0.0, disturbance=0.0)
    schedule = PushSchedule([PushSpec(time=0.2, delta_v=dv)], cfg.fov)
    seen = []
    for k in range(5):
        schedule.apply(plant, k * cfg.dt, cfg.dt)
        plant.step(np.zeros(3))
        seen.append(plant.last_disturbance)
    np.testing.assert_allclose(np.array(seen), [np.zeros(3), np.zeros(3), dv / cfg.dt, np.zeros(3), np.zeros(3)],
                               atol=1e-12)
    np.testing.assert_allclose(plant.state().velocity, dv, atol=1e-12)


def test_force_hand_push_is_felt_by_the_imu_and_releases_near_the_margin() -> None:
    """The hand is a stiff spring toward its path: the accelerometer reads the commanded acceleration plus
    the hand's force per unit mass (its reaction), and the vehicle lets go within millimetres of the
    kinematic release point, moving outward."""
    fov = FieldOfView()
    push = PushSpec(time=0.2, face="+x", margin=0.07, speed=0.09, duration=1.0)
    schedule = PushSchedule([push], fov)
    plant = LinearPlant()
    plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
    dt = 0.01
    sf, ext, vel = _fly(plant, schedule, dt, 121)
    carry = slice(21, 120)
    assert np.abs(ext[carry, 0]).max() > 5.0  # the hand really pushes (3.36 m in 1 s)
    np.testing.assert_allclose(sf[carry], ext[carry] + [0.0, 0.0, GRAVITY], atol=1e-9)
    assert not np.any(ext[120:])  # released
    release = plant.state()
    assert fov.margin(release.position) == pytest.approx(0.07, abs=0.01)
    assert release.velocity[0] > 0.0


@pytest.mark.parametrize("aero", [False, True])
def test_force_push_on_rotorpy_is_felt_by_the_imu(aero: bool) -> None:
    """On RotorPy the push's force enters the dynamics: the IMU of the pushed vehicle minus that of an
    unpushed twin flying the same commands is the applied force per unit mass (exactly without aerodynamics;
    within 5 % with them, where the extra speed adds drag), and the velocity gains delta_v."""
    pytest.importorskip("rotorpy")
    from fovmpc.vehicle.rotorpy_plant import RotorPyPlant

    dv = np.array([1.5, -1.0, 0.5])
    dt = 0.01
    runs = []
    for pushes in ([PushSpec(time=0.1, delta_v=dv, contact=0.05)], []):
        plant = RotorPyPlant(aero=aero)
        plant.reset(np.array([0.0, 0.0, 17.0]), np.zeros(3))
        command = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=GRAVITY)
        runs.append(_fly(plant, PushSchedule(pushes, FieldOfView()), dt, 20, command))
    (sf, ext, vel), (sf0, _, vel0) = runs
    on = np.flatnonzero(np.any(ext != 0.0, axis=1))
    assert on.tolist() == [10, 11, 12, 13, 14]
    felt = sf[on] - sf0[on]  # level attitude: body and world frames agree to the attitude loop's error
    if aero:
        np.testing.assert_allclose(felt, ext[on], rtol=0.05, atol=0.05 * np.abs(dv / 0.05).max())
    else:
        np.testing.assert_allclose(felt, ext[on], atol=1e-6)
        np.testing.assert_allclose(vel[-1] - vel0[-1], dv, atol=1e-9)
