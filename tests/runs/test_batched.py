"""The batched Sec. IV loop: bit for bit against separate control calls on the solver's stage update, to
round-off against run_model (whose plant is NumPy's ``A @ x + B @ u + B @ w``), and its NumPy twin."""

import numpy as np
import pytest

from fovmpc import MPCConfig
from fovmpc.runs.batched import run_model_batch
from fovmpc.runs.log import RunInfo
from fovmpc.runs.model_plant import random_initial_state, run_model, run_model_plant
from fovmpc.solver import BarrierMPC
from fovmpc.world.model_plant import ModelPlant

FIELDS = ("true_state", "mpc_state", "disturbance", "input", "status", "iterations", "barrier", "fallback",
          "margin_m", "disturbance_estimate", "planned", "backtracks", "phase1")


class StageUpdatePlant(ModelPlant):
    """The model plant with the batched kernel's plant step: the solver's own stage update
    (``BarrierMPC.advance``), same draws."""

    def __init__(self, mpc, *args, **kwargs):
        super().__init__(mpc.config, *args, **kwargs)
        self._mpc = mpc

    def step(self, u):
        x = self.x
        super().step(u)
        self.x = self._mpc.advance(x, u, self.B @ self.last_disturbance)


def _separate(cfg, steps, seed, x0, disturbance, feedback):
    """One run as separate BarrierMPC.control calls, the plant moved by the solver's stage update."""
    mpc = BarrierMPC(cfg)
    plant = StageUpdatePlant(mpc, seed, noise=0.5, disturbance=disturbance, x0=x0)
    info = RunInfo(fov=cfg.fov, control_dt=cfg.dt, model_dt=cfg.dt, estimator=False, plant="model",
                   scenario="sec4", seed=seed)
    return run_model_plant(plant, mpc, steps, info, disturbance_feedback=feedback)


def _initial_states(cfg, k, seed):
    rng = np.random.default_rng(seed)
    return np.stack([random_initial_state(cfg, rng) for _ in range(k)])


@pytest.mark.parametrize("feedback", ["none", "previous"])
def test_batch_equals_separate_calls_bit_for_bit(feedback):
    cfg = MPCConfig.paper()
    seeds = [3, 11, 12, 40]
    x0 = _initial_states(cfg, len(seeds), 5)
    x0[0, 0] = 0.97 * 17 * 0.2  # near the x face, moving out: the restart mechanism and phase I get used
    x0[0, 1] = 1.2
    runs = run_model_batch(cfg, 60, seeds, x0=x0, disturbance=2.0, disturbance_feedback=feedback)
    for k, s in enumerate(seeds):
        one = _separate(cfg, 60, s, x0[k], 2.0, feedback)
        for f in FIELDS:
            a, b = getattr(runs[k], f), getattr(one, f)
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), (k, f)
    assert any(r.phase1.any() for r in runs) and any(r.fallback.any() for r in runs)


def test_threads_give_the_same_bits_and_numba_is_restored():
    """1 or 2 numba threads, one run at a time on each, runs pausing for phase I: the same logs."""
    import numba

    cfg = MPCConfig.paper()
    seeds = [3, 11, 12]
    x0 = _initial_states(cfg, len(seeds), 5)
    x0[1, 0], x0[1, 1] = 0.97 * 17 * 0.2, 1.2  # run 1 pauses for phase I, the others go on
    before = numba.get_num_threads()
    a = run_model_batch(cfg, 30, seeds, x0=x0, disturbance=2.0, threads=1)
    b = run_model_batch(cfg, 30, seeds, x0=x0, disturbance=2.0, threads=min(2, numba.config.NUMBA_NUM_THREADS))
    assert numba.get_num_threads() == before
    assert a[1].phase1.any()
    for ra, rb in zip(a, b):
        for f in FIELDS:
            x, y = getattr(ra, f), getattr(rb, f)
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f


def test_batch_matches_run_model_to_round_off():
    """run_model's plant rounds differently in the last bit (NumPy matmuls, kept for the shipped runs'
    exact numbers); over a short run the two loops agree to 1e-9."""
    cfg = MPCConfig.paper()
    seeds = [7, 8]
    x0 = _initial_states(cfg, len(seeds), 9)
    runs = run_model_batch(cfg, 40, seeds, x0=x0)
    for k, s in enumerate(seeds):
        one = run_model(cfg, 40, s, x0=x0[k])
        np.testing.assert_allclose(runs[k].true_state, one.true_state, rtol=0, atol=1e-9)
        np.testing.assert_allclose(runs[k].input, one.input, rtol=0, atol=1e-9)
        assert np.array_equal(runs[k].status, one.status) and np.array_equal(runs[k].fallback, one.fallback)


def test_numpy_twin_agrees():
    cfg = MPCConfig.paper(horizon=6)
    seeds = [1, 2, 3]
    a = run_model_batch(cfg, 25, seeds, disturbance_feedback="previous")
    b = run_model_batch(cfg, 25, seeds, disturbance_feedback="previous", backend="numpy")
    for ra, rb in zip(a, b):
        np.testing.assert_allclose(ra.true_state, rb.true_state, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ra.input, rb.input, rtol=0, atol=1e-12)
        assert np.array_equal(ra.iterations, rb.iterations) and np.array_equal(ra.fallback, rb.fallback)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(steps=0), "steps must be a positive integer"),
        (dict(seeds=[]), "seeds must hold at least one seed"),
        (dict(noise=-1.0), "noise must be ≥ 0"),
        (dict(disturbance=float("nan")), "disturbance must be finite"),
        (dict(disturbance_feedback="all"), "disturbance_feedback must be"),
        (dict(x0=np.zeros((2, 9))), r"x0 must be finite of shape"),
        (dict(threads=0), "threads must be in"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, match):
    args = dict(config=MPCConfig.paper(), steps=5, seeds=[1, 2, 3])
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        run_model_batch(**args)
