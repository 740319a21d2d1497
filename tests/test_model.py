import numpy as np
import pytest
from scipy.linalg import expm

from fovmpc.model import INT, NX, POS, VEL, discrete_model, error_state


@pytest.mark.parametrize("dt", [0.01, 0.1, 0.37])
def test_matches_exact_discretisation(dt):
    # continuous per axis: ė = v, v̇ = u, İ = e (the integral of the position error)
    ac = np.array([[0, 1, 0], [0, 0, 0], [1, 0, 0]], dtype=float)
    bc = np.array([[0], [1], [0]], dtype=float)
    big = np.zeros((4, 4))
    big[:3, :3] = ac
    big[:3, 3:] = bc
    phi = expm(big * dt)
    m = discrete_model(dt)
    for k in range(3):
        blk = slice(3 * k, 3 * k + 3)
        np.testing.assert_allclose(m.A[blk, blk], phi[:3, :3], atol=1e-14)
        np.testing.assert_allclose(m.B[blk, k], phi[:3, 3], atol=1e-14)
    off = m.A.copy()
    for k in range(3):
        off[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = 0
    assert not off.any()


def test_paper_blocks():
    m = discrete_model(0.1)
    np.testing.assert_allclose(m.A[:3, :3], [[1, 0.1, 0], [0, 1, 0], [0.1, 0.005, 1]])
    np.testing.assert_allclose(m.B[:3, 0], [0.005, 0.1, 0.1**3 / 6])
    assert m.A.shape == (NX, NX) and m.B.shape == (NX, 3)
    with pytest.raises(ValueError):
        m.A[0, 0] = 2.0


@pytest.mark.parametrize("dt", [0.0, -1.0, float("nan")])
def test_bad_dt(dt):
    with pytest.raises(ValueError, match="dt"):
        discrete_model(dt)


def test_state_layout():
    x = error_state([1, 2, 18], [0.1, 0.2, 0.3], [5, 6, 7], reference=[0, 0, 17])
    np.testing.assert_array_equal(x[POS], [1, 2, 1])
    np.testing.assert_array_equal(x[VEL], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(x[INT], [5, 6, 7])
    np.testing.assert_array_equal(x, [1, 0.1, 5, 2, 0.2, 6, 1, 0.3, 7])
