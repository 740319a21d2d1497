"""The hard-constrained MPC QP: the barrier problem's natural peer, for OSQP (sparse) and DAQP (dense).

Same horizon, weights (paper convention, no ½), dynamics, input box and field of view as
:class:`fovmpc.BarrierMPC`, with the barrier terms replaced by hard constraints::

    minimise   Σ_{i=0}^{N-1} x_{i+1}ᵀ Q x_{i+1} + u_iᵀ R u_i
    subject to x_{i+1} = A x_i + B u_i + ω,  u_min ≤ u_i ≤ u_max,  F_x x_{i+1} ≤ b_x,  x_0 given.

Sparse form (OSQP, ``½ zᵀ P z``): ``z = [u_0, x_1, u_1, x_2, …, u_{N-1}, x_N]`` and
``P = 2·blkdiag(R, Q, …, R, Q)``; only ``l`` and ``u`` depend on ``(x_0, ω)``.

Soft form (OSQP, :class:`OsqpSoftMPC`): the same sparse QP with the field-of-view rows softened by one
slack per row, ``F_x x_{i+1} − σ_i ≤ b_x``, ``σ ≥ 0``, and the penalty ``ρ₁ Σσ + ρ₂ Σσ²`` added to the cost
(an exact L1 penalty, with a small quadratic term that keeps the slacks' Hessian positive): it has a
solution on every step, also where the hard QP is infeasible, and where the hard QP is feasible and
``ρ₁`` exceeds its multipliers it has the hard QP's solution with ``σ = 0``.

Condensed form (DAQP): the states are eliminated, ``X = Φ x_0 + Γ U + Ψ ω``, giving
``H = 2(Γᵀ Q̄ Γ + R̄)``, ``f = 2 Γᵀ Q̄ (Φ x_0 + Ψ ω)``, the input box as simple bounds and
``F̄ Γ U ≤ b̄ − F̄ (Φ x_0 + Ψ ω)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ..config import MPCConfig
from ..constraints import fov_constraints
from ..lazy import optional_import
from ..model import NU, NX, discrete_model

__all__ = [
    "OSQP_SETTINGS",
    "SOFT_L1",
    "SOFT_L2",
    "CondensedQP",
    "DaqpMPC",
    "OsqpMPC",
    "OsqpSoftMPC",
    "QPSolution",
    "SparseQP",
    "condensed_qp",
    "unconstrained_optimum",
    "solve_qp_cvxpy",
    "sparse_qp",
]

F = NDArray[np.float64]

#: OSQP settings for MPC (its documented MPC example: warm start on; polishing is off by default in 1.x).
#: ``eps_abs = eps_rel = 1e-4`` is ten times tighter than OSQP 1.x's default 1e-3 (our barrier solve goes to
#: ``‖ρ‖ ≤ 1e-8``); the benchmark also records OSQP at its library defaults.
OSQP_SETTINGS: dict[str, float | bool | int] = dict(
    eps_abs=1e-4, eps_rel=1e-4, polishing=False, warm_starting=True, verbose=False
)


#: :class:`OsqpSoftMPC`'s slack penalty ``ρ₁ Σσ + ρ₂ Σσ²`` (σ in m): ``ρ₁`` (per m) above the hard QP's
#: field-of-view multipliers on the benchmark's active steps, so that a feasible QP keeps ``σ = 0`` (with
#: ``ρ₁ = 1e3`` some feasible steps took slack and their input moved by metres per s²; measured in
#: docs/performance.md), and no larger (OSQP's iterations grow with it); ``ρ₂`` (per m²) only makes the
#: slacks' block of ``P`` positive.
SOFT_L1 = 1e4
SOFT_L2 = 1.0


@dataclass(frozen=True)
class SparseQP:
    """The sparse QP ``min ½ zᵀ P z  s.t.  l ≤ A z ≤ u`` for one horizon.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (12N, 12N)
        Upper triangle of ``2·blkdiag(R, Q, …)``.
    A : scipy.sparse.csc_matrix, shape (9N + 3N + 6N, 12N)
        Rows: dynamics (equalities), input box, field of view.
    l, u : ndarray
        Bounds at ``x_0 = 0, ω = 0`` (use :meth:`bounds` for other data).
    n_dyn, n_box, n_fov : int
        Row counts of the three blocks.
    A_d : ndarray, shape (9, 9)
        Dynamics matrix (for the right-hand side ``A_d x_0 + ω``).
    """

    P: sp.csc_matrix
    A: sp.csc_matrix
    l: F
    u: F
    n_dyn: int
    n_box: int
    n_fov: int
    A_d: F

    def bounds(self, x0: F, w: F, l: F | None = None, u: F | None = None) -> tuple[F, F]:
        """Bounds for ``(x_0, ω)``, written into ``l``, ``u`` when given (only the dynamics rows change)."""
        l = self.l.copy() if l is None else l
        u = self.u.copy() if u is None else u
        nd = self.n_dyn
        rhs = l[:nd].reshape(-1, NX)
        rhs[:] = w
        rhs[0] += self.A_d @ x0
        u[:nd] = l[:nd]
        return l, u

    @staticmethod
    def split(z: F, horizon: int) -> tuple[F, F]:
        """``z`` → inputs (N, 3) and states (N, 9)."""
        stages = np.asarray(z).reshape(horizon, NU + NX)
        return stages[:, :NU], stages[:, NU:]


def sparse_qp(config: MPCConfig) -> SparseQP:
    """Build the sparse hard-constrained QP of ``config`` (see the module docstring).

    Parameters
    ----------
    config : MPCConfig
    """
    n = config.horizon
    model = discrete_model(config.dt)
    f_x, b_x = fov_constraints(config.fov, config.reference)
    ns = NU + NX
    nz = n * ns
    P = sp.block_diag([sp.block_diag([2.0 * config.R, 2.0 * config.Q])] * n, format="csc")
    # dynamics rows of stage i:  x_{i+1} − A x_i − B u_i = ω (+ A x_0 for i = 0)
    dyn = sp.lil_matrix((n * NX, nz))
    for i in range(n):
        r = slice(i * NX, (i + 1) * NX)
        dyn[r, i * ns : i * ns + NU] = -model.B
        dyn[r, i * ns + NU : (i + 1) * ns] = np.eye(NX)
        if i > 0:
            dyn[r, (i - 1) * ns + NU : i * ns] = -model.A
    sel_u = sp.lil_matrix((n * NU, nz))
    sel_x = sp.lil_matrix((n * f_x.shape[0], nz))
    m = f_x.shape[0]
    for i in range(n):
        sel_u[i * NU : (i + 1) * NU, i * ns : i * ns + NU] = np.eye(NU)
        sel_x[i * m : (i + 1) * m, i * ns + NU : (i + 1) * ns] = f_x
    A = sp.vstack([dyn.tocsr(), sel_u.tocsr(), sel_x.tocsr()], format="csc")
    A.eliminate_zeros()
    l = np.concatenate([np.zeros(n * NX), np.tile(config.u_min, n), np.full(n * m, -np.inf)])
    u = np.concatenate([np.zeros(n * NX), np.tile(config.u_max, n), np.tile(b_x, n)])
    return SparseQP(sp.triu(P, format="csc"), A, l, u, n * NX, n * NU, n * m, np.array(model.A))


@dataclass(frozen=True)
class CondensedQP:
    """The condensed (dense) QP in the inputs ``U = [u_0; …; u_{N-1}]`` (3N,).

    ``X = Φ x_0 + Γ U + Ψ ω``; ``½ Uᵀ H U + fᵀ U`` with ``f = Fx x_0 + Fw ω``; simple bounds
    ``lb ≤ U ≤ ub``; general rows ``C U ≤ d − Dx x_0 − Dw ω``. ``L = [Fx Fw; −Dx −Dw]`` gives the per-step
    data in one product (:meth:`linear`).
    """

    H: F
    Fx: F
    Fw: F
    lb: F
    ub: F
    C: F
    d: F
    Dx: F
    Dw: F
    Phi: F
    Gamma: F
    Psi: F
    L: F

    def linear(self, x0: F, w: F, xw: F | None = None, out: F | None = None) -> tuple[F, F]:
        """Cost vector ``f`` (3N,) and general-row upper bound ``d − Dx x_0 − Dw ω`` for ``(x_0, ω)``, by one
        product with ``L``; into the preallocated ``xw`` (18,) and ``out`` (3N + rows,) when given (then both
        results are views of ``out``: no allocation per step)."""
        xw = np.empty(2 * NX) if xw is None else xw
        xw[:NX] = x0
        xw[NX:] = w
        out = np.dot(self.L, xw, out=out)
        nu = self.H.shape[0]
        bound = out[nu:]
        np.add(self.d, bound, out=bound)
        return out[:nu], bound

    def states(self, U: F, x0: F, w: F) -> F:
        """Predicted states (N, 9) of inputs ``U`` (3N,)."""
        return (self.Phi @ x0 + self.Gamma @ U + self.Psi @ w).reshape(-1, NX)


def unconstrained_optimum(qp: CondensedQP, measured: F, w: F) -> tuple[F, NDArray[np.bool_]]:
    """First input of the QP's unconstrained minimiser on each state, and whether that minimiser is
    strictly feasible (then no constraint is active at the QP's solution).

    Parameters
    ----------
    qp : CondensedQP
    measured, w : ndarray, shape (T, 9)

    Returns
    -------
    u0 : ndarray, shape (T, 3)
    inactive : ndarray of bool, shape (T,)
    """
    T = measured.shape[0]
    inactive = np.zeros(T, dtype=bool)
    u0 = np.empty((T, NU))
    Hinv = np.linalg.inv(qp.H)
    for k in range(T):
        f, d = qp.linear(measured[k], w[k])
        U = -Hinv @ f
        u0[k] = U[:NU]
        inactive[k] = bool(np.all(U > qp.lb + 1e-6) and np.all(U < qp.ub - 1e-6) and np.all(qp.C @ U < d - 1e-6))
    return u0, inactive


def condensed_qp(config: MPCConfig) -> CondensedQP:
    """Build the condensed QP of ``config`` (see the module docstring).

    Parameters
    ----------
    config : MPCConfig
    """
    n = config.horizon
    model = discrete_model(config.dt)
    A, B = np.array(model.A), np.array(model.B)
    f_x, b_x = fov_constraints(config.fov, config.reference)
    apow = [np.eye(NX)]
    for _ in range(n):
        apow.append(A @ apow[-1])
    Phi = np.vstack([apow[i + 1] for i in range(n)])
    Gamma = np.zeros((n * NX, n * NU))
    Psi = np.zeros((n * NX, NX))
    acc = np.zeros((NX, NX))
    for i in range(n):
        acc = acc + apow[i]
        Psi[i * NX : (i + 1) * NX] = acc
        for k in range(i + 1):
            Gamma[i * NX : (i + 1) * NX, k * NU : (k + 1) * NU] = apow[i - k] @ B
    Qbar = np.kron(np.eye(n), config.Q)
    Rbar = np.kron(np.eye(n), config.R)
    H = 2.0 * (Gamma.T @ Qbar @ Gamma + Rbar)
    H = 0.5 * (H + H.T)
    GQ = 2.0 * Gamma.T @ Qbar
    Fbar = np.kron(np.eye(n), f_x)
    return CondensedQP(
        H=H,
        Fx=GQ @ Phi,
        Fw=GQ @ Psi,
        lb=np.tile(config.u_min, n),
        ub=np.tile(config.u_max, n),
        C=Fbar @ Gamma,
        d=np.tile(b_x, n),
        Dx=Fbar @ Phi,
        Dw=Fbar @ Psi,
        Phi=Phi,
        Gamma=Gamma,
        Psi=Psi,
        L=np.ascontiguousarray(np.block([[GQ @ Phi, GQ @ Psi], [-(Fbar @ Phi), -(Fbar @ Psi)]])),
    )


@dataclass(frozen=True)
class QPSolution:
    """One QP solve of a peer.

    Attributes
    ----------
    u0 : ndarray, shape (3,)
        First input (NaN when the solver did not return a solution).
    ok : bool
        Whether the solver reports success.
    status : str
        The solver's own status.
    iterations : int
    internal_s : float
        The solve time the solver itself reports (its C code, without the Python wrapper), in s.
    """

    u0: F
    ok: bool
    status: str
    iterations: int
    internal_s: float = float("nan")


class OsqpMPC:
    """The sparse QP through OSQP: set up once, then per step update ``l``, ``u`` and solve.

    Parameters
    ----------
    config : MPCConfig
    **settings
        Overrides of :data:`OSQP_SETTINGS` (e.g. ``warm_starting=False`` for cold solves).
    """

    def __init__(self, config: MPCConfig, **settings: float | bool | int) -> None:
        osqp = optional_import("osqp", "bench", "the OSQP peer of fovmpc bench")
        self.qp = qp = sparse_qp(config)
        self.settings = dict(OSQP_SETTINGS)
        self.settings.update(settings)
        self._solver = osqp.OSQP()
        self._solver.setup(qp.P, np.zeros(qp.P.shape[0]), qp.A, qp.l.copy(), qp.u.copy(), **self.settings)
        self._l = qp.l.copy()
        self._u = qp.u.copy()
        self._nan = np.full(NU, np.nan)
        self.last_x: F | None = None

    def call(self, x0: F, w: F) -> object:
        """The solver call a user makes each step (what the benchmark times): update the bounds for
        ``(x_0, ω)`` and solve; returns OSQP's result, for :meth:`report`.

        Parameters
        ----------
        x0, w : ndarray, shape (9,)
        """
        self.qp.bounds(x0, w, self._l, self._u)
        s = self._solver
        s.update(l=self._l, u=self._u)
        return s.solve(raise_error=False)

    def report(self, r: object) -> QPSolution:
        """The first input and the status of :meth:`call`'s result (bookkeeping, not timed)."""
        info = r.info  # type: ignore[attr-defined]
        ok = info.status_val == 1  # OSQP_SOLVED
        x = r.x  # type: ignore[attr-defined]
        self.last_x = x
        u0 = x[:NU].copy() if (x is not None and np.all(np.isfinite(x[:NU]))) else self._nan.copy()
        return QPSolution(u0, bool(ok), str(info.status), int(info.iter), float(info.solve_time))

    def solve(self, x0: F, w: F) -> QPSolution:
        """:meth:`call`, then :meth:`report`: the first input and the status for ``(x_0, ω)``.

        Parameters
        ----------
        x0, w : ndarray, shape (9,)
        """
        return self.report(self.call(x0, w))


class OsqpSoftMPC:
    """The soft-constrained sparse QP (see the module docstring) through OSQP, warm-started like
    :class:`OsqpMPC`: a peer that returns an input on every step, also where the hard QP is infeasible
    (there our solver flies phase I's least violating plan and DAQP and OSQP report infeasibility).

    Variables ``[z, σ]``: the sparse QP's ``z`` (12N,) and one slack per field-of-view row (N·m,).

    Parameters
    ----------
    config : MPCConfig
    l1, l2 : float
        The penalty ``l1 Σσ + l2 Σσ²`` (per m, per m²; :data:`SOFT_L1`, :data:`SOFT_L2`).
    **settings
        Overrides of :data:`OSQP_SETTINGS`.
    """

    def __init__(self, config: MPCConfig, l1: float = SOFT_L1, l2: float = SOFT_L2,
                 **settings: float | bool | int) -> None:
        osqp = optional_import("osqp", "bench", "the OSQP peer of fovmpc bench")
        if not (np.isfinite(l1) and l1 > 0.0):
            raise ValueError(f"OsqpSoftMPC.l1 must be finite and > 0, got {l1!r}")
        if not (np.isfinite(l2) and l2 > 0.0):
            raise ValueError(f"OsqpSoftMPC.l2 must be finite and > 0, got {l2!r}")
        self.qp = qp = sparse_qp(config)
        nz, ns = qp.P.shape[0], qp.n_fov
        self.n_slack = ns
        self.settings = dict(OSQP_SETTINGS)
        self.settings.update(settings)
        P = sp.block_diag([qp.P, 2.0 * l2 * sp.identity(ns)], format="csc")
        q = np.concatenate([np.zeros(nz), np.full(ns, float(l1))])
        nh = qp.n_dyn + qp.n_box
        A = qp.A
        soft = sp.vstack([
            sp.hstack([A[:nh], sp.csc_matrix((nh, ns))]),
            sp.hstack([A[nh:], -sp.identity(ns)]),
            sp.hstack([sp.csc_matrix((ns, nz)), sp.identity(ns)]),
        ], format="csc")
        self._l = np.concatenate([qp.l, np.zeros(ns)])
        self._u = np.concatenate([qp.u, np.full(ns, np.inf)])
        self._solver = osqp.OSQP()
        self._solver.setup(sp.triu(P, format="csc"), q, soft, self._l.copy(), self._u.copy(), **self.settings)
        self._nan = np.full(NU, np.nan)
        self.last_x: F | None = None
        #: Largest slack of the last :meth:`report` (m): how far its plan leaves the field of view.
        self.last_max_slack = float("nan")

    def call(self, x0: F, w: F) -> object:
        """The solver call a user makes each step (what the benchmark times): update the dynamics rows'
        bounds for ``(x_0, ω)`` and solve; returns OSQP's result, for :meth:`report`.

        Parameters
        ----------
        x0, w : ndarray, shape (9,)
        """
        self.qp.bounds(x0, w, self._l, self._u)
        s = self._solver
        s.update(l=self._l, u=self._u)
        return s.solve(raise_error=False)

    def report(self, r: object) -> QPSolution:
        """The first input and the status of :meth:`call`'s result (bookkeeping, not timed); ``ok`` when
        OSQP solved it (also to its "inaccurate" tolerance), the input clipped to the box (OSQP's
        constraints hold to ``eps``)."""
        info = r.info  # type: ignore[attr-defined]
        ok = info.status_val in (1, 2)  # OSQP_SOLVED, OSQP_SOLVED_INACCURATE
        x = r.x  # type: ignore[attr-defined]
        self.last_x = x
        fine = x is not None and bool(np.all(np.isfinite(x)))
        if fine:
            u0 = np.clip(x[:NU], self.qp.l[self.qp.n_dyn:self.qp.n_dyn + NU], self.qp.u[self.qp.n_dyn:self.qp.n_dyn + NU])
            self.last_max_slack = float(np.max(x[x.shape[0] - self.n_slack:]))
        else:
            u0 = self._nan.copy()
            self.last_max_slack = float("nan")
        return QPSolution(u0, bool(ok and fine), str(info.status), int(info.iter), float(info.solve_time))

    def solve(self, x0: F, w: F) -> QPSolution:
        """:meth:`call`, then :meth:`report`.

        Parameters
        ----------
        x0, w : ndarray, shape (9,)
        """
        return self.report(self.call(x0, w))


class DaqpMPC:
    """The condensed QP through DAQP's reusable :class:`daqp.Model`: set up once, per step update ``f``
    and the bounds. DAQP warm-starts from the previous active set unless ``warm=False``.

    Parameters
    ----------
    config : MPCConfig
    warm : bool
        Reuse the previous active set (DAQP's default on ``update``); ``False`` resets it every step.
    **settings
        DAQP settings (``primal_tol``, ``dual_tol``, …); defaults are DAQP's own.
    """

    def __init__(self, config: MPCConfig, warm: bool = True, **settings: float | int) -> None:
        daqp = optional_import("daqp", "bench", "the DAQP peer of fovmpc bench")
        self.qp = qp = condensed_qp(config)
        self.warm = warm
        self._model = daqp.Model()
        self._nu = qp.H.shape[0]
        bu = np.concatenate([qp.ub, qp.d])
        bl = np.concatenate([qp.lb, np.full(qp.C.shape[0], -np.inf)])
        self._bu = np.ascontiguousarray(bu)
        self._bl = np.ascontiguousarray(bl)
        self._sense = np.zeros(bu.shape[0], dtype=np.int32)
        flag = self._model.setup(
            np.ascontiguousarray(qp.H), np.zeros(self._nu), np.ascontiguousarray(qp.C), self._bu, self._bl,
            self._sense,
        )
        exitflag = flag[0] if isinstance(flag, tuple) else flag
        if exitflag < 0:
            raise RuntimeError(f"DAQP setup failed with exit flag {exitflag}")
        if settings:
            self._model.settings = dict(settings)
        self._nan = np.full(NU, np.nan)
        self.last_U: F | None = None
        # CondensedQP.linear into preallocated buffers, its bound written straight into bupper's tail
        self._xw = np.zeros(2 * NX)
        self._lin = np.zeros(qp.L.shape[0])
        self._f, self._lin_d = self._lin[: self._nu], self._lin[self._nu :]
        self._bu_d = self._bu[self._nu :]

    def call(self, x0: F, w: F) -> tuple[F, float, int, dict[str, object]]:
        """The solver call a user makes each step (what the benchmark times): ``f`` and the general rows'
        upper bounds for ``(x_0, ω)`` (:meth:`CondensedQP.linear`'s product with ``L``, written in line into
        DAQP's buffers: the method call and a copy of the bound cost the peer 6–7 % of its call), then
        DAQP's update and solve; returns DAQP's ``(x, fval, exitflag, info)``.

        Parameters
        ----------
        x0, w : ndarray, shape (9,)
        """
        xw = self._xw
        xw[:NX] = x0
        xw[NX:] = w
        np.dot(self.qp.L, xw, out=self._lin)
        np.add(self.qp.d, self._lin_d, out=self._bu_d)
        if self.warm:
            self._model.update(f=self._f, bupper=self._bu)
        else:
            self._model.update(f=self._f, bupper=self._bu, blower=self._bl, sense=self._sense)
        return self._model.solve()

    def report(self, out: tuple[F, float, int, dict[str, object]]) -> QPSolution:
        """The first input and the status of :meth:`call`'s output (bookkeeping, not timed)."""
        U, _, exitflag, info = out
        self.last_U = U
        ok = exitflag == 1
        u0 = np.array(U[:NU], dtype=float) if ok else self._nan.copy()
        return QPSolution(
            u0, bool(ok), str(int(exitflag)), int(info.get("iterations", -1)), float(info.get("solve_time", np.nan))
        )

    def solve(self, x0: F, w: F) -> QPSolution:
        """:meth:`call`, then :meth:`report`: update ``f`` and the general rows' upper bounds for
        ``(x_0, ω)``, solve, and return the first input and the status.

        Parameters
        ----------
        x0, w : ndarray, shape (9,)
        """
        return self.report(self.call(x0, w))


def solve_qp_cvxpy(config: MPCConfig, x0: ArrayLike, w: ArrayLike | None = None) -> tuple[F, F, str]:
    """The same hard-constrained QP through cvxpy + Clarabel (tight tolerances): the formulation check.

    Parameters
    ----------
    config : MPCConfig
    x0 : array_like, shape (9,)
    w : array_like, shape (9,), optional

    Returns
    -------
    inputs : ndarray, shape (N, 3)
    states : ndarray, shape (N, 9)
    status : str
    """
    cp = optional_import("cvxpy", "bench", "the cvxpy + Clarabel peer of fovmpc bench")
    optional_import("clarabel", "bench", "the cvxpy + Clarabel peer of fovmpc bench")
    model = discrete_model(config.dt)
    f_x, b_x = fov_constraints(config.fov, config.reference)
    n = config.horizon
    x0a = np.asarray(x0, dtype=float)
    wa = np.zeros(NX) if w is None else np.asarray(w, dtype=float)
    U = cp.Variable((n, NU))
    X = cp.Variable((n, NX))
    cons = []
    obj = 0
    for i in range(n):
        xp = x0a if i == 0 else X[i - 1]
        cons += [X[i] == model.A @ xp + model.B @ U[i] + wa, f_x @ X[i] <= b_x]
        cons += [U[i] >= config.u_min, U[i] <= config.u_max]
        obj += cp.quad_form(X[i], config.Q) + cp.quad_form(U[i], config.R)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    if U.value is None:
        return np.full((n, NU), np.nan), np.full((n, NX), np.nan), str(prob.status)
    return np.asarray(U.value), np.asarray(X.value), str(prob.status)
