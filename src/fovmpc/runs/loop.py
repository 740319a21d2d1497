"""Run a scenario: sensors → estimation → MPC → attitude mapping → vehicle, with the plant closing the loop.

The log of a run (:class:`RunLog`, saved as NPZ) holds, for every control step ``k`` (K steps):

==================== ========== =====================================================================
key                  shape      meaning
==================== ========== =====================================================================
``time``             (K,)       s, at the start of the step
``true_position``    (K, 3)     m, the plant's position at ``time``
``true_velocity``    (K, 3)     m/s
``measured``         (K, 3)     m, the position fix used this step (NaN: none); on the model plant
                                the noisy position part of the fed-back state
``estimate_position`` (K, 3)    m, what the controller believed (fix, filter or noisy state)
``estimate_velocity`` (K, 3)    m/s
``mpc_state``        (K, 9)     the error state given to the MPC
``input``            (K, 3)     m/s², the applied acceleration ``u``
``command``          (K, 4)     roll, pitch (rad), yaw rate (rad/s), thrust acceleration (m/s²);
                                NaN on the model plant (no attitude loop)
``disturbance_estimate`` (K, 3) m/s², the Eq. (8) estimate (model plant: what the MPC was told)
``status``           (K,) int   :class:`~fovmpc.SolveStatus` (−1: safe mode, no solve)
``iterations``       (K,) int   Newton iterations
``solve_time_s``     (K,)       wall time of ``BarrierMPC.control``
``barrier``          (K,)       ``φ_x + φ_u`` at the true position after the step and the applied
                                input (NaN: outside, the barrier is undefined)
``fallback``         (K,) bool  restart mechanism (or hover) supplied the input
``safe_mode``        (K,) bool  controller output its safe command (lost fixes)
``margin_m``         (K,)       signed distance of the true position after the step to the boundary
==================== ========== =====================================================================
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import FieldOfView
from ..constraints import barrier_value
from ..controller import Controller
from ..model import NX, POS, VEL
from .model_plant import random_initial_state, run_model
from .scenario import PushSpec, Scenario

F = NDArray[np.float64]

__all__ = ["RunLog", "initial_state", "run_scenario", "place_near_face", "seeds_for"]

STATUS_SAFE_MODE = -1


@dataclass(frozen=True)
class RunLog:
    """Every step of one run; see the module docstring for the schema."""

    time: F
    true_position: F
    true_velocity: F
    measured: F
    estimate_position: F
    estimate_velocity: F
    mpc_state: F
    input: F
    command: F
    disturbance_estimate: F
    status: NDArray[np.int64]
    iterations: NDArray[np.int64]
    solve_time_s: F
    barrier: F
    fallback: NDArray[np.bool_]
    safe_mode: NDArray[np.bool_]
    margin_m: F
    events: tuple[float, ...] = ()

    def save(self, path: str | Path) -> Path:
        """Write the log as compressed NPZ (keys as in the module docstring, plus ``events``)."""
        p = Path(path)
        data = {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}
        np.savez_compressed(p, **data)
        return p

    @classmethod
    def load(cls, path: str | Path) -> RunLog:
        """Read a log written by :meth:`save`."""
        with np.load(path) as z:
            kw = {f.name: z[f.name] for f in dataclasses.fields(cls)}
        kw["events"] = tuple(float(t) for t in kw["events"])
        return cls(**kw)

    @property
    def steps(self) -> int:
        return int(self.time.shape[0])

    def summary(self, fov: FieldOfView, dt: float, estimator: bool) -> dict[str, Any]:
        """Scored numbers of the run (deterministic for a seed, except ``solver`` wall-clock times)."""
        solved = self.status >= 0
        t_us = self.solve_time_s[solved] * 1e6
        out: dict[str, Any] = {
            "steps": self.steps,
            "violation_steps": int((self.margin_m <= 0).sum()),
            "failed_solves": int(((self.status != 0) & solved).sum()),
            "fallbacks": int(self.fallback.sum()),
            "safe_mode_steps": int(self.safe_mode.sum()),
            "min_margin_m": _round(float(self.margin_m.min())),
            "max_barrier": _round(float(np.nanmax(self.barrier))) if np.isfinite(self.barrier).any() else None,
            "iterations_median": float(np.median(self.iterations[solved])) if solved.any() else None,
            "iterations_max": int(self.iterations.max()) if solved.any() else None,
            "excursions": self.excursions(dt),
        }
        if estimator:
            err = self.estimate_position - self.true_position
            out["position_rms_error_m"] = _round(float(np.sqrt(np.mean(err**2))))
        out["solver"] = {
            "median_us": round(float(np.median(t_us)), 1) if t_us.size else None,
            "p99_us": round(float(np.percentile(t_us, 99)), 1) if t_us.size else None,
        }
        return out

    def excursions(self, dt: float) -> list[dict[str, float]]:
        """Each stay outside the field of view: when it began, how long, how deep, how it ended."""
        outside = self.margin_m <= 0
        spans = []
        k, n = 0, outside.size
        while k < n:
            if not outside[k]:
                k += 1
                continue
            j = k
            while j < n and outside[j]:
                j += 1
            st = self.status[k:j]
            spans.append(
                {
                    "exit_s": _round(float(self.time[k] + dt)),
                    "duration_s": _round(float((j - k) * dt)),
                    "max_depth_m": _round(float(-self.margin_m[k:j].min())),
                    "returned": bool(j < n),
                    "return_s": _round(float(self.time[j - 1] + 2 * dt)) if j < n else None,
                    # how it came back: who flew the steps outside
                    "fresh_plans_outside": int((st == 0).sum() - self.fallback[k:j][st == 0].sum()),
                    "failed_solves_outside": int(((st != 0) & (st >= 0)).sum()),
                    "fallback_steps_outside": int(self.fallback[k:j].sum()),
                    "safe_mode_steps_outside": int(self.safe_mode[k:j].sum()),
                }
            )
            k = j
        return spans


def _round(v: float) -> float:
    """Round to 12 significant digits so summaries do not depend on the last bits of libm."""
    return float(f"{v:.12g}")


def seeds_for(seed: int, n: int = 4) -> list[int]:
    """Independent child seeds for the parts of one run (plant, sensors, initial state, …)."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(n)]


