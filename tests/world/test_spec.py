"""WorldSpec's [robot] table: validated, unknown keys are errors, errors name the field and the value."""

from __future__ import annotations

import pytest

from fovmpc.runs.scenario import scenario_from_mapping
from fovmpc.vehicle.ground_robot import RobotLimits
from fovmpc.world.spec import ROBOT_PATHS, PushSpec, RobotSpec, WorldSpec


def test_defaults_and_nested_tables() -> None:
    r = RobotSpec(path="sharp_turns", path_params={"speed": 1.0, "turn_rate": 2.0}, limits={"v_max": 1.5},
                  camera={"latency": 0.0}, odometry={"heading_std": 0.01}, camera_offset=[0, 0, 0.3])
    assert r.limits == RobotLimits(v_max=1.5)
    assert r.camera.latency == 0.0 and r.odometry.heading_std == 0.01
    assert r.camera_offset == (0.0, 0.0, 0.3)
    assert WorldSpec().robot is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"path": "spiral"}, "robot.path must be one of .*'spiral'"),
        ({"path_params": {"sped": 1.0}}, "robot.path_params: unknown key.*'sped'"),
        ({"path_params": {"speed": -1.0}}, "figure_eight.speed must be positive, got -1"),
        ({"path_params": {"seed": 3}}, "unknown key.*'seed'"),  # random_drive's seed is the run's
        ({"fixes": "lidar"}, "robot.fixes must be one of .*'lidar'"),
        ({"camera_offset": [0.0, 0.0]}, "robot.camera_offset"),
        ({"limits": {"v_max": 0.0}}, "robot.v_max must be positive"),
        ({"limits": {"top_speed": 1.0}}, "robot.limits: unknown key.*'top_speed'"),
        ({"camera": {"dropout_probability": 1.0}}, "robot.camera.dropout_probability must be < 1"),
        ({"odometry": {"heading_std": -0.1}}, "robot.odometry.heading_std"),
    ],
)
def test_bad_robot_tables(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RobotSpec(**kwargs)


def test_every_path_builds() -> None:
    for name in ROBOT_PATHS:
        assert RobotSpec(path=name).make_path(7).period > 0


def test_world_rules() -> None:
    with pytest.raises(ValueError, match="model plant"):
        WorldSpec(plant="model", robot=RobotSpec())
    with pytest.raises(ValueError, match=r"pushes\[0\].face.*delta_v"):
        WorldSpec(robot=RobotSpec(), pushes=(PushSpec(time=1.0, face="+x", margin=0.1),))
    WorldSpec(robot=RobotSpec(), pushes=(PushSpec(time=1.0, delta_v=(1.0, 0.0, 0.0)),))


def test_scenario_robot_table() -> None:
    sc = scenario_from_mapping({"plant": "linear", "duration": 1.0,
                                "robot": {"path": "figure_eight", "path_params": {"speed": 0.5}},
                                "controller": {"prediction": {"predictor": "odometry"}}})
    assert sc.robot is not None and sc.robot.path_params == {"speed": 0.5}
    assert sc.controller.prediction.predictor == "odometry"
    with pytest.raises(ValueError, match="unknown key.*'wheels'"):
        scenario_from_mapping({"robot": {"wheels": 4}})
    with pytest.raises(ValueError, match="prediction.*unknown key.*'horizon'"):
        scenario_from_mapping({"controller": {"prediction": {"horizon": 4}}})
