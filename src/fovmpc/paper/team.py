"""The team section of the reproduction (issue 30; beyond the paper): several quadrotors in one view.

``swarm_three`` and ``swarm_swap`` flown on the linear plant (a few seconds of CPU each; their RotorPy numbers
come from ``fovmpc run``, docs/teams.md), each vehicle's log in ``logs/``, the figures ``team_<key>.png``
(:func:`fovmpc.plots.team_paths` for each) and the ``team`` block of ``summary.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..runs.scenario import TeamScenario, load_scenario
from ..runs.team import run_team

__all__ = ["TEAM_RUNS", "report_lines", "team_section"]

#: (key, scenario file) of the team runs.
TEAM_RUNS = (("swarm_three", "swarm_three.toml"), ("swarm_swap", "swarm_swap.toml"))
#: The team keys kept in ``summary.json`` (each vehicle's own summary stays in ``logs/``' records).
_KEYS = ("plant", "steps", "vehicles_count", "d_min_m", "min_separation_m", "separation_violation_steps",
         "violation_steps", "fallbacks", "deadlocks", "settle_from_s", "max_settle_error_m")


def team_section(out: Path, folder: Path, seed: int | None, plots: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Fly the team runs on the linear plant; write their logs (``out/logs/<key>_<vehicle>.npz``) and
    ``team_<key>.png``.

    Parameters
    ----------
    out : Path
        The reproduction's folder.
    folder : Path
        Scenario files.
    seed : int, optional
        The team's seed (default: each file's).
    plots : module
        :mod:`fovmpc.plots`.

    Returns
    -------
    block : dict
        ``summary.json``'s ``team``: per run the team keys and each vehicle's settle error (deterministic for
        the seed; the section's time is the ``team`` phase of ``timings_s``).
    scenarios : dict
        key → the vehicles' first scenario (for the report's list of runs).
    """
    block: dict[str, Any] = {"plant": "linear", "runs": {}}
    scen: dict[str, Any] = {}
    for key, name in TEAM_RUNS:
        over: dict[str, Any] = {"plant": "linear"}
        if seed is not None:
            over["seed"] = seed
        team = load_scenario(folder / name, over)
        if not isinstance(team, TeamScenario):
            raise ValueError(f"{folder / name}: not a team scenario (no [[vehicles]])")
        log = run_team(team)
        for vname, lg in zip(log.names, log.logs):
            lg.save(out / "logs" / f"{key}_{vname}.npz")
        s = log.summary()
        row = {k: s[k] for k in _KEYS}
        row["settle_error_m"] = {v["name"]: v["settle_error_m"] for v in s["vehicles"]}
        block["runs"][key] = row
        events = sorted({t for lg in log.logs for t in lg.events})
        plots.team_paths(log.time, log.camera_positions(), log.references, log.names, log.d_min,
                         team.base.mpc.fov, out / f"team_{key}.png",
                         f"{key}: {len(log.names)} vehicles in one view (linear plant)", closest=log.min_distance(),
                         events=events)
        scen[key] = team.vehicle_scenario(0)
    return block, scen


def report_lines(block: dict[str, Any]) -> list[str]:
    """The ``report.md`` section of the ``team`` block of ``summary.json``."""
    L = ["## Several quadrotors in one view (beyond the paper)\n",
         f"Team runs on the {block['plant']} plant (docs/teams.md; RotorPy: `fovmpc run scenarios/<name>.toml`); "
         "figures `team_<name>.png`.\n",
         "| run | vehicles | smallest separation, m (d_min) | steps closer | steps outside | fallbacks | deadlocks | "
         "largest error from, m |",
         "|---|---|---|---|---|---|---|---|"]
    for key, r in block["runs"].items():
        L.append(f"| {key} | {r['vehicles_count']} | {r['min_separation_m']} ({r['d_min_m']}) | "
                 f"{r['separation_violation_steps']} | {r['violation_steps']} | {r['fallbacks']} | {r['deadlocks']} | "
                 f"{r['max_settle_error_m']} from {r['settle_from_s']:g} s |")
    L.append("")
    return L
