"""Sensor readings: the start of the data flow (sensors → estimation → MPC → attitude → vehicle)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["FRAMES", "ImuReading", "PositionFix", "RobotReading"]

#: Frames a position fix can be given in: the world (motion capture) or the ground robot's camera.
FRAMES = ("world", "camera")

F = NDArray[np.float64]


@dataclass(frozen=True)
class PositionFix:
    """A position measurement (motion capture or vision).

    Attributes
    ----------
    time : float
        s.
    position : ndarray, shape (3,)
        m, in ``frame``.
    covariance : ndarray, shape (3, 3), optional
        m² in ``frame``; None means "use the filter's configured noise".
    frame : {"world", "camera"}
        ``"world"``: the position in the world frame (motion capture; with a robot that stands still at the
        origin this is also the camera frame, the paper's setting). ``"camera"``: ``c = R_z(θ)ᵀ (p − p_c)``
        measured by the moving robot's camera (docs/design.md §6); the controller maps it into the world with the
        robot's pose at ``time``.
    """

    time: float
    position: F
    covariance: F | None = None
    frame: str = "world"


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


@dataclass(frozen=True)
class RobotReading:
    """What the ground robot reports about itself at one instant (its odometry), and optionally its plan.

    A raw reading, as it arrives: the controller checks it (non-finite values, heading jumps, time stamps
    going back, a plan of the wrong shape are counted rejections, see
    :class:`fovmpc.estimation.moving_reference.MovingReference`).

    Attributes
    ----------
    time : float
        s.
    position : ndarray, shape (3,)
        m, the robot's ground point ``(x, y, 0)`` in the world.
    heading : float
        rad, ``θ``.
    speed : float
        m/s, forward.
    turn_rate : float
        rad/s.
    accel : float
        m/s², tangential.
    camera_offset : ndarray, shape (3,)
        m, the camera's origin in the robot frame (forward, left, up): the static mounting the robot
        publishes with its pose.
    plan_headings : ndarray, shape (M,), optional
        rad, the planned headings at ``time + (i + 1)·dT`` (a robot with a planner; the MPC's ``dT``).
    plan_accelerations : ndarray, shape (M, 3), optional
        m/s², the camera's planned mean acceleration over each of those stages, world frame.
    """

    time: float
    position: F
    heading: float
    speed: float
    turn_rate: float
    accel: float = 0.0
    camera_offset: F = field(default_factory=lambda: np.zeros(3))
    plan_headings: F | None = None
    plan_accelerations: F | None = None
