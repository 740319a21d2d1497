"""A real Dask LocalCluster of two worker processes, shared by the runs tests of one pytest process."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def engine2():
    from fovmpc.runs.engine import Engine, EngineConfig

    with Engine(EngineConfig(workers=2, dashboard=False)) as eng:
        yield eng
