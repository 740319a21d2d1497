"""The RotorPy scenarios (scenarios/rotorpy_*.toml) on the real RotorPy 3.0.0 Hummingbird, no mocks.

The full files run 40-60 s of simulated flight (``fovmpc run``, ``fovmpc repro``; numbers in
docs/rotorpy.md). Here each runs in a short version: the file as it is, with ``duration`` cut to 10-12 s and
only the pushes that end at least ``SETTLE`` s before the new end (a push needs about 2 s to reach its
deepest point and turn around). What is asserted is what the issue asks of the full runs: no step outside
the field of view, a finite barrier at every step, and (with the Kalman filter) a position RMS error below
0.15 m. Every run is seeded by its file, so the numbers are the same on every machine up to libm round-off.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from fovmpc.runs.log import RunLog  # noqa: E402
from fovmpc.runs.loop import run_scenario  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, Scenario, load_scenario  # noqa: E402

#: s kept after the end of the last push in a short version.
SETTLE = 3.0
#: Bound on the estimator's position RMS error in m (the issue's requirement for rotorpy_noisy).
RMS_BOUND = 0.15


def _short(name: str, duration: float, **overrides: Any) -> Scenario:
    """``name`` with ``duration`` s and only the pushes that end ``SETTLE`` s before that."""
    path = SCENARIO_DIR / name
    raw = tomllib.loads(path.read_text())
    keep = []
    for p in raw.get("pushes", []):
        end = p["time"] + (p.get("duration", 1.0) if "face" in p else 0.0)
        if end <= duration - SETTLE:
            keep.append(p)
    return load_scenario(path, {"duration": duration, "pushes": keep, **overrides})


def _summary(sc: Scenario, log: RunLog) -> dict[str, Any]:
    return log.summary()


def _assert_inside(sc: Scenario, log: RunLog) -> dict[str, Any]:
    s = _summary(sc, log)
    assert s["steps"] == sc.steps
    assert s["violation_steps"] == 0, s["excursions"]
    assert s["excursions"] == []
    assert np.all(np.isfinite(log.barrier)), "the barrier left its domain"
    assert s["min_margin_m"] > 0.0
    assert s["failed_solves"] == 0
    assert s["safe_mode_steps"] == 0
    return s


@pytest.fixture(scope="module")
def push_short() -> Scenario:
    sc = _short("rotorpy_push.toml", 12.0)
    assert sc.plant == "rotorpy"
    assert [p.face for p in sc.pushes] == ["+x"]  # the paper's push: 0.07 m from +x, 0.09 m/s outward
    return sc


@pytest.fixture(scope="module")
def push_runs(push_short: Scenario) -> dict[str, RunLog]:
    return {plant: run_scenario(push_short.with_world(plant=plant)) for plant in ("rotorpy", "linear")}


def test_scenario_files_state_what_the_issue_asks() -> None:
    """The full files: RotorPy, 100 Hz loop, fixes and IMU, ≤ 60 s, and each scenario's sensing and disturbance."""
    scs = {n: load_scenario(SCENARIO_DIR / f"rotorpy_{n}.toml") for n in ("push", "noisy", "gusts")}
    for sc in scs.values():
        assert sc.plant == "rotorpy"
        assert sc.duration <= 60.0
        assert sc.controller.rate_hz == 100.0
        assert sc.noise.position_rate_hz == 100.0
        assert sc.noise.accel_std > 0.0 and sc.noise.gyro_std > 0.0
        for p in sc.pushes:
            assert p.time + (p.duration if p.face is not None else 0.0) <= sc.duration - SETTLE
    push, noisy, gusts = scs["push"], scs["noisy"], scs["gusts"]
    assert not push.controller.use_estimator and push.controller.disturbance == "none"
    assert push.noise.position_std == 0.0
    assert push.pushes and all(p.face is not None for p in push.pushes)  # hand pushes to the boundary
    assert noisy.controller.use_estimator and noisy.controller.disturbance == "offset_free"
    assert noisy.noise.position_std == 0.25
    assert noisy.pushes
    assert gusts.duration == 60.0
    assert min(gusts.disturbance.gust_sigma) >= 1.0
    assert np.linalg.norm(gusts.disturbance.wind) == pytest.approx(2.0)


def test_push_short_stays_inside_on_rotorpy(push_short: Scenario, push_runs: dict[str, RunLog]) -> None:
    log = push_runs["rotorpy"]
    s = _assert_inside(push_short, log)
    assert s["min_margin_m"] < 0.075  # the push really reached the boundary (released 0.07 m from it)
    assert log.margin_m[-100:].min() > 1.0  # and the MPC brought the vehicle back to the interior


