"""Scenario files: Table I base, field-by-field overrides, clear one-line errors with file and line."""

import textwrap

import numpy as np
import pytest

from fovmpc.runs.scenario import SCENARIO_DIR, ScenarioError, load_scenario


def _write(tmp_path, text: str):
    p = tmp_path / "s.toml"
    p.write_text(textwrap.dedent(text))
    return p


def test_shipped_scenarios_load():
    names = sorted(p.name for p in SCENARIO_DIR.glob("*.toml"))
    assert {"fig2_montecarlo.toml", "fig3_simulation.toml", "fig4_push.toml", "fig5_noisy.toml"} <= set(names)
    for name in names:
        sc = load_scenario(SCENARIO_DIR / name)
        assert sc.steps > 0


def test_defaults_are_table_one(tmp_path):
    sc = load_scenario(_write(tmp_path, 'name = "x"\n'))
    assert sc.mpc.horizon == 10 and sc.mpc.dt == 0.1 and sc.mpc.mu_x == 10.0
    np.testing.assert_array_equal(sc.initial_position(), [0, 0, 17])
    assert sc.plant == "linear" and sc.control_period == pytest.approx(0.01)


def test_overrides_field_by_field(tmp_path):
    p = _write(tmp_path, """
        plant = "model"
        [controller.mpc]
        horizon = 15
        [controller.mpc.fov]
        z_max = 20.0
        """)
    sc = load_scenario(p, {"controller": {"mpc": {"mu_u": 1.5}}, "seed": 9})
    assert sc.mpc.horizon == 15 and sc.mpc.fov.z_max == 20.0 and sc.mpc.mu_u == 1.5 and sc.seed == 9
    assert sc.mpc.fov.z_min == 16.0  # untouched fields keep Table I
    assert sc.control_period == sc.mpc.dt


@pytest.mark.parametrize(
    "text, line, needle",
    [
        ('name = "x"\nduraton = 5\n', 2, "unknown key(s) 'duraton'"),
        ('name = "x"\n[noise]\nposition_sd = 0.2\n', 3, "noise: unknown key(s) 'position_sd'"),
        ('[controller]\n[controller.mpc]\nhorizn = 3\n', 3, "unknown key(s) 'horizn'"),
        ('duration = -5.0\n', 1, "duration must be positive, got -5.0"),
        ('[controller.mpc]\nhorizon = 0\n', 2, "horizon must be a positive integer, got 0"),
        ('[[pushes]]\ntime = 5.0\nface = "+x"\nmargin = -0.1\n', 4, "margin must be positive"),
        ('[[pushes]]\ntime = 5.0\nface = "+w"\nmargin = 0.1\n', 3, "face must be one of"),
        ('plant = "gazebo"\n', 1, "plant must be one of model, linear, rotorpy, got 'gazebo'"),
        ('[initial]\nposition = [0.0, 0.0, 30.0]\n', 2, "initial.position must be inside the field of view"),
        ('duration = 10.0\n[[pushes]]\ntime = 20.0\ndelta_v = [1.0, 0.0, 0.0]\n', 3, "within the duration"),
        ('[rotorpy]\nphysics_dt = 0.0\n', 2, "rotorpy.physics_dt must be positive, got 0.0"),
        ('[rotorpy]\nphysics_dt = 0.5\n', 2, "rotorpy.physics_dt must be ≤ 0.1 s"),
        ('[rotorpy]\ninitial_step = "rk4"\n', 2, "rotorpy.initial_step must be one of 'physics', 'auto', got 'rk4'"),
        ('[rotorpy]\nphysics_step = 0.002\n', 2, "rotorpy: unknown key(s) 'physics_step'"),
        ('[rotorpy]\nmethod = "LSODA"\n', 2, "rotorpy.method must be one of 'RK23', 'RK45', 'DOP853', got 'LSODA'"),
    ],
)
def test_bad_files_give_one_line_with_file_line_field_value(tmp_path, text, line, needle):
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}:{line}: "), msg
    assert needle in msg


def test_not_toml(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "name = \n"))


def test_arms_switch_line_search_and_restart():
    sc = load_scenario(SCENARIO_DIR / "fig2_montecarlo.toml")
    a = sc.with_arm("paper_no_restart")
    assert a.mpc.line_search == "paper" and not a.mpc.restart
    b = sc.with_arm("feasible_restart")
    assert b.mpc.line_search == "feasible" and b.mpc.restart and b.mpc.recovery == "plan"
    c = sc.with_arm("feasible_restart_recovery")
    assert c.mpc.line_search == "feasible" and c.mpc.restart and c.mpc.recovery == "phase1"


