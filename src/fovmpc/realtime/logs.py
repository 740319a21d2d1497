"""LCM logs of this package: an in-process recorder, a reader, and the timing and safety summary.

The recorder (:class:`LogRecorder`) writes every message it receives to an LCM event log
(:class:`lcm.EventLog`), stamped with the receive time in µs of the host's monotonic clock (the time base
of every ``utime`` in the messages). :func:`read_log` decodes such a log; :func:`summarize` computes what
``fovmpc hil`` reports.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import FieldOfView, MPCConfig
from . import messages as msgs
from .fovmpc_lcm import (
    attitude_command_t,
    controller_config_t,
    controller_telemetry_t,
    imu_t,
    position_fix_t,
    sim_truth_t,
)

__all__ = ["LogRecorder", "Recording", "read_log", "summarize"]


class LogRecorder:
    """Write every message received on a :class:`~fovmpc.realtime.transport.Bus` to an LCM log.

    Parameters
    ----------
    path : path
        Log file (overwritten).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import lcm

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
    commands, telemetry, truth, configs : list
        The messages of each channel.
    counts : dict
        Events per channel (unknown channels included).
    duplicate_stamps : int
        Fixes or IMU samples whose ``utime`` an earlier one already had (the later one is kept).
    """

    fixes: dict[int, position_fix_t] = field(default_factory=dict)
    imus: dict[int, imu_t] = field(default_factory=dict)
    commands: list[attitude_command_t] = field(default_factory=list)
    telemetry: list[controller_telemetry_t] = field(default_factory=list)
    truth: list[sim_truth_t] = field(default_factory=list)
    configs: list[controller_config_t] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    duplicate_stamps: int = 0

    def __post_init__(self) -> None:
        if self.duplicate_stamps < 0:
            raise ValueError(f"Recording.duplicate_stamps must be ≥ 0, got {self.duplicate_stamps!r}")

    def sessions(self) -> list[int]:
        """Controller sessions (start ``utime``) in order of their first telemetry."""
        out: list[int] = []
        for t in self.telemetry:
            if t.session not in out:
                out.append(t.session)
        return out


def read_log(path: str | os.PathLike[str]) -> Recording:
    """Decode an LCM log of this package's channels (other channels are only counted).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        A message does not decode as its channel's type.
    """
    import lcm

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such log: {p}")
    rec = Recording()
    duplicates = 0
    log = lcm.EventLog(str(p), "r")
    try:
        for ev in log:
            ch = ev.channel
            rec.counts[ch] = rec.counts.get(ch, 0) + 1
            if ch not in msgs.CHANNEL_TYPES:
                continue
            try:
                m = msgs.decode(ch, ev.data)
            except ValueError:
                raise ValueError(f"{p}: event {ev.eventnum} on {ch} is not a {msgs.CHANNEL_TYPES[ch].__name__}") from None
            if ch == msgs.CHANNEL_POSITION:
                duplicates += int(m.utime in rec.fixes)
                rec.fixes[m.utime] = m
            elif ch == msgs.CHANNEL_IMU:
                duplicates += int(m.utime in rec.imus)
                rec.imus[m.utime] = m
            elif ch == msgs.CHANNEL_COMMAND:
                rec.commands.append(m)
            elif ch == msgs.CHANNEL_TELEMETRY:
                rec.telemetry.append(m)
            elif ch == msgs.CHANNEL_TRUTH:
                rec.truth.append(m)
            elif ch == msgs.CHANNEL_CONFIG:
                rec.configs.append(m)
    finally:
        log.close()
    return dataclasses.replace(rec, duplicate_stamps=duplicates)


def _pct(values: list[float] | np.ndarray, q: float) -> float | None:
    a = np.asarray(values, dtype=float)
    return None if a.size == 0 else float(np.percentile(a, q))


def summarize(rec: Recording, fov: FieldOfView | None = None) -> dict[str, Any]:
    """Timing and safety figures of a recording (all controller sessions together).

    Parameters
    ----------
    rec : Recording
    fov : FieldOfView, optional
        For ``violation_steps``; default ``MPCConfig().fov``.

    Returns
    -------
    dict
        ``commands``; ``ticks`` (telemetry messages); ``deadline_misses`` (the controller's count, summed
        over sessions); ``period_jitter_ms_p99`` (99th percentile of ``|Δt − T|`` between the publication
        times of consecutive ticks' commands, ms); ``latency_ms_p50``, ``latency_ms_p99`` (fix time stamp →
        command published, ms, over commands with a fix); ``violation_steps`` (simulator steps whose true
        position is not strictly inside ``fov``); and further details (safe-mode ticks, solver failures,
        solve and step times, the simulator's own deadline misses, message counts).
    """
    fov = fov if fov is not None else MPCConfig().fov
    rate = rec.configs[-1].rate_hz if rec.configs else 100.0
    period_us = 1e6 / rate
    misses = 0
    for s in rec.sessions():
        tele = [t for t in rec.telemetry if t.session == s]
        misses += max(t.deadline_misses for t in tele)
    # period jitter and latency from the commands, per session
    jitter: list[float] = []
    latency: list[float] = []
    by_session: dict[int, list[attitude_command_t]] = {}
    for c in rec.commands:
        by_session.setdefault(c.session, []).append(c)
        if c.fix_utime > 0:
            latency.append((c.utime - c.fix_utime) * 1e-3)
    for cmds in by_session.values():
        cmds = sorted(cmds, key=lambda c: c.tick)
        for a, b in zip(cmds, cmds[1:]):
            if b.tick == a.tick + 1:
                jitter.append(abs((b.utime - a.utime) - period_us) * 1e-3)
    positions = np.array([t.position for t in rec.truth], dtype=float).reshape(-1, 3)
    inside = np.asarray(fov.contains(positions), dtype=bool) if positions.size else np.zeros(0, dtype=bool)
    margins = np.asarray(fov.margin(positions), dtype=float) if positions.size else np.zeros(0)
    statuses = np.array([t.solver_status for t in rec.telemetry], dtype=int)
    solved = statuses[statuses >= 0]
    used_fixes = {t.fix_utime for t in rec.telemetry if t.fix_utime}
    return {
        "commands": len(rec.commands),
        "ticks": len(rec.telemetry),
        "controller_sessions": len(rec.sessions()),
        "deadline_misses": int(misses),
        "deadline_miss_fraction": (misses / len(rec.telemetry)) if rec.telemetry else None,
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
        "solve_time_ms_p50": _pct([t.solve_time_us * 1e-3 for t in rec.telemetry if t.solver_status >= 0], 50),
        "solve_time_ms_p99": _pct([t.solve_time_us * 1e-3 for t in rec.telemetry if t.solver_status >= 0], 99),
        "solver_not_solved": int((solved != 0).sum()),
        "fallbacks": int(sum(bool(t.fallback) for t in rec.telemetry)),
        "safe_mode_ticks": int(sum(bool(t.safe_mode) for t in rec.telemetry)),
        "violation_steps": int((~inside).sum()),
        "sim_steps": len(rec.truth),
        "min_fov_margin_m": float(margins.min()) if margins.size else None,
        "sim_deadline_misses": int(max((t.deadline_misses for t in rec.truth), default=0)),
        "fixes": len(rec.fixes),
        "fixes_used": len(used_fixes & set(rec.fixes)),
        "imu_samples": len(rec.imus),
        "messages": dict(sorted(rec.counts.items())),
    }
