"""Raw events of an LCM log, each decoded by its fingerprint; a corrupted event is skipped and counted.

Every LCM message starts with the 8-byte fingerprint of its type. :func:`read_events` iterates the log with
:class:`lcm.EventLog`, looks the fingerprint up among the generated types of
:mod:`fovmpc.realtime.fovmpc_lcm` and decodes the event with that type, whatever its channel. An event is
kept only if it decodes *and* encodes back to the same bytes (this catches truncated and padded payloads and
bytes that are not a valid encoding, such as a boolean that is neither 0 nor 1); every other event — unknown
fingerprint, short payload, trailing bytes — is counted in :attr:`LcmEvents.skipped` by channel.
:func:`view_from_events` turns the rest into the :class:`~fovmpc.viz.view.RunView` that the animation and the
export show, through the one hil recording → run log conversion (:func:`fovmpc.realtime.logs.run_log`).
"""

from __future__ import annotations

import dataclasses
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..controller import ControllerConfig
from ..lazy import optional_import
from ..realtime import fovmpc_lcm
from ..realtime.logs import Recording
from ..realtime.messages import encoded_size
from .view import RunView, view_from_runlog

__all__ = ["LcmEvent", "LcmEvents", "in_time_order", "lcm_types", "read_events", "recording_of", "view_from_events",
           "view_from_recording"]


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


_SIZES: dict[type, int | None] = {}
"""Encoded size per type (:func:`~fovmpc.realtime.messages.encoded_size`), filled on first use."""


def decode_event(data: bytes, types: dict[bytes, type]) -> Any | None:
    """``data`` decoded by its fingerprint, or ``None`` when it is not a valid message of a known type."""
    cls = types.get(bytes(data[:8]))
    if cls is None:
        return None
    size = _SIZES.get(cls, -1)
    if size == -1:
        size = _SIZES[cls] = encoded_size(cls)
    if size is not None and len(data) != size:  # cut or padded (LCM would take a cut signature silently)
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
    lcm = optional_import("lcm", "lcm", "reading an LCM log")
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


def recording_of(events: LcmEvents) -> Recording:
    """The decodable events as the :class:`~fovmpc.realtime.logs.Recording` that
    :func:`~fovmpc.realtime.logs.read_log` makes of an intact log (messages sorted by type, not by channel)."""
    counts: dict[str, int] = {}
    for e in events.events:
        counts[e.channel] = counts.get(e.channel, 0) + 1
    return Recording.of_messages((e.message for e in events.events), counts)


def view_from_recording(rec: Recording, source: str = "hil log", skipped_events: int = 0,
                        config: ControllerConfig | None = None) -> RunView:
    """The view of a hil recording: the :class:`~fovmpc.runs.log.RunLog` that :func:`fovmpc.realtime.logs.run_log`
    makes of it (one sample per controller tick; field of view and step from the logged controller
    configuration), the first tick's release as time 0. The live view (:mod:`fovmpc.viz.live`) makes it of the
    last seconds of the bus, the export of a whole log.

    ``config``: the controller configuration already parsed (:func:`~fovmpc.realtime.logs.run_log`).

    Raises
    ------
    ValueError
        The recording lacks controller telemetry or simulator truth.
    """
    from ..realtime.logs import run_log

    try:
        log = run_log(rec, config=config)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    view = view_from_runlog(log, source=source)
    # RunLog.time of a recording counts from the first tick's release (its tick_utime)
    return dataclasses.replace(view, skipped_events=skipped_events, origin_ns=rec.telemetry[0].tick_utime * 1000)


def view_from_events(events: LcmEvents, source: str = "hil log") -> RunView:
    """The view of a hil log: the :class:`~fovmpc.runs.log.RunLog` that :func:`fovmpc.realtime.logs.run_log`
    makes of its decodable events (one sample per controller tick; field of view and step from the logged
    controller configuration), with the number of skipped events and the first tick's release as time 0.

    Raises
    ------
    ValueError
        The log lacks controller telemetry or simulator truth.
    """
    return view_from_recording(recording_of(events), source, events.skipped_total)
