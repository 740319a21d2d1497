"""``fovmpc animate``: the command line around :func:`fovmpc.viz.animate.render`."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

pytest.importorskip("lcm")

from fovmpc.cli import main  # noqa: E402
from tests.viz.conftest import write_hil_log  # noqa: E402


def test_animate_a_hil_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_hil_log(tmp_path / "hil.lcmlog", corrupt=True)
    out = tmp_path / "a.gif"
    assert main(["animate", str(log), "--out", str(out), "--fps", "20", "--speed", "2", "--start", "0.5",
                 "--no-progress"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 5  # 0.5 s of run time at 20 fps, twice real time
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"fovmpc animate: wrote {out} (5 frames")
    assert line.endswith("4 undecodable events of the log skipped")


def test_animate_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_hil_log(tmp_path / "hil.lcmlog")
    assert main(["animate", str(log), "--out", str(tmp_path / "a.png"), "--no-progress"]) == 2
    assert main(["animate", str(log), "--out", str(tmp_path / "a.gif"), "--fps", "-1", "--no-progress"]) == 2
    assert main(["animate", str(tmp_path / "none.npz"), "--out", str(tmp_path / "a.gif")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert err[0].startswith("fovmpc animate: error: ") and "must be a .gif or an .mp4" in err[0]
    assert "AnimationConfig.fps must be positive, got -1.0" in err[1]
    assert "no such log" in err[2]


def test_run_with_animate_writes_the_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "short.toml"
    sc.write_text('name = "short"\nplant = "model"\nduration = 1.0\nseed = 2\n')
    out = tmp_path / "out"
    assert main(["run", str(sc), "--out", str(out), "--animate"]) == 0
    with Image.open(out / "run.gif") as im:
        assert im.n_frames == 10  # 1 s at 10 fps
    assert f"wrote {out / 'run.gif'} (10 frames" in capsys.readouterr().out
