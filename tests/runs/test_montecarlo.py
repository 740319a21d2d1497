"""Monte Carlo: same seeds per arm, the same numbers serially and on two Dask workers, chains detected."""

import dataclasses

import numpy as np
import pytest

from fovmpc.runs.loop import run_scenario
from fovmpc.runs.montecarlo import Chunk, chunks_for, ends_in_chain, run_chunk, run_montecarlo, run_seed, score_run
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


@pytest.fixture(scope="module")
def short():
    return load_scenario(SCENARIO_DIR / "fig2_montecarlo.toml", {"duration": 4.0})


def test_chain_definition():
    assert ends_in_chain(np.array([0, 0, 2, 2, 2]), 3)
    assert not ends_in_chain(np.array([2, 2, 2, 0, 2]), 3)
    assert not ends_in_chain(np.array([2, 2]), 3)


def test_chunks_cover_every_run_once():
    cells = [object(), object()]
    ch = chunks_for(cells, 7, 3, chunk_runs=3)  # type: ignore[arg-type]
    assert [(c.cell, c.first, c.count) for c in ch] == [(0, 0, 3), (0, 3, 3), (0, 6, 1), (1, 0, 3), (1, 3, 3), (1, 6, 1)]
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="runs must be a positive integer"):
            chunks_for(cells, bad, 3)  # type: ignore[arg-type]


def test_chunking_does_not_change_the_numbers(short):
    sc = short.with_arm("paper_no_restart")
    whole = run_chunk(Chunk(0, sc, 5, 0, 4))
    split = [s for c in chunks_for([sc], 4, 5, chunk_runs=1) for s in run_chunk(c)]
    assert whole == split
    assert [s.seed for s in whole] == [run_seed(5, i) for i in range(4)]


def test_score_run_counts_what_the_log_holds(short):
    sc = short.with_world(disturbance=dataclasses.replace(short.disturbance, uniform_accel=5.0))
    sc = sc.with_arm("paper_no_restart")
    seed = run_seed(sc.seed, 3)
    log = run_scenario(sc, seed=seed)
    s = score_run(log, 3, seed, sc.mpc.reference, 10)
    assert s.steps == log.steps == 40
    assert s.failed_solves == int((log.status > 0).sum())
    assert s.violation_steps == int((log.margin_m <= 0).sum())
    assert s.min_margin_m == log.summary()["min_margin_m"] == pytest.approx(float(log.margin_m.min()), rel=1e-11)
    rms = np.sqrt(np.mean(np.sum((log.true_position - np.array(sc.mpc.reference)) ** 2, axis=1)))
    assert s.tracking_rms_m == pytest.approx(rms, rel=1e-12)


def test_dask_equals_serial_bit_for_bit(short, engine2):
    runs = 5
    par = run_montecarlo(short, runs, engine2, chunk_runs=2)
    for arm in short.montecarlo.arms:
        serial = run_chunk(Chunk(0, short.with_arm(arm), short.seed, 0, runs))
        assert par[arm] == serial  # dataclass equality: every float compared exactly
    # every arm sees the same seeds
    seeds = {arm: [s.seed for s in lst] for arm, lst in par.items()}
    assert len({tuple(v) for v in seeds.values()}) == 1
    assert seeds["paper_restart"] == [run_seed(short.seed, i) for i in range(runs)]


def test_needs_a_montecarlo_table(short, engine2):
    with pytest.raises(ValueError, match="has no \\[montecarlo\\] table"):
        run_montecarlo(dataclasses.replace(short, montecarlo=None), 2, engine2)


@pytest.mark.parametrize("arm", ["paper_restart", "feasible_restart_recovery"])
def test_batched_chunk_agrees_with_separate_runs(short, arm):
    """``[montecarlo] batched = true``: the chunk's runs in one numba call; the plant's stage update rounds
    differently in the last bit, so the logs agree with run_scenario's to round-off, not bit for bit."""
    sc = short.with_arm(arm)
    sc_b = dataclasses.replace(sc, montecarlo=dataclasses.replace(sc.montecarlo, batched=True))
    from fovmpc.runs.montecarlo import batched_logs

    seeds = [run_seed(7, i) for i in range(3)]
    for log, s in zip(batched_logs(sc_b, seeds), seeds):
        one = run_scenario(sc, seed=s)
        np.testing.assert_allclose(log.true_state, one.true_state, rtol=0, atol=1e-9)
        np.testing.assert_allclose(log.input, one.input, rtol=0, atol=1e-9)
        assert np.array_equal(log.status, one.status) and np.array_equal(log.fallback, one.fallback)
        assert log.info == one.info
    stats = run_chunk(Chunk(0, sc_b, 7, 0, 3))
    assert [s.seed for s in stats] == seeds and [s.steps for s in stats] == [sc.steps] * 3


def test_batched_montecarlo_refuses_what_it_does_not_implement(short):
    mc = dataclasses.replace(short.montecarlo, batched=True)
    with pytest.raises(ValueError, match="montecarlo.batched runs the model plant without pushes only"):
        dataclasses.replace(short.with_world(plant="linear"), montecarlo=mc)
    with pytest.raises(ValueError, match="montecarlo.batched must be true or false"):
        dataclasses.replace(short.montecarlo, batched=1)


@pytest.mark.parametrize("arm", ["paper_restart", "feasible_restart_recovery"])
def test_batched_chunk_on_lanes_equals_the_threaded_batch(short, arm):
    """``[montecarlo] lanes = 2``: the batched chunk's solves on lanes (the paper line search's arm keeps the
    threaded batch, which the lanes do not implement): the same logs to 1e-12."""
    sc = short.with_arm(arm)
    sc_b = dataclasses.replace(sc, montecarlo=dataclasses.replace(sc.montecarlo, batched=True))
    sc_l = dataclasses.replace(sc, montecarlo=dataclasses.replace(sc.montecarlo, batched=True, lanes=2))
    from fovmpc.runs.montecarlo import batched_logs

    seeds = [run_seed(7, i) for i in range(3)]
    for a, b in zip(batched_logs(sc_b, seeds), batched_logs(sc_l, seeds)):
        np.testing.assert_allclose(b.input, a.input, rtol=0, atol=1e-12)
        assert np.array_equal(a.status, b.status) and np.array_equal(a.iterations, b.iterations)
        assert a.info == b.info
    with pytest.raises(ValueError, match="montecarlo.lanes needs montecarlo.batched = true"):
        dataclasses.replace(short.montecarlo, lanes=4)
    with pytest.raises(ValueError, match="montecarlo.lanes"):
        dataclasses.replace(short.montecarlo, batched=True, lanes=0)
