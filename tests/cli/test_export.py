"""``fovmpc export``: the command line around :func:`fovmpc.viz.export.export_mcap`."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("lcm")
pytest.importorskip("mcap")
pytest.importorskip("foxglove")

from mcap.reader import make_reader  # noqa: E402

from fovmpc.cli import main  # noqa: E402
from tests.viz.conftest import HIL_STEPS, write_hil_log  # noqa: E402


def test_export_a_corrupted_hil_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_hil_log(tmp_path / "hil.lcmlog", corrupt=True)
    out = tmp_path / "hil.mcap"
    assert main(["export", str(log), "--mcap", str(out)]) == 0
    with open(out, "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    lines = capsys.readouterr().out.strip().splitlines()
    # config + per step: truth, command, telemetry (+ a fix outside the 20-step dropout); view + scene per step
    source = 1 + 3 * HIL_STEPS + (HIL_STEPS - 20)
    assert stats.message_count == source + 2 * HIL_STEPS
    assert lines[0] == f"fovmpc export: wrote {out} (hil log, {source} messages of the source)"
    assert lines[2] == "  skipped 4 events that do not decode: FOVMPC_TELEMETRY 2, FOVMPC_TRUTH 1, SOMETHING_ELSE 1"


def test_export_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.txt").write_text("hello")
    assert main(["export", str(tmp_path / "x.txt"), "--mcap", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fovmpc export: error: ") and "neither a run log" in err[0]
