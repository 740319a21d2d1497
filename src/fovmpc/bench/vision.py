"""The vision pipeline's measurements: render and detect time per frame, and the covariance model's fit.

Run as a module (not part of ``fovmpc bench``'s solver sections)::

    python -m fovmpc.bench.vision timing [--frames 200] [--out DIR]
    python -m fovmpc.bench.vision calibrate [--frames 400] [--seed 0]

``timing`` renders frames of the paper camera (1280×960) with the quadrotor at random poses in its pyramid and
reports the median render and detect time apart (one thread for OpenCV). ``calibrate`` renders frames of the
paper and lab cameras over a range of heights, tilts and read noise, detects them, and fits the constants of
:class:`fovmpc.vision.detect.CovarianceModel` by maximum likelihood (the numbers in docs/vision.md come from
it), then checks the NEES of the fitted model on frames of another seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import FieldOfView
from ..io import atomic_write_json, check_output_dir
from ..vision.camera import Camera
from ..vision.detect import CovarianceModel, TagDetector
from ..vision.render import Renderer, RenderOptions
from ..vision.tag import TagSpec
from ..vision import opencv

__all__ = ["CalibrationSet", "collect", "fit_covariance", "nees", "random_pose", "timing"]

F = NDArray[np.float64]


def random_pose(rng: np.random.Generator, fov: FieldOfView, z: tuple[float, float], tilt_std: float) -> tuple[F, F]:
    """A centre of mass uniform in the pyramid between heights ``z`` and an attitude (yaw uniform, roll and
    pitch normal with ``tilt_std`` rad): ``(position (3,) m, R_cb (3, 3))`` in the camera frame."""
    cv2 = opencv()

    zz = rng.uniform(*z)
    p = np.array([rng.uniform(-1, 1) * fov.tan_half_x * zz, rng.uniform(-1, 1) * fov.tan_half_y * zz, zz])
    tilt = np.array([rng.normal(0, tilt_std), rng.normal(0, tilt_std), 0.0])
    yaw = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
    return p, cv2.Rodrigues(tilt)[0] @ cv2.Rodrigues(yaw)[0]


@dataclasses.dataclass
class CalibrationSet:
    """Detection errors with what the covariance model sees.

    Attributes
    ----------
    error : ndarray, shape (n, 3)
        m, fix − truth (tag centre, camera frame).
    position : ndarray, shape (n, 3)
        m, the fix.
    normal : ndarray, shape (n, 3)
        The fix's tag normal (third column of ``R_ct``).
    f_px, tag_size, read_noise : ndarray, shape (n,)
    frames : int
        Frames rendered (with the tag in the image).
    """

    error: F
    position: F
    normal: F
    f_px: F
    tag_size: F
    read_noise: F
    frames: int

    @classmethod
    def concat(cls, sets: Sequence[CalibrationSet]) -> CalibrationSet:
        """One set of several."""
        return cls(*(np.concatenate([getattr(s, k) for s in sets]) for k in
                     ("error", "position", "normal", "f_px", "tag_size", "read_noise")),
                   frames=sum(s.frames for s in sets))


def collect(camera: Camera, tag: TagSpec, frames: int, z: tuple[float, float], seed: int,
            tilt_std: float = 0.15, options: RenderOptions | None = None) -> CalibrationSet:
    """Render ``frames`` frames with the vehicle in the pyramid (:meth:`FieldOfView.from_camera`) between
    heights ``z`` m, detect them (with the true attitude), and keep each fix's error."""
    renderer = Renderer(camera, tag, options=options, seed=seed)
    fov = FieldOfView.from_camera(camera, renderer.vehicle.radius, 10.0, z[0], z[1] + 1e-9)
    det = TagDetector(camera, tag)
    rng = np.random.default_rng(seed)
    rows: list[tuple[F, F, F]] = []
    for _ in range(frames):
        p, r = random_pose(rng, fov, z, tilt_std)
        fr = renderer.render_camera(p, r, np.zeros(3), rng=rng)
        for fx in det.detect(fr.image, 0.0, attitude=r):
            rows.append((fx.position - fr.position, fx.position, fx.rotation[:, 2]))
    n = len(rows)
    arr = (np.array([x[k] for x in rows]).reshape(n, 3) for k in range(3))
    e, pos, nrm = arr
    return CalibrationSet(e, pos, nrm, np.full(n, math.sqrt(camera.fx * camera.fy)), np.full(n, tag.size),
                          np.full(n, camera.read_noise), frames)


