"""report.md's Fig. 2 verdicts come from 95 % intervals: separated arms reproduce, overlapping ones cannot
be told apart (and the report says how many runs would)."""

import re

from fovmpc.paper.report import write_report


def _summary(runs: int, chains0: int, chains1: int, per0: tuple, per1: tuple) -> dict:
    def arm(chains: int, per: tuple) -> dict:
        return {"failed_runs": chains, "failed_solves": 10 * chains, "violation_steps": int(per[0] * runs),
                "runs_with_violations": chains, "runs_with_failures": chains, "fallbacks": 0,
                "violation_steps_per_run": {"mean": per[0], "lo": per[1], "hi": per[2]}}

    single = {"steps": 600, "violation_steps": 0, "failed_solves": 0, "max_barrier": -60.0, "min_margin_m": 1.0,
              "position_rms_error_m": 0.04}
    return {
        "montecarlo": {"runs": runs, "chain_steps": 10, "disturbance_uniform_accel": 3.0, "shown_run": 0,
                       "paper_no_restart": arm(chains0, per0), "paper_restart": arm(chains1, per1),
                       "feasible_restart": arm(0, (0.0, 0.0, 0.0))},
        "simulation": single, "push": {**single, "z_rise_m": 0.05, "max_barrier_time_s": 48.0}, "noisy": single,
        "solver": {"median_us": 30.0, "p99_us": 60.0},
    }


def _claim(text: str, k: int) -> str:
    return next(line for line in text.splitlines() if line.startswith(f"| {k} |"))


def test_separated_intervals_reproduce(tmp_path):
    p = write_report(tmp_path / "r.md", _summary(1000, 40, 2, (8.0, 7.0, 9.0), (1.0, 0.8, 1.2)), {})
    text = p.read_text()
    assert _claim(text, 1).endswith("**reproduces** |")
    assert _claim(text, 2).endswith("**reproduces** |")
    assert _claim(text, 3).endswith("**reproduces** |")
    assert "40/1000 = 4.0 % [" in _claim(text, 2)


def test_overlapping_intervals_cannot_tell_and_say_how_many_runs(tmp_path):
    # the case: 3 chains against 1 in 100 runs
    p = write_report(tmp_path / "r.md", _summary(100, 3, 1, (8.0, 2.0, 15.0), (3.0, 0.5, 7.0)), {})
    c2, c3 = _claim(p.read_text(), 2), _claim(p.read_text(), 3)
    for c in (c2, c3):
        m = re.search(r"cannot tell the arms apart at 100 runs\*\* \(95 % intervals overlap; about (\d+) runs", c)
        assert m and int(m.group(1)) > 100, c
    # the restart arm doing worse, separated: does not reproduce
    p = write_report(tmp_path / "r.md", _summary(1000, 2, 40, (1.0, 0.8, 1.2), (8.0, 7.0, 9.0)), {})
    assert _claim(p.read_text(), 2).endswith("**does not reproduce** |")


def test_report_says_what_each_phase_cost(tmp_path):
    s = _summary(100, 4, 1, (8.0, 7.0, 9.0), (1.0, 0.8, 1.2))
    s["timings_s"] = {"wall": {"montecarlo": 12.0, "envelope": 30.5, "total": 50.0},
                      "cpu": {"montecarlo": 23.0, "envelope": 60.2, "total": 90.0}, "run_cpu": {}}
    text = write_report(tmp_path / "r.md", s, {}).read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("CPU / wall seconds"))
    assert "total 90 / 50; envelope 60 / 30, montecarlo 23 / 12." in line  # the costliest phase first
    assert "per single run" not in text  # no runs timed, no line
    s["timings_s"]["run_cpu"] = {"push": 7.34, "rotorpy_gusts": 65.27, "robot:robot_turn:plan": 10.4}
    text = write_report(tmp_path / "r.md", s, {}).read_text()
    assert "most expensive first: rotorpy_gusts 65.3, robot:robot_turn:plan 10.4, push 7.3." in text
    assert "What the reproduction cost" not in write_report(tmp_path / "q.md", _summary(100, 4, 1, (8.0, 7.0, 9.0),
                                                                                       (1.0, 0.8, 1.2)), {}).read_text()
