"""The detector: accuracy on clean frames, the covariance model (NEES), the IMU's resolution of the planar
ambiguity, and the gates."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

cv2 = pytest.importorskip("cv2")
from scipy.stats import chi2  # noqa: E402

from fovmpc.bench.vision import random_pose  # noqa: E402
from fovmpc.config import undistort_normalized  # noqa: E402
from fovmpc.vision.detect import CovarianceModel, Gates, TagDetector, pupil_available  # noqa: E402
from fovmpc.vision.render import Renderer, RenderOptions  # noqa: E402
from fovmpc.vision.tag import TagSpec  # noqa: E402


def _run(cam, tag, fov, n, seed, tilt=0.15, **det_kw):  # type: ignore[no-untyped-def]
    r = Renderer(cam, tag, seed=seed)
    det = TagDetector(cam, tag, **det_kw)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p, rot = random_pose(rng, fov, (fov.z_min, fov.z_max), tilt)
        f = r.render_camera(p, rot, rng=rng)
        out.append((f, det.detect(f.image, 0.25, attitude=rot)))
    return det, out


@pytest.mark.parametrize("which", ["lab", "paper"])
def test_accuracy_on_clean_frames(which: str, request: pytest.FixtureRequest) -> None:
    """Whole tag ≥ 30 px across (lab: up to 3.4 m; paper: 16–19 m): ≥ 99 % detected, median error ≤ 1 %."""
    cam, tag, fov = request.getfixturevalue(which)
    if which == "lab":
        fov = dataclasses.replace(fov, z_max=3.4)
    det, out = _run(cam, tag, fov, 100, seed=11)
    assert min(f.side_px for f, _ in out) >= 30.0
    hits = [(f, fx) for f, fx in out if fx]
    assert len(hits) >= 99
    rel = [np.linalg.norm(fx[0].position - f.position) / np.linalg.norm(f.position) for f, fx in hits]
    assert np.median(rel) <= 0.01
    assert all(fx[0].time == 0.25 and fx[0].tag_id == tag.tag_id for _, fx in hits)
    assert det.stats.frames == 100 and det.stats.fixes == len(hits)


def test_nees_within_the_95_percent_band(lab, paper) -> None:  # type: ignore[no-untyped-def]
    """The fitted covariance model is consistent on frames it was not fitted on (other seeds)."""
    q = []
    for cam, tag, fov in (lab, paper):
        for noise in (0.5, 3.0):
            c = dataclasses.replace(cam, read_noise=noise)
            _, out = _run(c, tag, fov, 40, seed=int(31 + 10 * noise))
            for f, fixes in out:
                for fx in fixes:
                    e = fx.position - f.position
                    q.append(float(e @ np.linalg.solve(fx.covariance, e)))
    n = len(q)
    assert n >= 150
    lo, hi = chi2.ppf(0.025, 3 * n) / n, chi2.ppf(0.975, 3 * n) / n
    assert lo <= np.mean(q) <= hi, (np.mean(q), lo, hi)


def test_covariance_model_shape() -> None:
    m = CovarianceModel()
    los = np.array([0.0, 0.0, 1.0])
    near = m.covariance(5.0 * los, -los, 700.0, 0.15, 1.0)
    far = m.covariance(10.0 * los, -los, 700.0, 0.15, 1.0)
    # the axis is the line of sight; both grow faster than r² (small tags), along it faster than across
    assert far[0, 0] > 4.0 * near[0, 0] and far[2, 2] > 4.0 * far[0, 0] / near[0, 0] * near[2, 2]
    pure = CovarianceModel(a_perp=0.1, b_perp=0.0, g_perp=0.0, c_perp=0.0, a_par=0.1, b_par=0.0, g_par=0.0, c_par=0.0)
    assert pure.covariance(10.0 * los, -los, 700.0, 0.15, 1.0)[0, 0] == pytest.approx(
        4.0 * pure.covariance(5.0 * los, -los, 700.0, 0.15, 1.0)[0, 0])
    assert pure.covariance(10.0 * los, -los, 700.0, 0.15, 1.0)[2, 2] == pytest.approx(
        16.0 * pure.covariance(5.0 * los, -los, 700.0, 0.15, 1.0)[2, 2])
    assert near[2, 2] > near[0, 0] and abs(near[0, 2]) < 1e-15
    tilted = m.covariance(5.0 * los, np.array([0.0, np.sin(0.5), -np.cos(0.5)]), 700.0, 0.15, 1.0)
    assert tilted[2, 2] > near[2, 2]
    with pytest.raises(ValueError, match="CovarianceModel.scale"):
        CovarianceModel(scale=0.0)


def test_attitude_resolves_the_planar_ambiguity(lab) -> None:  # type: ignore[no-untyped-def]
    """Small tags seen nearly face-on: IPPE's two solutions are close in reprojection error and far apart in
    rotation; with the IMU's attitude the right one is kept every time."""
    cam, tag, fov = lab
    fov = dataclasses.replace(fov, z_min=3.0, z_max=4.0)
    r = Renderer(cam, tag, seed=5)
    with_att = TagDetector(cam, tag)
    rng = np.random.default_rng(6)
    worst = 0.0
    for _ in range(40):
        p, rot = random_pose(rng, fov, (fov.z_min, fov.z_max), 0.2)
        f = r.render_camera(p, rot, rng=rng)
        fixes = with_att.detect(f.image, 0.0, attitude=rot)
        if fixes:
            c = (np.trace(fixes[0].rotation.T @ f.rotation) - 1) / 2
            worst = max(worst, float(np.arccos(np.clip(c, -1, 1))))
    assert with_att.stats.fixes >= 38
    assert worst < 0.25
    # an attitude that matches neither solution is gated, not trusted
    wrong = TagDetector(cam, tag)
    f = r.render_camera(np.array([0.0, 0.0, 3.0]), np.eye(3), rng=rng)
    assert wrong.detect(f.image, 0.0, attitude=cv2.Rodrigues(np.array([np.pi / 2, 0.0, 0.0]))[0]) == []
    assert wrong.stats.rejected["attitude"] == 1


