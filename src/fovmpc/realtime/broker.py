"""A loopback LCM TCP broker: LCM's ``tcpq`` relay protocol, listening on 127.0.0.1 only.

LCM's own relay (``lcm.lcm.TCPService`` in ``lcm.jar``) binds its server socket on every interface: while a
run lasts, anyone who can reach the host can publish commands. This broker speaks the same protocol, so the
stock client (``lcm.LCM("tcpq://127.0.0.1:PORT")``) talks to it unchanged, but it binds the loopback address
unless told otherwise (``--host``, for a deliberate networked set-up).

Wire format (big-endian 32-bit words; ``lcm/lcm_tcpq.c`` and ``TCPService.java``):

- handshake: the client sends ``MAGIC_CLIENT, VERSION``; the server answers ``MAGIC_SERVER, VERSION``;
- client → server: ``PUBLISH(1), len, channel, len, payload``; ``SUBSCRIBE(2), len, regex``;
  ``UNSUBSCRIBE(3), len, regex``;
- server → client: ``PUBLISH(1), len, channel, len, payload`` for every published message whose channel
  fully matches one of the client's regular expressions (the publisher included, as the Java service does).

Bounds: a channel name is at most :data:`MAX_CHANNEL` bytes, a payload at most :data:`MAX_PAYLOAD`; a client
that breaks the protocol is disconnected; a subscriber that does not keep up gets, per sensor channel
(:data:`LATEST_WINS`), only the newest :data:`MAX_PER_CHANNEL` messages waiting (older ones are dropped and
counted) and at most :data:`MAX_BACKLOG` bytes in all, and the kernel's send buffer of each connection is kept small
(:data:`SEND_BUFFER`), so a flood on one channel neither stalls the other clients nor queues up in front of
another channel's newest message. What waits for a client goes out in batches (up to :data:`SEND_CHUNK` bytes
per ``send``) with ``TCP_NODELAY``, so Nagle's algorithm never holds back a tail.

Run it as ``python -m fovmpc.realtime.broker --port P`` (it prints ``listening HOST:PORT`` once ready), or
supervised with :class:`BrokerService`.
"""

from __future__ import annotations

import argparse
import errno
import os
import re
import selectors
import signal
import socket
import struct
import sys
import time
from collections import deque
from types import FrameType

from .procs import Child, spawn
from .transport import LOOPBACK, ChildService, TcpServiceError, free_port, tcpq_url

__all__ = ["Broker", "BrokerService", "MAX_BACKLOG", "MAX_CHANNEL", "MAX_PAYLOAD", "main"]

MAGIC_SERVER = 0x287617FA
MAGIC_CLIENT = 0x287617FB
VERSION = 0x0100
PUBLISH, SUBSCRIBE, UNSUBSCRIBE = 1, 2, 3
MAX_CHANNEL = 256
"""bytes, longest channel name or subscription."""
MAX_PAYLOAD = 1 << 20
"""bytes, largest message."""
MAX_BACKLOG = 4 << 20
"""bytes queued for one subscriber before messages to it are dropped."""
MAX_PER_CHANNEL = 16
"""frames of a latest-wins channel (:data:`LATEST_WINS`) relayed per read and queued per subscriber: beyond it
the oldest are dropped (and counted)."""
LATEST_WINS = r"FOVMPC_(POSITION|IMU|ROBOT)(\.[0-9]+)?"
"""Channels whose newest message is the one that matters (sensor readings: every node takes the newest per
tick); every other channel is relayed whole, bounded only by :data:`MAX_BACKLOG`."""
SEND_BUFFER = 16 << 10
"""bytes, the kernel's send buffer of each connection (asked for): the queue that matters stays in the broker,
where it is bounded per channel, not in a FIFO the kernel keeps. (Small receive buffers are not used: with a
small window, delayed ACKs cut a loopback connection to a few thousand messages a second.)"""
SEND_CHUNK = 64 << 10
"""bytes of queued frames sent per ``send``."""
MAX_CLIENTS = 64

_U32 = struct.Struct(">I")
_HDR = struct.Struct(">II")


