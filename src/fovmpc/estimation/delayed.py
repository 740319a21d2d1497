"""Fusing a position fix at its capture time: a camera's fix arrives ``latency`` s after the image was taken.

A fix of the quadrotor's position at time ``t_c`` that arrives at ``t_c + latency`` must not be fused as if it
measured the position now (the vehicle has moved by ``v·latency``, 0.5–1.5 m/s × 30–60 ms, several times the
fix's own error at 17 m). :class:`DelayedFusion` keeps a short history of the filter — per prediction step the
time, the input (measured acceleration and step), the fixes fused at that time and the estimate after them
(state and covariance) — and re-runs the filter forward from the capture time:

1. find the newest history entry at or before ``t_c``; a fix older than the oldest entry is refused and
   counted (:attr:`DelayedFusion.too_old`);
2. restore that entry's estimate; if ``t_c`` falls between two entries, predict to ``t_c`` with the next
   entry's input (the input is held over a step, so the mean is exact) and split that entry in two;
3. fuse the fix there (the innovation gate is judged against the prediction *at* ``t_c``, as it should be);
4. predict forward through the history with the stored inputs, re-fusing the fixes stored on the way, up
   to now.

On the linear model this is exactly the filter that had the fix at ``t_c`` (the re-run repeats the same
operations; tests hold it to 1e-12). A fix stamped at (or after: a clock a little ahead) the newest entry is
an ordinary update. A gated fix leaves the current estimate as it was.

The history is bounded: at most ``max_entries`` steps, and entries older than ``horizon_s`` before the newest
are dropped. The cost of a delayed fix is one re-run of at most that many 6×6 predictions.

The alternative — an exact delayed update from the cross-covariance ``Φ P(t_c)`` of the current and the
capture-time state — is cheaper but is exact only without fixes fused in between; the re-run handles those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import finite_scalar, positive, positive_int
from .kalman import KalmanFilter

__all__ = ["DelayedFusion"]

F64 = NDArray[np.float64]

#: s: stamps this close to an entry's time are at that time (absorbs the round-off of ``k·dt``)
_EPS = 1e-9


@dataclass
class _Entry:
    time: float  # s, after this entry's prediction
    accel: F64  # (3,) m/s², the input of the prediction that ended here (held over ``dt``)
    dt: float  # s, that prediction's step (0 for the first entry)
    x: F64  # (6,) the estimate after the fixes fused at ``time``
    P: F64  # (6, 6)
    fixes: list[tuple[F64, F64 | None]] = field(default_factory=list)  # (z, R) fused at ``time``


class DelayedFusion:
    """A short history of a :class:`KalmanFilter`, and fixes fused at their capture time.

    Parameters
    ----------
    kf : KalmanFilter
        The filter; :meth:`predict` and :meth:`update` drive it (call :meth:`reset` after resetting it).
    horizon_s : float
        s, how far back the history reaches (fixes older than that are refused).
    max_entries : int
        Most prediction steps kept (bounds the memory and the cost of a re-run).

    Attributes
    ----------
    too_old : int
        Fixes refused since :meth:`reset` because their capture time is older than the history.
    delayed : int
        Fixes fused at a capture time before the newest entry (re-runs) since :meth:`reset`.
    """

    def __init__(self, kf: KalmanFilter, horizon_s: float = 0.25, max_entries: int = 64) -> None:
        if not isinstance(kf, KalmanFilter):
            raise ValueError(f"DelayedFusion.kf must be a KalmanFilter, got {kf!r}")
        self.kf = kf
        self.horizon_s = positive("DelayedFusion.horizon_s", horizon_s)
        self.max_entries = positive_int("DelayedFusion.max_entries", max_entries)
        if self.max_entries < 2:
            raise ValueError(f"DelayedFusion.max_entries must be ≥ 2, got {max_entries!r}")
        self._hist: list[_Entry] = []
        self.reset()

    def reset(self, time: float | None = None) -> None:
        """Forget the history (after the filter was reset or re-acquired); ``time`` s: the filter's estimate
        now becomes the first entry (None: the first :meth:`predict` starts the history)."""
        self._hist = []
        self.too_old = 0
        self.delayed = 0
        if time is not None:
            self.mark(time)

    def mark(self, time: float) -> None:
        """Start the history afresh at ``time`` s with the filter's estimate now (after a re-acquisition)."""
        t = finite_scalar("time", time)
        kf = self.kf
        self._hist = [_Entry(t, np.zeros(3), 0.0, kf.state, kf.P)]

    @property
    def oldest(self) -> float:
        """s, the time of the oldest entry (NaN: no history)."""
        return self._hist[0].time if self._hist else math.nan

    @property
    def entries(self) -> int:
        """Entries in the history now."""
        return len(self._hist)

    # ------------------------------------------------------------------ the filter's steps
    def predict(self, a_world: F64, dt: float, time: float) -> None:
        """``kf.predict_unchecked(a_world, dt)`` and record the step ending at ``time`` s.

        Parameters
        ----------
        a_world : ndarray, shape (3,)
            m/s², finite (checked by the caller, as for :meth:`KalmanFilter.predict_unchecked`).
        dt : float
            s, positive.
        time : float
            s, the time the prediction reaches.
        """
        kf = self.kf
        h = self._hist
        if not h:  # the estimate before this step is the first entry
            h.append(_Entry(time - dt, np.zeros(3), 0.0, kf.state, kf.P))
        kf.predict_unchecked(a_world, dt)
        h.append(_Entry(float(time), np.array(a_world, dtype=float), float(dt), kf.state, kf.P))
        # bounded: by count, and by age (keep one entry at or before the horizon's start)
        excess = len(h) - self.max_entries
        if excess > 0:
            del h[:excess]
        start = h[-1].time - self.horizon_s
        k = 0
        while k + 1 < len(h) and h[k + 1].time <= start:
            k += 1
        if k:
            del h[:k]

    def update(self, p_meas: ArrayLike, covariance: ArrayLike | None, nis_gate: float, stamp: float) -> bool:
        """Fuse a fix captured at ``stamp`` s (see the module docstring); whether it was fused.

        Parameters
        ----------
        p_meas : array_like, shape (3,)
            m.
        covariance : array_like, shape (3, 3), or None
            m² (None: the filter's configured noise).
        nis_gate : float
            The innovation gate of :meth:`KalmanFilter.update`.
        stamp : float
            s, the capture time, finite.

        Returns
        -------
        bool
            False when gated, skipped as non-finite (the filter counts both) or older than the history
            (:attr:`too_old`).
        """
        kf = self.kf
        h = self._hist
        t = float(stamp)
        if not h or t >= h[-1].time - _EPS:
            fused = kf.update(p_meas, covariance, nis_gate)
            if fused and h:
                e = h[-1]
                e.fixes.append(self._fix_of(p_meas, covariance))
                e.x, e.P = kf.state, kf.P
            return fused
        if t < h[0].time - _EPS:
            self.too_old += 1
            return False
        i = len(h) - 1
        while h[i].time > t + _EPS:
            i -= 1
        x_now, P_now = kf.state, kf.P
        e = h[i]
        kf.restore(e.x, e.P)
        if abs(e.time - t) > _EPS:
            # between entries i and i + 1: split i + 1 at the capture time (the same input on both parts)
            nxt = h[i + 1]
            kf.predict_unchecked(nxt.accel, t - e.time)
            e = _Entry(t, nxt.accel, t - e.time, kf.state, kf.P)
            rest = nxt.time - t
            if rest <= _EPS:
                raise AssertionError("unreachable: the capture time is before the next entry")
            h.insert(i + 1, e)
            i += 1
            nxt.dt = rest
        # the diagnostics are the new fix's; the re-fused fixes below must not count again
        fused = kf.update(p_meas, covariance, nis_gate)
        if not fused:
            kf.restore(x_now, P_now)
            return False
        innovation, innovation_cov, nis, updates = kf.innovation, kf.innovation_cov, kf.nis, kf.updates
        e.fixes.append(self._fix_of(p_meas, covariance))
        e.x, e.P = kf.state, kf.P
        for e in h[i + 1:]:
            kf.predict_unchecked(e.accel, e.dt)
            for z, R in e.fixes:
                kf.update(z, R)
            e.x, e.P = kf.state, kf.P
        kf.innovation, kf.innovation_cov, kf.nis, kf.updates = innovation, innovation_cov, nis, updates
        self.delayed += 1
        return True

    @staticmethod
    def _fix_of(p_meas: ArrayLike, covariance: ArrayLike | None) -> tuple[F64, F64 | None]:
        z = np.array(p_meas, dtype=float)
        return z, None if covariance is None else np.array(covariance, dtype=float)
