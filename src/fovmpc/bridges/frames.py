"""Every frame and thrust conversion between fovmpc and an autopilot, in one place.

Frames (``docs/design.md`` §1, §6; ``docs/autopilots.md``):

- fovmpc's inertial frame ``W``: z up, origin on the ground robot's camera. Its x axis is turned by
  ``heading`` (rad, counter-clockwise seen from above) from east, so with ``heading = 0`` W is an ENU
  frame whose origin is the camera.
- The autopilot's local frame: NED (x north, y east, z down), the frame of MAVLink's ``LOCAL_POSITION_NED``,
  ``ODOMETRY`` (``MAV_FRAME_LOCAL_NED``) and of the attitude quaternion (MAVLink common message set,
  ``SET_ATTITUDE_TARGET.q``: "from MAV_FRAME_LOCAL_NED to MAV_FRAME_BODY_FRD").
- Body frames: fovmpc's body frame is FLU (Eq. (1): the thrust acts along +z_body, ``C_gb`` maps body to
  inertial); the autopilot's is FRD (``HIGHRES_IMU``'s accelerometer and gyro, the attitude quaternion).

With ``T = [[0, 1, 0], [1, 0, 0], [0, 0, −1]]`` (ENU ↔ NED is ``(y, x, −z)``, an involution) and
``D = diag(1, −1, −1)`` (FLU ↔ FRD is ``(x, −y, −z)``, an involution)::

    p_ned = o_ned + M p_W,   v_ned = M v_W,   a_ned = M a_W,       M = T R_z(heading)
    R_ned←frd = M C_gb D,    f_frd = D f_flu,  ω_frd = D ω_flu

``M`` and ``D`` are proper rotations (det +1), so every conversion is exactly invertible. The attitude
quaternion ``q = (w, x, y, z)`` is the Hamilton quaternion of ``R_ned←frd`` (it maps FRD vectors into NED:
PX4's and ArduPilot's convention), with ``w ≥ 0``.

Thrust: the autopilots take a normalised collective thrust ``n ∈ [0, 1]`` (PX4 always; ArduPilot with
``GUID_OPTIONS`` bit 3). A linear thrust model through the hover point maps it to the body-z thrust
acceleration of Eq. (1): ``a_b = g · n / n_hover`` (:class:`ThrustMap`; PX4's ``MPC_THR_HOVER`` is that
``n_hover``). A wrong ``n_hover`` is a wrong gain on every thrust command, so :class:`HoverThrustEstimator`
estimates it online from the IMU: at any instant the accelerometer's body-z specific force is the thrust
acceleration the vehicle actually produces, ``f_z = g · n / n_hover,true``, hence
``n_hover = g · n̄ / f̄_z`` over the same low-pass of both (bounded, non-finite samples rejected).

The yaw: the controller commands a yaw *rate*; the autopilot's attitude setpoint needs a yaw angle.
:class:`YawSetpoint` integrates the rate into a yaw setpoint (wrapped to [−π, π)), starting from the
vehicle's yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import finite_scalar, matrix, positive, vector
from ..vehicle.attitude import euler_zyx, rotation_zyx, wrap_angle
from ..vehicle.base import GRAVITY, AttitudeCommand

__all__ = [
    "FLU_FRD",
    "ENU_NED",
    "HoverEstimatorConfig",
    "HoverThrustEstimator",
    "LocalFrame",
    "ThrustMap",
    "YawSetpoint",
    "flu_frd",
    "matrix_from_quaternion",
    "quaternion_from_matrix",
]

F = NDArray[np.float64]

#: ENU ↔ NED, ``(x, y, z) → (y, x, −z)`` (its own inverse).
ENU_NED: F = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: body FLU ↔ FRD, ``(x, y, z) → (x, −y, −z)`` (its own inverse).
FLU_FRD: F = np.diag([1.0, -1.0, -1.0])


def flu_frd(v: ArrayLike) -> F:
    """A body vector (3,) from FLU to FRD or back (the map is its own inverse), any unit."""
    x, y, z = vector("body vector", v, 3).tolist()
    return np.array([x, -y, -z]) + 0.0


def quaternion_from_matrix(R: ArrayLike) -> F:
    """Hamilton quaternion ``(w, x, y, z)``, ``w ≥ 0``, of a rotation matrix (Shepperd's method).

    Parameters
    ----------
    R : array_like, shape (3, 3)
        A rotation (orthonormal to 1e-6, det +1).

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion with ``R = matrix_from_quaternion(q)``.
    """
    m = matrix("R", R, (3, 3))
    if np.max(np.abs(m.T @ m - np.eye(3))) > 1e-6 or np.linalg.det(m) < 0.0:
        raise ValueError(f"R must be a rotation matrix (orthonormal, det +1), got {m.tolist()!r}")
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    tr = a + e + i
    # the largest of 4w², 4x², 4y², 4z² is at least 1: divide by it (no cancellation)
    if tr >= max(a, e, i):
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s]
    elif a >= e and a >= i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = [(h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s]
    elif e >= i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = [(c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = [(d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    if out[0] < 0.0:
        out = -out
    return out + 0.0


def matrix_from_quaternion(q: ArrayLike) -> F:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised here; a zero or non-finite one is refused).

    Parameters
    ----------
    q : array_like, shape (4,)

    Returns
    -------
    ndarray, shape (3, 3)
    """
    v = vector("quaternion", q, 4)
    n = float(np.linalg.norm(v))
    if not n > 1e-6:
        raise ValueError(f"quaternion must not be zero, got {v.tolist()!r}")
    w, x, y, z = (v / n).tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class LocalFrame:
    """Where fovmpc's inertial frame sits in the autopilot's local NED frame.

    Parameters
    ----------
    origin_ned : tuple of 3 floats
        m, the camera's origin (fovmpc's origin) in the autopilot's local NED frame.
    heading : float
        rad, fovmpc's x axis turned counter-clockwise (seen from above) from east; 0: W is ENU.
    """

    origin_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading: float = 0.0

    def __post_init__(self) -> None:
        o = vector("LocalFrame.origin_ned", self.origin_ned, 3)
        object.__setattr__(self, "origin_ned", tuple(float(x) for x in o))
        object.__setattr__(self, "heading", finite_scalar("LocalFrame.heading", self.heading))
        c, s = math.cos(self.heading), math.sin(self.heading)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        m = ENU_NED @ rz
        m.setflags(write=False)
        object.__setattr__(self, "_m", m)
        o_arr = np.array(self.origin_ned)
        o_arr.setflags(write=False)
        object.__setattr__(self, "_o", o_arr)

    @property
    def rotation(self) -> F:
        """``M`` (3, 3): W vectors → NED vectors."""
        return self._m  # type: ignore[attr-defined,no-any-return]

    def position_to_ned(self, p: ArrayLike) -> F:
        """A position (3,) m from W to local NED."""
        return self._o + self._m @ vector("position", p, 3)  # type: ignore[attr-defined,no-any-return]

    def position_from_ned(self, p_ned: ArrayLike) -> F:
        """A position (3,) m from local NED to W."""
        return self._m.T @ (vector("position_ned", p_ned, 3) - self._o)  # type: ignore[attr-defined,no-any-return]

    def vector_to_ned(self, v: ArrayLike) -> F:
        """A free vector (3,) (velocity m/s, acceleration m/s²) from W to NED."""
        return self._m @ vector("vector", v, 3)  # type: ignore[attr-defined,no-any-return]

    def vector_from_ned(self, v_ned: ArrayLike) -> F:
        """A free vector (3,) from NED to W."""
        return self._m.T @ vector("vector_ned", v_ned, 3)  # type: ignore[attr-defined,no-any-return]

    def rotation_to_ned(self, C_gb: ArrayLike) -> F:
        """fovmpc's attitude ``C_gb`` (body FLU → W, (3, 3)) as ``R_ned←frd`` (body FRD → NED)."""
        return self._m @ matrix("C_gb", C_gb, (3, 3)) @ FLU_FRD  # type: ignore[attr-defined,no-any-return]

    def rotation_from_ned(self, R_ned_frd: ArrayLike) -> F:
        """``R_ned←frd`` (3, 3) as fovmpc's ``C_gb``."""
        return self._m.T @ matrix("R_ned_frd", R_ned_frd, (3, 3)) @ FLU_FRD  # type: ignore[attr-defined,no-any-return]

    def quaternion_to_ned(self, C_gb: ArrayLike) -> F:
        """fovmpc's attitude ``C_gb`` as the autopilot's attitude quaternion ``(w, x, y, z)`` (NED → FRD)."""
        return quaternion_from_matrix(self.rotation_to_ned(C_gb))

    def quaternion_from_ned(self, q: ArrayLike) -> F:
        """The autopilot's attitude quaternion ``(w, x, y, z)`` as fovmpc's ``C_gb`` (3, 3)."""
        return self.rotation_from_ned(matrix_from_quaternion(q))

    def euler_from_ned(self, q: ArrayLike) -> tuple[float, float, float]:
        """fovmpc's Z-Y-X roll, pitch, yaw (rad) of the autopilot's attitude quaternion."""
        return euler_zyx(self.quaternion_from_ned(q))

    def command_quaternion(self, command: AttitudeCommand, yaw_setpoint: float) -> F:
        """The attitude quaternion (NED → FRD, ``(w, x, y, z)``) of Eq. (1)'s attitude: the command's roll and
        pitch at the yaw ``yaw_setpoint`` (rad, W, from :class:`YawSetpoint`)."""
        return self.quaternion_to_ned(rotation_zyx(command.roll, command.pitch, yaw_setpoint))


@dataclass(frozen=True)
class ThrustMap:
    """Body-z thrust acceleration ↔ normalised collective thrust, linear through the hover point.

    Parameters
    ----------
    hover_thrust : float
        Normalised thrust that holds a hover, in (0, 1) (PX4: ``MPC_THR_HOVER``; ArduPilot: ``MOT_THST_HOVER``).
    g : float
        m/s².
    """

    hover_thrust: float = 0.5
    g: float = GRAVITY

    def __post_init__(self) -> None:
        h = positive("ThrustMap.hover_thrust", self.hover_thrust)
        if h >= 1.0:
            raise ValueError(f"ThrustMap.hover_thrust must be in (0, 1), got {self.hover_thrust!r}")
        object.__setattr__(self, "hover_thrust", h)
        object.__setattr__(self, "g", positive("ThrustMap.g", self.g))

    def to_normalised(self, thrust_acc: float) -> float:
        """``n = n_hover · a_b / g`` (not clamped: the sender clamps to [0, 1] and counts it)."""
        return self.hover_thrust * finite_scalar("thrust_acc", thrust_acc) / self.g

    def to_acceleration(self, thrust: float) -> float:
        """``a_b = g · n / n_hover``, m/s²."""
        return self.g * finite_scalar("thrust", thrust) / self.hover_thrust


@dataclass(frozen=True)
class HoverEstimatorConfig:
    """Settings of :class:`HoverThrustEstimator`.

    Parameters
    ----------
    time_constant_s : float
        s, low-pass of the sent thrust and of the measured specific force.
    lowest, highest : float
        Bounds of the estimate (normalised thrust), ``0 < lowest < highest < 1``.
    min_specific_force : float
        m/s², samples with a smaller body-z specific force (free fall, on the ground) are not used.
    max_specific_force : float
        m/s², samples above are implausible (a crash, a broken IMU) and rejected.
    """

    time_constant_s: float = 1.0
    lowest: float = 0.1
    highest: float = 0.9
    min_specific_force: float = 2.0
    max_specific_force: float = 60.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in ("time_constant_s", "lowest", "highest", "min_specific_force", "max_specific_force"):
            s(self, name, positive(f"HoverEstimatorConfig.{name}", getattr(self, name)))
        if not self.lowest < self.highest < 1.0:
            raise ValueError(f"HoverEstimatorConfig: need 0 < lowest < highest < 1, got lowest={self.lowest!r}, "
                             f"highest={self.highest!r}")
        if self.max_specific_force <= self.min_specific_force:
            raise ValueError(f"HoverEstimatorConfig.max_specific_force must exceed min_specific_force, got "
                             f"{self.max_specific_force!r}")


class HoverThrustEstimator:
    """Online estimate of the hover thrust from the thrust sent and the IMU's body-z specific force.

    ``n_hover = g · n̄ / f̄_z``: the ratio of the same first-order low-pass of the (clamped) normalised thrust
    that was sent and of the FLU body-z specific force measured. Holds whatever the closed loop does, as long
    as the thrust model is linear; bounded to ``[lowest, highest]``.

    Parameters
    ----------
    initial : float
        The configured hover thrust, where the estimate starts.
    config : HoverEstimatorConfig, optional
    g : float
        m/s².

    Attributes
    ----------
    rejected : int
        Samples refused (non-finite, implausible specific force, thrust outside [0, 1], bad dt).
    """

    def __init__(self, initial: float, config: HoverEstimatorConfig | None = None, g: float = GRAVITY) -> None:
        self.config = config if config is not None else HoverEstimatorConfig()
        self.g = positive("HoverThrustEstimator.g", g)
        init = finite_scalar("HoverThrustEstimator.initial", initial)
        if not self.config.lowest <= init <= self.config.highest:
            raise ValueError(f"HoverThrustEstimator.initial must be in [{self.config.lowest}, "
                             f"{self.config.highest}], got {initial!r}")
        self.initial = init
        self.reset()

    def reset(self) -> None:
        """Back to the configured hover thrust, no samples."""
        self._n = self.initial  # low-passed thrust, seeded at the hover point
        self._f = self.g  # low-passed specific force
        self.rejected = 0
        self.samples = 0

    @property
    def hover_thrust(self) -> float:
        """The estimate, normalised thrust in ``[lowest, highest]``."""
        c = self.config
        return min(max(self.g * self._n / self._f, c.lowest), c.highest)

    def thrust_map(self) -> ThrustMap:
        """The :class:`ThrustMap` of the current estimate."""
        return ThrustMap(self.hover_thrust, self.g)

    def update(self, thrust: float, specific_force_z: float, dt: float) -> bool:
        """Fold in one sample; ``False`` (and counted) when it is refused.

        Parameters
        ----------
        thrust : float
            Normalised thrust in effect over the sample (what was sent, after the clamp).
        specific_force_z : float
            m/s², body-z (FLU, up) specific force measured.
        dt : float
            s since the previous sample (> 0, at most 1 s).
        """
        c = self.config
        try:
            n, f, h = float(thrust), float(specific_force_z), float(dt)
        except (TypeError, ValueError):
            self.rejected += 1
            return False
        if not (math.isfinite(n) and math.isfinite(f) and math.isfinite(h)) or not 0.0 < n <= 1.0 \
                or not c.min_specific_force <= f <= c.max_specific_force or not 0.0 < h <= 1.0:
            self.rejected += 1
            return False
        a = h / (c.time_constant_s + h)
        self._n += a * (n - self._n)
        self._f += a * (f - self._f)
        self.samples += 1
        return True


class YawSetpoint:
    """The yaw setpoint (rad, W) integrated from the controller's yaw-rate commands.

    Parameters
    ----------
    max_lead : float
        rad, the setpoint is kept within this of the vehicle's measured yaw (a vehicle that cannot turn as
        fast as asked does not wind up an ever larger yaw error).
    """

    def __init__(self, max_lead: float = 0.5) -> None:
        self.max_lead = positive("YawSetpoint.max_lead", max_lead)
        self.yaw: float | None = None

    def reset(self, yaw: float) -> None:
        """Start at the vehicle's yaw (rad)."""
        self.yaw = wrap_angle(finite_scalar("yaw", yaw))

    def advance(self, yaw_rate: float, dt: float, measured_yaw: float | None = None) -> float:
        """``ψ_sp ← wrap(ψ_sp + ψ̇ dt)`` (limited to ``max_lead`` from ``measured_yaw``); returns ``ψ_sp``."""
        r = finite_scalar("yaw_rate", yaw_rate)
        h = finite_scalar("dt", dt)
        if h < 0.0:
            raise ValueError(f"dt must be ≥ 0, got {dt!r}")
        if self.yaw is None:
            self.reset(0.0 if measured_yaw is None else measured_yaw)
        y = wrap_angle(self.yaw + r * h)  # type: ignore[operator]
        if measured_yaw is not None:
            m = finite_scalar("measured_yaw", measured_yaw)
            lead = wrap_angle(y - m)
            if abs(lead) > self.max_lead:
                y = wrap_angle(m + math.copysign(self.max_lead, lead))
        self.yaw = y
        return y
