"""The moving ground robot in the reproduction (issue 13; docs/design.md §6): its runs, Fig. 6, the capability
envelope of Fig. 7, and their lines in ``summary.json`` / ``report.md``.

What :func:`moving_robot_section` runs, on the engine:

* the robot scenarios (:data:`ROBOT_SCENARIOS`: a figure-eight at 1 m/s, stop-and-go at 2 m/s braking at
  2 m/s², sharp 90° turns at 2 rad/s) on their own plant (RotorPy's Hummingbird; the linear plant when RotorPy
  is not installed or not wanted), each with the ``plan`` predictor, and :data:`FIG6_SCENARIO` with all three
  predictors on one seed (Fig. 6: top view and margin over time);
* the envelope: :data:`ENVELOPE_GRID` (robot speed × turn rate × predictor) on ``robot_envelope.toml``'s linear
  plant, :data:`ENVELOPE_RUNS` runs per cell through the sweep machinery (:mod:`fovmpc.runs.sweep`; rows in
  ``OUT/envelope/``) — a reduced version of ``sweeps/envelope.toml`` (50 runs per cell, a finer grid).
"""

from __future__ import annotations

import shutil
from contextlib import nullcontext
from pathlib import Path
from typing import Any

from ..estimation.robot_prediction import PREDICTORS
from ..runs.engine import Engine, PhaseClock
from ..runs.log import RunLog
from ..runs.loop import timed_run
from ..runs.scenario import Scenario, load_scenario
from ..runs.sweep import run_sweep, sweep_from_mapping

__all__ = ["ENVELOPE_GRID", "ENVELOPE_RUNS", "ENVELOPE_SET", "FIG6_SCENARIO", "ROBOT_DURATION_S", "ROBOT_SCENARIOS",
           "moving_robot_section", "report_lines", "robot_jobs", "run_count"]

#: The robot scenarios of the reproduction (packaged scenario names).
ROBOT_SCENARIOS = ("robot_figure8", "robot_stop_go", "robot_turn")
#: The scenario flown with every predictor on the same seed for Fig. 6.
FIG6_SCENARIO = "robot_turn"
#: s, the length of each robot run in the reproduction (the scenario files' own: 20 s).
ROBOT_DURATION_S = 10.0
#: The reproduction's envelope grid (``sweeps/envelope.toml`` is finer).
ENVELOPE_GRID: dict[str, list[Any]] = {
    "robot.path_params.speed": [2.0, 4.0, 6.0, 8.0, 10.0],
    "robot.path_params.turn_rate": [1.0, 3.0],
    "controller.prediction.predictor": list(PREDICTORS),
}
#: Overrides of ``robot_envelope.toml`` applied to every envelope cell (none in the reproduction).
ENVELOPE_SET: dict[str, Any] = {}
#: Runs per envelope cell in the reproduction.
ENVELOPE_RUNS = 2
_KEYS = ("steps", "violation_steps", "min_margin_m", "min_lateral_margin_m", "tracking_rms_m", "failed_solves",
         "fallbacks")


def run_count(envelope_runs: int = ENVELOPE_RUNS) -> int:
    """Runs :func:`moving_robot_section` makes (robot runs and envelope runs)."""
    cells = 1
    for values in ENVELOPE_GRID.values():
        cells *= len(values)
    return len(ROBOT_SCENARIOS) + len(PREDICTORS) - 1 + cells * envelope_runs


def robot_jobs(folder: Path, seed: int | None, rotorpy: bool,
               duration: float = ROBOT_DURATION_S) -> list[tuple[str, Scenario]]:
    """The robot runs of :func:`moving_robot_section`: ``[(key "scenario:predictor", scenario), ...]``
    (``rotorpy`` False: on the linear plant; ``duration`` s each)."""
    jobs = []
    for name in ROBOT_SCENARIOS:
        over: dict[str, Any] = {"duration": duration}
        if seed is not None:
            over["seed"] = seed
        sc = load_scenario(folder / f"{name}.toml", over)
        if not rotorpy:
            sc = sc.with_world(plant="linear")
        for pred in (PREDICTORS if name == FIG6_SCENARIO else ("plan",)):
            jobs.append((f"{name}:{pred}", sc.with_predictor(pred)))
    return jobs


