"""The loopback broker speaks LCM's tcpq protocol to the stock client, on 127.0.0.1 only."""

from __future__ import annotations

import socket
import struct
import subprocess
import time

import pytest

lcm = pytest.importorskip("lcm")

from fovmpc.realtime.broker import MAX_CHANNEL, BrokerService  # noqa: E402
from fovmpc.realtime.procs import pid_alive  # noqa: E402


def _handle_until(lc, got: list, n: int, timeout_s: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < end:
        lc.handle_timeout(100)


def _listeners(port: int) -> list[str]:
    out = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True, check=True).stdout
    return [line.split()[3] for line in out.splitlines() if line.split()[3].endswith(f":{port}")]


@pytest.fixture(scope="module")
def broker():  # type: ignore[no-untyped-def]
    with BrokerService() as b:
        pid = b.child.pid  # type: ignore[union-attr]
        yield b
    assert not pid_alive(pid)


def test_stock_clients_exchange_messages_by_regex(broker) -> None:  # type: ignore[no-untyped-def]
    a, b = lcm.LCM(broker.url), lcm.LCM(broker.url)
    got: list[tuple[str, bytes]] = []
    b.subscribe("FOO.*", lambda ch, data: got.append((ch, data)))
    mine: list[str] = []
    a.subscribe("BAR", lambda ch, data: mine.append(ch))
    time.sleep(0.2)  # the subscriptions reach the broker
    for i in range(50):
        a.publish("FOOBAR", bytes([i]) * 100)
        a.publish("NOTFOO", b"x")  # a full match is required
        a.publish("BAR", b"y")  # the publisher gets its own channel back
    _handle_until(b, got, 50)
    _handle_until(a, mine, 50)
    assert [ch for ch, _ in got] == ["FOOBAR"] * 50
    assert [d for _, d in got] == [bytes([i]) * 100 for i in range(50)]
    assert len(mine) == 50


def test_it_listens_on_loopback_only(broker) -> None:  # type: ignore[no-untyped-def]
    assert _listeners(broker.port) == [f"127.0.0.1:{broker.port}"]


def test_protocol_violations_drop_the_offender_not_the_broker(broker) -> None:  # type: ignore[no-untyped-def]
    for junk in (b"\x00" * 8, b"GET / HTTP/1.1\r\n\r\n",
                 struct.pack(">IIII", 0x287617FB, 0x100, 1, MAX_CHANNEL + 1)):
        with socket.create_connection(("127.0.0.1", broker.port), timeout=2.0) as s:
            s.sendall(junk)
            s.settimeout(2.0)
            try:
                while s.recv(4096):
                    pass
            except (ConnectionResetError, socket.timeout):
                pass
    assert broker.child is not None and broker.child.poll() is None
    a, b = lcm.LCM(broker.url), lcm.LCM(broker.url)
    got: list[str] = []
    b.subscribe("AFTER", lambda ch, data: got.append(ch))
    time.sleep(0.2)
    a.publish("AFTER", b"still here")
    _handle_until(b, got, 1)
    assert got == ["AFTER"]
