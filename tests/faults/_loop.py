"""A closed loop on the linear plant with Fig. 5's sensors and injected sensor faults."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from fovmpc.controller import Controller
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario
from fovmpc.sensors.faults import SensorFault, apply_fix_faults, apply_imu_faults


def fig5(duration: float = 40.0, **controller: Any) -> Any:
    """fig5_noisy cut to ``duration`` s (controller fields overridden by ``controller``)."""
    sc = load_scenario(SCENARIO_DIR / "fig5_noisy.toml")
    sc = dataclasses.replace(sc.with_world(pushes=tuple(p for p in sc.pushes if p.time < duration)), duration=duration)
    if controller:
        sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, **controller))
    return sc


def run(sc: Any, faults: tuple[SensorFault, ...] = (), seed: int | None = None, probe: float | None = None) -> dict[str, Any]:
    """Steps outside the field of view, the smallest margin and the controller's gate counts; with ``probe``
    (s), also the regime, margin, true speed and estimated speed of the last step before that time."""
    seed = sc.seed if seed is None else seed
    world = sc.build_world(seed)
    plant, pos, imu = world.plant, world.position_sensor, world.imu_sensor
    ctrl = Controller(sc.controller)
    ctrl.reset(world.initial_position, world.initial_velocity, time=0.0)
    fov = sc.mpc.fov
    dt = sc.control_period
    outside, margin, safe, gated = 0, np.inf, 0, 0
    seen: dict[str, Any] = {}
    for k in range(sc.steps):
        t = k * dt
        st = world.begin_step(t, dt)
        fix = apply_fix_faults(pos.measure(st), t, dt, faults)
        reading = apply_imu_faults(imu.measure(st), t, dt, faults)
        out = ctrl.step(t, fix, reading)
        plant.step(out.command, dt)
        p = plant.state().position
        outside += int(not fov.contains(p))
        margin = min(margin, float(fov.margin(p)))
        safe += int(out.safe_mode)
        gated += int(out.fix_gated)
        if probe is not None and t < probe <= t + dt:
            seen = {"regime": out.regime, "margin": float(fov.margin(p)),
                    "speed": float(np.linalg.norm(plant.state().velocity)),
                    "estimated_speed": float(np.linalg.norm(out.velocity_estimate))}
    return {"probe": seen if probe is not None else None, "outside": outside, "margin": margin, "safe_steps": safe, "gated_steps": gated,
            "fix_refused": dict(ctrl.fix_gate.refused), "imu_refused": dict(ctrl.imu_gate.refused),
            "reacquisitions": ctrl.fix_gate.reacquisitions, "final_margin": float(fov.margin(plant.state().position)),
            "final_speed": float(np.linalg.norm(plant.state().velocity))}
