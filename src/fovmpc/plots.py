"""Figures. The only module (with the CLI) that imports matplotlib; always the Agg backend."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .config import FieldOfView
from .io import atomic_write_bytes

__all__ = ["barrier_history", "path_3d", "position_history", "restart_comparison", "save_figure"]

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
