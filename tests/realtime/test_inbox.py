"""Every message a node can receive is either accepted or refused and counted: never an exception."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fovmpc.realtime import messages as m
from fovmpc.sensors.base import ImuReading, PositionFix
from fovmpc.vehicle.base import AttitudeCommand

SIGNED = (m.CHANNEL_POSITION, m.CHANNEL_IMU, m.CHANNEL_COMMAND)


def _now_s() -> float:
    return m.monotonic_utime() * 1e-6


def _good(channel: str) -> bytes:
    if channel == m.CHANNEL_POSITION:
        return m.fix_to_lcm(PositionFix(_now_s(), np.array([0.0, 0.0, 17.0]))).encode()
    if channel == m.CHANNEL_IMU:
        return m.imu_to_lcm(ImuReading(_now_s(), np.array([0, 0, 9.81]), np.zeros(3), np.zeros(3))).encode()
    info = m.CommandInfo(utime=m.monotonic_utime(), fix_utime=0, tick=0)
    return m.command_to_lcm(AttitudeCommand(0.0, 0.0, 0.0, 9.81), info).encode()


@given(st.sampled_from(sorted(m.CHANNEL_TYPES) + ["NOT_OURS"]), st.binary(max_size=400))
def test_random_bytes_never_raise(channel: str, data: bytes) -> None:
    inbox = m.Inbox()
    got = inbox.receive(channel, data)
    if got is None:
        assert inbox.rejections.total(channel) == 1
    inbox.plausible(channel, data)  # never raises either


@given(st.sampled_from(SIGNED), st.data())
def test_truncated_and_padded_messages(channel: str, data: st.DataObject) -> None:
    good = _good(channel)
    cut = data.draw(st.integers(0, len(good) - 1))
    inbox = m.Inbox()
    assert inbox.receive(channel, good[:cut]) is None
    assert inbox.rejections.as_dict() == {channel: {"decode": 1}}
    assert not inbox.plausible(channel, good + b"\0")
    assert inbox.plausible(channel, good)


def test_wrong_type_on_a_channel_is_refused() -> None:
    inbox = m.Inbox()
    assert inbox.receive(m.CHANNEL_COMMAND, _good(m.CHANNEL_POSITION)) is None
    assert inbox.receive(m.CHANNEL_POSITION, _good(m.CHANNEL_COMMAND)) is None
    assert inbox.rejections.total() == 2


@given(st.sampled_from(["nan", "inf", "-inf"]), st.integers(0, 2))
def test_non_finite_fields_are_refused(bad: str, i: int) -> None:
    inbox = m.Inbox()
    fix = m.position_fix_t.decode(_good(m.CHANNEL_POSITION))
    fix.position = [float(bad) if k == i else 0.0 for k in range(3)]
    imu = m.imu_t.decode(_good(m.CHANNEL_IMU))
    imu.specific_force = [float(bad) if k == i else 9.0 for k in range(3)]
    cmd = m.attitude_command_t.decode(_good(m.CHANNEL_COMMAND))
    setattr(cmd, ("roll", "pitch", "thrust")[i], float(bad))
    for ch, msg in ((m.CHANNEL_POSITION, fix), (m.CHANNEL_IMU, imu), (m.CHANNEL_COMMAND, cmd)):
        assert inbox.receive(ch, msg.encode()) is None
        assert inbox.rejections.by_channel[ch] == {"non-finite": 1}


def test_out_of_range_values_and_future_stamps() -> None:
    inbox = m.Inbox()
    fix = m.position_fix_t.decode(_good(m.CHANNEL_POSITION))
    fix.position = [0.0, 0.0, 17000.0]  # millimetres sent as metres
    assert inbox.receive(m.CHANNEL_POSITION, fix.encode()) is None
    fix.position = [0.0, 0.0, 17.0]
    fix.has_covariance, fix.covariance = True, [-1.0, 0, 0, 0, 1, 0, 0, 0, 1]  # not PSD
    assert inbox.receive(m.CHANNEL_POSITION, fix.encode()) is None
    fix.has_covariance = False
    fix.utime = m.monotonic_utime() + 3_600_000_000  # an hour ahead
    assert inbox.receive(m.CHANNEL_POSITION, fix.encode()) is None
    cmd = m.attitude_command_t.decode(_good(m.CHANNEL_COMMAND))
    cmd.roll = 2.0
    assert inbox.receive(m.CHANNEL_COMMAND, cmd.encode()) is None
    cmd.roll, cmd.thrust = 0.0, -1.0
    assert inbox.receive(m.CHANNEL_COMMAND, cmd.encode()) is None
    assert inbox.rejections.as_dict() == {
        m.CHANNEL_COMMAND: {"range": 2},
        m.CHANNEL_POSITION: {"future": 1, "range": 2},
    }
    for ch in SIGNED:
        assert inbox.receive(ch, _good(ch)) is not None


def test_decoded_values_survive_unchanged() -> None:
    inbox = m.Inbox()
    got = inbox.receive(m.CHANNEL_POSITION, _good(m.CHANNEL_POSITION))
    assert list(got.position) == [0.0, 0.0, 17.0] and not math.isnan(got.utime)


def _robot(utime: int) -> bytes:
    from fovmpc.sensors.base import RobotReading

    msg = m.robot_to_lcm(RobotReading(1.0, np.zeros(3), 0.0, 1.0, 0.0, plan_headings=np.zeros(10),
                                      plan_accelerations=np.zeros((10, 3))))
    msg.utime = utime
    return msg.encode()


@given(st.data())
def test_a_robot_message_cut_or_padded_anywhere_is_refused(data: st.DataObject) -> None:
    good = _robot(m.monotonic_utime())
    inbox = m.Inbox()
    cut = data.draw(st.integers(0, len(good) - 1))
    pad = data.draw(st.binary(min_size=1, max_size=64))
    assert inbox.receive(m.CHANNEL_ROBOT, good[:cut]) is None
    assert inbox.receive(m.CHANNEL_ROBOT, good + pad) is None
    assert inbox.rejections.as_dict() == {m.CHANNEL_ROBOT: {"decode": 2}}
    assert inbox.receive(m.CHANNEL_ROBOT, good) is not None


def test_a_robot_message_from_the_future_is_refused() -> None:
    inbox = m.Inbox()
    assert inbox.receive(m.CHANNEL_ROBOT, _robot(m.monotonic_utime() + 3_600_000_000)) is None
    assert inbox.rejections.as_dict() == {m.CHANNEL_ROBOT: {"future": 1}}
