"""The correctness oracle: the same barrier problem through cvxpy + Clarabel (``log`` expressed exactly).

Needs the ``oracle`` extra (``pip install fovmpc[oracle]``). Slow (tens of ms a solve); for tests and
benchmarks, never for control.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..config import MPCConfig
from ..constraints import fov_constraints, input_constraints, moving_fov_rows, recentring_gradient
from ..lazy import optional_import
from ..model import discrete_model

__all__ = ["CLARABEL_TIGHT", "solve_barrier_cvxpy"]

F = NDArray[np.float64]

#: Clarabel settings tight enough to check our solver to 1e-6 and better.
CLARABEL_TIGHT = dict(
    tol_gap_abs=1e-12,
    tol_gap_rel=1e-12,
    tol_feas=1e-12,
    tol_ktratio=1e-10,
    max_iter=500,
    static_regularization_constant=1e-12,
    iterative_refinement_reltol=1e-14,
    iterative_refinement_abstol=1e-14,
    iterative_refinement_max_iter=50,
)


#: The oracle's attempts, in order, as changes of :data:`CLARABEL_TIGHT` (see :func:`solve_barrier_cvxpy`).
_RETRIES = (
    {},
    {"static_regularization_constant": 1e-8},
    {"max_step_fraction": 0.9},
    *({"tol_gap_abs": gap, "tol_gap_rel": gap, "tol_feas": gap} for gap in (1e-11, 1e-10, 1e-9)),
)


def solve_barrier_cvxpy(
    config: MPCConfig,
    x0: ArrayLike,
    w: ArrayLike | None = None,
    tighten: ArrayLike | None = None,
    heading: ArrayLike | None = None,
    u_ref: ArrayLike | None = None,
    extra_rows: ArrayLike | None = None,
    extra_b: ArrayLike | None = None,
    **clarabel: float,
) -> tuple[F, F, str]:
    """Minimise the barrier objective of Eq. (5) with cvxpy + Clarabel.

    With ``config.barrier == "recentred"`` the objective has the recentring term ``−∇φ(0)ᵀz`` per stage
    (the barriers' gradient at the reference, on the nominal faces; with ``heading``, at stage ``i``'s
    reference on its rotated faces).

    Parameters
    ----------
    config : MPCConfig
    x0 : array_like, shape (9,)
        Initial error state.
    w : array_like, shape (9,) or (N, 9), optional
        Disturbance held over the horizon, or ``ω_i`` per stage.
    tighten : array_like, shape (m,), optional
        Subtracted from ``b_x`` (as :meth:`fovmpc.BarrierMPC.control`).
    heading : array_like, shape (N,), optional
        Camera heading per stage in rad: stage ``i``'s field-of-view rows are
        :func:`fovmpc.constraints.moving_fov_rows` (docs/design.md §6); default the fixed rows.
    u_ref : array_like, shape (3,) or (N, 3), optional
        Input target in m/s², held or per stage (as :meth:`fovmpc.BarrierMPC.control`, used as given: not
        clipped): stage ``i``'s input cost is ``(u_i − u_ref,i)ᵀR(u_i − u_ref,i)`` and its recentred input
        barrier has zero gradient at ``u_ref,i``.
    extra_rows : array_like, shape (N, k, 3), optional
        Extra rows on the position error (as :meth:`fovmpc.BarrierMPC.control`): stage ``i`` adds
        ``−μ_x Σ_j ln(b_ij − G_ij e_{i+1})`` to the objective, never recentred.
    extra_b : array_like, shape (N, k), optional
        Their right-hand sides, m; given with ``extra_rows``.
    **clarabel
        Overrides of :data:`CLARABEL_TIGHT`.

    Returns
    -------
    inputs : ndarray, shape (N, 3)
    states : ndarray, shape (N, 9)
    status : str
        cvxpy's status string (``"optimal"`` when solved).
    """
    cp = optional_import("cvxpy", "oracle", "the cvxpy + Clarabel oracle")
    optional_import("clarabel", "oracle", "the cvxpy + Clarabel oracle")
    model = discrete_model(config.dt)
    f_x, b_x = fov_constraints(config.fov, config.reference)
    f_u, b_u = input_constraints(config.u_min, config.u_max)
    n = config.horizon
    x0a = np.asarray(x0, dtype=float)
    wa = np.broadcast_to(np.zeros(9) if w is None else np.asarray(w, dtype=float), (n, 9))
    # per-stage rows: the fixed F_x, or F_c R_z(θ_i)ᵀ on the positions
    if heading is None:
        fs = np.repeat(f_x[None], n, axis=0)
    else:
        G, _ = moving_fov_rows(config.fov, config.reference, heading)
        fs = np.zeros((n, f_x.shape[0], 9))
        fs[:, :, [0, 3, 6]] = G
    urs = np.array(np.broadcast_to(np.zeros(3) if u_ref is None else np.asarray(u_ref, dtype=float), (n, 3)))
    g_us = np.zeros((n, 3))
    g_xs = np.zeros((n, 9))
    if config.barrier == "recentred":
        for i in range(n):  # the input barrier's gradient at stage i's target
            _, g_us[i] = recentring_gradient(f_x, b_x, f_u, b_u - f_u @ urs[i], config.mu_x, config.mu_u)
        g_xs = config.mu_x * np.einsum("ijk,j->ik", fs, 1.0 / b_x)
    if tighten is not None:
        b_x = b_x - np.asarray(tighten, dtype=float)
    if (extra_rows is None) != (extra_b is None):
        raise ValueError("extra_rows and extra_b go together, got only one of them")
    xr = None if extra_rows is None else np.asarray(extra_rows, dtype=float).reshape(n, -1, 3)
    xb = None if extra_b is None else np.asarray(extra_b, dtype=float).reshape(n, -1)
    U = cp.Variable((n, 3))
    X = cp.Variable((n, 9))
    cons = []
    obj = 0
    for i in range(n):
        xp = x0a if i == 0 else X[i - 1]
        cons.append(X[i] == model.A @ xp + model.B @ U[i] + wa[i])
        obj += cp.quad_form(X[i], config.Q) + cp.quad_form(U[i], config.R) - g_xs[i] @ X[i]
        obj += -(g_us[i] + 2.0 * config.R @ urs[i]) @ U[i]  # recentring at u_ref,i; (u − u_ref,i)ᵀR(u − u_ref,i)
        obj += -config.mu_x * cp.sum(cp.log(b_x - fs[i] @ X[i]))
        obj += -config.mu_u * cp.sum(cp.log(b_u - f_u @ U[i]))
        if xr is not None and xr.shape[1]:
            obj += -config.mu_x * cp.sum(cp.log(xb[i] - xr[i] @ X[i][[0, 3, 6]]))  # plain, not recentred
    prob = cp.Problem(cp.Minimize(obj), cons)
    status = "not_solved"
    # Clarabel may stop "inaccurate" at the tightest gap. Retry at that gap with Clarabel's own
    # regularisation, then with shorter steps (both recover such cases to ~1e-11), then relax the gap step
    # by step, keeping the iterative refinement that makes the answer accurate; return the first "optimal".
    # Each retry starts cold: warm-started from an inaccurate answer, Clarabel could end "optimal" at a
    # relaxed gap yet 1e-6 from the optimum (seen with extra rows, tests/solver/test_mpc_extra_rows.py).
    for retry in _RETRIES:
        opts = dict(CLARABEL_TIGHT, **retry)
        opts.update(clarabel)
        try:
            with warnings.catch_warnings():  # "inaccurate" is handled here: the settings change and it retries
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver="CLARABEL", warm_start=False, **opts)
        except cp.error.SolverError:
            status = "solver_error"
            continue
        status = str(prob.status)
        if status == "optimal" or clarabel:
            break
    if U.value is None or status != "optimal":
        return np.full((n, 3), np.nan), np.full((n, 9), np.nan), status
    return np.asarray(U.value), np.asarray(X.value), status
