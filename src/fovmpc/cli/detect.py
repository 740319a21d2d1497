"""``fovmpc detect SOURCE --camera CAMERA.yaml --tag-size M --out DIR``: fiducial fixes from footage.

SOURCE is a video file (``cv2.VideoCapture``) or a folder of images (sorted by name). Writes
``DIR/detections.csv`` (``frame,t,tag_id,x,y,z,sxx,syy,szz``: one row per fix, the tag centre in the OpenCV
camera frame in m, the variances in m², ``t = frame / fps``) and ``DIR/summary.json`` (``frames``,
``frames_with_detection``, ``ms_per_frame_median`` and the detector's rejection counts).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from ..io import atomic_write_json, atomic_write_text, check_output_dir, mark_incomplete
from ..lazy import optional_import
from ..vision import opencv

__all__ = ["IMAGE_SUFFIXES", "add_arguments", "run"]

#: image files a SOURCE folder may hold (others are ignored)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
CSV_HEADER = "frame,t,tag_id,x,y,z,sxx,syy,szz"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``detect`` sub-command's arguments."""
    from ..vision.tag import FAMILIES

    parser.add_argument("source", metavar="SOURCE", help="video file, or a folder of images (sorted by name)")
    parser.add_argument("--camera", required=True, metavar="CAMERA.yaml",
                        help="calibration: ROS camera_info YAML or OpenCV FileStorage YAML")
    parser.add_argument("--tag-size", required=True, type=float, metavar="M", help="black square's edge, m")
    parser.add_argument("--tag-family", default="tag36h11", choices=sorted(FAMILIES), help="default %(default)s")
    parser.add_argument("--tag-id", type=int, default=None, metavar="K", help="accept only this id (default: any)")
    parser.add_argument("--fps", type=float, default=None, metavar="F",
                        help="frame rate for t (default: the video's, or 30 for images)")
    parser.add_argument("--refine", default="edges", choices=["edges", "apriltag", "subpix", "contour", "none"],
                        help="corner refinement (default %(default)s)")
    parser.add_argument("--backend", default="opencv", choices=["opencv", "pupil"], help="default %(default)s")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _frames(source: Path, fps: float | None) -> tuple[Any, int | None, float]:
    """(iterator of images, frame count or None, fps)."""
    cv2 = opencv()

    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise ValueError(f"SOURCE: no images ({', '.join(IMAGE_SUFFIXES)}) in {str(source)!r}")

        def images() -> Any:
            cv2 = opencv()
            for p in files:
                img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise ValueError(f"SOURCE: cannot read the image {str(p)!r}")
                if img.dtype != "uint8":
                    raise ValueError(f"SOURCE: {str(p)!r} is {img.dtype}, 8-bit images expected")
                yield img

        return images(), len(files), 30.0 if fps is None else fps
    if not source.exists():
        raise ValueError(f"SOURCE: no such file or folder {str(source)!r}")
    if not source.is_file():
        raise ValueError(f"SOURCE: {str(source)!r} is not a regular file or a folder")
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise ValueError(f"SOURCE: cannot open {str(source)!r} as a video")
    ok, first = cap.read()
    if not ok or first is None:
        cap.release()
        raise ValueError(f"SOURCE: {str(source)!r} has no readable frame")
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None
    vfps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    rate = fps if fps is not None else (vfps if vfps > 0 else 30.0)

    def video() -> Any:
        try:
            yield first
            while True:
                ok, img = cap.read()
                if not ok or img is None:
                    return
                yield img
        finally:
            cap.release()

    return video(), count, rate


def run(args: argparse.Namespace) -> int:
    """``fovmpc detect``: write detections.csv and summary.json; 0."""
    optional_import("cv2", "vision", "fovmpc detect")
    import numpy as np
    from tqdm import tqdm

    from ..vision.camera import read_camera
    from ..vision.detect import TagDetector
    from ..vision.tag import TagSpec

    if not (args.tag_size > 0 and np.isfinite(args.tag_size)):
        raise ValueError(f"--tag-size must be a positive number of metres, got {args.tag_size!r}")
    if args.fps is not None and not (args.fps > 0 and np.isfinite(args.fps)):
        raise ValueError(f"--fps must be positive, got {args.fps!r}")
    if args.tag_id is not None and args.tag_id < 0:
        raise ValueError(f"--tag-id must be ≥ 0, got {args.tag_id!r}")
    camera = read_camera(args.camera)
    tag = TagSpec(size=args.tag_size, tag_id=args.tag_id or 0, family=args.tag_family)
    det = TagDetector(camera, tag, any_id=args.tag_id is None, refine=args.refine, backend=args.backend)
    images, count, fps = _frames(Path(args.source), args.fps)
    out = check_output_dir(args.out)
    mark_incomplete(out / "summary.json")
    rows = [CSV_HEADER]
    ms: list[float] = []
    n = 0
    bar = tqdm(images, total=count, unit="frame", disable=args.no_progress, leave=False)
    for k, img in enumerate(bar):
        t = k / fps
        t0 = time.perf_counter()
        try:
            fixes = det.detect(img, t)
        except ValueError as exc:
            raise ValueError(f"SOURCE frame {k}: {exc}") from None
        ms.append(1e3 * (time.perf_counter() - t0))
        n += 1
        for f in fixes:
            x, y, z = (float(v) for v in f.position)
            sxx, syy, szz = (float(f.covariance[i, i]) for i in range(3))
            rows.append(f"{k},{t:.6f},{f.tag_id},{x:.6f},{y:.6f},{z:.6f},{sxx:.6e},{syy:.6e},{szz:.6e}")
    bar.close()
    atomic_write_text(out / "detections.csv", "\n".join(rows) + "\n")
    summary = {
        "frames": n,
        "frames_with_detection": det.stats.frames_with_fix,
        "ms_per_frame_median": float(np.median(ms)) if ms else 0.0,
        "fixes": det.stats.fixes,
        "rejected": det.stats.to_dict()["rejected"],
        "fps": fps,
        "camera": camera.to_dict(),
        "tag": {"size": tag.size, "family": tag.family, "id": args.tag_id},
        "refine": args.refine,
        "backend": args.backend,
    }
    atomic_write_json(out / "summary.json", summary)
    print(f"{n} frames, {det.stats.frames_with_fix} with a detection, {det.stats.fixes} fixes, "
          f"{summary['ms_per_frame_median']:.1f} ms/frame median: {out / 'detections.csv'}")
    return 0
