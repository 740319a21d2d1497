"""Numba kernels of Algorithm 1 (infeasible start Newton on the barrier MPC problem).

Arrays in, arrays out; no allocation, logging or dict look-ups inside. Each kernel has a plain NumPy
twin in :mod:`fovmpc.solver.reference`, and the tests check that they agree.

Notation (docs/design.md §1, §2). Stage ``i = 0 … N−1`` holds the input ``u_i`` (row ``i`` of ``U``), the
state ``x_{i+1}`` (row ``i`` of ``X``) and the multiplier ``ν_i`` of the dynamics row
``x_{i+1} − A x_i − B u_i − ω_i = 0`` (``x_0`` given). Residuals::

    r_u[i] = 2R u_i + μ_u (1/(u_hi − u_i) − 1/(u_i − u_lo)) − Bᵀ ν_i + c_u[i]
    r_x[i] = 2Q x_{i+1} + μ_x Gᵢᵀ (1/s_i) + ν_i − Aᵀ ν_{i+1} + c_p[i]      (ν_N = 0)
    r_p[i] = x_{i+1} − A x_i − B u_i − ω_i                          (w (N, 9): ω_i in row i)
    s_i    = b_i − G_i p_{i+1}                                      (p = position error e_x, e_y, e_z)

``c = lin`` (N, 6) is a constant linear term of the objective per stage, ``c_u`` in columns 0–2 and
``c_p`` (on the position errors) in 3–5: zero for the paper's barrier, ``−∇B(reference)`` for the
recentred barrier of Wills & Heath (2004), plus the per-stage input target's ``−2R u_ref,i`` and its
recentring (:func:`set_input_target`). It changes the gradient only, never the Hessian.

The barrier is undefined outside its domain: wherever a slack is ≤ 0, the gradient evaluates to NaN,
so the residual norm is NaN (never the silent extension 1/s for s ≤ 0).

Structure used: ``A_d = blkdiag(a, a, a)``, ``B_d = blkdiag(b, b, b)`` (``dyn`` holds ``a`` in rows 0–2
and ``b`` in row 3); the state barrier touches only the three position errors (``G`` is m×3 per stage),
the input barrier is a box (its Hessian is diagonal). The Newton step comes from a Riccati recursion
(equivalent to the block-tridiagonal Schur complement), O(N) per iteration.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit
from numba.core import cgutils, types
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array

from . import layout as L
from . import lp

__all__ = [
    "JIT", "PACKED_FLOAT", "PACKED_INT", "RESIDUAL_FLOOR", "S_INVALID_INPUT", "S_NEED_PHASE1", "advance_stage",
    "FAST_SIGNATURE", "N_FAST_OFF", "S_BAD_ARGUMENT", "axis_dynamics", "control_packed", "control_step", "fast_entry",
    "fast_offsets", "packed_shapes", "direction", "evaluate", "gain_offset",
    "newton", "phase_one", "prepare", "restart_update", "rows_of", "set_extra_rows", "set_heading", "set_input_target", "shift_gains", "simulate",
    "step_arrays", "step_outputs", "strictly_inside", "track", "view2", "view3", "workspace_size",
]

# Layout of the integer and float parameter vectors.
P_MU_X, P_MU_U, P_TOL, P_ALPHA, P_BETA, P_SHIFT, P_TMAX = 0, 1, 2, 3, 4, 5, 6
N_PAR = L.N_PAR  # length of ``par``; ``par[P_SHIFT]`` is set per call: model steps elapsed since the previous call
(I_MAX_ITER, I_MAX_BACKTRACK, I_MODE, I_RESTART, I_WARM, I_DIAG, I_PHASE1, I_RECOVERY, I_LP_ITER, I_XMAX,
 I_XROWS, I_LP_WARM) = range(12)
# ``ipar[I_DIAG]`` = 1: Q and R are diagonal (set once, at construction); ``ipar[I_PHASE1]`` = 1: control_step
# runs phase I itself (lp.ipm; else it hands the step back, S_NEED_PHASE1); ``ipar[I_RECOVERY]`` = 1: it then
# flies the recovery plan (``MPCConfig.recovery = "phase1"``); ``ipar[I_LP_ITER]``: phase I's iteration cap
# (lp.MAX_ITER); ``par[P_TMAX]``: phase I's cap on t, m; ``ipar[I_XMAX]``: the room for extra rows per stage
# (m_max, set at construction), ``ipar[I_XROWS]``: the extra rows k ≤ m_max of this call (layout.DATA's ``G``);
# ``ipar[I_LP_WARM]`` = 1: phase I's LP starts from the last one's stored iterate (lp.ipm's ``warm``;
# ``MPCConfig.phase1_warm``)
N_IPAR = L.N_IPAR  # length of ``ipar``
MODE_FEASIBLE, MODE_PAPER = 0, 1
WARM_LQR, WARM_SENSITIVITY = 0, 1  # ipar[I_WARM]: how the shifted plan is tracked from the new state
# Layout of the integer output vector.
O_STATUS, O_ITER, O_BACKTRACK = 0, 1, 2
# Status codes (mirror SolveStatus; kept as ints for numba).
S_SOLVED, S_MAX_ITER, S_NON_FINITE, S_INFEASIBLE, S_STALLED = 0, 1, 2, 3, 4

_NAN = np.nan
RESIDUAL_FLOOR = 1e-12  # ‖ρ‖ below which the fixed-iteration mode (tol = 0) stops: nothing left to gain
_PAPER_BACKTRACK_CAP = 4000  # β^k underflows to 0 long before this; the paper's loop then ends by itself.

#: The compile options of every kernel (other packages' kernels that call these use the same).
JIT = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
#: This module's kernels: JIT without numba's reference counting (``_nrt=False``). They allocate nothing and
#: return no arrays, so the counts would only guard views of buffers the caller owns; dropping the atomic
#: increments and decrements around every view and every call between kernels takes about a microsecond
#: off a closed-loop step, and the arithmetic is the same (docs/performance.md, "The fixed cost").
#: Kernels that hand views back to a caller (:func:`step_outputs`, :func:`axis_dynamics`) keep JIT.
_JIT = dict(JIT, _nrt=False)


def _view_codegen(ndim):
    """Code of :func:`view2` / :func:`view3`: the array struct of a C-contiguous view, written directly."""

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        ret = sig.return_type
        out = context.make_array(ret)(context, builder)
        item = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(ret.dtype)))
        off, *dims = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:]))
        strides = [item]
        for d in reversed(dims[1:]):
            strides.insert(0, builder.mul(strides[0], d))
        populate_array(out, data=builder.gep(src.data, [off]), shape=cgutils.pack_array(builder, dims),
                       strides=cgutils.pack_array(builder, strides), itemsize=item, meminfo=src.meminfo,
                       parent=src.parent)
        return impl_ret_borrowed(context, builder, ret, out._getvalue())

    return codegen


@intrinsic
def view2(typingctx, buf, off, n0, n1):
    """``buf[off : off + n0·n1].reshape((n0, n1))`` for a 1-D C-contiguous ``buf``, without numba's
    reshape (a call into a C helper, about as long as 30 multiply-adds on the hot path, where the step
    takes some 60 views). The same memory, so the same results; no bounds check: the callers' offsets
    come from the layouts (:func:`workspace_size`, :data:`PACKED_FLOAT`)."""
    if not (isinstance(buf, types.Array) and buf.ndim == 1 and buf.layout == "C"):
        return None
    return types.Array(buf.dtype, 2, "C")(buf, off, n0, n1), _view_codegen(2)


@intrinsic
def view3(typingctx, buf, off, n0, n1, n2):
    """``buf[off : off + n0·n1·n2].reshape((n0, n1, n2))``, as :func:`view2`."""
    if not (isinstance(buf, types.Array) and buf.ndim == 1 and buf.layout == "C"):
        return None
    return types.Array(buf.dtype, 3, "C")(buf, off, n0, n1, n2), _view_codegen(3)


@njit(inline="always", **_JIT)
def _at(off, j, n, m):
    """Start of segment ``j`` of a layout table ``off`` (:data:`fovmpc.solver.layout.OFFSETS`): ``a·N + b·N·m + c``."""
    c = off[j]
    return c[0] * n + c[1] * n * m + c[2]


@njit(inline="always", **_JIT)
def _dim(d, n, m):
    """A table dimension: N, m (the symbolic :data:`layout.N`, :data:`layout.M`) or itself."""
    if d == L.N:
        return n
    if d == L.M:
        return m
    return d


@njit(inline="always", **_JIT)
def _seg1(buf, off, j, n, m):
    """Segment ``j`` of ``buf`` flat (up to the next segment's start)."""
    return buf[_at(off, j, n, m) : _at(off, j + 1, n, m)]


@njit(inline="always", **_JIT)
def _seg2(buf, off, dims, j, n, m):
    """Segment ``j`` of ``buf`` as its 2-D array (:func:`view2`)."""
    d = dims[j]
    return view2(buf, _at(off, j, n, m), _dim(d[0], n, m), _dim(d[1], n, m))


@njit(inline="always", **_JIT)
def _seg3(buf, off, dims, j, n, m):
    """Segment ``j`` of ``buf`` as its 3-D array (:func:`view3`)."""
    d = dims[j]
    return view3(buf, _at(off, j, n, m), _dim(d[0], n, m), _dim(d[1], n, m), _dim(d[2], n, m))


@njit(**_JIT)
def evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, diag=False):
    """Slacks and residuals at ``(U, X, V)``; returns ``‖ρ‖₂`` (NaN outside the barrier's domain).

    ``diag``: ``Q2`` and ``R2`` are diagonal; their off-diagonal products are skipped (they add exact
    zeros, so the result is the same, bit for bit, for finite iterates). The body is compiled once per
    value of ``diag`` (:func:`_evaluate` inlined with a constant), so the stage loops carry no test of it
    (measurements: docs/performance.md).

    Shapes: x0 (9,); w (N, 9) the disturbance ω_i of each stage; U (N, 3); X, V (N, 9); dyn (4, 3); Q2 (9, 9) = 2Q; R2 (3, 3) = 2R;
    G (N, m, 3); bx (N, m); ubox (2, 3) rows u_lo, u_hi; lin (N, 6) the linear term. Outputs ru (N, 3), rx, rp (N, 9),
    slo, shi (N, 3), sx (N, m).
    """
    if diag:
        return _evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, True)
    return _evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, False)


