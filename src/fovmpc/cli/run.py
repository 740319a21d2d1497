"""``fovmpc run FILE --out DIR``: run one scenario file, write its log, figure and summary."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..estimation.robot_prediction import PREDICTORS
from ..io import atomic_write_json, check_output_dir, mark_incomplete
from ..runs.loop import run_scenario
from ..runs.scenario import TeamScenario, load_scenario

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="scenario file (TOML); see scenarios/")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: out/<scenario name>)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--plant", choices=("model", "linear", "rotorpy"), default=None, help="override the plant")
    p.add_argument("--predictor", choices=PREDICTORS, default=None,
                   help="override [controller.prediction] predictor (a scenario with a driving [robot])")
    p.add_argument("--duration", type=float, default=None, help="override the scenario's duration, s")
    p.add_argument("--animate", action="store_true", help="also animate the run into DIR/run.gif (see fovmpc animate)")


def run(args: argparse.Namespace) -> int:
    from .. import plots

    over = {}
    if args.seed is not None:
        over["seed"] = args.seed
    if args.plant is not None:
        over["plant"] = args.plant
    if args.duration is not None:
        over["duration"] = args.duration
    if args.predictor is not None:
        over["controller"] = {"prediction": {"predictor": args.predictor}}
    sc = load_scenario(args.file, over or None)
    if isinstance(sc, TeamScenario):
        return _run_team(sc, args)
    if sc.montecarlo is not None:
        raise ValueError(f"{args.file} is a Monte Carlo study; run it with `fovmpc repro`")
    out: Path = args.out if args.out is not None else Path("out") / sc.name
    out = check_output_dir(out)
    mark_incomplete(out / "summary.json")  # removed when summary.json is written: a killed run says so
    log = run_scenario(sc)
    log.save(out / "run.npz")
    summary = log.summary()
    atomic_write_json(out / "summary.json", summary, sort_keys=True)
    if sc.plant == "model":
        plots.path_3d(np.vstack([log.true_position]), sc.mpc.fov, out / "path.png", f"{sc.name}: path")
        plots.barrier_history(log.time, log.barrier, out / "barrier.png")
    else:
        est = log.in_camera_frame(log.estimate_position) if sc.controller.use_estimator else None
        # in the camera frame (a driving robot's moving view; the world frame when the robot stands still)
        plots.position_history(log.time, log.in_camera_frame(), sc.mpc.fov, log.barrier, out / "history.png",
                               f"{sc.name}: positions and barrier", estimates=est, events=log.events)
    print(f"fovmpc run: {sc.name} ({sc.plant} plant), {summary['steps']} steps")
    print(f"  steps outside the field of view: {summary['violation_steps']}    smallest margin: "
          f"{summary['min_margin_m']:.3f} m")
    print(f"  failed solves: {summary['failed_solves']}    fallbacks: {summary['fallbacks']}    safe-mode steps: "
          f"{summary['safe_mode_steps']}")
    for e in summary["excursions"]:
        back = f"came back at {e['return_s']:.2f} s" if e["returned"] else "still outside at the end"
        print(f"  left the field of view at {e['exit_s']:.2f} s for {e['duration_s']:.2f} s "
              f"(up to {e['max_depth_m']:.3f} m out), {back}; outside: {e['fresh_plans_outside']} fresh plans, "
              f"{e['failed_solves_outside']} failed solves, {e['fallback_steps_outside']} fallback steps, "
              f"{e['safe_mode_steps_outside']} safe-mode steps")
    if "position_rms_error_m" in summary:
        print(f"  position RMS error of the estimate: {summary['position_rms_error_m']:.3f} m")
    if "tracking_rms_m" in summary:
        print(f"  tracking RMS error w.r.t. the moving reference: {summary['tracking_rms_m']:.3f} m "
              f"(predictor: {sc.controller.prediction.predictor}; margins in the robot's camera frame)")
    if "vision_frames" in summary:
        rate = summary["detection_rate"]
        err, p95 = summary["fix_error_median_m"], summary["fix_error_p95_m"]
        print(f"  camera in the loop: {summary['vision_frames']} frames, detection rate "
              f"{'-' if rate is None else f'{rate:.3f}'}, fix latency {summary['vision_latency_s']} s, fix error "
              f"median {'-' if err is None else f'{err:.4f}'} m (p95 {'-' if p95 is None else f'{p95:.4f}'} m), "
              f"{summary['vision']['frame_ms_median']} ms a frame (render + detect)")
    print(f"  solve time: median {summary['solver']['median_us']} µs, p99 {summary['solver']['p99_us']} µs")
    if args.animate:
        from ..viz.animate import AnimationConfig
        from .animate import animate_log

        print(f"  {animate_log(out / 'run.npz', out / 'run.gif', AnimationConfig(), progress=True)}")
    print(f"  wrote {out}/")
    return 0


def team_figure(team: TeamScenario, log: Any, path: Path) -> Path:
    """``team.png`` of a team run (``log``: its :class:`~fovmpc.runs.team.TeamLog`): every path seen from above
    inside the view and the smallest pairwise distance against ``d_min`` (``plots.team_paths``)."""
    from .. import plots

    events = sorted({t for lg in log.logs for t in lg.events})
    plots.team_paths(log.time, log.camera_positions(), log.references, log.names, log.d_min, team.base.mpc.fov,
                     path, f"{team.name}: {len(log.names)} vehicles in one view",
                     closest=log.min_distance(), events=events)
    return path


def _run_team(team: TeamScenario, args: argparse.Namespace) -> int:
    """``fovmpc run`` of a team file: each vehicle's log ``DIR/<name>.npz``, ``summary.json`` with the team's
    keys and ``vehicles``, the figure ``team.png`` (docs/teams.md)."""
    from ..runs.team import run_team

    out: Path = args.out if args.out is not None else Path("out") / team.name
    out = check_output_dir(out)
    mark_incomplete(out / "summary.json")
    log = run_team(team)
    log.save(out)
    summary = log.summary()
    atomic_write_json(out / "summary.json", summary, sort_keys=True)
    team_figure(team, log, out / "team.png")
    print(f"fovmpc run: {team.name} ({team.plant} plant), {len(log.names)} vehicles, {summary['steps']} steps")
    print(f"  smallest separation: {summary['min_separation_m']} m (d_min {summary['d_min_m']} m), steps closer: "
          f"{summary['separation_violation_steps']}, deadlocks: {summary['deadlocks']}")
    print(f"  steps outside the field of view: {summary['violation_steps']}    failed solves: "
          f"{summary['failed_solves']}    fallbacks: {summary['fallbacks']}")
    for v in summary["vehicles"]:
        print(f"  {v['name']}: outside {v['violation_steps']}, smallest margin {v['min_margin_m']:.3f} m, largest "
              f"error from {summary['settle_from_s']:g} s: {v['settle_error_m']} m")
    if args.animate:
        from ..viz.animate import AnimationConfig
        from .animate import animate_log

        print(f"  {animate_log(out, out / 'team.gif', AnimationConfig(), progress=True)}")
    print(f"  wrote {out}/")
    return 0
