"""K independent closed-loop controllers advanced in one numba call (parallel over K).

Each of the K problems has its own state, disturbance, warm start and restart memory; they share only
the configuration (model, weights, constraints). One call of :meth:`BatchedMPC.control` is K calls of
:meth:`fovmpc.BarrierMPC.control`, bit for bit: every problem runs the same kernel
(:func:`fovmpc.solver.kernels.control_step`, phase I included) on its own slice of stacked buffers; with
``MPCConfig.phase1 = "highs"`` (a SciPy call) the step that needs phase I is finished in Python by the same
code as :meth:`BarrierMPC.control`.

Each call is one step of ``dT`` for every problem: ``BarrierMPC.control(x0, w)`` with ``elapsed=None`` and
no ``tighten`` (the warm start shifted by one stage, the nominal field of view). The disturbance is one
``ω`` (9,) per problem held over its horizon, or ``ω_i`` per stage (N, 9) per problem. A camera heading
(``heading=`` of :meth:`BarrierMPC.control`) is not supported: the problems share the field-of-view rows.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Literal

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from ..checks import positive_int
from ..config import MPCConfig
from ..model import NU, NX
from . import kernels as kn
from . import reference as ref
from .layout import ProblemBuffers, ProblemData, WorkspaceLayout
from .mpc import BarrierMPC
from .status import FallbackReason, SolveStatus

__all__ = ["BatchedMPC", "control_batch", "parallel_over"]

F = NDArray[np.float64]
I64 = NDArray[np.int64]

_PJIT = dict(kn.JIT, parallel=True)


@contextlib.contextmanager
def parallel_over(K: int, threads: int | None = None) -> Iterator[int]:
    """Run the ``prange`` kernels inside on ``min(K, threads)`` numba threads, handing out one problem at a
    time; yields that thread count and restores numba's settings on exit.

    One problem at a time (numba's chunk size 1, instead of ``K / threads`` contiguous problems per
    thread) keeps the threads busy when the problems cost unequal times: a run that pauses early for
    phase I, or the few problems the kernel is re-entered for after that pause. Fewer threads than
    problems would only spin at the loop's end. The results do not depend on either setting: each
    problem's arithmetic is the same on any thread. Entering and leaving costs ~10–20 µs (numba's
    setters), so it wraps whole runs (:func:`fovmpc.runs.batched.run_model_batch`), not the one-step
    :meth:`BatchedMPC.control`, whose problems cost alike anyway.

    Parameters
    ----------
    K : int
        Number of problems of the ``prange`` loop.
    threads : int, optional
        Upper bound (default: numba's current thread count).

    Yields
    ------
    int
        The numba threads the kernels inside run on.
    """
    before = numba.get_num_threads()
    n = max(1, min(int(K), before if threads is None else int(threads)))
    numba.set_num_threads(n)
    try:
        with numba.parallel_chunksize(1):
            yield n
    finally:
        numba.set_num_threads(before)


@njit(**_PJIT)
def control_batch(X0, W, active, work, iwork, state, istate, data, par, ipar):
    """One closed-loop step of each active problem ``k`` (``active[k]``), in parallel over ``k``:
    :func:`~fovmpc.solver.kernels.control_step` on row ``k`` of the stacked groups.

    Shapes: X0 (K, 9); W (K, N, 9) each problem's per-stage disturbance; active (K,) bool; ``work``,
    ``iwork``, ``state``, ``istate`` (K, group size) each problem's groups (:mod:`fovmpc.solver.layout`);
    ``data``, ``par``, ``ipar`` the shared problem. A problem whose status (``iwork`` segment ``out_i``)
    is negative afterwards needs the caller (phase I or invalid input).
    """
    K = X0.shape[0]
    for k in prange(K):
        if active[k]:
            kn.control_step(X0[k], W[k], work[k], iwork[k], state[k], istate[k], data, par, ipar)


class BatchedMPC:
    """K independent :class:`~fovmpc.BarrierMPC` controllers of one configuration, stepped together.

    Build once; each :meth:`control` call advances every problem by one closed-loop step (in one numba
    call, parallel over the K problems on numba's threads). Problem ``k``'s inputs, statuses and
    memory are exactly those of a separate ``BarrierMPC(config).control`` call sequence on the same
    states (bit for bit; tested).

    Parameters
    ----------
    config : MPCConfig
    K : int
        Number of problems (≥ 1).
    backend : {"numba", "numpy"}
        ``"numpy"``: the NumPy twins, one problem after the other (the reference).
    """

    def __init__(self, config: MPCConfig | None, K: int, backend: Literal["numba", "numpy"] = "numba") -> None:
        self.K = positive_int("K", K)
        self.template = tpl = BarrierMPC(config, backend=backend)
        self.config = tpl.config
        self.N = tpl.N
        self.backend = backend
        self.layout: WorkspaceLayout = tpl.layout
        lay = self.layout
        #: The K problems' groups, stacked: row k is problem k's (see :attr:`BarrierMPC.buffers`).
        self.buffers = ProblemBuffers(lay.work.zeros(self.K), lay.iwork.zeros(self.K), lay.state.zeros(self.K),
                                      lay.istate.zeros(self.K))
        self._snap = lay.work.view(self.buffers.work, "snap")  # (K, 4 + 21N)
        self._out_i = lay.iwork.view(self.buffers.iwork, "out_i")  # (K, 4)
        self._mem = lay.istate.view(self.buffers.istate, "mem")  # (K, N_MEM)
        self._all = np.ones(self.K, dtype=bool)
        self._W = np.zeros((self.K, self.N, NX))  # the kernels' per-stage disturbance, filled per call
        self._zero_W = np.zeros((self.K, self.N, NX))
        self._zero_w = np.zeros((self.K, NX))
        self._bound = -1  # which problem the template's buffers are bound to (-1: its own)
        self._reasons = tuple(FallbackReason)
        self._statuses = tuple(SolveStatus)

    @property
    def problem(self) -> ProblemData:
        """The problem data the K problems share (the template's :attr:`BarrierMPC.problem`)."""
        return self.template.problem

    # ------------------------------------------------------------------ state
    def reset(self, k: int | None = None) -> None:
        """Forget problem ``k``'s warm start and stored plan (every problem's when ``k`` is None)."""
        sel = slice(None) if k is None else self._index(k)
        lay = self.layout
        self._mem[sel] = 0
        lay.state.view(self.buffers.state, "fmem")[sel] = 0.0
        lay.work.view(self.buffers.work, "fw")[sel] = 0.0
        lay.work.view(self.buffers.work, "lpfw")[sel, -1] = 0.0  # phase I's stored iterate (lp.clear_warm)

    def _index(self, k: int) -> int:
        if not 0 <= int(k) < self.K:
            raise ValueError(f"problem index must be in [0, {self.K}), got {k!r}")
        return int(k)

    @property
    def u(self) -> F:
        """Inputs of the last step, shape (K, 3), m/s² (a view, overwritten by the next call)."""
        return self._snap[:, :NU]

    @property
    def status(self) -> I64:
        """:class:`~fovmpc.SolveStatus` codes of the last step's solves, shape (K,) (a view)."""
        return self._out_i[:, kn.O_STATUS]

    @property
    def iterations(self) -> I64:
        """Newton iterations of the last step's solves, shape (K,) (a view)."""
        return self._out_i[:, kn.O_ITER]

    @property
    def backtracks(self) -> I64:
        """Line-search halvings of the last step's solves, shape (K,) (a view)."""
        return self._out_i[:, kn.O_BACKTRACK]

    @property
    def reason(self) -> I64:
        """:class:`~fovmpc.FallbackReason` codes of the last step, shape (K,) (a view)."""
        return self._out_i[:, 3]

    @property
    def plan_age(self) -> I64:
        """Steps since each problem's applied plan was computed, shape (K,) (a copy; 0 for a fresh plan)."""
        r = self.reason
        age = self._mem[:, kn.M_PLAN_AGE].copy()
        age[(r != kn.R_SOLVER_FAILED) & (r != int(FallbackReason.RECOVERY))] = 0
        return age

    @property
    def planned(self) -> F:
        """First input of each problem's last solve, shape (K, 3) (a view)."""
        return self._snap[:, 4 : 4 + NU]

    def member(self, k: int) -> BarrierMPC:
        """The template controller bound to problem ``k``'s buffers (valid until the next call of any
        method of this object); for diagnostics such as ``member(k).warm_guess``."""
        self._bind(self._index(k))
        return self.template

    def _bind(self, k: int) -> None:
        if self._bound != k:
            self.template.bind(ProblemBuffers(*(a[k] for a in self.buffers)))
            self._bound = k

    # ------------------------------------------------------------------ the step
    def control(
        self, X0: ArrayLike, W: ArrayLike | None = None, active: ArrayLike | None = None, *,
        heading: ArrayLike | None = None,
    ) -> F:
        """One closed-loop step of every (active) problem.

        Parameters
        ----------
        X0 : array_like, shape (K, 9)
            Current error state of each problem.
        W : array_like, shape (K, 9) or (K, N, 9), optional
            Disturbance of each problem: ``ω`` held over its horizon, or ``ω_i`` per stage (default zeros).
        active : array_like of bool, shape (K,), optional
            Problems to step (default all); the others are left as they were.
        heading : None
            Not supported (the problems share the field-of-view rows): anything but None is a ValueError.

        Returns
        -------
        ndarray, shape (K, 3)
            The inputs to apply, m/s² (a view of the buffer: :attr:`u`; copy it to keep it). Statuses,
            iterations and fallback reasons are in :attr:`status`, :attr:`iterations`, :attr:`reason`.
        """
        if heading is not None:
            raise ValueError("BatchedMPC.control: heading is not supported (the K problems share the field-of-view "
                             "rows); use BarrierMPC.control(x0, w, heading=...) per problem")
        X0a = np.array(X0, dtype=np.float64, order="C")  # a copy in the kernels' layout, whatever X0's
        if X0a.shape != (self.K, NX):
            raise ValueError(f"X0 must have shape ({self.K}, {NX}), got {X0a.shape}")
        if W is None:
            Wr, W1 = self._zero_W, self._zero_w
        else:
            Wa = np.array(W, dtype=np.float64, order="C")
            if Wa.shape == (self.K, NX):
                self._W[:] = Wa[:, None, :]  # held over the horizon: the same ω in every stage
                Wr, W1 = self._W, Wa
            elif Wa.shape == self._W.shape:
                self._W[:] = Wa
                Wr, W1 = self._W, None
            else:
                raise ValueError(f"W must have shape ({self.K}, {NX}) or ({self.K}, {self.N}, {NX}), got {Wa.shape}")
        act = self._all if active is None else np.array(active, dtype=bool, order="C")
        if act.shape != (self.K,):
            raise ValueError(f"active must have shape ({self.K},), got {act.shape}")
        self.step_arrays(X0a, Wr, act, W1)
        return self.u

    def step_arrays(self, X0: F, W: F, active: NDArray[np.bool_], W1: F | None = None) -> None:
        """:meth:`control` on arrays already of the right type and shape (no checks, no copies): ``W``
        (K, N, 9) the per-stage disturbances, ``W1`` (K, 9) the held ones they came from (or None)."""
        self.prepare_step()
        if self.backend == "numba":  # numba's settings as they are: one step each, the problems cost alike
            control_batch(X0, W, active, *self.buffers, *self.template.problem)
        else:
            ref.control_batch(X0, W, active, *self.buffers, *self.template.problem)
        self.finish(X0, W, active, W1)

    def prepare_step(self) -> None:
        """Set the shared problem data for a batch step: one stage per call and the nominal field of view
        (:meth:`BarrierMPC.set_call_options` with no options). :meth:`step_arrays` calls it; a caller that
        runs the kernels on :attr:`buffers` and :attr:`problem` itself calls it first."""
        self.template.set_call_options()

    def finish(self, X0: F, W: F, active: NDArray[np.bool_], W1: F | None = None) -> NDArray[np.intp]:
        """Finish in Python the steps the kernel handed back (``status < 0``: phase I by HiGHS, or a non-finite
        input, which raises ``ValueError`` naming the problem); returns their indices. ``W`` (K, N, 9);
        ``W1`` (K, 9): what phase I reads, as :meth:`BarrierMPC.control` given a (9,) ``w`` (None: the rows)."""
        back = np.flatnonzero(active & (self._out_i[:, kn.O_STATUS] < 0))
        for k in back:
            self._bind(int(k))
            code = int(self._out_i[k, kn.O_STATUS])
            try:
                self.template.finish_step(X0[k], W[k], code, W[k] if W1 is None else W1[k])
            except ValueError as exc:
                raise ValueError(f"problem {k}: {exc}") from None
        return back
