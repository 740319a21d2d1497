"""Section ``extra_rows``: the step of one vehicle among neighbours, with m = 3 extra rows per stage
(``control(…, extra_rows=(N, 3, 3), extra_b=(N, 3))``, docs/solver.md), against the single-vehicle step.

Three controllers step in lock step, so the same machine load falls on each (interleaved calls, the
order rotating every step):

- ``single``: ``control(x)`` on the replayed Sec. IV states (the closed-loop section's call);
- ``room``: the same states on a controller built with room for 3 extra rows and given none (its
  answers must be the single one's, bit for bit);
- ``rows``: its own Sec. IV loop (the recorded disturbance and measurement noise, on the linear model)
  among three neighbours hovering at the same height, ``NEIGHBOUR_M`` m away at 0°, 120° and 240°: one
  half-space per neighbour and stage, the buffered plane half-way between the two, shifted towards this
  vehicle by ``D_MIN_M / 2`` (``n·e ≤ NEIGHBOUR_M / 2 − D_MIN_M / 2`` on the position error), copied in
  on every call as a multi-vehicle controller would.

The rows are built before the timed loop.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..config import MPCConfig
from ..model import POS
from ..solver import BarrierMPC
from . import loop as lp
from .common import BenchSizes, latency_stats, status_counts, timed_gc

__all__ = ["D_MIN_M", "NEIGHBOUR_M", "ROWS", "extra_rows_section", "neighbour_rows"]

#: Extra rows per stage (neighbours), the neighbours' distance from this vehicle's reference (m) and the
#: separation kept between two vehicles (m).
ROWS = 3
NEIGHBOUR_M = 3.0
D_MIN_M = 0.8


_NAMES = ("single", "room", "rows")
_ORDERS = ((0, 1, 2), (1, 2, 0), (2, 0, 1))


def neighbour_rows(horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The section's rows: ``(G (N, 3, 3), b (N, 3))``, unit horizontal normals towards the three neighbours
    and ``b = NEIGHBOUR_M / 2 − D_MIN_M / 2`` m, the same at every stage."""
    ang = np.deg2rad([0.0, 120.0, 240.0])
    n = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=1)
    G = np.ascontiguousarray(np.broadcast_to(n, (horizon, ROWS, 3)))
    b = np.full((horizon, ROWS), 0.5 * NEIGHBOUR_M - 0.5 * D_MIN_M)
    return G, b


def extra_rows_section(config: MPCConfig, sizes: BenchSizes, rec: lp.LoopRecord, log: Any) -> dict[str, Any]:
    """Median per call of the single-vehicle step, the same with room for rows, and the step with 3 rows.

    Parameters
    ----------
    config : MPCConfig
    sizes : BenchSizes
        ``extra_rows_steps`` calls of each controller (at most the recorded states).
    rec : LoopRecord
        The closed-loop section's record (its fed-back states are replayed; its disturbance and noise drive
        the loop with rows).
    log : callable

    Returns
    -------
    dict
        Latency statistics per controller, the median ratios against ``single``, whether ``room`` gave the
        single inputs bit for bit, the mean Newton iterations of ``single`` and ``rows``, and the loop with
        rows' statuses, phase-I steps, fallbacks and smallest slack of its plans to the rows.
    """
    steps = min(sizes.extra_rows_steps, rec.measured.shape[0])
    log(f"extra rows: {ROWS} neighbours' half-spaces per stage ({NEIGHBOUR_M} m away, d_min {D_MIN_M} m), "
        f"{steps} steps")
    single, room = BarrierMPC(config), BarrierMPC(config, max_extra_rows=ROWS)
    rows = BarrierMPC(config, max_extra_rows=ROWS)
    G, b = neighbour_rows(config.horizon)
    A, B = rows.model.A, rows.model.B
    true = rec.true_states
    omega = true[1 : steps + 1] - true[:steps] @ A.T - rec.applied[:steps] @ B.T  # the recorded ω_k
    noise = rec.measured[:steps] - true[:steps]
    for j in range(min(sizes.warmup, steps)):
        single.control(rec.measured[j])
        room.control(rec.measured[j])
        rows.control(rec.measured[j], extra_rows=G, extra_b=b)
    for c in (single, room, rows):
        c.reset()
    lat = {k: np.empty(steps, dtype=np.int64) for k in ("single", "room", "rows")}
    status = np.empty(steps, dtype=np.int64)
    iters = np.zeros((2, steps), dtype=np.int64)  # Newton iterations of single and rows
    fallback = phase1 = 0
    slack_min = np.inf
    same = True
    x = true[0].copy()
    clock = time.perf_counter_ns
    timed_gc()
    res: list[Any] = [None, None, None]
    for j in range(steps):
        y = rec.measured[j]
        yr = x + noise[j]
        for c in _ORDERS[j % 3]:  # each controller first, second and third in turn: no place is favoured
            t0 = clock()
            if c == 0:
                res[0] = single.control(y)
            elif c == 1:
                res[1] = room.control(y)
            else:
                res[2] = rows.control(yr, extra_rows=G, extra_b=b)
            lat[_NAMES[c]][j] = clock() - t0
        ra, rb, rr = res
        same = same and bool(np.array_equal(ra.u, rb.u))
        status[j] = int(rr.solve.status)
        iters[0, j], iters[1, j] = ra.solve.iterations, rr.solve.iterations
        fallback += rr.fallback
        phase1 += rr.solve.phase1
        if rr.solve.success:
            slack_min = min(slack_min, float((b - np.einsum("ijk,ik->ij", G, rr.solve.states[:, POS])).min()))
        x = A @ x + B @ rr.u + omega[j]
    out: dict[str, Any] = {k: latency_stats(v) for k, v in lat.items()}
    med = out["single"]["median_us"]
    out["median_room_over_single"] = out["room"]["median_us"] / med
    out["median_rows_over_single"] = out["rows"]["median_us"] / med
    out["room_same_inputs"] = same
    out["single_iterations_mean"] = float(iters[0].mean())
    out["rows_iterations_mean"] = float(iters[1].mean())
    out["rows_status"] = status_counts(status)
    out["rows_fallbacks"] = int(fallback)
    out["rows_phase1_steps"] = int(phase1)
    out["rows_min_slack_m"] = slack_min if np.isfinite(slack_min) else None
    out["rows_per_stage"] = ROWS
    out["neighbour_m"] = NEIGHBOUR_M
    out["d_min_m"] = D_MIN_M
    return out
