"""End-to-end: ``fovmpc hil`` on 127.0.0.1, a simulator crash and restart, and ``fovmpc replay``.

These are the issue's acceptance criteria (timing thresholds included), so they run real processes in real
time: marked ``slow``, but part of CI. Only ``tcpq://127.0.0.1`` and ``file://`` are used.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("lcm")
pytest.importorskip("rotorpy")

from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.hil import HilSession  # noqa: E402
from fovmpc.realtime.logs import read_log  # noqa: E402
from fovmpc.realtime.procs import pid_alive  # noqa: E402
from tests.realtime._pace import ROBOT_SHARE, linear_scenario, require_kept_pace, require_real_time  # noqa: E402

DURATION = 20.0


def _processes_mentioning(text: str) -> list[int]:
    """PIDs (other than ours) whose command line contains ``text`` — /proc, no psutil."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit() or int(name) == os.getpid():
            continue
        try:
            cmd = Path(f"/proc/{name}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd and pid_alive(int(name)):
            out.append(int(name))
    return out


def _fovmpc(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fovmpc", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def hil_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("hil")
    proc = _fovmpc("hil", "--duration", str(DURATION), "--out", str(out), timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    return {"out": out, "summary": summary, "stdout": proc.stdout}


@pytest.mark.slow
def test_hil_meets_the_acceptance_criteria(hil_run: dict[str, Any]) -> None:
    require_real_time()
    s = hil_run["summary"]
    rt = s["realtime"]
    report = json.dumps({k: v for k, v in rt.items() if k != "messages"}, indent=1)
    require_kept_pace(rt)
    assert 0.95 * DURATION * 100 <= rt["commands"] <= 1.05 * DURATION * 100, report  # ≈ 2000 at 100 Hz
    assert rt["deadline_misses"] < 0.01 * rt["commands"], report
    assert rt["latency_ms_p99"] < 20.0, report
    assert s["violation_steps"] == 0 and rt["sim_violation_steps"] == 0, report
    assert rt["period_jitter_ms_p99"] is not None and rt["latency_ms_p50"] is not None
    assert rt["controller_exit_status"] == 0 and rt["sim_exit_status"] == 0, report
    assert Path(rt["log"]).is_file()
    for key in ("commands", "deadline_misses", "period_jitter_ms_p99", "latency_ms_p50", "latency_ms_p99", "log"):
        assert key in rt


@pytest.mark.slow
def test_hil_leaves_no_process_behind(hil_run: dict[str, Any]) -> None:
    port = hil_run["summary"]["realtime"]["port"]
    assert isinstance(port, int)
    assert _processes_mentioning(f"127.0.0.1:{port}") == []  # the nodes' --lcm URL
    assert _processes_mentioning(f"broker --port {port}") == []
    assert _processes_mentioning(str(hil_run["out"])) == []


@pytest.mark.slow
def test_replay_reproduces_the_commands(hil_run: dict[str, Any], tmp_path: Path) -> None:
    log = hil_run["summary"]["realtime"]["log"]
    proc = _fovmpc("replay", log, "--out", str(tmp_path), "--tol", "1e-9", timeout=120)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    report = json.loads((tmp_path / "replay.json").read_text())
    assert report["compared"] == hil_run["summary"]["realtime"]["commands"]
    assert report["max_abs_diff_command"] <= 1e-9
    (session,) = report["sessions"]
    assert session["missing_fixes"] == session["missing_imu"] == session["missing_commands"] == 0
    assert session["safe_mode_mismatches"] == 0
    assert session["max_abs_diff"]["u"] <= 1e-9


@pytest.mark.slow
def test_replay_detects_a_different_controller(hil_run: dict[str, Any], tmp_path: Path) -> None:
    """The comparison is not vacuous: another configuration gives other commands."""
    cfg = tmp_path / "other.toml"
    cfg.write_text("[controller.mpc]\nmu_x = 20.0\n")
    proc = _fovmpc("replay", hil_run["summary"]["realtime"]["log"], "--out", str(tmp_path), "--config", str(cfg),
                   "--tol", "1e-9", timeout=120)
    assert proc.returncode == 1, proc.stderr + proc.stdout
    assert json.loads((tmp_path / "replay.json").read_text())["max_abs_diff_command"] > 1e-6


@pytest.mark.slow
def test_hil_performs_the_scenarios_hand_pushes(tmp_path: Path) -> None:
    """``fovmpc hil --scenario scenarios/rotorpy_push.toml``: the first hand push (at 5 s, carried for 3 s to
    0.07 m from the +x face, released moving out at 0.09 m/s) happens in real time, and the summary has the
    keys of ``fovmpc run``'s summary of the same scenario."""
    require_real_time()
    from fovmpc.runs.scenario import SCENARIO_DIR

    proc = _fovmpc("hil", "--scenario", str(SCENARIO_DIR / "rotorpy_push.toml"), "--duration", "10",
                   "--out", str(tmp_path), timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["scenario"] == "rotorpy_push" and s["plant"] == "rotorpy"
    rec = read_log(tmp_path / "hil.lcmlog")
    from fovmpc import FieldOfView

    fov = FieldOfView()
    carried = [t for t in rec.truth if 5.0 <= t.sim_time <= 8.0]
    assert carried, "the simulator did not reach the push"
    x = np.array([t.position[0] for t in carried])
    assert x[-1] - x[0] > 2.0  # carried toward the +x face
    released = [t for t in rec.truth if 7.95 <= t.sim_time <= 8.2]
    assert min(fov.margin(np.array(t.position)) for t in released) < 0.09  # left near the face
    assert s["min_margin_m"] < 0.09 and s["realtime"]["sim_steps"] > 900
    offline = {"scenario", "plant", "steps", "violation_steps", "failed_solves", "fallbacks", "safe_mode_steps",
               "min_margin_m", "max_barrier", "iterations_median", "iterations_max", "excursions", "solver"}
    assert set(s) - {"realtime"} == offline


def test_hil_in_real_time_on_the_linear_plant(tmp_path: Path) -> None:
    """``fovmpc hil --scenario scenarios/hil_linear.toml`` in real time, with no pace precondition: one linear
    plant step costs microseconds, so the deadline and latency bounds (generous for a loaded 2-core machine, but
    real) hold everywhere; the hand push at 2 s happens, and ``run.npz``/``summary.json`` are ``fovmpc run``'s."""
    from fovmpc.runs.log import RunLog

    duration = 6.0
    proc = _fovmpc("hil", "--scenario", str(linear_scenario(tmp_path)), "--duration", str(duration),
                   "--out", str(tmp_path / "out"), timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    rt = s["realtime"]
    report = json.dumps({k: v for k, v in rt.items() if k != "messages"}, indent=1)
    assert s["plant"] == "linear" and rt["clock"] == "realtime"
    assert 0.9 * duration * 100 <= rt["commands"] <= 1.1 * duration * 100, report
    assert rt["deadline_misses"] <= 0.05 * rt["commands"], report
    assert rt["latency_ms_p99"] < 50.0 and rt["period_jitter_ms_p99"] < 20.0, report
    assert rt["sim_deadline_misses"] <= 0.05 * rt["sim_steps"], report
    assert 0.5 < rt["real_time_factor"] < 1.5, report
    assert s["violation_steps"] == 0 and rt["sim_violation_steps"] == 0, report
    rec = read_log(tmp_path / "out" / "hil.lcmlog")
    carried = [t for t in rec.truth if 2.0 <= t.sim_time <= 3.0]
    x = np.array([t.position[0] for t in carried])
    assert x[-1] - x[0] > 2.0  # the hand carried it toward the +x face
    assert s["min_margin_m"] < 0.15
    log = RunLog.load(tmp_path / "out" / "run.npz")
    assert log.time.size == rt["ticks"] and log.info.plant == "linear"
    assert set(s) - {"realtime"} == set(json.loads(json.dumps(log.summary())))


@pytest.mark.slow
def test_sim_crash_gives_safe_mode_and_restart_resumes_control(tmp_path: Path) -> None:
    """On the linear plant (it keeps pace on a loaded machine, so this runs everywhere)."""
    with HilSession(tmp_path / "out", scenario=linear_scenario(tmp_path, pushes=False)) as s:
        s.start_controller()
        s.wait_for(lambda: s.config_seen > 0, 180.0, "the controller")
        timeout = 1.5  # ControllerConfig().dropout_limit_s: the controller predicts through the gap, then brakes
        s.start_sim()
        s.wait_for(lambda: s.first_command_at is not None, 60.0, "the first command")
        s.pump_for(2.0)
        assert s.last_telemetry is not None and not s.last_telemetry.safe_mode
        sim_pid = s.sim.pid  # type: ignore[union-attr]

        s.kill_sim()
        killed = time.monotonic()
        assert not pid_alive(sim_pid)
        s.wait_for(lambda: s.last_telemetry is not None and bool(s.last_telemetry.safe_mode), 5.0, "safe mode")
        to_safe = time.monotonic() - killed
        tele = s.last_telemetry
        assert tele.solver_status == msgs.NO_SOLVE  # the MPC is not called in safe mode
        assert tele.fix_age > timeout
        assert s.last_command is not None and s.last_command.safe_mode
        # within the timeout (plus one tick and scheduling slack on a busy machine)
        assert to_safe < timeout + 0.5, to_safe
        s.pump_for(0.5)
        assert s.last_telemetry.safe_mode and s.last_telemetry.fix_age > 0.5

        s.start_sim()
        restarted = time.monotonic()
        s.wait_for(lambda: not s.last_telemetry.safe_mode, 60.0, "control to resume")  # type: ignore[union-attr]
        resumed = time.monotonic() - restarted
        s.pump_for(3.0)
        assert not s.last_telemetry.safe_mode
        assert s.last_telemetry.solver_status == 0
        ctl_pid = s.controller.pid  # type: ignore[union-attr]
        new_sim_pid = s.sim.pid  # type: ignore[union-attr]
    assert not pid_alive(ctl_pid) and not pid_alive(new_sim_pid)
    rec = read_log(tmp_path / "out" / "hil.lcmlog")
    (session,) = rec.sessions()
    safe = [t for t in rec.telemetry if t.safe_mode]
    assert safe, "no safe-mode ticks recorded"
    # on the controller's own clock: safe mode at the first tick more than fix_timeout_s after the last fix
    before = [t for t in rec.telemetry if t.tick < safe[0].tick and t.fix_utime]
    gap_us = safe[0].tick_utime - before[-1].tick_utime
    assert timeout * 1e6 <= gap_us <= timeout * 1e6 + 10_000, gap_us  # within one tick of the timeout
    after = [t for t in rec.telemetry if t.tick > safe[-1].tick]
    assert len(after) > 250 and not any(t.safe_mode for t in after)  # > 2.5 s of control after the restart
    assert resumed < 30.0
    # the vehicle stays in view across the crash, the restart and the resumed control
    assert all(t.inside_fov for t in rec.truth)


def test_hil_says_in_one_line_that_java_is_missing(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "JAVA_HOME"}
    env["PATH"] = str(tmp_path)  # no java here
    proc = subprocess.run([sys.executable, "-m", "fovmpc", "hil", "--broker", "java", "--duration", "1",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "java" in lines[0], proc.stderr


def _start_hil(out: Path, port: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "fovmpc", "hil", "--duration", "60", "--out", str(out), "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _wait_for_nodes(port: int, proc: subprocess.Popen[str], timeout: float = 180.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if len(_processes_mentioning(f"127.0.0.1:{port}")) >= 2 and _processes_mentioning(f"broker --port {port}"):
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("the nodes did not start")


def _wait_gone(port: int, timeout: float = 15.0) -> list[int]:
    end = time.monotonic() + timeout
    while True:
        left = _processes_mentioning(f"127.0.0.1:{port}") + _processes_mentioning(f"broker --port {port}")
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.1)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_stopping_hil_leaves_no_process(tmp_path: Path, how: str) -> None:
    """SIGTERM unwinds through the clean-up; even SIGKILL of hil takes its children down (PDEATHSIG)."""
    import signal

    from fovmpc.realtime.transport import free_port

    port = free_port()
    proc = _start_hil(tmp_path, port)
    try:
        _wait_for_nodes(port, proc)
        time.sleep(1.0)
        proc.send_signal(getattr(signal, how))
        proc.communicate(timeout=60)
        if how == "SIGTERM":
            assert proc.returncode == 130
        assert _wait_gone(port) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for pid in _processes_mentioning(f"127.0.0.1:{port}") + _processes_mentioning(f"broker --port {port}"):
            os.kill(pid, 9)


@pytest.mark.slow
def test_hil_flies_the_moving_robot(tmp_path: Path) -> None:
    """``fovmpc hil --scenario scenarios/robot_figure8.toml``: the moving robot over LCM, with the deadline and
    latency figures of the static case; the robot's readings arrive and are used the whole run, the
    quadrotor stays in the moving field of view, and the log replays."""
    require_real_time(ROBOT_SHARE)
    from fovmpc.runs.scenario import SCENARIO_DIR

    duration = 10.0
    proc = _fovmpc("hil", "--scenario", str(SCENARIO_DIR / "robot_figure8.toml"), "--duration", str(duration),
                   "--out", str(tmp_path), timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    s = json.loads((tmp_path / "summary.json").read_text())
    rt = s["realtime"]
    report = json.dumps({k: v for k, v in rt.items() if k != "messages"}, indent=1)
    require_kept_pace(rt)
    assert s["scenario"] == "robot_figure8" and "robot:" in proc.stdout
    assert 0.95 * duration * 100 <= rt["commands"] <= 1.05 * duration * 100, report
    assert rt["deadline_misses"] < 0.01 * rt["commands"], report
    assert rt["latency_ms_p99"] < 20.0, report
    assert s["violation_steps"] == 0 and rt["sim_violation_steps"] == 0, report
    assert "tracking_rms_m" in s
    robot = rt["robot"]
    assert robot["used"] >= 0.95 * rt["ticks"], report
    assert sum(robot["rejected_on_arrival"].values()) == sum(robot["refused_by_controller"].values()) == 0, report
    assert robot["regime_ticks"]["stale"] == 0 and robot["regime_ticks"]["live"] >= 0.99 * rt["ticks"], report
    replay = _fovmpc("replay", str(tmp_path / "hil.lcmlog"), "--out", str(tmp_path / "replay"), timeout=300)
    assert replay.returncode == 0, replay.stderr
    assert json.loads((tmp_path / "replay" / "replay.json").read_text())["max_abs_diff_command"] == 0.0


@pytest.mark.slow
def test_hil_robot_messages_stop_then_come_back(tmp_path: Path) -> None:
    """``--fault drop-robot@4:1,nan-robot@7,jump-robot@8``: while the robot's messages stop the controller
    predicts with odometry from the last one, then brakes; when they return it tracks again; the bad readings
    are counted, never a NaN command."""
    require_real_time()
    from fovmpc.runs.scenario import SCENARIO_DIR

    proc = _fovmpc("hil", "--scenario", str(SCENARIO_DIR / "robot_figure8.toml"), "--duration", "10",
                   "--fault", "drop-robot@4:1,nan-robot@7,jump-robot@8", "--out", str(tmp_path), timeout=300)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    s = json.loads((tmp_path / "summary.json").read_text())
    robot = s["realtime"]["robot"]
    assert robot["rejected_on_arrival"]["nonfinite"] == 1 and robot["refused_by_controller"]["jump"] == 1
    assert 0.3 <= robot["odometry_s"] <= 0.5 and 0.4 <= robot["stale_s"] <= 0.7, robot
    rec = read_log(tmp_path / "hil.lcmlog")
    regimes = [t.robot_regime for t in rec.telemetry]
    changes = [r for i, r in enumerate(regimes) if i == 0 or r != regimes[i - 1]]
    assert changes[-4:] == [1, 2, 3, 1], changes  # live, odometry, stale, live again
    assert all(np.isfinite([c.roll, c.pitch, c.yaw_rate, c.thrust]).all() for c in rec.commands)
