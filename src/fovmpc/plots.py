"""Figures of runs (matplotlib, always the Agg backend; the benchmark draws in ``bench/plot.py``, animations in ``viz/``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .config import FieldOfView
from .io import atomic_write_bytes

__all__ = [
    "barrier_history",
    "detection_map",
    "path_3d",
    "position_history",
    "restart_comparison",
    "save_figure",
    "sweep_intervals",
    "sweep_tradeoff",
    "team_paths",
]

F = NDArray[np.float64]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: str | Path, dpi: int) -> None:  # type: ignore[no-untyped-def]
    """Render ``fig`` to ``out`` (format from its suffix) atomically (:func:`fovmpc.io.atomic_write_bytes`)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=Path(out).suffix.lstrip(".") or "png", dpi=dpi)
    atomic_write_bytes(out, buf.getvalue())


def _pyramid_edges(fov: FieldOfView) -> list[F]:
    """Line segments of the field-of-view frustum between z_min and z_max."""
    corners = []
    for z in (fov.z_min, fov.z_max):
        hx, hy = z * fov.tan_half_x, z * fov.tan_half_y
        corners.append(np.array([[hx, hy, z], [-hx, hy, z], [-hx, -hy, z], [hx, -hy, z]]))
    lo, hi = corners
    segs = []
    for ring in (lo, hi):
        for k in range(4):
            segs.append(np.vstack([ring[k], ring[(k + 1) % 4]]))
    for k in range(4):
        segs.append(np.vstack([lo[k], hi[k]]))
    return segs


def path_3d(positions: F, fov: FieldOfView, out: Path, title: str = "Simulated path") -> Path:
    """Fig. 3(a): the path (K, 3) in m inside the field-of-view pyramid."""
    plt = _plt()
    fig = plt.figure(figsize=(6.5, 6))
    ax = fig.add_subplot(projection="3d")
    for seg in _pyramid_edges(fov):
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="tab:red", lw=0.8, ls="--")
    ax.plot(positions[:, 0], positions[:, 1], positions[:, 2], color="tab:blue", lw=0.8)
    ax.scatter(*positions[0], color="k", s=12, label="start")
    hx = fov.z_max * fov.tan_half_x
    ax.set_xlim(-hx, hx)
    ax.set_ylim(-hx, hx)
    ax.set_zlim(fov.z_min - 1.0, fov.z_max + 0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title)
    ax.legend(loc="upper left")
    fig.tight_layout()
    save_figure(fig, out, 120)
    plt.close(fig)
    return out


