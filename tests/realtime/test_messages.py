"""Every LCM message type round-trips through ``memq://``; the dataclass conversions are lossless."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

lcm = pytest.importorskip("lcm")

from fovmpc.realtime import messages as m  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import controller_telemetry_t, imu_t  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import robot_state_t  # noqa: E402
from fovmpc.sensors.base import ImuReading, PositionFix, RobotReading  # noqa: E402
from fovmpc.vehicle.base import AttitudeCommand  # noqa: E402


def _through_memq(channel: str, data: bytes) -> bytes:
    lc = lcm.LCM("memq://")
    got: list[bytes] = []
    lc.subscribe(channel, lambda ch, payload: got.append(payload))
    lc.publish(channel, data)
    assert lc.handle_timeout(1000) > 0
    assert len(got) == 1
    return got[0]


def _fields(msg: Any) -> dict[str, Any]:
    return {name: getattr(msg, name) for name in msg.__slots__}


def _filled(cls: Any, rng: np.random.Generator) -> Any:
    msg = cls()
    lengths = {d for dims in cls.__dimensions__ if dims for d in dims if isinstance(d, str)}  # e.g. n_plan
    for name, typ, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        if name in lengths:
            setattr(msg, name, int(rng.integers(1, 12)))
            continue
        if dims is not None and isinstance(dims[0], str):  # a variable array: [n][3] or [n]
            n_var = getattr(msg, dims[0])
            inner = dims[1:]
            if typ == "byte":  # a variable byte array (a JPEG) is a bytes object too
                setattr(msg, name, bytes(int(b) for b in rng.integers(0, 256, n_var)))
                continue
            setattr(msg, name, [[float(rng.normal()) for _ in range(inner[0])] if inner else float(rng.normal())
                                for _ in range(n_var)])
            continue
        n = 1 if dims is None else dims[0]

        def one() -> Any:
            if typ == "double":
                return float(rng.normal() * 10.0)
            if typ == "int64_t":
                return int(rng.integers(1, 2**62))
            if typ == "int32_t":
                return int(rng.integers(-(2**31), 2**31 - 1))
            if typ == "int8_t":
                return int(rng.integers(-128, 127))
            if typ == "boolean":
                return bool(rng.integers(0, 2))
            if typ == "string":
                return "[mpc]\nhorizon = 10 # µ ≥ 0\n"
            raise AssertionError(typ)

        if typ == "byte":  # a fixed-size byte array is a bytes object in Python
            setattr(msg, name, bytes(int(b) for b in rng.integers(0, 256, n)))
            continue
        setattr(msg, name, one() if dims is None else [one() for _ in range(n)])
    return msg


ALL_TYPES = list(m.CHANNEL_TYPES.values())  # every type the package puts on the bus


@pytest.mark.parametrize("cls", ALL_TYPES, ids=lambda c: c.__name__)
def test_every_type_round_trips_through_memq(cls: Any, rng: np.random.Generator) -> None:
    msg = _filled(cls, rng)
    channel = next(ch for ch, t in m.CHANNEL_TYPES.items() if t is cls)
    back = m.decode(channel, _through_memq(channel, msg.encode()))
    assert isinstance(back, cls)
    for name, value in _fields(msg).items():
        got = getattr(back, name)
        if isinstance(value, list) and value and isinstance(value[0], list):
            assert [list(r) for r in got] == value, name
        elif isinstance(value, list):
            assert list(got) == value, name
        else:
            assert got == value, name


def test_every_channel_has_a_distinct_type() -> None:
    assert set(m.CHANNEL_TYPES.values()) == set(ALL_TYPES)
    fingerprints = {t._get_packed_fingerprint() for t in ALL_TYPES}
    assert len(fingerprints) == len(ALL_TYPES)


def test_decode_rejects_a_payload_of_another_type() -> None:
    with pytest.raises(ValueError):
        m.decode(m.CHANNEL_POSITION, imu_t().encode())


def test_nan_survives() -> None:
    msg = controller_telemetry_t()
    msg.barrier = float("nan")
    back = m.decode(m.CHANNEL_TELEMETRY, _through_memq(m.CHANNEL_TELEMETRY, msg.encode()))
    assert math.isnan(back.barrier)


@pytest.mark.parametrize("with_cov", [False, True])
def test_position_fix_conversion(with_cov: bool, rng: np.random.Generator) -> None:
    utime = 123_456_789_012
    cov = np.diag([1e-6, 2e-6, 3e-6]) if with_cov else None
    fix = PositionFix(time=m.utime_to_s(utime), position=rng.normal(size=3), covariance=cov)
    raw = _through_memq(m.CHANNEL_POSITION, m.fix_to_lcm(fix).encode())
    msg = m.decode(m.CHANNEL_POSITION, raw)
    assert msg.utime == utime
    back = m.fix_from_lcm(msg)
    assert back.time == fix.time  # bit-identical: both are utime * 1e-6
    np.testing.assert_array_equal(back.position, fix.position)
    if with_cov:
        np.testing.assert_array_equal(back.covariance, cov)
    else:
        assert back.covariance is None


def test_imu_conversion(rng: np.random.Generator) -> None:
    imu = ImuReading(
        time=m.utime_to_s(987_654_321),
        specific_force=rng.normal(size=3),
        angular_rate=rng.normal(size=3),
        attitude=rng.normal(size=3),
    )
    back = m.imu_from_lcm(m.decode(m.CHANNEL_IMU, _through_memq(m.CHANNEL_IMU, m.imu_to_lcm(imu).encode())))
    assert back.time == imu.time
    for name in ("specific_force", "angular_rate", "attitude"):
        np.testing.assert_array_equal(getattr(back, name), getattr(imu, name))


def test_command_conversion() -> None:
    cmd = AttitudeCommand(roll=0.01, pitch=-0.02, yaw_rate=0.3, thrust_acc=9.9, saturated=True)
    info = m.CommandInfo(utime=2_000_000, fix_utime=1_990_000, tick=7, session=1_000_000, status=0, safe_mode=False)
    msg = m.decode(m.CHANNEL_COMMAND, _through_memq(m.CHANNEL_COMMAND, m.command_to_lcm(cmd, info).encode()))
    assert m.command_from_lcm(msg) == cmd
    assert m.command_info(msg) == info
    assert m.command_info(msg).latency_us == 10_000


def test_command_info_validates() -> None:
    with pytest.raises(ValueError, match="tick"):
        m.CommandInfo(utime=1, fix_utime=0, tick=-1)
    with pytest.raises(ValueError, match="status"):
        m.CommandInfo(utime=1, fix_utime=0, tick=0, status=300)
    with pytest.raises(ValueError, match="utime"):
        m.CommandInfo(utime=1.5, fix_utime=0, tick=0)  # type: ignore[arg-type]
    assert m.CommandInfo(utime=1, fix_utime=0, tick=0).latency_us is None


def test_time_conversions() -> None:
    for utime in (0, 1, 10_000, 1_234_567_890_123):
        assert m.s_to_utime(m.utime_to_s(utime)) == utime
    with pytest.raises(ValueError):
        m.s_to_utime(float("nan"))
    with pytest.raises(ValueError, match="3 elements"):
        m.fix_to_lcm(PositionFix(time=0.0, position=np.zeros(2)))


def test_file_log_round_trip(tmp_path: Any) -> None:
    """The EventLog writer/reader keeps channel, timestamp and payload."""
    path = tmp_path / "x.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    payload = m.imu_to_lcm(ImuReading(0.5, np.ones(3), np.zeros(3), np.zeros(3))).encode()
    log.write_event(42, m.CHANNEL_IMU, payload)
    log.close()
    events = list(lcm.EventLog(str(path), "r"))
    assert [(e.timestamp, e.channel, e.data) for e in events] == [(42, m.CHANNEL_IMU, payload)]


@pytest.mark.parametrize("frame", ["world", "camera"])
def test_a_fix_keeps_its_frame(frame: str) -> None:
    fix = PositionFix(time=1.0, position=np.array([0.1, 0.2, 17.0]), frame=frame)
    back = m.fix_from_lcm(m.decode(m.CHANNEL_POSITION, _through_memq(m.CHANNEL_POSITION, m.fix_to_lcm(fix).encode())))
    assert back.frame == frame
    with pytest.raises(ValueError, match="frame"):
        m.fix_to_lcm(PositionFix(time=1.0, position=np.zeros(3), frame="body"))


@pytest.mark.parametrize("plan", [0, 10, 25])
def test_robot_reading_round_trip(plan: int, rng: np.random.Generator) -> None:
    heads = rng.normal(size=plan) if plan else None
    accs = rng.normal(size=(plan, 3)) if plan else None
    r = RobotReading(time=m.utime_to_s(5_000_123), position=np.array([rng.normal(), rng.normal(), 0.0]),
                     heading=float(rng.normal()), speed=1.5, turn_rate=-0.3, accel=0.7,
                     camera_offset=np.array([0.1, 0.0, 0.3]), plan_headings=heads, plan_accelerations=accs)
    msg = m.robot_to_lcm(r)
    assert msg.n_plan == plan and m.check_message(m.CHANNEL_ROBOT, msg) is None
    back = m.robot_from_lcm(m.decode(m.CHANNEL_ROBOT, _through_memq(m.CHANNEL_ROBOT, msg.encode())))
    assert back.time == r.time
    for name in ("position", "camera_offset"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    assert (back.heading, back.speed, back.turn_rate, back.accel) == (r.heading, r.speed, r.turn_rate, r.accel)
    if plan:
        np.testing.assert_array_equal(back.plan_headings, heads)
        np.testing.assert_array_equal(back.plan_accelerations, accs)
    else:
        assert back.plan_headings is None and back.plan_accelerations is None


def test_robot_reading_conversion_refuses_a_malformed_plan() -> None:
    base = dict(time=1.0, position=np.zeros(3), heading=0.0, speed=0.0, turn_rate=0.0)
    with pytest.raises(ValueError, match="together"):
        m.robot_to_lcm(RobotReading(**base, plan_headings=np.zeros(10)))
    with pytest.raises(ValueError, match="shapes"):
        m.robot_to_lcm(RobotReading(**base, plan_headings=np.zeros(10), plan_accelerations=np.zeros((9, 3))))


def _robot_msg(**fields: Any) -> robot_state_t:
    msg = m.robot_to_lcm(RobotReading(time=1.0, position=np.zeros(3), heading=0.2, speed=1.0, turn_rate=0.1,
                                      plan_headings=np.zeros(10), plan_accelerations=np.zeros((10, 3))))
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize("fields, reason", [
    ({"x": math.nan}, "non-finite"),
    ({"heading": math.inf}, "non-finite"),
    ({"plan_headings": [0.0] * 9 + [math.nan]}, "non-finite"),
    ({"plan_accelerations": [[0.0, 0.0, 0.0]] * 9 + [[0.0, math.inf, 0.0]]}, "non-finite"),
    ({"utime": 0}, "range"),
    ({"y": 2e4}, "range"),
    ({"heading": 100.0}, "range"),
    ({"speed": 80.0}, "range"),
    ({"turn_rate": -25.0}, "range"),
    ({"camera_offset": [0.0, 0.0, 30.0]}, "range"),
    ({"n_plan": 9}, "range"),  # says 9 stages, carries 10
    ({"plan_headings": [50.0] * 10}, "range"),
])
def test_robot_gates(fields: dict[str, Any], reason: str) -> None:
    assert m.check_message(m.CHANNEL_ROBOT, _robot_msg(**fields)) == reason


def test_robot_message_with_trailing_bytes_or_a_bad_plan_length_does_not_decode() -> None:
    data = _robot_msg().encode()
    with pytest.raises(ValueError, match="trailing"):
        m.decode(m.CHANNEL_ROBOT, data + b"\0" * 8)
    inbox = m.Inbox()
    assert inbox.receive(m.CHANNEL_ROBOT, data[:-40]) is None  # cut inside the plan
    negative = bytearray(data)
    off = 8 + 8 + 6 * 8 + 3 * 8  # fingerprint, utime, six doubles, camera offset: then n_plan
    negative[off:off + 4] = (-3).to_bytes(4, "big", signed=True)
    assert inbox.receive(m.CHANNEL_ROBOT, bytes(negative)) is None
    too_long = _robot_msg(n_plan=m.MAX_PLAN + 1, plan_headings=[0.0] * (m.MAX_PLAN + 1),
                          plan_accelerations=[[0.0] * 3] * (m.MAX_PLAN + 1))
    assert inbox.receive(m.CHANNEL_ROBOT, too_long.encode()) is None
    assert inbox.rejections.as_dict() == {m.CHANNEL_ROBOT: {"decode": 2, "range": 1}}
