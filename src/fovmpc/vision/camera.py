"""The ground robot's upward camera: intrinsics, lens, sensor, mounting, and the calibration files people have.

Frames (docs/design.md §1 and §6). The world W is inertial, z up. The camera frame C rides on the robot: its
origin is the camera's optical centre, its z axis points up along the optical axis, and it is turned by the
robot's heading plus the mounting yaw about z. **C is OpenCV's camera frame**: x to the image's right (columns
grow), y to the image's bottom (rows grow), z along the optical axis. Both are right-handed and share z, so
``x_cv = x_C``, ``y_cv = y_C``, ``z_cv = z_C`` — a camera-frame fix from the detector is directly the ``c``
of docs/design.md §6, ``c = R_z(θ + yaw_mount)ᵀ (p − p_c)``. At zero heading and mounting yaw the image's
right is the robot's forward (+x of W) and the image's bottom is the robot's left (+y of W).

The robot's pose is ``(x, y, heading)`` on the ground; the camera sits at ``mount_offset`` in the robot's
body frame (x forward, y left, z up, m) and is yawed by ``mount_yaw`` (rad) about the robot's z.

Lens: OpenCV's model, ``(k1, k2, p1, p2, k3)`` ("plumb_bob") or ``(k1, k2, p1, p2, k3, k4, k5, k6)``
("rational_polynomial"); pixel centres at integer coordinates.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import finite_scalar, nonneg, positive, positive_int, vector
from ..io import check_input_file
from ..lazy import optional_import
from . import opencv

__all__ = ["DISTORTION_MODELS", "Camera", "read_camera", "rotation_z"]

F = NDArray[np.float64]

#: ROS ``distortion_model`` → number of coefficients (OpenCV order).
DISTORTION_MODELS: dict[str, int] = {"plumb_bob": 5, "rational_polynomial": 8}


def rotation_z(theta: float) -> F:
    """``R_z(θ)``, shape (3, 3): rotates a vector by ``θ`` rad about z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with OpenCV's lens model, a sensor and a mounting on the ground robot.

    Parameters
    ----------
    fx, fy : float
        px, focal lengths.
    cx, cy : float
        px, principal point (pixel centres at integer coordinates).
    width, height : int
        px, image size.
    distortion : tuple of float
        ``()`` (none), 5 (plumb_bob ``k1, k2, p1, p2, k3``) or 8 (rational ``… k4, k5, k6``) coefficients;
        4 are accepted and padded with ``k3 = 0``.
    fps : float
        Hz, frame rate.
    exposure : float
        s, exposure time (motion blur integrates over it).
    read_noise : float
        Grey levels (8-bit DN), std of the sensor's additive noise.
    latency : float
        s, from the capture (mid-exposure) to the fix being available.
    mount_offset : array_like, shape (3,)
        m, the optical centre in the robot's body frame (x forward, y left, z up).
    mount_yaw : float
        rad, the camera frame's yaw relative to the robot's heading.
    name : str
        Free text (``camera_name`` of a ROS file).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = ()
    fps: float = 30.0
    exposure: float = 0.004
    read_noise: float = 2.0
    latency: float = 0.03
    mount_offset: Any = field(default=(0.0, 0.0, 0.0))
    mount_yaw: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        s = object.__setattr__
        for k in ("fx", "fy"):
            s(self, k, positive(f"Camera.{k}", getattr(self, k)))
        for k in ("cx", "cy"):
            s(self, k, finite_scalar(f"Camera.{k}", getattr(self, k)))
        s(self, "width", positive_int("Camera.width", self.width))
        s(self, "height", positive_int("Camera.height", self.height))
        d = np.asarray(self.distortion, dtype=float).ravel() if np.size(self.distortion) else np.zeros(0)
        if d.size not in (0, 4, 5, 8):
            raise ValueError(f"Camera.distortion must have 0, 4, 5 or 8 coefficients, got {d.size}: {list(self.distortion)!r}")
        if not np.isfinite(d).all():
            raise ValueError(f"Camera.distortion must be finite, got {d.tolist()!r}")
        if d.size == 4:
            d = np.append(d, 0.0)
        s(self, "distortion", tuple(float(v) for v in d))
        s(self, "fps", positive("Camera.fps", self.fps))
        s(self, "exposure", nonneg("Camera.exposure", self.exposure, unit="s"))
        if self.exposure > 1.0 / self.fps:
            raise ValueError(f"Camera.exposure must not exceed the frame period 1/fps = {1.0 / self.fps:.4g} s, got {self.exposure!r}")
        s(self, "read_noise", nonneg("Camera.read_noise", self.read_noise))
        s(self, "latency", nonneg("Camera.latency", self.latency, unit="s"))
        s(self, "mount_offset", tuple(float(v) for v in vector("Camera.mount_offset", self.mount_offset, 3)))
        s(self, "mount_yaw", finite_scalar("Camera.mount_yaw", self.mount_yaw))
        if not isinstance(self.name, str):
            raise ValueError(f"Camera.name must be a string, got {self.name!r}")

    # --- the defaults the project needs ----------------------------------------------------------------
    @classmethod
    def paper(cls) -> Camera:
        """The paper-scale camera (16–19 m, docs/vision.md): 1280×960, f = 2000 px (half-angle tangents
        0.32 × 0.24, room for the paper's 0.2 plus a 0.6 m vehicle), mild barrel distortion, 30 Hz, 4 ms."""
        return cls(fx=2000.0, fy=2000.0, cx=639.5, cy=479.5, width=1280, height=960,
                   distortion=(-0.05, 0.02, 0.0, 0.0, 0.0), name="paper")

    @classmethod
    def lab(cls) -> Camera:
        """The lab-scale camera (2–4 m, docs/vision.md): 640×480, f = 700 px (half-angle tangents
        0.46 × 0.34: a 0.15 m tag is 26 px across at 4 m), barrel distortion, 60 Hz, 4 ms."""
        return cls(fx=700.0, fy=700.0, cx=319.5, cy=239.5, width=640, height=480,
                   distortion=(-0.15, 0.05, 0.0, 0.0, 0.0), fps=60.0, name="lab")

    # --- derived ---------------------------------------------------------------------------------------
    @property
    def matrix(self) -> F:
        """The camera matrix ``K`` (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> F:
        """The distortion coefficients as OpenCV wants them, shape (n,) (``n`` = 0, 5 or 8)."""
        return np.array(self.distortion, dtype=float)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` px, OpenCV's ``Size`` order."""
        return (self.width, self.height)

    def scaled(self, factor: float) -> Camera:
        """The same lens on a sensor ``factor`` times as many pixels across (intrinsics scaled)."""
        f = positive("Camera.scaled: factor", factor)
        return replace(self, fx=self.fx * f, fy=self.fy * f, cx=(self.cx + 0.5) * f - 0.5,
                       cy=(self.cy + 0.5) * f - 0.5, width=round(self.width * f), height=round(self.height * f))

    def pose(self, robot_pose: ArrayLike) -> tuple[F, F]:
        """The camera's pose in W for the robot at ``robot_pose = (x, y, heading)`` (m, m, rad).

        Returns
        -------
        origin : ndarray, shape (3,)
            m, ``p_c``: the optical centre in W.
        rotation : ndarray, shape (3, 3)
            ``R_wc = R_z(heading + mount_yaw)``: camera → world.
        """
        x, y, th = vector("Camera.pose: robot_pose", robot_pose, 3)
        r_wr = rotation_z(th)
        origin = np.array([x, y, 0.0]) + r_wr @ np.asarray(self.mount_offset)
        return origin, rotation_z(th + self.mount_yaw)

    def world_to_camera(self, points: ArrayLike, robot_pose: ArrayLike) -> F:
        """``c = R_wcᵀ (p − p_c)``: world points (…, 3) m in the camera frame (…, 3) m."""
        origin, r = self.pose(robot_pose)
        return (np.asarray(points, dtype=float) - origin) @ r

    def project(self, points: ArrayLike) -> F:
        """Camera-frame points (n, 3) m → distorted pixel coordinates (n, 2); points need ``z > 0``."""
        cv2 = opencv()

        p = np.asarray(points, dtype=float).reshape(-1, 1, 3)
        uv, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self.matrix, self.dist_coeffs)
        return uv.reshape(-1, 2)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain JSON types."""
        return {
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width,
            "height": self.height, "distortion": list(self.distortion), "fps": self.fps,
            "exposure": self.exposure, "read_noise": self.read_noise, "latency": self.latency,
            "mount_offset": list(self.mount_offset), "mount_yaw": self.mount_yaw, "name": self.name,
        }


# --- calibration files -------------------------------------------------------------------------------------
def _matrix_field(where: str, key: str, value: Any, rows: int | None, cols: int | None) -> F:
    """A ROS ``{rows, cols, data}`` mapping as a finite array of the given shape."""
    if not isinstance(value, dict):
        raise ValueError(f"{where}: {key} must be a mapping with rows, cols, data, got {value!r}")
    for sub in ("rows", "cols", "data"):
        if sub not in value:
            raise ValueError(f"{where}: missing key {key}.{sub}")
    try:
        r, c = int(value["rows"]), int(value["cols"])
        data = np.array(value["data"], dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key} must hold integers rows, cols and numbers data, got {value!r}") from None
    if (rows is not None and r != rows) or (cols is not None and c != cols) or data.size != r * c:
        want = f"{rows if rows is not None else 'r'}×{cols if cols is not None else 'c'}"
        raise ValueError(f"{where}: {key} must be {want} with rows·cols numbers, got rows={r}, cols={c}, {data.size} numbers")
    if not np.isfinite(data).all():
        raise ValueError(f"{where}: {key} must be finite, got {data.tolist()!r}")
    return data.reshape(r, c)


def _camera_from(where: str, k: F, dist: F, width: Any, height: Any, name: str, **extra: Any) -> Camera:
    if k[0, 1] != 0.0 or k[1, 0] != 0.0 or k[2, 0] != 0.0 or k[2, 1] != 0.0 or k[2, 2] != 1.0:
        raise ValueError(f"{where}: camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {k.tolist()!r}")
    if dist.size not in (0, 4, 5, 8):
        raise ValueError(f"{where}: distortion_coefficients must have 4, 5 or 8 numbers, got {dist.size}")
    try:
        return Camera(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], width=width, height=height,
                      distortion=tuple(dist), name=name, **extra)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _read_ros(path: Path, text: str, **extra: Any) -> Camera:
    yaml = optional_import("yaml", "vision", "reading a ROS camera_info file")

    where = str(path)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{where}: not valid YAML ({first})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{where}: a camera_info YAML must be a mapping, got {type(doc).__name__}")
    for key in ("image_width", "image_height", "camera_matrix", "distortion_model", "distortion_coefficients"):
        if key not in doc:
            raise ValueError(f"{where}: missing key {key}")
    w, h = doc["image_width"], doc["image_height"]
    for key, v in (("image_width", w), ("image_height", h)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{where}: {key} must be a positive integer, got {v!r}")
    k = _matrix_field(where, "camera_matrix", doc["camera_matrix"], 3, 3)
    model = doc["distortion_model"]
    if model not in DISTORTION_MODELS:
        raise ValueError(f"{where}: distortion_model must be one of {', '.join(DISTORTION_MODELS)}, got {model!r}")
    dist = _matrix_field(where, "distortion_coefficients", doc["distortion_coefficients"], 1, None).ravel()
    if dist.size != DISTORTION_MODELS[model]:
        raise ValueError(
            f"{where}: distortion_coefficients must have {DISTORTION_MODELS[model]} numbers for {model}, got {dist.size}"
        )
    name = doc.get("camera_name", "")
    return _camera_from(where, k, dist, w, h, str(name) if name is not None else "", **extra)


def _read_opencv(path: Path, width: int | None, height: int | None, **extra: Any) -> Camera:
    cv2 = opencv()

    where = str(path)
    try:
        fs = cv2.FileStorage(os.fspath(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    except (cv2.error, SystemError) as exc:  # OpenCV 5's parser raises SystemError on a malformed file
        cause = exc.__cause__ if exc.__cause__ is not None else exc
        lines = [ln for ln in str(cause).strip().splitlines() if ln.strip()]
        raise ValueError(f"{where}: not a readable OpenCV FileStorage file ({lines[-1] if lines else 'unreadable'})") from None
    try:
        if not fs.isOpened():
            raise ValueError(f"{where}: not a readable OpenCV FileStorage file")

        def mat(key: str) -> F:
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                raise ValueError(f"{where}: missing key {key}")
            m = node.mat()
            if m is None:
                raise ValueError(f"{where}: {key} must be an opencv-matrix")
            m = np.asarray(m, dtype=float)
            if not np.isfinite(m).all():
                raise ValueError(f"{where}: {key} must be finite, got {m.tolist()!r}")
            return m

        def integer(keys: tuple[str, ...], given: int | None) -> int | None:
            for key in keys:
                node = fs.getNode(key)
                if not node.empty() and not node.isNone():
                    v = node.real()
                    if not (math.isfinite(v) and v >= 1 and v == int(v)):
                        raise ValueError(f"{where}: {key} must be a positive integer, got {v!r}")
                    return int(v)
            return given

        k = mat("camera_matrix")
        if k.shape != (3, 3):
            raise ValueError(f"{where}: camera_matrix must be 3×3, got shape {k.shape}")
        d = mat("distortion_coefficients")
        if d.ndim != 2 or 1 not in d.shape:
            raise ValueError(f"{where}: distortion_coefficients must be a row or column of numbers, got shape {d.shape}")
        w = integer(("image_width", "width"), width)
        h = integer(("image_height", "height"), height)
    finally:
        fs.release()
    if w is None or h is None:
        raise ValueError(f"{where}: missing key image_width/image_height (or give width and height)")
    return _camera_from(where, k, d.ravel(), w, h, path.stem, **extra)


def read_camera(path: str | os.PathLike[str], *, width: int | None = None, height: int | None = None,
                **extra: Any) -> Camera:
    """A :class:`Camera` from a calibration file: ROS ``camera_info`` YAML or OpenCV FileStorage YAML.

    The format is told by the content: a file with OpenCV's ``%YAML:1.0`` header or an ``!!opencv-matrix``
    (OpenCV 5 writes ``%YAML 1.2``) is read with ``cv2.FileStorage``; anything else as a ROS file (``image_width``, ``image_height``, ``camera_matrix``
    ``{rows, cols, data}``, ``distortion_model`` in :data:`DISTORTION_MODELS`, ``distortion_coefficients``).
    ROS's ``rectification_matrix`` and ``projection_matrix`` are ignored (a monocular camera's fixes come
    from ``camera_matrix`` and the distortion).

    Parameters
    ----------
    path : path-like
        The file.
    width, height : int, optional
        px, the image size when an OpenCV file has no ``image_width``/``image_height``.
    **extra
        Other :class:`Camera` fields (``fps``, ``exposure``, ``read_noise``, ``latency``, mounting).

    Raises
    ------
    ValueError
        One line naming the file and the key: missing key, wrong shape, non-finite value, unknown
        distortion model.
    """
    p = check_input_file(path, "camera calibration", max_bytes=1 << 20)
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{p}: not a text file (camera calibration YAML expected)") from None
    first = text.lstrip().splitlines()[0] if text.strip() else ""
    if first.startswith("%YAML:") or "!!opencv-matrix" in text:
        return _read_opencv(p, width, height, **extra)
    return _read_ros(p, text, **extra)
