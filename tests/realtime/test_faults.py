"""``--fault SPEC`` parsing and the sensor faults it names."""

from __future__ import annotations

import numpy as np
import pytest

from fovmpc.realtime.faults import parse_faults
from fovmpc.sensors.base import ImuReading, PositionFix
from fovmpc.sensors.faults import SensorFault, apply_fix_faults, apply_imu_faults


def test_the_issue_example_parses() -> None:
    plan = parse_faults("kill-sim@5,nan-fix@8:1,spoof-cmd@10:2,drop-fix@12:5,flood-fix@15:1")
    assert [f.kind for f in plan.sensor] == ["nan-fix", "drop-fix"]
    assert [(f.kind, f.start, f.duration) for f in plan.bus] == [("kill-sim", 5, 0), ("spoof-cmd", 10, 2),
                                                                  ("flood-fix", 15, 1)]
    assert plan.sensor_spec == "nan-fix@8:1,drop-fix@12:5"
    assert plan.text == "kill-sim@5,nan-fix@8:1,spoof-cmd@10:2,drop-fix@12:5,flood-fix@15:1"
    assert parse_faults("offset-fix@3=2.5").sensor[0].value == 2.5
    assert parse_faults("").sensor == () and parse_faults("").bus == ()


@pytest.mark.parametrize(("spec", "msg"), [("boom@1", "unknown kind 'boom'"), ("nan-fix", "KIND@START"),
                                           ("nan-fix@x", "the start"), ("nan-fix@1:-2", "the duration"),
                                           ("nan-fix@1e9", r"\[0, 3600\]"), ("nan-fix@1=inf", "finite"),
                                           (",".join(["drop-fix@1"] * 40), "at most 32")])
def test_bad_specs_are_one_line_errors(spec: str, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        parse_faults(spec)


def test_sensor_faults_act_only_in_their_window() -> None:
    fix = PositionFix(1.0, np.array([0.0, 0.0, 17.0]))
    faults = (SensorFault("offset-fix", 1.0, 0.5, 2.0), SensorFault("drop-fix", 2.0, 0.1))
    assert apply_fix_faults(fix, 0.99, 0.01, faults) is fix
    assert apply_fix_faults(fix, 1.2, 0.01, faults).position[0] == 2.0
    assert apply_fix_faults(fix, 2.05, 0.01, faults) is None
    tight = apply_fix_faults(fix, 1.0, 0.01, (SensorFault("tight-fix", 1.0),))
    np.testing.assert_array_equal(tight.covariance, 1e-6 * np.eye(3))
    assert apply_fix_faults(fix, 1.01, 0.01, (SensorFault("tight-fix", 1.0),)) is fix  # one reading only
    imu = ImuReading(1.0, np.array([0.0, 0.0, 9.81]), np.zeros(3), np.zeros(3))
    assert apply_imu_faults(imu, 1.0, 0.01, (SensorFault("spike-imu", 1.0),)).specific_force[2] == pytest.approx(1009.81)
    np.testing.assert_array_equal(apply_imu_faults(imu, 1.3, 0.01, (SensorFault("stuck-imu", 1.0, 0.5),)).specific_force,
                                  np.zeros(3))
    with pytest.raises(ValueError, match="SensorFault.kind"):
        SensorFault("melt-imu", 1.0)


def test_robot_faults_act_only_in_their_window_and_parse() -> None:
    from fovmpc.realtime import messages as m
    from fovmpc.sensors.base import RobotReading
    from fovmpc.sensors.faults import apply_robot_faults

    plan = parse_faults("drop-robot@8:2,nan-robot@5:0.5,jump-robot@6,cut-plan@7:1=4,back-robot@10.5")
    assert {f.kind for f in plan.sensor} == {"drop-robot", "nan-robot", "jump-robot", "cut-plan", "back-robot"}
    assert not plan.bus and "cut-plan@7:1=4" in plan.sensor_spec
    r = RobotReading(5.2, np.array([1.0, 2.0, 0.0]), 0.3, 1.0, 0.1, plan_headings=np.zeros(10),
                     plan_accelerations=np.zeros((10, 3)))
    f = plan.sensor
    assert apply_robot_faults(r, 4.99, 0.01, f) is r
    assert m.check_message(m.CHANNEL_ROBOT, m.robot_to_lcm(apply_robot_faults(r, 5.2, 0.01, f))) == "non-finite"
    assert apply_robot_faults(r, 6.0, 0.01, f).heading == pytest.approx(1.3)
    assert apply_robot_faults(r, 6.01, 0.01, f) is r  # one reading only
    cut = apply_robot_faults(r, 7.5, 0.01, f)
    assert cut.plan_headings.shape == (4,) and cut.plan_accelerations.shape == (4, 3)
    assert apply_robot_faults(r, 10.5, 0.01, f).time == pytest.approx(5.2 - 0.3)
    assert apply_robot_faults(r, 9.5, 0.01, f) is None
    with pytest.raises(ValueError, match="cut-plan"):
        SensorFault("cut-plan", 1.0, value=2.5)
