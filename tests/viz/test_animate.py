"""Animations: frame count, where the quadrotor is drawn, dropouts, hil logs, formats."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from mpl_toolkits.mplot3d import proj3d
from PIL import Image

from fovmpc.viz import animate as anim_mod
from fovmpc.viz.animate import AnimationConfig, Animator, frame_count, render
from fovmpc.viz.logfile import load_view
from fovmpc.viz.view import pyramid_edges


def _gif_frames(path: Path) -> int:
    with Image.open(path) as im:
        return int(im.n_frames)


def test_frames_are_duration_times_fps(run_log: Path, tmp_path: Path) -> None:
    v = load_view(run_log)  # 3 s
    res = render(v, tmp_path / "a.gif", AnimationConfig(fps=10), progress=False)
    assert res.frames == 30 == _gif_frames(res.path)
    with Image.open(res.path) as im:
        assert im.size == res.size_px == (720, 378)
        assert im.info["duration"] == 100  # ms a frame
    assert frame_count(v, AnimationConfig(fps=10, speed=2.0)) == 15
    assert frame_count(v, AnimationConfig(fps=25, start=1.0, end=2.0)) == 25
    assert frame_count(v, AnimationConfig(fps=4, end=99.0)) == 12  # the end is clamped to the run's


def _marker_pixel(anim: Animator, artist: object) -> np.ndarray:
    """Where ``artist`` (a one-point Line3D) was drawn, pixels from the lower left."""
    xy = np.asarray(artist.get_xydata(), dtype=float)  # type: ignore[attr-defined]
    assert xy.shape == (1, 2)
    return anim.ax3d.transData.transform(xy)[0]


def _expected_pixel(anim: Animator, p: np.ndarray) -> np.ndarray:
    """Project ``p`` (m) with the axes' 3-D projection ourselves."""
    x, y, _ = proj3d.proj_transform(p[0], p[1], p[2], anim.ax3d.get_proj())
    return anim.ax3d.transData.transform((x, y))


def test_a_frame_shows_the_vehicle_where_the_log_says(run_log: Path) -> None:
    from fovmpc.runs.log import RunLog

    log = RunLog.load(run_log)
    cfg = AnimationConfig(fps=10)
    anim = Animator(load_view(run_log), cfg)
    for frame in (0, 7, 13, 26):
        shown = anim.draw_frame(frame)
        t = frame / cfg.fps  # s since the start
        k = int(np.flatnonzero(log.time - log.time[0] <= t + 1e-9)[-1])
        assert shown == k
        p = log.true_position[k]
        px = _marker_pixel(anim, anim.vehicle)
        np.testing.assert_allclose(px, _expected_pixel(anim, p), atol=1e-6)
        # and the canvas has the vehicle's colour there (row 0 of the buffer is the top)
        rgba = anim.rgba()
        col, row = int(round(px[0])), int(round(rgba.shape[0] - px[1]))
        assert tuple(rgba[row, col, :3]) == (0x1F, 0x77, 0xB4)
        est = log.estimate_position[k]
        np.testing.assert_allclose(_marker_pixel(anim, anim.estimate), _expected_pixel(anim, est), atol=1e-6)


def test_the_vehicle_moves_on_screen_as_in_the_log(run_log: Path) -> None:
    """Between two frames, the marker moves by the projected displacement of the logged positions."""
    from fovmpc.runs.log import RunLog

    log = RunLog.load(run_log)
    anim = Animator(load_view(run_log), AnimationConfig(fps=10))
    k0 = anim.draw_frame(5)
    a = _marker_pixel(anim, anim.vehicle)
    k1 = anim.draw_frame(12)
    b = _marker_pixel(anim, anim.vehicle)
    np.testing.assert_allclose(b - a, _expected_pixel(anim, log.true_position[k1])
                               - _expected_pixel(anim, log.true_position[k0]), atol=1e-6)
    assert np.linalg.norm(b - a) > 1.0  # the push moved it by more than a pixel