class _Client:
    __slots__ = ("sock", "inbuf", "outbuf", "subs", "handshake", "dropped", "peer", "order", "frames", "by_channel",
                 "queued", "seq")

    def __init__(self, sock: socket.socket, peer: str) -> None:
        self.sock = sock
        self.inbuf = bytearray()
        self.outbuf = bytearray()  # the frame being sent (and the handshake)
        self.subs: list[tuple[str, re.Pattern[str]]] = []
        self.handshake = False
        self.dropped = 0
        self.peer = peer
        self.order: deque[int] = deque()  # frames waiting, in arrival order (ids; dropped ones are skipped)
        self.frames: dict[int, bytes] = {}
        self.by_channel: dict[bytes, deque[int]] = {}  # the waiting ids of each channel, oldest first
        self.queued = 0  # bytes waiting
        self.seq = 0

    def pending(self) -> bool:
        """Whether anything waits to be sent."""
        return bool(self.outbuf) or bool(self.frames)

    def enqueue(self, channel: bytes, frame: bytes, limit: int | None) -> int:
        """Queue ``frame`` of ``channel``; the oldest waiting frames of that channel beyond
        ``limit`` (None: no limit) are dropped (a flood on one channel cannot delay another's newest message by
        more than that many frames). Returns the number of frames dropped."""
        self.seq += 1
        self.order.append(self.seq)
        self.frames[self.seq] = frame
        self.queued += len(frame)
        q = self.by_channel.setdefault(channel, deque())
        q.append(self.seq)
        dropped = 0
        while limit is not None and len(q) > limit:
            old = self.frames.pop(q.popleft())
            self.queued -= len(old)
            dropped += 1
        return dropped

    def next_frame(self) -> bytes | None:
        """The oldest waiting frame (removed from the queue), or None."""
        while self.order:
            i = self.order.popleft()
            frame = self.frames.pop(i, None)
            if frame is None:
                continue  # dropped
            for q in self.by_channel.values():
                if q and q[0] == i:
                    q.popleft()
                    break
            self.queued -= len(frame)
            return frame
        return None


