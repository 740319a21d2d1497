import dataclasses

import numpy as np
import pytest

from fovmpc import FieldOfView, MPCConfig
from fovmpc.config import config_from_mapping


def test_defaults_are_table_one():
    cfg = MPCConfig.paper()
    assert cfg.dt == 0.1 and cfg.horizon == 10
    assert cfg.mu_x == 10.0 and cfg.mu_u == 0.6
    assert cfg.fov == FieldOfView(0.2, 0.2, 16.0, 19.0)
    np.testing.assert_array_equal(cfg.reference, [0, 0, 17])
    np.testing.assert_array_equal(cfg.u_min, [-5, -5, -5])
    np.testing.assert_array_equal(cfg.u_max, [5, 5, 7])
    assert cfg.line_search == "feasible" and cfg.restart


@pytest.mark.parametrize(
    "kwargs, field, shown",
    [
        (dict(dt=0.0), "dt", "0.0"),
        (dict(dt=-0.1), "dt", "-0.1"),
        (dict(horizon=0), "horizon", "0"),
        (dict(horizon=2.5), "horizon", "2.5"),
        (dict(mu_x=0.0), "mu_x", "0.0"),
        (dict(mu_u=-1.0), "mu_u", "-1.0"),
        (dict(Q=-np.eye(9)), "Q", "positive definite"),
        (dict(Q=np.eye(9) + np.triu(np.ones((9, 9)), 1)), "Q", "symmetric"),
        (dict(Q=np.eye(8)), "Q", "(8, 8)"),
        (dict(R=np.zeros((3, 3))), "R", "positive definite"),
        (dict(u_min=(5, -5, -5)), "u_min", "[5.0, -5.0, -5.0]"),
        (dict(u_min=(-5, -5)), "u_min", "(2,)"),
        (dict(reference=(0, 0, 30)), "reference", "30.0"),
        (dict(reference=(3.5, 0, 17)), "reference", "3.5"),
        (dict(tol=-1.0), "tol", "-1.0"),
        (dict(line_search="exact"), "line_search", "exact"),
        (dict(alpha=0.7), "alpha", "0.7"),
        (dict(beta=1.0), "beta", "1.0"),
        (dict(reference=(0, float("nan"), 17)), "reference", "nan"),
    ],
)
def test_invalid_config_names_field_and_value(kwargs, field, shown):
    with pytest.raises(ValueError) as exc:
        MPCConfig(**kwargs)
    msg = str(exc.value)
    assert f"MPCConfig.{field}" in msg and shown in msg


@pytest.mark.parametrize(
    "kwargs, field, shown",
    [
        (dict(tan_half_x=0.0), "tan_half_x", "0.0"),
        (dict(tan_half_y=-0.2), "tan_half_y", "-0.2"),
        (dict(z_min=19.0, z_max=16.0), "z_min", "19.0"),
        (dict(z_min=17.0, z_max=17.0), "z_min", "17.0"),
    ],
)
def test_invalid_fov_names_field_and_value(kwargs, field, shown):
    with pytest.raises(ValueError) as exc:
        FieldOfView(**kwargs)
    assert f"FieldOfView.{field}" in str(exc.value) and shown in str(exc.value)


def test_replace_validates_again():
    cfg = MPCConfig()
    assert dataclasses.replace(cfg, horizon=20).horizon == 20
    with pytest.raises(ValueError, match="MPCConfig.horizon"):
        dataclasses.replace(cfg, horizon=-3)
    with pytest.raises(ValueError, match="FieldOfView.z_max"):
        dataclasses.replace(cfg.fov, z_max=float("inf"))


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        MPCConfig().dt = 0.2  # type: ignore[misc]
    assert not MPCConfig().Q.flags.writeable


def test_vector_weights_mean_diagonal():
    cfg = MPCConfig(Q=np.arange(1, 10), R=(1, 2, 3))
    np.testing.assert_array_equal(cfg.Q, np.diag(np.arange(1, 10)))
    np.testing.assert_array_equal(cfg.R, np.diag([1, 2, 3]))


def test_from_mapping_rejects_unknown_keys():
    with pytest.raises(ValueError, match="unknown key.*'horizn'"):
        config_from_mapping(MPCConfig, {"horizn": 5}, "controller")
    with pytest.raises(ValueError, match="controller.fov: unknown key.*'zmax'"):
        config_from_mapping(MPCConfig, {"fov": {"zmax": 5}}, "controller")
    cfg = config_from_mapping(MPCConfig, {"horizon": 5, "fov": {"z_max": 20.0}}, "controller")
    assert cfg.horizon == 5 and cfg.fov.z_max == 20.0


def test_to_dict_round_trip():
    cfg = MPCConfig(horizon=7, line_search="paper", fov=FieldOfView(z_max=21.0))
    again = config_from_mapping(MPCConfig, cfg.to_dict(), "cfg")
    assert again.to_dict() == cfg.to_dict()


def test_fov_margin_is_distance_to_nearest_face():
    fov = FieldOfView()
    assert fov.margin([0, 0, 17]) == pytest.approx(1.0)  # nearest face: z_min at 16
    # on the x face at z = 18: x = 3.6; 0.1 m inward along x is 0.1·cos(atan 0.2) from the plane
    assert fov.margin([3.5, 0, 18]) == pytest.approx(0.1 / np.sqrt(1 + 0.04))
    assert fov.margin([0, 0, 19.5]) == pytest.approx(-0.5)
    assert fov.contains([0, 0, 17]) and not fov.contains([0, 0, 15])


@pytest.mark.parametrize(("field", "value", "limit"), [("dt", 1e300, "at most 10 s"), ("horizon", 100000, "at most 1000"),
                                                       ("mu_x", 1e300, "at most 1e+06"), ("mu_u", 1e7, "at most 1e+06")])
def test_sizes_are_bounded_with_the_limit_in_the_message(field: str, value: float, limit: str) -> None:
    import re

    with pytest.raises(ValueError, match=re.escape(f"MPCConfig.{field} must be {limit}")):
        MPCConfig(**{field: value})


def test_a_hair_wide_input_box_is_refused() -> None:
    with pytest.raises(ValueError, match="by at least 0.001"):
        MPCConfig(u_min=(-5.0, -5.0, -5.0), u_max=(-5.0 + 1e-12, 5.0, 7.0))


def test_control_with_a_dict_names_the_argument() -> None:
    from fovmpc.solver import BarrierMPC

    with pytest.raises(ValueError, match="x0 must be an array of 9 numbers"):
        BarrierMPC(MPCConfig()).control({"a": 1})  # type: ignore[arg-type]
