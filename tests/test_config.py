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


def test_paper_is_table_one_and_eq5_exactly() -> None:
    """``MPCConfig.paper()``: Table I, the paper's barrier (not the recentred one), Q = diag(1, 1, 0.1) per
    axis and R = I (docs/design.md §1), and its objective is Eq. (5) written out term by term."""
    from fovmpc.solver import BarrierMPC
    from fovmpc.solver.results import Guess

    cfg = MPCConfig.paper()
    assert cfg.barrier == "paper"
    np.testing.assert_array_equal(cfg.Q, np.diag(np.tile([1.0, 1.0, 0.1], 3)))
    np.testing.assert_array_equal(cfg.R, np.eye(3))
    rng = np.random.default_rng(5)
    x0 = np.zeros(9)
    U = rng.uniform(-1.0, 1.0, (cfg.horizon, 3))
    X = np.zeros((cfg.horizon, 9))
    X[:, [0, 3, 6]] = rng.uniform(-0.5, 0.5, (cfg.horizon, 3))
    X[:, [1, 4, 7, 2, 5, 8]] = rng.uniform(-0.3, 0.3, (cfg.horizon, 6))
    a, c = cfg.fov.halfspaces()
    p = X[:, [0, 3, 6]] + cfg.reference
    eq5 = (np.einsum("ij,jk,ik->", X, cfg.Q, X) + np.einsum("ij,jk,ik->", U, cfg.R, U)
           - cfg.mu_x * np.log(c - p @ a.T).sum()
           - cfg.mu_u * (np.log(cfg.u_max - U).sum() + np.log(U - cfg.u_min).sum()))
    guess = Guess(inputs=U, states=X)
    assert BarrierMPC(cfg, backend="numpy").objective(x0, guess) == pytest.approx(eq5, rel=1e-12)
    flight = MPCConfig(Q=cfg.Q)  # the default barrier is recentred: another cost at the same weights
    assert BarrierMPC(flight, backend="numpy").objective(x0, guess) != pytest.approx(eq5, rel=1e-6)


def test_default_flies_the_flight_settings() -> None:
    cfg = MPCConfig()
    assert cfg.barrier == "recentred"
    np.testing.assert_array_equal(cfg.Q, np.diag(np.tile([20.0, 4.0, 0.01], 3)))
    np.testing.assert_array_equal(cfg.R, np.eye(3))
    table_one = MPCConfig.paper()
    for name in ("dt", "horizon", "mu_x", "mu_u", "fov"):
        assert getattr(cfg, name) == getattr(table_one, name)


def test_paper_preset_in_a_table() -> None:
    cfg = config_from_mapping(MPCConfig, {"preset": "paper", "shift": "stage"}, "controller.mpc")
    assert cfg.barrier == "paper" and cfg.shift == "stage"
    np.testing.assert_array_equal(cfg.Q, MPCConfig.paper().Q)
    with pytest.raises(ValueError, match=r"controller.mpc.preset must be one of 'paper', got 'table1'"):
        config_from_mapping(MPCConfig, {"preset": "table1"}, "controller.mpc")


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


# --- FieldOfView.from_camera ----------------------------------------------------------------------------------
def _cam(**kw):  # a duck-typed camera: plain numbers, no vision import needed
    from types import SimpleNamespace

    base = dict(fx=800.0, fy=800.0, cx=319.5, cy=239.5, width=640, height=480, distortion=())
    base.update(kw)
    return SimpleNamespace(**base)


def test_from_camera_pinhole_is_exact():
    """Without distortion: t = (half-width − margin)/f − r/z_min on each axis."""
    fov = FieldOfView.from_camera(_cam(), vehicle_radius=0.2, margin_px=10.0, z_min=2.0, z_max=4.0)
    assert fov.tan_half_x == pytest.approx((320.0 - 10.0) / 800.0 - 0.1, abs=1e-12)
    assert fov.tan_half_y == pytest.approx((240.0 - 10.0) / 800.0 - 0.1, abs=1e-12)
    assert (fov.z_min, fov.z_max) == (2.0, 4.0)
    # an off-centre principal point: the nearer border decides
    off = FieldOfView.from_camera(_cam(cx=300.0), 0.2, 10.0, 2.0, 4.0)
    assert off.tan_half_x == pytest.approx((300.0 + 0.5 - 10.0) / 800.0 - 0.1, abs=1e-12)


