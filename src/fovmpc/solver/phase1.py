"""Phase I of the barrier solve: the most interior trajectory by a linear program (HiGHS), or, when
no strictly feasible trajectory exists, the least violating one (the recovery plan)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model import NU, NX, POS, DiscreteModel

__all__ = ["PhaseOne", "warm_up_linprog"]

F = NDArray[np.float64]

_LINPROG_READY = False


def warm_up_linprog() -> None:
    """The first HiGHS call in a process costs 0.15–0.5 s of one-time set-up; pay it at construction,
    not in the first control step that needs phase I."""
    global _LINPROG_READY
    if _LINPROG_READY:
        return
    from scipy.optimize import linprog

    linprog(np.array([1.0]), A_ub=np.array([[-1.0]]), b_ub=np.array([0.0]), bounds=[(None, 1.0)], method="highs")
    _LINPROG_READY = True


class PhaseOne:
    """Phase I: the most interior trajectory, by a linear program over the inputs.

    maximise t  s.t.  a_jᵀ p_{i+1}(U) + ‖a_j‖ t ≤ c_j,  u_lo + t ≤ u_i ≤ u_hi − t,  u_lo ≤ u_i ≤ u_hi,
    t ≤ t_max, with the states eliminated through the dynamics. A strictly feasible trajectory exists
    iff t* > 0; when t* ≤ 0 the solution is the trajectory whose worst violation is smallest.
    The rows ``a_j`` may differ per stage (a turning camera) and the disturbance may be per stage.
    """

    def __init__(self, model: DiscreteModel, n: int, g: F, b: F, u_lo: F, u_hi: F) -> None:
        A, B = model.A, model.B
        self.n = n
        width = u_hi - u_lo
        self.u_lo_inner = u_lo + 1e-6 * width
        self.u_hi_inner = u_hi - 1e-6 * width
        self.u_lo, self.u_hi = u_lo, u_hi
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
        m = g.shape[0]
        norms = np.linalg.norm(g, axis=1)
        rows_x = np.einsum("jp,ipv->ijv", g, Su).reshape(n * m, n * NU)
        a_x = np.hstack([rows_x, np.tile(norms, n)[:, None]])
        eye = np.eye(n * NU)
        ones = np.ones((n * NU, 1))
        a_u = np.vstack([np.hstack([eye, ones]), np.hstack([-eye, ones])])
        self.A_ub = np.vstack([a_x, a_u])
        self._a_u = a_u
        self._g, self._b, self._m = g, b, m
        self._bu = np.concatenate([np.tile(u_hi, n), -np.tile(u_lo, n)])
        self._t_max = 0.25 * float(width.min())
        # inputs stay inside their bounds even when t < 0 (then only the field of view is violated)
        self._bounds = [(float(lo), float(hi)) for lo, hi in zip(np.tile(u_lo, n), np.tile(u_hi, n))]
        self._bounds.append((None, self._t_max))
        self._c = np.zeros(n * NU + 1)
        self._c[-1] = -1.0
        warm_up_linprog()

    def solve(self, x0: F, w: F, U: F, bx: F | None = None, G: F | None = None) -> tuple[bool, bool]:
        """The most interior inputs, or, when there are none, the least violating.

        ``w``: the disturbance held over the horizon (9,) or per stage (N, 9). ``bx`` (N, m): the
        right-hand sides per stage (default: the nominal ``b``). ``G`` (N, m, 3): the field-of-view rows
        per stage (a turning camera; default: the fixed rows, whose constraint matrix is built once).

        Writes the LP's inputs into ``U`` (N, 3) whenever the LP is solved, and returns
        ``(strictly_feasible, solved)``. The inputs always respect their bounds; when no strictly
        feasible trajectory exists, they minimise the largest violation of the field of view over
        the horizon (the recovery plan).
        """
        from scipy.optimize import linprog

        n, m = self.n, self._m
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
            return False, False
        U[:] = sol.x[:-1].reshape(n, NU)
        return bool(sol.x[-1] > 1e-9), True
