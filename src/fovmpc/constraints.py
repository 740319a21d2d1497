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
) -> float | NDArray[np.float64]:
    """``φ_x(x) + φ_u(u)`` of Eq. (7); ``nan`` when any slack is ≤ 0 (outside the barrier's domain).

    Parameters
    ----------
    x : array_like, shape (9,) or (K, 9)
        Error state(s).
    u : array_like, shape (3,) or (K, 3)
        Input(s) in m/s².

    Returns
    -------
    float or ndarray (K,)
    """
    xa = np.asarray(x, dtype=float)
    ua = np.asarray(u, dtype=float)
    sx = b_x - xa @ f_x.T
    su = b_u - ua @ f_u.T
    inside = np.all(sx > 0.0, axis=-1) & np.all(su > 0.0, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        val = -mu_x * np.log(sx).sum(axis=-1) - mu_u * np.log(su).sum(axis=-1)
    out = np.where(inside, val, np.nan)
    return float(out) if out.ndim == 0 else out
