"""Runs: scenario files, the closed loop, the run record, Monte Carlo studies and sweeps (the paper's
reproduction built on them is :mod:`fovmpc.paper`)."""

from ..lazy import lazy_exports

#: The library's public face: scenarios, one run and its record, Monte Carlo studies, sweeps, the engine
#: that spreads runs over workers, and the statistics of the results. Imported on first use, so that
#: importing one module of the package (the scenario files, say) does not load the others (numba, Dask).
_EXPORTS = {
    "Scenario": ".scenario",
    "ScenarioError": ".scenario",
    "MonteCarloSpec": ".scenario",
    "load_scenario": ".scenario",
    "scenario_from_mapping": ".scenario",
    "SCENARIO_DIR": ".scenario",
    "run_scenario": ".loop",
    "run_team": ".team",
    "TeamLog": ".team",
    "TeamScenario": ".scenario",
    "RunLog": ".log",
    "RunInfo": ".log",
    "run_montecarlo": ".montecarlo",
    "RunStats": ".montecarlo",
    "run_cells": ".montecarlo",
    "chunks_for": ".montecarlo",
    "run_seed": ".montecarlo",
    "load_sweep": ".sweep",
    "sweep_from_mapping": ".sweep",
    "run_sweep": ".sweep",
    "SweepSpec": ".sweep",
    "SweepResult": ".sweep",
    "SweepError": ".sweep",
    "Engine": ".engine",
    "EngineConfig": ".engine",
    "PhaseClock": ".engine",
    "Interval": ".stats",
    "bootstrap_mean": ".stats",
    "wilson": ".stats",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = sorted(_EXPORTS)
