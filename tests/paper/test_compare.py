"""fovmpc.paper.compare on short runs: the recentred barrier removes the hover offset the paper's barrier
leaves, and the SE3 baseline flies the same scenario through the same pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.paper.compare import away_from_pushes, compare_barriers, compare_laws
from fovmpc.runs.loop import run_scenario
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def test_recentred_barrier_removes_the_hover_offset() -> None:
    sc = load_scenario(SCENARIO_DIR / "fig3_simulation.toml", {"duration": 60.0})
    out = compare_barriers(sc)
    paper, rec = out["paper"], out["recentred"]
    assert paper["mean_offset_m"][2] > 0.1  # the paper's barrier: the hover sits above the reference
    assert abs(rec["mean_offset_m"][2]) < 0.05
    assert rec["integral_max_abs"][2] < 0.5 * paper["integral_max_abs"][2]
    assert rec["position_rms_m"] < paper["position_rms_m"]
    assert paper["violation_steps"] == rec["violation_steps"] == 0


def test_push_windows_are_left_out() -> None:
    sc = load_scenario(SCENARIO_DIR / "fig4_push.toml", {"duration": 50.0})
    log = run_scenario(sc)
    keep = away_from_pushes(log, sc, settle_s=2.0)
    t = log.time
    np.testing.assert_array_equal(keep, ~((t >= 45.0) & (t < 50.0)))


def test_se3_flies_the_same_scenario() -> None:
    pytest.importorskip("rotorpy")
    sc = load_scenario(SCENARIO_DIR / "rotorpy_push_zmin.toml", {"plant": "linear", "duration": 14.0})
    out = compare_laws(sc)
    assert out["mpc"]["violation_steps"] == 0
    assert out["se3"]["position_rms_m"] > 0.0 and out["rms_ratio"] == pytest.approx(
        out["mpc"]["position_rms_m"] / out["se3"]["position_rms_m"], abs=1e-3
    )
