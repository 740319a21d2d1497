"""Several quadrotors in one camera view (docs/teams.md): a team scenario run in lock.

:func:`run_team` builds one world per vehicle with the one builder (:func:`fovmpc.world.build.build_world`,
vehicle ``i`` seeded ``seed + i``: its own plant, sensors, disturbances and pushes) under the one field of
view, steps them together with the same control step, and exchanges their plans:

- every ``1 / share_rate_hz`` s (rounded to control steps) each vehicle publishes its plan
  (:attr:`fovmpc.controller.Controller.shared_plan`) after all vehicles have stepped;
- a plan published at ``t`` reaches the others at the first step at or after ``t + latency_s``; each vehicle's
  controller time-shifts the newest plan it has of every neighbour to its own stage times
  (:func:`fovmpc.separation.plan_at`) and treats one older than ``stale_s`` as stale (held, buffer grown);
- before any plan arrives, each vehicle knows where the others start (the mission's initial positions,
  delivered at ``t = 0`` without latency): their initial position held, with ``sigma = sigma_m``.

The record is a :class:`TeamLog`: a :class:`~fovmpc.runs.log.RunLog` per vehicle (its ``reference_position``
the vehicle's fixed reference, so its summary has ``tracking_rms_m``) and the team's summary keys
(:meth:`TeamLog.summary`, documented in docs/runs.md and docs/teams.md).

``BatchedMPC`` (:mod:`fovmpc.runs.batched`) is not used: it clears the extra rows every step and advances the
model plant only; the team's vehicles (linear or RotorPy) step one controller each.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..controller import Controller
from ..io import atomic_write_json
from ..separation import SharedPlan
from .log import RunLog
from .loop import VehicleRecorder, run_info, vehicle_step
from .scenario import TeamScenario

__all__ = ["DEADLOCK_MIN_S", "DEADLOCK_SPEED", "SETTLE_AFTER_S", "TeamLog", "run_team", "team_log"]

F = NDArray[np.float64]

#: m/s: a vehicle slower than this counts as stopped (deadlock detection).
DEADLOCK_SPEED = 0.05
#: s: a stuck pair counts as a deadlock once it has stayed stuck this long.
DEADLOCK_MIN_S = 1.0
#: m: a vehicle this far from its reference is "away" (deadlock detection; also the settling target).
AWAY_M = 0.3
#: s after the last push (or the start, where the vehicles swap) from which the settling error is scored.
SETTLE_AFTER_S = 5.0


@dataclass(frozen=True, eq=False)
class TeamLog:
    """The record of a team run.

    Attributes
    ----------
    name : str
        The team scenario's name.
    names : tuple of str
        The vehicles' names, in order.
    logs : tuple of RunLog
        One per vehicle, the same steps.
    references : ndarray, shape (V, 3)
        m, each vehicle's reference (in the camera frame: with a driving robot it moves with the camera;
        each log's ``reference_position`` has it per step in the world).
    d_min : float
        m, the separation asked for.
    last_event_s : float
        s, when the last push ended (0: none; a swap starts at 0).
    rows : ndarray of int, shape (K, V)
        Neighbours with separating rows per step and vehicle.
    """

    name: str
    names: tuple[str, ...]
    logs: tuple[RunLog, ...]
    references: F
    d_min: float
    last_event_s: float
    rows: NDArray[np.int64]

    @property
    def time(self) -> F:
        """s, (K,): the step times (every vehicle's)."""
        return self.logs[0].time

    def positions(self) -> F:
        """m, (K, V, 3): every vehicle's true position per step."""
        return np.stack([lg.true_position for lg in self.logs], axis=1)

    def pair_distances(self) -> F:
        """m, (K, P): the distance of each pair ``(i, j)``, ``i < j`` (in :meth:`pairs` order), per step."""
        p = self.positions()
        return np.stack([np.linalg.norm(p[:, i] - p[:, j], axis=1) for i, j in self.pairs()], axis=1) \
            if self.pairs() else np.zeros((p.shape[0], 0))

    def _reference(self, i: int) -> F:
        """m, (K, 3): vehicle ``i``'s reference per step (its log's ``reference_position``: moving with a
        driving robot), or its fixed reference."""
        r = self.logs[i].reference_position
        return np.broadcast_to(self.references[i], self.logs[i].true_position.shape) if r is None else r

    def camera_positions(self) -> F:
        """m, (K, V, 3): every vehicle's true position seen from the camera (:meth:`RunLog.in_camera_frame`;
        the world frame when the camera stands at the origin)."""
        return np.stack([lg.in_camera_frame() for lg in self.logs], axis=1)

    def pairs(self) -> list[tuple[int, int]]:
        """The vehicle pairs ``(i, j)``, ``i < j``."""
        v = len(self.logs)
        return [(i, j) for i in range(v) for j in range(i + 1, v)]

    def min_distance(self) -> F:
        """m, (K,): the smallest pairwise distance per step (inf with one vehicle)."""
        d = self.pair_distances()
        return d.min(axis=1) if d.shape[1] else np.full(d.shape[0], np.inf)

    def stuck(self) -> NDArray[np.bool_]:
        """(K,) bool: steps where some pair within ``2·d_min`` has both speeds below :data:`DEADLOCK_SPEED`
        while both are more than :data:`AWAY_M` from their references."""
        d = self.pair_distances()
        speed = np.stack([np.linalg.norm(lg.true_velocity, axis=1) for lg in self.logs], axis=1)
        away = np.stack([np.linalg.norm(lg.true_position - self._reference(i), axis=1)
                         for i, lg in enumerate(self.logs)], axis=1) > AWAY_M
        slow = speed < DEADLOCK_SPEED
        out = np.zeros(d.shape[0], dtype=bool)
        for c, (i, j) in enumerate(self.pairs()):
            out |= (d[:, c] < 2.0 * self.d_min) & slow[:, i] & slow[:, j] & away[:, i] & away[:, j]
        return out

    def summary(self) -> dict[str, Any]:
        """The team's numbers (docs/teams.md) and ``vehicles``: each vehicle's own :meth:`RunLog.summary`
        with its ``name`` and ``settle_error_m``."""
        t = self.time
        n = t.shape[0]
        dmin = self.min_distance()
        stuck = self.stuck()
        dt = float(t[1] - t[0]) if n > 1 else 1.0
        episodes = 0
        run = 0
        for s in stuck.tolist() + [False]:  # maximal runs of stuck steps at least DEADLOCK_MIN_S long
            if s:
                run += 1
            else:
                episodes += int(run * dt >= DEADLOCK_MIN_S - 1e-9)
                run = 0
        settle_t = self.last_event_s + SETTLE_AFTER_S
        late = t >= settle_t - 1e-9
        vehicles = []
        for i, (name, lg, r) in enumerate(zip(self.names, self.logs, self.references)):
            s = lg.summary()
            s["name"] = name
            s["reference"] = [float(v) for v in r]
            dist = np.linalg.norm(lg.true_position - self._reference(i), axis=1)
            s["settle_error_m"] = round(float(dist[late].max()), 4) if late.any() else None
            s["final_error_m"] = round(float(dist[-1]), 4) if n else None
            vehicles.append(s)
        finite = np.isfinite(dmin)
        errs = [v["settle_error_m"] for v in vehicles]
        return {
            "scenario": self.name,
            "plant": self.logs[0].info.plant,
            "steps": int(n),
            "vehicles_count": len(self.logs),
            "d_min_m": self.d_min,
            "min_separation_m": round(float(dmin.min()), 4) if finite.any() else None,
            "separation_violation_steps": int((dmin < self.d_min).sum()),
            "violation_steps": int(sum(v["violation_steps"] for v in vehicles)),
            "failed_solves": int(sum(v["failed_solves"] for v in vehicles)),
            "fallbacks": int(sum(v["fallbacks"] for v in vehicles)),
            "safe_mode_steps": int(sum(v["safe_mode_steps"] for v in vehicles)),
            "deadlocks": episodes,
            "deadlock_steps": int(stuck.sum()),
            "settle_from_s": round(settle_t, 6),
            "max_settle_error_m": None if any(e is None for e in errs) else max(errs),
            "vehicles": vehicles,
        }

    def save(self, folder: str | Path) -> list[Path]:
        """Each vehicle's log as ``<folder>/<name>.npz`` (:meth:`RunLog.save`, atomic); the paths."""
        out = Path(folder)
        return [lg.save(out / f"{name}.npz") for name, lg in zip(self.names, self.logs)]

    def write_summary(self, path: str | Path) -> Path:
        """:meth:`summary` as JSON, atomically."""
        return atomic_write_json(Path(path), self.summary(), sort_keys=True)


def run_team(team: TeamScenario, seed: int | None = None, progress: Callable[[int], None] | None = None) -> TeamLog:
    """Run a team scenario once: every vehicle in lock, plans exchanged (module docstring).

    Parameters
    ----------
    team : TeamScenario
    seed : int, optional
        Overrides the team's seed (vehicle ``i`` runs with ``seed + i``).
    progress : callable, optional
        ``progress(k)`` after each step of the whole team.
    """
    sep = team.separation
    v = len(team.vehicles)
    scs = [team.vehicle_scenario(i, seed) for i in range(v)]
    worlds = [sc.build_world() for sc in scs]
    ctrls = [Controller(sc.controller, vehicle_id=i) for i, sc in enumerate(scs)]
    recs = [VehicleRecorder(sc, w) for sc, w in zip(scs, worlds)]
    dt = team.control_period
    n = team.steps
    every = max(1, int(round(1.0 / (sep.share_rate_hz * dt))))
    for c, w in zip(ctrls, worlds):
        c.reset(w.initial_position, w.initial_velocity, time=0.0)
    # the mission's start positions, known at t = 0 (exactly: sigma_m, not the filter's initial uncertainty)
    latest: list[SharedPlan] = [dataclasses.replace(c.shared_plan, sigma=sep.sigma_m) for c in ctrls]
    pending: list[tuple[float, SharedPlan]] = []
    after: list[Any] = [None] * v
    rows = np.zeros((n, v), dtype=np.int64)
    for k in range(n):
        t = k * dt
        for item in [p for p in pending if p[0] <= t + 1e-9]:  # delivered by now
            pending.remove(item)
            plan = item[1]
            if plan.time >= latest[plan.vehicle].time:
                latest[plan.vehicle] = plan
        for i in range(v):
            recs[i].before_step(k)
            nbs = [latest[j] for j in range(v) if j != i]
            st, fix, out, elapsed = vehicle_step(worlds[i], ctrls[i], t, dt, after[i], neighbours=nbs)
            after[i] = worlds[i].plant.state()
            recs[i].record(k, st, fix, out, after[i], elapsed)
            rows[k, i] = out.separation_rows
        if k % every == 0:  # published after the whole team has stepped: no vehicle sees another's step early
            for c in ctrls:
                pending.append((t + sep.latency_s, c.shared_plan))
        if progress is not None:
            progress(k)
    return team_log(team, scs, recs, ctrls, rows)


def team_log(team: TeamScenario, scs: list[Any], recs: list[VehicleRecorder], ctrls: list[Any],
             rows: NDArray[np.int64]) -> TeamLog:
    """The :class:`TeamLog` of a team's recorded steps (:func:`run_team`, and the lockstep team over the bus,
    :mod:`fovmpc.realtime.team_sim`): each vehicle's :meth:`VehicleRecorder.finish` with its controller
    (``ctrls``, which score the barrier), its fixed reference, the team's ``rows`` (K, V)."""
    n = rows.shape[0]
    sep = team.separation
    logs = []
    for sc, rec, c in zip(scs, recs, ctrls):
        lg = rec.finish(c, run_info(sc, sc.seed))
        if lg.reference_position is None:  # a standing camera: the fixed reference (a robot's log has its own)
            lg = _with_reference(lg, np.tile(np.asarray(sc.mpc.reference, dtype=float), (n, 1)))
        logs.append(lg)
    last = 0.0
    for veh in team.vehicles:
        for p in veh.pushes:
            last = max(last, p.time + (p.duration if p.face is not None else p.contact))
    return TeamLog(team.name, tuple(x.name for x in team.vehicles), tuple(logs),
                   np.array([x.reference for x in team.vehicles], dtype=float), sep.d_min, last, rows)


def _with_reference(log: RunLog, ref: F) -> RunLog:
    """``log`` with its ``reference_position`` (K, 3) set (the vehicle's fixed reference)."""
    return dataclasses.replace(log, reference_position=ref)
