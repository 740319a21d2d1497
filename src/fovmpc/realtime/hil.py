"""``fovmpc hil``: the controller and the RotorPy simulator as separate processes over LCM.

One run:

1. The loopback broker (:mod:`fovmpc.realtime.broker`, LCM's ``tcpq`` protocol) starts on 127.0.0.1 (a
   free port, or ``--port``; ``--listen HOST`` binds another address on purpose; ``--broker java`` uses
   LCM's own service, which listens on every interface); every process connects with
   ``tcpq://127.0.0.1:PORT``. Signing is on (``--no-signing`` turns it off): a fresh key per run (or
   ``--key-file``) goes to the nodes in their environment, and they refuse unsigned, mis-signed and
   replayed fixes, IMU samples and commands (:mod:`fovmpc.realtime.signing`).
2. This process records every channel to ``DIR/hil.lcmlog`` (:class:`~fovmpc.realtime.logs.LogRecorder`).
3. The controller node starts (``python -m fovmpc node controller``) and announces itself on
   ``FOVMPC_CONFIG`` once warmed up; with a ``[camera]`` table the camera node starts next (``python -m
   fovmpc node camera``, :mod:`fovmpc.realtime.camera_node`: it renders the frames, detects the tag and
   publishes the fixes) and announces itself on ``FOVMPC_CAMERA``; then the simulator node starts (``python
   -m fovmpc node sim``, with ``--camera-node`` when the camera node runs).
4. ``--duration`` seconds after the first command, the controller, the simulator and the camera are stopped
   (SIGINT, escalating to SIGTERM and SIGKILL of their process groups), then the TCP service.
5. ``DIR/summary.json`` is written from the log (:func:`~fovmpc.realtime.logs.summarize`): the keys of
   ``fovmpc run``'s summary for the same scenario, plus the real-time numbers under ``realtime`` (with what every node refused per channel) and, for
   each injected fault (``--fault SPEC``, :mod:`fovmpc.realtime.faults`), what was refused and the
   field-of-view margin while it lasted; with the camera node, its counts and frame times under
   ``realtime.camera`` (:func:`camera_summary`); written atomically.

The simulator flies the scenario file's world (``--scenario``, default ``scenarios/hil.toml``; its hand
pushes, impulses, wind, gusts and sensor models as in ``fovmpc run``), copied to ``DIR/scenario.toml``.

Every child runs in its own process group and dies with this process (``PR_SET_PDEATHSIG``); everything is
stopped in ``finally`` blocks, on errors and on SIGINT/SIGTERM too.
"""

from __future__ import annotations

import dataclasses
import os
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from ..checks import seed as check_seed
from ..runs.log import RunLog
from ..runs.scenario import SCENARIO_DIR, load_scenario
from ..io import atomic_write_json, atomic_write_text, check_output_dir, mark_incomplete
from ..threads import single_thread_env
from . import messages as msgs
from .broker import BrokerService
from .faults import BusFault, FaultPlan, fault_label, parse_faults
from .lockstep import CLOCKS, sim_utime
from .fovmpc_lcm import attitude_command_t, controller_telemetry_t, position_fix_t
from .logs import LogRecorder, fault_windows, read_log, run_log, summarize
from .procs import Child, spawn
from .settings import controller_config_from_text, read_text
from .signing import KEY_ENV, Verifier, new_key
from .transport import LOOPBACK, Bus, JavaMissing, LcmError, TcpService, find_java

__all__ = ["DEFAULT_SCENARIO", "HilError", "HilSession", "run_hil"]

LOG_NAME = "hil.lcmlog"
SUMMARY_NAME = "summary.json"
RECORD_NAME = "run.npz"
"""The run's record (:class:`~fovmpc.runs.log.RunLog`), as ``fovmpc run`` writes it."""
#: The simulator's scenario when none is given.
DEFAULT_SCENARIO = SCENARIO_DIR / "hil.toml"
MAX_DURATION_S = 86400.0
"""s, the longest ``--duration`` (one day)."""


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


