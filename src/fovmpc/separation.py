"""Separating half-spaces between vehicles that share a view (issue 30, item 2): the extra rows of
:meth:`fovmpc.BarrierMPC.control` (``extra_rows``, ``extra_b``) that keep this vehicle ``d_min`` from its
neighbours, built from this vehicle's plan and the neighbours' latest shared plans. Pure geometry: no
solver, no time (docs/design.md §7).

For a neighbour whose plan comes within ``reach`` of this vehicle's plan at some stage, stage ``i`` gets
one half-space ``n_i · p ≤ n_i · m_i − β_i``: ``m_i = (p_i + q_i)/2`` the midpoint of the two plans' stage
points (``mode="plan"``; ``"voronoi"``: the first stage's points for every stage, the classic buffered
Voronoi cell), ``n_i`` the unit vector from ``p_i`` towards ``q_i`` turned by the deadlock rule below, and
the buffer ``β_i = d_min/2 + σ`` (``σ`` the uncertainty of the neighbour's estimate, m). The neighbour,
building its rows the same way from the same two plans, gets the opposite normal and the same midpoint,
so when both keep to their sides ``n_i · (y − x) ≥ d_min + σ + σ'`` and ``‖y − x‖ ≥ d_min``.

**Deadlock rule.** Two vehicles that head for each other's side along the line joining them push on
parallel planes square to their path and stop there (a symmetric deadlock, left only by rounding errors).
Every normal's horizontal part is turned by ``deadlock_angle`` counter-clockwise about z (seen from above).
Both vehicles turn theirs the same way, so their normals stay opposite and their planes coincide (the
guarantee above holds); each plane now leans, and a vehicle pressing on it is pushed along ``−n``, which
has a component to its right: both keep right and pass each other. A normal with no
horizontal part (one vehicle above the other) is left as it is. ``deadlock_angle = 0`` switches it off.

**Recovery.** When the two first-stage points are closer than the buffers allow
(``n_0 · (q_0 − p_0)/2 < β``, e.g. a pair that starts closer than ``d_min``), asking for the full buffer at
once would leave no strictly feasible plan. The buffer then grows linearly over the horizon, from
``(1 − RECOVERY_SLACK)`` of the half-gap there is at the first stage to ``β`` at the last (a one-stage
horizon keeps the first), so the current plan is strictly inside its first row and the pair separates as
fast as the horizon allows; both vehicles compute the same ramp. What remains infeasible (the plan cannot
move far enough) is the solver's phase I case: it flies the least violating plan.

The rows come out in the MPC's coordinates, on the position error ``e = p − p_ref,i``:
``n_i · e ≤ n_i · m_i − β_i − n_i · p_ref,i``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import finite_scalar, nonneg, positive, positive_int

__all__ = ["DEADLOCK_ANGLE", "RECOVERY_SLACK", "SeparatingRows", "SeparationConfig", "SharedPlan", "plan_at",
           "separating_rows"]

F = NDArray[np.float64]

#: Default turn of the normals for the deadlock rule, rad (about 11°).
DEADLOCK_ANGLE = 0.2
#: Fraction of the first stage's half-gap left as margin by the recovery ramp.
RECOVERY_SLACK = 0.05
_TINY = 1e-9  # m: two stage points closer than this have no direction; the previous stage's is used


class SeparatingRows(NamedTuple):
    """The half-spaces of :func:`separating_rows`, for ``BarrierMPC.control(…, extra_rows=rows, extra_b=b)``.

    Attributes
    ----------
    rows : ndarray, shape (N, k, 3)
        Unit normals per stage and neighbour in reach (on the position error).
    b : ndarray, shape (N, k)
        Right-hand sides, m: ``rows[i, j] · e_{i+1} ≤ b[i, j]``.
    neighbours : ndarray of int, shape (k,)
        Index (into the neighbours given) of each row's neighbour.
    recovering : ndarray of bool, shape (k,)
        Whether that pair is closer than the buffers allow now (the buffer ramps over the horizon).
    buffer : ndarray, shape (N, k)
        The buffer ``β_i`` of each row, m (``d_min/2 + σ`` unless recovering).
    """

    rows: F
    b: F
    neighbours: NDArray[np.int64]
    recovering: NDArray[np.bool_]
    buffer: F


def _points(name: str, value: ArrayLike, shape: tuple[int | None, ...]) -> F:
    """``value`` as a finite float64 array of ``shape`` (None: any length); one-line ValueError otherwise."""
    want = "(" + ", ".join("K" if d is None and j == 0 and len(shape) == 3 else "N" if d is None else str(d)
                           for j, d in enumerate(shape)) + ")"
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of shape {want} in m, got {value!r}") from None
    if a.ndim != len(shape) or any(d is not None and a.shape[j] != d for j, d in enumerate(shape)):
        raise ValueError(f"{name} must have shape {want}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite (m), got {a.tolist()!r}")
    return a


def separating_rows(
    own_plan: ArrayLike,
    neighbour_plans: ArrayLike,
    d_min: float,
    sigma: ArrayLike = 0.0,
    *,
    reach: float,
    reference: ArrayLike = (0.0, 0.0, 0.0),
    mode: Literal["plan", "voronoi"] = "plan",
    deadlock_angle: float = DEADLOCK_ANGLE,
    own_id: int = 0,
    neighbour_ids: ArrayLike | None = None,
) -> SeparatingRows:
    """One half-space per neighbour in reach and stage, keeping this vehicle ``d_min`` from each (see the
    module docstring: the plane, the deadlock rule, the recovery).

    Parameters
    ----------
    own_plan : array_like, shape (N, 3)
        This vehicle's planned positions ``p_i`` at the times of the MPC's ``x_{i+1}``, world frame, m
        (e.g. the last plan shifted to now, plus the reference).
    neighbour_plans : array_like, shape (K, N, 3)
        Each neighbour's latest shared plan at the same times, m (K may be 0).
    d_min : float
        Separation to keep, m (> 0).
    sigma : float or array_like, shape (K,)
        Uncertainty of each neighbour's estimate (its shared plan against where it will be), m (≥ 0); added
        to this vehicle's buffer.
    reach : float
        Horizon-reach radius, m (> 0): a neighbour gets rows when its plan comes within ``reach`` of this
        vehicle's plan at some stage (e.g. ``d_min`` plus twice the distance a vehicle can fly over the
        horizon), at every stage then.
    reference : array_like, shape (3,) or (N, 3)
        The MPC's reference position ``p_ref,i`` per stage, m: the rows act on ``e = p − p_ref,i``.
    mode : {"plan", "voronoi"}
        ``"plan"``: stage i's plane between the two plans' stage-i points; ``"voronoi"``: between the first
        stage's points at every stage (the buffered Voronoi cell; more conservative).
    deadlock_angle : float
        Turn of each normal's horizontal part counter-clockwise about z, rad, in [0, π/4].
    own_id : int
        This vehicle's identity, and ``neighbour_ids`` (K,) the neighbours' (default 1 … K): they break the
        tie when two plans coincide at every stage (no direction: the vehicle with the smaller id takes +x,
        the other −x), so that two vehicles still build opposite planes. Give the same ids everywhere.

    Returns
    -------
    SeparatingRows
        ``rows`` (N, k, 3), ``b`` (N, k) for ``BarrierMPC.control(…, extra_rows=rows, extra_b=b)`` (k ≤ K
        neighbours in reach; pass a controller built with ``max_extra_rows ≥ K``).

    Raises
    ------
    ValueError
        A wrong shape, a non-finite position, ``d_min`` or ``reach`` not > 0, ``sigma`` < 0, ``mode`` unknown,
        ``deadlock_angle`` outside [0, π/4] (one line naming the argument and the value).
    """
    p = _points("own_plan", own_plan, (None, 3))
    n = p.shape[0]
    if n < 1:
        raise ValueError(f"own_plan must have at least one stage, got shape {p.shape}")
    q = _points("neighbour_plans", neighbour_plans, (None, n, 3))
    k_all = q.shape[0]
    d = positive("d_min", d_min)
    r = positive("reach", reach)
    sig = np.broadcast_to(_sigma(sigma, k_all), (k_all,))
    try:
        ref = None if isinstance(reference, (str, bytes)) else np.array(reference, dtype=np.float64)
    except (TypeError, ValueError):
        ref = None
    if ref is None or ref.shape not in ((3,), (n, 3)) or not np.isfinite(ref).all():
        raise ValueError(f"reference must be finite positions of shape (3,) or ({n}, 3) in m, got {reference!r}")
    if mode not in ("plan", "voronoi"):
        raise ValueError(f"mode must be 'plan' or 'voronoi', got {mode!r}")
    if isinstance(own_id, bool) or not isinstance(own_id, (int, np.integer)):
        raise ValueError(f"own_id must be an integer, got {own_id!r}")
    ids = np.arange(1, k_all + 1) if neighbour_ids is None else np.asarray(neighbour_ids)
    if ids.shape != (k_all,) or not np.issubdtype(ids.dtype, np.integer) or (ids == own_id).any():
        raise ValueError(f"neighbour_ids must be {k_all} integers other than own_id = {own_id!r}, "
                         f"got {neighbour_ids!r}")
    ang = finite_scalar("deadlock_angle", deadlock_angle)
    if not 0.0 <= ang <= math.pi / 4:
        raise ValueError(f"deadlock_angle must be in [0, π/4] rad, got {deadlock_angle!r}")

    dist = np.linalg.norm(q - p[None], axis=2)  # (K, N)
    near = np.flatnonzero(dist.min(axis=1) <= r) if k_all else np.zeros(0, dtype=np.int64)
    k = near.size
    rows = np.zeros((n, k, 3))
    b = np.zeros((n, k))
    buf = np.zeros((n, k))
    rec = np.zeros(k, dtype=bool)
    c, s = math.cos(ang), math.sin(ang)
    for j, nb in enumerate(near):
        qs = q[nb]
        if mode == "voronoi":
            ps, qs = np.broadcast_to(p[0], p.shape), np.broadcast_to(qs[0], p.shape)
        else:
            ps = p
        normals = _normals(ps, qs, c, s, 1.0 if own_id < ids[nb] else -1.0)
        mid = 0.5 * (ps + qs)
        beta = 0.5 * d + float(sig[nb])
        gap0 = 0.5 * float(normals[0] @ (qs[0] - ps[0]))  # the half-gap along the normal at the first stage
        if gap0 < beta:  # closer than the buffers allow: ramp from what there is to the full buffer
            rec[j] = True
            start = (1.0 - RECOVERY_SLACK) * max(gap0, 0.0)
            buf[:, j] = start + (beta - start) * np.arange(n) / max(n - 1, 1)
        else:
            buf[:, j] = beta
        rows[:, j] = normals
        b[:, j] = np.einsum("ik,ik->i", normals, mid - ref) - buf[:, j]
    return SeparatingRows(rows, b, near.astype(np.int64), rec, buf)


def _sigma(sigma: ArrayLike, k: int) -> F:
    """``sigma`` as a finite, non-negative scalar or (K,) array."""
    if np.ndim(sigma) == 0:
        return np.array(nonneg("sigma", sigma, "m"))
    s = _points("sigma", sigma, (k,))
    if (s < 0.0).any():
        raise ValueError(f"sigma must be ≥ 0 m, got {s.tolist()!r}")
    return s


def _normals(p: F, q: F, c: float, s: float, tie: float) -> F:
    """Unit normals (N, 3) from ``p_i`` towards ``q_i``, their horizontal part turned counter-clockwise by the angle
    of (cos, sin) = (c, s); a stage whose two points coincide takes the previous stage's normal (the next
    one's at the first stage; ``tie``·x if all coincide)."""
    delta = q - p
    norm = np.linalg.norm(delta, axis=1)
    ok = norm > _TINY
    out = np.zeros_like(delta)
    out[ok] = delta[ok] / norm[ok, None]
    if not ok.all():
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            out[:] = (tie, 0.0, 0.0)
        else:
            for i in np.flatnonzero(~ok):
                prev = idx[idx < i]
                out[i] = out[prev[-1]] if prev.size else out[idx[0]]
    x, y = out[:, 0].copy(), out[:, 1].copy()
    out[:, 0] = c * x - s * y  # R_z(angle): counter-clockwise seen from above
    out[:, 1] = s * x + c * y
    return out


