"""The Crazyflie bridge on cflib's own packet encoding: a link object implementing cflib's CRTPDriver interface
captures the CRTP packets cflib's Commander builds (the radio is the only thing absent)."""

from __future__ import annotations

import math
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("cflib")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crtp.crtpdriver import CRTPDriver  # noqa: E402

from fovmpc.bridges.crazyflie import THRUST_COMMAND_MAX, CrazyflieBridge, CrazyflieThrust  # noqa: E402
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand  # noqa: E402


class CaptureLink(CRTPDriver):
    """cflib's link interface; keeps what is sent, receives nothing."""

    def __init__(self) -> None:
        super().__init__()
        self.needs_resending = False
        self.packets: list[tuple[int, int, bytes]] = []

    def connect(self, uri, radio_link_statistics_callback, link_error_callback):  # noqa: ANN001, ANN201
        pass

    def send_packet(self, pk):  # noqa: ANN001, ANN201
        self.packets.append((pk.port, pk.channel, bytes(pk.data)))

    def receive_packet(self, wait=0):  # noqa: ANN001, ANN201
        time.sleep(min(max(wait, 0.0), 0.05))
        return None

    def get_status(self):  # noqa: ANN201
        return "capture"

    def get_name(self):  # noqa: ANN201
        return "capture"

    def close(self):  # noqa: ANN201
        pass


@pytest.fixture
def cf():
    link = CaptureLink()
    c = Crazyflie(link=link)
    yield c, link
    c.incoming.stop()


def _setpoint(packet: tuple[int, int, bytes]) -> tuple[float, float, float, int]:
    port, channel, data = packet
    assert (port, channel) == (3, 0) and len(data) == 14  # CRTP COMMANDER, roll pitch yaw (float32) thrust (uint16)
    return struct.unpack("<fffH", data)


def test_unlock_then_setpoints_with_cflibs_signs(cf) -> None:
    c, link = cf
    bridge = CrazyflieBridge(c)
    cmd = AttitudeCommand(roll=0.1, pitch=-0.2, yaw_rate=0.3, thrust_acc=GRAVITY)
    assert not bridge.send(cmd)  # locked until the zero-thrust setpoint
    assert link.packets == []
    bridge.unlock()
    assert bridge.send(cmd)
    assert _setpoint(link.packets[0]) == (0.0, 0.0, 0.0, 0)
    roll, packed_pitch, yawrate, thrust = _setpoint(link.packets[1])
    assert roll == pytest.approx(math.degrees(0.1), rel=1e-6)
    assert -packed_pitch == pytest.approx(math.degrees(-0.2), rel=1e-6)  # cflib packs −pitch
    assert yawrate == pytest.approx(-math.degrees(0.3), rel=1e-6)  # cflib's yaw rate is clockwise
    assert thrust == bridge.thrust.command(GRAVITY, bridge.hover.hover_thrust)
    # hover: the four motors' force at that command carries the mass
    assert 4 * bridge.thrust.force(thrust) == pytest.approx(0.027 * GRAVITY, rel=1e-3)
    assert 30000 < thrust < 45000


def test_refuses_nonfinite_and_clips_tilt(cf) -> None:
    c, link = cf
    bridge = CrazyflieBridge(c, max_tilt_deg=20.0)
    bridge.unlock()
    assert not bridge.send(AttitudeCommand(math.nan, 0.0, 0.0, GRAVITY))
    assert not bridge.send(AttitudeCommand(0.0, 0.0, 0.0, math.inf))
    assert bridge.refused == 2 and len(link.packets) == 1
    bridge.send(AttitudeCommand(1.0, -1.0, 0.0, 100.0))
    roll, packed_pitch, _, thrust = _setpoint(link.packets[-1])
    assert roll == pytest.approx(20.0) and packed_pitch == pytest.approx(20.0) and thrust == THRUST_COMMAND_MAX


def test_brake_descend_and_stop(cf) -> None:
    c, link = cf
    bridge = CrazyflieBridge(c)
    bridge.unlock()
    bridge.brake()
    r, p, y, hover = _setpoint(link.packets[-1])
    assert (r, p, y) == (0.0, -0.0, -0.0) and hover == bridge.thrust.command(GRAVITY, bridge.hover.hover_thrust)
    bridge.descend(0.0)
    assert _setpoint(link.packets[-1])[3] < hover  # sinking from rest: less than hover
    bridge.stop()
    assert _setpoint(link.packets[-2])[3] == 0
    port, channel, data = link.packets[-1]
    assert (port, channel) == (7, 1) and data[0] == 0  # COMMANDER_GENERIC meta channel: notify setpoint stop


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 65535.0))
def test_thrust_map_round_trips(n: float, c: float) -> None:
    t = CrazyflieThrust()
    if n * t.force_max > t.curve[2]:
        assert abs(t.fraction_of_command(t.command_of_fraction(n)) - n) <= 1e-12
    assert abs(t.command_of_fraction(t.fraction_of_command(c)) - c) <= 1e-12 * 65535


def test_hover_fraction_converges_on_a_20_percent_heavier_vehicle(cf) -> None:
    """Calibrated for 27 g, the vehicle weighs 32.4 g: the specific force the IMU measures at each command gives
    the estimate, and the hover command moves to the heavier vehicle's."""
    c, _ = cf
    bridge = CrazyflieBridge(c)
    bridge.unlock()
    true = CrazyflieThrust(mass_kg=0.027 * 1.2)
    for _ in range(1500):
        bridge.brake()
        f = 4 * true.force(bridge.last_command) / true.mass_kg  # what the accelerometer reads
        assert bridge.observe(f, 0.01)
    hover = bridge.thrust.command(GRAVITY, bridge.hover.hover_thrust)
    assert 4 * true.force(hover) == pytest.approx(true.mass_kg * GRAVITY, rel=5e-3)


def test_thrust_config_checks() -> None:
    with pytest.raises(ValueError, match="cannot lift"):
        CrazyflieThrust(mass_kg=1.0)
    with pytest.raises(ValueError, match="curve"):
        CrazyflieThrust(curve=(0.0, 0.0, 0.1))
