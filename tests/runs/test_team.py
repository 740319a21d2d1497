"""Team scenarios (``fovmpc.runs.team``, ``[[vehicles]]`` files): parsing and its one-line errors, a head-on
swap that keeps d_min and settles, stale plans, the summary's keys, ``fovmpc run`` on a team file, and a short
RotorPy team."""

from __future__ import annotations

import importlib.util
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fovmpc.cli import main
from fovmpc.controller import Controller, ControllerConfig
from fovmpc.runs.scenario import ScenarioError, TeamScenario, load_scenario
from fovmpc.runs.team import run_team
from fovmpc.sensors.base import PositionFix
from fovmpc.separation import SeparationConfig, SharedPlan

SWAP = """
name = "swap2"
plant = "linear"
duration = {duration}
seed = 3
[separation]
d_min = 0.6
{extra}
[[vehicles]]
name = "a"
reference = [1.5, 0.0, 17.0]
initial.position = [-1.5, 0.0, 17.0]
[[vehicles]]
name = "b"
reference = [-1.5, 0.0, 17.0]
initial.position = [1.5, 0.0, 17.0]
"""


def _write(tmp_path: Path, text: str, name: str = "team.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_a_team_file_loads_with_its_vehicles_seeds_and_separation(tmp_path: Path) -> None:
    team = load_scenario(_write(tmp_path, SWAP.format(duration=8.0, extra="latency_s = 0.02")))
    assert isinstance(team, TeamScenario)
    assert [v.name for v in team.vehicles] == ["a", "b"]
    assert team.separation.d_min == 0.6 and team.separation.latency_s == 0.02
    sc = team.vehicle_scenario(1)
    assert sc.seed == 4 and sc.name == "swap2:b"  # seed + vehicle index
    assert sc.mpc.reference.tolist() == [-1.5, 0.0, 17.0]
    assert sc.controller.separation is team.separation
    assert sc.initial_position().tolist() == [1.5, 0.0, 17.0]
    assert team.steps == 800
    # a command that flies one vehicle, given a team: one line, not a traceback; hasattr reads it as absent
    with pytest.raises(ValueError, match=r"swap2 is a team scenario \(\[\[vehicles\]\]\): `fovmpc run` runs it"):
        team.duration  # noqa: B018
    assert not hasattr(team, "world")


@pytest.mark.parametrize("text, match", [
    (SWAP.format(duration=5.0, extra="").replace('name = "b"', 'name = "b"\ncolour = "red"'),
     r"team.toml:\d+: vehicles\[1\]: unknown key\(s\) 'colour'"),
    (SWAP.format(duration=5.0, extra="").replace("d_min = 0.6", "d_min = 0.0"), "separation.d_min must be positive"),
    (SWAP.format(duration=5.0, extra="share_rate_hz = -1"), "separation.share_rate_hz must be positive"),
    (SWAP.format(duration=5.0, extra="neighbourhood = 3"), r"separation: unknown key\(s\) 'neighbourhood'"),
    (SWAP.format(duration=5.0, extra="").replace("[-1.5, 0.0, 17.0]\ninitial", "[1.2, 0.0, 17.0]\ninitial"),
     r"vehicles\[1\].reference must be at least separation.d_min"),
    (SWAP.format(duration=5.0, extra="").replace('name = "b"', 'name = "a"'), r"vehicles\[1\].name must be unique"),
    (SWAP.format(duration=5.0, extra="").replace("initial.position = [1.5, 0.0, 17.0]",
                                                   "initial.position = [9.0, 0.0, 17.0]"),
     r"vehicles\[1\].initial.position must be inside the field of view"),
    ("[initial]\nposition = [0.0, 0.0, 17.0]\n" + SWAP.format(duration=5.0, extra=""), "initial: give it per vehicle"),
    (SWAP.format(duration=5.0, extra="").replace('plant = "linear"', 'plant = "model"'), "plant must be 'linear' or"),
    (SWAP.format(duration=5.0, extra="") + '[[vehicles.pushes]]\ntime = 9.0\ndelta_v = [1.0, 0.0, 0.0]\n',
     r"vehicles\[1\].pushes\[0\].time must end within the duration"),
    (SWAP.format(duration=5.0, extra="").replace('reference = [1.5, 0.0, 17.0]\n', ''),
     r"vehicles\[0\] needs a name and a reference"),
])
def test_bad_team_files_are_one_line_errors(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ScenarioError, match=match) as e:
        load_scenario(_write(tmp_path, text))
    assert "\n" not in str(e.value)


def test_a_head_on_swap_keeps_d_min_and_both_reach_their_references(tmp_path: Path) -> None:
    """Two vehicles start at each other's reference, 3 m apart on one line: they pass side by side (the deadlock rule),
    never closer than d_min, and are at their references well before the end; the summary has the team's
    keys and each vehicle's own."""
    team = load_scenario(_write(tmp_path, SWAP.format(duration=8.0, extra="")))
    log = run_team(team)
    s = log.summary()
    assert s["separation_violation_steps"] == 0 and s["min_separation_m"] >= 0.6
    assert s["min_separation_m"] < 1.5  # they did come close: the rows acted
    assert s["violation_steps"] == 0 and s["deadlocks"] == 0
    assert s["max_settle_error_m"] < 0.3 and s["settle_from_s"] == 5.0
    assert set(s) >= {"min_separation_m", "separation_violation_steps", "deadlocks", "vehicles", "d_min_m"}
    assert [v["name"] for v in s["vehicles"]] == ["a", "b"]
    for v in s["vehicles"]:
        assert v["violation_steps"] == 0 and v["final_error_m"] < 0.1 and "tracking_rms_m" in v
    assert log.rows.max() == 1 and log.rows[-1].max() == 0  # rows while close, none at rest 3 m apart
    p = log.positions()
    k = int(np.argmin(log.min_distance()))
    assert p[k, 0, 1] * p[k, 1, 1] < 0.0 and abs(p[k, 0, 1]) > 0.1  # passed side by side, not face to face


def test_plans_older_than_stale_s_are_held_with_a_grown_buffer() -> None:
    """A neighbour 1 m away, d_min 0.6 m: its fresh plan leaves a half-gap of 0.5 m against a buffer of 0.3 m
    (not recovering); the same plan 2 s old is stale, its buffer grown to stale_sigma_max (0.3 + 0.5 > 0.5:
    recovering)."""
    sep = SeparationConfig(d_min=0.6, reach=2.5, stale_s=0.5, stale_growth_m_s=1.0, stale_sigma_max=0.5,
                           sigma_m=0.0)
    cfg = ControllerConfig(use_estimator=False, separation=sep)
    ref = np.asarray(cfg.mpc.reference, dtype=float)
    plan = np.tile(ref + [1.0, 0.0, 0.0], (cfg.mpc.horizon + 1, 1))
    found = []
    for made in (1.9, 0.0):
        ctrl = Controller(cfg, vehicle_id=0)
        ctrl.reset(ref, time=2.0)
        out = ctrl.step(2.0, PositionFix(2.0, ref), None, neighbours=[SharedPlan(1, made, 0.1, plan, 0.0)])
        found.append((out.separation_rows, out.separation_recovering))
    assert found == [(1, 0), (1, 1)]
    shared = ctrl.shared_plan
    assert shared.vehicle == 0 and shared.time == 2.0 and shared.positions.shape == (cfg.mpc.horizon + 1, 3)
    np.testing.assert_allclose(shared.positions[0], ref)
    with pytest.raises(ValueError, match="neighbours need ControllerConfig.separation"):
        Controller(ControllerConfig(use_estimator=False)).step(0.0, None, None, neighbours=[])


def test_a_late_link_still_keeps_d_min(tmp_path: Path) -> None:
    """Plans that arrive 0.6 s late (older than stale_s = 0.5 s on arrival): every neighbour is stale, held
    with a grown buffer; the pair still keeps d_min (more cautiously)."""
    team = load_scenario(_write(tmp_path, SWAP.format(duration=8.0, extra="latency_s = 0.6\nshare_rate_hz = 10.0")))
    s = run_team(team).summary()
    assert s["separation_violation_steps"] == 0 and s["violation_steps"] == 0


def test_fovmpc_run_on_a_team_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, SWAP.format(duration=3.0, extra=""))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "swap2" and summary["steps"] == 300
    assert {v["name"] for v in summary["vehicles"]} == {"a", "b"}
    assert (out / "a.npz").exists() and (out / "b.npz").exists() and (out / "team.png").stat().st_size > 1000
    assert "smallest separation" in capsys.readouterr().out
    gif = tmp_path / "team.gif"  # fovmpc animate of the team folder draws every vehicle
    assert main(["animate", str(out), "--out", str(gif), "--end", "0.5", "--no-progress"]) == 0
    assert gif.stat().st_size > 1000 and "5 frames" in capsys.readouterr().out
    (out / "b.npz").unlink()
    assert main(["animate", str(out), "--out", str(gif), "--no-progress"]) == 2
    assert "lacks the vehicle logs ['b.npz']" in capsys.readouterr().err
    bad = _write(tmp_path, SWAP.format(duration=3.0, extra="d_min = -1.0").replace("d_min = 0.6\n", ""), "bad.toml")
    assert main(["run", str(bad), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert "separation.d_min must be positive" in err and "\n" not in err


@pytest.mark.skipif(importlib.util.find_spec("rotorpy") is None, reason="RotorPy not installed")
def test_a_short_rotorpy_team() -> None:
    """The packaged swarm_swap on RotorPy for 2 s: four vehicles start their crossing, apart and inside."""
    team = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "swarm_swap.toml")
    assert isinstance(team, TeamScenario)
    s = run_team(team.with_duration(2.0)).summary()
    assert s["plant"] == "rotorpy" and s["vehicles_count"] == 4 and s["steps"] == 200
    assert s["separation_violation_steps"] == 0 and s["violation_steps"] == 0
    moved = [v["final_error_m"] for v in s["vehicles"]]
    assert max(moved) < 3.0  # all on their way from 3.6 m out


def _log(pos: np.ndarray, vel: np.ndarray, dt: float = 0.01) -> "RunLog":
    from fovmpc.config import FieldOfView
    from fovmpc.runs.log import RunInfo, RunLog

    k = pos.shape[0]
    z3, z9 = np.zeros((k, 3)), np.zeros((k, 9))
    return RunLog(time=np.arange(k) * dt, true_position=pos, true_velocity=vel, measured=z3, estimate_position=pos,
                  estimate_velocity=vel, mpc_state=z9, input=z3, command=np.zeros((k, 4)), disturbance_estimate=z3,
                  status=np.zeros(k, dtype=np.int64), iterations=np.ones(k, dtype=np.int64), solve_time_s=np.zeros(k),
                  barrier=np.zeros(k), fallback=np.zeros(k, dtype=bool), safe_mode=np.zeros(k, dtype=bool),
                  margin_m=np.ones(k), info=RunInfo(fov=FieldOfView(), control_dt=dt, model_dt=0.1, estimator=False,
                                                     plant="linear", scenario="t", seed=0))


def test_deadlocks_are_stuck_episodes_of_a_second_or_more() -> None:
    """A pair 0.8 m apart (within 2·d_min), both still and 1 m from their references: stuck. 1.5 s of it is
    one deadlock; a 0.5 s stop is not; moving or at the reference is not stuck."""
    from fovmpc.runs.team import TeamLog

    k = 600
    refs = np.array([[1.0, 0.0, 17.0], [-1.0, 0.0, 17.0]])
    pa = np.tile([0.4, 0.0, 17.0], (k, 1))
    pb = np.tile([-0.4, 0.0, 17.0], (k, 1))
    va, vb = np.zeros((k, 3)), np.zeros((k, 3))
    va[150:200, 0] = 0.5  # moving between two stops: 0–1.5 s stuck, 2–2.5 s stuck (too short), then ...
    va[250:, 0] = 0.5  # moving again
    log = TeamLog("t", ("a", "b"), (_log(pa, va), _log(pb, vb)), refs, 0.6, 0.0, np.zeros((k, 2), dtype=np.int64))
    s = log.summary()
    assert s["deadlock_steps"] == 200 and s["deadlocks"] == 1
    assert s["min_separation_m"] == pytest.approx(0.8) and s["separation_violation_steps"] == 0
    assert s["vehicles"][0]["settle_error_m"] == pytest.approx(0.6) and s["max_settle_error_m"] == pytest.approx(0.6)
    close = TeamLog("t", ("a", "b"), (_log(pa * [0.5, 1, 1], va), _log(pb * [0.5, 1, 1], vb)), refs, 0.6, 0.0,
                    np.zeros((k, 2), dtype=np.int64))
    assert close.summary()["separation_violation_steps"] == k  # 0.4 m apart throughout


def test_a_team_above_a_driving_robot_keeps_apart_with_rows_on_the_moving_reference() -> None:
    """swarm_robot on the linear plant for 4 s, the pushes moved closer: the vehicles' references turn with
    the robot's camera; two thrown at each other keep d_min, nobody leaves the (moving) view, and the rows
    were built (against the moving reference's stage positions)."""
    import dataclasses

    from fovmpc.world.spec import PushSpec

    team = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "swarm_robot.toml", {"plant": "linear"})
    assert isinstance(team, TeamScenario) and team.base.robot is not None
    team = team.with_duration(4.0)
    vs = list(team.vehicles)
    vs[0] = dataclasses.replace(vs[0], pushes=(PushSpec(time=1.0, delta_v=[0.0, -2.5, 0.0]),))
    vs[1] = dataclasses.replace(vs[1], pushes=(PushSpec(time=1.0, delta_v=[0.0, 2.5, 0.0]),))
    vs[2] = dataclasses.replace(vs[2], pushes=())
    log = run_team(dataclasses.replace(team, vehicles=tuple(vs)))
    s = log.summary()
    assert s["separation_violation_steps"] == 0 and s["violation_steps"] == 0
    assert log.rows[:, :2].max() >= 1  # a and b had rows
    assert s["min_separation_m"] < 2.3  # and came closer than at rest (2.6 m)
    ref = log.logs[0].reference_position
    assert np.linalg.norm(ref[-1] - ref[0]) > 0.5  # the reference moved with the robot
    assert all(v["tracking_rms_m"] < 0.5 for v in s["vehicles"])


def test_a_team_refuses_a_random_drive(tmp_path: Path) -> None:
    text = SWAP.format(duration=5.0, extra="") + '[robot]\npath = "random_drive"\n'
    with pytest.raises(ScenarioError, match="robot.path: a team shares one robot") as e:
        load_scenario(_write(tmp_path, text))
    assert "\n" not in str(e.value)
