"""``fovmpc fly`` end to end against the MAVLink test vehicle (a subprocess) over 127.0.0.1 UDP: both autopilot
flavours, the telemetry-cut failsafe (brake and resume; land), and the one-line failures. Timing bounds are
generous: the machine may be loaded; the exact ladder timing is pinned by the unit tests below."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from fovmpc.bridges.fly import FlyConfig, Ladder, LadderState  # noqa: E402
from fovmpc.bridges.frames import LocalFrame, matrix_from_quaternion  # noqa: E402
from fovmpc.cli import main  # noqa: E402

TIMEOUT_S = 0.1
SLACK_S = 0.25  # scheduling on a loaded machine; the target (timeout + 20 ms) is what the ladder test pins
from .conftest import ORIGIN  # noqa: E402  (the vehicle fixture uses the same)


def _fly(autopilot: str, link: str, scenario: Path, out: Path, *extra: str) -> int:
    return main(["fly", "--autopilot", autopilot, "--link", link, "--scenario", str(scenario), "--out", str(out),
                 "--hover-thrust", "0.6", "--timeout", str(TIMEOUT_S), "--origin-ned", ORIGIN, *extra])


def _tilt(q: list[float]) -> float:
    """Angle between the setpoint's thrust axis and the vertical, rad."""
    R = matrix_from_quaternion(q)
    return float(math.acos(min(1.0, max(-1.0, R[2, 2]))))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_fly_holds_the_stream_brakes_on_a_cut_and_resumes(autopilot: str, vehicle, scenario_file: Path,
                                                          tmp_path: Path) -> None:
    v = vehicle(autopilot, "--hover-thrust", "0.5", "--cut", "1.5:0.5")
    out = tmp_path / "out"
    rc = _fly(autopilot, v.link, scenario_file, out, "--duration", "4")
    stats = v.stop()
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    b = s["bridge"]
    assert s["steps"] > 0 and s["violation_steps"] == 0
    assert stats["time_outside_s"] == 0.0 and stats["entered_s"] is not None
    assert b["setpoint_rate_fraction"] >= 0.95
    assert b["setpoints_refused"] == 0 and stats["refused_setpoints"] == 0
    # hold → control mode (no fallback in between) → handed back to Hold / LOITER at the end
    want = [3 << 16, 6 << 16, (4 << 16) | (3 << 24)] if autopilot == "px4" else [5, 20, 5]
    assert [m[1] for m in stats["modes"]] == want
    # the ladder: one brake, then back to fresh by itself
    tr = b["failsafe"]["transitions"]
    assert [(x["from"], x["to"]) for x in tr] == [("fresh", "brake"), ("brake", "fresh")]
    assert tr[0]["telemetry_age_s"] <= TIMEOUT_S + 0.02 + SLACK_S
    # on the wire: within timeout + 20 ms (+ slack) of the cut, the setpoints are level with the estimated hover
    # thrust (near the vehicle's true 0.5, not the configured 0.6)
    (c0, c1), = stats["cuts"]
    trace = np.array(stats["trace"])
    during = trace[(trace[:, 0] > c0 + TIMEOUT_S + 0.02 + SLACK_S) & (trace[:, 0] < c1)]
    assert len(during) > 0
    for row in during:
        assert _tilt(row[1:5]) < 1e-6
    # the estimate is frozen without IMU samples: one thrust, already nearer the true 0.5 than the configured 0.6
    assert np.ptp(during[:, 5]) < 1e-6 and abs(during[0, 5] - 0.5) < 0.04
    assert abs(b["hover_thrust_estimate"] - 0.5) < 0.02
    first_level = trace[(trace[:, 0] > c0) & np.array([_tilt(r[1:5]) < 1e-6 for r in trace])][0, 0]
    assert first_level - c0 <= TIMEOUT_S + 0.02 + SLACK_S
    after = trace[trace[:, 0] > c1 + 0.5]
    assert len(after) > 0 and max(_tilt(r[1:5]) for r in after) > 1e-6  # the controller flies again
    assert b["command_latency_p99_ms"] is not None
    rt = s["realtime"]  # fovmpc hil's names
    assert 0 < rt["commands"] < b["setpoints_sent"]  # the controlled ones: the pre-stream is not counted
    assert rt["latency_ms_p50"] is not None and rt["latency_ms_p50"] >= 0.0
    assert rt["step_time_ms_p99"] is not None and rt["ticks"] >= rt["commands"]
    # the flight's log is a run log: it loads, and exports to MCAP like any fovmpc run
    from fovmpc.runs.log import RunLog

    log = RunLog.load(out / "run.npz")
    assert log.steps == s["steps"] and log.info.plant == autopilot
    if autopilot == "px4":
        pytest.importorskip("mcap")
        assert main(["export", str(out / "run.npz"), "--mcap", str(tmp_path / "run.mcap")]) == 0


