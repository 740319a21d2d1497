"""LCM transports this project allows, and LCM's TCP relay service.

Only three kinds of LCM URL are accepted (:func:`check_url`): ``memq://`` (in-process), ``file://…`` (log
files) and ``tcpq://127.0.0.1:PORT`` (between processes, through LCM's TCP service, which
:class:`TcpService` runs). UDP multicast — LCM's default provider when no URL is given — is refused,
and so is a ``tcpq`` host other than the loopback address: this package never sends a byte off the host.
"""

from __future__ import annotations

import os
import select
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from urllib.parse import urlsplit

from ..lazy import optional_import
from .procs import Child, spawn

__all__ = [
    "LOOPBACK",
    "Bus",
    "JavaMissing",
    "LcmError",
    "TcpService",
    "TcpServiceError",
    "check_url",
    "find_java",
    "find_lcm_jar",
    "free_port",
    "open_lcm",
    "tcpq_url",
]

LOOPBACK = "127.0.0.1"
"""The only host this package talks to."""

_LOOPBACK_NAMES = {LOOPBACK, "localhost"}


class JavaMissing(RuntimeError):
    """No Java runtime found: LCM's TCP service cannot run."""


class LcmError(RuntimeError):
    """An LCM instance could not be created, or its connection was lost."""


class TcpServiceError(RuntimeError):
    """LCM's TCP service did not come up."""


def check_url(url: str | None) -> str:
    """Validate an LCM provider URL and return it unchanged.

    Parameters
    ----------
    url : str
        ``memq://``, ``file://PATH[?options]`` or ``tcpq://127.0.0.1:PORT``.

    Raises
    ------
    ValueError
        For a missing URL (LCM would fall back to UDP multicast), ``udpm://``, an unknown provider, or a
        ``tcpq`` host that is not the loopback address.
    """
    if not url:
        raise ValueError("an explicit LCM URL is required (memq://, file://PATH or tcpq://127.0.0.1:PORT)")
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme == "udpm":
        raise ValueError(f"UDP multicast is not allowed, got LCM URL {url!r}; use tcpq://127.0.0.1:PORT")
    if scheme == "memq":
        return url
    if scheme == "file":
        if not (parts.netloc or parts.path):
            raise ValueError(f"a file:// LCM URL needs a path, got {url!r}")
        return url
    if scheme == "tcpq":
        host = parts.hostname
        if host not in _LOOPBACK_NAMES:
            raise ValueError(f"tcpq host must be {LOOPBACK}, got {host!r} in {url!r}")
        try:
            port = parts.port
        except ValueError:
            raise ValueError(f"bad port in LCM URL {url!r}") from None
        if port is None or port <= 0:
            raise ValueError(f"tcpq URL needs a port, got {url!r}")
        return url
    raise ValueError(f"unsupported LCM URL {url!r}: use memq://, file://PATH or tcpq://{LOOPBACK}:PORT")


def open_lcm(url: str):  # type: ignore[no-untyped-def]  # -> lcm.LCM
    """``lcm.LCM(url)`` after :func:`check_url`; a failure to connect raises :class:`LcmError` naming the
    URL."""
    lcm = optional_import("lcm", "lcm", "the LCM transport")
    check_url(url)
    # the C library chats on stderr ("LCM tcpq: connecting..."); keep it, and show it only on failure
    with tempfile.TemporaryFile() as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            lc = lcm.LCM(url)
            error = None
        except RuntimeError as exc:
            error = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if error is not None:
            tmp.seek(0)
            said = " ".join(tmp.read().decode(errors="replace").split())
            raise LcmError(f"cannot open LCM {url!r}: {error}" + (f" ({said})" if said else "")) from None
    return lc


