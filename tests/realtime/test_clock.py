"""The absolute-deadline ticker, on a fake clock (no timing assertions)."""

from __future__ import annotations

import pytest

from fovmpc.realtime.clock import Release, Ticker, wait_until

MS = 1_000_000


class FakeClock:
    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now


def test_releases_are_absolute() -> None:
    clk = FakeClock()
    t = Ticker(10 * MS, start_ns=0, clock=clk)
    starts = []
    for _ in range(5):
        rel = t.wait(lambda s: setattr(clk, "now", clk.now + int(s * 1e9) + 300_000))  # wakes 0.3 ms late
        starts.append(rel)
        clk.now += 2 * MS  # work
        assert not t.complete()
    assert [r.release_ns for r in starts] == [0, 10 * MS, 20 * MS, 30 * MS, 40 * MS]  # no drift
    assert all(r.delay_ns >= 0 for r in starts)
    assert t.misses == 0 and t.skipped == 0


def test_overrun_counts_a_miss_and_skips_past_releases() -> None:
    clk = FakeClock()
    t = Ticker(10 * MS, start_ns=0, clock=clk)
    t.wait(lambda s: setattr(clk, "now", clk.now + int(s * 1e9)))
    clk.now = 12 * MS  # ends after the next release: a miss, nothing skipped
    assert t.complete()
    assert (t.tick, t.misses, t.skipped) == (1, 1, 0)
    rel = t.wait(lambda s: None)
    assert rel.tick == 1 and rel.release_ns == 10 * MS
    clk.now = 45 * MS  # tick 1 (deadline 20 ms) ends at 45 ms: releases 20 and 30 ms are skipped
    assert t.complete()
    assert (t.tick, t.misses, t.skipped) == (4, 4, 2)
    assert t.release_ns == 40 * MS


def test_wait_until_calls_pump_with_the_remaining_time() -> None:
    clk = FakeClock()
    seen: list[float] = []

    def pump(s: float) -> None:
        seen.append(s)
        clk.now += 3 * MS

    wait_until(10 * MS, pump, clk)
    assert seen[0] == pytest.approx(0.010)
    assert clk.now >= 10 * MS and len(seen) == 4


def test_validation() -> None:
    with pytest.raises(ValueError, match="period_ns"):
        Ticker(0)
    with pytest.raises(ValueError, match="tick"):
        Release(-1, 0, 0)


def test_reanchor_keeps_the_release_instant_and_renumbers_it() -> None:
    from fovmpc.realtime.clock import Ticker

    t = Ticker(10, start_ns=1000, clock=lambda: 0)
    t.tick = 57
    before = t.release_ns
    t.reanchor(50)
    assert t.tick == 7 and t.release_ns == before and t.t0_ns == 1500
    with pytest.raises(ValueError, match="ticks"):
        t.reanchor(8)