def test_push_linear_and_rotorpy_give_comparable_smallest_margins(
    push_short: Scenario, push_runs: dict[str, RunLog]
) -> None:
    """Same scenario, ideal inner loop vs RotorPy's Hummingbird: the closest approach differs by ≤ 2 cm.

    Tolerance: the vehicle is released 0.07 m from the face moving outward at v = 0.09 m/s, with the MPC's
    inward acceleration (about 5 m/s²) already commanded during the carry. The linear plant realises it at
    once; RotorPy's attitude loop (critically damped PD, ω_n = √kp_att ≈ 23 rad/s, plus the 5 ms motor lag)
    realises a change of command within about τ = 0.1 s. Even a full τ of coasting would add v·τ ≈ 9 mm,
    so 2 cm bounds the inner-loop effect with a factor of two to spare; a bigger gap is a plant-adapter or
    frame error, not dynamics. (Measured: the two agree to about 0.1 mm, because the vehicle is already
    tilted inward when the hand lets go.)
    """
    sc_r = _summary(push_short, push_runs["rotorpy"])
    sc_l = _summary(push_short, push_runs["linear"])
    assert sc_l["violation_steps"] == 0
    assert abs(sc_r["min_margin_m"] - sc_l["min_margin_m"]) <= 0.02
    t_r = push_runs["rotorpy"].time[int(np.argmin(push_runs["rotorpy"].margin_m))]
    t_l = push_runs["linear"].time[int(np.argmin(push_runs["linear"].margin_m))]
    assert abs(t_r - t_l) <= 0.1  # the closest approach at the same moment (after the release at 8 s)


def test_noisy_short_stays_inside_with_kalman_rms_below_bound() -> None:
    sc = _short("rotorpy_noisy.toml", 10.0)
    assert len(sc.pushes) == 1 and sc.noise.position_std == 0.25
    log = run_scenario(sc)
    s = _assert_inside(sc, log)
    assert s["position_rms_error_m"] < RMS_BOUND  # per axis, as summary() defines it
    err = log.estimate_position - log.true_position
    assert float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) < RMS_BOUND  # and as a 3-D distance
    # the push (0.8 m/s along +x at 6 s, a force over 0.1 s the IMU feels, so the controller counters it at
    # once: 0.16 m of travel, not the 0.3 m of the invisible kinematic push) moved the vehicle, and the fixes
    # really were noisy
    k = int(round(sc.pushes[0].time / sc.control_period))
    assert log.true_velocity[k:k + 30, 0].max() - log.true_velocity[k, 0] > 0.6  # most of the 0.8 m/s impulse
    assert log.true_position[k:, 0].max() - log.true_position[k, 0] > 0.1
    raw = log.measured - log.true_position
    assert 0.2 < float(np.sqrt(np.nanmean(raw**2))) < 0.3


def test_gusts_short_stays_inside_and_the_wind_reaches_the_vehicle() -> None:
    sc = _short("rotorpy_gusts.toml", 10.0)
    log = run_scenario(sc)
    s = _assert_inside(sc, log)
    assert s["position_rms_error_m"] < RMS_BOUND
    # The 2 m/s mean wind (with its gusts) drags the vehicle downwind through RotorPy's aerodynamics: the
    # Eq. (8) estimate sees a mean +x disturbance of several tenths of m/s² once the start-up has passed.
    d = log.disturbance_estimate[log.time >= 2.0]
    assert d[:, 0].mean() > 0.2


def test_gusts_first_second_matches_the_baseline() -> None:
    """The first second of ``rotorpy_gusts.toml`` (Dryden gusts on a 2 m/s wind, Kalman filter) is the one the
    code before the world/run-record change flew, to 1e-9 (``fixtures/rotorpy_gusts_first_1s.json``: the first
    100 steps of its ``fovmpc run`` log), with that code's controller settings: the paper's barrier and the
    per-call warm-start shift, the paper-regime weights and the input cost on u itself (issue 12 made the
    recentred barrier, the time-based shift, the stiffer Q and the offset-free input target the defaults; issue
    14 the 5 ms physics step, RK23, the whole step as the first trial)."""
    ref = json.loads((Path(__file__).parent / "fixtures" / "rotorpy_gusts_first_1s.json").read_text())
    paper_q = [1.0, 1.0, 0.1] * 3  # MPCConfig.paper()'s (the file sets the flight weights, the default now)
    mpc = {"barrier": "paper", "shift": "stage", "Q": paper_q}
    # ... and that code's RotorPy integration: a 2 ms physics step, RK45, solve_ivp choosing its first step
    old = {"duration": 1.0, "controller": {"disturbance": "feedforward", "mpc": mpc},
           "rotorpy": {"physics_dt": 0.002, "method": "RK45", "initial_step": "auto"}}
    log = run_scenario(load_scenario(SCENARIO_DIR / "rotorpy_gusts.toml", old))
    np.testing.assert_allclose(log.margin_m, ref["margin_m"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.true_position, ref["true_position"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.input, ref["input"], rtol=0, atol=1e-9)
