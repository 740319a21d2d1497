"""Kalman filter: textbook forms, seeded consistency (NEES), accuracy, dropouts, invalid fixes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from fovmpc.estimation.kalman import KalmanConfig, KalmanFilter

DT = 0.01  # 100 Hz
SIGMA_P = 0.25
SIGMA_A = 0.5


def simulate(
    rng: np.random.Generator, steps: int, accel: np.ndarray, cfg: KalmanConfig, fix_every: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth with accelerations ``accel`` (steps, 3) held per step, the filter fed with IMU acceleration
    ``a + N(0, σ_a²)`` and fixes ``p + N(0, σ_p²)`` every ``fix_every`` steps.

    Returns errors (steps, 6), covariances (steps, 6, 6), and the truth (steps, 6). The initial truth is
    drawn from the filter's initial distribution, so the filter is exactly matched to the data.
    """
    p0 = np.array([0.5, -1.0, 17.0])
    kf = KalmanFilter(cfg, p0, np.zeros(3))
    x = kf.state + rng.multivariate_normal(np.zeros(6), kf.P)
    err = np.empty((steps, 6))
    cov = np.empty((steps, 6, 6))
    truth = np.empty((steps, 6))
    for k in range(steps):
        a = accel[k]
        x[:3] += DT * x[3:] + 0.5 * DT * DT * a
        x[3:] += DT * a
        kf.predict(a + rng.normal(0.0, cfg.accel_std, 3), DT)
        if k % fix_every == 0:
            kf.update(x[:3] + rng.normal(0.0, cfg.position_std, 3))
        err[k] = x - kf.state
        cov[k] = kf.P
        truth[k] = x
    return err, cov, truth


def nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.einsum("ki,ki->k", err, np.linalg.solve(cov, err[..., None])[..., 0])


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    "field", ["position_std", "accel_std", "initial_position_std", "initial_velocity_std"]
)
def test_config_rejects_non_positive(field: str) -> None:
    with pytest.raises(ValueError, match=f"KalmanConfig.{field}"):
        KalmanConfig(**{field: 0.0})
    with pytest.raises(ValueError, match=f"KalmanConfig.{field}"):
        KalmanConfig(**{field: float("nan")})


def test_config_skip_invalid_must_be_bool() -> None:
    with pytest.raises(ValueError, match="KalmanConfig.skip_invalid"):
        KalmanConfig(skip_invalid="yes")