def initial_state(sc: Scenario, seed: int) -> tuple[F, F]:
    """The initial position (m) and velocity (m/s) of a run of ``sc`` with ``seed``: as given, or drawn
    (design.md §1) from the run's first child seed when ``initial.random``."""
    cfg = sc.mpc
    if sc.initial.random:
        x0 = random_initial_state(cfg, np.random.default_rng(seeds_for(seed, 1)[0]))
        return x0[POS] + cfg.reference, x0[VEL]
    return sc.initial_position(), np.array(sc.initial.velocity, dtype=float)


def place_near_face(position: F, velocity: F, fov: FieldOfView, push: PushSpec) -> tuple[F, F]:
    """Where the hand push leaves the vehicle: moved along the face's axis (x for ``±x``, …) until it is
    ``push.margin`` m from ``push.face``, with the velocity along that axis set so that the outward normal
    velocity is ``push.speed`` m/s (the other components are kept).

    Raises
    ------
    ValueError
        When the landing point is not strictly inside the field of view.
    """
    a, c = fov.halfspaces()
    row = {"+x": 0, "-x": 1, "+y": 2, "-y": 3, "+z": 4, "-z": 5}[push.face]  # type: ignore[index]
    axis = row // 2
    n = a[row] / np.linalg.norm(a[row])
    off = c[row] / np.linalg.norm(a[row])
    dist = off - n @ position
    p = np.array(position, dtype=float)
    v = np.array(velocity, dtype=float)
    p[axis] += (dist - push.margin) / n[axis]
    v[axis] += (push.speed - n @ v) / n[axis]
    if not fov.contains(p) or abs(fov.margin(p) - push.margin) > 1e-9 * max(1.0, push.margin):
        raise ValueError(
            f"push at t={push.time} s to {push.margin} m from face {push.face} does not land inside the field "
            f"of view {push.margin} m from that face (it would land at {np.round(p, 3).tolist()})"
        )
    return p, v


class _Pushes:
    """Applies a scenario's pushes step by step: impulses at once, hand pushes along a cubic path."""

    def __init__(self, pushes: tuple[PushSpec, ...], fov: FieldOfView) -> None:
        self._pending = list(pushes)
        self._fov = fov
        self._carry: tuple[PushSpec, float, F, F, F, F] | None = None

    def apply(self, t: float, dt: float, position: F, velocity: F) -> tuple[F, F] | tuple[None, F] | None:
        """What to do at the start of the step at ``t``: None (nothing), ``(None, delta_v)`` (an
        impulse) or ``(position, velocity)`` (the hand holds the vehicle there)."""
        if self._carry is None and self._pending and self._pending[0].time < t + 0.5 * dt:
            p = self._pending.pop(0)
            if p.delta_v is not None:
                return None, np.asarray(p.delta_v, dtype=float)
            p1, v1 = place_near_face(position, velocity, self._fov, p)
            self._carry = (p, t, position.copy(), velocity.copy(), p1, v1)
        if self._carry is None:
            return None
        p, t0, p0, v0, p1, v1 = self._carry
        T = p.duration
        s = min(max((t - t0) / T, 0.0), 1.0)
        if s >= 1.0 - 1e-9:
            self._carry = None
            return p1.copy(), v1.copy()
        # cubic Hermite from (p0, v0) to (p1, v1) over T
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        pos = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
        vel = (d00 * p0 + d01 * p1) / T + d10 * v0 + d11 * v1
        return pos, vel


