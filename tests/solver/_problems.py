"""Seeded problem generators shared by the solver tests."""

from __future__ import annotations

import numpy as np

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.model import POS


def random_state(cfg: MPCConfig, rng: np.random.Generator, near_edge: float | None = None) -> np.ndarray:
    """An error state strictly inside the FOV; ``near_edge`` puts it that fraction from an x/y face."""
    x = np.zeros(9)
    z = rng.uniform(cfg.fov.z_min + 0.3, cfg.fov.z_max - 0.3)
    if near_edge is None:
        px = rng.uniform(-0.8, 0.8) * z * cfg.fov.tan_half_x
        py = rng.uniform(-0.8, 0.8) * z * cfg.fov.tan_half_y
    else:
        sign = rng.choice([-1.0, 1.0])
        px = sign * (1 - near_edge) * z * cfg.fov.tan_half_x
        py = rng.uniform(-0.5, 0.5) * z * cfg.fov.tan_half_y
    x[POS] = np.array([px, py, z]) - cfg.reference
    x[[1, 4, 7]] = rng.uniform(-0.6, 0.6, 3)
    x[[2, 5, 8]] = rng.uniform(-0.5, 0.5, 3)
    if near_edge is not None:
        x[1] = -np.sign(px) * abs(x[1])  # moving inward keeps a strictly feasible point for sure
    return x


def workspace_args(mpc: BarrierMPC):
    """The problem-data arguments of the kernels for ``mpc``."""
    return mpc._dyn, mpc._Q2, mpc._R2, mpc._G, mpc._bx, mpc._ubox, mpc._lin
