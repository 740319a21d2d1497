"""Animate a run: the field-of-view pyramid, the quadrotor (true and estimated, with a trail), the robot and its
path in 3-D, and beside them the margin and the barrier value over time with a cursor.

Frame ``i`` shows the run at ``t_i = start + i · speed / fps`` (s since the run's first sample): the last
sample with ``time ≤ t_i`` (:meth:`~fovmpc.viz.view.RunView.index_at`). A window of ``D`` s of run time
gives ``round(D · fps / speed)`` frames, so real time (``speed = 1``) at 10 fps is ``10 · D`` frames.

Marks, on the margin and barrier plots: pushes (green vertical lines), dropouts (no position fix; grey band
along the bottom), fallback steps (the restart mechanism's input; red band) and safe-mode steps (orange band).
The 3-D view shows the frustum ``z_min ≤ z ≤ z_max`` and the pyramid's edges below it down to the floor of the
box; the robot (the camera, at ``z = 0`` in the camera frame) is drawn on that floor, with its path, and so is
the quadrotor's shadow. A robot that moves or turns (a view with camera pose arrays) moves and turns the
pyramid frame by frame.

A team (``others``: the other vehicles' views of a team run, docs/teams.md) adds every other vehicle's marker,
trail and shadow in its own colour; the margin and barrier plots stay the first vehicle's.

GIF is written with matplotlib's animation module through Pillow (frames reduced to one shared 256-colour
palette as they are grabbed, so that a long run fits in memory); MP4 through ffmpeg when it is on ``PATH``.
"""

from __future__ import annotations

import math
import shutil
import time as _time
from dataclasses import dataclass
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import finite_scalar, nonneg, positive
from .view import RunView, pyramid_edges

__all__ = ["AnimationConfig", "Animator", "RenderResult", "render", "frame_count"]

F = NDArray[np.float64]

FORMATS = (".gif", ".mp4")

_C_TRUE = "#1f77b4"
_C_EST = "#ff7f0e"
_C_ROBOT = "#333333"
_C_PYR = "#7f7f7f"
_C_PUSH = "#2ca02c"
_C_FALLBACK = "#d62728"
_C_SAFE = "#ff7f0e"
_C_DROPOUT = "#9e9e9e"
_C_OTHERS = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")  # a team's other vehicles


@dataclass(frozen=True)
class AnimationConfig:
    """How a run is animated.

    Parameters
    ----------
    fps : float
        Frames per second of the animation.
    speed : float
        Run seconds per animation second (1: real time).
    start : float
        s of run time (since the first sample) where the animation starts.
    end : float or None
        s of run time where it ends (exclusive); ``None``: the end of the run.
    trail_s : float
        s of run time of the quadrotor's trail (0: none).
    width_in, height_in : float
        Figure size in inches.
    dpi : float
        Pixels per inch (the frame is ``width_in · dpi`` × ``height_in · dpi`` pixels).
    """

    fps: float = 10.0
    speed: float = 1.0
    start: float = 0.0
    end: float | None = None
    trail_s: float = 2.0
    width_in: float = 8.0
    height_in: float = 4.2
    dpi: float = 90.0

    def __post_init__(self) -> None:
        for name in ("fps", "speed", "width_in", "height_in", "dpi"):
            object.__setattr__(self, name, positive(f"AnimationConfig.{name}", getattr(self, name)))
        start = nonneg("AnimationConfig.start", self.start, "s")
        object.__setattr__(self, "start", start)
        if self.end is not None:
            end = finite_scalar("AnimationConfig.end", self.end)
            if end <= start:
                raise ValueError(f"AnimationConfig.end must be after start = {start} s, got {self.end!r}")
            object.__setattr__(self, "end", end)
        object.__setattr__(self, "trail_s", nonneg("AnimationConfig.trail_s", self.trail_s, "s"))


def _window(view: RunView, cfg: AnimationConfig) -> tuple[float, float]:
    end = view.duration if cfg.end is None else min(cfg.end, view.duration)
    if cfg.start >= end:
        raise ValueError(f"AnimationConfig.start = {cfg.start} s is not before the end of the run ({end:g} s)")
    return cfg.start, end


