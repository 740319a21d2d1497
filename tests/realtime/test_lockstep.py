"""Lockstep over the bus (``--clock lockstep``): ``fovmpc hil`` gives ``fovmpc run``'s record bit for bit.

These run real processes (broker, controller node, simulator node) on 127.0.0.1, but nothing in them depends on
the machine's speed: the simulator waits for the controller's answer to every tick.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("lcm")

from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.faults import parse_faults  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import lockstep_tick_t  # noqa: E402
from fovmpc.realtime.hil import HilSession  # noqa: E402
from fovmpc.realtime.lockstep import LOCKSTEP_EPOCH_US, UtimeBuckets, peek_utime, sim_utime  # noqa: E402
from fovmpc.realtime.logs import read_log  # noqa: E402
from fovmpc.runs.log import RunLog  # noqa: E402
from fovmpc.runs.loop import run_scenario  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario  # noqa: E402
from fovmpc.sensors.base import ImuReading, PositionFix, RobotReading  # noqa: E402

TIMING = {"solve_time_s"}  # wall time of each solve: the one field two runs cannot share


def _fovmpc(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fovmpc", *args], capture_output=True, text=True, timeout=timeout)


def _hil(out: Path, scenario: str, duration: float, *extra: str) -> dict[str, Any]:
    proc = _fovmpc("hil", "--clock", "lockstep", "--scenario", str(SCENARIO_DIR / scenario), "--duration",
                   str(duration), "--out", str(out), *extra)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "real-time factor" in proc.stdout
    return json.loads((out / "summary.json").read_text())


def _offline(scenario: str, duration: float, faults: tuple[Any, ...] = (), seed: int | None = None) -> RunLog:
    sc = dataclasses.replace(load_scenario(SCENARIO_DIR / scenario), duration=duration)
    return run_scenario(sc, seed, faults=faults)


def assert_same_record(got: RunLog, want: RunLog) -> None:
    """Every array of the two records equal to the last bit (NaN where NaN), but the solve times."""
    assert got.info == want.info
    for f in dataclasses.fields(RunLog):
        if f.name in TIMING or f.name == "info":
            continue
        a, b = getattr(got, f.name), getattr(want, f.name)
        assert (a is None) == (b is None), f.name
        if a is None:
            continue
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, f.name
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{f.name} differs"


@pytest.mark.parametrize(
    ("scenario", "duration"),
    [
        ("hil_linear.toml", 3.0),  # the linear plant, with a hand push at 2 s
        ("hil.toml", 1.0),  # RotorPy
        ("robot_envelope.toml", 2.0),  # a driving robot (linear plant)
        ("robot_figure8_camera.toml", 1.0),  # a driving robot with camera-frame fixes (RotorPy)
    ],
)
def test_lockstep_hil_equals_fovmpc_run(tmp_path: Path, scenario: str, duration: float) -> None:
    if "camera" in scenario or scenario == "hil.toml":
        pytest.importorskip("rotorpy")
    summary = _hil(tmp_path, scenario, duration)
    got = RunLog.load(tmp_path / "run.npz")
    want = _offline(scenario, duration)
    assert got.time.size == round(duration * 100)
    assert_same_record(got, want)
    # the summary has fovmpc run's keys and, but for the solve times, its values
    offline = json.loads(json.dumps(want.summary()))
    for key, value in offline.items():
        if key != "solver":
            assert summary[key] == value, key
    rt = summary["realtime"]
    assert rt["clock"] == "lockstep" and rt["real_time_factor"] > 0
    assert rt["commands"] == got.time.size and rt["sim_steps"] == got.time.size
    assert rt["controller_exit_status"] == 0 and rt["sim_exit_status"] == 0
    if "robot" in scenario:
        assert rt["robot"]["used"] == got.time.size


def test_lockstep_seed_override_equals_fovmpc_run_with_that_seed(tmp_path: Path) -> None:
    _hil(tmp_path, "hil_linear.toml", 3.0, "--seed", "12345")
    got = RunLog.load(tmp_path / "run.npz")
    assert got.info.seed == 12345
    assert_same_record(got, _offline("hil_linear.toml", 3.0, seed=12345))


def test_lockstep_faults_are_deterministic(tmp_path: Path) -> None:
    """Sensor faults act as offline with the same faults; a third party's spoofed commands, garbage and fix
    floods are refused and change nothing: the record is the offline one, bit for bit."""
    spec = ("offset-fix@0.5:0.3=0.05,stale-fix@1:0.1=0.05,tight-fix@0.8:0.1=0.5,spoof-cmd@0.3:0.3,garbage@0.6:0.2,"
            "flood-fix@1.2:0.05")
    summary = _hil(tmp_path, "hil_linear.toml", 3.0, "--fault", spec)
    plan = parse_faults(spec)
    assert_same_record(RunLog.load(tmp_path / "run.npz"), _offline("hil_linear.toml", 3.0, plan.sensor))
    injected = summary["faults"]["injected"]
    assert injected["spoof-cmd@0.3:0.3"] > 0 and injected["garbage@0.6:0.2"] > 0, injected
    assert summary["realtime"]["rejected"]["sim_commands"] > 0  # the spoofed commands reached it and were refused
    windows = {w["fault"]: w for w in summary["faults"]["windows"]}
    assert windows["tight-fix@0.8:0.1=0.5"]["refused"]["gated_fix"] > 0  # the controller's gate refused the lie


def test_lockstep_spoofed_telemetry_is_refused_and_changes_nothing(tmp_path: Path) -> None:
    """A third party publishes telemetry for every tick the moment the tick is announced (ahead of the
    controller's answer), claiming the controller's session and the tick, unsigned, forged or replayed: the
    simulator refuses and counts each, and the record is still ``fovmpc run``'s bit for bit."""
    spec = "spoof-tele@0.2:1.5"
    summary = _hil(tmp_path, "hil_linear.toml", 3.0, "--fault", spec)
    assert_same_record(RunLog.load(tmp_path / "run.npz"), _offline("hil_linear.toml", 3.0))
    injected = summary["faults"]["injected"][spec]
    assert injected >= 100, injected  # one per tick of the window
    rejected = summary["realtime"]["rejected"]
    assert rejected["sim_telemetry"] >= injected // 2, (rejected, injected)
    assert rejected["log_refused"].get(msgs.CHANNEL_TELEMETRY, 0) >= injected // 2
    # the spoofs were real contenders: telemetry for the very (session, tick) the controller answered
    everything = read_log(tmp_path / "hil.lcmlog")
    genuine = {(t.session, t.tick) for t in read_log(tmp_path / "hil.lcmlog", key=None).telemetry
               if list(t.position_estimate) != [5.0, 5.0, 5.0]}
    spoofs = [t for t in everything.telemetry if list(t.position_estimate) == [5.0, 5.0, 5.0]]
    assert sum((t.session, t.tick) in genuine for t in spoofs) >= injected // 3


def test_lockstep_kill_sim_is_refused(tmp_path: Path) -> None:
    proc = _fovmpc("hil", "--clock", "lockstep", "--fault", "kill-sim@1", "--out", str(tmp_path), timeout=60)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "kill-sim needs --clock realtime" in lines[0], proc.stderr


def test_lockstep_sim_without_controller_times_out_with_one_line(tmp_path: Path) -> None:
    t0 = time.monotonic()
    proc = _fovmpc("node", "sim", "--clock", "lockstep", "--lcm", "memq://", "--scenario",
                   str(SCENARIO_DIR / "hil_linear.toml"), "--timeout", "1.5", "--record", str(tmp_path / "r.npz"),
                   timeout=120)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no answer from the controller to tick 0" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r.npz").exists()
    assert time.monotonic() - t0 < 100


