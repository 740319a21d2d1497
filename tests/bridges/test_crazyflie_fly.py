"""``fovmpc fly`` on a Crazyflie without hardware: cflib's own Crazyflie, Commander and log subsystem over a link
driver (cflib's CRTPDriver interface, the capture link of test_crazyflie) that answers as the firmware does —
log blocks created and started on CRTP port 5, log packets fed back (attitude in the legacy pitch convention,
the accelerometer in g) from a simulated vehicle that flies the captured port-3 setpoints — and the position
fixes from a real LCM bus (LCM's TCP service on 127.0.0.1)."""

from __future__ import annotations

import math
import queue
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("cflib")
lcm = pytest.importorskip("lcm")

from cflib.crazyflie import Crazyflie  # noqa: E402
from cflib.crazyflie.log import LogTocElement  # noqa: E402
from cflib.crazyflie.toc import Toc  # noqa: E402
from cflib.crtp.crtpstack import CRTPPacket  # noqa: E402

from fovmpc.bridges.crazyflie import LOG_ATTITUDE_ACC, LOG_GYRO, CrazyflieLink, CrazyflieThrust  # noqa: E402
from fovmpc.bridges.fly import FlightSession, FlyConfig  # noqa: E402
from fovmpc.bridges.frames import LocalFrame  # noqa: E402
from fovmpc.bridges.robot import PositionSource  # noqa: E402
from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime import transport as tr  # noqa: E402
from fovmpc.runs.scenario import load_scenario  # noqa: E402
from fovmpc.sensors.base import PositionFix  # noqa: E402
from fovmpc.vehicle.attitude import rotation_zyx  # noqa: E402
from fovmpc.vehicle.base import GRAVITY  # noqa: E402

from .test_crazyflie import CaptureLink  # noqa: E402

CAMERA_ENU = np.array([1.0, 2.0, 0.0])  # the camera in the local frame, ENU
START_W = np.array([0.4, -0.3, 17.3])  # the scenario's start, fovmpc's frame (heading 0: ENU axes)


class FirmwareLink(CaptureLink):
    """The capture link, answering the log subsystem as the firmware does and streaming log data."""

    def __init__(self) -> None:
        super().__init__()
        self.replies: queue.Queue[CRTPPacket] = queue.Queue()
        self.blocks: dict[int, tuple[int, list[int]]] = {}  # id → (period in 10 ms, variable ids)
        self.started: set[int] = set()

    def send_packet(self, pk):  # noqa: ANN001, ANN201
        super().send_packet(pk)
        data = bytes(pk.data)
        if pk.port == 5 and pk.channel == 1 and data:
            cmd, block = data[0], data[1]
            if cmd in (0, 6):  # CREATE_BLOCK (v1, v2): (type, id) pairs follow
                step = 3 if cmd == 6 else 2
                ids = [data[i + 1] | ((data[i + 2] << 8) if cmd == 6 else 0) for i in range(2, len(data), step)]
                self.blocks[block] = (0, ids)
                self._reply(5, 1, bytes([cmd, block, 0]))
            elif cmd == 3:  # START_LOGGING (id, period in 10 ms)
                self.blocks[block] = (data[2], self.blocks[block][1])
                self.started.add(block)
                self._reply(5, 1, bytes([cmd, block, 0]))

    def _reply(self, port: int, channel: int, data: bytes) -> None:
        pk = CRTPPacket()
        pk.set_header(port, channel)
        pk.data = data
        self.replies.put(pk)

    def log_data(self, block: int, timestamp_ms: int, values: list[float]) -> None:
        ts = timestamp_ms & 0xFFFFFF
        head = bytes([block, ts & 0xFF, (ts >> 8) & 0xFF, ts >> 16])  # block id, 24-bit ms time stamp
        self._reply(5, 2, head + struct.pack(f"<{len(values)}f", *values))

    def receive_packet(self, wait=0):  # noqa: ANN001, ANN201
        try:
            return self.replies.get(timeout=min(max(wait, 0.0), 0.05)) if wait else self.replies.get_nowait()
        except queue.Empty:
            return None


def _toc() -> Toc:
    """The log TOC a connection would have downloaded (float variables, ids in order)."""
    toc = Toc()
    for ident, name in enumerate((*LOG_ATTITUDE_ACC, *LOG_GYRO)):
        group, var = name.split(".")
        el = LogTocElement(ident)
        el.group, el.name, el.ctype, el.pytype, el.access = group, var, "float", "<f", 0
        toc.add_element(el)
    return toc


