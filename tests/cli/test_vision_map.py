"""``fovmpc vision-map``: a small map through the command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("cv2")

from fovmpc.cli import main  # noqa: E402


def test_vision_map_small(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "map"
    rc = main(["vision-map", "lab", "--tag-size", "0.15", "--heights", "2,3,9", "--grid", "2", "--frames", "2",
               "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    data = json.loads((out / "vision_map.json").read_text())
    assert data["heights_m"] == [2.0, 3.0, 9.0]
    assert len(data["rate"]) == 3 and len(data["rate"][0]) == 2
    # a 0.15 m tag at 9 m is 12 px across on the lab camera: not held there, held at 2-3 m
    assert data["height_rate"][0] == 1.0 and data["height_rate"][2] < 0.99
    assert data["z_max_m"] == 3.0
    for name in ("vision_map.png", "vision_frame.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("args", "needle"), [
    (["lab", "--tag-size", "0"], "--tag-size"),
    (["lab", "--tag-size", "0.1", "--heights", "3,2"], "increasing"),
    (["nosuch.yaml", "--tag-size", "0.1"], "no such file"),
])
def test_vision_map_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    assert main(["vision-map", *args, "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
