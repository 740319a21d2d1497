"""The simulator node's world is the offline world: same builder, seeds, disturbances, sensors and pushes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from fovmpc.realtime.sim_node import SimNode, build_sim_world  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, ScenarioError, load_scenario  # noqa: E402
from fovmpc.vehicle.base import GRAVITY, AttitudeCommand  # noqa: E402
from fovmpc.world.build import build_world  # noqa: E402

HOVER = AttitudeCommand(0.0, 0.0, 0.0, GRAVITY)


@pytest.mark.parametrize("name, pushes", [
    ("rotorpy_push.toml", [{"time": 0.2, "face": "+x", "margin": 0.07, "speed": 0.09, "duration": 0.3}]),
    ("rotorpy_gusts.toml", [{"time": 0.3, "delta_v": [0.5, 0.0, 0.0]}]),
])
def test_realtime_world_steps_exactly_like_the_offline_one(name: str, pushes: list) -> None:
    """With the offline physics step, the node's world gives the same states, fixes and IMU samples, hand
    pushes, impulses and gusts included."""
    sc = load_scenario(SCENARIO_DIR / name, {"duration": 1.0, "pushes": pushes,
                                             "noise": {"position_std": 0.01},
                                             "realtime": {"physics_dt": 0.002, "rate_hz": 100.0}})
    offline = build_world(sc.world, sc.controller, sc.seed)
    online = build_sim_world(sc)
    dt = 0.01
    moved = False
    for k in range(80):
        a = offline.begin_step(k * dt, dt)
        b = online.begin_step(k * dt, dt)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        (fa, ia), (fb, ib) = offline.sense(a), online.sense(b)
        np.testing.assert_array_equal(fa.position, fb.position)
        np.testing.assert_array_equal(ia.specific_force, ib.specific_force)
        offline.plant.step(HOVER, dt)
        online.plant.step(HOVER, dt)
        moved |= bool(np.abs(a.velocity).max() > 0.05)
    assert moved  # the push acted


def test_node_takes_the_scenario_rate_and_fov() -> None:
    sc = load_scenario(SCENARIO_DIR / "hil.toml", {"realtime": {"rate_hz": 50.0}})
    node = SimNode("memq://", sc)
    assert node.period_ns == 20_000_000 and node.fov == sc.mpc.fov
    with pytest.raises(ValueError, match="Scenario"):
        SimNode("memq://", object())  # type: ignore[arg-type]


def test_realtime_table_is_validated(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "s.toml"
    p.write_text('plant = "rotorpy"\n[realtime]\nphysics_dt = 0.02\n')
    with pytest.raises(ScenarioError, match=r"s.toml:3: realtime.physics_dt must be ≤"):
        load_scenario(p)
    p.write_text('[realtime]\nrate = 3\n')
    with pytest.raises(ScenarioError, match="realtime: unknown key"):
        load_scenario(p)
