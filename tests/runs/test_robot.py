"""Runs with a driving ground robot (docs/design.md §6): the loop, the log's robot columns and summary, camera-frame
fixes that stop outside the view, run_robot."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.controller import Regime
from fovmpc.runs.log import RunLog
from fovmpc.runs.loop import run_robot, run_scenario
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario, scenario_from_mapping
from fovmpc.vehicle.ground_robot import rotation_z
from fovmpc.viz.view import view_from_runlog

C_REF = np.array([0.0, 0.0, 17.0])


def camera_frame_positions(log: RunLog) -> np.ndarray:
    d = log.true_position - log.camera_position
    return np.einsum("kji,kj->ki", np.stack([rotation_z(h) for h in log.camera_heading]), d)  # R_z(θ)ᵀ d


@pytest.fixture(scope="module")
def turn_logs() -> dict[str, RunLog]:
    return {p: run_robot("robot_turn", p, duration=3.0, plant="linear") for p in ("static", "odometry", "plan")}


def test_each_predictor_flies_the_moving_view(turn_logs: dict[str, RunLog]) -> None:
    for pred, log in turn_logs.items():
        s = log.summary()
        assert s["scenario"] == f"robot_turn:{pred}"
        assert s["violation_steps"] == 0 and s["failed_solves"] == 0 and s["safe_mode_steps"] == 0
        assert 0.0 < s["min_lateral_margin_m"] < 3.4 and s["tracking_rms_m"] > 0.0
        n = log.steps
        assert log.camera_position.shape == (n, 3) and log.camera_heading.shape == (n,)
        assert log.robot_position.shape == (n, 3) and log.reference_position.shape == (n, 3)
        # the reference is c_ref in the camera frame, the camera 0.3 m above the robot's ground point
        ref_c = np.einsum("kji,kj->ki", np.stack([rotation_z(h) for h in log.camera_heading]),
                          log.reference_position - log.camera_position)
        np.testing.assert_allclose(ref_c, np.tile(C_REF, (n, 1)), atol=1e-9)
        np.testing.assert_allclose(log.camera_position[:, 2] - log.robot_position[:, 2], 0.3)
        # the robot drove and turned (a 90° turn at 2 rad/s starts after its 3 s leg: within 3 s only the leg)
        assert np.linalg.norm(log.robot_position[-1] - log.robot_position[0]) > 2.0
        # lateral margin agrees with the camera-frame positions
        c = camera_frame_positions(log)
        np.testing.assert_allclose(log.in_camera_frame(), c, atol=1e-12)
        assert np.all(np.abs(c[:, 0]) < 0.2 * c[:, 2])
    rms = {p: turn_logs[p].summary()["tracking_rms_m"] for p in turn_logs}
    assert rms["plan"] < rms["static"] and rms["odometry"] < rms["static"]  # prediction helps on the start-up


def test_robot_log_round_trip_and_view(turn_logs: dict[str, RunLog], tmp_path) -> None:
    log = turn_logs["plan"]
    again = RunLog.load(log.save(tmp_path / "run.npz"))
    np.testing.assert_array_equal(again.camera_heading, log.camera_heading)
    np.testing.assert_array_equal(again.reference_position, log.reference_position)
    assert again.summary()["tracking_rms_m"] == log.summary()["tracking_rms_m"]
    view = view_from_runlog(again)
    assert view.moving_camera
    np.testing.assert_array_equal(view.camera_position, log.camera_position)


def test_a_push_out_of_the_camera_view_blinds_then_the_view_comes_back() -> None:
    """Camera-frame fixes: a push takes the quadrotor out of the view. The fixes stop (none while outside),
    the controller flies the filter's prediction (PREDICTING), brakes at the dropout limit (BRAKING), and when
    the driving robot's view covers the quadrotor again the fixes return and it tracks again.

    The push is a kinematic velocity step (``model = "kinematic"``), which the IMU does not see: the innovation
    gate would refuse the fixes that show it, so the gates are off here (the gate's behaviour has its own
    tests; a force push the IMU feels: ``scenarios/robot_blind_push.toml``, test below). For the same reason
    the outcome hangs on how far the filter's velocity caught up before the quadrotor went blind: with the
    input target on (the default since issue 29) this seed goes blind with 1.56 m/s the estimate does not know,
    the braking law stops the estimate and the vehicle drifts off (docs/moving_robot.md, *Sensing*), so the
    blind regimes are checked here with the cost on ``u`` (``input_target = false``), as measured before."""
    sc = scenario_from_mapping({
        "name": "blind", "plant": "linear", "duration": 4.0, "seed": 3,
        "initial": {"position": [3.0, 0.0, 17.0]},
        # the controller this test was written with: the paper's weights, the MPC not told the disturbance
        # (the flight defaults bring it back within 0.4 s: too short to see every regime)
        "controller": {"prediction": {"predictor": "plan", "input_target": False}, "kalman": {"position_std": 0.05},
                       "gates": {"enabled": False}, "disturbance": "none", "mpc": {"Q": [1.0, 1.0, 0.1] * 3}},
        "noise": {"accel_std": 0.05},
        "robot": {"path": "figure_eight", "path_params": {"speed": 1.0, "radius": 3.0}, "fixes": "camera",
                  "camera": {"latency": 0.0, "rate_hz": 50.0}},
        "pushes": [{"time": 0.1, "delta_v": [3.5, 0.0, 0.0], "model": "kinematic"}],
    })
    log = run_scenario(sc)
    fixed = np.all(np.isfinite(log.measured), axis=1)
    c = camera_frame_positions(log)
    inside_now = sc.mpc.fov.contains(c)
    # a fix only where the quadrotor was inside the view when the frame was taken
    assert np.all(inside_now[fixed])
    (exc,) = log.summary()["excursions"]
    assert exc["returned"] and exc["duration_s"] > 1.0
    k0 = int(round(exc["exit_s"] / sc.control_period))
    k1 = int(round(exc["return_s"] / sc.control_period)) - 2
    assert not fixed[k0:k1].any()  # blind while outside
    blind = log.regime[k0:k1]
    assert (blind == Regime.PREDICTING).any() and (blind == Regime.BRAKING).any()
    first_pred = np.argmax(blind == Regime.PREDICTING)
    assert np.all(blind[: first_pred] == Regime.TRACKING)  # the fix timeout first
    assert exc["fresh_plans_outside"] > 0  # the MPC flew the prediction before braking
    # back: fixes again, tracking, inside at the end
    assert fixed[k1 + 5:].mean() > 0.45  # a 50 Hz camera: a fix every other 10 ms step
    assert log.regime[-1] == Regime.TRACKING and log.margin_m[-1] > 0.0
    assert np.all(np.isfinite(log.input))


def test_a_force_push_out_of_the_view_while_blind_comes_back() -> None:
    """``robot_blind_push.toml`` (issue 29): a 4.5 m/s push out of the camera's view with the gates on. The
    push is a force the IMU feels, so the prediction flown while blind knows the velocity: the vehicle is
    back inside and never more than 2 m out (an invisible push of the same size ended 23 m out)."""
    log = run_scenario(load_scenario(SCENARIO_DIR / "robot_blind_push.toml"))
    (exc,) = log.summary()["excursions"]
    assert exc["returned"] and exc["max_depth_m"] < 2.0
    assert log.margin_m[-1] > 0.0 and log.regime[-1] == Regime.TRACKING


def test_run_robot_names_and_errors() -> None:
    with pytest.raises(ValueError, match="no \\[robot\\] table"):
        run_robot(load_scenario(SCENARIO_DIR / "fig4_push.toml"))
    with pytest.raises(ValueError, match="prediction.predictor"):
        run_robot("robot_figure8", "kalman", duration=0.1, plant="linear")


def test_packaged_robot_scenarios_load() -> None:
    for name in ("robot_figure8", "robot_stop_go", "robot_turn"):
        for suffix, fixes in (("", "world"), ("_camera", "camera")):
            sc = load_scenario(SCENARIO_DIR / f"{name}{suffix}.toml")
            assert sc.name == name + suffix and sc.plant == "rotorpy" and 20.0 <= sc.duration <= 30.0
            assert sc.robot is not None and sc.robot.fixes == fixes
            assert sc.controller.prediction.predictor == "plan"


def test_rotorpy_flies_the_driving_robot_briefly() -> None:
    log = run_robot("robot_figure8_camera", "plan", duration=1.0)
    s = log.summary()
    assert s["plant"] == "rotorpy" and s["violation_steps"] == 0 and s["failed_solves"] == 0
    assert np.isfinite(log.measured).all(axis=1).any()  # camera fixes arrived
