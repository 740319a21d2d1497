"""Node settings from TOML: the controller's [controller] table; the simulator reads scenario files."""

from __future__ import annotations

import pytest

from fovmpc.realtime.settings import controller_config_from_text, read_text


def test_controller_table() -> None:
    cfg = controller_config_from_text("[controller]\nfix_timeout_s = 0.5\n[controller.mpc]\nmu_x = 20.0\n")
    assert cfg.fix_timeout_s == 0.5 and cfg.mpc.mu_x == 20.0
    assert controller_config_from_text("").rate_hz == 100.0
    assert controller_config_from_text("[realtime]\nrate_hz = 50.0\n").rate_hz == 100.0  # not its business
    with pytest.raises(ValueError, match="x.toml.*bogus"):
        controller_config_from_text("[controller]\nbogus = 1\n", "x.toml")
    with pytest.raises(ValueError, match="x.toml.*TOML"):
        controller_config_from_text("[controller\n", "x.toml")


def test_missing_file_is_named(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        read_text(tmp_path / "nope.toml")
