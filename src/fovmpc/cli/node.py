"""``fovmpc node controller|sim|camera``: one LCM node per process.

``fovmpc node controller --lcm URL [--config FILE]`` runs :class:`~fovmpc.realtime.controller_node.ControllerNode`;
``fovmpc node sim --lcm URL --scenario FILE`` runs :class:`~fovmpc.realtime.sim_node.SimNode` on the scenario
file's world; ``fovmpc node camera --lcm URL --scenario FILE [--source render|INDEX|VIDEO] [--jpeg]`` runs
:class:`~fovmpc.realtime.camera_node.CameraNode` (the scenario's ``[camera]``: frames rendered from the
simulator's triggers — start the simulator with ``--camera-node`` — or read from a device or a video file).
All stop cleanly on SIGINT or SIGTERM (within one period) and print one line of statistics to
stderr.
With a bus key (``--key-file FILE``, else the environment variable ``FOVMPC_BUS_KEY``, hex) both sign what
they publish and refuse unsigned, mis-signed and replayed input (:mod:`fovmpc.realtime.signing`); ``fovmpc
node sim --fault SPEC`` injects sensor faults (:mod:`fovmpc.realtime.faults`).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from ..realtime.lockstep import CLOCKS, LockstepTimeout
from ..realtime.transport import LcmError, check_url
from . import CliError

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``node`` sub-command's arguments."""
    sub = parser.add_subparsers(dest="node", metavar="NODE")
    sub.required = True
    c = sub.add_parser("controller", help="the MPC controller at a fixed rate (default 100 Hz)",
                       description="the MPC controller at a fixed rate (default 100 Hz)")
    c.add_argument("--lcm", required=True, metavar="URL",
                   help="LCM URL: tcpq://127.0.0.1:PORT (between processes), memq:// or file://")
    c.add_argument("--config", metavar="FILE", help="TOML file; its [controller] table is the ControllerConfig")
    c.add_argument("--phase-ms", type=float, default=5.0, metavar="MS",
                   help="ms between a fix's time stamp and the tick that consumes it (default 5)")
    c.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of ticks")
    c.add_argument("--key-file", metavar="FILE", help="bus key (hex or raw bytes); default $FOVMPC_BUS_KEY; none: unsigned")
    c.add_argument("--clock", choices=CLOCKS, default="realtime",
                   help="realtime: tick at the rate on the monotonic clock (default); lockstep: one tick per "
                        "simulator tick message, in simulated time")
    c.add_argument("--vehicle", type=int, default=None, metavar="I",
                   help="a team's vehicle I (0-based; --config is the team scenario file, --clock lockstep): its "
                        "channels, its controller, plans shared on FOVMPC_PLAN")
    s = sub.add_parser("sim", help="the RotorPy simulator, paced in real time (over LCM, or behind MAVLink)",
                       description="the RotorPy simulator, paced in real time (over LCM, or behind MAVLink)")
    bus = s.add_mutually_exclusive_group(required=True)
    bus.add_argument("--lcm", metavar="URL",
                     help="LCM URL: tcpq://127.0.0.1:PORT (between processes), memq:// or file://")
    bus.add_argument("--mavlink", metavar="URL",
                     help="MAVLink endpoint (udpin:127.0.0.1:14540): the world behind a simulated PX4 or ArduPilot "
                          "(fovmpc.bridges.testvehicle, docs/autopilots.md)")
    s.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4", help="with --mavlink: which autopilot")
    s.add_argument("--plant", choices=("linear", "rotorpy"), default=None, help="with --mavlink: override the plant")
    s.add_argument("--hover-thrust", type=float, default=0.5, metavar="N",
                   help="with --mavlink: the vehicle's true normalised hover thrust (default 0.5)")
    s.add_argument("--cut", default="", metavar="START:DURATION,...",
                   help="with --mavlink: telemetry cuts, s after the vehicle first enters the control mode")
    s.add_argument("--corrupt", default="", metavar="START:DURATION,...",
                   help="with --mavlink: windows of garbage telemetry (NaN, zero quaternions, noise bytes)")
    s.add_argument("--stats", metavar="FILE", help="with --mavlink: write the vehicle's statistics as JSON")
    s.add_argument("--origin-ned", default="0,0,0", metavar="N,E,D",
                   help="with --mavlink: the camera's position in the vehicle's local NED frame, m")
    s.add_argument("--heading", type=float, default=0.0, metavar="RAD",
                   help="with --mavlink: fovmpc's x axis from east, counter-clockwise, rad")
    s.add_argument("--disarmed", action="store_true",
                   help="with --mavlink: start disarmed, held at the initial state until armed")
    s.add_argument("--com-of-loss-t", type=float, default=1.0, metavar="S", help="with --autopilot px4: COM_OF_LOSS_T")
    s.add_argument("--guid-options", type=int, default=8, metavar="BITS",
                   help="with --autopilot ardupilot: GUID_OPTIONS (bit 3, 8: thrust is thrust)")
    s.add_argument("--guid-timeout", type=float, default=3.0, metavar="S",
                   help="with --autopilot ardupilot: GUID_TIMEOUT")
    s.add_argument("--scenario", required=True, metavar="FILE",
                   help="scenario file (as for fovmpc run; its [realtime] table sets rate, physics step, ...)")
    s.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    s.add_argument("--key-file", metavar="FILE", help="bus key (hex or raw bytes); default $FOVMPC_BUS_KEY; none: unsigned")
    s.add_argument("--fault", metavar="SPEC", default="",
                   help="sensor faults KIND@START[:DURATION][=VALUE],... (s of simulated time; fovmpc.realtime.faults)")
    s.add_argument("--clock", choices=CLOCKS, default="realtime",
                   help="realtime: paced by the monotonic clock (default); lockstep: fovmpc run's loop, each step "
                        "waiting for the controller's command (then --duration is s of simulated time)")
    s.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    s.add_argument("--record", metavar="FILE",
                   help="lockstep: write the run's record (fovmpc run's run.npz) to FILE")
    s.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="lockstep: s to wait for the controller's answer to a tick before giving up (default 10)")
    s.add_argument("--camera-node", action="store_true",
                   help="the camera node (fovmpc node camera) renders the [camera]'s frames: publish no fixes, "
                        "trigger it at the camera's rate (lockstep: take its fixes)")
    k = sub.add_parser("camera", help="the camera: frames (rendered or from a video source) -> tag fixes",
                       description="the camera: frames rendered from the simulator's triggers, or read from a "
                                   "cv2.VideoCapture source, searched for the tag; fixes published signed")
    k.add_argument("--lcm", required=True, metavar="URL",
                   help="LCM URL: tcpq://127.0.0.1:PORT (between processes), memq:// or file://")
    k.add_argument("--scenario", required=True, metavar="FILE",
                   help="scenario file with a [camera] table (calibration, tag, rate, latency, render options)")
    k.add_argument("--source", default="render", metavar="SRC",
                   help="render (the simulator's triggers; default), a device index, or a video file")
    k.add_argument("--clock", choices=CLOCKS, default="realtime",
                   help="realtime: publish fixes as frames come (default); lockstep: answer each trigger")
    k.add_argument("--jpeg", action="store_true", help="send every frame as JPEG on FOVMPC_CAMERA")
    k.add_argument("--jpeg-quality", type=int, default=80, metavar="Q", help="JPEG quality 0..100 (default 80)")
    k.add_argument("--fps", type=float, default=None, metavar="HZ",
                   help="a video file's pace (default: the file's rate, else the camera's)")
    k.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    k.add_argument("--seed", type=int, default=None, help="override the scenario's seed (the frames' noise)")
    k.add_argument("--key-file", metavar="FILE", help="bus key (hex or raw bytes); default $FOVMPC_BUS_KEY; none: unsigned")


