"""The log reader and the hil summary, on a synthetic log (no real time involved)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lcm")

from fovmpc.realtime import messages as m  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import (  # noqa: E402
    attitude_command_t,
    controller_config_t,
    controller_telemetry_t,
    position_fix_t,
    sim_truth_t,
)
from fovmpc.realtime.logs import LogRecorder, read_log, run_log, summarize  # noqa: E402


def _write(path: Path, spoof: bool = False) -> None:
    rec = LogRecorder(path)
    cfg = controller_config_t()
    cfg.session, cfg.rate_hz = 7, 100.0
    rec(m.CHANNEL_CONFIG, cfg.encode())
    t0 = 1_000_000
    for k in range(100):
        fix = position_fix_t()
        fix.utime = t0 + 10_000 * k
        fix.position = [0.0, 0.0, 17.0]
        rec(m.CHANNEL_POSITION, fix.encode())
        tr = sim_truth_t()
        tr.utime = fix.utime
        tr.position = [0.0, 0.0, 17.0] if k != 50 else [0.0, 0.0, 25.0]  # one step above z_max
        rec(m.CHANNEL_TRUTH, tr.encode())
        cmd = attitude_command_t()
        cmd.session, cmd.tick = 7, k
        cmd.fix_utime = fix.utime
        cmd.utime = fix.utime + (3000 if k % 10 else 13_000)  # 10 % of the commands 13 ms late
        rec(m.CHANNEL_COMMAND, cmd.encode())
        if spoof and k == 20:  # a third party on the bus: a replay of that command and one of its own
            rec(m.CHANNEL_COMMAND, cmd.encode())
            other = attitude_command_t()
            other.session, other.tick, other.utime, other.roll = 99, 3, fix.utime + 1000, 0.5
            rec(m.CHANNEL_COMMAND, other.encode())
        tel = controller_telemetry_t()
        tel.session, tel.tick, tel.fix_utime = 7, k, fix.utime
        tel.tick_utime = fix.utime + 5000
        tel.deadline_misses = 1 if k >= 90 else 0
        tel.regime = 1 if 60 <= k < 70 else 2 if 70 <= k < 80 else 0  # a dropout: predicting, then braking
        tel.safe_mode = tel.regime == 2
        tel.tightening = 0.01 * (k - 59) if tel.regime == 1 else 0.0
        tel.clipped = k == 5
        rec(m.CHANNEL_TELEMETRY, tel.encode())
    rec("SOMETHING_ELSE", b"xyz")
    rec.close()


def test_summary_of_a_synthetic_log(tmp_path: Path) -> None:
    path = tmp_path / "x.lcmlog"
    _write(path)
    rec = read_log(path)
    assert rec.counts["SOMETHING_ELSE"] == 1
    assert rec.sessions() == [7]
    s = summarize(rec)
    rt = s["realtime"]
    assert rt["commands"] == 100 and rt["ticks"] == 100 and s["steps"] == 100
    assert rt["deadline_misses"] == 1
    assert s["violation_steps"] == 1 and rt["sim_violation_steps"] == 1
    assert s["min_margin_m"] < 0 and s["excursions"][0]["exit_s"] == pytest.approx(0.50)  # tick 49 flew to it
    assert rt["latency_ms_p50"] == pytest.approx(3.0)
    assert rt["latency_ms_p99"] == pytest.approx(13.0)
    # a 13 ms late command after an on-time one and before one: |Δt − T| = 10 ms around it
    lateness = np.array([10.0 if (k % 10 == 0) else 0.0 for k in range(100)])
    diffs = np.abs(np.diff(lateness))
    assert rt["period_jitter_ms_p99"] == pytest.approx(float(np.percentile(diffs, 99)))
    assert rt["fixes"] == rt["fixes_used"] == 100
    assert rt["regime_ticks"] == {"tracking": 80, "predicting": 10, "braking": 10}
    assert rt["clipped_ticks"] == 1
    log = run_log(rec)
    assert log.regime is not None
    np.testing.assert_array_equal(np.nonzero(log.regime == 2)[0], np.arange(70, 80))
    tel = rec.telemetry[65]
    assert tel.regime == 1 and tel.tightening == pytest.approx(0.06)


def test_the_recording_is_a_run_log_with_the_run_summary_keys(tmp_path: Path) -> None:
    """``fovmpc hil`` and ``fovmpc run`` name the same numbers the same way: the recording becomes a RunLog."""
    from fovmpc.runs.log import RunLog
    from fovmpc.runs.loop import run_scenario
    from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario

    path = tmp_path / "x.lcmlog"
    _write(path)
    log = run_log(read_log(path))
    assert isinstance(log, RunLog) and log.steps == 100
    np.testing.assert_allclose(log.time[1] - log.time[0], 0.01)
    np.testing.assert_array_equal(log.measured[3], [0.0, 0.0, 17.0])
    assert log.info.plant == "rotorpy" and log.info.control_dt == pytest.approx(0.01)
    log.save(tmp_path / "hil.npz")
    assert RunLog.load(tmp_path / "hil.npz").summary()["violation_steps"] == 1
    offline = run_scenario(load_scenario(SCENARIO_DIR / "fig5_noisy.toml", {"duration": 0.1, "pushes": []}))  # estimator on
    hil = summarize(read_log(path))
    assert set(hil) - {"realtime"} == set(offline.summary())


def test_read_log_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_log(tmp_path / "missing.lcmlog")
    with pytest.raises(ValueError, match="directory"):
        read_log(tmp_path)
    good = m.fix_to_lcm(m.PositionFix(1.0, np.array([0.0, 0.0, 17.0]))).encode()
    rec = LogRecorder(tmp_path / "bad.lcmlog")
    rec(m.CHANNEL_POSITION, b"not a fix")
    rec(m.CHANNEL_POSITION, good[:-3])  # truncated
    rec(m.CHANNEL_COMMAND, good)  # another type
    rec(m.CHANNEL_POSITION, good)
    rec.close()
    got = read_log(tmp_path / "bad.lcmlog")  # what cannot be decoded is skipped and counted
    assert got.undecodable == {m.CHANNEL_POSITION: 2, m.CHANNEL_COMMAND: 1}
    assert list(got.fixes) == [1_000_000]
    # a log cut off mid-event (a killed recorder) ends at its last complete event
    data = (tmp_path / "bad.lcmlog").read_bytes()
    (tmp_path / "cut.lcmlog").write_bytes(data[:-20])
    cut = read_log(tmp_path / "cut.lcmlog")
    assert sum(cut.counts.values()) == 3 and not cut.fixes


def test_a_robot_log_is_scored_in_the_moving_camera_frame(tmp_path: Path) -> None:
    """With a driving robot the truth carries its pose: the margin is the camera frame's, the run log has the
    robot columns (and ``tracking_rms_m``), and the summary counts the robot's messages and regimes."""
    from fovmpc import FieldOfView
    from fovmpc.realtime.fovmpc_lcm import robot_state_t
    from fovmpc.sensors.camera import camera_frame
    from fovmpc.vehicle.ground_robot import rotation_z

    path = tmp_path / "robot.lcmlog"
    rec = LogRecorder(path)
    cfg = controller_config_t()
    cfg.session, cfg.rate_hz = 7, 100.0
    rec(m.CHANNEL_CONFIG, cfg.encode())
    t0 = 1_000_000
    c = np.array([3.0, -1.0, 17.0])  # where the camera sees the quadrotor (inside)
    for k in range(100):
        utime = t0 + 10_000 * k
        th = 0.02 * k  # the robot turns: world and camera frames part
        cam = np.array([0.05 * k, 0.0, 0.3])
        p = cam + rotation_z(th) @ c
        tr = sim_truth_t()
        tr.utime, tr.step = utime, k
        tr.position = [float(v) for v in p]
        tr.has_robot, tr.camera_position, tr.camera_heading = True, [float(v) for v in cam], th
        tr.robot_position = [float(cam[0]), 0.0, 0.0]
        tr.reference_position = [float(v) for v in cam + rotation_z(th) @ np.array([0.0, 0.0, 17.0])]
        rec(m.CHANNEL_TRUTH, tr.encode())
        if k < 60:
            r = robot_state_t()
            r.utime, r.x, r.heading = utime, float(cam[0]), th
            rec(m.CHANNEL_ROBOT, r.encode())
        tel = controller_telemetry_t()
        tel.session, tel.tick, tel.tick_utime = 7, k, utime + 5000
        tel.robot_utime = utime if k < 60 else 0
        tel.robot_age = 0.005 if k < 60 else 0.005 + 0.01 * (k - 59)
        tel.robot_regime = 1 if tel.robot_age <= 0.1 else (2 if tel.robot_age <= 0.5 else 3)
        tel.robot_received, tel.robot_rejected_nonfinite, tel.robot_refused_jump = min(k + 1, 62), 1, 2
        rec(m.CHANNEL_TELEMETRY, tel.encode())
    rec.close()
    got = read_log(path)
    assert len(got.robots) == 60
    log = run_log(got)
    fov = FieldOfView()
    np.testing.assert_allclose(log.margin_m[:-1], float(fov.margin(c)), atol=1e-9)
    assert float(fov.margin(np.array(got.truth[50].position))) != pytest.approx(float(fov.margin(c)))
    assert log.camera_heading is not None and log.camera_heading[10] == pytest.approx(0.2)
    s = summarize(got)
    assert s["violation_steps"] == 0 and s["realtime"]["sim_violation_steps"] == 0
    assert "tracking_rms_m" in s
    robot = s["realtime"]["robot"]
    assert robot["messages"] == robot["used"] == 60 and robot["received"] == 62
    assert robot["rejected_on_arrival"]["nonfinite"] == 1 and robot["refused_by_controller"]["jump"] == 2
    ticks = robot["regime_ticks"]
    ages = np.array([0.005 if k < 60 else 0.005 + 0.01 * (k - 59) for k in range(100)])
    assert ticks == {"none": 0, "live": int((ages <= 0.1).sum()), "odometry": int(((ages > 0.1) & (ages <= 0.5)).sum()),
                     "stale": int((ages > 0.5).sum())}
    assert robot["stale_s"] == pytest.approx(0.01 * ticks["stale"])
    seen = camera_frame(np.array(got.truth[3].position), np.array(got.truth[3].camera_position), 0.06)
    np.testing.assert_allclose(seen, c, atol=1e-9)