def frame_count(view: RunView, cfg: AnimationConfig) -> int:
    """Frames of the animation of ``view``: ``round((end − start) · fps / speed)``, at least 1."""
    start, end = _window(view, cfg)
    return max(1, int(round((end - start) * cfg.fps / cfg.speed)))


def _spans(mask: NDArray[np.bool_], t: F, dt: float) -> list[tuple[float, float]]:
    """``(start, width)`` in s of each run of true values of ``mask`` (each sample lasts ``dt``)."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    on, off = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(float(t[a]), float(t[b - 1] - t[a] + dt)) for a, b in zip(on, off)]


class Animator:
    """The figure of one run and its per-frame update.

    Parameters
    ----------
    view : RunView
    cfg : AnimationConfig
    others : sequence of RunView
        The other vehicles of a team run (their markers, trails and shadows; same time base).

    Attributes
    ----------
    fig : matplotlib.figure.Figure
    ax3d : mpl_toolkits.mplot3d.Axes3D
        The 3-D view.
    vehicle, estimate, robot : mpl_toolkits.mplot3d.art3d.Line3D
        Markers of the true position, the estimated position (empty when there is none) and the robot.
    frames : int
        Number of frames (:func:`frame_count`).
    z_floor : float
        m, world height of the floor of the 3-D box, where the robot, its path and the quadrotor's shadow are
        drawn (the drawn pyramid starts there, below the lowest camera pose).
    """

    def __init__(self, view: RunView, cfg: AnimationConfig | None = None, others: Sequence[RunView] = ()) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        self.view = view
        self.cfg = cfg if cfg is not None else AnimationConfig()
        self._start, self._end = _window(view, self.cfg)
        self.frames = frame_count(view, self.cfg)
        fov = view.fov
        t = view.time
        fig = Figure(figsize=(self.cfg.width_in, self.cfg.height_in), dpi=self.cfg.dpi)
        FigureCanvasAgg(fig)
        self.fig = fig
        fig.subplots_adjust(left=0.0, right=0.97, bottom=0.11, top=0.9, wspace=0.3, hspace=0.35)
        gs = fig.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
        ax = fig.add_subplot(gs[:, 0], projection="3d")
        self.ax3d = ax
        self._ax_margin = fig.add_subplot(gs[0, 1])
        self._ax_barrier = fig.add_subplot(gs[1, 1], sharex=self._ax_margin)

        # --- 3-D box: the frustum slab, a floor below it for the robot and the shadows ---
        # camera-frame height where the drawn pyramid starts; the floor is there, below the lowest camera pose
        self._z_low = max(0.0, fov.z_min - 0.25 * (fov.z_max - fov.z_min) - 0.5)
        self.z_floor = float(view.camera_position[:, 2].min()) + self._z_low
        self.others = tuple(others)
        pts = [view.true_position, *(o.true_position for o in self.others)]
        for k in self._pose_samples():
            fr, _ = pyramid_edges(fov, self._z_low, view.camera_position[k], float(view.camera_heading[k]))
            pts.append(fr.reshape(-1, 3))
        pts.append(np.column_stack([view.camera_position[:, :2], np.full(view.samples, self.z_floor)]))
        allp = np.vstack(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1]) + 0.3
        cx, cy = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])
        ztop = max(float(allp[:, 2].max()), float(view.true_position[:, 2].max())) + 0.3
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        ax.set_zlim(self.z_floor, ztop)
        ax.set_box_aspect((1.0, 1.0, max(0.35, (ztop - self.z_floor) / (2 * half))))
        ax.view_init(elev=18, azim=-60)
        ax.set_xlabel("x (m)", labelpad=-6, fontsize=7)
        ax.set_ylabel("y (m)", labelpad=-6, fontsize=7)
        ax.set_zlabel("z (m)", labelpad=-6, fontsize=7)
        ax.tick_params(labelsize=6, pad=-3)
        for a in (ax.xaxis, ax.yaxis, ax.zaxis):
            a.pane.set_alpha(0.08)

        fr, below = pyramid_edges(fov, self._z_low, view.camera_position[0], float(view.camera_heading[0]))
        self._pyramid_now = fr
        self._frustum = Line3DCollection(list(fr), colors=_C_PYR, linewidths=1.0)
        self._below = Line3DCollection(list(below), colors=_C_PYR, linewidths=0.7, linestyles="dashed")
        ax.add_collection3d(self._frustum, autolim=False)
        ax.add_collection3d(self._below, autolim=False)
        (self.trail,) = ax.plot([], [], [], "-", color=_C_TRUE, lw=1.0, alpha=0.8)
        (self.shadow,) = ax.plot([], [], [], "o", color="0.6", ms=3)
        (self.robot_path,) = ax.plot([], [], [], "-", color=_C_ROBOT, lw=0.8, alpha=0.6)
        (self.robot,) = ax.plot([], [], [], "s", color=_C_ROBOT, ms=5, label="robot (camera at z = 0, on the floor)")
        (self.estimate,) = ax.plot([], [], [], "x", color=_C_EST, ms=6, mew=1.5, label="estimate")
        (self.vehicle,) = ax.plot([], [], [], "o", color=_C_TRUE, ms=5, label="quadrotor")
        self._other_artists: list[tuple[Any, Any, Any]] = []
        for j, o in enumerate(self.others):
            c = _C_OTHERS[j % len(_C_OTHERS)]
            (tr,) = ax.plot([], [], [], "-", color=c, lw=1.0, alpha=0.8)
            (sh,) = ax.plot([], [], [], "o", color="0.6", ms=3)
            (mk,) = ax.plot([], [], [], "o", color=c, ms=5, label=o.source if len(o.source) < 40 else None)
            self._other_artists.append((tr, sh, mk))
        ax.legend(loc="upper left", fontsize=6, frameon=False, bbox_to_anchor=(0.0, 1.02))
        fig.suptitle(view.source, fontsize=9)
        self._clock = fig.text(0.01, 0.96, "", fontsize=8, family="monospace", va="top")

        # --- margin and barrier over time, with the marks and a cursor ---
        am, ab = self._ax_margin, self._ax_barrier
        am.plot(t, view.margin_m, color=_C_TRUE, lw=0.8)
        am.axhline(0.0, color=_C_FALLBACK, lw=0.6, ls=":")
        am.set_ylabel("margin (m)", fontsize=7)
        ab.plot(t, view.barrier, color="0.2", lw=0.8)
        ab.set_ylabel("barrier φ", fontsize=7)
        ab.set_xlabel("time (s)", fontsize=7)
        for a in (am, ab):
            a.tick_params(labelsize=6)
            a.set_xlim(self._start, self._end)
            for e in view.events:
                a.axvline(e, color=_C_PUSH, lw=0.8, ls="--")
            for mask, colour, y0 in ((view.dropout, _C_DROPOUT, 0.0), (view.fallback, _C_FALLBACK, 0.05),
                                     (view.safe_mode, _C_SAFE, 0.10)):
                spans = _spans(mask, t, view.dt)
                if spans:
                    a.broken_barh(spans, (y0, 0.05), transform=a.get_xaxis_transform(), color=colour, lw=0)
        am.tick_params(labelbottom=False)
        self._set_margin_limits()
        keys = [("push", _C_PUSH), ("no fix", _C_DROPOUT), ("fallback", _C_FALLBACK), ("safe mode", _C_SAFE)]
        from matplotlib.patches import Patch

        am.legend(handles=[Patch(color=c, label=n) for n, c in keys], fontsize=5.5, ncol=4, frameon=False,
                  loc="lower left", bbox_to_anchor=(0.0, 1.0), borderaxespad=0.1, handlelength=1.0)
        self._cursors = [a.axvline(self._start, color="k", lw=0.8) for a in (am, ab)]
        self._dec = max(1, min(3, math.ceil(-math.log10(self.cfg.speed / self.cfg.fps) + 1e-9)))
        # everything that changes from frame to frame; the rest is drawn once (the background)
        self._moving_camera = view.moving_camera
        self._moving: list[Any] = [self.shadow, self.trail, self.estimate, self.vehicle, *self._cursors, self._clock,
                                   *(a for arts in self._other_artists for a in arts)]
        if self._moving_camera:
            self._moving[:0] = [self._frustum, self._below, self.robot_path, self.robot]
        else:
            self._set_robot(0)
        self._background: Any = None

    def _pose_samples(self) -> NDArray[np.int64]:
        """Samples whose camera pose bounds the box (all when the camera moves, else the first)."""
        if not self.view.moving_camera:
            return np.zeros(1, dtype=np.int64)
        return np.unique(np.linspace(0, self.view.samples - 1, min(self.view.samples, 200)).astype(np.int64))

    def _set_pyramid(self, k: int) -> None:
        v = self.view
        fr, below = pyramid_edges(v.fov, self._z_low, v.camera_position[k], float(v.camera_heading[k]))
        self._pyramid_now = fr
        self._frustum.set_segments(list(fr))
        self._below.set_segments(list(below))

    @property
    def pyramid_segments(self) -> NDArray[np.float64]:
        """m, the drawn frustum edges (12, 2, 3), world frame."""
        return self._pyramid_now.copy()

    def _set_robot(self, k: int) -> None:
        c = self.view.camera_position[: k + 1]
        self.robot.set_data_3d([c[-1, 0]], [c[-1, 1]], [self.z_floor])
        self.robot_path.set_data_3d(c[:, 0], c[:, 1], np.full(c.shape[0], self.z_floor))

    def _set_margin_limits(self) -> None:
        m = self.view.margin_m[np.isfinite(self.view.margin_m)]
        if m.size:
            lo, hi = min(0.0, float(m.min())), float(m.max())
            pad = 0.08 * (hi - lo) if hi > lo else 0.1
            self._ax_margin.set_ylim(lo - 2.5 * pad, hi + pad)

    def frame_time(self, i: int) -> float:
        """s of run time shown by frame ``i``."""
        if not 0 <= i < self.frames:
            raise ValueError(f"frame must be in [0, {self.frames}), got {i!r}")
        return self._start + i * self.cfg.speed / self.cfg.fps

    def draw_frame(self, i: int) -> int:
        """Update the artists for frame ``i``; returns the sample shown."""
        v = self.view
        t = self.frame_time(i)
        k = int(v.index_at(t))
        p = v.true_position[k]
        self.vehicle.set_data_3d([p[0]], [p[1]], [p[2]])
        self.shadow.set_data_3d([p[0]], [p[1]], [self.z_floor])
        k0 = int(v.index_at(max(0.0, t - self.cfg.trail_s))) if self.cfg.trail_s > 0 else k
        tr = v.true_position[k0 : k + 1]
        self.trail.set_data_3d(tr[:, 0], tr[:, 1], tr[:, 2])
        e = v.estimate_position[k]
        if np.all(np.isfinite(e)):
            self.estimate.set_data_3d([e[0]], [e[1]], [e[2]])
        else:
            self.estimate.set_data_3d([], [], [])
        for o, (tr_o, sh_o, mk_o) in zip(self.others, self._other_artists):
            ko = int(o.index_at(t))
            q = o.true_position[ko]
            mk_o.set_data_3d([q[0]], [q[1]], [q[2]])
            sh_o.set_data_3d([q[0]], [q[1]], [self.z_floor])
            k0o = int(o.index_at(max(0.0, t - self.cfg.trail_s))) if self.cfg.trail_s > 0 else ko
            tro = o.true_position[k0o : ko + 1]
            tr_o.set_data_3d(tro[:, 0], tro[:, 1], tro[:, 2])
        if self._moving_camera:
            self._set_robot(k)
            self._set_pyramid(k)
        for cur in self._cursors:
            cur.set_xdata([t, t])
        self._clock.set_text(f"t = {t:.{self._dec}f} s")
        self._blit()
        return k

    def _blit(self) -> None:
        """Draw the frame on the canvas: the background (drawn once, with every moving artist hidden), then the
        moving artists on top, projected with the 3-D view of the background."""
        canvas = self.fig.canvas
        if self._background is None:
            for a in self._moving:
                a.set_visible(False)
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
            for a in self._moving:
                a.set_visible(True)
        canvas.restore_region(self._background)
        renderer = canvas.get_renderer()
        for a in self._moving:
            if hasattr(a, "do_3d_projection"):
                a.do_3d_projection()
            a.draw(renderer)

    def rgba(self) -> NDArray[np.uint8]:
        """The canvas as drawn by the last :meth:`draw_frame`, shape (height, width, 4), a copy."""
        return np.array(self.fig.canvas.buffer_rgba(), dtype=np.uint8, copy=True)


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render` wrote.

    Attributes
    ----------
    path : Path
    frames : int
        Frames written.
    seconds : float
        Wall time of the rendering, s.
    size_px : tuple of int
        Frame width and height in pixels.
    """

    path: Path
    frames: int
    seconds: float
    size_px: tuple[int, int]


