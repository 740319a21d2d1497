"""``report.md`` of ``fovmpc repro``: each claim of the paper beside the numbers measured here."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..runs.scenario import Scenario
from ..runs.stats import Comparison, Interval, compare_means, compare_rates, wilson

__all__ = ["ARM_LABEL", "write_report"]

ARM_LABEL = {
    "paper_no_restart": "paper line search, no restart",
    "paper_restart": "paper line search, restart",
    "feasible_restart": "feasible line search, restart",
    "feasible_restart_recovery": "feasible line search, restart, phase-I recovery",
    "feasible_no_restart": "feasible line search, no restart",
}


def _verdict(ok: bool | None) -> str:
    return {True: "**reproduces**", False: "**does not reproduce**", None: "n/a"}[ok]


def _compared(cmp: Comparison, want: str, runs: int) -> str:
    """Verdict of "arm a is ``want`` (lower/higher) than arm b" from their 95 % intervals: it reproduces only
    when the intervals separate in that direction; overlapping intervals cannot tell the arms apart."""
    if cmp.verdict == "undecided":
        more = (f"about {cmp.runs_needed} runs per arm would separate them if these rates held"
                if cmp.runs_needed is not None else "no run count separates equal rates")
        return f"**cannot tell the arms apart at {runs} runs** (95 % intervals overlap; {more})"
    return _verdict(cmp.verdict == want)


def _pct(iv: Interval) -> str:
    return f"{100 * iv.value:.1f} % [{100 * iv.lo:.1f}, {100 * iv.hi:.1f}]"


def _rate(k: int | None, n: int) -> str:
    return "n/a" if k is None else f"{k}/{n} = {_pct(wilson(k, n))}"


def write_report(path: Path, s: dict[str, Any], scenarios: dict[str, Scenario]) -> Path:
    """Write the report from ``summary.json``'s content ``s``."""
    mc = s["montecarlo"]
    runs = mc["runs"]
    a0, a1, a2 = (mc.get(k, {}) for k in ("paper_no_restart", "paper_restart", "feasible_restart"))
    L: list[str] = []
    L.append("# Reproduction report\n")
    L.append(
        "Every number below was measured by this run of `fovmpc repro` (see `summary.json`; the logs of the "
        "single runs are in `logs/`). Scenario files: `scenarios/`. A *chain of failures* is a run whose last "
        f"{mc['chain_steps']} solves (1 s) all failed: the solver never recovered before the end of the run. "
        "A *failed solve* is any call of Algorithm 1 that did not end `SOLVED`. A *step outside* is a step whose "
        "true position after the step is not strictly inside the field of view.\n"
    )
    L.append("## Claims\n")
    L.append("| # | claim (paper) | measured here | verdict |")
    L.append("|---|---|---|---|")
    # Claims 1-3 rest on 95 % intervals (Wilson for rates, seeded bootstrap for means; runs/stats.py).
    chains0 = wilson(a0.get("failed_runs", 0), runs)
    c1 = chains0.lo > 0
    L.append(
        f"| 1 | Fig. 2, Sec. III: without the restart, once the solver fails near the boundary it keeps failing "
        f"(\"the solver keeps failing ever after\") | paper line search without restart: "
        f"{_rate(a0.get('failed_runs'), runs)} of runs end in a chain of failures (95 % interval above 0: "
        f"{'yes' if c1 else 'no'}); {a0.get('failed_solves')} failed solves | {_verdict(c1)} |"
    )
    c2: bool | None = None
    v2 = "n/a (no chain without restart)"
    if c1:
        cmp2 = compare_rates(a1.get("failed_runs", 0), runs, a0.get("failed_runs", 0), runs)
        c2 = cmp2.verdict == "lower"
        v2 = _compared(cmp2, "lower", runs)
    L.append(
        f"| 2 | Fig. 2: the restart mechanism avoids that chain of failures | runs ending in a chain: with restart "
        f"{_rate(a1.get('failed_runs'), runs)}, without {_rate(a0.get('failed_runs'), runs)}; failed solves "
        f"{a1.get('failed_solves')} (vs {a0.get('failed_solves')}) | {v2} |"
    )
    per0, per1 = (a.get("violation_steps_per_run") for a in (a0, a1))
    if per0 and per1:
        i0, i1 = (Interval(p["mean"], p["lo"], p["hi"]) for p in (per0, per1))
        v3 = _compared(compare_means(i1, i0, runs), "lower", runs)
        per_text = f"steps outside per run {i1} with restart vs {i0} without (mean [95 % bootstrap]); "
    else:
        v3, per_text = "n/a", ""
    L.append(
        f"| 3 | Sec. III: applying the last good plan \"increases the chances of getting the quadrotor back into the "
        f"visibility zone\" | {per_text}steps outside in total {a1.get('violation_steps')} vs "
        f"{a0.get('violation_steps')} ({a1.get('runs_with_violations')} vs {a0.get('runs_with_violations')} runs "
        f"ever outside) | {v3} |"
    )
    sim = s["simulation"]
    c4 = sim["violation_steps"] == 0 and sim["max_barrier"] is not None
    L.append(
        f"| 4 | Fig. 3, Sec. IV: with U[−0.5, 0.5] state noise and U[−1, 1] disturbance the barrier stays a finite "
        f"real number, so states and inputs stay inside | {sim['steps']} steps: {sim['violation_steps']} outside, "
        f"{sim['failed_solves']} failed solves, largest barrier value {_num(sim['max_barrier'])}, smallest margin "
        f"{sim['min_margin_m']:.3f} m | {_verdict(c4)} |"
    )
    push = s["push"]
    c5 = push["violation_steps"] == 0
    rise = push.get("z_rise_m")
    L.append(
        f"| 5 | Fig. 4: pushed at 45 s to 0.07 m from the boundary moving out at 0.09 m/s, the MPC brings the "
        f"vehicle back inside and climbs (a wider sensing area) | {push['violation_steps']} steps outside; smallest "
        f"margin {push['min_margin_m']:.3f} m; climb in the 5 s after the release {_num(rise)} m (any climb counts); "
        f"largest barrier "
        f"value at t = {_num(push.get('max_barrier_time_s'))} s | {_verdict(c5 and (rise is None or rise > 0))} |"
    )
    noisy = s["noisy"]
    c6 = noisy["violation_steps"] == 0
    L.append(
        f"| 6 | Fig. 5: with σ = 0.25 m position noise and a Kalman filter, the vehicle stays within the bounds "
        f"despite sudden pushes | {noisy['violation_steps']} steps outside; smallest margin "
        f"{noisy['min_margin_m']:.3f} m; position RMS error of the estimate {noisy.get('position_rms_error_m', 0):.3f} m "
        f"(raw noise 0.25 m) | {_verdict(c6)} |"
    )
    sol = s["solver"]
    rate = 1e6 / sol["p99_us"] if sol.get("p99_us") else None
    L.append(
        f"| 7 | Sec. V: the solver is fast enough for a 100 Hz loop (MATLAB: about 100 Hz) | median "
        f"{sol['median_us']:.0f} µs, p99 {sol['p99_us']:.0f} µs per closed-loop step (p99 allows "
        f"{_num(rate, 0)} Hz) | {_verdict(rate is not None and rate >= 100)} |"
    )
    k = 8
    for key, label in (("rotorpy_push", "perfect measurements, push"), ("rotorpy_noisy", "σ = 0.25 m noise, Kalman filter, pushes"),
                       ("rotorpy_gusts", "Dryden gusts on a mean wind")):
        if key in s:
            r = s[key]
            extra = f"; position RMS error {r['position_rms_error_m']:.3f} m" if "position_rms_error_m" in r else ""
            L.append(
                f"| {k} | (beyond the paper) the controller keeps an independently simulated Hummingbird (RotorPy) "
                f"inside: {label} | {r['violation_steps']} steps outside of {r['steps']}; smallest margin "
                f"{r['min_margin_m']:.3f} m; failed solves {r['failed_solves']}{extra} | "
                f"{_verdict(r['violation_steps'] == 0)} |"
            )
            k += 1
    if "vision" in s:
        from .vision import claim_rows

        rows = claim_rows(s["vision"], k, _verdict)
        L.extend(rows)
        k += len(rows)
    L.append("")
    L.append("## Fig. 2 arms\n")
    L.append(f"{runs} runs per arm, the same seeds in every arm, {mc['disturbance_uniform_accel']} m/s² uniform "
             "disturbance (Sec. IV uses 1 m/s²; stronger so that some runs reach the boundary moving outward), "
             "random initial states as docs/design.md §1.\n")
    L.append("| arm | runs ending in a chain | runs with failures | failed solves | steps outside | runs ever outside | fallbacks |")
    L.append("|---|---|---|---|---|---|---|")
    for arm in ("paper_no_restart", "paper_restart", "feasible_restart", "feasible_restart_recovery", "feasible_no_restart"):
        if arm in mc:
            r = mc[arm]
            L.append(f"| {ARM_LABEL[arm]} | {r['failed_runs']} | {r['runs_with_failures']} | {r['failed_solves']} | "
                     f"{r['violation_steps']} | {r['runs_with_violations']} | {r['fallbacks']} |")
    L.append("")
    L.append(f"`fig2_restart.png` shows run {mc['shown_run']} in each arm (the first run that ends in a chain "
             "without restart, else the one with most failures).\n")
    if "sweep" in s:
        sw = s["sweep"]
        L.append("## Sensitivity of Fig. 2 to the disturbance strength\n")
        n = sw["runs"]
        L.append(
            f"{n} runs per arm and strength (`fovmpc repro` keeps its default under 5 minutes; "
            "`fovmpc sweep sweeps/fig2.toml` runs 1000 per cell). Each cell: runs ending in a chain, and runs ever "
            "outside, as rate [Wilson 95 % interval]. Two cells whose intervals overlap cannot be ordered at this "
            "count.\n"
        )
        L.append("| arm | " + " | ".join(f"{d:g} m/s²" for d in sw["strengths"]) + " |")
        L.append("|---|" + "---|" * len(sw["strengths"]))
        for arm, rows in sw["arms"].items():
            cells = [
                f"chain {_pct(wilson(r['failed_runs'], n))}; outside "
                + (_pct(wilson(r["runs_with_violations"], n)) if "runs_with_violations" in r else "n/a")
                for r in rows
            ]
            L.append(f"| {ARM_LABEL.get(arm, arm)} | " + " | ".join(cells) + " |")
        L.append("")
    L.append("## Findings\n")
    if c2 and a1.get("failed_solves", 0) > 0:
        L.append(
            "- The restart mechanism removes the *chain*, but not the failures: with the paper's line search, "
            f"{a1.get('failed_solves')} solves still fail with restart on. Near the boundary the paper's backtracking "
            "accepts a step that leaves the barrier's domain (the residual is undefined there, the comparison is "
            "false, the step is taken), so the solve fails whatever guess it starts from; restart only stops the "
            "failed iterate from poisoning later calls."
        )
    L.append(
        f"- The feasible line search (cut the step until it is strictly inside, then backtrack on the residual; "
        f"Wang & Boyd) with the paper's restart: {a2.get('failed_runs')} chains, {a2.get('failed_solves')} failed "
        f"solves, {a2.get('violation_steps')} steps outside. The failures that remain are states from which no "
        "strictly feasible trajectory exists (phase I proves it: status `INFEASIBLE`), e.g. initial states drawn "
        "near a face moving outward faster than the input bounds can stop; there the paper's fallback replays a "
        "stale plan (or hovers), which does not steer back."
    )
    a3 = mc.get("feasible_restart_recovery")
    if a3:
        L.append(
            f"- With the phase-I recovery (fly the first input of the least violating trajectory when none is "
            f"feasible; `MPCConfig.recovery = \"phase1\"`, this project's default): {a3['failed_runs']} chains, "
            f"{a3['failed_solves']} failed solves, {a3['violation_steps']} steps outside in "
            f"{a3['runs_with_violations']} runs."
        )
    if "notes" in s:
        for n in s["notes"]:
            L.append(f"- {n}")
    L.append("")
    if s.get("barriers"):
        L.extend(_barrier_table(s["barriers"]))
    if "moving_robot" in s:
        from .moving_robot import report_lines

        L.extend(report_lines(s["moving_robot"]))
    if "vision" in s:
        from .vision import report_lines as vision_lines

        L.extend(vision_lines(s["vision"]))
    if "team" in s:
        from .team import report_lines as team_lines

        L.extend(team_lines(s["team"]))
    if "timings_s" in s:
        L.extend(_timing_lines(s["timings_s"]))
    L.append("## Runs\n")
    for key, sc in scenarios.items():
        L.append(f"- `{key}`: scenario `{sc.name}` ({sc.plant} plant, {sc.duration:g} s, seed {sc.seed}): {sc.description}")
    from ..io import atomic_write_text

    atomic_write_text(path, "\n".join(L) + "\n")
    return path


