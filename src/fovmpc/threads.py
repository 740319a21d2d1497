"""One thread per process for the numerical libraries: the environment that says so, in one place.

The MPC's blocks are 3×3 and 9×9; multi-threaded BLAS on them is many times slower than one thread, and
worker processes that each start a BLAS thread pool oversubscribe the cores. These variables are read when a
library loads, so they must be in a process's environment before it imports NumPy (child processes: pass
:func:`single_thread_env` as their ``env``, or start them inside :func:`single_threaded_environ`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping
from types import MappingProxyType

__all__ = ["SINGLE_THREAD_ENV", "is_single_threaded", "single_thread_env", "single_threaded_environ"]

#: Environment variable → value that limits BLAS (OpenBLAS, MKL) and OpenMP to one thread. Numba's own
#: thread pool (``prange`` kernels) is not limited here: set ``NUMBA_NUM_THREADS`` on top where a process
#: must not run parallel kernels either.
SINGLE_THREAD_ENV: Mapping[str, str] = MappingProxyType(
    {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
)


def single_thread_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default: this process's environment) with :data:`SINGLE_THREAD_ENV` set.

    Parameters
    ----------
    env : Mapping[str, str], optional
        Base environment; not modified.

    Returns
    -------
    dict[str, str]
        For ``subprocess`` / ``Popen(env=...)``.
    """
    out = dict(os.environ if env is None else env)
    out.update(SINGLE_THREAD_ENV)
    return out


def is_single_threaded(env: Mapping[str, str] | None = None) -> bool:
    """Whether every variable of :data:`SINGLE_THREAD_ENV` has its value in ``env`` (default: ``os.environ``)."""
    e = os.environ if env is None else env
    return all(e.get(k) == v for k, v in SINGLE_THREAD_ENV.items())


@contextlib.contextmanager
def single_threaded_environ() -> Iterator[None]:
    """Set :data:`SINGLE_THREAD_ENV` in ``os.environ`` for the duration (for processes started inside,
    e.g. ``multiprocessing`` spawn), then restore the previous values (removing those that were unset)."""
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
