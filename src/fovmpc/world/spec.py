"""The world a run happens in, as data: plant, initial state, sensor noise, disturbances, pushes, and what
only real time needs, and the ground robot that carries the camera when it drives.

:class:`WorldSpec` is what :func:`fovmpc.world.build.build_world` turns into objects (plant, sensors, push
schedule, robot); the scenario files (:mod:`fovmpc.runs.scenario`) read it from their top-level ``plant`` and
their ``[initial]``, ``[noise]``, ``[disturbance]``, ``[[pushes]]``, ``[realtime]`` and ``[robot]`` tables. Every class is a frozen
dataclass validated on construction (``ValueError`` naming the field and the value).
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping
from dataclasses import InitVar, dataclass, field
from typing import Any, ClassVar

from ..checks import boolean, finite_scalar, from_mapping, nonneg, positive, std_dev, vector
from ..vision.camera import Camera, read_camera
from ..vision.detect import REFINEMENTS
from ..vision.render import RenderOptions
from ..vision.tag import TagSpec
from ..vehicle import ground_robot as gr
from ..vehicle.rotorpy_plant import INITIAL_STEPS, METHODS

__all__ = [
    "DisturbanceSpec",
    "FACES",
    "InitialSpec",
    "NoiseSpec",
    "PLANTS",
    "PUSH_MODELS",
    "PushSpec",
    "ROBOT_PATHS",
    "RealtimeSpec",
    "RobotCameraSpec",
    "RobotOdometrySpec",
    "RobotSpec",
    "RotorPySpec",
    "VisionSpec",
    "WorldSpec",
]

#: Plant kinds: the augmented model (2) itself (Sec. IV), the ideal attitude loop + double integrator,
#: RotorPy's Hummingbird.
PLANTS = ("model", "linear", "rotorpy")
#: How a push acts: an external force through the plant's dynamics, or set on the state (the paper's files).
PUSH_MODELS = ("force", "kinematic")
#: Faces of the field of view a hand push can aim at (rows of ``FieldOfView.halfspaces()`` in this order).
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def _three(name: str, value: Any) -> tuple[float, float, float]:
    return tuple(float(v) for v in vector(name, value, 3))  # type: ignore[return-value]


@dataclass(frozen=True)
class InitialSpec:
    """Initial position (m) and velocity (m/s); ``random`` draws them as docs/design.md §1 (per run seed)."""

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
        s(self, "position_std", std_dev("noise.position_std", self.position_std))
        s(self, "position_rate_hz", positive("noise.position_rate_hz", self.position_rate_hz))
        s(self, "accel_std", std_dev("noise.accel_std", self.accel_std))
        s(self, "gyro_std", std_dev("noise.gyro_std", self.gyro_std))
        s(self, "accel_bias", _three("noise.accel_bias", self.accel_bias))
        s(self, "attitude_std", std_dev("noise.attitude_std", self.attitude_std))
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
    released there moving outward at ``speed`` m/s.

    ``model`` says how the push acts (:mod:`fovmpc.world.pushes`). ``"force"`` (default): through the plant's
    dynamics as an external force, so the accelerometer measures it as it would on a real vehicle — an
    impulse is the constant force ``m·delta_v / contact`` over ``contact`` s (``delta_v`` stays the total
    impulse per unit mass; the default 0.1 s is a hand's shove, and keeps a 4.5 m/s push at 45 m/s², inside
    the IMU gate's plausible step, ``GateConfig.imu_accel_step``), a hand push a stiff spring-damper pulling the vehicle along the hand's path.
    ``"kinematic"``: the idealisation the paper's reproduction was written with — the impulse is added to the
    velocity between two steps and the hand sets position and velocity, neither felt by the IMU.
    """

    time: float
    delta_v: Any = None
    face: str | None = None
    margin: float | None = None
    speed: float = 0.0
    duration: float = 1.0
    model: str = "force"
    contact: float = 0.1

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "time", nonneg("time", self.time))
        if (self.delta_v is None) == (self.face is None):
            raise ValueError(f"a push needs either delta_v or face (with margin and speed), got delta_v={self.delta_v!r}, face={self.face!r}")
        if self.model not in PUSH_MODELS:
            raise ValueError(f"push model must be one of {', '.join(map(repr, PUSH_MODELS))}, got {self.model!r}")
        s(self, "contact", positive("contact", self.contact))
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
class RotorPySpec:
    """RotorPy's integration (the ``[rotorpy]`` table; RotorPy plant only).

    Parameters
    ----------
    physics_dt : float
        s, RotorPy's internal (inner-loop) step, offline and in the real-time simulator node (the one key:
        ``[realtime] physics_dt`` is gone): each 10 ms control step is ``round(0.01 / physics_dt)`` physics
        steps with the command held. 5 ms (a 200 Hz attitude loop; well inside the node's 10 ms period on a
        small machine); why this step: docs/rotorpy.md ("Physics step"). In real time it must be at most
        ``1 / realtime.rate_hz``.
    method : {"RK23", "RK45", "DOP853"}
        ``solve_ivp``'s method for each physics step (RotorPy's own default: ``"RK45"``). ``"RK23"``: 4
        evaluations of the dynamics per physics step instead of 7, the same error control; its flights
        differ from RK45's by less than the 2 ms → 5 ms change does (docs/rotorpy.md, "Physics step").
    initial_step : {"physics", "auto"}
        ``"physics"``: the method first tries the whole physics step (``solve_ivp(first_step=h)``), its
        error control still shortening it when the tolerance asks; ``"auto"``: ``solve_ivp`` estimates a
        first step (RotorPy's own call, one evaluation of the dynamics more per physics step).
    """

    physics_dt: float = 0.005
    method: str = "RK23"
    initial_step: str = "physics"

    def __post_init__(self) -> None:
        object.__setattr__(self, "physics_dt", positive("rotorpy.physics_dt", self.physics_dt))
        if self.physics_dt > 0.1:
            raise ValueError(f"rotorpy.physics_dt must be ≤ 0.1 s (an inner-loop step), got {self.physics_dt!r}")
        if self.method not in METHODS:
            raise ValueError(f"rotorpy.method must be one of {', '.join(map(repr, METHODS))}, got {self.method!r}")
        if self.initial_step not in INITIAL_STEPS:
            raise ValueError(f"rotorpy.initial_step must be one of {', '.join(map(repr, INITIAL_STEPS))}, "
                             f"got {self.initial_step!r}")


