"""The vehicle side: the inner loop's command (Eq. 1) and the plants that take it.

``acceleration_to_attitude`` and ``attitude_to_acceleration`` map the MPC's net inertial acceleration to
roll / pitch / yaw-rate / thrust set-points and back; :class:`LinearPlant` and :class:`RotorPyPlant` take
those set-points (RotorPy is an optional extra: its plant is imported on first use); :class:`GroundRobot`
carries the camera. What acts on a plant
(wind, gusts, acceleration disturbances, pushes) is in :mod:`fovmpc.vehicle.disturbances`.
"""

from ..lazy import lazy_exports
from .attitude import AttitudeLimits, acceleration_to_attitude, attitude_to_acceleration, euler_zyx, rotation_zyx
from .attitude import wrap_angle
from .base import GRAVITY, AttitudeCommand, Plant, VehicleState
from .ground_robot import GroundRobot, RobotLimits, RobotPath, RobotState
from .linear_plant import LinearPlant

__getattr__, __dir__ = lazy_exports(
    __name__, {"RotorPyPlant": ".rotorpy_plant", "hummingbird_params": ".rotorpy_plant"}
)

__all__ = [
    "GRAVITY",
    "AttitudeCommand",
    "AttitudeLimits",
    "GroundRobot",
    "LinearPlant",
    "Plant",
    "RobotLimits",
    "RobotPath",
    "RobotState",
    "RotorPyPlant",
    "VehicleState",
    "acceleration_to_attitude",
    "attitude_to_acceleration",
    "euler_zyx",
    "hummingbird_params",
    "rotation_zyx",
    "wrap_angle",
]