def moving_robot_section(eng: Engine, out: Path, folder: Path, seed: int | None, rotorpy: bool, plots: Any,
                         duration: float = ROBOT_DURATION_S, envelope_runs: int = ENVELOPE_RUNS,
                         tick: Any = None, clock: PhaseClock | None = None,
                         flown: dict[str, tuple[RunLog, float]] | None = None,
                         ) -> tuple[dict[str, Any], dict[str, Scenario]]:
    """Run the robot scenarios and the envelope; write their logs, ``fig6_moving_robot.png`` and
    ``fig7_envelope.png`` into ``out``.

    Parameters
    ----------
    eng : Engine
    out : Path
        The reproduction's folder (logs go to ``out/logs``, the envelope's rows to ``out/envelope``).
    folder : Path
        Scenario files.
    seed : int, optional
        Seed of every robot run and base seed of the envelope (default: the scenarios').
    rotorpy : bool
        Fly the robot scenarios on their RotorPy plant (else on the linear plant).
    plots : module
        :mod:`fovmpc.plots`.
    duration : float
        s per robot run.
    envelope_runs : int
        Runs per envelope cell.
    tick : callable, optional
        ``tick(n)`` after ``n`` runs finish (a progress bar's ``update``).
    clock : PhaseClock, optional
        Gets the phases ``robot_runs``, ``fig6``, ``envelope``, ``fig7`` and each robot run's CPU seconds
        (``robot:<key>``).
    flown : dict, optional
        ``{key: (log, CPU s)}`` of :func:`robot_jobs` already run by the caller (the reproduction runs them
        with its other single runs, so the workers stay busy); None: run them here.

    Returns
    -------
    summary : dict
        ``{"runs": {scenario: {predictor: numbers}}, "envelope": {...}}`` (the ``moving_robot`` block of
        ``summary.json``).
    scenarios : dict
        Key → the scenario each robot run flew (for the report's list of runs).
    """
    def phase(name: str) -> Any:
        return clock.phase(name) if clock is not None else nullcontext()

    jobs = robot_jobs(folder, seed, rotorpy, duration)
    if flown is None:
        with phase("robot_runs"):
            flown = {key: (lg, cpu) for key, lg, cpu in eng.map(timed_run, jobs, tick)}
    missing = sorted({key for key, _ in jobs} - set(flown))
    if missing:
        raise ValueError(f"moving_robot_section: flown lacks the robot run(s) {', '.join(missing)}")
    logs = {key: flown[key][0] for key, _ in jobs}
    if clock is not None:
        clock.run_cpu.update({f"robot:{key}": flown[key][1] for key, _ in jobs})
    runs: dict[str, dict[str, Any]] = {}
    for key, lg in logs.items():
        lg.save(out / "logs" / f"{key.replace(':', '_')}.npz")
        name, pred = key.split(":")
        row = lg.summary()
        runs.setdefault(name, {})[pred] = {k: row.get(k) for k in _KEYS} | {"plant": lg.info.plant}
    scenarios = dict(jobs)
    sc6 = scenarios[f"{FIG6_SCENARIO}:plan"]
    with phase("fig6"):
        plots.moving_robot({p: logs[f"{FIG6_SCENARIO}:{p}"] for p in PREDICTORS}, sc6.mpc.fov,
                           out / "fig6_moving_robot.png",
                           f"Fig. 6: {FIG6_SCENARIO}, the three predictors ({sc6.plant} plant, seed {sc6.seed})")

    spec = sweep_from_mapping({"name": "envelope", "scenario": "robot_envelope.toml", "runs": envelope_runs,
                               "seed": 13 if seed is None else seed, "chunk": envelope_runs,
                               "set": ENVELOPE_SET, "grid": ENVELOPE_GRID}, folder / "robot_envelope.toml")
    env_dir = out / "envelope"
    if env_dir.exists():  # the reproduction regenerates: no rows of an earlier code version are kept
        shutil.rmtree(env_dir)
    with phase("envelope"):
        res = run_sweep(spec, env_dir, eng, progress=(lambda n, _cells: tick(n)) if tick is not None else None,
                        figures=False)
    x, y, by = ENVELOPE_GRID
    with phase("fig7"):
        plots.envelope(res.cells, x, y, by, out / "fig7_envelope.png",
                       "Fig. 7: capability envelope on the linear plant (robot taking 90° turns while driving)",
                       ("robot speed, m/s", "turn rate, rad/s"))
    cells = [{"speed": c[x], "turn_rate": c[y], "predictor": c[by], "runs": c["runs"],
              "outside_fraction": c["outside_fraction"], "outside_rate": c["outside_rate"],
              "min_margin_m": c["min_margin_m"], "tracking_rms_m": c["tracking_rms_m"]} for c in res.cells]
    summary = {"duration_s": duration, "runs": runs,
               "envelope": {"runs_per_cell": envelope_runs, "scenario": "robot_envelope", "cells": cells}}
    return summary, scenarios


