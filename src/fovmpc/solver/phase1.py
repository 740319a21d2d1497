"""Phase I of the barrier solve: the most interior trajectory by a linear program, or, when no strictly
feasible trajectory exists, the least violating one (the recovery plan). The LP is solved by the
compiled interior point method of :mod:`fovmpc.solver.lp` (``MPCConfig.phase1 = "ipm"``) or by SciPy's
HiGHS (``"highs"``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model import NU, NX, POS, DiscreteModel
from . import lp

__all__ = ["FEASIBLE_MARGIN", "PhaseOne", "warm_up_linprog"]

F = NDArray[np.float64]

_LINPROG_READY = False

#: m: the plan's worst margin above which the LP's plan counts as strictly feasible.
FEASIBLE_MARGIN = lp.FEASIBLE_MARGIN


def warm_up_linprog() -> None:
    """The first HiGHS call in a process costs 0.15–0.5 s of one-time set-up; pay it at construction,
    not in the first control step that needs phase I."""
    global _LINPROG_READY
    if _LINPROG_READY:
        return
    from scipy.optimize import linprog

    linprog(np.array([1.0]), A_ub=np.array([[-1.0]]), b_ub=np.array([0.0]), bounds=[(None, 1.0)], method="highs")
    _LINPROG_READY = True


_IPM_READY = False


def _warm_up_ipm(ph: PhaseOne) -> None:
    """Load the compiled kernel (the first call in a process reads numba's cache: milliseconds) at
    construction, not in the first control step that needs phase I."""
    global _IPM_READY
    if not _IPM_READY:
        ph.solve(np.zeros(NX), np.zeros(NX), np.zeros((ph.n, NU)))
        _IPM_READY = True


class PhaseOne:
    """Phase I: the most interior trajectory, by a linear program over the inputs.

    maximise t  s.t.  a_jᵀ p_{i+1}(U) + ‖a_j‖ t ≤ c_j,  u_lo + t ≤ u_i ≤ u_hi − t,  u_lo ≤ u_i ≤ u_hi,
    t ≤ t_max, with the states eliminated through the dynamics. A strictly feasible trajectory exists
    iff t* > 0; when t* ≤ 0 the solution is the trajectory whose worst violation is smallest.
    The rows ``a_j`` may differ per stage (a turning camera) and the disturbance may be per stage.

    Parameters
    ----------
    model : DiscreteModel
    n : int
        Horizon ``N``.
    g : ndarray, shape (m, 3)
        The fixed field-of-view rows (on the position error).
    b : ndarray, shape (m,)
        Their right-hand sides, m.
    u_lo, u_hi : ndarray, shape (3,)
        Input box, m/s².
    method : {"ipm", "highs"}
        ``MPCConfig.phase1``.
    backend : {"numba", "numpy"}
        For ``"ipm"``: the compiled kernel :func:`fovmpc.solver.lp.ipm` or its NumPy twin.
    extra_rows : int, optional
        Room for this many more rows per stage (``G`` given to :meth:`solve` with up to ``m + extra_rows``
        rows: :meth:`fovmpc.BarrierMPC.control`'s ``extra_rows``); the workspace is sized for them once.
    warm : bool, optional
        For ``"ipm"``: start each LP from the last one's stored iterate (``MPCConfig.phase1_warm``;
        :func:`fovmpc.solver.lp.ipm`'s ``warm``); :meth:`reset` forgets it.

    Attributes
    ----------
    last_t : float
        The last LP's optimal ``t*`` in m (NaN before the first solve or when it failed).
    last_iterations : int
        Interior point iterations of the last solve (0 for HiGHS; both starts' when a warm one fell back).
    last_start : int
        How the last ``"ipm"`` solve started: :data:`fovmpc.solver.lp.START_COLD`, ``START_WARM`` or
        ``START_WARM_FAILED`` (the warm start did not converge and the cold one followed).
    A : ndarray, shape (9, 9)
        The model's ``A_d``; with ``lag`` (N,), the input-to-position response per lag
        (:func:`fovmpc.solver.lp.lag_response`), the interior point method's model data.
    t_max : float
        The cap on ``t``, m: a quarter of the input box's narrowest width.
    """

    def __init__(self, model: DiscreteModel, n: int, g: F, b: F, u_lo: F, u_hi: F, method: str = "ipm",
                 backend: str = "numba", *, extra_rows: int = 0, warm: bool = False) -> None:
        if method not in ("ipm", "highs"):
            raise ValueError(f"MPCConfig.phase1 must be 'ipm' or 'highs', got {method!r}")
        if backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
        A, B = model.A, model.B
        self.n = n
        self.method = method
        self.last_t = float("nan")
        self.last_iterations = 0
        self.last_start = lp.START_COLD
        self.warm = bool(warm)
        width = u_hi - u_lo
        self.u_lo_inner = u_lo + 1e-6 * width
        self.u_hi_inner = u_hi - 1e-6 * width
        self.u_lo, self.u_hi = u_lo, u_hi
        m = g.shape[0]
        self._g, self._b, self._m = g, b, m
        self._extra = int(extra_rows)
        self.t_max = 0.25 * float(width.min())
        # the LP kernel's model data (also the closed-loop step's phase I: BarrierMPC packs them)
        self.A = np.ascontiguousarray(A)
        self.lag = lp.lag_response(A, B, n)
        if method == "highs":
            self._build_highs(A, B, g, u_lo, u_hi)
            warm_up_linprog()
        else:
            self._build_ipm(A, B, g, b, u_lo, u_hi, backend)
            if backend == "numba":
                _warm_up_ipm(self)

    def _build_ipm(self, A: F, B: F, g: F, b: F, u_lo: F, u_hi: F, backend: str) -> None:
        """The interior point method's data and work arrays (built only for ``method="ipm"``, once)."""
        n, m = self.n, self._m
        self._G = np.ascontiguousarray(np.repeat(g[None, :, :], n, axis=0))
        self._bx = np.ascontiguousarray(np.repeat(b[None, :], n, axis=0))
        self._ubox = np.ascontiguousarray(np.vstack([u_lo, u_hi]))
        self._wn = np.zeros((n, NX))
        self._fw = np.zeros(lp.workspace_size(n, m + self._extra))
        self._Ub = np.zeros((n, NU))
        self._oi = np.zeros(2, dtype=np.int64)
        self._of = np.zeros(2)
        self._ipm = lp.ipm if backend == "numba" else lp.ipm_numpy

    def _build_highs(self, A: F, B: F, g: F, u_lo: F, u_hi: F) -> None:
        """The dense LP of ``linprog`` (built only for ``method="highs"``: O(N²) memory)."""
        n, m = self.n, self._m
        # p_{i+1} = Sx_i x0 + Sw_i w + Σ_k Su_{i,k} u_k   (positions only)
        Apow = [np.eye(NX)]
        for _ in range(n):
            Apow.append(A @ Apow[-1])
        self.Sx = np.stack([Apow[i + 1][POS] for i in range(n)])  # (n, 3, 9)
        acc = np.zeros((NX, NX))
        Sw = []
        for i in range(n):
            acc = acc + Apow[i]
            Sw.append(acc[POS].copy())
        self.Sw = np.stack(Sw)  # (n, 3, 9)
        # per-stage disturbance: p_{i+1} gets Σ_{k ≤ i} A^{i−k}[POS] ω_k
        self.Swk = np.zeros((n, 3, n * NX))
        for i in range(n):
            for k in range(i + 1):
                self.Swk[i, :, NX * k : NX * (k + 1)] = Apow[i - k][POS]
        Su = np.zeros((n, 3, n * NU))
        for i in range(n):
            for k in range(i + 1):
                Su[i, :, NU * k : NU * (k + 1)] = (Apow[i - k] @ B)[POS]
        self.Su = Su
        norms = np.linalg.norm(g, axis=1)
        rows_x = np.einsum("jp,ipv->ijv", g, Su).reshape(n * m, n * NU)
        a_x = np.hstack([rows_x, np.tile(norms, n)[:, None]])
        eye = np.eye(n * NU)
        ones = np.ones((n * NU, 1))
        a_u = np.vstack([np.hstack([eye, ones]), np.hstack([-eye, ones])])
        self.A_ub = np.vstack([a_x, a_u])
        self._a_u = a_u
        self._bu = np.concatenate([np.tile(u_hi, n), -np.tile(u_lo, n)])
        # inputs stay inside their bounds even when t < 0 (then only the field of view is violated)
        self._bounds = [(float(lo), float(hi)) for lo, hi in zip(np.tile(u_lo, n), np.tile(u_hi, n))]
        self._bounds.append((None, self.t_max))
        self._c = np.zeros(n * NU + 1)
        self._c[-1] = -1.0

    def reset(self) -> None:
        """Forget the stored warm start (the next solve starts cold)."""
        if self.method == "ipm":
            lp.clear_warm(self._fw)

    def solve(self, x0: F, w: F, U: F, bx: F | None = None, G: F | None = None) -> tuple[bool, bool]:
        """The most interior inputs, or, when there are none, the least violating.

        ``w``: the disturbance held over the horizon (9,) or per stage (N, 9). ``bx`` (N, m): the
        right-hand sides per stage (default: the nominal ``b``). ``G`` (N, m', 3): the rows per stage (a
        turning camera, extra rows after the field of view's, ``m' ≤ m + extra_rows``; then ``bx`` is
        (N, m') too; default: the fixed rows, whose constraint matrix is built once). Every row counts
        alike: the margin ``t`` is a distance to each row's plane (``‖g‖ t``).

        Writes the LP's inputs into ``U`` (N, 3) whenever the LP is solved, and returns
        ``(strictly_feasible, solved)``. The inputs always respect their bounds; when no strictly
        feasible trajectory exists, they minimise the largest violation of the field of view over
        the horizon (the recovery plan). ``solved`` is False only if the LP solver failed (then ``U`` is
        left as it was).
        """
        if self.method == "ipm":
            return self._solve_ipm(x0, w, U, bx, G)
        from scipy.optimize import linprog

        n, m = self.n, self._m if G is None else G.shape[1]
        p_free = self.Sx @ x0 + (self.Sw @ w if w.ndim == 1 else self.Swk @ w.reshape(-1))  # (n, 3)
        b = self._b[None, :] if bx is None else bx
        if G is None:
            a_ub = self.A_ub
            b_x = (b - p_free @ self._g.T).reshape(n * m)
        else:
            rows_x = np.einsum("ijp,ipv->ijv", G, self.Su).reshape(n * m, n * NU)
            norms = np.linalg.norm(G, axis=2).reshape(n * m, 1)
            a_ub = np.vstack([np.hstack([rows_x, norms]), self._a_u])
            b_x = (b - np.einsum("ijp,ip->ij", G, p_free)).reshape(n * m)
        b_ub = np.concatenate([b_x, self._bu])
        sol = linprog(self._c, A_ub=a_ub, b_ub=b_ub, bounds=self._bounds, method="highs")
        if sol.status != 0 or sol.x is None:
            self.last_t = float("nan")
            return False, False
        U[:] = sol.x[:-1].reshape(n, NU)
        self.last_t = float(sol.x[-1])
        self.last_iterations = 0
        return bool(sol.x[-1] > FEASIBLE_MARGIN), True

    def _solve_ipm(self, x0: F, w: F, U: F, bx: F | None, G: F | None) -> tuple[bool, bool]:
        """:meth:`solve` by :func:`fovmpc.solver.lp.ipm`; strictly feasible iff the plan's own worst
        margin (computed from its inputs, not the LP's ``t``) exceeds :data:`FEASIBLE_MARGIN`."""
        if w.ndim == 1:
            self._wn[:] = w  # held over the horizon: broadcast, no allocation
            w = self._wn
        oi, of = self._oi, self._of
        Ub = self._Ub  # the kernel's plan, copied to U only on success
        self._ipm(x0, w, Ub, self.A, self.lag, self._G if G is None else G, self._bx if bx is None else bx,
                  self._ubox, self.t_max, lp.MAX_ITER, int(self.warm), self._fw, oi, of)
        self.last_iterations = int(oi[0])
        self.last_start = int(oi[1])
        if oi[0] == lp.LP_FAILED:
            self.last_t = float("nan")
            return False, False
        U[:] = Ub
        self.last_t = float(of[0])
        return bool(of[1] > FEASIBLE_MARGIN), True