def test_lockstep_controller_death_ends_the_run_cleanly(tmp_path: Path) -> None:
    with HilSession(tmp_path, scenario=SCENARIO_DIR / "hil_linear.toml", clock="lockstep") as s:
        s.start_controller()
        s.wait_for(lambda: s.config_seen > 0, 180.0, "the controller node")
        sim = s.start_sim(["--timeout", "2", "--record", str(tmp_path / "run.npz")])
        s.wait_for(lambda: (s.sim_time() or 0.0) >= 0.5, 60.0, "half a second of simulated time")
        s.stop_controller()  # the controller goes away mid-run
        end = time.monotonic() + 30.0
        while sim.poll() is None and time.monotonic() < end:
            assert s.bus is not None
            s.bus.pump(0.05)
        assert sim.poll() not in (None, 0)
        reached = s.sim_time()
        assert reached is not None and reached < 6.0  # it stopped, it did not fly on without commands
    last = [ln for ln in (tmp_path / "sim.log").read_text().splitlines() if ln.strip()][-1]
    assert "lockstep: no answer from the controller" in last and "within 2 s" in last, last
    assert not (tmp_path / "run.npz").exists()
    rec = read_log(tmp_path / "hil.lcmlog")
    assert len(rec.telemetry) >= 50  # it ran in lockstep until the controller went away


