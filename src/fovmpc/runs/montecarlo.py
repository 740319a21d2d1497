"""Monte Carlo over random initial states: cells (arms, or any scenario variants) on the same seeds,
in chunks of runs on the Dask engine (:mod:`fovmpc.runs.engine`).

Run ``i`` of every cell uses the seed ``run_seed(base_seed, i) = SeedSequence([base_seed, i])``: the same
initial state, noise and disturbance draws whatever the cell, the chunking and the number of workers, so
the numbers depend on the seed only (and cells are compared on common random numbers).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..checks import positive_int
from ..model import NX, POS, VEL
from ..world.build import WorldSeeds, initial_state
from .engine import Engine, EngineConfig
from .log import RunLog
from .loop import run_info, run_scenario
from .scenario import Scenario

__all__ = [
    "CHUNK_RUNS",
    "Chunk",
    "RunStats",
    "chunks_for",
    "ends_in_chain",
    "run_cells",
    "batched_logs",
    "run_chunk",
    "run_montecarlo",
    "run_seed",
    "score_run",
    "stats_row",
]

#: Default runs per task. A model-plant run of 30 s takes ~0.2–0.5 s here; 20 runs make tasks of several
#: seconds, against a per-task scheduling cost of milliseconds (``benchmarks/sweep_engine.py``).
CHUNK_RUNS = 20
#: Chain length when a scenario has no ``[montecarlo]`` table.
DEFAULT_CHAIN_STEPS = 10


@dataclass(frozen=True)
class RunStats:
    """The scored numbers of one run (deterministic for a seed: no wall-clock times).

    Attributes
    ----------
    run : int
        Run index ``i`` within its cell.
    seed : int
        ``run_seed(base_seed, run)``.
    steps : int
        Control steps.
    failed_solves : int
        Solves that did not end ``SOLVED`` (safe-mode steps, which do not solve, excluded).
    violation_steps : int
        Steps whose true position after the step is not strictly inside the field of view.
    fallbacks : int
        Steps flown by the restart mechanism (or hover).
    chain : bool
        The run ended in a chain of failures (its last ``chain_steps`` solves all failed).
    first_failure_s : float or None
        Time of the first failed solve, s.
    min_margin_m : float
        Smallest signed distance to the boundary over the run, m (negative: it left).
    tracking_rms_m : float
        RMS distance of the true position from the hover reference (the moving reference with a driving
        robot), m.
    max_barrier : float or None
        Largest finite barrier value ``φ_x + φ_u`` (None: never finite).
    """

    run: int
    seed: int
    steps: int
    failed_solves: int
    violation_steps: int
    fallbacks: int
    chain: bool
    first_failure_s: float | None
    min_margin_m: float
    tracking_rms_m: float
    max_barrier: float | None

    @property
    def ever_outside(self) -> bool:
        """The run left the field of view at least once."""
        return self.violation_steps > 0


def run_seed(base_seed: int, run: int) -> int:
    """The seed of Monte Carlo run ``run``."""
    return int(np.random.SeedSequence([base_seed, run]).generate_state(1)[0])


def ends_in_chain(status: np.ndarray, chain_steps: int) -> bool:
    """Whether the last ``chain_steps`` solves all failed (the run ended in a chain of failures)."""
    tail = status[-chain_steps:]
    return bool(tail.size == chain_steps and np.all(tail != 0))


def score_run(log: RunLog, run: int, seed: int, reference: Sequence[float], chain_steps: int) -> RunStats:
    """The :class:`RunStats` of one run's log.

    Parameters
    ----------
    log : RunLog
        The run.
    run, seed : int
        Its index and seed.
    reference : (3,)
        Hover reference, m (for the tracking error; a run with a driving robot uses its log's distance from
        the moving reference).
    chain_steps : int
        Failed solves at the end that make a chain.
    """
    s = log.summary()  # the run record's one set of summary numbers
    status = log.status
    failed = np.nonzero((status != 0) & (status >= 0))[0]
    if "tracking_rms_m" in s:  # a driving robot: the distance from the moving reference
        tracking = float(s["tracking_rms_m"])
    else:
        tracking = float(np.sqrt(np.mean(np.sum((log.true_position - np.asarray(reference, dtype=float)) ** 2, axis=1))))
    return RunStats(
        run=run,
        seed=seed,
        steps=s["steps"],
        failed_solves=s["failed_solves"],
        violation_steps=s["violation_steps"],
        fallbacks=s["fallbacks"],
        chain=ends_in_chain(status, chain_steps),
        first_failure_s=float(log.time[failed[0]]) if failed.size else None,
        min_margin_m=s["min_margin_m"],
        tracking_rms_m=tracking,
        max_barrier=s["max_barrier"],
    )


@dataclass(frozen=True)
class Chunk:
    """One task: runs ``first … first + count − 1`` of cell ``cell`` (a scenario), seeded from ``base_seed``."""

    cell: int
    scenario: Scenario
    base_seed: int
    first: int
    count: int

    @property
    def runs(self) -> range:
        return range(self.first, self.first + self.count)


def run_chunk(chunk: Chunk) -> list[RunStats]:
    """Run a chunk (in a worker, or here): one :class:`RunStats` per run, in run order.

    With ``[montecarlo] batched = true`` the chunk's runs advance together (:func:`batched_logs`)."""
    sc = chunk.scenario
    chain = sc.montecarlo.chain_steps if sc.montecarlo is not None else DEFAULT_CHAIN_STEPS
    seeds = [run_seed(chunk.base_seed, i) for i in chunk.runs]
    if sc.montecarlo is not None and sc.montecarlo.batched:
        logs = batched_logs(sc, seeds)
    else:
        logs = [run_scenario(sc, seed=s) for s in seeds]
    return [score_run(log, i, s, sc.mpc.reference, chain) for log, i, s in zip(logs, chunk.runs, seeds)]


