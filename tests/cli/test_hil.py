"""``fovmpc hil``: every option value out of range is one line naming the option, exit status 2, before anything
starts (run as the user runs it: a subprocess)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fovmpc.runs.scenario import SCENARIO_DIR
from tests.cli.test_node import assert_one_line, fovmpc

HIL = ["hil", "--clock", "lockstep", "--scenario", str(SCENARIO_DIR / "hil_linear.toml"), "--duration", "3"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--duration", "-1"], "--duration"),
        (["--duration", "1e300"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--duration", "0.001"], "--duration"),
        (["--seed", "-1"], "--seed"),
        (["--seed", "99999999999999999999999"], "--seed"),
        (["--lockstep-timeout", "0"], "--lockstep-timeout"),
        (["--lockstep-timeout", "inf"], "--lockstep-timeout"),
        (["--scenario", "no-such.toml"], "--scenario"),
        (["--config", "no-such.toml"], "--config"),
        (["--port", "0"], "--port"),
        (["--port", "70000"], "--port"),
        (["--foxglove", "127.0.0.1"], "--foxglove"),  # not HOST:PORT
        (["--foxglove", "127.0.0.1:99999"], "--foxglove"),
        (["--foxglove", "::1"], "--foxglove"),
        (["--foxglove", "192.0.2.1:8765"], "--foxglove"),  # not loopback, not this host's (TEST-NET-1): no bind
        (["--foxglove", "no-such-host.invalid:8765"], "--foxglove"),
        (["--listen", "192.0.2.1"], "--listen"),
        (["--listen", "no-such-host.invalid"], "--listen"),
        (["--fault", "bogus@1"], "--fault"),
        (["--key-file", "no-such.key"], "--key-file"),
        (["--camera-node"], "--camera-node"),  # the scenario has no [camera] table
        (["--camera-jpeg"], "--camera-jpeg"),
    ],
)
def test_hil_option_out_of_range_is_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = fovmpc(*HIL, "--out", str(tmp_path / "out"), *args)
    assert_one_line(proc, needle)
    assert not (tmp_path / "out" / "hil.lcmlog").exists()  # refused before the run started
