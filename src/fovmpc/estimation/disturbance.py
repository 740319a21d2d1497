"""The disturbance estimate of Eq. (8), and the IMU's inertial acceleration.

Eq. (8) reads ``ω_k = B_d (C_gb a_k^imu − u_{k−1})``. An accelerometer measures the *specific force*
``f = C_gbᵀ (p̈ + g e_z)`` (≈ ``(0, 0, g)`` at hover), not ``p̈``; the paper leaves gravity implicit. Here it
is handled explicitly: the inertial acceleration is ``C_gb f − g e_z`` (:func:`world_acceleration`), and
the disturbance acceleration is the difference between that and the commanded net acceleration
``u_{k−1}`` (gravity compensated, the MPC's input)::

    d_k = (C_gb f_k − g e_z) − u_{k−1}          (m/s²)
    ω_k = B_d d_k                                (9,), B_d for the MPC model step dT

so that a vehicle that realises its command exactly gives ``ω = 0``. ``B_d`` is built for the *model*
step (0.1 s by default), not the IMU/control interval: ω enters the model ``x⁺ = A_d x + B_d u + ω``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import matrix, positive, vector
from ..model import discrete_model
from ..sensors.base import ImuReading
from ..vehicle.attitude import rotation_zyx
from ..vehicle.base import GRAVITY

__all__ = ["DisturbanceEstimator", "world_acceleration"]

F = NDArray[np.float64]


def _imu_rotation(imu: ImuReading) -> tuple[F, F]:
    f = vector("imu.specific_force", imu.specific_force, 3)
    att = vector("imu.attitude", imu.attitude, 3)
    return f, rotation_zyx(att[0], att[1], att[2])


def world_acceleration(imu: ImuReading, g: float = GRAVITY) -> F:
    """Net inertial acceleration measured by an IMU: ``C_gb(φ, θ, ψ) f − g e_z``.

    Parameters
    ----------
    imu : ImuReading
        ``specific_force`` (3,) in m/s², body frame; ``attitude`` (3,) roll, pitch, yaw in rad.
    g : float
        m/s².

    Returns
    -------
    ndarray, shape (3,)
        m/s² (zero at hover).
    """
    f, R = _imu_rotation(imu)
    a = R @ f
    a[2] -= g
    return a


class DisturbanceEstimator:
    """Eq. (8) with gravity made explicit, optionally low-passed.

    Parameters
    ----------
    dt_model : float
        The MPC model step ``dT`` in s (``B_d`` of ω is built for it).
    g : float
        m/s².
    time_constant : float, optional
        Time constant ``τ`` in s of a first-order low-pass on the disturbance acceleration, discretised
        exactly for each sample interval: ``d̂ ← d̂ + (1 − e^{−dt/τ}) (d − d̂)``, starting from
        ``d̂ = 0`` after :meth:`reset`. ``None``: no filter, ``d̂ = d`` (the raw Eq. (8)).
    """

    def __init__(self, dt_model: float, g: float = GRAVITY, time_constant: float | None = None) -> None:
        self.dt_model = positive("dt_model", dt_model)
        self.g = positive("g", g)
        self.time_constant = None if time_constant is None else positive("time_constant", time_constant)
        self.B_d: F = discrete_model(self.dt_model).B
        self._d = np.zeros(3)
        self._w = np.zeros(9)
        self.samples = 0

    def reset(self) -> None:
        """Forget the estimate (``d̂ = 0``, ``ω = 0``)."""
        self._d[:] = 0.0
        self._w[:] = 0.0
        self.samples = 0

    def update(
        self, measurement: ImuReading | tuple[ArrayLike, ArrayLike], u_prev: ArrayLike, dt: float
    ) -> F:
        """One sample of Eq. (8).

        Parameters
        ----------
        measurement : ImuReading or (specific_force, rotation)
            The IMU sample, or its body-frame specific force (3,) in m/s² with ``C_gb`` (3, 3).
        u_prev : array_like, shape (3,)
            The net inertial acceleration applied over the interval the sample measures, m/s².
        dt : float
            Sample interval in s (for the low-pass; positive).

        Returns
        -------
        ndarray, shape (9,)
            ``ω = B_d d̂`` for the model step (a copy).
        """
        if isinstance(measurement, ImuReading):
            f, R = _imu_rotation(measurement)
        else:
            try:
                f_raw, R_raw = measurement
            except (TypeError, ValueError):
                raise ValueError(
                    f"measurement must be an ImuReading or a (specific_force, rotation) pair, got {measurement!r}"
                ) from None
            f = vector("specific_force", f_raw, 3)
            R = matrix("rotation", R_raw, (3, 3))
        return self.update_unchecked(f, R, vector("u_prev", u_prev, 3), positive("dt", dt))

    def update_unchecked(self, f: F, R: F, u: F, step: float) -> F:
        """:meth:`update` without its argument checks, for a caller that validated the sample where it entered
        (the controller checks each IMU sample once).

        Parameters
        ----------
        f : ndarray, shape (3,), float64
            Body-frame specific force in m/s², finite (not checked).
        R : ndarray, shape (3, 3), float64
            Rotation ``C_gb``, finite (not checked).
        u : ndarray, shape (3,), float64
            The net inertial acceleration applied over the sample's interval, m/s² (not checked).
        step : float
            Sample interval in s, positive and finite (not checked).

        Returns
        -------
        ndarray, shape (9,)
            ``ω``, as :meth:`update` returns it.
        """
        # d = C_gb f − g e_z − u_{k−1}
        d = R @ f
        d[2] -= self.g
        d -= u
        if self.time_constant is None:
            self._d[:] = d
        else:
            # d̂ ← d̂ + (1 − e^{−dt/τ}) (d − d̂)
            self._d += -math.expm1(-step / self.time_constant) * (d - self._d)
        # ω = B_d d̂
        np.dot(self.B_d, self._d, out=self._w)
        self.samples += 1
        return self._w.copy()

    @property
    def acceleration(self) -> F:
        """The (filtered) disturbance acceleration ``d̂`` (3,) in m/s² (a copy)."""
        return self._d.copy()

    @property
    def omega(self) -> F:
        """The current ``ω = B_d d̂`` (9,) (a copy)."""
        return self._w.copy()