def batched_logs(scenario: Scenario, seeds: Sequence[int]) -> list[RunLog]:
    """``run_scenario(scenario, seed=s)`` for every seed, advanced together in one numba call
    (:func:`fovmpc.runs.batched.run_model_batch`): the same world (initial state, the plant's noise and
    disturbance draws, disturbance feedback) and run metadata; the plant moves with the solver's stage
    update, so the logs agree with ``run_scenario``'s to round-off.

    Raises
    ------
    ValueError
        A plant other than the model plant, or pushes (not implemented by the batched loop).
    """
    if scenario.plant != "model" or scenario.pushes:
        what = f"plant = {scenario.plant!r}" if scenario.plant != "model" else f"{len(scenario.pushes)} pushes"
        raise ValueError(f"the batched Monte Carlo runs the model plant without pushes only, got {what}")
    from .batched import run_model_batch

    cfg = scenario.mpc
    x0 = np.zeros((len(seeds), NX))
    for k, s in enumerate(seeds):
        p0, v0 = initial_state(scenario.world, scenario.mpc, s)
        x0[k, POS] = p0 - cfg.reference
        x0[k, VEL] = v0
    return run_model_batch(
        cfg, scenario.steps, [WorldSeeds.of(s).plant for s in seeds], x0=x0, noise=scenario.noise.state_uniform,
        disturbance=scenario.disturbance.uniform_accel, disturbance_feedback=scenario.disturbance.feedback,
        infos=[run_info(scenario, s) for s in seeds],
        lanes=scenario.montecarlo.lanes if scenario.montecarlo is not None else None,
    )


def chunks_for(cells: Sequence[Scenario], runs: int, base_seed: int, chunk_runs: int = CHUNK_RUNS) -> list[Chunk]:
    """Split ``runs`` runs of every cell into chunks of at most ``chunk_runs`` (the last one shorter)."""
    runs = positive_int("runs", runs)
    chunk_runs = positive_int("chunk", chunk_runs)
    per = math.ceil(runs / chunk_runs)
    return [
        Chunk(c, sc, base_seed, k * chunk_runs, min(chunk_runs, runs - k * chunk_runs))
        for c, sc in enumerate(cells)
        for k in range(per)
    ]


def run_cells(
    engine: Engine,
    chunks: Sequence[Chunk],
    on_chunk: Callable[[Chunk, list[RunStats]], Any] | None = None,
    keys: Sequence[str] | None = None,
) -> dict[int, list[RunStats]]:
    """Run chunks on the engine; ``on_chunk(chunk, stats)`` as each finishes (in completion order).

    Returns
    -------
    dict
        cell → its runs' :class:`RunStats`, in run order (only the runs of the given chunks).
    """
    out: dict[int, list[RunStats]] = {}
    for i, stats in engine.as_completed(run_chunk, chunks, keys=keys):
        out.setdefault(chunks[i].cell, []).extend(stats)
        if on_chunk is not None:
            on_chunk(chunks[i], stats)
    for lst in out.values():
        lst.sort(key=lambda s: s.run)
    return out


def run_montecarlo(
    scenario: Scenario,
    runs: int,
    engine: Engine | None = None,
    tick: Callable[[int], Any] | None = None,
    arms: Collection[str] | None = None,
    chunk_runs: int = CHUNK_RUNS,
) -> dict[str, list[RunStats]]:
    """Run every arm of ``scenario.montecarlo`` (or ``arms``) on ``runs`` seeds.

    Parameters
    ----------
    scenario : Scenario
        With a ``[montecarlo]`` table.
    runs : int
        Runs per arm, > 0.
    engine : Engine, optional
        A started engine; default: an embedded cluster for this call.
    tick : callable, optional
        ``tick(n)`` after each chunk of ``n`` runs (a progress bar's ``update``).
    arms : collection of str, optional
        Arms to run (default: the scenario's).
    chunk_runs : int
        Runs per task.

    Returns
    -------
    dict
        arm → list of :class:`RunStats` in run order.
    """
    if scenario.montecarlo is None:
        raise ValueError(f"scenario {scenario.name!r} has no [montecarlo] table")
    names = list(arms if arms is not None else scenario.montecarlo.arms)
    chunks = chunks_for([scenario.with_arm(a) for a in names], runs, scenario.seed, chunk_runs)

    def done(chunk: Chunk, stats: list[RunStats]) -> None:
        if tick is not None:
            tick(len(stats))

    if engine is None:
        with Engine(EngineConfig()) as eng:
            res = run_cells(eng, chunks, done)
    else:
        res = run_cells(engine, chunks, done)
    return {a: res[c] for c, a in enumerate(names)}


def stats_row(stats: RunStats) -> dict[str, Any]:
    """A :class:`RunStats` as a flat row (column → value)."""
    return dataclasses.asdict(stats)
