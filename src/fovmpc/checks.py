"""Validators for user input: the only copy, used by every config class and public entry point.

Each function takes the name a user would recognise (``"MPCConfig.dt"``, ``"noise.position_std"``,
``"LinearPlant.reset: position"``) and the value, returns the value converted (``float``, ``int``, a
read-only ``float64`` array, ...) and raises :class:`ValueError` whose one-line message names the field and
the value. None of them logs, warns or returns NaN.

This module is the bottom layer of the package: it imports nothing from :mod:`fovmpc`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "boolean",
    "finite_scalar",
    "from_mapping",
    "known_keys",
    "matrix",
    "nonneg",
    "per_axis",
    "positive",
    "positive_int",
    "returned",
    "seed",
    "spd",
    "vector",
]

T = TypeVar("T")


def finite_scalar(name: str, value: Any) -> float:
    """``value`` as a finite ``float``.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : Any
        Anything ``float()`` accepts.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        Not a number, or NaN / ±inf.
    """
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def positive(name: str, value: Any) -> float:
    """``value`` as a finite ``float > 0``; :class:`ValueError` otherwise (see :func:`finite_scalar`)."""
    out = finite_scalar(name, value)
    if out <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return out


def nonneg(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a finite ``float ≥ 0``; :class:`ValueError` otherwise.

    ``unit`` (e.g. ``"s"``) is shown after the bound in the message: "t must be ≥ 0 s, got -1".
    """
    out = finite_scalar(name, value)
    if out < 0.0:
        bound = f"0 {unit}" if unit else "0"
        raise ValueError(f"{name} must be ≥ {bound}, got {value!r}")
    return out


def boolean(name: str, value: Any) -> bool:
    """``value`` as a ``bool``; only ``bool`` and ``numpy.bool_`` are accepted (not 0/1, not strings).

    Raises
    ------
    ValueError
        Anything else.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def _integer(name: str, value: Any, lowest: int, what: str, integral_float: bool) -> int:
    if integral_float and isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def positive_int(name: str, value: Any) -> int:
    """``value`` as an ``int ≥ 1``; an integral ``float`` (``10.0``, e.g. from JSON) is accepted.

    Raises
    ------
    ValueError
        Not an integer (``bool`` counts as not an integer), or ``≤ 0``.
    """
    return _integer(name, value, 1, "a positive integer", integral_float=True)


MAX_SEED = 2**63 - 1
"""The largest seed: a run record stores its seed as a 64-bit integer."""


def seed(name: str, value: Any) -> int:
    """A random seed: an ``int`` in ``[0, 2⁶³ − 1]`` (``bool`` and floats are refused).

    Raises
    ------
    ValueError
        Anything else (one line naming ``name`` and the value).
    """
    out = _integer(name, value, 0, "a non-negative integer", integral_float=False)
    if out > MAX_SEED:
        raise ValueError(f"{name} must be at most 2^63 - 1 = {MAX_SEED}, got {value!r}")
    return out


MAX_STD = 1.0e100
"""The largest standard deviation accepted: its square (a variance, a covariance entry) and sums of a few
squares stay finite."""


def std_dev(name: str, value: Any, positive_only: bool = False) -> float:
    """A standard deviation: a finite ``float ≥ 0`` (``> 0`` with ``positive_only``) of at most :data:`MAX_STD`,
    so that the variance made of it is finite, not ``inf``.

    Raises
    ------
    ValueError
        One line naming ``name`` and the value.
    """
    out = positive(name, value) if positive_only else nonneg(name, value)
    if out > MAX_STD:
        raise ValueError(f"{name} must be at most {MAX_STD:g} (its square is a variance), got {value!r}")
    return out


def vector(name: str, value: Any, length: int, *, finite: bool = True) -> NDArray[np.float64]:
    """``value`` as a read-only ``float64`` array of shape ``(length,)`` (a copy).

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : array_like, shape (length,)
    length : int
        Required number of elements.
    finite : bool, optional
        Refuse NaN and ±inf (default). ``False`` leaves that check to the caller (e.g. a filter that
        counts and skips non-finite fixes).

    Returns
    -------
    ndarray, shape (length,)
        Read-only.

    Raises
    ------
    ValueError
        Not numeric, wrong shape, or (with ``finite``) not finite.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of {length} numbers, got {value!r}") from None
    if arr.shape != (length,):
        raise ValueError(f"{name} must have shape ({length},), got shape {arr.shape}: {value!r}")
    if finite and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()!r}")
    arr.setflags(write=False)
    return arr


def per_axis(name: str, value: Any, length: int, *, zero: bool) -> NDArray[np.float64]:
    """A scalar (the same on every axis) or a ``(length,)`` vector, each element ``≥ 0`` (``zero=True``)
    or ``> 0`` (``zero=False``); returned as a read-only ``(length,)`` array.

    Raises
    ------
    ValueError
        Not finite, wrong shape, or an element below the bound (the message gives ``value`` as passed).
    """
    if np.ndim(value) == 0:
        arr = np.full(length, finite_scalar(name, value))
    else:
        arr = np.array(vector(name, value, length))
    if np.any(arr < 0.0) or (not zero and np.any(arr == 0.0)):
        raise ValueError(f"{name} must be {'≥ 0' if zero else 'positive'}, got {value!r}")
    arr.setflags(write=False)
    return arr


