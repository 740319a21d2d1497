"""Shared fixtures. Every random draw is seeded."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", max_examples=40, deadline=None, derandomize=True, database=None)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


@pytest.fixture(scope="session")
def engine2():
    """A real Dask LocalCluster of two worker processes, shared by the tests of one pytest process that
    ask for it (tests/runs, tests/paper)."""
    from fovmpc.runs.engine import Engine, EngineConfig

    with Engine(EngineConfig(workers=2, dashboard=False)) as eng:
        yield eng