@dataclass(frozen=True)
class RealtimeSpec:
    """What only the real-time simulator node needs (the ``[realtime]`` table; ignored offline).

    Parameters
    ----------
    rate_hz : float
        Hz: the node's step, its IMU rate and the pace of its loop (the paper's IMU: 100 Hz). RotorPy's
        physics step is ``[rotorpy] physics_dt``, as offline.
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
    robot_rate_hz : float, optional
        Hz, how often the node publishes the driving ground robot's reading (``[robot]``) on ``FOVMPC_ROBOT``;
        ``rate_hz`` divided by it must be a whole number of steps. None: every step, as offline.
    """

    rate_hz: float = 100.0
    aero: bool = True
    initial_yaw: float = 0.0
    fix_covariance: bool = True
    camera_fov: bool = False
    robot_rate_hz: float | None = None
    physics_dt: InitVar[Any] = None

    #: Keys that are gone (old key → what replaces it): a table naming one fails in one line.
    RENAMED: ClassVar[dict[str, str]] = {
        "physics_dt": "RotorPy's physics step is [rotorpy] physics_dt, offline and in fovmpc hil alike",
    }

    def __post_init__(self, physics_dt: Any = None) -> None:
        if physics_dt is not None:
            raise ValueError(f"realtime.physics_dt is gone: {self.RENAMED['physics_dt']}")
        s = object.__setattr__
        s(self, "rate_hz", positive("realtime.rate_hz", self.rate_hz))
        s(self, "aero", boolean("realtime.aero", self.aero))
        s(self, "initial_yaw", finite_scalar("realtime.initial_yaw", self.initial_yaw))
        s(self, "fix_covariance", boolean("realtime.fix_covariance", self.fix_covariance))
        s(self, "camera_fov", boolean("realtime.camera_fov", self.camera_fov))
        if self.robot_rate_hz is not None:
            r = positive("realtime.robot_rate_hz", self.robot_rate_hz)
            every = self.rate_hz / r
            if every < 1.0 - 1e-9 or abs(every - round(every)) > 1e-9:
                raise ValueError(f"realtime.robot_rate_hz must divide rate_hz = {self.rate_hz:g} Hz into whole steps, "
                                 f"got {self.robot_rate_hz!r}")
            s(self, "robot_rate_hz", r)

    @property
    def robot_every(self) -> int:
        """Steps between two published robot readings (1: every step)."""
        return 1 if self.robot_rate_hz is None else int(round(self.rate_hz / self.robot_rate_hz))

    @property
    def period_s(self) -> float:
        """``1 / rate_hz`` in s."""
        return 1.0 / self.rate_hz


