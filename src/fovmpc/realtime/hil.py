"""``fovmpc hil``: the controller and the RotorPy simulator as separate processes over LCM.

One run:

1. LCM's TCP service starts on 127.0.0.1 (a free port, or ``--port``); every process connects with
   ``tcpq://127.0.0.1:PORT``.
2. This process records every channel to ``DIR/hil.lcmlog`` (:class:`~fovmpc.realtime.logs.LogRecorder`).
3. The controller node starts (``python -m fovmpc node controller``) and announces itself on
   ``FOVMPC_CONFIG`` once warmed up; then the simulator node starts (``python -m fovmpc node sim``).
4. ``--duration`` seconds after the first command, the controller and then the simulator are stopped
   (SIGINT, escalating to SIGTERM and SIGKILL of their process groups), then the TCP service.
5. ``DIR/summary.json`` is written from the log (:func:`~fovmpc.realtime.logs.summarize`): the keys of
   ``fovmpc run``'s summary for the same scenario, plus the real-time numbers under ``realtime``.

The simulator flies the scenario file's world (``--scenario``, default ``scenarios/hil.toml``; its hand
pushes, impulses, wind, gusts and sensor models as in ``fovmpc run``), copied to ``DIR/scenario.toml``.

Every child runs in its own process group and dies with this process (``PR_SET_PDEATHSIG``); everything is
stopped in ``finally`` blocks, on errors and on SIGINT/SIGTERM too.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from ..runs.scenario import SCENARIO_DIR, load_scenario
from ..threads import single_thread_env
from . import messages as msgs
from .fovmpc_lcm import attitude_command_t, controller_telemetry_t
from .logs import LogRecorder, read_log, summarize
from .procs import Child, spawn
from .settings import controller_config_from_text, read_text
from .transport import Bus, JavaMissing, LcmError, TcpService, find_java

__all__ = ["DEFAULT_SCENARIO", "HilError", "HilSession", "run_hil"]

LOG_NAME = "hil.lcmlog"
SUMMARY_NAME = "summary.json"
#: The simulator's scenario when none is given.
DEFAULT_SCENARIO = SCENARIO_DIR / "hil.toml"


class HilError(RuntimeError):
    """A node died or did not come up."""


def _child_env() -> dict[str, str]:
    """Environment of the node processes: this package importable, single-threaded numerics, unbuffered."""
    env = single_thread_env()
    env["NUMBA_NUM_THREADS"] = "1"  # a node runs no parallel kernels
    import fovmpc

    src = str(Path(fovmpc.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _last_line(path: Path) -> str:
    """The last non-empty line of a node's output (its one-line error, or a traceback's last line)."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


