"""Plain NumPy twins of the numba kernels in :mod:`fovmpc.solver.kernels`.

Same algorithm, written with dense matrices (``A_d`` 9×9, ``B_d`` 9×3, ``np.linalg.solve``) instead of
the kernels' unrolled block structure. They are slow and allocate freely; the tests compare them with
the kernels, and :class:`fovmpc.BarrierMPC` can run on them (``backend="numpy"``) as the reference
solver of the benchmark.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..constraints import rotate_rows
from . import kernels as kn
from . import layout as L
from . import lp

__all__ = [
    "control_fast", "control_packed", "control_step", "direction", "evaluate", "hessian_blocks", "newton", "prepare", "restart_update",
    "set_extra_rows", "set_heading", "set_input_target", "shift_gains", "simulate", "step_arrays", "control_batch", "strictly_inside",
    "track",
]

F = NDArray[np.float64]


def _dense(dyn: F) -> tuple[F, F]:
    a, b = dyn[:3], dyn[3]
    A = np.kron(np.eye(3), a)
    B = np.kron(np.eye(3), b.reshape(3, 1))
    return A, B


def evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx) -> float:
    """Twin of :func:`fovmpc.solver.kernels.evaluate` (same outputs, written in place)."""
    A, B = _dense(dyn)
    n = U.shape[0]
    slo[:] = U - ubox[0]
    shi[:] = ubox[1] - U
    pos = X[:, [0, 3, 6]]
    sx[:] = bx - np.einsum("ijk,ik->ij", G, pos)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside_u = (slo > 0) & (shi > 0)
        gu = np.where(inside_u, mu_u * (1.0 / shi - 1.0 / slo), np.nan)
        gx = np.where(sx > 0, mu_x / sx, np.nan)
    ru[:] = U @ R2.T + gu - V @ B + lin[:, :3]
    v_next = np.vstack([V[1:], np.zeros((1, 9))])
    rx[:] = X @ Q2.T + V - v_next @ A
    rx[:, [0, 3, 6]] += lin[:, 3:] + np.einsum("ijk,ij->ik", G, gx)
    x_prev = np.vstack([x0[None, :], X[:-1]])
    rp[:] = X - x_prev @ A.T - U @ B.T - w
    return float(np.sqrt(np.sum(ru**2) + np.sum(rx**2) + np.sum(rp**2))) if n else 0.0


def hessian_blocks(dyn: F, Q2: F, R2: F, G: F, mu_x: float, mu_u: float, slo: F, shi: F, sx: F) -> tuple[F, F]:
    """Per-stage Hessian blocks ``R̃_i`` (N, 3, 3) and ``Q̃_i`` (N, 9, 9) of the barrier objective."""
    n = slo.shape[0]
    Rt = np.repeat(R2[None], n, axis=0).copy()
    Rt[:, range(3), range(3)] += mu_u * (1.0 / slo**2 + 1.0 / shi**2)
    Qt = np.repeat(Q2[None], n, axis=0).copy()
    Hp = np.einsum("ijk,ij,ijl->ikl", G, mu_x / sx**2, G)
    Qt[np.ix_(range(n), [0, 3, 6], [0, 3, 6])] += Hp
    return Rt, Qt


def direction(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, *work) -> None:
    """Twin of :func:`fovmpc.solver.kernels.direction`: the same Riccati recursion, dense (the gains are
    written into ``work[0]`` (N, 3, 9) when given, as the kernel's ``K``)."""
    A, B = _dense(dyn)
    n = dU.shape[0]
    Rt, Qt = hessian_blocks(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx)
    Ks = np.zeros((n, 3, 9))
    ks = np.zeros((n, 3))
    P = Qt[n - 1].copy()
    p = rx[n - 1].copy()
    for i in range(n - 1, -1, -1):
        c = -rp[i]
        huu = Rt[i] + B.T @ P @ B
        hux = B.T @ P @ A
        hu = ru[i] + B.T @ (P @ c + p)
        Ks[i] = -np.linalg.solve(huu, hux)
        ks[i] = -np.linalg.solve(huu, hu)
        if i > 0:
            p = rx[i - 1] + A.T @ (P @ c + p) + hux.T @ ks[i]
            P = Qt[i - 1] + A.T @ P @ A + hux.T @ Ks[i]
            P = 0.5 * (P + P.T)
    if work:
        work[0][:] = Ks
    dx = np.zeros(9)
    for i in range(n):
        du = Ks[i] @ dx + ks[i]
        dx = A @ dx + B @ du - rp[i]
        dU[i] = du
        dX[i] = dx
    dv = np.zeros(9)
    for i in range(n - 1, -1, -1):
        dv = -(Qt[i] @ dX[i] + rx[i]) + A.T @ dv
        dV[i] = dv


def set_heading(a: F, g0: F, th: F, G: F, lin: F) -> bool:
    """Twin of :func:`fovmpc.solver.kernels.set_heading`: the rows of
    :func:`fovmpc.constraints.rotate_rows`, and ``lin[:, 3:] = −R_z(θ_i) g0``."""
    if not np.isfinite(th).all():
        return False
    rotate_rows(a, th, out=G[:, : a.shape[0]])  # the field-of-view rows; extra rows after them untouched
    lin[:, 3:] = -rotate_rows(g0[None, :], th)[:, 0, :]
    return True


def set_extra_rows(rows: F, b: F, m: int, G: F, bx: F) -> int:
    """Twin of :func:`fovmpc.solver.kernels.set_extra_rows`."""
    if not np.isfinite(rows).all():
        return 1
    if not np.isfinite(b).all():
        return 2
    if np.any(np.all(rows == 0.0, axis=2)):
        return 3
    k = rows.shape[1]
    G[:, m : m + k] = rows
    bx[:, m : m + k] = b
    return 0


def set_input_target(uref: F, R2: F, ubox: F, mu_u: float, recentred: bool, lin: F) -> bool:
    """Twin of :func:`fovmpc.solver.kernels.set_input_target`."""
    if not np.isfinite(uref).all():
        return False
    g = uref @ R2.T
    if recentred:
        g = g + mu_u * (1.0 / (ubox[1] - uref) - 1.0 / (uref - ubox[0]))
    lin[:, :3] = -g
    return True


def strictly_inside(U: F, X: F, G: F, bx: F, ubox: F) -> bool:
    """Twin of :func:`fovmpc.solver.kernels.strictly_inside`."""
    s = bx - np.einsum("ijk,ik->ij", G, X[:, [0, 3, 6]])
    return bool(np.all(U - ubox[0] > 0) and np.all(ubox[1] - U > 0) and np.all(s > 0))


def simulate(x0: F, w: F, U: F, dyn: F, X: F) -> None:
    """Twin of :func:`fovmpc.solver.kernels.simulate`."""
    A, B = _dense(dyn)
    x = x0
    for i in range(U.shape[0]):
        x = A @ x + B @ U[i] + w[i]
        X[i] = x


def newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, out_i, out_f) -> None:
    """Twin of :func:`fovmpc.solver.kernels.newton` (Algorithm 1 with both line searches)."""
    mu_x, mu_u, tol, alpha, beta = (float(par[j]) for j in (kn.P_MU_X, kn.P_MU_U, kn.P_TOL, kn.P_ALPHA, kn.P_BETA))
    max_iter, max_bt = int(ipar[kn.I_MAX_ITER]), int(ipar[kn.I_MAX_BACKTRACK])
    paper = int(ipar[kn.I_MODE]) == kn.MODE_PAPER
    n, m = U.shape[0], G.shape[1]

    def buffers():
        return [np.empty((n, 3)), np.empty((n, 9)), np.empty((n, 9)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, m))]

    def ev(u, x, v, buf):
        return evaluate(x0, w, u, x, v, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, *buf)

    cur = buffers()
    res = ev(U, X, V, cur)
    if tol <= 0.0:
        tol = kn.RESIDUAL_FLOOR
    dU, dX, dV = np.empty((n, 3)), np.empty((n, 9)), np.empty((n, 9))
    o = kn.gain_offset(n, m)
    K = fw[o : o + 27 * n].reshape(n, 3, 9)  # the gains stay in the workspace, as in the kernel
    it = backtracks = 0
    status = kn.S_MAX_ITER
    while res > tol:
        if it >= max_iter:
            break
        ru, rx, rp, slo, shi, sx = cur
        direction(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K)
        d, nb = 1.0, 0
        if not paper:
            while not strictly_inside(U + d * dU, X + d * dX, G, bx, ubox):
                d *= beta
                nb += 1
                if nb > max_bt:
                    break
            if nb > max_bt:
                status = kn.S_STALLED
                break
        trial = buffers()
        tres = ev(U + d * dU, X + d * dX, V + d * dV, trial)
        cap = kn._PAPER_BACKTRACK_CAP if paper else max_bt
        while tres > (1.0 - alpha * d) * res:
            d *= beta
            nb += 1
            if nb > cap:
                break
            tres = ev(U + d * dU, X + d * dX, V + d * dV, trial)
        backtracks += nb
        if nb > cap:
            status = kn.S_STALLED
            break
        U += d * dU
        X += d * dX
        V += d * dV
        cur, res = trial, tres
        it += 1
    if res <= tol:
        status = kn.S_SOLVED
    elif not np.isfinite(res):
        status = kn.S_NON_FINITE
    out_i[kn.O_STATUS] = status
    out_i[kn.O_ITER] = it
    out_i[kn.O_BACKTRACK] = backtracks
    out_f[0] = res