#: The ground robot's paths (:mod:`fovmpc.vehicle.ground_robot`): ``[robot] path`` names one, ``[robot.path_params]``
#: holds its keyword arguments (``random_drive``'s seed is the run's robot child seed).
ROBOT_PATHS: dict[str, Callable[..., gr.RobotPath]] = {
    "figure_eight": gr.figure_eight,
    "rectangle_with_stops": gr.rectangle_with_stops,
    "straight_with_braking": gr.straight_with_braking,
    "sharp_turns": gr.sharp_turns,
    "random_drive": gr.random_drive,
}
#: Where position fixes are measured with a robot: the world (motion capture + the robot's odometry) or the
#: robot's camera (``c`` directly; none while the quadrotor is outside the view).
FIX_FRAMES = ("world", "camera")


@dataclass(frozen=True)
class RobotOdometrySpec:
    """White noise on each robot reading the controller gets (``[robot.odometry]``): position (m, per ground
    axis), heading (rad), speed (m/s), turn rate (rad/s), tangential acceleration (m/s²) standard deviations."""

    position_std: float = 0.0
    heading_std: float = 0.0
    speed_std: float = 0.0
    turn_rate_std: float = 0.0
    accel_std: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_std", "heading_std", "speed_std", "turn_rate_std", "accel_std"):
            object.__setattr__(self, name, std_dev(f"robot.odometry.{name}", getattr(self, name)))


@dataclass(frozen=True)
class RobotCameraSpec:
    """The robot's camera as the position sensor (``[robot.camera]``, used with ``fixes = "camera"``; see
    :class:`fovmpc.sensors.camera.CameraSensor`): noise std at zero range (m) and its growth (m per m of
    range), frame rate (Hz), latency (s), dropout probability per frame."""

    std: float = 0.01
    std_per_m: float = 0.005
    rate_hz: float = 30.0
    latency: float = 0.03
    dropout_probability: float = 0.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "std", nonneg("robot.camera.std", self.std))
        s(self, "std_per_m", nonneg("robot.camera.std_per_m", self.std_per_m))
        s(self, "rate_hz", positive("robot.camera.rate_hz", self.rate_hz))
        s(self, "latency", nonneg("robot.camera.latency", self.latency))
        p = nonneg("robot.camera.dropout_probability", self.dropout_probability)
        if p >= 1.0:
            raise ValueError(f"robot.camera.dropout_probability must be < 1, got {self.dropout_probability!r}")
        s(self, "dropout_probability", p)