class Broker:
    """The relay (single-threaded, ``selectors``); see the module docstring.

    Parameters
    ----------
    port : int
        TCP port (0: the kernel picks one; see :attr:`port`).
    host : str
        Address to bind; default the loopback address.
    latest_wins : str
        Regular expression of the channels relayed latest-wins (:data:`LATEST_WINS`).

    Attributes
    ----------
    relayed, dropped, protocol_errors, coalesced : int
        Messages relayed (per subscriber), dropped for a full backlog or queue, connections closed for a
        protocol error, and messages never relayed because the same read brought newer ones of their channel.
    """

    def __init__(self, port: int = 0, host: str = LOOPBACK, latest_wins: str = LATEST_WINS) -> None:
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port < 65536:
            raise ValueError(f"port must be in 0..65535, got {port!r}")
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
        except OSError as exc:
            self.server.close()
            raise TcpServiceError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self.server.listen(16)
        self.server.setblocking(False)
        self.host, self.port = self.server.getsockname()[:2]
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.server, selectors.EVENT_READ, None)
        self.clients: dict[int, _Client] = {}
        self._match: dict[bytes, list[_Client]] = {}
        self._latest: dict[bytes, bool] = {}
        self.latest_wins = re.compile(latest_wins)
        self._dirty: set[_Client] = set()
        self.relayed = self.dropped = self.protocol_errors = self.coalesced = 0

    # ------------------------------------------------------------------ connections
    def _accept(self) -> None:
        try:
            sock, addr = self.server.accept()
        except OSError:
            return
        if len(self.clients) >= MAX_CLIENTS:
            sock.close()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        c = _Client(sock, f"{addr[0]}:{addr[1]}")
        c.outbuf += _HDR.pack(MAGIC_SERVER, VERSION)
        self.clients[sock.fileno()] = c
        self._match.clear()
        self.sel.register(sock, selectors.EVENT_READ | selectors.EVENT_WRITE, c)

    def _drop(self, c: _Client) -> None:
        try:
            self.sel.unregister(c.sock)
        except (KeyError, ValueError):
            pass
        self.clients.pop(c.sock.fileno(), None)
        self._match.clear()
        self._dirty.discard(c)
        c.sock.close()

    # ------------------------------------------------------------------ input
    def _read(self, c: _Client) -> None:
        try:
            data = c.sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        if not data:
            self._drop(c)
            return
        c.inbuf += data
        if not self._parse(c):
            self.protocol_errors += 1
            self._drop(c)

    def _parse(self, c: _Client) -> bool:
        """Handle every complete request in ``c.inbuf``; False on a protocol error."""
        buf = c.inbuf
        pos = 0
        n = len(buf)
        ok = True
        published: list[tuple[bytes, bytes]] = []
        while True:
            if not c.handshake:
                if n - pos < 8:
                    break
                magic, _version = _HDR.unpack_from(buf, pos)
                if magic != MAGIC_CLIENT:
                    ok = False
                    break
                c.handshake = True
                pos += 8
                continue
            if n - pos < 8:
                break
            kind, clen = _HDR.unpack_from(buf, pos)
            if kind not in (PUBLISH, SUBSCRIBE, UNSUBSCRIBE) or clen > MAX_CHANNEL:
                ok = False
                break
            if n - pos < 8 + clen:
                break
            channel = bytes(buf[pos + 8:pos + 8 + clen])
            if kind == PUBLISH:
                if n - pos < 12 + clen:
                    break
                (dlen,) = _U32.unpack_from(buf, pos + 8 + clen)
                if dlen > MAX_PAYLOAD:
                    ok = False
                    break
                end = pos + 12 + clen + dlen
                if n < end:
                    break
                published.append((channel, bytes(buf[pos:end])))
                pos = end
                continue
            pos += 8 + clen
            try:
                regex = channel.decode()
                self._match.clear()
                if kind == SUBSCRIBE:
                    c.subs.append((regex, re.compile(regex)))
                else:  # the first subscription with this expression, as the Java service does
                    idx = next((i for i, s in enumerate(c.subs) if s[0] == regex), None)
                    if idx is not None:
                        del c.subs[idx]
            except (UnicodeDecodeError, re.error):
                ok = False
                break
        del buf[:pos]
        self._relay_newest(published)
        return ok

    def _relay_newest(self, published: list[tuple[bytes, bytes]]) -> None:
        """Relay what one read brought, but of each latest-wins channel only the newest :data:`MAX_PER_CHANNEL`
        messages (the older ones would be dropped from every subscriber's queue anyway): a flooding sensor
        costs the broker the parsing of its messages, not the relaying of each."""
        if len(published) <= MAX_PER_CHANNEL:
            for channel, frame in published:
                self._relay(channel, frame)
            return
        left: dict[bytes, int] = {}
        keep = [False] * len(published)
        for i in range(len(published) - 1, -1, -1):
            ch = published[i][0]
            k = left.get(ch, 0)
            if k < MAX_PER_CHANNEL or not self._latest_wins(ch):
                keep[i] = True
                left[ch] = k + 1
            else:
                self.coalesced += 1
        for i, (channel, frame) in enumerate(published):
            if keep[i]:
                self._relay(channel, frame)

    def _subscribers(self, channel: bytes) -> list[_Client]:
        """The clients subscribed to ``channel`` (cached until a subscription or a connection changes)."""
        got = self._match.get(channel)
        if got is None:
            try:
                name = channel.decode()
            except UnicodeDecodeError:
                name = None
            got = [] if name is None else [c for c in self.clients.values()
                                           if any(p.fullmatch(name) for _, p in c.subs)]
            if len(self._match) > 4096:
                self._match.clear()
            self._match[channel] = got
        return got

    def _latest_wins(self, channel: bytes) -> bool:
        got = self._latest.get(channel)
        if got is None:
            got = self._latest[channel] = bool(self.latest_wins.fullmatch(channel.decode(errors="replace")))
        return got

    def _relay(self, channel: bytes, frame: bytes) -> None:
        limit = MAX_PER_CHANNEL if self._latest_wins(channel) else None
        for c in self._subscribers(channel):
            if c.queued + len(frame) > MAX_BACKLOG:
                c.dropped += 1
                self.dropped += 1
                continue
            self.relayed += 1
            n = c.enqueue(channel, frame, limit)
            c.dropped += n
            self.dropped += n
            self._dirty.add(c)

    def _flush(self) -> None:
        """Send what the last reads queued (one ``send`` per client and batch, not per message)."""
        dirty, self._dirty = self._dirty, set()
        for c in dirty:
            if c.sock.fileno() in self.clients:
                self._write(c)

    # ------------------------------------------------------------------ output
    def _write(self, c: _Client) -> None:
        while True:
            if len(c.outbuf) < SEND_CHUNK:
                while len(c.outbuf) < SEND_CHUNK:
                    frame = c.next_frame()
                    if frame is None:
                        break
                    c.outbuf += frame
            if not c.outbuf:
                return
            try:
                sent = c.sock.send(c.outbuf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._drop(c)
                return
            del c.outbuf[:sent]
            if c.outbuf:
                return

    # ------------------------------------------------------------------ loop
    def serve(self, stop: "_Stop | None" = None, timeout_s: float = 0.2) -> None:
        """Relay until ``stop()`` is true (checked every ``timeout_s`` s at least)."""
        while stop is None or not stop():
            for key, events in self.sel.select(timeout_s):
                c = key.data
                if c is None:
                    self._accept()
                    continue
                if events & selectors.EVENT_READ and c.sock.fileno() in self.clients:
                    self._read(c)
                if events & selectors.EVENT_WRITE and c.sock.fileno() in self.clients:
                    self._write(c)
            self._flush()
            # only ask to be woken for writing when something is queued
            for c in list(self.clients.values()):
                want = selectors.EVENT_READ | (selectors.EVENT_WRITE if c.pending() else 0)
                try:
                    if self.sel.get_key(c.sock).events != want:
                        self.sel.modify(c.sock, want, c)
                except (KeyError, ValueError):
                    pass

    def close(self) -> None:
        """Close every connection and the server socket."""
        for c in list(self.clients.values()):
            self._drop(c)
        try:
            self.sel.unregister(self.server)
        except (KeyError, ValueError):
            pass
        self.server.close()
        self.sel.close()


class _Stop:
    def __init__(self) -> None:
        self.stopped = False

    def __call__(self) -> bool:
        return self.stopped

    def handler(self, signum: int, frame: FrameType | None) -> None:
        self.stopped = True


def main(argv: list[str] | None = None) -> int:
    """``python -m fovmpc.realtime.broker --port P [--host H]``."""
    p = argparse.ArgumentParser(prog="fovmpc-broker", description="loopback LCM tcpq broker")
    p.add_argument("--port", type=int, default=0, help="TCP port (default: a free one)")
    p.add_argument("--host", default=LOOPBACK,
                   help=f"address to listen on (default {LOOPBACK}; anything else exposes the bus to the network)")
    args = p.parse_args(argv)
    try:
        broker = Broker(args.port, args.host)
    except (TcpServiceError, ValueError, OSError) as exc:
        print(f"fovmpc broker: {exc}", file=sys.stderr)
        return 2
    stop = _Stop()
    signal.signal(signal.SIGINT, stop.handler)
    signal.signal(signal.SIGTERM, stop.handler)
    print(f"listening {broker.host}:{broker.port}", flush=True)
    try:
        broker.serve(stop)
    finally:
        broker.close()
    print(f"stopped: relayed={broker.relayed} dropped={broker.dropped} coalesced={broker.coalesced} "
          f"protocol_errors={broker.protocol_errors}", flush=True)
    return 0


class BrokerService(ChildService):
    """:class:`Broker` as a supervised child process (``python -m fovmpc.realtime.broker``), with the
    interface of :class:`~fovmpc.realtime.transport.TcpService` (``start``, ``stop``, ``url``, ``port``,
    ``child``).

    Parameters
    ----------
    port : int, optional
        Default: a free one.
    log_path : path, optional
        The broker's output.
    host : str
        Address to listen on (default the loopback address).
    python : str
        Interpreter.
    env : mapping, optional
        Environment of the child.
    """

    def __init__(self, port: int | None = None, log_path: str | os.PathLike[str] | None = None,
                 host: str = LOOPBACK, python: str = sys.executable, env: dict[str, str] | None = None,
                 start_timeout_s: float = 30.0) -> None:
        if port is not None and (isinstance(port, bool) or not 0 < int(port) < 65536):
            raise ValueError(f"port must be in 1..65535, got {port!r}")
        self._requested_port = None if port is None else int(port)
        self._log_path = log_path
        self.host = host
        self._python = python
        self._env = env
        self._timeout = float(start_timeout_s)
        self.port: int | None = None
        self.child: Child | None = None

    @property
    def url(self) -> str:
        """``tcpq://127.0.0.1:PORT``."""
        if self.port is None:
            raise RuntimeError("BrokerService is not running")
        return tcpq_url(self.port)

    def start(self) -> BrokerService:
        """Start the broker and wait until it accepts connections."""
        attempts = 1 if self._requested_port is not None else 5
        last = ""
        for _ in range(attempts):
            port = self._requested_port if self._requested_port is not None else free_port()
            child = spawn([self._python, "-m", "fovmpc.realtime.broker", "--port", str(port), "--host", self.host],
                          log_path=self._log_path, env=self._env, name="broker")
            deadline = time.monotonic() + self._timeout
            while time.monotonic() < deadline:
                if child.poll() is not None:
                    last = f"the broker exited with status {child.poll()} on port {port}"
                    break
                try:
                    with socket.create_connection((LOOPBACK, port), timeout=0.2) as s:
                        s.sendall(_HDR.pack(MAGIC_CLIENT, VERSION))
                        s.settimeout(1.0)
                        if len(s.recv(8)) == 8:
                            self.port, self.child = port, child
                            return self
                except OSError as exc:
                    if exc.errno not in (errno.ECONNREFUSED, None) and not isinstance(exc, socket.timeout):
                        last = str(exc)
                time.sleep(0.05)
            else:
                last = f"the broker did not accept connections on port {port} within {self._timeout:g} s"
            child.stop()
        raise TcpServiceError(last)



if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
