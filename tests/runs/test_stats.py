"""Wilson and bootstrap intervals, and the run counts that would separate two arms."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import binomtest

from fovmpc.runs.stats import (
    Interval,
    bootstrap_mean,
    compare_means,
    compare_rates,
    runs_to_separate,
    separated,
    wilson,
)


@given(st.integers(1, 5000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_matches_scipy(kn):
    k, n = kn
    iv = wilson(k, n)
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert iv.value == k / n
    assert iv.lo == pytest.approx(ref.low, abs=1e-12)
    assert iv.hi == pytest.approx(ref.high, abs=1e-12)
    assert 0.0 <= iv.lo <= iv.value <= iv.hi <= 1.0


def test_wilson_edges_and_errors():
    assert wilson(0, 10).lo == 0.0 and wilson(10, 10).hi == 1.0
    assert wilson(0, 10).hi == pytest.approx(1.959963984540054**2 / (10 + 1.959963984540054**2))
    assert all(math.isnan(v) for v in (wilson(0, 0).value, wilson(0, 0).lo))
    for k, n in ((-1, 5), (6, 5), (0, -1)):
        with pytest.raises(ValueError, match=r"^(k|n) must"):
            wilson(k, n)


def test_bootstrap_is_seeded_and_matches_the_normal_interval():
    x = np.random.default_rng(5).normal(2.0, 1.5, 400)
    a, b = bootstrap_mean(x, seed=9), bootstrap_mean(x, seed=9)
    assert a == b and bootstrap_mean(x, seed=10) != a
    assert a.lo < a.value < a.hi and a.value == pytest.approx(x.mean())
    half = 1.959963984540054 * x.std(ddof=1) / math.sqrt(x.size)
    assert (a.hi - a.lo) / 2 == pytest.approx(half, rel=0.15)
    assert math.isnan(bootstrap_mean([np.nan], 1).value)
    with pytest.raises(ValueError, match="resamples"):
        bootstrap_mean(x, 1, resamples=0)


@given(st.floats(0, 1), st.floats(0, 1))
def test_runs_to_separate_separates(p, q):
    n = runs_to_separate(p, q)
    if p == q:
        assert n is None
        return
    if n is not None:
        assert separated(wilson(round(p * n), n), wilson(round(q * n), n))


def test_compare_rates():
    lower = compare_rates(1, 1000, 30, 1000)
    assert lower.verdict == "lower" and lower.runs_needed is None
    assert compare_rates(30, 1000, 1, 1000).verdict == "higher"
    # the example: 3 chains against 1 in 100 runs cannot be told apart
    und = compare_rates(1, 100, 3, 100)
    assert und.verdict == "undecided"
    assert und.runs_needed is not None and und.runs_needed > 100
    n = und.runs_needed
    assert compare_rates(round(0.01 * n), n, round(0.03 * n), n).verdict == "lower"
    assert compare_rates(2, 50, 2, 50).runs_needed is None


def test_compare_means():
    a, b = Interval(1.0, 0.9, 1.1), Interval(2.0, 1.9, 2.1)
    assert compare_means(a, b, 100).verdict == "lower"
    assert compare_means(b, a, 100).verdict == "higher"
    c = compare_means(Interval(1.0, 0.5, 1.5), Interval(1.5, 1.0, 2.0), 100)
    # half-widths sum to 1.0 against a difference of 0.5: four times the runs
    assert c.verdict == "undecided" and c.runs_needed == 400
