"""Sensor readings and the models that produce them from a plant's true state.

The readings (:class:`PositionFix`, :class:`ImuReading`) are what the controller consumes; the models
(:class:`PositionSensor`, :class:`ImuSensor`) are what a simulation uses to make them.
"""

from .base import FRAMES, ImuReading, PositionFix, RobotReading
from .camera import CameraSensor, camera_frame
from .models import ImuSensor, PositionSensor, noise_std_from_density

__all__ = [
    "FRAMES",
    "CameraSensor",
    "ImuReading",
    "ImuSensor",
    "PositionFix",
    "PositionSensor",
    "RobotReading",
    "camera_frame",
    "noise_std_from_density",
]
