"""Fault specifications for ``fovmpc hil --fault SPEC`` and the bus-side faults ``fovmpc hil`` injects.

``SPEC`` is a comma-separated list of ``KIND@START[:DURATION][=VALUE]`` (s of simulated time, from the
simulator's start), e.g. ``kill-sim@5,nan-fix@8:1,spoof-cmd@10:2,drop-fix@12:5,flood-fix@15:1``.

Sensor faults (:data:`~fovmpc.sensors.faults.FIX_FAULTS`, :data:`~fovmpc.sensors.faults.IMU_FAULTS`,
:data:`~fovmpc.sensors.faults.ROBOT_FAULTS`) are the sensor (or the driving ground robot) itself misbehaving:
the simulator node applies them to its readings and signs them as usual. Bus faults are a third party on the
bus, without the key, run by ``fovmpc hil``:

- ``kill-sim``: SIGKILL the simulator (a crashed vehicle bridge); with a duration it is restarted after it;
- ``spoof-cmd``: commands at 100 Hz for the duration (a roll of ``VALUE`` rad, default 0.5): unsigned ones,
  ones with a forged signature, and replays of genuine commands captured earlier, in turn;
- ``spoof-tele``: controller telemetry for the duration, claiming the controller's current session and tick
  with a wrong estimate and input: unsigned, forged and replayed (a genuine one captured earlier), in turn; in
  lockstep one for every tick message, published the moment the tick is seen (ahead of the controller's
  answer), in real time at every turn of ``fovmpc hil``'s loop (100 Hz or more). A run's record never takes one (the lockstep simulator refuses them and
  counts them, ``rejected.sim_telemetry``);
- ``flood-fix``: fixes as fast as this process can publish for the duration (replays of the newest genuine
  fix and garbage bytes);
- ``garbage``: random, empty and truncated payloads and other message types on every channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..sensors.faults import DEFAULT_VALUES, FIX_FAULTS, IMU_FAULTS, ROBOT_FAULTS, SensorFault

__all__ = ["BUS_FAULTS", "BusFault", "FaultPlan", "fault_label", "parse_faults"]

BUS_FAULTS = ("kill-sim", "spoof-cmd", "spoof-tele", "flood-fix", "garbage")
MAX_FAULTS = 32


@dataclass(frozen=True)
class BusFault:
    """A fault ``fovmpc hil`` injects (see the module docstring)."""

    kind: str
    start: float
    duration: float = 0.0
    value: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in BUS_FAULTS:
            raise ValueError(f"BusFault.kind must be one of {', '.join(BUS_FAULTS)}, got {self.kind!r}")

    @property
    def end(self) -> float:
        """s, when it stops (``start`` for an instant)."""
        return self.start + self.duration


@dataclass(frozen=True)
class FaultPlan:
    """A parsed ``--fault`` specification.

    Attributes
    ----------
    sensor : tuple of SensorFault
        For the simulator node.
    bus : tuple of BusFault
        For ``fovmpc hil``.
    text : str
        The specification (normalised), for the summary.
    """

    sensor: tuple[SensorFault, ...] = ()
    bus: tuple[BusFault, ...] = ()
    text: str = ""

    @property
    def sensor_spec(self) -> str:
        """The sensor faults as a SPEC for ``fovmpc node sim --fault``."""
        return ",".join(_fmt(f.kind, f.start, f.duration, f.value) for f in self.sensor)

    def windows(self) -> list[tuple[str, float, float]]:
        """``(label, start, end)`` of every fault, in order of the specification."""
        out = [(_fmt(f.kind, f.start, f.duration, f.value), f.start, f.start + f.duration) for f in self.sensor]
        out += [(_fmt(f.kind, f.start, f.duration, f.value), f.start, f.end) for f in self.bus]
        return sorted(out, key=lambda w: w[1])


def _fmt(kind: str, start: float, duration: float, value: float | None) -> str:
    s = f"{kind}@{start:g}"
    if duration:
        s += f":{duration:g}"
    if value is not None and value != DEFAULT_VALUES.get(kind):
        s += f"={value:g}"
    return s


def fault_label(f: SensorFault | BusFault) -> str:
    """``KIND@START[:DURATION][=VALUE]`` of one fault (the value only when not the kind's default)."""
    return _fmt(f.kind, f.start, f.duration, f.value)


def _number(text: str, what: str, item: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"--fault: {what} of {item!r} must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"--fault: {what} of {item!r} must be finite, got {text!r}")
    return v


def parse_faults(spec: str, max_time_s: float = 3600.0) -> FaultPlan:
    """Parse ``KIND@START[:DURATION][=VALUE],…`` (see the module docstring).

    Raises
    ------
    ValueError
        One line naming the bad item: unknown kind, missing ``@``, a time outside ``[0, max_time_s]``,
        more than 32 faults.
    """
    if not isinstance(spec, str):
        raise ValueError(f"--fault must be text, got {spec!r}")
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if len(items) > MAX_FAULTS:
        raise ValueError(f"--fault: at most {MAX_FAULTS} faults, got {len(items)}")
    sensor: list[SensorFault] = []
    bus: list[BusFault] = []
    for item in items:
        head, at, rest = item.partition("@")
        if not at:
            raise ValueError(f"--fault: {item!r} must be KIND@START[:DURATION][=VALUE]")
        kind = head.strip()
        rest, eq, value_text = rest.partition("=")
        start_text, colon, dur_text = rest.partition(":")
        start = _number(start_text, "the start", item)
        duration = _number(dur_text, "the duration", item) if colon else 0.0
        value = _number(value_text, "the value", item) if eq else None
        for what, v in (("the start", start), ("the duration", duration)):
            if not 0.0 <= v <= max_time_s:
                raise ValueError(f"--fault: {what} of {item!r} must be in [0, {max_time_s:g}] s, got {v:g}")
        if kind in FIX_FAULTS or kind in IMU_FAULTS or kind in ROBOT_FAULTS:
            sensor.append(SensorFault(kind, start, duration, value))
        elif kind in BUS_FAULTS:
            bus.append(BusFault(kind, start, duration, value))
        else:
            known = ", ".join(FIX_FAULTS + IMU_FAULTS + ROBOT_FAULTS + BUS_FAULTS)
            raise ValueError(f"--fault: unknown kind {kind!r} in {item!r}; known: {known}")
    text = ",".join(w[0] for w in FaultPlan(tuple(sensor), tuple(bus)).windows())
    return FaultPlan(tuple(sensor), tuple(bus), text)