def _sigmas(model: CovarianceModel, s: CalibrationSet) -> tuple[F, F]:
    out = np.array([model.sigmas(float(np.linalg.norm(p)), math.acos(min(abs(float(nv @ p)) / np.linalg.norm(p), 1.0)),
                                 f, t, n) for p, nv, f, t, n in zip(s.position, s.normal, s.f_px, s.tag_size, s.read_noise)])
    return out[:, 0], out[:, 1]


def _split(s: CalibrationSet) -> tuple[F, F]:
    los = s.position / np.linalg.norm(s.position, axis=1, keepdims=True)
    par = np.sum(s.error * los, axis=1)
    perp2 = np.sum(s.error * s.error, axis=1) - par * par
    return par, np.maximum(perp2, 0.0)


def fit_covariance(s: CalibrationSet) -> CovarianceModel:
    """Maximum-likelihood constants of :class:`CovarianceModel` (Gaussian errors along and across the line of
    sight) on ``s``."""
    from scipy.optimize import minimize

    par, perp2 = _split(s)
    r = np.linalg.norm(s.position, axis=1)
    cos_a = np.minimum(np.abs(np.sum(s.normal * s.position, axis=1)) / r, 1.0)
    sin2 = 1.0 - cos_a * cos_a
    g_perp = r / s.f_px
    g_par = r * r / (s.f_px * s.tag_size)
    n = s.read_noise

    small = 30.0 * r / (s.f_px * s.tag_size)

    def nll(x: F) -> float:
        a_p, b_p, g_p, c_p, a_l, b_l, g_l, c_l = np.exp(x)
        sp = g_perp * np.sqrt(a_p * a_p + (b_p * n) ** 2 + (g_p * small) ** 2) * np.sqrt(1.0 + c_p * sin2)
        sl = g_par * np.sqrt(a_l * a_l + (b_l * n) ** 2 + (g_l * small) ** 2) * np.sqrt(1.0 + c_l * sin2)
        return float(np.sum(0.5 * par * par / (sl * sl) + np.log(sl) + 0.5 * perp2 / (sp * sp) + 2.0 * np.log(sp)))

    x0 = np.log([0.05, 0.01, 0.01, 0.5, 0.05, 0.01, 0.05, 1.0])
    res = minimize(nll, x0, method="Nelder-Mead", options={"maxiter": 20000, "maxfev": 20000, "xatol": 1e-7,
                                                           "fatol": 1e-9})
    res = minimize(nll, res.x, method="Nelder-Mead", options={"maxiter": 20000, "maxfev": 20000, "xatol": 1e-8,
                                                              "fatol": 1e-10})  # a restart: Nelder-Mead stalls
    a_p, b_p, g_p, c_p, a_l, b_l, g_l, c_l = (float(v) for v in np.exp(res.x))
    return CovarianceModel(a_perp=a_p, b_perp=b_p, g_perp=g_p, c_perp=c_p, a_par=a_l, b_par=b_l, g_par=g_l,
                           c_par=c_l)


def nees(model: CovarianceModel, s: CalibrationSet) -> F:
    """Per-fix NEES ``eᵀ P⁻¹ e`` (n,) under ``model``."""
    par, perp2 = _split(s)
    sp, sl = _sigmas(model, s)
    return (par * par / (sl * sl) + perp2 / (sp * sp)) / model.scale