@dataclass(frozen=True)
class SeparationConfig:
    """How vehicles that share a view keep apart (the ``[separation]`` table of a team scenario;
    docs/design.md §7, docs/teams.md).

    Parameters
    ----------
    d_min : float
        Separation to keep between any two vehicles' positions, m (> 0).
    reach : float
        Horizon-reach radius, m (≥ ``d_min``): a neighbour whose plan comes within it gets rows
        (:func:`separating_rows`). The plain barrier pushes while it acts (docs/design.md §7: two vehicles
        settle beyond their references), so a reach shorter than the distance between the references leaves
        a team at rest unpushed; the rows appear when plans close within it, with a slack of
        ``(reach − d_min)/2`` each. Default 2.5 m.
    max_neighbours : int
        The MPC's room for extra rows (``BarrierMPC(max_extra_rows=…)``): at most this many neighbours in
        reach get rows, the nearest first (by the smallest distance between the plans).
    share_rate_hz : float
        How often each vehicle publishes its plan, Hz (> 0; at most the control rate: the plan of every
        step).
    latency_s : float
        s (≥ 0): a plan published at ``t`` reaches the others at ``t + latency_s``; they time-shift it to
        their own stage times (:func:`plan_at`).
    stale_s : float
        s (> 0): a neighbour whose newest plan is older than this is *stale*: taken to stay where its plan
        put it when the plan went stale (its position at ``time + stale_s``, held at every stage), its ``sigma``
        grown by ``stale_growth_m_s`` per second beyond ``stale_s``, at most ``stale_sigma_max``.
    stale_growth_m_s : float
        m/s (≥ 0), the growth of a stale neighbour's buffer.
    stale_sigma_max : float
        m (≥ 0), the largest buffer a stale neighbour gets (a bound: an ever-growing buffer would push the
        vehicle out of the view).
    sigma_m : float
        m (≥ 0), added by each publisher to its shared ``sigma``: what its own plan may move between two
        publications and during the latency (the planes of two vehicles coincide only when both use the same
        pair of plans; docs/teams.md).
    sigma_k : float
        ≥ 0: the publisher adds ``sigma_k`` standard deviations of its position estimate (the Kalman filter's
        largest axis) to ``sigma``.
    mode : {"plan", "voronoi"}
        :func:`separating_rows`'s ``mode``.
    deadlock_angle : float
        rad, :func:`separating_rows`'s ``deadlock_angle``.
    """

    d_min: float = 0.6
    reach: float = 2.5
    max_neighbours: int = 3
    share_rate_hz: float = 100.0
    latency_s: float = 0.0
    stale_s: float = 0.5
    stale_growth_m_s: float = 1.0
    stale_sigma_max: float = 0.5
    sigma_m: float = 0.05
    sigma_k: float = 2.0
    mode: str = "plan"
    deadlock_angle: float = DEADLOCK_ANGLE

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "d_min", positive("separation.d_min", self.d_min))
        s(self, "reach", positive("separation.reach", self.reach))
        if self.reach < self.d_min:
            raise ValueError(f"separation.reach must be ≥ d_min ({self.d_min!r} m), got {self.reach!r}")
        s(self, "max_neighbours", positive_int("separation.max_neighbours", self.max_neighbours))
        s(self, "share_rate_hz", positive("separation.share_rate_hz", self.share_rate_hz))
        s(self, "latency_s", nonneg("separation.latency_s", self.latency_s, "s"))
        s(self, "stale_s", positive("separation.stale_s", self.stale_s))
        s(self, "stale_growth_m_s", nonneg("separation.stale_growth_m_s", self.stale_growth_m_s, "m/s"))
        s(self, "stale_sigma_max", nonneg("separation.stale_sigma_max", self.stale_sigma_max, "m"))
        s(self, "sigma_m", nonneg("separation.sigma_m", self.sigma_m, "m"))
        s(self, "sigma_k", nonneg("separation.sigma_k", self.sigma_k))
        if self.mode not in ("plan", "voronoi"):
            raise ValueError(f"separation.mode must be 'plan' or 'voronoi', got {self.mode!r}")
        ang = finite_scalar("separation.deadlock_angle", self.deadlock_angle)
        if not 0.0 <= ang <= math.pi / 4:
            raise ValueError(f"separation.deadlock_angle must be in [0, π/4] rad, got {self.deadlock_angle!r}")
        s(self, "deadlock_angle", ang)


