"""Atomic outputs and checked input paths (fovmpc.io)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fovmpc.io import (
    atomic_savez,
    atomic_write_bytes,
    atomic_write_json,
    check_input_file,
    check_output_dir,
    mark_incomplete,
)


def test_atomic_write_replaces_and_clears_the_marker(tmp_path: Path) -> None:
    target = tmp_path / "summary.json"
    target.write_text("old")
    marker = mark_incomplete(target)
    assert marker.exists()
    atomic_write_json(target, {"a": 1})
    assert target.read_text() == '{\n  "a": 1\n}\n'
    assert not marker.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]  # no temporary file left


def test_a_failed_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "run.npz"
    atomic_savez(target, x=np.arange(3))

    def boom(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(ValueError, match="No space left"):
        atomic_savez(target, x=np.arange(1000))
    monkeypatch.undo()
    with np.load(target) as z:
        np.testing.assert_array_equal(z["x"], np.arange(3))
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]


@pytest.mark.parametrize("delay_ms", [0, 5, 20, 60])
def test_a_kill_at_any_point_of_the_save_leaves_a_complete_file(tmp_path: Path, delay_ms: int) -> None:
    """SIGKILL a process that keeps saving a large NPZ: whatever is there afterwards loads completely."""
    target = tmp_path / "run.npz"
    code = textwrap.dedent(f"""
        import sys
        import numpy as np
        from fovmpc.io import atomic_savez
        big = np.random.default_rng(1).standard_normal((400, 1000))
        atomic_savez({str(target)!r}, x=big[:1])
        print("ready", flush=True)
        while True:
            atomic_savez({str(target)!r}, compressed=True, x=big)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        import time

        time.sleep(0.05 + delay_ms / 1000)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    with np.load(target) as z:
        assert z["x"].shape in ((1, 1000), (400, 1000))


def test_input_paths_fifos_and_directories_are_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="FIFO"):
        check_input_file(fifo, "FILE")
    with pytest.raises(ValueError, match="is a directory"):
        check_input_file(tmp_path, "FILE")
    with pytest.raises(ValueError, match="no such file"):
        check_input_file(tmp_path / "missing", "FILE")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 100)
    with pytest.raises(ValueError, match="limit of 10"):
        check_input_file(big, "FILE", max_bytes=10)
    assert check_input_file(big, "FILE") == big


def test_output_directories(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="--out: .* is under a file"):
        check_output_dir(f / "sub")
    with pytest.raises(ValueError, match="--out: .* not a directory"):
        check_output_dir(f)
    with pytest.raises(ValueError, match="is a directory"):
        atomic_write_bytes(tmp_path, b"")
    assert check_output_dir(tmp_path / "a" / "b").is_dir()
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(ValueError, match="not writable"):
            check_output_dir(ro)
