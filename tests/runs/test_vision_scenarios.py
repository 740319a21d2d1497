"""The shipped camera-in-the-loop scenarios, flown on the cheap linear plant for a few seconds: inside the field
of view, no NaN command, every frame detected, fixes within 1 % of range, the summary's vision keys."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("cv2")

from fovmpc.runs.log import RunLog  # noqa: E402
from fovmpc.runs.loop import run_scenario  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario  # noqa: E402

KEYS = ("vision_frames", "detection_rate", "vision_latency_s", "fix_error_median_m", "fix_error_p95_m", "vision")


def _short(name: str, duration: float) -> tuple[object, RunLog]:
    sc = load_scenario(SCENARIO_DIR / f"{name}.toml", {"plant": "linear"})
    sc = dataclasses.replace(sc.with_world(pushes=tuple(p for p in sc.pushes if p.time < duration - 1.0)),
                             duration=duration)
    return sc, run_scenario(sc)


@pytest.mark.parametrize(("name", "duration", "range_m"),
                         [("rotorpy_vision", 7.5, 17.0), ("robot_figure8_vision", 4.0, 17.0),
                          ("lab_vision", 7.5, 3.0)])
def test_closed_loop_scenarios_on_the_linear_plant(name: str, duration: float, range_m: float) -> None:
    sc, log = _short(name, duration)
    s = log.summary()
    assert s["violation_steps"] == 0
    assert not np.isnan(log.command).any()
    for k in KEYS:
        assert k in s, k
    cam = sc.world.camera.camera()
    assert s["vision_frames"] == int(np.floor(duration * cam.fps - 1e-9)) + 1
    assert s["detection_rate"] >= 0.99
    dt = sc.control_period
    assert cam.latency - 1e-9 <= s["vision_latency_s"] <= cam.latency + dt + 1e-9
    assert 0.0 < s["fix_error_median_m"] <= 0.01 * range_m
    # the estimate follows the camera: once the filter has converged and before the first push (a push is
    # a velocity jump the IMU does not see: the innovation gate refuses the fixes for a while after it)
    k0, k1 = int(2.0 / dt), int(min([duration] + [p.time for p in sc.pushes]) / dt)
    err = np.linalg.norm(log.estimate_position[k0:k1] - log.true_position[k0:k1], axis=1)
    assert np.sqrt(np.mean(err**2)) < 3.0 * s["fix_error_p95_m"]


def test_the_vision_record_survives_save_and_load(tmp_path) -> None:  # noqa: ANN001
    _, log = _short("lab_vision", 1.0)
    back = RunLog.load(log.save(tmp_path / "run.npz"))
    for k in ("vision_frames", "vision_fixes", "fix_latency_s", "fix_error_m", "vision_time_s"):
        np.testing.assert_array_equal(getattr(back, k), getattr(log, k))
    assert back.summary()["detection_rate"] == log.summary()["detection_rate"]


def test_latency_is_fused_at_capture_time_not_ignored() -> None:
    """The figure-eight camera run with a 100 ms latency: fused at the capture time, the estimate of the
    vehicle (following the robot at 1 m/s) is far better than with the latency ignored (fused as if taken
    now, 0.1 s × 1 m/s behind)."""
    sc = load_scenario(SCENARIO_DIR / "robot_figure8_vision.toml",
                       {"plant": "linear", "camera": {"latency": 0.1}, "controller": {"gates": {"max_fix_age_s": 0.2}}})
    sc = dataclasses.replace(sc, duration=6.0)
    rms = {}
    for delayed in (True, False):
        s = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, delayed_fixes=delayed))
        log = run_scenario(s)
        assert log.summary()["violation_steps"] == 0
        k0 = int(3.0 / s.control_period)
        e = log.estimate_position[k0:] - log.true_position[k0:]
        rms[delayed] = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    assert rms[True] < 0.3 * rms[False], rms
