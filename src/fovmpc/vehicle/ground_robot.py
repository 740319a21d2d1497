"""The ground robot that carries the camera (docs/design.md §6): a unicycle with speed, acceleration and
turn-rate limits, driven along a path given as a sequence of segments.

Frames: world W (inertial, z up). The robot's pose is ``(x, y, θ)`` on the ground, ``θ`` its heading about
z. The camera sits at ``camera_offset`` (m, robot frame: forward, left, up), so its origin in W is::

    p_c = (x, y, 0) + R_z(θ) · camera_offset

and the camera frame C is W rotated by ``θ`` about z, looking up. The quadrotor's reference is a point fixed
in C (``c_ref``), so in W it moves: ``p_ref = p_c + R_z(θ) c_ref``.

Kinematics (per integration step ``h``)::

    v̇ = a_max toward v_cmd (−a_brake when slowing), 0 once reached   (0 ≤ v ≤ v_max: forward only)
    ω  = clip(ω_cmd, −ω_max, ω_max)
    θ̇ = ω,   ẋ = v cos θ,   ẏ = v sin θ

integrated exactly over the step for constant ``(v̇, ω)`` (arcs, not Euler steps), so the path does not
depend on the step size beyond the hold of the commands.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import finite_scalar, nonneg, positive, vector
from ..checks import seed as valid_seed

__all__ = [
    "GroundRobot",
    "RobotLimits",
    "RobotPath",
    "RobotState",
    "Segment",
    "arc_displacement",
    "figure_eight",
    "random_drive",
    "rectangle_with_stops",
    "rotation_z",
    "sharp_turns",
    "straight_with_braking",
]

F = NDArray[np.float64]


def rotation_z(theta: float) -> F:
    """``R_z(θ)``, shape (3, 3): rotates a vector by ``θ`` (rad) about z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def arc_displacement(v0: float, a: float, w: float, th0: float, T: float) -> tuple[float, float]:
    """m, the ground displacement ``∫_0^T (v0 + a s)(cos, sin)(θ0 + w s) ds`` of the unicycle over ``T`` s with
    constant tangential acceleration ``a`` (m/s²) and turn rate ``w`` (rad/s) from speed ``v0`` (m/s) and
    heading ``θ0`` (rad), in closed form (exact; a straight line when ``|w| < 1e-9``)."""
    if abs(w) < 1e-9:
        d = v0 * T + 0.5 * a * T * T
        return d * math.cos(th0), d * math.sin(th0)
    th1 = th0 + w * T
    s0, c0, s1, c1 = math.sin(th0), math.cos(th0), math.sin(th1), math.cos(th1)
    v1 = v0 + a * T
    # ∫ v cos θ ds = [v sinθ / w + a cosθ / w²],  ∫ v sin θ ds = [−v cosθ / w + a sinθ / w²]
    return ((v1 * s1 - v0 * s0) / w + a * (c1 - c0) / (w * w),
            (-v1 * c1 + v0 * c0) / w + a * (s1 - s0) / (w * w))


@dataclass(frozen=True)
class RobotLimits:
    """Limits of a Jackal/Husky-class robot (docs/design.md §6).

    Parameters
    ----------
    v_max : float
        m/s, top speed (forward only).
    a_max : float
        m/s², largest speed-up.
    a_brake : float
        m/s², largest braking deceleration (default ``a_max``).
    omega_max : float
        rad/s, largest turn rate.
    """

    v_max: float = 2.0
    a_max: float = 2.0
    a_brake: float | None = None
    omega_max: float = 2.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "v_max", positive("robot.v_max", self.v_max))
        s(self, "a_max", positive("robot.a_max", self.a_max))
        s(self, "a_brake", self.a_max if self.a_brake is None else positive("robot.a_brake", self.a_brake))
        s(self, "omega_max", positive("robot.omega_max", self.omega_max))


@dataclass(frozen=True)
class Segment:
    """Hold the commands ``(speed, turn_rate)`` for ``duration`` s.

    Parameters
    ----------
    duration : float
        s, positive.
    speed : float
        m/s, commanded forward speed (``≥ 0``); reached within the acceleration limits.
    turn_rate : float
        rad/s, commanded turn rate (positive: counter-clockwise seen from above).
    """

    duration: float
    speed: float = 0.0
    turn_rate: float = 0.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "duration", positive("segment.duration", self.duration))
        s(self, "speed", nonneg("segment.speed", self.speed))
        s(self, "turn_rate", finite_scalar("segment.turn_rate", self.turn_rate))


