

def test_a_team_above_a_driving_robot_keeps_apart_with_rows_on_the_moving_reference() -> None:
    """swarm_robot on the linear plant for 4 s, the pushes moved closer: the vehicles' references turn with
    the robot's camera; two thrown at each other keep d_min, nobody leaves the (moving) view, and the rows
    were built (against the moving reference's stage positions)."""
    team = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "swarm_robot.toml",
                         {"plant": "linear", "duration": 4.0})
    assert isinstance(team, TeamScenario) and team.base.robot is not None
    import dataclasses

    from fovmpc.world.spec import PushSpec

    vs = list(team.vehicles)
    vs[0] = dataclasses.replace(vs[0], pushes=(PushSpec(time=1.0, delta_v=[0.0, -2.5, 0.0]),))
    vs[1] = dataclasses.replace(vs[1], pushes=(PushSpec(time=1.0, delta_v=[0.0, 2.5, 0.0]),))
    vs[2] = dataclasses.replace(vs[2], pushes=())
    log = run_team(dataclasses.replace(team, vehicles=tuple(vs)))
    s = log.summary()
    assert s["separation_violation_steps"] == 0 and s["violation_steps"] == 0
    assert log.rows[:, :2].max() == 1  # a and b had rows for each other
    assert s["min_separation_m"] < 2.3  # and came closer than at rest (2.6 m)
    ref = log.logs[0].reference_position
    assert np.ptp(ref[:, 0]) > 1.0  # the reference moved with the robot
    assert all(v["tracking_rms_m"] < 0.5 for v in s["vehicles"])


def test_a_team_refuses_a_random_drive(tmp_path: Path) -> None:
    text = SWAP.format(duration=5.0, extra="") + '[robot]\npath = "random_drive"\n'
    with pytest.raises(ScenarioError, match="robot.path: a team shares one robot") as e:
        load_scenario(_write(tmp_path, text))
    assert "\n" not in str(e.value)
