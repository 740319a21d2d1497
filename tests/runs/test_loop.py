"""The scenario runner: logs, pushes, the linear plant in the loop, save/load."""

import numpy as np
import pytest

from fovmpc.runs.log import RunLog
from fovmpc.runs.loop import run_scenario
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def test_fig4_short_stays_inside_and_logs_everything(tmp_path):
    sc = load_scenario(SCENARIO_DIR / "fig4_push.toml", {"duration": 12.0, "pushes": [
        {"time": 5.0, "face": "+x", "margin": 0.07, "speed": 0.09, "duration": 3.0}]})
    log = run_scenario(sc)
    n = sc.steps
    assert log.steps == n == 1200
    assert log.true_position.shape == (n, 3) and log.mpc_state.shape == (n, 9) and log.command.shape == (n, 4)
    s = log.summary()
    assert s["violation_steps"] == 0 and s["failed_solves"] == 0
    # the push took it to 0.07 m from the face; the controller kept it inside and brought it back
    assert 0.0 < s["min_margin_m"] < 0.08
    assert log.margin_m[-1] > 1.0
    assert np.isfinite(log.barrier).all()
    k_release = int(8.0 / sc.control_period)
    assert abs(log.true_position[k_release, 0] - 3.2) < 0.3
    path = log.save(tmp_path / "run.npz")
    again = RunLog.load(path)
    np.testing.assert_array_equal(again.input, log.input)
    assert again.events == (5.0,)


def test_model_plant_runs_match_run_model():
    sc = load_scenario(SCENARIO_DIR / "fig3_simulation.toml", {"duration": 5.0})
    a, b = run_scenario(sc), run_scenario(sc)
    np.testing.assert_array_equal(a.input, b.input)
    assert a.steps == 50 and (a.command != a.command).all()  # NaN: no attitude loop on the model plant


def test_estimator_run_reports_rms():
    sc = load_scenario(SCENARIO_DIR / "fig5_noisy.toml", {"duration": 10.0, "pushes": [{"time": 5.0, "delta_v": [0.8, 0, 0]}]})
    log = run_scenario(sc)
    s = log.summary()
    assert s["violation_steps"] == 0
    assert s["position_rms_error_m"] < 0.125  # at least 2x below the 0.25 m measurement noise
    assert np.isnan(log.measured).sum() == 0  # a fix every step at 100 Hz


@pytest.mark.parametrize("recovery", ["phase1", "plan"])
def test_a_push_out_of_the_field_of_view_is_reported_and_survived(recovery):
    """A 4 m/s shove toward the +x face at 0.5 s from 3 m: the vehicle leaves the field of view; the run
    must not crash, and the summary says when it left, for how long, how deep, and how it came back.
    With the phase-I recovery it comes back within a fraction of a second; with the paper's fallback
    (stale plan) it does not come back at all."""
    sc = load_scenario(SCENARIO_DIR / "fig4_push.toml", {
        "duration": 10.0, "initial": {"position": [3.0, 0.0, 17.0]},
        "pushes": [{"time": 0.5, "delta_v": [4.0, 0.0, 0.0], "model": "kinematic"}], "controller": {"mpc": {"recovery": recovery}}})
    log = run_scenario(sc)
    s = log.summary()
    assert s["violation_steps"] > 0 and s["excursions"]
    e = s["excursions"][0]
    assert 0.5 < e["exit_s"] < 1.5 and e["duration_s"] > 0 and e["max_depth_m"] > 0
    assert np.isfinite(log.input).all()
    if recovery == "phase1":
        assert e["returned"] and e["return_s"] == pytest.approx(e["exit_s"] + e["duration_s"])
        assert e["duration_s"] < 1.0 and e["max_depth_m"] < 0.1
        assert log.margin_m[-1] > 0.5  # back inside at the end
    else:
        assert not e["returned"] and e["return_s"] is None and log.margin_m[-1] < -5.0


def test_imu_bias_and_attitude_noise_reach_the_estimator():
    """An accelerometer bias shifts the Kalman estimate (a real sensor effect), yet the loop stays inside."""
    over = {"duration": 10.0, "pushes": []}
    clean = run_scenario(load_scenario(SCENARIO_DIR / "fig5_noisy.toml", over))
    biased = run_scenario(load_scenario(SCENARIO_DIR / "fig5_noisy.toml", {
        **over, "noise": {"accel_bias": [0.3, 0.0, 0.0], "attitude_std": 0.01}}))
    err = lambda lg: (lg.estimate_position - lg.true_position)[300:].mean(axis=0)  # noqa: E731
    assert abs(err(biased)[0] - err(clean)[0]) > 0.01
    assert (biased.margin_m > 0).all()


def test_the_log_records_the_dropout_regimes() -> None:
    """A 5 s fix dropout on the linear plant: the log says tracking, then predicting (after fix_timeout_s),
    then braking (after dropout_limit_s), then tracking again once fixes are back."""
    from fovmpc.controller import Regime
    from fovmpc.runs.loop import run_scenario
    from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario

    sc = load_scenario(SCENARIO_DIR / "rotorpy_dropout.toml",
                       {"plant": "linear", "duration": 7.0, "pushes": [], "noise": {"dropouts": [[2.0, 5.0]]}})
    log = run_scenario(sc)
    assert log.regime is not None
    t = log.time
    reg = log.regime
    assert set(reg[t < 2.0]) == {int(Regime.TRACKING)}
    assert set(reg[(t > 2.3) & (t < 3.4)]) == {int(Regime.PREDICTING)}
    assert set(reg[(t > 3.6) & (t < 5.0)]) == {int(Regime.BRAKING)}
    assert set(reg[t > 5.5]) == {int(Regime.TRACKING)}
    np.testing.assert_array_equal(log.safe_mode, reg == int(Regime.BRAKING))
