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


# ---------------------------------------------------------------------- [camera]: the camera in the loop
def _camera_file(tmp_path, body: str):  # noqa: ANN001, ANN202
    from fovmpc.runs.scenario import load_scenario

    f = tmp_path / "s.toml"
    f.write_text('plant = "linear"\nduration = 1.0\n[camera]\n' + body)
    return lambda: load_scenario(f)


def test_camera_table_builds_the_camera_and_tag(tmp_path) -> None:  # noqa: ANN001
    from fovmpc.world.spec import VisionSpec

    sc = _camera_file(tmp_path, 'calibration = "lab"\nlatency = 0.05\ntag_size = 0.15\ntag_id = 4\n'
                                '[camera.render]\ngain = 1.2\n')()
    v = sc.world.camera
    assert isinstance(v, VisionSpec)
    cam = v.camera((0.0, 0.0, 0.3))
    assert (cam.width, cam.height, cam.fx, cam.latency, cam.fps) == (640, 480, 700.0, 0.05, 60.0)
    assert cam.mount_offset == (0.0, 0.0, 0.3)
    assert v.tag.size == 0.15 and v.tag.tag_id == 4 and v.render_options.gain == 1.2
    inline = _camera_file(tmp_path, "fps = 20.0\n[camera.intrinsics]\nfx = 800.0\nfy = 810.0\ncx = 319.5\n"
                                    "cy = 239.5\nwidth = 640\nheight = 480\ndistortion = [-0.1, 0.01, 0, 0, 0]\n")()
    cam = inline.world.camera.camera()
    assert (cam.fx, cam.fy, cam.fps, cam.distortion[0]) == (800.0, 810.0, 20.0, -0.1)


def test_camera_calibration_file_relative_to_the_scenario(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("yaml")
    (tmp_path / "cam.yaml").write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: lab\n"
        "camera_matrix: {rows: 3, cols: 3, data: [650.0, 0, 320.0, 0, 651.0, 240.0, 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [-0.2, 0.05, 0, 0, 0]}\n")
    sc = _camera_file(tmp_path, 'calibration = "cam.yaml"\ntag_size = 0.15\n')()
    cam = sc.world.camera.camera()
    assert (cam.fx, cam.fy, cam.cx, cam.distortion[0]) == (650.0, 651.0, 320.0, -0.2)


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ('calibration = "paper"\ntag_sise = 0.4\n', r"camera: unknown key.*'tag_sise'"),
        ('calibration = "paper"\ntag_size = -0.4\n', r"camera.tag_size must be positive, got -0.4"),
        ('calibration = "paper"\ntag_id = -1\n', r"camera.tag_id must be a non-negative integer, got -1"),
        ('calibration = "paper"\ntag_family = "qr"\n', r"camera.tag_family must be one of .*'qr'"),
        ('calibration = "paper"\nlatency = -0.01\n', r"camera.latency"),
        ('calibration = "paper"\nfps = 0\n', r"camera.fps must be positive"),
        ('calibration = "paper"\nrefine = "magic"\n', r"camera.refine must be one of .*'magic'"),
        ('calibration = "paper"\n[camera.render]\nglow = 1.0\n', r"camera.render: unknown key.*'glow'"),
        ('calibration = "paper"\n[camera.render]\ngain = -1.0\n', r"camera.render: gain"),
        ('tag_size = 0.4\n', r"camera: give exactly one of calibration .* and intrinsics"),
        ('calibration = "missing.yaml"\n', r"missing.yaml"),
        ('[camera.intrinsics]\nfx = 1.0\n', r"camera.intrinsics.fy is required"),
        ('[camera.intrinsics]\nfx = 1.0\nfy = 1\ncx = 1\ncy = 1\nwidth = 640\nheight = 480\nk9 = 2\n',
         r"camera.intrinsics: unknown key.*'k9'"),
        ('[camera.intrinsics]\nfx = -1.0\nfy = 1\ncx = 1\ncy = 1\nwidth = 640\nheight = 480\n',
         r"camera.intrinsics: fx must be positive"),
    ],
)
def test_bad_camera_tables_are_one_line_errors_naming_the_key(tmp_path, body: str, match: str) -> None:  # noqa: ANN001
    from fovmpc.runs.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=match) as info:
        _camera_file(tmp_path, body)()
    assert "\n" not in str(info.value)
    assert str(info.value).startswith(str(tmp_path / "s.toml"))


def test_camera_needs_a_vehicle_plant_and_camera_frame_fixes() -> None:
    with pytest.raises(ValueError, match="camera: the model plant"):
        scenario_from_mapping({"plant": "model", "camera": {"calibration": "paper"}})
    with pytest.raises(ValueError, match="robot.fixes = \"camera\", got robot.fixes='world'"):
        scenario_from_mapping({"plant": "linear", "camera": {"calibration": "paper"}, "robot": {"fixes": "world"}})
