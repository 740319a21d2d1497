"""What the robot's upward camera sees: sky, the quadrotor's underside and the tag on its belly.

Per frame, only the region of interest around the vehicle is drawn; the rest of the frame is one of a bank of
pre-drawn noisy skies (drawn once per renderer from its seed: the noise outside the region of interest repeats
between frames, inside it is fresh from the frame's generator). Inside the region:

1. the vehicle's parts (rotor discs, arms, body plate; dark, opaque, antialiased polygons) and the tag
   (``cv2.aruco.generateImageMarker``, warped with ``warpPerspective`` from its four projected corners) are
   drawn back to front in the ideal (pinhole) image at ``supersample`` times the resolution, with an alpha
   layer, and box-filtered down (``INTER_AREA``);
2. motion blur: both layers are convolved with a line kernel, the projection of the vehicle centre's
   camera-frame velocity over the exposure (the rotation during the exposure is left out);
3. lens distortion: ``cv2.remap`` through a per-camera map (distorted pixel → ideal pixel, computed once with
   ``cv2.undistortPoints`` with a tight criterion);
4. composition over the sky, gain (``gain > 1`` over-exposes and clips), the sun glare (additive) and the
   sensor's read noise, rounded to 8 bits.

Pixel centres are at integer coordinates (OpenCV's convention) throughout, so the truth corners a
:class:`Frame` carries (``cv2.projectPoints`` of the tag's black-square corners) are where
``cv2.aruco.ArucoDetector`` should find them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import finite_scalar, nonneg, positive, positive_int, vector
from ..config import distort_normalized
from .camera import Camera
from .tag import FAMILIES, R_BODY_TAG, TagSpec, VehicleShape, tag_object_points
from . import opencv

__all__ = ["Frame", "RenderOptions", "Renderer", "camera_frame_state", "distortion_map"]

F = NDArray[np.float64]


@dataclass(frozen=True)
class RenderOptions:
    """Scene and sensor effects (grey levels are 8-bit DN before ``gain``).

    Parameters
    ----------
    sky_top, sky_bottom : float
        Sky brightness at the image's top and bottom rows (a vertical gradient).
    sky_texture : float
        Std of a smooth (cloud-like) sky texture, DN.
    white_level, black_level : float
        The tag's white and black in the shade of the belly.
    body_level, arm_level, rotor_level : float
        The dark parts of the underside.
    gain : float
        Exposure gain on the scene (``> 1`` saturates the sky first, then the tag's white).
    glare : float
        Peak of the sun's glare, DN added (0: none).
    glare_center : (float, float)
        Glare centre as fractions of (width, height).
    glare_radius : float
        Glare's Gaussian radius as a fraction of the width.
    occlusion : float
        Fraction ``[0, 1)`` of the tag's width covered by a dark bar nearer the camera (0: none).
    motion_blur : bool
        Blur along the projected velocity over the exposure.
    supersample : int
        Supersampling of the region of interest (1–4).
    sky_bank : int
        Number of pre-drawn noisy skies.
    """

    sky_top: float = 225.0
    sky_bottom: float = 190.0
    sky_texture: float = 4.0
    white_level: float = 170.0
    black_level: float = 25.0
    body_level: float = 55.0
    arm_level: float = 45.0
    rotor_level: float = 75.0
    gain: float = 1.0
    glare: float = 0.0
    glare_center: tuple[float, float] = (0.8, 0.2)
    glare_radius: float = 0.15
    occlusion: float = 0.0
    motion_blur: bool = True
    supersample: int = 2
    sky_bank: int = 4

    def __post_init__(self) -> None:
        for k in ("sky_top", "sky_bottom", "sky_texture", "white_level", "black_level", "body_level", "arm_level",
                  "rotor_level", "glare"):
            object.__setattr__(self, k, nonneg(f"RenderOptions.{k}", getattr(self, k)))
        object.__setattr__(self, "gain", positive("RenderOptions.gain", self.gain))
        object.__setattr__(self, "glare_center", tuple(vector("RenderOptions.glare_center", self.glare_center, 2)))
        object.__setattr__(self, "glare_radius", positive("RenderOptions.glare_radius", self.glare_radius))
        occ = nonneg("RenderOptions.occlusion", self.occlusion)
        if occ >= 1.0:
            raise ValueError(f"RenderOptions.occlusion must be < 1, got {self.occlusion!r}")
        object.__setattr__(self, "occlusion", occ)
        if not isinstance(self.motion_blur, bool):
            raise ValueError(f"RenderOptions.motion_blur must be true or false, got {self.motion_blur!r}")
        ss = positive_int("RenderOptions.supersample", self.supersample)
        if ss > 4:
            raise ValueError(f"RenderOptions.supersample must be 1–4, got {self.supersample!r}")
        object.__setattr__(self, "supersample", ss)
        object.__setattr__(self, "sky_bank", positive_int("RenderOptions.sky_bank", self.sky_bank))


@dataclass(frozen=True, eq=False)
class Frame:
    """A rendered image and the truth behind it.

    Attributes
    ----------
    image : ndarray, shape (height, width), uint8
    time : float
        s, capture time (mid-exposure).
    position : ndarray, shape (3,)
        m, the tag's centre in the camera frame (OpenCV = fovmpc camera frame, see :mod:`.camera`).
    rotation : ndarray, shape (3, 3)
        ``R_ct``, tag → camera.
    corners : ndarray, shape (4, 2) or (0, 2)
        px, the black square's corners (detector order), distorted; empty when the tag is not drawn.
    tag_visible : bool
        The tag faces the camera and all four corners are in the image.
    side_px : float
        px, the black square's mean projected edge (0 when not drawn).
    blur_px : float
        px, length of the motion-blur streak.
    """

    image: NDArray[np.uint8]
    time: float
    position: F
    rotation: F
    corners: F
    tag_visible: bool
    side_px: float
    blur_px: float


def camera_frame_state(
    camera: Camera,
    position: ArrayLike,
    velocity: ArrayLike,
    rotation: ArrayLike,
    robot_pose: ArrayLike,
    robot_velocity: ArrayLike = (0.0, 0.0, 0.0),
    robot_yaw_rate: float = 0.0,
) -> tuple[F, F, F]:
    """The quadrotor's world-frame state seen from the camera on the robot.

    Parameters
    ----------
    camera : Camera
    position, velocity : array_like, shape (3,)
        m, m/s in W.
    rotation : array_like, shape (3, 3)
        ``C_gb`` (body → W).
    robot_pose : array_like, shape (3,)
        ``(x, y, heading)`` m, m, rad.
    robot_velocity : array_like, shape (3,)
        m/s, the camera origin's velocity in W (the robot's, for a camera on its turning axis).
    robot_yaw_rate : float
        rad/s.

    Returns
    -------
    position_c, velocity_c : ndarray, shape (3,)
        m, m/s in the camera frame (the velocity as the camera sees it, turning included).
    rotation_cb : ndarray, shape (3, 3)
        Body → camera.
    """
    origin, r_wc = camera.pose(robot_pose)
    p = vector("position", position, 3)
    c = r_wc.T @ (p - origin)
    w = finite_scalar("robot_yaw_rate", robot_yaw_rate)
    v_c = r_wc.T @ (vector("velocity", velocity, 3) - vector("robot_velocity", robot_velocity, 3))
    v_c = v_c - np.cross([0.0, 0.0, w], c)
    return c, v_c, r_wc.T @ np.asarray(rotation, dtype=float)


@functools.lru_cache(maxsize=4)
def distortion_map(camera: Camera) -> tuple[NDArray[np.float32], NDArray[np.float32]] | None:
    """For each pixel of the distorted image, the ideal (pinhole) pixel it shows: ``(map_x, map_y)``, each
    (height, width) float32; None for a camera without distortion."""
    cv2 = opencv()
    if not any(camera.distortion):
        return None
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    ideal = cv2.undistortPoints(pts, camera.matrix, camera.dist_coeffs, R=None, P=camera.matrix, criteria=crit).reshape(-1, 2)
    mx = ideal[:, 0].reshape(camera.height, camera.width).astype(np.float32)
    my = ideal[:, 1].reshape(camera.height, camera.width).astype(np.float32)
    mx.setflags(write=False)
    my.setflags(write=False)
    return mx, my


def _circle(center: F, radius: float, n: int = 24) -> F:
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), np.full(n, center[2])], 1)


class Renderer:
    """Draws camera frames of the quadrotor (see the module docstring for the pipeline).

    Parameters
    ----------
    camera : Camera
    tag : TagSpec
    vehicle : VehicleShape, optional
        Default: :meth:`VehicleShape.for_tag`.
    options : RenderOptions, optional
    seed : int
        Seed of the sky bank and of the default frame generator.
    """

    def __init__(self, camera: Camera, tag: TagSpec, vehicle: VehicleShape | None = None,
                 options: RenderOptions | None = None, seed: int = 0) -> None:
        if not isinstance(camera, Camera):
            raise ValueError(f"Renderer.camera must be a Camera, got {camera!r}")
        if not isinstance(tag, TagSpec):
            raise ValueError(f"Renderer.tag must be a TagSpec, got {tag!r}")
        self.camera = camera
        self.tag = tag
        self.vehicle = vehicle if vehicle is not None else VehicleShape.for_tag(tag)
        if not isinstance(self.vehicle, VehicleShape):
            raise ValueError(f"Renderer.vehicle must be a VehicleShape, got {vehicle!r}")
        self.options = options if options is not None else RenderOptions()
        if not isinstance(self.options, RenderOptions):
            raise ValueError(f"Renderer.options must be RenderOptions, got {options!r}")
        self.rng = np.random.default_rng(seed)
        self._maps = distortion_map(camera)
        self._build_sky(np.random.default_rng([seed, 1]))
        self._build_parts()
        self._textures: dict[int, tuple[NDArray[np.float32], float]] = {}

    # --- set-up ------------------------------------------------------------------------------------------
    def _build_sky(self, rng: np.random.Generator) -> None:
        cv2 = opencv()
        o, cam = self.options, self.camera
        h, w = cam.height, cam.width
        rows = np.linspace(o.sky_top, o.sky_bottom, h, dtype=np.float32)[:, None]
        sky = np.repeat(rows, w, axis=1)
        if o.sky_texture > 0:
            small = rng.standard_normal((max(2, h // 64), max(2, w // 64))).astype(np.float32)
            tex = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
            sky += o.sky_texture * tex / max(float(tex.std()), 1e-6)
        self.sky = sky
        glare = np.zeros((h, w), np.float32)
        if o.glare > 0:
            gx, gy = o.glare_center[0] * w, o.glare_center[1] * h
            rad = o.glare_radius * w
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            d2 = ((xx - gx) ** 2 + (yy - gy) ** 2) / (rad * rad)
            glare = o.glare * (np.exp(-d2) + 0.25 * np.exp(-d2 / 9.0)).astype(np.float32)
        self.glare = glare
        base = sky * o.gain + glare
        bank = []
        for _ in range(o.sky_bank):
            noisy = base + cam.read_noise * rng.standard_normal((h, w), dtype=np.float32)
            bank.append(np.clip(np.rint(noisy), 0, 255).astype(np.uint8))
        self._bank = bank

    def _build_parts(self) -> None:
        v, o = self.vehicle, self.options
        parts: list[tuple[F, float]] = []
        for k in range(4):
            a = math.pi / 4 + k * math.pi / 2
            parts.append((_circle(np.array([v.arm_length * math.cos(a), v.arm_length * math.sin(a), 0.03]),
                                  v.rotor_radius), o.rotor_level))
        for k in range(4):
            a = math.pi / 4 + k * math.pi / 2
            d, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
            hw = 0.5 * v.arm_width
            q = [d * 0 + n * hw, d * v.arm_length + n * hw, d * v.arm_length - n * hw, -n * hw]
            parts.append((np.array([[p[0], p[1], 0.0] for p in q]), o.arm_level))
        b, z = v.body_half, -0.5 * v.belly_depth
        parts.append((np.array([[b, b, z], [-b, b, z], [-b, -b, z], [b, -b, z]]), o.body_level))
        self._parts = parts
        # the printed tag with its white border (texture corners in the tag frame, then the body frame)
        hp = 0.5 * self.tag.plate_size
        plate_t = np.array([[-hp, hp, 0.0], [hp, hp, 0.0], [hp, -hp, 0.0], [-hp, -hp, 0.0]])
        belly = np.array([0.0, 0.0, -v.belly_depth])
        self._plate_b = plate_t @ R_BODY_TAG.T + belly
        self._square_b = tag_object_points(self.tag.size) @ R_BODY_TAG.T + belly
        self._belly = belly
        hull = [p for p, _ in parts] + [self._plate_b]
        self._hull_b = np.concatenate(hull)

    def _texture(self, cell_px: float) -> tuple[NDArray[np.float32], float]:
        """The tag image at the power-of-two cells size ≥ the projected one (≥ 2 px per cell)."""
        cv2 = opencv()
        k = int(2 ** math.ceil(math.log2(max(cell_px, 2.0))))
        k = min(k, 64)
        if k not in self._textures:
            o, t = self.options, self.tag
            name, cells = FAMILIES[t.family]
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
            marker = cv2.aruco.generateImageMarker(dictionary, t.tag_id, cells * k, borderBits=1)
            wb = int(round(t.white_border_cells * k))
            img = cv2.copyMakeBorder(marker, wb, wb, wb, wb, cv2.BORDER_CONSTANT, value=255)
            tex = np.where(img > 127, o.white_level, o.black_level).astype(np.float32)
            self._textures[k] = (tex, float(img.shape[0]))
        return self._textures[k]

    # --- drawing -------------------------------------------------------------------------------------------
    def _ideal(self, pts_c: F) -> F:
        cam = self.camera
        return np.stack([cam.fx * pts_c[:, 0] / pts_c[:, 2] + cam.cx, cam.fy * pts_c[:, 1] / pts_c[:, 2] + cam.cy], 1)

    def _distorted(self, pts_c: F) -> F:
        cam = self.camera
        xy = pts_c[:, :2] / pts_c[:, 2:3]
        d = distort_normalized(xy, cam.distortion) if any(cam.distortion) else xy
        return np.stack([cam.fx * d[:, 0] + cam.cx, cam.fy * d[:, 1] + cam.cy], 1)

    def render(self, position: ArrayLike, velocity: ArrayLike, rotation: ArrayLike, robot_pose: ArrayLike,
               time: float, rng: np.random.Generator | None = None, **robot_motion: Any) -> Frame:
        """A frame of the quadrotor in the world seen by the camera on the robot (the closed loop's entry).

        Parameters
        ----------
        position, velocity : array_like, shape (3,)
            m, m/s, the quadrotor's true state in W.
        rotation : array_like, shape (3, 3)
            ``C_gb``, body → W.
        robot_pose : array_like, shape (3,)
            ``(x, y, heading)``.
        time : float
            s, capture time (mid-exposure).
        rng : numpy.random.Generator, optional
            The frame's noise (default: the renderer's own, seeded).
        **robot_motion
            ``robot_velocity`` (3,) m/s and ``robot_yaw_rate`` rad/s for the motion blur.
        """
        c, v_c, r_cb = camera_frame_state(self.camera, position, velocity, rotation, robot_pose, **robot_motion)
        return self.render_camera(c, r_cb, v_c, time=time, rng=rng)

    def render_camera(self, position: ArrayLike, rotation: ArrayLike, velocity: ArrayLike = (0.0, 0.0, 0.0),
                      time: float = 0.0, rng: np.random.Generator | None = None) -> Frame:
        """A frame with the quadrotor given in the camera frame.

        Parameters
        ----------
        position : array_like, shape (3,)
            m, the centre of mass in the camera frame.
        rotation : array_like, shape (3, 3)
            ``R_cb``, body → camera.
        velocity : array_like, shape (3,)
            m/s, the centre's velocity in the camera frame (motion blur).
        time : float
            s.
        rng : numpy.random.Generator, optional
        """
        cv2 = opencv()
        cam, o = self.camera, self.options
        rng = self.rng if rng is None else rng
        p = vector("Renderer.render_camera: position", position, 3)
        r_cb = np.asarray(rotation, dtype=float)
        if r_cb.shape != (3, 3) or not np.isfinite(r_cb).all():
            raise ValueError(f"Renderer.render_camera: rotation must be a finite 3×3 matrix, got {r_cb.tolist()!r}")
        vel = vector("Renderer.render_camera: velocity", velocity, 3)
        t = finite_scalar("Renderer.render_camera: time", time)
        image = self._bank[int(rng.integers(len(self._bank)))].copy()
        r_ct = r_cb @ R_BODY_TAG
        tag_c = r_cb @ self._belly + p
        none = np.zeros((0, 2))
        hull_c = self._hull_b @ r_cb.T + p
        if hull_c[:, 2].min() < 1e-3 * max(1.0, float(np.linalg.norm(p))):
            return Frame(image, t, tag_c, r_ct, none, False, 0.0, 0.0)
        # motion blur streak in the ideal image
        blur = np.zeros(2)
        if o.motion_blur and cam.exposure > 0 and np.any(vel):
            ends = np.array([p - 0.5 * cam.exposure * vel, p + 0.5 * cam.exposure * vel])
            if ends[:, 2].min() > 0:
                e = self._ideal(ends)
                blur = e[1] - e[0]
        blur_len = float(np.hypot(*blur))
        pad = int(math.ceil(0.5 * blur_len)) + 3
        hull_d = self._distorted(hull_c)
        u0 = max(int(math.floor(hull_d[:, 0].min())) - pad, 0)
        u1 = min(int(math.ceil(hull_d[:, 0].max())) + pad + 1, cam.width)
        v0 = max(int(math.floor(hull_d[:, 1].min())) - pad, 0)
        v1 = min(int(math.ceil(hull_d[:, 1].max())) + pad + 1, cam.height)
        square_c = self._square_b @ r_cb.T + p
        corners = self._distorted(square_c)
        facing = float(r_ct[:, 2] @ -tag_c) > 0.0
        inside = bool(np.all((corners[:, 0] >= -0.5) & (corners[:, 0] <= cam.width - 0.5)
                             & (corners[:, 1] >= -0.5) & (corners[:, 1] <= cam.height - 0.5)))
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
        if u1 <= u0 or v1 <= v0:
            return Frame(image, t, tag_c, r_ct, corners if facing else none, False, side if facing else 0.0, blur_len)
        # the ideal-image box that the distorted region shows
        if self._maps is not None:
            mx, my = self._maps[0][v0:v1, u0:u1], self._maps[1][v0:v1, u0:u1]
            iu0, iu1 = int(math.floor(mx.min())) - 2, int(math.ceil(mx.max())) + 3
            iv0, iv1 = int(math.floor(my.min())) - 2, int(math.ceil(my.max())) + 3
        else:
            iu0, iu1, iv0, iv1 = u0, u1, v0, v1
        ss = o.supersample
        bw, bh = iu1 - iu0, iv1 - iv0
        layer = np.zeros((bh * ss, bw * ss), np.uint8)
        alpha = np.zeros((bh * ss, bw * ss), np.uint8)
        shift = 4
        scale = float(1 << shift)

        def to_ss(ideal: F) -> F:
            return (ideal - np.array([iu0, iv0]) + 0.5) * ss - 0.5

        for pts_b, level in self._parts:
            pc = pts_b @ r_cb.T + p
            poly = np.rint(to_ss(self._ideal(pc)) * scale).astype(np.int32)
            lv = int(round(min(level, 255.0)))
            cv2.fillPoly(layer, [poly], lv, lineType=cv2.LINE_AA, shift=shift)
            cv2.fillPoly(alpha, [poly], 255, lineType=cv2.LINE_AA, shift=shift)
        layer_f = layer.astype(np.float32)
        alpha_f = alpha.astype(np.float32) * (1.0 / 255.0)
        if facing:
            plate_c = self._plate_b @ r_cb.T + p
            dst = to_ss(self._ideal(plate_c)).astype(np.float32)
            cell = side / self.tag.cells
            tex, n = self._texture(cell * ss)
            src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
            h = cv2.getPerspectiveTransform(src, dst)
            size = (bw * ss, bh * ss)
            warped = cv2.warpPerspective(tex, h, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                         borderValue=0)
            mask = cv2.warpPerspective(np.ones_like(tex), h, size, flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            layer_f = layer_f * (1.0 - mask) + warped * mask
            alpha_f = alpha_f * (1.0 - mask) + mask
            if o.occlusion > 0:
                # a dark bar over the tag's left part, nearer the camera (a wire, a branch)
                q = to_ss(self._ideal(square_c))
                left = q[[0, 3]]
                right = q[[1, 2]]
                edge = left + o.occlusion * 1.25 * (right - left)
                bar = np.array([left[0] - 0.25 * (right[0] - left[0]), edge[0], edge[1],
                                left[1] - 0.25 * (right[1] - left[1])])
                occ = np.zeros_like(alpha)
                cv2.fillPoly(occ, [np.rint(bar * scale).astype(np.int32)], 255, lineType=cv2.LINE_AA, shift=shift)
                m = occ.astype(np.float32) * (1.0 / 255.0)
                layer_f = layer_f * (1.0 - m) + o.arm_level * m
                alpha_f = alpha_f * (1.0 - m) + m
        if ss > 1:
            layer_f = cv2.resize(layer_f, (bw, bh), interpolation=cv2.INTER_AREA)
            alpha_f = cv2.resize(alpha_f, (bw, bh), interpolation=cv2.INTER_AREA)
        if blur_len >= 0.5:
            k = int(math.ceil(blur_len)) | 1
            k += 2
            kernel = np.zeros((k, k), np.float32)
            c0 = (k - 1) / 2.0
            a = np.array([c0, c0]) - 0.5 * blur
            b = np.array([c0, c0]) + 0.5 * blur
            nseg = max(int(math.ceil(blur_len * 4)), 2)
            for s in np.linspace(0.0, 1.0, nseg):
                x, y = a + s * (b - a)
                xi, yi = int(math.floor(x)), int(math.floor(y))
                fx, fy = x - xi, y - yi
                kernel[yi, xi] += (1 - fx) * (1 - fy)
                kernel[yi, xi + 1] += fx * (1 - fy)
                kernel[yi + 1, xi] += (1 - fx) * fy
                kernel[yi + 1, xi + 1] += fx * fy
            kernel /= kernel.sum()
            layer_f = cv2.filter2D(layer_f, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            alpha_f = cv2.filter2D(alpha_f, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        if self._maps is not None:
            mxr = np.ascontiguousarray(mx - np.float32(iu0))
            myr = np.ascontiguousarray(my - np.float32(iv0))
            layer_f = cv2.remap(layer_f, mxr, myr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            alpha_f = cv2.remap(alpha_f, mxr, myr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        else:
            layer_f = layer_f[: v1 - v0, : u1 - u0]
            alpha_f = alpha_f[: v1 - v0, : u1 - u0]
        roi = (self.sky[v0:v1, u0:u1] * (1.0 - alpha_f) + layer_f) * o.gain + self.glare[v0:v1, u0:u1]
        if cam.read_noise > 0:
            roi = roi + cam.read_noise * rng.standard_normal(roi.shape, dtype=np.float32)
        image[v0:v1, u0:u1] = np.clip(np.rint(roi), 0, 255).astype(np.uint8)
        return Frame(image, t, tag_c, r_ct, corners if facing else none, facing and inside,
                     side if facing else 0.0, blur_len)
