"""Pushes: the one schedule that applies a run's :class:`~fovmpc.world.spec.PushSpec` s to a plant.

Two kinds (one type, :class:`~fovmpc.world.spec.PushSpec`), each acting in one of two ways (``model``):

- a velocity impulse ``delta_v`` (m/s): with ``model = "force"`` the constant external force per unit mass
  ``delta_v / contact`` over the ``contact`` s from the step it falls in (spread over whole steps: the part
  of a step it covers, ``delta_v`` exactly in total); with ``"kinematic"`` added to the velocity at once
  (``plant.push``);
- the paper's hand push (Fig. 4): from its ``time`` a hand moves along a cubic Hermite path over
  ``duration`` s to ``margin`` m from ``face`` (:func:`place_near_face`), arriving moving outward at
  ``speed`` m/s, and lets go there. With ``"force"`` the hand holds the vehicle by a stiff critically damped
  spring moving along the path, ``a = a_h + ω²(p_h − p) + 2ω(v_h − v)`` per unit mass with ``ω`` = :data:`HAND_OMEGA` (at most
  ``0.5/dt``, which keeps the step-wise force stable on coarse steps); the controller keeps flying against
  it and the accelerometer measures the hand's reaction. With ``"kinematic"`` the hand sets position and
  velocity every step (``plant.place``), which the accelerometer cannot see.

A force acts through the plant's dynamics (``plant.set_external``, held over the step): it enters the
plant's acceleration, hence its ``state().acceleration`` and the IMU's specific force, like any other
force; a real hand is felt the same way. The schedule works on anything with ``state()`` (``.position``,
``.velocity``), ``push``, ``place`` and ``set_external``: every :class:`~fovmpc.vehicle.base.Plant` and the
model plant (:class:`~fovmpc.world.model_plant.ModelPlant`). The offline loop and the real-time simulator
node call :meth:`PushSchedule.apply` at the start of each step, before sensing, so both see the same pushes.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..config import FieldOfView
from .spec import FACES, PushSpec

F = NDArray[np.float64]

__all__ = ["HAND_OMEGA", "Pushable", "PushSchedule", "place_near_face"]

#: rad/s, natural frequency of the hand's critically damped grip (per unit mass: a stiffness of
#: ``ω² = 900 s⁻²``; the vehicle lags the hand by ``a/ω²``, 5.6 mm for 5 m/s² of thrust against it).
HAND_OMEGA: float = 30.0
#: Largest ``ω·dt`` of the step-wise spring (the explicit update is stable below 1).
_MAX_OMEGA_DT = 0.5


class Pushable(Protocol):
    """What a push acts on (every plant)."""

    def state(self) -> Any:
        """The true state now (with ``position`` (3,) m and ``velocity`` (3,) m/s)."""

    def push(self, delta_v: F) -> None:
        """Add ``delta_v`` (3,) m/s to the velocity."""

    def place(self, position: F, velocity: F) -> None:
        """Set position (3,) m and velocity (3,) m/s now."""

    def set_external(self, acceleration: F) -> None:
        """An external force per unit mass (3,) m/s², acting through the dynamics until changed."""


def place_near_face(position: F, velocity: F, fov: FieldOfView, push: PushSpec) -> tuple[F, F]:
    """Where the hand push leaves the vehicle: moved along the face's axis (x for ``±x``, …) until it is
    ``push.margin`` m from ``push.face``, with the velocity along that axis set so that the outward normal
    velocity is ``push.speed`` m/s (the other components are kept).

    Parameters
    ----------
    position : ndarray, shape (3,)
        m, where the hand takes the vehicle.
    velocity : ndarray, shape (3,)
        m/s.
    fov : FieldOfView
    push : PushSpec
        A hand push (``face`` set).

    Returns
    -------
    position, velocity : ndarray, shape (3,)
        m and m/s at the release.

    Raises
    ------
    ValueError
        When ``push`` is not a hand push, or the landing point is not strictly inside the field of view.
    """
    if push.face is None or push.margin is None:
        raise ValueError(f"place_near_face needs a hand push (face, margin), got delta_v={push.delta_v!r}")
    a, c = fov.halfspaces()
    row = FACES.index(push.face)
    axis = row // 2
    n = a[row] / np.linalg.norm(a[row])
    off = c[row] / np.linalg.norm(a[row])
    dist = off - n @ position
    p = np.array(position, dtype=float)
    v = np.array(velocity, dtype=float)
    p[axis] += (dist - push.margin) / n[axis]
    v[axis] += (push.speed - n @ v) / n[axis]
    if not fov.contains(p) or abs(fov.margin(p) - push.margin) > 1e-9 * max(1.0, push.margin):
        raise ValueError(
            f"push at t={push.time} s to {push.margin} m from face {push.face} does not land inside the field "
            f"of view {push.margin} m from that face (it would land at {np.round(p, 3).tolist()})"
        )
    return p, v


class PushSchedule:
    """Applies a run's pushes step by step: impulses (forces over their contact time, or at once) and hand
    pushes (a spring toward the hand's path, or the path itself).

    A push belongs to the first step ``[t, t + dt)`` with ``push.time < t + dt/2`` (robust to the round-off
    of ``k·dt``); every impulse due is started at once. While a hand push carries the vehicle, later pushes
    wait for its release.

    Parameters
    ----------
    pushes : sequence of PushSpec
    fov : FieldOfView
        Where the hand pushes aim (the controller's field of view).
    """

    def __init__(self, pushes: tuple[PushSpec, ...] | list[PushSpec], fov: FieldOfView) -> None:
        items = tuple(pushes)
        for i, p in enumerate(items):
            if not isinstance(p, PushSpec):
                raise ValueError(f"PushSchedule.pushes[{i}] must be a PushSpec, got {p!r}")
        if not isinstance(fov, FieldOfView):
            raise ValueError(f"PushSchedule.fov must be a FieldOfView, got {fov!r}")
        self.pushes: tuple[PushSpec, ...] = tuple(sorted(items, key=lambda q: q.time))
        self._fov = fov
        self._pending = list(self.pushes)
        self._carry: tuple[PushSpec, float, F, F, F, F] | None = None
        self._impulses: list[tuple[F, float, float]] = []  # (delta_v, contact s, fraction still to come)
        self._external_on = False
        self._last_external = np.zeros(3)

    @property
    def times(self) -> tuple[float, ...]:
        """Start times of the pushes in s (the run log's ``events``)."""
        return tuple(p.time for p in self.pushes)

    @property
    def external(self) -> F:
        """The external force per unit mass (3,) m/s² the last :meth:`apply` set on the plant (zeros: none)."""
        return self._last_external.copy()

    def apply(self, plant: Pushable, t: float, dt: float) -> bool:
        """Act on ``plant`` at the start of the step ``[t, t + dt)`` (s).

        Returns
        -------
        bool
            Whether the plant's state was changed now (a kinematic push); a force changes it only through
            the step that follows.
        """
        moved = False
        force = np.zeros(3)
        while self._carry is None and self._pending and self._pending[0].time < t + 0.5 * dt:
            p = self._pending.pop(0)
            if p.delta_v is not None:
                dv = np.asarray(p.delta_v, dtype=float)
                if p.model == "kinematic":
                    plant.push(dv)
                    moved = True
                else:
                    self._impulses.append((dv, p.contact, 1.0))
                continue
            st = plant.state()
            position = np.array(st.position, dtype=float)
            velocity = np.array(st.velocity, dtype=float)
            p1, v1 = place_near_face(position, velocity, self._fov, p)
            self._carry = (p, t, position, velocity, p1, v1)
        if self._impulses:
            left = []
            for dv, contact, rest in self._impulses:
                frac = min(rest, dt / contact)
                if rest - frac < 1e-9:
                    frac = rest
                force += dv * (frac / dt)
                if rest - frac > 0.0:
                    left.append((dv, contact, rest - frac))
            self._impulses = left
        if self._carry is not None:
            p, t0, p0, v0, p1, v1 = self._carry
            T = p.duration
            s = min(max((t - t0) / T, 0.0), 1.0)
            if s >= 1.0 - 1e-9:
                self._carry = None
                if p.model == "kinematic":
                    plant.place(p1.copy(), v1.copy())
                    moved = True
            else:
                # cubic Hermite from (p0, v0) to (p1, v1) over T
                h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
                d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
                pos = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
                vel = (d00 * p0 + d01 * p1) / T + d10 * v0 + d11 * v1
                acc = ((12 * s - 6) * (p0 - p1) / T + (6 * s - 4) * v0 + (6 * s - 2) * v1) / T
                if p.model == "kinematic":
                    plant.place(pos, vel)
                    moved = True
                else:
                    st = plant.state()
                    w = min(HAND_OMEGA, _MAX_OMEGA_DT / dt)
                    force += acc + w * w * (pos - np.asarray(st.position, dtype=float)) + 2.0 * w * (
                        vel - np.asarray(st.velocity, dtype=float))
        on = bool(np.any(force != 0.0))
        if on or self._external_on:
            plant.set_external(force)
            self._external_on = on
        self._last_external = force
        return moved
