"""A minimal WebSocket client (RFC 6455) speaking the Foxglove WebSocket protocol, for the live-view tests:
the handshake with subprotocol ``foxglove.sdk.v1`` (foxglove-sdk 0.30), JSON text frames (``serverInfo``, ``advertise``,
``subscribe``) and binary message-data frames (opcode 1, subscription id, log time, payload)."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import time
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 speaks (it refuses the older foxglove.websocket.v1)


class FoxgloveClient:
    def __init__(self, host: str, port: int, timeout_s: float = 10.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("closed during the handshake")
            head += chunk
        self.response, self._buf = head.split(b"\r\n\r\n", 1)
        self.channels: dict[str, dict[str, Any]] = {}
        self.server_info: dict[str, Any] | None = None

    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def frame(self) -> tuple[int, bytes]:
        """The next frame: (opcode, payload)."""
        b0, b1 = self._read(2)
        n = b1 & 0x7F
        if n == 126:
            (n,) = struct.unpack(">H", self._read(2))
        elif n == 127:
            (n,) = struct.unpack(">Q", self._read(8))
        mask = self._read(4) if b1 & 0x80 else None
        data = self._read(n)
        if mask:
            data = bytes(c ^ mask[i % 4] for i, c in enumerate(data))
        return b0 & 0x0F, data

    def send_json(self, obj: dict[str, Any]) -> None:
        data = json.dumps(obj).encode()
        mask = os.urandom(4)
        head = bytes([0x81])
        n = len(data)
        head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))

    def pump_text(self, until: Any, timeout_s: float = 10.0) -> None:
        """Read frames until ``until()`` (text frames update ``server_info`` and ``channels``)."""
        end = time.monotonic() + timeout_s
        while not until() and time.monotonic() < end:
            op, data = self.frame()
            if op == 1:
                self._on_text(json.loads(data))

    def _on_text(self, msg: dict[str, Any]) -> None:
        if msg.get("op") == "serverInfo":
            self.server_info = msg
        elif msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch

    def subscribe(self, topic: str, sub_id: int) -> None:
        self.send_json({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": self.channels[topic]["id"]}]})

    def messages(self, sub_id: int, n: int, timeout_s: float = 10.0) -> list[tuple[int, Any]]:
        """``n`` messages of subscription ``sub_id``: (log time ns, decoded JSON)."""
        out: list[tuple[int, Any]] = []
        end = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < end:
            op, data = self.frame()
            if op == 1:
                self._on_text(json.loads(data))
            elif op == 2 and data[0] == 1:
                sid, log_ns = struct.unpack_from("<IQ", data, 1)
                if sid == sub_id:
                    out.append((log_ns, json.loads(data[13:])))
        return out

    def messages_of(self, wanted: dict[int, int], timeout_s: float = 10.0) -> dict[int, list[tuple[int, bytes]]]:
        """``wanted[sub_id]`` raw payloads of each subscription (log time ns, bytes: JSON or protobuf), read
        until all have come or ``timeout_s`` passed."""
        out: dict[int, list[tuple[int, bytes]]] = {sid: [] for sid in wanted}
        end = time.monotonic() + timeout_s
        while any(len(out[s]) < n for s, n in wanted.items()) and time.monotonic() < end:
            op, data = self.frame()
            if op == 1:
                self._on_text(json.loads(data))
            elif op == 2 and data[0] == 1:
                sid, log_ns = struct.unpack_from("<IQ", data, 1)
                if sid in out:
                    out[sid].append((log_ns, data[13:]))
        return out

    def close(self) -> None:
        self.sock.close()
