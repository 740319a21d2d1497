"""LCM URL policy, TCP service and process supervision (no UDP multicast anywhere)."""

from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from fovmpc.realtime import transport as tr
from fovmpc.realtime.procs import group_members, pid_alive, spawn


@pytest.mark.parametrize(
    "url", ["memq://", "file://run.lcmlog?mode=w", "tcpq://127.0.0.1:7700", "tcpq://localhost:9"]
)
def test_allowed_urls(url: str) -> None:
    assert tr.check_url(url) == url


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("", "explicit"),
        (None, "explicit"),
        ("udpm://239.255.76.67:7667?ttl=0", "multicast"),
        ("udpm://", "multicast"),
        ("tcpq://10.0.0.2:7700", "127.0.0.1"),
        ("tcpq://127.0.0.1", "port"),
        ("mpudpm://", "unsupported"),
    ],
)
def test_refused_urls(url: str | None, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        tr.check_url(url)


def test_lcm_jar_is_found_from_the_package() -> None:
    pytest.importorskip("lcm")
    jar = tr.find_lcm_jar()
    assert jar.name == "lcm.jar" and jar.is_file()


def test_stop_escalates_and_leaves_no_process() -> None:
    # a child that ignores SIGINT and SIGTERM and has a grandchild in its group
    code = (
        "import signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "time.sleep(60)\n"
    )
    child = spawn([sys.executable, "-c", code], name="stubborn")
    deadline = time.monotonic() + 10
    while len(group_members(child.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    members = group_members(child.pid)
    assert len(members) == 2
    child.stop(timeout_s=0.3)
    assert child.poll() == -signal.SIGKILL
    assert group_members(child.pid) == []
    assert not any(pid_alive(p) for p in members)


def test_pid_alive() -> None:
    assert pid_alive(os.getpid())
    child = spawn([sys.executable, "-c", "pass"])
    child.popen.wait()
    assert not pid_alive(child.pid)


def test_tcp_service_relays_between_two_clients() -> None:
    lcm = pytest.importorskip("lcm")
    if tr.find_java() is None:
        pytest.skip("no java")
    with tr.TcpService() as svc:
        assert svc.url.startswith("tcpq://127.0.0.1:")
        pid = svc.child.pid  # type: ignore[union-attr]
        a, b = tr.open_lcm(svc.url), tr.open_lcm(svc.url)
        got: list[bytes] = []
        b.subscribe("T", lambda ch, d: got.append(d))
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:  # the subscription reaches the service asynchronously
            a.publish("T", b"hello")
            b.handle_timeout(100)
        assert got and got[0] == b"hello"
        del a, b
    assert not pid_alive(pid) and group_members(pid) == []


def test_tcp_service_on_a_taken_port_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    if tr.find_java() is None:
        pytest.skip("no java")
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(tr.TcpServiceError, match="in use"):
            tr.TcpService(port).start()


def test_tcp_service_without_java_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tr, "find_java", lambda: None)
    with pytest.raises(tr.JavaMissing, match="java"):
        tr.TcpService().start()


def test_pump_dispatches_nothing_past_its_deadline() -> None:
    """A flood waiting when a tick is due: ``pump(..., until_ns)`` stops after one callback once ``until_ns``
    has passed (whatever the machine's speed: the deadline is already past), where an unbounded batch would run
    ``max_batch`` callbacks into the tick; without a deadline it dispatches the batch."""
    pytest.importorskip("lcm")
    bus = tr.Bus("memq://")
    seen: list[int] = []
    bus.subscribe("FLOOD", lambda channel, data: seen.append(len(data)))
    for _ in range(200):
        bus.publish("FLOOD", b"x" * 8)
    assert bus.pump(1.0, 64, until_ns=time.monotonic_ns()) == 1 and len(seen) == 1
    assert bus.pump(1.0, 64, until_ns=time.monotonic_ns() - 1_000_000) == 1 and len(seen) == 2
    assert bus.pump(1.0, 64) == 64 and len(seen) == 66
    assert bus.pump(1.0, 64, until_ns=time.monotonic_ns() + 60_000_000_000) == 64  # far ahead: the whole batch
    bus.close()