@dataclass(frozen=True, eq=False)
class RobotSpec:
    """The ground robot that carries the camera and drives (docs/design.md §6; the ``[robot]`` table).

    Parameters
    ----------
    path : str
        One of :data:`ROBOT_PATHS`.
    path_params : mapping
        Keyword arguments of that path function (``speed`` m/s, ``radius`` m, ``turn_rate`` rad/s, …); unknown
        keys are errors.
    limits : RobotLimits
        Speed, acceleration, braking and turn-rate limits (``[robot.limits]``).
    camera_offset : (3,)
        m, the camera's origin in the robot frame (forward, left, up: its height is the third component).
    start : (3,)
        ``(x m, y m, θ rad)`` of the robot at ``t = 0`` (at rest).
    odometry : RobotOdometrySpec
        Noise on the readings the controller gets.
    fixes : {"world", "camera"}
        World-frame fixes of ``[noise]`` (motion capture) plus the odometry, or camera-frame fixes of
        ``[robot.camera]``. ``[initial] position`` is in the camera frame at ``t = 0`` either way.
    camera : RobotCameraSpec
    """

    path: str = "figure_eight"
    path_params: Any = field(default_factory=dict)
    limits: gr.RobotLimits = field(default_factory=gr.RobotLimits)
    camera_offset: Any = (0.0, 0.0, 0.0)
    start: Any = (0.0, 0.0, 0.0)
    odometry: RobotOdometrySpec = field(default_factory=RobotOdometrySpec)
    fixes: str = "world"
    camera: RobotCameraSpec = field(default_factory=RobotCameraSpec)

    def __post_init__(self) -> None:
        s = object.__setattr__
        if self.path not in ROBOT_PATHS:
            raise ValueError(f"robot.path must be one of {', '.join(ROBOT_PATHS)}, got {self.path!r}")
        if not isinstance(self.path_params, Mapping):
            raise ValueError(f"robot.path_params must be a table, got {self.path_params!r}")
        fn = ROBOT_PATHS[self.path]
        known = [n for n in inspect.signature(fn).parameters if n != "seed"]
        unknown = sorted(set(self.path_params) - set(known))
        if unknown:
            raise ValueError(f"robot.path_params: unknown key(s) {', '.join(map(repr, unknown))} for {self.path}; "
                             f"known: {', '.join(known)}")
        s(self, "path_params", dict(self.path_params))
        self.make_path(0)  # the path function validates its parameters (ValueError naming them)
        for name, cls in (("limits", gr.RobotLimits), ("odometry", RobotOdometrySpec), ("camera", RobotCameraSpec)):
            v = getattr(self, name)
            if isinstance(v, Mapping):
                v = from_mapping(cls, v, f"robot.{name}")
                s(self, name, v)
            if not isinstance(v, cls):
                raise ValueError(f"robot.{name} must be a table, got {v!r}")
        s(self, "camera_offset", _three("robot.camera_offset", self.camera_offset))
        s(self, "start", _three("robot.start", self.start))
        if self.fixes not in FIX_FRAMES:
            raise ValueError(f"robot.fixes must be one of {', '.join(FIX_FRAMES)}, got {self.fixes!r}")

    def make_path(self, seed: int) -> gr.RobotPath:
        """The path, with ``seed`` for ``random_drive``."""
        fn = ROBOT_PATHS[self.path]
        if self.path == "random_drive":
            return fn(seed, **self.path_params)
        return fn(**self.path_params)


#: ``[camera] calibration`` values that name a built-in camera instead of a file (docs/vision.md).
CAMERA_PRESETS: dict[str, Callable[[], Camera]] = {"paper": Camera.paper, "lab": Camera.lab}
_INTRINSICS = ("fx", "fy", "cx", "cy", "width", "height", "distortion")