def _calibration_sets(frames: int, seed: int) -> list[CalibrationSet]:
    sets = []
    k = 0
    for cam, tag, zr in ((Camera.paper(), TagSpec(0.4), (12.0, 30.0)), (Camera.lab(), TagSpec(0.15), (1.5, 4.5))):
        for noise in (0.5, 2.0, 5.0):
            c = dataclasses.replace(cam, read_noise=noise)
            sets.append(collect(c, tag, frames, zr, seed * 100 + k))
            k += 1
    return sets


def timing(frames: int = 200, seed: int = 0) -> dict[str, Any]:
    """Median render and detect milliseconds per 1280×960 frame of the paper camera (OpenCV on one thread)."""
    cv2 = opencv()

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        cam, tag = Camera.paper(), TagSpec(0.4)
        renderer = Renderer(cam, tag, seed=seed)
        det = TagDetector(cam, tag)
        fov = FieldOfView.from_camera(cam, renderer.vehicle.radius, 10.0, 16.0, 19.0)
        rng = np.random.default_rng(seed)
        tr, td = [], []
        for _ in range(frames):
            p, r = random_pose(rng, fov, (16.0, 19.0), 0.1)
            v = rng.normal(0.0, 1.0, 3)
            t0 = time.perf_counter()
            fr = renderer.render_camera(p, r, v, rng=rng)
            t1 = time.perf_counter()
            det.detect(fr.image, 0.0, attitude=r)
            t2 = time.perf_counter()
            tr.append(t1 - t0)
            td.append(t2 - t1)
    finally:
        cv2.setNumThreads(threads)
    import os

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "frames": frames, "width": cam.width, "height": cam.height,
        "render_ms_median": 1e3 * float(np.median(tr)), "detect_ms_median": 1e3 * float(np.median(td)),
        "total_ms_median": 1e3 * float(np.median(np.add(tr, td))),
        "render_ms_p90": 1e3 * float(np.percentile(tr, 90)), "detect_ms_p90": 1e3 * float(np.percentile(td, 90)),
        "detection_rate": det.stats.frames_with_fix / max(det.stats.frames, 1),
        "load_average": list(load), "opencv": cv2.__version__,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m fovmpc.bench.vision {timing,calibrate}``."""
    ap = argparse.ArgumentParser(prog="python -m fovmpc.bench.vision", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    t = sub.add_parser("timing")
    t.add_argument("--frames", type=int, default=200)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default=None, metavar="DIR")
    c = sub.add_parser("calibrate")
    c.add_argument("--frames", type=int, default=150, help="frames per camera and noise level")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--out", default=None, metavar="DIR")
    args = ap.parse_args(argv)
    if args.what == "timing":
        res = timing(args.frames, args.seed)
    else:
        train = CalibrationSet.concat(_calibration_sets(args.frames, args.seed))
        model = fit_covariance(train)
        test = CalibrationSet.concat(_calibration_sets(max(args.frames // 2, 10), args.seed + 1))
        q = nees(model, test)
        from scipy.stats import chi2

        n = len(q)
        rel = np.linalg.norm(test.error, axis=1) / np.linalg.norm(test.position, axis=1)
        res = {"model": dataclasses.asdict(model), "train_fixes": len(train.error), "train_frames": train.frames,
               "test_fixes": n, "test_frames": test.frames, "test_nees_mean": float(q.mean()),
               "nees_band_95": [float(chi2.ppf(0.025, 3 * n) / n), float(chi2.ppf(0.975, 3 * n) / n)],
               "test_fraction_nees_below_chi2_3_95": float(np.mean(q < chi2.ppf(0.95, 3))),
               "test_error_over_range_median": float(np.median(rel))}
    print(json.dumps(res, indent=2))
    if args.out:
        out = check_output_dir(args.out)
        atomic_write_json(Path(out) / f"vision_{args.what}.json", res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
