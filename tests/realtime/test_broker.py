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


def _frame(channel: bytes, payload: bytes) -> bytes:
    return struct.pack(">II", 1, len(channel)) + channel + struct.pack(">I", len(payload)) + payload


def test_a_sensor_flood_is_bounded_per_channel_and_cannot_hide_another_channel() -> None:
    """20 000 fixes to a subscriber that does not read: the broker keeps at most MAX_PER_CHANNEL of them waiting
    for it (the newest), relays of each read only the newest, and a command published after the flood is still
    delivered whole; the subscriber gets the flood's newest fix — counts, not timings."""
    import threading

    from fovmpc.realtime.broker import MAGIC_CLIENT, MAX_PER_CHANNEL, VERSION, Broker

    broker = Broker(0)
    stop = threading.Event()
    thread = threading.Thread(target=broker.serve, args=(stop.is_set, 0.02), daemon=True)
    thread.start()
    try:
        sub = socket.create_connection(("127.0.0.1", broker.port))
        sub.sendall(struct.pack(">II", MAGIC_CLIENT, VERSION) + struct.pack(">I", 2) + struct.pack(">I", 2) + b".*")
        pub = socket.create_connection(("127.0.0.1", broker.port))
        pub.sendall(struct.pack(">II", MAGIC_CLIENT, VERSION))
        time.sleep(0.3)  # the subscription reaches the broker
        n = 20000
        flood = b"".join(_frame(b"FOVMPC_POSITION", i.to_bytes(4, "big") + bytes(120)) for i in range(n))
        pub.sendall(flood + _frame(b"FOVMPC_COMMAND", b"cmd"))
        time.sleep(1.0)
        stop.set()
        thread.join(5.0)
        waiting = [c for c in broker.clients.values() if c.subs]
        assert len(waiting) == 1
        q = waiting[0].by_channel.get(b"FOVMPC_POSITION", ())
        assert len(q) <= MAX_PER_CHANNEL
        assert broker.coalesced + broker.dropped > n // 2  # most of the flood was never queued or sent
        # now read what the subscriber was sent: the command, and the flood's newest fix last
        stop.clear()
        thread = threading.Thread(target=broker.serve, args=(stop.is_set, 0.02), daemon=True)
        thread.start()
        sub.settimeout(2.0)
        got = b""
        end = time.monotonic() + 5.0
        while b"cmd" not in got[-64:] and time.monotonic() < end:
            try:
                got += sub.recv(1 << 16)
            except socket.timeout:
                break
        assert got[8:].count(b"FOVMPC_POSITION") < n // 2
        assert b"FOVMPC_COMMAND" in got and got.endswith(struct.pack(">I", 3) + b"cmd")
        last = got.rfind(b"FOVMPC_POSITION")
        assert got[last + 15 + 4:last + 15 + 8] == (n - 1).to_bytes(4, "big")  # the newest fix arrived
    finally:
        stop.set()
        thread.join(5.0)
        broker.close()
