"""What the vehicle takes and what it is: the inner loop's command and the plant's true state.

Every plant (the linear model, RotorPy) implements :class:`Plant`, so a scenario switches plant with one
field. The controller never reads a plant's :class:`VehicleState`: only sensor models do
(:mod:`fovmpc.sensors`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["GRAVITY", "AttitudeCommand", "Plant", "VehicleState"]

F = NDArray[np.float64]

GRAVITY: float = 9.81
"""Default gravitational acceleration in m/s²."""


@dataclass(frozen=True)
class AttitudeCommand:
    """The inner (attitude) loop's set-points, Eq. (1).

    Attributes
    ----------
    roll, pitch : float
        Desired roll ``φ_des`` and pitch ``θ_des`` in rad (Z-Y-X Euler angles).
    yaw_rate : float
        Desired yaw rate ``ψ̇_des`` in rad/s.
    thrust_acc : float
        Desired body-z acceleration ``a_b,des`` in m/s² (collective thrust / mass).
    saturated : bool
        Whether a tilt or thrust limit changed the command.
    """

    roll: float
    pitch: float
    yaw_rate: float
    thrust_acc: float
    saturated: bool = False


@dataclass(frozen=True)
class VehicleState:
    """A plant's true state (for sensor models, logs and scoring; never fed to the controller).

    Attributes
    ----------
    time : float
        s.
    position : ndarray, shape (3,)
        m, camera frame (z up).
    velocity : ndarray, shape (3,)
        m/s.
    acceleration : ndarray, shape (3,)
        Net inertial acceleration ``p̈`` in m/s² over the last step (gravity not included).
    rotation : ndarray, shape (3, 3)
        ``C_gb``, body → inertial.
    angular_rate : ndarray, shape (3,)
        Body rates in rad/s.
    """

    time: float
    position: F
    velocity: F
    acceleration: F
    rotation: F
    angular_rate: F

    @property
    def specific_force_body(self) -> F:
        """What an ideal accelerometer reads: ``C_gbᵀ (p̈ + g e_z)`` in m/s²."""
        return self.rotation.T @ (self.acceleration + np.array([0.0, 0.0, GRAVITY]))

    @property
    def yaw(self) -> float:
        """Yaw ``ψ`` in rad from ``C_gb`` (Z-Y-X)."""
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))


@runtime_checkable
class Plant(Protocol):
    """A vehicle the control loop flies."""

    def reset(self, position: F, velocity: F, yaw: float = 0.0) -> None:
        """Place the vehicle (m, m/s, rad), level, at time 0."""

    def step(self, command: AttitudeCommand, dt: float) -> None:
        """Hold ``command`` for ``dt`` s and advance."""

    def push(self, delta_v: F) -> None:
        """An instantaneous push: add ``delta_v`` (3,) m/s to the velocity."""

    def place(self, position: F, velocity: F) -> None:
        """A hand push that moves the vehicle: set position (3,) m and velocity (3,) m/s now, keeping
        time, attitude and everything else."""

    def set_external(self, acceleration: F) -> None:
        """An external force per unit mass (3,) m/s² (a hand, an impact) acting through the dynamics from now
        until changed: it enters ``state().acceleration``, so an accelerometer measures it."""

    def state(self) -> VehicleState:
        """The true state now."""
