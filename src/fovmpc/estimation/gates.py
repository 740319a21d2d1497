"""Gates on the sensor data before it reaches the Kalman filter: what a flight stack does to its inputs.

Position fixes (:class:`FixGate`), in order:

1. **time**: a fix stamped more than ``future_tolerance_s`` after the controller's clock (``future``), older
   than ``max_fix_age_s`` (``stale``) or not newer than the last fix that passed (``out-of-order``) is
   refused;
2. **innovation**: the normalised innovation squared ``NIS = yᵀ S⁻¹ y`` against the Kalman prediction
   (``y = z − H x⁻``, ``S = H P⁻ Hᵀ + R``) is χ² with 3 degrees of freedom for a consistent filter; a fix
   with ``NIS > χ²₃⁻¹(1 − nis_probability)`` is refused (``innovation``). With the default probability of
   10⁻⁶ the threshold is 30.7 (5.5 σ on one axis; PX4's EKF2 uses 5 σ per axis).
3. **re-acquisition**: a real jump (a relocalisation, a mocap re-calibration, a push the prediction missed)
   must not be ignored forever. When every fix for ``reacquire_s`` s (and at least ``reacquire_fixes`` of
   them) failed the innovation test, the filter is reset to the measurements with an inflated covariance
   (:meth:`KalmanFilter.reacquire`) — as EKF2 resets its position to GNSS after its innovation checks failed
   for a time-out. "The measurements" are the refused fixes of the last ``reacquire_s`` s, fitted by a
   polynomial in time (quadratic from 6 fixes on, so a vehicle that accelerates is followed): its value and
   slope now are the new position and velocity. Fixes that do not fit (χ² test of their residual against
   their own variance) are left out and the fit repeated; unless most fixes, and at least
   ``reacquire_fixes``, agree, nothing is reset yet — a burst of outliers is not a jump. A single outlier
   ends no streak and is never fitted alone, so it is simply refused.

IMU samples (:class:`ImuGate`): a sample not newer than the previous one (``out-of-order``); a specific force
or rate beyond the sensor's range (``range``: 16 g, 2000 °/s by default); a jump from the last accepted
sample larger than ``imu_accel_step`` m/s² or ``imu_attitude_step`` rad (``rate``; after ``imu_reacquire_s``
s of such refusals the new level is accepted); and a specific force bitwise equal to the previous one — a
noisy accelerometer never repeats itself, a stuck driver does — refused once ``imu_stuck_samples``
identical readings in a row arrived (``stuck``). No sample for ``imu_timeout_s`` s is reported as ``silent`` by the controller.

The gates only refuse; what the controller does without a fix (the safe mode) or without an IMU sample
(the applied input stands in for the measured acceleration) is the controller's.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import positive as _positive

__all__ = ["GateConfig", "FixGate", "ImuGate", "Reacquisition", "chi2_3_threshold", "fit_fixes"]

F64 = NDArray[np.float64]


def chi2_3_threshold(probability: float) -> float:
    """``x`` with ``P(χ²₃ > x) = probability`` (the χ² distribution with 3 degrees of freedom).

    Closed form of the survival function, ``Q(x) = erfc(√(x/2)) + √(2x/π)·e^(−x/2)``, inverted by bisection
    (to 1e-12 relative).
    """
    p = float(probability)
    if not 0.0 < p < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability!r}")

    def q(x: float) -> float:
        return math.erfc(math.sqrt(x / 2.0)) + math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)

    lo, hi = 0.0, 1.0
    while q(hi) > p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if q(mid) > p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def _pos_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class GateConfig:
    """Settings of the input gates (see the module docstring).

    Parameters
    ----------
    enabled : bool
        False: no gate at all (every finite fix and sample is fused, as before the gates existed).
    nis_probability : float
        Probability that a fix of a consistent filter is refused by the innovation test, in (0, 1).
    max_fix_age_s : float
        s; older fixes are refused.
    future_tolerance_s : float
        s; fixes stamped further ahead of the controller's clock are refused.
    reacquire_s : float
        s of persistent innovation refusals before the filter is reset to the fixes.
    reacquire_fixes : int
        Refused fixes needed as well before that reset.
    reacquire_velocity_std : float
        m/s, velocity standard deviation after a re-acquisition.
    imu_accel_limit : float
        m/s², accelerometer range (per axis).
    imu_gyro_limit : float
        rad/s, gyro range (per axis).
    imu_accel_step : float
        m/s², largest plausible change of the specific force from the last accepted sample (per axis).
    imu_attitude_step : float
        rad, largest plausible change of roll, pitch or yaw from the last accepted sample (yaw wrapped).
        Default 2 rad: the linear plant takes its commanded attitude at once, so a step from one tilt
        limit to the other (about 2 × 0.9 rad) is physical there.
    imu_reacquire_s : float
        s of ``rate`` refusals after which the new level is accepted.
    imu_stuck_samples : int
        Bitwise-identical consecutive specific forces (≥ 2) from which on they are refused as ``stuck``.
    imu_timeout_s : float
        s without a sample before the IMU counts as silent.
    """

    enabled: bool = True
    nis_probability: float = 1e-6
    max_fix_age_s: float = 0.1
    future_tolerance_s: float = 0.05
    reacquire_s: float = 1.0
    reacquire_fixes: int = 5
    reacquire_velocity_std: float = 1.0
    imu_accel_limit: float = 160.0
    imu_gyro_limit: float = 35.0
    imu_accel_step: float = 50.0
    imu_attitude_step: float = 2.0
    imu_reacquire_s: float = 0.1
    imu_stuck_samples: int = 2
    imu_timeout_s: float = 0.05

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise ValueError(f"GateConfig.enabled must be true or false, got {self.enabled!r}")
        s(self, "enabled", bool(self.enabled))
        p = self.nis_probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 < p < 1.0:
            raise ValueError(f"GateConfig.nis_probability must be in (0, 1), got {p!r}")
        for name in ("max_fix_age_s", "future_tolerance_s", "reacquire_s", "reacquire_velocity_std",
                     "imu_accel_limit", "imu_gyro_limit", "imu_accel_step", "imu_attitude_step",
                     "imu_reacquire_s", "imu_timeout_s"):
            s(self, name, _positive(f"GateConfig.{name}", getattr(self, name)))
        s(self, "reacquire_fixes", _pos_int("GateConfig.reacquire_fixes", self.reacquire_fixes))
        n = _pos_int("GateConfig.imu_stuck_samples", self.imu_stuck_samples)
        if n < 2:
            raise ValueError(f"GateConfig.imu_stuck_samples must be ≥ 2, got {n!r}")
        s(self, "imu_stuck_samples", n)

    @property
    def nis_threshold(self) -> float:
        """The innovation test's bound on NIS (χ²₃ quantile of ``1 − nis_probability``)."""
        return chi2_3_threshold(self.nis_probability)


