"""LCM logs of this package: an in-process recorder, a reader, the run record and the summary.

The recorder (:class:`LogRecorder`) writes every message it receives to an LCM event log
(:class:`lcm.EventLog`), stamped with the receive time in µs of the host's monotonic clock (the time base
of every ``utime`` in the messages). :func:`read_log` decodes such a log; :func:`run_log` turns it into the
same :class:`~fovmpc.runs.log.RunLog` the offline runs write (one row per controller tick, built from the
truth, fix, command and telemetry channels); :func:`summarize` is ``RunLog.summary()`` (the keys of
``fovmpc run``, documented in :mod:`fovmpc.runs.log`) plus the real-time-only numbers under ``realtime``:

================================ ==========================================================================
``realtime`` key                 meaning
================================ ==========================================================================
``commands``, ``ticks``          ticks with a command of the controller's, telemetry messages recorded
``commands_on_wire``             every command message in the log (a third party's spoofed, forged or
                                 replayed ones too: the log records the bus, not what the vehicle applied)
``controller_sessions``          controller processes seen (a restart is a new session)
``deadline_misses``              the controller's own count, summed over sessions
``deadline_miss_fraction``       ``deadline_misses / ticks``
``period_jitter_ms_p99``/``max`` ``|Δt − T|`` between consecutive ticks' command publications, ms
``latency_ms_p50``/``p99``/``max`` fix time stamp → command published, ms
``fix_transport_ms_p99``         fix time stamp → received by the controller, ms
``release_delay_ms_p99``         controller tick release → start, ms
``step_time_ms_p99``             ``Controller.step`` wall time, ms
``sim_steps``                    simulator steps (truth messages)
``sim_violation_steps``          simulator steps whose true position is not strictly inside
``sim_deadline_misses``          the simulator's own count
``rejected``                     what each node refused: ``controller`` (its counters), ``sim_commands``,
                                 ``sim_telemetry`` (lockstep: controller telemetry refused by the
                                 simulator), ``log_undecodable``, ``log_refused`` (signed channels'
                                 messages that did not verify with the run's key, left out of the record)
``fixes``, ``fixes_used``        fixes recorded, and those the controller consumed
``imu_samples``, ``messages``    IMU samples; events per channel
``robot``                        with a driving ground robot: ``messages`` (readings recorded), ``received``
                                 and ``used`` by the controller, ``rejected_on_arrival`` by reason
                                 (``decode``, ``nonfinite``, ``range``, ``future``, ``signature``),
                                 ``refused_by_controller`` by reason (``nonfinite``, ``time``, ``jump``,
                                 ``plan``), ``regime_ticks`` (``none``, ``live``, ``odometry``, ``stale``),
                                 ``odometry_s``/``stale_s`` (time without fresh readings: extrapolating,
                                 braking), ``age_ms_p99``/``max`` of the last accepted reading at a tick
================================ ==========================================================================
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Iterable
from typing import Any

import numpy as np

from ..config import FieldOfView, MPCConfig
from ..constraints import barrier_of
from ..lazy import optional_import
from ..controller import ControllerConfig, Regime
from ..model import NX, POS, VEL
from ..runs.log import RunInfo, RunLog
from ..runs.scenario import Scenario
from ..sensors.camera import camera_frame
from . import fovmpc_lcm as lcmt
from . import messages as msgs
from .signing import SIGNED_CHANNELS, Verifier

__all__ = ["LogRecorder", "Recording", "fault_windows", "read_log", "run_log", "summarize"]


class LogRecorder:
    """Write every message received on a :class:`~fovmpc.realtime.transport.Bus` to an LCM log.

    Parameters
    ----------
    path : path
        Log file (overwritten).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        lcm = optional_import("lcm", "lcm", "LCM logs")
        self.path = Path(path)
        self._log: Any = lcm.EventLog(str(self.path), "w", overwrite=True)
        self.counts: dict[str, int] = {}

    def __call__(self, channel: str, data: bytes) -> None:
        """LCM callback: record one message."""
        if self._log is None:
            return
        self._log.write_event(msgs.monotonic_utime(), channel, data)
        self.counts[channel] = self.counts.get(channel, 0) + 1

    def close(self) -> None:
        """Flush and close the log (idempotent)."""
        if self._log is not None:
            self._log.close()
            self._log = None