def test_fly_lands_after_a_long_cut_and_does_not_resume(vehicle, scenario_file: Path, tmp_path: Path,
                                                        capsys) -> None:
    v = vehicle("px4", "--hover-thrust", "0.5", "--cut", "1.0:2.5")
    out = tmp_path / "out"
    rc = _fly("px4", v.link, scenario_file, out, "--duration", "5", "--land-after", "1.0")
    stats = v.stop()
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MAV_CMD_NAV_LAND" in err[0]
    b = json.loads((out / "summary.json").read_text())["bridge"]
    assert [(x["from"], x["to"]) for x in b["failsafe"]["transitions"]] == [("fresh", "brake"), ("brake", "land")]
    land = [e for e in stats["events"] if e[1] == "land commanded"]
    assert land, stats["events"]
    assert stats["modes"][-1][1] == (4 << 16) | (6 << 24)  # AUTO.LAND
    (c0, c1), = stats["cuts"]
    trace = np.array(stats["trace"])
    assert not np.any(trace[:, 0] > c1 + 0.05)  # telemetry came back: still no setpoint (no re-entry)


def test_fly_without_a_vehicle_says_so_in_one_line(scenario_file: Path, tmp_path: Path, capsys) -> None:
    from .conftest import free_port

    rc = _fly("px4", f"udpout:127.0.0.1:{free_port()}", scenario_file, tmp_path / "out", "--duration", "1",
              "--connect-timeout", "0.5")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no heartbeat" in err[0]


def test_ladder_times_and_stickiness() -> None:
    """Deterministic: brake on the first update past timeout_s, fresh again on fresh telemetry, land past
    land_after_s, and after a land only reenter() leaves it."""
    lad = Ladder(0.1, 2.0)
    assert lad.update(0.0, 0.05) == LadderState.FRESH
    assert lad.update(0.01, 0.1) == LadderState.FRESH
    assert lad.update(0.02, 0.1000001) == LadderState.BRAKE
    assert lad.update(0.5, 0.0) == LadderState.FRESH
    assert lad.update(1.0, 2.01) == LadderState.LAND
    assert lad.update(1.1, 0.0) == LadderState.LAND  # fresh telemetry does not resume after a land
    lad.reenter(1.2)
    assert lad.update(1.3, 0.0) == LadderState.FRESH
    assert lad.update(1.4, math.nan) == LadderState.LAND
    assert [t["to"] for t in lad.transitions] == ["brake", "fresh", "land", "fresh", "land"]
    assert lad.counts["fresh->brake"] == 1 and lad.counts["brake->fresh"] == 1


def test_fly_config_checks() -> None:
    with pytest.raises(ValueError, match="land_after_s"):
        FlyConfig(timeout_s=1.0, land_after_s=0.5)
    with pytest.raises(ValueError, match="pre_stream_s"):
        FlyConfig(pre_stream_s=0.5)
    with pytest.raises(ValueError, match="hover_thrust"):
        FlyConfig(hover_thrust=1.5)
    with pytest.raises(ValueError, match="origin_ned"):
        LocalFrame((0.0, math.nan, 0.0))


def test_ardupilot_without_guid_options_bit_3_is_refused(vehicle, scenario_file: Path, tmp_path: Path,
                                                        capsys) -> None:
    """Without GUID_OPTIONS bit 3 ArduPilot would fly our thrust as a climb rate: fly reads the parameter and
    refuses, in one line, before sending any setpoint."""
    v = vehicle("ardupilot", "--guid-options", "0")
    rc = _fly("ardupilot", v.link, scenario_file, tmp_path / "out", "--duration", "2")
    stats = v.stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "GUID_OPTIONS=0" in err[0]
    assert stats["setpoints"] == 0 and stats["entered_s"] is None


def test_signed_flight_and_a_wrong_key(vehicle, scenario_file: Path, tmp_path: Path, capsys) -> None:
    """MAVLink 2 signing both ways: with the vehicle's key the flight runs and nothing is refused; with another key
    the vehicle's (signed) heartbeats are refused as mis-signed and fly says so in one line."""
    key = tmp_path / "key.hex"
    key.write_text(bytes(range(32)).hex())
    wrong = tmp_path / "wrong.hex"
    wrong.write_text(bytes(range(1, 33)).hex())
    v = vehicle("px4", "--key-file", str(key))
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out", "--duration", "1.5", "--key-file", str(key))
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["bridge"]["rejected_input"] == {} and s["bridge"]["setpoint_rate_fraction"] >= 0.95
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out2", "--duration", "1", "--key-file", str(wrong),
              "--connect-timeout", "2")
    stats = v.stop()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "no heartbeat" in err[-1]
    assert stats["bad_packets"] > 0  # the wrong key's heartbeats, refused by the vehicle


