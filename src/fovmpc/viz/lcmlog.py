"""Raw events of an LCM log, each decoded by its fingerprint; a corrupted event is skipped and counted.

Every LCM message starts with the 8-byte fingerprint of its type. :func:`read_events` iterates the log with
:class:`lcm.EventLog`, looks the fingerprint up among the generated types of
:mod:`fovmpc.realtime.fovmpc_lcm` and decodes the event with that type, whatever its channel. An event is
kept only if it decodes *and* encodes back to the same bytes (this catches truncated and padded payloads and
bytes that are not a valid encoding, such as a boolean that is neither 0 nor 1); every other event — unknown
fingerprint, short payload, trailing bytes — is counted in :attr:`LcmEvents.skipped` by channel.
:func:`view_from_events` turns the events into the :class:`~fovmpc.viz.view.RunView` that the animation and
the export show.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import FieldOfView, MPCConfig
from ..realtime import fovmpc_lcm
from ..realtime import messages as msgs
from .view import RunView

__all__ = ["LcmEvent", "LcmEvents", "in_time_order", "lcm_types", "read_events", "view_from_events"]


def lcm_types() -> dict[bytes, type]:
    """The generated LCM types of this package by packed fingerprint (8 bytes)."""
    out: dict[bytes, type] = {}
    for name in fovmpc_lcm.__dict__:
        cls = getattr(fovmpc_lcm, name)
        if isinstance(cls, type) and hasattr(cls, "_get_packed_fingerprint"):
            out[cls._get_packed_fingerprint()] = cls
    return out


@dataclass(frozen=True)
class LcmEvent:
    """One decoded event.

    Attributes
    ----------
    eventnum : int
        Its number in the log.
    timestamp : int
        µs, the log's time stamp (host monotonic clock, as every ``utime``).
    channel : str
    message : object
        The decoded message (an instance of a type of :mod:`fovmpc.realtime.fovmpc_lcm`).
    """

    eventnum: int
    timestamp: int
    channel: str
    message: Any


@dataclass(frozen=True)
class LcmEvents:
    """The decodable events of one log in log order, and what was skipped.

    Attributes
    ----------
    events : tuple of LcmEvent
    skipped : dict
        ``channel → number of events`` that did not decode (unknown type or corrupted payload).
    total : int
        Events in the log.
    """

    events: tuple[LcmEvent, ...]
    skipped: dict[str, int] = field(default_factory=dict)
    total: int = 0

    @property
    def skipped_total(self) -> int:
        """Events skipped over all channels."""
        return int(sum(self.skipped.values()))

    def of(self, cls: type) -> list[LcmEvent]:
        """The events whose message is a ``cls``."""
        return [e for e in self.events if isinstance(e.message, cls)]


def in_time_order(events: list[LcmEvent] | tuple[LcmEvent, ...]) -> list[LcmEvent]:
    """``events`` sorted by time stamp (stable: log order among equal stamps)."""
    return sorted(events, key=lambda e: e.timestamp)


def decode_event(data: bytes, types: dict[bytes, type]) -> Any | None:
    """``data`` decoded by its fingerprint, or ``None`` when it is not a valid message of a known type."""
    cls = types.get(bytes(data[:8]))
    if cls is None:
        return None
    try:
        msg = cls.decode(data)  # type: ignore[attr-defined]
    except (ValueError, struct.error, UnicodeDecodeError, OverflowError, TypeError, IndexError):
        return None
    try:
        same = msg.encode() == bytes(data)
    except (ValueError, struct.error, UnicodeEncodeError, OverflowError, TypeError):
        return None
    return msg if same else None


def read_events(path: str | Path) -> LcmEvents:
    """Every event of an LCM log, decoded by fingerprint (see the module docstring).

    Raises
    ------
    FileNotFoundError
        No such file.
    """
    import lcm

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such log: {p}")
    types = lcm_types()
    events: list[LcmEvent] = []
    skipped: dict[str, int] = {}
    total = 0
    log = lcm.EventLog(str(p), "r")
    try:
        for ev in log:
            total += 1
            msg = decode_event(ev.data, types)
            if msg is None:
                skipped[ev.channel] = skipped.get(ev.channel, 0) + 1
                continue
            events.append(LcmEvent(int(ev.eventnum), int(ev.timestamp), str(ev.channel), msg))
    finally:
        log.close()
    return LcmEvents(tuple(events), skipped, total)


def logged_fov(events: LcmEvents) -> FieldOfView | None:
    """The field of view of the controller's configuration in the log (its last ``controller_config_t``),
    or ``None`` when the log has none."""
    from ..realtime.settings import controller_config_from_text

    configs = events.of(fovmpc_lcm.controller_config_t)
    if not configs:
        return None
    return controller_config_from_text(configs[-1].message.toml, f"the logged config (event {configs[-1].eventnum})").mpc.fov


def view_from_events(events: LcmEvents, fov: FieldOfView | None = None, source: str = "hil log") -> RunView:
    """The view of a hil log: one sample per simulator step (``sim_truth_t``), with the controller's telemetry
    of the newest tick logged before it (zero-order hold; no estimate before the first tick).

    Parameters
    ----------
    events : LcmEvents
    fov : FieldOfView, optional
        When the log holds no controller configuration; default ``MPCConfig().fov``.
    source : str

    Raises
    ------
    ValueError
        The log has no simulator truth (``FOVMPC_TRUTH``) to show.
    """
    fov = logged_fov(events) or fov or MPCConfig().fov
    truth = in_time_order(events.of(fovmpc_lcm.sim_truth_t))
    if not truth:
        raise ValueError(f"{source}: no {msgs.CHANNEL_TRUTH} messages (sim_truth_t) to show")
    tele = in_time_order(events.of(fovmpc_lcm.controller_telemetry_t))
    t_truth = np.array([e.timestamp for e in truth], dtype=np.int64)
    t_tele = np.array([e.timestamp for e in tele], dtype=np.int64)
    k = t_truth.size
    pos = np.array([e.message.position for e in truth], dtype=float).reshape(k, 3)
    # telemetry index in force at each truth sample (−1: none yet)
    j = np.searchsorted(t_tele, t_truth, side="right") - 1
    have = j >= 0
    jj = np.where(have, j, 0)

    def held(values: list[Any], fill: Any, dtype: Any, width: int | None = None) -> Any:
        shape = (k,) if width is None else (k, width)
        out = np.full(shape, fill, dtype=dtype)
        if tele:
            arr = np.asarray(values, dtype=dtype).reshape((len(tele),) if width is None else (len(tele), width))
            out[have] = arr[jj[have]]
        return out

    est = held([m.message.position_estimate for m in tele], np.nan, float, 3)
    t_s = (t_truth - t_truth[0]) * 1e-6
    dt = float(np.median(np.diff(t_s))) if k > 1 else 0.01
    return RunView(
        time=t_s,
        true_position=pos,
        estimate_position=est,
        margin_m=np.asarray(fov.margin(pos), dtype=float).reshape(k),
        barrier=held([m.message.barrier for m in tele], np.nan, float),
        status=held([m.message.solver_status for m in tele], msgs.NO_SOLVE, np.int64),
        fallback=held([m.message.fallback for m in tele], False, bool),
        safe_mode=held([m.message.safe_mode for m in tele], False, bool),
        dropout=held([m.message.fix_utime == 0 for m in tele], False, bool),
        camera_position=np.zeros((k, 3)),
        camera_heading=np.zeros(k),
        fov=fov,
        dt=dt if dt > 0 else 0.01,
        events=(),
        source=source,
        skipped_events=events.skipped_total,
    )
