"""The solver's result types: the outcome of one solve (:class:`SolveResult`), of one closed-loop step
(:class:`ControlResult`) and a starting point (:class:`Guess`); the statuses are in
:mod:`fovmpc.solver.status`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model import NU, NX
from . import layout as L
from .status import FallbackReason, SolveStatus

__all__ = ["ControlResult", "Guess", "SolveResult", "control_result", "solve_result"]

F = NDArray[np.float64]

@dataclass(frozen=True)
class Guess:
    """A starting point for Algorithm 1: inputs (N, 3) and states (N, 9). The multipliers always start
    at zero (Algorithm 1, line 5)."""

    inputs: F
    states: F


_set = object.__setattr__
_new = object.__new__


class _Immutable:
    """Read-only attributes (the results are safe to hold: they own their arrays)."""

    __slots__ = ()

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable (cannot set {name!r})")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable (cannot delete {name!r})")


def snapshot_views(snap: F, n: int) -> tuple[F, F, F]:
    """``(U, X, V)`` views of a snapshot (:data:`fovmpc.solver.layout.SNAPSHOT`: ``[u (3) | ‖ρ‖ (1) | U (N, 3) |
    X (N, 9) | V (N, 9)]``) of horizon ``n``."""
    a, b, c = (L.SNAPSHOT_OFF[j][0] * n + L.SNAPSHOT_OFF[j][2] for j in (L.S_UU, L.S_XX, L.S_VV))
    return snap[a:b].reshape(n, NU), snap[b:c].reshape(n, NX), snap[c:].reshape(n, NX)


class SolveResult(_Immutable):
    """Outcome of one call of Algorithm 1 (immutable; it owns its arrays).

    Attributes
    ----------
    inputs : ndarray, shape (N, 3)
        ``u_0 … u_{N−1}`` in m/s².
    states : ndarray, shape (N, 9)
        ``x_1 … x_N`` (error state).
    duals : ndarray, shape (N, 9)
        Multipliers ``η`` of the dynamics rows.
    status : SolveStatus
    iterations : int
        Newton steps taken.
    residual : float
        ``‖ρ‖₂`` at the returned point (NaN outside the barrier's domain).
    backtracks : int
        Total line-search halvings.
    solve_time_s : float
        Wall time of the call in s.
    phase1 : bool
        Whether a phase-I problem supplied the starting point.

    Notes
    -----
    Cheap to build on the hot path: the solver copies its buffers once into one private array (a
    snapshot) and the three arrays above are views of it, made on first access; the scalars are one
    tuple that also holds the snapshot (one attribute store per result).
    """

    __slots__ = ("_meta", "_views")  # _meta = (status, iterations, backtracks, solve_time_s, phase1, N, snapshot)

    def __init__(
        self, inputs: ArrayLike, states: ArrayLike, duals: ArrayLike, status: SolveStatus, iterations: int,
        residual: float, backtracks: int, solve_time_s: float, phase1: bool = False,
    ) -> None:
        U = np.asarray(inputs, dtype=np.float64)
        n = U.shape[0]
        snap = np.concatenate([np.zeros(3), [float(residual)], U.ravel(), np.asarray(states, dtype=np.float64).ravel(),
                               np.asarray(duals, dtype=np.float64).ravel()])
        _fill_solve(self, snap, n, SolveStatus(status), int(iterations), int(backtracks), float(solve_time_s),
                    bool(phase1))

    @property
    def status(self) -> SolveStatus:
        """How the solve ended."""
        return self._meta[0]

    @property
    def iterations(self) -> int:
        """Newton steps taken."""
        return self._meta[1]

    @property
    def backtracks(self) -> int:
        """Total line-search halvings."""
        return self._meta[2]

    @property
    def solve_time_s(self) -> float:
        """Wall time of the call in s."""
        return self._meta[3]

    @property
    def phase1(self) -> bool:
        """Whether a phase-I problem supplied the starting point."""
        return self._meta[4]

    @property
    def inputs(self) -> F:
        """``u_0 … u_{N−1}``, shape (N, 3), m/s²."""
        return self._arrays()[0]

    @property
    def states(self) -> F:
        """``x_1 … x_N``, shape (N, 9)."""
        return self._arrays()[1]

    @property
    def duals(self) -> F:
        """Multipliers ``η`` of the dynamics rows, shape (N, 9)."""
        return self._arrays()[2]

    @property
    def residual(self) -> float:
        """``‖ρ‖₂`` at the returned point (NaN outside the barrier's domain)."""
        return float(self._meta[6][3])

    @property
    def _snap(self) -> F:
        """The private snapshot ``[u (3) | ‖ρ‖ (1) | U (3N) | X (9N) | V (9N)]`` the arrays are views of."""
        return self._meta[6]

    @property
    def success(self) -> bool:
        """``status == SOLVED``."""
        return self.status == SolveStatus.SOLVED

    def _arrays(self) -> tuple[F, F, F]:
        try:
            return self._views
        except AttributeError:  # first access: the slot is not set yet
            v = snapshot_views(self._meta[6], self._meta[5])
            _set(self, "_views", v)
            return v

    def __repr__(self) -> str:
        return (f"SolveResult(status={self.status.name}, iterations={self.iterations}, residual={self.residual:.3g}, "
                f"backtracks={self.backtracks}, solve_time_s={self.solve_time_s:.3g}, phase1={self.phase1}, "
                f"N={self._meta[5]})")


def _fill_solve(
    r: SolveResult, snap: F, n: int, status: SolveStatus, iterations: int, backtracks: int, t: float, phase1: bool
) -> SolveResult:
    _set(r, "_meta", (status, iterations, backtracks, t, phase1, n, snap))
    return r


def solve_result(snap: F, n: int, status: SolveStatus, iterations: int, backtracks: int, solve_time_s: float,
                 phase1: bool) -> SolveResult:
    """A :class:`SolveResult` that takes ownership of ``snap`` (a snapshot of horizon ``n``, see
    :func:`snapshot_views`) without checks or copies: the solver's constructor on its hot path (the
    public constructor validates and copies).

    Parameters
    ----------
    snap : ndarray, shape (4 + 21N,)
        The result's own copy of the snapshot; not to be written afterwards.
    n : int
        Horizon N.
    status, iterations, backtracks, solve_time_s, phase1
        As the attributes of :class:`SolveResult`.
    """
    r = _new(SolveResult)
    _set(r, "_meta", (status, iterations, backtracks, solve_time_s, phase1, n, snap))
    return r


def control_result(reason: FallbackReason, plan_age: int, clipped: bool, solve: SolveResult) -> ControlResult:
    """A :class:`ControlResult` whose ``u`` is the first three entries of ``solve``'s snapshot, without
    checks: the solver's constructor on its hot path (``reason`` and ``plan_age`` consistent, as
    :class:`ControlResult` requires)."""
    r = _new(ControlResult)  # its u is a view of the snapshot, made on first access
    _set(r, "_meta", (reason, plan_age, clipped, solve))
    return r


class ControlResult(_Immutable):
    """Outcome of one closed-loop step :meth:`BarrierMPC.control` (immutable; it owns its arrays).

    Attributes
    ----------
    u : ndarray, shape (3,)
        Input to apply now, m/s² (always finite, always inside ``[u_min, u_max]``).
    solve : SolveResult
        This step's solve.
    fallback : bool
        Whether ``u`` is not the fresh plan's first input.
    reason : FallbackReason
    plan_age : int
        Steps since the plan that supplied ``u`` was computed (0 for a fresh plan).
    clipped : bool
        Whether the input the solver produced was outside the input box and ``u`` is it clipped into the
        box (only the paper's line search without restart can produce one: its iterate may leave the
        barrier's domain).
    """

    __slots__ = ("_u", "_meta")  # _meta = (reason, plan_age, clipped, solve): one store builds it

    def __init__(self, u: ArrayLike, solve: SolveResult, fallback: bool, reason: FallbackReason, plan_age: int,
                 clipped: bool = False) -> None:
        reason = FallbackReason(reason)
        if bool(fallback) != (reason is not FallbackReason.NONE):
            raise ValueError(f"fallback must be {reason is not FallbackReason.NONE} for reason {reason.name}, "
                             f"got {fallback!r}")
        _set(self, "_u", np.array(u, dtype=np.float64).reshape(NU))
        _set(self, "_meta", (reason, int(plan_age), bool(clipped), solve))

    @property
    def solve(self) -> SolveResult:
        """This step's solve."""
        return self._meta[3]

    @property
    def u(self) -> F:
        """Input to apply now, shape (3,), m/s² (always finite, always inside ``[u_min, u_max]``)."""
        try:
            return self._u
        except AttributeError:  # first access: a view of the solve's snapshot
            u = self._meta[3]._meta[6][:3]
            _set(self, "_u", u)
            return u

    @property
    def reason(self) -> FallbackReason:
        """Why ``u`` is not the fresh plan's first input (``NONE`` when it is)."""
        return self._meta[0]

    @property
    def plan_age(self) -> int:
        """Steps since the plan that supplied ``u`` was computed (0 for a fresh plan)."""
        return self._meta[1]

    @property
    def clipped(self) -> bool:
        """Whether the solver's input was outside the input box and ``u`` is it clipped into the box."""
        return self._meta[2]

    @property
    def fallback(self) -> bool:
        """Whether ``u`` is not the fresh plan's first input."""
        return self._meta[0] is not FallbackReason.NONE

    def __repr__(self) -> str:
        return (f"ControlResult(u={self.u.tolist()!r}, reason={self.reason.name}, plan_age={self.plan_age}, "
                f"clipped={self.clipped}, solve={self.solve!r})")
