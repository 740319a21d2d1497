"""Disturbances that act on a plant: wind (for RotorPy) and acceleration disturbances (for every plant).

Two small duck-typed interfaces, evaluated at absolute simulation time ``t`` (s, ``t ≥ 0``):

- :class:`WindModel`: ``wind(t) -> ndarray (3,)``, the wind velocity in m/s, camera frame (z up). RotorPy
  turns the airspeed ``v − wind`` into drag, rotor H-force and translational lift.
- :class:`AccelerationModel`: ``acceleration(t) -> ndarray (3,)``, an acceleration in m/s² added to what the
  inner loop achieves (the ``ω`` of Eq. (2), expressed as an acceleration, Sec. IV of the paper).

Every model is a pure function of ``t`` and its seed: querying out of order or twice gives the same value
(the random ones generate their realisation lazily, in fixed-size chunks, from
``numpy.random.default_rng(seed)``). Pushes are part of the world a run happens in
(:mod:`fovmpc.world.pushes`); they act through :meth:`fovmpc.vehicle.base.Plant.push` and ``place``.

All configuration objects are frozen dataclasses, validated on construction (``ValueError`` naming the field
and the value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import scipy.linalg
import scipy.signal
from numpy.typing import NDArray

from ..checks import finite_scalar, nonneg, positive, seed, vector

__all__ = [
    "AccelerationModel",
    "AccelerationSum",
    "ConstantAcceleration",
    "ConstantWind",
    "DrydenGust",
    "ForcePulse",
    "NoAcceleration",
    "NoWind",
    "UniformAcceleration",
    "WindModel",
    "dryden_low_altitude",
]

F = NDArray[np.float64]

#: Samples generated at a time by the lazily realised random models (fixed, so the realisation does not
#: depend on the query pattern).
_CHUNK: int = 4096

#: Largest burn-in (samples) of :class:`DrydenGust`, 20 correlation times.
_MAX_BURN_IN: int = 10_000_000

_FT: float = 0.3048  # m per ft


def _burn_in_samples(tau: float, dt: float) -> int:
    return int(math.ceil(20.0 * tau / dt))


@runtime_checkable
class WindModel(Protocol):
    """Wind velocity as a function of time."""

    def wind(self, t: float) -> F:
        """Wind velocity at time ``t`` (s): shape (3,), m/s, camera frame."""


@runtime_checkable
class AccelerationModel(Protocol):
    """An additive acceleration disturbance as a function of time."""

    def acceleration(self, t: float) -> F:
        """Disturbance acceleration at time ``t`` (s): shape (3,), m/s², camera frame."""


# --------------------------------------------------------------------------------------------------- wind


@dataclass(frozen=True)
class NoWind:
    """Still air."""

    def wind(self, t: float) -> F:
        """Zero wind, shape (3,), m/s."""
        return np.zeros(3)


@dataclass(frozen=True, eq=False)
class ConstantWind:
    """A steady wind.

    Parameters
    ----------
    velocity : array_like, shape (3,)
        Wind velocity in m/s, camera frame (the direction the air moves to).
    """

    velocity: Any = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", vector("ConstantWind.velocity", self.velocity, 3))

    def wind(self, t: float) -> F:
        """``velocity``, shape (3,), m/s."""
        return self.velocity.copy()


def _dryden_filter(form: str, sigma: float, tau: float, dt: float) -> tuple[F, F]:
    """Exactly discretised Dryden shaping filter for one axis, as an ``lfilter`` ``(b, a)`` pair per input.

    Continuous filters (``T = L/V``), gains chosen so that the stationary output variance is ``σ²``:

    - longitudinal: ``H(s) = K / (1 + T s)``
    - lateral / vertical: ``H(s) = K (1 + √3 T s) / (1 + T s)²``

    Driven by unit-intensity white noise, the state ``x`` obeys ``dx = A x dt + B dW``; sampled at ``dt`` it is
    exactly ``x_{k+1} = Φ x_k + w_k``, ``w_k ~ N(0, Q_d)`` with ``Φ = e^{A dt}`` and ``Q_d`` from Van Loan's
    matrix exponential. Writing ``w_k = S ε_k`` (``S = Q_d^{1/2}``, ``ε_k`` standard normal, one component per
    state), the output ``y_k = C x_k`` is a sum of SISO filters of the ``ε`` components.

    Returns
    -------
    b : ndarray, shape (n_in, n + 1)
        Numerators in powers of ``z⁻¹`` (one row per noise input).
    a : ndarray, shape (n + 1,)
        Common denominator.
    """
    if form == "longitudinal":
        A = np.array([[-1.0 / tau]])
        B = np.array([[1.0]])
        C = np.array([[1.0]])
    else:
        A = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
        B = np.array([[0.0], [1.0]])
        C = np.array([[1.0, math.sqrt(3.0) * tau]]) / tau**2
    # Stationary covariance P: A P + P Aᵀ + B Bᵀ = 0; scale C so that C P Cᵀ = σ².
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    C = C * (sigma / math.sqrt((C @ P @ C.T).item()))
    n = A.shape[0]
    # Van Loan: expm([[-A, BBᵀ], [0, Aᵀ]] dt) = [[·, Φ⁻¹Q_d], [0, Φᵀ]].
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    lam, V = np.linalg.eigh(Qd)
    S = V * np.sqrt(np.clip(lam, 0.0, None))
    rows = []
    for j in range(n):
        num, den = scipy.signal.ss2tf(Phi, S[:, j : j + 1], C, np.zeros((1, 1)))
        rows.append(np.asarray(num, dtype=float).ravel())
    return np.array(rows), np.asarray(den, dtype=float).ravel()


@dataclass(frozen=True, eq=False)
class DrydenGust:
    """Dryden turbulence (MIL-F-8785C shaping filters), optionally on top of a mean wind.

    Each axis is an independent stationary Gaussian process, the output of a shaping filter driven by seeded
    white noise, discretised exactly on a grid of step ``sample_dt`` and linearly interpolated between grid
    points. With ``T_i = length_scale_i / airspeed``:

    - axis 0 (longitudinal, ``u``): ``H(s) = σ_u √(2T_u) / (1 + T_u s)``,
      autocorrelation ``σ_u² e^{−τ/T_u}``;
    - axes 1, 2 (lateral ``v``, vertical ``w``): ``H(s) = σ √(T) (1 + √3 T s) / (1 + T s)²``,
      autocorrelation ``σ² (1 − τ/(2T)) e^{−τ/T}``.

    The gains are computed so the stationary standard deviation is exactly ``sigma`` (the discretisation is
    exact, so the sampled process has that σ too); the filters start from the stationary distribution (a
    burn-in of 20 correlation times is discarded). Axis 0 is taken as the direction of the mean wind,
    camera-frame x (rotate ``sigma`` if the mean wind blows elsewhere); axis 2 is vertical.

    Parameters
    ----------
    sigma : array_like, shape (3,)
        Gust standard deviations ``(σ_u, σ_v, σ_w)`` in m/s, ``≥ 0``.
    length_scale : array_like, shape (3,)
        Turbulence scale lengths ``(L_u, L_v, L_w)`` in m, positive.
    airspeed : float
        Mean airspeed ``V`` in m/s at which the frozen turbulence field is swept past the vehicle, positive
        (for a hovering vehicle: the mean wind speed).
    seed : int
        Seed of ``numpy.random.default_rng``.
    mean : array_like, shape (3,)
        Mean wind in m/s added to the gusts.
    sample_dt : float
        Grid step in s; must resolve the shortest time constant (``sample_dt ≤ min T / 5``).

    See Also
    --------
    dryden_low_altitude : σ and L from MIL-F-8785C's low-altitude model.
    """

    sigma: Any
    length_scale: Any
    airspeed: float
    seed: int = 0
    mean: Any = (0.0, 0.0, 0.0)
    sample_dt: float = 0.01
    if TYPE_CHECKING:  # runtime state, not configuration (kept out of dataclasses.fields)
        _b: tuple[F, ...]
        _a: tuple[F, ...]
        _cache: dict[str, Any]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "sigma", vector("DrydenGust.sigma", self.sigma, 3))
        if np.any(self.sigma < 0.0):
            raise ValueError(f"DrydenGust.sigma must be ≥ 0 m/s, got {self.sigma.tolist()!r}")
        s(self, "length_scale", vector("DrydenGust.length_scale", self.length_scale, 3))
        if np.any(self.length_scale <= 0.0):
            raise ValueError(f"DrydenGust.length_scale must be positive (m), got {self.length_scale.tolist()!r}")
        s(self, "airspeed", positive("DrydenGust.airspeed", self.airspeed))
        s(self, "seed", seed("DrydenGust.seed", self.seed))
        s(self, "mean", vector("DrydenGust.mean", self.mean, 3))
        s(self, "sample_dt", positive("DrydenGust.sample_dt", self.sample_dt))
        tmin = float(self.time_constants.min())
        if self.sample_dt > tmin / 5.0:
            raise ValueError(
                f"DrydenGust.sample_dt must be ≤ min(length_scale)/airspeed/5 = {tmin / 5.0:.4g} s, "
                f"got {self.sample_dt!r}"
            )
        tmax = float(self.time_constants.max())
        if _burn_in_samples(tmax, self.sample_dt) > _MAX_BURN_IN:
            raise ValueError(
                f"DrydenGust.sample_dt must be ≥ {20.0 * tmax / _MAX_BURN_IN:.3g} s for the longest correlation "
                f"time {tmax:.4g} s (burn-in of at most {_MAX_BURN_IN} samples), got {self.sample_dt!r}"
            )
        bs, as_ = [], []
        for i, form in enumerate(("longitudinal", "lateral", "vertical")):
            b, a = _dryden_filter(form, float(self.sigma[i]), float(self.time_constants[i]), self.sample_dt)
            bs.append(b)
            as_.append(a)
        s(self, "_b", tuple(bs))
        s(self, "_a", tuple(as_))
        s(self, "_cache", {})
        self._reset_cache()

    @property
    def time_constants(self) -> F:
        """Filter time constants ``T = L / V`` in s, shape (3,)."""
        return np.asarray(self.length_scale / self.airspeed, dtype=float)

    def _reset_cache(self) -> None:
        c = self._cache
        c["rng"] = np.random.default_rng(self.seed)
        c["zi"] = [np.zeros((b.shape[0], a.size - 1)) for b, a in zip(self._b, self._a)]
        # Burn-in: filter (and drop) 20 of the longest correlation times so the output starts stationary.
        burn = _burn_in_samples(float(self.time_constants.max()), self.sample_dt)
        nchunks = -(-burn // _CHUNK)
        chunk = np.zeros((0, 3))
        for _ in range(nchunks):
            chunk = self._filter_chunk()
        c["samples"] = chunk[burn - (nchunks - 1) * _CHUNK :].copy() if nchunks else np.zeros((0, 3))

    def _filter_chunk(self) -> F:
        c = self._cache
        eps = c["rng"].standard_normal((3, 2, _CHUNK))
        out = np.zeros((_CHUNK, 3))
        for i in range(3):
            b, a, zi = self._b[i], self._a[i], c["zi"][i]
            for j in range(b.shape[0]):
                y, zi[j] = scipy.signal.lfilter(b[j], a, eps[i, j], zi=zi[j])
                out[:, i] += y
        return out

    def _next_chunk(self) -> None:
        c = self._cache
        c["samples"] = np.concatenate([c["samples"], self._filter_chunk()])

    def gust(self, t: float) -> F:
        """Gust component (without ``mean``) at time ``t`` (s): shape (3,), m/s."""
        t = nonneg("DrydenGust.gust: t", t, unit="s")
        x = t / self.sample_dt
        k = int(math.floor(x))
        while self._cache["samples"].shape[0] < k + 2:
            self._next_chunk()
        samples = self._cache["samples"]
        w = x - k
        return (1.0 - w) * samples[k] + w * samples[k + 1]

    def wind(self, t: float) -> F:
        """Mean wind plus gust at time ``t`` (s): shape (3,), m/s."""
        return self.mean + self.gust(t)


def dryden_low_altitude(height: float, wind_speed_20ft: float) -> tuple[F, F]:
    """MIL-F-8785C low-altitude turbulence intensities and scale lengths (below 1000 ft).

    ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``, ``σ_w = 0.1 W₂₀``,
    ``σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4`` (``h`` in ft in these formulas).

    Parameters
    ----------
    height : float
        Altitude above ground in m, in (0, 304.8] (10 ft is used below 10 ft, as the standard does).
    wind_speed_20ft : float
        Wind speed ``W₂₀`` at 20 ft (6.1 m) in m/s, ``≥ 0`` (15 kn ≈ 7.7 m/s light, 30 kn moderate).

    Returns
    -------
    sigma : ndarray, shape (3,)
        ``(σ_u, σ_v, σ_w)`` in m/s.
    length_scale : ndarray, shape (3,)
        ``(L_u, L_v, L_w)`` in m.
    """
    h = positive("dryden_low_altitude: height", height)
    if h > 1000.0 * _FT:
        raise ValueError(f"dryden_low_altitude: height must be ≤ 304.8 m (1000 ft), got {height!r}")
    w20 = finite_scalar("dryden_low_altitude: wind_speed_20ft", wind_speed_20ft)
    if w20 < 0.0:
        raise ValueError(f"dryden_low_altitude: wind_speed_20ft must be ≥ 0 m/s, got {wind_speed_20ft!r}")
    h_ft = max(h / _FT, 10.0)
    base = 0.177 + 0.000823 * h_ft
    l_uv = h_ft / base**1.2 * _FT
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / base**0.4
    return np.array([sigma_uv, sigma_uv, sigma_w]), np.array([l_uv, l_uv, h_ft * _FT])


# ------------------------------------------------------------------------------------------ accelerations


@dataclass(frozen=True)
class NoAcceleration:
    """No acceleration disturbance."""

    def acceleration(self, t: float) -> F:
        """Zero, shape (3,), m/s²."""
        return np.zeros(3)


@dataclass(frozen=True, eq=False)
class ConstantAcceleration:
    """A constant acceleration disturbance.

    Parameters
    ----------
    accel : array_like, shape (3,)
        m/s², camera frame.
    """

    accel: Any = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "accel", vector("ConstantAcceleration.accel", self.accel, 3))

    def acceleration(self, t: float) -> F:
        """``accel``, shape (3,), m/s²."""
        return self.accel.copy()


@dataclass(frozen=True, eq=False)
class UniformAcceleration:
    """Piecewise-constant random acceleration: a fresh ``U[low, high]`` draw every ``period`` s.

    The paper's Sec. IV disturbance "uniform in [−1, 1]" is ``UniformAcceleration(period=dT)`` with the
    defaults: on ``[k·period, (k+1)·period)`` the value is the ``k``-th draw of
    ``numpy.random.default_rng(seed)`` (each draw is a (3,) vector).

    Parameters
    ----------
    low, high : array_like, shape (3,)
        Bounds in m/s², ``low ≤ high`` elementwise.
    period : float
        Hold time of each draw in s, positive.
    seed : int
        Seed of ``numpy.random.default_rng``.
    """

    low: Any = (-1.0, -1.0, -1.0)
    high: Any = (1.0, 1.0, 1.0)
    period: float = 0.1
    seed: int = 0
    if TYPE_CHECKING:  # runtime state, not configuration (kept out of dataclasses.fields)
        _cache: dict[str, Any]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "low", vector("UniformAcceleration.low", self.low, 3))
        s(self, "high", vector("UniformAcceleration.high", self.high, 3))
        if np.any(self.low > self.high):
            raise ValueError(
                f"UniformAcceleration.low must be ≤ high elementwise, got low={self.low.tolist()!r}, "
                f"high={self.high.tolist()!r}"
            )
        s(self, "period", positive("UniformAcceleration.period", self.period))
        s(self, "seed", seed("UniformAcceleration.seed", self.seed))
        s(self, "_cache", {"rng": np.random.default_rng(self.seed), "draws": np.zeros((0, 3))})

    def acceleration(self, t: float) -> F:
        """The draw holding at time ``t`` (s): shape (3,), m/s²."""
        t = nonneg("UniformAcceleration.acceleration: t", t, unit="s")
        k = int(math.floor(t / self.period))
        c = self._cache
        while c["draws"].shape[0] <= k:
            c["draws"] = np.concatenate([c["draws"], c["rng"].uniform(self.low, self.high, (_CHUNK, 3))])
        return c["draws"][k].copy()


@dataclass(frozen=True, eq=False)
class ForcePulse:
    """A rectangular force pulse, as an acceleration: ``accel`` on ``[time, time + duration)``, else 0.

    Parameters
    ----------
    time : float
        Start in s, ``≥ 0``.
    duration : float
        Length in s, positive. The velocity change is ``accel · duration``.
    accel : array_like, shape (3,)
        Force / mass in m/s², camera frame.
    """

    time: float
    duration: float
    accel: Any

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", nonneg("ForcePulse.time", self.time, unit="s"))
        object.__setattr__(self, "duration", positive("ForcePulse.duration", self.duration))
        object.__setattr__(self, "accel", vector("ForcePulse.accel", self.accel, 3))

    def acceleration(self, t: float) -> F:
        """``accel`` during the pulse, else zeros; shape (3,), m/s²."""
        if self.time <= t < self.time + self.duration:
            return self.accel.copy()
        return np.zeros(3)


@dataclass(frozen=True)
class AccelerationSum:
    """The sum of several acceleration disturbances.

    Parameters
    ----------
    terms : sequence of AccelerationModel
        Each has ``acceleration(t) -> (3,)``.
    """

    terms: tuple[AccelerationModel, ...] = ()

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        for i, term in enumerate(terms):
            if not callable(getattr(term, "acceleration", None)):
                raise ValueError(f"AccelerationSum.terms[{i}] must have an acceleration(t) method, got {term!r}")
        object.__setattr__(self, "terms", terms)

    def acceleration(self, t: float) -> F:
        """Sum of the terms at time ``t`` (s): shape (3,), m/s²."""
        out = np.zeros(3)
        for term in self.terms:
            out += np.asarray(term.acceleration(t), dtype=float)
        return out