@njit(inline="always", **_JIT)
def _evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, diag):
    """:func:`evaluate`'s body (``diag`` a constant where it is inlined)."""
    n = U.shape[0]
    m = G.shape[1]
    b0 = dyn[3, 0]
    b1 = dyn[3, 1]
    b2 = dyn[3, 2]
    acc = 0.0  # three partial sums of ‖ρ‖² (inputs, states, dynamics): independent chains
    acc_x = 0.0
    acc_p = 0.0
    for i in range(n):
        # --- input stage: gradient of u'Ru − μ_u Σ ln(slack), minus Bᵀν
        for k in range(3):
            lo = U[i, k] - ubox[0, k]
            hi = ubox[1, k] - U[i, k]
            slo[i, k] = lo
            shi[i, k] = hi
            if lo > 0.0 and hi > 0.0:
                g = mu_u * (1.0 / hi - 1.0 / lo)
            else:
                g = _NAN
            if diag:
                g += R2[k, k] * U[i, k]
            else:
                for l in range(3):
                    g += R2[k, l] * U[i, l]
            g -= b0 * V[i, 3 * k] + b1 * V[i, 3 * k + 1] + b2 * V[i, 3 * k + 2]
            g += lin[i, k]
            ru[i, k] = g
            acc += g * g
        # --- state stage: 2Qx + ν_i − Aᵀν_{i+1} + μ_x Gᵀ(1/s)
        for r in range(9):
            g = V[i, r]
            if diag:
                g += Q2[r, r] * X[i, r]
            else:
                for c in range(9):
                    g += Q2[r, c] * X[i, c]
            if i + 1 < n:
                blk = 3 * (r // 3)
                rr = r - blk
                g -= dyn[0, rr] * V[i + 1, blk] + dyn[1, rr] * V[i + 1, blk + 1] + dyn[2, rr] * V[i + 1, blk + 2]
            rx[i, r] = g
        # the position rows' sums and the positions in registers: the compiler cannot tell that the stores
        # into rx and sx leave X and G alone, and reloaded them after every store (the same sums, in order)
        r0 = rx[i, 0] + lin[i, 3]
        r3 = rx[i, 3] + lin[i, 4]
        r6 = rx[i, 6] + lin[i, 5]
        p0 = X[i, 0]
        p1 = X[i, 3]
        p2 = X[i, 6]
        for j in range(m):
            s = bx[i, j] - (G[i, j, 0] * p0 + G[i, j, 1] * p1 + G[i, j, 2] * p2)
            sx[i, j] = s
            if s > 0.0:
                inv = mu_x / s
            else:
                inv = _NAN
            r0 += G[i, j, 0] * inv
            r3 += G[i, j, 1] * inv
            r6 += G[i, j, 2] * inv
        rx[i, 0] = r0
        rx[i, 3] = r3
        rx[i, 6] = r6
        for r in range(9):
            acc_x += rx[i, r] * rx[i, r]
        # --- dynamics: x_{i+1} − A x_i − B u_i − ω
        for blk in range(0, 9, 3):
            for rr in range(3):
                if i == 0:
                    ax = dyn[rr, 0] * x0[blk] + dyn[rr, 1] * x0[blk + 1] + dyn[rr, 2] * x0[blk + 2]
                else:
                    ax = dyn[rr, 0] * X[i - 1, blk] + dyn[rr, 1] * X[i - 1, blk + 1] + dyn[rr, 2] * X[i - 1, blk + 2]
                e = X[i, blk + rr] - ax - dyn[3, rr] * U[i, blk // 3] - w[i, blk + rr]
                rp[i, blk + rr] = e
                acc_p += e * e
    return math.sqrt((acc + acc_x) + acc_p)


@njit(**_JIT)
def direction(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K, kk, Hp, P, Pn, tmp, diag=False):
    """Newton step of Eq. (11) by a Riccati recursion over the stages.

    ``diag``: ``Q2`` is diagonal; the products with its zeros are skipped (same result, bit for bit).

    Solves ``[Φ Mᵀ; M 0][Δz; Δν] = −[r_d; r_p]`` with Φ the block-diagonal Hessian at the slacks
    ``slo, shi, sx`` (all positive). Outputs dU (N, 3), dX, dV (N, 9). Work arrays: K (N, 3, 9),
    kk (N, 3), Hp (N, 3, 3), P, Pn (9, 9), tmp (≥ 84,).
    """
    n = dU.shape[0]
    m = G.shape[1]
    # barrier Hessian of the positions per stage: μ_x Gᵀ diag(1/s²) G
    for i in range(n):
        for a in range(3):
            for b in range(3):
                Hp[i, a, b] = 0.0
        for j in range(m):
            q = mu_x / (sx[i, j] * sx[i, j])
            for a in range(3):
                ga = q * G[i, j, a]
                for b in range(3):
                    Hp[i, a, b] += ga * G[i, j, b]
    # terminal cost-to-go: P = 2Q + Hp, p = r_x
    for r in range(9):
        for c in range(9):
            P[r, c] = Q2[r, c]
    for a in range(3):
        for b in range(3):
            P[3 * a, 3 * b] += Hp[n - 1, a, b]
    pc = tmp[0:9]  # P c + p
    bp = view2(tmp, 9, 3, 9)  # Bᵀ P
    hux = view2(tmp, 36, 3, 9)
    for r in range(9):
        tmp[63 + r] = rx[n - 1, r]  # p
    p = tmp[63:72]
    huu = view2(tmp, 72, 3, 3)
    hu = tmp[81:84]
    ncol = K.shape[2]  # 9
    b0 = dyn[3, 0]
    b1 = dyn[3, 1]
    b2 = dyn[3, 2]
    # A's axis block is [[1, a01, 0], [0, 1, 0], [a20, a21, 1]] (Eq. 2; checked by BarrierMPC), so
    # (M A)[:, 0] = M[:, 0] + a20 M[:, 2], (M A)[:, 1] = a01 M[:, 0] + M[:, 1] + a21 M[:, 2], (M A)[:, 2] = M[:, 2]
    # (used for H_ux = (BᵀP) A and P A; the products with A's ones and zeros they skip are exact)
    a01 = dyn[0, 1]
    a20 = dyn[2, 0]
    a21 = dyn[2, 1]
    for i in range(n - 1, -1, -1):
        # pc = P c + p with c = −r_p[i]
        c0 = rp[i, 0]  # in registers: the stores into pc would make the compiler reload them
        c1 = rp[i, 1]
        c2 = rp[i, 2]
        c3 = rp[i, 3]
        c4 = rp[i, 4]
        c5 = rp[i, 5]
        c6 = rp[i, 6]
        c7 = rp[i, 7]
        c8 = rp[i, 8]
        for r in range(9):
            acc = p[r]
            acc -= P[r, 0] * c0
            acc -= P[r, 1] * c1
            acc -= P[r, 2] * c2
            acc -= P[r, 3] * c3
            acc -= P[r, 4] * c4
            acc -= P[r, 5] * c5
            acc -= P[r, 6] * c6
            acc -= P[r, 7] * c7
            acc -= P[r, 8] * c8
            pc[r] = acc
        # Bᵀ P (3×9): row k = bᵀ P[3k:3k+3, :]
        for k in range(3):
            for c in range(9):
                bp[k, c] = b0 * P[3 * k, c] + b1 * P[3 * k + 1, c] + b2 * P[3 * k + 2, c]
        # H_uu = R̃ + Bᵀ P B,  h_u = r_u + Bᵀ(P c + p),  H_ux = Bᵀ P A
        for k in range(3):
            for l in range(k + 1):  # the lower triangle: all the Cholesky factorisation reads
                huu[k, l] = R2[k, l] + bp[k, 3 * l] * b0 + bp[k, 3 * l + 1] * b1 + bp[k, 3 * l + 2] * b2
            huu[k, k] += mu_u * (1.0 / (slo[i, k] * slo[i, k]) + 1.0 / (shi[i, k] * shi[i, k]))
            hu[k] = ru[i, k] + b0 * pc[3 * k] + b1 * pc[3 * k + 1] + b2 * pc[3 * k + 2]
            for blk in range(0, 9, 3):  # H_ux = (Bᵀ P) A with A's axis block
                q0 = bp[k, blk]
                q1 = bp[k, blk + 1]
                q2 = bp[k, blk + 2]
                hux[k, blk] = q0 + q2 * a20
                hux[k, blk + 1] = q0 * a01 + q1 + q2 * a21
                hux[k, blk + 2] = q2
        # Cholesky of H_uu (3×3), then K = −H_uu⁻¹ H_ux, k = −H_uu⁻¹ h_u (the same operations per column)
        l00 = math.sqrt(huu[0, 0])
        l10 = huu[1, 0] / l00
        l20 = huu[2, 0] / l00
        l11 = math.sqrt(huu[1, 1] - l10 * l10)
        l21 = (huu[2, 1] - l20 * l10) / l11
        l22 = math.sqrt(huu[2, 2] - l20 * l20 - l21 * l21)
        i00 = 1.0 / l00
        i11 = 1.0 / l11
        i22 = 1.0 / l22
        for c in range(ncol):  # independent columns; a run-time trip count: vectorised, not unrolled
            y0 = hux[0, c] * i00
            y1 = (hux[1, c] - l10 * y0) * i11
            y2 = (hux[2, c] - l20 * y0 - l21 * y1) * i22
            z2 = y2 * i22
            z1 = (y1 - l21 * z2) * i11
            z0 = (y0 - l10 * z1 - l20 * z2) * i00
            K[i, 0, c] = -z0
            K[i, 1, c] = -z1
            K[i, 2, c] = -z2
        y0 = hu[0] * i00
        y1 = (hu[1] - l10 * y0) * i11
        y2 = (hu[2] - l20 * y0 - l21 * y1) * i22
        z2 = y2 * i22
        z1 = (y1 - l21 * z2) * i11
        z0 = (y0 - l10 * z1 - l20 * z2) * i00
        kk[i, 0] = -z0
        kk[i, 1] = -z1
        kk[i, 2] = -z2
        if i == 0:
            break
        # P' = 2Q + Hp[i−1] + AᵀPA + H_uxᵀ K ;  p' = r_x[i−1] + Aᵀ(Pc + p) + H_uxᵀ k
        for rb in range(0, 9, 3):  # Pn ← P A: row block rb, the columns ≥ rb (what the upper triangle reads)
            for r in range(rb, rb + 3):
                for cb in range(rb, 9, 3):
                    p0 = P[r, cb]
                    p1 = P[r, cb + 1]
                    p2 = P[r, cb + 2]
                    Pn[r, cb] = p0 + a20 * p2
                    Pn[r, cb + 1] = a01 * p0 + p1 + a21 * p2
                    Pn[r, cb + 2] = p2
        # P ← Aᵀ Pn + 2Q + H_uxᵀ K, upper triangle (P is symmetric), then mirrored; per entry the terms in
        # the order one expression had them (t = AᵀPn; t += 2Q; t += H_uxᵀK), in a register: stored into P
        # pass by pass, each pass reloaded K and Pn after P's stores (the compiler cannot tell they differ)
        for blk in range(0, 9, 3):
            for rr in range(3):
                r = blk + rr
                h0 = hux[0, r]
                h1 = hux[1, r]
                h2 = hux[2, r]
                for c in range(r, 9):
                    if rr == 0:
                        t = Pn[blk, c] + a20 * Pn[blk + 2, c]
                    elif rr == 1:
                        t = a01 * Pn[blk, c] + Pn[blk + 1, c] + a21 * Pn[blk + 2, c]
                    else:
                        t = Pn[blk + 2, c]
                    if diag:
                        if c == r:
                            t += Q2[r, r]
                    else:
                        t += Q2[r, c]
                    t += h0 * K[i, 0, c] + h1 * K[i, 1, c] + h2 * K[i, 2, c]
                    P[r, c] = t
        for a in range(3):
            for b in range(a, 3):
                P[3 * a, 3 * b] += Hp[i - 1, a, b]
        for r in range(9):
            for c in range(r + 1, 9):
                P[c, r] = P[r, c]
        for blk in range(0, 9, 3):
            for rr in range(3):
                r = blk + rr
                acc = rx[i - 1, r] + dyn[0, rr] * pc[blk] + dyn[1, rr] * pc[blk + 1] + dyn[2, rr] * pc[blk + 2]
                acc += hux[0, r] * kk[i, 0] + hux[1, r] * kk[i, 1] + hux[2, r] * kk[i, 2]
                p[r] = acc
    # forward pass: δu_i = K_i δx_i + k_i, δx_{i+1} = A δx_i + B δu_i − r_p[i]
    for k in range(3):
        dU[0, k] = kk[0, k]
    for blk in range(0, 9, 3):
        u = dU[0, blk // 3]
        for rr in range(3):
            dX[0, blk + rr] = dyn[3, rr] * u - rp[0, blk + rr]
    for i in range(1, n):
        x0 = dX[i - 1, 0]
        x1 = dX[i - 1, 1]
        x2 = dX[i - 1, 2]
        x3 = dX[i - 1, 3]
        x4 = dX[i - 1, 4]
        x5 = dX[i - 1, 5]
        x6 = dX[i - 1, 6]
        x7 = dX[i - 1, 7]
        x8 = dX[i - 1, 8]
        for k in range(3):
            dU[i, k] = (kk[i, k] + K[i, k, 0] * x0 + K[i, k, 1] * x1 + K[i, k, 2] * x2 + K[i, k, 3] * x3
                        + K[i, k, 4] * x4 + K[i, k, 5] * x5 + K[i, k, 6] * x6 + K[i, k, 7] * x7 + K[i, k, 8] * x8)
        for blk in range(0, 9, 3):
            u = dU[i, blk // 3]
            for rr in range(3):
                acc = dyn[3, rr] * u - rp[i, blk + rr]
                acc += dyn[rr, 0] * dX[i - 1, blk] + dyn[rr, 1] * dX[i - 1, blk + 1] + dyn[rr, 2] * dX[i - 1, blk + 2]
                dX[i, blk + rr] = acc
    # multipliers: Δν_i = −(Φ_x δx_{i+1} + r_x[i]) + Aᵀ Δν_{i+1}
    for i in range(n - 1, -1, -1):
        for r in range(9):
            acc = -rx[i, r]
            if diag:
                acc -= Q2[r, r] * dX[i, r]
            else:
                for c in range(9):
                    acc -= Q2[r, c] * dX[i, c]
            if i + 1 < n:
                blk = 3 * (r // 3)
                rr = r - blk
                acc += dyn[0, rr] * dV[i + 1, blk] + dyn[1, rr] * dV[i + 1, blk + 1] + dyn[2, rr] * dV[i + 1, blk + 2]
            dV[i, r] = acc
        p0 = dX[i, 0]
        p1 = dX[i, 3]
        p2 = dX[i, 6]
        for a in range(3):
            dV[i, 3 * a] -= Hp[i, a, 0] * p0 + Hp[i, a, 1] * p1 + Hp[i, a, 2] * p2


@njit(**_JIT)
def strictly_inside(U, X, G, bx, ubox):
    """Whether every input is strictly inside its box and every position strictly inside the FOV."""
    n = U.shape[0]
    m = G.shape[1]
    for i in range(n):
        for k in range(3):
            if not (U[i, k] - ubox[0, k] > 0.0 and ubox[1, k] - U[i, k] > 0.0):
                return False
        for j in range(m):
            s = bx[i, j] - (G[i, j, 0] * X[i, 0] + G[i, j, 1] * X[i, 3] + G[i, j, 2] * X[i, 6])
            if not s > 0.0:
                return False
    return True


@njit(**_JIT)
def simulate(x0, w, U, dyn, X):
    """Forward simulation ``X[i] = A X[i−1] + B U[i] + ω_i`` from ``x0`` (dynamically consistent states);
    ``w`` (N, 9) holds ``ω_i`` in row ``i``."""
    for i in range(U.shape[0]):
        advance_stage(x0, w, U, dyn, X, i)


@njit(**_JIT)
def advance_stage(x0, w, U, dyn, X, i):
    """``X[i] = A x_i + B U[i] + ω_i`` with ``x_0 = x0`` and ``x_i = X[i−1]`` (one stage of :func:`simulate`)."""
    for blk in range(0, 9, 3):
        for rr in range(3):
            if i == 0:
                ax = dyn[rr, 0] * x0[blk] + dyn[rr, 1] * x0[blk + 1] + dyn[rr, 2] * x0[blk + 2]
            else:
                ax = dyn[rr, 0] * X[i - 1, blk] + dyn[rr, 1] * X[i - 1, blk + 1] + dyn[rr, 2] * X[i - 1, blk + 2]
            X[i, blk + rr] = ax + dyn[3, rr] * U[i, blk // 3] + w[i, blk + rr]


@njit(**_JIT)
def _trial(U, X, V, dU, dX, dV, d, tU, tX, tV):
    n = U.shape[0]
    for i in range(n):
        for k in range(3):
            tU[i, k] = U[i, k] + d * dU[i, k]
        for r in range(9):
            tX[i, r] = X[i, r] + d * dX[i, r]
            tV[i, r] = V[i, r] + d * dV[i, r]


@njit(**_JIT)
def _copy2(src, dst):
    """``dst[:, :] = src`` for two (rows, cols) arrays, as a plain loop."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(**_JIT)
def newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, out_i, out_f):
    """Algorithm 1 in place on ``(U, X, V)``; writes status, iterations, backtracks and ``‖ρ‖``.

    ``fw`` is the float workspace of :func:`workspace_size`; ``iw`` is not read or written here (control_step keeps its phase-I flag there). With
    ``ipar[I_MODE] == MODE_PAPER`` the line search is the paper's
    ``while ‖ρ(z + dΔz, η + dΔη)‖ > (1 − αd)‖ρ(z, η)‖: d ← βd`` (an undefined, NaN, trial ends the loop
    and is taken); with ``MODE_FEASIBLE`` the step is first cut until the trial is strictly inside.
    """
    n = U.shape[0]
    m = G.shape[1]
    mu_x = par[P_MU_X]
    mu_u = par[P_MU_U]
    tol = par[P_TOL]
    alpha = par[P_ALPHA]
    beta = par[P_BETA]
    max_iter = ipar[I_MAX_ITER]
    max_bt = ipar[I_MAX_BACKTRACK]
    paper = ipar[I_MODE] == MODE_PAPER
    diag = ipar[I_DIAG] == 1

    ru = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_RU, n, m)  # the workspace's layout: layout.NEWTON
    rx = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_RX, n, m)
    rp = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_RP, n, m)
    slo = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_SLO, n, m)
    shi = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_SHI, n, m)
    sx = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_SX, n, m)
    tru = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TRU, n, m)
    trx = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TRX, n, m)
    trp = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TRP, n, m)
    tslo = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TSLO, n, m)
    tshi = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TSHI, n, m)
    tsx = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TSX, n, m)
    tU = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TU, n, m)
    tX = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TX, n, m)
    tV = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_TV, n, m)
    dU = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_DU, n, m)
    dX = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_DX, n, m)
    dV = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_DV, n, m)
    K = _seg3(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_K, n, m)
    kk = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_KK, n, m)
    Hp = _seg3(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_HP, n, m)
    P = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_P, n, m)
    Pn = _seg2(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_PN, n, m)
    tmp = _seg1(fw, L.NEWTON_OFF, L.NW_TMP, n, m)

    # The iterate and its residuals live in (U, X, V, ru, …) and the trial in (tU, tX, tV, tru, …); an
    # accepted trial swaps the two sets (no copy), and ``swapped`` says whether the iterate ended up in
    # the workspace (then it is copied into the caller's U, X, V once, at the end).
    U0, X0, V0 = U, X, V
    swapped = False
    res = evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, diag)
    if tol <= 0.0:  # fixed-iteration mode: stop early only at the floating-point floor
        tol = RESIDUAL_FLOOR
    it = 0
    backtracks = 0
    status = S_MAX_ITER
    while res > tol:  # NaN > tol is False: an undefined point ends the loop, as in the paper
        if it >= max_iter:
            break
        direction(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K, kk, Hp, P, Pn, tmp, diag)
        d = 1.0
        nb = 0
        _trial(U, X, V, dU, dX, dV, d, tU, tX, tV)
        if not paper:  # first cut the step until the trial is strictly inside (Wang & Boyd)
            while not strictly_inside(tU, tX, G, bx, ubox):
                d *= beta
                nb += 1
                if nb > max_bt:
                    break
                _trial(U, X, V, dU, dX, dV, d, tU, tX, tV)
            if nb > max_bt:
                status = S_STALLED
                break
        tres = evaluate(x0, w, tU, tX, tV, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, tru, trx, trp, tslo, tshi, tsx,
                            diag)
        cap = _PAPER_BACKTRACK_CAP if paper else max_bt
        while tres > (1.0 - alpha * d) * res:
            d *= beta
            nb += 1
            if nb > cap:
                break
            _trial(U, X, V, dU, dX, dV, d, tU, tX, tV)
            tres = evaluate(x0, w, tU, tX, tV, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, tru, trx, trp, tslo, tshi,
                            tsx, diag)
        backtracks += nb
        if nb > cap:
            status = S_STALLED
            break
        # accept the trial: swap the iterate's and the trial's buffers
        U, tU = tU, U
        X, tX = tX, X
        V, tV = tV, V
        ru, tru = tru, ru
        rx, trx = trx, rx
        rp, trp = trp, rp
        slo, tslo = tslo, slo
        shi, tshi = tshi, shi
        sx, tsx = tsx, sx
        swapped = not swapped
        res = tres
        it += 1
    if swapped:
        _copy2(U, U0)
        _copy2(X, X0)
        _copy2(V, V0)
    if res <= tol:
        status = S_SOLVED
    elif not math.isfinite(res):
        status = S_NON_FINITE
    out_i[O_STATUS] = status
    out_i[O_ITER] = it
    out_i[O_BACKTRACK] = backtracks
    out_f[0] = res


@njit(**_JIT)
def gain_offset(n, m):
    """Offset in the workspace ``fw`` of the Riccati gains ``K`` (N, 3, 9) of :func:`newton`'s last step
    (segment ``K`` of :data:`fovmpc.solver.layout.NEWTON`)."""
    return _at(L.NEWTON_OFF, L.NW_K, n, m)


def workspace_size(horizon: int, n_fov_rows: int) -> int:
    """Length of the float workspace ``fw`` that :func:`newton` needs (:data:`fovmpc.solver.layout.NEWTON`)."""
    return L.WorkspaceLayout(horizon, n_fov_rows).newton.size


# ---------------------------------------------------------------------------------------------
# The closed-loop step: guess → (forward simulation) → Algorithm 1 → restart mechanism, in one call.

S_NEED_PHASE1 = -1  # prepare(): the simulated guess is not strictly inside; the caller runs phase I
S_INVALID_INPUT = -2  # prepare(): x0 or w is not finite
# layout of the controller's integer memory ``mem``: has a guess, has a plan, failed calls since the plan,
# a stored solution waiting to be shifted into the guess, stored Riccati gains (``warm_start="sensitivity"``)
M_HAS_GUESS, M_HAS_PLAN, M_PLAN_AGE, M_PENDING, M_HAS_GAIN = 0, 1, 2, 3, 4
N_MEM = L.N_MEM
F_PLAN_AGE = 0  # layout of the float memory ``fmem``: age of the stored plan in model steps (time / dT)
N_FMEM = L.N_FMEM
_STAGE_EPS = 1e-9  # a time within this fraction of a model step of a stage boundary counts as on it
R_NONE, R_SOLVER_FAILED, R_NO_PLAN, R_NON_FINITE_INPUT, R_RECOVERY = 0, 1, 2, 3, 4  # FallbackReason codes


@njit(**_JIT)
def track(x0, w, Ug, Xg, xg0, cold, hover, uin, dyn, Kfb, GK, use_gk, Uo, Xo):
    """Forward simulation that tracks a guess: ``u_i = clip(U_g[i] − K (x_i − x^g_i))``,
    ``x_{i+1} = A x_i + B u_i + ω_i`` from ``x0`` (``w`` (N, 9)), into ``Uo`` (N, 3), ``Xo`` (N, 9).

    ``x^g_0 = xg0``, ``x^g_i = X_g[i−1]``; ``cold``: track the reference (hover inputs, zero states),
    i.e. the LQR law ``u = −K x``. ``Kfb`` (3, 9) is the infinite-horizon LQR gain of the MPC's own
    weights, so the simulated states converge to the guess's (strictly inside) states and the start is
    dynamically consistent. Non-finite guess inputs count as hover.

    ``use_gk``: track with the time-varying gains ``GK`` (N, 3, 9) instead, ``u_i = U_g[i] + GK_i (x_i −
    x^g_i)``: the last good solve's Riccati gains shifted with its plan (:func:`shift_gains`), i.e. the
    first-order sensitivity of the barrier optimum to the new state (a start about one Newton step closer
    than the LQR one).
    """
    n = Uo.shape[0]
    for i in range(n):
        # the three inputs' sums side by side (each over r in order, as one input at a time would add them:
        # the same bits; three independent chains, and each deviation d computed once)
        u0 = hover[0] if cold else Ug[i, 0]
        u1 = hover[1] if cold else Ug[i, 1]
        u2 = hover[2] if cold else Ug[i, 2]
        if not math.isfinite(u0):
            u0 = hover[0]
        if not math.isfinite(u1):
            u1 = hover[1]
        if not math.isfinite(u2):
            u2 = hover[2]
        for r in range(9):
            xr = x0[r] if i == 0 else Xo[i - 1, r]
            if cold:
                ref = 0.0
            elif i == 0:
                ref = xg0[r]
            else:
                ref = Xg[i - 1, r]
            d = xr - ref
            if math.isfinite(d):
                if use_gk:
                    u0 += GK[i, 0, r] * d
                    u1 += GK[i, 1, r] * d
                    u2 += GK[i, 2, r] * d
                else:
                    u0 -= Kfb[0, r] * d
                    u1 -= Kfb[1, r] * d
                    u2 -= Kfb[2, r] * d
        Uo[i, 0] = min(max(u0, uin[0, 0]), uin[1, 0])
        Uo[i, 1] = min(max(u1, uin[0, 1]), uin[1, 1])
        Uo[i, 2] = min(max(u2, uin[0, 2]), uin[1, 2])
        advance_stage(x0, w, Uo, dyn, Xo, i)


@njit(**_JIT)
def _finite_inputs(x0, w):
    """Whether ``x0`` (9,) and every stage's ``w`` (N, 9) are finite."""
    for r in range(9):
        if not math.isfinite(x0[r]):
            return False
    for i in range(w.shape[0]):
        for r in range(9):
            if not math.isfinite(w[i, r]):
                return False
    return True


@njit(**_JIT)
def set_heading(a, g0, th, G, lin):
    """Field-of-view rows and recentring term of a camera that turns (docs/design.md §6), in place.

    ``G[i, :m] = a R_z(θ_i)ᵀ`` (the first m rows of ``G`` (N, m + k, 3); the k extra rows after them are
    untouched) from the camera-frame rows ``a`` (m, 3) and the headings ``th`` (N,)
    in rad, the rows of :func:`fovmpc.constraints.moving_fov_rows`; and the linear term's position part
    ``lin[i, 3:6] = −R_z(θ_i) g0`` with ``g0`` (3,) the barrier's position gradient at the reference in
    the camera frame (``μ_x aᵀ(1/b)``; zeros for the paper's barrier): ``∇φ_x`` at stage ``i``'s
    reference is ``μ_x G_iᵀ(1/b) = R_z(θ_i) g0``. Returns False (and writes nothing) unless every
    heading is finite.
    """
    for i in range(th.shape[0]):
        if not math.isfinite(th[i]):
            return False
    for i in range(th.shape[0]):
        c = math.cos(th[i])
        s = math.sin(th[i])
        for j in range(a.shape[0]):
            G[i, j, 0] = a[j, 0] * c - a[j, 1] * s
            G[i, j, 1] = a[j, 0] * s + a[j, 1] * c
            G[i, j, 2] = a[j, 2]
        lin[i, 3] = -(g0[0] * c - g0[1] * s)
        lin[i, 4] = -(g0[0] * s + g0[1] * c)
        lin[i, 5] = -g0[2]
    return True


@njit(**_JIT)
def set_extra_rows(rows, b, m, G, bx):
    """Extra rows on the position error after the ``m`` field-of-view rows of every stage, in place.

    ``G[i, m + j] = rows[i, j]`` and ``bx[i, m + j] = b[i, j]``: the constraint ``rows_ij · e_{i+1} < b_ij``
    enters the barrier as ``−μ_x ln(b_ij − rows_ij · e_{i+1})``, never recentred (docs/solver.md). Shapes:
    rows (N, k, 3), b (N, k) m; G (N, m + k, 3), bx (N, m + k) the active rows. Returns 0 and writes, or
    writes nothing and returns 1 when a row is not finite, 2 when a right-hand side is not finite, 3 when
    a row is zero.
    """
    n = rows.shape[0]
    k = rows.shape[1]
    for i in range(n):
        for j in range(k):
            r0 = rows[i, j, 0]
            r1 = rows[i, j, 1]
            r2 = rows[i, j, 2]
            if not (math.isfinite(r0) and math.isfinite(r1) and math.isfinite(r2)):
                return 1
            if not math.isfinite(b[i, j]):
                return 2
            if r0 == 0.0 and r1 == 0.0 and r2 == 0.0:
                return 3
    for i in range(n):
        for j in range(k):
            G[i, m + j, 0] = rows[i, j, 0]
            G[i, m + j, 1] = rows[i, j, 1]
            G[i, m + j, 2] = rows[i, j, 2]
            bx[i, m + j] = b[i, j]
    return 0


@njit(**_JIT)
def set_input_target(uref, R2, ubox, mu_u, recentred, lin):
    """The input part of the linear term for per-stage input targets, in place (docs/design.md §6).

    The input cost ``Σ (u_i − r_i)ᵀR(u_i − r_i)`` and, with ``recentred``, the input barrier recentred at
    ``r_i`` (its value and gradient there subtracted, Wills & Heath 2004) differ from ``Σ u_iᵀRu_i + φ_u(u_i)``
    by a linear term and a constant: ``lin[i, 0:3] = −(2R r_i + ∇φ_u(r_i))`` with
    ``∇φ_u(r) = μ_u (1/(u_hi − r) − 1/(r − u_lo))`` per component (the Hessian is unchanged). At ``r_i = 0``
    this is the recentred barrier's term at the reference, bit for bit (``μ_u F_uᵀ(1/b_u)``).

    Shapes: uref (N, 3) m/s², strictly inside the box; R2 (3, 3) = 2R; ubox (2, 3) rows u_lo, u_hi;
    lin (N, 6) (columns 3–5 untouched). Returns False (and writes nothing) unless every target is finite.
    """
    for i in range(uref.shape[0]):
        for k in range(3):
            if not math.isfinite(uref[i, k]):
                return False
    for i in range(uref.shape[0]):
        for k in range(3):
            g = 0.0
            for l in range(3):
                g += R2[k, l] * uref[i, l]
            if recentred:
                g += mu_u * (1.0 / (ubox[1, k] - uref[i, k]) - 1.0 / (uref[i, k] - ubox[0, k]))
            lin[i, k] = -g
    return True


@njit(**_JIT)
def prepare(x0, w, U, X, V, src_U, src_X, src_x0, use_src, hover, uin, dyn, Kfb, GK, use_gk, G, bx, ubox, paper, Usim,
            Xsim):
    """Load the starting point into ``(U, X, V)``; returns 0, ``S_NEED_PHASE1`` or ``S_INVALID_INPUT``.

    ``use_src``: start from the guess ``(src_U, src_X)`` (whose plan began at ``src_x0``), else from the
    cold guess (hover inputs, reference states). ``paper``: use the guess exactly as given.
    Otherwise the start is a dynamically consistent trajectory: the guess tracked from ``x0`` with the
    LQR feedback (:func:`track`; with the gains ``GK`` when ``use_gk``, then with the LQR gain if that
    start is not strictly inside), or else the reference tracked the same way; when none is strictly
    inside, the caller runs phase I (``S_NEED_PHASE1``, with the tracked guess in ``U, X``).
    """
    n = U.shape[0]
    if not _finite_inputs(x0, w):
        return S_INVALID_INPUT
    for i in range(n):
        for r in range(9):
            V[i, r] = 0.0  # Algorithm 1, line 5: η = 0
    if paper:
        for i in range(n):
            for k in range(3):
                U[i, k] = src_U[i, k] if use_src else hover[k]
            for r in range(9):
                X[i, r] = src_X[i, r] if use_src else 0.0
        return 0
    gk = use_src and use_gk
    track(x0, w, src_U, src_X, src_x0, not use_src, hover, uin, dyn, Kfb, GK, gk, Usim, Xsim)
    ok = strictly_inside(Usim, Xsim, G, bx, ubox)
    if not ok and gk:
        track(x0, w, src_U, src_X, src_x0, False, hover, uin, dyn, Kfb, GK, False, Usim, Xsim)
        ok = strictly_inside(Usim, Xsim, G, bx, ubox)
    if not ok and use_src:
        track(x0, w, src_U, src_X, src_x0, True, hover, uin, dyn, Kfb, GK, False, Usim, Xsim)
        ok = strictly_inside(Usim, Xsim, G, bx, ubox)
    _copy2(Usim, U)
    _copy2(Xsim, X)
    return 0 if ok else S_NEED_PHASE1


@njit(**_JIT)
def _split(pos, jmax):
    """``(j, f)`` with ``pos = j + f``, ``0 ≤ f < 1``, snapped to a stage within ``_STAGE_EPS``;
    ``(jmax, 0)`` at or beyond ``jmax`` (hold the last stage)."""
    if pos >= jmax - _STAGE_EPS:
        return jmax, 0.0
    j = int(math.floor(pos + _STAGE_EPS))
    f = pos - j
    if f < _STAGE_EPS:
        f = 0.0
    return j, f


@njit(**_JIT)
def plan_stage(age, n):
    """Stage of a stored plan (N stages) that applies ``age`` model steps after it was computed: the
    plan's inputs are piecewise constant, ``u_j`` on ``[j·dT, (j+1)·dT)``; the last stage is held."""
    j, _ = _split(age, n - 1)
    return j


@njit(**_JIT)
def shift_guess(s, SU, SX, SX0, GU, GX, GX0):
    """The warm start ``s`` model steps (a real number ≥ 0: elapsed time / dT) after the stored solution.

    The stored solution is ``SU`` (N, 3) = ``u_0 … u_{N−1}``, ``SX`` (N, 9) = ``x_1 … x_N`` and
    ``SX0`` (9,) = the ``x_0`` it started from. Writes ``GU[i] = u(s + i)``, ``GX[i] = x(s + i + 1)``
    and ``GX0 = x(s)``, linearly interpolated between stages and holding the last stage beyond the
    horizon. With ``s = 1`` this is the paper's shift by one stage, exactly (copies, no arithmetic).
    """
    n = SU.shape[0]
    if s == 1.0:  # one stage (every call dT apart): the copies _split's stages give, without the search
        for i in range(n):
            j = min(i + 1, n - 1)
            for k in range(3):
                GU[i, k] = SU[j, k]
        for r in range(9):
            GX0[r] = SX[0, r]
        for i in range(n):
            j = min(i + 1, n - 1)
            for r in range(9):
                GX[i, r] = SX[j, r]
        return
    for i in range(n):
        j, f = _split(s + i, n - 1)
        for k in range(3):
            if f == 0.0:
                GU[i, k] = SU[j, k]
            else:
                GU[i, k] = (1.0 - f) * SU[j, k] + f * SU[j + 1, k]
    # states on the grid x_0 … x_N: x_0 = SX0, x_j = SX[j − 1]
    for i in range(-1, n):
        j, f = _split(s + (i + 1), n)
        for r in range(9):
            a = SX0[r] if j == 0 else SX[j - 1, r]
            if f != 0.0:
                a = (1.0 - f) * a + f * SX[j, r]
            if i < 0:
                GX0[r] = a
            else:
                GX[i, r] = a


@njit(**_JIT)
def shift_gains(s, SK, GK):
    """The stored Riccati gains ``SK`` (N, 3, 9) shifted ``s`` model steps with their plan into ``GK``:
    ``GK[i] = K(s + i)``, interpolated between stages like the inputs in :func:`shift_guess` and holding
    the last stage (``s = 1``: ``GK[i] = SK[min(i + 1, N − 1)]``, copies)."""
    n = SK.shape[0]
    if s == 1.0:  # one stage: copies (as in shift_guess)
        for i in range(n):
            j = min(i + 1, n - 1)
            for k in range(3):
                for r in range(9):
                    GK[i, k, r] = SK[j, k, r]
        return
    for i in range(n):
        j, f = _split(s + i, n - 1)
        for k in range(3):
            for r in range(9):
                if f == 0.0:
                    GK[i, k, r] = SK[j, k, r]
                else:
                    GK[i, k, r] = (1.0 - f) * SK[j, k, r] + f * SK[j + 1, k, r]


@njit(**_JIT)
def restart_update(status, x0, U, X, fixed_iter, restart, shift, G, bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem,
                   u_out, K, SK):
    """The restart mechanism (Sec. III, docs/design.md §2) after a solve from ``x0`` ending with ``status``.

    A good solve is stored (``SU, SX, SX0`` = its inputs, states and ``x0``; the next call shifts it by
    the time elapsed into the guess, see :func:`shift_guess`) and becomes the stored plan ``PLAN``
    (N, 3). On a failure the guess is kept and the input is the stored plan's input for now: ``shift``
    (model steps since the previous call) is added to the plan's age ``fmem[F_PLAN_AGE]`` and the
    input is ``PLAN[plan_stage(age)]`` (the plan at its own pace; one stage per call when calls come
    every dT, the paper's mechanism). ``mem`` = (has_guess, has_plan, failed calls, pending, has_gain).
    Writes the input to apply into ``u_out`` and returns the fallback reason code. With a good solve, the
    Riccati gains ``K`` (N, 3, 9) of its last Newton step are stored in ``SK`` (shifted with the plan into
    the next start's gains, :func:`shift_gains`).
    """
    n = U.shape[0]
    ok = status == S_SOLVED or (fixed_iter and (status == S_MAX_ITER or status == S_STALLED))
    if ok:
        for i in range(n):
            for k in range(3):
                if not math.isfinite(U[i, k]):
                    ok = False
            for r in range(9):
                if not math.isfinite(X[i, r]):
                    ok = False
    if ok:
        ok = strictly_inside(U, X, G, bx, ubox)
    if restart and not ok:
        if mem[M_HAS_PLAN] == 0:
            mem[M_PLAN_AGE] = 0
            fmem[F_PLAN_AGE] = 0.0
            for k in range(3):
                u_out[k] = hover[k]
            return R_NO_PLAN
        mem[M_PLAN_AGE] += 1
        fmem[F_PLAN_AGE] += shift
        stage = plan_stage(fmem[F_PLAN_AGE], n)
        for k in range(3):
            u_out[k] = PLAN[stage, k]
        return R_SOLVER_FAILED
    # store the solution; the next call shifts it into the guess (with restart off: whatever it is)
    for i in range(n):
        for k in range(3):
            SU[i, k] = U[i, k]
        for r in range(9):
            SX[i, r] = X[i, r]
    for r in range(9):
        SX0[r] = x0[r]
    mem[M_HAS_GUESS] = 1
    mem[M_PENDING] = 1
    mem[M_PLAN_AGE] = 0
    fmem[F_PLAN_AGE] = 0.0
    mem[M_HAS_GAIN] = 1 if ok else 0
    if ok:
        for i in range(n):
            for k in range(3):
                for r in range(9):
                    SK[i, k, r] = K[i, k, r]
    if restart:
        _copy2(U, PLAN)
        mem[M_HAS_PLAN] = 1
    finite = True
    for k in range(3):
        if not math.isfinite(U[0, k]):
            finite = False
    for k in range(3):
        u_out[k] = U[0, k] if finite else hover[k]
    return R_NONE if finite else R_NON_FINITE_INPUT


@njit(**_JIT)
def control_step(x0, w, work, iwork, state, istate, data, par, ipar):
    """One closed-loop step on a controller's seven groups (:mod:`fovmpc.solver.layout`): ``work``,
    ``iwork`` (this call's results and scratch), ``state``, ``istate`` (the memory between calls),
    ``data``, ``par``, ``ipar`` (the problem). All are flat and C-contiguous; their segments are carved
    here from the layout tables (N = ``w.shape[0]``, m from the length of ``data``), where views cost
    nothing. ``x0`` (9,), ``w`` (N, 9). What the step does: :func:`step_arrays`. The rows ``G``, ``bx`` it
    passes on are the active ones, the first ``m + k`` per stage (``k = ipar[I_XROWS]`` extra rows).
    """
    n = w.shape[0]
    m = rows_of(data, n)
    ma = m - ipar[I_XMAX] + ipar[I_XROWS]  # the active rows: the field of view and this call's extra rows
    snap = _seg1(work, L.WORK_OFF, L.W_SNAP, n, m)
    st, sd = L.STATE_OFF, L.STATE_DIMS
    dt, dd = L.DATA_OFF, L.DATA_DIMS
    step_arrays(
        x0, w, _seg2(snap, L.SNAPSHOT_OFF, L.SNAPSHOT_DIMS, L.S_UU, n, m),
        _seg2(snap, L.SNAPSHOT_OFF, L.SNAPSHOT_DIMS, L.S_XX, n, m),
        _seg2(snap, L.SNAPSHOT_OFF, L.SNAPSHOT_DIMS, L.S_VV, n, m),
        _seg2(state, st, sd, L.ST_GU, n, m), _seg2(state, st, sd, L.ST_GX, n, m), _seg1(state, st, L.ST_GX0, n, m),
        _seg2(state, st, sd, L.ST_SU, n, m), _seg2(state, st, sd, L.ST_SX, n, m), _seg1(state, st, L.ST_SX0, n, m),
        _seg2(state, st, sd, L.ST_PLAN, n, m), _seg3(state, st, sd, L.ST_SK, n, m),
        _seg3(state, st, sd, L.ST_GK, n, m), _seg1(istate, L.ISTATE_OFF, L.IS_MEM, n, m),
        _seg1(state, st, L.ST_FMEM, n, m),
        _seg1(data, dt, L.D_HOVER, n, m), _seg2(data, dt, dd, L.D_UIN, n, m), _seg2(data, dt, dd, L.D_DYN, n, m),
        _seg2(data, dt, dd, L.D_KFB, n, m), _seg2(data, dt, dd, L.D_Q2, n, m), _seg2(data, dt, dd, L.D_R2, n, m),
        view3(data, _at(dt, L.D_G, n, m), n, ma, 3), view2(data, _at(dt, L.D_BX, n, m), n, ma),
        _seg2(data, dt, dd, L.D_UBOX, n, m),
        _seg2(data, dt, dd, L.D_LIN, n, m), par, ipar, _seg1(work, L.WORK_OFF, L.W_FW, n, m),
        _seg1(iwork, L.IWORK_OFF, L.IW_IW, n, m), _seg1(iwork, L.IWORK_OFF, L.IW_OUT, n, m),
        _seg1(snap, L.SNAPSHOT_OFF, L.S_RES, n, m), _seg1(snap, L.SNAPSHOT_OFF, L.S_U, n, m),
        _seg2(work, L.WORK_OFF, L.WORK_DIMS, L.W_USIM, n, m), _seg2(work, L.WORK_OFF, L.WORK_DIMS, L.W_XSIM, n, m),
        _seg2(data, dt, dd, L.D_LPA, n, m), _seg1(data, dt, L.D_LPSL, n, m),
        work[_at(L.WORK_OFF, L.W_LPFW, n, m) :], _seg2(work, L.WORK_OFF, L.WORK_DIMS, L.W_LPU, n, m),
        _seg1(iwork, L.IWORK_OFF, L.IW_LPOI, n, m), _seg1(work, L.WORK_OFF, L.W_LPOF, n, m),
    )


@njit(inline="always", **_JIT)
def rows_of(data, n):
    """The row capacity M per stage (the field-of-view rows and the room for extra rows) of a ``data`` group
    of horizon ``n`` (its length is ``a·N + b·N·M + c``)."""
    c = L.DATA_OFF[len(L.DATA_OFF) - 1]
    return (data.shape[0] - c[0] * n - c[2]) // (c[1] * n)


@njit(**JIT)
def step_outputs(work, iwork, n, m):
    """The step's outputs in a controller's groups: ``(snap, iw, out_i)``, the snapshot ``[u (3) | ‖ρ‖ |
    U | X | V]`` (4 + 21N,), the phase-I flag (1,) and (status, iterations, backtracks, reason) (4,)."""
    return (_seg1(work, L.WORK_OFF, L.W_SNAP, n, m), _seg1(iwork, L.IWORK_OFF, L.IW_IW, n, m),
            _seg1(iwork, L.IWORK_OFF, L.IW_OUT, n, m))


@njit(**JIT)
def axis_dynamics(data, n):
    """The axis dynamics ``dyn`` (4, 3) of a ``data`` group of horizon ``n``: ``a`` in rows 0–2, ``b`` in row 3."""
    m = rows_of(data, n)
    return _seg2(data, L.DATA_OFF, L.DATA_DIMS, L.D_DYN, n, m)


@njit(**_JIT)
def step_arrays(x0, w, U, X, V, GU, GX, GX0, SU, SX, SX0, PLAN, SK, GK, mem, fmem, hover, uin, dyn, Kfb, Q2, R2, G,
                bx, ubox, lin, par, ipar, fw, iw, out_i, out_f, u_out, Usim, Xsim, lpA, lpsl, lpfw, lpU, lpoi, lpof):
    """:func:`control_step` on its segments, one array each (the names of :mod:`fovmpc.solver.layout`'s
    tables; ``out_f`` is the snapshot's ``res``, ``u_out`` its ``u``). ``out_i[3]`` is the fallback reason,
    or ``S_NEED_PHASE1`` / ``S_INVALID_INPUT`` in ``out_i[0]`` when the caller must act (then only the guess
    may have been built from the stored solution). ``iw[0]`` is 1 when the step ran phase I, else 0.

    The guess is the stored solution shifted by ``par[P_SHIFT]`` model steps (the time elapsed since
    the previous call / dT), built once after each stored solution and kept while solves fail (so are
    the stored gains, with ``ipar[I_WARM] == WARM_SENSITIVITY``).

    With ``ipar[I_PHASE1] == 1`` a step whose tracked guess is not strictly inside runs phase I here
    (:func:`phase_one_step`, on the phase-I data ``lpA`` (9, 9) ``A_d``, ``lpsl`` (N,) the lag response and
    the work arrays ``lpfw``, ``lpU`` (N, 3), ``lpoi`` (2,), ``lpof`` (2,)); otherwise it hands the step back.
    """
    paper = ipar[I_MODE] == MODE_PAPER
    iw[0] = 0
    if mem[M_PENDING] == 1:
        if not _finite_inputs(x0, w):
            out_i[O_STATUS] = S_INVALID_INPUT
            return
        shift_guess(par[P_SHIFT], SU, SX, SX0, GU, GX, GX0)
        use_gk = ipar[I_WARM] == WARM_SENSITIVITY and mem[M_HAS_GAIN] == 1
        if use_gk:
            shift_gains(par[P_SHIFT], SK, GK)
        mem[M_PENDING] = 0
    use_gk = ipar[I_WARM] == WARM_SENSITIVITY and mem[M_HAS_GAIN] == 1
    code = prepare(x0, w, U, X, V, GU, GX, GX0, mem[M_HAS_GUESS] == 1, hover, uin, dyn, Kfb, GK, use_gk, G, bx, ubox,
                   paper, Usim, Xsim)
    if code == S_NEED_PHASE1 and ipar[I_PHASE1] == 1:
        iw[0] = 1
        feasible, solved = phase_one(x0, w, U, X, dyn, G, bx, ubox, par[P_TMAX], ipar[I_LP_ITER], ipar[I_LP_WARM], lpA,
                                     lpsl, lpfw, lpU, lpoi, lpof)
        if feasible:
            newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, out_i, out_f)
        else:
            out_i[O_STATUS] = S_INFEASIBLE
            out_i[O_ITER] = 0
            out_i[O_BACKTRACK] = 0
            out_f[0] = _NAN
        recovery = solved and not feasible
    elif code != 0:
        out_i[O_STATUS] = code
        return
    else:
        newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, out_i, out_f)
        recovery = False
    K = _seg3(fw, L.NEWTON_OFF, L.NEWTON_DIMS, L.NW_K, U.shape[0], G.shape[1])  # newton's last gains
    out_i[3] = restart_update(out_i[O_STATUS], x0, U, X, par[P_TOL] == 0.0, ipar[I_RESTART] == 1, par[P_SHIFT], G,
                              bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem, u_out, K, SK)
    if recovery and ipar[I_RECOVERY] == 1:
        # no strictly feasible trajectory: fly the least violating one (its inputs are in bounds)
        for k in range(3):
            u_out[k] = U[0, k]
        out_i[3] = R_RECOVERY


@njit(**_JIT)
def phase_one(x0, w, U, X, dyn, G, bx, ubox, t_max, max_iter, warm, lpA, lpsl, lpfw, lpU, lpoi, lpof):
    """Phase I (:class:`fovmpc.solver.phase1.PhaseOne` with ``method="ipm"``, in the kernel): the LP's most
    interior inputs, or the least violating, by :func:`fovmpc.solver.lp.ipm`. When the LP is solved its
    inputs go to ``U`` and their states to ``X``; returns ``(strictly_feasible, solved)``, strictly feasible
    iff the plan's own worst margin exceeds :data:`fovmpc.solver.lp.FEASIBLE_MARGIN` (the rows ``G`` (N, m, 3),
    right-hand sides ``bx`` (N, m) and ``w`` (N, 9) per stage; ``lpof[0]`` holds t*; ``warm``: lp.ipm's, the
    store being ``lpfw``'s tail)."""
    lp.ipm(x0, w, lpU, lpA, lpsl, G, bx, ubox, t_max, max_iter, warm, lpfw, lpoi, lpof)
    if lpoi[0] == lp.LP_FAILED:
        return False, False
    _copy2(lpU, U)
    simulate(x0, w, U, dyn, X)
    return lpof[1] > lp.FEASIBLE_MARGIN, True


# ---------------------------------------------------------------------------------------------
# The same step on the packed buffers: a numba call unboxes each array argument (about as much as a Newton
# iteration costs for 35 of them), so BarrierMPC keeps its groups back to back in one float and one
# integer buffer (layout.FLOAT_GROUPS, layout.INT_GROUPS) and passes those.

#: The segments of the packed float buffer, in memory order (``fo[j]`` is where the j-th starts, ``fo[-1]``
#: the buffer's length); the integer ones, likewise, with ``io`` (:meth:`WorkspaceLayout.segment_offsets`).
PACKED_FLOAT = tuple(name for g in L.FLOAT_GROUPS for name, _ in dict((n, t) for n, t, _ in L.GROUPS)[g])
PACKED_INT = tuple(name for g in L.INT_GROUPS for name, _ in dict((n, t) for n, t, _ in L.GROUPS)[g])
# the index in PACKED_FLOAT / PACKED_INT of each group's first segment, and of the end
_PF_STATE = len(L.WORK)
_PF_DATA = _PF_STATE + len(L.STATE)
_PF_PAR = _PF_DATA + len(L.DATA)
_PF_END = _PF_PAR + len(L.PAR)
_PI_ISTATE = len(L.IWORK)
_PI_IPAR = _PI_ISTATE + len(L.ISTATE)
_PI_END = _PI_IPAR + len(L.IPAR)


def packed_shapes(horizon: int, n_fov_rows: int, extra_rows: int = 0) -> dict[str, tuple[int, ...]]:
    """Shape of each segment of :data:`PACKED_FLOAT` and :data:`PACKED_INT` for a horizon N, m
    field-of-view rows and room for ``extra_rows`` more (:class:`fovmpc.solver.layout.WorkspaceLayout`)."""
    lay = L.WorkspaceLayout(horizon, n_fov_rows, extra_rows)
    return {s.name: s.shape for g in (*L.FLOAT_GROUPS, *L.INT_GROUPS) for s in lay.group(g).segments}


@njit(**_JIT)
def control_packed(x0, w, fb, ib, fo, io):
    """:func:`control_step` on a controller whose groups are packed into ``fb`` (float64: ``work | state |
    data | par``) and ``ib`` (int64: ``iwork | istate | ipar``), with the segment offsets ``fo``, ``io``
    (:meth:`fovmpc.solver.layout.WorkspaceLayout.segment_offsets`). The same arithmetic on the same
    memory: the results are control_step's, bit for bit.
    """
    control_step(x0, w, fb[fo[0] : fo[_PF_STATE]], ib[io[0] : io[_PI_ISTATE]], fb[fo[_PF_STATE] : fo[_PF_DATA]],
                 ib[io[_PI_ISTATE] : io[_PI_IPAR]], fb[fo[_PF_DATA] : fo[_PF_PAR]], fb[fo[_PF_PAR] : fo[_PF_END]],
                 ib[io[_PI_IPAR] : io[_PI_END]])


# ---------------------------------------------------------------------------------------------
# The call's one compiled entry: BarrierMPC.control_into / control without options (docs/performance.md,
# "The fixed cost"). The disturbance is broadcast, the step run and the input clipped here, so that the
# Python side is an argument test and one dispatch.

S_BAD_ARGUMENT = -3  # control_fast: x0, w or u_out of the wrong length (the caller's checking path names it)

#: Entries of the ``off`` vector of :func:`control_fast`: the packed float buffer's group bounds (work,
#: state, data, par, end), the integer buffer's (iwork, istate, ipar, end), and the horizon N.
N_FAST_OFF = 10


def fast_offsets(fo: np.ndarray, io: np.ndarray, horizon: int) -> np.ndarray:
    """The ``off`` vector of :func:`control_fast` (int64, :data:`N_FAST_OFF`) from the segment offsets ``fo``,
    ``io`` of :meth:`fovmpc.solver.layout.WorkspaceLayout.segment_offsets` and the horizon."""
    return np.array([fo[0], fo[_PF_STATE], fo[_PF_DATA], fo[_PF_PAR], fo[_PF_END], io[0], io[_PI_ISTATE],
                     io[_PI_IPAR], io[_PI_END], horizon], dtype=np.int64)


def _control_fast(x0, w, u_out, fb, ib, off):
    """One closed-loop step on a controller's packed buffers (``fb``, ``ib``, bounds ``off``: see
    :func:`fast_offsets`), the disturbance ``w`` (9,) held over the horizon: broadcast into the work
    group's ``W`` segment, :func:`control_step`, then the input to apply clipped into the input box and
    written to ``u_out`` (3,), with ``iw[1]`` = 1 if it had to be clipped.

    Returns the fallback reason (≥ 0); ``S_NEED_PHASE1`` or ``S_INVALID_INPUT`` when control_step handed
    the step back (``u_out`` untouched); ``S_BAD_ARGUMENT`` (nothing done) if ``x0`` or ``w`` does not
    hold 9 numbers or ``u_out`` 3. The same arithmetic as :func:`control_packed` on the same state.
    """
    if x0.shape[0] != 9 or w.shape[0] != 9 or u_out.shape[0] != 3:
        return S_BAD_ARGUMENT
    n = off[9]
    work = fb[off[0] : off[1]]
    state = fb[off[1] : off[2]]
    data = fb[off[2] : off[3]]
    par = fb[off[3] : off[4]]
    iwork = ib[off[5] : off[6]]
    istate = ib[off[6] : off[7]]
    ipar = ib[off[7] : off[8]]
    m = rows_of(data, n)
    W = view2(work, _at(L.WORK_OFF, L.W_W, n, m), n, 9)
    for i in range(n):
        for r in range(9):
            W[i, r] = w[r]
    control_step(x0, W, work, iwork, state, istate, data, par, ipar)
    out_i = _seg1(iwork, L.IWORK_OFF, L.IW_OUT, n, m)
    status = out_i[O_STATUS]
    if status < 0:
        return status
    iw = _seg1(iwork, L.IWORK_OFF, L.IW_IW, n, m)
    u = _seg1(work, L.WORK_OFF, L.W_SNAP, n, m)  # the snapshot starts with the input to apply
    box = _seg2(data, L.DATA_OFF, L.DATA_DIMS, L.D_UBOX, n, m)
    clipped = 0
    for k in range(3):
        a = u[k]
        if not (box[0, k] <= a <= box[1, k]):
            clipped = 1
    for k in range(3):
        u_out[k] = min(max(u[k], box[0, k]), box[1, k]) if clipped else u[k]
    iw[1] = clipped
    return out_i[3]


#: The argument types :func:`fast_entry` is compiled for: x0, w, u_out, fb float64 and ib, off int64, each
#: 1-D, C-contiguous, writeable.
FAST_SIGNATURE = types.int64(types.float64[::1], types.float64[::1], types.float64[::1], types.float64[::1],
                             types.int64[::1], types.int64[::1])
@functools.cache
def fast_entry():
    """:func:`_control_fast` compiled for exactly :data:`FAST_SIGNATURE` (made, or loaded from numba's cache,
    on the first call; later calls return the same dispatcher). Arguments of any other type — a list, a
    strided, read-only, 2-D or float32 array — raise ``TypeError`` at the dispatch instead of compiling a
    new specialisation, so :class:`fovmpc.BarrierMPC` can try this entry first and fall back to its
    checking path."""
    return njit([FAST_SIGNATURE], **_JIT)(_control_fast)
