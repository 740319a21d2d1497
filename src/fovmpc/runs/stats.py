"""How sure a Monte Carlo number is: Wilson intervals for rates, seeded bootstrap intervals for means,
and how many runs it would take for two arms' intervals to separate.

Every function is deterministic: the bootstrap draws from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "Interval",
    "Comparison",
    "Z95",
    "wilson",
    "bootstrap_mean",
    "separated",
    "compare_rates",
    "compare_means",
    "runs_to_separate",
]

#: Two-sided 95 % standard normal quantile.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Interval:
    """An estimate with a two-sided interval: ``lo ≤ value ≤ hi`` (NaN everywhere when there is no data)."""

    value: float
    lo: float
    hi: float

    def __str__(self) -> str:
        return f"{self.value:.3g} [{self.lo:.3g}, {self.hi:.3g}]"


def wilson(k: int, n: int, z: float = Z95) -> Interval:
    """Rate ``k / n`` with its Wilson score interval (95 % by default).

    Parameters
    ----------
    k : int
        Successes (e.g. runs ending in a chain of failures), ``0 ≤ k ≤ n``.
    n : int
        Trials (runs), ``n ≥ 0``; ``n = 0`` gives NaNs.
    z : float
        Normal quantile of the interval (``Z95``: 95 %).

    Returns
    -------
    Interval
        ``value = k/n``; ``lo, hi`` the Wilson bounds, inside [0, 1].

    Raises
    ------
    ValueError
        If ``n < 0`` or ``k`` is outside ``[0, n]``.
    """
    if n < 0:
        raise ValueError(f"n must be ≥ 0, got {n!r}")
    if not 0 <= k <= n:
        raise ValueError(f"k must be in [0, n={n}], got {k!r}")
    if n == 0:
        return Interval(math.nan, math.nan, math.nan)
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n)) / denom
    # at k = 0 (k = n) the bound is exactly 0 (1); clamp the rounding
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return Interval(p, lo, hi)


def bootstrap_mean(x: ArrayLike, seed: int, resamples: int = 2000, level: float = 0.95) -> Interval:
    """Mean of ``x`` with a percentile bootstrap interval (resampling the runs, seeded).

    Parameters
    ----------
    x : array_like, shape (n,)
        One number per run (a margin in m, an error in m, a fraction); NaNs are dropped.
    seed : int
        Seed of the resampling (the same seed gives the same interval).
    resamples : int
        Bootstrap resamples, ≥ 1.
    level : float
        Coverage of the interval, in (0, 1).

    Returns
    -------
    Interval
        The sample mean and the ``(1 − level)/2`` and ``(1 + level)/2`` percentiles of the resampled means;
        NaNs when no finite value is left.
    """
    if resamples < 1:
        raise ValueError(f"resamples must be ≥ 1, got {resamples!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    v = np.asarray(x, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, size=(resamples, v.size))
    means = v[idx].mean(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return Interval(float(v.mean()), float(lo), float(hi))


def separated(a: Interval, b: Interval) -> bool:
    """Whether two intervals are disjoint (NaN intervals never separate)."""
    return bool(a.hi < b.lo or b.hi < a.lo)


@dataclass(frozen=True)
class Comparison:
    """Two arms' rates side by side.

    Attributes
    ----------
    a, b : Interval
        Wilson intervals of arm a and arm b.
    verdict : {"lower", "higher", "undecided"}
        ``"lower"``: a's interval lies wholly below b's; ``"higher"``: wholly above; ``"undecided"``: the
        intervals overlap, the runs cannot tell the arms apart at this count.
    runs_needed : int or None
        When undecided: runs per arm at which the intervals would separate if the observed rates held
        (None when the observed rates are equal: no count separates them).
    """

    a: Interval
    b: Interval
    verdict: Literal["lower", "higher", "undecided"]
    runs_needed: int | None


def runs_to_separate(p_a: float, p_b: float, z: float = Z95, limit: int = 10**9) -> int | None:
    """Smallest runs per arm ``n`` at which Wilson intervals of the rates ``p_a`` and ``p_b`` (each
    observed as ``round(p·n)`` of ``n``) are disjoint; None when ``p_a == p_b`` or beyond ``limit``.

    A doubling search refined by bisection; the bounds move monotonically with ``n`` only up to the
    rounding of ``p·n``, so the answer is exact to within that rounding (an estimate of the count, as
    the observed rates themselves are).
    """
    for name, p in (("p_a", p_a), ("p_b", p_b)):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {p!r}")
    if p_a == p_b:
        return None

    def sep(n: int) -> bool:
        return separated(wilson(round(p_a * n), n, z), wilson(round(p_b * n), n, z))

    hi = 1
    while not sep(hi):
        hi *= 2
        if hi > limit:
            return None
    lo = hi // 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if sep(mid):
            hi = mid
        else:
            lo = mid
    return hi


def compare_rates(k_a: int, n_a: int, k_b: int, n_b: int, z: float = Z95) -> Comparison:
    """Compare arm a's rate ``k_a / n_a`` with arm b's ``k_b / n_b`` by their Wilson intervals.

    Returns
    -------
    Comparison
        See :class:`Comparison`; ``runs_needed`` is filled only when the verdict is undecided.
    """
    a, b = wilson(k_a, n_a, z), wilson(k_b, n_b, z)
    if a.hi < b.lo:
        return Comparison(a, b, "lower", None)
    if b.hi < a.lo:
        return Comparison(a, b, "higher", None)
    need = runs_to_separate(a.value, b.value, z) if n_a and n_b else None
    return Comparison(a, b, "undecided", need)


def compare_means(a: Interval, b: Interval, n: int) -> Comparison:
    """Compare two means by their (bootstrap) intervals, each from ``n`` runs.

    When the intervals overlap, ``runs_needed`` scales ``n`` by the squared ratio of the summed
    half-widths to the observed difference (intervals shrink as 1/√n): the count at which they would
    separate if the means and spreads held. None when the means are equal or an interval is NaN.
    """
    if a.hi < b.lo:
        return Comparison(a, b, "lower", None)
    if b.hi < a.lo:
        return Comparison(a, b, "higher", None)
    diff = abs(a.value - b.value)
    half = (a.hi - a.lo) / 2 + (b.hi - b.lo) / 2
    if not (math.isfinite(diff) and math.isfinite(half)) or diff == 0.0 or n <= 0:
        return Comparison(a, b, "undecided", None)
    return Comparison(a, b, "undecided", max(n + 1, math.ceil(n * (half / diff) ** 2)))
