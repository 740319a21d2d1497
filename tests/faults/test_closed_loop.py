"""The issue's closed-loop checks: linear plant, Fig. 5 sensors, 40 s, one sensor fault each.

Each run is a real closed loop (plant, sensors, Kalman filter, gates, MPC); the fault is injected into the
readings of the healthy sensors (:mod:`fovmpc.sensors.faults`) away from the scenario's pushes.
"""

from __future__ import annotations

import pytest

from fovmpc.sensors.faults import SensorFault

from ._loop import fig5, run

AT = 10.0  # s, away from the pushes at 20 s and 40 s

CASES = {
    "fix 1e6 m off": (SensorFault("offset-fix", AT, 0.0, 1e6), "innovation"),
    "fix x1000 (units)": (SensorFault("scale-fix", AT, 0.0, 1000.0), "innovation"),
    "fix 5 m off, tiny covariance": (SensorFault("tight-fix", AT, 0.0, 5.0), "innovation"),
    "IMU spike 1000 m/s2": (SensorFault("spike-imu", AT, 0.0, 1000.0), "range"),
    "IMU stuck at zero 0.5 s": (SensorFault("stuck-imu", AT, 0.5, 0.0), "stuck"),
}


@pytest.fixture(scope="module")
def scenario():  # type: ignore[no-untyped-def]
    return fig5(40.0)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_a_single_bad_reading_costs_no_step_outside(scenario, case: str) -> None:  # type: ignore[no-untyped-def]
    fault, reason = CASES[case]
    r = run(scenario, (fault,))
    assert r["outside"] == 0, r
    refused = r["fix_refused"] if fault.kind.endswith("-fix") else r["imu_refused"]
    assert refused.get(reason, 0) >= 1, r
    assert r["reacquisitions"] == 0, r


@pytest.mark.slow
def test_without_the_gates_the_same_fault_takes_it_out(scenario) -> None:  # type: ignore[no-untyped-def]
    """The check above can fail: with the gates off, a confident 5 m lie leaves the field of view."""
    import dataclasses

    from fovmpc.estimation.gates import GateConfig

    sc = dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller, gates=GateConfig(enabled=False)))
    r = run(sc, (CASES["fix 5 m off, tiny covariance"][0],))
    assert r["outside"] > 0, r


@pytest.mark.slow
def test_stale_fixes_are_refused_and_the_loop_holds(scenario) -> None:  # type: ignore[no-untyped-def]
    r = run(scenario, (SensorFault("stale-fix", AT, 1.0, 0.5),))  # fixes 0.5 s old for 1 s
    assert r["fix_refused"].get("stale", 0) == 100, r
    assert r["outside"] == 0, r


@pytest.mark.slow
def test_a_5s_fix_loss_ends_inside_braked(scenario) -> None:  # type: ignore[no-untyped-def]
    """Issue 11: a 5 s loss of every fix ends inside the field of view, in the braking safe behaviour (issue
    12: the MPC flies the prediction with shrunken faces, then brakes to zero estimated velocity and holds)."""
    from fovmpc.controller import Regime

    r = run(scenario, (SensorFault("drop-fix", AT, 5.0),), probe=AT + 5.0)
    end = r["probe"]
    assert r["outside"] == 0, r
    assert end["regime"] is Regime.BRAKING, r
    assert end["margin"] > 0.3 and end["speed"] < 0.1 and end["estimated_speed"] < 0.02, r