class HilSession:
    """TCP service + recorder + node processes, with supervision; a context manager.

    Parameters
    ----------
    out_dir : path
        Output directory (created): the log, the nodes' output, the effective scenario.
    port : int, optional
        TCP service port (default: a free one).
    scenario : path, optional
        The simulator's scenario file (:mod:`fovmpc.runs.scenario`, with an optional ``[realtime]`` table);
        default :data:`DEFAULT_SCENARIO`. Copied to ``DIR/scenario.toml``.
    config : path, optional
        Controller settings file (its ``[controller]`` table); default: ``scenario`` (a scenario's
        ``[controller]`` table), else the defaults.
    python : str
        Interpreter for the nodes (default: this one).
    """

    def __init__(self, out_dir: str | os.PathLike[str], port: int | None = None,
                 scenario: str | os.PathLike[str] | None = None, config: str | os.PathLike[str] | None = None,
                 python: str = sys.executable) -> None:
        self.out = Path(out_dir)
        self.port = port
        self.python = python
        source = Path(scenario) if scenario is not None else DEFAULT_SCENARIO
        read_text(source)  # a missing file is named before anything starts
        self.scenario = load_scenario(source)  # fail early, FILE:LINE: field
        self.scenario_source = source
        self.scenario_path = self.out / "scenario.toml"
        if config is None:
            config = source
        self.config_path = Path(config)
        controller_config_from_text(read_text(self.config_path), str(self.config_path))  # fail early
        self.service: TcpService | None = None
        self.bus: Bus | None = None
        self.recorder: LogRecorder | None = None
        self.controller: Child | None = None
        self.sim: Child | None = None
        self.config_seen = 0
        self.last_command: attitude_command_t | None = None
        self.last_telemetry: controller_telemetry_t | None = None
        self.first_command_at: float | None = None
        self.fixes_seen = 0

    # ------------------------------------------------------------------ lifecycle
    @property
    def log_path(self) -> Path:
        """The LCM log."""
        return self.out / LOG_NAME

    def start(self) -> HilSession:
        """Start the TCP service and the recorder."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.scenario_path.write_text(read_text(self.scenario_source), encoding="utf-8")
        if find_java() is None:
            raise JavaMissing("java not found: LCM's TCP service needs a Java runtime (e.g. run .ci/java.sh)")
        self.service = TcpService(self.port, log_path=self.out / "tcpservice.log").start()
        self.bus = Bus(self.service.url)
        self.recorder = LogRecorder(self.log_path)
        self.bus.subscribe(".*", self._on_message)
        return self

    def _on_message(self, channel: str, data: bytes) -> None:
        if self.recorder is None:
            return
        self.recorder(channel, data)
        if channel == msgs.CHANNEL_COMMAND:
            self.last_command = attitude_command_t.decode(data)
            if self.first_command_at is None:
                self.first_command_at = time.monotonic()
        elif channel == msgs.CHANNEL_TELEMETRY:
            self.last_telemetry = controller_telemetry_t.decode(data)
        elif channel == msgs.CHANNEL_CONFIG:
            self.config_seen += 1
        elif channel == msgs.CHANNEL_POSITION:
            self.fixes_seen += 1

    def close(self) -> None:
        """Stop everything (controller, simulator, service), drain and close the log. Idempotent."""
        try:
            self.stop_controller()
        finally:
            try:
                self.stop_sim()
            finally:
                try:
                    if self.bus is not None:
                        end = time.monotonic() + 0.3
                        while time.monotonic() < end:
                            try:
                                self.bus.pump(0.02)
                            except LcmError:
                                break
                finally:
                    try:
                        if self.bus is not None:
                            self.bus.close()
                            self.bus = None
                    finally:
                        try:
                            if self.service is not None:
                                self.service.stop()
                        finally:
                            if self.recorder is not None:
                                self.recorder.close()

    def __enter__(self) -> HilSession:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------ nodes
    @property
    def url(self) -> str:
        """The TCP service's URL."""
        if self.service is None:
            raise HilError("the session is not started (use it as a context manager or call start())")
        return self.service.url

    def start_controller(self, extra: list[str] | None = None) -> Child:
        """Start the controller node (its output appends to ``DIR/controller.log``)."""
        argv = [self.python, "-m", "fovmpc", "node", "controller", "--lcm", self.url,
                "--config", str(self.config_path)]
        self.controller = spawn(argv + (extra or []), log_path=self.out / "controller.log", env=_child_env(),
                                name="controller")
        return self.controller

    def start_sim(self, extra: list[str] | None = None) -> Child:
        """Start the simulator node (its output appends to ``DIR/sim.log``)."""
        argv = [self.python, "-m", "fovmpc", "node", "sim", "--lcm", self.url, "--scenario", str(self.scenario_path)]
        self.sim = spawn(argv + (extra or []), log_path=self.out / "sim.log", env=_child_env(), name="sim")
        return self.sim

    def stop_controller(self) -> int | None:
        """Stop the controller node (SIGINT first); its exit status."""
        child, self.controller = self.controller, None
        return None if child is None else child.stop()

    def stop_sim(self) -> int | None:
        """Stop the simulator node (SIGINT first); its exit status."""
        child, self.sim = self.sim, None
        return None if child is None else child.stop()

    def kill_sim(self) -> None:
        """SIGKILL the simulator's process group (a crash)."""
        child, self.sim = self.sim, None
        if child is not None:
            child.kill()

    # ------------------------------------------------------------------ waiting
    def _check_children(self) -> None:
        for child, log in ((self.controller, "controller.log"), (self.sim, "sim.log")):
            if child is not None and child.poll() is not None:
                raise HilError(f"the {child.name} node exited with status {child.poll()}: {_last_line(self.out / log)}")
        if self.service is not None and self.service.child is not None and self.service.child.poll() is not None:
            raise HilError(f"the TCP service exited with status {self.service.child.poll()}")

    def pump_for(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Record for ``seconds`` s (or until ``until()``), watching the children.

        Returns
        -------
        bool
            Whether ``until()`` became true (False: the time ran out).

        Raises
        ------
        HilError
            A node or the service died.
        """
        if self.bus is None:
            raise HilError("the session is not started (use it as a context manager or call start())")
        end = time.monotonic() + seconds
        next_check = 0.0
        while True:
            if until is not None and until():
                return True
            now = time.monotonic()
            if now >= end:
                return False
            if now >= next_check:
                self._check_children()
                next_check = now + 0.1
            self.bus.pump(min(0.02, end - now))

    def wait_for(self, until: Callable[[], bool], timeout_s: float, what: str) -> None:
        """:meth:`pump_for` that raises :class:`HilError` naming ``what`` on timeout."""
        if not self.pump_for(timeout_s, until):
            raise HilError(f"timed out after {timeout_s:g} s waiting for {what}")


def run_hil(duration_s: float | None, out_dir: str | os.PathLike[str], port: int | None = None,
            scenario: str | os.PathLike[str] | None = None, config: str | os.PathLike[str] | None = None,
            ready_timeout_s: float = 180.0) -> dict[str, Any]:
    """One HIL run (see the module docstring); returns the summary (also written to ``DIR/summary.json``).

    Parameters
    ----------
    duration_s : float, optional
        s of control, counted from the first command; default: the scenario's ``duration``.
    out_dir : path
    port : int, optional
    scenario, config : path, optional
    ready_timeout_s : float
        s to wait for the controller to announce itself (a cold numba cache compiles first).
    """
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"--duration must be positive, got {duration_s!r}")
    out = Path(out_dir)
    started = time.monotonic()
    session = HilSession(out, port=port, scenario=scenario, config=config)
    duration = session.scenario.duration if duration_s is None else float(duration_s)
    with session as s:
        s.start_controller()
        s.wait_for(lambda: s.config_seen > 0, ready_timeout_s, "the controller node")
        s.start_sim()
        s.wait_for(lambda: s.first_command_at is not None, 60.0, "the first command")
        first = s.first_command_at if s.first_command_at is not None else time.monotonic()
        s.pump_for(duration - (time.monotonic() - first))
        ctl_status = s.stop_controller()
        sim_status = s.stop_sim()
        port_used = s.service.port if s.service is not None else None
    summary = summarize(read_log(s.log_path), s.scenario)
    summary["realtime"].update(
        {
            "log": str(s.log_path.resolve()),
            "scenario_file": str(s.scenario_source),
            "duration_s": duration,
            "wall_time_s": time.monotonic() - started,
            "port": port_used,
            "controller_exit_status": ctl_status,
            "sim_exit_status": sim_status,
        }
    )
    (out / SUMMARY_NAME).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary
