"""Eq. (1) both ways: net inertial acceleration ↔ inner-loop set-points (roll, pitch, yaw rate, thrust).

The outer loop (the MPC) commands ``u``, the net inertial acceleration with gravity compensated. The
vehicle can only produce a thrust acceleration ``a_b`` along its body z axis, so the inertial thrust
acceleration it must realise is ::

    t = u + g e_z = C_gb(φ, θ, ψ) [0, 0, a_b]ᵀ                                  (Eq. 1)

with ``C_gb = R_z(ψ) R_y(θ) R_x(φ)`` (Z-Y-X Euler angles, body → inertial). Given the current yaw ψ,
write ``t' = R_z(ψ)ᵀ t = a_b [sin θ cos φ, −sin φ, cos θ cos φ]ᵀ``, hence ::

    a_b = ‖t‖,   θ = atan2(t'_x, t'_z),   φ = atan2(−t'_y, √(t'_x² + t'_z²)).

The yaw itself is not set by Eq. (1): the inner loop takes a yaw *rate*, produced by the proportional
law ``ψ̇_des = clip(k_ψ · wrap(ψ_des − ψ), ±ψ̇_max)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import finite_scalar, matrix, nonneg, positive, vector
from .base import GRAVITY, AttitudeCommand

__all__ = [
    "AttitudeLimits",
    "acceleration_to_attitude",
    "attitude_to_acceleration",
    "attitude_to_acceleration_unchecked",
    "euler_zyx",
    "rotation_zyx",
    "rotation_zyx_unchecked",
    "wrap_angle",
]

F = NDArray[np.float64]

#: Table I input bounds (m/s²) from which the default limits are derived.
_TABLE_I_U_MIN: tuple[float, float, float] = (-5.0, -5.0, -5.0)
_TABLE_I_U_MAX: tuple[float, float, float] = (5.0, 5.0, 7.0)


def _limits_from_box(u_min: ArrayLike, u_max: ArrayLike, g: float) -> tuple[float, float, float]:
    """``(max_tilt, thrust_min, thrust_max)`` that make every ``u`` in the box exactly achievable."""
    lo = vector("u_min", u_min, 3)
    hi = vector("u_max", u_max, 3)
    g = positive("g", g)
    if np.any(lo >= hi):
        raise ValueError(f"u_min must be below u_max elementwise, got u_min={lo.tolist()!r}, u_max={hi.tolist()!r}")
    t_lo = lo + np.array([0.0, 0.0, g])
    t_hi = hi + np.array([0.0, 0.0, g])
    if t_lo[2] <= 0.0:
        raise ValueError(
            f"u_min[2] must be above -g so that the thrust points up everywhere in the box, got "
            f"u_min[2]={lo[2]!r} with g={g!r}"
        )
    # The tilt of t is atan(‖t_xy‖ / t_z): largest at the horizontal corner of largest |x|, |y| and the
    # smallest vertical thrust.
    h_max = math.hypot(max(abs(t_lo[0]), abs(t_hi[0])), max(abs(t_lo[1]), abs(t_hi[1])))
    max_tilt = math.atan2(h_max, t_lo[2])
    # ‖t‖ over the box: smallest at the box point nearest the origin, largest at the farthest corner.
    nearest = np.clip(0.0, t_lo, t_hi)
    farthest = np.where(np.abs(t_lo) > np.abs(t_hi), t_lo, t_hi)
    return float(max_tilt), float(np.linalg.norm(nearest)), float(np.linalg.norm(farthest))


_DEFAULT_TILT, _DEFAULT_THRUST_MIN, _DEFAULT_THRUST_MAX = _limits_from_box(_TABLE_I_U_MIN, _TABLE_I_U_MAX, GRAVITY)


@dataclass(frozen=True)
class AttitudeLimits:
    """Limits of the attitude mapping and the yaw law.

    The defaults are derived from the MPC's Table I input box (``u_x, u_y ∈ [−5, 5]``,
    ``u_z ∈ [−5, 7]`` m/s², g = 9.81 m/s²) by :meth:`from_input_bounds`, so that every input the MPC
    can command is realised exactly and the saturation only catches inputs from elsewhere:

    - ``thrust_min = min ‖u + g e_z‖ = g − 5 = 4.81`` m/s² (at ``u = (0, 0, −5)``);
    - ``thrust_max = max ‖u + g e_z‖ = ‖(5, 5, 16.81)‖ ≈ 18.24`` m/s²;
    - ``max_tilt = atan(‖(5, 5)‖ / 4.81) ≈ 0.974`` rad (55.8°), the tilt of the box's corner with the
      largest horizontal and the smallest vertical thrust.

    Parameters
    ----------
    max_tilt : float
        Largest angle between the body z axis and the inertial z axis, rad, in (0, π/2).
    thrust_min, thrust_max : float
        Range of the body-z thrust acceleration ``a_b`` in m/s², ``0 ≤ thrust_min < thrust_max``.
    yaw_gain : float
        ``k_ψ`` in 1/s of the yaw law ``ψ̇_des = clip(k_ψ · wrap(ψ_des − ψ), ±max_yaw_rate)``.
    max_yaw_rate : float
        Yaw-rate command limit in rad/s.
    g : float
        Gravitational acceleration in m/s².
    """

    max_tilt: float = _DEFAULT_TILT
    thrust_min: float = _DEFAULT_THRUST_MIN
    thrust_max: float = _DEFAULT_THRUST_MAX
    yaw_gain: float = 1.0
    max_yaw_rate: float = 1.0
    g: float = GRAVITY

    def __post_init__(self) -> None:
        s = object.__setattr__
        tilt = positive("AttitudeLimits.max_tilt", self.max_tilt)
        if tilt >= 0.5 * math.pi:
            raise ValueError(f"AttitudeLimits.max_tilt must be below π/2 rad, got {self.max_tilt!r}")
        s(self, "max_tilt", tilt)
        t_min = nonneg("AttitudeLimits.thrust_min", self.thrust_min, unit="m/s²")
        s(self, "thrust_min", t_min)
        t_max = positive("AttitudeLimits.thrust_max", self.thrust_max)
        if t_max <= t_min:
            raise ValueError(
                f"AttitudeLimits.thrust_max must be above thrust_min, got thrust_max={self.thrust_max!r}, "
                f"thrust_min={self.thrust_min!r}"
            )
        s(self, "thrust_max", t_max)
        s(self, "yaw_gain", positive("AttitudeLimits.yaw_gain", self.yaw_gain))
        s(self, "max_yaw_rate", positive("AttitudeLimits.max_yaw_rate", self.max_yaw_rate))
        s(self, "g", positive("AttitudeLimits.g", self.g))

    @classmethod
    def from_input_bounds(
        cls, u_min: ArrayLike, u_max: ArrayLike, g: float = GRAVITY, **overrides: Any
    ) -> AttitudeLimits:
        """Limits under which every ``u`` in the box ``[u_min, u_max]`` is realised exactly.

        ``thrust_min``/``thrust_max`` are the smallest/largest ``‖u + g e_z‖`` over the box and
        ``max_tilt`` the largest tilt ``atan(‖t_xy‖ / t_z)`` over the box.

        Parameters
        ----------
        u_min, u_max : array_like, shape (3,)
            MPC input bounds in m/s²; ``u_min[2] > −g`` (the thrust must point up).
        g : float
            Gravitational acceleration in m/s².
        **overrides
            Other fields (``yaw_gain``, ``max_yaw_rate``).
        """
        tilt, t_min, t_max = _limits_from_box(u_min, u_max, g)
        return cls(max_tilt=tilt, thrust_min=t_min, thrust_max=t_max, g=g, **overrides)


def wrap_angle(angle: float) -> float:
    """``angle`` (rad) wrapped into [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def rotation_zyx(roll: float, pitch: float, yaw: float) -> F:
    """``C_gb = R_z(ψ) R_y(θ) R_x(φ)``: body → inertial rotation from Z-Y-X Euler angles.

    Parameters
    ----------
    roll, pitch, yaw : float
        ``φ``, ``θ``, ``ψ`` in rad.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    return rotation_zyx_unchecked(finite_scalar("roll", roll), finite_scalar("pitch", pitch), finite_scalar("yaw", yaw))


def rotation_zyx_unchecked(phi: float, theta: float, psi: float) -> F:
    """:func:`rotation_zyx` of angles already known to be finite floats (the loop's own, unchecked)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def euler_zyx(R: ArrayLike) -> tuple[float, float, float]:
    """Z-Y-X Euler angles of a rotation matrix (the inverse of :func:`rotation_zyx`).

    Parameters
    ----------
    R : array_like, shape (3, 3)
        ``C_gb``, body → inertial; orthonormal to 1e-6.

    Returns
    -------
    roll, pitch, yaw : float
        rad; ``roll, yaw ∈ (−π, π]``, ``pitch ∈ [−π/2, π/2]``. At gimbal lock (``|pitch| = π/2``) yaw is
        set to 0 and the whole rotation about z is put into roll.
    """
    m = matrix("R", R, (3, 3))
    (a, b, c), (d, e, f), (g, h, i) = rows = m.tolist()
    # RᵀR − I, one entry per pair of columns (symmetric), and det R as the triple product, on floats
    gram = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0), abs(c * c + f * f + i * i - 1.0),
               abs(a * b + d * e + g * h), abs(a * c + d * f + g * i), abs(b * c + e * f + h * i))
    if gram > 1e-6 or a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0.0:
        raise ValueError(f"R must be a rotation matrix (orthonormal, det +1), got {rows!r}")
    cos_pitch = math.hypot(a, d)
    pitch = math.atan2(-g, cos_pitch)
    if cos_pitch > 1e-12:
        roll = math.atan2(h, i)
        yaw = math.atan2(d, a)
    else:  # gimbal lock: R = [[0, ±s, ±c], [0, c, −s], [∓1, 0, 0]] with yaw := 0
        roll = math.atan2(-g * b, e)
        yaw = 0.0
    return roll, pitch, yaw


