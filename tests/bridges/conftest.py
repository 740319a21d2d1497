"""Fixtures of the bridge tests: a free UDP port on 127.0.0.1, a small linear scenario, and the MAVLink test
vehicle as a subprocess (stopped by its PID)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: The camera's position in the vehicle's local NED frame, the same for the vehicle and for fly in every test
#: (not the NED origin: the frame conversions are exercised).
ORIGIN = "3.0,-2.0,0.5"

SCENARIO = """
name = "bridge_hover"
description = "the bridge tests' flight: a hover near the reference on the linear plant, small sensor noise"
plant = "linear"
duration = 4.0
seed = 5

[controller]
rate_hz = 50.0               # 50 Hz in CI: a loaded machine keeps its setpoint rate; the loop is the same at 100 Hz

[initial]
position = [0.4, -0.3, 17.3]

[noise]
position_std = 0.01
position_rate_hz = 100.0
accel_std = 0.05
gyro_std = 0.002
"""


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    p = tmp_path / "bridge_hover.toml"
    p.write_text(SCENARIO)
    return p


class Vehicle:
    """``fovmpc node sim --mavlink`` in a subprocess."""

    def __init__(self, tmp: Path, scenario: Path, autopilot: str, *extra: str) -> None:
        self.port = free_port()
        self.url = f"udpin:127.0.0.1:{self.port}"
        self.stats_path = tmp / f"vehicle-{self.port}.json"
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "fovmpc", "node", "sim", "--mavlink", self.url, "--scenario", str(scenario),
             "--autopilot", autopilot, "--stats", str(self.stats_path), "--duration", "300", "--origin-ned", ORIGIN,
             *extra],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    @property
    def link(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def stop(self) -> dict[str, Any]:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.communicate()
            raise
        assert self.proc.returncode == 0, err.decode()
        end = time.monotonic() + 10
        while not self.stats_path.exists() and time.monotonic() < end:
            time.sleep(0.05)
        return json.loads(self.stats_path.read_text())


@pytest.fixture
def vehicle(tmp_path: Path, scenario_file: Path) -> Iterator[Any]:
    made: list[Vehicle] = []

    def make(autopilot: str = "px4", *extra: str) -> Vehicle:
        v = Vehicle(tmp_path, scenario_file, autopilot, *extra)
        made.append(v)
        return v

    yield make
    for v in made:
        if v.proc.poll() is None:
            os.kill(v.proc.pid, signal.SIGKILL)
            v.proc.wait()
