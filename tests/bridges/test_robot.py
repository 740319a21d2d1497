"""The camera's pose from the robot's ``robot_state_t`` over a real LCM bus (LCM's TCP service on 127.0.0.1):
the frame of each reading, refusals, and ``fovmpc fly --robot-lcm`` end to end against the MAVLink test vehicle
(stale robot state → the ladder's brake, and back)."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lcm")

from fovmpc.bridges.frames import ENU_NED  # noqa: E402
from fovmpc.bridges.robot import RobotFrame, frame_of_robot  # noqa: E402
from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime import transport as tr  # noqa: E402
from fovmpc.sensors.base import RobotReading  # noqa: E402

from .conftest import ORIGIN  # noqa: E402


@pytest.fixture(scope="module")
def bus_url():  # noqa: ANN201
    try:
        svc = tr.TcpService().start()
    except tr.JavaMissing as exc:
        pytest.skip(str(exc))
    try:
        yield svc.url
    finally:
        svc.stop()


def _reading(x: float, y: float, heading: float, offset: tuple[float, float, float], utime: int | None = None):
    r = RobotReading(time=0.0, position=np.array([x, y, 0.0]), heading=heading, speed=0.0, turn_rate=0.0,
                     camera_offset=np.array(offset))
    m = msgs.robot_to_lcm(r)
    m.utime = msgs.monotonic_utime() if utime is None else utime
    return m


def test_frame_of_robot_places_the_camera() -> None:
    """Heading π/2 (facing north), camera 1 m ahead and 0.5 m up of the robot at (east 2, north 3): the camera
    is at east 2, north 4, up 0.5, and fovmpc's x axis points north."""
    f = frame_of_robot(2.0, 3.0, math.pi / 2, (1.0, 0.0, 0.5))
    assert np.allclose(f.origin_ned, (4.0, 2.0, -0.5), atol=1e-12)
    assert np.allclose(f.vector_to_ned([1.0, 0.0, 0.0]), (1.0, 0.0, 0.0), atol=1e-12)  # W's x: north
    assert np.allclose(f.position_from_ned(f.origin_ned), 0.0, atol=1e-12)


def test_robot_frame_follows_the_bus_and_refuses_bad_readings(bus_url: str) -> None:
    lcm = pytest.importorskip("lcm")
    pub = lcm.LCM(bus_url)
    src = RobotFrame(bus_url)
    try:
        assert src.frame is None and src.age(time.monotonic()) == math.inf
        headings = [0.0, 0.1, 0.2, 0.3]
        for i, h in enumerate(headings):
            pub.publish(msgs.CHANNEL_ROBOT, _reading(1.0 + i, -1.0, h, (0.2, 0.0, 0.4)).encode())
            time.sleep(0.01)
        bad = _reading(0.0, 0.0, 0.0, (0.0, 0.0, 0.0))
        bad.x = math.nan
        pub.publish(msgs.CHANNEL_ROBOT, bad.encode())
        pub.publish(msgs.CHANNEL_ROBOT, b"\x00" * 12)
        old = _reading(9.0, 9.0, 0.0, (0.0, 0.0, 0.0), utime=1)  # older than the newest: not news
        pub.publish(msgs.CHANNEL_ROBOT, old.encode())
        end = time.monotonic() + 5.0
        while time.monotonic() < end and src.accepted + sum(src.rejected.values()) < 7:
            src.poll()
            time.sleep(0.01)
        assert src.accepted == 4
        assert src.rejected.get("decode", 0) == 1 and src.rejected.get("time", 0) == 1
        assert sum(src.rejected.values()) == 3
        f = src.frame
        want = frame_of_robot(4.0, -1.0, 0.3, (0.2, 0.0, 0.4))
        assert f == want
        c, s = math.cos(0.3), math.sin(0.3)
        assert np.allclose(ENU_NED @ np.array(f.origin_ned), (4.0 + 0.2 * c, -1.0 + 0.2 * s, 0.4), atol=1e-12)
        assert len(src.take()) == 4 and src.take() == []
    finally:
        src.close()


def test_fly_takes_the_camera_pose_from_the_robot_and_brakes_when_it_goes_stale(bus_url: str, vehicle,
                                                                              scenario_file: Path,
                                                                              tmp_path: Path) -> None:
    """The vehicle's camera is at ORIGIN (NED); fly is given no --origin-ned (the NED origin, 3.6 m off: the
    start-up check would refuse it) but the robot's state, which places the camera there. The robot goes quiet
    for 0.6 s every 2 s: each time the ladder brakes (cause "robot", never a land) and resumes by itself."""
    pytest.importorskip("pymavlink")
    lcm = pytest.importorskip("lcm")
    from fovmpc.cli import main

    n, e, d = (float(x) for x in ORIGIN.split(","))
    east, north, up = e, n, -d  # the camera in the robot's (local ENU) world
    offset = (0.3, 0.0, up)  # mounted 0.3 m ahead of the robot's ground point, heading 0 (east)
    pub = lcm.LCM(bus_url)
    stop = threading.Event()
    quiet: list[float] = []
    t_start = time.monotonic()

    def publish() -> None:
        while not stop.is_set():
            t = time.monotonic() - t_start
            if t % 2.0 >= 1.4:  # quiet for 0.6 s every 2 s (the flight's phases are not visible from here)
                if not quiet or time.monotonic() - quiet[-1] > 1.0:
                    quiet.append(time.monotonic())
            else:
                pub.publish(msgs.CHANNEL_ROBOT, _reading(east - 0.3, north, 0.0, offset).encode())
            time.sleep(0.02)

    th = threading.Thread(target=publish, daemon=True)
    v = vehicle("px4", "--hover-thrust", "0.5")
    th.start()
    try:
        rc = main(["fly", "--autopilot", "px4", "--link", v.link, "--scenario", str(scenario_file), "--out",
                   str(tmp_path / "out"), "--robot-lcm", bus_url, "--hover-thrust", "0.6", "--duration", "4"])
    finally:
        stop.set()
        th.join()
    stats = v.stop()
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    b = s["bridge"]
    assert s["violation_steps"] == 0 and stats["time_outside_s"] == 0.0
    assert b["robot"]["accepted"] > 50 and b["robot"]["rejected"] == {}
    tr_ = b["failsafe"]["transitions"]
    pairs = [(x["from"], x["to"], x["cause"]) for x in tr_]
    cycle = [("fresh", "brake", "robot"), ("brake", "fresh", "fresh")]
    assert len(pairs) >= 2 and pairs == (cycle * len(pairs))[: len(pairs)]  # it may end mid-brake
    assert len(quiet) >= 3  # the flight lasted through several quiet spells
    assert b["failsafe"]["brake_ticks"] > 0  # at least one of them while in the control mode
    # the robot's readings are in the flight's log
    from fovmpc.realtime.logs import read_log

    rec = read_log(tmp_path / "out" / "fly.lcmlog")
    assert len(rec.robots) == b["robot"]["accepted"]
