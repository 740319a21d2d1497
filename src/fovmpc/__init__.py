"""fovmpc: real-time barrier MPC that keeps a quadrotor inside a ground robot's camera field of view.

Data flows one way: sensors → estimation → MPC → attitude mapping → vehicle. The top level exports the
controller pipeline (:class:`Controller` and its readings and command), the barrier MPC, and the scenario
runs; ``load_scenario``, ``run_scenario`` and ``RunLog`` are imported on first use, so ``import fovmpc``
stays light.
"""

from .config import FieldOfView, MPCConfig
from .controller import Controller, ControllerConfig, ControllerOutput
from .lazy import lazy_exports
from .model import DiscreteModel, discrete_model
from .sensors.base import ImuReading, PositionFix
from .solver import BarrierMPC, ControlResult, FallbackReason, Guess, SolveResult, SolveStatus
from .vehicle.base import AttitudeCommand

__version__ = "0.1.0"

__getattr__, __dir__ = lazy_exports(
    __name__,
    {"load_scenario": ".runs.scenario", "run_scenario": ".runs.loop", "RunLog": ".runs.loop"},
)

__all__ = [
    "AttitudeCommand",
    "BarrierMPC",
    "ControlResult",
    "Controller",
    "ControllerConfig",
    "ControllerOutput",
    "DiscreteModel",
    "FallbackReason",
    "FieldOfView",
    "Guess",
    "ImuReading",
    "MPCConfig",
    "PositionFix",
    "RunLog",
    "SolveResult",
    "SolveStatus",
    "discrete_model",
    "load_scenario",
    "run_scenario",
]
