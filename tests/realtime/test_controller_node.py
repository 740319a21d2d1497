"""The controller node's intake: raw bytes in the callbacks, the newest acceptable message per tick."""

from __future__ import annotations

import numpy as np

from fovmpc.controller import ControllerConfig
from fovmpc.realtime import messages as m
from fovmpc.realtime.controller_node import ControllerNode
from fovmpc.realtime.signing import Signer, new_key
from fovmpc.sensors.base import PositionFix


def _fix(x: float) -> m.position_fix_t:
    return m.fix_to_lcm(PositionFix(m.monotonic_utime() * 1e-6, np.array([x, 0.0, 17.0])))


def test_garbage_around_a_good_fix_neither_raises_nor_hides_it() -> None:
    key = new_key()
    node = ControllerNode("memq://", ControllerConfig(), key=key)
    sim = Signer(key, 11)
    good = sim.sign(m.CHANNEL_POSITION, _fix(0.5))
    node._on_fix(m.CHANNEL_POSITION, good)
    for junk in (b"", b"\x00" * 7, good[:-1], good + b"x", b"random bytes" * 20):
        node._on_fix(m.CHANNEL_POSITION, junk)  # refused by the first look, never stored
    node._on_fix(m.CHANNEL_POSITION, _fix(9.0).encode())  # unsigned: stored, refused at the tick
    node._on_fix(m.CHANNEL_POSITION, Signer(new_key(), 11).sign(m.CHANNEL_POSITION, _fix(9.0)))  # forged
    got, _ = node._take(node._fix_raw, m.CHANNEL_POSITION)
    assert got is not None and got.position[0] == 0.5
    assert node.inbox.rejections.as_dict() == {m.CHANNEL_POSITION: {"bad-signature": 1, "decode": 5, "unsigned": 1}}
    node._on_fix(m.CHANNEL_POSITION, good)  # the same fix again: a replay
    assert node._take(node._fix_raw, m.CHANNEL_POSITION)[0] is None
    assert node.inbox.rejections.by_channel[m.CHANNEL_POSITION]["replayed"] == 1


def test_a_flood_costs_at_most_four_checks_per_tick() -> None:
    node = ControllerNode("memq://", ControllerConfig())
    fixes = [_fix(0.001 * k).encode() for k in range(20_000)]
    for data in fixes:
        node._on_fix(m.CHANNEL_POSITION, data)
    assert len(node._fix_raw) == ControllerNode._KEEP
    got, _ = node._take(node._fix_raw, m.CHANNEL_POSITION)
    assert got is not None and got.position[0] == 0.001 * 19_999  # the newest
    assert node._superseded == 20_000 - 1 and not node._fix_raw