def _gif_writer(fps: float) -> Any:
    from matplotlib.animation import AbstractMovieWriter
    from PIL import Image

    class PaletteGifWriter(AbstractMovieWriter):
        """GIF through Pillow. ``grab_frame`` takes the canvas as drawn (:meth:`Animator.draw_frame` blits it) and
        reduces it to the first frame's 256-colour palette at once, so frames take a byte a pixel in memory."""

        def setup(self, fig: Any, outfile: Any, dpi: float | None = None) -> None:
            super().setup(fig, outfile, dpi=dpi)
            self._frames: list[Any] = []
            self._palette: Any = None

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            # the canvas as the animator drew it (no redraw)
            w, h = self.fig.canvas.get_width_height(physical=True)
            im = Image.frombuffer("RGBA", (w, h), self.fig.canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB")
            if self._palette is None:
                self._palette = im.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            self._frames.append(im.quantize(palette=self._palette, dither=Image.Dither.NONE))

        def finish(self) -> None:
            self._frames[0].save(self.outfile, save_all=True, append_images=self._frames[1:],
                                 duration=int(round(1000 / self.fps)), loop=0, optimize=False)
            self._frames = []

    return PaletteGifWriter(fps=fps)


def _writer(path: Path, fps: float) -> Any:
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return _gif_writer(fps)
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ValueError(f"{path}: writing MP4 needs ffmpeg on PATH, which was not found; write a .gif instead")
        from matplotlib.animation import FFMpegWriter

        return FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    raise ValueError(f"{path}: the animation must be a {' or an '.join(FORMATS)} file, got {suffix or 'no suffix'!r}")


def render(view: RunView, out: str | Path, cfg: AnimationConfig | None = None, progress: bool = True,
           others: Sequence[RunView] = ()) -> RenderResult:
    """Write the animation of ``view`` to ``out`` (``.gif`` or ``.mp4``).

    Parameters
    ----------
    view : RunView
    out : path
        ``.gif`` (Pillow) or ``.mp4`` (ffmpeg, when on ``PATH``).
    cfg : AnimationConfig, optional
    progress : bool
        Show a progress bar (on stderr).
    others : sequence of RunView
        A team run's other vehicles (:class:`Animator`).

    Raises
    ------
    ValueError
        Unknown format, MP4 without ffmpeg, or a time window outside the run.
    """
    from tqdm import tqdm

    cfg = cfg if cfg is not None else AnimationConfig()
    path = Path(out)
    writer = _writer(path, cfg.fps)
    anim = Animator(view, cfg, others)
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = _time.perf_counter()
    with writer.saving(anim.fig, str(path), cfg.dpi):
        for i in tqdm(range(anim.frames), desc=f"rendering {path.name}", unit="frame", disable=not progress,
                      leave=False):
            anim.draw_frame(i)
            writer.grab_frame()
    w, h = anim.fig.canvas.get_width_height(physical=True)
    return RenderResult(path=path, frames=anim.frames, seconds=_time.perf_counter() - t0, size_px=(int(w), int(h)))
