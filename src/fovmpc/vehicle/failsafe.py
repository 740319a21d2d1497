"""The vehicle side's own failsafe when its offboard commands stop (a flight stack's offboard-loss action).

A bridge that applied the last command forever would fly a stale tilt into the ground or out of the field
of view. Like PX4's offboard-loss failsafe (``COM_OF_LOSS_T``, then a hold or land), the bridge goes through

- ``FRESH`` (0): commands arrive; the newest one is applied;
- ``BRAKE`` (1): no command for ``timeout_s`` (0.1 s): brake to a hover on the vehicle's own velocity
  estimate, ``a = −k·v`` (limited);
- ``DESCEND`` (2): no command for ``descend_after_s`` (2 s): keep braking horizontally and sink at
  ``descent_rate`` m/s.

The braking command is mapped to attitude and thrust with the same mapping the controller uses
(:func:`~fovmpc.vehicle.attitude.acceleration_to_attitude`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from ..checks import positive as _positive
from .attitude import AttitudeLimits, acceleration_to_attitude
from .base import AttitudeCommand

__all__ = ["Failsafe", "FailsafeConfig", "FailsafeState"]


class FailsafeState(IntEnum):
    """What the bridge is doing (``sim_truth_t.failsafe``)."""

    FRESH = 0
    BRAKE = 1
    DESCEND = 2


@dataclass(frozen=True)
class FailsafeConfig:
    """Settings of :class:`Failsafe`.

    Parameters
    ----------
    timeout_s : float
        s without a command before braking.
    descend_after_s : float
        s without a command before descending (> ``timeout_s``).
    gain : float
        1/s, braking gain ``k`` of ``a = −k·v``.
    max_accel : float
        m/s², largest braking acceleration per axis.
    descent_rate : float
        m/s, sink rate of the descent.
    """

    timeout_s: float = 0.1
    descend_after_s: float = 2.0
    gain: float = 1.5
    max_accel: float = 3.0
    descent_rate: float = 0.5

    def __post_init__(self) -> None:
        for name in ("timeout_s", "descend_after_s", "gain", "max_accel", "descent_rate"):
            object.__setattr__(self, name, _positive(f"FailsafeConfig.{name}", getattr(self, name)))
        if self.descend_after_s <= self.timeout_s:
            raise ValueError(
                f"FailsafeConfig.descend_after_s must exceed timeout_s ({self.timeout_s!r} s), got {self.descend_after_s!r}"
            )


class Failsafe:
    """The bridge's command timeout and its braking / descent command.

    Parameters
    ----------
    config : FailsafeConfig, optional
    limits : AttitudeLimits, optional
        Tilt and thrust limits of the mapping (default: those of the paper's input box).
    """

    def __init__(self, config: FailsafeConfig | None = None, limits: AttitudeLimits | None = None) -> None:
        self.config = config if config is not None else FailsafeConfig()
        self.limits = limits if limits is not None else AttitudeLimits.from_input_bounds((-5.0, -5.0, -5.0), (5.0, 5.0, 7.0))

    def state(self, since_command_s: float) -> FailsafeState:
        """The state after ``since_command_s`` s without a command (``inf``: never had one)."""
        if since_command_s <= self.config.timeout_s or math.isnan(since_command_s):
            return FailsafeState.FRESH
        if since_command_s <= self.config.descend_after_s:
            return FailsafeState.BRAKE
        return FailsafeState.DESCEND

    def command(self, state: FailsafeState, velocity: ArrayLike, yaw: float) -> AttitudeCommand:
        """The braking (or descending) command for the vehicle's velocity (3,) m/s and yaw (rad)."""
        c = self.config
        v = np.asarray(velocity, dtype=float).reshape(3)
        target = np.zeros(3)
        if state == FailsafeState.DESCEND:
            target[2] = -c.descent_rate
        a = np.clip(-c.gain * (v - target), -c.max_accel, c.max_accel)
        return acceleration_to_attitude(a, yaw, yaw, self.limits)