def track(x0, w, Ug, Xg, xg0, cold, hover, uin, dyn, Kfb, GK, use_gk, Uo, Xo) -> None:
    """Twin of :func:`fovmpc.solver.kernels.track`."""
    A, B = _dense(dyn)
    n = Uo.shape[0]
    x = x0
    for i in range(n):
        u = hover.copy() if cold else np.where(np.isfinite(Ug[i]), Ug[i], hover)
        ref = np.zeros(9) if cold else (xg0 if i == 0 else Xg[i - 1])
        d = np.where(np.isfinite(x - ref), x - ref, 0.0)
        u = u + GK[i] @ d if use_gk else u - Kfb @ d
        Uo[i] = np.clip(u, uin[0], uin[1])
        x = A @ x + B @ Uo[i] + w[i]
        Xo[i] = x


def prepare(x0, w, U, X, V, src_U, src_X, src_x0, use_src, hover, uin, dyn, Kfb, GK, use_gk, G, bx, ubox, paper, Usim,
            Xsim) -> int:
    """Twin of :func:`fovmpc.solver.kernels.prepare`."""
    if not (np.isfinite(x0).all() and np.isfinite(w).all()):
        return kn.S_INVALID_INPUT
    V[:] = 0.0
    if paper:
        U[:] = src_U if use_src else hover
        X[:] = src_X if use_src else 0.0
        return 0
    gk = use_src and use_gk
    attempts = [(not use_src, gk)] + ([(False, False)] if gk else []) + ([(True, False)] if use_src else [])
    for cold, with_gk in attempts:
        track(x0, w, src_U, src_X, src_x0, cold, hover, uin, dyn, Kfb, GK, with_gk, Usim, Xsim)
        ok = strictly_inside(Usim, Xsim, G, bx, ubox)
        if ok:
            break
    U[:] = Usim
    X[:] = Xsim
    return 0 if ok else kn.S_NEED_PHASE1


