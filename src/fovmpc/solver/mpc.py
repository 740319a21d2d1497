"""The barrier MPC controller: one solve (Algorithm 1), and the closed-loop step with warm start and the
paper's restart mechanism."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import MPCConfig
from ..constraints import barrier_value, fov_constraints, input_constraints, recentring_gradient
from ..model import NU, NX, POS, DiscreteModel, discrete_model
from . import kernels as kn
from . import reference as ref
from .status import FallbackReason, SolveStatus

__all__ = ["BarrierMPC", "SolveResult", "ControlResult", "Guess"]

F = NDArray[np.float64]


@dataclass(frozen=True)
class Guess:
    """A starting point for Algorithm 1: inputs (N, 3) and states (N, 9). The multipliers always start
    at zero (Algorithm 1, line 5)."""

    inputs: F
    states: F


@dataclass(frozen=True)
class SolveResult:
    """Outcome of one call of Algorithm 1.

    Attributes
    ----------
    inputs : ndarray, shape (N, 3)
        ``u_0 … u_{N−1}`` in m/s².
    states : ndarray, shape (N, 9)
        ``x_1 … x_N`` (error state).
    duals : ndarray, shape (N, 9)
        Multipliers ``η`` of the dynamics rows.
    status : SolveStatus
    iterations : int
        Newton steps taken.
    residual : float
        ``‖ρ‖₂`` at the returned point (NaN outside the barrier's domain).
    backtracks : int
        Total line-search halvings.
    solve_time_s : float
        Wall time of the call in s.
    phase1 : bool
        Whether a phase-I problem supplied the starting point.
    """

    inputs: F
    states: F
    duals: F
    status: SolveStatus
    iterations: int
    residual: float
    backtracks: int
    solve_time_s: float
    phase1: bool = False

    @property
    def success(self) -> bool:
        """``status == SOLVED``."""
        return self.status == SolveStatus.SOLVED


@dataclass(frozen=True)
class ControlResult:
    """Outcome of one closed-loop step :meth:`BarrierMPC.control`.

    Attributes
    ----------
    u : ndarray, shape (3,)
        Input to apply now, m/s² (always finite, always inside ``[u_min, u_max]``).
    solve : SolveResult
        This step's solve.
    fallback : bool
        Whether ``u`` is not the fresh plan's first input.
    reason : FallbackReason
    plan_age : int
        Steps since the plan that supplied ``u`` was computed (0 for a fresh plan).
    clipped : bool
        Whether the input the solver produced was outside the input box and ``u`` is it clipped into the
        box (only the paper's line search without restart can produce one: its iterate may leave the
        barrier's domain).
    """

    u: F
    solve: SolveResult
    fallback: bool
    reason: FallbackReason
    plan_age: int
    clipped: bool = False



#: Fraction of the input box's width on each side that ``control(…, u_ref=…)`` keeps ``u_ref`` away
#: from the bounds (a disturbance the box cannot hold is held as far as it can be).
UREF_MARGIN = 0.05


def _as_array(name: str, value: ArrayLike, what: str = "9 numbers") -> F:
    """``value`` as a float64 array; anything that is not numbers is a ValueError naming ``name``."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be an array of {what}, got {value!r}") from None

class BarrierMPC:
    """Barrier MPC of the paper, Eq. (5)–(11), solved by Algorithm 1.

    Build once (allocates every buffer), then call :meth:`solve` or :meth:`control` each step.

    Parameters
    ----------
    config : MPCConfig
    backend : {"numba", "numpy"}
        ``"numba"``: the compiled kernels; ``"numpy"``: their plain NumPy twins (the reference solver).
    """

    def __init__(self, config: MPCConfig | None = None, backend: Literal["numba", "numpy"] = "numba") -> None:
        self.config = cfg = config if config is not None else MPCConfig()
        if backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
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
        # the objective's constant linear term per stage (kernels.evaluate): −∇φ at the reference for the
        # recentred barrier (inputs in columns 0–2, position errors in 3–5), zero for the paper's
        self._lin = np.zeros((n, 6))
        self._g0 = np.zeros(3)  # the position part of ∇φ_x at the reference, camera frame (heading 0)
        if cfg.barrier == "recentred":
            g_x, g_u = recentring_gradient(self.f_x, self.b_x, self.f_u, self.b_u, cfg.mu_x, cfg.mu_u)
            self._lin[:, :3] = -g_u
            self._lin[:, 3:] = -g_x[POS]
            self._g0[:] = g_x[POS]
        # a moving camera (design.md §6): the fixed rows and linear term, restored when heading is None
        self._a = np.ascontiguousarray(self.f_x[:, POS])
        self._G0 = self._G.copy()
        self._lin0 = self._lin.copy()
        self._th = np.zeros(n)
        self._rotated = False
        # per-stage disturbance ω_i (N, 9): the kernels' w, filled per call; zeros for w=None
        self._W = np.zeros((n, NX))
        self._zero_W = np.zeros((n, NX))
        self._w1 = self._zero_w = np.zeros(NX)  # phase I's view of w: (9,) when held, else the rows
        self._lin_u0 = self._lin[:, :3].copy()  # the input part for u_ref = 0 (see _set_input_target)
        self._ur = np.zeros(NU)
        self._gu = np.zeros(NU)
        self._su = np.zeros(self.f_u.shape[0])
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
        self._ipar = np.zeros(4, dtype=np.int64)
        self._ipar[kn.I_MAX_ITER] = cfg.max_iter
        self._ipar[kn.I_MAX_BACKTRACK] = cfg.max_backtrack
        self._ipar[kn.I_MODE] = kn.MODE_PAPER if cfg.line_search == "paper" else kn.MODE_FEASIBLE
        self._ipar[kn.I_RESTART] = int(cfg.restart)
        self._paper = cfg.line_search == "paper"
        self._fixed_iter = cfg.tol == 0.0
        self._fw = np.zeros(kn.workspace_size(n, m))
        self._iw = np.zeros(1, dtype=np.int64)
        self._out_i = np.zeros(4, dtype=np.int64)
        self._out_f = np.zeros(1)
        self._U = np.zeros((n, NU))
        self._X = np.zeros((n, NX))
        self._V = np.zeros((n, NX))
        self._Xsim = np.zeros((n, NX))
        self._u_out = np.zeros(NU)
        # controller memory: the guess, the stored solution it is shifted from, the stored plan,
        # (has_guess, has_plan, failed calls, pending shift) and the plan's age in model steps
        self._GU = np.zeros((n, NU))
        self._GX = np.zeros((n, NX))
        self._GX0 = np.zeros(NX)
        self._SU = np.zeros((n, NU))
        self._SX = np.zeros((n, NX))
        self._SX0 = np.zeros(NX)
        self._PLAN = np.zeros((n, NU))
        self._mem = np.zeros(kn.N_MEM, dtype=np.int64)
        self._fmem = np.zeros(kn.N_FMEM)
        # The hover input: zero if strictly inside the box, else the box's middle.
        mid = 0.5 * (cfg.u_min + cfg.u_max)
        self.u_hover: F = np.where((cfg.u_min < 0.0) & (cfg.u_max > 0.0), 0.0, mid)
        self._phase1 = _PhaseOne(self.model, n, self._G[0], self.b_x, cfg.u_min, cfg.u_max)
        self._uin = np.vstack([self._phase1.u_lo_inner, self._phase1.u_hi_inner])
        self._Usim = np.zeros((n, NU))
        self._Kfb = _lqr_gain(self.model, self._Q2, self._R2)
        self._recovery_ok = False
        self._statuses = tuple(SolveStatus)
        self._reasons = tuple(FallbackReason)
        # The kernels' argument lists after (x0, w): the buffers are allocated once, so the tuples hold
        # for the object's life (the per-step call does no attribute look-ups; benchmarks reuse them).
        self._step_args = (
            self._U, self._X, self._V, self._GU, self._GX, self._GX0, self._SU, self._SX, self._SX0, self._PLAN,
            self._mem, self._fmem, self.u_hover, self._uin, self._dyn, self._Kfb, self._Q2, self._R2, self._G,
            self._bx, self._ubox, self._lin, self._par, self._ipar, self._fw, self._iw, self._out_i, self._out_f,
            self._u_out, self._Usim, self._Xsim,
        )
        self._newton_args = (
            self._U, self._X, self._V, self._dyn, self._Q2, self._R2, self._G, self._bx, self._ubox, self._lin,
            self._par, self._ipar, self._fw, self._iw, self._out_i, self._out_f,
        )
        self.reset()

    # ------------------------------------------------------------------ closed loop
    def reset(self) -> None:
        """Forget the warm start and the stored plan (next :meth:`control` starts cold)."""
        self._mem[:] = 0
        self._fmem[:] = 0.0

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
        return (self.b_x[None, :] - self._bx).copy()

    def control(
        self,
        x0: ArrayLike,
        w: ArrayLike | None = None,
        elapsed: float | None = None,
        tighten: ArrayLike | None = None,
        *,
        heading: ArrayLike | None = None,
        u_ref: ArrayLike | None = None,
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
        heading : array_like, shape (N,), optional
            Camera heading ``θ_i`` in rad at stage ``i`` (the time of ``x_{i+1}``): the field-of-view
            rows become ``F_c R_z(θ_i)ᵀ`` (design.md §6). ``None``: the fixed field of view.
        u_ref : array_like, shape (3,), optional
            Steady-state input in m/s² the input cost is centred on, ``(u − u_ref)ᵀR(u − u_ref)``, and, with
            the recentred barrier, the input barrier's recentring point (zero gradient at ``u_ref``); held
            until given again, ``None`` restores ``u_ref = 0``. With ``w = B_d d`` for a constant
            disturbance acceleration ``d``, ``u_ref = −d`` makes the reference (error 0, input ``−d``) the
            unconstrained optimum: offset-free tracking (Muske & Badgwell 2002). Clipped into the input box
            shrunk by :data:`UREF_MARGIN` of its width on each side.
        """
        t0 = time.perf_counter()
        x0a, wa = self._inputs(x0, w)
        if heading is not None or self._rotated:
            self._set_heading(heading)
        if elapsed is None or self._per_stage:
            self._par[kn.P_SHIFT] = 1.0
        else:
            e = float(elapsed)
            if not (e >= 0.0 and math.isfinite(e)):
                raise ValueError(f"elapsed must be a finite time ≥ 0 s, got {elapsed!r}")
            self._par[kn.P_SHIFT] = e / self.config.dt
        if tighten is not None:
            self._set_tightening(tighten)
        elif self._tightened:
            self._bx[:] = self.b_x
            self._tightened = False
        if u_ref is not None:
            self._set_input_target(u_ref)
        elif self._targeted:
            self._lin[:, :3] = self._lin_u0
            self._targeted = False
        k = self._k
        out_i = self._out_i
        k.control_step(x0a, wa, *self._step_args)
        code = out_i[kn.O_STATUS]
        phase1 = False
        if code < 0:
            if code == kn.S_INVALID_INPUT:
                self._raise_invalid(x0a, wa)
            phase1 = True
            self._phase_one_and_newton(x0a, wa)
            out_i[3] = k.restart_update(
                out_i[kn.O_STATUS], x0a, self._U, self._X, self._fixed_iter, self.config.restart,
                self._par[kn.P_SHIFT], self._G, self._bx, self._ubox, self.u_hover, self._SU, self._SX, self._SX0,
                self._PLAN, self._mem, self._fmem, self._u_out,
            )
            if self._recovery_ok and self.config.recovery == "phase1":
                # no strictly feasible trajectory: fly the least violating one (its inputs are in bounds)
                self._u_out[:] = self._U[0]
                out_i[3] = int(FallbackReason.RECOVERY)
        res = self._result(t0, phase1)
        reason = self._reasons[out_i[3]]
        age = int(self._mem[kn.M_PLAN_AGE]) if reason in (FallbackReason.SOLVER_FAILED, FallbackReason.RECOVERY) else 0
        u = self._u_out.copy()
        ub = self._ubox
        clipped = not (ub[0, 0] <= u[0] <= ub[1, 0] and ub[0, 1] <= u[1] <= ub[1, 1] and ub[0, 2] <= u[2] <= ub[1, 2])
        if clipped:  # a vehicle never gets an out-of-bounds command
            np.clip(u, ub[0], ub[1], out=u)
        return ControlResult(u, res, reason is not FallbackReason.NONE, reason, age, clipped)

    # ------------------------------------------------------------------ one solve
    def solve(
        self, x0: ArrayLike, w: ArrayLike | None = None, guess: Guess | None = None, *,
        heading: ArrayLike | None = None,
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
        """
        t0 = time.perf_counter()
        x0a, wa = self._inputs(x0, w)
        if heading is not None or self._rotated:
            self._set_heading(heading)
        U, X, V = self._U, self._X, self._V
        if guess is not None and (np.shape(guess.inputs) != U.shape or np.shape(guess.states) != X.shape):
            raise ValueError(
                f"guess must hold inputs of shape {U.shape} and states of shape {X.shape}, got "
                f"{np.shape(guess.inputs)} and {np.shape(guess.states)}"
            )
        src_u = self._U if guess is None else np.ascontiguousarray(guess.inputs, dtype=np.float64)
        src_x = self._X if guess is None else np.ascontiguousarray(guess.states, dtype=np.float64)
        k = self._k
        # a user's guess carries no start state: its stage 0 is tracked without correction
        code = k.prepare(
            x0a, wa, U, X, V, src_u, src_x, x0a, guess is not None, self.u_hover, self._uin, self._dyn, self._Kfb,
            self._G, self._bx, self._ubox, self._paper, self._Usim, self._Xsim,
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
        t = np.asarray(tighten, dtype=np.float64)
        n, m = self._bx.shape
        if t.shape not in ((m,), (n, m)):
            raise ValueError(f"tighten must have shape ({m},) or ({n}, {m}), got shape {t.shape}")
        if not (np.all(np.isfinite(t)) and np.all(t >= 0.0)):
            raise ValueError(f"tighten must be finite and ≥ 0, got {t.tolist()!r}")
        np.subtract(self.b_x, t, out=self._bx)
        self._tightened = True

    def _set_input_target(self, u_ref: ArrayLike) -> None:
        """The input part of the linear term for ``(u − u_r)ᵀR(u − u_r)`` and a barrier recentred at u_r:
        ``−R2 u_r − μ_u F_uᵀ(1/(b_u − F_u u_r))`` (the last term only for ``barrier="recentred"``)."""
        u = u_ref if type(u_ref) is np.ndarray and u_ref.dtype == np.float64 else _as_array("u_ref", u_ref, "3 numbers")
        if u.shape != (NU,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_ref must be 3 finite numbers (m/s²), got {np.asarray(u).tolist()!r}")
        ur, su = self._ur, self._su
        np.clip(u, self._ur_box[0], self._ur_box[1], out=ur)
        lin = self._lin[0, :3]
        np.dot(self._R2, ur, out=lin)
        np.negative(lin, out=lin)
        if self.config.barrier == "recentred":
            np.dot(self.f_u, ur, out=su)
            np.subtract(self.b_u, su, out=su)
            np.divide(self.config.mu_u, su, out=su)
            np.dot(self.f_u.T, su, out=self._gu)
            lin -= self._gu
        self._lin[1:, :3] = lin
        self._targeted = True

    def _inputs(self, x0: ArrayLike, w: ArrayLike | None) -> tuple[F, F]:
        """Shape checks only; finiteness is checked inside the kernel (no extra pass). Returns ``x0`` and
        the per-stage disturbance (N, 9): a preallocated buffer filled from ``w`` (zeros for None)."""
        x0a = x0 if type(x0) is np.ndarray and x0.dtype == np.float64 else _as_array("x0", x0)
        if x0a.shape != (NX,):
            raise ValueError(f"x0 must have shape (9,), got shape {x0a.shape}")
        if w is None:
            self._w1 = self._zero_w
            return x0a, self._zero_W
        wa = w if type(w) is np.ndarray and w.dtype == np.float64 else _as_array("w", w)
        if wa.shape != (NX,) and wa.shape != self._W.shape:
            raise ValueError(f"w must have shape (9,) or ({self.N}, 9), got shape {wa.shape}")
        self._W[:] = wa  # a (9,) w is broadcast to every stage: no allocation
        self._w1 = wa if wa.ndim == 1 else self._W
        return x0a, self._W

    def _set_heading(self, heading: ArrayLike | None) -> None:
        """Rotate the field-of-view rows (and the recentring term) to ``heading`` (N,) in place; ``None``
        restores the fixed rows (a copy only if a heading was set before)."""
        if heading is None:
            if self._rotated:
                self._G[:] = self._G0
                self._lin[:] = self._lin0
                self._rotated = False
            return
        th = heading if type(heading) is np.ndarray and heading.dtype == np.float64 else _as_array("heading", heading, "angles")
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
        feasible, solved = self._phase1.solve(x0, self._w1, self._U, self._bx, self._G if self._rotated else None)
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
        o = self._out_i
        return SolveResult(
            self._U.copy(), self._X.copy(), self._V.copy(), self._statuses[o[kn.O_STATUS]], int(o[kn.O_ITER]),
            float(self._out_f[0]), int(o[kn.O_BACKTRACK]), time.perf_counter() - t0, phase1,
        )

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
        (up to its constant; NaN outside the domain). The nominal field of view, not a tightened one."""
        U, X = res.inputs, res.states
        cfg = self.config
        sx = self.b_x - X @ self.f_x.T
        su = self.b_u - U @ self.f_u.T
        if np.any(sx <= 0) or np.any(su <= 0):
            return float("nan")
        quad = np.einsum("ij,jk,ik->", X, cfg.Q, X) + np.einsum("ij,jk,ik->", U, cfg.R, U)
        lin = float(np.sum(self._lin[:, :3] * U) + np.sum(self._lin[:, 3:] * X[:, POS]))
        return float(quad + lin - cfg.mu_x * np.log(sx).sum() - cfg.mu_u * np.log(su).sum())


_LINPROG_READY = False


def _warm_up_linprog() -> None:
    """The first HiGHS call in a process costs 0.15–0.5 s of one-time set-up; pay it at construction,
    not in the first control step that needs phase I."""
    global _LINPROG_READY
    if _LINPROG_READY:
        return
    from scipy.optimize import linprog

    linprog(np.array([1.0]), A_ub=np.array([[-1.0]]), b_ub=np.array([0.0]), bounds=[(None, 1.0)], method="highs")
    _LINPROG_READY = True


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


class _PhaseOne:
    """Phase I: the most interior trajectory, by a linear program over the inputs.

    maximise t  s.t.  a_jᵀ p_{i+1}(U) + ‖a_j‖ t ≤ c_j,  u_lo + t ≤ u_i ≤ u_hi − t,  u_lo ≤ u_i ≤ u_hi,
    t ≤ t_max, with the states eliminated through the dynamics. A strictly feasible trajectory exists
    iff t* > 0; when t* ≤ 0 the solution is the trajectory whose worst violation is smallest.
    The rows ``a_j`` may differ per stage (a turning camera) and the disturbance may be per stage.
    """

    def __init__(self, model: DiscreteModel, n: int, g: F, b: F, u_lo: F, u_hi: F) -> None:
        A, B = model.A, model.B
        self.n = n
        width = u_hi - u_lo
        self.u_lo_inner = u_lo + 1e-6 * width
        self.u_hi_inner = u_hi - 1e-6 * width
        self.u_lo, self.u_hi = u_lo, u_hi
        # p_{i+1} = Sx_i x0 + Sw_i w + Σ_k Su_{i,k} u_k   (positions only)
        Apow = [np.eye(NX)]
        for _ in range(n):
            Apow.append(A @ Apow[-1])
        self.Sx = np.stack([Apow[i + 1][POS] for i in range(n)])  # (n, 3, 9)
        acc = np.zeros((NX, NX))
        Sw = []
        for i in range(n):
            acc = acc + Apow[i]
            Sw.append(acc[POS].copy())
        self.Sw = np.stack(Sw)  # (n, 3, 9)
        # per-stage disturbance: p_{i+1} gets Σ_{k ≤ i} A^{i−k}[POS] ω_k
        self.Swk = np.zeros((n, 3, n * NX))
        for i in range(n):
            for k in range(i + 1):
                self.Swk[i, :, NX * k : NX * (k + 1)] = Apow[i - k][POS]
        Su = np.zeros((n, 3, n * NU))
        for i in range(n):
            for k in range(i + 1):
                Su[i, :, NU * k : NU * (k + 1)] = (Apow[i - k] @ B)[POS]
        self.Su = Su
        m = g.shape[0]
        norms = np.linalg.norm(g, axis=1)
        rows_x = np.einsum("jp,ipv->ijv", g, Su).reshape(n * m, n * NU)
        a_x = np.hstack([rows_x, np.tile(norms, n)[:, None]])
        eye = np.eye(n * NU)
        ones = np.ones((n * NU, 1))
        a_u = np.vstack([np.hstack([eye, ones]), np.hstack([-eye, ones])])
        self.A_ub = np.vstack([a_x, a_u])
        self._a_u = a_u
        self._g, self._b, self._m = g, b, m
        self._bu = np.concatenate([np.tile(u_hi, n), -np.tile(u_lo, n)])
        self._t_max = 0.25 * float(width.min())
        # inputs stay inside their bounds even when t < 0 (then only the field of view is violated)
        self._bounds = [(float(lo), float(hi)) for lo, hi in zip(np.tile(u_lo, n), np.tile(u_hi, n))]
        self._bounds.append((None, self._t_max))
        self._c = np.zeros(n * NU + 1)
        self._c[-1] = -1.0
        _warm_up_linprog()

    def solve(self, x0: F, w: F, U: F, bx: F | None = None, G: F | None = None) -> tuple[bool, bool]:
        """The most interior inputs, or, when there are none, the least violating.

        ``w``: the disturbance held over the horizon (9,) or per stage (N, 9). ``bx`` (N, m): the
        right-hand sides per stage (default: the nominal ``b``). ``G`` (N, m, 3): the field-of-view rows
        per stage (a turning camera; default: the fixed rows, whose constraint matrix is built once).

        Writes the LP's inputs into ``U`` (N, 3) whenever the LP is solved, and returns
        ``(strictly_feasible, solved)``. The inputs always respect their bounds; when no strictly
        feasible trajectory exists, they minimise the largest violation of the field of view over
        the horizon (the recovery plan).
        """
        from scipy.optimize import linprog

        n, m = self.n, self._m
        p_free = self.Sx @ x0 + (self.Sw @ w if w.ndim == 1 else self.Swk @ w.reshape(-1))  # (n, 3)
        b = self._b[None, :] if bx is None else bx
        if G is None:
            a_ub = self.A_ub
            b_x = (b - p_free @ self._g.T).reshape(n * m)
        else:
            rows_x = np.einsum("ijp,ipv->ijv", G, self.Su).reshape(n * m, n * NU)
            norms = np.linalg.norm(G, axis=2).reshape(n * m, 1)
            a_ub = np.vstack([np.hstack([rows_x, norms]), self._a_u])
            b_x = (b - np.einsum("ijp,ip->ij", G, p_free)).reshape(n * m)
        b_ub = np.concatenate([b_x, self._bu])
        sol = linprog(self._c, A_ub=a_ub, b_ub=b_ub, bounds=self._bounds, method="highs")
        if sol.status != 0 or sol.x is None:
            return False, False
        U[:] = sol.x[:-1].reshape(n, NU)
        return bool(sol.x[-1] > 1e-9), True