# ---------------------------------------------------------------------------------------------- pieces

def test_peek_utime_reads_the_stamp_of_every_lockstep_message() -> None:
    fix = msgs.fix_to_lcm(PositionFix(0.25, np.array([1.0, 2.0, 17.0])))
    fix.utime = sim_utime(0.25)
    imu = msgs.imu_to_lcm(ImuReading(0.25, np.array([0.0, 0.0, 9.81]), np.zeros(3), np.zeros(3)))
    imu.utime = sim_utime(0.26)
    robot = msgs.robot_to_lcm(RobotReading(0.25, np.zeros(3), 0.1, 1.0, 0.0, 0.0, np.zeros(3),
                                           plan_headings=np.zeros(4), plan_accelerations=np.zeros((4, 3))))
    robot.utime = sim_utime(0.27)
    tick = lockstep_tick_t()
    tick.utime = sim_utime(0.28)
    tick.signature = bytes(6)
    for m in (fix, imu, robot, tick):
        assert peek_utime(m.encode()) == m.utime
    assert sim_utime(0.0) == LOCKSTEP_EPOCH_US > 0  # 0 still means "none"
    assert peek_utime(b"short") is None


def test_utime_buckets_keep_bounded_work_and_the_named_message() -> None:
    b = UtimeBuckets(stamps=4, per_stamp=2)
    fixes = []
    for k in range(10):
        m = msgs.fix_to_lcm(PositionFix(k * 0.01, np.array([float(k), 0.0, 17.0])))
        m.utime = sim_utime(k * 0.01)
        fixes.append(m.encode())
    for data in fixes:
        b.add(data)
        b.add(data)
        b.add(data)  # a replay flood of the same message: only per_stamp copies are kept
    assert len(b) == 4 * 2
    assert b.take(sim_utime(0.0)) == []  # dropped: older than the newest four stamps
    got = b.take(sim_utime(0.08))
    assert got == [fixes[8], fixes[8]]
    assert len(b) == 2  # the stamp 0.09 is kept; everything up to 0.08 is gone
    assert b.dropped == 10 * 3 - 2 - 2  # everything but what was taken and what is left
    old = msgs.fix_to_lcm(PositionFix(0.0, np.array([0.0, 0.0, 17.0])))
    old.utime = sim_utime(0.0)
    for _ in range(10):  # a flood of old stamps does not push the current ones out
        b.add(old.encode())
    assert b.take(sim_utime(0.09)) == [fixes[9], fixes[9]]


def test_lockstep_robot_messages_stop_then_come_back(tmp_path: Path) -> None:
    """``--fault drop-robot@2:1,nan-robot@4,jump-robot@5`` on the driving robot, in lockstep (so on any machine):
    while the robot's messages stop the controller predicts with odometry from the last one, then brakes; when
    they return it tracks again; the bad readings are counted, never a NaN command."""
    summary = _hil(tmp_path, "robot_envelope.toml", 6.0, "--fault", "drop-robot@2:1,nan-robot@4,jump-robot@5")
    robot = summary["realtime"]["robot"]
    assert robot["rejected_on_arrival"]["nonfinite"] == 1 and robot["refused_by_controller"]["jump"] == 1, robot
    # simulated time: live_s = 0.1 s, then odometry until timeout_s = 0.5 s, then stale until the readings return
    # (1 s after the last)
    assert robot["odometry_s"] == pytest.approx(0.4, abs=0.011) and robot["stale_s"] == pytest.approx(0.5, abs=0.011)
    rec = read_log(tmp_path / "hil.lcmlog")
    regimes = [t.robot_regime for t in rec.telemetry]
    changes = [r for i, r in enumerate(regimes) if i == 0 or r != regimes[i - 1]]
    assert changes[-4:] == [1, 2, 3, 1], changes  # live, odometry, stale, live again
    assert all(np.isfinite([c.roll, c.pitch, c.yaw_rate, c.thrust]).all() for c in rec.commands)
