"""The moving reference of a driving ground robot (docs/design.md §6): what the controller needs from the robot's
readings to build the MPC's state and its per-stage data.

The reference is a point fixed in the camera frame, ``c_ref`` (the MPC's ``reference``), so in the world it
moves with the robot's pose ``(x, y, θ)`` and the camera's mounting ``d`` (robot frame)::

    p_ref = (x, y, 0) + R_z(θ) (d + c_ref)
    ṗ_ref = v (cos θ, sin θ, 0) + ω ẑ × R_z(θ) (d + c_ref)

The error state the MPC flies is ``e = p − p_ref``, ``ė = v_quad − ṗ_ref`` (the relative velocity); the
robot's motion over the horizon enters as the per-stage disturbance ``ω_i = −B_d a_ref,i`` and the per-stage
heading ``θ_i`` of the field-of-view rows, from the configured predictor
(:mod:`fovmpc.estimation.robot_prediction`).

:class:`MovingReference` keeps the last accepted reading and a short pose history; each reading is checked
first, and a bad one is a counted rejection, never a NaN downstream:

- ``nonfinite``: a NaN or infinite pose, speed, turn rate, acceleration or camera offset;
- ``time``: a time stamp earlier than the last accepted one, or later than the controller's clock;
- ``jump``: a heading (or position) that differs from the last accepted reading's constant-turn-rate
  prediction by more than ``max_heading_jump`` (``max_position_jump``) — unless the last accepted reading is
  older than ``timeout_s`` (re-acquisition: the reading is then taken as it is);
- ``plan``: the reading is kept, its plan is not (shorter than the horizon, wrong shape, non-finite); that
  step predicts with ``odometry`` instead.

When the readings stop (a robot on a bus, :mod:`fovmpc.realtime`), :meth:`MovingReference.regime` says which of
three regimes a step is in (:class:`RobotRegime`): ``LIVE`` while the last accepted reading is at most
``live_s`` old (the configured predictor); ``ODOMETRY`` after that, up to ``timeout_s``: the reference and the
prediction are extrapolated from the last reading with its odometry (a ``plan`` predictor's plan is not used
any more: it was made for the reading's time); ``STALE`` after ``timeout_s``: the controller brakes.

Camera-frame fixes (``PositionFix.frame == "camera"``) are mapped into the world with the pose at their
capture time (:meth:`MovingReference.to_world`), so the Kalman filter runs in the world frame with either kind
of fix.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import nonneg, positive, vector
from ..sensors.base import PositionFix, RobotReading
from ..vehicle.ground_robot import arc_displacement, rotation_z
from .robot_prediction import (PREDICTORS, RobotOdometry, RobotPrediction, plan_with_lever, predict_odometry,
                               predict_plan, predict_static)

__all__ = ["MovingReference", "PredictionConfig", "REJECTIONS", "RobotRegime"]

F = NDArray[np.float64]

#: Reasons a robot reading (or its plan) is refused, in the order of :attr:`MovingReference.rejected_by`.
REJECTIONS = ("nonfinite", "time", "jump", "plan")


class RobotRegime(IntEnum):
    """Where the controller's knowledge of the robot comes from at a step (see the module docstring)."""

    NONE = 0
    """No reading accepted yet: the fixed reference (a robot standing at the origin)."""
    LIVE = 1
    """Readings arrive (the last is at most ``live_s`` old): the configured predictor."""
    ODOMETRY = 2
    """Readings stopped: odometry from the last one (``plan`` falls back to ``odometry``), up to ``timeout_s``."""
    STALE = 3
    """No reading for longer than ``timeout_s``: the controller brakes."""


