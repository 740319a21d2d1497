"""Inequality constraints in the error state: field of view, Eq. (3), and input bounds, Eq. (4)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import FieldOfView
from .model import NX, NU, POS

__all__ = ["fov_constraints", "input_constraints", "barrier_value"]


def fov_constraints(
    fov: FieldOfView, reference: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``F_x`` (6×9) and ``b_x`` (6,) with ``F_x x ≤ b_x`` ⇔ ``p = e + p_ref`` inside ``fov``.

    Parameters
    ----------
    fov : FieldOfView
    reference : array_like, shape (3,)
        Hover reference ``p_ref`` in m.
    """
    a, c = fov.halfspaces()
    f_x = np.zeros((a.shape[0], NX))
    f_x[:, POS] = a
    b_x = c - a @ np.asarray(reference, dtype=float)
    return f_x, b_x


def input_constraints(
    u_min: ArrayLike, u_max: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``F_u`` (6×3) and ``b_u`` (6,) with ``F_u u ≤ b_u`` ⇔ ``u_min ≤ u ≤ u_max``.

    Row order: ``u ≤ u_max`` (3 rows), then ``−u ≤ −u_min`` (3 rows).
    """
    f_u = np.vstack([np.eye(NU), -np.eye(NU)])
    b_u = np.concatenate([np.asarray(u_max, dtype=float), -np.asarray(u_min, dtype=float)])
    return f_u, b_u


def barrier_value(
    x: ArrayLike,
    u: ArrayLike,
    f_x: NDArray[np.float64],
    b_x: NDArray[np.float64],
    f_u: NDArray[np.float64],
    b_u: NDArray[np.float64],
    mu_x: float,
    mu_u: float,
) -> float:
    """``φ_x(x) + φ_u(u)`` of Eq. (7); ``nan`` when any slack is ≤ 0 (outside the barrier's domain).

    Parameters
    ----------
    x : array_like, shape (9,)
        Error state.
    u : array_like, shape (3,)
        Input in m/s².
    """
    sx = b_x - f_x @ np.asarray(x, dtype=float)
    su = b_u - f_u @ np.asarray(u, dtype=float)
    if np.any(sx <= 0.0) or np.any(su <= 0.0):
        return float("nan")
    return float(-mu_x * np.log(sx).sum() - mu_u * np.log(su).sum())