@dataclass(frozen=True)
class Recording:
    """The decoded messages of one log, in log order.

    Attributes
    ----------
    fixes : dict
        ``utime → position_fix_t``.
    imus : dict
        ``utime → imu_t``.
    robots : dict
        ``utime → robot_state_t`` (the driving ground robot's readings).
    commands, telemetry, truth, configs : list
        The messages of each channel.
    counts : dict
        Events per channel (unknown channels included).
    duplicate_stamps : int
        Fixes, IMU samples or robot readings whose ``utime`` an earlier one already had (the later one is kept).
    undecodable : dict
        Events of this package's channels that did not decode as their channel's type (skipped), per
        channel.
    refused : dict
        Events of the signed channels left out because their signature did not verify with the run's key
        (unsigned, forged, replayed: a third party's), per channel (:func:`read_log` with ``key``).
    """

    fixes: dict[int, lcmt.position_fix_t] = field(default_factory=dict)
    imus: dict[int, lcmt.imu_t] = field(default_factory=dict)
    robots: dict[int, lcmt.robot_state_t] = field(default_factory=dict)
    commands: list[lcmt.attitude_command_t] = field(default_factory=list)
    telemetry: list[lcmt.controller_telemetry_t] = field(default_factory=list)
    truth: list[lcmt.sim_truth_t] = field(default_factory=list)
    configs: list[lcmt.controller_config_t] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    duplicate_stamps: int = 0
    undecodable: dict[str, int] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.duplicate_stamps < 0:
            raise ValueError(f"Recording.duplicate_stamps must be ≥ 0, got {self.duplicate_stamps!r}")

    @classmethod
    def of_messages(cls, messages: Iterable[Any], counts: dict[str, int] | None = None,
                    undecodable: dict[str, int] | None = None) -> Recording:
        """The recording of decoded ``messages`` in log order, sorted by their type (messages of other types
        are left out; a fix or IMU sample whose ``utime`` an earlier one had replaces it and is counted in
        :attr:`duplicate_stamps`)."""
        rec = cls(counts=dict(counts or {}), undecodable=dict(undecodable or {}))
        stamped = {lcmt.position_fix_t: rec.fixes, lcmt.imu_t: rec.imus, lcmt.robot_state_t: rec.robots}
        listed = {lcmt.attitude_command_t: rec.commands, lcmt.controller_telemetry_t: rec.telemetry,
                  lcmt.sim_truth_t: rec.truth, lcmt.controller_config_t: rec.configs}
        duplicates = 0
        for m in messages:
            by_stamp = stamped.get(type(m))
            if by_stamp is not None:
                duplicates += int(m.utime in by_stamp)
                by_stamp[m.utime] = m
            elif type(m) in listed:
                listed[type(m)].append(m)
        return dataclasses.replace(rec, duplicate_stamps=duplicates)

    def sessions(self) -> list[int]:
        """Controller sessions (start ``utime``) in order of their first telemetry."""
        out: list[int] = []
        for t in self.telemetry:
            if t.session not in out:
                out.append(t.session)
        return out


def read_log(path: str | os.PathLike[str], key: bytes | None = None) -> Recording:
    """Decode an LCM log of this package's channels (other channels are only counted).

    A message that does not decode as its channel's type (random bytes, a truncated payload, another
    type) is skipped and counted in :attr:`Recording.undecodable`; a log cut off mid-event (a killed
    recorder) ends at its last complete event. With the run's bus ``key``, a message of a signed channel
    whose signature does not verify (unsigned, forged, or a replay: its sequence not above its sender's last,
    in log order; time stamps are not checked) is left out and counted in :attr:`Recording.refused`, so a third
    party's telemetry or commands on the bus never enter the run's record.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not a regular file, or not an LCM log.
    """
    lcm = optional_import("lcm", "lcm", "LCM logs")
    from ..io import check_input_file

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no such log: {p}")
    check_input_file(p, "LOG", max_bytes=1 << 40)
    counts: dict[str, int] = {}
    decoded: list[Any] = []
    try:
        log = lcm.EventLog(str(p), "r")
    except (OSError, ValueError) as exc:
        raise ValueError(f"{p}: not an LCM log ({exc})") from None
    bad = msgs.Rejections()
    refused: dict[str, int] = {}
    verifier = None if key is None else Verifier(key, max_skew_us=None)
    try:
        for ev in log:
            ch = ev.channel
            counts[ch] = counts.get(ch, 0) + 1
            if ch not in msgs.CHANNEL_TYPES:
                continue
            try:
                m = msgs.decode(ch, ev.data)
            except msgs.DECODE_ERRORS:
                bad.add(ch, "decode")
                continue
            if verifier is not None and msgs.base_channel(ch) in SIGNED_CHANNELS and verifier.check(ch, m) is not None:
                refused[ch] = refused.get(ch, 0) + 1
                continue
            decoded.append(m)
    finally:
        log.close()
    rec = Recording.of_messages(decoded, counts, {ch: bad.total(ch) for ch in bad.by_channel})
    return dataclasses.replace(rec, refused=dict(sorted(refused.items())))