def _timing_lines(tm: dict[str, Any]) -> list[str]:
    """One line per kind of the cost of the reproduction (``summary.json``'s ``timings_s``), phases by CPU."""
    wall, cpu = tm["wall"], tm["cpu"]
    phases = sorted((k for k in cpu if k != "total"), key=lambda k: -cpu[k])
    parts = ", ".join(f"{k} {cpu[k]:.0f} / {wall.get(k, 0.0):.0f}" for k in phases)
    L = ["## What the reproduction cost\n",
         f"CPU / wall seconds (this process and the workers; on a loaded machine the CPU seconds are the stable "
         f"number): total {cpu['total']:.0f} / {wall['total']:.0f}; {parts}. `single_runs` is every single run in "
         f"one submission (Figs. 3–5, RotorPy, the other barrier's arms, the moving robot's runs).\n"]
    runs = tm.get("run_cpu", {})
    if runs:
        top = sorted(runs, key=lambda k: -runs[k])
        L.append("CPU seconds per single run, most expensive first: "
                 + ", ".join(f"{k} {runs[k]:.1f}" for k in top) + ".\n")
    return L


def _barrier_table(barriers: dict[str, Any]) -> list[str]:
    """Markdown lines: the arms of :data:`fovmpc.paper.compare.ARMS` side by side, per run."""
    L = [
        "## The paper's controller and the defaults\n",
        "The same runs (same seed) with the paper's barrier (Eq. (7), what the claims above use), the "
        "recentred one (Wills & Heath 2004) with nothing else changed, and the library's defaults "
        "(`MPCConfig()`: the recentred barrier and the flight weights Q = (20, 4, 0.01) per axis; "
        "`disturbance = \"offset_free\"`). RMS and offset away from the pushes; "
        "the climb is the rise in the 5 s after the hand push's release (Fig. 4).\n",
        "| run | arm | position RMS (m) | mean offset z (m) | largest \\|I\\| x, y, z (m·s) | climb (m) "
        "| smallest margin (m) | steps outside |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, row in barriers.items():
        for barrier in (a for a in ("paper", "recentred", "defaults") if a in row):
            m = row[barrier]
            integral = ", ".join(f"{v:.2f}" for v in m["integral_max_abs"])
            L.append(
                f"| `{key}` | {barrier} | {m['position_rms_m']:.3f} | {m['mean_offset_m'][2]:+.3f} | {integral} | "
                f"{_num(m.get('z_rise_m'))} | {m['min_margin_m']:.3f} | {m['violation_steps']} |"
            )
    L.append("")
    return L


def _num(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "n/a"
    return f"{v:.{digits}f}"
