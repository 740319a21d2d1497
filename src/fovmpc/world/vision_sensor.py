"""The camera in the loop: frames rendered from the truth, the tag detected, fixes delivered after the latency.

:class:`VisionSensor` is what :func:`fovmpc.world.build.build_world` makes of a ``[camera]`` table
(:class:`~fovmpc.world.spec.VisionSpec`). Frames fall on the grid ``k / fps``: frame ``k`` is taken at the first
control step at or after ``k / fps`` (its capture time is that step's time, the truth it shows is the state the
sensors see), rendered (:class:`fovmpc.vision.render.Renderer`), and searched for the tag
(:class:`fovmpc.vision.detect.TagDetector`, the planar ambiguity resolved with the vehicle's attitude, as the
IMU would give it). A fix becomes a :class:`~fovmpc.sensors.base.PositionFix` of the vehicle's centre (the
tag's centre minus its mounting below the centre of mass, turned by the attitude), stamped with the capture
time, carrying the detector's covariance, and is delivered ``camera.latency`` s later — the same path as the
synthetic camera of the moving robot (:class:`fovmpc.sensors.camera.CameraSensor`): camera-frame fixes that the
controller maps into the world with the robot's pose at their capture time, or, with the camera standing at the
origin (no ``[robot]``), world-frame fixes (the two frames coincide there, docs/vision.md "Frames").

Per control step the sensor keeps what it did (:attr:`VisionSensor.step`): frames taken, fixes found, the
latency and the error of the fix it delivered, and the wall time of rendering and detection; the run's log
records them (:mod:`fovmpc.runs.log`, the ``vision_*`` keys).
"""

from __future__ import annotations

import math
import time as _time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..sensors.base import PositionFix
from ..vehicle.base import VehicleState
from ..vehicle.ground_robot import RobotState
from ..vision.detect import TagDetector, TagFix
from ..vision.render import Renderer, camera_frame_state
from .spec import VisionSpec

F = NDArray[np.float64]

__all__ = ["FrameClock", "Shot", "VisionSensor", "VisionStep", "robot_pose"]


def robot_pose(robot: RobotState | None) -> tuple[tuple[float, float, float], dict[str, Any]]:
    """``(x, y, heading)`` (m, m, rad) of the robot carrying the camera and its motion as keyword arguments
    of :func:`~fovmpc.vision.render.camera_frame_state` (``robot_velocity`` m/s, ``robot_yaw_rate`` rad/s);
    the origin at rest without a robot."""
    if robot is None:
        return (0.0, 0.0, 0.0), {}
    h = float(robot.heading)
    return ((float(robot.position[0]), float(robot.position[1]), h),
            {"robot_velocity": (robot.speed * math.cos(h), robot.speed * math.sin(h), 0.0),
             "robot_yaw_rate": float(robot.turn_rate)})


class FrameClock:
    """The camera's frame grid: frame ``k`` is taken at the first call of :meth:`due` at or after ``k / fps``.

    Parameters
    ----------
    fps : float
        Hz, > 0.
    """

    def __init__(self, fps: float) -> None:
        if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
            raise ValueError(f"FrameClock.fps must be a positive number of Hz, got {fps!r}")
        self.fps = float(fps)
        self.next = 0
        """The index of the next frame."""

    def due(self, t: float) -> bool:
        """Whether a frame is due at ``t`` s; a due frame is counted as taken (the next call before
        ``(k + 1) / fps`` says False; frames skipped by a late caller are not taken)."""
        fps = self.fps
        k = int(math.floor(t * fps + 1e-9 * fps))
        if k < self.next:
            return False
        self.next = k + 1
        return True


@dataclass(frozen=True)
class Shot:
    """One frame taken by :meth:`VisionSensor.shoot`.

    Attributes
    ----------
    image : ndarray, shape (height, width), uint8
    fix : PositionFix or None
        The vehicle's centre (m) with the detector's covariance (m²), stamped with the capture time.
    detection : TagFix or None
        The detection (corners, px).
    error_m : float
        m, the fix's distance to the true centre in the camera frame (NaN without a fix).
    """

    image: NDArray[np.uint8]
    fix: PositionFix | None
    detection: TagFix | None
    error_m: float


