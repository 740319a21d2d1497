"""The Sec. IV simulation: the augmented model (2) itself as the plant, noisy state feedback.

Each step: the controller sees ``x_k + n_k`` (``n_k ~ U[−noise, noise]⁹``), computes ``u_k``, and the
plant moves as ``x_{k+1} = A_d x_k + B_d u_k + B_d w_k`` with ``w_k ~ U[−d, d]³`` m/s² (design.md §1).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from collections.abc import Callable
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..constraints import barrier_value
from ..model import NX, POS
from ..solver import BarrierMPC

F = NDArray[np.float64]

__all__ = ["ModelRun", "run_model", "random_initial_state"]


@dataclass(frozen=True)
class ModelRun:
    """Log of one run on the augmented model. ``K`` steps.

    Attributes
    ----------
    time : ndarray (K,)
        s, at each control step.
    true_state : ndarray (K + 1, 9)
        Plant state, error coordinates (position = ``true_state[:, POS] + reference``).
    measured_state : ndarray (K, 9)
        What the controller was given.
    disturbance : ndarray (K, 3)
        ``w_k`` in m/s².
    inputs : ndarray (K, 3)
        Applied ``u_k`` in m/s².
    status, iterations : ndarray (K,) int
    solve_time_s : ndarray (K,)
    barrier : ndarray (K,)
        ``φ_x(x_{k+1}) + φ_u(u_k)`` of the true trajectory (NaN when outside).
    fallback : ndarray (K,) bool
    inside : ndarray (K,) bool
        Whether the true position ``x_{k+1}`` is strictly inside the field of view.
    disturbance_told : ndarray (K, 3)
        The acceleration disturbance the controller was told (zeros with ``feedback="none"``).
    planned : ndarray (K, 3)
        First input of each step's solve (differs from ``inputs`` on fallback steps).
    backtracks : ndarray (K,) int
        Line-search halvings of each solve.
    phase1 : ndarray (K,) bool
        Whether the solve needed the phase-I linear program.
    """

    time: F
    true_state: F
    measured_state: F
    disturbance: F
    inputs: F
    status: NDArray[np.int64]
    iterations: NDArray[np.int64]
    solve_time_s: F
    barrier: F
    fallback: NDArray[np.bool_]
    inside: NDArray[np.bool_]
    disturbance_told: F | None = None
    planned: F | None = None
    backtracks: NDArray[np.int64] | None = None
    phase1: NDArray[np.bool_] | None = None

    @property
    def violation_steps(self) -> int:
        """Steps whose true state is outside the field of view."""
        return int((~self.inside).sum())

    @property
    def failed_solves(self) -> int:
        """Steps whose solve did not end ``SOLVED``."""
        return int((self.status != 0).sum())


def random_initial_state(config: MPCConfig, rng: np.random.Generator) -> F:
    """Monte Carlo initial state (design.md §1): x, y ~ U[−3, 3] m, z ~ U[17, 19] m, velocities
    ~ U[−1, 1] m/s, integrals zero; redrawn until strictly inside the field of view."""
    for _ in range(10_000):
        p = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(17, 19)])
        v = rng.uniform(-1, 1, 3)
        if config.fov.contains(p):
            x = np.zeros(NX)
            x[POS] = p - config.reference
            x[POS + 1] = v
            return x
    raise RuntimeError("could not draw an initial state inside the field of view")  # pragma: no cover


def run_model(
    config: MPCConfig,
    steps: int,
    seed: int,
    x0: F | None = None,
    noise: float = 0.5,
    disturbance: float = 1.0,
    disturbance_feedback: Literal["none", "previous"] = "none",
    backend: Literal["numba", "numpy"] = "numba",
    pushes: Callable[[int, F], F] | None = None,
    mpc: BarrierMPC | None = None,
) -> ModelRun:
    """Run the Sec. IV closed loop for ``steps`` steps of ``config.dt``.

    Parameters
    ----------
    config : MPCConfig
    steps : int
    seed : int
        Seeds the noise and disturbance draws (``numpy.random.default_rng``).
    x0 : ndarray (9,), optional
        Initial true state (default: the reference, all zeros).
    noise : float
        Half-width of the uniform noise on each fed-back state component.
    disturbance : float
        Half-width (m/s²) of the uniform acceleration disturbance.
    disturbance_feedback : {"none", "previous"}
        What the controller is told of ``ω``: nothing, or last step's ``B_d w_{k−1}`` (what Eq. (8)
        would measure), held over the horizon.
    backend : {"numba", "numpy"}
    pushes : callable, optional
        ``pushes(k, x) -> x``: applied to the true state at the start of step ``k`` (before sensing).
    mpc : BarrierMPC, optional
        The controller, used as given (its warm start included); default a new one of ``config`` and
        ``backend``.
    """
    if steps <= 0:
        raise ValueError(f"steps must be positive, got {steps!r}")
    if noise < 0 or disturbance < 0:
        raise ValueError(f"noise and disturbance must be ≥ 0, got noise={noise!r}, disturbance={disturbance!r}")
    rng = np.random.default_rng(seed)
    if mpc is None:
        mpc = BarrierMPC(config, backend=backend)
    A, B = mpc.model.A, mpc.model.B
    x = np.zeros(NX) if x0 is None else np.array(x0, dtype=float)
    xs = np.empty((steps + 1, NX))
    xs[0] = x
    meas = np.empty((steps, NX))
    ws = np.empty((steps, 3))
    us = np.empty((steps, 3))
    status = np.empty(steps, dtype=np.int64)
    iters = np.empty(steps, dtype=np.int64)
    tsolve = np.empty(steps)
    fb = np.empty(steps, dtype=bool)
    planned = np.empty((steps, 3))
    backtracks = np.empty(steps, dtype=np.int64)
    phase1 = np.empty(steps, dtype=bool)
    told = np.zeros((steps, 3))
    w_prev = np.zeros(3)
    for k in range(steps):
        if pushes is not None:
            x = pushes(k, x)
            xs[k] = x
        y = x + rng.uniform(-noise, noise, NX)
        w_model = None
        if disturbance_feedback == "previous":
            w_model = B @ w_prev
            told[k] = w_prev
        t0 = time.perf_counter_ns()
        res = mpc.control(y, w_model)
        tsolve[k] = (time.perf_counter_ns() - t0) * 1e-9
        w = rng.uniform(-disturbance, disturbance, 3)
        x = A @ x + B @ res.u + B @ w
        xs[k + 1] = x
        meas[k] = y
        ws[k] = w
        us[k] = res.u
        status[k] = res.solve.status
        iters[k] = res.solve.iterations
        fb[k] = res.fallback
        planned[k] = res.solve.inputs[0]
        backtracks[k] = res.solve.backtracks
        phase1[k] = res.solve.phase1
        w_prev = w
    inside = config.fov.contains(xs[1:, POS] + config.reference)
    barrier = barrier_value(xs[1:], us, mpc.f_x, mpc.b_x, mpc.f_u, mpc.b_u, config.mu_x, config.mu_u)
    return ModelRun(
        time=np.arange(steps) * config.dt,
        true_state=xs,
        measured_state=meas,
        disturbance=ws,
        inputs=us,
        status=status,
        iterations=iters,
        solve_time_s=tsolve,
        barrier=barrier,
        fallback=fb,
        inside=np.asarray(inside, dtype=bool),
        disturbance_told=told,
        planned=planned,
        backtracks=backtracks,
        phase1=phase1,
    )
