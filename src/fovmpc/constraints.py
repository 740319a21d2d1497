"""Inequality constraints in the error state: field of view, Eq. (3), and input bounds, Eq. (4)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .config import FieldOfView
from .model import NX, NU, POS

__all__ = ["fov_constraints", "input_constraints", "barrier_value", "barrier_of", "moving_fov_rows", "recentring_gradient",
           "rotate_rows"]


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


def moving_fov_rows(
    fov: FieldOfView, c_ref: ArrayLike, headings: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-stage field-of-view rows of a camera that turns (docs/design.md §6), in the world-frame position error.

    The polytope ``a c ≤ c_b`` of Eq. (3) holds in the camera frame, ``c = R_z(θ)ᵀ (p − p_c)``; with the
    reference fixed in that frame (``p_ref = p_c + R_z(θ) c_ref``) the error ``e = p − p_ref`` must satisfy
    ``a R_z(θ_i)ᵀ e ≤ c_b − a c_ref`` at stage ``i``.

    Parameters
    ----------
    fov : FieldOfView
    c_ref : array_like, shape (3,)
        m, the reference in the camera frame.
    headings : array_like, shape (N,)
        rad, ``θ_i``.

    Returns
    -------
    G : ndarray, shape (N, 6, 3)
        ``a R_z(θ_i)ᵀ``.
    b : ndarray, shape (N, 6)
        ``c_b − a c_ref`` (the same for every stage).
    """
    th = np.asarray(headings, dtype=float)
    if th.ndim != 1 or not np.all(np.isfinite(th)):
        raise ValueError(f"headings must be a finite array of shape (N,), got shape {th.shape}")
    a, c = fov.halfspaces()
    G = rotate_rows(a, th)
    b = np.broadcast_to(c - a @ np.asarray(c_ref, dtype=float), (th.shape[0], a.shape[0])).copy()
    return G, b


def rotate_rows(
    a: NDArray[np.float64], headings: NDArray[np.float64], out: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Rows ``a`` (m, 3) rotated per stage: ``a R_z(θ_i)ᵀ`` (N, m, 3) for headings ``θ_i`` (N,) in rad.

    The core of :func:`moving_fov_rows` (``BarrierMPC`` fills its buffer with the compiled twin,
    :func:`fovmpc.solver.kernels.set_heading`). Written into ``out`` when given.
    """
    cos, sin = np.cos(headings), np.sin(headings)
    G = np.empty((headings.shape[0], a.shape[0], 3)) if out is None else out
    # a R_z(θ)ᵀ: row (a_x, a_y, a_z) → (a_x cos θ − a_y sin θ, a_x sin θ + a_y cos θ, a_z)
    G[:, :, 0] = a[None, :, 0] * cos[:, None] - a[None, :, 1] * sin[:, None]
    G[:, :, 1] = a[None, :, 0] * sin[:, None] + a[None, :, 1] * cos[:, None]
    G[:, :, 2] = a[None, :, 2]
    return G

def recentring_gradient(
    f_x: NDArray[np.float64],
    b_x: NDArray[np.float64],
    f_u: NDArray[np.float64],
    b_u: NDArray[np.float64],
    mu_x: float,
    mu_u: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradients of ``φ_x`` and ``φ_u`` at the reference (``x = 0``, ``u = 0``): ``μ_x F_xᵀ(1/b_x)`` (9,)
    and ``μ_u F_uᵀ(1/b_u)`` (3,).

    The recentred barrier of Wills & Heath (2004) is ``φ(x) − φ(0) − ∇φ(0)ᵀx``: still convex, zero with
    zero gradient at the reference, the same barrier near a face; it adds the constant ``−∇φ(0)`` to the
    objective's gradient. Raises ``ValueError`` when the reference is not strictly inside (some
    ``b ≤ 0``).
    """
    if np.any(b_x <= 0.0) or np.any(b_u <= 0.0):
        raise ValueError(
            f"recentring needs the reference strictly inside: b_x={np.asarray(b_x).tolist()!r}, "
            f"b_u={np.asarray(b_u).tolist()!r}"
        )
    return mu_x * (f_x.T @ (1.0 / b_x)), mu_u * (f_u.T @ (1.0 / b_u))


def barrier_of(config: "MPCConfig", x: ArrayLike, u: ArrayLike) -> float | NDArray[np.float64]:
    """:func:`barrier_value` of ``x`` (9,) or (K, 9) and ``u`` (3,) or (K, 3), m/s², with the field of view,
    input box and weights of ``config``: a float or an array (K,), NaN outside the barrier's domain."""
    f_x, b_x = fov_constraints(config.fov, config.reference)
    f_u, b_u = input_constraints(config.u_min, config.u_max)
    return barrier_value(x, u, f_x, b_x, f_u, b_u, config.mu_x, config.mu_u)
