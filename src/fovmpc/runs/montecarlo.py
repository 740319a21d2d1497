"""Monte Carlo over random initial states, several solver arms on the same seeds, spread over processes.

Run ``i`` of every arm uses the seed ``SeedSequence([scenario.seed, i])``: the same initial state,
noise and disturbance draws whatever the arm and whatever the number of processes, so the numbers
depend on the seed only.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..threads import SINGLE_THREAD_ENV
from .log import RunLog
from .loop import run_scenario
from .scenario import Scenario

__all__ = ["RunStats", "run_seed", "run_montecarlo", "ends_in_chain", "parallel_map"]


@dataclass(frozen=True)
class RunStats:
    """The scored numbers of one Monte Carlo run."""

    arm: str
    run: int
    seed: int
    steps: int
    failed_solves: int
    violation_steps: int
    fallbacks: int
    chain: bool
    first_failure_s: float | None
    solve_time_s: np.ndarray


def run_seed(base_seed: int, run: int) -> int:
    """The seed of Monte Carlo run ``run``."""
    return int(np.random.SeedSequence([base_seed, run]).generate_state(1)[0])


def ends_in_chain(status: np.ndarray, chain_steps: int) -> bool:
    """Whether the last ``chain_steps`` solves all failed (the run ended in a chain of failures)."""
    tail = status[-chain_steps:]
    return bool(tail.size == chain_steps and np.all(tail != 0))


def _one(args: tuple[Scenario, str, int, int, bool]) -> tuple[RunStats, RunLog | None]:
    sc, arm, run, seed, keep = args
    log = run_scenario(sc, seed=seed)
    status = log.status
    failed = np.nonzero(status != 0)[0]
    chain_steps = sc.montecarlo.chain_steps if sc.montecarlo is not None else 10
    stats = RunStats(
        arm=arm,
        run=run,
        seed=seed,
        steps=log.steps,
        failed_solves=int((status != 0).sum()),
        violation_steps=int((log.margin_m <= 0).sum()),
        fallbacks=int(log.fallback.sum()),
        chain=ends_in_chain(status, chain_steps),
        first_failure_s=float(log.time[failed[0]]) if failed.size else None,
        solve_time_s=log.solve_time_s,
    )
    return stats, (log if keep else None)


def _init_worker() -> None:
    for var, value in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(var, value)


def parallel_map(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int, tick: Callable[[], None] | None = None) -> list[Any]:
    """``[fn(x) for x in items]`` over ``jobs`` processes, results in input order."""
    out: list[Any] = []
    if jobs <= 1 or len(items) <= 1:
        for it in items:
            out.append(fn(it))
            if tick:
                tick()
        return out
    with ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker) as pool:
        for res in pool.map(fn, items, chunksize=max(1, len(items) // (8 * jobs))):
            out.append(res)
            if tick:
                tick()
    return out


def run_montecarlo(
    scenario: Scenario,
    runs: int,
    jobs: int = 1,
    keep_runs: Sequence[int] = (),
    tick: Callable[[], None] | None = None,
) -> dict[str, list[tuple[RunStats, RunLog | None]]]:
    """Run every arm of ``scenario.montecarlo`` on ``runs`` seeds; logs are kept for ``keep_runs``.

    Returns
    -------
    dict
        arm → list (in run order) of ``(RunStats, RunLog or None)``.
    """
    if scenario.montecarlo is None:
        raise ValueError(f"scenario {scenario.name!r} has no [montecarlo] table")
    if runs <= 0:
        raise ValueError(f"runs must be positive, got {runs!r}")
    keep = set(keep_runs)
    tasks = []
    for arm in scenario.montecarlo.arms:
        sc = scenario.with_arm(arm)
        for i in range(runs):
            tasks.append((sc, arm, i, run_seed(scenario.seed, i), i in keep))
    results = parallel_map(_one, tasks, jobs, tick)
    out: dict[str, list[tuple[RunStats, RunLog | None]]] = {arm: [] for arm in scenario.montecarlo.arms}
    for stats, log in results:
        out[stats.arm].append((stats, log))
    return out