@dataclass(frozen=True)
class PredictionConfig:
    """How the controller predicts the ground robot over the horizon (the ``[controller.prediction]`` table).

    Parameters
    ----------
    predictor : {"static", "odometry", "plan"}
        ``static``: the paper's controller, unaware of the motion (``θ_i = θ(t)``, ``a_ref,i = 0``; the state is
        still relative to the moving reference). ``odometry``: constant speed change and turn rate (CTRV).
        ``plan``: the robot's own plan (falls back to ``odometry`` on a step without a usable plan).
    timeout_s : float
        s. Without an accepted robot reading for longer than this (once one has been accepted), the controller
        brakes (its safe behaviour); the reference is extrapolated from the last reading until then.
    live_s : float
        s, ``≤ timeout_s``. A last reading older than this means the readings have stopped: the ``plan``
        predictor falls back to ``odometry`` from the last reading (:class:`RobotRegime` ``ODOMETRY``).
        Readings must come at least this often for a plan to be used.
    max_heading_jump : float
        rad, the largest accepted difference between a reading's heading and the last accepted reading's
        prediction of it.
    max_position_jump : float
        m, the same for the ground position.
    history_s : float
        s of poses kept to map camera-frame fixes (stamped with their capture time) into the world.
    pose_position_std, pose_heading_std : float
        m per ground axis and rad: the noise of a reading's position and heading. A camera-frame fix mapped
        into the world with that pose gets it added to its covariance (``σ_p²`` on x, y and ``σ_θ² w wᵀ`` with
        ``w = e_z × R_z(θ) c``, which grows with the fix's distance from the camera's axis): a 1 cm odometry
        error is thirty times a tag detector's lateral error at 17 m (0.3 mm). Default 0: the pose taken as
        exact.
    input_target : bool
        Centre the MPC's input cost (and its recentred input barrier) per stage on the predicted reference
        acceleration, ``u_ref,i = a_ref,i`` (minus the disturbance estimate when that is compensated), so that
        following the robot costs no input (``BarrierMPC.control(…, u_ref=(N, 3))``, docs/design.md §6).
        ``False``: the input cost penalises ``u`` itself and the MPC trails an accelerating robot.
    """

    predictor: Literal["static", "odometry", "plan"] = "static"
    timeout_s: float = 0.5
    live_s: float = 0.1
    max_heading_jump: float = 0.5
    max_position_jump: float = 1.0
    history_s: float = 1.0
    pose_position_std: float = 0.0
    pose_heading_std: float = 0.0
    input_target: bool = True

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "pose_position_std", nonneg("prediction.pose_position_std", self.pose_position_std))
        s(self, "pose_heading_std", nonneg("prediction.pose_heading_std", self.pose_heading_std))
        if not isinstance(self.input_target, (bool, np.bool_)):
            raise ValueError(f"prediction.input_target must be true or false, got {self.input_target!r}")
        s(self, "input_target", bool(self.input_target))
        if self.predictor not in PREDICTORS:
            raise ValueError(f"prediction.predictor must be one of {', '.join(PREDICTORS)}, got {self.predictor!r}")
        s(self, "timeout_s", positive("prediction.timeout_s", self.timeout_s))
        s(self, "live_s", positive("prediction.live_s", self.live_s))
        if self.live_s > self.timeout_s:
            raise ValueError(f"prediction.live_s must be ≤ prediction.timeout_s = {self.timeout_s:g} s, "
                             f"got {self.live_s!r}")
        s(self, "max_heading_jump", positive("prediction.max_heading_jump", self.max_heading_jump))
        s(self, "max_position_jump", positive("prediction.max_position_jump", self.max_position_jump))
        s(self, "history_s", positive("prediction.history_s", self.history_s))


def _wrap(angle: float) -> float:
    """``angle`` wrapped into ``(−π, π]``."""
    return math.atan2(math.sin(angle), math.cos(angle))


def _finite(*values: Any) -> bool:
    """Whether every value (a number or an array of numbers) is finite; False for anything not numeric."""
    try:
        for v in values:
            if type(v) is float:  # the common case, without an array per scalar
                if not math.isfinite(v):
                    return False
            elif not np.isfinite(np.asarray(v, dtype=float)).all():
                return False
        return True
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class _Pose:
    """An accepted reading: the odometry, the ground point and the point of the reference in the robot frame."""

    odometry: RobotOdometry
    position: F
    lever: F  # d + c_ref, m, robot frame
    offset: F  # d, m, robot frame
    plan: RobotPrediction | None
    xy: tuple[float, float] = (0.0, 0.0)  # position[:2] as floats