class Vehicle(threading.Thread):
    """A rigid quadrotor flying the setpoints the link captured (the true mass 10 % above the calibration),
    reporting attitude and specific force through the firmware link and its position on LCM. It hovers at the
    start (taken off by other means) until the first setpoint with thrust."""

    def __init__(self, link: FirmwareLink, bus_url: str, names: dict[int, str], fixes_for_s: float = math.inf) -> None:
        super().__init__(daemon=True)
        self.link, self.pub, self.names = link, lcm.LCM(bus_url), names
        self.true = CrazyflieThrust(mass_kg=0.027 * 1.1)
        self.p = CAMERA_ENU + START_W
        self.v = np.zeros(3)
        self.yaw = 0.0
        self.stop_flag = threading.Event()
        self.seen = 0
        self.outside = 0
        self.fixes_for_s = fixes_for_s  # the fixes stop this long after the hand-over (the mocap lost)
        self.taken_at: float | None = None

    def run(self) -> None:
        t_prev = time.monotonic()
        t0 = t_prev
        next_fix = next_log = t_prev
        while not self.stop_flag.is_set():
            time.sleep(0.002)
            now = time.monotonic()
            dt, t_prev = now - t_prev, now
            sp = [p for p in self.link.packets[self.seen:] if p[0] == 3]
            self.seen = len(self.link.packets)
            if sp:
                self.last = struct.unpack("<fffH", sp[-1][2])
            roll, packed_pitch, yawrate, c = getattr(self, "last", (0.0, 0.0, 0.0, 0))
            self.taken = getattr(self, "taken", False) or c > 0
            if self.taken and self.taken_at is None:
                self.taken_at = now
            phi, theta = math.radians(roll), -math.radians(packed_pitch)
            self.yaw += -math.radians(yawrate) * dt
            R = rotation_zyx(phi, theta, self.yaw)
            a_b = 4 * self.true.force(c) / self.true.mass_kg if c > 0 else 0.0
            acc = R @ np.array([0.0, 0.0, a_b]) - np.array([0.0, 0.0, GRAVITY])
            if not self.taken:  # hovering under its own commander until our first thrust (the hand-over)
                a_b, acc = GRAVITY, np.zeros(3)
            self.v = self.v + acc * dt
            self.p = self.p + self.v * dt
            if now >= next_log:
                for block, (period, ids) in list(self.link.blocks.items()):
                    if block not in self.link.started:
                        continue
                    vals = {"stabilizer.roll": roll, "stabilizer.pitch": -math.degrees(theta),
                            "stabilizer.yaw": math.degrees(self.yaw), "acc.x": 0.0, "acc.y": 0.0,
                            "acc.z": a_b / GRAVITY, "gyro.x": 0.0, "gyro.y": 0.0, "gyro.z": -yawrate}
                    self.link.log_data(block, int((now - t0) * 1000), [vals[self.names[i]] for i in ids])
                next_log += 0.01
            if now >= next_fix and (self.taken_at is None or now - self.taken_at < self.fixes_for_s):
                fix = msgs.fix_to_lcm(PositionFix(time=now, position=self.p.copy()))
                self.pub.publish(msgs.CHANNEL_POSITION, fix.encode())
                next_fix += 0.01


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


def test_fly_a_crazyflie_on_cflibs_packets(bus_url: str, scenario_file, tmp_path) -> None:
    link = FirmwareLink()
    cf = Crazyflie(link=link)
    cf.log.toc = _toc()
    names = {i: n for i, n in enumerate((*LOG_ATTITUDE_ACC, *LOG_GYRO))}
    veh = Vehicle(link, bus_url, names)
    veh.start()
    sc = load_scenario(scenario_file)
    frame = LocalFrame(tuple(float(x) for x in np.array([CAMERA_ENU[1], CAMERA_ENU[0], -CAMERA_ENU[2]])), 0.0)
    positions = PositionSource(bus_url)
    cfl = CrazyflieLink(cf, positions, lambda: frame, url="capture://")
    hover0 = CrazyflieThrust().hover_fraction
    session = FlightSession(cfl, sc, FlyConfig(hover_thrust=hover0, arm=True, frame=frame, timeout_s=0.1),
                            log_path=tmp_path / "fly.lcmlog", config_text=scenario_file.read_text())
    try:
        result = session.fly(4.0)
    finally:
        veh.stop_flag.set()
        veh.join()
        cfl.close()
        positions.close()
        cf.incoming.stop()
    s, b = result.summary, result.summary["bridge"]
    assert result.reason is None, result.reason
    # the log blocks were created and started through cflib's packets, at the control rate (50 Hz: 2 × 10 ms)
    assert link.started == {1, 2} and {p for p, _ in link.blocks.values()} == {2}
    sp = [struct.unpack("<fffH", d) for port, ch, d in link.packets if (port, ch) == (3, 0)]
    assert sp[0] == (0.0, 0.0, 0.0, 0)  # the zero-thrust unlock first
    assert all(c > 0 for *_, c in sp[1:])
    assert s["violation_steps"] == 0 and s["steps"] > 150
    assert b["setpoint_rate_fraction"] >= 0.9 and b["failsafe"]["transitions"] == []
    # the hover estimate moved from the 27 g calibration towards the 29.7 g vehicle's hover fraction
    true_hover = veh.true.hover_fraction
    assert abs(b["hover_thrust_estimate"] - true_hover) < abs(hover0 - true_hover) / 2
    # after the flight: the hand-back (notify setpoint stop, the meta channel), then the log blocks stopped
    commander = [(p, ch) for p, ch, _ in link.packets if p in (3, 7)]
    assert commander[-1] == (7, 1)
    assert [d[0] for p, ch, d in link.packets if (p, ch) == (5, 1)][-2:] == [4, 4]  # STOP_LOGGING × 2


