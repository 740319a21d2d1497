"""``fovmpc fly``: fly a scenario's controller on a PX4 or ArduPilot vehicle over MAVLink, or a Crazyflie over
cflib (``docs/autopilots.md``).

``fovmpc fly --autopilot px4|ardupilot --link URL --scenario FILE [--duration S] [--arm] [--out DIR]``: the link
URL as pymavlink takes it (default ``udpout:127.0.0.1:14540``, loopback); the scenario's controller flies, the
vehicle's own telemetry is the world. Writes ``DIR/run.npz`` (the :class:`~fovmpc.runs.log.RunLog` of
``fovmpc run``) and ``DIR/summary.json`` (the same keys, plus ``bridge``: setpoint rate, command latency p50/p99,
failsafe transitions). Exit status 0 when the flight ran its duration, 1 with a one-line reason when it ended
early (the vehicle refused the mode, left it, or the telemetry was lost and a land was sent), 2 when it never
started (no heartbeat, no telemetry, bad arguments, or the first fixes outside the field of view). With the
``lcm`` extra it also writes ``DIR/fly.lcmlog`` (the hil's channels: :mod:`fovmpc.bridges.lcmlog`) for
``fovmpc replay``, ``animate`` and ``export --mcap``. ``--robot-lcm URL`` takes the camera's pose from the robot's
``robot_state_t`` (:mod:`fovmpc.bridges.robot`). ``--autopilot crazyflie --link radio://…`` flies a Crazyflie
through cflib with its fixes from ``--position-lcm URL`` (:class:`fovmpc.bridges.crazyflie.CrazyflieLink`).
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import signal
import sys
from pathlib import Path
from typing import Any

from . import CliError

__all__ = ["add_arguments", "run"]

DEFAULT_LINK = "udpout:127.0.0.1:14540"


def _triple(text: str) -> tuple[float, float, float]:
    try:
        a, b, c = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E,D in m, got {text!r}") from None
    return a, b, c


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--autopilot", required=True, choices=("px4", "ardupilot", "crazyflie"))
    p.add_argument("--link", default=DEFAULT_LINK, metavar="URL",
                   help=f"pymavlink URL (udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, serial); "
                        f"default {DEFAULT_LINK}")
    p.add_argument("--scenario", required=True, type=Path, metavar="FILE", help="scenario file: its controller flies")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="s of control in the control mode (default: the scenario's duration)")
    p.add_argument("--arm", action="store_true", help="arm the vehicle once in the control mode (never without it)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default out/fly-<scenario>)")
    p.add_argument("--hover-thrust", type=float, default=None, metavar="N",
                   help="configured normalised hover thrust (the online estimate starts here); default 0.5, on a "
                        "Crazyflie the calibrated force fraction of --cf-mass")
    p.add_argument("--timeout", type=float, default=0.1, metavar="S",
                   help="telemetry age before braking (level, estimated hover thrust); default 0.1 s")
    p.add_argument("--land-after", type=float, default=2.0, metavar="S",
                   help="telemetry age before MAV_CMD_NAV_LAND; default 2 s")
    p.add_argument("--origin-ned", type=_triple, default=(0.0, 0.0, 0.0), metavar="N,E,D",
                   help="the camera's position in the autopilot's local NED frame, m; default 0,0,0")
    p.add_argument("--heading", type=float, default=0.0, metavar="RAD",
                   help="fovmpc's x axis from east, counter-clockwise, rad; default 0 (ENU)")
    p.add_argument("--target-system", type=int, default=1, metavar="ID", help="the autopilot's system id; default 1")
    p.add_argument("--key-file", metavar="FILE", help="MAVLink 2 signing key (32 bytes, hex or raw)")
    p.add_argument("--telemetry", choices=("local_position_ned", "odometry"), default="local_position_ned",
                   help="pose source: LOCAL_POSITION_NED + ATTITUDE_QUATERNION (default) or ODOMETRY")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S", help="s to wait for a heartbeat")
    p.add_argument("--robot-lcm", metavar="URL", default=None,
                   help="take the camera's pose from the robot's robot_state_t (FOVMPC_ROBOT) on this LCM bus "
                        "(an explicit tcpq://127.0.0.1:PORT or memq:// URL) instead of --origin-ned/--heading")
    p.add_argument("--robot-timeout", type=float, default=0.25, metavar="S",
                   help="robot-state age before braking (with --robot-lcm); default 0.25 s")
    p.add_argument("--start-margin", type=float, default=0.1, metavar="M",
                   help="the first position fixes must lie this far inside the field of view, else fly refuses "
                        "before any setpoint; default 0.1 m")
    p.add_argument("--position-lcm", metavar="URL", default=None,
                   help="--autopilot crazyflie: the position fixes (FOVMPC_POSITION, position_fix_t) on this LCM bus "
                        "(an explicit tcpq://127.0.0.1:PORT or memq:// URL): the robot's camera node or motion capture")
    p.add_argument("--cf-mass", type=float, default=0.027, metavar="KG",
                   help="--autopilot crazyflie: take-off mass for the thrust map's start; default 0.027 kg")
    p.add_argument("--no-lcm-log", action="store_true",
                   help="do not write DIR/fly.lcmlog (the flight's LCM log, for replay, animate and export --mcap; "
                        "written by default when the lcm extra is installed)")


def _crazyflie_link(args: argparse.Namespace, position_url: str | None, frame: Any) -> Any:
    """Connect to the Crazyflie (cflib's ``SyncCrazyflie``: the radio link and the TOC download) and build the
    :class:`~fovmpc.bridges.crazyflie.CrazyflieLink` (raises :class:`CliError` in one line when it cannot)."""
    from ..bridges.crazyflie import CrazyflieLink, CrazyflieThrust, cflib_modules
    from ..bridges.robot import PositionSource
    from ..lazy import optional_import
    from ..realtime.transport import LcmError

    crtp = optional_import("cflib.crtp", "crazyflie", "the Crazyflie bridge")
    Crazyflie, SyncCrazyflie, _ = cflib_modules()
    try:
        positions = PositionSource(str(position_url))
    except LcmError as exc:
        raise CliError(f"--position-lcm: {exc}") from None
    crtp.init_drivers()
    scf = SyncCrazyflie(args.link, cf=Crazyflie(rw_cache=None))
    quiet = logging.NullHandler()  # cflib logs a failed connection with its traceback: the one line below says it
    logging.getLogger("cflib").addHandler(quiet)
    try:
        scf.open_link()
    except Exception as exc:  # no radio, no answer: one line
        positions.close()
        said = (str(exc).strip().splitlines() or [type(exc).__name__])[0]  # cflib appends its traceback
        raise CliError(f"cannot connect to the Crazyflie at {args.link}: {said}") from None
    finally:
        logging.getLogger("cflib").removeHandler(quiet)
    link = CrazyflieLink(scf.cf, positions, frame, url=args.link, thrust=CrazyflieThrust(mass_kg=args.cf_mass))
    inner_close = link.close

    def close() -> None:
        inner_close()
        positions.close()
        scf.close_link()

    link.close = close  # type: ignore[method-assign]
    return link


def run(args: argparse.Namespace) -> int:
    from ..bridges.fly import FlightSession, FlyConfig, FlyError
    from ..bridges.frames import LocalFrame
    from ..bridges.lcmlog import LOG_NAME
    from ..bridges.mavlink import MavlinkConfig, MavlinkLink
    from ..io import atomic_write_json, check_output_dir, mark_incomplete
    from ..runs.scenario import load_scenario

    from ..realtime.transport import check_url

    crazyflie = args.autopilot == "crazyflie"
    position_url = None
    if crazyflie:
        if not str(args.link).startswith(("radio://", "usb://")):
            raise CliError(f"--autopilot crazyflie needs a cflib URI as --link (radio://0/80/2M/E7E7E7E7E7, "
                           f"usb://0), got {args.link!r}")
        if args.position_lcm is None:
            raise CliError("--autopilot crazyflie needs --position-lcm URL: the Crazyflie reports no position over "
                           "the radio (fixes come from FOVMPC_POSITION on that LCM bus)")
        position_url = check_url(args.position_lcm)
    elif args.position_lcm is not None:
        raise CliError(f"--position-lcm is for --autopilot crazyflie (the {args.autopilot} reports its position)")
    sc = load_scenario(args.scenario)
    duration = sc.duration if args.duration is None else args.duration
    if not duration > 0:
        raise ValueError(f"--duration must be positive, got {args.duration!r}")
    key = None
    if args.key_file:
        from ..realtime.signing import load_key

        key = load_key(args.key_file)
    hover = args.hover_thrust
    if hover is None:
        if crazyflie:
            from ..bridges.crazyflie import CrazyflieThrust

            hover = round(CrazyflieThrust(mass_kg=args.cf_mass).hover_fraction, 4)
        else:
            hover = 0.5
    cfg = FlyConfig(hover_thrust=hover, timeout_s=args.timeout, land_after_s=args.land_after,
                    arm=args.arm, frame=LocalFrame(args.origin_ned, args.heading),
                    connect_timeout_s=args.connect_timeout, start_margin_m=args.start_margin,
                    robot_timeout_s=args.robot_timeout)
    robot_url = None if args.robot_lcm is None else check_url(args.robot_lcm)
    out: Path = args.out if args.out is not None else Path("out") / f"fly-{sc.name}"
    out = check_output_dir(out)
    holder: dict[str, Any] = {}
    if crazyflie:
        link = _crazyflie_link(args, position_url, lambda: holder["session"].frame)
    else:
        link = MavlinkLink(args.link, MavlinkConfig(autopilot=args.autopilot, target_system=args.target_system,
                                                  key=key, position_source=args.telemetry))
    stopped = {"flag": False}

    def handler(signum: int, frame: object) -> None:
        stopped["flag"] = True

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    robot = None
    try:
        if robot_url is not None:
            from ..bridges.robot import RobotFrame
            from ..realtime.transport import LcmError

            try:
                robot = RobotFrame(robot_url)
            except LcmError as exc:
                raise CliError(f"--robot-lcm: {exc}") from None
        log_path = None
        if not args.no_lcm_log:
            if importlib.util.find_spec("lcm") is None:
                print("fovmpc fly: no LCM log (pip install 'fovmpc[lcm]' to write one)", file=sys.stderr)
            else:
                log_path = out / LOG_NAME
        session = holder["session"] = FlightSession(link, sc, cfg, log_path=log_path,
                                                    config_text=args.scenario.read_text(), robot=robot)
        try:
            result = session.fly(duration, stop=lambda: stopped["flag"])
        except FlyError as exc:
            raise CliError(str(exc)) from None
    finally:
        link.close()
        if robot is not None:
            robot.close()
    mark_incomplete(out / "summary.json")
    result.log.save(out / "run.npz")
    atomic_write_json(out / "summary.json", result.summary, sort_keys=True)
    s, b = result.summary, result.summary["bridge"]
    print(f"fovmpc fly: {sc.name} on {args.autopilot} ({args.link}), {s['steps']} controlled steps")
    print(f"  steps outside the field of view: {s['violation_steps']}    setpoints: {b['setpoint_rate_hz']} Hz "
          f"({100 * b['setpoint_rate_fraction']:.1f} % of {b['control_rate_hz']:g} Hz)")
    print(f"  command latency p50 {b['command_latency_p50_ms']} ms, p99 {b['command_latency_p99_ms']} ms; hover thrust "
          f"{b['hover_thrust_estimate']} (configured {b['hover_thrust_configured']})")
    print(f"  failsafe transitions: {len(b['failsafe']['transitions'])}; rejected input: {b['rejected_input']}")
    print(f"  wrote {out}/")
    if result.reason is not None:
        print(f"fovmpc fly: {result.reason}", file=sys.stderr)
        return 1
    return 0