def last_line(path: Path) -> str:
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
    signing : bool
        Sign the bus (default): a key (``key``, else a fresh one) is handed to the nodes.
    key : bytes, optional
        The bus key (default: a fresh random one per session).
    faults : FaultPlan, optional
        Faults to inject (:mod:`fovmpc.realtime.faults`).
    broker : str
        ``"python"`` (the loopback broker) or ``"java"`` (LCM's service; listens on every interface).
    listen : str
        Address the Python broker binds (default 127.0.0.1).
    clock : {"realtime", "lockstep"}
        How the nodes keep time (:mod:`fovmpc.realtime.lockstep`); the bus faults follow the simulated time
        of the truth messages in lockstep.
    """

    def __init__(self, out_dir: str | os.PathLike[str], port: int | None = None,
                 scenario: str | os.PathLike[str] | None = None, config: str | os.PathLike[str] | None = None,
                 python: str = sys.executable, signing: bool = True, key: bytes | None = None,
                 faults: FaultPlan | None = None, broker: str = "python", listen: str = LOOPBACK,
                 clock: str = "realtime") -> None:
        if broker not in ("python", "java"):
            raise ValueError(f"broker must be 'python' or 'java', got {broker!r}")
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        self.clock = clock
        self.sim_extra: list[str] = []  # arguments of every start of the simulator node (e.g. a seed)
        self.sim_now: float | None = None  # s, simulated time of the newest truth message
        self.sim_done: tuple[float, float] | None = None  # lockstep: (first, last) truth arrival, monotonic s
        self.on_message: Callable[[str, bytes], None] | None = None  # e.g. a live view (fovmpc hil --foxglove)
        self.out = Path(out_dir)
        self.port = port
        self.python = python
        self.broker = broker
        self.listen = listen
        self.key = (key if key is not None else new_key()) if signing else None
        self.faults = faults if faults is not None else FaultPlan()
        self.inbox = msgs.Inbox(Verifier(self.key))
        self.sim_epoch: float | None = None  # monotonic s at simulated time 0 (from the first truth message)
        self.fault_log: list[tuple[str, int, int]] = []  # (label, start utime, end utime) as injected
        self._injected: dict[str, int] = {}
        self._captured_cmds: list[bytes] = []
        self._captured_tele: bytes | None = None
        self._captured_fix: bytes | None = None
        self._rng = random.Random(0x5EED)
        source = Path(scenario) if scenario is not None else DEFAULT_SCENARIO
        read_text(source)  # a missing file is named before anything starts
        self.scenario = load_scenario(source)  # fail early, FILE:LINE: field
        self.scenario_source = source
        self.scenario_path = self.out / "scenario.toml"
        if config is None:
            config = source
        self.config_path = Path(config)
        controller_config_from_text(read_text(self.config_path), str(self.config_path))  # fail early
        self.service: TcpService | BrokerService | None = None
        self.bus: Bus | None = None
        self.recorder: LogRecorder | None = None
        self.controller: Child | None = None
        self.sim: Child | None = None
        self.camera: Child | None = None
        self.camera_seen = 0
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
        check_output_dir(self.out)
        atomic_write_text(self.scenario_path, read_text(self.scenario_source))
        if self.broker == "java":
            if find_java() is None:
                raise JavaMissing("java not found: LCM's TCP service needs a Java runtime (e.g. run .ci/java.sh)")
            self.service = TcpService(self.port, log_path=self.out / "tcpservice.log").start()
        else:
            self.service = BrokerService(self.port, log_path=self.out / "broker.log", host=self.listen,
                                         python=self.python, env=_child_env()).start()
        self.bus = Bus(self.service.url)
        self.recorder = LogRecorder(self.log_path)
        self.bus.subscribe(".*", self._on_message)
        return self

    def _on_message(self, channel: str, data: bytes) -> None:
        if self.recorder is None:
            return
        self.recorder(channel, data)  # everything that arrived, decodable or not
        if self.on_message is not None:
            self.on_message(channel, data)
        msg = self.inbox.receive(channel, data)
        if msg is None:
            return
        if channel == msgs.CHANNEL_COMMAND:
            self.last_command = msg
            if self.first_command_at is None:
                self.first_command_at = time.monotonic()
            if len(self._captured_cmds) < 200:
                self._captured_cmds.append(data)
        elif channel == msgs.CHANNEL_TELEMETRY:
            self.last_telemetry = msg
            self._captured_tele = data
        elif channel == msgs.CHANNEL_TICK:
            self._spoof_on_tick(int(msg.tick))
        elif channel == msgs.CHANNEL_CONFIG:
            self.config_seen += 1
        elif channel == msgs.CHANNEL_CAMERA:
            self.camera_seen += 1
        elif channel == msgs.CHANNEL_POSITION:
            self.fixes_seen += 1
            self._captured_fix = data
        elif channel == msgs.CHANNEL_TRUTH:
            self.sim_now = float(msg.sim_time)
            now = time.monotonic()
            self.sim_done = (now if self.sim_done is None else self.sim_done[0], now)
            if self.sim_epoch is None:
                self.sim_epoch = now - float(msg.sim_time)

    def close(self) -> None:
        """Stop everything (controller, simulator, camera, service), drain and close the log. Idempotent."""
        try:
            self.stop_controller()
        finally:
            try:
                try:
                    self.stop_sim()
                finally:
                    self.stop_camera()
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

    def node_env(self) -> dict[str, str]:
        """The environment of a process on this session's bus (the key included, when signed)."""
        return self._node_env()

    def _node_env(self) -> dict[str, str]:
        env = _child_env()
        env.pop(KEY_ENV, None)
        if self.key is not None:
            env[KEY_ENV] = self.key.hex()
        return env

    def start_controller(self, extra: list[str] | None = None) -> Child:
        """Start the controller node (its output appends to ``DIR/controller.log``)."""
        argv = [self.python, "-m", "fovmpc", "node", "controller", "--lcm", self.url,
                "--config", str(self.config_path), "--clock", self.clock]
        self.controller = spawn(argv + (extra or []), log_path=self.out / "controller.log", env=self._node_env(),
                                name="controller")
        return self.controller

    def start_sim(self, extra: list[str] | None = None) -> Child:
        """Start the simulator node (its output appends to ``DIR/sim.log``), with the plan's sensor faults."""
        argv = [self.python, "-m", "fovmpc", "node", "sim", "--lcm", self.url, "--scenario", str(self.scenario_path),
                "--clock", self.clock]
        if self.faults.sensor:
            argv += ["--fault", self.faults.sensor_spec]
        self.sim = spawn(argv + self.sim_extra + (extra or []), log_path=self.out / "sim.log", env=self._node_env(),
                         name="sim")
        return self.sim

    def start_camera(self, extra: list[str] | None = None) -> Child:
        """Start the camera node (its output appends to ``DIR/camera.log``) on the scenario's ``[camera]``."""
        argv = [self.python, "-m", "fovmpc", "node", "camera", "--lcm", self.url, "--scenario", str(self.scenario_path),
                "--clock", self.clock]
        seed = self.sim_extra[self.sim_extra.index("--seed"):][:2] if "--seed" in self.sim_extra else []
        self.camera = spawn(argv + seed + (extra or []), log_path=self.out / "camera.log",
                            env=self._node_env(), name="camera")
        return self.camera

    def stop_camera(self) -> int | None:
        """Stop the camera node (SIGINT first); its exit status."""
        child, self.camera = self.camera, None
        return None if child is None else child.stop()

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
        for child, log in ((self.controller, "controller.log"), (self.sim, "sim.log"), (self.camera, "camera.log")):
            if child is self.sim and self.clock == "lockstep" and child is not None and child.poll() == 0:
                continue  # a lockstep simulator ends by itself after the scenario's steps
            if child is not None and child.poll() is not None:
                raise HilError(f"the {child.name} node exited with status {child.poll()}: {last_line(self.out / log)}")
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
            wait = 0.02
            sim_now = self.sim_time()
            if self.faults.bus and sim_now is not None:
                wait = self._inject(sim_now)
            self.bus.pump(min(wait, end - now))

    # ------------------------------------------------------------------ fault injection
    def sim_time(self) -> float | None:
        """s of simulated time now (None before the first truth message; lockstep: the newest truth's)."""
        if self.clock == "lockstep":
            return self.sim_now
        return None if self.sim_epoch is None else time.monotonic() - self.sim_epoch

    def _utime_at(self, sim_s: float) -> int:
        """µs of the host's monotonic clock at simulated time ``sim_s`` (lockstep: the lockstep stamp)."""
        if self.clock == "lockstep":
            return sim_utime(sim_s)
        if self.sim_epoch is None:
            raise HilError("the simulator's clock is not known yet (no truth message received)")
        now_sim = time.monotonic() - self.sim_epoch
        return msgs.monotonic_utime() - int(round((now_sim - sim_s) * 1e6))

    def log_sensor_faults(self) -> None:
        """Add the sensor faults' windows to :attr:`fault_log` (once the simulated clock is known)."""
        if self.sim_epoch is None:
            return
        for f in self.faults.sensor:
            label = _label(f)
            if all(entry[0] != label for entry in self.fault_log):
                start = self._utime_at(f.start)
                self.fault_log.append((label, start, start + int(round(f.duration * 1e6))))

    def _inject(self, now_sim: float) -> float:
        """Run the bus faults due at ``now_sim`` s; the s to wait before the next call."""
        if self.bus is None:
            raise HilError("session not started")
        wait = 0.02
        for i, f in enumerate(self.faults.bus):
            key = f"{i}"
            label = _label(f)
            if f.kind == "kill-sim":
                state = self._injected.get(key, 0)
                if state == 0 and now_sim >= f.start and self.sim is not None:
                    self.kill_sim()
                    self._injected[key] = 1
                    start = self._utime_at(f.start)
                    self.fault_log.append((label, start, start + int(round(f.duration * 1e6))))
                elif state == 1 and f.duration > 0 and now_sim >= f.end:
                    self.start_sim()
                    self._injected[key] = 2
                continue
            # active during [start, end); a fault whose window the loop stepped over still fires once
            if now_sim < f.start or (now_sim >= f.end and key in self._injected):
                continue
            if key not in self._injected:
                self._injected[key] = 0
                start = self._utime_at(f.start)
                self.fault_log.append((label, start, start + int(round(f.duration * 1e6))))
            if f.kind == "spoof-cmd":
                self._spoof_command(f, self._injected[key])
                self._injected[key] += 1
                wait = min(wait, 0.01)
            elif f.kind == "spoof-tele":
                if self.clock != "lockstep" and self.last_telemetry is not None:  # lockstep: on each tick seen
                    self._spoof_telemetry(f, self._injected[key], int(self.last_telemetry.tick) + 1)
                    self._injected[key] += 1
                    wait = min(wait, 0.01)
            elif f.kind == "flood-fix":
                self._injected[key] += self._flood_fixes(0.005)
                wait = 0.0
            elif f.kind == "garbage":
                self._garbage()
                self._injected[key] += 1
                wait = min(wait, 0.01)
        return wait

    def _spoof_command(self, f: BusFault, n: int) -> None:
        """An unsigned, a forged or a replayed command (in turn), rolling by ``f.value`` rad."""
        if self.bus is None:
            raise HilError("session not started")
        m = attitude_command_t()
        m.utime = msgs.monotonic_utime()
        m.roll = 0.5 if f.value is None else float(f.value)
        m.thrust = 9.81
        m.tick = n
        m.signature = bytes(6)
        kind = n % 3
        if kind == 1:  # forged: a sender, a sequence and a random signature
            m.sender, m.sequence, m.sign_time = 4242, 10**15 + n, m.utime & ((1 << 48) - 1)
            m.signature = bytes(self._rng.getrandbits(8) for _ in range(6))
        if kind == 2 and self._captured_cmds:  # replayed: a genuine command captured earlier
            self.bus.publish(msgs.CHANNEL_COMMAND, self._captured_cmds[n % len(self._captured_cmds)])
            return
        self.bus.publish(msgs.CHANNEL_COMMAND, m.encode())

    def _spoof_on_tick(self, tick: int) -> None:
        """Lockstep: a spoofed telemetry for ``tick`` the moment its tick message is seen (``spoof-tele``)."""
        if self.clock != "lockstep" or self.sim_now is None:
            return
        for i, f in enumerate(self.faults.bus):
            key = f"{i}"
            if f.kind == "spoof-tele" and key in self._injected and self.sim_now < f.end:
                self._spoof_telemetry(f, self._injected[key], tick)
                self._injected[key] += 1

    def _spoof_telemetry(self, f: BusFault, n: int, tick: int) -> None:
        """An unsigned, a forged or a replayed telemetry (in turn) for ``tick`` of the controller's session, with
        an estimate 5 m off and a full input: what a record that took it would show."""
        if self.bus is None:
            raise HilError("session not started")
        kind = n % 3
        if kind == 2 and self._captured_tele is not None:  # replayed: a genuine one captured earlier
            self.bus.publish(msgs.CHANNEL_TELEMETRY, self._captured_tele)
            return
        m = controller_telemetry_t()
        genuine = self.last_telemetry
        m.utime = msgs.monotonic_utime() if genuine is None else int(genuine.utime) + 10_000
        m.session = 0 if self.last_command is None else int(self.last_command.session)
        m.tick = int(tick)
        m.tick_utime = m.utime
        m.position_estimate = [5.0, 5.0, 5.0]
        m.u = [9.0, 9.0, 9.0]
        m.signature = bytes(6)
        if kind == 1:  # forged: a sender, a sequence and a random signature
            m.sender, m.sequence, m.sign_time = 4243, 10**15 + n, msgs.monotonic_utime() & ((1 << 48) - 1)
            m.signature = bytes(self._rng.getrandbits(8) for _ in range(6))
        self.bus.publish(msgs.CHANNEL_TELEMETRY, m.encode())

    def _flood_fixes(self, seconds: float) -> int:
        """Publish fixes (replays of the newest genuine one, and garbage) for ``seconds`` s; how many."""
        if self.bus is None:
            raise HilError("session not started")
        end = time.perf_counter() + seconds
        n = 0
        data = self._captured_fix
        if data is None:
            m = position_fix_t()
            m.utime = msgs.monotonic_utime()
            m.position = [0.0, 0.0, 17.0]
            m.signature = bytes(6)
            data = m.encode()
        while time.perf_counter() < end:
            self.bus.publish(msgs.CHANNEL_POSITION, data if n % 2 == 0 else data[: len(data) // 2])
            n += 1
        return n

    def _garbage(self) -> None:
        """Random, empty, truncated and wrong-type payloads on every channel."""
        if self.bus is None:
            raise HilError("session not started")
        rnd = self._rng
        for ch in (msgs.CHANNEL_POSITION, msgs.CHANNEL_IMU, msgs.CHANNEL_COMMAND):
            self.bus.publish(ch, bytes(rnd.getrandbits(8) for _ in range(rnd.randrange(0, 200))))
            self.bus.publish(ch, b"")
            if self._captured_fix is not None:
                self.bus.publish(ch, self._captured_fix[: rnd.randrange(1, len(self._captured_fix))])
        if self._captured_fix is not None:
            self.bus.publish(msgs.CHANNEL_COMMAND, self._captured_fix)  # a fix on the command channel

    def injected(self) -> dict[str, Any]:
        """What the bus faults sent (messages per fault, in order)."""
        return {_label(f): self._injected.get(str(i), 0) for i, f in enumerate(self.faults.bus)}

    def wait_for(self, until: Callable[[], bool], timeout_s: float, what: str) -> None:
        """:meth:`pump_for` that raises :class:`HilError` naming ``what`` on timeout."""
        if not self.pump_for(timeout_s, until):
            raise HilError(f"timed out after {timeout_s:g} s waiting for {what}")


def camera_summary(log: Path, key: bytes | None, exit_status: int | None) -> dict[str, Any]:
    """The camera node's part of the summary, from its last frame message in the log (verified with ``key``):
    ``frames``, ``fixes``, ``bad_frames``, ``bad_inputs``, ``process_ms_p50``/``p99`` (render or read plus
    detection, per frame), ``jpeg_frames``, ``exit_status``."""
    lcm = _lcm()
    inbox = msgs.Inbox(Verifier(key, max_skew_us=None), future_tolerance_us=1 << 62)
    last = None
    proc: list[float] = []
    jpeg = 0
    ev_log = lcm.EventLog(str(log), "r")
    try:
        for ev in ev_log:
            if ev.channel != msgs.CHANNEL_CAMERA:
                continue
            m = inbox.receive(msgs.CHANNEL_CAMERA, ev.data)
            if m is None or m.frame < 0:
                continue
            last = m
            proc.append(m.process_us * 1e-3)
            jpeg += int(m.jpeg_size > 0)
    finally:
        ev_log.close()
    out: dict[str, Any] = {"frames": 0, "fixes": 0, "bad_frames": 0, "bad_inputs": 0}
    if last is not None:
        out = {"frames": int(last.frames), "fixes": int(last.fixes), "bad_frames": int(last.bad_frames),
               "bad_inputs": int(last.bad_inputs)}
    import numpy as np

    out["process_ms_p50"] = round(float(np.percentile(proc, 50)), 2) if proc else None
    out["process_ms_p99"] = round(float(np.percentile(proc, 99)), 2) if proc else None
    out["jpeg_frames"] = jpeg
    out["refused"] = inbox.rejections.as_dict()
    out["exit_status"] = exit_status
    return out


def _lcm() -> Any:
    from ..lazy import optional_import

    return optional_import("lcm", "lcm", "LCM logs")


def _label(f: Any) -> str:
    return fault_label(f)


def run_hil(duration_s: float | None, out_dir: str | os.PathLike[str], port: int | None = None,
            scenario: str | os.PathLike[str] | None = None, config: str | os.PathLike[str] | None = None,
            ready_timeout_s: float = 180.0, signing: bool = True, key: bytes | None = None,
            faults: FaultPlan | None = None, broker: str = "python", listen: str = LOOPBACK,
            clock: str = "realtime", seed: int | None = None, lockstep_timeout_s: float = 10.0,
            on_message: Callable[[str, bytes], None] | None = None, camera_node: bool | None = None,
            camera_jpeg: bool = False) -> dict[str, Any]:
    """One HIL run (see the module docstring); returns the summary (also written to ``DIR/summary.json``, with
    the run's record in ``DIR/run.npz``, as ``fovmpc run`` writes them).

    Parameters
    ----------
    duration_s : float, optional
        s of control, counted from the first command (lockstep: s of simulated time); default: the scenario's
        ``duration``.
    out_dir : path
    port : int, optional
    scenario, config : path, optional
    ready_timeout_s : float
        s to wait for the controller to announce itself (a cold numba cache compiles first).
    signing, key, faults, broker, listen
        See :class:`HilSession`.
    clock : {"realtime", "lockstep"}
        Lockstep (:mod:`fovmpc.realtime.lockstep`): the simulator runs ``fovmpc run``'s loop with the controller
        over the bus; ``run.npz`` is its record (bit for bit ``fovmpc run``'s but for the solve times), and the
        summary's ``realtime.real_time_factor`` says how much faster than real time it went.
    seed : int, optional
        Overrides the scenario's seed.
    lockstep_timeout_s : float
        s a lockstep tick waits for the controller's answer before the run ends (the controller died).
    on_message : callable, optional
        ``on_message(channel, data)`` for every message on the bus (e.g. a live view).
    camera_node : bool, optional
        Run the camera node (:mod:`fovmpc.realtime.camera_node`) for the scenario's ``[camera]``; default: when
        the scenario has one (False: the simulator renders the frames itself, as ``fovmpc run``).
    camera_jpeg : bool
        The camera node sends its frames as JPEG (``fovmpc export --mcap`` shows them).

    Raises
    ------
    HilError
        A node died, did not come up, or (lockstep) the controller stopped answering: one line with the reason.
    """
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"--duration must be positive, got {duration_s!r}")
    if faults is not None and clock == "lockstep" and any(f.kind == "kill-sim" for f in faults.bus):
        raise ValueError("--fault kill-sim needs --clock realtime: a lockstep simulator's run dies with it")
    out = Path(out_dir)
    started = time.monotonic()
    session = HilSession(out, port=port, scenario=scenario, config=config, signing=signing, key=key,
                         faults=faults, broker=broker, listen=listen, clock=clock)
    session.on_message = on_message
    sc = session.scenario
    if seed is not None:
        sc = dataclasses.replace(sc, seed=check_seed("--seed", seed))
    if duration_s is not None:
        try:
            sc = sc.with_duration(float(duration_s))
        except ValueError as exc:  # shorter than one control period, longer than the step limit: name the option
            raise ValueError(f"--duration: {exc}") from None
    duration = sc.duration
    if clock == "lockstep" and sc.steps < 1:
        raise ValueError(f"--duration: {duration:g} s is shorter than one control period ({sc.control_period:g} s)")
    record = out / RECORD_NAME
    if seed is not None:
        session.sim_extra = ["--seed", str(sc.seed)]  # every start of the simulator, restarts included
    has_camera = sc.world.camera is not None
    if camera_node and not has_camera:
        raise ValueError(f"--camera-node: scenario {sc.name!r} has no [camera] table")
    camera_node = has_camera if camera_node is None else bool(camera_node)
    if camera_jpeg and not camera_node:
        raise ValueError("--camera-jpeg needs the camera node (a scenario with a [camera] table)")
    with session as s:
        mark_incomplete(out / SUMMARY_NAME)
        s.start_controller()
        s.wait_for(lambda: s.config_seen > 0, ready_timeout_s, "the controller node")
        if camera_node:
            s.start_camera(["--jpeg"] if camera_jpeg else [])
            s.wait_for(lambda: s.camera_seen > 0, ready_timeout_s, "the camera node")
            s.sim_extra = [*s.sim_extra, "--camera-node"]
        if clock == "lockstep":
            extra = ["--record", str(record), "--timeout", f"{lockstep_timeout_s:g}", "--duration", f"{duration!r}"]
            sim = s.start_sim(extra)
            s.wait_for(lambda: sim.poll() is not None, 60.0 + 10.0 * duration + lockstep_timeout_s,
                       "the lockstep simulator to finish")
            if sim.poll() != 0:  # its one-line reason (the controller stopped answering, a bad scenario)
                raise HilError(f"the sim node exited with status {sim.poll()}: {last_line(s.out / 'sim.log')}")
        else:
            s.start_sim()
            s.wait_for(lambda: s.first_command_at is not None, 60.0, "the first command")
            first = s.first_command_at if s.first_command_at is not None else time.monotonic()
            s.pump_for(duration - (time.monotonic() - first))
        s.log_sensor_faults()
        ctl_status = s.stop_controller()
        sim_status = s.stop_sim()
        cam_status = s.stop_camera()
        port_used = s.service.port if s.service is not None else None
    rec = read_log(s.log_path, key=s.key)  # a third party's messages never enter the record
    if clock == "lockstep":
        log = RunLog.load(record)
    else:
        log = run_log(rec, sc)
        log.save(record)
    summary = summarize(rec, sc, log)
    rt = summary["realtime"]
    rt["clock"] = clock
    rt["rejected"]["hil"] = s.inbox.rejections.as_dict()
    rt["signing"] = s.key is not None
    rt["broker"] = {"kind": broker, "listen": listen if broker == "python" else "0.0.0.0"}
    if s.faults.sensor or s.faults.bus:
        summary["faults"] = {"spec": s.faults.text, "injected": s.injected(),
                             "windows": fault_windows(rec, s.fault_log, fov=sc.mpc.fov)}
    wall = s.sim_done[1] - s.sim_done[0] if s.sim_done is not None else 0.0
    sim_s = max(len(rec.truth) - 1, 0) * sc.control_period
    rt.update(
        {
            "log": str(s.log_path.resolve()),
            "record": str(record.resolve()),
            "scenario_file": str(s.scenario_source),
            "duration_s": duration,
            "wall_time_s": time.monotonic() - started,
            "real_time_factor": sim_s / wall if wall > 0 else None,
            "port": port_used,
            "controller_exit_status": ctl_status,
            "sim_exit_status": sim_status,
        }
    )
    if camera_node:
        rt["camera"] = camera_summary(s.log_path, s.key, cam_status)
    atomic_write_json(out / SUMMARY_NAME, summary)  # also clears the incomplete-run marker
    return summary
