"""The camera in the reproduction (issue 26; docs/vision.md): the detection map (Fig. 8) and Fig. 5 flown twice,
with the paper's emulated noise and with the robot's camera in the loop, side by side in ``summary.json`` and
``report.md``.

* Fig. 8: :func:`fovmpc.vision.map.detection_map` of the paper-scale camera and 0.4 m tag over the pyramid's
  cross-sections at :data:`MAP_HEIGHTS` (:data:`MAP_GRID` × :data:`MAP_GRID` cells, :data:`MAP_FRAMES` frames a
  cell: a reduced version of ``fovmpc vision-map paper --tag-size 0.4``'s 5 × 5 × 4), in this process.
* Fig. 5 with the camera: ``fig5_vision.toml`` (``fig5_noisy.toml`` with a ``[camera]`` table) flown on the
  engine beside the other single runs; the emulated run is the reproduction's own ``noisy``.

What the camera costs is reported as CPU seconds: the camera run's against the emulated run's, and the map's.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from ..runs.log import RunLog
from ..runs.scenario import Scenario, load_scenario

__all__ = ["MAP_FRAMES", "MAP_GRID", "MAP_HEIGHTS", "VISION_SCENARIO", "claim_rows", "report_lines",
           "vision_job", "vision_section"]

#: The Fig. 5 run with the camera in the loop (packaged scenario file).
VISION_SCENARIO = "fig5_vision.toml"
#: m, the detection map's heights (the paper's band 16–19 m, and beyond it to where detection gives out).
MAP_HEIGHTS = (12.0, 16.0, 19.0, 24.0, 32.0, 40.0, 48.0)
#: Cells per side of each cross-section, and frames per cell.
MAP_GRID = 4
MAP_FRAMES = 3
#: The paper's z_max, m (the band docs/design.md §1 reads from the text).
PAPER_Z_MAX = 19.0
_KEYS = ("steps", "violation_steps", "min_margin_m", "position_rms_error_m", "failed_solves", "safe_mode_steps")
_VISION_KEYS = ("vision_frames", "detection_rate", "vision_latency_s", "fix_error_median_m", "fix_error_p95_m")


def vision_job(folder: Path, seed: int | None) -> tuple[str, Scenario]:
    """The engine job of the camera run: ``("vision:fig5", scenario)``."""
    over = {"seed": seed} if seed is not None else None
    return "vision:fig5", load_scenario(folder / VISION_SCENARIO, over)


def vision_section(out: Path, plots: Any, emulated: tuple[RunLog, float], camera: tuple[RunLog, float],
                   camera_scenario: Scenario, seed: int = 0) -> dict[str, Any]:
    """Fig. 8 and the Fig. 5 camera figure into ``out``; the ``vision`` block of ``summary.json``.

    Parameters
    ----------
    out : Path
    plots : module
        :mod:`fovmpc.plots`.
    emulated, camera : (RunLog, float)
        The Fig. 5 runs with emulated noise and with the camera, and the CPU seconds each took.
    camera_scenario : Scenario
        The camera run's scenario (its camera and tag draw the map).
    seed : int
        The map's seed.
    """
    from ..vision.map import detection_map

    spec = camera_scenario.world.camera
    if spec is None:
        raise ValueError(f"{camera_scenario.name}: the camera run needs a [camera] table")
    cam, tag = spec.camera(), spec.tag
    c0 = time.process_time()
    m = detection_map(cam, tag, MAP_HEIGHTS, grid=MAP_GRID, frames=MAP_FRAMES, seed=seed)
    map_cpu = time.process_time() - c0
    data = m.to_dict()
    plots.detection_map(data, out / "fig8_detection_map.png",
                        f"Fig. 8: detection map, {cam.width}×{cam.height} f = {cam.fx:g} px, {tag.size:g} m tag")
    log, cpu = camera
    plots.position_history(log.time, log.true_position, camera_scenario.mpc.fov, log.barrier,
                           out / "fig5_vision.png",
                           "Fig. 5 with the camera in the loop: rendered frames, AprilTag fixes, 30 ms latency",
                           estimates=log.estimate_position, events=log.events)
    e_log, e_cpu = emulated
    e_row, c_row = e_log.summary(), log.summary()
    return {
        "map": {
            "camera": cam.name or "calibration", "width": cam.width, "height": cam.height, "f_px": cam.fx,
            "tag_size_m": tag.size, "grid": MAP_GRID, "frames_per_cell": MAP_FRAMES,
            "heights_m": [float(h) for h in m.heights], "rate": [float(r) for r in m.height_rate()],
            "error_over_range": [None if v != v else float(v) for v in m.height_error()],
            "side_px": [float(s) for s in m.side_px], "z_max_m": m.z_max,
        },
        "fig5": {
            "emulated": {k: e_row.get(k) for k in _KEYS},
            "camera": {**{k: c_row.get(k) for k in _KEYS}, **{k: c_row.get(k) for k in _VISION_KEYS},
                       "frame_ms_median": c_row.get("vision", {}).get("frame_ms_median"),
                       "latency_s": cam.latency, "fps": cam.fps},
        },
        "cpu_s": {"emulated_run": round(e_cpu, 2), "camera_run": round(cpu, 2), "map": round(map_cpu, 2),
                  "map_frames": int(m.heights.size * MAP_GRID * MAP_GRID * MAP_FRAMES)},
    }


def claim_rows(v: dict[str, Any], first: int, verdict: Any) -> list[str]:
    """The claims table's rows of the camera, numbered from ``first`` (``verdict``: report's formatter)."""
    f5 = v["fig5"]["camera"]
    mp = v["map"]
    rate = f5.get("detection_rate")
    ok1 = f5["violation_steps"] == 0
    z = mp.get("z_max_m")
    rows = [
        f"| {first} | (beyond the paper, its future work) with the ground robot's camera in the loop — rendered "
        f"{mp['width']}×{mp['height']} frames, AprilTag detection, {f5['latency_s'] * 1e3:.0f} ms latency fused at the "
        f"capture time — Fig. 5's run stays within the bounds despite the pushes | {f5['violation_steps']} steps "
        f"outside of {f5['steps']}; smallest margin {f5['min_margin_m']:.3f} m; detection rate "
        f"{'n/a' if rate is None else f'{rate:.3f}'}; fix error median {_num(f5.get('fix_error_median_m'), 4)} m; "
        f"estimate RMS {_num(f5.get('position_rms_error_m'))} m | {verdict(ok1)} |",
        f"| {first + 1} | (beyond the paper) the paper's height band is within what the camera sees: the "
        f"detection map holds ≥ {99:.0f} % detections and ≤ 1 % range error up to z_max = {PAPER_Z_MAX:g} m or "
        f"higher | held up to {_num(z, 0)} m ({mp['tag_size_m']:g} m tag, f = {mp['f_px']:g} px; "
        f"`fig8_detection_map.png`) | {verdict(z is not None and z >= PAPER_Z_MAX)} |",
    ]
    return rows


def report_lines(v: dict[str, Any]) -> list[str]:
    """The "camera in the loop" section of ``report.md``."""
    e, c = v["fig5"]["emulated"], v["fig5"]["camera"]
    cpu = v["cpu_s"]
    mp = v["map"]
    L = [
        "## The camera in the loop (Fig. 5 and Fig. 8)\n",
        "Fig. 5's run twice on the same seed: with the paper's emulation (σ = 0.25 m Gaussian noise on every "
        "100 Hz fix) and with the robot's camera (`fig5_vision.toml`: every 30 Hz frame rendered from the truth, "
        "the tag detected by OpenCV, the fix and its covariance delivered 30 ms later and fused at its capture "
        "time). Figures: `fig5_noisy.png`, `fig5_vision.png`, `fig8_detection_map.png`.\n",
        "| fixes | steps outside | smallest margin (m) | estimate RMS (m) | detection rate | fix error median / p95 (m) | CPU (s) |",
        "|---|---|---|---|---|---|---|",
        f"| emulated, σ = 0.25 m, 100 Hz | {e['violation_steps']} | {_num(e['min_margin_m'])} | "
        f"{_num(e.get('position_rms_error_m'))} | — | — | {cpu['emulated_run']:.1f} |",
        f"| camera, {c['fps']:g} Hz, {c['latency_s'] * 1e3:.0f} ms | {c['violation_steps']} | {_num(c['min_margin_m'])} | "
        f"{_num(c.get('position_rms_error_m'))} | {_num(c.get('detection_rate'))} | "
        f"{_num(c.get('fix_error_median_m'), 4)} / {_num(c.get('fix_error_p95_m'), 4)} | {cpu['camera_run']:.1f} |",
        "",
        f"What the camera costs: {cpu['camera_run']:.1f} CPU s for the camera run against {cpu['emulated_run']:.1f} "
        f"for the emulated one ({c.get('vision_frames')} frames, median {_num(c.get('frame_ms_median'), 2)} ms a "
        f"frame to render and detect); the detection map took {cpu['map']:.1f} CPU s for {cpu['map_frames']} frames.\n",
        "| z (m) | " + " | ".join(f"{h:g}" for h in mp["heights_m"]) + " |",
        "|---|" + "---|" * len(mp["heights_m"]),
        "| tag across (px) | " + " | ".join(f"{s:.0f}" for s in mp["side_px"]) + " |",
        "| detection rate | " + " | ".join(f"{r:.2f}" for r in mp["rate"]) + " |",
        "| median error (% of range) | " + " | ".join(_num(None if x is None else 100 * x) for x in mp["error_over_range"]) + " |",
        "",
    ]
    return L


def _num(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"
