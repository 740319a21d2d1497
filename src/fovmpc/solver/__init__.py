"""Algorithm 1 (infeasible start Newton) on the barrier MPC problem, and the closed-loop controller."""

from .layout import WorkspaceLayout
from .mpc import ArgumentTypeError, BarrierMPC
from .results import ControlResult, Guess, SolveResult
from .status import FallbackReason, SolveStatus

__all__ = ["ArgumentTypeError", "BarrierMPC", "ControlResult", "FallbackReason", "Guess", "SolveResult", "SolveStatus",
           "WorkspaceLayout"]