@dataclass(frozen=True, eq=False)
class VisionSpec:
    """The robot's camera in the loop (the ``[camera]`` table; docs/vision.md, "Closed loop"): every frame is
    rendered from the truth at its capture time, the tag detected, and the fix delivered ``latency`` s later
    with its own covariance. It replaces the synthetic fix sensor (``[noise] position_*`` or
    ``[robot.camera]``).

    Parameters
    ----------
    calibration : str, optional
        ``"paper"`` or ``"lab"`` (:meth:`Camera.paper`, :meth:`Camera.lab`), or a calibration file (ROS
        ``camera_info`` or OpenCV YAML; a relative path is relative to the scenario file). Exactly one of
        ``calibration`` and ``intrinsics``.
    intrinsics : mapping, optional
        Inline ``fx, fy, cx, cy`` (px), ``width, height`` (px), ``distortion`` (0, 4, 5 or 8 coefficients).
    fps, exposure, read_noise, latency : float, optional
        Hz, s, DN, s: override the calibration's (a file carries none of them: the Camera defaults, 30 Hz,
        4 ms, 2 DN, 30 ms).
    tag_size : float
        m, the tag's black square.
    tag_id : int
    tag_family : str
    refine : str
        The detector's corner refinement (:data:`fovmpc.vision.detect.REFINEMENTS`).
    render : mapping
        :class:`fovmpc.vision.render.RenderOptions` fields (``[camera.render]``: gain, glare, occlusion,
        motion_blur, supersample, …).
    """

    calibration: str | None = None
    intrinsics: Any = None
    fps: float | None = None
    exposure: float | None = None
    read_noise: float | None = None
    latency: float | None = None
    tag_size: float = 0.4
    tag_id: int = 0
    tag_family: str = "tag36h11"
    refine: str = "edges"
    render: Any = field(default_factory=dict)

    def __post_init__(self) -> None:
        s = object.__setattr__
        if (self.calibration is None) == (self.intrinsics is None):
            raise ValueError("camera: give exactly one of calibration (\"paper\", \"lab\" or a file) and intrinsics, "
                             f"got calibration={self.calibration!r}, intrinsics={self.intrinsics!r}")
        if self.calibration is not None:
            if not isinstance(self.calibration, str) or not self.calibration:
                raise ValueError(f"camera.calibration must be \"paper\", \"lab\" or a file name, got {self.calibration!r}")
            if self.calibration in CAMERA_PRESETS:
                base = CAMERA_PRESETS[self.calibration]()
            else:
                base = read_camera(self.calibration)  # one line naming the file and the key when bad
        else:
            if not isinstance(self.intrinsics, Mapping):
                raise ValueError(f"camera.intrinsics must be a table, got {self.intrinsics!r}")
            unknown = sorted(set(self.intrinsics) - set(_INTRINSICS))
            if unknown:
                raise ValueError(f"camera.intrinsics: unknown key(s) {', '.join(map(repr, unknown))}; "
                                 f"known: {', '.join(_INTRINSICS)}")
            missing = [k for k in _INTRINSICS[:6] if k not in self.intrinsics]
            if missing:
                raise ValueError(f"camera.intrinsics.{missing[0]} is required (fx, fy, cx, cy, width, height)")
            try:
                base = Camera(**dict(self.intrinsics))
            except ValueError as exc:
                raise ValueError(f"camera.intrinsics: {str(exc).replace('Camera.', '')}") from None
        over = {}
        for k in ("fps", "exposure", "read_noise", "latency"):
            v = getattr(self, k)
            if v is not None:
                over[k] = nonneg(f"camera.{k}", v) if k != "fps" else positive("camera.fps", v)
                s(self, k, over[k])
        try:
            cam = Camera(**{**base.to_dict(), "distortion": tuple(base.distortion), **over})
        except ValueError as exc:
            raise ValueError(f"camera: {str(exc).replace('Camera.', 'camera.')}") from None
        s(self, "_camera", cam)
        try:
            tag = TagSpec(size=self.tag_size, tag_id=self.tag_id, family=self.tag_family)
        except ValueError as exc:
            msg = str(exc).replace("TagSpec.size", "camera.tag_size").replace("TagSpec.tag_id", "camera.tag_id")
            raise ValueError(msg.replace("TagSpec.family", "camera.tag_family")) from None
        s(self, "_tag", tag)
        if self.refine not in REFINEMENTS:
            raise ValueError(f"camera.refine must be one of {', '.join(REFINEMENTS)}, got {self.refine!r}")
        if isinstance(self.render, RenderOptions):
            opts = self.render
        else:
            if not isinstance(self.render, Mapping):
                raise ValueError(f"camera.render must be a table, got {self.render!r}")
            try:
                opts = from_mapping(RenderOptions, self.render, "camera.render")
            except (TypeError, ValueError) as exc:
                raise ValueError(f"camera.render: {str(exc).replace('RenderOptions.', '')}") from None
        s(self, "_options", opts)

    def camera(self, mount_offset: Any = (0.0, 0.0, 0.0)) -> Camera:
        """The camera, mounted at ``mount_offset`` (3,) m in the robot's frame (the ``[robot] camera_offset``)."""
        return dataclasses.replace(self._camera, mount_offset=tuple(mount_offset))  # type: ignore[attr-defined]

    @property
    def tag(self) -> TagSpec:
        """The tag (size, id, family)."""
        return self._tag  # type: ignore[attr-defined]

    @property
    def render_options(self) -> RenderOptions:
        """The renderer's options."""
        return self._options  # type: ignore[attr-defined]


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
    rotorpy : RotorPySpec
        RotorPy's physics step and first trial step (RotorPy plant only).
    robot : RobotSpec or None
        A ground robot that drives (None: the paper's robot, standing at the origin).
    camera : VisionSpec or None
        The camera in the loop (``[camera]``): rendered frames and detected fixes replace the synthetic
        fixes (None: ``[noise]``'s or ``[robot.camera]``'s).
    """

    plant: str = "linear"
    initial: InitialSpec = field(default_factory=InitialSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    pushes: tuple[PushSpec, ...] = ()
    realtime: RealtimeSpec = field(default_factory=RealtimeSpec)
    rotorpy: RotorPySpec = field(default_factory=RotorPySpec)
    robot: RobotSpec | None = None
    camera: VisionSpec | None = None

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        for name, cls in (("initial", InitialSpec), ("noise", NoiseSpec), ("disturbance", DisturbanceSpec),
                          ("realtime", RealtimeSpec), ("rotorpy", RotorPySpec)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        pushes = tuple(self.pushes)
        for k, p in enumerate(pushes):
            if not isinstance(p, PushSpec):
                raise ValueError(f"pushes[{k}] must be a PushSpec, got {p!r}")
        object.__setattr__(self, "pushes", tuple(sorted(pushes, key=lambda q: q.time)))
        if self.plant == "rotorpy" and self.rotorpy.physics_dt > 1.0 / self.realtime.rate_hz:
            raise ValueError(f"rotorpy.physics_dt must be ≤ 1/realtime.rate_hz = {1.0 / self.realtime.rate_hz:g} s "
                             f"(the simulator node's step), got {self.rotorpy.physics_dt!r}")
        if self.robot is not None:
            if not isinstance(self.robot, RobotSpec):
                raise ValueError(f"robot must be a RobotSpec, got {self.robot!r}")
            if self.plant == "model":
                raise ValueError("robot: the model plant (Sec. IV) has no world to drive in; use plant = 'linear' "
                                 "or 'rotorpy', got plant='model'")
            for k, p in enumerate(pushes):
                if p.face is not None:
                    raise ValueError(f"pushes[{k}].face: a hand push aims at a field of view that stands still; "
                                     f"with a [robot] use delta_v, got face={p.face!r}")
        if self.camera is not None:
            if not isinstance(self.camera, VisionSpec):
                raise ValueError(f"camera must be a VisionSpec, got {self.camera!r}")
            if self.plant == "model":
                raise ValueError("camera: the model plant (Sec. IV) feeds back its noisy state, it has no vehicle to "
                                 "film; use plant = 'linear' or 'rotorpy', got plant='model'")
            if self.robot is not None and self.robot.fixes != "camera":
                raise ValueError("camera: with a [robot] the camera's fixes are camera-frame; set robot.fixes = "
                                 f"\"camera\", got robot.fixes={self.robot.fixes!r}")
