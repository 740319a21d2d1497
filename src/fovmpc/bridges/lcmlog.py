"""A flight's LCM log: the channels and message types ``fovmpc hil`` records, written by ``fovmpc fly``.

A flight has no bus of its own, so :class:`FlightRecorder` writes the events directly with the hil's recorder
(:class:`~fovmpc.realtime.logs.LogRecorder`) and the hil's encoders (:mod:`fovmpc.realtime.messages`,
:func:`fovmpc.realtime.controller_node.telemetry_message`): ``fovmpc replay``, ``fovmpc animate`` and
``fovmpc export --mcap`` read a flight's log as they read a hil log (``docs/autopilots.md``).

========================= ====================================================================================
channel                   what a flight writes on it
========================= ====================================================================================
``FOVMPC_CONFIG``         the controller's settings (the scenario file's text), once a second
``FOVMPC_POSITION``       each position fix handed to the controller (fovmpc's frame, ``utime`` = its stamp)
``FOVMPC_IMU``            each IMU sample handed to the controller
``FOVMPC_ROBOT``          each accepted ``robot_state_t`` (``--robot-lcm``), as received
``FOVMPC_COMMAND``        the controller's command of each controlled tick (not the brake setpoints: those
                          are the bridge's, in ``summary.json``)
``FOVMPC_TELEMETRY``      one per ``Controller.step``, naming its inputs: ``fovmpc replay`` re-runs them
``FOVMPC_TRUTH``          one per tick: the *autopilot's own estimate* (a flight has no other truth), with
                          ``failsafe`` the ladder's state (0 fresh, 1 brake, 2 land)
========================= ====================================================================================

Every ``utime`` is on the host's monotonic clock in µs, as in the hil; the controller is handed exactly
``utime · 1e-6`` s (:func:`~fovmpc.realtime.messages.utime_to_s`) and the messages' decoded fix and IMU sample,
so a replay of the log reproduces the flight's commands to the last bit.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..controller import ControllerOutput
from ..realtime import messages as msgs
from ..realtime.controller_node import telemetry_message
from ..realtime.fovmpc_lcm import controller_config_t, robot_state_t, sim_truth_t
from ..realtime.logs import LogRecorder
from ..sensors.base import ImuReading, PositionFix

__all__ = ["FlightRecorder", "LOG_NAME"]

#: The log's file name in ``fovmpc fly --out DIR``.
LOG_NAME = "fly.lcmlog"


class FlightRecorder:
    """Write one flight's LCM log.

    Parameters
    ----------
    path : path
        Log file (overwritten).
    config_text : str
        TOML whose ``[controller]`` table is the flight's controller configuration (the scenario file).
    rate_hz : float
        The control rate, Hz (``controller_config_t.rate_hz``).
    session : int
        µs, the flight's start on the monotonic clock (the controller session of the log).

    Attributes
    ----------
    counts : dict
        Events written per channel.
    """

    def __init__(self, path: str | os.PathLike[str], config_text: str, rate_hz: float, session: int) -> None:
        self._rec = LogRecorder(path)
        self.path = self._rec.path
        self.config_text = str(config_text)
        self.rate_hz = float(rate_hz)
        self.session = int(session)
        self._next_config = 0

    @property
    def counts(self) -> dict[str, int]:
        """Events written per channel."""
        return dict(self._rec.counts)

    def _write(self, channel: str, msg: Any) -> None:
        self._rec(channel, msg.encode())

    def config(self, utime: int) -> None:
        """``FOVMPC_CONFIG`` at ``utime`` µs if a second has passed since the last one."""
        if utime < self._next_config:
            return
        m = controller_config_t()
        m.utime, m.session, m.rate_hz, m.toml = int(utime), self.session, self.rate_hz, self.config_text
        self._write(msgs.CHANNEL_CONFIG, m)
        self._next_config = int(utime) + 1_000_000

    def fix(self, fix: PositionFix) -> tuple[int, PositionFix]:
        """Record ``fix``; its ``utime`` and the fix as the log gives it back (what the controller must get)."""
        m = msgs.fix_to_lcm(fix)
        self._write(msgs.CHANNEL_POSITION, m)
        return int(m.utime), msgs.fix_from_lcm(m)

    def imu(self, imu: ImuReading) -> tuple[int, ImuReading]:
        """Record ``imu``; its ``utime`` and the sample as the log gives it back."""
        m = msgs.imu_to_lcm(imu)
        self._write(msgs.CHANNEL_IMU, m)
        return int(m.utime), msgs.imu_from_lcm(m)

    def robot(self, msg: robot_state_t) -> None:
        """Record an accepted robot state as received."""
        self._write(msgs.CHANNEL_ROBOT, msg)

    def step(self, out: ControllerOutput, *, tick: int, tick_utime: int, fix_utime: int, imu_utime: int,
             fix_receive_utime: int, reset: tuple[np.ndarray, np.ndarray] | None, step_time_us: int,
             release_delay_us: int, barrier: float, deadline_misses: int, counts: tuple[int, ...],
             last_fix_utime: int, command: bool = True) -> None:
        """Record one ``Controller.step``: its telemetry and (``command``: it was flown) its command."""
        if command:
            status = msgs.NO_SOLVE if out.control is None else int(out.control.solve.status)
            info = msgs.CommandInfo(utime=msgs.monotonic_utime(), fix_utime=int(last_fix_utime), tick=int(tick),
                                    session=self.session, status=status, safe_mode=bool(out.safe_mode))
            self._write(msgs.CHANNEL_COMMAND, msgs.command_to_lcm(out.command, info))
        self._write(msgs.CHANNEL_TELEMETRY, telemetry_message(
            out, utime=msgs.monotonic_utime(), session=self.session, tick=int(tick), tick_utime=int(tick_utime),
            fix_utime=int(fix_utime), imu_utime=int(imu_utime), fix_receive_utime=int(fix_receive_utime),
            reset=reset, step_time_us=int(step_time_us), release_delay_us=int(release_delay_us),
            barrier=float(barrier), deadline_misses=int(deadline_misses), counts=tuple(int(c) for c in counts)))

    def truth(self, *, utime: int, tick: int, position: ArrayLike, velocity: ArrayLike, attitude: ArrayLike,
              inside: bool, command_utime: int, failsafe: int, deadline_misses: int) -> None:
        """``FOVMPC_TRUTH``: the autopilot's estimate at a tick (fovmpc's frame)."""
        m = sim_truth_t()
        m.utime, m.step = int(utime), int(tick)
        m.sim_time = msgs.utime_to_s(utime)
        m.position = [float(v) for v in np.asarray(position, dtype=float).reshape(3)]
        m.velocity = [float(v) for v in np.asarray(velocity, dtype=float).reshape(3)]
        m.attitude = [float(v) for v in np.asarray(attitude, dtype=float).reshape(3)]
        m.command_utime = int(command_utime)
        m.inside_fov = bool(inside)
        m.deadline_misses = int(deadline_misses)
        m.failsafe = int(failsafe)
        self._write(msgs.CHANNEL_TRUTH, m)

    def close(self) -> None:
        """Flush and close the log (idempotent)."""
        self._rec.close()