def _split(pos: float, jmax: int) -> tuple[int, float]:
    """Twin of ``kernels._split``."""
    eps = kn._STAGE_EPS
    if pos >= jmax - eps:
        return jmax, 0.0
    j = int(np.floor(pos + eps))
    f = pos - j
    return j, (0.0 if f < eps else f)


def plan_stage(age: float, n: int) -> int:
    """Twin of :func:`fovmpc.solver.kernels.plan_stage`."""
    return _split(age, n - 1)[0]


def shift_guess(s: float, SU: F, SX: F, SX0: F, GU: F, GX: F, GX0: F) -> None:
    """Twin of :func:`fovmpc.solver.kernels.shift_guess` (interpolation on the stage grid)."""
    n = SU.shape[0]
    grid = np.vstack([SX0[None, :], SX])  # x_0 … x_N

    def at(rows: F, pos: float, jmax: int) -> F:
        j, f = _split(pos, jmax)
        return rows[j].copy() if f == 0.0 else (1.0 - f) * rows[j] + f * rows[j + 1]

    GU[:] = [at(SU, s + i, n - 1) for i in range(n)]
    GX0[:] = at(grid, s, n)
    GX[:] = [at(grid, s + i + 1, n) for i in range(n)]


def shift_gains(s: float, SK: F, GK: F) -> None:
    """Twin of :func:`fovmpc.solver.kernels.shift_gains`."""
    n = SK.shape[0]
    for i in range(n):
        j, f = _split(s + i, n - 1)
        GK[i] = SK[j] if f == 0.0 else (1.0 - f) * SK[j] + f * SK[j + 1]


