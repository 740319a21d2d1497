"""Algorithm 1 on lanes: K problems of one configuration solved in blocks of L, the stage loops
vectorised across the problems (issue 31, item 3).

Every per-problem array of :func:`fovmpc.solver.kernels.newton` gets a trailing lane axis of length L
(``U`` (N, 3, L), ``X``, ``V`` (N, 9, L), the residuals, slacks, the Riccati gains (N, 27, L), …) in one
C-contiguous block workspace, so the innermost loop of every formula is ``for l in range(L)`` and LLVM
vectorises it (AVX2: four doubles a vector). Each lane runs its own copy of Algorithm 1 with the feasible
line search (``MODE_FEASIBLE``, diagonal ``Q`` and ``R``): the per-lane arithmetic is the scalar
kernel's, the same operations in the same order, so a lane's iterates, iteration count, backtracks and
status are those of :func:`~fovmpc.solver.kernels.newton` on that problem (up to the rounding of fused
multiply-adds, which LLVM may place differently in vector and scalar code: tested to 1e-12).

Control flow per lane (masks): the block computes the Newton direction for every lane, then line-searches
until every searching lane has accepted a step or stalled (a lane's step size ``d`` and halvings are its
own; recomputing the trial or its residual for a lane whose ``d`` did not change gives the same bits, so
the block recomputes all lanes). A lane that finished (converged, stalled or at the iteration cap) hands
its result back to its problem and takes the next problem of the queue (a stream: no lane idles while
problems are left), so a block costs about its lanes' arithmetic, not the slowest lane's.

The closed-loop step around the solve (:func:`fovmpc.solver.kernels.step_arrays`: shift of the warm start,
tracking, phase I, restart mechanism) runs per problem, by the same kernels, in :func:`lane_pre` and
:func:`lane_post`; :func:`control_lanes` is one closed-loop step of K problems. The gains the restart
mechanism stores (``warm_start="sensitivity"``) are the lane's last Newton step's, written back into the
problem's workspace exactly where :func:`~fovmpc.solver.kernels.newton` leaves them (its ``K`` segment;
nothing else of that workspace is written: its residuals and trial buffers are not the lanes' result).

:func:`newton_lanes_numpy` and :func:`control_lanes_numpy` are the NumPy twins (the same per-lane state
machine, NumPy operations over the lane axis). :func:`lanes_supported` says which configurations the lanes
run (the others keep :func:`fovmpc.solver.kernels.control_step`).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..checks import positive_int
from ..config import MPCConfig
from . import kernels as kn
from . import layout as L
from . import reference as ref
from .batch import BatchedMPC
from .lanes_jit import BJIT
from .lanes_riccati import LANES as _GEN_LANES
from .lanes_riccati import riccati_stage, riccati_stage_first
from .layout import WorkspaceLayout

__all__ = [
    "LaneWorkspace", "LanesMPC", "control_lanes", "control_lanes_numpy", "data_views", "direction_lanes",
    "evaluate_lanes", "inside_lanes", "lane_post", "lane_pre", "lanes_supported", "newton_lanes", "newton_lanes_numpy",
    "offsets_of", "trial_lanes",
]

F = NDArray[np.float64]
I64 = NDArray[np.int64]

_JIT = kn.JIT
_NAN = np.nan


_BJIT = BJIT  # lanes_jit: the block kernels' arguments marked as not overlapping

# the line-search phase of a lane (newton_lanes)
_IDLE, _CUT, _EVAL, _BACK, _ACCEPT, _STALL_CUT, _STALL_BACK = 0, 1, 2, 3, 4, 5, 6
# what lane_pre leaves for the step: a Newton solve, none (phase I found no strictly feasible start), or
# the caller must act (status < 0 in out_i)
PRE_NEWTON, PRE_NO_NEWTON, PRE_HAND_BACK = 0, 1, 2

# ---------------------------------------------------------------------------------------------
# Offsets of the per-problem segments (in their group), computed once from the layout.

#: Names of :func:`offsets_of`'s entries, in order (group, segment; ``snap.*`` inside the snapshot).
OFFSET_NAMES = (
    "snap.u", "snap.res", "snap.U", "snap.X", "snap.V", "fw.K", "work.Usim", "work.Xsim", "work.lpU", "work.lpof",
    "work.lpfw", "iwork.iw", "iwork.out_i", "iwork.lpoi", "state.GU", "state.GX", "state.GX0", "state.SU",
    "state.SX", "state.SX0", "state.PLAN", "state.SK", "state.GK", "state.fmem", "istate.mem", "data.hover",
    "data.uin", "data.dyn", "data.Kfb", "data.Q2", "data.R2", "data.G", "data.bx", "data.ubox", "data.lin",
    "data.lpA", "data.lpsl",
)
(_O_U, _O_RES, _O_UU, _O_XX, _O_VV, _O_K, _O_USIM, _O_XSIM, _O_LPU, _O_LPOF, _O_LPFW, _O_IW, _O_OUT, _O_LPOI,
 _O_GU, _O_GX, _O_GX0, _O_SU, _O_SX, _O_SX0, _O_PLAN, _O_SK, _O_GK, _O_FMEM, _O_MEM, _O_HOVER, _O_UIN, _O_DYN,
 _O_KFB, _O_Q2, _O_R2, _O_G, _O_BX, _O_UBOX, _O_LIN, _O_LPA, _O_LPSL) = range(len(OFFSET_NAMES))


def offsets_of(layout: WorkspaceLayout) -> I64:
    """Start of each segment of :data:`OFFSET_NAMES` in its group (entries), for one problem's groups laid
    out by ``layout`` (the kernels' tables; ``snap.*`` and ``fw.K`` counted from the start of ``work``).

    Returns
    -------
    ndarray of int64, shape (len(OFFSET_NAMES),)
    """
    out = np.zeros(len(OFFSET_NAMES), dtype=np.int64)
    snap0 = layout.work["snap"].offset
    fw0 = layout.work["fw"].offset
    for j, key in enumerate(OFFSET_NAMES):
        grp, name = key.split(".")
        if grp == "snap":
            out[j] = snap0 + layout.snapshot[name].offset
        elif grp == "fw":
            out[j] = fw0 + layout.newton[name].offset
        else:
            out[j] = layout.group(grp)[name].offset
    return out


def lanes_supported(ipar: I64) -> str | None:
    """Why a problem with integer parameters ``ipar`` cannot run on lanes, or None when it can: the lanes
    implement the feasible line search with diagonal weights and no extra rows."""
    if int(ipar[kn.I_MODE]) != kn.MODE_FEASIBLE:
        return "the paper's line search (line_search='paper')"
    if int(ipar[kn.I_DIAG]) != 1:
        return "non-diagonal Q or R"
    if int(ipar[kn.I_XROWS]) != 0:
        return "extra rows"
    return None


# ---------------------------------------------------------------------------------------------
# The block workspace.

#: The segments of the lanes' float workspace: (name, rows per stage or fixed rows, per stage?) × L lanes.
_LW = (
    ("x0", 9, False), ("w", 9, True),
    ("U", 3, True), ("X", 9, True), ("V", 9, True), ("ru", 3, True), ("rx", 9, True), ("rp", 9, True),
    ("slo", 3, True), ("shi", 3, True), ("sx", -1, True),
    ("tU", 3, True), ("tX", 9, True), ("tV", 9, True), ("tru", 3, True), ("trx", 9, True), ("trp", 9, True),
    ("tslo", 3, True), ("tshi", 3, True), ("tsx", -1, True),
    ("dU", 3, True), ("dX", 9, True), ("dV", 9, True), ("K", 27, True), ("kk", 3, True), ("Hp", 9, True),
    ("P", 81, False), ("Pn", 81, False), ("pc", 9, False), ("bp", 27, False), ("hux", 27, False), ("p", 9, False),
    ("huu", 9, False), ("hu", 3, False), ("ch", 9, False), ("acc", 3, False),
    ("res", 1, False), ("tres", 1, False), ("d", 1, False), ("ok", 1, False),
)
_LW_NAMES = tuple(s[0] for s in _LW)
# the iterate's segments from U to sx and the trial's from tU to tsx: the same shapes, back to back
_ITER_FIRST, _TRIAL_FIRST = _LW_NAMES.index("U"), _LW_NAMES.index("tU")
_N_ITER = _TRIAL_FIRST - _ITER_FIRST
#: per-lane integers: problem index (−1: free), iterations, backtracks, halvings of this step, phase,
#: status, directions computed in this solve
_LI = ("lane", "it", "bt", "nb", "phase", "status", "ndir")


class LaneWorkspace:
    """The block workspace of :func:`newton_lanes` for horizon ``N``, ``m`` active rows per stage and ``L``
    lanes: one float buffer (every segment (rows, L), C-contiguous), one int buffer (7, L) and the offsets.

    Parameters
    ----------
    horizon : int
    rows : int
        Active constraint rows per stage (the field of view).
    lanes : int
        Lanes per block (≥ 1).
    """

    def __init__(self, horizon: int, rows: int, lanes: int) -> None:
        self.N = positive_int("horizon", horizon)
        self.m = positive_int("rows", rows)
        self.L = positive_int("lanes", lanes)
        offs, pos = [], 0
        self.rows = {}
        for name, r, staged in _LW:
            nr = (self.m if r < 0 else r) * (self.N if staged else 1)
            offs.append(pos)
            self.rows[name] = nr
            pos += nr * self.L
        offs.append(pos)
        #: offsets of the segments in :attr:`fbuf` (entries), :data:`_LW`'s order, and the end
        self.offsets = np.array(offs, dtype=np.int64)
        self.fbuf = np.zeros(pos)
        self.ibuf = np.zeros(len(_LI) * self.L, dtype=np.int64)
        self.queue = np.zeros(1, dtype=np.int64)

    def ensure_queue(self, K: int) -> I64:
        """A queue buffer for K problems (reallocated only when it grows)."""
        if self.queue.shape[0] < K:
            self.queue = np.zeros(K, dtype=np.int64)
        return self.queue

    def view(self, name: str) -> F:
        """Segment ``name`` as (rows, L) (for tests and diagnostics)."""
        j = _LW_NAMES.index(name)
        return self.fbuf[self.offsets[j] : self.offsets[j + 1]].reshape(-1, self.L)


# segment indices into LaneWorkspace.offsets
(_X0, _W, _U, _XX, _V, _RU, _RX, _RP, _SLO, _SHI, _SX, _TU, _TX, _TV, _TRU, _TRX, _TRP, _TSLO, _TSHI, _TSX, _DU,
 _DX, _DV, _K, _KK, _HP, _P, _PN, _PC, _BP, _HUX, _PP, _HUU, _HU, _CH, _ACC, _RES, _TRES, _D, _OK) = range(len(_LW))


@njit(inline="always", **_JIT)
def _b2(fb, offs, j, L):
    """Segment ``j`` of the lanes' buffer as (rows, L)."""
    return kn.view2(fb, offs[j], (offs[j + 1] - offs[j]) // L, L)


@njit(inline="always", **_JIT)
def _b3(fb, offs, j, n, L):
    """Segment ``j`` (a per-stage one) as (N, rows, L)."""
    return kn.view3(fb, offs[j], n, (offs[j + 1] - offs[j]) // (L * n), L)


# ---------------------------------------------------------------------------------------------
# Block kernels: every array has a trailing lane axis; the lanes' arithmetic is the scalar kernels'.

@njit(**_BJIT)
def evaluate_lanes(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, res, acc):
    """:func:`fovmpc.solver.kernels.evaluate` (diagonal ``Q2``, ``R2``) on every lane: ``res[l] = ‖ρ‖₂`` of lane
    ``l`` (NaN outside the barrier's domain).

    Shapes: x0 (9, L); w (N, 9, L); U (N, 3, L); X, V (N, 9, L); dyn, Q2, R2, G (N, m, 3), bx (N, m), ubox,
    lin as the scalar kernel's (shared by the lanes); outputs ru (N, 3, L), rx, rp (N, 9, L), slo, shi (N, 3,
    L), sx (N, m, L), res (1, L); acc (3, L) work.
    """
    n = U.shape[0]
    m = G.shape[1]
    nl = U.shape[2]
    b0 = dyn[3, 0]
    b1 = dyn[3, 1]
    b2 = dyn[3, 2]
    for l in range(nl):
        acc[0, l] = 0.0
        acc[1, l] = 0.0
        acc[2, l] = 0.0
    for i in range(n):
        for k in range(3):
            ulo = ubox[0, k]
            uhi = ubox[1, k]
            r2 = R2[k, k]
            c = lin[i, k]
            for l in range(nl):
                u = U[i, k, l]
                lo = u - ulo
                hi = uhi - u
                slo[i, k, l] = lo
                shi[i, k, l] = hi
                if lo > 0.0 and hi > 0.0:
                    g = mu_u * (1.0 / hi - 1.0 / lo)
                else:
                    g = _NAN
                g += r2 * u
                g -= b0 * V[i, 3 * k, l] + b1 * V[i, 3 * k + 1, l] + b2 * V[i, 3 * k + 2, l]
                g += c
                ru[i, k, l] = g
                acc[0, l] += g * g
        for r in range(9):
            q = Q2[r, r]
            if i + 1 < n:
                blk = 3 * (r // 3)
                rr = r - blk
                a0 = dyn[0, rr]
                a1 = dyn[1, rr]
                a2 = dyn[2, rr]
                for l in range(nl):
                    g = V[i, r, l]
                    g += q * X[i, r, l]
                    g -= a0 * V[i + 1, blk, l] + a1 * V[i + 1, blk + 1, l] + a2 * V[i + 1, blk + 2, l]
                    rx[i, r, l] = g
            else:
                for l in range(nl):
                    g = V[i, r, l]
                    g += q * X[i, r, l]
                    rx[i, r, l] = g
        c3 = lin[i, 3]
        c4 = lin[i, 4]
        c5 = lin[i, 5]
        for l in range(nl):
            rx[i, 0, l] += c3
            rx[i, 3, l] += c4
            rx[i, 6, l] += c5
        for j in range(m):
            g0 = G[i, j, 0]
            g1 = G[i, j, 1]
            g2 = G[i, j, 2]
            bj = bx[i, j]
            for l in range(nl):
                s = bj - (g0 * X[i, 0, l] + g1 * X[i, 3, l] + g2 * X[i, 6, l])
                sx[i, j, l] = s
                if s > 0.0:
                    inv = mu_x / s
                else:
                    inv = _NAN
                rx[i, 0, l] += g0 * inv
                rx[i, 3, l] += g1 * inv
                rx[i, 6, l] += g2 * inv
        for l in range(nl):
            ax = acc[1, l]
            ax += rx[i, 0, l] * rx[i, 0, l]
            ax += rx[i, 1, l] * rx[i, 1, l]
            ax += rx[i, 2, l] * rx[i, 2, l]
            ax += rx[i, 3, l] * rx[i, 3, l]
            ax += rx[i, 4, l] * rx[i, 4, l]
            ax += rx[i, 5, l] * rx[i, 5, l]
            ax += rx[i, 6, l] * rx[i, 6, l]
            ax += rx[i, 7, l] * rx[i, 7, l]
            ax += rx[i, 8, l] * rx[i, 8, l]
            acc[1, l] = ax
        for blk in range(0, 9, 3):
            for rr in range(3):
                a0 = dyn[rr, 0]
                a1 = dyn[rr, 1]
                a2 = dyn[rr, 2]
                bb = dyn[3, rr]
                ku = blk // 3
                if i == 0:
                    for l in range(nl):
                        ax = a0 * x0[blk, l] + a1 * x0[blk + 1, l] + a2 * x0[blk + 2, l]
                        e = X[i, blk + rr, l] - ax - bb * U[i, ku, l] - w[i, blk + rr, l]
                        rp[i, blk + rr, l] = e
                        acc[2, l] += e * e
                else:
                    for l in range(nl):
                        ax = a0 * X[i - 1, blk, l] + a1 * X[i - 1, blk + 1, l] + a2 * X[i - 1, blk + 2, l]
                        e = X[i, blk + rr, l] - ax - bb * U[i, ku, l] - w[i, blk + rr, l]
                        rp[i, blk + rr, l] = e
                        acc[2, l] += e * e
    for l in range(nl):
        res[0, l] = math.sqrt((acc[0, l] + acc[1, l]) + acc[2, l])


@njit(**_BJIT)
def inside_lanes(U, X, G, bx, ubox, ok):
    """:func:`fovmpc.solver.kernels.strictly_inside` on every lane: ``ok[0, l]`` = 1.0 when lane ``l``'s inputs
    are strictly inside their box and its positions strictly inside the rows, else 0.0."""
    n = U.shape[0]
    m = G.shape[1]
    nl = U.shape[2]
    for l in range(nl):
        ok[0, l] = 1.0
    for i in range(n):
        for k in range(3):
            ulo = ubox[0, k]
            uhi = ubox[1, k]
            for l in range(nl):
                u = U[i, k, l]
                if not (u - ulo > 0.0 and uhi - u > 0.0):
                    ok[0, l] = 0.0
        for j in range(m):
            g0 = G[i, j, 0]
            g1 = G[i, j, 1]
            g2 = G[i, j, 2]
            bj = bx[i, j]
            for l in range(nl):
                s = bj - (g0 * X[i, 0, l] + g1 * X[i, 3, l] + g2 * X[i, 6, l])
                if not s > 0.0:
                    ok[0, l] = 0.0


@njit(**_BJIT)
def trial_lanes(U, X, V, dU, dX, dV, d, tU, tX, tV):
    """The trial point ``z + d Δz`` of every lane, ``d[0, l]`` lane ``l``'s step size (kernels' ``_trial``)."""
    n = U.shape[0]
    nl = U.shape[2]
    for i in range(n):
        for k in range(3):
            for l in range(nl):
                tU[i, k, l] = U[i, k, l] + d[0, l] * dU[i, k, l]
        for r in range(9):
            for l in range(nl):
                tX[i, r, l] = X[i, r, l] + d[0, l] * dX[i, r, l]
            for l in range(nl):
                tV[i, r, l] = V[i, r, l] + d[0, l] * dV[i, r, l]


@njit(**_BJIT)
def _backward(dyn, Q2, R2, mu_u, slo, shi, ru, rx, rp, K, kk, Hp, P, Pn, pc, bp, hux, p, huu, hu, ch):
    """The backward recursion of :func:`direction_lanes` on any number of lanes (loops over the lanes per formula)."""
    n = K.shape[0]
    nl = K.shape[2]
    b0 = dyn[3, 0]
    b1 = dyn[3, 1]
    b2 = dyn[3, 2]
    a01 = dyn[0, 1]
    a20 = dyn[2, 0]
    a21 = dyn[2, 1]
    for i in range(n - 1, -1, -1):
        for r in range(9):  # pc = P c + p with c = −r_p[i] (one term at a time, as the scalar kernel)
            o = 9 * r
            for l in range(nl):
                pc[r, l] = (p[r, l] - P[o, l] * rp[i, 0, l] - P[o + 1, l] * rp[i, 1, l] - P[o + 2, l] * rp[i, 2, l]
                            - P[o + 3, l] * rp[i, 3, l] - P[o + 4, l] * rp[i, 4, l] - P[o + 5, l] * rp[i, 5, l]
                            - P[o + 6, l] * rp[i, 6, l] - P[o + 7, l] * rp[i, 7, l] - P[o + 8, l] * rp[i, 8, l])
        for k in range(3):
            o0 = 27 * k
            o1 = o0 + 9
            o2 = o0 + 18
            ob = 9 * k
            for l in range(nl):
                bp[ob, l] = b0 * P[o0, l] + b1 * P[o1, l] + b2 * P[o2, l]
                bp[ob + 1, l] = b0 * P[o0 + 1, l] + b1 * P[o1 + 1, l] + b2 * P[o2 + 1, l]
                bp[ob + 2, l] = b0 * P[o0 + 2, l] + b1 * P[o1 + 2, l] + b2 * P[o2 + 2, l]
                bp[ob + 3, l] = b0 * P[o0 + 3, l] + b1 * P[o1 + 3, l] + b2 * P[o2 + 3, l]
                bp[ob + 4, l] = b0 * P[o0 + 4, l] + b1 * P[o1 + 4, l] + b2 * P[o2 + 4, l]
                bp[ob + 5, l] = b0 * P[o0 + 5, l] + b1 * P[o1 + 5, l] + b2 * P[o2 + 5, l]
                bp[ob + 6, l] = b0 * P[o0 + 6, l] + b1 * P[o1 + 6, l] + b2 * P[o2 + 6, l]
                bp[ob + 7, l] = b0 * P[o0 + 7, l] + b1 * P[o1 + 7, l] + b2 * P[o2 + 7, l]
                bp[ob + 8, l] = b0 * P[o0 + 8, l] + b1 * P[o1 + 8, l] + b2 * P[o2 + 8, l]
        for k in range(3):
            ob = 9 * k
            ra = R2[k, 0]
            rb_ = R2[k, 1]
            rc = R2[k, 2]
            for l in range(nl):
                huu[3 * k, l] = ra + bp[ob, l] * b0 + bp[ob + 1, l] * b1 + bp[ob + 2, l] * b2
            if k >= 1:
                for l in range(nl):
                    huu[3 * k + 1, l] = rb_ + bp[ob + 3, l] * b0 + bp[ob + 4, l] * b1 + bp[ob + 5, l] * b2
            if k >= 2:
                for l in range(nl):
                    huu[3 * k + 2, l] = rc + bp[ob + 6, l] * b0 + bp[ob + 7, l] * b1 + bp[ob + 8, l] * b2
            for l in range(nl):
                huu[4 * k, l] += mu_u * (1.0 / (slo[i, k, l] * slo[i, k, l]) + 1.0 / (shi[i, k, l] * shi[i, k, l]))
                hu[k, l] = ru[i, k, l] + b0 * pc[3 * k, l] + b1 * pc[3 * k + 1, l] + b2 * pc[3 * k + 2, l]
                q0 = bp[ob, l]
                q1 = bp[ob + 1, l]
                q2 = bp[ob + 2, l]
                hux[ob, l] = q0 + q2 * a20
                hux[ob + 1, l] = q0 * a01 + q1 + q2 * a21
                hux[ob + 2, l] = q2
                q0 = bp[ob + 3, l]
                q1 = bp[ob + 4, l]
                q2 = bp[ob + 5, l]
                hux[ob + 3, l] = q0 + q2 * a20
                hux[ob + 4, l] = q0 * a01 + q1 + q2 * a21
                hux[ob + 5, l] = q2
                q0 = bp[ob + 6, l]
                q1 = bp[ob + 7, l]
                q2 = bp[ob + 8, l]
                hux[ob + 6, l] = q0 + q2 * a20
                hux[ob + 7, l] = q0 * a01 + q1 + q2 * a21
                hux[ob + 8, l] = q2
        # Cholesky of H_uu: ch = (l10, l20, l21, i00, i11, i22)
        for l in range(nl):
            l00 = math.sqrt(huu[0, l])
            l10 = huu[3, l] / l00
            l20 = huu[6, l] / l00
            l11 = math.sqrt(huu[4, l] - l10 * l10)
            l21 = (huu[7, l] - l20 * l10) / l11
            l22 = math.sqrt(huu[8, l] - l20 * l20 - l21 * l21)
            ch[0, l] = l10
            ch[1, l] = l20
            ch[2, l] = l21
            ch[3, l] = 1.0 / l00
            ch[4, l] = 1.0 / l11
            ch[5, l] = 1.0 / l22
        for c in range(9):
            for l in range(nl):
                l10 = ch[0, l]
                l20 = ch[1, l]
                l21 = ch[2, l]
                i00 = ch[3, l]
                i11 = ch[4, l]
                i22 = ch[5, l]
                y0 = hux[c, l] * i00
                y1 = (hux[9 + c, l] - l10 * y0) * i11
                y2 = (hux[18 + c, l] - l20 * y0 - l21 * y1) * i22
                z2 = y2 * i22
                z1 = (y1 - l21 * z2) * i11
                z0 = (y0 - l10 * z1 - l20 * z2) * i00
                K[i, c, l] = -z0
                K[i, 9 + c, l] = -z1
                K[i, 18 + c, l] = -z2
        for l in range(nl):
            l10 = ch[0, l]
            l20 = ch[1, l]
            l21 = ch[2, l]
            i00 = ch[3, l]
            i11 = ch[4, l]
            i22 = ch[5, l]
            y0 = hu[0, l] * i00
            y1 = (hu[1, l] - l10 * y0) * i11
            y2 = (hu[2, l] - l20 * y0 - l21 * y1) * i22
            z2 = y2 * i22
            z1 = (y1 - l21 * z2) * i11
            z0 = (y0 - l10 * z1 - l20 * z2) * i00
            kk[i, 0, l] = -z0
            kk[i, 1, l] = -z1
            kk[i, 2, l] = -z2
        if i == 0:
            break
        for r in range(9):  # Pn ← P A, every entry (the scalar kernel: the columns the upper triangle reads)
            o = 9 * r
            for l in range(nl):
                p0 = P[o, l]
                p1 = P[o + 1, l]
                p2 = P[o + 2, l]
                Pn[o, l] = p0 + a20 * p2
                Pn[o + 1, l] = a01 * p0 + p1 + a21 * p2
                Pn[o + 2, l] = p2
                p0 = P[o + 3, l]
                p1 = P[o + 4, l]
                p2 = P[o + 5, l]
                Pn[o + 3, l] = p0 + a20 * p2
                Pn[o + 4, l] = a01 * p0 + p1 + a21 * p2
                Pn[o + 5, l] = p2
                p0 = P[o + 6, l]
                p1 = P[o + 7, l]
                p2 = P[o + 8, l]
                Pn[o + 6, l] = p0 + a20 * p2
                Pn[o + 7, l] = a01 * p0 + p1 + a21 * p2
                Pn[o + 8, l] = p2
        # P ← Aᵀ Pn + 2Q + H_uxᵀ K (+ Hp[i−1] on the position entries), upper triangle, each entry by the scalar
        # kernel's operations in its order, and mirrored in the same loop
        for blk in range(0, 9, 3):
            for rr in range(3):
                r = blk + rr
                qd = Q2[r, r]
                for c in range(r, 9):
                    hp_on = rr == 0 and c % 3 == 0
                    hpi = 3 * (r // 3) + c // 3
                    o = 9 * r + c
                    om = 9 * c + r
                    if rr == 0:
                        for l in range(nl):
                            v = Pn[9 * blk + c, l] + a20 * Pn[9 * blk + 18 + c, l]
                            if c == r:
                                v += qd
                            v += (hux[r, l] * K[i, c, l] + hux[9 + r, l] * K[i, 9 + c, l]
                                  + hux[18 + r, l] * K[i, 18 + c, l])
                            if hp_on:
                                v += Hp[i - 1, hpi, l]
                            P[o, l] = v
                            P[om, l] = v
                    elif rr == 1:
                        for l in range(nl):
                            v = a01 * Pn[9 * blk + c, l] + Pn[9 * blk + 9 + c, l] + a21 * Pn[9 * blk + 18 + c, l]
                            if c == r:
                                v += qd
                            v += (hux[r, l] * K[i, c, l] + hux[9 + r, l] * K[i, 9 + c, l]
                                  + hux[18 + r, l] * K[i, 18 + c, l])
                            P[o, l] = v
                            P[om, l] = v
                    else:
                        for l in range(nl):
                            v = Pn[9 * blk + 18 + c, l]
                            if c == r:
                                v += qd
                            v += (hux[r, l] * K[i, c, l] + hux[9 + r, l] * K[i, 9 + c, l]
                                  + hux[18 + r, l] * K[i, 18 + c, l])
                            P[o, l] = v
                            P[om, l] = v
        for blk in range(0, 9, 3):
            for rr in range(3):
                r = blk + rr
                d0 = dyn[0, rr]
                d1 = dyn[1, rr]
                d2 = dyn[2, rr]
                for l in range(nl):
                    acc = rx[i - 1, r, l] + d0 * pc[blk, l] + d1 * pc[blk + 1, l] + d2 * pc[blk + 2, l]
                    acc += hux[r, l] * kk[i, 0, l] + hux[9 + r, l] * kk[i, 1, l] + hux[18 + r, l] * kk[i, 2, l]
                    p[r, l] = acc


@njit(**_BJIT)
def direction_lanes(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K, kk, Hp, P, Pn, pc, bp, hux,
                    p, huu, hu, ch):
    """:func:`fovmpc.solver.kernels.direction` (diagonal ``Q2``) on every lane.

    Shapes as :func:`evaluate_lanes`; outputs dU (N, 3, L), dX, dV (N, 9, L), the gains K (N, 27, L)
    (``K[i, 9k + c]`` is the scalar kernel's ``K[i, k, c]``), kk (N, 3, L); work Hp (N, 9, L), P, Pn (81, L),
    pc (9, L), bp, hux (27, L), p (9, L), huu (9, L), hu (3, L), ch (9, L) (the Cholesky factors).
    """
    n = dU.shape[0]
    m = G.shape[1]
    nl = dU.shape[2]
    for i in range(n):
        for l in range(nl):
            Hp[i, 0, l] = 0.0
            Hp[i, 1, l] = 0.0
            Hp[i, 2, l] = 0.0
            Hp[i, 3, l] = 0.0
            Hp[i, 4, l] = 0.0
            Hp[i, 5, l] = 0.0
            Hp[i, 6, l] = 0.0
            Hp[i, 7, l] = 0.0
            Hp[i, 8, l] = 0.0
        for j in range(m):
            g0 = G[i, j, 0]
            g1 = G[i, j, 1]
            g2 = G[i, j, 2]
            for l in range(nl):
                q = mu_x / (sx[i, j, l] * sx[i, j, l])
                ga = q * g0
                Hp[i, 0, l] += ga * g0
                Hp[i, 1, l] += ga * g1
                Hp[i, 2, l] += ga * g2
                ga = q * g1
                Hp[i, 3, l] += ga * g0
                Hp[i, 4, l] += ga * g1
                Hp[i, 5, l] += ga * g2
                ga = q * g2
                Hp[i, 6, l] += ga * g0
                Hp[i, 7, l] += ga * g1
                Hp[i, 8, l] += ga * g2
    for r in range(9):
        for c in range(9):
            qv = Q2[r, c]
            for l in range(nl):
                P[9 * r + c, l] = qv
    for a in range(3):
        for b in range(3):
            for l in range(nl):
                P[27 * a + 3 * b, l] += Hp[n - 1, 3 * a + b, l]
    for r in range(9):
        for l in range(nl):
            p[r, l] = rx[n - 1, r, l]
    if nl == _GEN_LANES:  # the generated stages (lanes_riccati): the same operations, in registers
        Pf = P.reshape(P.size)
        pf = p.reshape(p.size)
        rpf = rp.reshape(rp.size)
        ruf = ru.reshape(ru.size)
        slof = slo.reshape(slo.size)
        shif = shi.reshape(shi.size)
        Hpf = Hp.reshape(Hp.size)
        rxf = rx.reshape(rx.size)
        Kf = K.reshape(K.size)
        kkf = kk.reshape(kk.size)
        for i in range(n - 1, 0, -1):
            riccati_stage(i, Pf, pf, rpf, ruf, slof, shif, Hpf, rxf, Kf, kkf, dyn, Q2, R2, mu_u)
        riccati_stage_first(0, Pf, pf, rpf, ruf, slof, shif, Hpf, rxf, Kf, kkf, dyn, Q2, R2, mu_u)
    else:
        _backward(dyn, Q2, R2, mu_u, slo, shi, ru, rx, rp, K, kk, Hp, P, Pn, pc, bp, hux, p, huu, hu, ch)
    a01 = dyn[0, 1]
    a20 = dyn[2, 0]
    a21 = dyn[2, 1]
    # forward pass: δu_i = K_i δx_i + k_i, δx_{i+1} = A δx_i + B δu_i − r_p[i]
    for l in range(nl):
        dU[0, 0, l] = kk[0, 0, l]
        dU[0, 1, l] = kk[0, 1, l]
        dU[0, 2, l] = kk[0, 2, l]
    d30 = dyn[3, 0]
    d31 = dyn[3, 1]
    d32 = dyn[3, 2]
    for blk in range(0, 9, 3):
        ku = blk // 3
        for l in range(nl):
            u = dU[0, ku, l]
            dX[0, blk, l] = d30 * u - rp[0, blk, l]
            dX[0, blk + 1, l] = d31 * u - rp[0, blk + 1, l]
            dX[0, blk + 2, l] = d32 * u - rp[0, blk + 2, l]
    a00 = dyn[0, 0]
    a02 = dyn[0, 2]
    a10 = dyn[1, 0]
    a11 = dyn[1, 1]
    a12 = dyn[1, 2]
    a22 = dyn[2, 2]
    for i in range(1, n):
        for k in range(3):
            o = 9 * k
            for l in range(nl):
                dU[i, k, l] = (kk[i, k, l] + K[i, o, l] * dX[i - 1, 0, l] + K[i, o + 1, l] * dX[i - 1, 1, l]
                               + K[i, o + 2, l] * dX[i - 1, 2, l] + K[i, o + 3, l] * dX[i - 1, 3, l]
                               + K[i, o + 4, l] * dX[i - 1, 4, l] + K[i, o + 5, l] * dX[i - 1, 5, l]
                               + K[i, o + 6, l] * dX[i - 1, 6, l] + K[i, o + 7, l] * dX[i - 1, 7, l]
                               + K[i, o + 8, l] * dX[i - 1, 8, l])
        for blk in range(0, 9, 3):
            ku = blk // 3
            for l in range(nl):
                u = dU[i, ku, l]
                y0 = dX[i - 1, blk, l]
                y1 = dX[i - 1, blk + 1, l]
                y2 = dX[i - 1, blk + 2, l]
                acc = d30 * u - rp[i, blk, l]
                acc += a00 * y0 + a01 * y1 + a02 * y2
                dX[i, blk, l] = acc
                acc = d31 * u - rp[i, blk + 1, l]
                acc += a10 * y0 + a11 * y1 + a12 * y2
                dX[i, blk + 1, l] = acc
                acc = d32 * u - rp[i, blk + 2, l]
                acc += a20 * y0 + a21 * y1 + a22 * y2
                dX[i, blk + 2, l] = acc
    # multipliers
    for i in range(n - 1, -1, -1):
        for r in range(9):
            qd = Q2[r, r]
            if i + 1 < n:
                blk = 3 * (r // 3)
                rr = r - blk
                d0 = dyn[0, rr]
                d1 = dyn[1, rr]
                d2 = dyn[2, rr]
                for l in range(nl):
                    acc = -rx[i, r, l]
                    acc -= qd * dX[i, r, l]
                    acc += d0 * dV[i + 1, blk, l] + d1 * dV[i + 1, blk + 1, l] + d2 * dV[i + 1, blk + 2, l]
                    dV[i, r, l] = acc
            else:
                for l in range(nl):
                    acc = -rx[i, r, l]
                    acc -= qd * dX[i, r, l]
                    dV[i, r, l] = acc
        for a in range(3):
            for l in range(nl):
                dV[i, 3 * a, l] -= Hp[i, 3 * a, l] * dX[i, 0, l] + Hp[i, 3 * a + 1, l] * dX[i, 3, l] + Hp[
                    i, 3 * a + 2, l] * dX[i, 6, l]


# ---------------------------------------------------------------------------------------------
# Algorithm 1 on a stream of problems.

@njit(**_BJIT)
def _copy_flat(src, dst):
    """``dst[:] = src`` (1-D, not overlapping)."""
    for j in range(src.shape[0]):
        dst[j] = src[j]


@njit(**_JIT)
def _gather(k, l, X0, W, work, offs, x0b, wb, U, X, V):
    """Problem ``k``'s ``x0``, ``w`` and start ``(U, X, V)`` (its snapshot) into lane ``l``."""
    n = U.shape[0]
    for r in range(9):
        x0b[r, l] = X0[k, r]
    oU = offs[_O_UU]
    oX = offs[_O_XX]
    oV = offs[_O_VV]
    for i in range(n):
        for r in range(9):
            wb[i, r, l] = W[k, i, r]
        for c in range(3):
            U[i, c, l] = work[k, oU + 3 * i + c]
        for r in range(9):
            X[i, r, l] = work[k, oX + 9 * i + r]
            V[i, r, l] = work[k, oV + 9 * i + r]


@njit(**_JIT)
def _finish(l, tol, lane, it, bt, status, ndir, work, iwork, offs, U, X, V, K, res):
    """Lane ``l``'s solve is over: its status (:func:`fovmpc.solver.kernels.newton`'s rule), iterations,
    backtracks, ``‖ρ‖``, iterate and (when it took a Newton step) last gains into its problem; frees the lane."""
    k = lane[l]
    n = U.shape[0]
    r = res[0, l]
    st = status[l]
    if r <= tol:
        st = kn.S_SOLVED
    elif not math.isfinite(r):
        st = kn.S_NON_FINITE
    oo = offs[_O_OUT]
    iwork[k, oo + kn.O_STATUS] = st
    iwork[k, oo + kn.O_ITER] = it[l]
    iwork[k, oo + kn.O_BACKTRACK] = bt[l]
    work[k, offs[_O_RES]] = r
    oU = offs[_O_UU]
    oX = offs[_O_XX]
    oV = offs[_O_VV]
    for i in range(n):
        for c in range(3):
            work[k, oU + 3 * i + c] = U[i, c, l]
        for q in range(9):
            work[k, oX + 9 * i + q] = X[i, q, l]
            work[k, oV + 9 * i + q] = V[i, q, l]
    if ndir[l] > 0:
        oK = offs[_O_K]
        for i in range(n):
            for j in range(27):
                work[k, oK + 27 * i + j] = K[i, j, l]
    lane[l] = -1


@njit(**_JIT)
def newton_lanes(queue, nq, X0, W, work, iwork, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, offs, fb, lo, ib):
    """Algorithm 1 (:func:`fovmpc.solver.kernels.newton`, ``MODE_FEASIBLE``, diagonal weights) on the problems
    ``queue[:nq]``, L at a time on the lanes of the block workspace ``fb`` (segment offsets ``lo``, integers
    ``ib`` (7·L,), :class:`LaneWorkspace`).

    Each problem ``k`` starts from its snapshot's ``(U, X, V)`` (where :func:`fovmpc.solver.kernels.prepare`
    or phase I left it) with ``x0 = X0[k]`` (K, 9) and ``w = W[k]`` (K, N, 9); its result goes where the
    scalar kernel writes it: the snapshot's ``U, X, V`` and ``res``, ``out_i``'s status, iterations and
    backtracks, and the workspace's gains ``K`` (only when the solve took a Newton step). ``work``, ``iwork``:
    the K problems' stacked groups, ``offs`` their segment offsets (:func:`offsets_of`); the problem data
    (``dyn`` … ``lin``, ``par``, ``ipar``) is shared.
    """
    n = W.shape[1]
    nl = ib.shape[0] // len(_LI)
    x0b = _b2(fb, lo, _X0, nl)
    wb = _b3(fb, lo, _W, n, nl)
    U = _b3(fb, lo, _U, n, nl)
    X = _b3(fb, lo, _XX, n, nl)
    V = _b3(fb, lo, _V, n, nl)
    ru = _b3(fb, lo, _RU, n, nl)
    rx = _b3(fb, lo, _RX, n, nl)
    rp = _b3(fb, lo, _RP, n, nl)
    slo = _b3(fb, lo, _SLO, n, nl)
    shi = _b3(fb, lo, _SHI, n, nl)
    sx = _b3(fb, lo, _SX, n, nl)
    tU = _b3(fb, lo, _TU, n, nl)
    tX = _b3(fb, lo, _TX, n, nl)
    tV = _b3(fb, lo, _TV, n, nl)
    tru = _b3(fb, lo, _TRU, n, nl)
    trx = _b3(fb, lo, _TRX, n, nl)
    trp = _b3(fb, lo, _TRP, n, nl)
    tslo = _b3(fb, lo, _TSLO, n, nl)
    tshi = _b3(fb, lo, _TSHI, n, nl)
    tsx = _b3(fb, lo, _TSX, n, nl)
    dU = _b3(fb, lo, _DU, n, nl)
    dX = _b3(fb, lo, _DX, n, nl)
    dV = _b3(fb, lo, _DV, n, nl)
    K = _b3(fb, lo, _K, n, nl)
    kk = _b3(fb, lo, _KK, n, nl)
    Hp = _b3(fb, lo, _HP, n, nl)
    P = _b2(fb, lo, _P, nl)
    Pn = _b2(fb, lo, _PN, nl)
    pc = _b2(fb, lo, _PC, nl)
    bp = _b2(fb, lo, _BP, nl)
    hux = _b2(fb, lo, _HUX, nl)
    p = _b2(fb, lo, _PP, nl)
    huu = _b2(fb, lo, _HUU, nl)
    hu = _b2(fb, lo, _HU, nl)
    ch = _b2(fb, lo, _CH, nl)
    acc = _b2(fb, lo, _ACC, nl)
    res = _b2(fb, lo, _RES, nl)
    tres = _b2(fb, lo, _TRES, nl)
    d = _b2(fb, lo, _D, nl)
    ok = _b2(fb, lo, _OK, nl)
    cur = fb[lo[_U] : lo[_TU]]  # the iterate's segments U … sx, flat
    trl = fb[lo[_TU] : lo[_TU] + (lo[_TU] - lo[_U])]  # the trial's tU … tsx, the same shapes
    lane = ib[0:nl]
    it = ib[nl : 2 * nl]
    bt = ib[2 * nl : 3 * nl]
    nb = ib[3 * nl : 4 * nl]
    phase = ib[4 * nl : 5 * nl]
    status = ib[5 * nl : 6 * nl]
    ndir = ib[6 * nl : 7 * nl]

    mu_x = par[kn.P_MU_X]
    mu_u = par[kn.P_MU_U]
    tol = par[kn.P_TOL]
    alpha = par[kn.P_ALPHA]
    beta = par[kn.P_BETA]
    max_iter = ipar[kn.I_MAX_ITER]
    max_bt = ipar[kn.I_MAX_BACKTRACK]
    if tol <= 0.0:
        tol = kn.RESIDUAL_FLOOR
    for l in range(nl):
        lane[l] = -1
        d[0, l] = 1.0
    head = 0
    while True:
        filled = False
        for l in range(nl):
            if lane[l] < 0 and head < nq:
                k = queue[head]
                head += 1
                _gather(k, l, X0, W, work, offs, x0b, wb, U, X, V)
                lane[l] = k
                it[l] = 0
                bt[l] = 0
                status[l] = kn.S_MAX_ITER
                ndir[l] = 0
                filled = True
        if filled:  # the new lanes' residuals (the others' again: the same bits)
            evaluate_lanes(x0b, wb, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, res,
                           acc)
        nact = 0
        freed = False
        for l in range(nl):
            if lane[l] >= 0:
                if not (res[0, l] > tol) or it[l] >= max_iter:
                    _finish(l, tol, lane, it, bt, status, ndir, work, iwork, offs, U, X, V, K, res)
                    freed = True
                else:
                    nact += 1
        if freed and head < nq:
            continue
        if nact == 0:
            if head >= nq:
                break
            continue
        direction_lanes(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K, kk, Hp, P, Pn, pc, bp,
                        hux, p, huu, hu, ch)
        for l in range(nl):
            d[0, l] = 1.0
            nb[l] = 0
            if lane[l] >= 0:
                ndir[l] += 1
                phase[l] = _CUT
            else:
                phase[l] = _IDLE
        trial_lanes(U, X, V, dU, dX, dV, d, tU, tX, tV)
        while True:  # the line search of every active lane, until each has accepted or stalled
            cutting = False
            for l in range(nl):
                if phase[l] == _CUT:
                    cutting = True
            if cutting:  # first cut the step until the trial is strictly inside (Wang & Boyd)
                inside_lanes(tU, tX, G, bx, ubox, ok)
                for l in range(nl):
                    if phase[l] == _CUT:
                        if ok[0, l] != 0.0:
                            phase[l] = _EVAL
                        else:
                            d[0, l] *= beta
                            nb[l] += 1
                            if nb[l] > max_bt:
                                phase[l] = _STALL_CUT
            need = False
            for l in range(nl):
                if phase[l] == _EVAL or phase[l] == _BACK:
                    need = True
            if need:
                evaluate_lanes(x0b, wb, tU, tX, tV, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, tru, trx, trp, tslo,
                               tshi, tsx, tres, acc)
                for l in range(nl):
                    if phase[l] == _EVAL or phase[l] == _BACK:
                        if tres[0, l] > (1.0 - alpha * d[0, l]) * res[0, l]:
                            d[0, l] *= beta
                            nb[l] += 1
                            phase[l] = _STALL_BACK if nb[l] > max_bt else _BACK
                        else:
                            phase[l] = _ACCEPT
            searching = False
            for l in range(nl):
                if phase[l] == _CUT or phase[l] == _BACK:
                    searching = True
            if not searching:
                break
            trial_lanes(U, X, V, dU, dX, dV, d, tU, tX, tV)
        # finish the stalled lanes (from their iterate), then accept the others' trials: every lane still
        # running accepted, so the trial's segments are copied over the iterate's whole (the free lanes'
        # contents do not matter)
        for l in range(nl):
            if phase[l] == _STALL_CUT or phase[l] == _STALL_BACK:
                if phase[l] == _STALL_BACK:
                    bt[l] += nb[l]
                status[l] = kn.S_STALLED
                _finish(l, tol, lane, it, bt, status, ndir, work, iwork, offs, U, X, V, K, res)
            elif phase[l] == _ACCEPT:
                res[0, l] = tres[0, l]
                it[l] += 1
                bt[l] += nb[l]
        _copy_flat(trl, cur)


# ---------------------------------------------------------------------------------------------
# The closed-loop step around the solve, per problem (kernels.step_arrays, split at its Newton call).

@njit(**_JIT)
def _finite(x0, w):
    for r in range(x0.shape[0]):
        if not math.isfinite(x0[r]):
            return False
    for i in range(w.shape[0]):
        for r in range(w.shape[1]):
            if not math.isfinite(w[i, r]):
                return False
    return True


@njit(**_JIT)
def data_views(data, ipar, offs, n):
    """The shared problem's segments: hover, uin, dyn, Kfb, Q2, R2, the active rows G (N, m, 3), bx (N, m),
    ubox, lin, lpA, lpsl."""
    mr = kn.rows_of(data, n)
    ma = mr - ipar[kn.I_XMAX] + ipar[kn.I_XROWS]
    return (data[offs[_O_HOVER] : offs[_O_HOVER] + 3], kn.view2(data, offs[_O_UIN], 2, 3),
            kn.view2(data, offs[_O_DYN], 4, 3), kn.view2(data, offs[_O_KFB], 3, 9), kn.view2(data, offs[_O_Q2], 9, 9),
            kn.view2(data, offs[_O_R2], 3, 3), kn.view3(data, offs[_O_G], n, ma, 3), kn.view2(data, offs[_O_BX], n, ma),
            kn.view2(data, offs[_O_UBOX], 2, 3), kn.view2(data, offs[_O_LIN], n, 6), kn.view2(data, offs[_O_LPA], 9, 9),
            data[offs[_O_LPSL] : offs[_O_LPSL] + n])


@njit(**_JIT)
def lane_pre(x0, w, wk, iwk, st, ist, data, par, ipar, offs):
    """The closed-loop step of one problem up to its Newton solve (:func:`fovmpc.solver.kernels.step_arrays`
    before its ``newton`` call, on the problem's groups ``wk``, ``iwk``, ``st``, ``ist`` (one row of the
    stacked ones) and the shared ``data``, ``par``, ``ipar``): the warm start shifted and tracked, phase I
    when it is needed and runs in the kernel. Returns ``(code, recovery)``: :data:`PRE_NEWTON` (the start is
    in the snapshot's ``U, X, V``), :data:`PRE_NO_NEWTON` (phase I found no strictly feasible start; the status
    is set) or :data:`PRE_HAND_BACK` (``out_i``'s status < 0: the caller finishes the step), and whether the
    step flies the recovery plan (phase I solved, not strictly feasible)."""
    n = w.shape[0]
    hover, uin, dyn, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = data_views(data, ipar, offs, n)
    U = kn.view2(wk, offs[_O_UU], n, 3)
    X = kn.view2(wk, offs[_O_XX], n, 9)
    V = kn.view2(wk, offs[_O_VV], n, 9)
    GU = kn.view2(st, offs[_O_GU], n, 3)
    GX = kn.view2(st, offs[_O_GX], n, 9)
    GX0 = st[offs[_O_GX0] : offs[_O_GX0] + 9]
    SU = kn.view2(st, offs[_O_SU], n, 3)
    SX = kn.view2(st, offs[_O_SX], n, 9)
    SX0 = st[offs[_O_SX0] : offs[_O_SX0] + 9]
    SK = kn.view3(st, offs[_O_SK], n, 3, 9)
    GK = kn.view3(st, offs[_O_GK], n, 3, 9)
    mem = ist[offs[_O_MEM] : offs[_O_MEM] + L.N_MEM]
    iw = iwk[offs[_O_IW] : offs[_O_IW] + 1]
    out_i = iwk[offs[_O_OUT] : offs[_O_OUT] + 4]
    Usim = kn.view2(wk, offs[_O_USIM], n, 3)
    Xsim = kn.view2(wk, offs[_O_XSIM], n, 9)
    paper = ipar[kn.I_MODE] == kn.MODE_PAPER
    iw[0] = 0
    if mem[kn.M_PENDING] == 1:
        if not _finite(x0, w):
            out_i[kn.O_STATUS] = kn.S_INVALID_INPUT
            return PRE_HAND_BACK, False
        kn.shift_guess(par[kn.P_SHIFT], SU, SX, SX0, GU, GX, GX0)
        if ipar[kn.I_WARM] == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1:
            kn.shift_gains(par[kn.P_SHIFT], SK, GK)
        mem[kn.M_PENDING] = 0
    use_gk = ipar[kn.I_WARM] == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1
    code = kn.prepare(x0, w, U, X, V, GU, GX, GX0, mem[kn.M_HAS_GUESS] == 1, hover, uin, dyn, Kfb, GK, use_gk, G, bx,
                      ubox, paper, Usim, Xsim)
    if code == kn.S_NEED_PHASE1 and ipar[kn.I_PHASE1] == 1:
        iw[0] = 1
        lpfw = wk[offs[_O_LPFW] :]
        lpU = kn.view2(wk, offs[_O_LPU], n, 3)
        lpoi = iwk[offs[_O_LPOI] : offs[_O_LPOI] + 2]
        lpof = wk[offs[_O_LPOF] : offs[_O_LPOF] + 2]
        feasible, solved = kn.phase_one(x0, w, U, X, dyn, G, bx, ubox, par[kn.P_TMAX], ipar[kn.I_LP_ITER],
                                        ipar[kn.I_LP_WARM], lpA, lpsl, lpfw, lpU, lpoi, lpof)
        recovery = solved and not feasible
        if feasible:
            return PRE_NEWTON, recovery
        out_i[kn.O_STATUS] = kn.S_INFEASIBLE
        out_i[kn.O_ITER] = 0
        out_i[kn.O_BACKTRACK] = 0
        wk[offs[_O_RES]] = _NAN
        return PRE_NO_NEWTON, recovery
    if code != 0:
        out_i[kn.O_STATUS] = code
        return PRE_HAND_BACK, False
    return PRE_NEWTON, False


@njit(**_JIT)
def lane_post(x0, wk, iwk, st, ist, data, par, ipar, offs, n, recovery):
    """The closed-loop step of one problem after its solve: the restart mechanism
    (:func:`fovmpc.solver.kernels.restart_update`, with the gains the solve left in the workspace) and the
    recovery plan, as :func:`fovmpc.solver.kernels.step_arrays` ends."""
    hover, uin, dyn, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = data_views(data, ipar, offs, n)
    U = kn.view2(wk, offs[_O_UU], n, 3)
    X = kn.view2(wk, offs[_O_XX], n, 9)
    SU = kn.view2(st, offs[_O_SU], n, 3)
    SX = kn.view2(st, offs[_O_SX], n, 9)
    SX0 = st[offs[_O_SX0] : offs[_O_SX0] + 9]
    PLAN = kn.view2(st, offs[_O_PLAN], n, 3)
    SK = kn.view3(st, offs[_O_SK], n, 3, 9)
    K = kn.view3(wk, offs[_O_K], n, 3, 9)
    mem = ist[offs[_O_MEM] : offs[_O_MEM] + L.N_MEM]
    fmem = st[offs[_O_FMEM] : offs[_O_FMEM] + L.N_FMEM]
    out_i = iwk[offs[_O_OUT] : offs[_O_OUT] + 4]
    u_out = wk[offs[_O_U] : offs[_O_U] + 3]
    out_i[3] = kn.restart_update(out_i[kn.O_STATUS], x0, U, X, par[kn.P_TOL] == 0.0, ipar[kn.I_RESTART] == 1,
                                 par[kn.P_SHIFT], G, bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem, u_out, K, SK)
    if recovery and ipar[kn.I_RECOVERY] == 1:
        for k in range(3):
            u_out[k] = U[0, k]
        out_i[3] = kn.R_RECOVERY


@njit(**_JIT)
def control_lanes(X0, W, active, work, iwork, state, istate, data, par, ipar, offs, fb, lo, ib, queue, flags):
    """One closed-loop step of each active problem ``k`` (``active[k]``), the Newton solves on lanes:
    :func:`fovmpc.solver.batch.control_batch`'s step (:func:`fovmpc.solver.kernels.control_step` on row ``k``
    of the stacked groups) as :func:`lane_pre`, :func:`newton_lanes` over the problems that need a solve,
    :func:`lane_post`. Shapes as ``control_batch``'s, then the offsets ``offs`` (:func:`offsets_of`), the
    block workspace ``fb``, ``lo``, ``ib`` (:class:`LaneWorkspace`), ``queue`` (≥ K,) and ``flags`` (2, K) int
    work. A problem whose status is negative afterwards needs the caller (phase I or invalid input)."""
    K = X0.shape[0]
    n = W.shape[1]
    nq = 0
    for k in range(K):
        flags[0, k] = PRE_HAND_BACK
        if active[k]:
            code, rec = lane_pre(X0[k], W[k], work[k], iwork[k], state[k], istate[k], data, par, ipar, offs)
            flags[0, k] = code
            flags[1, k] = 1 if rec else 0
            if code == PRE_NEWTON:
                queue[nq] = k
                nq += 1
    hover, uin, dyn, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = data_views(data, ipar, offs, n)
    newton_lanes(queue, nq, X0, W, work, iwork, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, offs, fb, lo, ib)
    for k in range(K):
        if flags[0, k] != PRE_HAND_BACK:
            lane_post(X0[k], work[k], iwork[k], state[k], istate[k], data, par, ipar, offs, n, flags[1, k] == 1)


# ---------------------------------------------------------------------------------------------
# The batch on lanes.

class LanesMPC(BatchedMPC):
    """:class:`~fovmpc.solver.batch.BatchedMPC` whose Newton solves run on lanes (:func:`control_lanes`):
    the same K problems, buffers, properties and results (to 1e-12: the lanes' arithmetic is the scalar
    kernel's, up to the placement of fused multiply-adds; iteration counts, statuses and fallbacks equal).

    A configuration the lanes do not implement (:func:`lanes_supported`: the paper's line search,
    non-diagonal weights) runs :class:`BatchedMPC`'s path unchanged.

    Parameters
    ----------
    config : MPCConfig
    K : int
        Number of problems (≥ 1).
    backend : {"numba", "numpy"}
        ``"numpy"``: the NumPy twin (:func:`control_lanes_numpy`).
    lanes : int
        Lanes per block (≥ 1). The default, :data:`fovmpc.solver.lanes_riccati.LANES` (32), is the width whose
        Riccati stage is generated straight-line code (the fastest; other widths run the loop-per-formula
        stage, and below 16 LLVM's vector loops are too long for the lane loops, which then run scalar:
        docs/performance.md, "Batched across lanes").
    """

    def __init__(self, config: MPCConfig | None, K: int, backend: Literal["numba", "numpy"] = "numba",
                 lanes: int = _GEN_LANES) -> None:
        super().__init__(config, K, backend=backend)
        self.lanes = positive_int("lanes", lanes)
        self.offsets = offsets_of(self.layout)
        ipar = self.template.problem.ipar
        #: the block workspace (the field-of-view rows: a batch step has no extra rows)
        self.workspace = LaneWorkspace(self.N, self.layout.rows, self.lanes)
        self.workspace.ensure_queue(self.K)
        self._flags = np.zeros((2, self.K), dtype=np.int64)

    @property
    def unsupported(self) -> str | None:
        """Why this configuration runs BatchedMPC's path instead of the lanes (None: it runs on lanes)."""
        return lanes_supported(self.template.problem.ipar)

    def step_arrays(self, X0: F, W: F, active: NDArray[np.bool_], W1: F | None = None) -> None:
        """:meth:`BatchedMPC.step_arrays` with the solves on lanes (or BatchedMPC's own, see :attr:`unsupported`)."""
        self.prepare_step()
        if self.unsupported is not None:
            super().step_arrays(X0, W, active, W1)
            return
        ws = self.workspace
        args = (X0, W, active, *self.buffers, *self.template.problem, self.offsets, ws.fbuf, ws.offsets, ws.ibuf,
                ws.queue, self._flags)
        if self.backend == "numba":
            control_lanes(*args)
        else:
            control_lanes_numpy(*args)
        self.finish(X0, W, active, W1)


# ---------------------------------------------------------------------------------------------
# The NumPy twins.

def _np_data(data: F, ipar: I64, offs: I64, n: int) -> tuple[F, ...]:
    """Twin of :func:`data_views`."""
    c = L.DATA_OFF[-1]
    mr = (data.shape[0] - c[0] * n - c[2]) // (c[1] * n)
    ma = mr - int(ipar[kn.I_XMAX]) + int(ipar[kn.I_XROWS])

    def v(j: int, *shape: int) -> F:
        o = int(offs[j])
        return data[o : o + math.prod(shape)].reshape(shape)

    return (v(_O_HOVER, 3), v(_O_UIN, 2, 3), v(_O_DYN, 4, 3), v(_O_KFB, 3, 9), v(_O_Q2, 9, 9), v(_O_R2, 3, 3),
            v(_O_G, n, ma, 3), v(_O_BX, n, ma), v(_O_UBOX, 2, 3), v(_O_LIN, n, 6), v(_O_LPA, 9, 9), v(_O_LPSL, n))


def _seg(buf: NDArray, offs: I64, j: int, *shape: int) -> NDArray:
    o = int(offs[j])
    return buf[o : o + math.prod(shape)].reshape(shape)


def newton_lanes_numpy(queue: I64, nq: int, X0: F, W: F, work: F, iwork: I64, dyn: F, Q2: F, R2: F, G: F, bx: F,
                       ubox: F, lin: F, par: F, ipar: I64, offs: I64, lanes: int) -> None:
    """Twin of :func:`newton_lanes` on ``lanes`` lanes: the same per-lane state machine (refill, direction,
    strictly-inside cut, residual backtracking, acceptance) with NumPy operations over the lane axis (the
    lanes' arrays lane-first here) and the reference twins' per-lane residual and Riccati step
    (:func:`fovmpc.solver.reference.evaluate`, :func:`~fovmpc.solver.reference.direction`)."""
    n, m, nl = W.shape[1], G.shape[1], int(lanes)
    mu_x, mu_u, tol, alpha, beta = (float(par[j]) for j in (kn.P_MU_X, kn.P_MU_U, kn.P_TOL, kn.P_ALPHA, kn.P_BETA))
    max_iter, max_bt = int(ipar[kn.I_MAX_ITER]), int(ipar[kn.I_MAX_BACKTRACK])
    if tol <= 0.0:
        tol = kn.RESIDUAL_FLOOR
    x0b, wb = np.zeros((nl, 9)), np.zeros((nl, n, 9))
    U, X, V = np.zeros((nl, n, 3)), np.zeros((nl, n, 9)), np.zeros((nl, n, 9))
    dU, dX, dV, K = np.zeros((nl, n, 3)), np.zeros((nl, n, 9)), np.zeros((nl, n, 9)), np.zeros((nl, n, 3, 9))
    shapes = ((n, 3), (n, 9), (n, 9), (n, 3), (n, 3), (n, m))
    cur = [np.zeros((nl, *sh)) for sh in shapes]  # ru, rx, rp, slo, shi, sx
    res = np.zeros(nl)
    lane = np.full(nl, -1)
    it, bt, status, ndir = (np.zeros(nl, dtype=np.int64) for _ in range(4))

    def evaluate(u: F, x: F, v: F, lanes_on: NDArray[np.bool_], out: list[F], r: F) -> None:
        for l in np.flatnonzero(lanes_on):
            r[l] = ref.evaluate(x0b[l], wb[l], u[l], x[l], v[l], dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u,
                                *(b[l] for b in out))

    def inside(u: F, x: F) -> NDArray[np.bool_]:
        ok_u = ((u - ubox[0] > 0.0) & (ubox[1] - u > 0.0)).all(axis=(1, 2))
        s = bx[None] - np.einsum("ijk,lik->lij", G, x[:, :, [0, 3, 6]])
        return ok_u & (s > 0.0).all(axis=(1, 2))

    def finish(l: int) -> None:
        k = int(lane[l])
        r = res[l]
        st = kn.S_SOLVED if r <= tol else kn.S_NON_FINITE if not math.isfinite(r) else int(status[l])
        out = _seg(iwork[k], offs, _O_OUT, 4)
        out[kn.O_STATUS], out[kn.O_ITER], out[kn.O_BACKTRACK] = st, it[l], bt[l]
        work[k, int(offs[_O_RES])] = r
        _seg(work[k], offs, _O_UU, n, 3)[:] = U[l]
        _seg(work[k], offs, _O_XX, n, 9)[:] = X[l]
        _seg(work[k], offs, _O_VV, n, 9)[:] = V[l]
        if ndir[l] > 0:
            _seg(work[k], offs, _O_K, n, 3, 9)[:] = K[l]
        lane[l] = -1

    head = 0
    while True:
        fresh = np.zeros(nl, dtype=bool)
        for l in range(nl):
            if lane[l] < 0 and head < nq:
                k = int(queue[head])
                head += 1
                x0b[l], wb[l] = X0[k], W[k]
                U[l] = _seg(work[k], offs, _O_UU, n, 3)
                X[l] = _seg(work[k], offs, _O_XX, n, 9)
                V[l] = _seg(work[k], offs, _O_VV, n, 9)
                lane[l], it[l], bt[l], status[l], ndir[l] = k, 0, 0, kn.S_MAX_ITER, 0
                fresh[l] = True
        evaluate(U, X, V, fresh, cur, res)
        freed = False
        for l in np.flatnonzero(lane >= 0):
            if not (res[l] > tol) or it[l] >= max_iter:
                finish(l)
                freed = True
        if freed and head < nq:
            continue
        act = lane >= 0
        if not act.any():
            if head >= nq:
                break
            continue
        for l in np.flatnonzero(act):
            ref.direction(dyn, Q2, R2, G, mu_x, mu_u, cur[3][l], cur[4][l], cur[5][l], cur[0][l], cur[1][l],
                          cur[2][l], dU[l], dX[l], dV[l], K[l])
        ndir[act] += 1
        d = np.ones(nl)
        nb = np.zeros(nl, dtype=np.int64)
        phase = np.where(act, _CUT, _IDLE)
        trial = [np.zeros((nl, *sh)) for sh in shapes]
        tres = np.zeros(nl)

        def point() -> tuple[F, F, F]:
            return U + d[:, None, None] * dU, X + d[:, None, None] * dX, V + d[:, None, None] * dV

        tU, tX, tV = point()
        while True:
            cut = phase == _CUT
            if cut.any():
                ok = inside(tU, tX)
                phase[cut & ok] = _EVAL
                bad = cut & ~ok
                d[bad] *= beta
                nb[bad] += 1
                phase[bad & (nb > max_bt)] = _STALL_CUT
            ev = (phase == _EVAL) | (phase == _BACK)
            if ev.any():
                evaluate(tU, tX, tV, ev, trial, tres)
                with np.errstate(invalid="ignore"):
                    worse = ev & (tres > (1.0 - alpha * d) * res)
                d[worse] *= beta
                nb[worse] += 1
                phase[worse] = np.where(nb[worse] > max_bt, _STALL_BACK, _BACK)
                phase[ev & ~worse] = _ACCEPT
            if not ((phase == _CUT) | (phase == _BACK)).any():
                break
            tU, tX, tV = point()
        for l in range(nl):
            if phase[l] in (_STALL_CUT, _STALL_BACK):
                if phase[l] == _STALL_BACK:
                    bt[l] += nb[l]
                status[l] = kn.S_STALLED
                finish(l)
        acc = phase == _ACCEPT
        res[acc] = tres[acc]
        it[acc] += 1
        bt[acc] += nb[acc]
        U[acc], X[acc], V[acc] = tU[acc], tX[acc], tV[acc]
        for c, t in zip(cur, trial):
            c[acc] = t[acc]


def _np_pre(x0: F, w: F, wk: F, iwk: I64, st: F, ist: I64, data: F, par: F, ipar: I64,
            offs: I64) -> tuple[int, bool]:
    """Twin of :func:`lane_pre`."""
    n = w.shape[0]
    hover, uin, dyn, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = _np_data(data, ipar, offs, n)
    U, X, V = _seg(wk, offs, _O_UU, n, 3), _seg(wk, offs, _O_XX, n, 9), _seg(wk, offs, _O_VV, n, 9)
    GU, GX, GX0 = _seg(st, offs, _O_GU, n, 3), _seg(st, offs, _O_GX, n, 9), _seg(st, offs, _O_GX0, 9)
    SU, SX, SX0 = _seg(st, offs, _O_SU, n, 3), _seg(st, offs, _O_SX, n, 9), _seg(st, offs, _O_SX0, 9)
    SK, GK = _seg(st, offs, _O_SK, n, 3, 9), _seg(st, offs, _O_GK, n, 3, 9)
    mem = _seg(ist, offs, _O_MEM, L.N_MEM)
    iw, out_i = _seg(iwk, offs, _O_IW, 1), _seg(iwk, offs, _O_OUT, 4)
    paper = int(ipar[kn.I_MODE]) == kn.MODE_PAPER
    iw[0] = 0
    if mem[kn.M_PENDING] == 1:
        if not (np.isfinite(x0).all() and np.isfinite(w).all()):
            out_i[kn.O_STATUS] = kn.S_INVALID_INPUT
            return PRE_HAND_BACK, False
        ref.shift_guess(float(par[kn.P_SHIFT]), SU, SX, SX0, GU, GX, GX0)
        if int(ipar[kn.I_WARM]) == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1:
            ref.shift_gains(float(par[kn.P_SHIFT]), SK, GK)
        mem[kn.M_PENDING] = 0
    use_gk = int(ipar[kn.I_WARM]) == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1
    code = ref.prepare(x0, w, U, X, V, GU, GX, GX0, mem[kn.M_HAS_GUESS] == 1, hover, uin, dyn, Kfb, GK, use_gk, G,
                       bx, ubox, paper, _seg(wk, offs, _O_USIM, n, 3), _seg(wk, offs, _O_XSIM, n, 9))
    if code == kn.S_NEED_PHASE1 and int(ipar[kn.I_PHASE1]) == 1:
        iw[0] = 1
        lpfw = wk[int(offs[_O_LPFW]) :]
        feasible, solved = ref.phase_one(x0, w, U, X, dyn, G, bx, ubox, float(par[kn.P_TMAX]),
                                         int(ipar[kn.I_LP_ITER]), int(ipar[kn.I_LP_WARM]), lpA, lpsl, lpfw,
                                         _seg(wk, offs, _O_LPU, n, 3), _seg(iwk, offs, _O_LPOI, 2),
                                         _seg(wk, offs, _O_LPOF, 2))
        recovery = bool(solved and not feasible)
        if feasible:
            return PRE_NEWTON, recovery
        out_i[kn.O_STATUS], out_i[kn.O_ITER], out_i[kn.O_BACKTRACK] = kn.S_INFEASIBLE, 0, 0
        wk[int(offs[_O_RES])] = np.nan
        return PRE_NO_NEWTON, recovery
    if code != 0:
        out_i[kn.O_STATUS] = code
        return PRE_HAND_BACK, False
    return PRE_NEWTON, False


def _np_post(x0: F, wk: F, iwk: I64, st: F, ist: I64, data: F, par: F, ipar: I64, offs: I64, n: int,
             recovery: bool) -> None:
    """Twin of :func:`lane_post`."""
    hover, uin, dyn, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = _np_data(data, ipar, offs, n)
    U, X = _seg(wk, offs, _O_UU, n, 3), _seg(wk, offs, _O_XX, n, 9)
    out_i, u_out = _seg(iwk, offs, _O_OUT, 4), _seg(wk, offs, _O_U, 3)
    out_i[3] = ref.restart_update(int(out_i[kn.O_STATUS]), x0, U, X, par[kn.P_TOL] == 0.0,
                                  ipar[kn.I_RESTART] == 1, float(par[kn.P_SHIFT]), G, bx, ubox, hover,
                                  _seg(st, offs, _O_SU, n, 3), _seg(st, offs, _O_SX, n, 9), _seg(st, offs, _O_SX0, 9),
                                  _seg(st, offs, _O_PLAN, n, 3), _seg(ist, offs, _O_MEM, L.N_MEM),
                                  _seg(st, offs, _O_FMEM, L.N_FMEM), u_out, _seg(wk, offs, _O_K, n, 3, 9),
                                  _seg(st, offs, _O_SK, n, 3, 9))
    if recovery and int(ipar[kn.I_RECOVERY]) == 1:
        u_out[:] = U[0]
        out_i[3] = kn.R_RECOVERY


def control_lanes_numpy(X0: F, W: F, active: NDArray[np.bool_], work: F, iwork: I64, state: F, istate: I64,
                        data: F, par: F, ipar: I64, offs: I64, fb: F, lo: I64, ib: I64, queue: I64,
                        flags: I64) -> None:
    """Twin of :func:`control_lanes` (the same arguments; the block workspace ``fb``, ``lo`` is not used, its
    lane count is ``len(ib) / 7``)."""
    K, n = X0.shape[0], W.shape[1]
    nq = 0
    for k in range(K):
        flags[0, k] = PRE_HAND_BACK
        if active[k]:
            code, rec = _np_pre(X0[k], W[k], work[k], iwork[k], state[k], istate[k], data, par, ipar, offs)
            flags[0, k], flags[1, k] = code, int(rec)
            if code == PRE_NEWTON:
                queue[nq] = k
                nq += 1
    hover, uin, dyn, Kfb, Q2, R2, G, bx, ubox, lin, lpA, lpsl = _np_data(data, ipar, offs, n)
    newton_lanes_numpy(queue, nq, X0, W, work, iwork, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, offs,
                       ib.shape[0] // len(_LI))
    for k in range(K):
        if flags[0, k] != PRE_HAND_BACK:
            _np_post(X0[k], work[k], iwork[k], state[k], istate[k], data, par, ipar, offs, n, flags[1, k] == 1)