class _StopFlag:
    """Set by SIGINT / SIGTERM; the node loops poll it at least once a period."""

    def __init__(self) -> None:
        self.stopped = False
        self.signal: int | None = None

    def __call__(self) -> bool:
        return self.stopped

    def handler(self, signum: int, frame: FrameType | None) -> None:
        self.stopped = True
        self.signal = signum

    def install(self) -> None:
        signal.signal(signal.SIGINT, self.handler)
        signal.signal(signal.SIGTERM, self.handler)


MAX_DURATION_S = 86400.0
"""s, the longest ``--duration`` (as ``fovmpc hil``'s): a longer one is a mistake, not a flight."""


def _duration(value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and 0.0 < value <= MAX_DURATION_S):
        raise ValueError(f"--duration must be in (0, {MAX_DURATION_S:g}] s, got {value!r}")
    return value


def existing_file(path: str | None, option: str) -> None:
    """Refuse a file option naming no regular file: one line naming ``option`` and the path."""
    if path is None:
        return
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{option}: no such file: {str(p)!r}")
    if not p.is_file():
        raise ValueError(f"{option}: {str(p)!r} is not a regular file")


def _check_options(args: argparse.Namespace) -> None:
    """The values of the options that the node would otherwise only refuse deep inside (or not at all)."""
    from ..checks import seed as check_seed
    from ..io import check_output_dir

    existing_file(getattr(args, "scenario", None), "--scenario")
    existing_file(getattr(args, "config", None), "--config")
    if getattr(args, "seed", None) is not None:
        check_seed("--seed", args.seed)
    if getattr(args, "record", None):
        check_output_dir(Path(args.record).parent, "--record")
    if getattr(args, "stats", None):
        check_output_dir(Path(args.stats).parent, "--stats")
    if args.node == "controller" and not (math.isfinite(args.phase_ms) and args.phase_ms >= 0.0):
        raise ValueError(f"--phase-ms must be a finite number of ms ≥ 0, got {args.phase_ms!r}")
    if getattr(args, "mavlink", None):
        if not (math.isfinite(args.heading) and abs(args.heading) <= 4 * math.pi):
            raise ValueError(f"--heading must be in [-4π, 4π] rad, got {args.heading!r}")
        for name in ("com_of_loss_t", "guid_timeout"):
            v = getattr(args, name)
            if math.isfinite(v) and v > 3600.0:
                raise ValueError(f"--{name.replace('_', '-')} must be at most 3600 s, got {v!r}")
        if not 0 <= args.guid_options < 2**31:  # an int32 parameter
            raise ValueError(f"--guid-options must be in 0..2^31-1, got {args.guid_options!r}")