def _f(v: Any, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def report_lines(block: dict[str, Any]) -> list[str]:
    """The ``report.md`` section of the ``moving_robot`` block of ``summary.json``."""
    L = ["## The moving ground robot (beyond the paper)\n",
         f"Each robot run lasts {block['duration_s']:g} s; margins are to the moving field of view, in the "
         "camera frame; tracking is the distance from the moving reference.\n",
         "| scenario | predictor | plant | steps outside | smallest margin, m | smallest lateral margin, m | "
         "tracking RMS, m |",
         "|---|---|---|---|---|---|---|"]
    for name, preds in block["runs"].items():
        for pred, r in preds.items():
            L.append(f"| {name} | {pred} | {r['plant']} | {r['violation_steps']} / {r['steps']} | "
                     f"{_f(r['min_margin_m'])} | {_f(r.get('min_lateral_margin_m'))} | {_f(r.get('tracking_rms_m'))} |")
    env = block["envelope"]
    L += ["", f"Capability envelope (`{env['scenario']}`, {env['runs_per_cell']} runs per cell; "
          "`fovmpc sweep sweeps/envelope.toml` runs the full grid): per robot speed and turn rate, the fraction of "
          "steps outside and the smallest margin (mean over runs), for each predictor.\n"]
    preds = list(dict.fromkeys(c["predictor"] for c in env["cells"]))
    L.append("| speed, m/s | turn rate, rad/s | " + " | ".join(f"{p}: outside / margin" for p in preds) + " |")
    L.append("|---|---|" + "---|" * len(preds))
    grid: dict[tuple[float, float], dict[str, dict[str, Any]]] = {}
    for c in env["cells"]:
        grid.setdefault((c["speed"], c["turn_rate"]), {})[c["predictor"]] = c
    for (v, w), by in sorted(grid.items()):
        L.append(f"| {v:g} | {w:g} | " + " | ".join(
            f"{_f(by[p]['outside_fraction'], 2)} / {_f(by[p]['min_margin_m'], 2)}" if p in by else "—" for p in preds)
                 + " |")
    holds = {p: {k for k, by in grid.items() if p in by and by[p]["outside_rate"] == 0.0} for p in preds}
    L.append("")
    L.append("Cells in which no run left the view: " + "; ".join(f"{p} {len(h)} of {len(grid)}" for p, h in holds.items())
             + ".")
    if "static" in holds:
        for p in (q for q in preds if q != "static"):
            only = sorted(holds[p] - holds["static"])
            same = sorted(holds[p] & holds["static"])
            L.append(f"- `{p}` holds where `static` does not in {len(only)} cells"
                     + (f" (speed, turn rate: {', '.join(f'{v:g} m/s, {w:g} rad/s' for v, w in only)})" if only else "")
                     + f"; both hold in {len(same)} cells: there the prediction buys margin and tracking, not "
                     "containment.")
    L.append("")
    return L
