"""Child-process supervision that leaves no orphans.

Every child runs in its own session and process group (``setsid``), so a whole tree (a JVM's threads, a
Python node and whatever it starts) is signalled at once; on Linux it also gets ``PR_SET_PDEATHSIG``
(``SIGKILL``), so it dies if the supervisor is killed without a chance to clean up. :meth:`Child.stop`
escalates SIGINT → SIGTERM → SIGKILL with timeouts and always reaps.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

__all__ = ["Child", "group_members", "pid_alive", "spawn"]

_PR_SET_PDEATHSIG = 1


def _child_setup() -> None:  # pragma: no cover - runs in the forked child
    os.setsid()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (``/proc/PID/stat`` state ``Z``)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc: trust kill(0)
    state = stat.rsplit(")", 1)[-1].split()[0]
    return state not in ("Z", "X")


def group_members(pgid: int) -> list[int]:
    """PIDs of live (non-zombie) processes in process group ``pgid``, read from ``/proc``."""
    out: list[int] = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return out
    for name in entries:
        if not name.isdigit():
            continue
        try:
            fields = Path(f"/proc/{name}/stat").read_text().rsplit(")", 1)[-1].split()
        except OSError:
            continue
        # fields: state ppid pgrp ...
        if len(fields) > 2 and int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            out.append(int(name))
    return out


class Child:
    """A supervised child process (its own process group, ``pgid == pid``).

    Attributes
    ----------
    name : str
        For messages.
    popen : subprocess.Popen
    """

    def __init__(self, popen: subprocess.Popen[bytes], name: str, log: IO[bytes] | None) -> None:
        self.popen = popen
        self.name = name
        self._log = log

    @property
    def pid(self) -> int:
        """Process id (also the process-group id)."""
        return int(self.popen.pid)

    def poll(self) -> int | None:
        """Exit status, or None while running."""
        return self.popen.poll()

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the child's whole process group (no error if it is gone)."""
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def kill(self) -> None:
        """SIGKILL the process group and reap (a crash, as far as the others can tell)."""
        self.signal_group(signal.SIGKILL)
        self._reap(5.0)

    def _reap(self, timeout_s: float) -> bool:
        try:
            self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return False
        return True

    def _group_gone(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            if not group_members(self.pid):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)

    def stop(self, timeout_s: float = 5.0, sig_first: int = signal.SIGINT) -> int | None:
        """Stop the process group: ``sig_first``, then SIGTERM, then SIGKILL, ``timeout_s`` s apart; reap.

        Returns
        -------
        int or None
            The child's exit status (None only if it could not be reaped, which SIGKILL rules out).
        """
        try:
            sequence = [sig_first] + [s for s in (signal.SIGTERM, signal.SIGKILL) if s != sig_first]
            for sig in sequence:
                if self.poll() is not None and not group_members(self.pid):
                    break
                self.signal_group(sig)
                wait = timeout_s if sig != signal.SIGKILL else 5.0
                if self._reap(wait) and self._group_gone(min(wait, 1.0)):
                    break
            # a member that outlived the leader (it cannot: PDEATHSIG) is killed too
            if group_members(self.pid):
                self.signal_group(signal.SIGKILL)
                self._group_gone(2.0)
            self._reap(5.0)
        finally:
            if self._log is not None:
                self._log.close()
                self._log = None
        return self.poll()


def spawn(
    argv: Sequence[str],
    log_path: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] | None = None,
    name: str | None = None,
    cwd: str | os.PathLike[str] | None = None,
) -> Child:
    """Start ``argv`` in a new session and process group, stdout and stderr to ``log_path`` (appended) or
    discarded; stdin is ``/dev/null``."""
    log: IO[bytes] | None = open(log_path, "ab") if log_path is not None else None
    try:
        popen = subprocess.Popen(
            list(argv),
            stdin=subprocess.DEVNULL,
            stdout=log if log is not None else subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
            env=None if env is None else dict(env),
            cwd=cwd,
            preexec_fn=_child_setup,  # noqa: PLW1509 - setsid + PDEATHSIG, no threads started here
            close_fds=True,
        )
    except BaseException:
        if log is not None:
            log.close()
        raise
    return Child(popen, name or Path(argv[0]).name, log)