def run(args: argparse.Namespace) -> int:
    """Run the chosen node until SIGINT/SIGTERM (or ``--duration``); 0 on a clean stop."""
    duration = _duration(args.duration)
    _check_options(args)
    if getattr(args, "mavlink", None):
        stop = _StopFlag()
        stop.install()
        stats = _run_mavlink_vehicle(args, duration, stop)
        print(f"fovmpc node sim: stopped (ticks={stats.ticks}, setpoints={stats.setpoints}, "
              f"refused_setpoints={stats.refused_setpoints}, bad_packets={stats.bad_packets}, "
              f"time_outside_s={stats.time_outside_s})", file=sys.stderr)
        return 0
    url = check_url(args.lcm)
    stop = _StopFlag()
    stop.install()
    stats: Any
    try:
        stats = _run_node(args, url, duration, stop)
    except (LcmError, LockstepTimeout) as exc:  # no service, a lost connection, a silent controller: one line
        raise CliError(str(exc)) from None
    fields = ", ".join(f"{k}={v}" for k, v in vars(stats).items())
    print(f"fovmpc node {args.node}: stopped ({fields})", file=sys.stderr)
    return 0


def _run_mavlink_vehicle(args: argparse.Namespace, duration: float | None, stop: _StopFlag) -> Any:
    from ..bridges.frames import LocalFrame
    from ..bridges.testvehicle import MavlinkVehicle, VehicleParams, parse_cuts
    from ..realtime.settings import read_text
    from ..runs.scenario import load_scenario

    read_text(args.scenario)  # a missing file: one line naming it
    sc = load_scenario(args.scenario)
    if args.plant is not None:
        sc = sc.with_world(plant=args.plant)
    try:
        origin = tuple(float(x) for x in args.origin_ned.split(","))
    except ValueError:
        raise ValueError(f"--origin-ned: expected N,E,D in m, got {args.origin_ned!r}") from None
    if any(math.isfinite(v) and abs(v) > 1.0e4 for v in origin):
        raise ValueError(f"--origin-ned: each of N,E,D must be within 10 km, got {args.origin_ned!r}")
    params = VehicleParams(autopilot=args.autopilot, hover_thrust=args.hover_thrust, com_of_loss_t=args.com_of_loss_t,
                           guid_options=args.guid_options, guid_timeout=args.guid_timeout,
                           cuts=_cuts(parse_cuts(args.cut), "--cut"),
                           corrupt=_cuts(parse_cuts(args.corrupt), "--corrupt"),
                           frame=LocalFrame(origin, args.heading),  # type: ignore[arg-type]
                           start_armed=not args.disarmed)
    stats = MavlinkVehicle(args.mavlink, sc, params, key=_key(args)).run(stop, duration_s=duration)
    if args.stats:
        stats.write(args.stats)
    return stats


