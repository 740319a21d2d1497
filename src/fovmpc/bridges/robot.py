"""What ``fovmpc fly`` takes from an LCM bus: the moving robot's state (the camera's pose) and position fixes.

:class:`RobotFrame` subscribes to ``robot_state_t`` (``--robot-lcm URL``, channel ``FOVMPC_ROBOT``) and turns
each accepted reading into the :class:`~fovmpc.bridges.frames.LocalFrame` of the camera at that instant. The
robot's world frame is the autopilot's local frame with ENU axes (x east, y north, z up, the same origin: the
usual case of a ground robot and a vehicle localised in one map), so with the reading's ``(x, y)``,
``heading`` ``θ`` and ``camera_offset`` ``d`` (robot frame: forward, left, up)::

    p_cam,enu = (x, y, 0) + R_z(θ) d,     origin_ned = T p_cam,enu,     heading = θ

(``T`` the ENU ↔ NED swap of :mod:`fovmpc.bridges.frames`; fovmpc's x axis is the robot's forward direction,
as :meth:`fovmpc.sensors.base.RobotReading` and the camera frame of ``docs/design.md`` §6 have it).

:class:`PositionSource` subscribes to ``position_fix_t`` (``FOVMPC_POSITION``: the robot's camera node or a
motion-capture bridge publishing the message the hil uses) for a vehicle that reports no position of its own
(the Crazyflie). A fix in the camera frame (``camera_frame``) is already in fovmpc's frame; a world fix is in
the same ENU-of-local frame as the robot and goes through the current :class:`LocalFrame`.

Everything arriving goes through the hil's :class:`~fovmpc.realtime.messages.Inbox` (decoded, checked for
non-finite and out-of-range values and future stamps, refused and counted by reason); the age that the
failsafe ladder judges is that of the newest *accepted* message, by its receive time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..realtime import messages as msgs
from ..realtime.transport import Bus, check_url
from .frames import ENU_NED, LocalFrame

__all__ = ["PositionSource", "RobotFrame", "frame_of_robot"]


def frame_of_robot(x: float, y: float, heading: float, camera_offset: Any) -> LocalFrame:
    """The camera's :class:`LocalFrame` of one robot state (module docstring): m, m, rad, (3,) m."""
    c, s = math.cos(heading), math.sin(heading)
    d = np.asarray(camera_offset, dtype=float).reshape(3)
    p_enu = np.array([x + c * d[0] - s * d[1], y + s * d[0] + c * d[1], d[2]])
    return LocalFrame(tuple(float(v) for v in ENU_NED @ p_enu), float(heading))  # type: ignore[arg-type]


class _Subscriber:
    """One LCM channel taken through an :class:`~fovmpc.realtime.messages.Inbox`; the newest accepted message."""

    def __init__(self, url: str, channel: str, clock: Callable[[], float] | None = None,
                 bus: Bus | None = None) -> None:
        self.url = check_url(url)
        self.channel = channel
        self.clock = clock if clock is not None else time.monotonic
        self.bus = bus if bus is not None else Bus(self.url)
        self.inbox = msgs.Inbox()
        self.latest: Any = None
        self.received: float | None = None
        self.accepted = 0
        self.seq = 0
        self._pending: list[Any] = []
        self.bus.subscribe(channel, self._on)

    def _on(self, channel: str, data: bytes) -> None:
        msg = self.inbox.receive(channel, data)
        if msg is None:
            return
        if self.latest is not None and msg.utime <= self.latest.utime:  # old or repeated: not news
            self.inbox.rejections.add(channel, "time")
            return
        self.latest = msg
        self.received = self.clock()
        self.accepted += 1
        self.seq += 1
        self._pending.append(msg)

    def poll(self) -> int:
        """Dispatch what has arrived (bounded); returns the messages accepted."""
        before = self.accepted
        self.bus.drain(200)
        return self.accepted - before

    def take(self) -> list[Any]:
        """The messages accepted since the last call, in arrival order."""
        out, self._pending = self._pending, []
        return out

    def age(self, now: float) -> float:
        """s since the newest accepted message was received (inf: none yet)."""
        return math.inf if self.received is None else now - self.received

    @property
    def rejected(self) -> dict[str, int]:
        """Refusals by reason."""
        return dict(self.inbox.rejections.by_channel.get(self.channel, {}))

    def close(self) -> None:
        self.bus.close()


class RobotFrame(_Subscriber):
    """The camera's pose from the robot's ``robot_state_t`` on LCM (``FOVMPC_ROBOT``).

    Parameters
    ----------
    url : str
        An explicit LCM URL (``tcpq://127.0.0.1:PORT``, ``memq://``; :func:`~fovmpc.realtime.transport.check_url`).
    clock : callable, optional
        Monotonic seconds (receive times).
    """

    def __init__(self, url: str, clock: Callable[[], float] | None = None, bus: Bus | None = None) -> None:
        super().__init__(url, msgs.CHANNEL_ROBOT, clock, bus)

    @property
    def frame(self) -> LocalFrame | None:
        """The newest camera pose (None: no reading yet)."""
        m = self.latest
        return None if m is None else frame_of_robot(m.x, m.y, m.heading, m.camera_offset)


class PositionSource(_Subscriber):
    """Position fixes from LCM (``FOVMPC_POSITION``, ``position_fix_t``) for a vehicle without its own.

    Parameters
    ----------
    url : str
        An explicit LCM URL.
    clock : callable, optional
    """

    def __init__(self, url: str, clock: Callable[[], float] | None = None, bus: Bus | None = None) -> None:
        super().__init__(url, msgs.CHANNEL_POSITION, clock, bus)

    def position_ned(self, frame: LocalFrame) -> np.ndarray | None:
        """The newest fix in the local NED frame (None: none yet): a camera-frame fix through ``frame``, a world
        fix (local ENU) through the ENU ↔ NED swap."""
        m = self.latest
        if m is None:
            return None
        p = np.array(m.position, dtype=float)
        return frame.position_to_ned(p) if m.camera_frame else ENU_NED @ p
