"""build_world with and without a driving robot."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.config import MPCConfig
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand
from fovmpc.world.build import WorldSeeds, build_world, seeds_for
from fovmpc.world.spec import InitialSpec, NoiseSpec, RobotSpec, RotorPySpec, WorldSpec


HOVER = AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=GRAVITY)


def test_robot_seeds_extend_the_old_ones() -> None:
    for s in (0, 5, 2**31):
        old = seeds_for(s, 4)
        w = WorldSeeds.of(s)
        assert [w.initial, w.plant, w.position, w.imu] == old
        assert len({w.robot_path, w.robot_odometry, w.robot_camera, *old}) == 7


def test_no_robot_world_is_unchanged() -> None:
    spec = WorldSpec(plant="linear", noise=NoiseSpec(position_std=0.1))
    w = build_world(spec, MPCConfig(), 3)
    assert w.robot is None and w.robot_reading() is None
    st = w.plant.state()
    fix, _ = w.sense(st)
    # the position fixes' stream is the one of the old fourth-of-four seeds split
    rng = np.random.default_rng(seeds_for(3, 4)[2])
    np.testing.assert_allclose(fix.position, st.position + 0.1 * rng.standard_normal(3))
    w.end_step(0.01)  # nothing to drive


def test_initial_state_is_in_the_camera_frame() -> None:
    spec = WorldSpec(plant="linear", initial=InitialSpec(position=(1.0, 0.5, 17.5), velocity=(0.2, 0.0, 0.0)),
                     robot=RobotSpec(start=(3.0, -1.0, np.pi / 2), camera_offset=(0.0, 0.0, 0.3)))
    w = build_world(spec, MPCConfig(), 0)
    assert w.robot is not None
    np.testing.assert_allclose(w.initial_position, [3.0 - 0.5, -1.0 + 1.0, 17.8], atol=1e-12)
    np.testing.assert_allclose(w.initial_velocity, [0.0, 0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(w.robot.camera_frame(w.initial_position), [1.0, 0.5, 17.5], atol=1e-12)


def test_plan_only_for_the_plan_predictor_offline_and_in_real_time() -> None:
    spec = WorldSpec(plant="linear", robot=RobotSpec())
    assert build_world(spec, MPCConfig(), 0, publish_plan=True).robot_reading().plan_headings is not None
    assert build_world(spec, MPCConfig(), 0).robot_reading().plan_headings is None
    rt = build_world(spec, MPCConfig(), 0, publish_plan=True, realtime=True)  # the simulator node's drives it too
    assert rt.robot is not None and rt.robot_reading().plan_headings is not None


def test_camera_fixes_respect_dropout_windows() -> None:
    spec = WorldSpec(plant="linear", noise=NoiseSpec(dropouts=[[0.0, 0.5]]),
                     robot=RobotSpec(fixes="camera", camera={"latency": 0.0}))
    w = build_world(spec, MPCConfig(), 0)
    got = []
    for k in range(100):
        st = w.begin_step(k * 0.01, 0.01)
        fix, _ = w.sense(st)
        got.append(fix is not None)
        assert fix is None or fix.frame == "camera"
        w.plant.step(HOVER, 0.01)
        w.end_step(0.01)
    assert not any(got[:50]) and any(got[50:])


def test_rotorpy_table_reaches_the_plant_offline_and_in_real_time() -> None:
    """One key for RotorPy's physics step: ``[rotorpy] physics_dt`` offline and in the simulator node."""
    pytest.importorskip("rotorpy")
    from fovmpc.world.spec import RealtimeSpec, RotorPySpec

    spec = WorldSpec(plant="rotorpy", rotorpy=RotorPySpec(physics_dt=0.002, method="RK45", initial_step="auto"),
                     realtime=RealtimeSpec(aero=False))
    offline = build_world(spec, MPCConfig(), 0).plant
    assert offline.physics_dt == 0.002 and not offline._whole_step  # noqa: SLF001
    assert offline._vehicle.integrator_kwargs["method"] == "RK45"  # noqa: SLF001
    node = build_world(spec, MPCConfig(), 0, realtime=True).plant
    assert node.physics_dt == 0.002 and not node._whole_step  # noqa: SLF001
    default = build_world(WorldSpec(plant="rotorpy"), MPCConfig(), 0).plant
    assert default.physics_dt == 0.005 and default._whole_step  # noqa: SLF001
    assert default._vehicle.integrator_kwargs["method"] == "RK23"  # noqa: SLF001


def test_the_old_realtime_physics_step_names_the_new_key() -> None:
    from fovmpc.world.spec import RealtimeSpec

    with pytest.raises(ValueError, match=r"^realtime.physics_dt is gone: .*\[rotorpy\] physics_dt"):
        RealtimeSpec(physics_dt=0.005)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match=r"rotorpy.physics_dt must be ≤ 1/realtime.rate_hz"):
        WorldSpec(plant="rotorpy", rotorpy=RotorPySpec(physics_dt=0.02))


def test_linear_plant_gets_g() -> None:
    w = build_world(WorldSpec(plant="linear"), MPCConfig(), 0, g=9.0)
    st0 = w.plant.state()
    w.plant.step(AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=9.0), 0.1)
    np.testing.assert_allclose(w.plant.state().velocity, st0.velocity, atol=1e-12)  # thrust = g: hover


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mpc": "mpc"}, "mpc must be an MPCConfig"),
        ({"g": 0.0}, "g must be positive"),
        ({"g": float("nan")}, "g must be finite"),
        ({"publish_plan": 1}, "publish_plan must be true or false"),
    ],
)
def test_bad_arguments_name_the_field(kwargs: dict, match: str) -> None:
    args = {"mpc": MPCConfig(), **kwargs}
    mpc = args.pop("mpc")
    with pytest.raises((TypeError, ValueError), match=match):
        build_world(WorldSpec(plant="linear"), mpc, 0, **args)
