"""The controller node's intake: raw bytes in the callbacks, the newest acceptable message per tick."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fovmpc.controller import ControllerConfig
from fovmpc.realtime import messages as m
from fovmpc.realtime.controller_node import ControllerNode
from fovmpc.realtime.signing import Signer, new_key
from fovmpc.realtime.transport import Bus
from fovmpc.sensors.base import ImuReading, PositionFix, RobotReading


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


# ------------------------------------------------------------------------------------ the driving ground robot

class _FeedingBus(Bus):
    """A ``memq://`` bus shared by the node and this test: each time the node pumps it, the next due step of
    the feed is published on it (one step per call, in the node's own thread: no second thread on LCM)."""

    def __init__(self, feed: Any) -> None:
        super().__init__("memq://")
        self.feed = feed

    def pump(self, timeout_s: float, max_batch: int = 64, until_ns: int | None = None) -> int:
        for channel, data in self.feed():
            self.publish(channel, data)
        return super().pump(min(timeout_s, 0.002), max_batch, until_ns)


class _RobotFeed:
    """A fix, an IMU sample and a robot reading per controller tick (the next step is published once the node
    has received and taken the last one: one of each per tick whatever the load, none coalesced away), the robot driving
    straight along x at 0.2 m/s and the quadrotor on its moving reference; the readings carry a plan and stop
    after ``stop_k`` steps. Four bad readings: a NaN pose, a heading jump, a plan of the wrong length, a time
    stamp going back."""

    BAD = {20: "nan", 30: "jump", 40: "short-plan", 50: "time-back"}
    SPEED = 0.2  # m/s

    def __init__(self, horizon: int, stop_k: int, key: bytes, node: ControllerNode, frame: str = "world") -> None:
        self.frame = frame
        self.horizon = horizon
        self.stop_k = stop_k
        self.node = node
        self.k = 0
        self.t0: int | None = None
        self.robot_sent = 0
        self.last_good_utime = 0
        self.stamps: set[int] = set()  # µs stamps of the robot readings sent
        self.signer = Signer(key, 21)

    def _reading(self, utime: int, heading: float = 0.0, n_plan: int | None = None) -> bytes:
        n = self.horizon if n_plan is None else n_plan
        x = self.SPEED * (utime - self.t0) * 1e-6  # along x since t0
        msg = m.robot_to_lcm(RobotReading(m.utime_to_s(utime), np.array([x, 0.0, 0.0]), heading, self.SPEED, 0.0,
                                          plan_headings=np.zeros(n), plan_accelerations=np.zeros((n, 3))))
        return self.signer.sign(m.CHANNEL_ROBOT, msg)

    def __call__(self) -> list[tuple[str, bytes]]:
        n = self.node
        taken = n._fixes == self.k and not n._fix_raw and n._robots == self.robot_sent and not n._robot_raw
        if not taken:
            return []
        now = m.monotonic_utime()
        if self.t0 is None:
            self.t0 = now
        k, self.k = self.k, self.k + 1
        x = self.SPEED * (now - self.t0) * 1e-6
        p = np.array([x, 0.0, 17.0]) if self.frame == "world" else np.array([0.0, 0.0, 17.0])  # c = p - p_c
        fix = m.fix_to_lcm(PositionFix(m.utime_to_s(now), p, frame=self.frame))
        imu = m.imu_to_lcm(ImuReading(m.utime_to_s(now), np.array([0.0, 0.0, 9.81]), np.zeros(3), np.zeros(3)))
        out = [(m.CHANNEL_POSITION, self.signer.sign(m.CHANNEL_POSITION, fix)),
               (m.CHANNEL_IMU, self.signer.sign(m.CHANNEL_IMU, imu))]
        if k >= self.stop_k:
            return out
        bad = self.BAD.get(k)
        if bad == "nan":
            msg = m.robot_state_t.decode(self._reading(now))
            msg.x = math.nan
            data = self.signer.sign(m.CHANNEL_ROBOT, msg)
        elif bad == "jump":
            data = self._reading(now, heading=1.0)
        elif bad == "short-plan":
            data = self._reading(now, n_plan=self.horizon // 2)
        elif bad == "time-back":
            back = self.last_good_utime - 200_000
            while back in self.stamps:  # an earlier reading's stamp exactly: the log keys readings by stamp
                back -= 1
            data = self._reading(back)
            now = back
        else:
            data = self._reading(now)
            self.last_good_utime = now
        self.stamps.add(now)
        self.robot_sent += 1
        return [*out, (m.CHANNEL_ROBOT, data)]


@pytest.mark.parametrize("frame", ["world", "camera"])
def test_node_fed_robot_readings_then_starved_of_them(tmp_path: Path, frame: str) -> None:
    """Live prediction while readings arrive, odometry from the last one once they stop, then stale (braking);
    bad readings counted by reason; never a NaN command; the recorded log replays the robot inputs exactly.
    With camera-frame fixes the first fix is placed with the first robot reading."""
    from fovmpc.estimation.moving_reference import RobotRegime
    from fovmpc.realtime.logs import LogRecorder, read_log
    from fovmpc.realtime.replay import replay

    from fovmpc.realtime.settings import controller_config_from_text

    key = new_key()
    text = '[controller.prediction]\npredictor = "plan"\nlive_s = 0.2\ntimeout_s = 1.0\n'
    cfg = controller_config_from_text(text)
    node = ControllerNode("memq://", cfg, config_text=text, key=key)
    telemetry: list[Any] = []
    feed = _RobotFeed(cfg.mpc.horizon, stop_k=60, key=key, node=node, frame=frame)
    bus = _FeedingBus(feed)
    commands: list[Any] = []
    bus.subscribe(m.CHANNEL_TELEMETRY, lambda ch, data: telemetry.append(m.decode(ch, data)))
    bus.subscribe(m.CHANNEL_COMMAND, lambda ch, data: commands.append(m.decode(ch, data)))
    recorder = LogRecorder(tmp_path / "robot.lcmlog")
    bus.subscribe(".*", recorder)
    stats = node.run(lambda: False, duration_s=2.6, bus=bus)
    while Bus.pump(bus, 0.0):  # what the node published after its last wait (no more feeding)
        pass
    recorder.close()

    assert stats.ticks == len(telemetry) > 100
    assert all(math.isfinite(v) for c in commands for v in (c.roll, c.pitch, c.yaw_rate, c.thrust))
    regimes = [RobotRegime(t.robot_regime) for t in telemetry]
    # once the last reading was handed to the controller the regime only moves on: odometry, then stale
    last = max(i for i, t in enumerate(telemetry) if t.robot_utime)
    after = regimes[last:]
    assert after == sorted(after) and after[-1] is RobotRegime.STALE, after
    assert RobotRegime.ODOMETRY in after, after
    assert regimes.count(RobotRegime.LIVE) > 40
    for t, r in zip(telemetry, regimes):  # the regime is the age of the last accepted reading at the tick
        fresh_fix = t.fix_age <= cfg.fix_timeout_s
        if r is RobotRegime.LIVE:
            assert t.robot_age <= 0.2 and not (fresh_fix and t.safe_mode)
        elif r is RobotRegime.ODOMETRY:
            assert 0.2 < t.robot_age <= 1.0 and not (fresh_fix and t.safe_mode)
        elif r is RobotRegime.STALE:
            assert t.robot_age > 1.0 and t.safe_mode  # braking
    last = telemetry[-1]
    assert last.robot_received == feed.robot_sent == stats.robot_received
    assert (last.robot_rejected_nonfinite, last.robot_refused_jump, last.robot_refused_plan,
            last.robot_refused_time) == (1, 1, 1, 1)
    assert last.robot_rejected_decode == last.robot_rejected_signature == last.robot_refused_nonfinite == 0
    assert stats.robot_refused == 4 and stats.robot_stale_ticks == regimes.count(RobotRegime.STALE)

    rec = read_log(tmp_path / "robot.lcmlog")
    assert len(rec.robots) == feed.robot_sent
    result = replay(rec)
    assert result.missing_robot == 0 and result.compared == len(telemetry)
    assert result.max_abs_diff_command == 0.0 and result.safe_mode_mismatches == 0


def test_a_first_camera_frame_fix_is_placed_with_the_robot_pose() -> None:
    from fovmpc.realtime.controller_node import first_position
    from fovmpc.vehicle.ground_robot import rotation_z

    c = np.array([0.5, -0.2, 17.0])
    robot = m.robot_to_lcm(RobotReading(1.0, np.array([3.0, -1.0, 0.0]), np.pi / 3, 1.0, 0.0,
                                        camera_offset=np.array([0.1, 0.0, 0.3])))
    want = np.array([3.0, -1.0, 0.0]) + rotation_z(np.pi / 3) @ (np.array([0.1, 0.0, 0.3]) + c)
    np.testing.assert_allclose(first_position(PositionFix(1.0, c, frame="camera"), robot), want, atol=1e-12)
    np.testing.assert_array_equal(first_position(PositionFix(1.0, c), None), c)  # world frame: as it is
    with pytest.raises(ValueError, match="camera-frame fix needs a robot reading"):
        first_position(PositionFix(1.0, c, frame="camera"), None)


def test_a_flood_of_valid_fixes_costs_bounded_work_per_tick() -> None:
    """200 valid fixes between every two loop turns (one turn per tick): each tick decodes one (the newest is
    acceptable), the rest are dropped unread and counted — whatever the machine's speed."""
    from fovmpc.controller import ControllerConfig
    from fovmpc.realtime import messages as msgs
    from fovmpc.realtime.controller_node import ControllerNode
    from fovmpc.realtime.transport import Bus
    from fovmpc.sensors.base import PositionFix

    bus = Bus("memq://")
    node = ControllerNode("memq://", ControllerConfig())
    examined: list[int] = []
    sent = [0]
    dispatched: list[int] = []  # ns, when each fix was dispatched (the node's callback runs in the same handle)
    ticks: list[tuple[int, int]] = []  # (release, start) of each tick, ns
    bus.subscribe(msgs.CHANNEL_POSITION, lambda channel, data: dispatched.append(time.monotonic_ns()))

    def on_telemetry(channel: str, data: bytes) -> None:
        tele = msgs.decode(channel, data)
        ticks.append((tele.tick_utime * 1000, tele.tick_utime * 1000 + tele.release_delay_us * 1000 + 999))

    bus.subscribe(msgs.CHANNEL_TELEMETRY, on_telemetry)

    def stop() -> bool:  # called once per turn of the node's loop
        examined.append(node.inbox.examined)
        m = msgs.fix_to_lcm(PositionFix(0.0, np.array([0.0, 0.0, 17.0])))
        m.utime = msgs.monotonic_utime()
        data = m.encode()
        for _ in range(200):
            bus.publish(msgs.CHANNEL_POSITION, data)
        sent[0] += 200
        return len(examined) >= 80

    stats = node.run(stop, bus=bus)
    per_turn = np.diff(examined[-30:])  # in the tick loop (the first turns wait for the first fix)
    assert stats.ticks >= 20 and stats.fixes >= 0.5 * sent[0], (stats, sent)
    assert per_turn.max() <= 3 * ControllerNode._KEEP, per_turn  # fix, IMU, robot: at most _KEEP checks each
    assert per_turn.max() <= 2, per_turn  # in fact: the newest fix is acceptable, so about one decode per tick
    assert stats.fixes_superseded > 0.9 * (stats.fixes - stats.ticks)  # the rest dropped unread
    assert node.inbox.examined < 0.02 * stats.fixes
    # the callbacks never run into a tick: between a release and the tick's start at most one fix is dispatched
    # (Bus.pump's deadline), whatever the machine's speed
    d = np.array(dispatched)
    late = [int(((d >= r) & (d <= s)).sum()) for r, s in ticks]
    assert max(late) <= 1, late
    bus.close()
