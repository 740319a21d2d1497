"""What MavlinkLink sends, decoded by pymavlink itself field by field, and what it refuses on input; real UDP
on 127.0.0.1."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from fovmpc.bridges.mavlink import (  # noqa: E402
    TYPE_MASK_ATTITUDE_THRUST,
    MavlinkConfig,
    MavlinkLink,
    mavutil,
    px4_custom_mode,
    px4_main_mode,
)


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)


def _drain(conn, want: int, deadline_s: float = 10.0) -> list:
    got: list = []
    end = time.monotonic() + deadline_s
    while len(got) < want and time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is not None and m.get_type() != "BAD_DATA":
            got.append(m)
    return got


@pytest.fixture
def pair():
    port = _free_port()
    mu = mavutil()
    vehicle = mu.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1, dialect="common")
    links = []

    def make(autopilot: str = "px4", key: bytes | None = None):
        link = MavlinkLink(f"udpout:127.0.0.1:{port}", MavlinkConfig(autopilot=autopilot, key=key))
        links.append(link)
        return link

    yield vehicle, make
    for link in links:
        link.close()
    vehicle.close()


def test_setpoint_heartbeat_and_commands_field_by_field(pair) -> None:
    vehicle, make = pair
    link = make("px4")
    link.send_heartbeat()
    q = np.array([0.9, 0.1, -0.2, 0.3])
    assert link.send_attitude(q, 0.42)
    assert link.send_attitude(q, 1.7)  # clamped
    assert not link.send_attitude([0.0, 0.0, 0.0, 0.0], 0.5)  # zero quaternion: never sent
    assert not link.send_attitude([math.nan, 0.0, 0.0, 1.0], 0.5)
    assert not link.send_attitude(q, math.inf)
    link.request_streams(50.0)
    link.request_control_mode()
    link.land()
    msgs = _drain(vehicle, 8)
    kinds = [m.get_type() for m in msgs]
    assert kinds == ["HEARTBEAT", "SET_ATTITUDE_TARGET", "SET_ATTITUDE_TARGET"] + ["COMMAND_LONG"] * 5
    hb = msgs[0]
    assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()) == (18, 8, 255, 191)
    sp = msgs[1]
    assert sp.target_system == 1 and sp.target_component == 1
    assert sp.type_mask == TYPE_MASK_ATTITUDE_THRUST == 0b111
    np.testing.assert_allclose(sp.q, q / np.linalg.norm(q), atol=1e-7)
    assert sp.thrust == pytest.approx(0.42, abs=1e-7)
    assert (sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate) == (0.0, 0.0, 0.0)
    assert msgs[2].thrust == 1.0
    assert link.refused_setpoints == 3 and link.clamped_thrust == 1 and link.sent["setpoint"] == 2
    intervals = msgs[3:6]
    assert [m.command for m in intervals] == [511, 511, 511]
    assert [int(m.param1) for m in intervals] == [31, 32, 105]  # ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU
    assert all(m.param2 == pytest.approx(20000.0) for m in intervals)  # µs at 50 Hz
    mode = msgs[6]
    assert (mode.command, mode.param1, mode.param2, mode.param3) == (176, 1.0, 6.0, 0.0)  # custom main mode 6
    assert msgs[7].command == 21  # MAV_CMD_NAV_LAND


def test_ardupilot_asks_for_guided_nogps(pair) -> None:
    vehicle, make = pair
    link = make("ardupilot")
    link.request_control_mode()
    link.arm()
    m = _drain(vehicle, 2)
    assert (m[0].command, m[0].param1, m[0].param2) == (176, 1.0, 20.0)
    assert (m[1].command, m[1].param1) == (400, 1.0)


def test_px4_custom_mode_bits() -> None:
    assert px4_custom_mode(6) == 6 << 16 == 393216
    assert px4_main_mode(px4_custom_mode(4, 6)) == 4
    assert px4_custom_mode(4, 6) >> 24 == 6


def test_signed_setpoints_carry_a_valid_signature(pair) -> None:
    vehicle, make = pair
    key = bytes(range(32))
    vehicle.setup_signing(key, sign_outgoing=False, allow_unsigned_callback=lambda *_: False)
    link = make("px4", key=key)
    link.send_attitude([1.0, 0.0, 0.0, 0.0], 0.5)
    msgs = _drain(vehicle, 1)
    assert msgs and msgs[0].get_type() == "SET_ATTITUDE_TARGET" and msgs[0].get_signed()
    other = make("px4", key=bytes(32))  # a wrong key: the vehicle's parser refuses it
    other.send_attitude([1.0, 0.0, 0.0, 0.0], 0.5)
    assert _drain(vehicle, 1, 1.0) == []


def test_inputs_refused_and_counted_never_raised() -> None:
    port = _free_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", MavlinkConfig())
    mu = mavutil()
    good = mu.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, dialect="common")
    stranger = mu.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=7, source_component=1,
                                     dialect="common")
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        good.mav.local_position_ned_send(1, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
        good.mav.attitude_quaternion_send(1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        good.mav.highres_imu_send(1, 0.0, 0.0, 1e6, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
        stranger.mav.local_position_ned_send(1, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
        raw.sendto(b"\xfd\x09\x00\x00\x00\x01\x01\x20\x00\x00garbage-garbage", ("127.0.0.1", port))
        raw.sendto(bytes(range(256)), ("127.0.0.1", port))
        end = time.monotonic() + 10.0
        while (link.telemetry.custom_mode is None or link.telemetry.position_ned is None) and time.monotonic() < end:
            # garbage may swallow the start of the next datagram (one more BAD_DATA): send again until it lands
            good.mav.local_position_ned_send(2, 1.0, 2.0, -17.0, 0.1, 0.2, 0.3)
            good.mav.heartbeat_send(2, 12, 1 | 128, px4_custom_mode(6), 4)
            time.sleep(0.02)
            link.poll()
        tm = link.telemetry
        np.testing.assert_allclose(tm.position_ned, [1.0, 2.0, -17.0], atol=1e-6)
        assert tm.armed and link.in_control_mode()
        assert link.rejected["nonfinite"] == 1 and link.rejected["zero_quaternion"] == 1
        assert link.rejected["implausible"] == 1 and link.rejected["sysid"] == 1
        assert link.rejected["bad_data"] >= 1
        assert tm.quaternion is None and tm.imu is None
    finally:
        raw.close()
        good.close()
        stranger.close()
        link.close()


def test_config_refuses_bad_values() -> None:
    with pytest.raises(ValueError, match="autopilot"):
        MavlinkConfig(autopilot="inav")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="key"):
        MavlinkConfig(key=b"short")
    with pytest.raises(ValueError, match="target_system"):
        MavlinkConfig(target_system=300)


def test_boot_clock_removes_the_links_jitter() -> None:
    """Messages stamped every 10 ms on the vehicle, received with 0-30 ms of random delay: the mapped times are
    10 ms apart once a least-delayed message was seen, never later than their receipt; a reboot starts over."""
    from fovmpc.bridges.mavlink import BootClock

    rng = np.random.default_rng(1)
    clock = BootClock()
    true_offset = 100.0
    mapped = []
    for k in range(200):
        boot = 5.0 + 0.01 * k
        received = boot + true_offset + 0.001 + (0.0 if k == 3 else rng.uniform(0.002, 0.03))
        t = clock.local(boot, received)
        assert t <= received
        mapped.append(t)
    np.testing.assert_allclose(np.diff(mapped[4:]), 0.01, atol=1e-9)
    assert clock.offset == pytest.approx(true_offset + 0.001)
    assert clock.local(0.5, 300.0) == pytest.approx(300.0)  # rebooted: the offset is measured again


def test_odometry_body_velocity_is_rotated_into_ned_and_bad_frames_refused() -> None:
    from fovmpc.bridges.frames import matrix_from_quaternion

    port = _free_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", MavlinkConfig(position_source="odometry"))
    veh = mavutil().mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
                                       dialect="common")
    q = np.array([0.9, 0.1, -0.2, 0.3])
    q /= np.linalg.norm(q)
    v_body = np.array([1.0, -2.0, 0.5])
    nan21 = [math.nan] * 21
    try:
        veh.mav.odometry_send(1000, 8, 12, 0.0, 0.0, 0.0, list(q), 0.0, 0.0, 0.0, 0, 0, 0, nan21, nan21)  # frame 8
        end = time.monotonic() + 10.0
        while link.telemetry.position_ned is None and time.monotonic() < end:
            veh.mav.odometry_send(2000, 1, 12, 1.0, 2.0, -17.0, list(q), *v_body, 0, 0, 0, nan21, nan21)
            time.sleep(0.02)
            link.poll()
        tm = link.telemetry
        np.testing.assert_allclose(tm.position_ned, [1.0, 2.0, -17.0], atol=1e-6)
        np.testing.assert_allclose(tm.quaternion, q, atol=1e-6)
        np.testing.assert_allclose(tm.velocity_ned, matrix_from_quaternion(q) @ v_body, atol=1e-5)
        assert tm.attitude_time == tm.position_time and link.rejected["frame"] == 1
    finally:
        veh.close()
        link.close()
