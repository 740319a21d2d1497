"""Exit statuses of the solver and reasons for the controller's fallback."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["SolveStatus", "FallbackReason"]


class SolveStatus(IntEnum):
    """How one call of Algorithm 1 ended."""

    SOLVED = 0
    """``‖ρ‖₂ ≤ tol`` at a point strictly inside the barrier's domain."""
    MAX_ITER = 1
    """``max_iter`` Newton steps taken without reaching ``tol`` (the normal exit when ``tol = 0``)."""
    NON_FINITE = 2
    """The residual is NaN or infinite: the iterate left the barrier's domain (paper line search) or the
    data made the Newton system singular."""
    INFEASIBLE = 3
    """No strictly feasible trajectory exists from this state (phase I proved it)."""
    STALLED = 4
    """The feasible line search could not make progress within ``max_backtrack`` halvings."""

    @property
    def message(self) -> str:
        """One-line human-readable meaning."""
        return _MESSAGES[self]


_MESSAGES = {
    SolveStatus.SOLVED: "solved to tolerance",
    SolveStatus.MAX_ITER: "iteration limit reached",
    SolveStatus.NON_FINITE: "non-finite residual (left the barrier's domain)",
    SolveStatus.INFEASIBLE: "no strictly feasible trajectory exists",
    SolveStatus.STALLED: "line search stalled",
}


class FallbackReason(IntEnum):
    """Why :meth:`BarrierMPC.control` did not apply the fresh plan's first input."""

    NONE = 0
    """The fresh plan was accepted."""
    SOLVER_FAILED = 1
    """The solve did not converge or its plan is not finite and strictly feasible; the last good plan
    (restart mechanism) supplied the input."""
    NO_PLAN = 2
    """The solve failed and no earlier good plan exists; the hover input (zero, or the middle of the
    input box) was applied."""
    NON_FINITE_INPUT = 3
    """Restart is off and the failed plan's first input is not finite; the hover input was applied."""
    RECOVERY = 4
    """No strictly feasible trajectory exists (phase I proved it, e.g. outside the field of view): the
    first input of the least violating trajectory was applied (``MPCConfig.recovery = "phase1"``)."""