def test_spoofed_commands_on_the_bus_are_not_the_controllers(tmp_path: Path) -> None:
    """The log records the bus: a replayed and a foreign command are in it, but ``commands`` counts the ticks
    that have their controller's command (``commands_on_wire`` every command message)."""
    path = tmp_path / "s.lcmlog"
    _write(path, spoof=True)
    rt = summarize(read_log(path))["realtime"]
    assert rt["commands"] == rt["ticks"] == 100
    assert rt["commands_on_wire"] == 102


def test_read_log_with_the_key_leaves_a_third_partys_telemetry_out(tmp_path: Path) -> None:
    """Signed telemetry and commands enter the record; unsigned, forged and replayed ones (a third party on the
    bus, claiming the controller's session and ticks) are left out and counted, whatever their age."""
    from fovmpc.realtime.signing import Signer

    key = bytes(range(32))
    signer = Signer(key, 1234, start_sequence=10)
    path = tmp_path / "signed.lcmlog"
    rec = LogRecorder(path)
    genuine: list[bytes] = []
    for k in range(10):
        tr = sim_truth_t()
        tr.utime = 1_000_000 + 10_000 * k
        tr.position = [0.0, 0.0, 17.0]
        rec(m.CHANNEL_TRUTH, tr.encode())
        cmd = attitude_command_t()
        cmd.session, cmd.tick, cmd.utime, cmd.thrust = 7, k, tr.utime + 3000, 9.81
        rec(m.CHANNEL_COMMAND, signer.sign(m.CHANNEL_COMMAND, cmd))
        tel = controller_telemetry_t()
        tel.session, tel.tick, tel.tick_utime, tel.utime = 7, k, tr.utime, tr.utime + 3000
        tel.position_estimate = [0.0, 0.0, 17.0]
        data = signer.sign(m.CHANNEL_TELEMETRY, tel)
        genuine.append(data)
        rec(m.CHANNEL_TELEMETRY, data)
        spoof = controller_telemetry_t()
        spoof.session, spoof.tick, spoof.tick_utime, spoof.utime = 7, k, tr.utime, tr.utime + 1000
        spoof.position_estimate = [5.0, 5.0, 5.0]
        spoof.signature = bytes(6)
        if k % 3 == 1:  # forged
            spoof.sender, spoof.sequence, spoof.signature = 4243, 10**15 + k, bytes([k]) * 6
        rec(m.CHANNEL_TELEMETRY, genuine[k - 1] if k % 3 == 2 else spoof.encode())  # or replayed
    rec.close()
    everything = read_log(path)
    assert len(everything.telemetry) == 20 and everything.refused == {}
    checked = read_log(path, key=key)
    assert len(checked.telemetry) == 10 and len(checked.commands) == 10
    assert checked.refused == {m.CHANNEL_TELEMETRY: 10}
    assert all(t.position_estimate == (0.0, 0.0, 17.0) or list(t.position_estimate) == [0.0, 0.0, 17.0]
               for t in checked.telemetry)
    est = run_log(checked).estimate_position
    assert np.array_equal(est, np.tile([0.0, 0.0, 17.0], (10, 1)))
    assert summarize(checked)["realtime"]["rejected"]["log_refused"] == {m.CHANNEL_TELEMETRY: 10}
    with pytest.raises(AssertionError):  # the check is needed: without the key the record takes the spoofs
        assert np.array_equal(run_log(everything).estimate_position[:, 0], np.zeros(20))
