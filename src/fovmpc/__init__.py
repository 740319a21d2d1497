"""fovmpc: real-time barrier MPC that keeps a quadrotor inside a ground robot's camera field of view.

Data flows one way: sensors → estimation → MPC → attitude mapping → vehicle. The top level exports the
controller pipeline (:class:`Controller` and its readings and command), the barrier MPC, and the scenario
runs; ``Scenario``, ``load_scenario``, ``scenario_from_mapping``, ``run_scenario``, ``RunLog`` and
``build_world`` are imported on first use, so ``import fovmpc`` stays light.
"""

from .config import FieldOfView, MPCConfig
from .controller import Controller, ControllerConfig, ControllerOutput
from .estimation.kalman import KalmanConfig
from .lazy import lazy_exports
from .model import DiscreteModel, discrete_model
from .sensors.base import ImuReading, PositionFix, RobotReading
from .solver import BarrierMPC, ControlResult, FallbackReason, Guess, SolveResult, SolveStatus
from .vehicle.base import AttitudeCommand

__version__ = "0.1.0"

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "Scenario": ".runs.scenario",
        "load_scenario": ".runs.scenario",
        "scenario_from_mapping": ".runs.scenario",
        "run_scenario": ".runs.loop",
        "RunLog": ".runs.loop",
        "build_world": ".world.build",
    },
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
    "KalmanConfig",
    "MPCConfig",
    "PositionFix",
    "RobotReading",
    "RunLog",
    "Scenario",
    "SolveResult",
    "SolveStatus",
    "build_world",
    "discrete_model",
    "load_scenario",
    "run_scenario",
    "scenario_from_mapping",
]
