"""Names a package exports but imports only when first used (module ``__getattr__``, PEP 562).

Used where an export would pull in an optional extra (RotorPy) or a heavy part of the package
(scenario runs, SciPy's signal module) that ``import fovmpc`` should not pay for.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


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