def _pct(values: list[float] | np.ndarray, q: float) -> float | None:
    a = np.asarray(values, dtype=float)
    return None if a.size == 0 else float(np.percentile(a, q))


def _controller_config(rec: Recording) -> Any:
    """The controller's configuration as logged on ``FOVMPC_CONFIG`` (none logged: the defaults)."""
    from .settings import controller_config_from_text

    return controller_config_from_text(rec.configs[-1].toml if rec.configs else "", "logged config")


def run_log(rec: Recording, scenario: Scenario | None = None, config: ControllerConfig | None = None) -> RunLog:
    """The recording as a :class:`~fovmpc.runs.log.RunLog`: one row per controller tick (all sessions, in
    log order).

    Each tick's true state is the newest simulator truth at or before the tick's release; ``margin_m`` and
    ``barrier`` use the next truth after it (the state the command flew to), as offline. ``measured`` is the
    fix the tick consumed, ``command`` the tick's recorded command (NaN when lost), ``mpc_state`` NaN (not
    recorded). The metadata comes from the logged controller configuration; the scenario's name, seed and
    push times from ``scenario`` (the simulator's; default: name ``"hil"``, seed 0, no pushes). The plant is
    ``"rotorpy"``: the simulator node flies RotorPy.

    With a driving ground robot (truth messages with ``has_robot``), ``margin_m`` and ``barrier`` are in the
    moving camera frame (the position after the tick seen from the robot at that time), and the log has the
    robot columns of an offline robot run (``camera_position``, ``camera_heading``, ``robot_position``,
    ``reference_position`` at each tick), so its summary has ``tracking_rms_m``.

    ``config`` is the logged controller configuration already parsed (default: parsed from the recording's last
    ``FOVMPC_CONFIG``), for a caller that makes many run logs of one run (the live view).

    Raises
    ------
    ValueError
        The recording has no telemetry or no truth.
    """
    if not rec.telemetry or not rec.truth:
        raise ValueError("the recording needs controller telemetry and simulator truth to make a run log")
    cfg = _controller_config(rec) if config is None else config
    m = cfg.mpc
    tele = list(rec.telemetry)
    n = len(tele)
    truth = sorted(rec.truth, key=lambda t: t.utime)
    tu = np.array([t.utime for t in truth], dtype=np.int64)
    tp = np.array([t.position for t in truth], dtype=float).reshape(-1, 3)
    tv = np.array([t.velocity for t in truth], dtype=float).reshape(-1, 3)
    ticks = np.array([t.tick_utime for t in tele], dtype=np.int64)
    now = np.clip(np.searchsorted(tu, ticks, side="right") - 1, 0, tu.size - 1)
    after = np.clip(now + 1, 0, tu.size - 1)
    commands = {(c.session, c.tick): c for c in rec.commands}
    measured = np.full((n, 3), np.nan)
    command = np.full((n, 4), np.nan)
    for k, t in enumerate(tele):
        fix = rec.fixes.get(t.fix_utime) if t.fix_utime else None
        if fix is not None:
            measured[k] = fix.position
        c = commands.get((t.session, t.tick))
        if c is not None:
            command[k] = (c.roll, c.pitch, c.yaw_rate, c.thrust)
    u = np.array([t.u for t in tele], dtype=float).reshape(-1, 3)
    dist = np.array([t.disturbance for t in tele], dtype=float).reshape(-1, NX)
    seen = _seen(truth, tp)
    extra: dict[str, Any] = {}
    if any(t.has_robot for t in truth):
        extra = {"camera_position": np.array([t.camera_position for t in truth], dtype=float).reshape(-1, 3)[now],
                 "camera_heading": np.array([t.camera_heading for t in truth], dtype=float)[now],
                 "robot_position": np.array([t.robot_position for t in truth], dtype=float).reshape(-1, 3)[now],
                 "reference_position": np.array([t.reference_position for t in truth],
                                                dtype=float).reshape(-1, 3)[now]}
    x_after = np.zeros((n, NX))
    x_after[:, POS] = seen[after] - m.reference
    info = RunInfo(fov=m.fov, control_dt=cfg.period_s, model_dt=m.dt, estimator=cfg.use_estimator,
                   plant="linear" if scenario is not None and scenario.plant == "linear" else "rotorpy",
                   scenario="hil" if scenario is None else scenario.name,
                   seed=0 if scenario is None else scenario.seed)
    return RunLog(
        time=(ticks - ticks[0]) * 1e-6,
        true_position=tp[now],
        true_velocity=tv[now],
        measured=measured,
        estimate_position=np.array([t.position_estimate for t in tele], dtype=float).reshape(-1, 3),
        estimate_velocity=np.array([t.velocity_estimate for t in tele], dtype=float).reshape(-1, 3),
        mpc_state=np.full((n, NX), np.nan),
        input=u,
        command=command,
        disturbance_estimate=dist[:, VEL] / m.dt,
        status=np.array([t.solver_status for t in tele], dtype=np.int64),
        iterations=np.array([t.iterations for t in tele], dtype=np.int64),
        solve_time_s=np.array([t.solve_time_us for t in tele], dtype=float) * 1e-6,
        barrier=np.asarray(barrier_of(m, x_after, u), dtype=float),
        fallback=np.array([bool(t.fallback) for t in tele], dtype=bool),
        safe_mode=np.array([bool(t.safe_mode) for t in tele], dtype=bool),
        regime=np.array([int(t.regime) for t in tele], dtype=np.int64),
        margin_m=np.asarray(m.fov.margin(seen[after]), dtype=float),
        info=info,
        events=() if scenario is None else tuple(p.time for p in scenario.pushes),
        **extra,
    )


