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


def rotate_state(x: np.ndarray, theta: float) -> np.ndarray:
    """The error state ``x`` (9,) with its position, velocity and integral vectors turned by ``R_z(θ)``."""
    c, s = np.cos(theta), np.sin(theta)
    out = x.copy()
    for k in range(3):  # x[k], x[3 + k], x[6 + k] are the x, y, z components of one quantity
        out[k] = c * x[k] - s * x[3 + k]
        out[3 + k] = s * x[k] + c * x[3 + k]
    return out


def moving_case(
    cfg: MPCConfig,
    rng: np.random.Generator,
    near_edge: float | None = None,
    rate_max: float = 2.0,
    acc_max: float = 3.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A time-varying problem of docs/design.md §6: ``(x0, w (N, 9), heading (N,))``.

    The camera turns at a rate up to ``rate_max`` rad/s (with a turn acceleration), the reference
    accelerates by up to ``acc_max`` m/s² (a ramp between two random accelerations), entering as
    ``ω_i = −B_d a_ref,i``; ``x0`` is :func:`random_state` in the camera frame at the first heading.
    """
    from fovmpc.model import discrete_model

    n = cfg.horizon
    t = cfg.dt * np.arange(1, n + 1)
    th0 = rng.uniform(-np.pi, np.pi)
    rate = rng.uniform(-rate_max, rate_max)
    heading = th0 + rate * t + 0.5 * rng.uniform(-1.0, 1.0) * t**2
    heading = th0 + np.clip(heading - th0, -rate_max * t, rate_max * t)

    def acc() -> np.ndarray:
        d = rng.normal(size=3)
        d[2] *= 0.3
        return rng.uniform(0.0, acc_max) * d / np.linalg.norm(d)

    a0, a1 = acc(), acc()
    s = np.linspace(0.0, 1.0, n)[:, None]
    a_ref = (1.0 - s) * a0 + s * a1  # |a_ref,i| ≤ acc_max (a chord of the ball)
    B = discrete_model(cfg.dt).B
    w = -a_ref @ B.T
    x0 = rotate_state(random_state(cfg, rng, near_edge=near_edge), th0)
    return x0, np.ascontiguousarray(w), heading