class _Refusals:
    """Counts refusals by reason (``refused``: reason → count since ``reset``)."""

    refused: dict[str, int]

    @property
    def total_refused(self) -> int:
        """Readings refused since ``reset``."""
        return sum(self.refused.values())

    def _refuse(self, reason: str) -> str:
        self.refused[reason] = self.refused.get(reason, 0) + 1
        return reason


@dataclass(frozen=True)
class Reacquisition:
    """Where the refused fixes say the vehicle is (:meth:`FixGate.innovation_refused`).

    Attributes
    ----------
    position : ndarray, shape (3,)
        m, the fit's value at the controller's time.
    velocity : ndarray, shape (3,)
        m/s, its slope there.
    fixes : int
        Fixes the fit agreed with (of ``refused`` in the window).
    refused : int
        Fixes in the window.
    """

    position: F64
    velocity: F64
    fixes: int
    refused: int


def fit_fixes(times: F64, positions: F64, variances: F64, now: float, threshold: float,
              min_fixes: int) -> Reacquisition | None:
    """The position and velocity at ``now`` that the fixes ``(times (n,) s, positions (n, 3) m)`` agree on.

    A least-squares polynomial in ``t − now`` per axis (degree 2 from 6 fixes spanning ≥ 0.1 s, else 1 from 3,
    else 0); fixes whose squared residual exceeds ``threshold · variance`` (``variances`` (n,) m² per axis)
    are dropped and the fit repeated, up to 3 times, from a start without the fixes far from the median.

    Returns
    -------
    Reacquisition or None
        None unless at least ``min_fixes`` and more than half of the fixes agree with the final fit.
    """
    n = int(times.shape[0])
    if n == 0:
        return None
    # a robust start: fixes far from the median (beyond 3 median distances, plus their noise) cannot move
    # the first fit (one 1e6 m outlier would otherwise spoil every residual)
    d = np.linalg.norm(positions - np.median(positions, axis=0), axis=1)
    keep = d <= 3.0 * float(np.median(d)) + np.sqrt(threshold * np.maximum(variances, 1e-12))
    tau = times - now
    for _ in range(4):
        m = int(keep.sum())
        if m < min_fixes or 2 * m <= n:
            return None
        span = float(tau[keep].max() - tau[keep].min())
        degree = 2 if (m >= 6 and span >= 0.1) else (1 if m >= 3 and span > 0.0 else 0)
        V = np.vander(tau, degree + 1, increasing=True)  # columns 1, τ, τ²
        coef = np.linalg.lstsq(V[keep], positions[keep], rcond=None)[0]
        resid = positions - V @ coef
        ok = np.einsum("ij,ij->i", resid, resid) <= threshold * np.maximum(variances, 1e-12)
        if np.array_equal(ok, keep):
            break
        keep = ok
    if int(keep.sum()) < min_fixes or 2 * int(keep.sum()) <= n:
        return None
    velocity = coef[1].copy() if degree >= 1 else np.zeros(3)
    return Reacquisition(position=coef[0].copy(), velocity=velocity, fixes=int(keep.sum()), refused=n)


