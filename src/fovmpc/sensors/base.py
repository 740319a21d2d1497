"""Sensor readings: the start of the data flow (sensors → estimation → MPC → attitude → vehicle)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["ImuReading", "PositionFix"]

F = NDArray[np.float64]


@dataclass(frozen=True)
class PositionFix:
    """A position measurement (motion capture or vision).

    Attributes
    ----------
    time : float
        s.
    position : ndarray, shape (3,)
        m, camera frame.
    covariance : ndarray, shape (3, 3), optional
        m²; None means "use the filter's configured noise".
    """

    time: float
    position: F
    covariance: F | None = None


@dataclass(frozen=True)
class ImuReading:
    """An IMU sample with the attitude estimate of the vehicle's own inner loop.

    Attributes
    ----------
    time : float
        s.
    specific_force : ndarray, shape (3,)
        Accelerometer reading in the body frame, m/s² (≈ ``(0, 0, g)`` at hover).
    angular_rate : ndarray, shape (3,)
        Gyro reading in the body frame, rad/s.
    attitude : ndarray, shape (3,)
        Roll, pitch, yaw in rad (Z-Y-X), as the autopilot reports them.
    """

    time: float
    specific_force: F
    angular_rate: F
    attitude: F
