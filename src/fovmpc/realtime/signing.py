"""Message signing on the bus, in the manner of MAVLink 2 message signing.

A signed message (``position_fix_t``, ``imu_t``, ``attitude_command_t``, ``robot_state_t``,
``lockstep_tick_t``, ``controller_telemetry_t``) carries

- ``sender``: the id of the process that sent it (non-zero; 0 means unsigned),
- ``sequence``: strictly increasing per sender (it starts at the sender's start time in µs, so a restarted
  sender continues above its previous numbers),
- ``sign_time``: a 48-bit time stamp, µs of the host's monotonic clock modulo 2⁴⁸,
- ``signature``: the first 6 bytes (48 bits) of ``SHA-256(key ‖ channel ‖ 0x00 ‖ payload)``, where
  ``payload`` is the message encoded with its signature set to zeros (the fingerprint, every field, the
  sender, the sequence and the time stamp are covered; so is the channel, so a fix cannot be replayed as a
  command).

MAVLink 2 computes ``SHA-256(secret_key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp)`` truncated to 48
bits and rejects a message whose timestamp is not newer than the last one of its stream; here the stream is
``(channel, sender)`` and a message is rejected when its sequence is not above the last accepted one
(a replay or a reordering), when its time stamp is more than :data:`MAX_SKEW_US` away from the receiver's
clock, or when the signature does not match. The key is shared by every node of one run: 16–64 bytes,
from a file (raw bytes, or hex text) or the environment variable :data:`KEY_ENV` (hex).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path
from typing import Any

__all__ = [
    "KEY_ENV",
    "MAX_SKEW_US",
    "SIGNED_CHANNELS",
    "Signer",
    "Verifier",
    "key_from_env",
    "load_key",
    "new_key",
]

KEY_ENV = "FOVMPC_BUS_KEY"
"""Environment variable holding the bus key as hex text."""
MAX_SKEW_US = 60_000_000
"""µs: a signed message whose time stamp differs from the receiver's clock by more is rejected (MAVLink 2
accepts one minute)."""
SIGNED_CHANNELS = ("FOVMPC_POSITION", "FOVMPC_IMU", "FOVMPC_COMMAND", "FOVMPC_ROBOT", "FOVMPC_TICK", "FOVMPC_TELEMETRY",
                   "FOVMPC_CAMERA", "FOVMPC_CAMERA_TRIGGER", "FOVMPC_PLAN")
"""Channels whose messages carry a signature (and a team vehicle's copies of them,
:func:`fovmpc.realtime.messages.vehicle_channel`)."""
_MASK48 = (1 << 48) - 1
_ZERO6 = bytes(6)
_KEY_MIN, _KEY_MAX = 16, 64


def _check_key(key: bytes, where: str) -> bytes:
    if not isinstance(key, (bytes, bytearray)):
        raise ValueError(f"{where}: the bus key must be bytes, got {type(key).__name__}")
    if not _KEY_MIN <= len(key) <= _KEY_MAX:
        raise ValueError(f"{where}: the bus key must be {_KEY_MIN}–{_KEY_MAX} bytes, got {len(key)}")
    return bytes(key)


def _from_hex(text: str, where: str) -> bytes:
    try:
        return bytes.fromhex(text.strip())
    except ValueError:
        raise ValueError(f"{where}: the bus key must be hex text") from None


def new_key() -> bytes:
    """A fresh random 32-byte key."""
    return secrets.token_bytes(32)


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The key in ``path``: hex text (one line), or else the raw bytes.

    Raises
    ------
    ValueError
        Missing or unreadable file, or a key of the wrong length.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"key file {str(p)!r} is not a regular file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read key file {str(p)!r}: {exc.strerror}") from None
    try:
        text = raw.decode("ascii").strip()
        key = bytes.fromhex(text) if text else b""
    except (UnicodeDecodeError, ValueError):
        key = raw
    return _check_key(key, f"key file {str(p)!r}")


def key_from_env(environ: dict[str, str] | None = None) -> bytes | None:
    """The key in :data:`KEY_ENV` (hex), or None when unset or empty."""
    env = os.environ if environ is None else environ
    text = env.get(KEY_ENV, "")
    if not text:
        return None
    return _check_key(_from_hex(text, KEY_ENV), KEY_ENV)


def _digest(key: bytes, channel: bytes, payload: bytes) -> bytes:
    return hashlib.sha256(key + channel + b"\x00" + payload).digest()[:6]


class Signer:
    """Signs outgoing messages of one sender.

    Parameters
    ----------
    key : bytes
        The shared key (16–64 bytes).
    sender : int
        Sender id, 1 … 2³¹ − 1 (e.g. the process id).
    start_sequence : int
        The first sequence number (default: now in µs, so that a restarted sender stays above its old
        numbers).
    """

    def __init__(self, key: bytes, sender: int, start_sequence: int | None = None) -> None:
        self._key = _check_key(key, "Signer.key")
        if isinstance(sender, bool) or not isinstance(sender, int) or not 0 < sender < 2**31:
            raise ValueError(f"Signer.sender must be an integer in 1..2^31-1, got {sender!r}")
        self.sender = sender
        from .messages import monotonic_utime

        self._clock = monotonic_utime
        self._seq = self._clock() if start_sequence is None else int(start_sequence)

    def sign(self, channel: str, msg: Any) -> bytes:
        """Fill ``msg``'s sender, sequence, time stamp and signature; return its encoding."""
        self._seq += 1
        msg.sender = self.sender
        msg.sequence = self._seq
        msg.sign_time = self._clock() & _MASK48
        msg.signature = _ZERO6
        payload = msg.encode()
        sig = _digest(self._key, channel.encode(), payload)
        msg.signature = sig
        return payload[:-6] + sig  # the signature is the last field of every signed type


