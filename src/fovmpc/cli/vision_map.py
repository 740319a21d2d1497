"""``fovmpc vision-map CAMERA --tag-size S [--out DIR]``: detection rate and position error over the pyramid's
cross-sections at several heights, from rendered frames (:mod:`fovmpc.vision.map`); writes
``DIR/vision_map.json``, ``DIR/vision_map.png`` and ``DIR/vision_frame.png`` (one frame at the middle height
with its detection drawn)."""

from __future__ import annotations

import argparse
from pathlib import Path
from ..lazy import optional_import
from ..vision import opencv

__all__ = ["add_arguments", "run"]

#: built-in cameras (CAMERA may also be a calibration file)
BUILTIN = ("paper", "lab")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``vision-map`` sub-command's arguments."""
    parser.add_argument("camera", metavar="CAMERA",
                        help=f"calibration file (ROS camera_info or OpenCV YAML), or one of {', '.join(BUILTIN)}")
    parser.add_argument("--tag-size", required=True, type=float, metavar="S", help="black square's edge, m")
    parser.add_argument("--tag-id", type=int, default=0, metavar="K", help="default %(default)s")
    parser.add_argument("--heights", default=None, metavar="Z,Z,…",
                        help="heights in m (default: 9 from 0.2 to 1.2 times the range rule of thumb)")
    parser.add_argument("--grid", type=int, default=5, help="cells per side of a cross-section (default %(default)s)")
    parser.add_argument("--frames", type=int, default=4, help="frames per cell (default %(default)s)")
    parser.add_argument("--read-noise", type=float, default=None, metavar="DN", help="override the camera's read noise")
    parser.add_argument("--frame-height", type=float, default=None, metavar="Z",
                        help="height of the example frame, m (default: the middle height)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="vision-map", metavar="DIR", help="output folder (default %(default)s)")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    """``fovmpc vision-map``; 0."""
    optional_import("cv2", "vision", "fovmpc vision-map")
    cv2 = opencv()
    import dataclasses

    import numpy as np
    from tqdm import tqdm

    from ..io import atomic_write_bytes, atomic_write_json, check_output_dir
    from ..plots import detection_map as plot_map
    from ..vision.camera import Camera, read_camera
    from ..vision.detect import TagDetector, annotate
    from ..vision.map import default_heights, detection_map
    from ..vision.render import Renderer
    from ..vision.tag import TagSpec

    if not (args.tag_size > 0 and np.isfinite(args.tag_size)):
        raise ValueError(f"--tag-size must be a positive number of metres, got {args.tag_size!r}")
    camera = getattr(Camera, args.camera)() if args.camera in BUILTIN else read_camera(args.camera)
    if args.read_noise is not None:
        camera = dataclasses.replace(camera, read_noise=args.read_noise)
    tag = TagSpec(size=args.tag_size, tag_id=args.tag_id)
    if args.heights:
        try:
            heights = np.array([float(h) for h in str(args.heights).split(",") if h.strip()])
        except ValueError:
            raise ValueError(f"--heights must be comma-separated numbers, got {args.heights!r}") from None
    else:
        heights = default_heights(camera, tag)
    if args.grid < 1 or args.frames < 1:
        raise ValueError(f"--grid and --frames must be ≥ 1, got {args.grid} and {args.frames}")
    out = check_output_dir(args.out)
    bar = tqdm(total=heights.size * args.grid * args.grid * args.frames, unit="frame", disable=args.no_progress,
               leave=False)
    m = detection_map(camera, tag, heights, grid=args.grid, frames=args.frames, seed=args.seed, progress=bar.update)
    bar.close()
    data = m.to_dict()
    data["camera"] = camera.to_dict()
    data["tag"] = {"size": tag.size, "id": tag.tag_id, "family": tag.family}
    atomic_write_json(out / "vision_map.json", data)
    name = camera.name or Path(args.camera).stem
    plot_map(data, out / "vision_map.png",
             title=f"{name}: {camera.width}×{camera.height}, f = {camera.fx:g} px, tag {tag.size:g} m")
    # one frame at the middle height, the vehicle off-centre and tilted, with its detection drawn
    z = float(heights[heights.size // 2]) if args.frame_height is None else float(args.frame_height)
    if not (z > 0 and np.isfinite(z)):
        raise ValueError(f"--frame-height must be a positive number of metres, got {args.frame_height!r}")
    renderer = Renderer(camera, tag, seed=args.seed)
    r = cv2.Rodrigues(np.array([0.12, -0.08, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, 0.5]))[0]
    p = np.array([0.5 * m.fov.tan_half_x * z, -0.3 * m.fov.tan_half_y * z, z])
    fr = renderer.render_camera(p, r, np.array([1.0, 0.5, 0.0]))
    fixes = TagDetector(camera, tag).detect(fr.image, 0.0, attitude=r)
    drawn = annotate(fr.image, fixes, camera, tag.size)
    if fr.corners.size:
        # a 4× inset of the vehicle in the top-left corner
        c = fr.corners.mean(axis=0)
        half = int(max(2.2 * fr.side_px, 24))
        x0, y0 = max(int(c[0]) - half, 0), max(int(c[1]) - half, 0)
        crop = drawn[y0:y0 + 2 * half, x0:x0 + 2 * half]
        k = max(1, min(4, (camera.height // 2) // max(crop.shape[0], 1)))
        big = cv2.resize(crop, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST)
        hh, ww = min(big.shape[0], drawn.shape[0]), min(big.shape[1], drawn.shape[1])
        drawn[:hh, :ww] = big[:hh, :ww]
        cv2.rectangle(drawn, (0, 0), (ww - 1, hh - 1), (0, 0, 0), 2)
    ok, png = cv2.imencode(".png", drawn)
    if ok:
        atomic_write_bytes(out / "vision_frame.png", png.tobytes())
    held = f"held up to z_max ≈ {m.z_max:g} m" if m.z_max is not None else "not held at the lowest height"
    rates = ", ".join(f"{h:g} m: {rt:.2f}" for h, rt in zip(m.heights, m.height_rate()))
    print(f"detection rate by height ({rates}); {held} (rate ≥ {m.min_rate}, median error ≤ {100 * m.max_error:g} %)")
    print(f"map: {out / 'vision_map.png'}, {out / 'vision_map.json'}")
    return 0
