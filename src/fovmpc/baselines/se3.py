"""RotorPy's SE3 geometric controller (Lee, Leok & McClamroch 2010) as a position law, clipped to the
MPC's input box.

RotorPy's :class:`rotorpy.controllers.quadrotor_control.SE3Control` computes the desired force
``F_des = m (−k_p e − k_d ė + ẍ_ref + g e_z)`` and from it thrust and attitude. Here its own position
loop (its gains ``k_p = (6.5, 6.5, 15)``, ``k_d = (4, 4, 9)`` for the Hummingbird) gives the commanded
acceleration ``cmd_acc = F_des / m``; gravity is removed (the input convention of this package), the
result is clipped to ``[u_min, u_max]`` (the box the MPC respects) and the controller's attitude mapping
turns it into thrust and attitude exactly as it does the MPC's input, so both fly through the same
inner loop. It knows nothing of the field of view.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..lazy import optional_import

__all__ = ["ClippedSE3"]

F = NDArray[np.float64]


class ClippedSE3:
    """RotorPy's SE3 position loop at a hover reference, its acceleration clipped to a box.

    Parameters
    ----------
    reference : array_like, shape (3,)
        Hover reference in m.
    u_min, u_max : array_like, shape (3,)
        Input box in m/s² (net inertial acceleration, gravity compensated).
    yaw_des : float
        Desired yaw in rad.
    quad_params : dict, optional
        RotorPy vehicle parameters (default: RotorPy's Hummingbird).

    Raises
    ------
    fovmpc.lazy.MissingExtra
        When RotorPy is not installed (the ``rotorpy`` extra).
    """

    def __init__(
        self,
        reference: ArrayLike,
        u_min: ArrayLike,
        u_max: ArrayLike,
        yaw_des: float = 0.0,
        quad_params: dict[str, Any] | None = None,
    ) -> None:
        control = optional_import("rotorpy.controllers.quadrotor_control", "rotorpy", "the SE3 baseline")
        if quad_params is None:
            quad_params = optional_import("rotorpy.vehicles.hummingbird_params", "rotorpy",
                                          "the SE3 baseline").quad_params
        self.se3 = control.SE3Control(quad_params)
        self.reference = np.array(reference, dtype=float)
        self.u_min = np.array(u_min, dtype=float)
        self.u_max = np.array(u_max, dtype=float)
        if self.reference.shape != (3,) or self.u_min.shape != (3,) or self.u_max.shape != (3,):
            raise ValueError(
                f"reference, u_min and u_max must have shape (3,), got {self.reference.shape}, "
                f"{self.u_min.shape}, {self.u_max.shape}"
            )
        self._flat = {
            "x": self.reference.copy(),
            "x_dot": np.zeros(3),
            "x_ddot": np.zeros(3),
            "x_dddot": np.zeros(3),
            "x_ddddot": np.zeros(3),
            "yaw": float(yaw_des),
            "yaw_dot": 0.0,
        }
        self._gravity = np.array([0.0, 0.0, float(self.se3.g)])

    def acceleration(self, position: ArrayLike, velocity: ArrayLike) -> F:
        """The clipped acceleration (3,) m/s² for an estimated ``position`` (3,) m and ``velocity`` (3,) m/s."""
        state = {
            "x": np.asarray(position, dtype=float),
            "v": np.asarray(velocity, dtype=float),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),  # used by SE3Control for thrust and attitude, not cmd_acc
            "w": np.zeros(3),
        }
        out = self.se3.update(0.0, state, self._flat)
        a = np.asarray(out["cmd_acc"], dtype=float) - self._gravity
        return np.clip(a, self.u_min, self.u_max)
