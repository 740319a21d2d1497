"""Kalman filter for position and velocity, with the measured inertial acceleration as its input.

State ``x = [p, v]`` (6: position in m, velocity in m/s, camera frame). Over a step ``dt`` the
acceleration input ``a`` (m/s², measured: IMU specific force rotated to the inertial frame, gravity
removed; see :func:`fovmpc.estimation.disturbance.world_acceleration`) is held constant::

    x⁺ = F x + G a,   F = [[I, dt·I], [0, I]],   G = [[dt²/2·I], [dt·I]].

The input is measured, not known: ``a = a_true + n`` with ``n ~ N(0, σ_a² I)`` for the whole step, so the
process noise is ``Q = σ_a² G Gᵀ`` (the "piecewise constant white acceleration" model). A position fix
``z = H x + r``, ``H = [I, 0]``, ``r ~ N(0, R)`` is fused with the Joseph-form update, which keeps ``P``
symmetric positive semi-definite in floating point for any gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.linalg import _umath_linalg
from numpy.typing import ArrayLike, NDArray

from ..checks import boolean, matrix, positive, std_dev, vector

__all__ = ["KalmanConfig", "KalmanFilter"]

F64 = NDArray[np.float64]

_I6 = np.eye(6)
# z = H x with H = [I 0]: the fix measures the position (the update uses the slices H picks)
_solve1 = _umath_linalg.solve1  # the gufuncs behind np.linalg.solve (vector and matrix right-hand side)
_solve = _umath_linalg.solve


@dataclass(frozen=True)
class KalmanConfig:
    """Noise model and initialisation of :class:`KalmanFilter`.

    Parameters
    ----------
    position_std : float
        Standard deviation of a position fix per axis in m, used when a fix carries no covariance.
        Default 0.25 m: the noise the paper adds to the motion-capture fixes to emulate vision (Sec. V).
    accel_std : float
        Standard deviation per axis, in m/s², of the error of the acceleration input over one step (the
        process noise). Default 0.5 m/s²: accelerometer noise on a vibrating multirotor (0.1–0.3 m/s²)
        plus the gravity that leaks in through an attitude error of about 1.5° (g·sin 1.5° ≈ 0.26 m/s²).
    initial_position_std : float
        Standard deviation per axis of the position after :meth:`KalmanFilter.reset`, m.
    initial_velocity_std : float
        Standard deviation per axis of the velocity after :meth:`KalmanFilter.reset`, m/s (default 1 m/s,
        the range of Table I's random initial velocities).
    skip_invalid : bool
        A fix with a non-finite value: ``False`` raises ``ValueError``; ``True`` skips it and counts it in
        :attr:`KalmanFilter.rejected`.
    """

    position_std: float = 0.25
    accel_std: float = 0.5
    initial_position_std: float = 0.5
    initial_velocity_std: float = 1.0
    skip_invalid: bool = False

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "position_std", std_dev("KalmanConfig.position_std", self.position_std, positive_only=True))
        s(self, "accel_std", std_dev("KalmanConfig.accel_std", self.accel_std, positive_only=True))
        s(self, "initial_position_std", std_dev("KalmanConfig.initial_position_std", self.initial_position_std, positive_only=True))
        s(self, "initial_velocity_std", std_dev("KalmanConfig.initial_velocity_std", self.initial_velocity_std, positive_only=True))
        s(self, "skip_invalid", boolean("KalmanConfig.skip_invalid", self.skip_invalid))


class KalmanFilter:
    """Position/velocity Kalman filter driven by the measured inertial acceleration.

    Parameters
    ----------
    config : KalmanConfig, optional
    position : array_like, shape (3,), optional
        Initial position in m (default zeros); see :meth:`reset`.
    velocity : array_like, shape (3,), optional
        Initial velocity in m/s (default zeros).

    Attributes
    ----------
    innovation : ndarray, shape (3,)
        ``y = z − H x⁻`` of the last accepted fix, m (NaN before the first).
    innovation_cov : ndarray, shape (3, 3)
        ``S = H P⁻ Hᵀ + R`` of the last accepted fix, m² (NaN before the first).
    nis : float
        Normalised innovation squared ``yᵀ S⁻¹ y`` of the last accepted fix (χ² with 3 degrees of
        freedom when the filter is consistent; NaN before the first).
    updates : int
        Fixes fused since :meth:`reset`.
    rejected : int
        Non-finite fixes skipped since :meth:`reset` (``skip_invalid=True``).
    gated : int
        Fixes refused by the innovation gate of :meth:`update` since :meth:`reset`.
    gated_nis : float
        NIS of the last gated fix (NaN before the first).
    reacquisitions : int
        :meth:`reacquire` calls since :meth:`reset`.
    """

    def __init__(
        self,
        config: KalmanConfig | None = None,
        position: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
    ) -> None:
        self.config = cfg = config if config is not None else KalmanConfig()
        self._R_default = cfg.position_std**2 * np.eye(3)
        self._R_checked = b""  # the bytes of the last fix covariance found symmetric PSD (a sensor repeats it)
        self._var_a = cfg.accel_std**2
        self._x = np.zeros(6)
        self._P = np.zeros((6, 6))
        self._F = np.eye(6)
        self._G = np.zeros((6, 3))
        self._Q = np.zeros((6, 6))
        self._dt = math.nan  # the step F, G, Q were built for
        self.reset(np.zeros(3) if position is None else position, velocity)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, position: ArrayLike, velocity: ArrayLike | None = None) -> None:
        """Restart from ``position`` (3,) m and ``velocity`` (3,) m/s (default zeros), with the configured
        initial standard deviations, and clear the diagnostics."""
        p = vector("position", position, 3, finite=False)
        v = np.zeros(3) if velocity is None else vector("velocity", velocity, 3, finite=False)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise ValueError(f"position and velocity must be finite, got {p.tolist()!r}, {v.tolist()!r}")
        cfg = self.config
        self._x[:3] = p
        self._x[3:] = v
        self._P[:] = 0.0
        self._P[:3, :3] = cfg.initial_position_std**2 * np.eye(3)
        self._P[3:, 3:] = cfg.initial_velocity_std**2 * np.eye(3)
        self.innovation: F64 = np.full(3, np.nan)
        self.innovation_cov: F64 = np.full((3, 3), np.nan)
        self.nis: float = math.nan
        self.updates = 0
        self.rejected = 0
        self.gated = 0
        self.gated_nis: float = math.nan
        self.reacquisitions = 0

    # ------------------------------------------------------------------ time update
    def _build(self, dt: float) -> None:
        I3 = np.eye(3)
        self._F[:3, 3:] = dt * I3  # F = [[I, dt I], [0, I]]
        self._G[:3] = 0.5 * dt * dt * I3  # G = [[dt²/2 I], [dt I]]
        self._G[3:] = dt * I3
        np.multiply(self._var_a, self._G @ self._G.T, out=self._Q)  # Q = σ_a² G Gᵀ
        self._dt = dt

    def predict(self, a_world: ArrayLike, dt: float) -> None:
        """Advance by ``dt`` with the measured inertial acceleration held over the step.

        Parameters
        ----------
        a_world : array_like, shape (3,)
            Net inertial acceleration in m/s² (gravity removed).
        dt : float
            Step in s, positive.
        """
        self.predict_unchecked(vector("a_world", a_world, 3), positive("dt", dt))

    def predict_unchecked(self, a: F64, step: float) -> None:
        """:meth:`predict` without its argument checks, for a caller that has validated them (the controller's
        loop checks each IMU sample once where it enters; checking it again costs time on every step).

        Parameters
        ----------
        a : ndarray, shape (3,), float64
            Net inertial acceleration in m/s², finite (not checked).
        step : float
            Step in s, positive and finite (not checked).
        """
        if step != self._dt:
            self._build(step)
        F, G = self._F, self._G
        # x⁻ = F x + G a
        self._x = F @ self._x + G @ a
        # P⁻ = F P Fᵀ + Q
        P = F @ self._P @ F.T + self._Q
        self._P = 0.5 * (P + P.T)

    # ------------------------------------------------------------------ measurement update
    def update(self, p_meas: ArrayLike | None, covariance: ArrayLike | None = None,
               nis_gate: float = math.inf) -> bool:
        """Fuse a position fix.

        Parameters
        ----------
        p_meas : array_like, shape (3,), or None
            Measured position in m; ``None`` means no fix this step (nothing happens).
        covariance : array_like, shape (3, 3), optional
            Fix covariance ``R`` in m², symmetric positive semi-definite; default ``position_std² I``.
        nis_gate : float
            Innovation gate (:mod:`fovmpc.estimation.gates`): a fix whose ``NIS = yᵀ S⁻¹ y`` exceeds it is
            not fused (counted in :attr:`gated`, its NIS kept in :attr:`gated_nis`). Default: no gate.

        Returns
        -------
        bool
            Whether the fix was fused (False for ``None``, a skipped non-finite fix and a gated fix).

        Raises
        ------
        ValueError
            Wrong shapes, a covariance that is not symmetric positive semi-definite, or non-finite values
            (unless ``skip_invalid``).
        """
        if p_meas is None:
            return False
        z = vector("p_meas", p_meas, 3, finite=False)
        if covariance is None:
            R = self._R_default
        else:
            R = matrix("covariance", covariance, (3, 3), finite=False)
        if not (np.isfinite(z).all() and np.isfinite(R).all()):
            if self.config.skip_invalid:
                self.rejected += 1
                return False
            name = "p_meas" if not np.isfinite(z).all() else "covariance"
            value = z if name == "p_meas" else R
            raise ValueError(f"{name} must be finite, got {value.tolist()!r}")
        if R is not self._R_default and R.tobytes() != self._R_checked:
            if not np.allclose(R, R.T, rtol=1e-9, atol=1e-12):
                raise ValueError(f"covariance must be symmetric, got {R.tolist()!r}")
            # a perfect fix (R = 0) is legitimate: R must be positive semi-definite, S = HPHᵀ + R is then
            # positive definite because P is
            if np.linalg.eigvalsh(0.5 * (R + R.T)).min() < -1e-12 * max(1.0, float(np.abs(R).max())):
                raise ValueError(f"covariance must be positive semi-definite, got {R.tolist()!r}")
            self._R_checked = R.tobytes()
        P, x = self._P, self._x
        # H = [I 0] picks the position: H x = x[:3], P Hᵀ = P[:, :3], H P Hᵀ = P[:3, :3] and K H = [K 0] are
        # slices, not products (the same numbers: a product adds exact zeros and multiplies by one)
        # y = z − H x                      (innovation)
        y = z - x[:3]
        # S = H P Hᵀ + R                   (innovation covariance)
        PHt = P[:, :3]
        S = P[:3, :3] + R
        S = 0.5 * (S + S.T)
        # NIS = yᵀ S⁻¹ y                  (the innovation test: χ² with 3 dof when consistent)
        # (LAPACK's solve as np.linalg.solve calls it, without its wrapper; S is positive definite)
        nis = float(y @ _solve1(S, y, signature="dd->d"))
        if not math.isfinite(nis):
            np.linalg.solve(S, y)  # raises LinAlgError for a singular S
            raise ValueError(f"the innovation covariance must be positive definite, got {S.tolist()!r}")
        if nis > nis_gate:
            self.gated += 1
            self.gated_nis = nis
            return False
        # K = P Hᵀ S⁻¹                     (gain; S symmetric, so K = (S⁻¹ H P)ᵀ)
        K = _solve(S, PHt.T, signature="dd->d").T
        # x = x + K y
        self._x = x + K @ y
        # P = (I−KH) P (I−KH)ᵀ + K R Kᵀ    (Joseph form)
        IKH = _I6.copy()
        IKH[:, :3] -= K
        P = IKH @ P @ IKH.T + K @ R @ K.T
        self._P = 0.5 * (P + P.T)
        self.innovation = y
        self.innovation_cov = S
        self.nis = nis
        self.updates += 1
        return True

    def reacquire(self, position: ArrayLike, position_cov: ArrayLike, velocity_std: float,
                  velocity: ArrayLike | None = None) -> None:
        """Reset the position to ``position`` (3,) m with covariance ``position_cov`` (3, 3) m², the velocity
        to ``velocity`` (3,) m/s (None: keep it) with standard deviation ``velocity_std`` m/s per axis, no
        cross-covariance (after the innovation gate refused every fix for a while: the fixes, not the
        prediction, are right)."""
        p = vector("position", position, 3)
        C = matrix("position_cov", position_cov, (3, 3))
        if velocity is not None:
            self._x[3:] = vector("velocity", velocity, 3)
        self._x[:3] = p
        self._P[:] = 0.0
        self._P[:3, :3] = 0.5 * (C + C.T)
        self._P[3:, 3:] = positive("velocity_std", velocity_std) ** 2 * np.eye(3)
        self.reacquisitions += 1

    def restore(self, state: ArrayLike, covariance: ArrayLike) -> None:
        """Set ``[p, v]`` (6,) and its covariance (6, 6) without touching the diagnostics: a saved state put
        back (:mod:`fovmpc.estimation.delayed` re-runs the filter from a fix's capture time)."""
        x = vector("state", state, 6)
        P = matrix("covariance", covariance, (6, 6))
        self._x = x.copy()
        self._P = 0.5 * (P + P.T)

    # ------------------------------------------------------------------ read-out
    @property
    def position(self) -> F64:
        """Estimated position (3,) in m (a copy)."""
        return self._x[:3].copy()

    @property
    def velocity(self) -> F64:
        """Estimated velocity (3,) in m/s (a copy)."""
        return self._x[3:].copy()

    @property
    def state(self) -> F64:
        """Estimated ``[p, v]`` (6,) (a copy)."""
        return self._x.copy()

    @property
    def P(self) -> F64:
        """Estimate covariance (6, 6), order ``[p, v]``, m² / m²/s² (a copy)."""
        return self._P.copy()

    def position_std_along(self, normals: ArrayLike) -> F64:
        """``√(fᵀ P_pp f)`` for each row ``f`` of ``normals`` (m, 3): the standard deviation of ``f·p̂``.

        For a face ``f·p ≤ c`` of the field of view this is the uncertainty of the estimate along the
        face's (unnormalised) normal, in the units of ``c`` (m for a unit normal); ``k`` times it is how
        far the face moves in for a ``k``-σ margin.

        Returns
        -------
        ndarray, shape (m,)
        """
        f = np.asarray(normals, dtype=float)
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"normals must have shape (m, 3), got shape {f.shape}")
        Ppp = self._P[:3, :3]
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", f, Ppp, f), 0.0))
