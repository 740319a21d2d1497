"""The vehicle side: the inner loop's command (Eq. 1), the plants, and what acts on a plant.

``acceleration_to_attitude`` and ``attitude_to_acceleration`` map the MPC's net inertial acceleration to
roll / pitch / yaw-rate / thrust set-points and back; :class:`LinearPlant` and :class:`RotorPyPlant` take
those set-points. The wind, gust and push models (:mod:`fovmpc.vehicle.disturbances`) and RotorPy (an
optional extra) are imported on first use.
"""

from ..lazy import lazy_exports
from .attitude import (
    AttitudeLimits,
    acceleration_to_attitude,
    attitude_to_acceleration,
    euler_zyx,
    rotation_zyx,
    wrap_angle,
)
from .base import GRAVITY, AttitudeCommand, Plant, VehicleState
from .linear_plant import LinearPlant

_DISTURBANCES = (
    "AccelerationModel",
    "AccelerationSum",
    "ConstantAcceleration",
    "ConstantWind",
    "DrydenGust",
    "ForcePulse",
    "NoAcceleration",
    "NoWind",
    "Push",
    "PushSchedule",
    "UniformAcceleration",
    "WindModel",
    "dryden_low_altitude",
)

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "RotorPyPlant": ".rotorpy_plant",
        "hummingbird_params": ".rotorpy_plant",
        **{name: ".disturbances" for name in _DISTURBANCES},
    },
)

__all__ = [
    "GRAVITY",
    "AttitudeCommand",
    "AttitudeLimits",
    "LinearPlant",
    "Plant",
    "RotorPyPlant",
    "VehicleState",
    "acceleration_to_attitude",
    "attitude_to_acceleration",
    "euler_zyx",
    "hummingbird_params",
    "rotation_zyx",
    "wrap_angle",
    *_DISTURBANCES,
]