@dataclass(frozen=True)
class RobotPath:
    """Commands over time: the segments in order, then ``(0, 0)`` (stop) after the last one; with
    ``repeat`` the sequence starts over instead.

    Parameters
    ----------
    segments : sequence of Segment
    repeat : bool
    """

    segments: tuple[Segment, ...]
    repeat: bool = False
    _ends: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        if not segs:
            raise ValueError("robot path: segments must not be empty")
        for i, sg in enumerate(segs):
            if not isinstance(sg, Segment):
                raise ValueError(f"robot path: segments[{i}] must be a Segment, got {sg!r}")
        object.__setattr__(self, "segments", segs)
        object.__setattr__(self, "_ends", tuple(float(e) for e in np.cumsum([sg.duration for sg in segs])))

    @property
    def period(self) -> float:
        """s, the duration of one pass over the segments."""
        return self._ends[-1]

    def command(self, t: float) -> tuple[float, float]:
        """The commanded ``(speed m/s, turn rate rad/s)`` at time ``t`` (s, ``≥ 0``)."""
        if t < 0.0:
            return 0.0, 0.0
        if self.repeat:
            t = math.fmod(t, self.period)
        elif t >= self.period:
            return 0.0, 0.0
        k = bisect.bisect_right(self._ends, t)
        sg = self.segments[min(k, len(self.segments) - 1)]
        return sg.speed, sg.turn_rate


@dataclass(frozen=True)
class RobotState:
    """The robot at one instant.

    Attributes
    ----------
    time : float
        s.
    position : ndarray, shape (3,)
        m, ground point ``(x, y, 0)`` in W.
    heading : float
        rad, ``θ``.
    speed : float
        m/s, forward speed ``v``.
    turn_rate : float
        rad/s, ``ω``.
    accel : float
        m/s², tangential acceleration ``v̇`` over the last step.
    """

    time: float
    position: F
    heading: float
    speed: float
    turn_rate: float
    accel: float

    def velocity(self) -> F:
        """m/s, ground velocity in W, shape (3,)."""
        return np.array([self.speed * math.cos(self.heading), self.speed * math.sin(self.heading), 0.0])

    def acceleration(self) -> F:
        """m/s², ground acceleration in W (tangential ``v̇`` plus centripetal ``v·ω``), shape (3,)."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        an = self.speed * self.turn_rate
        return np.array([self.accel * c - an * s, self.accel * s + an * c, 0.0])


class GroundRobot:
    """The unicycle of the module docstring, following a :class:`RobotPath`.

    Parameters
    ----------
    path : RobotPath
    limits : RobotLimits
    camera_offset : array_like, shape (3,)
        m, the camera's origin in the robot frame (forward, left, up).
    start : array_like, shape (3,)
        ``(x m, y m, θ rad)`` at ``t = 0``; the robot starts at rest.
    """

    def __init__(
        self,
        path: RobotPath,
        limits: RobotLimits | None = None,
        camera_offset: Any = (0.0, 0.0, 0.0),
        start: Any = (0.0, 0.0, 0.0),
    ) -> None:
        if not isinstance(path, RobotPath):
            raise ValueError(f"GroundRobot.path must be a RobotPath, got {path!r}")
        self.path = path
        self.limits = limits if limits is not None else RobotLimits()
        self.camera_offset = vector("robot.camera_offset", camera_offset, 3)
        self._offset = tuple(self.camera_offset.tolist())  # the same numbers as floats, for the scalar paths
        self._start = vector("robot.start", start, 3)
        self.reset()

    def reset(self) -> None:
        """Back to the start pose, at rest, ``t = 0``."""
        x, y, th = self._start
        self._t = 0.0
        self._x, self._y = float(x), float(y)
        self._th = float(th)
        self._v = 0.0
        self._w = 0.0
        self._a = 0.0

    def state(self) -> RobotState:
        """The robot now."""
        return RobotState(self._t, np.array([self._x, self._y, 0.0]), self._th, self._v, self._w, self._a)

    def step(self, dt: float) -> RobotState:
        """Advance by ``dt`` s with the path's command at the start of the step held; returns the new state.

        The speed moves toward the command at the largest allowed rate and holds once it gets there, within
        the step (two exact pieces), so the path does not depend on ``dt`` when the commands change on the
        step grid.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"GroundRobot.step: dt must be a positive finite number of s, got {dt!r}")
        (self._t, self._x, self._y, self._th, self._v, self._w, self._a) = _drive(
            self.path, self.limits, self._t, self._x, self._y, self._th, self._v, dt)
        return self.state()

    # --------------------------------------------------------------------------------- camera
    def camera_position(self, state: RobotState | None = None) -> F:
        """m, the camera's origin ``p_c`` in W, shape (3,)."""
        st = self.state() if state is None else state
        return st.position + rotation_z(st.heading) @ self.camera_offset

    def camera_velocity(self, state: RobotState | None = None) -> F:
        """m/s, ``ṗ_c`` in W, shape (3,): the ground velocity plus the offset's rotation ``ω ẑ × R_z(θ) d``."""
        st = self.state() if state is None else state
        vx, vy = _camera_velocity(float(st.heading), float(st.speed), float(st.turn_rate), self._offset)
        return np.array([vx, vy, 0.0])  # the one formula, the one :meth:`plan` differences

    def plan(self, horizon: int, dt: float) -> tuple[F, F, F]:
        """What a robot with a planner would publish: its own poses over the next ``horizon`` stages of ``dt``
        s, the robot's own motion along its path from now (the same integration as :meth:`step`, on scalars;
        the robot itself does not move).

        Returns
        -------
        times : ndarray, shape (horizon,)
            s, ``t_i = t + (i + 1)·dt``.
        headings : ndarray, shape (horizon,)
            rad, ``θ(t_i)``.
        accelerations : ndarray, shape (horizon, 3)
            m/s², the camera's mean acceleration over stage ``i``, ``(ṗ_c(t_i) − ṗ_c(t_{i−1})) / dt``: held over
            the stage it gives the camera's velocity at every stage end exactly.
        """
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon <= 0:
            raise ValueError(f"GroundRobot.plan: horizon must be a positive integer, got {horizon!r}")
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"GroundRobot.plan: dt must be a positive finite number of s, got {dt!r}")
        n = int(horizon)
        times = np.empty(n)
        heads = np.empty(n)
        accs = np.empty((n, 3))
        path, lim, off = self.path, self.limits, self._offset
        t, x, y, th, v, w = self._t, self._x, self._y, self._th, self._v, self._w
        vx0, vy0 = _camera_velocity(th, v, w, off)
        for i in range(n):
            t, x, y, th, v, w, _ = _drive(path, lim, t, x, y, th, v, dt)
            times[i] = t
            heads[i] = th
            vx, vy = _camera_velocity(th, v, w, off)
            accs[i, 0] = (vx - vx0) / dt
            accs[i, 1] = (vy - vy0) / dt
            vx0, vy0 = vx, vy
        accs[:, 2] = 0.0
        return times, heads, accs


