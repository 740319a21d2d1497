import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from fovmpc import FieldOfView
from fovmpc.constraints import barrier_value, fov_constraints, input_constraints
from fovmpc.model import POS

coords = st.floats(-6, 6, allow_nan=False)


@given(coords, coords, st.floats(14, 21), st.floats(0.1, 0.5), st.floats(0.1, 0.5))
def test_fov_rows_match_the_pyramid(px, py, pz, tx, ty):
    fov = FieldOfView(tan_half_x=tx, tan_half_y=ty, z_min=15.0, z_max=20.0)
    ref = np.array([0.3, -0.2, 17.0])
    f_x, b_x = fov_constraints(fov, ref)
    x = np.zeros(9)
    x[POS] = np.array([px, py, pz]) - ref
    inside_rows = bool(np.all(f_x @ x < b_x))
    inside_def = abs(px) < pz * tx and abs(py) < pz * ty and 15.0 < pz < 20.0
    assert inside_rows == inside_def
    assert f_x.shape == (6, 9) and b_x.shape == (6,)
    assert not f_x[:, [1, 2, 4, 5, 7, 8]].any()


def test_input_rows():
    f_u, b_u = input_constraints([-5, -5, -5], [5, 5, 7])
    assert f_u.shape == (6, 3)
    assert np.all(f_u @ np.array([4.9, -4.9, 6.9]) < b_u)
    assert not np.all(f_u @ np.array([0, 0, 7.1]) < b_u)


def test_barrier_value_nan_outside():
    f_x, b_x = fov_constraints(FieldOfView(), [0, 0, 17])
    f_u, b_u = input_constraints([-5, -5, -5], [5, 5, 7])
    inside = barrier_value(np.zeros(9), np.zeros(3), f_x, b_x, f_u, b_u, 10.0, 0.6)
    expected = -10 * np.log(b_x).sum() - 0.6 * np.log(b_u).sum()
    assert inside == expected
    x = np.zeros(9)
    x[0] = 4.0
    assert np.isnan(barrier_value(x, np.zeros(3), f_x, b_x, f_u, b_u, 10.0, 0.6))


def test_barrier_value_vectorised_matches_per_row(rng):
    f_x, b_x = fov_constraints(FieldOfView(), [0, 0, 17])
    f_u, b_u = input_constraints([-5, -5, -5], [5, 5, 7])
    X = rng.normal(0, 1.5, (50, 9))
    U = rng.normal(0, 3, (50, 3))
    vec = barrier_value(X, U, f_x, b_x, f_u, b_u, 10.0, 0.6)
    rows = np.array([barrier_value(x, u, f_x, b_x, f_u, b_u, 10.0, 0.6) for x, u in zip(X, U)])
    np.testing.assert_array_equal(np.isnan(vec), np.isnan(rows))
    assert np.isnan(vec).any() and (~np.isnan(vec)).any()
    np.testing.assert_allclose(vec[~np.isnan(vec)], rows[~np.isnan(rows)], rtol=1e-14)


def test_moving_fov_rows_are_the_camera_polytope_rotated() -> None:
    """A point inside the rotated camera's view satisfies the stage rows exactly when its camera-frame image
    satisfies Eq. (3)."""
    from fovmpc.constraints import moving_fov_rows
    from fovmpc.sensors.camera import camera_frame

    fov = FieldOfView()
    c_ref = np.array([0.0, 0.0, 17.0])
    rng = np.random.default_rng(7)
    headings = rng.uniform(-np.pi, np.pi, 12)
    G, b = moving_fov_rows(fov, c_ref, headings)
    a, c = fov.halfspaces()
    for i, th in enumerate(headings):
        R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        for _ in range(20):
            e = rng.uniform(-4, 4, 3)
            p = R @ c_ref + e  # camera at the origin
            np.testing.assert_allclose(G[i] @ e - b[i], a @ camera_frame(p, np.zeros(3), th) - c, atol=1e-12)