class FixGate(_Refusals):
    """Time checks and the re-acquisition rule for position fixes (the innovation test itself runs in
    :meth:`KalmanFilter.update` with :attr:`threshold`).

    Attributes
    ----------
    threshold : float
        NIS bound (``inf`` when the gates are off).
    refused : dict
        Fixes refused since :meth:`reset`, per reason (``future``, ``stale``, ``out-of-order``,
        ``innovation``).
    reacquisitions : int
        Re-acquisitions since :meth:`reset` (the realtime telemetry's ``reacquisitions``).
    """

    #: At most this many refused fixes are kept for the re-acquisition fit (10 s at 100 Hz).
    WINDOW = 1000

    def __init__(self, config: GateConfig | None = None) -> None:
        self.config = cfg = config if config is not None else GateConfig()
        self.threshold = cfg.nis_threshold if cfg.enabled else math.inf
        self.reset()

    def reset(self) -> None:
        """Forget the fix history and the counts."""
        self._last_time = -math.inf
        self._reject_since: float | None = None
        self._reject_count = 0
        self._window: deque[tuple[float, F64, float]] = deque(maxlen=self.WINDOW)
        self.refused: dict[str, int] = {}
        self.reacquisitions = 0


    def check_time(self, fix_time: float, now: float) -> str | None:
        """The reason to refuse a fix stamped ``fix_time`` s at controller time ``now`` s, or None."""
        cfg = self.config
        if not cfg.enabled:
            return None
        if fix_time > now + cfg.future_tolerance_s:
            return self._refuse("future")
        if now - fix_time > cfg.max_fix_age_s:
            return self._refuse("stale")
        if fix_time <= self._last_time:
            return self._refuse("out-of-order")
        return None

    def passed(self, fix_time: float) -> None:
        """A fix passed every test and was fused."""
        self._last_time = fix_time
        self._reject_since = None
        self._reject_count = 0
        self._window.clear()

    def innovation_refused(self, fix_time: float, now: float, position: F64, variance: float) -> Reacquisition | None:
        """Count a fix refused by the innovation test; where to re-acquire when the filter should now.

        Parameters
        ----------
        fix_time, now : float
            s, the fix's stamp and the controller's clock.
        position : ndarray, shape (3,)
            m, the refused fix (finite).
        variance : float
            m², its variance per axis (the mean of its covariance's diagonal).

        Returns
        -------
        Reacquisition or None
            After ``reacquire_s`` s of consecutive refusals (and ``reacquire_fixes`` of them), the fit of
            the window's fixes (:func:`fit_fixes`) when they agree; else None (keep refusing).
        """
        self._refuse("innovation")
        self._last_time = fix_time  # it was on time: a later fix must still be newer
        if self._reject_since is None:
            self._reject_since = now
        self._reject_count += 1
        cfg = self.config
        window = self._window
        window.append((float(fix_time), np.array(position, dtype=float), float(variance)))
        while window and window[0][0] < fix_time - cfg.reacquire_s:
            window.popleft()
        if now - self._reject_since < cfg.reacquire_s or self._reject_count < cfg.reacquire_fixes:
            return None
        times = np.fromiter((w[0] for w in window), dtype=float, count=len(window))
        positions = np.array([w[1] for w in window])
        variances = np.fromiter((w[2] for w in window), dtype=float, count=len(window))
        found = fit_fixes(times, positions, variances, now, self.threshold, cfg.reacquire_fixes)
        if found is None:
            return None
        self.reacquisitions += 1
        self._reject_since = None
        self._reject_count = 0
        window.clear()
        return found


