"""The view of a run log; the pyramid's edges; the sample shown at a time."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fovmpc.config import FieldOfView
from fovmpc.runs.log import RunLog
from fovmpc.viz.logfile import load_view
from fovmpc.viz.view import RunView, pyramid_edges, rotation_z, view_from_runlog

FOV = FieldOfView(tan_half_x=0.2, tan_half_y=0.3, z_min=16.0, z_max=19.0)


def test_view_of_a_run_log(run_log: Path) -> None:
    log = RunLog.load(run_log)
    v = load_view(run_log)
    assert v.samples == log.steps
    np.testing.assert_array_equal(v.time, log.time - log.time[0])
    np.testing.assert_array_equal(v.true_position, log.true_position)
    np.testing.assert_array_equal(v.estimate_position, log.estimate_position)
    np.testing.assert_array_equal(v.margin_m, log.margin_m)
    np.testing.assert_array_equal(v.safe_mode, log.safe_mode)
    np.testing.assert_array_equal(v.dropout, ~np.isfinite(log.measured).all(axis=1))
    assert v.dropout.sum() == 30  # 0.6 s at 50 Hz
    assert v.events == log.events == (0.5,)
    assert v.dt == pytest.approx(0.02)
    assert v.origin_ns == 0
    assert v.duration == pytest.approx(3.0)
    assert v.fov == log.info.fov and v.dt == log.info.control_dt
    assert not v.moving_camera and v.source == "viz_test (linear): run.npz"


@given(st.floats(min_value=-1.0, max_value=5.0, allow_nan=False))
def test_index_at_is_the_last_sample_not_after_t(t: float) -> None:
    time = np.array([0.0, 0.1, 0.2, 0.35, 0.5])
    v = _view(time)
    k = int(v.index_at(t))
    if t < 0:
        assert k == 0
    else:
        assert time[k] <= t + 1e-9 and (k == time.size - 1 or time[k + 1] > t + 1e-9)


def _view(time: np.ndarray, fov: FieldOfView = FOV) -> RunView:
    k = time.size
    return RunView(time=time, true_position=np.tile([0.0, 0.0, 17.0], (k, 1)), estimate_position=np.full((k, 3), np.nan),
                   margin_m=np.ones(k), barrier=np.zeros(k), status=np.zeros(k, dtype=np.int64),
                   fallback=np.zeros(k, bool), safe_mode=np.zeros(k, bool), dropout=np.zeros(k, bool),
                   camera_position=np.zeros((k, 3)), camera_heading=np.zeros(k), fov=fov, dt=0.1)


def test_view_validation_names_the_field() -> None:
    v = _view(np.arange(4) * 0.1)
    with pytest.raises(ValueError, match="RunView.margin_m must have shape"):
        dataclasses.replace(v, margin_m=np.ones(3))
    with pytest.raises(ValueError, match="RunView.time must be finite and non-decreasing"):
        dataclasses.replace(v, time=np.array([0.0, 0.2, 0.1, 0.3]))
    with pytest.raises(ValueError, match="RunView.dt must be positive"):
        dataclasses.replace(v, dt=0.0)


def test_the_frustum_corners_are_on_the_boundary() -> None:
    frustum, below = pyramid_edges(FOV, 0.0)
    pts = frustum.reshape(-1, 3)
    np.testing.assert_allclose(FOV.margin(pts), 0.0, atol=1e-12)
    assert set(np.round(pts[:, 2], 12)) == {16.0, 19.0}
    np.testing.assert_allclose(below[:, 0], 0.0, atol=1e-15)  # from the camera
    np.testing.assert_allclose(below[:, 1], frustum[:4, 0])


@given(st.floats(-np.pi, np.pi), st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_the_pyramid_moves_and_turns_with_the_camera(yaw: float, pos: list[float]) -> None:
    p_c = np.array(pos)
    frustum, _ = pyramid_edges(FOV, 2.0, p_c, yaw)
    # back in the camera frame, c = R_z(θ)ᵀ (p − p_c), the corners are those of the camera at rest
    cam = (frustum.reshape(-1, 3) - p_c) @ rotation_z(yaw)
    np.testing.assert_allclose(cam, pyramid_edges(FOV, 2.0)[0].reshape(-1, 3), atol=1e-12)


def test_pyramid_rejects_a_floor_above_z_min() -> None:
    with pytest.raises(ValueError, match="z_low"):
        pyramid_edges(FOV, 16.5)


def test_a_run_log_carrying_a_camera_pose_moves_the_view(run_log: Path) -> None:
    """A log of a moving robot carries ``camera_position`` and ``camera_heading`` (optional fields)."""
    log = RunLog.load(run_log)
    k = log.steps
    extra = type("MovingLog", (), {})()
    for f in dataclasses.fields(log):
        setattr(extra, f.name, getattr(log, f.name))
    extra.camera_position = np.column_stack([np.linspace(0, 1, k), np.zeros(k), np.zeros(k)])
    extra.camera_heading = np.linspace(0, 0.5, k)
    v = view_from_runlog(extra)
    assert v.moving_camera
    np.testing.assert_array_equal(v.camera_heading, extra.camera_heading)
