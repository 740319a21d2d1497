"""The driving ground robot of a run, simulated beside the plant (docs/design.md §6).

:class:`RobotWorld` is what :func:`fovmpc.world.build.build_world` makes of a ``[robot]`` table: the unicycle
(:class:`~fovmpc.vehicle.ground_robot.GroundRobot`) on its path, the readings it sends the controller (its
odometry with noise, and its plan when the controller predicts with ``plan``), and — with ``fixes = "camera"`` —
its camera as the position sensor. The quadrotor's plant does not change: the robot only moves the camera,
hence the field of view and the reference.

Seeds: the path (``random_drive``), the odometry noise and the camera each have their own child seed of the
run (:class:`fovmpc.world.build.WorldSeeds`), so adding a robot does not change the plant's, the fixes' or the
IMU's streams.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..config import FieldOfView
from ..sensors.base import PositionFix, RobotReading
from ..sensors.camera import CameraSensor, camera_frame
from ..vehicle.base import VehicleState
from ..vehicle.ground_robot import GroundRobot, RobotState, rotation_z
from .spec import RobotSpec

F = NDArray[np.float64]

__all__ = ["RobotWorld"]


class RobotWorld:
    """The ground robot of one run.

    Parameters
    ----------
    spec : RobotSpec
    fov : FieldOfView
        The camera's field of view (camera frame).
    c_ref : array_like, shape (3,)
        m, the reference in the camera frame (for :meth:`reference_position`).
    horizon : int
        N, the length of a published plan.
    model_dt : float
        s, the plan's stage (the MPC's ``dT``).
    publish_plan : bool
        Send the robot's plan with each reading (the controller predicts with ``plan``).
    path_seed, odometry_seed, camera_seed : int
        Child seeds of the run.
    """

    def __init__(self, spec: RobotSpec, fov: FieldOfView, c_ref: NDArray[np.float64], horizon: int, model_dt: float,
                 publish_plan: bool, path_seed: int, odometry_seed: int, camera_seed: int) -> None:
        self.spec = spec
        self.c_ref = np.asarray(c_ref, dtype=float)
        self.robot = GroundRobot(spec.make_path(path_seed), spec.limits, spec.camera_offset, spec.start)
        self.horizon = int(horizon)
        self.model_dt = float(model_dt)
        self.publish_plan = bool(publish_plan)
        self._odometry_seed = int(odometry_seed)
        n = spec.odometry
        self._odometry_std = np.array([n.heading_std, n.speed_std, n.turn_rate_std, n.accel_std])
        cam = spec.camera
        self.camera: CameraSensor | None = None
        if spec.fixes == "camera":
            self.camera = CameraSensor(fov=fov, std=cam.std, std_per_m=cam.std_per_m, rate_hz=cam.rate_hz,
                                       latency=cam.latency, dropout_probability=cam.dropout_probability,
                                       seed=camera_seed)
        self.reset()

    def reset(self) -> None:
        """Back to ``t = 0``: the robot at its start pose, the noise streams restarted."""
        self.robot.reset()
        self._rng = np.random.default_rng(self._odometry_seed)
        if self.camera is not None:
            self.camera.reset()

    # ------------------------------------------------------------------ truth
    def state(self) -> RobotState:
        """The robot now."""
        return self.robot.state()

    def camera_position(self) -> F:
        """m, the camera's origin ``p_c`` in the world now, shape (3,)."""
        return self.robot.camera_position()

    def poses(self) -> tuple[RobotState, F, F]:
        """The robot now, the camera's origin ``p_c`` (3,) m and the true reference ``p_ref`` (3,) m in the world
        (one state and one rotation for the three: what a run logs per step)."""
        st = self.robot.state()
        R = rotation_z(st.heading)
        p_c = st.position + R @ self.robot.camera_offset
        return st, p_c, p_c + R @ self.c_ref

    def reference_position(self) -> F:
        """m, the true moving reference ``p_ref = p_c + R_z(θ) c_ref`` now, shape (3,)."""
        st = self.robot.state()
        return self.robot.camera_position(st) + rotation_z(st.heading) @ self.c_ref

    def to_world(self, c: NDArray[np.float64]) -> F:
        """m, a camera-frame point ``c`` (3,) in the world now: ``p_c + R_z(θ) c``."""
        st = self.robot.state()
        return self.robot.camera_position(st) + rotation_z(st.heading) @ np.asarray(c, dtype=float)

    def camera_frame(self, position: NDArray[np.float64]) -> F:
        """m, world positions (…, 3) seen from the camera now, ``R_z(θ)ᵀ (p − p_c)``."""
        st = self.robot.state()
        return camera_frame(position, self.robot.camera_position(st), st.heading)

    # ------------------------------------------------------------------ what the controller gets
    def reading(self) -> RobotReading:
        """The robot's report now: its odometry with the configured noise, and its plan when published."""
        st = self.robot.state()
        # one draw of six: the same stream as two (position) then four (heading, speed, turn rate, acceleration)
        z = self._rng.standard_normal(6)
        dxy = z[:2] * self.spec.odometry.position_std
        n0, n1, n2, n3 = (z[2:] * self._odometry_std).tolist()
        heads = accs = None
        if self.publish_plan:
            _, heads, accs = self.robot.plan(self.horizon, self.model_dt)
        return RobotReading(
            time=st.time,
            position=st.position + np.array([dxy[0], dxy[1], 0.0]),
            heading=st.heading + n0,
            speed=st.speed + n1,
            turn_rate=st.turn_rate + n2,
            accel=st.accel + n3,
            camera_offset=self.robot.camera_offset.copy(),
            plan_headings=heads,
            plan_accelerations=accs,
        )

    def camera_fix(self, vehicle: VehicleState) -> PositionFix | None:
        """The camera's fix of ``vehicle`` (camera frame; None between frames, when lost, or outside the view)."""
        if self.camera is None:
            raise ValueError("RobotWorld.camera_fix: the robot's fixes are world-frame (robot.fixes = 'world')")
        st = self.robot.state()
        return self.camera.measure(vehicle, st, self.robot.camera_position(st))

    # ------------------------------------------------------------------ time
    def step(self, dt: float) -> RobotState:
        """Drive ``dt`` s along the path."""
        return self.robot.step(dt)