def restart_update(status, x0, U, X, fixed_iter, restart, shift, G, bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem,
                   u_out, K, SK) -> int:
    """Twin of :func:`fovmpc.solver.kernels.restart_update`."""
    ok = status == kn.S_SOLVED or (fixed_iter and status in (kn.S_MAX_ITER, kn.S_STALLED))
    ok = ok and bool(np.isfinite(U).all() and np.isfinite(X).all()) and strictly_inside(U, X, G, bx, ubox)
    if restart and not ok:
        if not mem[kn.M_HAS_PLAN]:
            mem[kn.M_PLAN_AGE] = 0
            fmem[kn.F_PLAN_AGE] = 0.0
            u_out[:] = hover
            return kn.R_NO_PLAN
        mem[kn.M_PLAN_AGE] += 1
        fmem[kn.F_PLAN_AGE] += shift
        u_out[:] = PLAN[plan_stage(float(fmem[kn.F_PLAN_AGE]), U.shape[0])]
        return kn.R_SOLVER_FAILED
    SU[:] = U
    SX[:] = X
    SX0[:] = x0
    mem[kn.M_HAS_GUESS] = 1
    mem[kn.M_PENDING] = 1
    mem[kn.M_PLAN_AGE] = 0
    fmem[kn.F_PLAN_AGE] = 0.0
    mem[kn.M_HAS_GAIN] = int(ok)
    if ok:
        SK[:] = K
    if restart:
        PLAN[:] = U
        mem[kn.M_HAS_PLAN] = 1
    finite = bool(np.isfinite(U[0]).all())
    u_out[:] = U[0] if finite else hover
    return kn.R_NONE if finite else kn.R_NON_FINITE_INPUT


def control_step(x0: F, w: F, work: F, iwork: NDArray[np.int64], state: F, istate: NDArray[np.int64], data: F,
                 par: F, ipar: NDArray[np.int64]) -> None:
    """Twin of :func:`fovmpc.solver.kernels.control_step`: the groups carved by name with
    :class:`fovmpc.solver.layout.WorkspaceLayout`, then :func:`step_arrays` on the segments."""
    n = w.shape[0]
    c = L.DATA_OFF[-1]
    lay = L.WorkspaceLayout(n, (data.shape[0] - c[0] * n - c[2]) // (c[1] * n))
    v = lay.work.views(work) | lay.iwork.views(iwork) | lay.state.views(state) | lay.istate.views(istate)
    v |= lay.data.views(data)
    ma = lay.rows - int(ipar[kn.I_XMAX]) + int(ipar[kn.I_XROWS])  # the active rows (kernels.control_step)
    for key, shape in (("G", (n, ma, 3)), ("bx", (n, ma))):
        seg = lay.data[key]
        v[key] = data[seg.offset : seg.offset + math.prod(shape)].reshape(shape)
    snap = lay.snapshot.views(v["snap"])
    names = ("GU", "GX", "GX0", "SU", "SX", "SX0", "PLAN", "SK", "GK", "mem", "fmem", "hover", "uin", "dyn", "Kfb", "Q2",
             "R2", "G", "bx", "ubox", "lin")  # step_arrays' argument order
    step_arrays(x0, w, snap["U"], snap["X"], snap["V"], *(v[k] for k in names), par, ipar, v["fw"], v["iw"],
                v["out_i"], snap["res"], snap["u"], v["Usim"], v["Xsim"],
                *(v[k] for k in ("lpA", "lpsl", "lpfw", "lpU", "lpoi", "lpof")))


def step_arrays(x0, w, U, X, V, GU, GX, GX0, SU, SX, SX0, PLAN, SK, GK, mem, fmem, hover, uin, dyn, Kfb, Q2, R2, G,
                bx, ubox, lin, par, ipar, fw, iw, out_i, out_f, u_out, Usim, Xsim, lpA, lpsl, lpfw, lpU, lpoi,
                lpof) -> None:
    """Twin of :func:`fovmpc.solver.kernels.step_arrays` (phase I by :func:`fovmpc.solver.lp.ipm_numpy`)."""
    paper = int(ipar[kn.I_MODE]) == kn.MODE_PAPER
    iw[0] = 0
    if mem[kn.M_PENDING] == 1:
        if not (np.isfinite(x0).all() and np.isfinite(w).all()):
            out_i[kn.O_STATUS] = kn.S_INVALID_INPUT
            return
        shift_guess(float(par[kn.P_SHIFT]), SU, SX, SX0, GU, GX, GX0)
        if int(ipar[kn.I_WARM]) == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1:
            shift_gains(float(par[kn.P_SHIFT]), SK, GK)
        mem[kn.M_PENDING] = 0
    use_gk = int(ipar[kn.I_WARM]) == kn.WARM_SENSITIVITY and mem[kn.M_HAS_GAIN] == 1
    code = prepare(x0, w, U, X, V, GU, GX, GX0, mem[kn.M_HAS_GUESS] == 1, hover, uin, dyn, Kfb, GK, use_gk, G, bx, ubox,
                   paper, Usim, Xsim)
    recovery = False
    if code == kn.S_NEED_PHASE1 and int(ipar[kn.I_PHASE1]) == 1:
        iw[0] = 1
        feasible, solved = phase_one(x0, w, U, X, dyn, G, bx, ubox, float(par[kn.P_TMAX]), int(ipar[kn.I_LP_ITER]),
                                     int(ipar[kn.I_LP_WARM]), lpA, lpsl, lpfw, lpU, lpoi, lpof)
        if feasible:
            newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, out_i, out_f)
        else:
            out_i[kn.O_STATUS] = kn.S_INFEASIBLE
            out_i[kn.O_ITER] = 0
            out_i[kn.O_BACKTRACK] = 0
            out_f[0] = np.nan
        recovery = solved and not feasible
    elif code != 0:
        out_i[kn.O_STATUS] = code
        return
    else:
        newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, out_i, out_f)
    n = U.shape[0]
    o = kn.gain_offset(n, G.shape[1])
    out_i[3] = restart_update(int(out_i[kn.O_STATUS]), x0, U, X, par[kn.P_TOL] == 0.0, ipar[kn.I_RESTART] == 1,
                              float(par[kn.P_SHIFT]), G, bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem, u_out,
                              fw[o : o + 27 * n].reshape(n, 3, 9), SK)
    if recovery and int(ipar[kn.I_RECOVERY]) == 1:
        u_out[:] = U[0]
        out_i[3] = kn.R_RECOVERY