def test_fly_crazyflie_cli_refuses_in_one_line(scenario_file, tmp_path, capsys) -> None:
    """Without --position-lcm, with a MAVLink URL, and (this machine has no Crazyradio) without a radio: one line,
    status 2, before anything is sent."""
    from fovmpc.cli import main

    base = ["fly", "--autopilot", "crazyflie", "--scenario", str(scenario_file), "--out", str(tmp_path / "o")]
    assert main([*base, "--link", "radio://0/80/2M/E7E7E7E7E7"]) == 2
    assert main([*base, "--link", "udpout:127.0.0.1:14540", "--position-lcm", "memq://"]) == 2
    assert main([*base, "--link", "radio://0/80/2M/E7E7E7E7E7", "--position-lcm", "memq://"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3, err
    assert "--position-lcm" in err[0] and "cflib URI" in err[1] and "cannot connect to the Crazyflie" in err[2]


def test_lost_fixes_land_the_crazyflie_with_a_descent_then_stop(bus_url: str, scenario_file, tmp_path) -> None:
    """The fixes stop 1.5 s after the hand-over: brake (level, hover thrust), then past --land-after the link's
    level descent below hover thrust, then zero thrust and the notify-stop; no controller setpoint after it."""
    link = FirmwareLink()
    cf = Crazyflie(link=link)
    cf.log.toc = _toc()
    veh = Vehicle(link, bus_url, {i: n for i, n in enumerate((*LOG_ATTITUDE_ACC, *LOG_GYRO))}, fixes_for_s=1.5)
    veh.start()
    sc = load_scenario(scenario_file)
    frame = LocalFrame((CAMERA_ENU[1], CAMERA_ENU[0], -CAMERA_ENU[2]), 0.0)
    positions = PositionSource(bus_url)
    cfl = CrazyflieLink(cf, positions, lambda: frame, url="capture://", land_time_s=1.0)
    session = FlightSession(cfl, sc, FlyConfig(hover_thrust=CrazyflieThrust().hover_fraction, arm=True, frame=frame,
                                               timeout_s=0.1, land_after_s=0.6))
    try:
        result = session.fly(4.0)
    finally:
        veh.stop_flag.set()
        veh.join()
        cfl.close()
        positions.close()
        cf.incoming.stop()
    assert result.reason is not None and "the descent started" in result.reason
    tr_ = result.summary["bridge"]["failsafe"]["transitions"]
    assert [(x["from"], x["to"]) for x in tr_] == [("fresh", "brake"), ("brake", "land")]
    assert cfl.landed
    cmds = [(p, ch, d) for p, ch, d in link.packets if p in (3, 7)]
    stop_at = max(i for i, (p, ch, _) in enumerate(cmds) if (p, ch) == (7, 1))
    assert stop_at == len(cmds) - 1  # nothing after the notify-stop
    assert struct.unpack("<fffH", cmds[stop_at - 1][2])[3] == 0  # zero thrust just before it
    hover_cmd = cfl.bridge.thrust.command_of_fraction(cfl.bridge.hover.hover_thrust)
    descent = [struct.unpack("<fffH", d) for p, ch, d in cmds[:stop_at - 1] if (p, ch) == (3, 0)][-20:]
    assert all(r == 0.0 and pp == 0.0 and 0 < c < hover_cmd for r, pp, _, c in descent)  # level, below hover