class ImuGate(_Refusals):
    """Plausibility checks of IMU samples (see the module docstring).

    Attributes
    ----------
    refused : dict
        Samples refused since :meth:`reset`, per reason (``out-of-order``, ``range``, ``rate``, ``stuck``).
    """

    def __init__(self, config: GateConfig | None = None) -> None:
        self.config = config if config is not None else GateConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the history and the counts."""
        self._prev: tuple[float, float, float] | None = None  # the last sample's specific force
        self._good: list[float] | None = None  # the last accepted sample: force, rate, attitude (9)
        self._last_time = -math.inf
        self._repeats = 0
        self._rate_since: float | None = None
        self.refused: dict[str, int] = {}


    def check(self, time: float, specific_force: F64, angular_rate: F64, attitude: F64) -> str | None:
        """The reason to refuse a (finite) sample taken at ``time`` s, or None (then it is accepted)."""
        cfg = self.config
        if not cfg.enabled:
            return None
        if time <= self._last_time:
            return self._refuse("out-of-order")
        self._last_time = time
        # on floats (the sample is finite): the same comparisons as on its arrays
        f0, f1, f2 = np.asarray(specific_force, dtype=float).tolist()
        w0, w1, w2 = np.asarray(angular_rate, dtype=float).tolist()
        a0, a1, a2 = np.asarray(attitude, dtype=float).tolist()
        prev = self._prev
        same = prev is not None and f0 == prev[0] and f1 == prev[1] and f2 == prev[2]  # the accelerometer repeats itself
        self._prev = (f0, f1, f2)
        self._repeats = self._repeats + 1 if same else 1
        if self._repeats >= cfg.imu_stuck_samples:
            return self._refuse("stuck")
        if max(abs(f0), abs(f1), abs(f2)) > cfg.imu_accel_limit or max(abs(w0), abs(w1), abs(w2)) > cfg.imu_gyro_limit:
            return self._refuse("range")
        good = self._good
        if good is not None:
            d_att = max(abs(a0 - good[6]), abs(a1 - good[7]), abs(math.remainder(abs(a2 - good[8]), 2.0 * math.pi)))
            if max(abs(f0 - good[0]), abs(f1 - good[1]), abs(f2 - good[2])) > cfg.imu_accel_step \
                    or d_att > cfg.imu_attitude_step:
                if self._rate_since is None:
                    self._rate_since = time
                if time - self._rate_since < cfg.imu_reacquire_s:
                    return self._refuse("rate")
        self._rate_since = None
        self._good = [f0, f1, f2, w0, w1, w2, a0, a1, a2]
        return None
