"""The RotorPy simulator as an LCM node, paced in real time.

Step ``k`` is released at ``t0 + k·T`` on the monotonic clock (absolute deadlines); simulated time is
``k·T``, so simulated and wall time never drift apart. At each release:

1. the plant's state at ``k·T`` (computed during step ``k − 1``) is measured and the fix and IMU sample are
   published at once, stamped ``t0 + k·T`` (their measurement instant);
2. the newest command received so far is latched (before the first one: level attitude, hover thrust);
   the true state is published on ``FOVMPC_TRUTH``;
3. the plant is advanced to ``(k + 1)·T`` with the latched command (zero-order hold).

After an overrun the releases already past are skipped and the plant catches up with the held command, so
simulated time stays equal to wall time since ``t0``.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass


from ..config import FieldOfView, MPCConfig
from ..sensors.models import ImuSensor, PositionSensor
from ..vehicle.disturbances import PushSchedule
from ..vehicle.attitude import euler_zyx
from ..vehicle.base import GRAVITY, AttitudeCommand
from . import messages as msgs
from .clock import Ticker
from .fovmpc_lcm import attitude_command_t, sim_truth_t
from .settings import SimConfig
from .transport import Bus

__all__ = ["SimNode", "SimNodeStats", "build_plant"]


@dataclass(frozen=True)
class SimNodeStats:
    """What a simulator node did.

    Attributes
    ----------
    steps : int
        Releases run.
    deadline_misses : int
        Steps that ended after the next release, plus skipped releases.
    commands : int
        Commands received.
    rejected_commands : int
        Commands with a non-finite field (ignored; the previous one is held).
    violation_steps : int
        Steps whose true position was not strictly inside the field of view.
    """

    steps: int
    deadline_misses: int
    commands: int
    rejected_commands: int
    violation_steps: int

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if getattr(self, name) < 0:
                raise ValueError(f"SimNodeStats.{name} must be ≥ 0, got {getattr(self, name)!r}")


def _seeds(cfg: SimConfig) -> tuple[int, int, int]:
    """Plant, fix and IMU seeds: the child seeds ``fovmpc run`` uses for the same master seed."""
    from ..runs.loop import seeds_for

    _, s_plant, s_pos, s_imu = seeds_for(cfg.seed, 4)
    return s_plant, s_pos, s_imu


def build_plant(cfg: SimConfig):  # type: ignore[no-untyped-def]  # -> RotorPyPlant
    """The RotorPy plant of ``cfg`` with its disturbances (as ``fovmpc run`` builds them), reset to the
    initial state."""
    from ..runs.loop import disturbance_models
    from ..vehicle.rotorpy_plant import RotorPyPlant

    accel, wind = disturbance_models(
        _seeds(cfg)[0], cfg.constant_accel, cfg.disturbance, cfg.disturbance_period, cfg.wind, cfg.gust_sigma,
        cfg.gust_length_scale,
    )
    plant = RotorPyPlant(wind=wind, disturbance=accel, physics_dt=cfg.physics_dt, aero=cfg.aero)
    plant.reset(cfg.initial_position, cfg.initial_velocity, cfg.initial_yaw)
    return plant


class SimNode:
    """The simulator node.

    Parameters
    ----------
    url : str
        LCM URL.
    config : SimConfig
    fov : FieldOfView, optional
        For ``inside_fov`` of the truth messages (and for ``camera_fov`` fixes); default ``MPCConfig().fov``.
    """

    def __init__(self, url: str, config: SimConfig, fov: FieldOfView | None = None) -> None:
        self.url = url
        self.config = config
        self.fov = fov if fov is not None else MPCConfig().fov
        self.period_ns = int(round(1e9 / config.rate_hz / 1000.0)) * 1000
        self._latest: attitude_command_t | None = None
        self._commands = 0

    def _on_command(self, channel: str, data: bytes) -> None:
        self._latest = attitude_command_t.decode(data)
        self._commands += 1

    def run(self, stop: Callable[[], bool], duration_s: float | None = None) -> SimNodeStats:
        """Run until ``stop()`` is true (checked at least once a period) or for ``duration_s`` s."""
        cfg = self.config
        lc = Bus(self.url)
        lc.subscribe(msgs.CHANNEL_COMMAND, self._on_command)
        pump = lc.pump

        plant = build_plant(cfg)
        plant.step(AttitudeCommand(0.0, 0.0, 0.0, GRAVITY), self.period_ns * 1e-9)  # warm-up (imports, caches)
        plant = build_plant(cfg)
        _, s_pos, s_imu = _seeds(cfg)
        fixes = PositionSensor(std=cfg.position_std, rate_hz=cfg.position_rate_hz, dropouts=cfg.dropouts,
                               seed=s_pos, fov=self.fov if cfg.camera_fov else None)
        imu = ImuSensor(accel_std=cfg.accel_std, gyro_std=cfg.gyro_std, attitude_std=cfg.attitude_std,
                        accel_bias=cfg.accel_bias, seed=s_imu)
        pushes = PushSchedule.from_pairs((p[0], p[1:]) for p in cfg.pushes)
        with_cov = cfg.fix_covariance and cfg.position_std > 0.0
        gc.collect()
        gc.freeze()

        period = self.period_ns
        dt = period * 1e-9
        hover = AttitudeCommand(0.0, 0.0, 0.0, GRAVITY)
        held, held_utime = hover, 0
        rejected = violations = steps = plant_us = 0
        ticker = Ticker(period, start_ns=(msgs.monotonic_utime() + 1000) * 1000)
        t0_us = ticker.t0_ns // 1000
        end_ns = None if duration_s is None else ticker.t0_ns + int(duration_s * 1e9)

        while not stop():
            rel = ticker.wait(pump)
            if stop() or (end_ns is not None and rel.release_ns >= end_ns):
                break
            t_sim = rel.tick * dt
            lag = t_sim - plant.state().time
            if lag > 1e-9:  # releases were skipped: catch up with the held command
                pushes.apply(plant, t_sim - lag, t_sim)
                plant.step(held, lag)
            state = plant.state()
            utime = t0_us + rel.tick * (period // 1000)
            # 1. measurements, at once
            fix = fixes.measure(state)
            if fix is not None:
                m = msgs.fix_to_lcm(fix)
                m.utime = t0_us + msgs.s_to_utime(fix.time)
                if not with_cov:
                    m.has_covariance = False
                    m.covariance = [0.0] * 9
                lc.publish(msgs.CHANNEL_POSITION, m.encode())
            reading = imu.measure(state)
            im = msgs.imu_to_lcm(reading)
            im.utime = utime
            lc.publish(msgs.CHANNEL_IMU, im.encode())
            # 2. latch the newest command, publish the truth
            latest = self._latest
            if latest is not None and latest.utime != held_utime:
                cmd = msgs.command_from_lcm(latest)
                if all(math.isfinite(v) for v in (cmd.roll, cmd.pitch, cmd.yaw_rate, cmd.thrust_acc)):
                    held, held_utime = cmd, latest.utime
                else:
                    rejected += 1
                    held_utime = latest.utime
            inside = bool(self.fov.contains(state.position))
            violations += int(not inside)
            tr = sim_truth_t()
            tr.utime = utime
            tr.sim_time = float(t_sim)
            tr.step = rel.tick
            tr.position = [float(v) for v in state.position]
            tr.velocity = [float(v) for v in state.velocity]
            tr.attitude = [float(v) for v in euler_zyx(state.rotation)]
            tr.command_utime = held_utime if held is not hover else 0
            tr.inside_fov = inside
            tr.deadline_misses = ticker.misses
            tr.release_delay_us = rel.delay_ns // 1000
            tr.plant_step_us = plant_us
            lc.publish(msgs.CHANNEL_TRUTH, tr.encode())
            # 3. advance to the next release (pushes of [k·T, (k+1)·T) first)
            t_plant = time.perf_counter_ns()
            pushes.apply(plant, t_sim, t_sim + dt)
            plant.step(held, dt)
            plant_us = (time.perf_counter_ns() - t_plant) // 1000
            steps += 1
            ticker.complete()
        return SimNodeStats(
            steps=steps,
            deadline_misses=ticker.misses,
            commands=self._commands,
            rejected_commands=rejected,
            violation_steps=violations,
        )
