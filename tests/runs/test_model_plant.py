"""The Sec. IV closed loop on the augmented model."""

import numpy as np
import pytest

from fovmpc import MPCConfig
from fovmpc.model import POS
from fovmpc.runs.model_plant import random_initial_state, run_model


def test_600_steps_stay_inside_with_restart():
    cfg = MPCConfig(restart=True, barrier="paper")  # the paper's barrier: its pull toward the band's middle
    run = run_model(cfg, 600, seed=3)
    s = run.summary()
    assert s["violation_steps"] == 0 and (run.margin_m > 0).all()
    assert s["failed_solves"] == 0 and not run.fallback.any()
    assert np.isfinite(run.barrier).all()
    # it regulates x and y about the reference; in z the barrier pulls toward the middle of the
    # [16, 19] m band (above the 17 m reference) and the integral action slowly pulls it back
    e = run.true_state[:, POS]
    assert np.abs(e[100:, :2].mean(axis=0)).max() < 0.3
    assert 0.0 < e[-100:, 2].mean() < e[50:150, 2].mean() < 1.0


def test_seeded_runs_are_reproducible():
    a = run_model(MPCConfig(), 50, seed=11)
    b = run_model(MPCConfig(), 50, seed=11)
    c = run_model(MPCConfig(), 50, seed=12)
    np.testing.assert_array_equal(a.true_state, b.true_state)
    assert not np.array_equal(a.true_state, c.true_state)


def test_random_initial_states_are_inside(rng):
    cfg = MPCConfig()
    for _ in range(50):
        x = random_initial_state(cfg, rng)
        assert cfg.fov.contains(x[POS] + cfg.reference)
        assert np.all(np.abs(x[[1, 4, 7]]) <= 1.0)


def test_bad_arguments():
    with pytest.raises(ValueError, match="steps"):
        run_model(MPCConfig(), 0, seed=0)
    with pytest.raises(ValueError, match="noise"):
        run_model(MPCConfig(), 5, seed=0, noise=-1.0)
