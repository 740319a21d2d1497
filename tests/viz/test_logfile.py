"""A log file of either kind: which kind it is, its view, and the errors of neither."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fovmpc.viz.logfile import load_view, log_kind


def test_log_kind_reads_the_first_bytes(tmp_path: Path, run_log: Path, hil_log: Path) -> None:
    assert log_kind(run_log) == "run" and log_kind(hil_log) == "hil"
    (tmp_path / "run.lcm").write_bytes(run_log.read_bytes())  # the name does not matter, the bytes do
    assert log_kind(tmp_path / "run.lcm") == "run"


def test_load_view_of_a_hil_log_names_the_file(hil_log: Path) -> None:
    v = load_view(hil_log)
    assert v.source == hil_log.name and v.samples > 0


def test_load_view_errors(tmp_path: Path, run_log: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such log"):
        load_view(tmp_path / "none.npz")
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(ValueError, match="neither a run log"):
        load_view(tmp_path / "x.txt")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="run log"):
        load_view(tmp_path / "other.npz")
