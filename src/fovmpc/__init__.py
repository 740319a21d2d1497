"""fovmpc: real-time barrier MPC that keeps a quadrotor inside a ground robot's camera field of view.

Data flows one way: sensors → estimation → MPC → attitude mapping → vehicle.
"""

from .config import FieldOfView, MPCConfig
from .model import DiscreteModel, discrete_model
from .solver import BarrierMPC, ControlResult, FallbackReason, Guess, SolveResult, SolveStatus

__version__ = "0.1.0"

__all__ = [
    "BarrierMPC",
    "ControlResult",
    "DiscreteModel",
    "FallbackReason",
    "FieldOfView",
    "Guess",
    "MPCConfig",
    "SolveResult",
    "SolveStatus",
    "discrete_model",
]
