"""``bench.png``: latency distributions (DAQP's median as a named reference line), time against the
horizon, fixed-iteration cost, the section with active constraints, batched throughput.

Uses :class:`matplotlib.figure.Figure` with the Agg canvas directly, so the global pyplot backend is
never touched.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["batched_goal_line", "plot_bench"]

_LABELS = {
    "ours": "ours (warm)",
    "osqp": "OSQP (warm)",
    "daqp": "DAQP (warm)",
    "ours_cold": "ours (cold)",
    "osqp_cold": "OSQP (cold)",
    "clarabel": "cvxpy + Clarabel",
}


def plot_bench(result: dict[str, Any], path: str | Path) -> Path:
    """Draw the benchmark figure from a :func:`fovmpc.bench.run_bench` result and save it as PNG.

    Parameters
    ----------
    result : dict
        Output of :func:`fovmpc.bench.run_bench` (needs ``samples_us``; ``scaling`` and
        ``fixed_iteration`` panels are drawn when present).
    path : str or Path
        Output file.

    Returns
    -------
    Path
        The file written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(19, 9), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    samples = result.get("samples_us", {})
    n = result.get("settings", {}).get("config", {}).get("horizon", "?")

    ax = axes[0, 0]
    all_us = np.concatenate([np.asarray(v, dtype=float) for k, v in samples.items() if k in _LABELS] or [[1.0]])
    lo, hi = max(all_us.min() * 0.8, 1e-1), all_us.max() * 1.2
    bins = np.geomspace(lo, hi, 80)
    for key, label in _LABELS.items():
        if key in samples and len(samples[key]) > 0:
            v = np.asarray(samples[key], dtype=float)
            ax.hist(v, bins=bins, histtype="step", lw=1.5, label=f"{label}: median {np.median(v):.1f} µs")
    daqp_med = _daqp_line(ax, samples.get("daqp"), vertical=True)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time per call [µs]")
    ax.set_ylabel("calls")
    ax.set_title(f"Closed-loop latency, N = {n}")
    ax.legend(fontsize=8)

    ax = axes[0, 1]
    for key, label in _LABELS.items():
        if key in samples and len(samples[key]) > 1:
            v = np.sort(np.asarray(samples[key], dtype=float))
            q = np.arange(1, v.size + 1) / v.size
            ax.plot(v, 1.0 - q + 1.0 / v.size, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time per call [µs]")
    ax.set_ylabel("fraction of calls slower (tail)")
    ax.set_title("Tail: 1 − CDF")
    ax.legend(fontsize=8)

    ax = axes[1, 0]
    sc = result.get("scaling")
    if sc:
        N = np.asarray(sc["N"], dtype=float)
        ax.loglog(N, sc["ours_median_us"], "o-", label="ours, median")
        ax.loglog(N, sc["osqp_median_us"], "s-", label="OSQP, median")
        wo = sc.get("ours_median_us_without_phase1")
        if wo and all(v is not None for v in wo):
            ax.loglog(N, wo, "o--", label="ours, median of calls without phase I")
        ax.loglog(N, sc["ours_p99_us"], "o:", alpha=0.6, label="ours, p99")
        ax.loglog(N, sc["osqp_p99_us"], "s:", alpha=0.6, label="OSQP, p99")
        if daqp_med is not None:
            ax.axhline(daqp_med, color="tab:red", ls="--", lw=1.2, label=f"DAQP (warm), N = {n}: median {daqp_med:.1f} µs")
        ref = sc["ours_median_us"][0] * N / N[0]
        ax.loglog(N, ref, "k--", lw=0.8, label="O(N) from ours at N = %d" % int(N[0]))
        ax.set_xlabel("horizon N")
        ax.set_ylabel("time per call [µs]")
        ax.set_title("Scaling with the horizon")
        ax.legend(fontsize=8)
    else:
        ax.set_axis_off()

    ax = axes[1, 1]
    fx = result.get("fixed_iteration")
    if fx and fx.get("rows"):
        k = [r["max_iter"] for r in fx["rows"]]
        ax.plot(k, [r["median_us"] for r in fx["rows"]], "o-", label="median per call")
        ax.plot(k, [r["p99_us"] for r in fx["rows"]], "o:", label="p99 per call")
        ax2 = ax.twinx()
        ax2.plot(k, [r["iterations_mean"] for r in fx["rows"]], "x--", color="gray", label="iterations taken")
        ax2.set_ylabel("mean Newton iterations taken")
        title = "Fixed iterations (tol = 0)"
        if "per_iteration_us" in fx:
            title += f": {fx['per_iteration_us']:.1f} µs / iteration + {fx['overhead_us']:.1f} µs"
        ax.set_title(title)
        ax.set_xlabel("max_iter")
        ax.set_ylabel("time per call [µs]")
        ax.legend(fontsize=8, loc="upper left")
        ax2.legend(fontsize=8, loc="lower right")
    else:
        ax.set_axis_off()

    ax = axes[0, 2]
    names = {"active_ours": "ours (warm)", "active_osqp": "OSQP (warm)", "active_osqp_soft": "OSQP, soft QP (warm)",
             "active_daqp": "DAQP (warm)"}
    got = [np.asarray(samples[k], dtype=float) for k in names if len(samples.get(k, [])) > 0]
    if got:
        allv = np.concatenate(got)
        bins = np.geomspace(max(allv.min() * 0.8, 1e-1), allv.max() * 1.2, 60)
        for key, label in names.items():
            if len(samples.get(key, [])) > 0:
                v = np.asarray(samples[key], dtype=float)
                ax.hist(v, bins=bins, histtype="step", lw=1.5, label=f"{label}: median {np.median(v):.1f} µs")
        _daqp_line(ax, samples.get("active_daqp"), vertical=True)
        ac = result.get("active", {})
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per call [µs]")
        ax.set_ylabel("calls")
        ax.set_title(f"Active constraints: pushes to the faces ({ac.get('qp_active_steps', '?')} of "
                     f"{ac.get('steps', '?')} steps active)")
        ax.legend(fontsize=8)
    else:
        ax.set_axis_off()

    ax = axes[1, 2]
    bt = result.get("batched")
    if bt and bt.get("rows"):
        ks = [str(r["K"]) for r in bt["rows"]]
        ax.bar(ks, [r["steps_per_s_per_core"] for r in bt["rows"]], color="tab:blue", label="run_model_batch")
        ax.axhline(bt["run_model_steps_per_s"], color="k", ls="--", lw=1, label="run_model (one call a step)")
        batched_goal_line(ax, bt)
        ax.set_yscale("log")
        ax.set_xlabel("K runs at once")
        ax.set_ylabel("closed-loop steps / s / core")
        ax.set_title(f"Batched Sec. IV loop ({bt['threads']} numba threads)")
        ax.legend(fontsize=8)
    else:
        ax.set_axis_off()

    machine = result.get("machine", {})
    fig.suptitle(f"fovmpc bench — {machine.get('cpu_model', '')}, Python {machine.get('python', '')}")
    out = Path(path)
    from ..plots import save_figure

    save_figure(fig, out, 110)
    return out


def batched_goal_line(ax: Any, batched: dict[str, Any]) -> Any:
    """The batched panel's goal: the project's 200 k steps/s per core scaled to this machine
    (``scaled_target_steps_per_s`` of the batched section, the goal its text reports); returns the line."""
    goal = float(batched["scaled_target_steps_per_s"])
    return ax.axhline(goal, color="tab:green", ls=":", lw=1,
                      label=f"goal {batched['scaled_target']:.1f}× run_model = {goal / 1e3:.1f} k")


def _daqp_line(ax: Any, daqp: Any, vertical: bool) -> float | None:
    """DAQP's median as a named reference line; returns it (None without DAQP samples)."""
    if daqp is None or len(daqp) == 0:
        return None
    med = float(np.median(np.asarray(daqp, dtype=float)))
    line = ax.axvline if vertical else ax.axhline
    line(med, color="tab:red", ls="--", lw=1.2, label=f"DAQP median (reference) {med:.1f} µs")
    return med
