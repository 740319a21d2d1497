"""The camera in the reproduction: Fig. 8 and Fig. 5 with the camera side by side in summary.json and report.md,
each claim with a verdict (the check CI runs)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import pytest

pytest.importorskip("cv2")
pytest.importorskip("matplotlib")

from fovmpc import plots  # noqa: E402
from fovmpc.paper import vision as pv  # noqa: E402
from fovmpc.paper.report import write_report  # noqa: E402
from fovmpc.runs.loop import timed_run  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _short(sc, duration: float):  # noqa: ANN001, ANN202
    return dataclasses.replace(sc.with_world(pushes=tuple(p for p in sc.pushes if p.time < duration - 1.0)),
                               duration=duration)


@pytest.fixture(scope="module")
def section(tmp_path_factory):  # noqa: ANN001, ANN201
    out = tmp_path_factory.mktemp("vision")
    key, vsc = pv.vision_job(SCENARIO_DIR, None)
    assert key == "vision:fig5" and vsc.world.camera is not None
    vsc = _short(vsc, 3.0)
    emu = _short(load_scenario(SCENARIO_DIR / "fig5_noisy.toml"), 3.0)
    _, e_log, e_cpu = timed_run(("noisy", emu))
    _, c_log, c_cpu = timed_run((key, vsc))
    block = pv.vision_section(out, plots, (e_log, e_cpu), (c_log, c_cpu), vsc, seed=1)
    return out, block


def test_figures_and_the_summary_block(section) -> None:  # noqa: ANN001
    out, v = section
    for name in ("fig8_detection_map.png", "fig5_vision.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    json.dumps(v)  # plain JSON types
    cam = v["fig5"]["camera"]
    assert cam["violation_steps"] == 0 and cam["steps"] == 300
    assert cam["vision_frames"] == 90 and cam["detection_rate"] >= 0.99
    assert cam["vision_latency_s"] == pytest.approx(0.03)
    assert v["fig5"]["emulated"]["steps"] == 300 and "detection_rate" not in v["fig5"]["emulated"]
    mp = v["map"]
    assert mp["heights_m"] == list(pv.MAP_HEIGHTS)
    assert mp["z_max_m"] is not None and mp["z_max_m"] >= 19.0  # the paper camera holds the paper's band
    assert v["cpu_s"]["map_frames"] == len(pv.MAP_HEIGHTS) * pv.MAP_GRID**2 * pv.MAP_FRAMES
    assert v["cpu_s"]["camera_run"] > 0 and v["cpu_s"]["map"] > 0


def test_report_claims_have_verdicts(section, tmp_path) -> None:  # noqa: ANN001
    _, v = section
    single = {"steps": 600, "violation_steps": 0, "failed_solves": 0, "max_barrier": -60.0, "min_margin_m": 1.0,
              "position_rms_error_m": 0.04}
    arm = {"failed_runs": 3, "failed_solves": 30, "violation_steps": 10, "runs_with_violations": 3,
           "runs_with_failures": 3, "fallbacks": 0, "violation_steps_per_run": {"mean": 1.0, "lo": 0.5, "hi": 1.5}}
    s = {"montecarlo": {"runs": 30, "chain_steps": 10, "disturbance_uniform_accel": 3.0, "shown_run": 0,
                        "paper_no_restart": arm, "paper_restart": {**arm, "failed_runs": 0}, "feasible_restart": arm},
         "simulation": single, "push": {**single, "z_rise_m": 0.05, "max_barrier_time_s": 48.0}, "noisy": single,
         "solver": {"median_us": 30.0, "p99_us": 60.0}, "vision": v,
         "rotorpy_push": single, "rotorpy_noisy": single, "rotorpy_gusts": single}
    text = write_report(tmp_path / "report.md", s, {}).read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| 11 |") or ln.startswith("| 12 |")]
    assert len(rows) == 2 and "camera in the loop" in rows[0] and rows[0].endswith("**reproduces** |")
    assert "held up to" in rows[1] and rows[1].endswith("**reproduces** |")
    assert "## The camera in the loop (Fig. 5 and Fig. 8)" in text and "What the camera costs" in text
    spec = importlib.util.spec_from_file_location("ci_quickstart", ROOT / ".ci" / "quickstart.py")
    assert spec is not None and spec.loader is not None
    qs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(qs)
    assert qs.check_claims(text) == []
    assert "fig8_detection_map.png" in qs.FIGURES and "vision" in qs.SUMMARY_KEYS


def test_a_camera_run_that_leaves_the_view_does_not_reproduce(section) -> None:  # noqa: ANN001
    _, v = section
    bad = json.loads(json.dumps(v))
    bad["fig5"]["camera"]["violation_steps"] = 4
    bad["map"]["z_max_m"] = 16.0
    rows = pv.claim_rows(bad, 11, lambda ok: "**reproduces**" if ok else "**does not reproduce**")
    assert all(r.endswith("**does not reproduce** |") for r in rows)