@pytest.mark.parametrize(("text", "msg"), [
    ('name = "../../x"', "name must be a plain name"),
    ('name = "/etc"', "name must be a plain name"),
    ("duration = true", "duration must be a number of seconds"),
    ("duration = 1e12", r"duration must be at most 10000 s \(1000000 control steps"),
    ("[controller]\nrate_hz = 1e-9", r"rate_hz must be in \[0.1, 10000\] Hz"),
    ("pushes = 5", r"pushes must be an array of tables"),
])
def test_bad_scenario_values_are_one_line_errors(tmp_path, text: str, msg: str) -> None:
    with pytest.raises(ScenarioError, match=msg) as exc:
        load_scenario(_write(tmp_path, text))
    assert "\n" not in str(exc.value)


def test_a_fifo_is_refused_not_read(tmp_path) -> None:
    import os

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        load_scenario(fifo)



def test_build_world_passes_what_the_world_uses_of_the_controller() -> None:
    """Scenario.build_world hands the world the MPC config, the controller's g and the plan predictor."""
    from fovmpc.vehicle.base import AttitudeCommand

    sc = load_scenario(SCENARIO_DIR / "robot_turn.toml").with_world(plant="linear")
    for predictor, plan in (("plan", True), ("odometry", False)):
        w = sc.with_predictor(predictor).build_world()
        assert w.fov is sc.mpc.fov
        assert (w.robot_reading().plan_headings is not None) is plan
    lin = load_scenario(SCENARIO_DIR / "fig5_noisy.toml", {"controller": {"attitude": {"g": 9.5}}})
    plant = lin.build_world(seed=1).plant
    v0 = plant.state().velocity
    plant.step(AttitudeCommand(roll=0.0, pitch=0.0, yaw_rate=0.0, thrust_acc=9.5), 0.1)  # hover at this g
    assert abs(plant.state().velocity[2] - v0[2]) < 1e-12  # (x carries the scenario's disturbance)


@pytest.mark.parametrize(
    "text, field",
    [
        ("seed = 99999999999999999999999999\n", "seed"),  # too large for the run record's 64-bit seed
        ("seed = 9223372036854775808\n", "seed"),  # 2^63
        ("duration = 0.004\n", "duration"),  # rounds to zero control steps of 10 ms
        ("[noise]\nposition_std = 1e300\n", "noise.position_std"),  # its square overflows the covariance
        ("[noise]\naccel_std = 1e200\n", "noise.accel_std"),
        ("[controller.kalman]\nposition_std = 1e300\n", "KalmanConfig.position_std"),
        ("[robot]\npath = \"line\"\n[robot.odometry]\nspeed_std = 1e250\n", "robot.odometry.speed_std"),
    ],
)
def test_values_out_of_range_are_one_line_errors_naming_the_field(tmp_path, text: str, field: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nplant = "linear"\n' + ("duration = 1.0\n" if "duration" not in text else "")
                    + text)
    with pytest.raises(ValueError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert field in msg and "\n" not in msg, msg


def test_the_largest_seed_is_accepted_and_recorded(tmp_path) -> None:
    from fovmpc.runs.loop import run_scenario

    path = tmp_path / "big.toml"
    path.write_text('name = "big"\nplant = "linear"\nduration = 0.05\nseed = 9223372036854775807\n')
    log = run_scenario(load_scenario(path))
    saved = log.save(tmp_path / "run.npz")
    from fovmpc.runs.log import RunLog

    assert RunLog.load(saved).info.seed == 2**63 - 1


@pytest.mark.parametrize("args", [["--seed", "99999999999999999999999999"], ["--duration", "0.001"]])
def test_fovmpc_run_says_it_in_one_line(tmp_path, args: list[str]) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "fovmpc", "run", str(SCENARIO_DIR / "rotorpy_gusts.toml"), *args,
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and ("seed" in lines[0] or "duration" in lines[0]), proc.stderr


def test_with_duration_keeps_the_pushes_that_happen_in_the_shorter_run() -> None:
    """``fovmpc hil --duration 10`` of a 40 s scenario with pushes at 5, 17 and 29 s flies the first push only
    (the others would end after the run); a duration below one control period is still an error."""
    sc = load_scenario(SCENARIO_DIR / "rotorpy_push.toml")
    assert [p.time for p in sc.pushes] == [5.0, 17.0, 29.0]
    short = sc.with_duration(10.0)
    assert short.duration == 10.0 and [p.time for p in short.pushes] == [5.0]
    assert short.world.plant == sc.world.plant and short.controller == sc.controller
    assert sc.with_duration(sc.duration).pushes == sc.pushes
    with pytest.raises(ValueError, match="duration"):
        sc.with_duration(1e-4)
