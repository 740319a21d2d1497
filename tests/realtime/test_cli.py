"""The middleware's commands fail in one line on user errors."""

from __future__ import annotations

import subprocess
import sys

import pytest


def _fovmpc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fovmpc", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["node", "controller", "--lcm", "udpm://239.255.76.67:7667"], "multicast"),
        (["node", "controller", "--lcm", "tcpq://192.168.1.2:7700"], "127.0.0.1"),
        (["node", "sim", "--lcm", "memq://", "--scenario", "no-such-file.toml"], "no-such-file.toml"),
        (["replay", "no-such-log.lcmlog", "--out", "."], "no-such-log.lcmlog"),
        (["hil", "--duration", "0", "--out", "o", "--port", "70000"], "port"),
    ],
)
def test_one_line_errors(args: list[str], needle: str) -> None:
    proc = _fovmpc(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_no_service_is_one_line() -> None:
    pytest.importorskip("lcm")
    proc = _fovmpc("node", "controller", "--lcm", "tcpq://127.0.0.1:1")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open LCM" in lines[0], proc.stderr


def test_python_m_fovmpc_lists_the_middleware_commands() -> None:
    proc = _fovmpc("--help")
    assert proc.returncode == 0
    for name in ("node", "hil", "replay"):
        assert name in proc.stdout