def acceleration_to_attitude(
    u: ArrayLike, yaw_des: float, yaw: float, limits: AttitudeLimits | None = None
) -> AttitudeCommand:
    """Inner-loop set-points that realise the net inertial acceleration ``u`` (Eq. 1).

    The thrust acceleration ``t = u + g e_z`` is realised exactly when it is achievable
    (tilt ``≤ max_tilt`` and ``thrust_min ≤ ‖t‖ ≤ thrust_max``). Otherwise ``t`` is replaced by the
    nearest achievable thrust vector (Euclidean projection onto the achievable set, ``saturated=True``):

    1. Tilt: if ``t`` leans more than ``max_tilt`` from vertical (including ``t_z ≤ 0``), its direction
       is turned, in the vertical plane that contains it (same horizontal heading), onto the cone
       ``tilt = max_tilt``, and its length becomes the projection ``‖t‖·cos(tilt − max_tilt)`` (zero when
       that is negative; straight down has no heading and becomes level). This never delivers less vertical thrust than asked for
       (``cos(α−m)cos m ≥ cos α`` for ``α ≥ m``): the horizontal part is what gives way.
    2. Thrust: the length is clipped into ``[thrust_min, thrust_max]`` along the (possibly turned)
       direction; a zero-length ``t`` becomes level thrust ``thrust_min``.

    Parameters
    ----------
    u : array_like, shape (3,)
        Net inertial acceleration in m/s² (gravity compensated, the MPC's input).
    yaw_des : float
        Desired yaw ``ψ_des`` in rad.
    yaw : float
        Current yaw ``ψ`` in rad (the roll and pitch are computed for this heading).
    limits : AttitudeLimits, optional
        Default ``AttitudeLimits()``.

    Returns
    -------
    AttitudeCommand
        roll, pitch in rad; yaw_rate in rad/s (the yaw law, clipped at ``max_yaw_rate``; this clip does
        not set ``saturated``); thrust_acc ``a_b`` in m/s².
    """
    lim = _DEFAULT_LIMITS if limits is None else limits
    ux, uy, uz = vector("u", u, 3).tolist()
    psi_des = finite_scalar("yaw_des", yaw_des)
    psi = finite_scalar("yaw", yaw)
    tx, ty, tz = ux, uy, uz + lim.g
    # t' = R_z(ψ)ᵀ t  (thrust in the yaw-aligned frame)
    cp, sp = math.cos(psi), math.sin(psi)
    px = cp * tx + sp * ty
    py = -sp * tx + cp * ty
    pz = tz
    h = math.hypot(px, py)  # horizontal thrust
    norm = math.hypot(h, pz)
    saturated = False
    tilt = math.atan2(h, pz)  # ∈ [0, π]
    if tilt > lim.max_tilt:
        saturated = True
        length = norm * math.cos(tilt - lim.max_tilt)
        norm = max(length, 0.0)
        if h > 0.0:  # direction on the cone, same heading: (sin m · t'_xy/‖t'_xy‖, cos m)
            s_m = math.sin(lim.max_tilt)
            px, py, pz = s_m * px / h, s_m * py / h, math.cos(lim.max_tilt)
        else:  # straight down: no heading to keep, level (the length is 0 → thrust_min below)
            px, py, pz = 0.0, 0.0, 1.0
    elif norm > 0.0:
        px, py, pz = px / norm, py / norm, pz / norm
    else:
        px, py, pz = 0.0, 0.0, 1.0
    # a thrust on the range's edge up to round-off (relative 1e-12) is met, not saturated
    if norm < lim.thrust_min:
        saturated = saturated or norm < lim.thrust_min * (1.0 - 1e-12)
        norm = lim.thrust_min
    elif norm > lim.thrust_max:
        saturated = saturated or norm > lim.thrust_max * (1.0 + 1e-12)
        norm = lim.thrust_max
    if norm == 0.0:  # thrust_min == 0 and nothing asked: level
        px, py, pz = 0.0, 0.0, 1.0
    # (px, py, pz) is now the unit thrust direction in the yaw frame: [sθcφ, −sφ, cθcφ]
    pitch = math.atan2(px, pz) + 0.0  # + 0.0: no signed zeros at hover
    roll = math.atan2(-py, math.hypot(px, pz)) + 0.0
    rate = lim.yaw_gain * wrap_angle(psi_des - psi)
    rate = min(max(rate, -lim.max_yaw_rate), lim.max_yaw_rate)
    return AttitudeCommand(roll=roll, pitch=pitch, yaw_rate=rate, thrust_acc=norm, saturated=saturated)