class Verifier:
    """Checks incoming signed messages and remembers the last sequence per ``(channel, sender)``.

    Parameters
    ----------
    key : bytes or None
        The shared key; None: signing off (every message is accepted, signed or not).
    max_skew_us : int or None
        µs, the largest accepted distance between a time stamp and this clock; None: no time check (reading a
        log after the run, where every time stamp is old).
    """

    def __init__(self, key: bytes | None, max_skew_us: int | None = MAX_SKEW_US) -> None:
        self._key = None if key is None else _check_key(key, "Verifier.key")
        if max_skew_us is not None and (isinstance(max_skew_us, bool) or not isinstance(max_skew_us, int)
                                        or max_skew_us <= 0):
            raise ValueError(f"Verifier.max_skew_us must be a positive integer or None, got {max_skew_us!r}")
        self.max_skew_us = max_skew_us
        self._last: dict[tuple[str, int], int] = {}
        from .messages import monotonic_utime

        self._clock = monotonic_utime

    @property
    def enabled(self) -> bool:
        """Whether signatures are required."""
        return self._key is not None

    def check(self, channel: str, msg: Any) -> str | None:
        """``None`` if ``msg`` (decoded from ``channel``) is acceptable, else the reason:
        ``"unsigned"``, ``"bad-signature"``, ``"replayed"`` (sequence not above the last accepted) or
        ``"stale-signature"`` (time stamp more than :data:`MAX_SKEW_US` from this clock)."""
        if self._key is None:
            return None
        if msg.sender == 0:
            return "unsigned"
        got = bytes(msg.signature)
        msg.signature = _ZERO6
        try:
            expect = _digest(self._key, channel.encode(), msg.encode())
        finally:
            msg.signature = got
        if not hmac.compare_digest(expect, got):
            return "bad-signature"
        if self.max_skew_us is not None:
            now = self._clock() & _MASK48
            skew = (now - int(msg.sign_time)) & _MASK48
            if min(skew, _MASK48 + 1 - skew) > self.max_skew_us:
                return "stale-signature"
        stream = (channel, int(msg.sender))
        last = self._last.get(stream)
        if last is not None and msg.sequence <= last:
            return "replayed"
        self._last[stream] = int(msg.sequence)
        return None
