"""How ``fovmpc bench`` knows that BLAS runs on one thread (the variables themselves are
:data:`fovmpc.threads.SINGLE_THREAD_ENV`, the project's one list)."""

from __future__ import annotations

import os
from typing import Any

from ..threads import SINGLE_THREAD_ENV, is_single_threaded

__all__ = ["CHILD_FLAG", "blas_state", "needs_child"]

#: Set in the child process that ``fovmpc bench`` re-runs itself in when BLAS cannot be limited in-process.
CHILD_FLAG = "FOVMPC_BENCH_CHILD"


def needs_child() -> bool:
    """Whether BLAS can only be pinned to one thread by re-running in a fresh process."""
    if os.environ.get(CHILD_FLAG) == "1":
        return False
    try:
        import threadpoolctl  # noqa: F401

        return False
    except ImportError:
        pass
    return not is_single_threaded()


def blas_state() -> dict[str, Any]:
    """How BLAS is limited to one thread in this process: threadpoolctl if installed, else environment."""
    env = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    try:
        import threadpoolctl  # noqa: F401

        method = "threadpoolctl"
    except ImportError:
        method = "environment" if is_single_threaded() else "none (environment not set)"
    return {"method": method, "environment": env}
