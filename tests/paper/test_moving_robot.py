"""The moving robot's part of the reproduction: robot runs, Fig. 6, the envelope of Fig. 7 and the report."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc import plots
from fovmpc.paper import moving_robot as mr
from fovmpc.runs.log import RunLog
from fovmpc.runs.scenario import SCENARIO_DIR
from fovmpc.runs.sweep import read_rows


@pytest.fixture(scope="module")
def section(tmp_path_factory, engine2):
    out = tmp_path_factory.mktemp("robot")
    (out / "logs").mkdir()
    mp = pytest.MonkeyPatch()
    # a small envelope: a slow and a fast robot, sharp turns, the paper's controller against the plan
    mp.setattr(mr, "ENVELOPE_GRID", {"robot.path_params.speed": [2.0, 8.0], "robot.path_params.turn_rate": [3.0],
                                     "controller.prediction.predictor": ["static", "plan"]})
    mp.setattr(mr, "ENVELOPE_SET", {"duration": 4.0})
    ticks = []
    try:
        block, scen = mr.moving_robot_section(engine2, out, SCENARIO_DIR, None, False, plots, duration=2.0,
                                              envelope_runs=2, tick=ticks.append)
    finally:
        mp.undo()
    return out, block, scen, ticks


def test_robot_runs_logs_and_fig6(section):
    out, block, scen, ticks = section
    keys = {f"{n}:plan" for n in mr.ROBOT_SCENARIOS} | {f"{mr.FIG6_SCENARIO}:{p}" for p in ("static", "odometry")}
    assert set(scen) == keys
    for key in keys:
        name, pred = key.split(":")
        row = block["runs"][name][pred]
        log = RunLog.load(out / "logs" / f"{name}_{pred}.npz")
        s = log.summary()
        # the summary block is the saved log's own summary, on the plant asked for
        assert row["violation_steps"] == s["violation_steps"] and row["tracking_rms_m"] == s["tracking_rms_m"]
        assert row["plant"] == "linear" and row["steps"] == 200
        assert log.camera_heading is not None and np.all(np.isfinite(log.camera_heading))
    assert (out / "fig6_moving_robot.png").stat().st_size > 10_000
    assert sum(ticks) == len(keys) + 4 * 2  # every robot run and every envelope run reported progress


def test_envelope_cells_match_the_rows(section):
    out, block, _scen, _ticks = section
    env = block["envelope"]
    cells = {(c["speed"], c["predictor"]): c for c in env["cells"]}
    assert set(cells) == {(2.0, "static"), (2.0, "plan"), (8.0, "static"), (8.0, "plan")}
    rows = read_rows(out / "envelope").to_pylist()
    assert len(rows) == 4 * 2
    by_cell: dict[int, list[dict]] = {}
    for r in rows:
        by_cell.setdefault(r["cell"], []).append(r)
    for c in env["cells"]:
        k = [i for i, cc in enumerate(env["cells"]) if cc is c][0]
        runs = by_cell[k]
        frac = np.mean([r["violation_steps"] / r["steps"] for r in runs])
        assert c["outside_fraction"] == pytest.approx(frac, abs=1e-12)
        assert c["min_margin_m"] == pytest.approx(np.mean([r["min_margin_m"] for r in runs]), abs=1e-12)
    # the measured edge of the envelope (docs/moving_robot.md): at 8 m/s with 3 rad/s turns the paper's
    # controller, unaware of the motion, leaves the view; with the robot's plan over the horizon it stays
    assert cells[(8.0, "static")]["outside_fraction"] > 0.0
    assert cells[(8.0, "plan")]["outside_fraction"] < cells[(8.0, "static")]["outside_fraction"]
    assert cells[(2.0, "plan")]["outside_fraction"] == 0.0
    assert (out / "fig7_envelope.png").stat().st_size > 10_000


def test_report_lines(section):
    _out, block, _scen, _ticks = section
    text = "\n".join(mr.report_lines(block))
    for name in mr.ROBOT_SCENARIOS:
        assert f"| {name} | plan | linear |" in text
    assert text.count("\n| 2 | 3 |") == 1 and text.count("\n| 8 | 3 |") == 1
    holds = sum(c["outside_rate"] == 0.0 for c in block["envelope"]["cells"] if c["predictor"] == "plan")
    assert f"plan {holds} of 2" in text
