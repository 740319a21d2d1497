"""``fovmpc simulate`` end to end, through the installed entry point."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest


def _fovmpc(*args: str, cwd=None) -> subprocess.CompletedProcess:
    exe = shutil.which("fovmpc")
    cmd = [exe, *args] if exe else [sys.executable, "-c", "import sys; from fovmpc.cli import main; sys.exit(main())", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300)


def test_simulate_writes_figures_and_summary(tmp_path):
    out = tmp_path / "sim"
    proc = _fovmpc("simulate", "--out", str(out), "--duration", "20", "--seed", "4")
    assert proc.returncode == 0, proc.stderr
    assert "steps outside the field of view: 0" in proc.stdout
    for name in ("path.png", "barrier.png", "run.npz", "summary.json"):
        assert (out / name).stat().st_size > 0
    assert (out / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 200 and summary["violation_steps"] == 0
    run = np.load(out / "run.npz")
    assert run["input"].shape == (200, 3) and run["mpc_state"].shape == (200, 9)


@pytest.mark.parametrize(
    "args, needle",
    [
        (("simulate", "--duration", "-5"), "--duration must be positive"),
        (("simulate", "--line-search", "magic"), "invalid choice"),
        (("simulate", "--seed", "x"), "invalid int value"),
        (("frobnicate",), "invalid choice"),
    ],
)
def test_bad_options_give_one_line_not_a_traceback(args, needle):
    proc = _fovmpc(*args)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


def test_version_and_help():
    proc = _fovmpc("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("fovmpc ")
    proc = _fovmpc("--help")
    assert proc.returncode == 0
    for cmd in ("simulate", "run", "repro", "bench", "node", "hil", "replay"):
        assert cmd in proc.stdout
