"""Smoke test of ``fovmpc bench`` (tiny sizes, no timing assertions) and of the peers' QP formulation."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("osqp")
pytest.importorskip("daqp")
pytest.importorskip("cvxpy")

from fovmpc import MPCConfig  # noqa: E402
from fovmpc.bench import format_table, write_outputs  # noqa: E402
from fovmpc.bench.qp import OSQP_SETTINGS, DaqpMPC, OsqpMPC, solve_qp_cvxpy, sparse_qp  # noqa: E402
from fovmpc.bench.runner import BenchSizes, run_bench  # noqa: E402
from fovmpc.model import discrete_model  # noqa: E402

TINY = BenchSizes(
    steps=50,
    horizons=(10, 20),
    scaling_steps=30,
    fixed_iterations=(1, 3),
    fixed_steps=30,
    clarabel_calls=2,
    mc_workers=1,
    mc_steps=100,
    mc_episode=50,
    profile_steps=30,
    time_varying_steps=30,
    warmup=3,
    active_steps=40,
    batch_sizes=(1, 3),
    batch_steps=20,
    overhead_repeats=2,
    batch_repeats=2,
)


@pytest.fixture(scope="module")
def bench_result() -> dict:
    return run_bench(TINY, seed=3)


def test_json_structure(bench_result: dict, tmp_path) -> None:
    paths = write_outputs(bench_result, tmp_path, plot=True)
    assert paths["png"].stat().st_size > 10_000
    data = json.loads(paths["json"].read_text(encoding="utf-8"))
    for key in ("machine", "settings", "closed_loop", "ratios", "scaling", "fixed_iteration", "monte_carlo",
                "accuracy", "profile", "time_varying", "targets", "samples_us", "overhead", "active", "batched"):
        assert key in data, key
    for name in ("ours", "osqp", "daqp", "clarabel", "ours_cold", "osqp_cold"):
        stats = data["closed_loop"][name]
        assert stats["median_us"] > 0.0
        assert stats["min_us"] <= stats["median_us"] <= stats["p90_us"] <= stats["p99_us"] <= stats["max_us"]
    assert data["closed_loop"]["ours"]["n"] == TINY.steps
    assert data["closed_loop"]["clarabel"]["n"] == TINY.clarabel_calls
    assert data["scaling"]["N"] == list(TINY.horizons)
    assert len(data["scaling"]["ours_median_us"]) == len(TINY.horizons)
    assert [r["max_iter"] for r in data["fixed_iteration"]["rows"]] == list(TINY.fixed_iterations)
    assert all(r["ours"]["same_inputs_as_loop"] for r in data["scaling"]["rows"])  # the turns repeat each loop
    assert data["monte_carlo"]["steps_per_s"] > 0.0
    assert data["monte_carlo"]["all_cores"]["steps"] == TINY.mc_steps
    assert "error" not in data["profile"], data["profile"].get("error")
    for key in ("numpy", "numba", "osqp", "daqp"):
        assert data["machine"]["versions"][key]
    assert set(data["ratios"]) >= {"median_ours_over_osqp", "p99_ours_over_osqp"}
    assert len(data["samples_us"]["ours"]) == TINY.steps
    assert "OSQP" in format_table(bench_result)
    ov = data["overhead"]
    assert min(ov["kernel_us"], ov["control_into_us"], ov["control_us"], ov["validation_us"]) > 0.0  # no timing claims
    ac = data["active"]
    assert ac["steps"] == TINY.active_steps and ac["qp_active_steps"] > 0  # the pushes make constraints active
    assert 0 <= ac["qp_active_feasible_steps"] <= ac["qp_active_steps"]
    assert ac["ours"]["phase1_calls_active_feasible"] <= ac["ours"]["phase1_calls"]
    # the loop flown once per phase-I implementation, each replayed by the peers; the top level is the default's
    assert set(ac["by_phase1"]) == {"ipm", "highs"} and ac["phase1"] == "ipm"
    for b in ac["by_phase1"].values():
        assert b["qp_active_steps"] > 0 and b["ours"]["median_us"] > 0 and b["ratios"]["median_ours_over_osqp"] > 0
    assert ac["by_phase1"]["ipm"]["ours"]["active_steps"] == ac["ours"]["active_steps"]["median_us"]
    assert ac["qp_active_feasible_steps"] + ac["qp_active_infeasible_steps"] == ac["qp_active_steps"]
    assert ac["ours"]["same_inputs_as_loop"]  # the turns replay ours' loop call for call
    assert "constraints active (" in format_table(bench_result)
    assert len(data["samples_us"]["active_daqp"]) == TINY.active_steps
    assert [r["K"] for r in data["batched"]["rows"]] == list(TINY.batch_sizes)
    assert all(r["steps"] == k * TINY.batch_steps for r, k in zip(data["batched"]["rows"], TINY.batch_sizes))
    bt = data["batched"]
    assert bt["scaled_target_steps_per_s"] == pytest.approx(bt["scaled_target"] * bt["run_model_steps_per_s"])
    il = data["closed_loop"]["interleaved"]  # the same calls in turns: ours repeats the loop's inputs exactly
    assert il["ours_same_inputs_as_loop"] and il["ours"]["n"] == il["daqp"]["n"] == il["osqp"]["n"] == TINY.steps
    assert data["ratios"]["interleaved_median_ours_over_daqp"] == il["ours"]["median_us"] / il["daqp"]["median_us"]
    for name in ("ours", "daqp", "osqp"):  # a turn's p99, median over the turns: within the replay's range
        assert il[name]["min_us"] <= il[name]["p99_median_over_turns_us"] <= il[name]["max_us"]
    assert data["targets"]["median_ours_le_daqp"] == (data["ratios"]["interleaved_median_ours_over_daqp"] <= 1.0)
    assert "taking turns" in format_table(bench_result)
    every = bt["rows"] + bt["rows_1_thread"]  # the best is over both thread counts: each row is per core
    lanes = bt["rows_lanes"]  # the same runs on lanes, one thread; their best apart
    assert [r["K"] for r in lanes] == list(TINY.batch_sizes)
    assert all(r["lanes"] == bt["lanes"] and r["threads"] == 1 for r in lanes)
    assert bt["best_lanes_over_run_model"] == max(r["over_run_model"] for r in lanes)
    assert bt["lanes_scaled_target_met"] == (bt["best_lanes_over_run_model"] >= bt["scaled_target"])
    assert "lanes" in format_table(bench_result)
    assert bt["best_over_run_model"] == max(r["over_run_model"] for r in every)
    assert any((r["K"], r["threads"]) == (bt["best_row"]["K"], bt["best_row"]["threads"])
               and r["steps_per_s_per_core"] == bt["best_steps_per_s_per_core"] for r in every)
    for r in every:  # each repeat paired with a run_model run of its own; the ratio is their median
        assert r["repeats"] == TINY.batch_repeats == len(r["run_model_steps_per_s_paired"])
        paired = np.array(r["steps_per_s_per_core_repeats"]) / np.array(r["run_model_steps_per_s_paired"])
        assert r["over_run_model"] == pytest.approx(float(np.median(paired)), rel=1e-12)
        assert r["steps_per_s_per_core"] == max(r["steps_per_s_per_core_repeats"])
    cpu_paired = [v for r in every for v in r["run_model_cpu_us_paired"]]
    assert bt["run_model_cpu_us_per_step"] == pytest.approx(float(np.median(cpu_paired)), rel=1e-12)
    lo, hi = bt["run_model_steps_per_s_range"]
    assert lo <= bt["run_model_steps_per_s"] <= hi
    assert set(data["targets"]) >= {"median_ours_le_daqp", "active_ours_le_0.5_daqp", "batched_ge_200k_steps_per_s_per_core"}
    tv = data["time_varying"]
    assert tv["moving"]["n"] == TINY.time_varying_steps and tv["static_rows_same_inputs"]
    assert tv["moving_fallbacks"] == 0 and tv["moving_last_plan_min_slack"] > 0.0
    assert "time-varying" in format_table(bench_result)


def test_answers_agree(bench_result: dict) -> None:
    acc = bench_result["accuracy"]
    assert acc["ok"]
    assert acc["max_abs_u_ours_minus_reference"] <= 1e-8
    # the same barrier problem through cvxpy + Clarabel (tight tolerances)
    assert acc["clarabel_tight_vs_ours_u0"]["max"] <= 1e-6
    # the same QP through OSQP (eps 1e-4) and DAQP
    assert acc["osqp_vs_daqp_u0"]["max"] <= 1e-2
    # ours in the limit mu -> 0 is the QP (where no constraint is active)
    if acc["ours_small_mu_vs_qp_u0"]["n"]:
        assert acc["ours_small_mu_vs_qp_u0"]["max"] <= 1e-4
    assert bench_result["profile"]["kernel_same_answer_fraction"] == 1.0


def _states(config: MPCConfig, rng: np.random.Generator, k: int) -> list[np.ndarray]:
    """Initial states, half of them heading fast for a face of the field of view (active constraints)."""
    out = []
    for j in range(k):
        x = np.zeros(9)
        x[[0, 3, 6]] = rng.uniform(-1.0, 1.0, 3) * np.array([2.5, 2.5, 0.8])
        x[[1, 4, 7]] = rng.uniform(-1.0, 1.0, 3) * (4.0 if j % 2 else 0.5)
        x[[2, 5, 8]] = rng.uniform(-0.5, 0.5, 3)
        out.append(x)
    return out


def test_qp_formulation_matches_cvxpy() -> None:
    cfg = MPCConfig.paper()
    n = cfg.horizon
    model = discrete_model(cfg.dt)
    qp = sparse_qp(cfg)
    from fovmpc.constraints import fov_constraints

    f_x, b_x = fov_constraints(cfg.fov, cfg.reference)
    osqp_tight = OsqpMPC(cfg, eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=200_000)
    daqp = DaqpMPC(cfg)
    rng = np.random.default_rng(11)
    active_seen = False
    checked = 0
    for x0 in _states(cfg, rng, 8):
        w = np.zeros(9)
        w[[0, 3, 6]] = rng.uniform(-0.01, 0.01, 3)
        Uc, Xc, status = solve_qp_cvxpy(cfg, x0, w)
        s = osqp_tight.solve(x0, w)
        if status != "optimal":
            assert not s.ok  # both see an infeasible QP
            continue
        assert s.ok, s.status
        U, X = qp.split(osqp_tight.last_x, n)
        # dynamics, input box, field of view
        prev = np.vstack([x0, X[:-1]])
        dyn = X - prev @ model.A.T - U @ model.B.T - w
        assert np.max(np.abs(dyn)) <= 1e-6
        assert np.all(U >= cfg.u_min - 1e-6) and np.all(U <= cfg.u_max + 1e-6)
        slack = b_x - X @ f_x.T
        assert np.all(slack >= -1e-6)
        active_seen |= bool(np.any(slack < 1e-4) or np.any(U <= cfg.u_min + 1e-4) or np.any(U >= cfg.u_max - 1e-4))
        assert np.max(np.abs(U - Uc)) <= 1e-4
        assert np.max(np.abs(X - Xc)) <= 1e-4
        d = daqp.solve(x0, w)
        assert d.ok, d.status
        assert np.max(np.abs(daqp.last_U.reshape(n, 3) - Uc)) <= 1e-4
        assert np.max(np.abs(daqp.qp.states(daqp.last_U, x0, w) - Xc)) <= 1e-4
        checked += 1
    assert checked >= 4
    assert active_seen  # the check exercised the inequality constraints, not just the unconstrained case


def test_osqp_peer_settings_are_its_mpc_defaults() -> None:
    assert OSQP_SETTINGS["polishing"] is False
    assert OSQP_SETTINGS["warm_starting"] is True
    peer = OsqpMPC(MPCConfig.paper())
    assert peer.settings["eps_abs"] == 1e-4 and peer.settings["eps_rel"] == 1e-4
    cold = OsqpMPC(MPCConfig.paper(), warm_starting=False)
    assert cold.settings["warm_starting"] is False


def test_bad_sizes_and_sections_are_rejected() -> None:
    with pytest.raises(ValueError, match="BenchSizes.batch_sizes"):
        BenchSizes(batch_sizes=(1, 0))
    with pytest.raises(ValueError, match="BenchSizes.steps"):
        BenchSizes(steps=0)
    with pytest.raises(ValueError, match="sections must be among"):
        run_bench(TINY, sections=("closed_loop", "everything"))


def test_batched_goal_line_is_the_scaled_goal(bench_result: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fovmpc.bench.plot import batched_goal_line

    bt = bench_result["batched"]
    fig, ax = plt.subplots()
    try:
        line = batched_goal_line(ax, bt)
        assert list(line.get_ydata()) == [bt["scaled_target_steps_per_s"]] * 2
        assert bt["scaled_target_steps_per_s"] != 2e5
        assert f"{bt['scaled_target']:.1f}×" in line.get_label()
    finally:
        plt.close(fig)


def test_daqp_call_updates_the_condensed_data_in_one_product() -> None:
    """DaqpMPC.call's update (CondensedQP.linear: one product with the stacked matrices, into preallocated
    buffers) gives the ``f`` and general-row bounds of their four-product definition, and solve() is call()
    then report()."""
    config = MPCConfig.paper()
    d = DaqpMPC(config)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x0, w = rng.uniform(-0.3, 0.3, 9), rng.uniform(-0.3, 0.3, 9)
        out = d.call(x0, w)
        qp = d.qp  # the data's definition, four products (CondensedQP.linear makes one, with L)
        f, rhs = qp.Fx @ x0 + qp.Fw @ w, qp.d - qp.Dx @ x0 - qp.Dw @ w
        nu = qp.H.shape[0]
        np.testing.assert_allclose(d._lin[:nu], f, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d._bu[nu:], rhs, rtol=1e-12, atol=1e-12)
        f1, rhs1 = qp.linear(x0, w)  # without buffers: the same numbers
        np.testing.assert_array_equal(f1, d._lin[:nu])
        np.testing.assert_array_equal(rhs1, d._bu[nu:])
        np.testing.assert_array_equal(d._bu[:nu], d.qp.ub)
        s = d.report(out)
        again = DaqpMPC(config, warm=False).solve(x0, w)
        assert s.ok and again.ok
        np.testing.assert_allclose(s.u0, again.u0, atol=1e-9)


def test_replay_times_the_call_not_the_report(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only a peer's ``call`` is inside the clock; building the benchmark's record (``report``) is not."""
    from fovmpc.bench import loop as lp
    from fovmpc.bench.qp import QPSolution

    now = [0]
    monkeypatch.setattr(lp.time, "perf_counter_ns", lambda: now[0])

    class Peer:
        def call(self, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
            now[0] += 7
            return x0[:3]

        def report(self, out: np.ndarray) -> QPSolution:
            now[0] += 1000
            return QPSolution(out, True, "ok", 1)

    r = lp.replay(Peer(), np.arange(36.0).reshape(4, 9), np.zeros((4, 9)))
    assert r.latency_ns.tolist() == [7] * 4
    assert r.u0.tolist() == [[0.0, 1.0, 2.0], [9.0, 10.0, 11.0], [18.0, 19.0, 20.0], [27.0, 28.0, 29.0]]


def test_percentile_over_turns_ignores_a_burst_in_one_turn() -> None:
    """Each turn's percentile, then their median: a burst that fills one turn moves that turn only."""
    from fovmpc.bench import loop as lp

    lat = np.concatenate([np.full(200, 1000), np.full(200, 9_000_000), np.arange(2000, 2200)]).astype(np.int64)
    assert lp.percentile_over_turns(lat, 99) == pytest.approx(np.percentile(np.arange(2000, 2200), 99) / 1e3)
    assert lp.percentile_over_turns(lat, 50, block=300) == pytest.approx(
        np.median([np.median(lat[:300]), np.median(lat[300:])]) / 1e3)
    with pytest.raises(ValueError, match="block"):
        lp.percentile_over_turns(lat, 99, block=0)


def test_interleaved_replays_make_the_plain_replays_calls() -> None:
    """Taking turns changes when each call runs, not what it computes: each solver's answers equal its
    plain replay's, and ours, from a fresh start, repeats the loop's applied inputs exactly."""
    from fovmpc.bench import loop as lp
    from fovmpc.solver import BarrierMPC

    config = MPCConfig.paper(warm_start="sensitivity")
    rec = lp.closed_loop(BarrierMPC(config), 60, 3)
    plain = lp.replay(DaqpMPC(config), rec.measured, rec.w_model)
    turns = lp.interleaved_replays(
        {"daqp": DaqpMPC(config), "ours": lp.ours_as_peer(BarrierMPC(config))}, rec.measured, rec.w_model,
        block=7,
    )
    assert np.array_equal(turns["daqp"].u0, plain.u0) and turns["daqp"].statuses == plain.statuses
    assert np.array_equal(turns["daqp"].iterations, plain.iterations)
    assert np.array_equal(turns["ours"].u0, rec.applied)
    assert turns["ours"].latency_ns.shape == (60,) and (turns["ours"].latency_ns > 0).all()
    with pytest.raises(ValueError, match="block"):
        lp.interleaved_replays({}, rec.measured, rec.w_model, block=0)
