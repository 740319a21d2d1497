"""Closed loops for the benchmark: the Sec. IV simulation on the linear model, timed per call, and the
replay of its fed-back states through a peer solver.

Sec. IV (docs/design.md §1): ``x⁺ = A x + B u + B w`` with ``w ~ U[−1, 1]³`` m/s², measurement noise
``U[−0.5, 0.5]`` on each of the nine fed-back state components, start at the reference (``x = 0``).
The controller does not know the disturbance (no estimator in Sec. IV): it is called with ``ω = 0``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..checks import positive_int
from ..config import MPCConfig
from ..model import NU, NX
from ..runs.model_plant import run_model
from ..solver import BarrierMPC, FallbackReason
from ..world.pushes import PushSchedule
from ..world.spec import PushSpec
from .qp import DaqpMPC, OsqpMPC, OsqpSoftMPC, QPSolution

__all__ = ["INTERLEAVE_BLOCK", "LoopRecord", "Peer", "ReplayRecord", "closed_loop", "face_pushes", "interleaved_replays",
           "ours_as_peer", "percentile_over_turns", "replay", "turns_with_peers"]

F = NDArray[np.float64]

#: Bounds of the Sec. IV measurement noise (m, m/s, m·s) and disturbance (m/s²).
NOISE = 0.5
DISTURBANCE = 1.0


@dataclass(frozen=True)
class LoopRecord:
    """One timed closed loop of :class:`fovmpc.BarrierMPC`.

    Attributes
    ----------
    measured : ndarray, shape (T, 9)
        The states fed back to the controller (true state + noise).
    w_model : ndarray, shape (T, 9)
        Disturbance ``ω`` handed to the controller (zeros: Sec. IV has no estimator).
    applied : ndarray, shape (T, 3)
        Inputs applied (after the restart mechanism).
    planned : ndarray, shape (T, 3)
        First input of each step's solve.
    latency_ns : ndarray of int64, shape (T,)
        ``perf_counter_ns`` around each :meth:`BarrierMPC.control` call.
    iterations, backtracks, status : ndarray of int, shape (T,)
    fallback : ndarray of bool, shape (T,)
    phase1 : ndarray of bool, shape (T,)
        Whether the solve needed the phase-I linear program (warm start not strictly feasible).
    true_states : ndarray, shape (T + 1, 9)
    """

    measured: F
    w_model: F
    applied: F
    planned: F
    latency_ns: NDArray[np.int64]
    iterations: NDArray[np.int64]
    backtracks: NDArray[np.int64]
    status: NDArray[np.int64]
    fallback: NDArray[np.bool_]
    phase1: NDArray[np.bool_]
    true_states: F


@dataclass(frozen=True)
class ReplayRecord:
    """A peer solver called on the recorded fed-back states.

    Attributes
    ----------
    latency_ns : ndarray of int64, shape (T,)
    u0 : ndarray, shape (T, 3)
        First input (NaN where the peer returned no solution).
    ok : ndarray of bool, shape (T,)
    iterations : ndarray of int64, shape (T,)
    statuses : dict
        Count of each status string.
    internal_s : ndarray, shape (T,)
        Solve time reported by the solver itself (NaN when it reports none).
    """

    latency_ns: NDArray[np.int64]
    u0: F
    ok: NDArray[np.bool_]
    iterations: NDArray[np.int64]
    statuses: dict[str, int]
    internal_s: F


def closed_loop(
    mpc: BarrierMPC, steps: int, seed: int, x_init: F | None = None, pushes: PushSchedule | None = None
) -> LoopRecord:
    """Run the Sec. IV closed loop (:func:`fovmpc.runs.model_plant.run_model`) for ``steps`` steps, timing
    each :meth:`BarrierMPC.control` call.

    The random draws (per step: noise (9,), then disturbance (3,)) depend only on ``seed``, so two
    controllers run with the same seed see the same noise and disturbance sequence.

    Parameters
    ----------
    mpc : BarrierMPC
        Used as given (call :meth:`BarrierMPC.reset` first for a fresh start).
    steps : int
    seed : int
    x_init : ndarray, shape (9,), optional
        Initial true error state (default: the reference, zeros).
    pushes : PushSchedule, optional
        Applied to the plant at the start of each step (see :func:`face_pushes`).
    """
    run = run_model(mpc.config, int(steps), seed, x0=x_init, noise=NOISE, disturbance=DISTURBANCE, mpc=mpc,
                    pushes=pushes)
    assert run.planned is not None and run.backtracks is not None and run.phase1 is not None
    return LoopRecord(
        run.mpc_state, np.zeros((int(steps), NX)), run.input, run.planned,
        np.rint(run.solve_time_s * 1e9).astype(np.int64), run.iterations, run.backtracks, run.status,
        run.fallback, run.phase1, run.true_state,
    )


class Peer(Protocol):
    """A solver for :func:`replay`: ``call(x0, w)`` is the step a user makes (timed), ``report(out)`` turns its
    output into a :class:`QPSolution` (bookkeeping, not timed: every solver's own result type is kept as it
    comes, so none is timed building the benchmark's record)."""

    def call(self, x0: F, w: F) -> Any: ...

    def report(self, out: Any) -> QPSolution: ...


def replay(peer: Peer, measured: F, w_model: F) -> ReplayRecord:
    """Call a peer on each recorded state, timing each ``peer.call(x0, w)``.

    Parameters
    ----------
    peer : Peer
        E.g. :class:`~fovmpc.bench.qp.DaqpMPC`, :class:`~fovmpc.bench.qp.OsqpMPC`, :func:`ours_as_peer`.
    measured, w_model : ndarray, shape (T, 9)
    """
    T = measured.shape[0]
    lat = np.empty(T, dtype=np.int64)
    u0 = np.empty((T, NU))
    ok = np.empty(T, dtype=bool)
    its = np.empty(T, dtype=np.int64)
    statuses: dict[str, int] = {}
    internal = np.empty(T)
    clock = time.perf_counter_ns
    call, report = peer.call, peer.report
    for k in range(T):
        x0 = measured[k]
        w = w_model[k]
        t0 = clock()
        out = call(x0, w)
        t1 = clock()
        lat[k] = t1 - t0
        s = report(out)
        u0[k] = s.u0
        ok[k] = s.ok
        its[k] = s.iterations
        internal[k] = s.internal_s
        statuses[s.status] = statuses.get(s.status, 0) + 1
    return ReplayRecord(lat, u0, ok, its, statuses, internal)


#: Calls per solver per turn of :func:`interleaved_replays`: long enough that a turn's first calls (caches and
#: branch predictors warmed by the other solvers) matter little, short enough that each solver gets five turns
#: of a 1 000-step run (docs/performance.md).
INTERLEAVE_BLOCK = 200


def interleaved_replays(
    solvers: dict[Any, Peer], measured: F, w_model: F, block: int | None = None
) -> dict[Any, ReplayRecord]:
    """:func:`replay` of several solvers on the same recorded states, taking turns: ``block`` calls of
    each solver in order, then the next ``block`` states. Every solver sees every state once and in order
    (so warm starts are those of a plain replay), and the solvers' calls are spread over the same
    stretch of time: on a shared machine whose speed drifts within minutes, their latencies are then
    measured at the same speeds, and their ratios do not depend on which ran when.

    Parameters
    ----------
    solvers : dict
        Name (any key) → :class:`Peer` (objects keep their warm state between turns).
    measured, w_model : ndarray, shape (T, 9)
    block : int, optional
        Calls per solver per turn (≥ 1; default :data:`INTERLEAVE_BLOCK`).

    Returns
    -------
    dict
        Name → :class:`ReplayRecord` over all T states.
    """
    block = positive_int("block", INTERLEAVE_BLOCK if block is None else block)
    T = measured.shape[0]
    parts: dict[str, list[ReplayRecord]] = {name: [] for name in solvers}
    for a in range(0, T, block):
        for name, peer in solvers.items():
            parts[name].append(replay(peer, measured[a : a + block], w_model[a : a + block]))
    out = {}
    for name, rs in parts.items():
        statuses: dict[str, int] = {}
        for r in rs:
            for k, v in r.statuses.items():
                statuses[k] = statuses.get(k, 0) + v
        out[name] = ReplayRecord(
            np.concatenate([r.latency_ns for r in rs]), np.concatenate([r.u0 for r in rs]),
            np.concatenate([r.ok for r in rs]), np.concatenate([r.iterations for r in rs]), statuses,
            np.concatenate([r.internal_s for r in rs]),
        )
    return out


class _Ours:
    """Ours for :func:`replay`: ``call`` is :meth:`BarrierMPC.control_into` (the hot path: the compiled entry
    of a call without options, no result object), ``report`` reads the call's status and iterations from
    the controller, outside the clock."""

    def __init__(self, mpc: BarrierMPC) -> None:
        self.mpc = mpc
        self._u = np.empty(NU)
        self.call = functools.partial(mpc.control_into, self._u)

    def report(self, reason: FallbackReason) -> QPSolution:
        m = self.mpc
        return QPSolution(self._u.copy(), reason is FallbackReason.NONE, m.last_status.name, m.last_iterations)


def percentile_over_turns(latency_ns: NDArray[np.int64], q: float, block: int | None = None) -> float:
    """The median over the turns of :func:`interleaved_replays` of each turn's ``q``-th percentile, in µs:
    a burst of outside load that falls on one solver's turn inflates that turn's percentile only, where it
    would set the whole replay's p99 (the plain percentile stays the one the targets use).

    Parameters
    ----------
    latency_ns : ndarray of int64, shape (T,)
        One solver's latencies from :func:`interleaved_replays`, in call order.
    q : float
        Percentile in [0, 100].
    block : int, optional
        The turn length it was run with (default :data:`INTERLEAVE_BLOCK`).
    """
    block = positive_int("block", INTERLEAVE_BLOCK if block is None else block)
    turns = [latency_ns[a : a + block] for a in range(0, latency_ns.shape[0], block)]
    return float(np.median([np.percentile(t, q) for t in turns]) / 1e3)


def ours_as_peer(mpc: BarrierMPC) -> Peer:
    """Ours for :func:`replay`: ``call`` is one warm closed-loop step through :meth:`BarrierMPC.control_into`,
    the documented hot path (the same step as the :meth:`BarrierMPC.control` that :func:`closed_loop` times,
    bit for bit, without building its result; the ``overhead`` section measures that difference); replayed
    from a fresh controller on a loop's recorded states it makes the same calls, so the same inputs."""
    return _Ours(mpc)


def turns_with_peers(config: MPCConfig, rec: LoopRecord, soft: bool = False) -> tuple[dict[str, ReplayRecord], bool]:
    """Ours, DAQP and OSQP taking turns (:func:`interleaved_replays`) on the states of a loop ``rec`` of
    :func:`closed_loop` with ``config``: ours from a fresh controller, which makes the loop's calls again.
    With ``soft``, also OSQP on the soft-constrained QP (:class:`~fovmpc.bench.qp.OsqpSoftMPC`).

    Returns
    -------
    records : dict
        ``"ours"``, ``"daqp"``, ``"osqp"`` (and ``"osqp_soft"``) → :class:`ReplayRecord`.
    same_inputs : bool
        Whether ours applied the loop's inputs exactly (the replay made the same calls).
    """
    peers: dict[str, Peer] = {"ours": ours_as_peer(BarrierMPC(config)), "daqp": DaqpMPC(config),
                              "osqp": OsqpMPC(config)}
    if soft:
        peers["osqp_soft"] = OsqpSoftMPC(config)
    turns = interleaved_replays(peers, rec.measured, rec.w_model)
    return turns, bool(np.array_equal(turns["ours"].u0, rec.applied))


def face_pushes(config: MPCConfig, steps: int, period: int = 20, margin: float = 0.3, speed: float = 1.5,
                duration: float = 0.3) -> PushSchedule:
    """Hand pushes toward the faces of the field of view for :func:`closed_loop`: every ``period`` steps
    (from step ``period`` on, while inside ``steps``) the vehicle is carried over ``duration`` s to
    ``margin`` m from the +x, +y, −x, −y face in turn and released moving outward at ``speed`` m/s (the
    paper's hand push, :class:`~fovmpc.world.spec.PushSpec`, kinematic: the vehicle lands exactly there). It makes the field-of-view and input
    constraints active, so the QP peers iterate.

    Parameters
    ----------
    config : MPCConfig
        Its ``dt`` (s) and field of view.
    steps : int
        Length of the run in steps.
    period : int
        Steps between pushes (≥ 1).
    margin : float
        m from the face at the release (> 0).
    speed : float
        m/s outward at the release (≥ 0).
    duration : float
        s, how long the hand carries the vehicle (> 0).

    Returns
    -------
    PushSchedule
        A fresh (stateful) schedule: build one per run.
    """
    period = positive_int("face_pushes.period", period)
    faces = ("+x", "+y", "-x", "-y")
    specs = [PushSpec(time=k * config.dt, face=faces[j % 4], margin=margin, speed=speed, duration=duration,
                      model="kinematic")
             for j, k in enumerate(range(period, int(steps), period))]
    return PushSchedule(specs, config.fov)
