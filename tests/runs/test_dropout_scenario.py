"""scenarios/rotorpy_dropout.toml on the linear plant (the RotorPy numbers are in docs/flying.md): a 0.5 s
fix dropout at the release of a push to 0.1 m from a face, then a 5 s dropout that ends braking."""

from __future__ import annotations

import numpy as np

from fovmpc.runs.loop import run_scenario
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def test_dropouts_are_ridden_through_then_braked() -> None:
    sc = load_scenario(SCENARIO_DIR / "rotorpy_dropout.toml", {"plant": "linear"})
    assert sc.noise.dropouts == ((8.0, 8.5), (18.0, 23.0))
    log = run_scenario(sc)
    t = log.time
    assert (log.margin_m <= 0).sum() == 0
    release = (t >= 8.0) & (t < 12.0)
    assert log.margin_m[release].min() >= 0.08
    assert not log.safe_mode[release].any()  # 0.5 s: predicted through, never braked
    k_end = int(np.searchsorted(t, 22.99))
    assert log.safe_mode[k_end]  # the 5 s dropout ends braking, not drifting
    braking = log.safe_mode & (t < 23.0)
    assert braking.sum() > 300 and t[braking][0] > 18.0 + sc.controller.dropout_limit_s - 0.02
    assert np.linalg.norm(log.true_velocity[k_end]) < 0.2
    assert not log.safe_mode[t >= 23.05].any()  # back to the MPC at the first fix