def _seen(truth: list[lcmt.sim_truth_t], positions: np.ndarray) -> np.ndarray:
    """m, the true positions (K, 3) in the camera frame: as they are without a robot, else seen from the robot's
    camera at the same instant (``R_z(θ)ᵀ (p − p_c)``)."""
    out = np.array(positions, dtype=float, copy=True)
    for k, t in enumerate(truth):
        if t.has_robot:
            out[k] = camera_frame(out[k], np.array(t.camera_position, dtype=float), float(t.camera_heading))
    return out


def summarize(rec: Recording, scenario: Scenario | None = None, log: RunLog | None = None) -> dict[str, Any]:
    """``log.summary()`` (default ``run_log(rec, scenario)``) plus the real-time numbers under ``realtime``
    (module docstring).

    Parameters
    ----------
    rec : Recording
    scenario : Scenario, optional
        The simulator's scenario (for the run's metadata).
    log : RunLog, optional
        The run's record when the simulator made it (a lockstep run: ``fovmpc run``'s record).
    """
    log = run_log(rec, scenario) if log is None else log
    fov = log.info.fov
    rate = rec.configs[-1].rate_hz if rec.configs else 100.0
    period_us = 1e6 / rate
    misses = 0
    for s in rec.sessions():
        tele = [t for t in rec.telemetry if t.session == s]
        misses += max(t.deadline_misses for t in tele)
    # period jitter and latency from the commands, per session
    jitter: list[float] = []
    latency: list[float] = []
    by_session: dict[int, list[lcmt.attitude_command_t]] = {}
    for c in rec.commands:
        by_session.setdefault(c.session, []).append(c)
        if c.fix_utime > 0:
            latency.append((c.utime - c.fix_utime) * 1e-3)
    for cmds in by_session.values():
        cmds = sorted(cmds, key=lambda c: c.tick)
        for a, b in zip(cmds, cmds[1:]):
            if b.tick == a.tick + 1:
                jitter.append(abs((b.utime - a.utime) - period_us) * 1e-3)
    positions = _seen(rec.truth, np.array([t.position for t in rec.truth], dtype=float).reshape(-1, 3))
    inside = np.asarray(fov.contains(positions), dtype=bool)
    used_fixes = {t.fix_utime for t in rec.telemetry if t.fix_utime}
    realtime = {
        # a tick's command is the one its controller published for it (session, tick): a spoofer on the bus
        # adds messages to the log, not commands to the controller's count
        "commands": len({(c.session, c.tick) for c in rec.commands} & {(t.session, t.tick) for t in rec.telemetry}),
        "commands_on_wire": len(rec.commands),
        "ticks": len(rec.telemetry),
        "controller_sessions": len(rec.sessions()),
        "deadline_misses": int(misses),
        "deadline_miss_fraction": misses / len(rec.telemetry),
        "period_jitter_ms_p99": _pct(jitter, 99),
        "period_jitter_ms_max": max(jitter) if jitter else None,
        "latency_ms_p50": _pct(latency, 50),
        "latency_ms_p99": _pct(latency, 99),
        "latency_ms_max": max(latency) if latency else None,
        "fix_transport_ms_p99": _pct(
            [(t.fix_receive_utime - t.fix_utime) * 1e-3 for t in rec.telemetry if t.fix_utime and t.fix_receive_utime], 99
        ),
        "release_delay_ms_p99": _pct([t.release_delay_us * 1e-3 for t in rec.telemetry], 99),
        "step_time_ms_p99": _pct([t.step_time_us * 1e-3 for t in rec.telemetry], 99),
        "sim_steps": len(rec.truth),
        "sim_violation_steps": int((~inside).sum()),
        "sim_deadline_misses": int(max((t.deadline_misses for t in rec.truth), default=0)),
        "fixes": len(rec.fixes),
        "fixes_used": len(used_fixes & set(rec.fixes)),
        "imu_samples": len(rec.imus),
        "messages": dict(sorted(rec.counts.items())),
        "rejected": _rejected(rec),
        "failsafe_steps": int(sum(1 for t in rec.truth if t.failsafe)),
        "regime_ticks": _regime_ticks(rec),
        "clipped_ticks": int(sum(bool(t.clipped) for t in rec.telemetry)),
    }
    if rec.robots or any(t.robot_received for t in rec.telemetry):
        realtime["robot"] = _robot(rec, 1.0 / rate)
    return {**log.summary(), "realtime": realtime}