@dataclass
class VisionStep:
    """What the camera did in one control step.

    Attributes
    ----------
    frames : int
        Frames taken (0 or 1 at frame rates below the control rate).
    fixes : int
        Of those, frames that gave a fix.
    latency_s : float
        s, delivery time minus capture time of the fix delivered this step (NaN: none).
    error_m : float
        m, distance of that fix to the vehicle's true centre at its capture time, in the fix's frame (NaN).
    seconds : float
        s, wall time of rendering and detection this step.
    """

    frames: int = 0
    fixes: int = 0
    latency_s: float = math.nan
    error_m: float = math.nan
    seconds: float = 0.0


class VisionSensor:
    """Rendered frames → detected fixes of the quadrotor (see the module docstring).

    Parameters
    ----------
    spec : VisionSpec
    mount_offset : array_like, shape (3,)
        m, the camera's origin in the robot's frame (``[robot] camera_offset``; zeros at the origin).
    moving : bool
        The camera rides on a driving robot: camera-frame fixes (else world-frame).
    seed : int
        Seeds the renderer's sky and the frames' noise.
    """

    def __init__(self, spec: VisionSpec, mount_offset: F | tuple[float, float, float] = (0.0, 0.0, 0.0),
                 moving: bool = False, seed: int = 0) -> None:
        if not isinstance(spec, VisionSpec):
            raise ValueError(f"VisionSensor.spec must be a VisionSpec, got {spec!r}")
        self.spec = spec
        self.camera = spec.camera(mount_offset)
        self.renderer = Renderer(self.camera, spec.tag, options=spec.render_options, seed=seed)
        self.detector = TagDetector(self.camera, spec.tag, refine=spec.refine)
        self.frame = "camera" if moving else "world"
        self._tag_offset = np.array([0.0, 0.0, -self.renderer.vehicle.belly_depth])
        self._seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Restart the frame clock, the delivery queue, the frames' noise and the counts."""
        self._rng = np.random.default_rng([self._seed, 2])
        self.clock = FrameClock(self.camera.fps)
        self._queue: deque[tuple[float, PositionFix, float]] = deque()  # (due, fix, error)
        self.detector.stats = type(self.detector.stats)()
        self.step = VisionStep()

    def measure(self, vehicle: VehicleState, robot: RobotState | None = None) -> PositionFix | None:
        """Take the frame due at ``vehicle.time`` (if one is) and deliver the newest fix whose latency passed.

        Parameters
        ----------
        vehicle : VehicleState
            The quadrotor's true state now (W).
        robot : RobotState, optional
            The robot carrying the camera now (None: the camera at the origin, heading 0).

        Returns
        -------
        PositionFix or None
            The vehicle's centre in :attr:`frame` (m), its capture ``time``, the detector's ``covariance``.
        """
        cam = self.camera
        t = float(vehicle.time)
        step = self.step = VisionStep()
        if self.frame_due(t):
            c0 = _time.perf_counter()
            fix, err = self.take(vehicle, robot)
            step.seconds = _time.perf_counter() - c0
            step.frames = 1
            if fix is not None:
                step.fixes = 1
                self._queue.append((t + cam.latency, fix, err))
        out = None
        q = self._queue
        while q and q[0][0] <= t + 1e-9:
            _, out, err = q.popleft()
            step.latency_s = t - out.time
            step.error_m = err
        return out

    def frame_due(self, t: float) -> bool:
        """Whether a frame is due at ``t`` s (:meth:`FrameClock.due`)."""
        return self.clock.due(t)

    def take(self, vehicle: VehicleState, robot: RobotState | None = None) -> tuple[PositionFix | None, float]:
        """Take one frame now: render it from the truth and detect the tag (no frame clock, no latency).

        A subclass may take the frame elsewhere (the real-time simulator asks the camera node over the bus,
        :class:`fovmpc.realtime.camera_node.RemoteVision`); :meth:`measure` keeps the frame clock and the
        delivery queue.

        Parameters
        ----------
        vehicle : VehicleState
            The quadrotor's true state (W) at the capture time ``vehicle.time``.
        robot : RobotState, optional
            The robot carrying the camera (None: the camera at the origin, heading 0).

        Returns
        -------
        fix : PositionFix or None
            The vehicle's centre in :attr:`frame` (m), stamped ``vehicle.time``, with the detector's covariance.
        error_m : float
            m, distance of the fix to the true centre in the camera frame (NaN without a fix).
        """
        pose, motion = robot_pose(robot)
        shot = self.shoot(float(vehicle.time), vehicle.position, vehicle.velocity, vehicle.rotation, pose, **motion)
        return shot.fix, shot.error_m

    def shoot(self, t: float, position: F, velocity: F, rotation: F,
              pose: tuple[float, float, float] = (0.0, 0.0, 0.0), robot_velocity: Any = (0.0, 0.0, 0.0),
              robot_yaw_rate: float = 0.0) -> Shot:
        """Render the frame of a true state captured at ``t`` s and detect the tag in it.

        Parameters
        ----------
        t : float
            s, capture time.
        position, velocity : ndarray, shape (3,)
            m, m/s, the vehicle's centre in W.
        rotation : ndarray, shape (3, 3)
            Body → W.
        pose : tuple of float
            ``(x, y, heading)`` m, m, rad of the robot carrying the camera (the origin without one).
        robot_velocity : array_like, shape (3,)
            m/s, W; ``robot_yaw_rate`` rad/s: the camera's motion (:func:`robot_pose`).

        Returns
        -------
        Shot
        """
        c, v_c, r_cb = camera_frame_state(self.camera, position, velocity, rotation, pose,
                                          robot_velocity=robot_velocity, robot_yaw_rate=robot_yaw_rate)
        image = self.render(c, r_cb, v_c, t)
        fix, det = self.locate(image, t, r_cb)
        return Shot(image, fix, det, math.nan if fix is None else float(np.linalg.norm(fix.position - c)))

    def render(self, position_c: F, rotation_cb: F, velocity_c: F, t: float) -> NDArray[np.uint8]:
        """The frame of the vehicle at ``position_c`` (3,) m, attitude ``rotation_cb`` (3, 3) (body → camera),
        velocity ``velocity_c`` (3,) m/s, all in the camera frame, captured at ``t`` s: uint8 image
        (height, width), with the sensor's seeded noise (each call advances it)."""
        return self.renderer.render_camera(position_c, rotation_cb, velocity_c, time=t, rng=self._rng).image

    def locate(self, image: NDArray[np.uint8], t: float,
               rotation_cb: F | None = None) -> tuple[PositionFix | None, TagFix | None]:
        """Detect the tag in ``image`` (captured at ``t`` s) and place the vehicle's centre.

        Parameters
        ----------
        image : ndarray, shape (height, width) or (height, width, 3), uint8
            The camera's size.
        t : float
            s, capture time (the fix's stamp).
        rotation_cb : ndarray, shape (3, 3), optional
            Body → camera from the IMU (resolves the planar ambiguity, turns the tag's mounting offset);
            None: the detection's own rotation.

        Returns
        -------
        fix : PositionFix or None
            The vehicle's centre in :attr:`frame`, m, with the detector's covariance (m²).
        detection : TagFix or None
            The detection it came from (corners, px).

        Raises
        ------
        ValueError
            ``image`` has the wrong size or type (:meth:`fovmpc.vision.detect.TagDetector.detect`).
        """
        fixes = self.detector.detect(image, t, rotation_cb)
        if not fixes:
            return None, None
        f = fixes[0]  # one tag id is accepted; several of it are refused by the detector
        body = f.body_position(self._tag_offset, rotation_cb)
        return PositionFix(time=float(t), position=body, covariance=f.covariance, frame=self.frame), f

    @property
    def stats(self) -> dict[str, object]:
        """The detector's counts (frames, fixes, rejections by reason)."""
        return self.detector.stats.to_dict()