def _camera_velocity(th: float, v: float, w: float, offset: tuple[float, float, float]) -> tuple[float, float]:
    """m/s, the ground components of :meth:`GroundRobot.camera_velocity` from the pose's heading ``th``, speed
    ``v`` and turn rate ``w`` (the vertical one is 0); ``offset`` the camera offset as floats."""
    c, s = math.cos(th), math.sin(th)
    d0 = c * offset[0] - s * offset[1]  # R_z(θ) d, ground components
    d1 = s * offset[0] + c * offset[1]
    return v * c + w * -d1, v * s + w * d0


def _drive(path: RobotPath, lim: RobotLimits, t: float, x: float, y: float, th: float, v: float,
           dt: float) -> tuple[float, float, float, float, float, float, float]:
    """One :meth:`GroundRobot.step` of ``dt`` s on scalars: from time ``t`` (s), ground point ``(x, y)`` (m),
    heading ``th`` (rad) and speed ``v`` (m/s) to the new ``(t, x, y, θ, v, ω, v̇)``."""
    v_cmd, w_cmd = path.command(t + 1e-9)
    v_cmd = min(v_cmd, lim.v_max)
    w = min(max(w_cmd, -lim.omega_max), lim.omega_max)
    dv = v_cmd - v
    a = lim.a_max if dv > 0.0 else -lim.a_brake  # type: ignore[operator]
    t_reach = dv / a if dv != 0.0 else 0.0
    if t_reach >= dt:
        t, x, y, th, v = _advance(t, x, y, th, v, a, w, dt)
        acc = a
    else:
        if t_reach > 0.0:
            t, x, y, th, v = _advance(t, x, y, th, v, a, w, t_reach)
        v = v_cmd  # exactly, not up to round-off
        t, x, y, th, v = _advance(t, x, y, th, v, 0.0, w, dt - t_reach)
        acc = 0.0
    return t, x, y, math.atan2(math.sin(th), math.cos(th)), v, w, acc


