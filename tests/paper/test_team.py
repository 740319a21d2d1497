"""The reproduction's team section (``fovmpc.paper.team``): both team runs on the linear plant, their logs,
figures, the ``team`` block and its report lines."""

from __future__ import annotations

from pathlib import Path

from fovmpc import plots
from fovmpc.paper.team import TEAM_RUNS, report_lines, team_section
from fovmpc.runs.log import RunLog
from fovmpc.runs.scenario import SCENARIO_DIR


def test_team_section_flies_both_runs_and_meets_the_targets(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    block, scen = team_section(tmp_path, SCENARIO_DIR, None, plots)
    assert block["plant"] == "linear" and set(block["runs"]) == {k for k, _ in TEAM_RUNS} == set(scen)
    for key, r in block["runs"].items():
        assert r["separation_violation_steps"] == 0 and r["violation_steps"] == 0 and r["deadlocks"] == 0, key
        assert r["min_separation_m"] >= r["d_min_m"] and r["max_settle_error_m"] < 0.3, key
        assert (tmp_path / f"team_{key}.png").stat().st_size > 1000
        for name in r["settle_error_m"]:
            assert RunLog.load(tmp_path / "logs" / f"{key}_{name}.npz").info.plant == "linear"
    lines = report_lines(block)
    assert lines[0].startswith("## Several quadrotors") and sum(line.startswith("| swarm_") for line in lines) == 2
