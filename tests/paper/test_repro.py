"""The reproduction against the baseline taken before the layout change (issue 10).

``fixtures/repro30_summary.json`` is ``summary.json`` of ``fovmpc repro --no-rotorpy --runs 30`` run with the
code before the move. The single runs (Figs. 3–5) and the Monte Carlo of Fig. 2 (30 runs per arm) are rerun
here and must give the same numbers to the last digit written (the solver's wall-clock block aside). The
disturbance sweep is left to the by-hand comparison (it is 300 more runs).

One deliberate change since (issue 11): ``BarrierMPC.control`` clips its input into the input box, and only
the paper's line search without restart ever produced one outside (its iterate leaves the barrier's
domain). That arm's numbers were updated: failed solves 911 → 898, steps outside 834 → 848, runs with
steps outside 4 → 3; its runs ending in a chain (3) and every other arm are unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from fovmpc.runs.engine import Engine, EngineConfig
from fovmpc.runs.loop import run_scenario
from fovmpc.runs.montecarlo import run_montecarlo
from fovmpc.paper.compare import push_metrics
from fovmpc.paper.repro import SINGLE_RUNS, _arm_table
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario

BASELINE: dict[str, Any] = json.loads((Path(__file__).parent / "fixtures" / "repro30_summary.json").read_text())


@pytest.mark.parametrize("key, name", [pytest.param(k, n, marks=pytest.mark.slow) if k == "noisy" else (k, n)
                                       for k, n in SINGLE_RUNS])
def test_single_runs_match_the_baseline(key: str, name: str) -> None:
    sc = load_scenario(SCENARIO_DIR / name)
    log = run_scenario(sc)
    row = log.summary()
    row.pop("solver")
    row.update(push_metrics(log, sc))
    assert row == BASELINE[key]


@pytest.mark.slow
def test_montecarlo_matches_the_baseline() -> None:
    mc = load_scenario(SCENARIO_DIR / "fig2_montecarlo.toml")
    runs = BASELINE["montecarlo"]["runs"]
    with Engine(EngineConfig(in_process=True)) as eng:
        table = _arm_table(run_montecarlo(mc, runs, eng))
    for arm, row in table.items():
        base = BASELINE["montecarlo"][arm]
        assert {k: row[k] for k in base} == base, arm
