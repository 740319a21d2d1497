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

import numpy as np
from numpy.typing import NDArray

from ..sensors.base import PositionFix
from ..vehicle.base import VehicleState
from ..vehicle.ground_robot import RobotState
from ..vision.detect import TagDetector
from ..vision.render import Renderer, camera_frame_state
from .spec import VisionSpec

F = NDArray[np.float64]

__all__ = ["VisionSensor", "VisionStep"]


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
        self._next = 0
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
        k = int(math.floor(t * cam.fps + 1e-9 * cam.fps))
        if k >= self._next:
            self._next = k + 1
            c0 = _time.perf_counter()
            if robot is None:
                pose, motion = (0.0, 0.0, 0.0), {}
            else:
                h = float(robot.heading)
                pose = (float(robot.position[0]), float(robot.position[1]), h)
                motion = {"robot_velocity": (robot.speed * math.cos(h), robot.speed * math.sin(h), 0.0),
                          "robot_yaw_rate": float(robot.turn_rate)}
            c, v_c, r_cb = camera_frame_state(cam, vehicle.position, vehicle.velocity, vehicle.rotation, pose,
                                              **motion)
            frame = self.renderer.render_camera(c, r_cb, v_c, time=t, rng=self._rng)
            fixes = self.detector.detect(frame.image, t, r_cb)
            step.seconds = _time.perf_counter() - c0
            step.frames = 1
            if fixes:
                f = fixes[0]  # one tag id is accepted; several of it are refused by the detector
                body = f.body_position(self._tag_offset, r_cb)
                step.fixes = 1
                fix = PositionFix(time=t, position=body, covariance=f.covariance, frame=self.frame)
                self._queue.append((t + cam.latency, fix, float(np.linalg.norm(body - c))))
        out = None
        q = self._queue
        while q and q[0][0] <= t + 1e-9:
            _, out, err = q.popleft()
            step.latency_s = t - out.time
            step.error_m = err
        return out

    @property
    def stats(self) -> dict[str, object]:
        """The detector's counts (frames, fixes, rejections by reason)."""
        return self.detector.stats.to_dict()
