"""The MPC's 9-state from a position/velocity estimate: error, rate and the error integral.

Per axis the model's third row (Eq. 2) is ``I_{k+1} = I_k + dT·e_k + dT²/2·v_k + dT³/6·u_k``: the exact
integral of the error over a step with constant acceleration. :class:`MPCStateBuilder` accumulates the
same quantity over the *actual* interval between two estimates (the control period, not the model step)::

    I⁺ = I + dt·e + dt²/2·v        (e, v: the previous estimate)

The ``dt³/6·u`` term is left out (at 100 Hz it is below 2·10⁻⁷ m·s per m/s² of acceleration), so the
builder does not depend on the input.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import nonneg, per_axis, vector
from ..model import INT, NX, POS, VEL

__all__ = ["MPCStateBuilder"]

F = NDArray[np.float64]


class MPCStateBuilder:
    """Builds ``x = [e_x v_x I_x  e_y v_y I_y  e_z v_z I_z]`` from successive estimates.

    Parameters
    ----------
    reference : array_like, shape (3,)
        Hover reference ``p_ref`` in m (``e = p − p_ref``).
    integral_limit : float or array_like of shape (3,), optional
        Anti-windup clamp in m·s: after each step ``I`` is clipped into ``[−limit, limit]`` per axis.
        ``None`` (default): no clamp. The MPC already weighs ``I`` in ``Q`` and the barrier bounds ``e``,
        so the integral only winds up under a persistent unmodelled force; the clamp bounds how far
        the MPC then leans against it (and how long it overshoots once the force is gone).

    Attributes
    ----------
    integral : ndarray, shape (3,)
        Current ``I`` in m·s (read-only view).
    """

    def __init__(self, reference: ArrayLike, integral_limit: float | ArrayLike | None = None) -> None:
        self.reference = vector("reference", reference, 3)
        if integral_limit is None:
            self.integral_limit: F | None = None
        else:
            self.integral_limit = per_axis("integral_limit", integral_limit, 3, zero=False)
        self._I = np.zeros(3)
        self._e = np.zeros(3)
        self._v = np.zeros(3)
        self._has_prev = False

    def reset(self, integral: ArrayLike | None = None) -> None:
        """Forget the previous estimate; set ``I`` to ``integral`` (3,) m·s (default zeros)."""
        self._I[:] = 0.0 if integral is None else vector("integral", integral, 3)
        self._has_prev = False

    @property
    def integral(self) -> F:
        """Current error integral (3,) in m·s (a copy)."""
        return self._I.copy()

    def update(self, position: ArrayLike, velocity: ArrayLike, dt: float, reference: ArrayLike | None = None,
               reference_velocity: ArrayLike | None = None) -> F:
        """Advance the integral over ``dt`` and return the 9-state at the new estimate.

        Parameters
        ----------
        position : array_like, shape (3,)
            Estimated position in m.
        velocity : array_like, shape (3,)
            Estimated velocity in m/s.
        dt : float
            Time since the previous call in s, ``≥ 0`` (ignored on the first call after :meth:`reset`).
        reference, reference_velocity : array_like, shape (3,), optional
            A moving reference ``p_ref`` (m) and its rate ``ṗ_ref`` (m/s) at this estimate (a driving ground
            robot, docs/design.md §6): ``e = p − p_ref``, ``ė = v − ṗ_ref``. Default: the fixed ``reference``, at rest.

        Returns
        -------
        ndarray, shape (9,)
            The error state (a new array).
        """
        p = vector("position", position, 3)
        v = vector("velocity", velocity, 3)
        step = nonneg("dt", dt, unit="s")
        ref = None if reference is None else vector("reference", reference, 3)
        ref_v = None if reference_velocity is None else vector("reference_velocity", reference_velocity, 3)
        return self.update_unchecked(p, v, step, ref, ref_v)

    def update_unchecked(self, p: F, v: F, step: float, reference: F | None = None,
                         reference_velocity: F | None = None) -> F:
        """:meth:`update` without its argument checks, for a caller whose inputs are already valid (the
        controller passes its own filter's estimates, finite by construction).

        Parameters
        ----------
        p, v : ndarray, shape (3,), float64
            Estimated position (m) and velocity (m/s), finite (not checked).
        step : float
            Time since the previous call in s, finite and ``≥ 0`` (not checked).
        reference, reference_velocity : ndarray, shape (3,), optional
            As for :meth:`update` (not checked).

        Returns
        -------
        ndarray, shape (9,)
            The error state, as :meth:`update` returns it.
        """
        if self._has_prev:
            # I⁺ = I + dt·e + dt²/2·v   (A's third row, previous e and v)
            self._I += step * self._e + (0.5 * step * step) * self._v
            if self.integral_limit is not None:
                np.clip(self._I, -self.integral_limit, self.integral_limit, out=self._I)
        np.subtract(p, self.reference if reference is None else reference, out=self._e)
        self._v[:] = v
        if reference_velocity is not None:
            self._v -= reference_velocity
        self._has_prev = True
        x = np.empty(NX)
        x[POS] = self._e
        x[VEL] = self._v
        x[INT] = self._I
        return x

    def hold(self, position: ArrayLike, velocity: ArrayLike, reference: ArrayLike | None = None,
             reference_velocity: ArrayLike | None = None) -> F:
        """The 9-state at this estimate without advancing the integral (used while it is frozen).

        The estimate becomes the previous one for the next :meth:`update`.
        """
        return self.update(position, velocity, 0.0, reference, reference_velocity)