def _cuts(cuts: tuple[tuple[float, float], ...], option: str) -> tuple[tuple[float, float], ...]:
    """``cuts`` whose starts and durations are finite and within :data:`MAX_DURATION_S`."""
    for start, dur in cuts:
        if not (math.isfinite(start) and math.isfinite(dur) and start <= MAX_DURATION_S and dur <= MAX_DURATION_S):
            raise ValueError(f"{option}: START and DURATION must be at most {MAX_DURATION_S:g} s, "
                             f"got {start!r}:{dur!r}")
    return cuts


def _team_controller(args: argparse.Namespace) -> tuple[Any, int]:
    """``--vehicle I`` of a team file (``--config``): vehicle I's controller settings and the team's size."""
    from ..runs.scenario import TeamScenario, load_scenario

    if args.clock != "lockstep":
        raise ValueError("--vehicle needs --clock lockstep (a team's controller nodes run in lockstep)")
    if not args.config:
        raise ValueError("--vehicle needs --config, the team scenario file")
    team = load_scenario(args.config)
    if not isinstance(team, TeamScenario):
        raise ValueError(f"--vehicle: {args.config} is not a team scenario (no [[vehicles]])")
    if not 0 <= args.vehicle < len(team.vehicles):
        raise ValueError(f"--vehicle must be in 0..{len(team.vehicles) - 1} for {team.name!r}, got {args.vehicle!r}")
    return team.vehicle_scenario(args.vehicle).controller, len(team.vehicles)


def _run_team_sim(args: argparse.Namespace, url: str, team: Any, key: bytes | None, duration: float | None,
                  stop: Any) -> Any:
    """``fovmpc node sim`` of a team file (lockstep): the team's record into ``--record DIR`` (each vehicle's
    ``<name>.npz`` and the team's summary ``sim_summary.json``)."""
    from ..io import check_output_dir
    from ..realtime.lockstep import LockstepStopped
    from ..realtime.team_sim import TeamSimNode, TeamSimStats

    if args.clock != "lockstep":
        raise ValueError("--scenario: a team scenario ([[vehicles]]) flies with --clock lockstep")
    if args.fault or args.camera_node:
        raise ValueError("--fault and --camera-node are not supported with a team scenario")
    node = TeamSimNode(url, team, key=key, timeout_s=args.timeout)
    try:
        stats = node.run(stop, duration_s=duration)
    except LockstepStopped:
        return TeamSimStats(steps=0, commands=(), rejected_commands=0, rejected_telemetry=0)
    if args.record and node.record is not None:
        out = Path(args.record)
        check_output_dir(out, "--record")
        node.record.save(out)
        from ..io import atomic_write_json

        summary = node.record.summary()
        summary["lost"] = stats.lost
        atomic_write_json(out / "sim_summary.json", summary, sort_keys=True)
    return stats


