"""Imports deferred to first use: names a package exports lazily (module ``__getattr__``, PEP 562), and
the optional extras (:func:`optional_import`).

:func:`lazy_exports` is used where an export would pull in an optional extra (RotorPy) or a heavy part of
the package (scenario runs, SciPy's signal module) that ``import fovmpc`` should not pay for.
:func:`optional_import` is the one way a module imports a dependency of an extra: at the point of use,
so every module imports with only the core installed, and a missing extra is one line naming the extra to
install (:class:`MissingExtra`; the CLI prints it and exits with status 2).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

__all__ = ["MissingExtra", "PACKAGE_OF", "lazy_exports", "optional_import"]

#: Top-level module → the distribution that provides it, where the names differ (for the message).
PACKAGE_OF: Mapping[str, str] = {
    "foxglove": "foxglove-sdk",
    "google": "protobuf",
    "cv2": "opencv-python-headless",
}


class MissingExtra(ImportError):
    """An optional dependency is not installed. The message is one line: what needs it, and the
    ``pip install 'fovmpc[EXTRA]'`` that brings it. An :class:`ImportError`, so ``except ImportError``
    and ``pytest.importorskip`` keep working; picklable (it crosses Dask workers as itself)."""


def optional_import(module: str, extra: str, feature: str) -> ModuleType:
    """``importlib.import_module(module)``, or :class:`MissingExtra` naming ``extra`` when it is not installed.

    Parameters
    ----------
    module : str
        Absolute module name, e.g. ``"pyarrow.parquet"`` or ``"rotorpy.vehicles.multirotor"``.
    extra : str
        The extra of ``pyproject.toml`` that installs it (``"sweep"``, ``"rotorpy"``, ``"lcm"``, …).
    feature : str
        What needs it, as the user meets it: ``"fovmpc sweep"``, ``"RotorPyPlant"``.

    Returns
    -------
    ModuleType
        The imported module.

    Raises
    ------
    MissingExtra
        ``module`` (or a module it imports) is not installed, e.g. ``fovmpc sweep needs pyarrow: pip install
        'fovmpc[sweep]'``. Other import errors (a broken install) propagate unchanged.
    """
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        top = (exc.name or module).split(".")[0]
        raise MissingExtra(f"{feature} needs {PACKAGE_OF.get(top, top)}: pip install 'fovmpc[{extra}]'") from None


def lazy_exports(package: str, table: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Module-level ``__getattr__`` and ``__dir__`` for ``package`` that import ``table``'s names on demand.

    Parameters
    ----------
    package : str
        The importing module's ``__name__``.
    table : Mapping[str, str]
        Exported name → module that defines it, absolute or relative to ``package`` (``".loop"``).

    Returns
    -------
    (__getattr__, __dir__)
        Assign both at module level: ``__getattr__, __dir__ = lazy_exports(__name__, {...})``. The first
        access imports the defining module and caches the value on ``package``; an unknown name raises
        ``AttributeError`` as usual.
    """
    names = dict(table)

    def __getattr__(name: str) -> Any:
        try:
            where = names[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(where, package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__
