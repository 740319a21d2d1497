"""Fiducial detection: image → camera-frame position fixes of the tag, with a covariance, stamped at capture.

Corners come from ``cv2.aruco.ArucoDetector`` (AprilTag dictionaries; or ``pupil_apriltags`` when installed and
asked for), the pose from ``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)`` on the undistorted model (the lens
coefficients go to solvePnP). Of IPPE's two solutions of the planar ambiguity, the one whose rotation is nearer
the attitude predicted from the IMU (``R_cb``, body → camera) is kept when an attitude is given, else the one
with the smaller reprojection error.

The covariance of a fix is a model (:class:`CovarianceModel`) of range, viewing angle and pixel noise, whose
constants were fitted to rendered frames (docs/vision.md gives the numbers and the command that fitted them).

Every detection passes the gates of :class:`Gates` or is dropped and counted in :class:`DetectionStats` by
reason: wrong id, several tags of the id, a corner at the image border, blurred, saturated, a large
reprojection error, a pose behind the camera or not finite, an attitude that matches neither solution. A fix
never holds a NaN.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import nonneg, positive
from .camera import Camera
from .tag import FAMILIES, R_BODY_TAG, TagSpec, tag_object_points
from ..lazy import optional_import
from . import opencv

__all__ = [
    "BACKENDS",
    "REFINEMENTS",
    "CovarianceModel",
    "DetectionStats",
    "Gates",
    "TagDetector",
    "TagFix",
    "annotate",
    "pupil_available",
    "pupil_detector",
    "refine_edges",
]

F = NDArray[np.float64]

#: corner refinement name → OpenCV constant name of the first pass ("apriltag" refines again with
#: CORNER_REFINE_APRILTAG on a crop around each marker; "edges" fits lines to the black square's sides,
#: :func:`refine_edges`).
REFINEMENTS: dict[str, str] = {
    "edges": "CORNER_REFINE_SUBPIX",
    "none": "CORNER_REFINE_NONE",
    "subpix": "CORNER_REFINE_SUBPIX",
    "contour": "CORNER_REFINE_CONTOUR",
    "apriltag": "CORNER_REFINE_APRILTAG",
}
BACKENDS = ("opencv", "pupil")

#: reasons a detection is dropped, in the order the gates run
REASONS = ("wrong_id", "several", "border", "saturated", "blurred", "not_finite", "behind", "reprojection",
           "attitude")


def pupil_available() -> bool:
    """Whether the optional ``pupil_apriltags`` backend can be imported."""
    try:
        pupil_detector("tag36h11")
    except ImportError:
        return False
    return True


def pupil_detector(family: str) -> Any:
    """A ``pupil_apriltags.Detector`` for ``family`` (full resolution, edge refinement), or
    :class:`fovmpc.lazy.MissingExtra` naming the extra ``apriltags``."""
    pa = optional_import("pupil_apriltags", "apriltags", "TagDetector(backend='pupil')")
    return pa.Detector(families=family, quad_decimate=1.0, refine_edges=1)


@dataclass(frozen=True)
class CovarianceModel:
    """Per-fix covariance from range ``r``, viewing angle ``α`` and the camera's read noise ``n``.

    Across the line of sight and along it (``f = √(fx·fy)`` px, ``s`` the tag edge m, ``S = f·s/r`` the tag's
    edge in px)::

        σ_⊥ = r/f     · √(a_perp² + (b_perp·n)² + (g_perp·30 px/S)²) · √(1 + c_perp·sin²α)
        σ_∥ = r²/(f·s) · √(a_par² + (b_par·n)² + (g_par·30 px/S)²) · √(1 + c_par·sin²α)

    ``a`` are the noise-free floors (rasterisation, refinement), ``b`` the growth with read noise (DN), ``g``
    the growth on small tags (few pixels per cell), ``c`` the growth with the tag's tilt from the line of
    sight; all in px of corner error. The covariance is ``R diag(σ_⊥², σ_⊥², σ_∥²) Rᵀ`` with ``R``'s third
    column the unit line of sight, times ``scale`` (1: as fitted). The defaults were fitted by
    ``python -m fovmpc.bench.vision calibrate`` on rendered frames (docs/vision.md).
    """

    a_perp: float = 0.0159
    b_perp: float = 0.00119
    g_perp: float = 0.0188
    c_perp: float = 1.39
    a_par: float = 0.0
    b_par: float = 0.00489
    g_par: float = 0.0443
    c_par: float = 9.06
    scale: float = 1.0

    def __post_init__(self) -> None:
        for k in ("a_perp", "b_perp", "g_perp", "c_perp", "a_par", "b_par", "g_par", "c_par"):
            object.__setattr__(self, k, nonneg(f"CovarianceModel.{k}", getattr(self, k)))
        object.__setattr__(self, "scale", positive("CovarianceModel.scale", self.scale))
        if self.a_perp == self.b_perp == self.g_perp == 0 or self.a_par == self.b_par == self.g_par == 0:
            raise ValueError("CovarianceModel: a zero variance (all of a, b, g zero across or along the line of sight)")

    def sigmas(self, range_m: float, view_angle: float, f_px: float, tag_size: float, read_noise: float) -> tuple[float, float]:
        """``(σ_⊥, σ_∥)`` in m."""
        n = read_noise
        small = 30.0 * range_m / (f_px * tag_size)
        s2 = math.sin(view_angle) ** 2
        s_perp = (range_m / f_px * math.sqrt(self.a_perp**2 + (self.b_perp * n) ** 2 + (self.g_perp * small) ** 2)
                  * math.sqrt(1.0 + self.c_perp * s2))
        s_par = (range_m * range_m / (f_px * tag_size)
                 * math.sqrt(self.a_par**2 + (self.b_par * n) ** 2 + (self.g_par * small) ** 2)
                 * math.sqrt(1.0 + self.c_par * s2))
        return s_perp, s_par

    def covariance(self, position: F, normal: F, f_px: float, tag_size: float, read_noise: float) -> F:
        """The (3, 3) covariance in m² of a fix at ``position`` (3,) m whose tag normal is ``normal`` (3,)."""
        r = float(np.linalg.norm(position))
        los = position / r
        cos_a = min(abs(float(normal @ los)), 1.0)
        s_perp, s_par = self.sigmas(r, math.acos(cos_a), f_px, tag_size, read_noise)
        # P = σ_⊥² I + (σ_∥² − σ_⊥²) l lᵀ
        return self.scale * (s_perp * s_perp * np.eye(3) + (s_par * s_par - s_perp * s_perp) * np.outer(los, los))


@dataclass(frozen=True)
class Gates:
    """When a detection gives no fix.

    Parameters
    ----------
    border_px : float
        A corner nearer the image border than this (a tag cut by the border).
    max_saturated_fraction : float
        Fraction of the tag's pixels at 255 above which the frame is over-exposed.
    max_edge_px : float
        Edge width (contrast over the steepest derivative across a pair of the tag's sides, px) above which
        the tag is blurred (a sharp edge measures about 2 px).
    max_reprojection_px : float
        RMS reprojection error of the kept pose.
    max_attitude_error : float
        rad, with an attitude given: the kept solution's rotation must be this near the predicted one.
    min_range, max_range : float
        m, the fix's range must lie in ``(min_range, max_range]``.
    """

    border_px: float = 2.0
    max_saturated_fraction: float = 0.25
    max_edge_px: float = 5.0
    max_reprojection_px: float = 2.0
    max_attitude_error: float = 0.6
    min_range: float = 0.05
    max_range: float = 1000.0

    def __post_init__(self) -> None:
        for k in ("border_px", "max_saturated_fraction", "max_edge_px", "max_reprojection_px",
                  "max_attitude_error", "min_range"):
            object.__setattr__(self, k, nonneg(f"Gates.{k}", getattr(self, k)))
        object.__setattr__(self, "max_range", positive("Gates.max_range", self.max_range))


@dataclass(frozen=True, eq=False)
class TagFix:
    """A camera-frame position fix of the tag.

    Attributes
    ----------
    time : float
        s, capture time of the frame.
    tag_id : int
    position : ndarray, shape (3,)
        m, the tag's centre in the camera frame (OpenCV's: x right, y down, z along the optical axis).
    covariance : ndarray, shape (3, 3)
        m².
    rotation : ndarray, shape (3, 3)
        ``R_ct``, tag → camera (the chosen IPPE solution).
    corners : ndarray, shape (4, 2)
        px, as detected (distorted image).
    reprojection_px : float
        RMS reprojection error of the pose.
    """

    time: float
    tag_id: int
    position: F
    covariance: F
    rotation: F
    corners: F
    reprojection_px: float

    def body_position(self, tag_offset: ArrayLike, rotation_cb: ArrayLike | None = None) -> F:
        """The vehicle's centre in the camera frame, m (3,): the tag's centre minus the tag's mounting
        offset ``tag_offset`` (3,) m (body frame) rotated by ``rotation_cb`` (default: the fix's own
        rotation, ``R_ct R_bodytagᵀ``)."""
        r_cb = self.rotation @ R_BODY_TAG.T if rotation_cb is None else np.asarray(rotation_cb, dtype=float)
        return self.position - r_cb @ np.asarray(tag_offset, dtype=float)


@dataclass
class DetectionStats:
    """Counters of a detector (mutable: the detector adds to them).

    Attributes
    ----------
    frames : int
    frames_with_fix : int
    detections : int
        Markers the backend returned (any id).
    fixes : int
    rejected : collections.Counter
        reason (:data:`REASONS`) → count.
    """

    frames: int = 0
    frames_with_fix: int = 0
    detections: int = 0
    fixes: int = 0
    rejected: Counter[str] = field(default_factory=Counter)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types."""
        return {"frames": self.frames, "frames_with_fix": self.frames_with_fix, "detections": self.detections,
                "fixes": self.fixes, "rejected": {k: int(self.rejected.get(k, 0)) for k in REASONS}}