def _robot(rec: Recording, period_s: float) -> dict[str, Any]:
    """The ground robot's messages (the ``realtime.robot`` block, module docstring)."""
    from ..estimation.moving_reference import RobotRegime
    from .controller_node import ROBOT_COUNTS

    counts = dict.fromkeys(ROBOT_COUNTS, 0)
    for s in rec.sessions():
        last = max((t for t in rec.telemetry if t.session == s), key=lambda t: t.tick)
        for name in ROBOT_COUNTS:
            counts[name] += int(getattr(last, name))
    regimes = [int(t.robot_regime) for t in rec.telemetry]
    ticks = {r.name.lower(): regimes.count(int(r)) for r in RobotRegime}
    ages = [t.robot_age * 1e3 for t in rec.telemetry if np.isfinite(t.robot_age)]
    used = {t.robot_utime for t in rec.telemetry if t.robot_utime}
    prefix_a, prefix_c = "robot_rejected_", "robot_refused_"
    return {
        "messages": len(rec.robots),
        "received": counts["robot_received"],
        "used": len(used & set(rec.robots)),
        "rejected_on_arrival": {k[len(prefix_a):]: v for k, v in counts.items() if k.startswith(prefix_a)},
        "refused_by_controller": {k[len(prefix_c):]: v for k, v in counts.items() if k.startswith(prefix_c)},
        "regime_ticks": ticks,
        "odometry_s": ticks["odometry"] * period_s,
        "stale_s": ticks["stale"] * period_s,
        "age_ms_p99": _pct(ages, 99),
        "age_ms_max": max(ages) if ages else None,
    }


