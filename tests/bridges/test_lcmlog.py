"""A flight's LCM log (``DIR/fly.lcmlog``): ``fovmpc fly`` against the MAVLink test vehicle over 127.0.0.1, then
``fovmpc replay`` re-runs the logged controller inputs and ``fovmpc export --mcap`` writes the hil's channels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("lcm")

from fovmpc.cli import main  # noqa: E402
from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.logs import read_log, run_log  # noqa: E402

from .conftest import ORIGIN  # noqa: E402


def test_a_flight_log_replays_bit_for_bit_and_exports_to_mcap(vehicle, scenario_file: Path, tmp_path: Path) -> None:
    v = vehicle("px4", "--hover-thrust", "0.5", "--cut", "1.5:0.4")
    out = tmp_path / "fly"
    rc = main(["fly", "--autopilot", "px4", "--link", v.link, "--scenario", str(scenario_file), "--out", str(out),
               "--hover-thrust", "0.6", "--origin-ned", ORIGIN, "--duration", "3"])
    v.stop()
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    log = out / "fly.lcmlog"
    rec = read_log(log)
    # the hil's channels and types, decodable as the hil's
    for ch in (msgs.CHANNEL_CONFIG, msgs.CHANNEL_POSITION, msgs.CHANNEL_IMU, msgs.CHANNEL_COMMAND,
               msgs.CHANNEL_TELEMETRY, msgs.CHANNEL_TRUTH):
        assert rec.counts.get(ch, 0) > 0, ch
    assert rec.undecodable == {}
    assert rec.configs[0].toml == scenario_file.read_text()
    # one session; the brake after the telemetry cut restarts the controller: a second reset in the telemetry
    assert len(rec.sessions()) == 1
    assert sum(t.reset for t in rec.telemetry) == 2
    assert summary["bridge"]["failsafe"]["counts"] == {"fresh->brake": 1, "brake->fresh": 1}
    assert len(rec.commands) == len(rec.telemetry)  # a command per controller step, none for the brake ticks
    assert any(t.failsafe == 1 for t in rec.truth)  # the truth (the autopilot's estimate) marks the brake ticks
    # the run record of the log: the autopilot's estimate inside the field of view throughout
    rl = run_log(rec)
    assert rl.steps == len(rec.telemetry) and rl.summary()["violation_steps"] == 0
    assert float(np.min(rl.margin_m)) > 0.0
    # the fixes in the log are in fovmpc's frame: near the scenario's start (0.4, -0.3, 17.3), not in NED
    first = np.array(rec.fixes[min(rec.fixes)].position)
    assert np.linalg.norm(first - np.array([0.4, -0.3, 17.3])) < 0.5
    # fovmpc replay: the same controller on the logged inputs gives the flown commands to the last bit
    assert main(["replay", str(log), "--out", str(tmp_path / "replay"), "--tol", "0"]) == 0
    rep = json.loads((tmp_path / "replay" / "replay.json").read_text())
    assert rep["compared"] == len(rec.commands) > 100 and rep["max_abs_diff_command"] == 0.0
    s0 = rep["sessions"][0]
    assert s0["missing_fixes"] == s0["missing_imu"] == s0["missing_commands"] == 0
    # fovmpc export --mcap on the flight's log
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    mcap = tmp_path / "fly.mcap"
    assert main(["export", str(log), "--mcap", str(mcap)]) == 0
    with open(mcap, "rb") as fh:
        reader = make_reader(fh)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        n = sum(1 for _ in reader.iter_messages())
    assert n > 100 and len(topics) >= 3, topics