def test_defaults() -> None:
    cfg = KalmanConfig()
    assert (cfg.position_std, cfg.accel_std, cfg.skip_invalid) == (0.25, 0.5, False)
    kf = KalmanFilter(cfg, [1, 2, 3], [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(kf.position, [1, 2, 3])
    np.testing.assert_array_equal(kf.velocity, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(np.diag(kf.P), [0.25] * 3 + [1.0] * 3)
    assert np.isnan(kf.nis) and kf.updates == 0 and kf.rejected == 0


# ---------------------------------------------------------------------- the maths
def test_predict_is_the_constant_acceleration_model() -> None:
    rng = np.random.default_rng(1)
    kf = KalmanFilter(KalmanConfig(accel_std=0.7), rng.normal(size=3), rng.normal(size=3))
    x0, P0 = kf.state, kf.P
    a, dt = rng.normal(size=3), 0.037
    kf.predict(a, dt)
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    F = np.block([[I3, dt * I3], [Z3, I3]])
    G = np.vstack([0.5 * dt * dt * I3, dt * I3])
    np.testing.assert_allclose(kf.state, F @ x0 + G @ a, atol=1e-14)
    np.testing.assert_allclose(kf.P, F @ P0 @ F.T + 0.49 * G @ G.T, atol=1e-14)


def test_joseph_update_equals_the_textbook_forms() -> None:
    rng = np.random.default_rng(2)
    kf = KalmanFilter(KalmanConfig(), rng.normal(size=3), rng.normal(size=3))
    for _ in range(5):  # get a full, correlated P
        kf.predict(rng.normal(size=3), 0.05)
    x, P = kf.state, kf.P
    M = rng.normal(size=(3, 3))
    R = M @ M.T + 0.1 * np.eye(3)
    z = rng.normal(size=3)
    assert kf.update(z, R)
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    y = z - H @ x
    np.testing.assert_allclose(kf.state, x + K @ y, atol=1e-12)
    np.testing.assert_allclose(kf.P, (np.eye(6) - K @ H) @ P, atol=1e-12)  # the short form, optimal K
    np.testing.assert_allclose(kf.innovation, y, atol=1e-14)
    np.testing.assert_allclose(kf.innovation_cov, S, atol=1e-14)
    assert kf.nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-12)
    assert np.all(np.linalg.eigvalsh(kf.P) > 0.0)


def test_information_form_agrees_over_many_updates() -> None:
    """Fusing n fixes of a static position: P_pp⁻¹ = P0⁻¹ + n R⁻¹, mean = information-weighted average."""
    rng = np.random.default_rng(3)
    kf = KalmanFilter(KalmanConfig(initial_position_std=2.0), np.zeros(3))
    zs = rng.normal(1.0, 0.25, size=(50, 3))
    for z in zs:
        kf.update(z)
    info = 1 / 4.0 + 50 / 0.0625
    np.testing.assert_allclose(kf.P[:3, :3], np.eye(3) / info, rtol=1e-10)
    np.testing.assert_allclose(kf.position, (zs.sum(0) / 0.0625) / info, rtol=1e-10)


# ---------------------------------------------------------------------- seeded simulations
def test_constant_acceleration_rms_and_consistency() -> None:
    rng = np.random.default_rng(10)
    steps = 2000
    accel = np.tile([0.4, -0.3, 0.2], (steps, 1))
    err, cov, _ = simulate(rng, steps, accel, KalmanConfig(position_std=SIGMA_P, accel_std=SIGMA_A))
    rms = np.sqrt(np.mean(np.sum(err[100:, :3] ** 2, axis=1) / 3))
    assert rms < SIGMA_P / 2  # at least twice better than a raw fix
    # the filter's own claim matches: per-axis std from P
    claimed = np.sqrt(np.mean(np.trace(cov[100:, :3, :3], axis1=1, axis2=2) / 3))
    assert 0.8 < rms / claimed < 1.25


def test_nees_inside_chi_square_band_with_random_accelerations() -> None:
    rng = np.random.default_rng(11)
    runs, steps = 40, 400
    cfg = KalmanConfig(position_std=SIGMA_P, accel_std=SIGMA_A)
    all_nees = np.empty((runs, steps))
    sq_pos = np.empty((runs, steps))
    for r in range(runs):
        # piecewise-constant random accelerations, redrawn every 0.25 s
        accel = np.repeat(rng.uniform(-2.0, 2.0, size=(steps // 25 + 1, 3)), 25, axis=0)[:steps]
        err, cov, _ = simulate(rng, steps, accel, cfg)
        all_nees[r] = nees(err, cov)
        sq_pos[r] = np.sum(err[:, :3] ** 2, axis=1) / 3
    anees = all_nees.mean(axis=0)  # average over runs, per time step: χ²(6·runs)/runs
    lo, hi = chi2.ppf(0.025, 6 * runs) / runs, chi2.ppf(0.975, 6 * runs) / runs
    assert lo < anees.mean() < hi
    assert np.mean((anees > lo) & (anees < hi)) > 0.9
    rms = np.sqrt(sq_pos[:, 50:].mean())
    assert rms < SIGMA_P / 2


def test_low_rate_fixes_and_dropout_covariance_grows_and_filter_predicts() -> None:
    rng = np.random.default_rng(12)
    steps = 600
    accel = np.zeros((steps, 3))
    accel[:, 0] = 1.0  # steady push along x
    cfg = KalmanConfig()
    kf = KalmanFilter(cfg, [0.0, 0.0, 17.0], np.zeros(3))
    x = np.array([0.0, 0.0, 17.0, 0.0, 0.0, 0.0])
    trace, pos, err, true_x = [], [], [], []
    for k in range(steps):
        a = accel[k]
        x[:3] += DT * x[3:] + 0.5 * DT * DT * a
        x[3:] += DT * a
        kf.predict(a + rng.normal(0.0, cfg.accel_std, 3), DT)
        dropout = 300 <= k < 400
        fix = None if dropout or k % 10 else x[:3] + rng.normal(0.0, cfg.position_std, 3)  # 10 Hz fixes
        fused = kf.update(fix)
        assert fused == (fix is not None)
        trace.append(np.trace(kf.P[:3, :3]))
        pos.append(kf.position[0])
        err.append(np.linalg.norm(kf.position - x[:3]))
        true_x.append(x[0])
    trace, pos, true_x = np.array(trace), np.array(pos), np.array(true_x)
    # between 10 Hz fixes and through the dropout, the position covariance only grows
    assert np.all(np.diff(trace[300:400]) > 0)
    assert np.all(np.diff(trace[291:300]) > 0)
    assert trace[399] > 2 * trace[299]
    # the filter keeps predicting with the acceleration input: the estimate moves on with the truth
    # (v ≈ 3 m/s and a = 1 m/s² over the 1 s dropout: ≈ 3.5 m)
    moved, true_moved = pos[399] - pos[299], true_x[399] - true_x[299]
    assert true_moved > 3.0
    assert abs(moved - true_moved) < 0.3
    assert err[399] < 3 * np.sqrt(trace[399])
    # fixes back: the covariance collapses again
    assert trace[450] < 0.5 * trace[399]


def test_update_none_is_a_no_op() -> None:
    kf = KalmanFilter()
    x, P = kf.state, kf.P
    assert kf.update(None) is False
    np.testing.assert_array_equal(kf.state, x)
    np.testing.assert_array_equal(kf.P, P)


def test_large_fix_covariance_moves_the_estimate_less() -> None:
    a, b = KalmanFilter(), KalmanFilter()
    a.update([1.0, 0.0, 0.0])
    b.update([1.0, 0.0, 0.0], 100.0 * np.eye(3))
    assert 0 < b.position[0] < a.position[0]


# ---------------------------------------------------------------------- invalid data
def test_nan_fix_raises_by_default() -> None:
    kf = KalmanFilter()
    with pytest.raises(ValueError, match="p_meas must be finite"):
        kf.update([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="covariance must be finite"):
        kf.update([0.0, 0.0, 0.0], np.full((3, 3), np.nan))


def test_nan_fix_is_skipped_and_counted_when_asked() -> None:
    kf = KalmanFilter(KalmanConfig(skip_invalid=True))
    x, P = kf.state, kf.P
    assert kf.update([np.nan, 0.0, 0.0]) is False
    assert kf.update([0.0, np.inf, 0.0]) is False
    assert kf.rejected == 2 and kf.updates == 0
    np.testing.assert_array_equal(kf.state, x)
    np.testing.assert_array_equal(kf.P, P)
    assert kf.update([0.1, 0.0, 0.0]) is True and kf.updates == 1


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda kf: kf.update([0.0, 0.0]), "p_meas must have shape"),
        (lambda kf: kf.update([0.0, 0.0, 0.0], np.eye(2)), "covariance must have shape"),
        (lambda kf: kf.update([0.0, 0.0, 0.0], [[1, 2, 0], [0, 1, 0], [0, 0, 1]]), "covariance must be symmetric"),
        (lambda kf: kf.update([0.0, 0.0, 0.0], -np.eye(3)), "covariance must be positive semi-definite"),
        (lambda kf: kf.predict([0.0, np.nan, 0.0], 0.01), "a_world must be finite"),
        (lambda kf: kf.predict([0.0, 0.0], 0.01), "a_world must have shape"),
        (lambda kf: kf.predict([0.0, 0.0, 0.0], 0.0), "dt must be positive"),
        (lambda kf: kf.reset([np.nan, 0.0, 0.0]), "position and velocity must be finite"),
    ],
)
def test_bad_input_names_the_argument(call, message: str) -> None:
    kf = KalmanFilter(KalmanConfig(skip_invalid=True))  # shape errors raise even when skipping
    with pytest.raises(ValueError, match=message):
        call(kf)


def test_a_bad_covariance_after_good_ones_is_still_refused():
    """The check of a fix covariance is skipped only for a repeat of the last one that passed."""
    kf = KalmanFilter(KalmanConfig())
    good = 1e-4 * np.eye(3)
    for _ in range(3):
        kf.predict(np.zeros(3), 0.01)
        assert kf.update([0.01, 0.0, 0.0], good.copy())
    with pytest.raises(ValueError, match="covariance must be symmetric"):
        kf.update([0.0, 0.0, 0.0], good + np.array([[0.0, 1e-3, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="positive semi-definite"):
        kf.update([0.0, 0.0, 0.0], -good)
    assert kf.update([0.01, 0.0, 0.0], good) and kf.updates == 4


def test_perfect_fix_with_zero_covariance_is_fused_exactly():
    kf = KalmanFilter(KalmanConfig())
    kf.reset([1.0, 2.0, 17.0], [0.0, 0.0, 0.0])
    kf.predict(np.zeros(3), 0.01)
    assert kf.update([1.1, 2.0, 17.0], np.zeros((3, 3)))
    np.testing.assert_allclose(kf.position, [1.1, 2.0, 17.0], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(kf.P) > -1e-12)


def test_std_along_face_normals_is_sqrt_fPf() -> None:
    kf = KalmanFilter()
    kf.reset(np.array([0.0, 0.0, 17.0]))
    kf.predict(np.zeros(3), 0.5)
    f = np.array([[1.0, 0.0, -0.2], [0.0, -1.0, -0.2], [0.0, 0.0, 1.0]])
    P = kf.P[:3, :3]
    np.testing.assert_allclose(kf.position_std_along(f), np.sqrt(np.einsum("ij,jk,ik->i", f, P, f)), rtol=1e-14)
    with pytest.raises(ValueError, match=r"normals must have shape \(m, 3\)"):
        kf.position_std_along(np.ones(3))
