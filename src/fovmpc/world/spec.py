"""The world a run happens in, as data: plant, initial state, sensor noise, disturbances, pushes, and what
only real time needs.

:class:`WorldSpec` is what :func:`fovmpc.world.build.build_world` turns into objects (plant, sensors, push
schedule); the scenario files (:mod:`fovmpc.runs.scenario`) read it from their top-level ``plant`` and their
``[initial]``, ``[noise]``, ``[disturbance]``, ``[[pushes]]`` and ``[realtime]`` tables. Every class is a frozen
dataclass validated on construction (``ValueError`` naming the field and the value).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..checks import boolean, finite_scalar, nonneg, positive, vector

__all__ = [
    "DisturbanceSpec",
    "FACES",
    "InitialSpec",
    "NoiseSpec",
    "PLANTS",
    "PushSpec",
    "RealtimeSpec",
    "WorldSpec",
]

#: Plant kinds: the augmented model (2) itself (Sec. IV), the ideal attitude loop + double integrator,
#: RotorPy's Hummingbird.
PLANTS = ("model", "linear", "rotorpy")
#: Faces of the field of view a hand push can aim at (rows of ``FieldOfView.halfspaces()`` in this order).
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def _three(name: str, value: Any) -> tuple[float, float, float]:
    return tuple(float(v) for v in vector(name, value, 3))  # type: ignore[return-value]


@dataclass(frozen=True)
class InitialSpec:
    """Initial position (m) and velocity (m/s); ``random`` draws them as design.md §1 (per run seed)."""

    position: Any = None
    velocity: Any = (0.0, 0.0, 0.0)
    random: bool = False

    def __post_init__(self) -> None:
        if self.position is not None:
            object.__setattr__(self, "position", _three("initial.position", self.position))
        object.__setattr__(self, "velocity", _three("initial.velocity", self.velocity))
        object.__setattr__(self, "random", boolean("initial.random", self.random))


@dataclass(frozen=True)
class NoiseSpec:
    """Measurement noise.

    Parameters
    ----------
    state_uniform : float
        Model plant only: half-width of the uniform noise on each fed-back state component (Sec. IV: 0.5).
    position_std : float
        Gaussian position-fix noise per axis, m (the paper's vision emulation: 0.25).
    position_rate_hz : float
        Position fix rate, Hz.
    accel_std, gyro_std : float
        IMU noise per axis, m/s² and rad/s.
    accel_bias : (3,)
        Constant accelerometer bias in the body frame, m/s².
    attitude_std : float
        White noise on the attitude the autopilot reports (roll, pitch, yaw), rad.
    dropouts : list of [t0, t1]
        Intervals in s with no position fixes.
    """

    state_uniform: float = 0.0
    position_std: float = 0.0
    position_rate_hz: float = 100.0
    accel_std: float = 0.0
    gyro_std: float = 0.0
    accel_bias: Any = (0.0, 0.0, 0.0)
    attitude_std: float = 0.0
    dropouts: Any = ()

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "state_uniform", nonneg("noise.state_uniform", self.state_uniform))
        s(self, "position_std", nonneg("noise.position_std", self.position_std))
        s(self, "position_rate_hz", positive("noise.position_rate_hz", self.position_rate_hz))
        s(self, "accel_std", nonneg("noise.accel_std", self.accel_std))
        s(self, "gyro_std", nonneg("noise.gyro_std", self.gyro_std))
        s(self, "accel_bias", _three("noise.accel_bias", self.accel_bias))
        s(self, "attitude_std", nonneg("noise.attitude_std", self.attitude_std))
        drops = []
        for k, d in enumerate(self.dropouts):
            t0, t1 = (finite_scalar(f"noise.dropouts[{k}]", v) for v in d) if len(d) == 2 else (None, None)
            if t0 is None or not 0.0 <= t0 < t1:
                raise ValueError(f"noise.dropouts[{k}] must be [t0, t1] with 0 ≤ t0 < t1, got {d!r}")
            drops.append((t0, t1))
        s(self, "dropouts", tuple(drops))


@dataclass(frozen=True)
class DisturbanceSpec:
    """External disturbances.

    Parameters
    ----------
    uniform_accel : float
        Half-width (m/s²) of a uniform acceleration disturbance redrawn every ``uniform_period`` s
        (Sec. IV: 1.0, redrawn every model step).
    uniform_period : float
        s; default: the MPC model step.
    constant_accel : (3,)
        Constant acceleration disturbance, m/s².
    feedback : {"none", "previous"}
        Model plant only: what the MPC is told of ω (nothing, or last step's ``B_d w``).
    wind : (3,)
        Mean wind, m/s (RotorPy plant).
    gust_sigma : (3,)
        Dryden turbulence σ per axis, m/s (RotorPy plant); zeros: no gusts.
    gust_length_scale : (3,)
        Dryden length scales, m.
    """

    uniform_accel: float = 0.0
    uniform_period: float | None = None
    constant_accel: Any = (0.0, 0.0, 0.0)
    feedback: str = "none"
    wind: Any = (0.0, 0.0, 0.0)
    gust_sigma: Any = (0.0, 0.0, 0.0)
    gust_length_scale: Any = (200.0, 200.0, 50.0)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "uniform_accel", nonneg("disturbance.uniform_accel", self.uniform_accel))
        if self.uniform_period is not None:
            s(self, "uniform_period", positive("disturbance.uniform_period", self.uniform_period))
        s(self, "constant_accel", _three("disturbance.constant_accel", self.constant_accel))
        if self.feedback not in ("none", "previous"):
            raise ValueError(f"disturbance.feedback must be 'none' or 'previous', got {self.feedback!r}")
        s(self, "wind", _three("disturbance.wind", self.wind))
        sig = _three("disturbance.gust_sigma", self.gust_sigma)
        if min(sig) < 0:
            raise ValueError(f"disturbance.gust_sigma must be ≥ 0, got {list(sig)!r}")
        s(self, "gust_sigma", sig)
        ls = _three("disturbance.gust_length_scale", self.gust_length_scale)
        if min(ls) <= 0:
            raise ValueError(f"disturbance.gust_length_scale must be positive, got {list(ls)!r}")
        s(self, "gust_length_scale", ls)


@dataclass(frozen=True)
class PushSpec:
    """A push at ``time`` s: a velocity impulse ``delta_v`` (m/s), or the paper's hand push of Fig. 4:
    the vehicle is carried over ``duration`` s (a smooth cubic path) to ``margin`` m from ``face`` and
    released there moving outward at ``speed`` m/s."""

    time: float
    delta_v: Any = None
    face: str | None = None
    margin: float | None = None
    speed: float = 0.0
    duration: float = 1.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "time", nonneg("time", self.time))
        if (self.delta_v is None) == (self.face is None):
            raise ValueError(f"a push needs either delta_v or face (with margin and speed), got delta_v={self.delta_v!r}, face={self.face!r}")
        if self.delta_v is not None:
            s(self, "delta_v", _three("delta_v", self.delta_v))
        else:
            if self.face not in FACES:
                raise ValueError(f"face must be one of {', '.join(FACES)}, got {self.face!r}")
            if self.margin is None:
                raise ValueError("margin is required with face (distance in m from that face)")
            m = finite_scalar("margin", self.margin)
            if m <= 0.0:
                raise ValueError(f"margin must be positive: the push would land outside the field of view, got {self.margin!r}")
            s(self, "margin", m)
            s(self, "speed", nonneg("speed", self.speed))
            s(self, "duration", positive("duration", self.duration))


@dataclass(frozen=True)
class RealtimeSpec:
    """What only the real-time simulator node needs (the ``[realtime]`` table; ignored offline).

    Parameters
    ----------
    rate_hz : float
        Hz: the node's step, its IMU rate and the pace of its loop (the paper's IMU: 100 Hz).
    physics_dt : float
        s, RotorPy's internal step in real time; 5 ms keeps a step well inside the 10 ms period on a small
        machine (offline runs use the plant's own 2 ms).
    aero : bool
        RotorPy's aerodynamic wrenches.
    initial_yaw : float
        rad.
    fix_covariance : bool
        Fixes carry their covariance ``position_std² I`` (when ``position_std > 0``); else the filter uses
        its own.
    camera_fov : bool
        Fixes only while the vehicle is strictly inside the controller's field of view (a camera instead of
        motion capture).
    """

    rate_hz: float = 100.0
    physics_dt: float = 0.005
    aero: bool = True
    initial_yaw: float = 0.0
    fix_covariance: bool = True
    camera_fov: bool = False

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "rate_hz", positive("realtime.rate_hz", self.rate_hz))
        s(self, "physics_dt", positive("realtime.physics_dt", self.physics_dt))
        if self.physics_dt > 1.0 / self.rate_hz:
            raise ValueError(f"realtime.physics_dt must be ≤ 1/rate_hz = {1.0 / self.rate_hz:g} s, got {self.physics_dt!r}")
        s(self, "aero", boolean("realtime.aero", self.aero))
        s(self, "initial_yaw", finite_scalar("realtime.initial_yaw", self.initial_yaw))
        s(self, "fix_covariance", boolean("realtime.fix_covariance", self.fix_covariance))
        s(self, "camera_fov", boolean("realtime.camera_fov", self.camera_fov))

    @property
    def period_s(self) -> float:
        """``1 / rate_hz`` in s."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True, eq=False)
class WorldSpec:
    """The world of one run: which plant, where it starts, what the sensors add, what pushes it.

    Parameters
    ----------
    plant : {"model", "linear", "rotorpy"}
    initial : InitialSpec
    noise : NoiseSpec
    disturbance : DisturbanceSpec
    pushes : tuple of PushSpec
        In time order.
    realtime : RealtimeSpec
    """

    plant: str = "linear"
    initial: InitialSpec = field(default_factory=InitialSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    pushes: tuple[PushSpec, ...] = ()
    realtime: RealtimeSpec = field(default_factory=RealtimeSpec)

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        for name, cls in (("initial", InitialSpec), ("noise", NoiseSpec), ("disturbance", DisturbanceSpec),
                          ("realtime", RealtimeSpec)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        pushes = tuple(self.pushes)
        for k, p in enumerate(pushes):
            if not isinstance(p, PushSpec):
                raise ValueError(f"pushes[{k}] must be a PushSpec, got {p!r}")
        object.__setattr__(self, "pushes", tuple(sorted(pushes, key=lambda q: q.time)))
