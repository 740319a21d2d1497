"""The one builder: a :class:`~fovmpc.world.spec.WorldSpec` and a seed → the objects of a run.

:func:`build_world` returns a :class:`World`: the plant (model, linear or RotorPy, with its disturbances
attached), the position and IMU sensors, the push schedule, the initial state and the child seeds. Every way
of running (``fovmpc run``, ``repro``, the Monte Carlo, the real-time simulator node) builds its world here,
so the same scenario and seed give the same plant, noise, disturbances and pushes everywhere.

Seeds: the run's seed ``s`` is split into children (:func:`seeds_for`): the initial-state draw, the plant
(its disturbances; on the model plant its noise and disturbance stream), the position fixes, the IMU, and for a
driving ground robot (``[robot]``) its path (``random_drive``), its odometry noise and its camera. The first four
are a prefix of the seven, so a world without a robot draws exactly what it drew before robots existed.

With a ``[robot]`` the robot (:class:`~fovmpc.world.robot.RobotWorld`) is simulated beside the plant: the initial
position and velocity of ``[initial]`` are read in the camera frame at ``t = 0`` and mapped into the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import boolean, positive
from ..checks import seed as check_seed
from ..config import FieldOfView, MPCConfig
from ..model import POS, VEL
from ..sensors.models import ImuSensor, PositionSensor
from ..vehicle.base import GRAVITY
from ..vehicle.ground_robot import rotation_z
from .model_plant import ModelPlant, random_initial_state
from .pushes import PushSchedule
from .robot import RobotWorld
from .spec import DisturbanceSpec, WorldSpec
from .vision_sensor import VisionSensor

F = NDArray[np.float64]

__all__ = ["World", "WorldSeeds", "build_world", "disturbance_models", "initial_state", "seeds_for", "vision_sensor"]


def seeds_for(seed: int, n: int = 4) -> list[int]:
    """``n`` independent child seeds of ``seed`` (``numpy.random.SeedSequence``; a prefix of ``n + 1``'s)."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n)]


@dataclass(frozen=True)
class WorldSeeds:
    """The child seeds of one run (:func:`seeds_for`): initial-state draw, plant, position fixes, IMU, the
    ground robot's path, odometry noise and camera, and the rendered camera's (``[camera]``)."""

    initial: int
    plant: int
    position: int
    imu: int
    robot_path: int = 0
    robot_odometry: int = 0
    robot_camera: int = 0
    vision: int = 0

    @classmethod
    def of(cls, seed: int) -> WorldSeeds:
        """The children of the run seed ``seed``."""
        return cls(*seeds_for(seed, 8))


def initial_state(spec: WorldSpec, mpc: MPCConfig, seed: int) -> tuple[F, F]:
    """The initial position (m) and velocity (m/s) of a run with ``seed``: as given (``mpc.reference`` when no
    position is given), or drawn (docs/design.md §1) from the run's first child seed when ``initial.random``."""
    cfg = mpc
    if spec.initial.random:
        x0 = random_initial_state(cfg, np.random.default_rng(WorldSeeds.of(seed).initial))
        return x0[POS] + cfg.reference, x0[VEL]
    p0 = cfg.reference if spec.initial.position is None else spec.initial.position
    return np.array(p0, dtype=float), np.array(spec.initial.velocity, dtype=float)


def disturbance_models(d: DisturbanceSpec, seed: int, default_period: float) -> tuple[Any, Any]:
    """The acceleration and wind models of ``d`` (``None`` where there is none).

    Parameters
    ----------
    d : DisturbanceSpec
    seed : int
        Seeds the uniform draws (``seed``) and the Dryden gusts (``seed + 1``).
    default_period : float
        s, the uniform draws' hold time when ``d.uniform_period`` is not given (the MPC model step).

    Returns
    -------
    accel : AccelerationModel or None
    wind : WindModel or None
        Dryden gusts are swept at the mean wind speed (at least 1 m/s).
    """
    from ..vehicle import disturbances as dist

    terms: list[Any] = []
    if np.any(np.asarray(d.constant_accel) != 0.0):
        terms.append(dist.ConstantAcceleration(d.constant_accel))
    if d.uniform_accel > 0:
        u = float(d.uniform_accel)
        period = d.uniform_period if d.uniform_period is not None else default_period
        terms.append(dist.UniformAcceleration((-u,) * 3, (u,) * 3, period, seed))
    accel = dist.AccelerationSum(tuple(terms)) if terms else None
    wind_model: Any = None
    if np.any(np.asarray(d.gust_sigma) > 0.0):
        airspeed = max(float(np.linalg.norm(d.wind)), 1.0)
        wind_model = dist.DrydenGust(sigma=d.gust_sigma, length_scale=d.gust_length_scale, airspeed=airspeed,
                                     seed=seed + 1, mean=d.wind)
    elif np.any(np.asarray(d.wind) != 0.0):
        wind_model = dist.ConstantWind(d.wind)
    return accel, wind_model


@dataclass(frozen=True, eq=False)
class World:
    """The objects of one run, built by :func:`build_world`.

    Attributes
    ----------
    spec : WorldSpec
    fov : FieldOfView
        The controller's field of view (hand pushes aim at it; camera fixes need it).
    plant : ModelPlant, LinearPlant or RotorPyPlant
        Reset to the initial state, disturbances attached.
    position_sensor : PositionSensor or None
        None on the model plant (it feeds back its noisy state).
    imu_sensor : ImuSensor or None
    pushes : PushSchedule
    initial_position, initial_velocity : ndarray, shape (3,)
        m and m/s, world frame.
    seeds : WorldSeeds
    robot : RobotWorld or None
        The driving ground robot (None: the camera stands at the origin).
    vision : VisionSensor or None
        The camera in the loop (``[camera]``): its fixes replace the position sensor's.
    """

    spec: WorldSpec
    fov: FieldOfView
    plant: Any
    position_sensor: PositionSensor | None
    imu_sensor: ImuSensor | None
    pushes: PushSchedule
    initial_position: F
    initial_velocity: F
    seeds: WorldSeeds
    robot: RobotWorld | None = None
    vision: VisionSensor | None = None

    def begin_step(self, t: float, dt: float, state: Any = None) -> Any:
        """Apply the pushes of the step ``[t, t + dt)`` and return the plant's state after them.

        ``state``: the plant's state now, when the caller already has it (the loop read it after the last
        step); it is returned as it is when no push acts, instead of reading the plant again."""
        if self.pushes.apply(self.plant, t, dt) or state is None:
            return self.plant.state()
        return state

    def sense(self, state: Any) -> tuple[Any, Any]:
        """The position fix (or None) and the IMU reading of ``state`` (vehicle plants).

        With a robot whose fixes are camera-frame, the fix comes from its camera (and ``[noise] dropouts``
        still remove fixes in their windows)."""
        if self.position_sensor is None or self.imu_sensor is None:
            raise ValueError("World.sense: the model plant has no sensors (use plant.sense())")
        if self.vision is not None:
            fix = self.vision.measure(state, None if self.robot is None else self.robot.state())
            t = float(state.time)
            if fix is not None and any(t0 <= t < t1 for t0, t1 in self.spec.noise.dropouts):
                fix = None
            return fix, self.imu_sensor.measure(state)
        if self.robot is not None and self.robot.camera is not None:
            fix = self.robot.camera_fix(state)
            t = float(state.time)
            if fix is not None and any(t0 <= t < t1 for t0, t1 in self.spec.noise.dropouts):
                fix = None
            return fix, self.imu_sensor.measure(state)
        return self.position_sensor.measure(state), self.imu_sensor.measure(state)

    def robot_reading(self) -> Any:
        """The robot's reading now (:class:`~fovmpc.sensors.base.RobotReading`), or None without a robot."""
        return None if self.robot is None else self.robot.reading()

    def end_step(self, dt: float) -> None:
        """After the plant's step of ``dt`` s: the robot drives the same ``dt``."""
        if self.robot is not None:
            self.robot.step(dt)


def vision_sensor(spec: WorldSpec, seed: int, cls: type[VisionSensor] = VisionSensor, **kwargs: Any) -> Any:
    """The camera in the loop of ``spec``'s ``[camera]`` table for the run seed ``seed``, as :func:`build_world`
    makes it (the robot's camera offset, the seed's vision stream), or None without one.

    ``cls`` and ``kwargs``: a subclass of :class:`VisionSensor` and its further arguments (the camera node's
    frames taken over the bus, :class:`fovmpc.realtime.sim_node.RemoteVision`).
    """
    if spec.camera is None:
        return None
    offset = spec.robot.camera_offset if spec.robot is not None else (0.0, 0.0, 0.0)
    return cls(spec.camera, offset, moving=spec.robot is not None, seed=WorldSeeds.of(seed).vision, **kwargs)


def build_world(
    spec: WorldSpec,
    mpc: MPCConfig,
    seed: int,
    *,
    g: float = GRAVITY,
    publish_plan: bool = False,
    realtime: bool = False,
) -> World:
    """Build the world of a run.

    The world takes what it uses of the controller's settings as plain values, so that it does not depend
    on the controller (:meth:`fovmpc.runs.scenario.Scenario.build_world` passes a scenario's).

    Parameters
    ----------
    spec : WorldSpec
    mpc : MPCConfig
        The MPC the run flies: its field of view (pushes aim at it, camera fixes need it), reference
        (the initial position's default), model step (the model plant's step, the uniform draws' hold
        time), horizon (the robot's published plan).
    seed : int
        The run's seed (split by :func:`seeds_for`).
    g : float
        m/s², gravity of the linear plant (the controller's ``limits.g``).
    publish_plan : bool
        A driving robot sends its plan with each reading (the controller predicts with ``plan``).
    realtime : bool
        Build for the real-time simulator node: RotorPy whatever ``spec.plant`` says (the node flies
        RotorPy), with ``[rotorpy]``'s physics step, ``[realtime]``'s aerodynamics, initial yaw and camera-FOV fixes.

    Raises
    ------
    TypeError
        ``mpc`` is not an :class:`~fovmpc.config.MPCConfig`.
    ValueError
        A bad seed, ``g`` or ``publish_plan``, or ``realtime`` with the model plant's state noise
        (``noise.state_uniform``).
    """
    if not isinstance(mpc, MPCConfig):
        raise TypeError(f"build_world: mpc must be an MPCConfig, got {type(mpc).__name__}")
    seed = check_seed("seed", seed)
    g = positive("g", g)
    publish_plan = boolean("publish_plan", publish_plan)
    seeds = WorldSeeds.of(seed)
    cfg = mpc
    p0, v0 = initial_state(spec, mpc, seed)
    robot = None
    if spec.robot is not None:
        robot = RobotWorld(spec.robot, cfg.fov, cfg.reference, cfg.horizon, cfg.dt, publish_plan,
                           seeds.robot_path, seeds.robot_odometry, seeds.robot_camera)
        R0 = rotation_z(robot.state().heading)
        p0, v0 = robot.to_world(p0), R0 @ v0  # [initial] is in the camera frame at t = 0; the robot is at rest
    pushes = PushSchedule(spec.pushes, cfg.fov)
    n, rt = spec.noise, spec.realtime
    if realtime and n.state_uniform > 0:
        raise ValueError(f"noise.state_uniform acts on the model plant only; the simulator node flies RotorPy, "
                         f"got {n.state_uniform!r}")
    if spec.plant == "model" and not realtime:
        x0 = np.zeros(9)
        x0[POS] = p0 - cfg.reference
        x0[VEL] = v0
        plant: Any = ModelPlant(cfg, seeds.plant, noise=n.state_uniform, disturbance=spec.disturbance.uniform_accel,
                                x0=x0)
        return World(spec, cfg.fov, plant, None, None, pushes, p0, v0, seeds)
    accel, wind = disturbance_models(spec.disturbance, seeds.plant, cfg.dt)
    if spec.plant == "linear" and not realtime:
        from ..vehicle.linear_plant import LinearPlant

        plant = LinearPlant(disturbance=accel, g=g)
        plant.reset(p0, v0, 0.0)
    else:
        from ..vehicle.rotorpy_plant import RotorPyPlant

        rp = spec.rotorpy
        if realtime:
            if rp.physics_dt > 1.0 / rt.rate_hz:
                raise ValueError(f"rotorpy.physics_dt must be ≤ 1/realtime.rate_hz = {1.0 / rt.rate_hz:g} s (the "
                                 f"simulator node's step), got {rp.physics_dt!r}")
            plant = RotorPyPlant(wind=wind, disturbance=accel, physics_dt=rp.physics_dt, aero=rt.aero,
                                 initial_step=rp.initial_step, method=rp.method)
            plant.reset(p0, v0, rt.initial_yaw)
        else:
            plant = RotorPyPlant(wind=wind, disturbance=accel, physics_dt=rp.physics_dt, initial_step=rp.initial_step,
                                 method=rp.method)
            plant.reset(p0, v0, 0.0)
    fov = cfg.fov if (realtime and rt.camera_fov) else None
    pos = PositionSensor(std=n.position_std, rate_hz=n.position_rate_hz, dropouts=n.dropouts, seed=seeds.position,
                         fov=fov)
    imu = ImuSensor(accel_std=n.accel_std, gyro_std=n.gyro_std, accel_bias=n.accel_bias,
                    attitude_std=n.attitude_std, seed=seeds.imu)
    vision = vision_sensor(spec, seed)
    return World(spec, cfg.fov, plant, pos, imu, pushes, p0, v0, seeds, robot, vision)