@dataclass(frozen=True, eq=False)
class SharedPlan:
    """A vehicle's plan as it publishes it to the others.

    Attributes
    ----------
    vehicle : int
        The publisher's id (:func:`separating_rows`'s ``own_id``/``neighbour_ids``).
    time : float
        s, when the plan was made (its first point is the position then).
    dt : float
        s, the plan's stage step (the MPC's ``dT``).
    positions : ndarray, shape (N + 1, 3)
        m, world frame: the position at ``time`` and the planned positions at ``time + (i + 1)·dt``.
    sigma : float
        m, the publisher's uncertainty (estimate plus ``sigma_m``; see :class:`SeparationConfig`).
    """

    vehicle: int
    time: float
    dt: float
    positions: F
    sigma: float

    def __post_init__(self) -> None:
        s = object.__setattr__
        if isinstance(self.vehicle, bool) or not isinstance(self.vehicle, (int, np.integer)):
            raise ValueError(f"SharedPlan.vehicle must be an integer, got {self.vehicle!r}")
        s(self, "time", finite_scalar("SharedPlan.time", self.time))
        s(self, "dt", positive("SharedPlan.dt", self.dt))
        p = _points("SharedPlan.positions", self.positions, (None, 3))
        if p.shape[0] < 1:
            raise ValueError(f"SharedPlan.positions must have at least one point, got shape {p.shape}")
        p.setflags(write=False)
        s(self, "positions", p)
        s(self, "sigma", nonneg("SharedPlan.sigma", self.sigma, "m"))


def plan_at(plan: SharedPlan, t: float, n: int, dt: float) -> F:
    """The positions of ``plan`` at ``t + (i + 1)·dt``, i = 0 … n − 1 (m, shape (n, 3)): linear between its
    points, its last point held beyond its end (the restart mechanism's convention: the plan at its own
    pace, holding the last stage), its first before its start."""
    p = plan.positions
    s = (t - plan.time + dt * np.arange(1, n + 1)) / plan.dt  # fractional index into the plan's points
    s = np.clip(s, 0.0, p.shape[0] - 1)
    lo = np.minimum(np.floor(s).astype(np.int64), p.shape[0] - 1)
    hi = np.minimum(lo + 1, p.shape[0] - 1)
    f = (s - lo)[:, None]
    return (1.0 - f) * p[lo] + f * p[hi]
