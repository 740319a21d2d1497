"""The Sec. IV plant: the augmented model (2) itself, with uniform state noise and a uniform disturbance.

Each step the controller is given ``y_k = x_k + n_k`` (:meth:`ModelPlant.sense`, ``n_k ~ U[−noise, noise]⁹``)
and the plant moves as ``x_{k+1} = A_d x_k + B_d u_k + B_d w_k`` (:meth:`ModelPlant.step`,
``w_k ~ U[−d, d]³`` m/s², docs/design.md §1). Both draws come from one ``numpy.random.default_rng(seed)``, noise
first, so a run depends on the seed only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..checks import nonneg, vector
from ..config import MPCConfig
from ..model import NX, POS, VEL, discrete_model

F = NDArray[np.float64]

__all__ = ["ModelPlant", "ModelState", "random_initial_state"]


@dataclass(frozen=True)
class ModelState:
    """Position (3,) m and velocity (3,) m/s of the model plant (what pushes and logs read)."""

    position: F
    velocity: F


def random_initial_state(config: MPCConfig, rng: np.random.Generator) -> F:
    """Monte Carlo initial state (docs/design.md §1): x, y ~ U[−3, 3] m, z ~ U[17, 19] m, velocities
    ~ U[−1, 1] m/s, integrals zero; redrawn until strictly inside the field of view.

    Returns
    -------
    ndarray, shape (9,)
        The error state ``[e_x v_x I_x e_y v_y I_y e_z v_z I_z]``.
    """
    for _ in range(10_000):
        p = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(17, 19)])
        v = rng.uniform(-1, 1, 3)
        if config.fov.contains(p):
            x = np.zeros(NX)
            x[POS] = p - config.reference
            x[POS + 1] = v
            return x
    raise RuntimeError("could not draw an initial state inside the field of view")  # pragma: no cover


class ModelPlant:
    """The augmented model (2) as the plant, in error coordinates.

    Parameters
    ----------
    config : MPCConfig
        Its model step ``dt`` and reference.
    seed : int
        Seeds the noise and disturbance draws.
    noise : float
        Half-width of the uniform noise on each fed-back state component (Sec. IV: 0.5).
    disturbance : float
        Half-width (m/s²) of the uniform acceleration disturbance, redrawn every step (Sec. IV: 1.0).
    x0 : ndarray, shape (9,), optional
        Initial error state (default zeros: at the reference).
    """

    def __init__(self, config: MPCConfig, seed: int, noise: float = 0.5, disturbance: float = 1.0,
                 x0: F | None = None) -> None:
        self.noise = nonneg("ModelPlant.noise", noise)
        self.disturbance = nonneg("ModelPlant.disturbance", disturbance)
        model = discrete_model(config.dt)
        self.A, self.B = model.A, model.B
        self.reference = np.asarray(config.reference, dtype=float)
        self._rng = np.random.default_rng(seed)
        x = np.zeros(NX) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (NX,) or not np.isfinite(x).all():
            raise ValueError(f"ModelPlant.x0 must be 9 finite numbers, got {x0!r}")
        self.x = x
        self.last_disturbance = np.zeros(3)
        self._ext = np.zeros(3)

    def state(self) -> ModelState:
        """Position (m) and velocity (m/s) now."""
        return ModelState(self.x[POS] + self.reference, self.x[VEL])

    def push(self, delta_v: F) -> None:
        """Add ``delta_v`` (3,) m/s to the velocity."""
        self.x[VEL] += delta_v

    def place(self, position: F, velocity: F) -> None:
        """Set position (3,) m and velocity (3,) m/s; the integral is kept."""
        self.x[POS] = position - self.reference
        self.x[VEL] = velocity

    def set_external(self, acceleration: F) -> None:
        """An external force per unit mass (3,) m/s² (a push), added to the disturbance of every step until
        changed: ``x_{k+1} = A_d x_k + B_d (u_k + w_k + a_ext)``."""
        self._ext = np.array(vector("ModelPlant.set_external: acceleration", acceleration, 3))

    def sense(self) -> F:
        """The fed-back state ``x + n`` (9,)."""
        return self.x + self._rng.uniform(-self.noise, self.noise, NX)

    def step(self, u: F) -> None:
        """Apply ``u`` (3,) m/s² for one model step with a fresh disturbance draw; ``last_disturbance`` keeps the
        whole unmodelled acceleration of the step (the draw plus any external force: what Eq. (8) measures)."""
        w = self._rng.uniform(-self.disturbance, self.disturbance, 3)
        if self._ext.any():
            w = w + self._ext
        self.x = self.A @ self.x + self.B @ u + self.B @ w
        self.last_disturbance = w
