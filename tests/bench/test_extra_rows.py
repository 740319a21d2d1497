"""The ``extra_rows`` section of ``fovmpc bench`` on tiny sizes (its structure and its checks, no timing)."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.bench import format_table
from fovmpc.bench import loop as lp
from fovmpc.bench.common import BenchSizes
from fovmpc.bench.extra_rows import D_MIN_M, NEIGHBOUR_M, extra_rows_section, neighbour_rows
from fovmpc.bench.runner import run_bench


def test_extra_rows_section_runs_and_checks_itself() -> None:
    cfg = MPCConfig()
    rec = lp.closed_loop(BarrierMPC(cfg), 60, seed=3)
    sizes = BenchSizes(extra_rows_steps=40, warmup=3)
    out = extra_rows_section(cfg, sizes, rec, lambda msg: None)
    for k in ("single", "room", "rows"):
        assert out[k]["n"] == 40 and out[k]["median_us"] > 0.0
    assert out["room_same_inputs"]  # room for rows and none given: the single controller, bit for bit
    assert out["rows_fallbacks"] == 0 and out["rows_min_slack_m"] > 0.0
    assert out["median_rows_over_single"] == out["rows"]["median_us"] / out["single"]["median_us"]


def test_the_section_in_a_bench_run() -> None:
    pytest.importorskip("osqp")
    pytest.importorskip("daqp")
    pytest.importorskip("cvxpy")
    sizes = BenchSizes(steps=40, clarabel_calls=1, extra_rows_steps=30, warmup=2)
    result = run_bench(sizes, seed=1, sections=("closed_loop", "extra_rows"))
    assert result["extra_rows"]["rows"]["n"] == 30
    assert result["targets"]["extra_rows_step_le_1.5_single"] in (True, False)
    assert "extra rows:" in format_table(result)


def test_neighbour_rows_are_the_buffered_planes() -> None:
    G, b = neighbour_rows(10)
    assert G.shape == (10, 3, 3) and b.shape == (10, 3)
    np.testing.assert_allclose(np.linalg.norm(G, axis=2), 1.0)
    np.testing.assert_allclose(G[..., 2], 0.0)
    np.testing.assert_allclose(b, 0.5 * NEIGHBOUR_M - 0.5 * D_MIN_M)
    # the neighbour (NEIGHBOUR_M away along each normal) keeps D_MIN_M from any point on our side
    for j in range(3):
        p_nb = NEIGHBOUR_M * G[0, j]
        p_on_plane = b[0, j] * G[0, j]
        assert np.linalg.norm(p_nb - p_on_plane) >= 0.5 * NEIGHBOUR_M + 0.5 * D_MIN_M - 1e-12
