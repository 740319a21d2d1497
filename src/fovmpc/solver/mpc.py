"""The barrier MPC controller: one solve (Algorithm 1), and the closed-loop step with warm start and the
paper's restart mechanism."""

from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import MPCConfig
from ..constraints import barrier_value, fov_constraints, input_constraints, recentring_gradient
from ..model import NU, NX, POS, DiscreteModel, discrete_model
from . import kernels as kn
from . import lp
from . import reference as ref
from .layout import ProblemBuffers, ProblemData, WorkspaceLayout
from .phase1 import PhaseOne
from .results import ControlResult, Guess, SolveResult, control_result, snapshot_views, solve_result
from .status import FallbackReason, SolveStatus

__all__ = ["ArgumentTypeError", "BarrierMPC", "SolveResult", "ControlResult", "Guess"]  # results: .results

F = NDArray[np.float64]
_clock = time.perf_counter
_F64 = np.dtype(np.float64)  # the native float64 descriptor: an identity test on the hot path
_ND = np.ndarray
_SHAPE_X = (NX,)
_R_FAILED, _R_RECOVERY = int(FallbackReason.SOLVER_FAILED), int(FallbackReason.RECOVERY)


def _clip_into_box(u: F, box: F) -> bool:
    """Clip ``u`` (3,) in place into ``box`` (rows u_lo, u_hi); whether it was outside."""
    if box[0, 0] <= u[0] <= box[1, 0] and box[0, 1] <= u[1] <= box[1, 1] and box[0, 2] <= u[2] <= box[1, 2]:
        return False
    np.clip(u, box[0], box[1], out=u)
    return True


#: Fraction of the input box's width on each side that ``control(…, u_ref=…)`` keeps ``u_ref`` away
#: from the bounds (a disturbance the box cannot hold is held as far as it can be).
UREF_MARGIN = 0.05


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type (a string, None, a mapping, an array of non-numbers where numbers are
    expected). A :class:`TypeError`; also a :class:`ValueError`, so that callers that report bad input
    caught as ValueError (the CLI, the loops) report it the same way."""


def _as_array(name: str, value: ArrayLike, what: str = "9 numbers") -> F:
    """``value`` as a new float64 array, C-contiguous, aligned and writeable (a copy: any layout, dtype or
    sequence a caller passes reaches the compiled kernels in the one layout they are compiled for, so a
    strided, Fortran-ordered, read-only or float32 argument never triggers a compilation at run time).
    Anything that is not numbers is an :class:`ArgumentTypeError` naming ``name``."""
    if value is None or isinstance(value, (str, bytes, dict)):
        raise ArgumentTypeError(f"{name} must be an array of {what}, got {type(value).__name__} {value!r}")
    try:
        return np.array(value, dtype=np.float64, order="C")
    except (TypeError, ValueError, OverflowError):
        raise ArgumentTypeError(f"{name} must be an array of {what}, got {value!r}") from None


def _is_kernel_ready(a: object) -> bool:
    """Whether ``a`` is already what the compiled kernels are compiled for: a native float64 ndarray,
    C-contiguous, aligned and writeable (``flags.carray``); the hot path's test, about 0.1 µs."""
    return type(a) is np.ndarray and a.dtype is _F64 and a.flags.carray