@pytest.mark.parametrize("dist", [(-0.3, 0.1, 0.0, 0.0, 0.0), (0.2, 0.05, 0.001, -0.002, 0.0),
                                  (0.1, 0.01, 0.0, 0.0, 0.0, 0.3, 0.02, 0.0)])
def test_from_camera_keeps_the_vehicle_in_the_image(dist):
    """With a lens: a vehicle of radius r anywhere on the pyramid's boundary between z_min and z_max projects
    (cv2.projectPoints) inside the margin box, and a slightly wider pyramid does not."""
    cv2 = pytest.importorskip("cv2")
    cam = _cam(distortion=dist)
    r, m, z0, z1 = 0.25, 8.0, 2.0, 4.0
    fov = FieldOfView.from_camera(cam, r, m, z0, z1)
    k = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    a = np.linspace(0, 2 * np.pi, 64, endpoint=False)

    def worst(tx, ty):  # the largest excursion past the margin box, px (≤ 0: inside)
        out = -np.inf
        for z in (z0, 0.5 * (z0 + z1), z1):
            for sx, sy in [(1, 1), (1, 0), (0, 1), (-1, 1), (-1, -1), (1, -1), (-1, 0), (0, -1), (0.5, 1), (1, 0.5)]:
                c = np.array([sx * tx * z, sy * ty * z, z])
                disc = np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a), np.full(a.size, z)], 1)
                uv, _ = cv2.projectPoints(disc, np.zeros(3), np.zeros(3), k, np.array(dist))
                uv = uv.reshape(-1, 2)
                ex = np.maximum.reduce([(-0.5 + m) - uv[:, 0], uv[:, 0] - (cam.width - 0.5 - m),
                                        (-0.5 + m) - uv[:, 1], uv[:, 1] - (cam.height - 0.5 - m)])
                out = max(out, float(ex.max()))
        return out

    assert worst(fov.tan_half_x, fov.tan_half_y) <= 1e-6
    assert worst(fov.tan_half_x + 0.01, fov.tan_half_y) > 0 or worst(fov.tan_half_x, fov.tan_half_y + 0.01) > 0


def test_from_camera_errors():
    with pytest.raises(ValueError, match="does not fit"):
        FieldOfView.from_camera(_cam(), vehicle_radius=2.0, margin_px=0.0, z_min=2.0, z_max=4.0)
    with pytest.raises(ValueError, match="no attribute 'fy'"):
        from types import SimpleNamespace

        FieldOfView.from_camera(SimpleNamespace(fx=1.0), 0.1)
    with pytest.raises(ValueError, match="margin_px"):
        FieldOfView.from_camera(_cam(), 0.1, margin_px=400.0, z_min=2.0, z_max=4.0)
    with pytest.raises(ValueError, match="distortion"):
        FieldOfView.from_camera(_cam(distortion=(0.1, 0.2, 0.3)), 0.1, 1.0, 2.0, 4.0)


def test_undistort_inverts_distort_like_opencv():
    cv2 = pytest.importorskip("cv2")
    from fovmpc.config import distort_normalized, undistort_normalized

    d = (-0.28, 0.09, 0.001, -0.0015, -0.01)
    xy = np.random.default_rng(0).uniform(-0.45, 0.45, (50, 2))
    dd = distort_normalized(xy, d)
    np.testing.assert_allclose(undistort_normalized(dd, d), xy, atol=1e-10)
    uv, _ = cv2.projectPoints(np.column_stack([xy, np.ones(50)]), np.zeros(3), np.zeros(3), np.eye(3), np.array(d))
    np.testing.assert_allclose(uv.reshape(-1, 2), dd, atol=1e-12)
