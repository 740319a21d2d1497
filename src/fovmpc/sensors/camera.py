"""The ground robot's camera as a position sensor (docs/design.md §6): it measures the quadrotor in the camera
frame, ``c = R_z(θ)ᵀ (p − p_c)``, with noise that grows with range, a latency, random dropouts, and no
measurement at all while the quadrotor is outside the field of view (that is what "visible" means).

Samples fall on the grid ``t = k / rate_hz``. The image of sample ``k`` is taken at ``t_k`` and its fix is
delivered ``latency`` s later (:meth:`CameraSensor.measure` returns the newest fix whose delivery time has
come, stamped with its capture time ``t_k``, so a filter can fuse it against its own history or treat it as
late). Per axis the noise is ``σ = std + std_per_m · |c|``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import finite_scalar, nonneg, positive, seed
from ..config import FieldOfView
from ..vehicle.base import VehicleState
from ..vehicle.ground_robot import RobotState, rotation_z
from .base import PositionFix

__all__ = ["CameraSensor", "camera_frame"]

F = NDArray[np.float64]


def camera_frame(position: Any, camera_position: Any, heading: float) -> F:
    """``c = R_z(θ)ᵀ (p − p_c)``: a world-frame point (…, 3) m seen from the camera at ``camera_position`` (3,)
    m with heading ``heading`` rad."""
    p = np.asarray(position, dtype=float) - np.asarray(camera_position, dtype=float)
    return p @ rotation_z(heading)  # row vectors: (Rᵀ p)ᵀ = pᵀ R



@dataclass(frozen=True, eq=False)
class CameraSensor:
    """Camera-frame fixes of the quadrotor.

    Parameters
    ----------
    fov : FieldOfView
        The camera's field of view: no fix unless the quadrotor is strictly inside it.
    std : float
        m, noise std per axis at zero range.
    std_per_m : float
        Noise std growth, m per m of range.
    rate_hz : float
        Hz, frame rate.
    latency : float
        s, from capture to delivery (``≥ 0``).
    dropout_probability : float
        Probability that a frame yields no fix, in ``[0, 1)``.
    seed : int
        Seed of ``numpy.random.default_rng``.
    """

    fov: FieldOfView = field(default_factory=FieldOfView)
    std: float = 0.01
    std_per_m: float = 0.005
    rate_hz: float = 30.0
    latency: float = 0.03
    dropout_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.fov, FieldOfView):
            raise ValueError(f"CameraSensor.fov must be a FieldOfView, got {self.fov!r}")
        s(self, "std", nonneg("camera.std", self.std))
        s(self, "std_per_m", nonneg("camera.std_per_m", self.std_per_m))
        s(self, "rate_hz", positive("camera.rate_hz", self.rate_hz))
        s(self, "latency", nonneg("camera.latency", self.latency))
        p = nonneg("camera.dropout_probability", self.dropout_probability)
        if p >= 1.0:
            raise ValueError(f"camera.dropout_probability must be < 1, got {self.dropout_probability!r}")
        s(self, "dropout_probability", p)
        s(self, "seed", seed("camera.seed", self.seed))
        s(self, "_state", {})
        self.reset()

    def reset(self) -> None:
        """Restart the random stream, the frame clock and the delivery queue."""
        st = self._state  # type: ignore[attr-defined]
        st["rng"] = np.random.default_rng(int(self.seed))
        st["next"] = 0
        st["queue"] = deque()

    def sigma(self, c: Any) -> float:
        """m, the noise std per axis at camera-frame position ``c`` (3,)."""
        return self.std + self.std_per_m * float(np.linalg.norm(c))

    def measure(self, vehicle: VehicleState, robot: RobotState, camera_position: Any) -> PositionFix | None:
        """Capture the frames due at ``vehicle.time`` and deliver the newest fix whose latency has passed.

        Parameters
        ----------
        vehicle : VehicleState
            The quadrotor's true state (``time``, ``position`` in W).
        robot : RobotState
            The robot at the same instant (its ``heading``).
        camera_position : array_like, shape (3,)
            m, the camera's origin in W.

        Returns
        -------
        PositionFix or None
            ``position`` is ``c`` (3,) m in the camera frame, ``time`` the capture time, ``covariance``
            ``σ² I`` (3, 3) m².
        """
        t = float(vehicle.time)
        st = self._state  # type: ignore[attr-defined]
        k = int(math.floor(t * self.rate_hz + 1e-9 * self.rate_hz))
        if k >= st["next"]:
            st["next"] = k + 1
            rng = st["rng"]
            noise = rng.standard_normal(3)
            lost = rng.random() < self.dropout_probability  # both drawn every frame: streams stay aligned
            c = camera_frame(vehicle.position, camera_position, robot.heading)
            if not lost and self.fov.contains(c):
                sig = self.sigma(c)
                t_k = k / self.rate_hz
                st["queue"].append(PositionFix(time=t_k, position=c + sig * noise, covariance=np.eye(3) * sig * sig,
                                               frame="camera"))
        q = st["queue"]
        out = None
        while q and q[0].time + self.latency <= t + 1e-9:
            out = q.popleft()
        return out
