"""MAVLink-2-style signing: what is accepted, and every way a message is refused."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.realtime import messages as m
from fovmpc.realtime.signing import KEY_ENV, MAX_SKEW_US, Signer, Verifier, key_from_env, load_key, new_key
from fovmpc.sensors.base import PositionFix
from fovmpc.vehicle.base import AttitudeCommand


def _fix(t: float = 1.0) -> m.position_fix_t:
    return m.fix_to_lcm(PositionFix(t, np.array([0.1, -0.2, 17.0])))


def _cmd() -> m.attitude_command_t:
    info = m.CommandInfo(utime=m.monotonic_utime(), fix_utime=0, tick=0)
    return m.command_to_lcm(AttitudeCommand(0.0, 0.0, 0.0, 9.81), info)


def test_signed_messages_pass_once_in_order() -> None:
    key = new_key()
    s, v = Signer(key, 7), Verifier(key)
    first = s.sign(m.CHANNEL_POSITION, _fix())
    second = s.sign(m.CHANNEL_POSITION, _fix(1.01))
    assert v.check(m.CHANNEL_POSITION, m.position_fix_t.decode(first)) is None
    assert v.check(m.CHANNEL_POSITION, m.position_fix_t.decode(second)) is None
    # the same message again is a replay, an older one a reordering
    assert v.check(m.CHANNEL_POSITION, m.position_fix_t.decode(second)) == "replayed"
    assert v.check(m.CHANNEL_POSITION, m.position_fix_t.decode(first)) == "replayed"


def test_unsigned_forged_tampered_and_wrong_channel_are_refused() -> None:
    key = new_key()
    s, v = Signer(key, 7), Verifier(key)
    assert v.check(m.CHANNEL_POSITION, _fix()) == "unsigned"
    data = bytearray(s.sign(m.CHANNEL_COMMAND, _cmd()))
    # tamper with the roll (first double after utime, fix_utime, session, tick: 8 + 4*8 bytes)
    data[8 + 32] ^= 0x40
    assert v.check(m.CHANNEL_COMMAND, m.attitude_command_t.decode(bytes(data))) == "bad-signature"
    # a valid signature with another key
    other = Signer(new_key(), 7).sign(m.CHANNEL_COMMAND, _cmd())
    assert v.check(m.CHANNEL_COMMAND, m.attitude_command_t.decode(other)) == "bad-signature"
    # a genuine fix replayed on another channel does not verify there
    fix = s.sign(m.CHANNEL_POSITION, _fix())
    assert v.check(m.CHANNEL_IMU, m.position_fix_t.decode(fix)) == "bad-signature"


def test_stale_time_stamp_is_refused() -> None:
    key = new_key()
    s, v = Signer(key, 3), Verifier(key)
    s._clock = lambda: m.monotonic_utime() - 2 * MAX_SKEW_US  # type: ignore[method-assign]
    data = s.sign(m.CHANNEL_POSITION, _fix())
    assert v.check(m.CHANNEL_POSITION, m.position_fix_t.decode(data)) == "stale-signature"


def test_signing_off_accepts_everything() -> None:
    v = Verifier(None)
    assert not v.enabled
    assert v.check(m.CHANNEL_POSITION, _fix()) is None


def test_a_restarted_sender_stays_above_its_old_sequence() -> None:
    key = new_key()
    v = Verifier(key)
    old = Signer(key, 9)
    assert v.check(m.CHANNEL_COMMAND, m.attitude_command_t.decode(old.sign(m.CHANNEL_COMMAND, _cmd()))) is None
    new = Signer(key, 9)  # starts at "now" in µs, above every number the old one used
    assert v.check(m.CHANNEL_COMMAND, m.attitude_command_t.decode(new.sign(m.CHANNEL_COMMAND, _cmd()))) is None


def test_inbox_counts_signature_refusals_per_channel() -> None:
    key = new_key()
    inbox = m.Inbox(Verifier(key))
    s = Signer(key, 5)
    good = s.sign(m.CHANNEL_POSITION, _fix(m.monotonic_utime() * 1e-6))
    assert inbox.receive(m.CHANNEL_POSITION, good) is not None
    assert inbox.receive(m.CHANNEL_POSITION, good) is None
    assert inbox.receive(m.CHANNEL_POSITION, _fix(m.monotonic_utime() * 1e-6).encode()) is None
    assert inbox.rejections.as_dict() == {m.CHANNEL_POSITION: {"replayed": 1, "unsigned": 1}}


def test_keys_from_files_and_the_environment(tmp_path) -> None:  # type: ignore[no-untyped-def]
    key = new_key()
    (tmp_path / "hex").write_text(key.hex() + "\n")
    (tmp_path / "raw").write_bytes(key)
    assert load_key(tmp_path / "hex") == key
    assert load_key(tmp_path / "raw") == key
    assert key_from_env({KEY_ENV: key.hex()}) == key
    assert key_from_env({}) is None
    with pytest.raises(ValueError, match="16–64 bytes"):
        load_key(_write(tmp_path / "short", b"abc"))
    with pytest.raises(ValueError, match="not a regular file"):
        load_key(tmp_path)
    with pytest.raises(ValueError, match=KEY_ENV):
        key_from_env({KEY_ENV: "zz"})
    with pytest.raises(ValueError, match="sender"):
        Signer(key, 0)


def _write(path, data: bytes):  # type: ignore[no-untyped-def]
    path.write_bytes(data)
    return path


def test_robot_readings_are_signed_like_fixes_plan_included() -> None:
    from fovmpc.realtime.signing import SIGNED_CHANNELS
    from fovmpc.sensors.base import RobotReading

    assert m.CHANNEL_ROBOT in SIGNED_CHANNELS
    key = new_key()
    s, v = Signer(key, 9), Verifier(key)
    inbox = m.Inbox(v)
    reading = RobotReading(m.monotonic_utime() * 1e-6, np.zeros(3), 0.3, 1.0, 0.1, plan_headings=np.zeros(10),
                           plan_accelerations=np.zeros((10, 3)))
    good = s.sign(m.CHANNEL_ROBOT, m.robot_to_lcm(reading))
    tampered = bytearray(good)
    tampered[-6 - 8 * 3 - 4 - 20] ^= 1  # inside the plan
    assert inbox.receive(m.CHANNEL_ROBOT, m.robot_to_lcm(reading).encode()) is None  # unsigned
    assert inbox.receive(m.CHANNEL_ROBOT, bytes(tampered)) is None
    assert inbox.receive(m.CHANNEL_ROBOT, good) is not None
    assert inbox.receive(m.CHANNEL_ROBOT, good) is None  # replayed
    assert inbox.rejections.as_dict() == {m.CHANNEL_ROBOT: {"bad-signature": 1, "replayed": 1, "unsigned": 1}}
