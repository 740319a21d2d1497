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


def test_telemetry_says_which_regime_each_tick_was_in() -> None:
    """A fix loss on a hovering controller: tracking, then predicting (faces shrunk), then braking; each
    tick's telemetry carries the regime, the shrink and whether the input was clipped, and decodes back."""
    from fovmpc.controller import Controller, Regime
    from fovmpc.realtime.controller_node import telemetry_message
    from fovmpc.realtime.fovmpc_lcm import controller_telemetry_t
    from fovmpc.sensors.base import ImuReading

    cfg = ControllerConfig()
    ctl = Controller(cfg)
    ref = np.asarray(cfg.mpc.reference, dtype=float)
    ctl.reset(ref)
    hover = np.array([0.0, 0.0, cfg.limits.g])
    seen = {}
    for k in range(220):
        t = 0.01 * k
        fix = PositionFix(t, ref) if t < 0.5 else None  # fixes stop at 0.5 s: braking after 1.5 s more
        out = ctl.step(t, fix, ImuReading(t, hover, np.zeros(3), np.zeros(3)))
        msg = controller_telemetry_t.decode(telemetry_message(
            out, utime=k + 1, session=1, tick=k, tick_utime=k + 1, fix_utime=0, imu_utime=0, fix_receive_utime=0,
            reset=None, step_time_us=0, release_delay_us=0, barrier=0.0, deadline_misses=0).encode())
        assert msg.regime == int(out.regime) and msg.safe_mode == (out.regime is Regime.BRAKING)
        assert msg.tightening == out.tightening_m and not msg.clipped
        seen.setdefault(Regime(msg.regime), []).append(msg.tightening)
    assert set(seen) == {Regime.TRACKING, Regime.PREDICTING, Regime.BRAKING}
    assert max(seen[Regime.TRACKING]) == 0.0 and min(seen[Regime.PREDICTING]) > 0.0
