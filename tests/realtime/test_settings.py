"""Node settings from TOML: the [hil] table, scenario files, the controller's [controller] table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fovmpc.realtime.settings import (
    SimConfig,
    controller_config_from_text,
    sim_config_from_scenario,
    sim_config_from_text,
)
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario


def test_defaults_round_trip_through_toml() -> None:
    cfg = SimConfig(pushes=[(2.0, 0.5, 0.0, 0.0)], dropouts=[(1.0, 1.5)], wind=(1.0, 0.0, 0.0))
    back = sim_config_from_text(cfg.to_toml())
    assert back.to_dict() == cfg.to_dict()


def test_empty_hil_table_gives_the_defaults() -> None:
    assert sim_config_from_text("[hil]\n").to_dict() == SimConfig().to_dict()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[hil]\nphysics_dt = 0.02\n", "physics_dt"),
        ("[hil]\nspeed = 3\n", "unknown key"),
        ("[hil]\nposition_rate_hz = 200.0\n", "position_rate_hz"),
        ("[hil]\ndropouts = [[2.0, 1.0]]\n", "dropouts"),
        ("[hil]\npushes = [[1.0, 0.5]]\n", "pushes"),
        ("[hil]\n[initial]\nposition = [0, 0, 17]\n", "only"),
        ("[hil\n", "TOML"),
        ("[hil]\nseed = -1\n", "seed"),
    ],
)
def test_bad_hil_tables_are_rejected(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        sim_config_from_text(text, "f.toml")


def test_a_scenario_file_configures_the_simulator() -> None:
    path = SCENARIO_DIR / "fig5_noisy.toml"
    sc = load_scenario(path)
    cfg = sim_config_from_text(path.read_text(), str(path))
    assert cfg.position_std == sc.noise.position_std
    np.testing.assert_array_equal(cfg.constant_accel, sc.disturbance.constant_accel)
    assert [p[0] for p in cfg.pushes] == [p.time for p in sc.pushes]
    assert cfg.seed == sc.seed
    np.testing.assert_array_equal(cfg.initial_position, sc.initial_position())


def test_hand_pushes_are_refused() -> None:
    path = SCENARIO_DIR / "fig4_push.toml"
    sc = load_scenario(path)
    if all(p.face is None for p in sc.pushes):
        pytest.skip("fig4 has no hand push")
    with pytest.raises(ValueError, match="delta_v"):
        sim_config_from_scenario(sc)


def test_unknown_scenario_keys_name_the_file() -> None:
    with pytest.raises(ValueError, match="f.toml"):
        sim_config_from_text("plnat = 'rotorpy'\n", "f.toml")


def test_controller_table() -> None:
    cfg = controller_config_from_text("[controller]\nfix_timeout_s = 0.5\n[controller.mpc]\nmu_x = 20.0\n")
    assert cfg.fix_timeout_s == 0.5 and cfg.mpc.mu_x == 20.0
    assert controller_config_from_text("").rate_hz == 100.0
    assert controller_config_from_text("[hil]\nseed = 1\n").rate_hz == 100.0  # other tables are not its business
    with pytest.raises(ValueError, match="x.toml.*bogus"):
        controller_config_from_text("[controller]\nbogus = 1\n", "x.toml")


def test_every_shipped_scenario_parses_for_the_controller() -> None:
    for path in sorted(Path(SCENARIO_DIR).glob("*.toml")):
        controller_config_from_text(path.read_text(), str(path))