def _key(args: argparse.Namespace) -> bytes | None:
    from ..realtime.signing import key_from_env, load_key

    if args.key_file:
        try:
            return load_key(args.key_file)
        except ValueError as exc:
            raise ValueError(f"--key-file: {exc}") from None
    return key_from_env()


def _run_node(args: argparse.Namespace, url: str, duration: float | None, stop: _StopFlag) -> Any:
    key = _key(args)
    if args.node == "camera":
        from ..realtime.camera_node import CameraNode, parse_source
        from ..realtime.settings import read_text
        from ..runs.scenario import load_scenario

        read_text(args.scenario)  # a missing file: one line naming it
        source = parse_source(args.source)
        sc = load_scenario(args.scenario, None if args.seed is None else {"seed": args.seed})
        cam = CameraNode(url, sc, source, key=key, clock=args.clock, jpeg=args.jpeg, jpeg_quality=args.jpeg_quality,
                         fps=args.fps)
        return cam.run(stop, duration_s=duration)
    if args.node == "controller":
        from ..realtime.controller_node import ControllerNode
        from ..realtime.settings import controller_config_from_text, read_text

        text = read_text(args.config) if args.config else ""
        team_size = 1
        if args.vehicle is not None:
            config, team_size = _team_controller(args)
        else:
            config = controller_config_from_text(text, args.config or "config")
        period_ms = 1e3 / config.rate_hz
        if not args.phase_ms < period_ms:
            raise ValueError(f"--phase-ms must be less than one control period ({period_ms:g} ms), "
                             f"got {args.phase_ms!r}")
        node = ControllerNode(url, config, text, phase_s=args.phase_ms * 1e-3, key=key, clock=args.clock,
                              vehicle=args.vehicle, team_size=team_size)
        return node.run(stop, duration_s=duration)
    else:
        from ..realtime.lockstep import LockstepStopped
        from ..realtime.settings import read_text
        from ..realtime.sim_node import SimNode, SimNodeStats
        from ..runs.scenario import TeamScenario, load_scenario

        from ..realtime.faults import parse_faults

        plan = parse_faults(args.fault)
        if plan.bus:
            raise ValueError(f"--fault: the simulator injects sensor faults only, got {plan.bus[0].kind!r}")
        read_text(args.scenario)  # a missing file: one line naming it
        if args.record and args.clock != "lockstep":
            raise ValueError("--record needs --clock lockstep (fovmpc hil records a real-time run from its log)")
        if not (math.isfinite(args.timeout) and 0.0 < args.timeout <= 3600.0):
            raise ValueError(f"--timeout must be in (0, 3600] s, got {args.timeout!r}")
        sc = load_scenario(args.scenario, None if args.seed is None else {"seed": args.seed})
        if isinstance(sc, TeamScenario):
            return _run_team_sim(args, url, sc, key, duration, stop)
        node = SimNode(url, sc, key=key, faults=plan.sensor, clock=args.clock, timeout_s=args.timeout,
                       camera_node=args.camera_node)
        try:
            stats = node.run(stop, duration_s=duration)
        except LockstepStopped:
            return SimNodeStats(steps=0, deadline_misses=0, commands=0, rejected_commands=0, violation_steps=0)
        if args.record and node.record is not None:
            from ..io import check_output_dir

            record = Path(args.record)
            check_output_dir(record.parent, "--record")
            node.record.save(record)
        return stats
