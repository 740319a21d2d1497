"""Algorithm 1 (infeasible start Newton) on the barrier MPC problem, and the closed-loop controller."""

from .mpc import BarrierMPC, ControlResult, Guess, SolveResult
from .status import FallbackReason, SolveStatus

__all__ = ["BarrierMPC", "ControlResult", "FallbackReason", "Guess", "SolveResult", "SolveStatus"]