def test_nan_estimates_render(run_log_nan_estimates: Path, tmp_path: Path) -> None:
    v = load_view(run_log_nan_estimates)
    lost = np.flatnonzero(~np.isfinite(v.estimate_position).all(axis=1))
    assert lost.size
    anim = Animator(v, AnimationConfig(fps=10))
    frame = int(np.ceil(v.time[lost[lost.size // 2]] * 10))
    k = anim.draw_frame(frame)
    assert k in lost
    assert len(anim.estimate.get_xydata()) == 0  # no estimate marker
    assert np.isfinite(_marker_pixel(anim, anim.vehicle)).all()
    res = render(v, tmp_path / "nan.gif", AnimationConfig(fps=2), progress=False)
    assert _gif_frames(res.path) == 6


def test_a_hil_log_renders(hil_log: Path, tmp_path: Path) -> None:
    v = load_view(hil_log)
    res = render(v, tmp_path / "hil.gif", AnimationConfig(fps=10), progress=False)
    assert res.frames == _gif_frames(res.path) == 10  # 1 s
    anim = Animator(v, AnimationConfig(fps=10))
    k = anim.draw_frame(5)
    assert k == 50
    np.testing.assert_allclose(_marker_pixel(anim, anim.vehicle), _expected_pixel(anim, v.true_position[k]), atol=1e-6)


def test_a_moving_camera_moves_the_pyramid(run_log: Path) -> None:
    v = load_view(run_log)
    k = v.samples
    cam = np.column_stack([np.linspace(0, 2, k), np.zeros(k), np.full(k, 0.4)])  # a camera 0.4 m above ground
    moving = dataclasses.replace(v, camera_position=cam, camera_heading=np.linspace(0, 1, k))
    anim = Animator(moving, AnimationConfig(fps=10))
    shown = anim.draw_frame(20)
    z_low = anim.z_floor - 0.4  # the camera-frame height the drawn pyramid starts at
    expect, _ = pyramid_edges(v.fov, z_low, moving.camera_position[shown], float(moving.camera_heading[shown]))
    np.testing.assert_allclose(anim.pyramid_segments, expect)
    np.testing.assert_allclose(_marker_pixel(anim, anim.robot),
                               _expected_pixel(anim, np.r_[moving.camera_position[shown, :2], anim.z_floor]), atol=1e-6)


def test_formats_and_config_errors(run_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    v = load_view(run_log)
    with pytest.raises(ValueError, match=r"must be a \.gif or an \.mp4"):
        render(v, tmp_path / "a.avi", progress=False)
    monkeypatch.setattr(anim_mod.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="MP4 needs ffmpeg on PATH"):
        render(v, tmp_path / "a.mp4", progress=False)
    with pytest.raises(ValueError, match="AnimationConfig.fps must be positive"):
        AnimationConfig(fps=0)
    with pytest.raises(ValueError, match="AnimationConfig.end must be after start"):
        AnimationConfig(start=2.0, end=1.0)
    with pytest.raises(ValueError, match="AnimationConfig.trail_s"):
        AnimationConfig(trail_s=-1)
    with pytest.raises(ValueError, match="not before the end of the run"):
        frame_count(v, AnimationConfig(start=10.0))
    with pytest.raises(ValueError, match="frame must be in"):
        Animator(v, AnimationConfig(fps=10)).frame_time(30)


def test_a_hil_log_from_lcms_file_provider_renders(tmp_path: Path) -> None:
    """Messages published through LCM's ``file://`` provider (stamped by LCM with the time of publication)."""
    import time

    lcm = pytest.importorskip("lcm")
    from fovmpc.realtime import messages as m
    from fovmpc.realtime.fovmpc_lcm import controller_telemetry_t, sim_truth_t

    path = tmp_path / "live.lcmlog"
    lc = lcm.LCM(f"file://{path}?mode=w")
    for k in range(25):
        tr = sim_truth_t()
        tr.utime, tr.step, tr.position = m.monotonic_utime(), k, [0.1 * k, 0.0, 17.0]
        lc.publish(m.CHANNEL_TRUTH, tr.encode())
        tel = controller_telemetry_t()
        tel.tick, tel.tick_utime, tel.position_estimate = k, tr.utime, [0.1 * k, 0.05, 17.0]
        lc.publish(m.CHANNEL_TELEMETRY, tel.encode())
        time.sleep(0.01)
    del lc  # closes the log
    v = load_view(path)
    assert v.samples == 25 and v.duration > 0.2
    res = render(v, tmp_path / "live.gif", AnimationConfig(fps=20), progress=False)
    assert res.frames == round(v.duration * 20) == _gif_frames(res.path)
    anim = Animator(v, AnimationConfig(fps=20))
    k = anim.draw_frame(res.frames - 1)
    np.testing.assert_allclose(_marker_pixel(anim, anim.vehicle), _expected_pixel(anim, v.true_position[k]), atol=1e-6)
