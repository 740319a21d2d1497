"""The ideal plant: an instant inner loop and an exact double integrator (the MPC's own model).

Over a step of length ``dt`` the vehicle realises exactly the net acceleration of Eq. (1),
``a = C_gb(φ_des, θ_des, ψ)[0, 0, a_b,des]ᵀ − g e_z`` (:func:`~fovmpc.vehicle.attitude.attitude_to_acceleration`,
with the yaw ``ψ`` at the start of the step), plus the disturbance ``w`` of an acceleration model evaluated at
the step's midpoint, and integrates ::

    p ← p + v dt + ½ (a + w) dt²,    v ← v + (a + w) dt,    ψ ← ψ + ψ̇_des dt.

Unsaturated commands from :func:`~fovmpc.vehicle.attitude.acceleration_to_attitude` therefore give back the
MPC's ``u`` to round-off, and with ``w`` held per control step the plant is the model of Sec. II,
``x_{k+1} = A_d x_k + B_d (u_k + w_k)``. An external force (a push, :meth:`LinearPlant.set_external`) is added
to ``a + w`` in the same way.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..checks import finite_scalar, positive, returned, vector
from .attitude import attitude_to_acceleration_unchecked, rotation_zyx_unchecked, wrap_angle
from .base import GRAVITY, AttitudeCommand, F, VehicleState

if TYPE_CHECKING:
    from .disturbances import AccelerationModel

__all__ = ["LinearPlant", "command_array"]


def command_array(command: AttitudeCommand) -> tuple[float, float, float, float]:
    """``(roll, pitch, yaw_rate, thrust_acc)`` of ``command`` as floats, validated finite.

    Raises
    ------
    ValueError
        Naming the non-finite field (a failed solve upstream must not be flown silently).
    """
    out = []
    for name in ("roll", "pitch", "yaw_rate", "thrust_acc"):
        out.append(finite_scalar(f"AttitudeCommand.{name}", getattr(command, name)))
    return out[0], out[1], out[2], out[3]


class LinearPlant:
    """Ideal inner loop + exact double integrator, implementing :class:`~fovmpc.vehicle.base.Plant`.

    Parameters
    ----------
    disturbance : AccelerationModel, optional
        ``acceleration(t) -> (3,)`` m/s², added to the commanded acceleration; evaluated once per step at
        ``t + dt/2`` (robust to the round-off of ``k·dt`` when its switching times lie on the step grid).
        None: no disturbance.
    g : float
        Gravitational acceleration in m/s².

    Notes
    -----
    The attitude follows the command instantly: after a step, roll and pitch are the commanded ones and the
    yaw has advanced by ``yaw_rate·dt``. The reported body rate is that of a pure yaw rotation at the held
    roll and pitch, ``ψ̇ [−sin θ, sin φ cos θ, cos φ cos θ]`` (rad/s). ``state().acceleration`` is the net
    acceleration applied over the last step (commanded + disturbance + external force per unit mass, see
    :meth:`set_external`; zero after :meth:`reset`).
    """

    def __init__(self, disturbance: AccelerationModel | None = None, g: float = GRAVITY) -> None:
        if disturbance is not None and not callable(getattr(disturbance, "acceleration", None)):
            raise ValueError(f"LinearPlant.disturbance must have an acceleration(t) method, got {disturbance!r}")
        self._disturbance = disturbance
        self._g = positive("LinearPlant.g", g)
        self.reset(np.zeros(3), np.zeros(3), 0.0)

    @property
    def disturbance(self) -> AccelerationModel | None:
        """The acceleration disturbance model (None: none)."""
        return self._disturbance

    @property
    def last_disturbance(self) -> F:
        """The disturbance acceleration applied over the last step, shape (3,), m/s²."""
        return self._w.copy()

    def reset(self, position: F, velocity: F, yaw: float = 0.0) -> None:
        """Place the vehicle level at time 0.

        Parameters
        ----------
        position : array_like, shape (3,)
            m, camera frame.
        velocity : array_like, shape (3,)
            m/s.
        yaw : float
            rad.
        """
        self._p = np.array(vector("LinearPlant.reset: position", position, 3))
        self._v = np.array(vector("LinearPlant.reset: velocity", velocity, 3))
        self._yaw = wrap_angle(finite_scalar("LinearPlant.reset: yaw", yaw))
        self._roll = 0.0
        self._pitch = 0.0
        self._yaw_rate = 0.0
        self._a = np.zeros(3)
        self._w = np.zeros(3)
        self._ext = np.zeros(3)
        self._t = 0.0

    def step(self, command: AttitudeCommand, dt: float) -> None:
        """Hold ``command`` for ``dt`` s and integrate exactly.

        Parameters
        ----------
        command : AttitudeCommand
            Roll, pitch (rad), yaw rate (rad/s), thrust acceleration (m/s²); must be finite.
        dt : float
            s, positive.
        """
        roll, pitch, yaw_rate, thrust = command_array(command)
        dt = positive("LinearPlant.step: dt", dt)
        a = attitude_to_acceleration_unchecked(roll, pitch, self._yaw, thrust, self._g)  # all checked finite
        if self._disturbance is not None:
            w_raw = self._disturbance.acceleration(self._t + 0.5 * dt)
            w = returned("LinearPlant.disturbance.acceleration", w_raw, 3)
        else:
            w = np.zeros(3)
        acc = a + w + self._ext
        self._p = self._p + self._v * dt + 0.5 * dt * dt * acc
        self._v = self._v + dt * acc
        self._roll, self._pitch, self._yaw_rate = roll, pitch, yaw_rate
        self._yaw = wrap_angle(self._yaw + yaw_rate * dt)
        self._a = acc
        self._w = w
        self._t += dt

    def push(self, delta_v: F) -> None:
        """Add ``delta_v`` (3,) m/s to the velocity, instantly."""
        self._v = self._v + vector("LinearPlant.push: delta_v", delta_v, 3)

    def place(self, position: F, velocity: F) -> None:
        """Set position (3,) m and velocity (3,) m/s now (a hand push); time and attitude are kept."""
        self._p = np.array(vector("LinearPlant.place: position", position, 3))
        self._v = np.array(vector("LinearPlant.place: velocity", velocity, 3))

    def set_external(self, acceleration: F) -> None:
        """An external force per unit mass (3,) m/s², added to the realised acceleration of every step until
        changed (so ``state().acceleration`` and an accelerometer include it; :meth:`reset` clears it)."""
        self._ext = np.array(vector("LinearPlant.set_external: acceleration", acceleration, 3))

    def state(self) -> VehicleState:
        """The true state now (copies)."""
        sf, cf = math.sin(self._roll), math.cos(self._roll)
        st, ct = math.sin(self._pitch), math.cos(self._pitch)
        rate = self._yaw_rate * np.array([-st, sf * ct, cf * ct])
        return VehicleState(
            time=self._t,
            position=self._p.copy(),
            velocity=self._v.copy(),
            acceleration=self._a.copy(),
            rotation=rotation_zyx_unchecked(self._roll, self._pitch, self._yaw),
            angular_rate=rate,
        )