def barrier_history(time: F, barrier: F, out: Path, title: str = "Barrier value φ_x + φ_u") -> Path:
    """Fig. 3(b): the barrier value over time (gaps where it is undefined)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(time, barrier, lw=0.8)
    bad = ~np.isfinite(barrier)
    if bad.any():
        ax.plot(time[bad], np.full(bad.sum(), np.nanmax(barrier) if np.isfinite(barrier).any() else 0.0),
                "rx", ms=3, label="undefined (outside)")
        ax.legend()
    ax.set_xlabel("t [s]")
    ax.set_ylabel("barrier")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out, 120)
    plt.close(fig)
    return out


def position_history(
    time: F,
    positions: F,
    fov: FieldOfView,
    barrier: F,
    out: Path,
    title: str,
    estimates: F | None = None,
    events: Sequence[float] = (),
) -> Path:
    """Figs. 4 and 5: x, y, z (K, 3) with the bounds as dashed lines, and the barrier history.

    The x and y bounds are ``±z·tan`` at the vehicle's current height.
    """
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9), sharex=True)
    z = positions[:, 2]
    bounds = [
        (-z * fov.tan_half_x, z * fov.tan_half_x),
        (-z * fov.tan_half_y, z * fov.tan_half_y),
        (np.full_like(z, fov.z_min), np.full_like(z, fov.z_max)),
    ]
    for k, (ax, name) in enumerate(zip(axes[:3], "xyz")):
        ax.plot(time, positions[:, k], lw=0.9, label="true")
        if estimates is not None:
            ax.plot(time, estimates[:, k], lw=0.6, alpha=0.7, label="estimate")
        lo, hi = bounds[k]
        ax.plot(time, lo, "r--", lw=0.8)
        ax.plot(time, hi, "r--", lw=0.8, label="bound")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
        for t in events:
            ax.axvline(t, color="0.5", lw=0.6, ls=":")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].plot(time, barrier, lw=0.8, color="tab:purple")
    axes[3].set_ylabel("barrier")
    axes[3].set_xlabel("t [s]")
    axes[3].grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    save_figure(fig, out, 120)
    plt.close(fig)
    return out


def restart_comparison(arms: Mapping[str, tuple[F, F, F]], out: Path, title: str) -> Path:
    """Fig. 2: per arm, one run's inputs (K, 3) and barrier value over time; failed solves marked.

    ``arms`` maps a label to ``(time, inputs, barrier_or_failed)`` where the third array is the
    boolean failure flag per step.
    """
    plt = _plt()
    fig, axes = plt.subplots(len(arms), 1, figsize=(7.5, 2.6 * len(arms)), sharex=True, squeeze=False)
    for ax, (label, (t, u, failed)) in zip(axes[:, 0], arms.items()):
        for k, name in enumerate(("u_x", "u_y", "u_z")):
            ax.plot(t, u[:, k], lw=0.8, label=name)
        if failed.any():
            ax.fill_between(t, 0, 1, where=failed, transform=ax.get_xaxis_transform(), color="tab:red",
                            alpha=0.15, label="failed solve")
        ax.set_ylabel("u [m/s²]")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, out, 120)
    plt.close(fig)
    return out


def _sweep_x_axis(axes: Sequence[str], cells: Sequence[Mapping[str, Any]]) -> str | None:
    """The numeric axis with the most distinct values (None: no numeric axis)."""
    best, count = None, 1
    for ax in axes:
        vals = {c[ax] for c in cells if c.get(ax) is not None}
        if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals) and len(vals) > count:
            best, count = ax, len(vals)
    return best


def _short(ax: str) -> str:
    return ax.rsplit(".", 1)[-1]


def sweep_intervals(
    name: str, axes: Sequence[str], cells: Sequence[Mapping[str, Any]], metrics: Sequence[tuple[str, str]], out: Path
) -> Path:
    """One panel per metric of a sweep against its main numeric axis, one line per combination of the
    other axes, the 95 % intervals as error bars.

    Parameters
    ----------
    name : str
        Sweep name (title).
    axes : sequence of str
        The varied keys (dotted paths or ``arm``).
    cells : sequence of mapping
        Per cell: the axes' values, ``runs``, and for each metric ``col``, ``col_lo``, ``col_hi``.
    metrics : sequence of (column, label)
        One panel each, three to a row.
    out : Path
        PNG to write.
    """
    plt = _plt()
    x_ax = _sweep_x_axis(axes, cells)
    others = [a for a in axes if a != x_ax]
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for c in cells:
        groups.setdefault(tuple(c.get(a) for a in others), []).append(c)
    nrow = max(1, -(-len(metrics) // 3))
    fig, panels = plt.subplots(nrow, 3, figsize=(15, 4.25 * nrow), squeeze=False)
    for (col, label), ax in zip(metrics, panels.ravel()):
        for key, rows in groups.items():
            rows = sorted(rows, key=lambda r: r[x_ax]) if x_ax is not None else list(rows)
            xs = [r[x_ax] if x_ax is not None else r["cell"] for r in rows]
            ys = [r[col] for r in rows]
            err = [[r[col] - r[f"{col}_lo"] for r in rows], [r[f"{col}_hi"] - r[col] for r in rows]]
            lab = ", ".join(f"{_short(a)}={v}" for a, v in zip(others, key)) or name
            ax.errorbar(xs, ys, yerr=err, marker="o", ms=4, capsize=3, label=lab)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel(x_ax if x_ax is not None else "cell")
        vals = sorted({float(c[x_ax]) for c in cells}) if x_ax is not None else []
        if len(vals) >= 3 and vals[0] > 0 and vals[-1] / vals[0] >= 20:
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
    handles, labels = panels[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=max(1, min(4, len(labels))), fontsize=8)
    runs = cells[0]["runs"] if cells else 0
    fig.suptitle(f"sweep {name}: {runs} runs per cell, 95 % intervals (Wilson for rates, bootstrap for means)")
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    save_figure(fig, out, 110)
    plt.close(fig)
    return out


def sweep_tradeoff(name: str, axes: Sequence[str], cells: Sequence[Mapping[str, Any]], out: Path) -> Path:
    """Per cell of a sweep: the RMS distance from the reference (``tracking_rms_m``) against the rate of
    runs ever outside (``outside_rate``), both with their 95 % intervals — the figure to tune with."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 6))
    for c in cells:
        ax.errorbar(
            c["tracking_rms_m"], c["outside_rate"],
            xerr=[[c["tracking_rms_m"] - c["tracking_rms_m_lo"]], [c["tracking_rms_m_hi"] - c["tracking_rms_m"]]],
            yerr=[[c["outside_rate"] - c["outside_rate_lo"]], [c["outside_rate_hi"] - c["outside_rate"]]],
            marker="o", ms=4, capsize=2, color="C0", alpha=0.8,
        )
        ax.annotate(", ".join(f"{_short(a)}={c[a]}" for a in axes), (c["tracking_rms_m"], c["outside_rate"]),
                    fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("RMS distance from the reference, m (tracking error)")
    ax.set_ylabel("runs ever outside the field of view (rate)")
    ax.set_title(f"sweep {name}: tracking error against runs outside, per cell (95 % intervals)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out, 110)
    plt.close(fig)
    return out


def envelope(cells: Sequence[Mapping[str, Any]], x: str, y: str, by: str, out: Path, title: str,
             labels: tuple[str, str] | None = None) -> Path:
    """The capability envelope: per value of ``by`` (the predictor) a heat map over ``x`` × ``y`` (robot speed ×
    turn rate) of the fraction of steps outside the field of view (top row) and of the smallest margin (bottom
    row, m; negative: the vehicle left), each cell annotated with its value.

    Parameters
    ----------
    cells : sequence of mapping
        Sweep cells (:func:`fovmpc.runs.sweep.aggregate`): the three axes' values, ``outside_fraction``,
        ``min_margin_m`` and ``runs``.
    x, y, by : str
        The axes' keys.
    out : Path
        PNG to write.
    title : str
    labels : (str, str), optional
        Axis labels of ``x`` and ``y`` (default: their last path component).
    """
    plt = _plt()
    xlab, ylab = labels if labels is not None else (_short(x), _short(y))
    groups = list(dict.fromkeys(c[by] for c in cells))
    xs = sorted({float(c[x]) for c in cells})
    ys = sorted({float(c[y]) for c in cells})
    rows = (("outside_fraction", "fraction of steps outside", "Reds", 0.0, 1.0),
            ("min_margin_m", "smallest margin, m", "RdYlGn", None, None))
    grids = {}
    for col, *_ in rows:
        for g in groups:
            m = np.full((len(ys), len(xs)), np.nan)
            for c in cells:
                if c[by] == g and c.get(col) is not None:
                    m[ys.index(float(c[y])), xs.index(float(c[x]))] = float(c[col])
            grids[col, g] = m
    lim = max((np.nanmax(np.abs(grids["min_margin_m", g])) for g in groups
               if np.isfinite(grids["min_margin_m", g]).any()), default=1.0)
    fig, panels = plt.subplots(2, len(groups), figsize=(4.6 * len(groups), 8.0), squeeze=False)
    for r, (col, label, cmap, lo, hi) in enumerate(rows):
        for k, g in enumerate(groups):
            ax = panels[r, k]
            m = grids[col, g]
            vmin, vmax = (lo, hi) if lo is not None else (-lim, lim)
            im = ax.imshow(m, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
            for i in range(len(ys)):
                for j in range(len(xs)):
                    if np.isfinite(m[i, j]):
                        ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=8)
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
            ax.set_xlabel(xlab)
            ax.set_ylabel(ylab)
            ax.set_title(f"{g}: {label}", fontsize=10)
            fig.colorbar(im, ax=ax, shrink=0.8)
    runs = cells[0]["runs"] if cells else 0
    fig.suptitle(f"{title} ({runs} runs per cell)")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    save_figure(fig, out, 110)
    plt.close(fig)
    return out


def moving_robot(runs: Mapping[str, Any], fov: FieldOfView, out: Path, title: str, instants: int = 5) -> Path:
    """Top view of a driving robot's run and the margin over time, one line per predictor on the same seed.

    Parameters
    ----------
    runs : mapping
        Predictor → :class:`fovmpc.runs.log.RunLog` of a run with a ``[robot]`` (``camera_position``,
        ``camera_heading``, ``robot_position`` recorded).
    fov : FieldOfView
        The camera's field of view (its footprint at the reference height is drawn).
    out : Path
        PNG to write.
    title : str
    instants : int
        Footprints drawn per run, evenly spaced in time.
    """
    plt = _plt()
    fig, (top, mar) = plt.subplots(1, 2, figsize=(14, 6), gridspec_kw={"width_ratios": [1.1, 1]})
    first = next(iter(runs.values()))
    top.plot(first.robot_position[:, 0], first.robot_position[:, 1], "k-", lw=2, label="robot path")
    hx, hy = fov.tan_half_x, fov.tan_half_y
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for n, (name, lg) in enumerate(runs.items()):
        col = colours[n % len(colours)]
        top.plot(lg.true_position[:, 0], lg.true_position[:, 1], "-", color=col, lw=1.2, label=f"quadrotor, {name}")
        lat = lg.lateral_margin()
        mar.plot(lg.time, lat, "-", color=col, lw=1.2, label=f"{name}: min {float(np.min(lat)):.2f} m")
    k_at = np.linspace(0, len(first.time) - 1, instants).astype(int)
    for k in k_at:
        p_c, th = first.camera_position[k], float(first.camera_heading[k])
        h = float(first.true_position[k, 2] - p_c[2])  # the footprint at the quadrotor's height above the camera
        corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy], [hx, hy]]) * max(h, 0.0)
        c, s_ = np.cos(th), np.sin(th)
        world = corners @ np.array([[c, s_], [-s_, c]]) + p_c[:2]
        top.plot(world[:, 0], world[:, 1], ":", color="0.4", lw=1)
        top.plot(*first.true_position[k, :2], "o", color=colours[0], ms=4)
        top.annotate(f"{first.time[k]:.0f} s", p_c[:2], fontsize=7, color="0.3")
    top.set_aspect("equal")
    top.set_xlabel("x, m")
    top.set_ylabel("y, m")
    top.set_title("top view: robot, quadrotor and the field of view's footprint (dotted)", fontsize=10)
    top.legend(fontsize=8, loc="best")
    mar.axhline(0.0, color="k", lw=0.8)
    mar.set_xlabel("time, s")
    mar.set_ylabel("distance to the nearest side face, m (camera frame)")
    mar.set_title("lateral margin over time, same seed", fontsize=10)
    mar.legend(fontsize=8)
    mar.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    save_figure(fig, out, 110)
    plt.close(fig)
    return out


