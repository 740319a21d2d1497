"""The paper's runs as scenarios, their figures, ``summary.json`` and ``report.md`` (:func:`reproduce`; the
command is :mod:`fovmpc.cli.repro`)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_json
from ..lazy import MissingExtra, optional_import
from ..runs.engine import Engine, EngineConfig, PhaseClock
from ..runs.log import RunLog
from ..runs.loop import run_scenario, timed_run
from ..runs.montecarlo import RunStats, chunks_for, run_cells, run_montecarlo, run_seed
from ..runs.scenario import SCENARIO_DIR, Scenario, load_scenario
from ..runs.stats import bootstrap_mean
from .compare import ARMS, compare_barriers, push_metrics, with_arm

#: The runs of the reproduction: (key in summary.json, scenario file, figure builder name).
SINGLE_RUNS: tuple[tuple[str, str], ...] = (
    ("simulation", "fig3_simulation.toml"),
    ("push", "fig4_push.toml"),
    ("noisy", "fig5_noisy.toml"),
)
#: Vehicle-simulator runs (RotorPy), included when ``rotorpy`` is installed.
ROTORPY_RUNS: tuple[tuple[str, str], ...] = (
    ("rotorpy_push", "rotorpy_push.toml"),
    ("rotorpy_noisy", "rotorpy_noisy.toml"),
    ("rotorpy_gusts", "rotorpy_gusts.toml"),
)
SWEEP_STRENGTHS = (1.0, 2.0, 3.0, 4.0, 5.0)
#: The single runs reported with both barriers and the library's defaults side by side (summary.json's
#: ``barriers``; :data:`fovmpc.paper.compare.ARMS`): the Sec. IV simulation (hover offset, tracking RMS, integral
#: growth) and Fig. 4 (the climb after the release). Each scenario's own run (the paper's barrier) is one arm;
#: only the other arms are flown again.
BARRIER_RUNS: tuple[str, ...] = ("simulation", "push")

__all__ = ["BARRIER_RUNS", "ROTORPY_RUNS", "SINGLE_RUNS", "SWEEP_STRENGTHS", "reproduce"]


class _Progress:
    """A tqdm bar per phase with rate and ETA, quiet when stderr is not a terminal."""

    def __init__(self) -> None:
        self.enabled = sys.stderr.isatty()

    def bar(self, total: int, desc: str) -> Any:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="run", disable=not self.enabled, leave=True, dynamic_ncols=True)


def _load(folder: Path, name: str, seed: int | None, overrides: dict[str, Any] | None = None) -> Scenario:
    over = dict(overrides or {})
    if seed is not None:
        over["seed"] = seed
    return load_scenario(folder / name, over or None)


def _arm_table(results: dict[str, list[RunStats]], seed: int = 0) -> dict[str, dict[str, Any]]:
    """Per arm: counts, and the mean steps outside per run with a seeded bootstrap 95 % interval."""
    table = {}
    for arm, st in results.items():
        iv = bootstrap_mean([s.violation_steps for s in st], seed)
        table[arm] = {
            "violation_steps_per_run": {"mean": iv.value, "lo": iv.lo, "hi": iv.hi},
            "runs": len(st),
            "failed_runs": sum(s.chain for s in st),
            "runs_with_failures": sum(s.failed_solves > 0 for s in st),
            "failed_solves": sum(s.failed_solves for s in st),
            "violation_steps": sum(s.violation_steps for s in st),
            "runs_with_violations": sum(s.violation_steps > 0 for s in st),
            "fallbacks": sum(s.fallbacks for s in st),
        }
    return table


def _pick_run(results: dict[str, list[RunStats]]) -> int:
    """The run shown in Fig. 2: the first that ends in a chain without restart, else the one with most failures."""
    base = results.get("paper_no_restart") or next(iter(results.values()))
    for s in base:
        if s.chain:
            return s.run
    return max(base, key=lambda r: (r.failed_solves, -r.run)).run


#: Relative CPU per simulated second by plant, to hand out the single runs most expensive first (rough ratios;
#: each run's CPU is in report.md and docs/reproduction.md).
_PLANT_COST = {"rotorpy": 5.0, "linear": 1.0, "model": 0.02}


def _cost(sc: Scenario) -> float:
    """Estimated relative CPU of one run of ``sc``."""
    return sc.duration * _PLANT_COST.get(sc.plant, 1.0)


def reproduce(
    out: Path,
    runs: int | None = None,
    seed: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    folder: Path = SCENARIO_DIR,
    rotorpy: bool = True,
    sweep: bool = True,
    robot: bool = True,
    vision: bool = True,
    team: bool = True,
) -> dict[str, Any]:
    """Every run of the reproduction into ``out`` (figures, ``summary.json``, ``timing.json``,
    ``report.md``, ``logs/``); returns the summary.

    Parameters
    ----------
    out : Path
    runs : int, optional
        Monte Carlo runs per arm (default: the scenario's).
    seed : int, optional
        Base seed of every run (default: each scenario's own).
    workers : int, optional
        Workers of the embedded Dask cluster (default: one per core; 1: in this process).
    scheduler : str, optional
        An existing Dask scheduler, ``tcp://HOST:PORT`` (default: ``$FOVMPC_SCHEDULER``, else embedded).
    folder : Path
        Scenario files.
    rotorpy, sweep : bool
        Include the RotorPy runs / the disturbance-strength sweep.
    robot : bool
        Include the moving ground robot (its runs, Fig. 6, the envelope of Fig. 7; :mod:`fovmpc.paper.moving_robot`).
    vision : bool
        Include the camera in the loop (Fig. 5 with the camera, the detection map of Fig. 8;
        :mod:`fovmpc.paper.vision`), when OpenCV is installed.
    team : bool
        Include the team runs (several quadrotors in one view, on the linear plant; :mod:`fovmpc.paper.team`).
    """
    if runs is not None and runs <= 0:
        raise ValueError(f"--runs must be positive, got {runs!r}")
    if robot:  # the envelope's rows go through the sweep machinery: say so now, not after minutes of runs
        optional_import("pyarrow", "repro", "fovmpc repro")
    eng = Engine(EngineConfig.from_env(scheduler, workers))
    clock = PhaseClock(eng)
    with clock.phase("engine_start"):
        eng.start()
    with eng:
        return _reproduce(eng, out, runs, seed, folder, rotorpy, sweep, robot, clock, vision, team)


def _reproduce(
    eng: Engine, out: Path, runs: int | None, seed: int | None, folder: Path, rotorpy: bool, sweep: bool,
    robot: bool = True, clock: PhaseClock | None = None, vision: bool = True, team: bool = True,
) -> dict[str, Any]:
    from .. import plots

    clock = clock if clock is not None else PhaseClock(eng)
    phase = clock.phase

    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    progress = _Progress()
    summary: dict[str, Any] = {}

    # ---- Fig. 2: Monte Carlo with and without restart
    mc = _load(folder, "fig2_montecarlo.toml", seed)
    if mc.montecarlo is None:
        raise ValueError(f"{folder / 'fig2_montecarlo.toml'}: needs a [montecarlo] table")
    runs = runs if runs is not None else mc.montecarlo.runs
    total = runs * len(mc.montecarlo.arms)
    with progress.bar(total, "Monte Carlo (Fig. 2)") as bar, phase("montecarlo"):
        results = run_montecarlo(mc, runs, eng, tick=bar.update)
    summary["montecarlo"] = {
        "runs": runs,
        "scenario": mc.name,
        "chain_steps": mc.montecarlo.chain_steps,
        "disturbance_uniform_accel": mc.disturbance.uniform_accel,
        **_arm_table(results, mc.seed),
    }
    shown = _pick_run(results)
    with phase("fig2"):
        arm_logs = {arm: run_scenario(mc.with_arm(arm), seed=run_seed(mc.seed, shown)) for arm in mc.montecarlo.arms}
        plots.restart_comparison(
            {
                f"{arm}: {int((lg.status != 0).sum())} failed solves, {int((lg.margin_m <= 0).sum())} steps outside": (
                    lg.time, lg.input, lg.status != 0)
                for arm, lg in arm_logs.items()
            },
            out / "fig2_restart.png",
            f"Fig. 2: Monte Carlo run {shown} (same seed in every arm)",
        )
    summary["montecarlo"]["shown_run"] = shown

    # ---- sensitivity of Fig. 2 to the disturbance strength
    if sweep:
        sweep_runs = max(1, runs // 2)
        strengths = SWEEP_STRENGTHS
        swept: dict[str, Any] = {"runs": sweep_runs, "strengths": list(strengths), "arms": {}}
        # every (arm, strength) cell in one submission: the engine balances all of them at once
        grid = [(arm, d) for arm in mc.montecarlo.arms for d in strengths]
        cells = [
            mc.with_world(disturbance=dataclasses.replace(mc.disturbance, uniform_accel=d)).with_arm(arm)
            for arm, d in grid
        ]
        with progress.bar(sweep_runs * len(cells), "Disturbance sweep") as bar, phase("sweep"):
            res = run_cells(eng, chunks_for(cells, sweep_runs, mc.seed), lambda _c, st: bar.update(len(st)))
        for c, (arm, _d) in enumerate(grid):
            row = _arm_table({arm: res[c]})[arm]
            swept["arms"].setdefault(arm, []).append(
                {k: row[k] for k in ("failed_runs", "runs_with_failures", "failed_solves", "violation_steps",
                                     "runs_with_violations")}
            )
        summary["sweep"] = swept

    # ---- every single run in one submission (Figs. 3–5, RotorPy, the other arms of the barriers table, the moving
    # robot's runs), most expensive first: the workers finish together instead of one of them flying the
    # last long run alone while the other waits at a phase boundary
    singles = [(key, _load(folder, name, seed)) for key, name in SINGLE_RUNS]
    rotorpy_note = None
    if rotorpy:
        try:
            optional_import("rotorpy", "repro", "fovmpc repro")
        except MissingExtra as exc:
            rotorpy_note = f"{exc}; RotorPy runs skipped"
        else:
            for key, name in ROTORPY_RUNS:
                if (folder / name).exists():
                    singles.append((key, _load(folder, name, seed)))
    scen = dict(singles)
    other = {k: [a for a in ARMS if a != scen[k].mpc.barrier] for k in BARRIER_RUNS if k in scen}
    jobs = list(singles) + [(f"{a}:{k}", with_arm(scen[k], a)) for k, arms in other.items() for a in arms]
    robot_jobs: list[tuple[str, Scenario]] = []
    if robot:
        from . import moving_robot as mr

        robot_jobs = mr.robot_jobs(folder, seed, rotorpy and rotorpy_note is None)
        jobs += [(f"robot:{key}", sc) for key, sc in robot_jobs]
    vision_note = None
    vision_job = None
    if vision:
        try:
            optional_import("cv2", "repro", "fovmpc repro")
        except MissingExtra as exc:
            vision_note = f"{exc}; the camera in the loop skipped"
        else:
            from . import vision as pv

            vision_job = pv.vision_job(folder, seed)
            jobs.append(vision_job)
    with progress.bar(len(jobs), "Scenario runs") as bar, phase("single_runs"):
        done = eng.map(timed_run, sorted(jobs, key=lambda j: _cost(j[1]), reverse=True), bar.update)
    flown = {key: (log, cpu) for key, log, cpu in done}
    clock.run_cpu.update({key: cpu for key, (_, cpu) in flown.items() if not key.startswith("robot:")})
    logs = {key: flown[key][0] for key, _ in singles}
    timing: dict[str, Any] = {}
    for key, sc in singles:
        log = logs[key]
        log.save(out / "logs" / f"{key}.npz")
        row = log.summary()
        timing[key] = row.pop("solver")  # wall clock: kept out of summary.json's per-run rows
        summary[key] = {**row, **push_metrics(log, sc)}
    with phase("figures"):
        _figures(plots, out, scen, logs)
    if vision_job is not None:
        with phase("vision"):
            key, vsc = vision_job
            flown[key][0].save(out / "logs" / "fig5_vision.npz")
            summary["vision"] = pv.vision_section(out, plots, flown["noisy"], flown[key], vsc,
                                                  0 if seed is None else seed)
        scen["fig5_vision"] = vsc
    with phase("barriers"):
        summary["barriers"] = {
            k: compare_barriers(scen[k], logs={scen[k].mpc.barrier: logs[k]}
                                | {a: flown[f"{a}:{k}"][0] for a in arms})
            for k, arms in other.items()
        }

    # ---- the moving ground robot (beyond the paper): its runs (flown above), Fig. 6, the envelope of Fig. 7
    if robot:
        with progress.bar(mr.run_count() - len(robot_jobs), "Envelope") as bar:
            summary["moving_robot"], robot_scen = mr.moving_robot_section(
                eng, out, folder, seed, rotorpy and rotorpy_note is None, plots, tick=bar.update, clock=clock,
                flown={key: flown[f"robot:{key}"] for key, _ in robot_jobs})
        scen.update(robot_scen)

    # ---- several quadrotors in one view (beyond the paper): linear plant, in this process
    if team:
        from .team import team_section

        with phase("team"):
            summary["team"], team_scen = team_section(out, folder, seed, plots)
        scen.update(team_scen)

    # Solver timing: the Fig. 3 run again, alone in this process (the parallel runs share the cores).
    with phase("solver_timing"):
        timed = run_scenario(scen["simulation"])
    t_us = timed.solve_time_s * 1e6
    summary["solver"] = {
        "median_us": round(float(np.median(t_us)), 1),
        "p99_us": round(float(np.percentile(t_us, 99)), 1),
        "source": "BarrierMPC.control over the Fig. 3 simulation, run alone (wall clock; varies between runs)",
    }
    notes = [n for n in (rotorpy_note, vision_note) if n]
    if notes:
        summary["notes"] = notes
    summary["timings_s"] = clock.block()
    # Everything in summary.json depends on the seed only, except the wall-clock "solver" and "timings_s" blocks.
    atomic_write_json(out / "summary.json", summary, sort_keys=True)
    atomic_write_json(out / "timing.json", timing, sort_keys=True)
    from .report import write_report

    write_report(out / "report.md", summary, scen)
    return summary


def _figures(plots: Any, out: Path, scen: dict[str, Scenario], logs: dict[str, RunLog]) -> None:
    sim, sc = logs["simulation"], scen["simulation"]
    path = np.vstack([sim.true_position, sim.true_position[-1:]])
    plots.path_3d(path, sc.mpc.fov, out / "fig3_path.png", "Fig. 3(a): Sec. IV simulation, path inside the field of view")
    plots.barrier_history(sim.time, sim.barrier, out / "fig3_barrier.png", "Fig. 3(b): barrier value φ_x + φ_u")
    titles = {
        "push": ("fig4_push.png", "Fig. 4 analogue: perfect measurements, push at 45 s"),
        "noisy": ("fig5_noisy.png", "Fig. 5 analogue: σ = 0.25 m position noise, Kalman filter, pushes"),
        "rotorpy_push": ("rotorpy_push.png", "RotorPy Hummingbird: perfect measurements, push"),
        "rotorpy_noisy": ("rotorpy_noisy.png", "RotorPy Hummingbird: σ = 0.25 m noise, Kalman filter, pushes"),
        "rotorpy_gusts": ("rotorpy_gusts.png", "RotorPy Hummingbird: Dryden gusts on a 2 m/s mean wind"),
    }
    for key, (fname, title) in titles.items():
        if key not in logs:
            continue
        lg = logs[key]
        est = lg.estimate_position if scen[key].controller.use_estimator else None
        plots.position_history(lg.time, lg.true_position, scen[key].mpc.fov, lg.barrier, out / fname, title,
                               estimates=est, events=lg.events)
