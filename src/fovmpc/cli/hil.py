"""``fovmpc hil``: the controller and the RotorPy simulator as separate processes over LCM
(:mod:`fovmpc.realtime.hil`); prints the headline figures."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from ..checks import seed as check_seed
from ..realtime.faults import parse_faults
from ..realtime.hil import MAX_DURATION_S, RECORD_NAME, SUMMARY_NAME, HilError, run_hil
from ..realtime.lockstep import CLOCKS
from ..realtime.signing import load_key
from ..realtime.transport import LOOPBACK, JavaMissing, LcmError, TcpServiceError, find_java
from . import CliError
from .node import existing_file

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hil`` sub-command's arguments."""
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of control (default: the scenario's duration)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (log, summary.json)")
    parser.add_argument("--port", type=int, metavar="P", help="TCP service port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--scenario", metavar="FILE",
                        help="scenario file for the simulator (default: scenarios/hil.toml); its [controller] "
                             "table configures the controller unless --config is given")
    parser.add_argument("--config", metavar="FILE", help="controller settings (TOML, [controller] table)")
    parser.add_argument("--fault", metavar="SPEC", default="",
                        help="faults to inject, KIND@START[:DURATION][=VALUE],... in s of simulated time, e.g. "
                             "kill-sim@5,nan-fix@8:1,spoof-cmd@10:2,drop-fix@12:5,flood-fix@15:1")
    parser.add_argument("--no-signing", action="store_true", help="do not sign the bus (default: signed)")
    parser.add_argument("--key-file", metavar="FILE", help="bus key (hex or raw, 16-64 bytes; default: a fresh one)")
    parser.add_argument("--broker", choices=("python", "java"), default="python",
                        help="the loopback broker (default) or LCM's Java TCP service (listens on every interface)")
    parser.add_argument("--clock", choices=CLOCKS, default="realtime",
                        help="realtime: both nodes on the monotonic clock (default); lockstep: the simulator waits for "
                             "the controller's answer to every tick (fovmpc run's record bit for bit, at any speed)")
    parser.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    parser.add_argument("--lockstep-timeout", type=float, default=10.0, metavar="S",
                        help="lockstep: s to wait for the controller's answer to a tick before ending the run (10)")
    parser.add_argument("--foxglove", nargs="?", const="127.0.0.1:8765", default=None, metavar="HOST:PORT",
                        help="stream the bus live to Foxglove over its WebSocket protocol (default 127.0.0.1:8765): "
                             "the channels of fovmpc export --mcap")
    parser.add_argument("--camera-node", action=argparse.BooleanOptionalAction, default=None,
                        help="run the camera node (fovmpc node camera) for the scenario's [camera] table (default: "
                             "when it has one; --no-camera-node: the simulator renders the frames itself)")
    parser.add_argument("--camera-jpeg", action="store_true",
                        help="the camera node sends its frames as JPEG (fovmpc export --mcap shows them)")
    parser.add_argument("--kill-controller", action="append", default=[], metavar="NAME@S",
                        help="a team scenario: kill vehicle NAME's controller node at S s of simulated time (the "
                             "others hold it with the conservative buffer); repeatable")
    parser.add_argument("--listen", metavar="HOST", default=LOOPBACK,
                        help=f"address the broker listens on (default {LOOPBACK}; anything else exposes the bus)")


def check_listen(host: str) -> None:
    """Refuse a ``--listen`` address the broker could not bind (one line naming it); binding port 0 sends
    nothing."""
    import socket

    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"--listen {host!r}: not an address of this host ({exc})") from None
    family, kind, proto, _, addr = infos[0]
    try:
        with socket.socket(family, kind, proto) as s:
            s.bind(addr)
    except OSError as exc:
        raise ValueError(f"--listen {host!r}: cannot listen there ({exc.strerror})") from None


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    """``fovmpc hil``: run, print the headline figures, 0 on success."""
    if args.port is not None and not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port!r}")
    if args.duration is not None and not 0.0 < args.duration <= MAX_DURATION_S:
        raise ValueError(f"--duration must be in (0, {MAX_DURATION_S:g}] s, got {args.duration!r}")
    if args.broker == "java" and find_java() is None:
        raise CliError("java not found: LCM's TCP service needs a Java runtime (install a JRE, e.g. .ci/java.sh)")
    if not (math.isfinite(args.lockstep_timeout) and 0.0 < args.lockstep_timeout <= 3600.0):
        raise ValueError(f"--lockstep-timeout must be in (0, 3600] s, got {args.lockstep_timeout!r}")
    existing_file(args.scenario, "--scenario")
    existing_file(args.config, "--config")
    if args.seed is not None:
        check_seed("--seed", args.seed)
    check_listen(args.listen)
    plan = parse_faults(args.fault, max_time_s=MAX_DURATION_S)
    try:
        key = load_key(args.key_file) if args.key_file else None
    except ValueError as exc:
        raise ValueError(f"--key-file: {exc}") from None
    if args.no_signing and key is not None:
        raise ValueError("--key-file and --no-signing contradict each other")
    view = None
    if args.foxglove is not None:
        from ..viz.live import LiveView, is_loopback, parse_address

        host, port = parse_address(args.foxglove)
        try:
            view = LiveView(host, port)
        except Exception as exc:  # foxglove-sdk's bind error (its own exception type): one line
            raise CliError(f"--foxglove {args.foxglove}: cannot start the WebSocket server: {exc}") from None
        print(f"fovmpc hil: live view on {view.url} (Foxglove: open a connection to it)", flush=True)
        if not is_loopback(host):
            print(f"fovmpc hil: warning: --foxglove {args.foxglove} is not a loopback address: the live view (no "
                  "authentication) is open to the network", file=sys.stderr, flush=True)
    if args.scenario is not None and _is_team(args.scenario):
        return _run_team(args, key)
    if args.kill_controller:
        raise ValueError("--kill-controller needs a team scenario ([[vehicles]])")
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM unwinds through the finally blocks
    try:
        summary = run_hil(args.duration, args.out, port=args.port, scenario=args.scenario, config=args.config,
                          signing=not args.no_signing, key=key, faults=plan, broker=args.broker, listen=args.listen,
                          clock=args.clock, seed=args.seed, lockstep_timeout_s=args.lockstep_timeout,
                          on_message=view, camera_node=args.camera_node, camera_jpeg=args.camera_jpeg)
    except (HilError, JavaMissing, LcmError, TcpServiceError) as exc:
        raise CliError(str(exc)) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
        if view is not None:
            view.close()

    def f(v: Any, fmt: str = ".2f") -> str:
        return "n/a" if v is None else format(v, fmt)

    rt = summary["realtime"]
    print(f"fovmpc hil: {summary['scenario']}, {summary['steps']} ticks, clock {rt['clock']}, real-time factor "
          f"{f(rt['real_time_factor'])}")
    print(
        f"  commands {rt['commands']}, deadline misses {rt['deadline_misses']}, "
        f"period jitter p99 {f(rt['period_jitter_ms_p99'])} ms, "
        f"latency p50 {f(rt['latency_ms_p50'])} ms / p99 {f(rt['latency_ms_p99'])} ms"
    )
    print(f"  steps outside the field of view: {summary['violation_steps']}    smallest margin: "
          f"{f(summary['min_margin_m'], '.3f')} m    failed solves: {summary['failed_solves']}")
    regimes = ", ".join(f"{name} {n}" for name, n in rt["regime_ticks"].items())
    print(f"  ticks per regime: {regimes}    inputs clipped into the box: {rt['clipped_ticks']}")
    rej, ctl = rt["rejected"], rt["rejected"]["controller"]
    print(f"  refused: controller {ctl['rejected_fix']} fixes + {ctl['rejected_imu']} IMU on arrival, "
          f"{ctl['gated_fix']} fixes + {ctl['gated_imu']} IMU by its gates; simulator {rej['sim_commands']} "
          f"commands; undecodable in the log {sum(rej['log_undecodable'].values())}")
    robot = rt.get("robot")
    if robot is not None:
        refused = {k: v for k, v in {**robot["rejected_on_arrival"], **robot["refused_by_controller"]}.items() if v}
        print(f"  robot: {robot['received']} messages received, {robot['used']} used, refused {refused or 'none'}; "
              f"ticks live {robot['regime_ticks']['live']}, odometry {robot['regime_ticks']['odometry']}, "
              f"stale {robot['regime_ticks']['stale']} ({f(robot['stale_s'])} s)"
              + (f"    tracking RMS {f(summary['tracking_rms_m'], '.3f')} m" if "tracking_rms_m" in summary else ""))
    for w in summary.get("faults", {}).get("windows", []):
        print(f"  fault {w['fault']}: refused {w['refused']}, min margin {f(w['min_fov_margin_m'], '.3f')} m, "
              f"steps outside {w['violation_steps']}")
    print(f"  log: {rt['log']}")
    print(f"  record: {Path(args.out) / RECORD_NAME}")
    print(f"  summary: {Path(args.out) / SUMMARY_NAME}")
    return 0


