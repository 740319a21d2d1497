"""``fovmpc repro`` and ``fovmpc run`` end to end (small Monte Carlo)."""

import json

from tests.cli.test_simulate import _fovmpc

FIGS = ("fig2_restart.png", "fig3_path.png", "fig3_barrier.png", "fig4_push.png", "fig5_noisy.png")


def _drop_timing(s: dict) -> dict:
    s = dict(s)
    s.pop("solver")
    s.pop("timings_s")
    return s


def test_repro_writes_everything_and_is_deterministic_across_jobs(tmp_path):
    outs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"j{jobs}"
        proc = _fovmpc("repro", "--out", str(out), "--runs", "6", "--jobs", jobs, "--no-rotorpy", "--no-sweep",
                       "--no-robot", "--no-vision")
        assert proc.returncode == 0, proc.stderr
        outs.append(out)
    for out in outs:
        for f in FIGS + ("summary.json", "report.md"):
            assert (out / f).stat().st_size > 0, f
    s1, s2 = (json.loads((o / "summary.json").read_text()) for o in outs)
    assert s1["montecarlo"]["runs"] == 6
    for arm in ("paper_no_restart", "paper_restart", "feasible_restart", "feasible_restart_recovery"):
        for k in ("failed_runs", "failed_solves", "violation_steps"):
            assert isinstance(s1["montecarlo"][arm][k], int)
    for k in ("steps", "violation_steps", "max_barrier"):
        assert k in s1["simulation"]
    assert "min_margin_m" in s1["push"] and "position_rms_error_m" in s1["noisy"]
    assert s1["team"]["runs"]["swarm_swap"]["separation_violation_steps"] == 0  # the team section (linear plant)
    assert (outs[0] / "team_swarm_swap.png").stat().st_size > 0
    assert s1["solver"]["median_us"] > 0 and s1["solver"]["p99_us"] >= s1["solver"]["median_us"]
    # what each phase cost: wall and CPU seconds, positive, the phases summing to at most the total
    for s in (s1, s2):
        tm = s["timings_s"]
        for kind in ("wall", "cpu"):
            phases = {k: v for k, v in tm[kind].items() if k != "total"}
            assert {"engine_start", "montecarlo", "fig2", "single_runs", "figures", "barriers",
                    "solver_timing"} <= set(phases), kind
            assert all(v >= 0 for v in tm[kind].values()), tm[kind]  # engine_start is 0 with --jobs 1 (no cluster)
            assert all(tm[kind][k] > 0 for k in ("montecarlo", "fig2", "single_runs", "barriers", "total")), tm[kind]
            assert sum(phases.values()) <= tm[kind]["total"] + 1e-3, kind
        # every single run, the other arms of the barriers table (flown in the same submission) included
        assert set(tm["run_cpu"]) == {"simulation", "push", "noisy", "recentred:simulation", "recentred:push",
                                      "defaults:simulation", "defaults:push"}
        assert all(v > 0 for v in tm["run_cpu"].values())
    # the default solver keeps the simulation and the push run inside
    assert s1["simulation"]["violation_steps"] == 0 and s1["push"]["violation_steps"] == 0
    # same seed, any job count: identical numbers (only the wall-clock solver block may differ)
    t1, t2 = ((o / "summary.json").read_text() for o in outs)
    assert json.dumps(_drop_timing(s1), sort_keys=True) == json.dumps(_drop_timing(s2), sort_keys=True)
    # both barriers and the defaults side by side: the paper arm is the reproduction's own run, the others
    # flown again
    b = s1["barriers"]
    assert set(b) == {"simulation", "push"}
    assert b["push"]["paper"]["z_rise_m"] == round(s1["push"]["z_rise_m"], 4)
    assert b["push"]["paper"]["min_margin_m"] == round(s1["push"]["min_margin_m"], 4)
    for key in ("simulation", "push"):
        paper, rec = b[key]["paper"], b[key]["recentred"]
        assert abs(rec["mean_offset_m"][2]) < 0.5 * abs(paper["mean_offset_m"][2])  # the hover offset goes
        assert rec["integral_max_abs"][2] < paper["integral_max_abs"][2]
        assert paper["violation_steps"] == rec["violation_steps"] == 0
        # the defaults (flight weights, offset-free) track closer than the paper's controller and stay inside
        dflt = b[key]["defaults"]
        assert dflt["position_rms_m"] < paper["position_rms_m"] and dflt["violation_steps"] == 0
    report = (outs[0] / "report.md").read_text()
    assert "## The paper's controller and the defaults" in report and report.count("| recentred |") == 2
    assert report.count("| defaults |") == 2
    # every claim has a verdict: reproduces, does not reproduce, or the runs cannot tell the arms apart
    assert report.count("reproduce") + report.count("cannot tell the arms apart") >= 7


def test_run_one_scenario(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text('name = "mini"\nplant = "linear"\nduration = 3.0\n[[pushes]]\ntime = 1.0\ndelta_v = [0.5, 0.0, 0.0]\n')
    proc = _fovmpc("run", str(scen), "--out", str(tmp_path / "o"))
    assert proc.returncode == 0, proc.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["steps"] == 300 and s["violation_steps"] == 0
    assert (tmp_path / "o" / "history.png").stat().st_size > 0


def test_bad_scenario_is_one_line(tmp_path):
    scen = tmp_path / "bad.toml"
    scen.write_text('name = "x"\nduration = -1.0\n')
    proc = _fovmpc("run", str(scen))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert f"{scen}:2: duration must be positive, got -1.0" in proc.stderr
