"""``fovmpc node``: every option value out of range is one line naming the option, exit status 2 (run as the
user runs it: a subprocess)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fovmpc.runs.scenario import SCENARIO_DIR

SCENARIO = str(SCENARIO_DIR / "hil_linear.toml")
CTL = ["node", "controller", "--lcm", "memq://"]
SIM = ["node", "sim", "--lcm", "memq://", "--scenario", SCENARIO]
VISION = str(SCENARIO_DIR / "lab_vision.toml")
CAM = ["node", "camera", "--lcm", "memq://", "--scenario", VISION]
MAV = ["node", "sim", "--mavlink", "udpin:127.0.0.1:0", "--scenario", SCENARIO, "--duration", "0.2"]


def fovmpc(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m fovmpc ARGS`` (120 s at most: a value that slipped through would start a run)."""
    return subprocess.run([sys.executable, "-m", "fovmpc", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd)


def assert_one_line(proc: subprocess.CompletedProcess[str], needle: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        ([*CTL, "--duration", "-1"], "--duration"),
        ([*CTL, "--duration", "1e300"], "--duration"),
        ([*CTL, "--duration", "inf"], "--duration"),
        ([*CTL, "--duration", "nan"], "--duration"),
        ([*CTL, "--phase-ms", "-5"], "--phase-ms"),
        ([*CTL, "--phase-ms", "20"], "--phase-ms"),
        ([*CTL, "--phase-ms", "nan"], "--phase-ms"),
        ([*CTL, "--config", "no-such.toml"], "--config"),
        ([*CTL, "--key-file", "no-such.key"], "--key-file"),
        ([*CTL, "--lcm", "tcpq://127.0.0.1:99999"], "port"),
        ([*SIM, "--duration", "1e300"], "--duration"),
        ([*SIM, "--duration", "0"], "--duration"),
        ([*SIM, "--clock", "lockstep", "--duration", "0.001"], "--duration"),
        ([*SIM, "--seed", "-1"], "--seed"),
        ([*SIM, "--seed", "99999999999999999999999"], "--seed"),
        ([*SIM, "--clock", "lockstep", "--timeout", "0"], "--timeout"),
        ([*SIM, "--clock", "lockstep", "--timeout", "nan"], "--timeout"),
        ([*SIM, "--fault", "nan-fix@1e300:1"], "--fault"),
        (["node", "sim", "--lcm", "memq://", "--scenario", "no-such.toml"], "--scenario"),
        ([*SIM, "--clock", "lockstep", "--record", "{tmp}/file/x.npz"], "--record"),
        ([*MAV, "--heading", "1e300"], "--heading"),
        ([*MAV, "--origin-ned", "1e300,0,0"], "--origin-ned"),
        ([*MAV, "--guid-options", "99999999999999999999"], "--guid-options"),
        ([*MAV, "--com-of-loss-t", "1e300"], "--com-of-loss-t"),
        ([*MAV, "--guid-timeout", "1e300"], "--guid-timeout"),
        ([*MAV, "--corrupt", "1e300:1"], "--corrupt"),
        ([*MAV, "--cut", "1:1e300"], "--cut"),
        ([*MAV, "--stats", "{tmp}/file/stats.json"], "--stats"),
        ([*MAV, "--duration", "1e300"], "--duration"),
        ([*SIM, "--camera-node"], "--camera-node"),  # hil_linear has no [camera]
        ([*CAM, "--source", "{tmp}/no-such.avi"], "--source"),
        ([*CAM, "--source", "-3"], "--source"),
        ([*CAM, "--source", "0", "--clock", "lockstep"], "--source"),
        ([*CAM, "--jpeg-quality", "101"], "--jpeg-quality"),
        ([*CAM, "--fps", "nan"], "--fps"),
        ([*CAM, "--duration", "inf"], "--duration"),
        ([*CAM, "--seed", "-1"], "--seed"),
        (["node", "camera", "--lcm", "memq://", "--scenario", SCENARIO], "[camera]"),
        (["node", "camera", "--lcm", "memq://", "--scenario", "no-such.toml"], "--scenario"),
    ],
)
def test_node_option_out_of_range_is_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    (tmp_path / "file").write_text("a file where a folder should be")
    assert_one_line(fovmpc(*(a.replace("{tmp}", str(tmp_path)) for a in args)), needle)