def _is_team(path: str) -> bool:
    """Whether the scenario file is a team's (``[[vehicles]]``; a bad file is reported by the loader)."""
    from ..runs.scenario import TeamScenario, load_scenario

    return isinstance(load_scenario(path), TeamScenario)


def _kills(specs: list[str]) -> dict[str, float]:
    """``--kill-controller NAME@S`` → ``{NAME: S}``."""
    out: dict[str, float] = {}
    for spec in specs:
        name, sep, at = spec.partition("@")
        try:
            t = float(at) if sep else math.nan
        except ValueError:
            t = math.nan
        if not name or not math.isfinite(t) or t < 0:
            raise ValueError(f"--kill-controller must be NAME@S (S ≥ 0 s of simulated time), got {spec!r}")
        out[name] = t
    return out


def _run_team(args: argparse.Namespace, key: bytes | None) -> int:
    """``fovmpc hil`` of a team file: lockstep, one controller node per vehicle (docs/teams.md)."""
    from ..realtime.team_hil import run_team_hil

    if args.clock != "lockstep":
        raise ValueError("--clock: a team scenario ([[vehicles]]) runs with --clock lockstep (the real-time team "
                         "is not built yet)")
    for opt, bad in (("--fault", bool(args.fault)), ("--foxglove", args.foxglove is not None),
                     ("--config", args.config is not None), ("--camera-node", bool(args.camera_node)),
                     ("--camera-jpeg", args.camera_jpeg)):
        if bad:
            raise ValueError(f"{opt} is not supported with a team scenario ([[vehicles]])")
    kills = _kills(args.kill_controller)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        s = run_team_hil(args.scenario, args.out, duration_s=args.duration, seed=args.seed,
                         signing=not args.no_signing, key=key, broker=args.broker, listen=args.listen,
                         lockstep_timeout_s=args.lockstep_timeout, kill=kills, port=args.port)
    except (HilError, JavaMissing, LcmError, TcpServiceError) as exc:
        raise CliError(str(exc)) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    figure = _team_figure(args.scenario, args.duration, Path(args.out))
    rt = s["realtime"]
    rtf = rt["real_time_factor"]
    print(f"fovmpc hil: {s['scenario']}, {s['vehicles_count']} vehicles, {s['steps']} ticks, clock lockstep, "
          f"real-time factor {'n/a' if rtf is None else format(rtf, '.2f')}")
    print(f"  smallest separation {s['min_separation_m']} m (d_min {s['d_min_m']} m), separation violations "
          f"{s['separation_violation_steps']} steps, outside the view {s['violation_steps']} steps, failed solves "
          f"{s['failed_solves']}, deadlocks {s['deadlocks']}")
    if rt["killed"] or rt["lost"]:
        print(f"  killed {rt['killed']}, lost {rt['lost']}")
    print(f"  log: {rt['log']}")
    print(f"  records: {Path(args.out)}/<vehicle>.npz    figure: {figure}")
    print(f"  summary: {Path(args.out) / SUMMARY_NAME}")
    return 0


def _team_figure(scenario: str, duration: float | None, out: Path) -> Path:
    """``DIR/team.png`` from the vehicles' records, as ``fovmpc run`` draws it."""
    import numpy as np

    from ..runs.log import RunLog
    from ..runs.scenario import TeamScenario, load_scenario
    from ..runs.team import TeamLog
    from .run import team_figure

    team = load_scenario(scenario)
    if not isinstance(team, TeamScenario):  # checked before the run
        raise ValueError(f"--scenario: {scenario} is not a team scenario")
    if duration is not None:
        team = team.with_duration(float(duration))
    names = tuple(v.name for v in team.vehicles)
    logs = tuple(RunLog.load(out / f"{n}.npz") for n in names)
    log = TeamLog(team.name, names, logs, np.array([v.reference for v in team.vehicles], dtype=float),
                  team.separation.d_min, 0.0, np.zeros((logs[0].time.shape[0], len(names)), dtype=np.int64))
    return team_figure(team, log, out / "team.png")
