"""Phase I's linear program solved in numba: a primal-dual interior point method (Mehrotra's predictor-
corrector) on the condensed LP, with preallocated work arrays; and its plain NumPy twin.

The LP (:class:`fovmpc.solver.phase1.PhaseOne`), in the variables ``y = (U, t)`` (``3N + 1``)::

    maximise t  s.t.  g_ijᵀ p_{i+1}(U) + ‖g_ij‖ t ≤ b_ij          (the field of view, N·m rows)
                      u_lo + t ≤ u_k ≤ u_hi − t,  u_lo ≤ u_k ≤ u_hi  (the input box, shrunk and plain)
                      t ≤ t_max

with ``p_{i+1}(U) = p_free,i + Su_i U`` (the states eliminated through the dynamics; ``Su_i`` (3, 3N) is
zero beyond the first ``3(i+1)`` columns). Written ``A y + s = b, s ≥ 0`` with ``nc = N·m + 12N + 1``
rows, the Newton systems are the normal equations ``Aᵀ D A Δy = r`` (``D = Z S⁻¹``), a dense
``(3N+1)²`` matrix built stage by stage through the 3×3 blocks ``G_iᵀ D_i G_i`` and factored by
Cholesky. The start (inputs at the box's middle, ``t`` below every margin) is strictly feasible and
the steps keep ``A y + s = b``, so every iterate's inputs are inside their box.

The warm start (``warm = 1``; ``MPCConfig.phase1_warm``): each solve stores its first iterate whose mean
complementarity is at most :data:`WARM_STORE_MU` (well centred, away from the boundary: a converged
optimum is a poor interior point start), and the next solve starts from it shifted by one stage like the
plan, its inputs pushed inside the box, ``t`` just below the shifted plan's worst margin (so again
strictly feasible) and its duals raised to at least ``μ/s``. A warm start that does not converge in
:data:`WARM_MAX_ITER` iterations is followed by the cold one, so the answer is always the cold one's kind
(the same t* to the tolerance; on a non-unique optimal face possibly another of its points).

Why this method (measured in docs/performance.md): the LP has few variables (31 at N = 10) and rows of
which most are simple bounds, so one iteration is a 31×31 Cholesky; Mehrotra's iteration converges in
9–14 of them on the benchmark's data (7–8 with the warm start), with no combinatorial worst case and
no branches on an active set. The cost grows as O(N³): about 1/50 of HiGHS's time at N = 10, the same at N ≈ 60,
1.5× HiGHS's at N = 100. A stage-wise Riccati barrier method would scale as O(N) but costs more at
N = 10; it is what long horizons would need.

Layout of the float work array (:func:`workspace_size`); the kernel slices it, it allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = [
    "FEASIBLE_MARGIN", "LP_FAILED", "MAX_ITER", "START_COLD", "START_WARM", "START_WARM_FAILED", "TOL", "WARM_MAX_ITER",
    "WARM_STORE_MU", "clear_warm", "ipm", "ipm_numpy", "lag_response", "workspace_size",
]

F = NDArray[np.float64]

_JIT = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"}, _nrt=False)  # as kernels._JIT

#: Convergence: relative duality gap, primal and dual residuals (∞-norms) below this.
TOL = 1e-11
#: Iteration cap of the interior point method.
MAX_ITER = 60
#: m: the plan's worst margin above which phase I's plan counts as strictly feasible.
FEASIBLE_MARGIN = 1e-9
#: Returned in ``out_i[0]`` when the iteration did not converge (a status). One exception: the cap ends an
#: iteration whose gap and primal residual have converged, and whose plan is strictly feasible; with extra
#: rows (a neighbour's plane) a degenerate optimum can stall the dual residual near 1e-9 after t* is found,
#: and the plan is what phase I needs (tests/solver/test_lp.py).
LP_FAILED = -1
_STEP = 0.995  # fraction of the step to the boundary (Mehrotra)
#: The warm start (``warm = 1``): the stored iterate is the first one of the last solve whose mean
#: complementarity ``sᵀz / nc`` was at most this (a well-centred point, not the optimum on the boundary).
WARM_STORE_MU = 0.1
#: Iteration cap of a warm start; past it the LP is solved again from the cold start.
WARM_MAX_ITER = 30
_WARM_DU = 1e-2  # the shifted inputs are kept this fraction of the box's width inside it
_WARM_DT = 1e-2  # t starts this much (times 1 + |t|) below the shifted plan's worst margin
_WARM_MU = 1e-2  # and the duals at least _WARM_MU / s (centring) and at least _WARM_ZMIN
_WARM_ZMIN = 1e-3
#: ``out_i[1]`` of :func:`ipm`: how the answer was started.
START_COLD, START_WARM, START_WARM_FAILED = 0, 1, 2


def lag_response(A: F, B: F, n: int) -> F:
    """``s_d`` (n,): the response of a position to the same axis's input ``d`` stages earlier,
    ``(A^d B)[POS]`` = ``s_d I₃`` for the model of Eq. (2); ValueError if the model is not axis-separable.

    Parameters
    ----------
    A : ndarray, shape (9, 9)
    B : ndarray, shape (9, 3)
    n : int
        Horizon.
    """
    pos = np.array([0, 3, 6])
    out = np.empty(n)
    Ab = np.array(B, dtype=np.float64)
    for d in range(n):
        blk = Ab[pos]
        if not np.allclose(blk, blk[0, 0] * np.eye(3), rtol=0.0, atol=1e-14 * max(1.0, abs(blk[0, 0]))):
            raise ValueError(f"phase I's LP kernel assumes the axis blocks of Eq. (2), got (A^{d} B)[POS] = "
                             f"{blk.tolist()!r}")
        out[d] = blk[0, 0]
        Ab = A @ Ab
    return out


def workspace_size(n: int, m: int) -> int:
    """Length of the float work array of :func:`ipm` for horizon ``n`` and ``m`` rows per stage (the field
    of view's and any extra rows), including the warm-start store at its tail (:func:`clear_warm`)."""
    nv = 3 * n + 1
    nc = n * m + 12 * n + 1
    return 8 * nc + 3 * nv + nv * nv + n * m + 22 * n + 18 + 2 + nv + nc


def clear_warm(fw: F) -> None:
    """Forget the warm start stored in the work array ``fw`` of :func:`ipm` (the next ``warm = 1`` call
    starts cold). The store is the array's tail, ``[z (rows) | y (3N + 1) | rows per stage | stored]``
    (the last two entries: the stored LP's row count per stage and 1.0 when a point is stored), so its
    place does not depend on how many rows a call uses; nothing else writes it."""
    fw[fw.shape[0] - 1] = 0.0


@njit(**_JIT)
def _positions(n, sl, y, P):
    """``P[i] = Su_i U = Σ_{k ≤ i} s_{i−k} u_k`` (3,) for every stage (``Su`` is ``s_{i−k} I₃`` per block)."""
    for i in range(n):
        P[i, 0] = P[i, 1] = P[i, 2] = 0.0
        for k in range(i + 1):
            c = sl[i - k]
            P[i, 0] += c * y[3 * k]
            P[i, 1] += c * y[3 * k + 1]
            P[i, 2] += c * y[3 * k + 2]


@njit(**_JIT)
def _ay(n, m, sl, G, gn, y, out, P):
    """``out = A y`` (rows: field of view, shrunk hi, shrunk lo, plain hi, plain lo, t ≤ t_max)."""
    nv = 3 * n + 1
    t = y[nv - 1]
    _positions(n, sl, y, P)
    for i in range(n):
        for j in range(m):
            out[i * m + j] = G[i, j, 0] * P[i, 0] + G[i, j, 1] * P[i, 1] + G[i, j, 2] * P[i, 2] + gn[i * m + j] * t
    nf = n * m
    nb = 3 * n
    for v in range(nb):
        out[nf + v] = y[v] + t
        out[nf + nb + v] = -y[v] + t
        out[nf + 2 * nb + v] = y[v]
        out[nf + 3 * nb + v] = -y[v]
    out[nf + 4 * nb] = t


@njit(**_JIT)
def _atz(n, m, sl, G, gn, z, out, P):
    """``out = Aᵀ z`` (``P`` (N, 3) scratch: ``q_i = Σ_j z_ij g_ij``)."""
    nv = 3 * n + 1
    nf = n * m
    nb = 3 * n
    tt = 0.0
    for i in range(n):
        P[i, 0] = P[i, 1] = P[i, 2] = 0.0
        for j in range(m):
            zz = z[i * m + j]
            P[i, 0] += zz * G[i, j, 0]
            P[i, 1] += zz * G[i, j, 1]
            P[i, 2] += zz * G[i, j, 2]
            tt += zz * gn[i * m + j]
    for k in range(n):
        a0 = a1 = a2 = 0.0
        for i in range(k, n):
            c = sl[i - k]
            a0 += c * P[i, 0]
            a1 += c * P[i, 1]
            a2 += c * P[i, 2]
        out[3 * k], out[3 * k + 1], out[3 * k + 2] = a0, a1, a2
    for v in range(nb):
        out[v] += z[nf + v] - z[nf + nb + v] + z[nf + 2 * nb + v] - z[nf + 3 * nb + v]
        tt += z[nf + v] + z[nf + nb + v]
    out[nv - 1] = tt + z[nf + 4 * nb]


@njit(**_JIT)
def _normal(n, m, sl, G, gn, d, M, H):
    """``M = Aᵀ diag(d) A`` (lower triangle) through the stage blocks ``H_i = G_iᵀ D_i G_i`` (3×3, and
    ``G_iᵀ D_i ‖g_i‖`` in column 3): ``M_kl = Σ_{i ≥ max(k, l)} s_{i−k} s_{i−l} H_i``."""
    nv = 3 * n + 1
    nf = n * m
    nb = 3 * n
    mtt = 0.0
    for i in range(n):
        for p in range(4):
            H[i, p, 0] = H[i, p, 1] = H[i, p, 2] = H[i, p, 3] = 0.0
        for j in range(m):
            dj = d[i * m + j]
            g0, g1, g2, gg = G[i, j, 0], G[i, j, 1], G[i, j, 2], gn[i * m + j]
            H[i, 0, 0] += dj * g0 * g0
            H[i, 1, 0] += dj * g1 * g0
            H[i, 1, 1] += dj * g1 * g1
            H[i, 2, 0] += dj * g2 * g0
            H[i, 2, 1] += dj * g2 * g1
            H[i, 2, 2] += dj * g2 * g2
            H[i, 3, 0] += dj * gg * g0
            H[i, 3, 1] += dj * gg * g1
            H[i, 3, 2] += dj * gg * g2
            mtt += dj * gg * gg
        H[i, 0, 1] = H[i, 1, 0]
        H[i, 0, 2] = H[i, 2, 0]
        H[i, 1, 2] = H[i, 2, 1]
    for k in range(n):
        for l in range(k + 1):
            h00 = h01 = h02 = h10 = h11 = h12 = h20 = h21 = h22 = 0.0
            for i in range(k, n):
                c = sl[i - k] * sl[i - l]
                h00 += c * H[i, 0, 0]
                h01 += c * H[i, 0, 1]
                h02 += c * H[i, 0, 2]
                h10 += c * H[i, 1, 0]
                h11 += c * H[i, 1, 1]
                h12 += c * H[i, 1, 2]
                h20 += c * H[i, 2, 0]
                h21 += c * H[i, 2, 1]
                h22 += c * H[i, 2, 2]
            r, q = 3 * k, 3 * l
            M[r, q], M[r, q + 1], M[r, q + 2] = h00, h01, h02
            M[r + 1, q], M[r + 1, q + 1], M[r + 1, q + 2] = h10, h11, h12
            M[r + 2, q], M[r + 2, q + 1], M[r + 2, q + 2] = h20, h21, h22
        b0 = b1 = b2 = 0.0
        for i in range(k, n):
            c = sl[i - k]
            b0 += c * H[i, 3, 0]
            b1 += c * H[i, 3, 1]
            b2 += c * H[i, 3, 2]
        M[nv - 1, 3 * k], M[nv - 1, 3 * k + 1], M[nv - 1, 3 * k + 2] = b0, b1, b2
    for v in range(nb):
        d1, d2, d3, d4 = d[nf + v], d[nf + nb + v], d[nf + 2 * nb + v], d[nf + 3 * nb + v]
        M[v, v] += d1 + d2 + d3 + d4
        M[nv - 1, v] += d1 - d2
        mtt += d1 + d2
    M[nv - 1, nv - 1] = mtt + d[nf + 4 * nb]


@njit(**_JIT)
def _cholesky(M, nv):
    """In place, the upper Cholesky factor ``U`` (``UᵀU = M``) of ``M`` given by its lower triangle, in
    ``M``'s upper triangle; a pivot lost to rounding is replaced by a huge one (the usual interior-point
    safeguard: that component of the step becomes zero).

    Row ``j`` of ``U`` is ``M[j, j:]`` less ``U[k, j] · U[k, j:]`` for every earlier row ``k`` (in order of
    ``k``), scaled by its pivot. Each entry's sum runs in a register, four entries of the row at a time
    (four independent chains reading four neighbours of each earlier row), so no update waits for the store
    of the last one; the same operations in the same order as row-by-row subtraction, so the same bits
    (measurements: docs/performance.md).
    """
    for j in range(nv):
        for i in range(j + 1, nv):
            M[j, i] = M[i, j]
    for j in range(nv):
        d0 = M[j, j]
        s = d0
        for k in range(j):
            a = M[k, j]
            s -= a * a
        if not s > 1e-30 * (1.0 + abs(d0)):
            s = 1e128
        r = math.sqrt(s)
        M[j, j] = r
        inv = 1.0 / r
        i = j + 1
        while i + 4 <= nv:
            a0 = M[j, i]
            a1 = M[j, i + 1]
            a2 = M[j, i + 2]
            a3 = M[j, i + 3]
            for k in range(j):
                c = M[k, j]
                a0 -= c * M[k, i]
                a1 -= c * M[k, i + 1]
                a2 -= c * M[k, i + 2]
                a3 -= c * M[k, i + 3]
            M[j, i] = a0 * inv
            M[j, i + 1] = a1 * inv
            M[j, i + 2] = a2 * inv
            M[j, i + 3] = a3 * inv
            i += 4
        while i < nv:
            a0 = M[j, i]
            for k in range(j):
                a0 -= M[k, j] * M[k, i]
            M[j, i] = a0 * inv
            i += 1


@njit(**_JIT)
def _chol_solve(M, nv, x):
    """``x ← M⁻¹ x`` with the factor of :func:`_cholesky`: ``Uᵀ y = x`` then ``U x = y``, along rows."""
    for k in range(nv):
        xk = x[k] / M[k, k]
        x[k] = xk
        for i in range(k + 1, nv):
            x[i] -= M[k, i] * xk
    for i in range(nv - 1, -1, -1):
        a = x[i]
        for k in range(i + 1, nv):
            a -= M[i, k] * x[k]
        x[i] = a / M[i, i]


@njit(**_JIT)
def _max_step(v, dv, nc):
    """The largest ``α`` with ``v + α dv ≥ 0`` (1e300 when ``dv ≥ 0``)."""
    a = 1e300
    for k in range(nc):
        if dv[k] < 0.0:
            r = -v[k] / dv[k]
            if r < a:
                a = r
    return a


@njit(**_JIT)
def _direction(n, m, sl, G, gn, s, z, rd, rp, rc, M, dy, ds, dz, tmp, P, nc, nv):
    """The Newton direction for the complementarity target ``rc`` (``M`` already factored):
    ``M Δy = −r_d − Aᵀ(D r_p − S⁻¹ r_c)``, ``Δz = D(A Δy + r_p) − S⁻¹ r_c``, ``Δs = −r_p − A Δy``."""
    for k in range(nc):
        tmp[k] = (z[k] * rp[k] - rc[k]) / s[k]
    _atz(n, m, sl, G, gn, tmp, dy, P)
    for a in range(nv):
        dy[a] = -rd[a] - dy[a]
    _chol_solve(M, nv, dy)
    _ay(n, m, sl, G, gn, dy, ds, P)
    for k in range(nc):
        dz[k] = (z[k] * (ds[k] + rp[k]) - rc[k]) / s[k]
        ds[k] = -rp[k] - ds[k]


@njit(**_JIT)
def _worst_margin(b, y, s, gn, t_max, nf, nb):
    """The smallest margin of ``y`` (``t`` excluded, ``s = A y`` already formed): over the rows ``(b − s)/‖g‖``
    and the box's faces, capped at ``t_max``; both starts put ``t`` below it."""
    t0 = t_max
    for k in range(nf):
        t0 = min(t0, (b[k] - s[k]) / gn[k])
    for v in range(nb):
        t0 = min(t0, b[nf + v] - y[v], y[v] + b[nf + nb + v])
    return t0


@njit(**_JIT)
def _cold_start(n, m, sl, G, gn, b, ubox, t_max, y, s, z, P, nf, nb, nc, nv):
    """The cold start: ``U`` the box's middle, ``t`` one unit (and 10 % of ``|t|``) below every margin,
    ``z = 1``; strictly feasible (``s = b − A y > 0``)."""
    for v in range(nb):
        y[v] = 0.5 * (ubox[0, v % 3] + ubox[1, v % 3])
    y[nv - 1] = 0.0
    _ay(n, m, sl, G, gn, y, s, P)
    t0 = _worst_margin(b, y, s, gn, t_max, nf, nb)
    y[nv - 1] = t0 - 1.0 - 0.1 * abs(t0)
    _ay(n, m, sl, G, gn, y, s, P)
    for k in range(nc):
        s[k] = b[k] - s[k]
        z[k] = 1.0


@njit(**_JIT)
def _warm_start(n, m, sl, G, gn, b, ubox, t_max, y, s, z, ys, zs, P, nf, nb, nc, nv):
    """The warm start from the stored iterate ``ys`` (3N + 1), ``zs`` (rows) of the last solve, shifted by
    one stage like the plan (the last stage repeated): the inputs pushed :data:`_WARM_DU` of the box's
    width inside it, ``t`` :data:`_WARM_DT` ``(1 + |t|)`` below the shifted plan's worst margin (so
    ``s = b − A y > 0``: strictly feasible, as the cold start), the duals ``max(z_shifted, _WARM_MU / s,
    _WARM_ZMIN)`` (pushed into the interior and roughly centred)."""
    for i in range(n):
        src = min(i + 1, n - 1)
        for k in range(3):
            lo, hi = ubox[0, k], ubox[1, k]
            d = _WARM_DU * (hi - lo)
            y[3 * i + k] = min(max(ys[3 * src + k], lo + d), hi - d)
    y[nv - 1] = 0.0
    _ay(n, m, sl, G, gn, y, s, P)
    t0 = _worst_margin(b, y, s, gn, t_max, nf, nb)
    y[nv - 1] = t0 - _WARM_DT * (1.0 + abs(t0))
    _ay(n, m, sl, G, gn, y, s, P)
    for k in range(nc):
        s[k] = b[k] - s[k]
    for i in range(n):
        src = min(i + 1, n - 1)
        for j in range(m):
            z[i * m + j] = zs[src * m + j]
        for q in range(4):
            for k in range(3):
                z[nf + q * nb + 3 * i + k] = zs[nf + q * nb + 3 * src + k]
    z[nc - 1] = zs[nc - 1]
    for k in range(nc):
        z[k] = max(z[k], _WARM_MU / s[k], _WARM_ZMIN)


@njit(**_JIT)
def _iterate(n, m, sl, G, gn, b, scale, max_iter, store, s, z, ds, dz, rp, rc, tmp, y, dy, rd, M, P, H, ys, zs,
             nc, nv):
    """Mehrotra's predictor-corrector iteration from ``(y, s, z)``; returns ``(iterations, converged,
    stored)``. With ``store`` the first iterate whose ``sᵀz / nc ≤`` :data:`WARM_STORE_MU` is copied to
    ``ys``, ``zs`` (``stored`` says whether one was)."""
    it = 0
    converged = False
    stored = False
    while it < max_iter:
        # residuals: r_d = Aᵀz + c (c = −e_t), r_p = A y + s − b
        _atz(n, m, sl, G, gn, z, rd, P)
        rd[nv - 1] -= 1.0
        _ay(n, m, sl, G, gn, y, rp, P)
        gap = 0.0
        rpn = 0.0
        for k in range(nc):
            rp[k] += s[k] - b[k]
            rpn = max(rpn, abs(rp[k]))
            gap += s[k] * z[k]
        rdn = 0.0
        for a in range(nv):
            rdn = max(rdn, abs(rd[a]))
        if gap <= TOL * (1.0 + abs(y[nv - 1])) and rpn <= TOL * scale and rdn <= TOL:
            converged = True
            break
        if not (gap == gap and rpn == rpn and rdn == rdn):
            break
        mu = gap / nc
        if store and not stored and mu <= WARM_STORE_MU:
            for a in range(nv):
                ys[a] = y[a]
            for k in range(nc):
                zs[k] = z[k]
            stored = True
        for k in range(nc):
            rc[k] = z[k] / s[k]  # D, for the normal matrix
        _normal(n, m, sl, G, gn, rc, M, H)
        _cholesky(M, nv)
        # predictor (affine scaling): r_c = s∘z
        for k in range(nc):
            rc[k] = s[k] * z[k]
        _direction(n, m, sl, G, gn, s, z, rd, rp, rc, M, dy, ds, dz, tmp, P, nc, nv)
        ap = min(1.0, _max_step(s, ds, nc))
        ad = min(1.0, _max_step(z, dz, nc))
        mua = 0.0
        for k in range(nc):
            mua += (s[k] + ap * ds[k]) * (z[k] + ad * dz[k])
        mua /= nc
        sigma = (mua / mu) ** 3
        # corrector: r_c = s∘z + Δs_aff∘Δz_aff − σμ
        for k in range(nc):
            rc[k] = s[k] * z[k] + ds[k] * dz[k] - sigma * mu
        _direction(n, m, sl, G, gn, s, z, rd, rp, rc, M, dy, ds, dz, tmp, P, nc, nv)
        ap = min(1.0, _STEP * _max_step(s, ds, nc))
        ad = min(1.0, _STEP * _max_step(z, dz, nc))
        for a in range(nv):
            y[a] += ap * dy[a]
        for k in range(nc):
            s[k] += ap * ds[k]
            z[k] += ad * dz[k]
        it += 1
    return it, converged, stored


@njit(**_JIT)
def _finish(n, m, sl, G, gn, b, scale, t_max, converged, y, s, z, rp, P, nf, nb, nc, nv):
    """After :func:`_iterate`: whether the answer is usable (converged, or stopped by the cap with the gap
    and the primal residual converged and a strictly feasible plan) and the plan's own worst margin
    ``min(min_ij (b_ij − g_ijᵀp_{i+1})/‖g_ij‖, min_k (box margins), t_max)`` (rounding-proof: from U, not t)."""
    stalled = False  # the cap ended it with the gap and the primal residual converged, the dual one not
    if not converged:
        _ay(n, m, sl, G, gn, y, rp, P)
        gap = 0.0
        rpn = 0.0
        for k in range(nc):
            rpn = max(rpn, abs(rp[k] + s[k] - b[k]))
            gap += s[k] * z[k]
        stalled = gap <= TOL * (1.0 + abs(y[nv - 1])) and rpn <= TOL * scale
    marg = t_max
    _positions(n, sl, y, P)
    for i in range(n):
        for j in range(m):
            k = i * m + j
            marg = min(marg, (b[k] - (G[i, j, 0] * P[i, 0] + G[i, j, 1] * P[i, 1] + G[i, j, 2] * P[i, 2])) / gn[k])
    for v in range(nb):
        marg = min(marg, b[nf + v] - y[v], y[v] + b[nf + nb + v])
    # stalled (a degenerate vertex can keep the dual residual near 1e-9 after t* is found) with a strictly
    # feasible plan: it is what phase I needs (its margin is the plan's own, rounding-proof)
    return converged or (stalled and marg > FEASIBLE_MARGIN), marg


@njit(**_JIT)
def ipm(x0, w, U, A, sl, G, bx, ubox, t_max, max_iter, warm, fw, out_i, out_f):
    """Phase I's LP by Mehrotra's predictor-corrector interior point method (see the module docstring).

    Parameters
    ----------
    x0 : (9,) error state. w : (N, 9) disturbance ``ω_i`` per stage. U : (N, 3) receives the plan, m/s².
    A : (9, 9) ``A_d``. sl : (N,) the input-to-position response ``s_d`` per lag ``d`` (m per m/s²):
    ``p_{i+1} ∋ s_{i−k} u_k`` on every axis (:func:`lag_response`). G : (N, m, 3) field-of-view rows per
    stage. max_iter : int, iteration cap (:data:`MAX_ITER`; smaller only to compare iterates in tests).
    bx : (N, m) right-hand sides. ubox : (2, 3) rows ``u_lo, u_hi``. t_max : float, m.
    warm : int, 0: the cold start, the store untouched (the answer is independent of earlier calls);
    1: start from the iterate stored by the last ``warm = 1`` call (:func:`_warm_start`: shifted by one
    stage, pushed into the interior) when there is one for the same rows per stage, else cold; store this
    solve's point for the next call; a warm start that does not converge in :data:`WARM_MAX_ITER` is
    followed by the cold one.
    fw : float work array (:func:`workspace_size`; its tail holds the store, :func:`clear_warm`).
    out_i : (2,) int64 receives ``[iterations or LP_FAILED, start]``: the iterations of both starts when
    the warm one fell back (the iterations also when the cap stopped a stalled dual residual with the gap
    and primal residual converged and a strictly feasible plan: :data:`LP_FAILED`), and
    :data:`START_COLD`, :data:`START_WARM` or :data:`START_WARM_FAILED`. out_f : (2,) receives ``[t*,
    margin]``: the LP's optimum and the plan's own worst margin ``min(min_ij (b_ij − g_ijᵀp_{i+1})/‖g_ij‖,
    min_k (box margins), t_max)`` (m; > 0 iff the plan is strictly feasible).
    """
    n = U.shape[0]
    m = G.shape[1]
    nv = 3 * n + 1
    nf = n * m
    nb = 3 * n
    nc = nf + 4 * nb + 1
    o = 0
    s = fw[o:o + nc]; o += nc
    z = fw[o:o + nc]; o += nc
    ds = fw[o:o + nc]; o += nc
    dz = fw[o:o + nc]; o += nc
    rp = fw[o:o + nc]; o += nc
    rc = fw[o:o + nc]; o += nc
    b = fw[o:o + nc]; o += nc
    tmp = fw[o:o + nc]; o += nc
    y = fw[o:o + nv]; o += nv
    dy = fw[o:o + nv]; o += nv
    rd = fw[o:o + nv]; o += nv
    M = fw[o:o + nv * nv].reshape(nv, nv); o += nv * nv
    gn = fw[o:o + nf]; o += nf
    pf = fw[o:o + 3 * n].reshape(n, 3); o += 3 * n
    xs = fw[o:o + 18]; o += 18
    P = fw[o:o + 3 * n].reshape(n, 3); o += 3 * n
    H = fw[o:o + 16 * n].reshape(n, 4, 4); o += 16 * n
    # the warm-start store, at the tail (its place independent of m)
    e = fw.shape[0]
    ys = fw[e - 2 - nv:e - 2]
    zs = fw[e - 2 - nv - nc:e - 2 - nv]
    # the free response p_free,i = positions of x_{i+1} with U = 0
    for k in range(9):
        xs[k] = x0[k]
    for i in range(n):
        for r in range(9):
            acc = w[i, r]
            for k in range(9):
                acc += A[r, k] * xs[k]
            xs[9 + r] = acc
        for r in range(9):
            xs[r] = xs[9 + r]
        pf[i, 0], pf[i, 1], pf[i, 2] = xs[0], xs[3], xs[6]
    bmax = 0.0
    for i in range(n):
        for j in range(m):
            g0, g1, g2 = G[i, j, 0], G[i, j, 1], G[i, j, 2]
            gn[i * m + j] = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            b[i * m + j] = bx[i, j] - (g0 * pf[i, 0] + g1 * pf[i, 1] + g2 * pf[i, 2])
            bmax = max(bmax, abs(b[i * m + j]))
    for v in range(nb):
        lo, hi = ubox[0, v % 3], ubox[1, v % 3]
        b[nf + v] = hi
        b[nf + nb + v] = -lo
        b[nf + 2 * nb + v] = hi
        b[nf + 3 * nb + v] = -lo
        bmax = max(bmax, abs(hi), abs(lo))
    b[nf + 4 * nb] = t_max
    scale = 1.0 + bmax
    store = warm != 0
    start = START_COLD
    total = 0
    ok = False
    marg = 0.0
    if store and fw[e - 1] == 1.0 and fw[e - 2] == m:
        _warm_start(n, m, sl, G, gn, b, ubox, t_max, y, s, z, ys, zs, P, nf, nb, nc, nv)
        it, converged, stored = _iterate(n, m, sl, G, gn, b, scale, min(max_iter, WARM_MAX_ITER), True, s, z, ds,
                                         dz, rp, rc, tmp, y, dy, rd, M, P, H, ys, zs, nc, nv)
        total += it
        ok, marg = _finish(n, m, sl, G, gn, b, scale, t_max, converged, y, s, z, rp, P, nf, nb, nc, nv)
        start = START_WARM if ok else START_WARM_FAILED
    if start != START_WARM:
        _cold_start(n, m, sl, G, gn, b, ubox, t_max, y, s, z, P, nf, nb, nc, nv)
        it, converged, stored = _iterate(n, m, sl, G, gn, b, scale, max_iter, store, s, z, ds, dz, rp, rc, tmp, y,
                                         dy, rd, M, P, H, ys, zs, nc, nv)
        total += it
        ok, marg = _finish(n, m, sl, G, gn, b, scale, t_max, converged, y, s, z, rp, P, nf, nb, nc, nv)
    if store:
        if ok and not stored:  # converged before the complementarity fell to the threshold: its last point
            for a in range(nv):
                ys[a] = y[a]
            for k in range(nc):
                zs[k] = z[k]
        fw[e - 2] = m
        fw[e - 1] = 1.0 if ok else 0.0
    for i in range(n):
        for k in range(3):
            U[i, k] = y[3 * i + k]
    out_i[0] = total if ok else LP_FAILED
    out_i[1] = start
    out_f[0] = y[nv - 1]
    out_f[1] = marg


def _cholesky_numpy(M: F) -> F:
    """Twin of :func:`_cholesky` (its lower factor ``L = Uᵀ``; the same pivot safeguard; ``np.linalg.cholesky``
    would raise instead)."""
    nv = M.shape[0]
    L = np.zeros_like(M)
    for j in range(nv):
        s = M[j, j] - L[j, :j] @ L[j, :j]
        if not s > 1e-30 * (1.0 + abs(M[j, j])):
            s = 1e128
        L[j, j] = r = np.sqrt(s)
        L[j + 1:, j] = (M[j + 1:, j] - L[j + 1:, :j] @ L[j, :j]) / r
    return L


def ipm_numpy(x0: F, w: F, U: F, A: F, sl: F, G: F, bx: F, ubox: F, t_max: float, max_iter: int, warm: int, fw: F,
              out_i: NDArray[np.int64], out_f: F) -> None:
    """Plain NumPy twin of :func:`ipm` (same iteration and starts, written with the dense constraint matrix
    and ``np.linalg``; allocates freely). Of ``fw`` only the warm-start store at its tail is used (the
    same place and contents as :func:`ipm`'s)."""
    n = U.shape[0]
    m = G.shape[1]
    nv, nb, nf = 3 * n + 1, 3 * n, n * m
    xs = np.array(x0, dtype=np.float64)
    pf = np.empty((n, 3))
    for i in range(n):
        xs = A @ xs + w[i]
        pf[i] = xs[[0, 3, 6]]
    gn = np.linalg.norm(G, axis=2)  # (n, m)
    Su = np.zeros((n, 3, nb))
    for i in range(n):
        for k in range(i + 1):
            Su[i, :, 3 * k:3 * k + 3] = sl[i - k] * np.eye(3)
    Fu = np.einsum("ijp,ipa->ija", G, Su).reshape(n * m, nb)
    eye = np.eye(nb)
    one = np.ones((nb, 1))
    zero = np.zeros((nb, 1))
    Am = np.vstack([
        np.hstack([Fu, gn.reshape(-1, 1)]),
        np.hstack([eye, one]), np.hstack([-eye, one]), np.hstack([eye, zero]), np.hstack([-eye, zero]),
        np.eye(1, nv, nv - 1),
    ])
    lo, hi = np.tile(ubox[0], n), np.tile(ubox[1], n)
    b = np.concatenate([(bx - np.einsum("ijp,ip->ij", G, pf)).ravel(), hi, -lo, hi, -lo, [t_max]])
    nc = b.shape[0]
    c = np.zeros(nv)
    c[-1] = -1.0
    scale = 1.0 + float(np.abs(b).max())
    e = fw.shape[0]
    ys, zs = fw[e - 2 - nv:e - 2], fw[e - 2 - nv - nc:e - 2 - nv]

    def worst(y: F) -> float:
        marg = (b[:nf] - Fu @ y[:nb]) / gn.ravel()
        return min(t_max, float(marg.min()), float(np.minimum(hi - y[:nb], y[:nb] - lo).min()))

    def shifted(v: F) -> F:  # one stage on, the last stage repeated
        return np.concatenate([v[1:], v[-1:]])

    def cold() -> tuple[F, F, F]:
        y = np.concatenate([0.5 * (lo + hi), [0.0]])
        t0 = worst(y)
        y[-1] = t0 - 1.0 - 0.1 * abs(t0)
        return y, b - Am @ y, np.ones(nc)

    def warm_start() -> tuple[F, F, F]:
        d = _WARM_DU * (hi - lo)
        y = np.concatenate([np.clip(shifted(ys[:nb].reshape(n, 3)).ravel(), lo + d, hi - d), [0.0]])
        t0 = worst(y)
        y[-1] = t0 - _WARM_DT * (1.0 + abs(t0))
        s = b - Am @ y
        z = np.concatenate([shifted(zs[:nf].reshape(n, m)).ravel(),
                            *(shifted(zs[nf + q * nb:nf + (q + 1) * nb].reshape(n, 3)).ravel() for q in range(4)),
                            zs[nc - 1:]])
        return y, s, np.maximum(np.maximum(z, _WARM_MU / s), _WARM_ZMIN)

    def iterate(y: F, s: F, z: F, cap: int, store: bool) -> tuple[F, F, F, int, bool, bool]:
        it, converged, stored = 0, False, False
        while it < cap:
            rd = Am.T @ z + c
            rp = Am @ y + s - b
            gap = float(s @ z)
            if (gap <= TOL * (1.0 + abs(y[-1])) and np.abs(rp).max() <= TOL * scale and np.abs(rd).max() <= TOL):
                converged = True
                break
            if not np.isfinite(gap + np.abs(rp).max() + np.abs(rd).max()):
                break
            mu = gap / nc
            if store and not stored and mu <= WARM_STORE_MU:
                ys[:], zs[:] = y, z
                stored = True
            d = z / s
            L = _cholesky_numpy(Am.T @ (d[:, None] * Am))

            def direction(rc: F) -> tuple[F, F, F]:
                rhs = -rd - Am.T @ ((z * rp - rc) / s)
                dy = np.linalg.solve(L.T, np.linalg.solve(L, rhs))
                ady = Am @ dy
                return dy, -rp - ady, (z * (ady + rp) - rc) / s

            def step(v: F, dv: F) -> float:
                neg = dv < 0.0
                return float((-v[neg] / dv[neg]).min()) if neg.any() else 1e300

            dy, ds, dz = direction(s * z)
            ap, ad = min(1.0, step(s, ds)), min(1.0, step(z, dz))
            sigma = (float((s + ap * ds) @ (z + ad * dz)) / nc / mu) ** 3
            dy, ds, dz = direction(s * z + ds * dz - sigma * mu)
            ap, ad = min(1.0, _STEP * step(s, ds)), min(1.0, _STEP * step(z, dz))
            y = y + ap * dy
            s = s + ap * ds
            z = z + ad * dz
            it += 1
        return y, s, z, it, converged, stored

    def finish(y: F, s: F, z: F, converged: bool) -> tuple[bool, float]:
        rp = Am @ y + s - b
        stalled = not converged and float(s @ z) <= TOL * (1.0 + abs(y[-1])) and np.abs(rp).max() <= TOL * scale
        margin = worst(y)
        return converged or (stalled and margin > FEASIBLE_MARGIN), margin

    store = warm != 0
    start, total, ok, stored = START_COLD, 0, False, False
    if store and fw[e - 1] == 1.0 and fw[e - 2] == m:
        y, s, z, it, converged, stored = iterate(*warm_start(), min(max_iter, WARM_MAX_ITER), True)
        total += it
        ok, margin = finish(y, s, z, converged)
        start = START_WARM if ok else START_WARM_FAILED
    if start != START_WARM:
        y, s, z, it, converged, stored = iterate(*cold(), max_iter, store)
        total += it
        ok, margin = finish(y, s, z, converged)
    if store:
        if ok and not stored:
            ys[:], zs[:] = y, z
        fw[e - 2] = m
        fw[e - 1] = 1.0 if ok else 0.0
    U[:] = y[:nb].reshape(n, 3)
    out_i[0] = total if ok else LP_FAILED
    out_i[1] = start
    out_f[0] = y[-1]
    out_f[1] = margin