class Bus:
    """An LCM instance with this package's URL policy and low-latency ``tcpq`` sockets.

    LCM's ``tcpq`` client and the Java TCP service both write a message as several small ``send`` calls
    (type, channel length, channel, payload length, payload) on sockets with Nagle's algorithm on. With a
    peer that delays its ACKs (Linux does, for up to 40 ms, on a connection that also sends), every message
    after the first header word waits for an ACK, and ``lc.handle()``, which reads a whole message with
    blocking ``recv``, stalls the node. The client's socket is ``lc.fileno()``, so :class:`Bus` sets
    ``TCP_NODELAY`` on it (no Nagle on what this process sends) and re-arms ``TCP_QUICKACK`` after every
    publish and before every read (the service's pending segments are ACKed at once, so its Nagle never
    waits). Other providers are used as they are.

    Parameters
    ----------
    url : str
        LCM URL (:func:`check_url`).
    """

    def __init__(self, url: str) -> None:
        self.url = check_url(url)
        self.lc = open_lcm(url)
        self._tcp = urlsplit(url).scheme.lower() == "tcpq"
        self._fd = -1
        self._sock: socket.socket | None = None
        self._tune()

    def _tune(self) -> None:
        if not self._tcp:
            return
        fd = self.lc.fileno()
        if fd == self._fd:
            return
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._fd = fd
        if fd < 0:
            return
        try:
            self._sock = socket.socket(fileno=os.dup(fd))  # same socket, own descriptor
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            self._sock = None
        self._quickack()

    def _quickack(self) -> None:
        if self._sock is not None and hasattr(socket, "TCP_QUICKACK"):
            try:
                self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
            except OSError:
                pass

    def fileno(self) -> int:
        """The descriptor to wait on."""
        return int(self.lc.fileno())

    def subscribe(self, channel: str, callback: Callable[[str, bytes], None]):  # type: ignore[no-untyped-def]
        """``lc.subscribe``; ``channel`` is a regular expression."""
        sub = self.lc.subscribe(channel, callback)
        self._tune()
        return sub

    def publish(self, channel: str, data: bytes) -> None:
        """``lc.publish``, then re-arm quick ACKs."""
        self.lc.publish(channel, data)
        self._quickack()

    def pump(self, timeout_s: float, max_batch: int = 64, until_ns: int | None = None) -> int:
        """Wait up to ``timeout_s`` s (float, not rounded to ms) for a message and dispatch it, and then the
        ones already waiting, up to ``max_batch`` (one wake-up and one quick-ACK per batch, not per message:
        a flood costs the node the callbacks, not the system calls around each).

        ``until_ns`` (ns of :func:`time.monotonic_ns`, e.g. a tick's release): no further message is dispatched
        once it has passed, so a flood delays the tick by one callback at most, not by ``max_batch``
        (the first ready message is always dispatched).

        Returns
        -------
        int
            Messages dispatched (0 … ``max_batch``).
        """
        fd = self.fileno()
        if fd < 0:
            raise LcmError(f"LCM connection lost ({self.url})")
        ready, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        if not ready:
            return 0
        self._quickack()
        done = 0
        while done < max_batch:
            try:
                n = self.lc.handle_timeout(0)
            except OSError as exc:
                raise LcmError(f"LCM connection lost ({self.url}): {exc}") from None
            if n < 0:
                raise LcmError(f"LCM connection lost ({self.url})")
            if n == 0:
                break
            done += 1
            if until_ns is not None and time.monotonic_ns() >= until_ns:
                break
        self._tune()
        self._quickack()
        return done

    def drain(self, max_messages: int = 1000) -> int:
        """Dispatch the messages that are ready now (at most ``max_messages``)."""
        n = 0
        while n < max_messages:
            got = self.pump(0.0, min(64, max_messages - n))
            if not got:
                break
            n += got
        return n

    def close(self) -> None:
        """Release the tuning descriptor (the LCM instance closes when garbage-collected)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def tcpq_url(port: int) -> str:
    """``tcpq://127.0.0.1:PORT``."""
    return f"tcpq://{LOOPBACK}:{int(port)}"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def find_java() -> str | None:
    """The ``java`` executable: ``$JAVA_HOME/bin/java`` if it exists, else ``java`` on ``PATH``; None if
    neither."""
    home = os.environ.get("JAVA_HOME")
    if home:
        cand = Path(home) / "bin" / "java"
        if cand.is_file() and os.access(cand, os.X_OK):
            return str(cand)
    return shutil.which("java")