def refine_edges(gray: NDArray[np.uint8], corners: F, camera: Camera, samples: int = 12) -> F:
    """Corners from lines fitted to the black square's sides (AprilTag's ``refine_edges`` idea).

    Along each side, ``samples`` points between 15 % and 85 % of its length are moved across the side to
    the steepest intensity step (sub-pixel, parabola through the gradient's peak, searched within ±min(3 px,
    a third of a cell)); the points are undistorted (``cv2.undistortPoints``, so the sides are straight lines
    under any lens), a line is fitted to each side, and the corners are the intersections of adjacent lines,
    distorted back. A side whose fit fails keeps the input corners.

    Parameters
    ----------
    gray : ndarray, shape (h, w), uint8
    corners : ndarray, shape (4, 2)
        px, detector order.
    camera : Camera
    samples : int

    Returns
    -------
    ndarray, shape (4, 2)
        px.
    """
    cv2 = opencv()
    c = np.asarray(corners, dtype=float)
    sides = np.roll(c, -1, axis=0) - c
    length = np.linalg.norm(sides, axis=1)
    if not np.all(length > 4.0):
        return c
    reach = float(min(3.0, length.mean() / 8.0 / 3.0 + 1.0))
    offs = np.linspace(-reach, reach, int(2 * reach / 0.25) + 1)
    ts = np.linspace(0.15, 0.85, samples)
    normal = np.stack([sides[:, 1], -sides[:, 0]], axis=1) / length[:, None]  # outward for the detector's order
    base = c[:, None, :] + ts[None, :, None] * sides[:, None, :]  # (4, m, 2)
    pts = base[:, :, None, :] + offs[None, None, :, None] * normal[:, None, None, :]  # (4, m, k, 2)
    mx = pts[..., 0].reshape(1, -1).astype(np.float32)
    my = pts[..., 1].reshape(1, -1).astype(np.float32)
    prof = cv2.remap(gray, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(float)
    prof = prof.reshape(4, samples, offs.size)
    # the step's mid-level crossing, dark inside to light outside (exact for a symmetric blur of a step; the
    # bilinear profile is piecewise linear, so its gradient's peak would snap to the pixel grid)
    lo = prof[..., :3].mean(axis=2, keepdims=True)
    hi = prof[..., -3:].mean(axis=2, keepdims=True)
    rel = (prof - 0.5 * (lo + hi)) * np.sign(hi - lo)
    above = rel > 0
    # first sample above mid-level, counted from the dark side
    k = np.argmax(above, axis=2)
    ok = (np.abs(hi - lo)[..., 0] > 10.0) & (k > 0) & above.any(axis=2)
    kk = np.clip(k, 1, offs.size - 1)
    r0 = np.take_along_axis(rel, (kk - 1)[..., None], 2)[..., 0]
    r1 = np.take_along_axis(rel, kk[..., None], 2)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(r1 - r0 > 1e-9, -r0 / (r1 - r0), 0.5)
    where = offs[0] + (kk - 1 + np.clip(frac, 0.0, 1.0)) * (offs[1] - offs[0])
    where = np.where(ok, where, np.nan)
    edge = base + where[..., None] * normal[:, None, :]
    ideal = cv2.undistortPoints(np.nan_to_num(edge).reshape(-1, 1, 2), camera.matrix,
                                camera.dist_coeffs).reshape(4, samples, 2)
    # a total-least-squares line per side (the 2×2 scatter's major axis, in closed form), then a refit
    # without the points far off it (a step inside the code pattern); all four sides at once
    w = np.isfinite(where).astype(float)
    for _ in range(2):
        cnt = w.sum(axis=1)
        if np.any(cnt < 4):
            return c
        ctr = (w[..., None] * ideal).sum(axis=1) / cnt[:, None]
        d = ideal - ctr[:, None, :]
        sxx = (w * d[..., 0] ** 2).sum(axis=1)
        syy = (w * d[..., 1] ** 2).sum(axis=1)
        sxy = (w * d[..., 0] * d[..., 1]).sum(axis=1)
        th = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        nrm = np.stack([-np.sin(th), np.cos(th)], axis=1)
        res = np.abs((d * nrm[:, None, :]).sum(axis=2))
        rms = np.sqrt((w * res * res).sum(axis=1) / cnt)
        w = w * (res <= np.maximum(2.5 * rms, 0.05 / camera.fx)[:, None])
    off = (nrm * ctr).sum(axis=1)
    # corner j joins side j−1 (into it) and side j (out of it): n_{j−1}·x = d_{j−1}, n_j·x = d_j
    n0, d0 = np.roll(nrm, 1, axis=0), np.roll(off, 1)
    det = n0[:, 0] * nrm[:, 1] - n0[:, 1] * nrm[:, 0]
    if np.any(np.abs(det) < 1e-9):
        return c
    out = np.stack([(d0 * nrm[:, 1] - n0[:, 1] * off) / det, (n0[:, 0] * off - d0 * nrm[:, 0]) / det], axis=1)
    if not np.isfinite(out).all():
        return c
    pix = cv2.projectPoints(np.column_stack([out, np.ones(4)]), np.zeros(3), np.zeros(3), camera.matrix,
                            camera.dist_coeffs)[0].reshape(4, 2)
    if not np.isfinite(pix).all() or np.abs(pix - c).max() > 3.0:
        return c
    return pix


def _rotation_angle(a: F, b: F) -> float:
    c = (np.trace(a.T @ b) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


class TagDetector:
    """Tags in images → :class:`TagFix` (see the module docstring).

    Parameters
    ----------
    camera : Camera
    tag : TagSpec
        Size and family; ``tag_id`` is the id accepted unless ``any_id``.
    any_id : bool
        Accept every id of the family (the ``detect`` command without ``--tag-id``); several different ids
        then each give a fix, several markers of one id are still refused.
    refine : str
        One of :data:`REFINEMENTS` (docs/vision.md measures them): "edges", the default, fits lines to
        the sides (:func:`refine_edges`); "apriltag" refines a crop around each marker with OpenCV's
        CORNER_REFINE_APRILTAG (twice the corner error, ~15 ms a marker); "subpix" alone overestimates the
        range by ~0.6 %.
    backend : str
        "opencv" or "pupil" (``pupil_apriltags``, optional).
    covariance : CovarianceModel, optional
    gates : Gates, optional
    """

    def __init__(self, camera: Camera, tag: TagSpec, *, any_id: bool = False, refine: str = "edges",
                 backend: str = "opencv", covariance: CovarianceModel | None = None,
                 gates: Gates | None = None) -> None:
        cv2 = opencv()
        if not isinstance(camera, Camera):
            raise ValueError(f"TagDetector.camera must be a Camera, got {camera!r}")
        if not isinstance(tag, TagSpec):
            raise ValueError(f"TagDetector.tag must be a TagSpec, got {tag!r}")
        if refine not in REFINEMENTS:
            raise ValueError(f"TagDetector.refine must be one of {', '.join(REFINEMENTS)}, got {refine!r}")
        if backend not in BACKENDS:
            raise ValueError(f"TagDetector.backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        self.camera, self.tag, self.any_id, self.refine, self.backend = camera, tag, bool(any_id), refine, backend
        self.covariance_model = covariance if covariance is not None else CovarianceModel()
        self.gates = gates if gates is not None else Gates()
        self.stats = DetectionStats()
        self._k, self._d = camera.matrix, camera.dist_coeffs
        self._f = math.sqrt(camera.fx * camera.fy)
        self._obj = tag_object_points(tag.size).reshape(4, 1, 3)
        name = FAMILIES[tag.family][0]
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = getattr(cv2.aruco, REFINEMENTS["subpix" if refine == "apriltag" else refine])
        # one adaptive-threshold window (13 px) instead of OpenCV's three (3, 13, 23): ~5× cheaper; a frame
        # without a marker is searched again with the 23 px window alone, which finds the small far tags the
        # 13 px window misses (docs/vision.md)
        params.adaptiveThreshWinSizeMin = params.adaptiveThreshWinSizeMax = 13
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        wide = cv2.aruco.DetectorParameters()
        wide.cornerRefinementMethod = params.cornerRefinementMethod
        wide.adaptiveThreshWinSizeMin = wide.adaptiveThreshWinSizeMax = 23
        self._fallback = cv2.aruco.ArucoDetector(dictionary, wide)
        self._april: Any = None
        if refine == "apriltag":
            p2 = cv2.aruco.DetectorParameters()
            p2.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
            self._april = cv2.aruco.ArucoDetector(dictionary, p2)
        self._pupil: Any = None
        if backend == "pupil":
            self._pupil = pupil_detector(tag.family)

    # --- corners ---------------------------------------------------------------------------------------------
    def markers(self, gray: NDArray[np.uint8]) -> list[tuple[int, F]]:
        """``(id, corners (4, 2) px)`` of every marker of the family in ``gray``, detector order."""
        if self._pupil is not None:
            out = []
            for d in self._pupil.detect(gray):
                # pupil gives (top-right, top-left, bottom-left, bottom-right) of the printed marker, pixel centres at +0.5
                c = np.asarray(d.corners, dtype=float)[[1, 0, 3, 2]] - 0.5
                out.append((int(d.tag_id), c))
            return out
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None or len(corners) == 0:
            corners, ids, _ = self._fallback.detectMarkers(gray)
        if ids is None or len(corners) == 0:
            return []
        res = [(int(i), np.asarray(c, dtype=float).reshape(4, 2)) for c, i in zip(corners, ids.ravel())]
        if self.refine == "edges":
            return [(i, refine_edges(gray, c, self.camera)) for i, c in res]
        if self._april is None:
            return res
        refined = []
        h, w = gray.shape
        for i, c in res:
            side = float(np.linalg.norm(c[0] - c[2]))
            pad = int(0.5 * side) + 10
            x0, y0 = max(int(c[:, 0].min()) - pad, 0), max(int(c[:, 1].min()) - pad, 0)
            x1, y1 = min(int(c[:, 0].max()) + pad + 1, w), min(int(c[:, 1].max()) + pad + 1, h)
            cc, ii, _ = self._april.detectMarkers(np.ascontiguousarray(gray[y0:y1, x0:x1]))
            best = c
            if ii is not None:
                for c2, i2 in zip(cc, ii.ravel()):
                    # AprilTag's corners put pixel centres at +0.5 (measured: +0.43 px on rendered frames)
                    c2 = np.asarray(c2, dtype=float).reshape(4, 2) + [x0 - 0.5, y0 - 0.5]
                    if int(i2) == i and np.abs(c2 - c).max() < 3.0:
                        best = c2
            refined.append((i, best))
        return refined

    # --- the gates -------------------------------------------------------------------------------------------
    def _image_gates(self, gray: NDArray[np.uint8], c: F) -> str | None:
        cv2 = opencv()
        g, cam = self.gates, self.camera
        if (c[:, 0].min() < g.border_px - 0.5 or c[:, 1].min() < g.border_px - 0.5
                or c[:, 0].max() > cam.width - 0.5 - g.border_px or c[:, 1].max() > cam.height - 0.5 - g.border_px):
            return "border"
        h, w = gray.shape
        x0, y0 = max(int(math.floor(c[:, 0].min())), 0), max(int(math.floor(c[:, 1].min())), 0)
        x1, y1 = min(int(math.ceil(c[:, 0].max())) + 1, w), min(int(math.ceil(c[:, 1].max())) + 1, h)
        patch = gray[y0:y1, x0:x1]
        if patch.size < 9:
            return "border"
        if float(np.count_nonzero(patch >= 255)) / patch.size > g.max_saturated_fraction:
            return "saturated"
        pf = patch.astype(np.float32)
        gx = cv2.Sobel(pf, cv2.CV_32F, 1, 0, ksize=1)
        gy = cv2.Sobel(pf, cv2.CV_32F, 0, 1, ksize=1)
        lo, hi = np.percentile(pf, [5.0, 95.0])
        # edge width across each pair of the quad's sides: contrast over the steepest derivative along the
        # side's normal (a streak blurs the sides across it and leaves the others sharp)
        for a, b in ((0, 1), (1, 2)):
            d = c[b] - c[a]
            n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
            grad = 0.5 * float(np.abs(gx * n[0] + gy * n[1]).max())
            if grad <= 0 or (hi - lo) / grad > g.max_edge_px:
                return "blurred"
        return None

    def _pose(self, c: F, attitude: F | None) -> tuple[F, F, float] | str:
        cv2 = opencv()
        g = self.gates
        try:
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(self._obj, c.reshape(4, 1, 2), self._k, self._d,
                                                        flags=cv2.SOLVEPNP_IPPE_SQUARE)
        except cv2.error:
            return "not_finite"
        sols = []
        for k in range(int(n)):
            rv, tv = np.asarray(rvecs[k], dtype=float).ravel(), np.asarray(tvecs[k], dtype=float).ravel()
            e = float(np.asarray(errs).ravel()[k]) if errs is not None else 0.0
            if not (np.isfinite(rv).all() and np.isfinite(tv).all() and math.isfinite(e)):
                continue
            sols.append((cv2.Rodrigues(rv)[0], tv, e))
        if not sols:
            return "not_finite"
        if attitude is not None:
            predicted = attitude @ R_BODY_TAG
            angles = [_rotation_angle(r, predicted) for r, _, _ in sols]
            k = int(np.argmin(angles))
            if angles[k] > g.max_attitude_error:
                return "attitude"
        else:
            k = int(np.argmin([e for _, _, e in sols]))
        r, t, e = sols[k]
        rng = float(np.linalg.norm(t))
        if t[2] <= 0 or not (g.min_range < rng <= g.max_range):
            return "behind"
        if e > g.max_reprojection_px:
            return "reprojection"
        return r, t, e

    # --- the entry point -------------------------------------------------------------------------------------
    def detect(self, image: NDArray[Any], time: float, attitude: ArrayLike | None = None) -> list[TagFix]:
        """The fixes of one frame (also counted in :attr:`stats`).

        Parameters
        ----------
        image : ndarray, shape (height, width) or (height, width, 3), uint8
            Greyscale or BGR; its size must be the camera's.
        time : float
            s, the frame's capture time (the fixes' stamp).
        attitude : array_like, shape (3, 3), optional
            ``R_cb`` (body → camera) from the IMU, to resolve the planar ambiguity.

        Returns
        -------
        list of TagFix
            Empty when no detection passes the gates.

        Raises
        ------
        ValueError
            ``image`` has the wrong size, type or channels, or ``attitude`` is not a finite 3×3 matrix.
        """
        gray = self.gray(image)
        att = None
        if attitude is not None:
            att = np.asarray(attitude, dtype=float)
            if att.shape != (3, 3) or not np.isfinite(att).all():
                raise ValueError(f"TagDetector.detect: attitude must be a finite 3×3 matrix, got {att.tolist()!r}")
        st = self.stats
        st.frames += 1
        found = self.markers(gray)
        st.detections += len(found)
        wanted = []
        for i, c in found:
            if not self.any_id and i != self.tag.tag_id:
                st.rejected["wrong_id"] += 1
            elif not np.isfinite(c).all():
                st.rejected["not_finite"] += 1
            else:
                wanted.append((i, c))
        ids = Counter(i for i, _ in wanted)
        fixes = []
        for i, c in wanted:
            if ids[i] > 1:
                st.rejected["several"] += 1
                continue
            reason = self._image_gates(gray, c)
            pose = self._pose(c, att) if reason is None else reason
            if isinstance(pose, str):
                st.rejected[pose] += 1
                continue
            r, t, e = pose
            cov = self.covariance_model.covariance(t, r[:, 2], self._f, self.tag.size, self.camera.read_noise)
            if not np.isfinite(cov).all():
                st.rejected["not_finite"] += 1
                continue
            fixes.append(TagFix(float(time), i, t, cov, r, c, e))
        st.fixes += len(fixes)
        st.frames_with_fix += bool(fixes)
        return fixes

    def gray(self, image: NDArray[Any]) -> NDArray[np.uint8]:
        """``image`` as a contiguous uint8 greyscale of the camera's size (BGR and BGRA are converted)."""
        cv2 = opencv()
        a = np.asarray(image)
        if a.dtype != np.uint8:
            raise ValueError(f"TagDetector: image must be uint8, got {a.dtype}")
        if a.ndim == 3 and a.shape[2] in (3, 4):
            a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        elif a.ndim == 3 and a.shape[2] == 1:
            a = a[:, :, 0]
        if a.ndim != 2:
            raise ValueError(f"TagDetector: image must be (h, w) or (h, w, 3), got shape {np.asarray(image).shape}")
        if a.shape != (self.camera.height, self.camera.width):
            raise ValueError(f"TagDetector: image is {a.shape[1]}×{a.shape[0]}, the camera {self.camera.width}×{self.camera.height}")
        return np.ascontiguousarray(a)


def annotate(image: NDArray[Any], fixes: list[TagFix], camera: Camera, tag_size: float) -> NDArray[np.uint8]:
    """A BGR copy of ``image`` with each fix drawn: the detected corners, the pose's axes (x red, y green,
    z blue, half the tag's edge long) and the range."""
    cv2 = opencv()
    a = np.asarray(image)
    out = cv2.cvtColor(a, cv2.COLOR_GRAY2BGR) if a.ndim == 2 else a.copy()
    for f in fixes:
        cv2.aruco.drawDetectedMarkers(out, [f.corners.reshape(1, 4, 2).astype(np.float32)],
                                      np.array([[f.tag_id]], np.int32))
        rvec = cv2.Rodrigues(f.rotation)[0]
        cv2.drawFrameAxes(out, camera.matrix, camera.dist_coeffs, rvec, f.position.reshape(3, 1), 0.5 * tag_size, 2)
        org = (int(f.corners[:, 0].max()) + 6, int(f.corners[:, 1].min()))
        cv2.putText(out, f"{np.linalg.norm(f.position):.2f} m", org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1,
                    cv2.LINE_AA)
    return out