def _regime_ticks(rec: Recording) -> dict[str, int]:
    """Controller ticks per regime (:class:`~fovmpc.controller.Regime`, from the telemetry), by lower-case
    name; a value no regime has counts as ``"unknown"``."""
    counts = {r.name.lower(): 0 for r in Regime}
    names = {int(r): r.name.lower() for r in Regime}
    for t in rec.telemetry:
        name = names.get(int(t.regime), "unknown")
        counts[name] = counts.get(name, 0) + 1
    return counts


_TELEMETRY_COUNTS = ("rejected_fix", "rejected_imu", "gated_fix", "gated_imu", "reacquisitions", "coalesced")


def _rejected(rec: Recording) -> dict[str, Any]:
    """What each node refused: the controller's counters (last telemetry of each session, summed), the
    simulator's refused commands (its last truth message per run), and what did not decode in the log."""
    ctl = dict.fromkeys(_TELEMETRY_COUNTS, 0)
    for s in rec.sessions():
        last = max((t for t in rec.telemetry if t.session == s), key=lambda t: t.tick)
        for name in _TELEMETRY_COUNTS:
            ctl[name] += int(getattr(last, name))
    sim = tele = 0
    prev = None
    for tr in rec.truth:  # a restarted simulator counts from 0 again
        if prev is not None and tr.step < prev.step:
            sim += int(prev.commands_rejected)
            tele += int(prev.telemetry_rejected)
        prev = tr
    if prev is not None:
        sim += int(prev.commands_rejected)
        tele += int(prev.telemetry_rejected)
    return {"controller": ctl, "sim_commands": sim, "sim_telemetry": tele,
            "log_undecodable": dict(sorted(rec.undecodable.items())), "log_refused": dict(rec.refused)}


def fault_windows(rec: Recording, faults: list[tuple[str, int, int]], settle_s: float = 1.0,
                  fov: FieldOfView | None = None) -> list[dict[str, Any]]:
    """Per injected fault ``(label, start utime, end utime)``: what was refused and the margin from its
    start to ``settle_s`` s after its end.

    Returns
    -------
    list of dict
        ``fault``, ``start_utime``, ``end_utime``; ``refused`` (increase of each controller counter and of
        the simulator's refused commands over the window); ``min_fov_margin_m``, ``violation_steps``,
        ``safe_mode_ticks``, ``failsafe_steps`` in the window.
    """
    from .controller_node import ROBOT_COUNTS

    fov = fov if fov is not None else MPCConfig().fov
    robot_counts = ROBOT_COUNTS[1:] if rec.robots or any(t.robot_received for t in rec.telemetry) else ()
    out: list[dict[str, Any]] = []
    tele = sorted(rec.telemetry, key=lambda t: t.utime)
    truth = sorted(rec.truth, key=lambda t: t.utime)
    for label, start, end in faults:
        stop = end + int(settle_s * 1e6)
        tw = [t for t in tele if start <= t.utime <= stop]
        before = [t for t in tele if t.utime < start]
        refused: dict[str, int] = {}
        if tw:
            first = before[-1] if before and before[-1].session == tw[-1].session else None
            for name in _TELEMETRY_COUNTS + robot_counts:
                refused[name] = int(getattr(tw[-1], name)) - (int(getattr(first, name)) if first is not None else 0)
        sw = [t for t in truth if start <= t.utime <= stop]
        sb = [t for t in truth if t.utime < start]
        if sw:
            base = sb[-1].commands_rejected if sb and sb[-1].step <= sw[0].step else 0
            refused["sim_commands"] = int(max(t.commands_rejected for t in sw)) - int(base)
        pos = _seen(sw, np.array([t.position for t in sw], dtype=float).reshape(-1, 3))
        margins = np.asarray(fov.margin(pos), dtype=float) if pos.size else np.zeros(0)
        out.append({
            "fault": label,
            "start_utime": int(start),
            "end_utime": int(end),
            "refused": refused,
            "min_fov_margin_m": float(margins.min()) if margins.size else None,
            "violation_steps": int((margins <= 0).sum()) if margins.size else 0,
            "safe_mode_ticks": int(sum(bool(t.safe_mode) for t in tw)),
            "failsafe_steps": int(sum(1 for t in sw if t.failsafe)),
        })
    return out
