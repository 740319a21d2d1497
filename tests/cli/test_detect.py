"""``fovmpc detect`` on a rendered video and on frames built another way (OpenCV's marker warped as in
OpenCV's own aruco tests, then a strong lens distortion), colour and grey."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from fovmpc.cli import main  # noqa: E402
from fovmpc.vision.camera import Camera  # noqa: E402
from fovmpc.vision.render import Renderer  # noqa: E402
from fovmpc.vision.tag import TagSpec, tag_object_points  # noqa: E402

HEADER = ["frame", "t", "tag_id", "x", "y", "z", "sxx", "syy", "szz"]


def _ros_yaml(path: Path, cam: Camera) -> Path:
    d = list(cam.distortion)
    path.write_text(
        f"image_width: {cam.width}\nimage_height: {cam.height}\ncamera_name: test\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {cam.matrix.ravel().tolist()}\n"
        f"distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: {d}\n"
    )
    return path


def _opencv_yaml(path: Path, cam: Camera) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", cam.width)
    fs.write("image_height", cam.height)
    fs.write("camera_matrix", cam.matrix)
    fs.write("distortion_coefficients", cam.dist_coeffs.reshape(1, -1))
    fs.release()
    return path


def _rows(out: Path) -> list[dict[str, float]]:
    with open(out / "detections.csv", newline="") as f:
        r = csv.reader(f)
        assert next(r) == HEADER
        return [dict(zip(HEADER, map(float, row))) for row in r]


def test_detect_on_a_rendered_video(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cam = Camera.lab()
    tag = TagSpec(0.15, 4)
    r = Renderer(cam, tag, seed=2)
    rng = np.random.default_rng(3)
    video = tmp_path / "flight.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, cam.size, True)
    assert w.isOpened()
    truth = []
    for k in range(12):
        p = np.array([0.4 * np.sin(0.3 * k), 0.2 * np.cos(0.3 * k), 2.2 + 0.05 * k])
        rot = cv2.Rodrigues(np.array([0.08, -0.05, 0.2 * k]))[0]
        f = r.render_camera(p, rot, np.array([0.5, 0.0, 0.0]), rng=rng)
        truth.append(f.position)
        w.write(cv2.cvtColor(f.image, cv2.COLOR_GRAY2BGR))
    # two frames without the vehicle
    for _ in range(2):
        w.write(cv2.cvtColor(r.render_camera(np.array([0, 0, -1.0]), np.eye(3), rng=rng).image, cv2.COLOR_GRAY2BGR))
    w.release()
    out = tmp_path / "out"
    rc = main(["detect", str(video), "--camera", str(_opencv_yaml(tmp_path / "cam.yaml", cam)), "--tag-size", "0.15",
               "--tag-id", "4", "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 14
    assert summary["frames_with_detection"] == 12
    assert summary["ms_per_frame_median"] > 0
    rows = _rows(out)
    assert [int(row["frame"]) for row in rows] == list(range(12))
    for row in rows:
        k = int(row["frame"])
        assert row["t"] == pytest.approx(k / 20.0)
        assert row["tag_id"] == 4
        est = np.array([row["x"], row["y"], row["z"]])
        assert np.linalg.norm(est - truth[k]) < 0.02 * np.linalg.norm(truth[k])
        assert min(row["sxx"], row["syy"], row["szz"]) > 0 and row["szz"] > row["sxx"]


def _distort_image(ideal: np.ndarray, cam: Camera) -> np.ndarray:
    """The lens applied to a pinhole image: each distorted pixel samples the ideal image where
    cv2.undistortPoints sends it."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float32), np.arange(cam.height, dtype=np.float32))
    pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    und = cv2.undistortPoints(pts, cam.matrix, cam.dist_coeffs, R=None, P=cam.matrix, criteria=crit).reshape(-1, 2)
    mx = und[:, 0].reshape(cam.height, cam.width).astype(np.float32)
    my = und[:, 1].reshape(cam.height, cam.width).astype(np.float32)
    return cv2.remap(ideal, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def test_detect_on_warped_opencv_markers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Frames not made by our renderer: the marker image of cv2.aruco.generateImageMarker (white border of one
    cell) warped with getPerspectiveTransform + warpPerspective onto a flat grey background, as in OpenCV's
    test_arucodetection.cpp, through a lens with 7× the paper camera's barrel distortion; colour PNGs."""
    cam = Camera(fx=600.0, fy=600.0, cx=330.0, cy=236.0, width=640, height=480,
                 distortion=(-0.35, 0.12, 0.0005, -0.0005, -0.02))
    size = 0.12
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    cell = 20
    marker = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(d, 9, 8 * cell, borderBits=1), cell, cell, cell, cell,
                                cv2.BORDER_CONSTANT, value=255)
    n = marker.shape[0]
    src = np.float32([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
    half_plate = 0.5 * size * 10 / 8
    plate = np.array([[-half_plate, half_plate, 0], [half_plate, half_plate, 0], [half_plate, -half_plate, 0],
                      [-half_plate, -half_plate, 0]])
    rng = np.random.default_rng(7)
    folder = tmp_path / "frames"
    folder.mkdir()
    truth = []
    for k in range(10):
        t = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.35, 0.35), rng.uniform(1.2, 2.0)])
        # face the camera (π about x), tilted up to ~0.3 rad, any yaw
        rot = (cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-3, 3)]))[0]
               @ cv2.Rodrigues(np.array([rng.normal(0, 0.2), rng.normal(0, 0.2), 0.0]))[0]
               @ cv2.Rodrigues(np.array([np.pi, 0.0, 0.0]))[0])
        rvec = cv2.Rodrigues(rot)[0].ravel()
        ideal_uv, _ = cv2.projectPoints(plate, rvec, t, cam.matrix, None)
        h = cv2.getPerspectiveTransform(src, ideal_uv.reshape(4, 2).astype(np.float32))
        bg = np.full((cam.height, cam.width), 140, np.uint8)
        ideal = cv2.warpPerspective(marker, h, cam.size, dst=bg, borderMode=cv2.BORDER_TRANSPARENT)
        img = _distort_image(ideal, cam)
        img = np.clip(img + rng.normal(0, 1.5, img.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"f{k:03d}.png"), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if k % 2 else img)
        truth.append(t)
        if k == 0:  # the corners really are where projectPoints with the lens says
            corners, ids, _ = cv2.aruco.ArucoDetector(d).detectMarkers(img)
            uv, _ = cv2.projectPoints(tag_object_points(size), rvec, t, cam.matrix, cam.dist_coeffs)
            assert np.abs(corners[0].reshape(4, 2) - uv.reshape(4, 2)).max() < 1.5
    (folder / "notes.txt").write_text("not an image")
    out = tmp_path / "out"
    rc = main(["detect", str(folder), "--camera", str(_ros_yaml(tmp_path / "cam.yaml", cam)), "--tag-size", str(size),
               "--fps", "10", "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 10 and summary["frames_with_detection"] == 10
    rows = _rows(out)
    assert len(rows) == 10
    err = [np.linalg.norm([row["x"], row["y"], row["z"]] - truth[int(row["frame"])]) / np.linalg.norm(truth[int(row["frame"])])
           for row in rows]
    assert np.median(err) <= 0.01 and max(err) <= 0.03
    assert all(row["tag_id"] == 9 for row in rows)


@pytest.mark.parametrize(
    ("make", "args", "needle"),
    [
        ("none", ["--tag-size", "0.1"], "no such file or folder"),
        ("empty", ["--tag-size", "0.1"], "no images"),
        ("video", ["--tag-size", "0.1"], "cannot open"),
        ("folder", ["--tag-size", "-1"], "--tag-size"),
        ("folder", ["--tag-size", "0.1", "--fps", "0"], "--fps"),
        ("folder", ["--tag-size", "0.1", "--camera-bad"], "camera_matrix"),
        ("folder", ["--tag-size", "0.1", "--wrong-size"], "the camera 640×480"),
    ],
)
def test_detect_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str], make: str, args: list[str],
                           needle: str) -> None:
    cam = _ros_yaml(tmp_path / "cam.yaml", Camera.lab())
    if "--camera-bad" in args:
        args = [a for a in args if a != "--camera-bad"]
        cam.write_text(cam.read_text().replace("camera_matrix", "camera_matrx"))
    src = tmp_path / "src"
    if make == "empty" or make == "folder":
        src.mkdir()
    if make == "folder":
        shape = (100, 100) if "--wrong-size" in args else (480, 640)
        cv2.imwrite(str(src / "a.png"), np.full(shape, 128, np.uint8))
    args = [a for a in args if a != "--wrong-size"]
    if make == "video":
        src = tmp_path / "bad.avi"
        src.write_bytes(b"not a video")
    rc = main(["detect", str(src), "--camera", str(cam), *args, "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err and len(err.strip().splitlines()) == 1, err
