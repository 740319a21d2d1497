"""The MAVLink test vehicle follows the documented autopilot rules: driven by a bare pymavlink client over
127.0.0.1 UDP (the vehicle runs in a thread of this process)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("pymavlink")

from fovmpc.bridges.mavlink import mavutil, px4_custom_mode  # noqa: E402
from fovmpc.bridges.testvehicle import MavlinkVehicle, VehicleParams, parse_cuts  # noqa: E402
from fovmpc.runs.scenario import load_scenario  # noqa: E402

from .conftest import free_port  # noqa: E402


class Client:
    def __init__(self, autopilot: str, scenario: Path, **params) -> None:
        port = free_port()
        self.stop = False
        self.vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{port}", load_scenario(scenario),
                                      VehicleParams(autopilot=autopilot, **params))
        self.stats = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        self.conn = mavutil().mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                                 source_component=191, dialect="common")

    def _run(self) -> None:
        self.stats = self.vehicle.run(lambda: self.stop, duration_s=60.0)

    def close(self):
        self.stop = True
        self.thread.join(30)
        self.conn.close()
        return self.stats

    def heartbeat(self, custom_mode: int | None = None, timeout: float = 10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.conn.mav.heartbeat_send(18, 8, 0, 0, 4)
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
            if m is not None and (custom_mode is None or m.custom_mode == custom_mode):
                return m
        raise AssertionError(f"no heartbeat with custom_mode={custom_mode}")

    def command(self, cmd: int, *p: float, timeout: float = 5.0) -> int:
        p = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
            if m is not None and m.command == cmd:
                return int(m.result)
        raise AssertionError(f"no ack for command {cmd}")

    def stream(self, seconds: float, q=(1.0, 0.0, 0.0, 0.0), thrust: float = 0.5, hz: float = 20.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.conn.mav.set_attitude_target_send(0, 1, 1, 7, list(q), 0.0, 0.0, 0.0, thrust)
            time.sleep(1.0 / hz)


@pytest.fixture
def client(scenario_file: Path):
    made = []

    def make(autopilot: str = "px4", **params) -> Client:
        c = Client(autopilot, scenario_file, **params)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def test_px4_heartbeat_streams_offboard_rule_and_offboard_loss(client) -> None:
    c = client("px4", com_of_loss_t=0.5)
    hb = c.heartbeat()
    assert hb.autopilot == 12 and hb.custom_mode == px4_custom_mode(3) and hb.base_mode & 128  # POSCTL, armed
    # streams: only when asked, at the interval asked
    assert c.command(511, 32, 50_000) == 0  # LOCAL_POSITION_NED at 20 Hz
    got = []
    end = time.monotonic() + 3.0
    while len(got) < 10 and time.monotonic() < end:
        m = c.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        if m is not None:
            got.append(time.monotonic())
    assert len(got) == 10 and (got[-1] - got[0]) / 9 > 0.03  # ~50 ms apart, not at the loop's 5 ms
    # OFFBOARD without a stream: refused
    assert c.command(176, 1, 6, 0) == 1  # MAV_RESULT_TEMPORARILY_REJECTED
    # a stream of zero quaternions is no proof of life
    c.stream(1.3, q=(0.0, 0.0, 0.0, 0.0))
    assert c.command(176, 1, 6, 0) == 1
    # > 2 Hz for more than a second: accepted
    c.stream(1.3)
    assert c.command(176, 1, 6, 0) == 0
    # stop streaming: COM_OF_LOSS_T later the vehicle falls back to position mode by itself
    time.sleep(1.0)
    c.heartbeat(px4_custom_mode(3), timeout=5.0)
    stats = c.close()
    assert [m[1] for m in stats.modes] == [px4_custom_mode(3), px4_custom_mode(6), px4_custom_mode(3)]
    (t_in, _), (t_out, _) = stats.modes[1], stats.modes[2]
    assert 0.0 < t_out - t_in < 3.0  # COM_OF_LOSS_T (0.5 s) after the last setpoint, which came just before
    assert stats.refused_setpoints > 0
    assert any("COM_OF_LOSS_T" in e[1] for e in stats.events)


def test_ardupilot_guided_nogps_and_guid_timeout(client) -> None:
    c = client("ardupilot", guid_timeout=0.5)
    hb = c.heartbeat()
    assert hb.autopilot == 3 and hb.custom_mode == 5  # LOITER
    assert c.command(176, 1, 20) == 0  # GUIDED_NOGPS needs no pre-stream
    c.heartbeat(20)
    c.stream(0.5)
    time.sleep(1.0)  # past GUID_TIMEOUT: level hover, still GUIDED_NOGPS
    assert c.heartbeat().custom_mode == 20
    assert c.command(21) == 0  # land
    c.heartbeat(9)
    c.close()


def test_parse_cuts() -> None:
    assert parse_cuts("1.5:0.5, 3:2") == ((1.5, 0.5), (3.0, 2.0))
    assert parse_cuts("") == ()
    with pytest.raises(ValueError, match="--cut"):
        parse_cuts("1.5")
    with pytest.raises(ValueError, match="duration"):
        parse_cuts("1:0")
    with pytest.raises(ValueError, match="hover_thrust"):
        VehicleParams(hover_thrust=math.inf)


@pytest.mark.parametrize("options", [0, 8])
def test_ardupilot_thrust_is_a_climb_rate_without_guid_options_bit_3(client, options: int) -> None:
    """thrust 0.8 from a hover: without bit 3 a steady 1.5 m/s climb ((0.8 − 0.5)·2·2.5); with it a thrust of
    1.6 g on a 0.5-hover vehicle, an acceleration of 0.6 g."""
    c = client("ardupilot", guid_options=options, hover_thrust=0.5)
    c.heartbeat()
    assert c.command(511, 32, 20_000) == 0
    assert c.command(176, 1, 20) == 0
    c.stream(1.0, q=(1.0, 0.0, 0.0, 0.0), thrust=0.8, hz=50.0)
    vz = None
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        m = c.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
        c.conn.mav.set_attitude_target_send(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.8)
        if m is not None:
            vz = m.vz
    c.close()
    assert vz is not None
    if options & 8:
        assert vz < -10.0  # NED: accelerating upwards for ~2 s at 0.6 g
    else:
        assert -2.0 < vz < -1.0  # NED: the climb-rate demand, 1.5 m/s up