def find_lcm_jar() -> Path:
    """``lcm.jar`` of the installed ``lcm`` wheel (``<site-packages>/share/java/lcm.jar``).

    Raises
    ------
    FileNotFoundError
        The wheel has no ``lcm.jar``.
    """
    lcm = optional_import("lcm", "lcm", "the LCM transport")
    base = Path(lcm.__file__).resolve().parent.parent
    for cand in (base / "share" / "java" / "lcm.jar", Path(lcm.LCM_BIN_DIR).resolve().parent / "share" / "java" / "lcm.jar"):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"lcm.jar not found next to the lcm package ({base / 'share' / 'java'})")


def _connectable(port: int, timeout_s: float = 0.2) -> bool:
    try:
        with socket.create_connection((LOOPBACK, port), timeout=timeout_s):
            return True
    except OSError:
        return False


class ChildService:
    """A service run as a child process listening on ``port``: stop and context-manager protocol shared by
    :class:`TcpService` and :class:`~fovmpc.realtime.broker.BrokerService` (each provides ``start()``)."""

    child: Child | None
    port: int | None

    def start(self) -> ChildService:  # pragma: no cover - provided by each service
        raise NotImplementedError

    def stop(self) -> None:
        """Stop the service (SIGTERM, then SIGKILL to its process group) and reap it. Idempotent."""
        if self.child is not None:
            self.child.stop(sig_first=15)
        self.child = None
        self.port = None

    def __enter__(self) -> ChildService:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()


class TcpService(ChildService):
    """LCM's TCP relay (``java -cp lcm.jar lcm.lcm.TCPService PORT``) as a supervised child process.

    Clients connect with ``tcpq://127.0.0.1:PORT`` (:attr:`url`). Use as a context manager, or call
    :meth:`start` and :meth:`stop` (``stop`` is idempotent and always reaps the process group).

    Parameters
    ----------
    port : int, optional
        TCP port; default: a free one chosen by the kernel (retried if taken in between).
    log_path : path, optional
        Where the service's stdout/stderr go (default: discarded).
    start_timeout_s : float
        s to wait for the service to accept connections.

    Notes
    -----
    The stock service binds its server socket on all interfaces (it takes only a port), but every
    client here connects to 127.0.0.1, so no traffic leaves the host.
    """

    def __init__(self, port: int | None = None, log_path: str | os.PathLike[str] | None = None,
                 start_timeout_s: float = 15.0) -> None:
        if port is not None and not 0 < int(port) < 65536:
            raise ValueError(f"port must be in 1..65535, got {port!r}")
        if start_timeout_s <= 0:
            raise ValueError(f"start_timeout_s must be positive, got {start_timeout_s!r}")
        self._requested_port = None if port is None else int(port)
        self._log_path = None if log_path is None else Path(log_path)
        self._start_timeout_s = float(start_timeout_s)
        self.port: int | None = None
        self.child: Child | None = None

    @property
    def url(self) -> str:
        """``tcpq://127.0.0.1:PORT`` of the running service."""
        if self.port is None:
            raise RuntimeError("TcpService is not running")
        return tcpq_url(self.port)

    def start(self) -> TcpService:
        """Start the service and wait until it accepts connections.

        Raises
        ------
        JavaMissing
            No ``java`` executable.
        TcpServiceError
            The service did not come up (e.g. the requested port is taken).
        """
        java = find_java()
        if java is None:
            raise JavaMissing("java not found: LCM's TCP service needs a Java runtime (install a JRE, e.g. .ci/java.sh)")
        jar = find_lcm_jar()
        attempts = 1 if self._requested_port is not None else 5
        last = ""
        for _ in range(attempts):
            port = self._requested_port if self._requested_port is not None else free_port()
            if _connectable(port, 0.05):
                last = f"port {port} is already in use"
                continue
            child = spawn(
                [java, "-Xmx64m", "-XX:+UseSerialGC", "-XX:TieredStopAtLevel=1", "-cp", str(jar),
                 "lcm.lcm.TCPService", str(port)],
                log_path=self._log_path,
                name="lcm-tcpservice",
            )
            deadline = time.monotonic() + self._start_timeout_s
            while time.monotonic() < deadline:
                if child.poll() is not None:
                    last = f"TCP service exited with status {child.poll()} on port {port}"
                    break
                if _connectable(port):
                    self.port, self.child = port, child
                    return self
                time.sleep(0.05)
            else:
                last = f"TCP service did not accept connections on port {port} within {self._start_timeout_s:g} s"
            child.stop()
        raise TcpServiceError(last)

