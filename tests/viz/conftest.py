"""Logs for the viz tests: a short real run (linear plant, a hand push, a dropout) and a small hil LCM log."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fovmpc.runs.log import RunLog
from fovmpc.runs.loop import run_scenario
from fovmpc.runs.scenario import scenario_from_mapping

HIL_RATE_HZ = 100.0
HIL_STEPS = 100  # 1 s
HIL_T0_US = 5_000_000_000  # µs, the first stamp (any monotonic clock value)
HIL_FOV_TOML = "[controller.mpc.fov]\ntan_half_x = 0.25\ntan_half_y = 0.2\nz_min = 15.5\nz_max = 19.0\n"


@pytest.fixture(scope="session")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 s of the linear plant at 50 Hz: a hand push at 0.5 s, no fixes from 1.0 to 1.6 s (safe mode)."""
    sc = scenario_from_mapping({
        "name": "viz_test", "plant": "linear", "duration": 3.0, "seed": 3,
        "controller": {"use_estimator": True, "rate_hz": 50.0},
        "noise": {"position_std": 0.05, "position_rate_hz": 50.0, "dropouts": [[1.0, 1.6]]},
        "pushes": [{"time": 0.5, "face": "+x", "margin": 0.3, "speed": 0.1, "duration": 0.5}],
    })
    path = tmp_path_factory.mktemp("runlog") / "run.npz"
    run_scenario(sc).save(path)
    return path


@pytest.fixture(scope="session")
def run_log_nan_estimates(run_log: Path) -> Path:
    """The same run with the estimates NaN wherever there was no fix (as a run without a filter logs them)."""
    log = RunLog.load(run_log)
    lost = ~np.all(np.isfinite(log.measured), axis=1)
    assert lost.any()
    est = log.estimate_position.copy()
    est[lost] = np.nan
    path = run_log.with_name("run_nan.npz")
    dataclasses.replace(log, estimate_position=est).save(path)
    return path


def hil_truth_position(k: int) -> list[float]:
    """m, the simulator's position at step ``k`` of the synthetic hil log: a slow circle at 17 m."""
    a = 2 * np.pi * k / HIL_STEPS
    return [1.5 * np.cos(a), 1.0 * np.sin(a), 17.0 + 0.3 * np.sin(2 * a)]


def write_hil_log(path: Path, corrupt: bool = False) -> Path:
    """A hil log as ``fovmpc hil`` records it (config, fixes, truth, commands, telemetry at 100 Hz), written
    with LCM's event log writer on a µs time grid. ``corrupt`` adds a truncated telemetry message, one with a
    padded payload, one whose boolean byte is 7, and a message of an unknown type."""
    import lcm

    from fovmpc.realtime import messages as m
    from fovmpc.realtime.fovmpc_lcm import (
        attitude_command_t,
        controller_config_t,
        controller_telemetry_t,
        position_fix_t,
        sim_truth_t,
    )

    log = lcm.EventLog(str(path), "w", overwrite=True)
    cfg = controller_config_t()
    cfg.utime, cfg.session, cfg.rate_hz, cfg.toml = HIL_T0_US, 7, HIL_RATE_HZ, HIL_FOV_TOML
    log.write_event(HIL_T0_US, m.CHANNEL_CONFIG, cfg.encode())
    period = int(1e6 / HIL_RATE_HZ)
    for k in range(HIL_STEPS):
        t = HIL_T0_US + 100 + k * period
        tr = sim_truth_t()
        tr.utime, tr.sim_time, tr.step, tr.position = t, k / HIL_RATE_HZ, k, hil_truth_position(k)
        log.write_event(t, m.CHANNEL_TRUTH, tr.encode())
        fix = position_fix_t()
        fix.utime, fix.position = t, hil_truth_position(k)
        if not 40 <= k < 60:  # a dropout: no fixes for 0.2 s
            log.write_event(t + 50, m.CHANNEL_POSITION, fix.encode())
        cmd = attitude_command_t()
        cmd.utime, cmd.session, cmd.tick, cmd.fix_utime = t + 3000, 7, k, t
        log.write_event(t + 3000, m.CHANNEL_COMMAND, cmd.encode())
        tel = controller_telemetry_t()
        tel.utime, tel.session, tel.tick, tel.tick_utime = t + 3100, 7, k, t
        tel.fix_utime = 0 if 40 <= k < 60 else t
        tel.position_estimate = [p + 0.01 for p in hil_truth_position(k)]
        tel.barrier = -60.0 - 0.01 * k
        tel.solver_status = -1 if 45 <= k < 60 else 0
        tel.safe_mode = 45 <= k < 60
        tel.fallback = k == 30
        log.write_event(t + 3100, m.CHANNEL_TELEMETRY, tel.encode())
        if corrupt and k == 70:
            good = tel.encode()
            log.write_event(t + 3200, m.CHANNEL_TELEMETRY, good[:-5])  # truncated
            log.write_event(t + 3300, m.CHANNEL_TELEMETRY, good + b"\0\0")  # padded
            bad_bool = bytearray(tr.encode())
            bad_bool[8 + 8 + 8 + 8 + 72 + 8] = 7  # inside_fov, after utime, sim_time, step, 3 × 3 doubles, command_utime
            log.write_event(t + 3400, m.CHANNEL_TRUTH, bytes(bad_bool))
            log.write_event(t + 3500, "SOMETHING_ELSE", b"not an lcm message")
    log.close()
    return path


@pytest.fixture(scope="session")
def hil_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("lcm")
    return write_hil_log(tmp_path_factory.mktemp("hil") / "hil.lcmlog")


@pytest.fixture(scope="session")
def hil_log_corrupt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("lcm")
    return write_hil_log(tmp_path_factory.mktemp("hil_bad") / "hil.lcmlog", corrupt=True)
