"""The public validators: what each accepts, converts and refuses, and that the message names the field."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fovmpc import checks
from fovmpc.config import FieldOfView, MPCConfig

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(finite)
def test_finite_scalar_returns_the_float(x: float) -> None:
    assert checks.finite_scalar("a.b", x) == x
    assert type(checks.finite_scalar("a.b", np.float32(1.5))) is float


@pytest.mark.parametrize(
    ("value", "words"),
    [(math.nan, "must be finite"), (math.inf, "must be finite"), ("x", "must be a number"),
     (None, "must be a number"), ([1.0], "must be a number")],
)
def test_finite_scalar_refuses(value: object, words: str) -> None:
    with pytest.raises(ValueError, match=rf"^a\.b {words}, got {re.escape(repr(value))}$"):
        checks.finite_scalar("a.b", value)


@given(finite)
def test_positive_and_nonneg_split_at_zero(x: float) -> None:
    if x > 0.0:
        assert checks.positive("p", x) == x
    else:
        with pytest.raises(ValueError, match="^p must be positive"):
            checks.positive("p", x)
    if x >= 0.0:
        assert checks.nonneg("n", x) == x
    else:
        with pytest.raises(ValueError, match="^n must be ≥ 0, got"):
            checks.nonneg("n", x)
        with pytest.raises(ValueError, match="^n must be ≥ 0 s, got"):
            checks.nonneg("n", x, unit="s")


def test_boolean_takes_only_booleans() -> None:
    assert checks.boolean("f", True) is True and checks.boolean("f", np.bool_(False)) is False
    for bad in (0, 1, "true", None, 1.0):
        with pytest.raises(ValueError, match=f"^f must be true or false, got {bad!r}$"):
            checks.boolean("f", bad)


@given(st.integers(min_value=-(2**40), max_value=2**40))
def test_positive_int_and_seed(n: int) -> None:
    if n > 0:
        assert checks.positive_int("k", n) == n and checks.positive_int("k", float(n)) == n
    else:
        with pytest.raises(ValueError, match="^k must be a positive integer"):
            checks.positive_int("k", n)
    if n >= 0:
        assert checks.seed("s", np.int64(n)) == n
    else:
        with pytest.raises(ValueError, match="^s must be a non-negative integer"):
            checks.seed("s", n)


@pytest.mark.parametrize("bad", [True, 2.5, "3", None])
def test_integers_refuse_bools_and_fractions(bad: object) -> None:
    with pytest.raises(ValueError, match="^k must be a positive integer"):
        checks.positive_int("k", bad)
    with pytest.raises(ValueError, match="^s must be a non-negative integer"):
        checks.seed("s", 1.0 if bad is None else bad)


@given(st.lists(finite, min_size=3, max_size=3))
def test_vector_is_a_read_only_copy(values: list[float]) -> None:
    src = np.array(values)
    out = checks.vector("v", src, 3)
    np.testing.assert_array_equal(out, src)
    assert out.dtype == np.float64 and not out.flags.writeable and not np.shares_memory(out, src)


def test_vector_refuses_shape_type_and_non_finite() -> None:
    with pytest.raises(ValueError, match=r"^v must have shape \(3,\), got shape \(2,\)"):
        checks.vector("v", [1.0, 2.0], 3)
    with pytest.raises(ValueError, match="^v must be a sequence of 3 numbers"):
        checks.vector("v", ["a", "b", "c"], 3)
    with pytest.raises(ValueError, match=r"^v must be finite, got \[1.0, nan, 0.0\]"):
        checks.vector("v", [1.0, math.nan, 0.0], 3)
    kept = checks.vector("v", [1.0, math.nan, 0.0], 3, finite=False)  # the caller counts the NaN itself
    assert math.isnan(kept[1])


def test_matrix() -> None:
    out = checks.matrix("R", np.eye(3), (3, 3))
    assert out.shape == (3, 3) and not out.flags.writeable
    with pytest.raises(ValueError, match=r"^R must have shape \(3, 3\), got shape \(3,\)"):
        checks.matrix("R", np.zeros(3), (3, 3))
    with pytest.raises(ValueError, match="^R must be finite"):
        checks.matrix("R", np.full((2, 2), math.inf), (2, 2))
    with pytest.raises(ValueError, match="^R must be a 2×2 matrix"):
        checks.matrix("R", [[1.0, "x"], [0.0, 1.0]], (2, 2))


@given(st.lists(st.floats(min_value=1e-3, max_value=1e3), min_size=4, max_size=4), st.integers(0, 2**32 - 1))
def test_spd_accepts_a_congruent_diagonal(diag: list[float], seed: int) -> None:
    q, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((4, 4)))
    a = q @ np.diag(diag) @ q.T
    out = checks.spd("Q", a, 4)
    np.testing.assert_allclose(out, a, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(out, out.T)
    np.testing.assert_array_equal(checks.spd("Q", diag, 4), np.diag(diag))


def test_spd_refuses() -> None:
    with pytest.raises(ValueError, match="^Q must be symmetric"):
        checks.spd("Q", [[1.0, 0.5], [0.0, 1.0]], 2)
    with pytest.raises(ValueError, match=r"^Q must be positive definite \(smallest eigenvalue -1\)"):
        checks.spd("Q", [1.0, -1.0], 2)
    with pytest.raises(ValueError, match=r"^Q must have shape \(2, 2\) \(or \(2,\) for a diagonal\)"):
        checks.spd("Q", np.eye(3), 2)


def test_from_mapping_nests_dataclass_fields_and_refuses_unknown_keys() -> None:
    cfg = checks.from_mapping(MPCConfig, {"horizon": 4, "fov": {"z_max": 21.0}}, "t.toml: [mpc]")
    assert cfg.horizon == 4 and cfg.fov == FieldOfView(z_max=21.0)
    with pytest.raises(ValueError, match=r"^t.toml: \[mpc\].fov: unknown key\(s\) 'zmax'; known: tan_half_x"):
        checks.from_mapping(MPCConfig, {"fov": {"zmax": 21.0}}, "t.toml: [mpc]")
    with pytest.raises(ValueError, match=r"^mpc must be a table, got 3$"):
        checks.from_mapping(MPCConfig, 3, "mpc")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^MPCConfig.horizon must be a positive integer"):
        checks.from_mapping(MPCConfig, {"horizon": 0}, "mpc")


def test_known_keys_names_them_all() -> None:
    @dataclasses.dataclass(frozen=True)
    class Two:
        a: int = 0
        b: int = 0

    checks.known_keys(Two, {"a": 1}, "two")
    with pytest.raises(ValueError, match=r"^two: unknown key\(s\) 'c', 'd'; known: a, b$"):
        checks.known_keys(Two, {"d": 1, "c": 2, "a": 3}, "two")



def test_returned_names_the_call() -> None:
    np.testing.assert_array_equal(checks.returned("m.wind", (1, 2, 3), 3), [1.0, 2.0, 3.0])
    for bad in ([1.0, 2.0], [1.0, math.nan, 0.0], "abc", None):
        with pytest.raises(ValueError, match=r"^m\.wind must return a finite \(3,\), got "):
            checks.returned("m.wind", bad, 3)


def test_per_axis_broadcasts_a_scalar_and_checks_the_bound() -> None:
    np.testing.assert_array_equal(checks.per_axis("s", 0.5, 3, zero=True), [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(checks.per_axis("s", [0.0, 1.0, 2.0], 3, zero=True), [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match=r"^s must be positive, got \[0.0, 1.0, 2.0\]$"):
        checks.per_axis("s", [0.0, 1.0, 2.0], 3, zero=False)
    with pytest.raises(ValueError, match="^s must be ≥ 0, got -1.0$"):
        checks.per_axis("s", -1.0, 3, zero=True)
    with pytest.raises(ValueError, match=r"^s must have shape \(3,\)"):
        checks.per_axis("s", [1.0, 2.0], 3, zero=True)


def test_seed_and_std_dev_bounds() -> None:
    import pytest

    from fovmpc.checks import MAX_SEED, MAX_STD, seed, std_dev

    assert seed("s", MAX_SEED) == 2**63 - 1
    with pytest.raises(ValueError, match=r"^s must be at most 2\^63"):
        seed("s", MAX_SEED + 1)
    assert std_dev("sd", MAX_STD) == MAX_STD and math.isfinite(std_dev("sd", MAX_STD) ** 2)
    for bad in (1e300, float("inf"), -1.0, float("nan")):
        with pytest.raises(ValueError, match="^sd must"):
            std_dev("sd", bad)
    with pytest.raises(ValueError, match="^sd must"):
        std_dev("sd", 0.0, positive_only=True)
