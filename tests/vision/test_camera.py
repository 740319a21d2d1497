"""Camera model and the calibration readers (ROS camera_info YAML, OpenCV FileStorage YAML)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("yaml")

from fovmpc.vision.camera import Camera, read_camera  # noqa: E402

ROS = """image_width: 1280
image_height: 960
camera_name: upcam
camera_matrix:
  rows: 3
  cols: 3
  data: [2000.5, 0.0, 641.2, 0.0, 1999.0, 478.9, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.05, 0.02, 0.001, -0.002, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [2000, 0, 641, 0, 0, 1999, 479, 0, 0, 0, 1, 0]
"""


def _opencv_file(path: Path, k: np.ndarray, d: np.ndarray, size: tuple[int, int] | None = (640, 480)) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if size is not None:
        fs.write("image_width", size[0])
        fs.write("image_height", size[1])
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", d)
    fs.release()
    return path


def test_ros_camera_info(tmp_path: Path) -> None:
    p = tmp_path / "cam.yaml"
    p.write_text(ROS)
    cam = read_camera(p, fps=20.0)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (2000.5, 1999.0, 641.2, 478.9, 1280, 960)
    assert cam.distortion == (-0.05, 0.02, 0.001, -0.002, 0.0)
    assert cam.name == "upcam" and cam.fps == 20.0


def test_ros_rational(tmp_path: Path) -> None:
    text = ROS.replace("plumb_bob", "rational_polynomial").replace(
        "cols: 5\n  data: [-0.05, 0.02, 0.001, -0.002, 0.0]", "cols: 8\n  data: [0.1, 0.01, 0, 0, 0, 0.2, 0.02, 0]")
    p = tmp_path / "cam.yaml"
    p.write_text(text)
    assert read_camera(p).distortion == (0.1, 0.01, 0.0, 0.0, 0.0, 0.2, 0.02, 0.0)


def test_opencv_filestorage(tmp_path: Path) -> None:
    k = np.array([[500.0, 0, 320.5], [0, 501.0, 240.25], [0, 0, 1]])
    d = np.array([[-0.2, 0.05, 0.0, 0.0, 0.01]])
    p = _opencv_file(tmp_path / "cv.yaml", k, d)
    assert p.read_text().startswith("%YAML")
    cam = read_camera(p)
    np.testing.assert_allclose(cam.matrix, k)
    np.testing.assert_allclose(cam.dist_coeffs, d.ravel())
    assert cam.size == (640, 480)
    # without the size keys the caller gives it
    q = _opencv_file(tmp_path / "nosize.yaml", k, d.T, size=None)
    with pytest.raises(ValueError, match="image_width"):
        read_camera(q)
    assert read_camera(q, width=320, height=240).size == (320, 240)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("image_width: 1280\n", "", "missing key image_width"),
        ("camera_matrix:", "camera_matrx:", "missing key camera_matrix"),
        ("distortion_model: plumb_bob\n", "", "missing key distortion_model"),
        ("distortion_model: plumb_bob", "distortion_model: fisheye", "distortion_model must be one of"),
        ("data: [2000.5, 0.0, 641.2, 0.0, 1999.0, 478.9, 0.0, 0.0, 1.0]", "data: [2000.5, 0.0, 641.2, 0.0, 1999.0, 478.9]",
         "camera_matrix must be 3×3"),
        ("rows: 3\n  cols: 3\n  data: [2000.5", "rows: 2\n  cols: 3\n  data: [2000.5", "camera_matrix must be 3×3"),
        ("2000.5, 0.0, 641.2", "2000.5, 0.0, .nan", "camera_matrix must be finite"),
        ("[-0.05, 0.02, 0.001, -0.002, 0.0]", "[-0.05, 0.02, 0.001, -0.002]", "distortion_coefficients must be 1×c"),
        ("cols: 5\n  data: [-0.05, 0.02, 0.001, -0.002, 0.0]", "cols: 4\n  data: [-0.05, 0.02, 0.001, -0.002]",
         "must have 5 numbers for plumb_bob"),
        ("image_height: 960", "image_height: -3", "image_height must be a positive integer"),
        ("0.0, 1999.0", "0.5, 1999.0", "no skew"),
    ],
)
def test_ros_bad_key(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in ROS
    p = tmp_path / "bad.yaml"
    p.write_text(ROS.replace(old, new, 1))
    with pytest.raises(ValueError, match=message) as exc:
        read_camera(p)
    assert "\n" not in str(exc.value) and str(p) in str(exc.value)


OPENCV_1_0 = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 319.5, 0., 500., 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.25, 0.08, 0., 0., -0.01 ]
"""


def test_opencv_yaml_1_0_header(tmp_path: Path) -> None:
    """The header OpenCV 3/4 wrote (``%YAML:1.0``, which PyYAML refuses) is read by cv2.FileStorage."""
    p = tmp_path / "old.yaml"
    p.write_text(OPENCV_1_0)
    cam = read_camera(p)
    assert (cam.fx, cam.cx, cam.width, cam.height) == (500.0, 319.5, 640, 480)
    assert cam.distortion == (-0.25, 0.08, 0.0, 0.0, -0.01)


def test_opencv_bad_keys(tmp_path: Path) -> None:
    k = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    fs = cv2.FileStorage(str(tmp_path / "nod.yaml"), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", k)
    fs.release()
    with pytest.raises(ValueError, match="missing key distortion_coefficients"):
        read_camera(tmp_path / "nod.yaml", width=640, height=480)
    p = _opencv_file(tmp_path / "k.yaml", np.eye(2), np.zeros((1, 5)))
    with pytest.raises(ValueError, match="camera_matrix must be 3×3"):
        read_camera(p)
    p = _opencv_file(tmp_path / "nan.yaml", np.array([[500.0, 0, np.nan], [0, 500, 240], [0, 0, 1]]), np.zeros((1, 5)))
    with pytest.raises(ValueError, match="camera_matrix must be finite"):
        read_camera(p)
    p = _opencv_file(tmp_path / "d3.yaml", k, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="4, 5 or 8"):
        read_camera(p)
    (tmp_path / "garbage.yaml").write_text("%YAML:1.0\n---\ncamera_matrix: [1, 2\n")
    with pytest.raises(ValueError, match="garbage.yaml"):
        read_camera(tmp_path / "garbage.yaml")
    with pytest.raises(ValueError, match="no such file"):
        read_camera(tmp_path / "missing.yaml")


def test_camera_validation() -> None:
    with pytest.raises(ValueError, match="Camera.fx"):
        Camera(fx=-1, fy=1, cx=0, cy=0, width=10, height=10)
    with pytest.raises(ValueError, match="Camera.distortion"):
        Camera(fx=1, fy=1, cx=0, cy=0, width=10, height=10, distortion=(0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="Camera.exposure"):
        Camera(fx=1, fy=1, cx=0, cy=0, width=10, height=10, fps=100.0, exposure=0.02)


def test_pose_follows_the_robot() -> None:
    """c = R_z(θ + yaw)ᵀ (p − p_c), with the mounting offset turned with the robot (docs/design.md §6)."""
    cam = Camera(fx=500, fy=500, cx=319.5, cy=239.5, width=640, height=480, mount_offset=(0.2, 0.0, 0.3),
                 mount_yaw=0.1)
    pose = (1.0, 2.0, math.pi / 2)
    origin, r = cam.pose(pose)
    np.testing.assert_allclose(origin, [1.0, 2.2, 0.3], atol=1e-12)
    p = np.array([1.5, 3.0, 10.0])
    c = cam.world_to_camera(p, pose)
    th = math.pi / 2 + 0.1
    expect = np.array([[math.cos(th), math.sin(th), 0], [-math.sin(th), math.cos(th), 0], [0, 0, 1]]) @ (p - origin)
    np.testing.assert_allclose(c, expect, atol=1e-12)
    # the projection is OpenCV's: a point on the optical axis lands on the principal point
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 5.0]]), [[319.5, 239.5]], atol=1e-9)


def test_camera_is_what_field_of_view_reads() -> None:
    """Camera satisfies config's CameraIntrinsics protocol; the paper camera with a 0.59 m vehicle and a 10 px
    margin gives about the paper's hand-picked tan(ψ/2) = 0.2."""
    from fovmpc.config import CameraIntrinsics, FieldOfView
    from fovmpc.vision.tag import TagSpec, VehicleShape

    cam = Camera.paper()
    assert isinstance(cam, CameraIntrinsics)
    fov = FieldOfView.from_camera(cam, VehicleShape.for_tag(TagSpec(0.4)).radius, 10.0, 16.0, 19.0)
    assert 0.19 < fov.tan_half_y < 0.21 and fov.tan_half_x > fov.tan_half_y