def test_gates(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    p = np.array([0.1, -0.05, 2.5])
    r = Renderer(cam, tag, seed=0)
    good = r.render_camera(p, np.eye(3), rng=np.random.default_rng(0))
    # wrong id
    other = TagDetector(cam, dataclasses.replace(tag, tag_id=8))
    assert other.detect(good.image, 0.0) == [] and other.stats.rejected["wrong_id"] == 1
    # two tags of the id: ambiguous, no fix; with any_id two different ids are two fixes
    second = r.render_camera(p + [-0.9, 0.3, 0.0], np.eye(3), rng=np.random.default_rng(1))
    two = np.minimum(good.image, second.image)
    det = TagDetector(cam, tag)
    assert det.detect(two, 0.0) == [] and det.stats.rejected["several"] == 2
    r8 = Renderer(cam, dataclasses.replace(tag, tag_id=8), seed=0)
    mixed = np.minimum(good.image, r8.render_camera(p + [-0.9, 0.3, 0.0], np.eye(3)).image)
    assert sorted(f.tag_id for f in TagDetector(cam, tag, any_id=True).detect(mixed, 0.0)) == [7, 8]
    # cut by the image border: no fix whichever stage drops it
    edge = TagDetector(cam, tag)
    u_edge = undistort_normalized([[(cam.width - 1 - cam.cx) / cam.fx, 0.0]], cam.distortion)[0, 0] * 2.5
    for dx in (0.0, 0.03, 0.06):  # the tag's centre on the last column, and up to 0.8 half-edges inside
        cut = r.render_camera(np.array([u_edge - dx, 0.0, 2.5]), np.eye(3))
        assert edge.detect(cut.image, 0.0) == []
    # a corner within the gate's border band is dropped even when the backend accepts it
    loose = TagDetector(cam, tag, gates=Gates(border_px=80.0))
    near = r.render_camera(np.array([u_edge - 0.25, 0.0, 2.5]), np.eye(3))
    assert TagDetector(cam, tag).detect(near.image, 0.0)  # detectable …
    assert loose.detect(near.image, 0.0) == [] and loose.stats.rejected["border"] >= 1  # … but in the band
    # blurred: a fast pass smears the edges
    blur = TagDetector(cam, tag)
    fast = r.render_camera(p, np.eye(3), np.array([12.0, 0.0, 0.0]))
    assert fast.blur_px > 10
    assert blur.detect(fast.image, 0.0) == []
    strict = TagDetector(cam, tag, gates=Gates(max_edge_px=2.5))
    mid = r.render_camera(p, np.eye(3), np.array([4.0, 0.0, 0.0]))
    assert TagDetector(cam, tag).detect(mid.image, 0.0)
    assert strict.detect(mid.image, 0.0) == [] and strict.stats.rejected["blurred"] == 1
    # saturated: over-exposed frame
    sat = Renderer(cam, tag, options=RenderOptions(gain=2.2), seed=0).render_camera(p, np.eye(3))
    sdet = TagDetector(cam, tag)
    assert sdet.detect(sat.image, 0.0) == [] and sdet.stats.rejected["saturated"] == 1


def test_bad_images_are_errors(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    det = TagDetector(cam, tag)
    with pytest.raises(ValueError, match="uint8"):
        det.detect(np.zeros((cam.height, cam.width), np.float32), 0.0)
    with pytest.raises(ValueError, match="640×480"):
        det.detect(np.zeros((10, 10), np.uint8), 0.0)
    with pytest.raises(ValueError, match="attitude"):
        det.detect(np.zeros((cam.height, cam.width), np.uint8), 0.0, attitude=np.full((3, 3), np.nan))
    # colour frames work like grey ones
    f = Renderer(cam, tag, seed=0).render_camera(np.array([0.0, 0.0, 2.5]), np.eye(3))
    a = det.detect(f.image, 0.0)
    b = det.detect(cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR), 0.0)
    np.testing.assert_allclose(a[0].position, b[0].position)


@settings(max_examples=25, deadline=None)
@given(x=st.floats(-3.0, 3.0), y=st.floats(-3.0, 3.0), z=st.floats(0.3, 12.0), roll=st.floats(-1.5, 1.5),
       pitch=st.floats(-1.5, 1.5), yaw=st.floats(-3.2, 3.2), vx=st.floats(-20, 20))
def test_never_a_nan(lab, x, y, z, roll, pitch, yaw, vx) -> None:  # type: ignore[no-untyped-def]
    """Anywhere, any attitude, any blur: no fix, or a finite one with a positive definite covariance."""
    cam, tag, _ = lab
    r = Renderer(cam, tag, seed=0)
    rot = cv2.Rodrigues(np.array([roll, pitch, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, yaw]))[0]
    f = r.render_camera(np.array([x, y, z]), rot, np.array([vx, 0.0, 0.0]))
    for fx in TagDetector(cam, tag).detect(f.image, 0.0):
        assert np.isfinite(fx.position).all() and np.isfinite(fx.covariance).all()
        assert np.linalg.eigvalsh(fx.covariance).min() > 0


@pytest.mark.skipif(not pupil_available(), reason="pupil-apriltags is not installed")
def test_pupil_backend_agrees(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    f = Renderer(cam, tag, seed=0).render_camera(np.array([0.2, 0.1, 2.5]),
                                                  cv2.Rodrigues(np.array([0.1, 0.0, 0.4]))[0])
    a = TagDetector(cam, tag).detect(f.image, 0.0)
    b = TagDetector(cam, tag, backend="pupil").detect(f.image, 0.0)
    assert len(a) == len(b) == 1
    np.testing.assert_allclose(b[0].corners, f.corners, atol=0.5)
    assert np.linalg.norm(b[0].position - f.position) < 0.01 * np.linalg.norm(f.position)


def test_tag_spec_validation() -> None:
    with pytest.raises(ValueError, match="TagSpec.family"):
        TagSpec(family="tag99h1")
    with pytest.raises(ValueError, match="TagSpec.size"):
        TagSpec(size=-0.1)
    with pytest.raises(ValueError, match="TagSpec.tag_id"):
        TagSpec(tag_id=-1)
