"""The simulator node's world is the offline world: same builder, seeds, disturbances, sensors and pushes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from fovmpc.realtime.sim_node import SimNode, build_sim_world  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, ScenarioError, load_scenario  # noqa: E402
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand  # noqa: E402

HOVER = AttitudeCommand(0.0, 0.0, 0.0, GRAVITY)


@pytest.mark.parametrize("name, pushes", [
    ("rotorpy_push.toml", [{"time": 0.2, "face": "+x", "margin": 0.07, "speed": 0.09, "duration": 0.3}]),
    ("rotorpy_gusts.toml", [{"time": 0.3, "delta_v": [0.5, 0.0, 0.0]}]),
])
def test_realtime_world_steps_exactly_like_the_offline_one(name: str, pushes: list) -> None:
    """With the offline physics step, the node's world gives the same states, fixes and IMU samples, hand
    pushes, impulses and gusts included."""
    sc = load_scenario(SCENARIO_DIR / name, {"duration": 1.0, "pushes": pushes,
                                             "noise": {"position_std": 0.01},
                                             "rotorpy": {"physics_dt": 0.005}, "realtime": {"rate_hz": 100.0}})
    offline = sc.build_world()
    online = build_sim_world(sc)
    dt = 0.01
    moved = False
    for k in range(80):
        a = offline.begin_step(k * dt, dt)
        b = online.begin_step(k * dt, dt)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        (fa, ia), (fb, ib) = offline.sense(a), online.sense(b)
        np.testing.assert_array_equal(fa.position, fb.position)
        np.testing.assert_array_equal(ia.specific_force, ib.specific_force)
        offline.plant.step(HOVER, dt)
        online.plant.step(HOVER, dt)
        moved |= bool(np.abs(a.velocity).max() > 0.05)
    assert moved  # the push acted


def test_node_takes_the_scenario_rate_and_fov() -> None:
    sc = load_scenario(SCENARIO_DIR / "hil.toml", {"realtime": {"rate_hz": 50.0}})
    node = SimNode("memq://", sc)
    assert node.period_ns == 20_000_000 and node.fov == sc.mpc.fov
    with pytest.raises(ValueError, match="Scenario"):
        SimNode("memq://", object())  # type: ignore[arg-type]


def test_realtime_table_is_validated(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "s.toml"
    p.write_text('plant = "rotorpy"\n[realtime]\nphysics_dt = 0.005\n')
    with pytest.raises(ScenarioError, match=r"s.toml:3: realtime.physics_dt is gone: .*\[rotorpy\] physics_dt"):
        load_scenario(p)
    p.write_text('plant = "rotorpy"\n[rotorpy]\nphysics_dt = 0.02\n')
    with pytest.raises(ScenarioError, match=r"rotorpy.physics_dt must be ≤ 1/realtime.rate_hz"):
        load_scenario(p)
    p.write_text('[realtime]\nrate = 3\n')
    with pytest.raises(ScenarioError, match="realtime: unknown key"):
        load_scenario(p)


def test_realtime_world_drives_the_robot_exactly_like_the_offline_one() -> None:
    """A ``[robot]`` scenario: the node's world gives the same robot readings (plan included) and the same
    camera-frame fixes as offline."""
    sc = load_scenario(SCENARIO_DIR / "robot_figure8_camera.toml", {"duration": 1.0,
                                                                    "rotorpy": {"physics_dt": 0.005}})
    offline = sc.build_world()
    online = build_sim_world(sc)
    assert offline.robot is not None and online.robot is not None
    dt, fixes = 0.01, 0
    for k in range(40):
        a, b = offline.begin_step(k * dt, dt), online.begin_step(k * dt, dt)
        (fa, _), (fb, _) = offline.sense(a), online.sense(b)
        ra, rb = offline.robot_reading(), online.robot_reading()
        assert ra.time == rb.time and ra.heading == rb.heading
        np.testing.assert_array_equal(ra.position, rb.position)
        np.testing.assert_array_equal(ra.plan_accelerations, rb.plan_accelerations)
        assert (fa is None) == (fb is None)
        if fa is not None:
            assert fa.frame == fb.frame == "camera"
            np.testing.assert_array_equal(fa.position, fb.position)
            fixes += 1
        for w in (offline, online):
            w.plant.step(HOVER, dt)
            w.end_step(dt)
    assert fixes > 5
    assert online.robot.state().time == pytest.approx(0.4)


def test_node_publishes_the_robot_at_its_rate_and_its_pose_in_the_truth() -> None:
    from fovmpc.realtime import messages as m
    from fovmpc.realtime.transport import Bus
    from fovmpc.sensors.camera import camera_frame
    from fovmpc.vehicle.ground_robot import rotation_z

    sc = load_scenario(SCENARIO_DIR / "robot_figure8.toml", {"realtime": {"robot_rate_hz": 50.0}})
    bus = Bus("memq://")
    got: dict[str, list] = {m.CHANNEL_ROBOT: [], m.CHANNEL_TRUTH: [], m.CHANNEL_POSITION: []}
    for ch in got:
        bus.subscribe(ch, lambda channel, data: got[channel].append(m.decode(channel, data)))
    stats = SimNode("memq://", sc).run(lambda: False, duration_s=0.5, bus=bus)
    while bus.pump(0.0):  # what the node published after its last wait
        pass
    robots, truth = got[m.CHANNEL_ROBOT], got[m.CHANNEL_TRUTH]
    assert stats.steps == len(truth) >= 2 and robots  # RotorPy may not keep pace here: releases are skipped
    steps = {tr.utime for tr in truth}
    for r in robots:
        assert m.check_message(m.CHANNEL_ROBOT, r) is None
        assert r.n_plan == sc.mpc.horizon  # the plan predictor: the robot publishes its plan
        assert r.utime in steps  # stamped with the robot's time, the step's
    gaps = np.diff([r.utime for r in robots])
    assert (gaps >= 20_000).all()  # at most 50 Hz
    assert not any(f.camera_frame for f in got[m.CHANNEL_POSITION])  # world-frame fixes in this scenario
    for tr in truth:
        assert tr.has_robot
        R = rotation_z(tr.camera_heading)
        np.testing.assert_allclose(tr.reference_position, np.array(tr.camera_position) + R @ sc.mpc.reference,
                                   atol=1e-9)
        seen = camera_frame(np.array(tr.position), np.array(tr.camera_position), tr.camera_heading)
        assert tr.inside_fov == bool(sc.mpc.fov.contains(seen))


def test_robot_rate_divides_the_step_rate() -> None:
    from fovmpc.world.spec import RealtimeSpec

    assert RealtimeSpec().robot_every == 1 and RealtimeSpec(robot_rate_hz=25.0).robot_every == 4
    for bad in (30.0, 200.0, 0.0, float("nan")):
        with pytest.raises(ValueError, match="realtime.robot_rate_hz"):
            RealtimeSpec(robot_rate_hz=bad)


class _LateClock:
    """The monotonic clock plus an offset the test raises: the node finds itself late at chosen steps."""

    def __init__(self) -> None:
        import time

        self._now = time.monotonic_ns
        self.offset_ns = 0

    def __call__(self) -> int:
        return self._now() + self.offset_ns


def test_a_late_simulator_catches_up_step_by_step_and_declares_an_overrun_beyond_its_limit() -> None:
    """Made late on purpose (its clock jumps 45 ms at step 20, then 0.5 s at step 40): the plant integrates
    every missed release at the 10 ms step (so each truth is bit for bit the plant stepped ``tick`` times at
    10 ms with the held hover command, never one long step), and beyond ``max_catchup`` it counts an overrun
    and re-anchors its clock instead of integrating half a second at once."""
    from fovmpc.realtime import messages as msgs
    from fovmpc.realtime.transport import Bus

    sc = load_scenario(SCENARIO_DIR / "hil.toml", {"duration": 2.0})
    bus = Bus("memq://")
    clock = _LateClock()
    truth: list = []

    def on_truth(channel: str, data: bytes) -> None:
        m = msgs.decode(channel, data)
        truth.append(m)
        if m.step == 20 and clock.offset_ns == 0:
            clock.offset_ns = 45_000_000  # 4.5 periods (at least three releases, counted from the next one)
        elif len(truth) == 40:
            clock.offset_ns += 500_000_000  # 50 periods late: beyond the limit

    bus.subscribe(msgs.CHANNEL_TRUTH, on_truth)
    node = SimNode("memq://", sc, max_catchup=10, monotonic_ns=clock)
    stats = node.run(lambda: len(truth) >= 70, bus=bus)
    assert stats.catchup_steps >= 3 and stats.overruns >= 1, stats
    steps = [t.step for t in truth]
    gaps = np.diff(steps)
    assert gaps.min() >= 1 and gaps.max() <= 11, steps  # never more than the limit integrated at once
    i = steps.index(20)
    assert max(gaps[i:i + 3]) >= 4, steps  # three or more releases skipped right after the jump, caught up
    assert steps[-1] < 120  # the half second was not simulated (re-anchored), the run went on from there
    reference = build_sim_world(sc)
    done = 0
    for t in truth:
        while done < t.step:
            reference.begin_step(done * 0.01, 0.01)
            reference.plant.step(HOVER, 0.01)
            done += 1
        st = reference.plant.state()
        np.testing.assert_array_equal(np.array(t.position), st.position)
        np.testing.assert_array_equal(np.array(t.velocity), st.velocity)
    bus.close()


def test_with_a_camera_node_the_simulator_triggers_it_and_publishes_no_fix(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``--camera-node``: no fix of its own, a signed trigger per frame on the camera's grid (60 Hz here,
    every 5 ms-aligned step at or after k / 60 s) carrying the truth of its step."""
    from fovmpc.realtime import messages as m
    from fovmpc.realtime.signing import Verifier, new_key
    from fovmpc.realtime.transport import Bus
    from fovmpc.vehicle.attitude import rotation_zyx

    from .test_camera_node import lab_linear

    sc = load_scenario(lab_linear(tmp_path))
    key = new_key()
    bus = Bus("memq://")
    got: dict[str, list] = {m.CHANNEL_CAMERA_TRIGGER: [], m.CHANNEL_TRUTH: [], m.CHANNEL_POSITION: []}
    for ch in got:
        bus.subscribe(ch, lambda channel, data: got[channel].append(data))
    stats = SimNode("memq://", sc, key=key, camera_node=True).run(lambda: False, duration_s=0.5, bus=bus)
    while bus.pump(0.0):
        pass
    assert got[m.CHANNEL_POSITION] == []
    inbox = m.Inbox(Verifier(key))
    triggers = [inbox.receive(m.CHANNEL_CAMERA_TRIGGER, d) for d in got[m.CHANNEL_CAMERA_TRIGGER]]
    assert all(t is not None for t in triggers) and inbox.rejections.as_dict() == {}
    truth = {tr.utime: tr for tr in (m.decode(m.CHANNEL_TRUTH, d) for d in got[m.CHANNEL_TRUTH])}
    assert stats.steps == len(truth) and len(triggers) >= 0.5 * 0.6 * len(truth)  # 60 of every 100 steps
    assert [t.frame for t in triggers] == list(range(len(triggers)))
    times = [t.time for t in triggers]
    assert len(set(int(x * 60 + 1e-9) for x in times)) == len(times)  # one frame per 1/60 s slot
    for t in triggers:
        tr = truth[t.utime]  # taken at a step: the step's truth
        assert abs(t.time - tr.sim_time) < 1e-9 and list(t.position) == list(tr.position)
        np.testing.assert_allclose(np.array(t.rotation).reshape(3, 3), rotation_zyx(*tr.attitude), atol=1e-12)
        assert not t.has_robot


def test_with_a_camera_node_no_frame_is_triggered_in_a_dropout(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from fovmpc.realtime import messages as m
    from fovmpc.realtime.transport import Bus

    from .test_camera_node import lab_linear

    path = lab_linear(tmp_path)
    path.write_text(path.read_text().replace("[noise]\n", "[noise]\ndropouts = [[0.1, 0.3]]\n"))
    sc = load_scenario(path)
    assert sc.noise.dropouts == ((0.1, 0.3),)
    bus = Bus("memq://")
    got: list = []
    bus.subscribe(m.CHANNEL_CAMERA_TRIGGER, lambda channel, data: got.append(m.decode(channel, data)))
    SimNode("memq://", sc, camera_node=True).run(lambda: False, duration_s=0.5, bus=bus)
    while bus.pump(0.0):
        pass
    times = [t.time for t in got]
    assert times and not any(0.1 <= x < 0.3 for x in times)
    assert any(x < 0.1 for x in times) and any(x >= 0.3 for x in times)


def test_camera_node_needs_a_camera_table() -> None:
    with pytest.raises(ValueError, match=r"--camera-node: .* has no \[camera\] table"):
        SimNode("memq://", load_scenario(SCENARIO_DIR / "hil_linear.toml"), camera_node=True)
