"""``fovmpc replay LOG --out DIR``: re-run the controller on a recorded log, off-line, as fast as possible.

The controller node's telemetry names each tick's inputs (:mod:`fovmpc.realtime.controller_node`): the
tick time, the ``utime`` of the fix, of the IMU sample and of the ground robot's reading it handed to
``Controller.step`` (0: none), and
the arguments of a ``Controller.reset``. The replay rebuilds the controller from the logged
``FOVMPC_CONFIG`` (or ``--config``), feeds it exactly those inputs — the same messages, decoded the same way,
at the same ticks — and compares its commands with the recorded ones. With the same code and configuration
the commands agree to the last bit; ``replay.json`` reports the largest absolute difference.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import messages as msgs
from .logs import Recording
from .settings import controller_config_from_text

__all__ = ["REPLAY_NAME", "ReplayResult", "replay"]

REPLAY_NAME = "replay.json"
_FIELDS = ("roll", "pitch", "yaw_rate", "thrust")


@dataclass(frozen=True)
class ReplayResult:
    """Comparison of replayed and recorded commands for one controller session.

    Attributes
    ----------
    session : int
        µs, the controller session's start.
    ticks : int
        Ticks replayed (telemetry messages of the session).
    compared : int
        Ticks with a recorded command to compare with.
    max_abs_diff : dict
        Largest ``|replayed − recorded|`` per command field (rad, rad, rad/s, m/s²) and of the MPC input
        ``u`` (m/s², against the telemetry).
    max_abs_diff_command : float
        Largest of the four command fields (0 when nothing was compared).
    safe_mode_mismatches : int
        Ticks whose safe-mode flag differs.
    missing_fixes, missing_imu, missing_robot : int
        Inputs named by the telemetry but absent from the log (replayed as None).
    missing_commands : int
        Ticks without a recorded command.
    replay_time_s : float
        Wall time of the replay, s.
    """

    session: int
    ticks: int
    compared: int
    max_abs_diff: dict[str, float]
    max_abs_diff_command: float
    safe_mode_mismatches: int
    missing_fixes: int
    missing_imu: int
    missing_commands: int
    replay_time_s: float
    missing_robot: int = 0

    def __post_init__(self) -> None:
        for name in ("ticks", "compared", "safe_mode_mismatches", "missing_fixes", "missing_imu", "missing_commands",
                     "missing_robot"):
            if getattr(self, name) < 0:
                raise ValueError(f"ReplayResult.{name} must be ≥ 0, got {getattr(self, name)!r}")
        if self.compared > self.ticks:
            raise ValueError(f"ReplayResult.compared ({self.compared}) exceeds ticks ({self.ticks})")


def _diff(a: float, b: float) -> float:
    if math.isnan(a) and math.isnan(b):
        return 0.0
    d = abs(a - b)
    return math.inf if math.isnan(d) else d


def replay(rec: Recording, session: int | None = None, config_text: str | None = None) -> ReplayResult:
    """Replay one controller session of ``rec``.

    Parameters
    ----------
    rec : Recording
    session : int, optional
        Default: the first session in the log.
    config_text : str, optional
        Controller settings (TOML text); default: the session's logged ``FOVMPC_CONFIG``.

    Raises
    ------
    ValueError
        No telemetry, an unknown session, or no configuration for it.
    """
    from ..controller import Controller

    sessions = rec.sessions()
    if not sessions:
        raise ValueError("the log has no controller telemetry (FOVMPC_TELEMETRY) to replay")
    if session is None:
        session = sessions[0]
    if session not in sessions:
        raise ValueError(f"no controller session {session} in the log; sessions: {sessions}")
    if config_text is None:
        cfgs = [c for c in rec.configs if c.session == session]
        if not cfgs:
            raise ValueError(f"the log has no FOVMPC_CONFIG of session {session}; pass --config")
        config_text = cfgs[0].toml
    config = controller_config_from_text(config_text, "logged config")
    ticks = sorted((t for t in rec.telemetry if t.session == session), key=lambda t: t.tick)
    commands = {c.tick: c for c in rec.commands if c.session == session}

    ctl = Controller(config)
    worst = dict.fromkeys((*_FIELDS, "u"), 0.0)
    compared = safe_mismatch = miss_fix = miss_imu = miss_cmd = miss_robot = 0
    start = time.perf_counter()
    for t in ticks:
        if t.reset:
            ctl.reset(np.array(t.reset_position, dtype=float), np.array(t.reset_velocity, dtype=float))
        fix = imu = None
        if t.fix_utime:
            m = rec.fixes.get(t.fix_utime)
            miss_fix += int(m is None)
            fix = None if m is None else msgs.fix_from_lcm(m)
        if t.imu_utime:
            m2 = rec.imus.get(t.imu_utime)
            miss_imu += int(m2 is None)
            imu = None if m2 is None else msgs.imu_from_lcm(m2)
        robot = None
        if t.robot_utime:
            m3 = rec.robots.get(t.robot_utime)
            miss_robot += int(m3 is None)
            robot = None if m3 is None else msgs.robot_from_lcm(m3)
        out = ctl.step(msgs.utime_to_s(t.tick_utime), fix, imu, robot)
        for i in range(3):
            worst["u"] = max(worst["u"], _diff(float(out.u[i]), float(t.u[i])))
        cmd = commands.get(t.tick)
        if cmd is None:
            miss_cmd += 1
            continue
        compared += 1
        got = msgs.command_to_lcm(out.command, msgs.CommandInfo(utime=0, fix_utime=0, tick=0))
        for name in _FIELDS:
            worst[name] = max(worst[name], _diff(float(getattr(got, name)), float(getattr(cmd, name))))
        safe_mismatch += int(bool(out.safe_mode) != bool(cmd.safe_mode))
    elapsed = time.perf_counter() - start
    return ReplayResult(
        session=int(session),
        ticks=len(ticks),
        compared=compared,
        max_abs_diff=worst,
        max_abs_diff_command=max(worst[n] for n in _FIELDS),
        safe_mode_mismatches=safe_mismatch,
        missing_fixes=miss_fix,
        missing_imu=miss_imu,
        missing_commands=miss_cmd,
        replay_time_s=elapsed,
        missing_robot=miss_robot,
    )
