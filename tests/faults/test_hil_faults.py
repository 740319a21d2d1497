"""The fault matrix on the real processes: ``fovmpc hil --fault …`` with the loopback broker and signing.

One short run carries every fault in turn (garbage on every channel, spoofed/forged/replayed commands, NaN
fixes, a fix flood, a fix loss, then a simulator kill). It checks what must hold whatever the machine's load:
every node survives every message, nothing spoofed is ever applied, every refusal is counted, the log
replays, and no process of the run listens outside 127.0.0.1 (``ss -ltnp`` while it runs).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("lcm")
pytest.importorskip("rotorpy")

from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.logs import read_log  # noqa: E402
from fovmpc.realtime.replay import replay  # noqa: E402
from tests.realtime._pace import linear_scenario  # noqa: E402

SPEC = "garbage@2:1,spoof-cmd@3:1,nan-fix@4:0.5,flood-fix@5:0.5,drop-fix@6:1,kill-sim@9"
DURATION = 10.0


def _descendants(root: int) -> set[int]:
    parent: dict[int, int] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                stat = Path(f"/proc/{name}/stat").read_text()
            except OSError:
                continue
            parent[int(name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = {root}, [root]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent.items() if pp == p and c not in out]
        out.update(kids)
        frontier.extend(kids)
    return out


def _listeners_of(pids: set[int]) -> set[str]:
    text = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    found = set()
    for line in text.splitlines():
        owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
        if owners & pids:
            found.add(line.split()[3])
    return found


@pytest.fixture(scope="module")
def faulted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("hil_faults")
    # the linear plant keeps pace on a loaded machine: the simulator steps, so every check below runs everywhere
    scenario = linear_scenario(out, pushes=False)
    proc = subprocess.Popen([sys.executable, "-m", "fovmpc", "hil", "--duration", str(DURATION), "--out",
                             str(out / "o"), "--scenario", str(scenario), "--fault", SPEC],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    listeners: set[str] = set()
    try:
        while proc.poll() is None:
            listeners |= _listeners_of(_descendants(proc.pid))
            time.sleep(0.5)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr + stdout
    out = out / "o"
    return {"out": out, "summary": json.loads((out / "summary.json").read_text()), "listeners": listeners,
            "stdout": stdout}


@pytest.mark.slow
def test_nothing_listens_outside_loopback(faulted: dict[str, Any]) -> None:
    assert faulted["listeners"], "the broker was never seen listening"
    assert all(addr.startswith("127.0.0.1:") for addr in faulted["listeners"]), faulted["listeners"]


@pytest.mark.slow
def test_every_node_survives_and_every_refusal_is_counted(faulted: dict[str, Any]) -> None:
    s = faulted["summary"]["realtime"]  # the real-time numbers of a hil summary
    faults = faulted["summary"]["faults"]
    assert s["signing"] is True and s["controller_exit_status"] == 0
    ctl = s["rejected"]["controller"]
    assert ctl["rejected_fix"] > 0 and ctl["rejected_imu"] > 0  # garbage, NaN fixes, flood replays
    assert s["rejected"]["sim_commands"] > 0  # spoofed, forged, replayed, garbage
    windows = {w["fault"]: w for w in faults["windows"]}
    assert set(windows) == set(SPEC.split(","))
    assert windows["nan-fix@4:0.5"]["refused"]["rejected_fix"] > 0
    assert windows["spoof-cmd@3:1"]["refused"]["sim_commands"] > 0
    assert faults["injected"]["spoof-cmd@3:1"] > 0 and faults["injected"]["flood-fix@5:0.5"] > 100
    # the controller kept ticking through everything: a command for every tick until the end
    assert s["ticks"] >= 0.5 * DURATION * 100 and s["commands"] == s["ticks"]


@pytest.mark.slow
def test_no_spoofed_command_was_ever_applied(faulted: dict[str, Any]) -> None:
    rec = read_log(faulted["out"] / "hil.lcmlog")
    (session,) = rec.sessions()
    genuine = {c.utime for c in rec.commands if c.session == session and c.sender != 0}
    applied = {t.command_utime for t in rec.truth if t.command_utime}
    assert applied and applied <= genuine
    assert rec.undecodable  # the garbage is in the log, skipped by the reader


@pytest.mark.slow
def test_the_faulted_log_replays_exactly(faulted: dict[str, Any]) -> None:
    rec = read_log(faulted["out"] / "hil.lcmlog")
    r = replay(rec)
    assert r.compared > 0 and r.max_abs_diff_command == 0.0, r
    assert msgs.CHANNEL_POSITION in rec.undecodable
