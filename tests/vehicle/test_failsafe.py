"""The bridge's offboard-loss failsafe: timeout → braking hover → descent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fovmpc.vehicle.attitude import attitude_to_acceleration
from fovmpc.vehicle.base import GRAVITY
from fovmpc.vehicle.failsafe import Failsafe, FailsafeConfig, FailsafeState


def test_states_follow_the_time_without_commands() -> None:
    fs = Failsafe()
    assert fs.state(0.05) == FailsafeState.FRESH
    assert fs.state(0.1 + 1e-9) == FailsafeState.BRAKE
    assert fs.state(2.0) == FailsafeState.BRAKE
    assert fs.state(2.5) == FailsafeState.DESCEND
    assert fs.state(math.inf) == FailsafeState.DESCEND


@pytest.mark.parametrize("yaw", [0.0, 1.0])
def test_braking_opposes_the_velocity_and_descent_sinks(yaw: float) -> None:
    fs = Failsafe()
    v = np.array([1.0, -0.5, 0.2])
    c = fs.command(FailsafeState.BRAKE, v, yaw)
    a = attitude_to_acceleration(c.roll, c.pitch, yaw, c.thrust_acc, GRAVITY)
    np.testing.assert_allclose(a, -1.5 * v, atol=1e-9)
    assert c.yaw_rate == 0.0
    hover = fs.command(FailsafeState.DESCEND, np.array([0.0, 0.0, -0.5]), yaw)  # sinking at the descent rate
    np.testing.assert_allclose(attitude_to_acceleration(hover.roll, hover.pitch, yaw, hover.thrust_acc, GRAVITY),
                               0.0, atol=1e-9)
    fast = fs.command(FailsafeState.BRAKE, np.array([10.0, 0.0, 0.0]), yaw)
    assert attitude_to_acceleration(fast.roll, fast.pitch, yaw, fast.thrust_acc, GRAVITY)[0] == pytest.approx(-3.0)


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="FailsafeConfig.descend_after_s must exceed"):
        FailsafeConfig(timeout_s=1.0, descend_after_s=0.5)
    with pytest.raises(ValueError, match="FailsafeConfig.gain"):
        FailsafeConfig(gain=0.0)