class BarrierMPC:
    """Barrier MPC of the paper, Eq. (5)–(11), solved by Algorithm 1.

    Build once (allocates every buffer), then call :meth:`solve` or :meth:`control` each step.

    Parameters
    ----------
    config : MPCConfig
    backend : {"numba", "numpy"}
        ``"numba"``: the compiled kernels; ``"numpy"``: their plain NumPy twins (the reference solver).
    max_extra_rows : int, optional
        m_max ≥ 0: room for this many extra rows per stage on the position error (:meth:`control`'s
        ``extra_rows``, e.g. one half-space per neighbouring vehicle), fixed here so that the workspace is
        allocated once (:attr:`layout`). Default 0: none; without extra rows in a call the solver's
        arithmetic is the same for any m_max.
    """

    def __init__(self, config: MPCConfig | None = None, backend: Literal["numba", "numpy"] = "numba", *,
                 max_extra_rows: int = 0) -> None:
        self.config = cfg = config if config is not None else MPCConfig()
        if backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
        if isinstance(max_extra_rows, bool) or not isinstance(max_extra_rows, (int, np.integer)) or max_extra_rows < 0:
            raise ValueError(f"max_extra_rows must be an integer ≥ 0, got {max_extra_rows!r}")
        #: m_max: the most extra rows per stage a call may pass (``extra_rows`` of :meth:`control`).
        self.max_extra_rows: int = int(max_extra_rows)
        self.backend = backend
        self._k = kn if backend == "numba" else ref
        self.model: DiscreteModel = discrete_model(cfg.dt)
        n = cfg.horizon
        self.N = n
        self.f_x, self.b_x = fov_constraints(cfg.fov, cfg.reference)
        self.f_u, self.b_u = input_constraints(cfg.u_min, cfg.u_max)
        m = self.f_x.shape[0]
        self._dyn = np.vstack([self.model.A[:3, :3], self.model.B[:3, 0]])
        a = self._dyn[:3]
        if not (a[0, 0] == a[1, 1] == a[2, 2] == 1.0 and a[0, 2] == a[1, 0] == a[1, 2] == 0.0):
            raise ValueError(f"the numba kernels assume the axis block of Eq. (2), got {a.tolist()!r}")
        self._Q2 = np.ascontiguousarray(2.0 * cfg.Q)
        self._R2 = np.ascontiguousarray(2.0 * cfg.R)
        self._G = np.ascontiguousarray(np.repeat(self.f_x[None, :, POS], n, axis=0))
        self._bx = np.ascontiguousarray(np.repeat(self.b_x[None, :], n, axis=0))
        self._ubox = np.vstack([cfg.u_min, cfg.u_max])
        self._box = tuple(float(v) for k in range(NU) for v in self._ubox[:, k])  # (lo_0, hi_0, lo_1, …)
        # the objective's constant linear term per stage (kernels.evaluate): −∇φ at the reference for the
        # recentred barrier (inputs in columns 0–2, position errors in 3–5), zero for the paper's
        self._lin = np.zeros((n, 6))
        self._g0 = np.zeros(3)  # the position part of ∇φ_x at the reference, camera frame (heading 0)
        if cfg.barrier == "recentred":
            g_x, g_u = recentring_gradient(self.f_x, self.b_x, self.f_u, self.b_u, cfg.mu_x, cfg.mu_u)
            self._lin[:, :3] = -g_u
            self._lin[:, 3:] = -g_x[POS]
            self._g0[:] = g_x[POS]
        # a moving camera (docs/design.md §6): the fixed rows and linear term, restored when heading is None
        self._a = np.ascontiguousarray(self.f_x[:, POS])
        self._G0 = self._G.copy()
        self._lin0 = self._lin.copy()
        self._th = np.zeros(n)
        self._rotated = False
        # per-stage disturbance ω_i (N, 9): the kernels' w, filled per call; zeros for w=None
        self._zero_W = np.zeros((n, NX))
        self._w1 = self._zero_w = np.zeros(NX)  # phase I's view of w: (9,) when held, else the rows
        self._w9 = np.zeros(NX)  # a held (9,) w, copied
        self._lin_u0 = self._lin[:, :3].copy()  # the input part without a target (see _set_input_target)
        self._uref = np.zeros((n, NU))  # the per-stage input target, clipped (layout.DATA's "uref")
        self._recentred = cfg.barrier == "recentred"
        self._mu_u = float(cfg.mu_u)  # a float64 argument, whatever the config holds: one compiled signature
        width = cfg.u_max - cfg.u_min
        self._ur_box = np.vstack([cfg.u_min + UREF_MARGIN * width, cfg.u_max - UREF_MARGIN * width])
        self._targeted = False
        self._tightened = False
        self._per_stage = cfg.shift == "stage"
        self._par = np.zeros(kn.N_PAR)
        self._par[kn.P_MU_X] = cfg.mu_x
        self._par[kn.P_MU_U] = cfg.mu_u
        self._par[kn.P_TOL] = cfg.tol
        self._par[kn.P_ALPHA] = cfg.alpha
        self._par[kn.P_BETA] = cfg.beta
        self._par[kn.P_SHIFT] = 1.0
        self._shift_one = True
        self._ipar = np.zeros(kn.N_IPAR, dtype=np.int64)
        self._ipar[kn.I_MAX_ITER] = cfg.max_iter
        self._ipar[kn.I_MAX_BACKTRACK] = cfg.max_backtrack
        self._ipar[kn.I_MODE] = kn.MODE_PAPER if cfg.line_search == "paper" else kn.MODE_FEASIBLE
        self._ipar[kn.I_RESTART] = int(cfg.restart)
        self._ipar[kn.I_WARM] = kn.WARM_SENSITIVITY if cfg.warm_start == "sensitivity" else kn.WARM_LQR
        # diagonal weights (the default): the kernels skip the products with their zeros (same bits)
        diag = not (np.any(self._Q2 - np.diag(np.diag(self._Q2))) or np.any(self._R2 - np.diag(np.diag(self._R2))))
        self._ipar[kn.I_DIAG] = int(diag)
        self._ipar[kn.I_XMAX] = self.max_extra_rows
        self._ipar[kn.I_XROWS] = 0
        self._k_rows = 0  # the extra rows of the current call (layout.DATA's G: the active rows)
        self._Gf = np.zeros((n, m, 3))  # scratch: the field-of-view rows while the active rows are re-laid
        self._bf = np.zeros((n, m))
        self._paper = cfg.line_search == "paper"
        self._fixed_iter = cfg.tol == 0.0
        self._m = m
        #: Offsets and shapes of this controller's arrays (:class:`fovmpc.solver.layout.WorkspaceLayout`).
        self.layout: WorkspaceLayout = WorkspaceLayout(n, m, self.max_extra_rows)
        # The hover input: zero if strictly inside the box, else the box's middle.
        mid = 0.5 * (cfg.u_min + cfg.u_max)
        self.u_hover: F = np.where((cfg.u_min < 0.0) & (cfg.u_max > 0.0), 0.0, mid)
        self._phase1 = PhaseOne(self.model, n, self._G[0], self.b_x, cfg.u_min, cfg.u_max, cfg.phase1, backend,
                                extra_rows=self.max_extra_rows, warm=cfg.phase1_warm)
        self._uin = np.vstack([self._phase1.u_lo_inner, self._phase1.u_hi_inner])
        # phase I inside the closed-loop step (kernels.control_step; "highs" hands the step back to Python)
        self._lpA, self._lpsl = self._phase1.A, self._phase1.lag
        self._par[kn.P_TMAX] = self._phase1.t_max
        self._ipar[kn.I_PHASE1] = int(cfg.phase1 == "ipm")
        self._ipar[kn.I_RECOVERY] = int(cfg.recovery == "phase1")
        self._ipar[kn.I_LP_ITER] = lp.MAX_ITER
        self._ipar[kn.I_LP_WARM] = int(cfg.phase1_warm)
        self._Kfb = _lqr_gain(self.model, self._Q2, self._R2)
        self._recovery_ok = False
        self._statuses = tuple(SolveStatus)
        self._reasons = tuple(FallbackReason)
        self._pack()
        self.reset()

    #: The problem data of the kernels: segment of layout.DATA → attribute (moved into the packed buffer)
    _PROBLEM = {"hover": "u_hover", "uin": "_uin", "dyn": "_dyn", "Kfb": "_Kfb", "Q2": "_Q2", "R2": "_R2", "G": "_G",
                "bx": "_bx", "ubox": "_ubox", "lin": "_lin", "lpA": "_lpA", "lpsl": "_lpsl", "uref": "_uref"}

    def _pack(self) -> None:
        """Allocate this controller's groups (:mod:`fovmpc.solver.layout`) as views of one float64 and one
        int64 buffer, and move the problem data (weights, rows, limits, parameters) there too: the
        closed-loop step is then one numba call with six arguments (:func:`kernels.control_packed`)
        instead of 35, whose unboxing cost about one Newton iteration. The segment views stay the
        attributes every other method uses; the Python code writes into them in place."""
        lay = self.layout
        fb, ib, bufs, data = lay.allocate()
        views = lay.data.views(data.data)
        for key, attr in self._PROBLEM.items():
            if key in ("G", "bx"):
                continue
            views[key][...] = getattr(self, attr)
            setattr(self, attr, views[key])
        # the rows: the active ones are the segments' first N·(m + k)·3 and N·(m + k) entries (k extra rows;
        # layout.DATA), one view per k, made here once
        n, m = self.N, self._m
        g_flat, b_flat = views["G"].reshape(-1), views["bx"].reshape(-1)
        self._G_active = tuple(g_flat[: n * (m + k) * 3].reshape(n, m + k, 3) for k in range(self.max_extra_rows + 1))
        self._bx_active = tuple(b_flat[: n * (m + k)].reshape(n, m + k) for k in range(self.max_extra_rows + 1))
        self._G_active[0][...] = self._G
        self._bx_active[0][...] = self._bx
        self._G, self._bx = self._G_active[0], self._bx_active[0]
        data.par[:] = self._par
        data.ipar[:] = self._ipar
        self._par, self._ipar = data.par, data.ipar
        self._data = data
        self._own = bufs
        self._bind(bufs)
        fo, io = lay.segment_offsets(np.float64), lay.segment_offsets(np.int64)
        self._fast_own = None
        if self.backend == "numba":
            self._step = (kn.control_packed, (fb, ib, fo, io))
            self._fast_own = kn.fast_entry()
        self._fast_args = (fb, ib, kn.fast_offsets(fo, io, self.N))
        self._own_step = self._step
        self._fast = self._fast_own
        self._plain = True

    def _state_layout(self) -> dict[str, tuple[tuple[int, ...], type]]:
        """Shapes and dtypes of the per-controller segments (``work``, ``iwork``, ``state``, ``istate`` of
        :attr:`layout`), by name."""
        lay = self.layout
        return {s.name: (s.shape, g.dtype.type) for g in (lay.work, lay.iwork, lay.state, lay.istate)
                for s in g.segments}

    def _bind(self, b: ProblemBuffers) -> None:
        """Use the groups ``b`` (see :attr:`layout`) as this controller's buffers."""
        lay = self.layout
        self._buffers = b
        w, iw, st = lay.work.views(b.work), lay.iwork.views(b.iwork), lay.state.views(b.state)
        self._snap = w["snap"]
        self._u_out = self._snap[:3]
        self._out_f = self._snap[3:4]
        self._U, self._X, self._V = snapshot_views(self._snap, self.N)
        self._fw, self._iw, self._out_i = w["fw"], iw["iw"], iw["out_i"]
        # controller memory: the guess, the stored solution it is shifted from, the stored plan,
        # (has_guess, has_plan, failed calls, pending shift) and the plan's age in model steps
        self._GU, self._GX, self._GX0 = st["GU"], st["GX"], st["GX0"]
        self._SU, self._SX, self._SX0 = st["SU"], st["SX"], st["SX0"]
        self._PLAN, self._mem, self._fmem = st["PLAN"], lay.istate.view(b.istate, "mem"), st["fmem"]
        self._SK, self._GK = st["SK"], st["GK"]
        self._K = lay.newton.view(self._fw, "K")  # newton's last gains
        self._Usim, self._Xsim = w["Usim"], w["Xsim"]
        self._W = w["W"]  # the kernels' per-stage disturbance ω_i (N, 9), filled per call
        self._lpfw, self._lpU, self._lpoi, self._lpof = w["lpfw"], w["lpU"], iw["lpoi"], w["lpof"]
        # The kernels' argument lists after (x0, w): the buffers are allocated once, so the tuples hold
        # for the object's life (the per-step call does no attribute look-ups; benchmarks reuse them).
        self._step_args = (*b, *self._data)
        self._set_newton_args()
        # the closed-loop step's kernel and arguments after (x0, w); _pack replaces it by the packed call
        self._step = (self._k.control_step, self._step_args)

    def _set_newton_args(self) -> None:
        """:func:`kernels.newton`'s arguments after ``(x0, w)``, on the bound buffers and the active rows."""
        self._newton_args = (
            self._U, self._X, self._V, self._dyn, self._Q2, self._R2, self._G, self._bx, self._ubox, self._lin,
            self._par, self._ipar, self._fw, self._iw, self._out_i, self._out_f,
        )

    # ------------------------------------------------------------------ public view of the data
    @property
    def kernel_call(self) -> tuple[object, tuple[NDArray, ...]]:
        """``(kernel, args)``: the compiled call :meth:`control` makes, ``kernel(x0, w, *args)`` with ``x0``, ``w``
        from :meth:`normalise_inputs` (``kernels.control_packed`` on the packed buffers; the NumPy twin of
        ``control_step`` on the groups for ``backend="numpy"``). For benchmarks of the bare kernel."""
        return self._step

    @property
    def fast_call(self) -> tuple[object | None, tuple[NDArray, ...]]:
        """``(entry, args)``: the compiled entry that :meth:`control` and :meth:`control_into` take (after writing a
        call's options into the problem data, :meth:`set_call_options`) when the state is a float64 ndarray and
        ``w`` is None or 1-D: ``entry(x0, w, u_out, *args)`` with ``w`` (9,) (zeros for none), returning the
        fallback reason code (:func:`kernels.fast_entry`; ``args`` = the packed buffers and their bounds,
        :func:`kernels.fast_offsets`). ``entry`` is None where every call takes the checking path: the NumPy
        backend, buffers bound to a batch's (:meth:`bind`), or after the entry refused a caller's arrays (its
        NumPy twin, :func:`fovmpc.solver.reference.control_fast`, takes the same ``args``)."""
        return self._fast, self._fast_args

    @property
    def buffers(self) -> ProblemBuffers:
        """This controller's per-controller groups ``(work, iwork, state, istate)`` (views of its packed
        buffers; layout: :attr:`layout`). A batch stacks K of them (:class:`fovmpc.solver.batch.BatchedMPC`)."""
        return self._buffers

    @property
    def problem(self) -> ProblemData:
        """The problem's groups ``(data, par, ipar)`` (views; layout: :attr:`layout`), after the buffers in
        :func:`kernels.control_step`'s arguments. Written in place by :meth:`set_call_options` (the
        heading, tightening and input target of a call); read-only otherwise."""
        return self._data

    def bind(self, buffers: ProblemBuffers) -> None:
        """Use ``buffers`` (groups of :attr:`layout`'s shapes, e.g. row k of a batch's stacked groups) as this
        controller's buffers from now on: :meth:`control`, :attr:`warm_guess` and the other methods then
        read and write them. The problem data stay this controller's own.

        Parameters
        ----------
        buffers : ProblemBuffers
            ``work`` (float64), ``iwork`` (int64), ``state`` (float64), ``istate`` (int64), each 1-D,
            C-contiguous, of its group's size.
        """
        lay = self.layout
        for name, arr in zip(ProblemBuffers._fields, buffers):
            g = lay.group(name)
            if not (isinstance(arr, np.ndarray) and arr.dtype == g.dtype and arr.shape == (g.size,)
                    and arr.flags.c_contiguous and arr.flags.writeable):
                raise ValueError(f"buffers.{name} must be a writeable C-contiguous {g.dtype} array of shape "
                                 f"({g.size},), got {getattr(arr, 'dtype', type(arr).__name__)} of shape "
                                 f"{np.shape(arr)}")
        self._bind(ProblemBuffers(*buffers))
        if all(a is b for a, b in zip(buffers, self._own)):
            self._step = self._own_step  # the own buffers again: the packed call
        self._update_fast()

    # ------------------------------------------------------------------ closed loop
    def reset(self) -> None:
        """Forget the warm start and the stored plan (next :meth:`control` starts cold)."""
        self._mem[:] = 0
        self._fmem[:] = 0.0
        self._fw[:] = 0.0  # the workspace holds the last gains: a reset controller equals a new one
        lp.clear_warm(self._lpfw)  # and phase I's stored iterate
        self._phase1.reset()

    def cold_guess(self) -> Guess:
        """The zero guess: hover inputs and the reference state (strictly inside by construction)."""
        n = self.N
        return Guess(np.tile(self.u_hover, (n, 1)), np.zeros((n, NX)))

    @property
    def warm_guess(self) -> Guess | None:
        """The guess the next :meth:`control` call starts from if it comes one model step ``dT`` after the
        last (None before the first success); a call after ``elapsed`` s shifts the stored solution by
        ``elapsed / dT`` stages instead."""
        if not self._mem[kn.M_HAS_GUESS]:
            return None
        if self._mem[kn.M_PENDING]:
            gu, gx, gx0 = np.zeros_like(self._GU), np.zeros_like(self._GX), np.zeros(NX)
            ref.shift_guess(1.0, self._SU, self._SX, self._SX0, gu, gx, gx0)
            return Guess(gu, gx)
        return Guess(self._GU.copy(), self._GX.copy())

    @property
    def tightening(self) -> F:
        """What is subtracted from ``b_x`` now, per stage and row (N, m); zeros unless :meth:`control`
        was given ``tighten``."""
        return self.b_x[None, :] - self._bx[:, : self._m]

    def control(
        self,
        x0: ArrayLike,
        w: ArrayLike | None = None,
        elapsed: float | None = None,
        tighten: ArrayLike | None = None,
        *,
        heading: ArrayLike | None = None,
        u_ref: ArrayLike | None = None,
        extra_rows: ArrayLike | None = None,
        extra_b: ArrayLike | None = None,
    ) -> ControlResult:
        """One closed-loop step: warm-started solve, restart mechanism, input to apply now.

        The warm start is the previous solution shifted by the time elapsed since the previous call
        (``elapsed / dT`` stages, interpolated between stages; with the feasible line search, tracked
        from ``x0`` by an LQR feedback). With ``config.restart``, a solve that is not converged, finite
        and strictly feasible leaves the guess as it was, and the input is the one the last good plan
        scheduled for now: the plan's input for the time since it was computed (the plan at its own
        pace, holding the last stage when it runs out). Calls every ``dT`` (``elapsed=None``) give the
        paper's mechanism exactly: one stage per call. Without restart, the shifted result of every
        call, good or bad, is the next guess.
        When phase I proves that no strictly feasible trajectory exists and ``config.recovery`` is
        ``"phase1"``, the input is the first of the least violating trajectory instead
        (``FallbackReason.RECOVERY``).

        Parameters
        ----------
        x0 : array_like, shape (9,)
            Current error state.
        w : array_like, shape (9,) or (N, 9), optional
            Disturbance: ``ω`` held over the horizon (9,), or ``ω_i`` per stage (N, 9) in
            ``x_{i+1} = A x_i + B u_i + ω_i`` (default zeros).
        elapsed : float, optional
            Time since the previous call in s, ≥ 0 (default ``dT``: one stage per call; ignored with
            ``config.shift == "stage"``).
        tighten : array_like, shape (m,) or (N, m), optional
            Subtracted from ``b_x`` (per row, or per stage and row; ≥ 0) for this call and the next
            ones until given again: ``F_x x ≤ b_x − tighten``. To move face ``j`` in by ``d`` m pass
            ``d·‖F_x[j]‖`` (e.g. ``k·√(f_jᵀ P f_j)`` for an estimate with position covariance ``P``).
            ``None`` restores the nominal field of view. The recentred barrier keeps its linear term
            (recentred at the nominal faces).

        Returns
        -------
        ControlResult
            Safe to hold: it owns a copy of this step's input, plan and multipliers (one array copy
            and two small objects). :meth:`control_into` skips even that.
        heading : array_like, shape (N,), optional
            Camera heading ``θ_i`` in rad at stage ``i`` (the time of ``x_{i+1}``): the field-of-view
            rows become ``F_c R_z(θ_i)ᵀ`` (docs/design.md §6). ``None``: the fixed field of view.
        u_ref : array_like, shape (3,) or (N, 3), optional
            Input target in m/s², held over the horizon (3,) or per stage (N, 3): the input cost becomes
            ``Σ (u_i − u_ref,i)ᵀR(u_i − u_ref,i)`` and, with the recentred barrier, stage ``i``'s input
            barrier is recentred at ``u_ref,i`` (zero gradient there); held until given again, ``None``
            restores ``uᵀRu`` and the barrier's own centre (the reference, ``u = 0``). With ``w = B_d d`` for
            a constant disturbance acceleration ``d``, ``u_ref = −d`` makes the reference (error 0, input
            ``−d``) the unconstrained optimum: offset-free tracking (Muske & Badgwell 2002); with a moving
            reference whose acceleration is ``a_ref,i`` (``ω_i = −B_d a_ref,i``), ``u_ref,i = a_ref,i`` lets the
            plan follow it without paying for the input (docs/design.md §6). Clipped into the input box
            shrunk by :data:`UREF_MARGIN` of its width on each side.
        extra_rows : array_like, shape (N, k, 3), optional
            Extra constraint rows on the position error, k ≤ :attr:`max_extra_rows` per stage: stage ``i``'s
            rows ``G_ij`` act on ``e_{i+1}`` (the state after stage ``i``, as the field-of-view rows do),
            ``G_ij e_{i+1} < b_ij``, and enter the barrier as ``−μ_x Σ ln(b_ij − G_ij e_{i+1})``, never
            recentred (a neighbour's plane does not pull the vehicle; docs/solver.md). For this call only:
            ``None`` (and ``extra_b=None``) is none. Rows finite and nonzero.
        extra_b : array_like, shape (N, k), optional
            Their right-hand sides, m (finite); given with ``extra_rows``.
        """
        t0 = _clock()
        # the step of control_into, its input to apply (clipped) written into the snapshot's own
        reason = self.control_into(self._u_out, x0, w, elapsed, tighten, heading=heading, u_ref=u_ref,
                                   extra_rows=extra_rows, extra_b=extra_b)
        status, it, bt, rc = self._out_i.tolist()
        phase1, clipped = self._iw.tolist()
        solve = solve_result(self._snap.copy(), self.N, self._statuses[status], it, bt, _clock() - t0, phase1 != 0)
        return control_result(reason, int(self._mem[kn.M_PLAN_AGE]) if rc == _R_FAILED or rc == _R_RECOVERY else 0,
                              clipped != 0, solve)

    def control_into(
        self,
        u_out: F,
        x0: ArrayLike,
        w: ArrayLike | None = None,
        elapsed: float | None = None,
        tighten: ArrayLike | None = None,
        *,
        heading: ArrayLike | None = None,
        u_ref: ArrayLike | None = None,
        extra_rows: ArrayLike | None = None,
        extra_b: ArrayLike | None = None,
    ) -> FallbackReason:
        """:meth:`control` without a result object: the input to apply is written into ``u_out``.

        Allocation-free (for loops that only need the input). The solve's details of this step stay
        readable until the next call: :attr:`last_status`, :attr:`last_iterations`.

        Parameters
        ----------
        u_out : ndarray, shape (3,), float64
            Receives the input to apply now, m/s² (always finite, clipped into the input box as by
            :meth:`control`; :attr:`last_clipped` says whether it was).
        x0, w, elapsed, tighten, heading, u_ref, extra_rows, extra_b
            As for :meth:`control`.

        Returns
        -------
        FallbackReason
        """
        fast = self._fast
        if fast is not None and type(x0) is _ND and (w is None or type(w) is _ND and w.ndim == 1):
            if not (elapsed is None and tighten is None and heading is None and u_ref is None and extra_rows is None
                    and extra_b is None and self._plain):
                self.set_call_options(elapsed, tighten, heading, u_ref, extra_rows, extra_b)
            try:  # the compiled entry; TypeError: not the arrays it is compiled for (the checking path below)
                code = fast(x0, self._zero_w if w is None else w, u_out, *self._fast_args)
            except TypeError:
                code = self._entry_refused()
            if code >= 0:
                return self._reasons[code]
            if code != kn.S_BAD_ARGUMENT:
                self._finish_fast(code, x0, w)
                return self._input_into(u_out)
        if type(u_out) is not np.ndarray or u_out.dtype is not _F64:
            raise ArgumentTypeError(f"u_out must be a float64 ndarray of shape (3,), got {type(u_out).__name__}")
        if u_out.shape != (NU,):
            raise ValueError(f"u_out must have shape (3,), got shape {u_out.shape}")
        x0a, wa = self.normalise_inputs(x0, w)
        self.set_call_options(elapsed, tighten, heading, u_ref, extra_rows, extra_b)
        step, args = self._step
        step(x0a, wa, *args)
        oi = self._out_i
        if oi[kn.O_STATUS] < 0:
            self.finish_step(x0a, wa, int(oi[kn.O_STATUS]))
        return self._input_into(u_out)

    def _entry_refused(self) -> int:
        """The compiled entry refused a call's arrays (a dtype or memory layout other than float64, 1-D,
        C-contiguous and writeable: numba's dispatch raised TypeError, which costs about a hundred
        microseconds). A caller that passes such arrays passes them every time, so this controller takes the
        checking path from now on (it copies them into the kernels' layout, the same bits)."""
        self._fast_own = self._fast = None
        return kn.S_BAD_ARGUMENT

    def _input_into(self, u_out: F) -> FallbackReason:
        """The end of :meth:`control_into`'s checking path: the input to apply into ``u_out``, clipped."""
        u_out[:] = self._u_out
        a, b, c = self._u_out.tolist()
        l0, h0, l1, h1, l2, h2 = self._box
        clipped = not (l0 <= a <= h0 and l1 <= b <= h1 and l2 <= c <= h2)
        self._iw[1] = clipped
        if clipped:
            _clip_into_box(u_out, self._ubox)
        return self._reasons[self._out_i[3]]

    def _finish_fast(self, code: int, x0: F, w: F | None) -> None:
        """A step the compiled entry handed back (``code`` < 0: phase I by HiGHS, or a non-finite input): as
        :meth:`finish_step` after :meth:`normalise_inputs` (the entry's ``W`` holds the broadcast ``w``)."""
        if w is None:
            self._w1 = self._zero_w
        else:
            self._w9[:] = w
            self._w1 = self._w9
        self.finish_step(x0, self._W, code)

    @property
    def last_clipped(self) -> bool:
        """Whether the last :meth:`control_into` (or :meth:`control`) clipped the solver's input into the
        input box."""
        return bool(self._iw[1])

    @property
    def last_status(self) -> SolveStatus:
        """Status of the last :meth:`control` / :meth:`control_into` / :meth:`solve` call's solve."""
        return self._statuses[self._out_i[kn.O_STATUS]]

    @property
    def last_iterations(self) -> int:
        """Newton iterations of the last call's solve."""
        return int(self._out_i[kn.O_ITER])

    @property
    def last_phase1(self) -> bool:
        """Whether the last :meth:`control` / :meth:`control_into` step ran phase I."""
        return bool(self._iw[0])

    @property
    def last_backtracks(self) -> int:
        """Line-search step cuts of the last call's solve."""
        return int(self._out_i[kn.O_BACKTRACK])

    @property
    def last_lp(self) -> tuple[int, int]:
        """``(iterations, start)`` of the last phase-I LP this controller solved, whichever call ran it
        (read it after a call whose result says ``phase1``): the interior point iterations, both starts'
        when a warm one fell back (:data:`fovmpc.solver.lp.LP_FAILED` if it failed; 0 with HiGHS or before
        any), and :data:`fovmpc.solver.lp.START_COLD`, ``START_WARM`` or ``START_WARM_FAILED``."""
        if self._ipar[kn.I_PHASE1] == 1:
            return int(self._lpoi[0]), int(self._lpoi[1])
        return self._phase1.last_iterations, self._phase1.last_start

    def set_call_options(self, elapsed: float | None = None, tighten: ArrayLike | None = None,
                         heading: ArrayLike | None = None, u_ref: ArrayLike | None = None,
                         extra_rows: ArrayLike | None = None, extra_b: ArrayLike | None = None) -> None:
        """Write a call's options into the problem data (:attr:`problem`), as :meth:`control` does before
        its kernel call: the extra rows, the camera heading, the warm start's shift (``elapsed / dT``
        stages), the face tightening and the input target. For callers that run the kernel themselves on
        these data (a batch: :class:`fovmpc.solver.batch.BatchedMPC`); the arguments are those of
        :meth:`control`."""
        try:
            if extra_rows is not None or extra_b is not None or self._k_rows:
                self._set_extra_rows(extra_rows, extra_b)
            if heading is not None or self._rotated:
                self._set_heading(heading)
            if elapsed is None or self._per_stage:
                if not self._shift_one:  # the par write only when the shift changes
                    self._par[kn.P_SHIFT] = 1.0
                    self._shift_one = True
            else:
                self._shift_one = False
                if isinstance(elapsed, (str, bytes)):
                    raise ArgumentTypeError(f"elapsed must be a time in s (a number), got {elapsed!r}")
                try:
                    e = float(elapsed)
                except (TypeError, ValueError):
                    raise ArgumentTypeError(f"elapsed must be a time in s (a number), got {elapsed!r}") from None
                if not (e >= 0.0 and math.isfinite(e)):
                    raise ValueError(f"elapsed must be a finite time ≥ 0 s, got {elapsed!r}")
                self._par[kn.P_SHIFT] = e / self.config.dt
            if tighten is not None:
                self._set_tightening(tighten)
            elif self._tightened:
                self._bx[:, : self._m] = self.b_x
                self._tightened = False
            if u_ref is not None:
                self._set_input_target(u_ref)
            elif self._targeted:
                self._clear_input_target()
        finally:
            self._update_fast()

    def _update_fast(self) -> None:
        """Whether :meth:`control` and :meth:`control_into` can take the compiled entry (:func:`kernels.fast_entry`):
        on the controller's own packed buffers with the numba kernels; and whether the problem data are the
        nominal ones (``_plain``: no extra rows, heading, tightening or input target left from an earlier call,
        one stage per call), else a call without options restores them first (:meth:`set_call_options`)."""
        self._plain = not (self._k_rows or self._rotated or self._tightened or self._targeted) and self._shift_one
        self._fast = self._fast_own if self._step is self._own_step else None

    def finish_step(self, x0a: F, wa: F, code: int, w1: F | None = None) -> None:
        """The end of a closed-loop step that the kernel handed back (``code < 0`` in its status): reject a
        non-finite input (ValueError naming it), or run phase I (by HiGHS: the compiled method runs in the
        kernel), then Algorithm 1 and the restart mechanism, on the bound buffers (:meth:`bind`).

        Parameters
        ----------
        x0a : ndarray, shape (9,), float64
            The step's state.
        wa : ndarray, shape (N, 9), float64
            The step's per-stage disturbance.
        code : int
            The status the kernel left (``kernels.S_NEED_PHASE1`` or ``kernels.S_INVALID_INPUT``).
        w1 : ndarray, shape (9,) or (N, 9), optional
            What phase I reads: the ``ω`` held over the horizon, or the rows (default: what the last
            :meth:`control` recorded).
        """
        if w1 is not None:
            self._w1 = w1
        if code == kn.S_INVALID_INPUT:
            self._raise_invalid(x0a, wa)
        out_i = self._out_i
        self._iw[0] = 1  # this step runs phase I (last_phase1)
        self._phase_one_and_newton(x0a, wa)
        out_i[3] = self._k.restart_update(
            out_i[kn.O_STATUS], x0a, self._U, self._X, self._fixed_iter, self.config.restart,
            self._par[kn.P_SHIFT], self._G, self._bx, self._ubox, self.u_hover, self._SU, self._SX, self._SX0,
            self._PLAN, self._mem, self._fmem, self._u_out, self._K, self._SK,
        )
        if self._recovery_ok and self.config.recovery == "phase1":
            # no strictly feasible trajectory: fly the least violating one (its inputs are in bounds)
            self._u_out[:] = self._U[0]
            out_i[3] = int(FallbackReason.RECOVERY)

    # ------------------------------------------------------------------ model of this controller
    def advance(self, x: ArrayLike, u: ArrayLike, omega: ArrayLike | None = None) -> F:
        """One step of the model, ``x⁺ = A_d x + B_d u + ω``, with the solver's own arithmetic (the stage
        update of its prediction; the batched loop's plant uses the same).

        Parameters
        ----------
        x : array_like, shape (9,)
        u : array_like, shape (3,)
            m/s².
        omega : array_like, shape (9,), optional
            Additive disturbance (default zeros), e.g. ``B_d w`` for an acceleration ``w``.

        Returns
        -------
        ndarray, shape (9,)
        """
        xa, ua = _as_array("x", x), _as_array("u", u, "3 numbers")
        wa = self._zero_W[:1] if omega is None else _as_array("omega", omega)
        if xa.size != NX or ua.size != NU or wa.size != NX:
            raise ValueError(f"x and omega must hold 9 numbers and u 3, got shapes {xa.shape}, {wa.shape} "
                             f"and {ua.shape}")
        xa, ua, wa = xa.reshape(NX), ua.reshape(1, NU), wa.reshape(1, NX)
        out = np.empty((1, NX))
        self._k.simulate(xa, wa, ua, self._dyn, out)
        return out[0]

    # ------------------------------------------------------------------ one solve
    def solve(
        self, x0: ArrayLike, w: ArrayLike | None = None, guess: Guess | None = None, *,
        heading: ArrayLike | None = None, u_ref: ArrayLike | None = None, extra_rows: ArrayLike | None = None,
        extra_b: ArrayLike | None = None,
    ) -> SolveResult:
        """One call of Algorithm 1 from ``guess`` (default: the cold guess).

        With ``line_search="paper"`` the guess is used exactly as given. With ``"feasible"``, the
        start is the guess tracked from ``x0`` by an LQR feedback (a dynamically consistent start, so
        the iteration cannot stall on the dynamics residual), else the reference tracked the same way;
        if neither is strictly inside, a phase-I linear program finds the most interior trajectory, or
        proves that none exists (status ``INFEASIBLE``; the result then holds the least violating
        trajectory).

        Parameters
        ----------
        x0 : array_like, shape (9,)
            Current error state.
        w : array_like, shape (9,) or (N, 9), optional
            Disturbance: ``ω`` held over the horizon (9,), or ``ω_i`` per stage (N, 9).
        guess : Guess, optional
        heading : array_like, shape (N,), optional
            Camera heading ``θ_i`` in rad per stage (see :meth:`control`); ``None``: the fixed field of view.
        u_ref : array_like, shape (3,) or (N, 3), optional
            Input target in m/s² (see :meth:`control`); ``None``: the input cost ``uᵀRu``.
        extra_rows : array_like, shape (N, k, 3), optional
            Extra rows on the position error, k ≤ :attr:`max_extra_rows` (see :meth:`control`).
        extra_b : array_like, shape (N, k), optional
            Their right-hand sides, m.
        """
        t0 = _clock()
        x0a, wa = self.normalise_inputs(x0, w)
        try:
            if extra_rows is not None or extra_b is not None or self._k_rows:
                self._set_extra_rows(extra_rows, extra_b)
            if heading is not None or self._rotated:
                self._set_heading(heading)
            if u_ref is not None:
                self._set_input_target(u_ref)
            elif self._targeted:
                self._clear_input_target()
        finally:
            self._update_fast()
        U, X, V = self._U, self._X, self._V
        if guess is not None and not isinstance(guess, (Guess, SolveResult)):
            raise ArgumentTypeError(f"guess must be a Guess (inputs (N, 3), states (N, 9)), got {type(guess).__name__}")
        if guess is not None and (np.shape(guess.inputs) != U.shape or np.shape(guess.states) != X.shape):
            raise ValueError(
                f"guess must hold inputs of shape {U.shape} and states of shape {X.shape}, got "
                f"{np.shape(guess.inputs)} and {np.shape(guess.states)}"
            )
        src_u = self._U if guess is None else _as_array("guess.inputs", guess.inputs, "numbers")
        src_x = self._X if guess is None else _as_array("guess.states", guess.states, "numbers")
        k = self._k
        # a user's guess carries no start state: its stage 0 is tracked without correction
        code = k.prepare(
            x0a, wa, U, X, V, src_u, src_x, x0a, guess is not None, self.u_hover, self._uin, self._dyn, self._Kfb,
            self._GK, False, self._G, self._bx, self._ubox, self._paper, self._Usim, self._Xsim,
        )
        if code == kn.S_INVALID_INPUT:
            self._raise_invalid(x0a, wa)
        if code == kn.S_NEED_PHASE1:
            self._phase_one_and_newton(x0a, wa)
        else:
            self._newton(x0a, wa)
        return self._result(t0, code == kn.S_NEED_PHASE1)

    # ------------------------------------------------------------------ internals
    def _set_tightening(self, tighten: ArrayLike) -> None:
        t = tighten if type(tighten) is np.ndarray and tighten.dtype is _F64 else _as_array("tighten", tighten, "numbers")
        n, m = self.N, self._m
        if t.shape not in ((m,), (n, m)):
            raise ValueError(f"tighten must have shape ({m},) or ({n}, {m}), got shape {t.shape}")
        if not (np.all(np.isfinite(t)) and np.all(t >= 0.0)):
            raise ValueError(f"tighten must be finite and ≥ 0, got {t.tolist()!r}")
        np.subtract(self.b_x, t, out=self._bx[:, :m])  # the field-of-view rows only
        self._tightened = True

    def _set_extra_rows(self, rows: ArrayLike | None, b: ArrayLike | None) -> None:
        """The extra rows of a call (docs/solver.md): ``rows`` (N, k, 3) and ``b`` (N, k), k ≤ m_max, after the
        field-of-view rows of every stage (:func:`kernels.set_extra_rows`; no allocation for float64 arrays);
        both ``None``: none (the field-of-view rows alone, laid out as without extra rows). A bad argument is
        a one-line ``ValueError`` and leaves the problem without extra rows."""
        try:
            self._write_extra_rows(rows, b)
        except ValueError:  # ArgumentTypeError too
            if self._k_rows:
                self._use_rows(0)
            raise

    def _write_extra_rows(self, rows: ArrayLike | None, b: ArrayLike | None) -> None:
        """:meth:`_set_extra_rows` without the clean-up after an error."""
        if rows is None or b is None:
            if rows is not None or b is not None:
                given, missing = ("extra_rows", "extra_b") if b is None else ("extra_b", "extra_rows")
                raise ValueError(f"{given} needs {missing} too (rows (N, k, 3) and right-hand sides (N, k)), "
                                 f"got {missing}=None")
            if self._k_rows:
                self._use_rows(0)
            return
        g = rows if _is_kernel_ready(rows) else _as_array("extra_rows", rows, "numbers")
        c = b if _is_kernel_ready(b) else _as_array("extra_b", b, "numbers")
        n, mx = self.N, self.max_extra_rows
        if g.ndim != 3 or g.shape[0] != n or g.shape[2] != 3 or g.shape[1] > mx:
            raise ValueError(f"extra_rows must have shape ({n}, k, 3) with k ≤ max_extra_rows = {mx}, "
                             f"got shape {g.shape}")
        k = g.shape[1]
        if c.shape != (n, k):
            raise ValueError(f"extra_b must have shape ({n}, {k}) (as extra_rows' first two), got shape {c.shape}")
        if k != self._k_rows:
            self._use_rows(k)
        code = self._k.set_extra_rows(g, c, self._m, self._G, self._bx)
        if code:
            name, v, what = ("extra_b", c, "finite (m)") if code == 2 else ("extra_rows", g, "finite and nonzero")
            raise ValueError(f"{name} must be {what}, got {v.tolist()!r}")

    def _use_rows(self, k: int) -> None:
        """Make the first ``m + k`` rows per stage the active ones (the field-of-view rows kept, the extra ones
        to be written): re-lay the rows in the ``G``, ``bx`` segments and tell the kernels (``ipar``)."""
        m = self._m
        self._Gf[...] = self._G[:, :m]
        self._bf[...] = self._bx[:, :m]
        self._G, self._bx = self._G_active[k], self._bx_active[k]
        self._G[:, :m] = self._Gf
        self._bx[:, :m] = self._bf
        self._k_rows = k
        self._ipar[kn.I_XROWS] = k
        self._set_newton_args()

    def _set_input_target(self, u_ref: ArrayLike) -> None:
        """Centre the input cost (and the recentred input barrier) on ``u_ref`` (3,) or (N, 3), clipped into
        the shrunk box: the target goes into the data group's ``uref`` and its linear term into ``lin``
        (:func:`kernels.set_input_target`; no allocation for a float64 array)."""
        u = u_ref if type(u_ref) is np.ndarray and u_ref.dtype is _F64 else _as_array("u_ref", u_ref, "numbers")
        if u.shape != (NU,) and u.shape != self._uref.shape:
            raise ValueError(f"u_ref must have shape (3,) or ({self.N}, 3) (m/s²), got shape {u.shape}")
        np.clip(u, self._ur_box[0], self._ur_box[1], out=self._uref)  # a (3,) target is held over the horizon
        if not self._k.set_input_target(self._uref, self._R2, self._ubox, self._mu_u, self._recentred, self._lin):
            self._clear_input_target()
            raise ValueError(f"u_ref must be finite (m/s²), got {np.asarray(u).tolist()!r}")
        self._targeted = True

    def _clear_input_target(self) -> None:
        """Back to the input cost ``uᵀRu`` and the barrier's own centre (the data of construction)."""
        self._lin[:, :3] = self._lin_u0
        self._uref[:] = 0.0
        self._targeted = False

    def normalise_inputs(self, x0: ArrayLike, w: ArrayLike | None) -> tuple[F, F]:
        """``x0`` and ``w`` as :meth:`control` passes them to the kernel: ``x0`` (9,) float64 C-contiguous
        and writeable (the argument itself when it already is, else a copy), and the per-stage
        disturbance (N, 9), a preallocated buffer filled from ``w`` (held rows for a (9,) ``w``, zeros for
        None; valid until the next call). Type and shape checks only; finiteness is checked inside the
        kernel (no extra pass).

        Raises
        ------
        ArgumentTypeError
            Not numbers (names the parameter).
        ValueError
            A wrong shape (names the parameter and the shape).
        """
        # _is_kernel_ready, written out (the hot path: one call less)
        x0a = x0 if type(x0) is np.ndarray and x0.dtype is _F64 and x0.flags.carray else _as_array("x0", x0)
        if x0a.shape != _SHAPE_X:
            raise ValueError(f"x0 must have shape (9,), got shape {x0a.shape}")
        if w is None:
            self._w1 = self._zero_w
            return x0a, self._zero_W
        wa = w if type(w) is np.ndarray and w.dtype is _F64 else _as_array("w", w)
        if wa.shape != _SHAPE_X and wa.shape != self._W.shape:
            raise ValueError(f"w must have shape (9,) or ({self.N}, 9), got shape {wa.shape}")
        self._W[:] = wa  # a (9,) w is broadcast to every stage: no allocation
        if wa.ndim == 1:  # phase I reads the held ω: a copy in the kernels' layout, whatever w's
            self._w9[:] = wa
            self._w1 = self._w9
        else:
            self._w1 = self._W
        return x0a, self._W

    def _set_heading(self, heading: ArrayLike | None) -> None:
        """Rotate the field-of-view rows (and the recentring term) to ``heading`` (N,) in place; ``None``
        restores the fixed rows (a copy only if a heading was set before)."""
        if heading is None:
            if self._rotated:
                self._G[:, : self._m] = self._G0
                self._lin[:] = self._lin0
                self._rotated = False
            return
        th = heading if _is_kernel_ready(heading) else _as_array("heading", heading, "angles")
        if th.shape != self._th.shape:
            raise ValueError(f"heading must have shape ({self.N},), got shape {th.shape}")
        if not self._k.set_heading(self._a, self._g0, th, self._G, self._lin):
            raise ValueError(f"heading must be finite, got {th.tolist()!r}")
        self._rotated = True

    @staticmethod
    def _raise_invalid(x0: F, w: F) -> None:
        name, v = ("x0", x0) if not np.isfinite(x0).all() else ("w", w)
        raise ValueError(f"{name} must be finite, got {v.tolist()!r}")

    def _newton(self, x0: F, w: F) -> None:
        self._k.newton(x0, w, *self._newton_args)

    def _phase_one_and_newton(self, x0: F, w: F) -> None:
        """Phase I (rare: no tracked guess is strictly inside), then Algorithm 1 from its point.

        When phase I proves that no strictly feasible trajectory exists, the status is ``INFEASIBLE``
        and ``U, X`` hold the least violating trajectory (the recovery plan) if the LP was solved,
        else the tracked guess; ``self._recovery_ok`` says which.
        """
        per_stage = self._rotated or self._k_rows > 0  # rows other than the fixed ones: the LP is built on them
        feasible, solved = self._phase1.solve(x0, self._w1, self._U, self._bx, self._G if per_stage else None)
        self._recovery_ok = solved and not feasible
        if solved:
            self._k.simulate(x0, w, self._U, self._dyn, self._X)
        if feasible:
            self._newton(x0, w)
        else:
            self._out_i[kn.O_STATUS] = kn.S_INFEASIBLE
            self._out_i[kn.O_ITER] = 0
            self._out_i[kn.O_BACKTRACK] = 0
            self._out_f[0] = np.nan

    def _result(self, t0: float, phase1: bool) -> SolveResult:
        status, it, bt, _ = self._out_i.tolist()
        return solve_result(self._snap.copy(), self.N, self._statuses[status], it, bt,
                           _clock() - t0, phase1)

    # ------------------------------------------------------------------ diagnostics
    def barrier(self, x: ArrayLike, u: ArrayLike) -> float | NDArray[np.float64]:
        """``φ_x(x) + φ_u(u)`` of Eq. (7) with this controller's constraints and weights.

        Parameters
        ----------
        x : array_like, shape (9,) or (K, 9)
            Error state(s).
        u : array_like, shape (3,) or (K, 3)
            Input(s) in m/s².

        Returns
        -------
        float or ndarray (K,)
            NaN where a slack is ≤ 0 (outside the barrier's domain).
        """
        return barrier_value(x, u, self.f_x, self.b_x, self.f_u, self.b_u, self.config.mu_x, self.config.mu_u)

    def objective(self, x0: ArrayLike, res: SolveResult | Guess) -> float:
        """Barrier objective of Eq. (5) at a plan, with the recentring term for ``barrier="recentred"``
        (up to its constant; NaN outside the domain). The nominal field of view, not a tightened one; the
        extra rows of the last call (``extra_rows``), if any, with their plain log barrier."""
        U, X = res.inputs, res.states
        cfg = self.config
        sx = self.b_x - X @ self.f_x.T
        su = self.b_u - U @ self.f_u.T
        if self._k_rows:
            m = self._m
            se = self._bx[:, m:] - np.einsum("ijk,ik->ij", self._G[:, m:], X[:, POS])
            sx = np.concatenate([sx, se], axis=1)
        if np.any(sx <= 0) or np.any(su <= 0):
            return float("nan")
        quad = np.einsum("ij,jk,ik->", X, cfg.Q, X) + np.einsum("ij,jk,ik->", U, cfg.R, U)
        lin = float(np.sum(self._lin[:, :3] * U) + np.sum(self._lin[:, 3:] * X[:, POS]))
        return float(quad + lin - cfg.mu_x * np.log(sx).sum() - cfg.mu_u * np.log(su).sum())


def _lqr_gain(model: DiscreteModel, Q2: F, R2: F) -> F:
    """LQR gain K (3×9) used only to track a guess (:func:`~fovmpc.solver.kernels.track`).

    The infinite-horizon LQR of the double integrator without the integral states (the position and
    velocity block of ``Q2``, and ``R2``); K's integral columns are zero. Leaving the integrals out
    keeps the tracking law from saturating when a long flight has wound them up (the start must stay
    inside, not be optimal).
    """
    from scipy.linalg import solve_discrete_are

    pv = np.array([0, 1, 3, 4, 6, 7])
    A, B = model.A[np.ix_(pv, pv)], model.B[pv]
    Q = Q2[np.ix_(pv, pv)]
    P = solve_discrete_are(A, B, Q, R2)
    K = np.zeros((NU, NX))
    K[:, pv] = np.linalg.solve(R2 + B.T @ P @ B, B.T @ P @ A)
    return np.ascontiguousarray(K)
