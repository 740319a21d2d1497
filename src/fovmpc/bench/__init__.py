"""``fovmpc bench``: our solver against OSQP, DAQP and cvxpy + Clarabel on the paper's problem.

Measurement only: one process, one run, ``bench.json`` + ``bench.png`` in ``--out``, a table on stdout.
BLAS is limited to one thread: through ``threadpoolctl`` when installed, else the command re-runs itself
in a child process with :data:`fovmpc.threads.SINGLE_THREAD_ENV` set before NumPy is
imported (the Monte Carlo worker processes always get that environment).

One module per section (``closed_loop``, ``overhead``, ``accuracy``, ``active``, ``scaling``,
``fixed_iteration``, ``batched``, ``monte_carlo``, ``profile``), shared helpers in ``common``, the
the check of the single-thread environment in ``env``; :func:`run_bench` (``runner``) runs them in order. The
command itself is :mod:`fovmpc.cli.bench`.

Library use::

    from fovmpc.bench import BenchSizes, run_bench
    result = run_bench(BenchSizes.quick())
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["BenchSizes", "format_table", "run_bench", "write_outputs"]


def __getattr__(name: str) -> Any:
    # keep ``import fovmpc.bench`` (done by the CLI for every command) free of the heavy imports
    if name in ("BenchSizes", "run_bench"):
        from . import runner

        return getattr(runner, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def format_table(result: dict[str, Any]) -> str:
    """The summary table printed by ``fovmpc bench``.

    Parameters
    ----------
    result : dict
        Output of :func:`run_bench`.
    """
    cl = result["closed_loop"]
    osqp = cl["osqp"]
    lines = [
        f"fovmpc bench — N = {result['settings']['config']['horizon']}, {cl['ours']['n']} closed-loop steps, "
        f"{result['machine']['cpu_model']}",
        f"{'solver':<34}{'median µs':>11}{'p90 µs':>10}{'p99 µs':>10}{'max µs':>11}{'iter':>7}"
        f"{'med/OSQP':>10}{'p99/OSQP':>10}",
    ]
    names = [
        ("ours", "ours, warm (BarrierMPC.control)"),
        ("osqp", "OSQP, warm, eps 1e-4"),
        ("osqp_default_eps", "OSQP, warm, eps 1e-3 (defaults)"),
        ("daqp", "DAQP, warm (condensed)"),
        ("ours_cold", "ours, cold (solve, no guess)"),
        ("osqp_cold", "OSQP, cold"),
        ("daqp_cold", "DAQP, cold"),
        ("clarabel", "cvxpy + Clarabel (barrier)"),
    ]
    for key, label in names:
        if key not in cl:
            continue
        s = cl[key]
        it = s.get("iterations", {}).get("mean")
        its = f"{it:7.2f}" if it is not None else f"{'':>7}"
        lines.append(
            f"{label:<34}{s['median_us']:11.1f}{s['p90_us']:10.1f}{s['p99_us']:10.1f}{s['max_us']:11.1f}{its}"
            f"{s['median_us'] / osqp['median_us']:10.3f}{s['p99_us'] / osqp['p99_us']:10.3f}"
        )
    il = cl.get("interleaved")
    if il:
        o, d, q = il["ours"], il["daqp"], il["osqp"]
        lines.append(f"taking turns ({il['block']} calls each; the targets use these): median µs ours {o['median_us']:.1f}, "
                     f"DAQP {d['median_us']:.1f}, OSQP {q['median_us']:.1f}: ours/DAQP {o['median_us'] / d['median_us']:.2f}, "
                     f"ours/OSQP {o['median_us'] / q['median_us']:.3f}, p99 ours/OSQP {o['p99_us'] / q['p99_us']:.3f} "
                     f"(median over the turns of each turn's p99: "
                     f"{o['p99_median_over_turns_us'] / q['p99_median_over_turns_us']:.3f})")
    sc = result.get("scaling")
    if sc:
        lines.append("")
        lines.append(f"{'N':>6}{'ours µs':>11}{'OSQP µs':>11}{'ours/OSQP':>11}{'ours iter':>11}{'phase I':>9}"
                     f"{'ours w/o phase I µs':>21}")
        for n, a, b, it, ph, a1 in zip(sc["N"], sc["ours_median_us"], sc["osqp_median_us"], sc["ours_iterations_mean"],
                                       sc["ours_phase1_fraction"], sc["ours_median_us_without_phase1"]):
            a1s = f"{a1:21.1f}" if a1 is not None else f"{'—':>21}"
            lines.append(f"{n:>6}{a:11.1f}{b:11.1f}{a / b:11.3f}{it:11.2f}{ph:9.0%}{a1s}")
        if "ours_t100_over_t10" in sc:
            extra = sc.get("ours_t100_over_t10_without_phase1")
            extra_s = f" ({extra:.2f} without the phase-I calls)" if extra is not None else ""
            lines.append(f"t(100)/t(10): ours {sc['ours_t100_over_t10']:.2f}{extra_s}, OSQP {sc['osqp_t100_over_t10']:.2f}")
    fx = result.get("fixed_iteration")
    if fx and "per_iteration_us" in fx:
        lines.append(f"fixed iterations (control_into): {fx['per_iteration_us']:.2f} µs per Newton iteration + "
                     f"{fx['overhead_us']:.2f} µs per call (the fixed work; target ≤ 4 µs)")
    mc = result.get("monte_carlo")
    if mc:
        lines.append(f"Monte Carlo: {mc['steps_per_s']:.0f} steps/s on {mc['all_cores']['workers']} processes "
                     f"({mc['single_process']['steps_per_s']:.0f} on one; efficiency {mc['parallel_efficiency']:.2f})")
    ov = result.get("overhead")
    if ov:
        lines.append(f"Python path per call: control {ov['python_path_control_us']:.2f} µs, control_into "
                     f"{ov['python_path_control_into_us']:.2f} µs over the packed kernel's {ov['kernel_us']:.2f} µs; "
                     f"control_into {ov['control_into_over_entry_us']:.2f} µs over its compiled entry's "
                     f"{ov['entry_us']:.2f} µs (validation {ov['validation_us']:.2f} µs, result "
                     f"{ov['result_build_us']:.2f} µs)")
    ac = result.get("active")
    if ac:
        for key, what in (("active_steps", "active"), ("active_feasible_steps", "active, QP feasible")):
            if key not in ac["ours"]:
                continue
            a = {k: ac[k][key]["median_us"] for k in ("ours", "daqp", "osqp")}
            lines.append(f"constraints {what} ({ac['ours'][key]['n']} of {ac['steps']} steps), median µs: ours "
                         f"{a['ours']:.1f}, DAQP {a['daqp']:.1f}, OSQP {a['osqp']:.1f} (ours/DAQP "
                         f"{a['ours'] / a['daqp']:.2f}, ours/OSQP {a['ours'] / a['osqp']:.3f})")
        lines.append(f"  all steps of that loop: ours {ac['ours']['median_us']:.1f}, DAQP {ac['daqp']['median_us']:.1f}, "
                     f"OSQP {ac['osqp']['median_us']:.1f}; our phase-I calls {ac['ours']['phase1_calls']}")
        inf = ac["ours"].get("active_infeasible_steps")
        if inf and "osqp_soft" in ac:
            sm = ac["osqp_soft"]["active_infeasible_steps"]["median_us"]
            lines.append(f"  QP infeasible ({inf['n']} steps), median µs: ours {inf['median_us']:.1f}, OSQP on the soft "
                         f"QP {sm:.1f} (ours/OSQP-soft {inf['median_us'] / sm:.3f})")
        pl = ac.get("phase1_lp")
        if pl:
            lines.append(f"  phase-I LP iterations per call ({pl['cold']['calls']} calls): cold median "
                         f"{pl['cold']['median']:.1f}, mean {pl['cold']['mean']:.2f}; warm median {pl['warm']['median']:.1f}, "
                         f"mean {pl['warm']['mean']:.2f} ({pl['warm_started']} warm-started, {pl['warm_fell_back']} "
                         f"fell back to cold)")
        for method, b in ac.get("by_phase1", {}).items():
            o, r = b["ours"], b["ratios"]
            lines.append(f"  phase I by {method}: ours over active steps {o.get('active_steps', float('nan')):.1f} µs "
                         f"(feasible {o.get('active_feasible_steps', float('nan')):.1f}, infeasible "
                         f"{o.get('active_infeasible_steps', float('nan')):.1f}); ours/DAQP "
                         f"{r.get('active_median_ours_over_daqp', float('nan')):.2f}, ours/OSQP "
                         f"{r.get('active_median_ours_over_osqp', float('nan')):.3f}")
    bt = result.get("batched")
    if bt:
        for key, what in (("rows_1_thread", "1 thread"), ("rows", f"{bt['threads']} threads"),
                          ("rows_lanes", f"1 thread, {bt.get('lanes')} lanes")):
            if key not in bt:
                continue
            rows = ", ".join(f"K={r['K']}: {r['steps_per_s_per_core']:.0f} ({r['over_run_model']:.2f}×, "
                             f"{r['cpu_us_per_step']:.1f} CPU µs)" for r in bt.get(key, ()))
            lines.append(f"batched model-plant loop, steps/s per core ({what}): {rows}")
        lines.append(f"  run_model {bt['run_model_steps_per_s']:.0f} steps/s ({bt['run_model_cpu_us_per_step']:.1f} CPU "
                     f"µs a step); best / run_model {bt['best_over_run_model']:.2f}× (K={bt['best_row']['K']}, "
                     f"{bt['best_row']['threads']} thread(s); goal "
                     f"{bt['scaled_target']:.1f}×: {'met' if bt['scaled_target_met'] else 'not met'})")
        if "rows_lanes" in bt:
            lines.append(f"  on lanes: best / run_model {bt['best_lanes_over_run_model']:.2f}× (K="
                         f"{bt['best_lanes_row']['K']}; goal {'met' if bt['lanes_scaled_target_met'] else 'not met'})")
    pr = result.get("profile")
    if pr and "error" not in pr:
        lines.append(f"profile: control {pr['control_median_us']:.1f} µs = newton kernel "
                     f"{pr['newton_kernel_median_us']:.1f} µs + Python path {pr['python_path_median_us']:.1f} µs")
    tv = result.get("time_varying")
    if tv:
        lines.append(f"time-varying: static {tv['static']['median_us']:.1f} µs, static with (N, 9) w "
                     f"{tv['static_rows']['median_us']:.1f} µs, turning {tv['rate_rad_s']:g} rad/s + "
                     f"{tv['accel_m_s2']:g} m/s² {tv['moving']['median_us']:.1f} µs (median; "
                     f"×{tv['median_moving_over_static']:.2f} of static)")
    xr = result.get("extra_rows")
    if xr:
        lines.append(f"extra rows: single vehicle {xr['single']['median_us']:.1f} µs, with room for "
                     f"{xr['rows_per_stage']} rows {xr['room']['median_us']:.1f} µs, with {xr['rows_per_stage']} "
                     f"neighbours' rows {xr['rows']['median_us']:.1f} µs (median; ×{xr['median_rows_over_single']:.2f} "
                     f"of single; phase I in {xr['rows_phase1_steps']} steps)")
    acc = result.get("accuracy")
    if acc:
        lines.append(f"max |u_ours − u_reference(numpy)| = {acc['max_abs_u_ours_minus_reference']:.2e} "
                     f"({'ok' if acc['ok'] else 'FAIL'}, tol {acc['tolerance']:.0e})")
    t = result["targets"]
    lines.append("targets: " + ", ".join(f"{k} {'yes' if v else ('n/a' if v is None else 'NO')}" for k, v in t.items()))
    return "\n".join(lines)


def write_outputs(result: dict[str, Any], out: str | Path, plot: bool = True) -> dict[str, Path]:
    """Write ``bench.json`` (and ``bench.png``) into ``out``.

    Parameters
    ----------
    result : dict
        Output of :func:`run_bench`.
    out : str or Path
        Folder, created if missing.
    plot : bool
        Also draw ``bench.png``.

    Returns
    -------
    dict
        ``{"json": path, "png": path}`` (``png`` only when plotted).
    """
    from .common import to_json

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {"json": folder / "bench.json"}
    from ..io import atomic_write_text

    atomic_write_text(paths["json"], json.dumps(to_json(result), indent=1, allow_nan=False) + "\n")
    if plot:
        from .plot import plot_bench

        paths["png"] = plot_bench(result, folder / "bench.png")
    return paths