class MovingReference:
    """The robot as the controller sees it: last accepted reading, pose history, predictions.

    Parameters
    ----------
    config : PredictionConfig
    c_ref : array_like, shape (3,)
        m, the reference in the camera frame (the MPC's ``reference``).
    horizon : int
        N.
    dt : float
        s, the MPC's model step ``dT``.

    Attributes
    ----------
    rejected_by : dict
        Counts per reason of :data:`REJECTIONS` since :meth:`reset`.
    predictor_used : str
        The predictor of the last :meth:`prediction` (``"odometry"`` where ``"plan"`` had no usable plan).
    """

    def __init__(self, config: PredictionConfig, c_ref: ArrayLike, horizon: int, dt: float) -> None:
        if not isinstance(config, PredictionConfig):
            raise ValueError(f"MovingReference.config must be a PredictionConfig, got {config!r}")
        self.config = config
        self.c_ref = vector("c_ref", c_ref, 3)
        self.horizon = int(horizon)
        self.dt = positive("dt", dt)
        self._zeros = np.zeros((self.horizon, 3))
        self.reset()

    def reset(self) -> None:
        """Forget every reading and the counts."""
        self._last: _Pose | None = None
        self._history: deque[tuple[float, F, float]] = deque()
        self.rejected_by = dict.fromkeys(REJECTIONS, 0)
        self.predictor_used = self.config.predictor

    # ------------------------------------------------------------------ readings
    @property
    def active(self) -> bool:
        """Whether a reading has been accepted since :meth:`reset` (the world has a moving robot)."""
        return self._last is not None

    @property
    def rejected(self) -> int:
        """Total refused readings and plans since :meth:`reset`."""
        return sum(self.rejected_by.values())

    def age(self, now: float) -> float:
        """s since the last accepted reading (``inf`` before the first)."""
        return math.inf if self._last is None else now - self._last.odometry.time

    def regime(self, now: float) -> RobotRegime:
        """The :class:`RobotRegime` at ``now`` s (from the age of the last accepted reading)."""
        if self._last is None:
            return RobotRegime.NONE
        age = self.age(now)
        if age > self.config.timeout_s:
            return RobotRegime.STALE
        return RobotRegime.LIVE if age <= self.config.live_s else RobotRegime.ODOMETRY

    def update(self, reading: RobotReading, now: float) -> bool:
        """Check ``reading`` and take it (see the module docstring); whether it was accepted.

        A reading with the same time stamp as the last accepted one is a repeat: ignored, not counted.
        """
        r = reading
        if not _finite(r.time, r.position, r.heading, r.speed, r.turn_rate, r.accel, r.camera_offset) \
                or np.shape(r.position) != (3,) or np.shape(r.camera_offset) != (3,):
            self.rejected_by["nonfinite"] += 1
            return False
        t = float(r.time)
        last = self._last
        if t > now + 1e-9 or (last is not None and t < last.odometry.time):
            self.rejected_by["time"] += 1
            return False
        if last is not None and t == last.odometry.time:
            return False
        # (finite floats, checked above)
        odo = RobotOdometry._trusted(t, _wrap(float(r.heading)), float(r.speed), float(r.turn_rate), float(r.accel))
        pos = np.array(r.position, dtype=float)
        pos[2] = 0.0
        if last is not None and t - last.odometry.time <= self.config.timeout_s:
            x_pred, y_pred, th_pred = self._ground_xy(last, t)
            ex, ey = float(pos[0]) - x_pred, float(pos[1]) - y_pred
            if abs(_wrap(odo.heading - th_pred)) > self.config.max_heading_jump \
                    or math.sqrt(ex * ex + ey * ey) > self.config.max_position_jump:
                self.rejected_by["jump"] += 1
                return False
        plan = None
        if r.plan_headings is not None or r.plan_accelerations is not None:
            try:
                if r.plan_headings is None or r.plan_accelerations is None:
                    raise ValueError("robot plan: headings and accelerations come together")
                plan = predict_plan(r.plan_headings, r.plan_accelerations, self.horizon)
            except (TypeError, ValueError):
                self.rejected_by["plan"] += 1
                plan = None
        offset = np.array(r.camera_offset, dtype=float)
        self._last = _Pose(odo, pos, offset + self.c_ref, offset, plan, (float(pos[0]), float(pos[1])))
        hist = self._history
        hist.append((t, pos + rotation_z(odo.heading) @ offset, odo.heading))
        while hist and hist[0][0] < t - self.config.history_s:
            hist.popleft()
        return True

    # ------------------------------------------------------------------ the reference now
    @staticmethod
    def _ground(pose: _Pose, t: float) -> tuple[F, float]:
        """Ground point and heading of ``pose`` extrapolated to ``t`` (constant turn rate and speed change)."""
        x, y, th = MovingReference._ground_xy(pose, t)
        return np.array([x, y, pose.position[2] + 0.0]), th

    @staticmethod
    def _ground_xy(pose: _Pose, t: float) -> tuple[float, float, float]:
        """:meth:`_ground` as floats: the ground point's ``x``, ``y`` (m) and the heading (rad)."""
        o = pose.odometry
        T = max(t - o.time, 0.0)
        a = o.accel
        if a < 0.0 and o.speed + a * T < 0.0:  # braking ends at rest
            T_stop = -o.speed / a
            dx, dy = arc_displacement(o.speed, a, o.turn_rate, o.heading, T_stop)
        else:
            dx, dy = arc_displacement(o.speed, a, o.turn_rate, o.heading, T)
        x0, y0 = pose.xy
        return x0 + dx, y0 + dy, o.heading + o.turn_rate * T

    def _odometry_at(self, now: float) -> RobotOdometry:
        o = self._require().odometry
        T = max(now - o.time, 0.0)
        return RobotOdometry._trusted(now, o.heading + o.turn_rate * T, max(o.speed + o.accel * T, 0.0), o.turn_rate,
                                      o.accel)

    def _require(self) -> _Pose:
        if self._last is None:
            raise ValueError("MovingReference: no robot reading accepted yet")
        return self._last

    def reference(self, now: float) -> tuple[F, F, float]:
        """The reference at ``now`` from the last accepted reading.

        Returns
        -------
        position : ndarray, shape (3,)
            m, ``p_ref`` in the world.
        velocity : ndarray, shape (3,)
            m/s, ``ṗ_ref``.
        heading : float
            rad, the camera's heading ``θ``.
        """
        pose = self._require()
        ground, th = self._ground(pose, now)
        o = pose.odometry
        speed = max(o.speed + o.accel * max(now - o.time, 0.0), 0.0)  # the odometry's speed at now
        lever = rotation_z(th) @ pose.lever
        l0, l1, _ = lever.tolist()
        vel = np.array([speed * math.cos(th) - o.turn_rate * l1, speed * math.sin(th) + o.turn_rate * l0, 0.0])
        return ground + lever, vel, th

    def prediction(self, now: float) -> RobotPrediction:
        """Headings ``θ_i`` (N,) and reference accelerations ``a_ref,i`` (N, 3) over the horizon at ``now``
        (``plan`` without a usable plan, or with the readings stopped — last one older than ``live_s`` —:
        ``odometry`` from the last reading)."""
        pose = self._require()
        kind = self.config.predictor
        if kind == "plan" and (pose.plan is None or self.age(now) > self.config.live_s):
            kind = "odometry"
        self.predictor_used = kind
        o = self._odometry_at(now)
        if kind == "plan" and pose.plan is not None:
            return plan_with_lever(pose.plan, o, self.dt, pose.lever - pose.offset)
        if kind == "static":
            return predict_static(o, self.horizon)
        return predict_odometry(o, self.horizon, self.dt, pose.lever)

    # ------------------------------------------------------------------ camera-frame fixes
    def pose_at(self, stamp: float) -> tuple[F, float] | None:
        """The camera's origin (3,) m and heading (rad) at ``stamp`` s: interpolated in the pose history, or
        extrapolated from the last reading when ``stamp`` is newer; None when older than the history."""
        hist = self._history
        if not hist or stamp < hist[0][0] - 1e-9:
            return None
        t1, c1, th1 = hist[-1]
        if stamp >= t1:
            pose = self._require()
            ground, th = self._ground(pose, stamp)
            return ground + rotation_z(th) @ pose.offset, th
        for k in range(len(hist) - 1, 0, -1):
            t0, c0, th0 = hist[k - 1]
            t1, c1, th1 = hist[k]
            if t0 <= stamp <= t1:
                f = (stamp - t0) / (t1 - t0)
                return c0 + f * (c1 - c0), th0 + f * _wrap(th1 - th0)
        return hist[0][1], hist[0][2]

    def to_world(self, fix: PositionFix) -> PositionFix | None:
        """A camera-frame fix in the world frame, ``p = p_c + R_z(θ) c`` and ``Σ_W = R Σ Rᵀ`` with the pose at
        its capture time; None when that pose is unknown (no reading covers it)."""
        pose = self.pose_at(float(fix.time))
        if pose is None:
            return None
        p_c, th = pose
        R = rotation_z(th)
        c = np.asarray(fix.position, dtype=float)
        rc = R @ c
        cov = None
        if fix.covariance is not None:
            cov = R @ np.asarray(fix.covariance, dtype=float) @ R.T
            cfg = self.config
            if cfg.pose_position_std > 0.0 or cfg.pose_heading_std > 0.0:
                # the pose's own noise: a ground offset, and a heading error turning R c about z
                w = np.array([-rc[1], rc[0], 0.0])
                cov = cov + cfg.pose_heading_std**2 * np.outer(w, w)
                cov[0, 0] += cfg.pose_position_std**2
                cov[1, 1] += cfg.pose_position_std**2
        return PositionFix(time=fix.time, position=p_c + rc, covariance=cov, frame="world")
