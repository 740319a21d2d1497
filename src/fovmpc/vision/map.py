"""The detection map: where in the pyramid a camera and tag actually give fixes.

For each height, the pyramid's cross-section (:meth:`fovmpc.config.FieldOfView.from_camera` with the
vehicle's radius, so the whole vehicle is in the image) is cut into ``grid × grid`` cells; each cell gets
``frames`` rendered frames with the vehicle at a random point of the cell, a random yaw and a random tilt, and
the detector (with the true attitude) is run on them. A height counts as *held* when the detection rate is at
least ``min_rate`` and the median position error at most ``max_error`` of the range over the whole
cross-section; ``z_max`` is the highest held height below the first height that is not held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import positive, positive_int
from ..config import FieldOfView
from .camera import Camera
from .detect import TagDetector
from .render import Renderer, RenderOptions
from .tag import TagSpec
from . import opencv

__all__ = ["DetectionMap", "default_heights", "detection_map"]

F = NDArray[np.float64]


def default_heights(camera: Camera, tag: TagSpec, n: int = 9) -> F:
    """m, ``n`` heights from 0.2 to 1.2 times the rule-of-thumb range ``f·s / (2.5 px · cells)``
    (each cell of the tag 2.5 px across)."""
    z_rule = math.sqrt(camera.fx * camera.fy) * tag.size / (2.5 * tag.cells)
    return np.round(z_rule * np.linspace(0.2, 1.2, positive_int("n", n)), 2)


@dataclass(frozen=True, eq=False)
class DetectionMap:
    """The map's numbers (see the module docstring).

    Attributes
    ----------
    heights : ndarray, shape (h,)
        m.
    rate : ndarray, shape (h, grid, grid)
        Detection rate per cell (rows: y from −y_max to y_max; columns: x).
    error : ndarray, shape (h, grid, grid)
        Median ``|fix − truth| / range`` per cell (NaN where nothing was detected).
    side_px : ndarray, shape (h,)
        px, the tag's median projected edge at each height.
    fov : FieldOfView
        The pyramid the cross-sections were taken of.
    z_max : float or None
        m, the highest held height (None: not even the lowest one is held).
    """

    heights: F
    rate: F
    error: F
    side_px: F
    fov: FieldOfView
    z_max: float | None
    min_rate: float
    max_error: float
    frames_per_cell: int

    def height_rate(self) -> F:
        """Detection rate over each cross-section (h,)."""
        return self.rate.mean(axis=(1, 2))

    def height_error(self) -> F:
        """Median relative error over each cross-section (h,), NaN if nothing was detected."""
        with np.errstate(all="ignore"):
            return np.array([np.nanmedian(e) if np.isfinite(e).any() else np.nan for e in self.error])

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (NaN as null)."""
        def clean(a: F) -> Any:
            return [clean(x) for x in a] if np.ndim(a) else (None if not np.isfinite(a) else float(a))

        return {
            "heights_m": clean(self.heights), "rate": clean(self.rate), "error_over_range": clean(self.error),
            "height_rate": clean(self.height_rate()), "height_error_over_range": clean(self.height_error()),
            "side_px": clean(self.side_px),
            "fov": {"tan_half_x": self.fov.tan_half_x, "tan_half_y": self.fov.tan_half_y},
            "z_max_m": self.z_max, "min_rate": self.min_rate, "max_error": self.max_error,
            "frames_per_cell": self.frames_per_cell,
        }


def detection_map(camera: Camera, tag: TagSpec, heights: Any = None, *, grid: int = 5, frames: int = 4,
                  tilt_std: float = 0.1, margin_px: float = 10.0, min_rate: float = 0.99, max_error: float = 0.01,
                  options: RenderOptions | None = None, seed: int = 0, progress: Any = None) -> DetectionMap:
    """Render and detect over the pyramid's cross-sections (see the module docstring).

    Parameters
    ----------
    camera : Camera
    tag : TagSpec
    heights : array_like, shape (h,), optional
        m, increasing (default :func:`default_heights`).
    grid : int
        Cells per side of each cross-section.
    frames : int
        Frames per cell.
    tilt_std : float
        rad, std of roll and pitch.
    margin_px : float
        px, image margin of :meth:`FieldOfView.from_camera`.
    min_rate, max_error : float
        What a held height needs.
    options : RenderOptions, optional
    seed : int
    progress : callable, optional
        Called with the number of frames done after each height.
    """
    cv2 = opencv()
    hs = default_heights(camera, tag) if heights is None else np.asarray(heights, dtype=float).ravel()
    if hs.size == 0 or not np.isfinite(hs).all() or hs.min() <= 0 or np.any(np.diff(hs) <= 0):
        raise ValueError(f"detection_map: heights must be positive and increasing, got {hs.tolist()!r}")
    grid = positive_int("detection_map: grid", grid)
    frames = positive_int("detection_map: frames", frames)
    positive("detection_map: min_rate", min_rate)
    positive("detection_map: max_error", max_error)

    renderer = Renderer(camera, tag, options=options, seed=seed)
    fov = FieldOfView.from_camera(camera, renderer.vehicle.radius, margin_px, float(hs[0]), float(hs[-1]) + 1.0)
    det = TagDetector(camera, tag)
    rng = np.random.default_rng(seed)
    rate = np.zeros((hs.size, grid, grid))
    err = np.full((hs.size, grid, grid), np.nan)
    side = np.zeros(hs.size)
    edges = np.linspace(-1.0, 1.0, grid + 1)
    for k, z in enumerate(hs):
        sides = []
        for iy in range(grid):
            for ix in range(grid):
                hits, errs = 0, []
                for _ in range(frames):
                    fx_ = rng.uniform(edges[ix], edges[ix + 1])
                    fy_ = rng.uniform(edges[iy], edges[iy + 1])
                    p = np.array([fx_ * fov.tan_half_x * z, fy_ * fov.tan_half_y * z, z])
                    tilt = np.array([rng.normal(0, tilt_std), rng.normal(0, tilt_std), 0.0])
                    r = cv2.Rodrigues(tilt)[0] @ cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))[0]
                    fr = renderer.render_camera(p, r, rng=rng)
                    sides.append(fr.side_px)
                    fixes = det.detect(fr.image, 0.0, attitude=r)
                    if fixes:
                        hits += 1
                        errs.append(float(np.linalg.norm(fixes[0].position - fr.position) / np.linalg.norm(fr.position)))
                rate[k, iy, ix] = hits / frames
                if errs:
                    err[k, iy, ix] = float(np.median(errs))
        side[k] = float(np.median(sides))
        if progress is not None:
            progress(grid * grid * frames)
    m = DetectionMap(hs, rate, err, side, fov, None, float(min_rate), float(max_error), frames)
    held = (m.height_rate() >= min_rate) & (np.nan_to_num(m.height_error(), nan=np.inf) <= max_error)
    z_max = None
    for k in range(hs.size):
        if not held[k]:
            break
        z_max = float(hs[k])
    return DetectionMap(hs, rate, err, side, fov, z_max, float(min_rate), float(max_error), frames)