def run_scenario(
    scenario: Scenario,
    seed: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> RunLog:
    """Run ``scenario`` once (``seed`` overrides ``scenario.seed``); ``progress(k)`` after each step."""
    seed = scenario.seed if seed is None else seed
    if scenario.plant == "model":
        return _run_model_plant(scenario, seed)
    return _run_vehicle(scenario, seed, progress)


def _run_model_plant(sc: Scenario, seed: int) -> RunLog:
    cfg = sc.mpc
    _, s_loop = seeds_for(seed, 2)
    p0, v0 = initial_state(sc, seed)
    x0 = np.zeros(NX)
    x0[POS] = p0 - cfg.reference
    x0[VEL] = v0
    schedule = _Pushes(sc.pushes, cfg.fov)

    def push_fn(k: int, x: F) -> F:
        act = schedule.apply(k * cfg.dt, cfg.dt, x[POS] + cfg.reference, x[VEL])
        if act is None:
            return x
        x = x.copy()
        pos, vel = act
        if pos is None:
            x[VEL] += vel
        else:
            x[POS] = pos - cfg.reference
            x[VEL] = vel
        return x

    run = run_model(
        cfg,
        sc.steps,
        seed=s_loop,
        x0=x0,
        noise=sc.noise.state_uniform,
        disturbance=sc.disturbance.uniform_accel,
        disturbance_feedback=sc.disturbance.feedback,  # type: ignore[arg-type]
        pushes=push_fn if sc.pushes else None,
    )
    xs = run.true_state
    pos_after = xs[1:, POS] + cfg.reference
    nan3 = np.full((sc.steps, 3), np.nan)
    return RunLog(
        time=run.time,
        true_position=xs[:-1, POS] + cfg.reference,
        true_velocity=xs[:-1][:, VEL],
        measured=run.measured_state[:, POS] + cfg.reference,
        estimate_position=run.measured_state[:, POS] + cfg.reference,
        estimate_velocity=run.measured_state[:, VEL],
        mpc_state=run.measured_state,
        input=run.inputs,
        command=np.full((sc.steps, 4), np.nan),
        disturbance_estimate=run.disturbance_told if run.disturbance_told is not None else nan3,
        status=run.status,
        iterations=run.iterations,
        solve_time_s=run.solve_time_s,
        barrier=run.barrier,
        fallback=run.fallback,
        safe_mode=np.zeros(sc.steps, dtype=bool),
        margin_m=np.asarray(cfg.fov.margin(pos_after), dtype=float),
        events=tuple(p.time for p in sc.pushes),
    )


def disturbance_models(
    seed: int,
    constant_accel: Any = (0.0, 0.0, 0.0),
    uniform_accel: float = 0.0,
    uniform_period: float = 0.1,
    wind: Any = (0.0, 0.0, 0.0),
    gust_sigma: Any = (0.0, 0.0, 0.0),
    gust_length_scale: Any = (200.0, 200.0, 50.0),
) -> tuple[Any, Any]:
    """The acceleration and wind models of a run (``None`` where there is none).

    Parameters
    ----------
    seed : int
        Seeds the uniform draws (``seed``) and the Dryden gusts (``seed + 1``).
    constant_accel : (3,)
        m/s².
    uniform_accel : float
        Half-width (m/s²) of a uniform acceleration redrawn every ``uniform_period`` s.
    wind : (3,)
        Mean wind, m/s.
    gust_sigma, gust_length_scale : (3,)
        Dryden turbulence σ (m/s; zeros: none) and length scales (m); swept at the mean wind speed
        (at least 1 m/s).

    Returns
    -------
    accel : AccelerationModel or None
    wind : WindModel or None
    """
    from ..vehicle import disturbances as dist

    terms: list[Any] = []
    if np.any(np.asarray(constant_accel) != 0.0):
        terms.append(dist.ConstantAcceleration(constant_accel))
    if uniform_accel > 0:
        d = float(uniform_accel)
        terms.append(dist.UniformAcceleration((-d,) * 3, (d,) * 3, uniform_period, seed))
    accel = dist.AccelerationSum(tuple(terms)) if terms else None
    wind_model: Any = None
    if np.any(np.asarray(gust_sigma) > 0.0):
        airspeed = max(float(np.linalg.norm(wind)), 1.0)
        wind_model = dist.DrydenGust(sigma=gust_sigma, length_scale=gust_length_scale, airspeed=airspeed,
                                     seed=seed + 1, mean=wind)
    elif np.any(np.asarray(wind) != 0.0):
        wind_model = dist.ConstantWind(wind)
    return accel, wind_model


def make_plant(sc: Scenario, seed: int) -> Any:
    """The plant of ``sc`` with its disturbances."""
    d = sc.disturbance
    accel, wind = disturbance_models(
        seed, d.constant_accel, d.uniform_accel, d.uniform_period if d.uniform_period is not None else sc.mpc.dt,
        d.wind, d.gust_sigma, d.gust_length_scale,
    )
    if sc.plant == "linear":
        from ..vehicle.linear_plant import LinearPlant

        return LinearPlant(disturbance=accel, g=sc.controller.limits.g)
    from ..vehicle.rotorpy_plant import RotorPyPlant

    return RotorPyPlant(wind=wind, disturbance=accel)


def _run_vehicle(sc: Scenario, seed: int, progress: Callable[[int], None] | None) -> RunLog:
    from ..sensors.models import ImuSensor, PositionSensor

    cfg = sc.mpc
    fov = cfg.fov
    _, s_plant, s_pos, s_imu = seeds_for(seed, 4)
    p0, v0 = initial_state(sc, seed)
    plant = make_plant(sc, s_plant)
    plant.reset(p0, v0, 0.0)
    pos_sensor = PositionSensor(std=sc.noise.position_std, rate_hz=sc.noise.position_rate_hz,
                                dropouts=sc.noise.dropouts, seed=s_pos)
    imu_sensor = ImuSensor(accel_std=sc.noise.accel_std, gyro_std=sc.noise.gyro_std, accel_bias=sc.noise.accel_bias,
                           attitude_std=sc.noise.attitude_std, seed=s_imu)
    ctrl = Controller(sc.controller)
    ctrl.reset(p0, v0, time=0.0)
    dt = sc.control_period
    n = sc.steps
    f_x, b_x, f_u, b_u = ctrl.mpc.f_x, ctrl.mpc.b_x, ctrl.mpc.f_u, ctrl.mpc.b_u
    log = {k: np.full((n, 3), np.nan) for k in ("tp", "tv", "meas", "ep", "ev", "u", "dist")}
    mpc_state = np.full((n, NX), np.nan)
    command = np.full((n, 4), np.nan)
    status = np.zeros(n, dtype=np.int64)
    iters = np.zeros(n, dtype=np.int64)
    tsolve = np.zeros(n)
    fallback = np.zeros(n, dtype=bool)
    safe = np.zeros(n, dtype=bool)
    schedule = _Pushes(sc.pushes, fov)
    p_after = np.zeros((n, 3))
    for k in range(n):
        t = k * dt
        st = plant.state()
        act = schedule.apply(t, dt, st.position, st.velocity)
        if act is not None:
            pos, vel = act
            if pos is None:
                plant.push(vel)
            else:
                plant.place(pos, vel)
            st = plant.state()
        fix = pos_sensor.measure(st)
        imu = imu_sensor.measure(st)
        t0 = _time.perf_counter()
        out = ctrl.step(t, fix, imu)
        elapsed = _time.perf_counter() - t0
        plant.step(out.command, dt)
        after = plant.state()
        log["tp"][k] = st.position
        log["tv"][k] = st.velocity
        if fix is not None:
            log["meas"][k] = fix.position
        log["ep"][k] = out.position_estimate
        log["ev"][k] = out.velocity_estimate
        log["u"][k] = out.u
        log["dist"][k] = out.disturbance[VEL] / cfg.dt if cfg.dt > 0 else np.nan
        mpc_state[k] = out.state
        c = out.command
        command[k] = (c.roll, c.pitch, c.yaw_rate, c.thrust_acc)
        if out.control is None:
            status[k] = STATUS_SAFE_MODE
            tsolve[k] = elapsed
        else:
            status[k] = int(out.control.solve.status)
            iters[k] = out.control.solve.iterations
            tsolve[k] = out.control.solve.solve_time_s
            fallback[k] = out.control.fallback
        safe[k] = out.safe_mode
        p_after[k] = after.position
        if progress is not None:
            progress(k)
    x_after = np.zeros((n, NX))
    x_after[:, POS] = p_after - cfg.reference
    barrier = barrier_value(x_after, log["u"], f_x, b_x, f_u, b_u, cfg.mu_x, cfg.mu_u)
    margin = np.asarray(fov.margin(p_after), dtype=float)
    return RunLog(
        time=np.arange(n) * dt,
        true_position=log["tp"],
        true_velocity=log["tv"],
        measured=log["meas"],
        estimate_position=log["ep"],
        estimate_velocity=log["ev"],
        mpc_state=mpc_state,
        input=log["u"],
        command=command,
        disturbance_estimate=log["dist"],
        status=status,
        iterations=iters,
        solve_time_s=tsolve,
        barrier=barrier,
        fallback=fallback,
        safe_mode=safe,
        margin_m=margin,
        events=tuple(p.time for p in sc.pushes),
    )