def phase_one(x0, w, U, X, dyn, G, bx, ubox, t_max, max_iter, warm, lpA, lpsl, lpfw, lpU, lpoi,
              lpof) -> tuple[bool, bool]:
    """Twin of :func:`fovmpc.solver.kernels.phase_one`."""
    lp.ipm_numpy(x0, w, lpU, lpA, lpsl, G, bx, ubox, t_max, max_iter, warm, lpfw, lpoi, lpof)
    if lpoi[0] == lp.LP_FAILED:
        return False, False
    U[:] = lpU
    simulate(x0, w, U, dyn, X)
    return bool(lpof[1] > lp.FEASIBLE_MARGIN), True


def control_batch(X0, W, active, work, iwork, state, istate, data, par, ipar) -> None:
    """Twin of :func:`fovmpc.solver.batch.control_batch` (the problems one after the other)."""
    for k in np.flatnonzero(active):
        control_step(X0[k], W[k], work[k], iwork[k], state[k], istate[k], data, par, ipar)


def control_packed(x0: F, w: F, fb: F, ib: NDArray[np.int64], fo: NDArray[np.int64], io: NDArray[np.int64]) -> None:
    """Twin of :func:`fovmpc.solver.kernels.control_packed`: the groups of the packed buffers, then
    :func:`control_step` on them."""
    f0, f1, f2, f3, f4 = (int(fo[j]) for j in (0, kn._PF_STATE, kn._PF_DATA, kn._PF_PAR, kn._PF_END))
    i0, i1, i2, i3 = (int(io[j]) for j in (0, kn._PI_ISTATE, kn._PI_IPAR, kn._PI_END))
    control_step(x0, w, fb[f0:f1], ib[i0:i1], fb[f1:f2], ib[i1:i2], fb[f2:f3], fb[f3:f4], ib[i2:i3])


def control_fast(x0: F, w: F, u_out: F, fb: F, ib: NDArray[np.int64], off: NDArray[np.int64]) -> int:
    """Twin of :func:`fovmpc.solver.kernels.fast_entry`'s kernel (``kernels._control_fast``): ``w`` (9,)
    broadcast into the work group's ``W`` segment, :func:`control_step`, the input clipped into the box."""
    if x0.shape != (9,) or w.shape != (9,) or u_out.shape != (3,):
        return kn.S_BAD_ARGUMENT
    n = int(off[9])
    work, state, data, par = (fb[int(off[j]) : int(off[j + 1])] for j in range(4))
    iwork, istate, ipar = (ib[int(off[j]) : int(off[j + 1])] for j in range(5, 8))
    c = L.DATA_OFF[-1]
    lay = L.WorkspaceLayout(n, (data.shape[0] - c[0] * n - c[2]) // (c[1] * n))
    W = lay.work.view(work, "W")
    W[:] = w
    control_step(x0, W, work, iwork, state, istate, data, par, ipar)
    out_i, iw = lay.iwork.view(iwork, "out_i"), lay.iwork.view(iwork, "iw")
    if out_i[kn.O_STATUS] < 0:
        return int(out_i[kn.O_STATUS])
    u, box = lay.work.view(work, "snap")[:3], lay.data.view(data, "ubox")
    clipped = not bool(np.all((box[0] <= u) & (u <= box[1])))
    u_out[:] = np.clip(u, box[0], box[1]) if clipped else u
    iw[1] = int(clipped)
    return int(out_i[3])
