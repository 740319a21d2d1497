"""Predicting the moving field of view over the MPC horizon (docs/design.md §6).

The MPC needs, for each stage ``i = 0 … N−1`` (``t_i = t + (i + 1)·dT``):

- the camera heading ``θ_i`` (rad): the field-of-view rows of stage ``i`` are ``G_i = F_c R_z(θ_i)ᵀ``;
- the reference acceleration ``a_ref,i`` (m/s², W): it enters the error dynamics as a known disturbance,
  ``ω_i = −B_d a_ref,i`` (with ``c_ref`` on the camera axis, ``p̈_ref = p̈_c``).

Three predictors, selectable in the controller's configuration:

``static``
    ``θ_i = θ(t)``, ``a_ref,i = 0`` — the paper's controller, unaware of the motion (the ablation).
``odometry``
    Constant turn rate and tangential acceleration from the robot's odometry (CTRV): ``θ_i = θ + ω t_i``,
    ``v(t) = max(v + a t, 0)``; ``a_ref,i`` is the camera's mean acceleration over stage ``i``.
``plan``
    The robot's own planned poses and accelerations at ``dT`` spacing, as a robot with a planner publishes
    them (:meth:`fovmpc.vehicle.ground_robot.GroundRobot.plan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PREDICTORS", "RobotOdometry", "RobotPrediction", "plan_with_lever", "predict_odometry", "predict_plan",
           "predict_static"]

F = NDArray[np.float64]

#: The predictor names.
PREDICTORS = ("static", "odometry", "plan")
Predictor = Literal["static", "odometry", "plan"]


@dataclass(frozen=True)
class RobotOdometry:
    """What the robot reports about itself (world frame).

    Attributes
    ----------
    time : float
        s.
    heading : float
        rad.
    speed : float
        m/s, forward.
    turn_rate : float
        rad/s.
    accel : float
        m/s², tangential.
    """

    time: float
    heading: float
    speed: float
    turn_rate: float
    accel: float = 0.0

    def __post_init__(self) -> None:
        for name in ("time", "heading", "speed", "turn_rate", "accel"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"RobotOdometry.{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def _trusted(cls, time: float, heading: float, speed: float, turn_rate: float, accel: float) -> RobotOdometry:
        """An odometry of finite floats the caller has already checked, without the checks of construction."""
        o = object.__new__(cls)
        s = object.__setattr__
        s(o, "time", time)
        s(o, "heading", heading)
        s(o, "speed", speed)
        s(o, "turn_rate", turn_rate)
        s(o, "accel", accel)
        return o


@dataclass(frozen=True)
class RobotPrediction:
    """The moving field of view over a horizon.

    Attributes
    ----------
    headings : ndarray, shape (N,)
        rad, ``θ_i``.
    accelerations : ndarray, shape (N, 3)
        m/s², ``a_ref,i`` in W.
    """

    headings: F
    accelerations: F

    def __post_init__(self) -> None:
        h = np.asarray(self.headings, dtype=float)
        a = np.asarray(self.accelerations, dtype=float)
        if h.ndim != 1 or a.shape != (h.shape[0], 3):
            raise ValueError(
                f"RobotPrediction: headings must be (N,) and accelerations (N, 3), got {h.shape} and {a.shape}"
            )
        if not (np.isfinite(h).all() and np.isfinite(a).all()):
            raise ValueError("RobotPrediction: headings and accelerations must be finite")
        object.__setattr__(self, "headings", h)
        object.__setattr__(self, "accelerations", a)

    @classmethod
    def _trusted(cls, headings: F, accelerations: F) -> RobotPrediction:
        """A prediction of finite float arrays of the right shapes that the caller made itself (no checks)."""
        out = object.__new__(cls)
        object.__setattr__(out, "headings", headings)
        object.__setattr__(out, "accelerations", accelerations)
        return out

    @property
    def horizon(self) -> int:
        """N."""
        return int(self.headings.shape[0])


def predict_static(odometry: RobotOdometry, horizon: int) -> RobotPrediction:
    """``θ_i = θ(t)``, ``a_ref,i = 0``."""
    return RobotPrediction._trusted(np.full(horizon, odometry.heading), np.zeros((horizon, 3)))  # a checked odometry


def predict_odometry(odometry: RobotOdometry, horizon: int, dt: float, camera_offset: ArrayLike = (0.0, 0.0, 0.0)
                     ) -> RobotPrediction:
    """Constant turn rate and tangential acceleration from ``odometry`` (CTRV; the speed stops at 0 when
    braking). ``a_ref,i`` is the camera's mean acceleration over stage ``i``, from its velocity at the stage
    ends (the same convention as :meth:`fovmpc.vehicle.ground_robot.GroundRobot.plan`, so both agree exactly
    while the robot holds its speed and turn rate).

    Parameters
    ----------
    odometry : RobotOdometry
    horizon : int
        N.
    dt : float
        s, the MPC's stage.
    camera_offset : array_like, shape (3,)
        m, the camera's origin in the robot frame.
    """
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"predict_odometry: dt must be positive, got {dt!r}")
    d = np.asarray(camera_offset, dtype=float)
    t = np.arange(horizon + 1) * dt
    th = odometry.heading + odometry.turn_rate * t
    v = np.maximum(odometry.speed + odometry.accel * t, 0.0)
    c, s = np.cos(th), np.sin(th)
    w = odometry.turn_rate
    # ṗ_c = v (cos θ, sin θ) + ω ẑ × R_z(θ) d
    dx = c * d[0] - s * d[1]
    dy = s * d[0] + c * d[1]
    vx = v * c - w * dy
    vy = v * s + w * dx
    # the mean over each stage: differences of the stage-end velocities over dt (the vertical one is 0)
    acc = np.empty((horizon, 3))
    acc[:, 0] = vx[1:] - vx[:-1]
    acc[:, 1] = vy[1:] - vy[:-1]
    acc[:, 2] = 0.0
    acc /= dt
    return RobotPrediction._trusted(th[1:].copy(), acc)  # from a checked odometry and a checked dt


def predict_plan(headings: ArrayLike, accelerations: ArrayLike, horizon: int) -> RobotPrediction:
    """The robot's published plan, checked: ``headings`` (≥ N,) rad and ``accelerations`` (≥ N, 3) m/s² at the
    MPC's stage spacing; the first ``horizon`` stages are used.

    Raises
    ------
    ValueError
        When the plan is shorter than the horizon, has the wrong shape or is not finite.
    """
    h = np.asarray(headings, dtype=float)
    a = np.asarray(accelerations, dtype=float)
    if h.ndim != 1 or h.shape[0] < horizon:
        raise ValueError(f"robot plan: headings must have shape (N ≥ {horizon},), got {h.shape}")
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < horizon:
        raise ValueError(f"robot plan: accelerations must have shape (N ≥ {horizon}, 3), got {a.shape}")
    return RobotPrediction(h[:horizon].copy(), a[:horizon].copy())


def plan_with_lever(plan: RobotPrediction, odometry: RobotOdometry, dt: float, lever: ArrayLike) -> RobotPrediction:
    """A robot's plan (camera accelerations) turned into the reference's: ``p_ref = p_c + R_z(θ) c_ref``, so
    ``p̈_ref = p̈_c + θ̈ ẑ × R_z(θ) c_ref − θ̇² R_z(θ) c_ref_xy`` (tangential and centripetal terms,
    docs/design.md §6).

    The planned headings ``θ_i`` fix the turn rate over each stage, ``ω_{i+1} = (θ_i − θ_{i−1}) / dt``
    (``θ_{−1}``, ``ω_0``: the odometry's now), the lever's velocity at stage end ``i`` is
    ``ω_{i+1} ẑ × R_z(θ_i) c_ref``, and its mean acceleration over stage ``i`` the difference of the
    stage-end velocities over ``dt``: the convention of the camera's own (exact for a constant turn rate).

    Parameters
    ----------
    plan : RobotPrediction
        Headings (N,) rad and camera accelerations (N, 3) m/s² at ``dt`` spacing.
    odometry : RobotOdometry
        The robot now (heading, rad; turn rate, rad/s).
    dt : float
        s.
    lever : array_like, shape (3,)
        m, the reference in the camera frame (its vertical part does not turn).

    Returns
    -------
    RobotPrediction
        ``plan`` itself when the lever is on the camera axis.
    """
    c = np.asarray(lever, dtype=float)
    if c[0] == 0.0 and c[1] == 0.0:
        return plan
    th = np.concatenate(([odometry.heading], plan.headings))
    w = np.empty_like(th)
    w[0] = odometry.turn_rate
    w[1:] = np.diff(np.unwrap(th)) / dt
    cs, sn = np.cos(th), np.sin(th)
    qx = cs * c[0] - sn * c[1]  # R_z(θ) c_ref, ground components
    qy = sn * c[0] + cs * c[1]
    vx, vy = -w * qy, w * qx
    acc = plan.accelerations.copy()
    acc[:, 0] += (vx[1:] - vx[:-1]) / dt
    acc[:, 1] += (vy[1:] - vy[:-1]) / dt
    return RobotPrediction._trusted(plan.headings, acc)
