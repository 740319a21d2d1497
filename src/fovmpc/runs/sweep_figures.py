"""Figures of a sweep: every per-cell rate and mean with its 95 % interval, and the tuning trade-off."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["sweep_figures"]


def _x_axis(axes: Sequence[str], cells: Sequence[Mapping[str, Any]]) -> str | None:
    """The numeric axis with the most distinct values (None: no numeric axis)."""
    best, count = None, 1
    for ax in axes:
        vals = {c[ax] for c in cells if c.get(ax) is not None}
        if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals) and len(vals) > count:
            best, count = ax, len(vals)
    return best


def _short(ax: str) -> str:
    return ax.rsplit(".", 1)[-1]


def sweep_figures(spec: Any, cells: Sequence[Mapping[str, Any]], out: Path) -> list[Path]:
    """Write ``rates.png`` (one panel per rate and mean, against the main numeric axis, one line per
    combination of the other axes, 95 % intervals as error bars) and ``tradeoff.png`` (per cell: the
    RMS distance from the reference against the rate of runs ever outside, both with intervals).

    Parameters
    ----------
    spec : SweepSpec
        The sweep (its ``axes`` and ``name``).
    cells : sequence of dict
        :func:`fovmpc.runs.sweep.aggregate` rows.
    out : Path
        Folder.

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .sweep import MEANS, RATES

    axes = list(spec.axes)
    x_ax = _x_axis(axes, cells)
    others = [a for a in axes if a != x_ax]
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for c in cells:
        groups.setdefault(tuple(c.get(a) for a in others), []).append(c)
    metrics = [(k, lab) for k, (lab, _) in RATES.items()] + [(k, lab) for k, (lab, _) in MEANS.items()]
    fig, panels = plt.subplots(2, 3, figsize=(15, 8.5), squeeze=False)
    for (col, label), ax in zip(metrics, panels.ravel()):
        for key, rows in groups.items():
            if x_ax is not None:
                rows = sorted(rows, key=lambda r: r[x_ax])
                xs = [r[x_ax] for r in rows]
            else:
                xs = [r["cell"] for r in rows]
            ys = [r[col] for r in rows]
            err = [[r[col] - r[f"{col}_lo"] for r in rows], [r[f"{col}_hi"] - r[col] for r in rows]]
            name = ", ".join(f"{_short(a)}={v}" for a, v in zip(others, key)) or spec.name
            ax.errorbar(xs, ys, yerr=err, marker="o", ms=4, capsize=3, label=name)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel(x_ax if x_ax is not None else "cell")
        if x_ax is not None and _log_spaced([c[x_ax] for c in cells]):
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
    handles, labels = panels[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8)
    runs = cells[0]["runs"] if cells else 0
    fig.suptitle(f"sweep {spec.name}: {runs} runs per cell, 95 % intervals (Wilson for rates, bootstrap for means)")
    fig.tight_layout(rect=(0, 0.08, 1, 0.96))
    paths = [out / "rates.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)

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
    ax.set_title(f"sweep {spec.name}: tracking error against runs outside, per cell (95 % intervals)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out / "tradeoff.png")
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    return paths


def _log_spaced(values: Sequence[Any]) -> bool:
    v = sorted({float(x) for x in values})
    return len(v) >= 3 and v[0] > 0 and v[-1] / v[0] >= 20