def returned(name: str, value: Any, length: int) -> NDArray[np.float64]:
    """What a user-supplied model returned (e.g. ``wind(t)``), as a new finite ``float64`` array.

    Parameters
    ----------
    name : str
        The call, as the message should name it (``"RotorPyPlant.wind.wind"``).
    value : array_like, shape (length,)
    length : int

    Raises
    ------
    ValueError
        ``"<name> must return a finite (<length>,), got …"`` for any other shape, type or a non-finite value.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)
    if arr.shape != (length,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must return a finite ({length},), got {value!r}")
    return arr


def matrix(name: str, value: Any, shape: tuple[int, int], *, finite: bool = True) -> NDArray[np.float64]:
    """``value`` as a read-only ``float64`` array of the given 2-D ``shape`` (a copy).

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : array_like, shape ``shape``
    shape : (int, int)
        Required shape.
    finite : bool, optional
        Refuse NaN and ±inf (default).

    Raises
    ------
    ValueError
        Not numeric, wrong shape, or (with ``finite``) not finite.
    """
    rows, cols = shape
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a {rows}×{cols} matrix, got {value!r}") from None
    if arr.shape != (rows, cols):
        raise ValueError(f"{name} must have shape ({rows}, {cols}), got shape {arr.shape}")
    if finite and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()!r}")
    arr.setflags(write=False)
    return arr


def spd(name: str, value: Any, n: int) -> NDArray[np.float64]:
    """A symmetric positive definite ``n×n`` matrix (a length-``n`` vector means its diagonal).

    Returns
    -------
    ndarray, shape (n, n)
        Read-only, exactly symmetric (``(A + Aᵀ)/2`` of the input, which is symmetric to 1e-12).

    Raises
    ------
    ValueError
        Wrong shape, not finite, not symmetric, or not positive definite (the message gives the smallest
        eigenvalue).
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a {n}×{n} matrix, got {value!r}") from None
    if arr.shape == (n,):
        arr = np.diag(arr)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}) (or ({n},) for a diagonal), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()!r}")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12):
        raise ValueError(f"{name} must be symmetric, got {arr.tolist()!r}")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(arr).min()
        raise ValueError(
            f"{name} must be positive definite (smallest eigenvalue {eig:.3g}), got {arr.tolist()!r}"
        ) from None
    arr = 0.5 * (arr + arr.T)
    arr.setflags(write=False)
    return arr


def _nested_type(f: dataclasses.Field[Any]) -> type | None:
    """The dataclass type of a field whose default is a dataclass instance (None otherwise)."""
    if f.default is not dataclasses.MISSING:
        default = f.default
    elif f.default_factory is not dataclasses.MISSING:
        default = f.default_factory()
    else:
        return None
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return type(default)
    return None


def known_keys(cls: type, data: Mapping[str, Any], where: str) -> None:
    """Check that ``data`` is a mapping whose keys are all fields of the dataclass ``cls``.

    Raises
    ------
    ValueError
        ``data`` is not a mapping (``"<where> must be a table"``), or it has unknown keys (the message
        names them and lists the known ones), or a key the class lists in its ``RENAMED`` class attribute
        (old key → what replaces it; the message says so in one line).
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must be a table, got {data!r}")
    renamed: Mapping[str, str] = getattr(cls, "RENAMED", {})
    for old in data:
        if old in renamed:
            raise ValueError(f"{where}.{old} is gone: {renamed[old]}")
    names = {f.name for f in dataclasses.fields(cls)}
    if getattr(cls, "PRESETS", None):
        names.add("preset")
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; known: {', '.join(sorted(names))}")


def from_mapping(cls: type[T], data: Mapping[str, Any], where: str) -> T:
    """Build the dataclass ``cls`` from the table ``data`` (e.g. parsed TOML).

    A field whose default is itself a dataclass and whose value in ``data`` is a mapping is built the same
    way (so ``[controller.mpc.fov]`` tables nest), with ``where`` extended by the field name. A class with a
    ``PRESETS`` class attribute (preset name → classmethod) also takes ``preset = NAME``: the other keys
    then override that classmethod's configuration (``[controller.mpc] preset = "paper"``).

    Parameters
    ----------
    cls : type
        A dataclass; it validates its own values on construction.
    data : Mapping
        Field name → value.
    where : str
        Where the table came from (``"controller"``, ``"x.toml: [noise]"``), used in error messages.

    Raises
    ------
    ValueError
        ``data`` is not a mapping, or it has keys that are not fields of ``cls`` (the message lists the
        known ones); or whatever ``cls`` raises for a bad value.
    """
    known_keys(cls, data, where)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs = dict(data)
    build: Any = cls
    presets: Mapping[str, str] = getattr(cls, "PRESETS", {})
    if "preset" in kwargs:
        name = kwargs.pop("preset")
        if not isinstance(name, str) or name not in presets:
            raise ValueError(f"{where}.preset must be one of {', '.join(map(repr, presets))}, got {name!r}")
        build = getattr(cls, presets[name])
    for key, value in kwargs.items():
        if isinstance(value, Mapping):
            sub = _nested_type(fields[key])
            if sub is not None:
                kwargs[key] = from_mapping(sub, value, f"{where}.{key}")
    return build(**kwargs)  # type: ignore[no-any-return]
