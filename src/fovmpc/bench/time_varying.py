"""Section ``time_varying``: a camera that turns and a reference that accelerates (docs/design.md §6).

Three controllers step in lock step, so the same machine load falls on each (interleaved calls):

- ``static``: ``control(x)`` on the replayed Sec. IV states (the closed-loop section's call);
- ``static_rows``: the same states with ``w`` given as an (N, 9) array of zeros (the per-stage path,
  which must give the same answers bit for bit);
- ``moving``: its own closed loop on the linear model in the error state, the camera turning at
  ``RATE`` rad/s and the reference accelerating at ``ACCEL`` m/s² along the heading, entering as
  ``ω_i = −B_d a_ref,i`` with the turned field-of-view rows, ``control(x, w, heading=θ)``.

The per-step data of the moving loop (headings, ω) is built before the timed loop.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..constraints import moving_fov_rows
from ..model import NX, POS
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, latency_stats, status_counts, timed_gc

__all__ = ["ACCEL", "RATE", "time_varying_section"]

#: Turn rate of the camera (rad/s) and acceleration of the reference (m/s²) of the moving loop.
RATE = 1.0
ACCEL = 2.0


def time_varying_section(config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any) -> dict[str, Any]:
    """Median per call of the static, static-with-(N, 9)-w and moving controllers, interleaved.

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
        ``time_varying_steps`` calls of each controller (at most the recorded states).
    rec : LoopRecord
        The closed-loop section's record (its fed-back states are replayed).
    log : callable

    Returns
    -------
    dict
        Latency statistics per controller, the median ratios against ``static``, whether the (N, 9)
        zeros gave the same inputs as ``w=None``, and the moving loop's smallest slack.
    """
    steps = min(sizes.time_varying_steps, rec.measured.shape[0])
    log(f"time-varying: camera turning at {RATE} rad/s, reference accelerating at {ACCEL} m/s², {steps} steps")
    n, dt = config.horizon, config.dt
    stat, rows, mov = BarrierMPC(config), BarrierMPC(config), BarrierMPC(config)
    zeros = np.zeros((n, NX))
    B = mov.model.B
    t = dt * (np.arange(steps)[:, None] + np.arange(1, n + 1)[None, :])  # (steps, N) time of x_{i+1}
    heading = RATE * t
    a_ref = ACCEL * np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], axis=2)
    w = np.ascontiguousarray(-a_ref @ B.T)  # (steps, N, 9)
    heading = np.ascontiguousarray(heading)
    for j in range(min(sizes.warmup, steps)):
        stat.control(rec.measured[j])
        rows.control(rec.measured[j], zeros)
        mov.control(np.zeros(NX), w[j], heading=heading[j])
    for c in (stat, rows, mov):
        c.reset()
    lat = {k: np.empty(steps, dtype=np.int64) for k in ("static", "static_rows", "moving")}
    status = np.empty(steps, dtype=np.int64)
    fallback = 0
    same = True
    x = np.zeros(NX)
    clock = time.perf_counter_ns
    timed_gc()
    for j in range(steps):
        y = rec.measured[j]
        t0 = clock()
        ra = stat.control(y)
        t1 = clock()
        rb = rows.control(y, zeros)
        t2 = clock()
        rm = mov.control(x, w[j], heading=heading[j])
        t3 = clock()
        lat["static"][j] = t1 - t0
        lat["static_rows"][j] = t2 - t1
        lat["moving"][j] = t3 - t2
        same = same and bool(np.array_equal(ra.u, rb.u))
        status[j] = int(rm.solve.status)
        fallback += rm.fallback
        x = mov.model.step(x, rm.u, w[j, 0])
    # the last plan inside the view turned to its own stages' headings
    G, b = moving_fov_rows(config.fov, config.reference, heading[steps - 1])
    slack_min = float((b - np.einsum("ijk,ik->ij", G, rm.solve.states[:, POS])).min())
    out: dict[str, Any] = {k: latency_stats(v) for k, v in lat.items()}
    med = out["static"]["median_us"]
    out["median_static_rows_over_static"] = out["static_rows"]["median_us"] / med
    out["median_moving_over_static"] = out["moving"]["median_us"] / med
    out["static_rows_same_inputs"] = same
    out["moving_status"] = status_counts(status)
    out["moving_fallbacks"] = int(fallback)
    out["moving_last_plan_min_slack"] = slack_min
    out["rate_rad_s"] = RATE
    out["accel_m_s2"] = ACCEL
    return out