def _advance(t: float, x: float, y: float, th: float, v: float, a: float, w: float,
             T: float) -> tuple[float, float, float, float, float]:
    """Exact integration over ``T`` s of ``v̇ = a``, ``θ̇ = w`` (speed kept ≥ 0): the new ``(t, x, y, θ, v)``."""
    dx, dy = arc_displacement(v, a, w, th, T)
    return t + T, x + dx, y + dy, th + w * T, max(v + a * T, 0.0)


# --------------------------------------------------------------------------------------- paths
def figure_eight(speed: float = 1.0, radius: float = 3.0) -> RobotPath:
    """Two tangent circles of ``radius`` m at ``speed`` m/s: counter-clockwise once, then clockwise."""
    v = positive("figure_eight.speed", speed)
    r = positive("figure_eight.radius", radius)
    T = 2.0 * math.pi * r / v
    return RobotPath((Segment(T, v, v / r), Segment(T, v, -v / r)), repeat=True)


def rectangle_with_stops(speed: float = 1.0, side: float = 6.0, stop: float = 1.0, turn_rate: float = 1.0) -> RobotPath:
    """A rectangle (square of ``side`` m) driven at ``speed`` m/s, stopping ``stop`` s at each corner and
    turning 90° on the spot at ``turn_rate`` rad/s."""
    v = positive("rectangle.speed", speed)
    L = positive("rectangle.side", side)
    hold = positive("rectangle.stop", stop)
    w = positive("rectangle.turn_rate", turn_rate)
    segs = [Segment(L / v, v, 0.0), Segment(hold, 0.0, 0.0), Segment(0.5 * math.pi / w, 0.0, w)]
    return RobotPath(tuple(segs), repeat=True)


def straight_with_braking(speed: float = 2.0, cruise: float = 5.0, hold: float = 5.0) -> RobotPath:
    """Drive straight at ``speed`` m/s for ``cruise`` s, brake (as hard as the limits allow) and stand
    ``hold`` s; then again."""
    v = positive("straight.speed", speed)
    return RobotPath((Segment(positive("straight.cruise", cruise), v, 0.0), Segment(positive("straight.hold", hold))),
                     repeat=True)


def sharp_turns(speed: float = 1.0, leg: float = 4.0, turn_rate: float = 2.0) -> RobotPath:
    """Straight legs of ``leg`` s at ``speed`` m/s joined by 90° turns at ``turn_rate`` rad/s taken while
    driving, alternating left and right."""
    v = positive("turns.speed", speed)
    w = positive("turns.turn_rate", turn_rate)
    T = 0.5 * math.pi / w
    legs = positive("turns.leg", leg)
    return RobotPath((Segment(legs, v), Segment(T, v, w), Segment(legs, v), Segment(T, v, -w)), repeat=True)


def random_drive(seed: int, duration: float = 60.0, speed: float = 1.5, turn_rate: float = 1.0,
                 hold: Sequence[float] = (1.0, 4.0)) -> RobotPath:
    """Random commands: speed ~ U[0, ``speed``], turn rate ~ U[−``turn_rate``, ``turn_rate``], each held
    U[``hold``] s, for ``duration`` s (``numpy.random.default_rng(seed)``)."""
    seed = valid_seed("random_drive.seed", seed)
    T = positive("random_drive.duration", duration)
    v = positive("random_drive.speed", speed)
    w = nonneg("random_drive.turn_rate", turn_rate)
    h0, h1 = (positive("random_drive.hold", h) for h in hold)
    if h1 < h0:
        raise ValueError(f"random_drive.hold must be [min, max] with min ≤ max, got {list(hold)!r}")
    rng = np.random.default_rng(int(seed))
    segs: list[Segment] = []
    t = 0.0
    while t < T:
        d = float(rng.uniform(h0, h1))
        segs.append(Segment(d, float(rng.uniform(0.0, v)), float(rng.uniform(-w, w))))
        t += d
    return RobotPath(tuple(segs))