def detection_map(data: Mapping[str, Any], out: Path, title: str = "Detection map") -> Path:
    """The vision detection map (:meth:`fovmpc.vision.map.DetectionMap.to_dict`): detection rate over each
    height's cross-section of the pyramid, and rate and median error against height with the held ``z_max``.

    Parameters
    ----------
    data : Mapping
        ``heights_m`` (h,), ``rate`` (h, g, g), ``height_rate`` (h,), ``height_error_over_range`` (h,),
        ``side_px`` (h,), ``z_max_m``, ``min_rate``, ``max_error``, ``fov``.
    out : Path
        PNG path.
    """
    plt = _plt()
    hs = np.asarray(data["heights_m"], dtype=float)
    rate = np.asarray(data["rate"], dtype=float)
    n = hs.size
    cols = min(n, 5)
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(2.2 * cols + 5.0, 2.3 * rows + 0.6))
    # tiles, the tiles' colour bar, a spacer for the bar's and the curve's labels, the curves against height
    gs = fig.add_gridspec(rows, cols + 3, width_ratios=[1.0] * cols + [0.07, 0.5, 2.2], wspace=0.3)
    tx, ty = float(data["fov"]["tan_half_x"]), float(data["fov"]["tan_half_y"])
    im = None
    for k in range(n):
        ax = fig.add_subplot(gs[k // cols, k % cols])
        hx, hy = hs[k] * tx, hs[k] * ty
        im = ax.imshow(rate[k], origin="lower", extent=(-hx, hx, -hy, hy), vmin=0.0, vmax=1.0, cmap="viridis")
        ax.set_title(f"z = {hs[k]:g} m, {data['side_px'][k]:.0f} px", fontsize=8)
        ax.tick_params(labelsize=6)
        if k % cols == 0:
            ax.set_ylabel("y (m)", fontsize=7)
        if k // cols == rows - 1:
            ax.set_xlabel("x (m)", fontsize=7)
    if im is not None:
        fig.colorbar(im, cax=fig.add_subplot(gs[:, cols]), label="detection rate")
    ax = fig.add_subplot(gs[:, cols + 2])
    ax.plot(hs, np.asarray(data["height_rate"], dtype=float), "o-", label="detection rate")
    err = np.array([np.nan if v is None else v for v in data["height_error_over_range"]], dtype=float)
    ax2 = ax.twinx()
    ax2.plot(hs, 100.0 * err, "s--", color="tab:red", label="median error (% of range)")
    ax2.axhline(100.0 * float(data["max_error"]), color="tab:red", lw=0.6, ls=":")
    ax.axhline(float(data["min_rate"]), color="tab:blue", lw=0.6, ls=":")
    if data.get("z_max_m") is not None:
        ax.axvline(float(data["z_max_m"]), color="k", lw=1.0)
        ax.text(float(data["z_max_m"]), 0.05, f" z_max ≈ {float(data['z_max_m']):g} m", fontsize=8)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel("height z (m)")
    ax.set_ylabel("detection rate", color="tab:blue")
    ax2.set_ylabel("median |error| / range (%)", color="tab:red")
    fig.suptitle(title, fontsize=10)
    save_figure(fig, out, dpi=110)
    plt.close(fig)
    return out


def team_paths(time: F, positions: F, references: F, names: Sequence[str], d_min: float, fov: FieldOfView,
               out: Path, title: str = "Team in one view", closest: F | None = None,
               events: Sequence[float] = ()) -> Path:
    """A team run (docs/teams.md): left, every vehicle's path seen from above inside the field of view (its
    smallest horizontal section, at ``z_min``, and the largest, at ``z_max``), a circle of radius
    ``d_min/2`` around each vehicle at the closest approach of the run (two circles touch at exactly
    ``d_min``); right, the smallest pairwise distance over time against ``d_min``.

    Parameters
    ----------
    time : ndarray, shape (K,)
        s.
    positions : ndarray, shape (K, V, 3)
        m, every vehicle's true position.
    references : ndarray, shape (V, 3)
        m.
    names : sequence of str, length V
    d_min : float
        m.
    fov : FieldOfView
    out : Path
    title : str
    closest : ndarray, shape (K,), optional
        m, the smallest pairwise distance per step (default: computed from ``positions``).
    events : sequence of float
        s, push times (dotted lines on the right).
    """
    plt = _plt()
    from matplotlib.patches import Circle

    k, v = positions.shape[0], positions.shape[1]
    if closest is None:
        pairs = [(i, j) for i in range(v) for j in range(i + 1, v)]
        closest = (np.min(np.stack([np.linalg.norm(positions[:, i] - positions[:, j], axis=1) for i, j in pairs]),
                          axis=0) if pairs else np.full(k, np.inf))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1.0, 1.2]})
    for z, ls in ((fov.z_min, "--"), (fov.z_max, ":")):
        hx, hy = z * fov.tan_half_x, z * fov.tan_half_y
        ax.plot([hx, -hx, -hx, hx, hx], [hy, hy, -hy, -hy, hy], color="tab:red", lw=0.8, ls=ls,
                label=f"view at z = {z:g} m")
    at = int(np.argmin(closest)) if np.isfinite(closest).any() else 0
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(v):
        c = colours[i % len(colours)]
        ax.plot(positions[:, i, 0], positions[:, i, 1], color=c, lw=0.9, label=str(names[i]))
        ax.plot(*positions[0, i, :2], "o", color=c, ms=4, mfc="none")
        ax.plot(*references[i, :2], "x", color=c, ms=7)
        ax.add_patch(Circle(tuple(positions[at, i, :2]), 0.5 * d_min, fill=False, color=c, lw=1.2))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"paths (o start, x reference; circles d_min/2 at t = {time[at]:.2f} s)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    bx.plot(time, closest, lw=0.9, label="smallest pairwise distance")
    bx.axhline(d_min, color="tab:red", ls="--", lw=0.9, label=f"d_min = {d_min:g} m")
    for e in events:
        bx.axvline(e, color="0.5", ls=":", lw=0.8)
    bx.set_xlabel("t [s]")
    bx.set_ylabel("distance [m]")
    bx.set_ylim(0.0, max(float(np.nanmax(np.where(np.isfinite(closest), closest, 0.0))) * 1.1, 2.0 * d_min))
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, out, 120)
    plt.close(fig)
    return out
