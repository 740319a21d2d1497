"""Fixed-rate release on the monotonic clock with absolute deadlines, and deadline-miss accounting.

Tick ``k`` is released at ``t0 + k·T`` (never ``previous + T``, so lateness does not accumulate); its
deadline is the next release ``t0 + (k+1)·T``. A tick whose work ends after its deadline is a miss; when a
tick ends more than a whole period late, the releases already past are skipped (not run in a burst) and
each counts as a miss too.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Release", "Ticker", "wait_until"]


@dataclass(frozen=True)
class Release:
    """One released tick.

    Attributes
    ----------
    tick : int
        Index ``k`` (skipped ticks are not released, so indices can jump).
    release_ns : int
        ns, nominal release ``t0 + k·T`` on the monotonic clock.
    start_ns : int
        ns, when the tick actually started (≥ ``release_ns``).
    """

    tick: int
    release_ns: int
    start_ns: int

    def __post_init__(self) -> None:
        if self.tick < 0:
            raise ValueError(f"Release.tick must be ≥ 0, got {self.tick!r}")

    @property
    def delay_ns(self) -> int:
        """ns between the nominal release and the actual start."""
        return self.start_ns - self.release_ns


class Ticker:
    """Absolute-deadline periodic releases.

    Parameters
    ----------
    period_ns : int
        Period ``T`` in ns.
    start_ns : int, optional
        ``t0`` on the :func:`time.monotonic_ns` clock; default: now.
    clock : callable
        Returns ns; :func:`time.monotonic_ns` unless testing.
    """

    def __init__(self, period_ns: int, start_ns: int | None = None,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        if isinstance(period_ns, bool) or int(period_ns) != period_ns or period_ns <= 0:
            raise ValueError(f"period_ns must be a positive integer, got {period_ns!r}")
        self.period_ns = int(period_ns)
        self.clock = clock
        self.t0_ns = int(clock() if start_ns is None else start_ns)
        self.tick = 0
        self.misses = 0
        """Ticks that ended after their deadline, plus skipped ticks."""
        self.skipped = 0
        """Releases skipped after an overrun."""

    @property
    def release_ns(self) -> int:
        """ns, nominal release of the current tick."""
        return self.t0_ns + self.tick * self.period_ns

    def wait(self, pump: Callable[[float], object]) -> Release:
        """Block until the current tick's release, calling ``pump(timeout_s)`` (which must return by
        then) to do I/O in between; returns the :class:`Release`."""
        release = self.release_ns
        wait_until(release, pump, self.clock)
        return Release(self.tick, release, self.clock())

    def complete(self, done_ns: int | None = None) -> bool:
        """Close the current tick (its work ended at ``done_ns``, default now) and move to the next
        release. Returns whether the tick missed its deadline."""
        done = self.clock() if done_ns is None else int(done_ns)
        missed = done > self.release_ns + self.period_ns
        if missed:
            self.misses += 1
        self.tick += 1
        late = done - self.release_ns
        if late >= self.period_ns:  # a whole period behind: skip the releases already past
            skip = late // self.period_ns
            self.tick += skip
            self.skipped += skip
            self.misses += skip
        return missed

    def reanchor(self, ticks: int) -> None:
        """Move ``t0`` ``ticks`` periods later and the current tick index back by as many: the current release
        keeps its instant but gets the index it would have had without the lost time (an overrun of a
        simulator that gives up catching up)."""
        if isinstance(ticks, bool) or int(ticks) != ticks or not 0 <= ticks <= self.tick:
            raise ValueError(f"ticks must be an integer in [0, {self.tick}], got {ticks!r}")
        self.t0_ns += int(ticks) * self.period_ns
        self.tick -= int(ticks)


def wait_until(deadline_ns: int, pump: Callable[[float], object],
               clock: Callable[[], int] = time.monotonic_ns) -> None:
    """Call ``pump(remaining_s)`` until the monotonic clock reaches ``deadline_ns``."""
    while True:
        remaining = deadline_ns - clock()
        if remaining <= 0:
            return
        pump(remaining * 1e-9)
