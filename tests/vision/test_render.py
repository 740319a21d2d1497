"""The renderer's geometry and effects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from fovmpc.bench.vision import random_pose  # noqa: E402
from fovmpc.vision.detect import TagDetector  # noqa: E402
from fovmpc.vision.render import Renderer, RenderOptions, camera_frame_state  # noqa: E402
from fovmpc.vision.tag import R_BODY_TAG, tag_object_points  # noqa: E402


@pytest.mark.parametrize("which", ["lab", "paper"])
def test_rendered_corners_match_project_points(which: str, request: pytest.FixtureRequest) -> None:
    """The detector finds the rendered tag's corners where cv2.projectPoints puts them, to 0.5 px."""
    cam, tag, fov = request.getfixturevalue(which)
    r = Renderer(cam, tag, seed=1)
    det = TagDetector(cam, tag)
    rng = np.random.default_rng(2)
    errors = []
    for _ in range(25):
        p, rot = random_pose(rng, fov, (fov.z_min, fov.z_max), 0.15)
        f = r.render_camera(p, rot, rng=rng)
        # the frame's truth is OpenCV's projection of the black square's corners
        r_ct = rot @ R_BODY_TAG
        uv, _ = cv2.projectPoints(tag_object_points(tag.size), cv2.Rodrigues(r_ct)[0], f.position, cam.matrix,
                                  cam.dist_coeffs)
        np.testing.assert_allclose(f.corners, uv.reshape(4, 2), atol=1e-6)
        fixes = det.detect(f.image, 0.0, attitude=rot)
        assert len(fixes) == 1
        e = np.linalg.norm(fixes[0].corners - f.corners, axis=1)
        assert e.mean() <= 0.5
        errors.append(e)
    assert np.percentile(np.concatenate(errors), 95) <= 0.5


def test_sky_only_frames_have_no_detection(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    r = Renderer(cam, tag, options=RenderOptions(glare=80.0), seed=3)
    det = TagDetector(cam, tag, any_id=True)
    rng = np.random.default_rng(4)
    for k in range(30):
        # behind the camera, or far outside the image: only sky (and glare) is drawn
        p = np.array([0.0, 0.0, -3.0]) if k % 2 else np.array([50.0, 0.0, 3.0])
        f = r.render_camera(p, np.eye(3), rng=rng)
        assert f.corners.size == 0 or not f.tag_visible
        assert det.detect(f.image, 0.0) == []
    assert det.stats.frames == 30 and det.stats.detections == 0


def test_motion_blur_length(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    r = Renderer(cam, tag, seed=0)
    p = np.array([0.0, 0.0, 3.0])
    still = r.render_camera(p, np.eye(3), np.zeros(3), rng=np.random.default_rng(0))
    moving = r.render_camera(p, np.eye(3), np.array([10.0, 0.0, 0.0]), rng=np.random.default_rng(0))
    assert still.blur_px == 0.0
    assert moving.blur_px == pytest.approx(cam.fx * 10.0 * cam.exposure / 3.0, rel=1e-6)

    sky = r.render_camera(-p, np.eye(3), rng=np.random.default_rng(0)).image.astype(int)

    def extent(img: np.ndarray, axis: int) -> int:  # columns (axis 0) or rows (1) the vehicle touches
        return int(np.count_nonzero((np.abs(img.astype(int) - sky) > 12).any(axis=axis)))

    # the streak is horizontal: the vehicle gets about blur_px wider, no taller
    assert extent(moving.image, 0) >= extent(still.image, 0) + 0.5 * moving.blur_px
    assert extent(moving.image, 1) <= extent(still.image, 1) + 1


def test_world_entry_follows_the_robot(lab) -> None:  # type: ignore[no-untyped-def]
    """render(world state, robot pose) is render_camera of the camera-frame state."""
    cam, tag, _ = lab
    r = Renderer(cam, tag, seed=0)
    pose = (1.0, -2.0, 0.7)
    origin, r_wc = cam.pose(pose)
    c = np.array([0.3, -0.2, 3.0])
    rot_c = cv2.Rodrigues(np.array([0.1, 0.05, 0.3]))[0]
    a = r.render(origin + r_wc @ c, np.zeros(3), r_wc @ rot_c, pose, 1.5, rng=np.random.default_rng(9))
    b = r.render_camera(c, rot_c, time=1.5, rng=np.random.default_rng(9))
    np.testing.assert_allclose(a.position, b.position, atol=1e-12)
    assert np.array_equal(a.image, b.image) and a.time == 1.5
    pc, vc, rc = camera_frame_state(cam, origin + r_wc @ c, r_wc @ [1.0, 0.0, 0.0], r_wc @ rot_c, pose,
                                    robot_velocity=r_wc @ [1.0, 0.0, 0.0])
    np.testing.assert_allclose(vc, 0.0, atol=1e-12)


def test_render_options_validation() -> None:
    with pytest.raises(ValueError, match="RenderOptions.occlusion"):
        RenderOptions(occlusion=1.0)
    with pytest.raises(ValueError, match="RenderOptions.supersample"):
        RenderOptions(supersample=8)
    with pytest.raises(ValueError, match="RenderOptions.gain"):
        RenderOptions(gain=0.0)


def test_render_input_validation(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    r = Renderer(cam, tag)
    with pytest.raises(ValueError, match="position"):
        r.render_camera([0.0, np.nan, 3.0], np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        r.render_camera([0.0, 0.0, 3.0], np.eye(2))


def test_occlusion_and_glare_change_the_frame(lab) -> None:  # type: ignore[no-untyped-def]
    cam, tag, _ = lab
    p = np.array([0.1, 0.0, 3.0])
    base = Renderer(cam, tag, seed=0).render_camera(p, np.eye(3), rng=np.random.default_rng(1))
    occ = Renderer(cam, tag, options=RenderOptions(occlusion=0.5), seed=0).render_camera(
        p, np.eye(3), rng=np.random.default_rng(1))
    det = TagDetector(cam, tag)
    assert len(det.detect(base.image, 0.0)) == 1
    assert det.detect(occ.image, 0.0) == []  # half the tag under a bar: no decode
    glare = Renderer(cam, tag, options=RenderOptions(glare=120.0), seed=0).render_camera(
        p, np.eye(3), rng=np.random.default_rng(1))
    assert glare.image.mean() > base.image.mean() + 5
    assert dataclasses.replace(RenderOptions(), glare=1.0).glare == 1.0