def attitude_to_acceleration(
    roll: float, pitch: float, yaw: float, thrust_acc: float, g: float = GRAVITY
) -> F:
    """Net inertial acceleration of an attitude and thrust: ``C_gb(φ, θ, ψ)[0, 0, a_b]ᵀ − g e_z``.

    Parameters
    ----------
    roll, pitch, yaw : float
        rad (Z-Y-X).
    thrust_acc : float
        ``a_b`` in m/s².
    g : float
        m/s².

    Returns
    -------
    ndarray, shape (3,)
        m/s².
    """
    return attitude_to_acceleration_unchecked(finite_scalar("roll", roll), finite_scalar("pitch", pitch),
                                     finite_scalar("yaw", yaw), finite_scalar("thrust_acc", thrust_acc),
                                     finite_scalar("g", g))


def attitude_to_acceleration_unchecked(phi: float, theta: float, psi: float, a_b: float, g: float) -> F:
    """:func:`attitude_to_acceleration` of finite floats (unchecked): the third column of
    :func:`rotation_zyx`, entry by entry with the same operations, times ``a_b``, minus ``g e_z``."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([(cp * st * cf + sp * sf) * a_b, (sp * st * cf - cp * sf) * a_b, ct * cf * a_b - g])


_DEFAULT_LIMITS = AttitudeLimits()
