"""The augmented double integrator of Eq. (2).

State per axis ``[e, v, I]`` (position error in m, its rate in m/s, error integral in m·s), stacked
x, y, z: ``x = [e_x v_x I_x  e_y v_y I_y  e_z v_z I_z]``. Input ``u = [u_x u_y u_z]``: net inertial
acceleration in m/s², gravity already compensated.

Per axis, with step ``dT``::

    A = [[1,  dT,      0],        B = [dT²/2,
         [0,  1,       0],             dT,
         [dT, dT²/2,   1]]             dT³/6]

and ``A_d = blkdiag(A, A, A)``, ``B_d = blkdiag(B, B, B)``; ``x_{k+1} = A_d x_k + B_d u_k + ω_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .checks import positive

__all__ = ["INT", "NU", "NX", "POS", "VEL", "DiscreteModel", "axis_matrices", "discrete_model", "error_state"]

NX: int = 9
"""Length of the MPC state."""
NU: int = 3
"""Length of the MPC input."""

POS = np.array([0, 3, 6])
"""Indices of the position errors ``e_x, e_y, e_z`` in the state."""
VEL = np.array([1, 4, 7])
"""Indices of the velocities ``v_x, v_y, v_z`` in the state."""
INT = np.array([2, 5, 8])
"""Indices of the error integrals ``I_x, I_y, I_z`` in the state."""


def axis_matrices(dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-axis blocks ``A`` (3×3) and ``B`` (3,) of Eq. (2) for step ``dt`` in s."""
    dt = positive("dt", dt)
    a = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [dt, dt * dt / 2.0, 1.0]])
    b = np.array([dt * dt / 2.0, dt, dt**3 / 6.0])
    return a, b


@dataclass(frozen=True)
class DiscreteModel:
    """The discrete augmented double integrator ``x⁺ = A x + B u + ω``.

    Attributes
    ----------
    dt : float
        Step in s.
    A : ndarray, shape (9, 9)
        ``A_d`` of Eq. (2).
    B : ndarray, shape (9, 3)
        ``B_d`` of Eq. (2).
    """

    dt: float
    A: NDArray[np.float64]
    B: NDArray[np.float64]

    def step(
        self, x: NDArray[np.float64], u: NDArray[np.float64], w: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """One step ``A x + B u + w``; shapes (9,), (3,), (9,) → (9,)."""
        nxt = self.A @ x + self.B @ u
        return nxt if w is None else nxt + w


def discrete_model(dt: float) -> DiscreteModel:
    """Build ``A_d`` (9×9) and ``B_d`` (9×3) of Eq. (2) for step ``dt`` in s."""
    a, b = axis_matrices(dt)
    big_a = np.zeros((NX, NX))
    big_b = np.zeros((NX, NU))
    for k in range(3):
        big_a[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = a
        big_b[3 * k : 3 * k + 3, k] = b
    big_a.setflags(write=False)
    big_b.setflags(write=False)
    return DiscreteModel(dt=float(dt), A=big_a, B=big_b)


def error_state(
    position: NDArray[np.float64],
    velocity: NDArray[np.float64],
    integral: NDArray[np.float64],
    reference: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Stack position (m), velocity (m/s) and error integral (m·s), each (3,), into the 9-state."""
    x = np.empty(NX)
    x[POS] = np.asarray(position, dtype=float) - np.asarray(reference, dtype=float)
    x[VEL] = velocity
    x[INT] = integral
    return x
