"""Sensor models: turn a plant's true :class:`~fovmpc.vehicle.base.VehicleState` into readings.

They read nothing but the state they are given, so they work with every plant. Noise is Gaussian and
seeded (``numpy.random.default_rng(seed)``); each model is a frozen, validated configuration that carries its
own random stream and sample clock (:meth:`reset` restarts both).

Noise levels can be given directly as standard deviations, or, like RotorPy's IMU and motion-capture models,
as white-noise densities: ``σ = density · √(rate / 2)`` for a sensor sampled at ``rate`` Hz (its bandwidth
is the Nyquist frequency ``rate/2``); see the ``from_noise_density`` constructors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..checks import finite_scalar, from_mapping, per_axis, positive, seed, vector
from ..config import FieldOfView
from ..vehicle.attitude import euler_zyx
from ..vehicle.base import GRAVITY, VehicleState
from .base import ImuReading, PositionFix

__all__ = ["ImuSensor", "PositionSensor", "noise_std_from_density"]

F = NDArray[np.float64]

#: Tolerance in s on sample times (absorbs the round-off of ``k·dt``).
_TIME_EPS: float = 1e-9


def noise_std_from_density(density: Any, rate_hz: float) -> F:
    """Standard deviation of white noise of density ``density`` sampled at ``rate_hz``: ``density·√(rate/2)``.

    Parameters
    ----------
    density : float or array_like, shape (3,)
        Noise density in units/√Hz (m/√Hz for position, m/s²/√Hz for an accelerometer, …), ``≥ 0``.
    rate_hz : float
        Sampling rate in Hz, positive.

    Returns
    -------
    ndarray, shape (3,)
        Per-axis standard deviation in the density's units.
    """
    d = per_axis("density", density, 3, zero=True)
    return d * math.sqrt(positive("rate_hz", rate_hz) / 2.0)


@dataclass(frozen=True, eq=False)
class PositionSensor:
    """Position fixes (motion capture or the ground robot's camera) at a fixed rate, with dropouts.

    Samples fall on the grid ``t = k / rate_hz`` (``k = 0, 1, …``). :meth:`measure` returns a fix when the
    state's time has reached a grid point that has not been reported yet (the newest one, if the loop is
    slower than the sensor), otherwise None; so a sensor slower than the control loop yields None on the steps
    in between. During a dropout window ``[t0, t1)``, or when ``fov`` is given and the vehicle is not
    strictly inside it, the fix is lost (None; the sample is consumed).

    Each fix is ``position + n``, ``n ~ N(0, diag(std²))``, and carries that covariance.

    Parameters
    ----------
    std : float or array_like, shape (3,)
        Noise standard deviation per axis in m, ``≥ 0`` (the paper's motion capture: about 1 mm).
    rate_hz : float
        Sampling rate in Hz, positive (the paper's motion capture: 100 Hz).
    dropouts : sequence of (t0, t1)
        Windows in s, ``0 ≤ t0 < t1``, with no fixes.
    seed : int
        Seed of ``numpy.random.default_rng``.
    fov : FieldOfView or mapping, optional
        If given (a mapping is read as a ``FieldOfView`` table), fixes exist only while the vehicle is strictly inside this field of view (a camera).
    """

    std: Any = 0.001
    rate_hz: float = 100.0
    dropouts: Sequence[tuple[float, float]] = ()
    seed: int = 0
    fov: FieldOfView | None = None
    if TYPE_CHECKING:  # runtime state, not configuration (kept out of dataclasses.fields)
        _clock: dict[str, Any]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "std", per_axis("PositionSensor.std", self.std, 3, zero=True))
        s(self, "rate_hz", positive("PositionSensor.rate_hz", self.rate_hz))
        windows = []
        try:
            items = list(self.dropouts)
        except TypeError:
            raise ValueError(f"PositionSensor.dropouts must be a sequence of (t0, t1), got {self.dropouts!r}") from None
        for i, w in enumerate(items):
            if np.ndim(w) != 1 or len(w) != 2:
                raise ValueError(f"PositionSensor.dropouts[{i}] must be a pair (t0, t1), got {w!r}")
            t0 = finite_scalar(f"PositionSensor.dropouts[{i}][0]", w[0])
            t1 = finite_scalar(f"PositionSensor.dropouts[{i}][1]", w[1])
            if not 0.0 <= t0 < t1:
                raise ValueError(f"PositionSensor.dropouts[{i}] must satisfy 0 ≤ t0 < t1 (s), got {w!r}")
            windows.append((t0, t1))
        s(self, "dropouts", tuple(windows))
        s(self, "seed", seed("PositionSensor.seed", self.seed))
        if isinstance(self.fov, Mapping):
            s(self, "fov", from_mapping(FieldOfView, self.fov, "PositionSensor.fov"))
        if self.fov is not None and not isinstance(self.fov, FieldOfView):
            raise ValueError(f"PositionSensor.fov must be a FieldOfView or None, got {self.fov!r}")
        s(self, "_clock", {})
        self.reset()

    @classmethod
    def from_noise_density(
        cls, density: Any, rate_hz: float, **kwargs: Any
    ) -> PositionSensor:
        """Sensor with ``std = density·√(rate_hz/2)`` (RotorPy's motion-capture convention).

        Parameters
        ----------
        density : float or array_like, shape (3,)
            Position noise density in m/√Hz (RotorPy's default: 0.0005).
        rate_hz : float
            Sampling rate in Hz.
        **kwargs
            The other fields (``dropouts``, ``seed``, ``fov``).
        """
        return cls(std=noise_std_from_density(density, rate_hz), rate_hz=rate_hz, **kwargs)

    @property
    def covariance(self) -> F:
        """Noise covariance ``diag(std²)``, shape (3, 3), m²."""
        return np.diag(self.std**2)

    def reset(self) -> None:
        """Restart the random stream and the sample clock (the next fix is the one at ``t = 0``)."""
        self._clock["rng"] = np.random.default_rng(self.seed)
        self._clock["next"] = 0
        self._clock["cov"] = self.covariance  # each fix gets a copy of it

    def in_dropout(self, t: float) -> bool:
        """Whether time ``t`` (s) is inside a dropout window."""
        return any(t0 <= t < t1 for t0, t1 in self.dropouts)

    def measure(self, state: VehicleState) -> PositionFix | None:
        """A fix at ``state.time``, or None (between samples, in a dropout, or out of ``fov``).

        Parameters
        ----------
        state : VehicleState
            The true state; only ``time`` and ``position`` are read.

        Returns
        -------
        PositionFix or None
            ``time`` is the sample's grid time (≤ ``state.time``); ``position`` (3,) m; ``covariance`` (3, 3) m².
        """
        t = float(state.time)
        k = int(math.floor(t * self.rate_hz + _TIME_EPS * self.rate_hz))
        c = self._clock
        if k < c["next"]:
            return None
        c["next"] = k + 1
        noise = c["rng"].standard_normal(3) * self.std  # drawn even when lost: the stream stays aligned
        t_k = k / self.rate_hz
        if self.in_dropout(t_k):
            return None
        p = np.asarray(state.position, dtype=float)
        if self.fov is not None and not self.fov.contains(p):
            return None
        return PositionFix(time=t_k, position=p + noise, covariance=c["cov"].copy())


@dataclass(frozen=True, eq=False)
class ImuSensor:
    """Accelerometer, gyro and the autopilot's attitude estimate, read from the true state at every call.

    ``specific_force = C_gbᵀ (p̈ + g e_z) + b_a + n_a`` (body frame, m/s²; ``≈ (0, 0, g)`` at hover),
    ``angular_rate = ω + b_g + n_g`` (body frame, rad/s), ``attitude = euler_zyx(C_gb) + n_att`` (rad), with
    constant biases ``b`` and white Gaussian noise ``n ~ N(0, diag(std²))``. ``p̈`` is the plant's
    ``VehicleState.acceleration`` (the mean over the last step for RotorPy).

    Parameters
    ----------
    accel_std : float or array_like, shape (3,)
        Accelerometer noise std in m/s², ``≥ 0``.
    gyro_std : float or array_like, shape (3,)
        Gyro noise std in rad/s, ``≥ 0``.
    accel_bias : array_like, shape (3,)
        Constant accelerometer bias in m/s² (body frame).
    gyro_bias : array_like, shape (3,)
        Constant gyro bias in rad/s.
    attitude_std : float or array_like, shape (3,)
        Noise std of the reported roll, pitch, yaw in rad, ``≥ 0``.
    seed : int
        Seed of ``numpy.random.default_rng``.
    g : float
        Gravitational acceleration in m/s² used for the specific force.
    """

    accel_std: Any = 0.0
    gyro_std: Any = 0.0
    accel_bias: Any = (0.0, 0.0, 0.0)
    gyro_bias: Any = (0.0, 0.0, 0.0)
    attitude_std: Any = 0.0
    seed: int = 0
    g: float = GRAVITY
    if TYPE_CHECKING:  # runtime state, not configuration (kept out of dataclasses.fields)
        _clock: dict[str, Any]

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "accel_std", per_axis("ImuSensor.accel_std", self.accel_std, 3, zero=True))
        s(self, "gyro_std", per_axis("ImuSensor.gyro_std", self.gyro_std, 3, zero=True))
        s(self, "accel_bias", vector("ImuSensor.accel_bias", self.accel_bias, 3))
        s(self, "gyro_bias", vector("ImuSensor.gyro_bias", self.gyro_bias, 3))
        s(self, "attitude_std", per_axis("ImuSensor.attitude_std", self.attitude_std, 3, zero=True))
        s(self, "seed", seed("ImuSensor.seed", self.seed))
        s(self, "g", positive("ImuSensor.g", self.g))
        s(self, "_clock", {})
        self.reset()

    @classmethod
    def from_noise_density(
        cls, accel_density: Any, gyro_density: Any, rate_hz: float, **kwargs: Any
    ) -> ImuSensor:
        """IMU with ``std = density·√(rate_hz/2)`` per channel (RotorPy's IMU convention).

        Parameters
        ----------
        accel_density : float or array_like, shape (3,)
            m/s²/√Hz.
        gyro_density : float or array_like, shape (3,)
            rad/s/√Hz.
        rate_hz : float
            The rate at which :meth:`measure` will be called, Hz.
        **kwargs
            The other fields (biases, ``attitude_std``, ``seed``, ``g``).
        """
        return cls(
            accel_std=noise_std_from_density(accel_density, rate_hz),
            gyro_std=noise_std_from_density(gyro_density, rate_hz),
            **kwargs,
        )

    def reset(self) -> None:
        """Restart the random stream."""
        self._clock["rng"] = np.random.default_rng(self.seed)

    def measure(self, state: VehicleState) -> ImuReading:
        """An IMU sample of ``state``.

        Parameters
        ----------
        state : VehicleState
            The true state; ``time``, ``acceleration``, ``rotation``, ``angular_rate`` are read.

        Returns
        -------
        ImuReading
            ``specific_force`` (3,) m/s² and ``angular_rate`` (3,) rad/s in the body frame; ``attitude`` (3,)
            roll, pitch, yaw in rad.
        """
        rng = self._clock["rng"]
        n = rng.standard_normal((3, 3))
        R = np.asarray(state.rotation, dtype=float)
        f = R.T @ (np.asarray(state.acceleration, dtype=float) + np.array([0.0, 0.0, self.g]))
        f = f + self.accel_bias + self.accel_std * n[0]
        w = np.asarray(state.angular_rate, dtype=float) + self.gyro_bias + self.gyro_std * n[1]
        att = np.array(euler_zyx(R)) + self.attitude_std * n[2]
        return ImuReading(time=float(state.time), specific_force=f, angular_rate=w, attitude=att)