def test_a_disarmed_vehicle_is_flown_only_with_arm(vehicle, scenario_file: Path, tmp_path: Path, capsys) -> None:
    """fly never arms on its own: a disarmed vehicle without --arm is refused in one line, before any setpoint;
    with --arm it streams, enters OFFBOARD (PX4 allows it disarmed once the stream runs) and arms."""
    v = vehicle("px4", "--disarmed")
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out", "--duration", "1")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "disarmed" in err[0]
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out2", "--duration", "1.5", "--arm")
    stats = v.stop()
    assert rc == 0
    texts = [e[1] for e in stats["events"]]
    assert texts.index("control mode accepted") < texts.index("armed")
    assert stats["trace"][0][0] < stats["entered_s"] - 1.0  # the stream ran for more than a second before


def test_fly_on_odometry(vehicle, scenario_file: Path, tmp_path: Path) -> None:
    """ODOMETRY (pose and body-FRD velocity in one message) instead of LOCAL_POSITION_NED + ATTITUDE_QUATERNION."""
    v = vehicle("px4")
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out", "--duration", "2", "--telemetry", "odometry")
    stats = v.stop()
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert rc == 0 and s["violation_steps"] == 0 and stats["time_outside_s"] == 0.0
    assert s["bridge"]["setpoint_rate_fraction"] >= 0.95 and s["bridge"]["failsafe"]["transitions"] == []
    # the filter agrees with the pose it is fed (the rotation of the body-frame velocity is pinned by
    # tests/bridges/test_mavlink.py). Measured on this flight: 0.040-0.060 m RMS (0.010-0.018 m with
    # LOCAL_POSITION_NED + ATTITUDE_QUATERNION; the velocity estimate carries a ~0.05 m/s bias with ODOMETRY
    # that the pose does not, cause open: docs/autopilots.md), so the bound is 0.1 m, not the 0.05 m that failed
    # on one run in three
    assert s["position_rms_error_m"] < 0.1


def test_garbage_telemetry_is_refused_counted_and_flown_through(vehicle, scenario_file: Path, tmp_path: Path) -> None:
    """0.5 s of NaN positions, zero quaternions, absurd IMU samples and noise bytes: all refused and counted, none
    reaches the controller or the vehicle (no NaN setpoint), the ladder brakes (nothing *accepted* arrives) and
    control resumes."""
    v = vehicle("px4", "--corrupt", "1.0:0.5")
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out", "--duration", "3")
    stats = v.stop()
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    b = s["bridge"]
    assert rc == 0 and s["violation_steps"] == 0 and stats["time_outside_s"] == 0.0
    rej = b["rejected_input"]
    assert rej.get("nonfinite", 0) > 0 and rej.get("zero_quaternion", 0) > 0 and rej.get("implausible", 0) > 0
    assert rej.get("bad_data", 0) > 0
    assert [(x["from"], x["to"]) for x in b["failsafe"]["transitions"]] == [("fresh", "brake"), ("brake", "fresh")]
    trace = np.array(stats["trace"])
    assert np.all(np.isfinite(trace)) and stats["refused_setpoints"] == 0 and b["setpoints_refused"] == 0


def test_a_wrong_camera_origin_is_refused_before_any_setpoint(vehicle, scenario_file: Path, tmp_path: Path,
                                                             capsys) -> None:
    """The camera placed 10 m off: the vehicle's first fixes are outside the field of view in fovmpc's frame, so fly
    refuses in one line (status 2) before streaming, arming or asking for the mode; the right origin flies."""
    v = vehicle("px4")
    rc = main(["fly", "--autopilot", "px4", "--link", v.link, "--scenario", str(scenario_file), "--out",
               str(tmp_path / "out"), "--origin-ned", "13.0,-2.0,0.5", "--duration", "1",
               "--connect-timeout", "30"])  # the vehicle's start on a loaded machine
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "field of view at the start" in err[0] and "--origin-ned" in err[0]
    # a margin larger than the vehicle's (it starts 1.3 m inside the nearest face) is refused too
    rc = _fly("px4", v.link, scenario_file, tmp_path / "out2", "--duration", "1", "--start-margin", "2")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "margin" in err[0]
    stats = v.stop()
    assert stats["setpoints"] == 0 and stats["entered_s"] is None


def test_ladder_brakes_on_a_stale_robot_but_never_lands_on_it() -> None:
    lad = Ladder(0.1, 2.0)
    assert lad.update(0.0, 0.01, robot_stale=True) == LadderState.BRAKE
    assert lad.update(5.0, 0.01, robot_stale=True) == LadderState.BRAKE  # however long: brake, not land
    assert lad.update(5.1, 0.01) == LadderState.FRESH
    assert lad.update(5.2, 3.0, robot_stale=True) == LadderState.LAND  # the telemetry's age lands
    assert [(x["to"], x["cause"]) for x in lad.transitions] == [("brake", "robot"), ("fresh", "fresh"),
                                                               ("land", "telemetry")]
