"""OSQP on the soft-constrained QP (the active section's peer on the steps where the hard QP is infeasible)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("osqp")
pytest.importorskip("daqp")

from fovmpc import MPCConfig  # noqa: E402
from fovmpc.bench.qp import DaqpMPC, OsqpSoftMPC, unconstrained_optimum  # noqa: E402

CONFIG = MPCConfig.paper(barrier="recentred", warm_start="sensitivity")
# states of the bench's active loop (rounded): the hard QP feasible with constraints active ...
FEASIBLE = np.array([
    [3.5458, -0.473, 1.5036, 0.2171, -0.1453, -0.0798, 0.8771, 2.0221, -0.0602],
    [0.7176, -1.4389, 6.3831, 2.9293, -0.7243, 1.3558, 1.2095, 1.581, 12.6074],
    [1.2499, -1.5515, 5.8431, 3.5037, 0.5921, -0.8119, 0.6295, 0.9291, 21.7803],
    [-1.1232, 1.1345, 0.2142, -3.269, -1.0569, 2.2634, 0.777, -0.754, 29.7667],
    [-1.2346, 1.3814, -1.053, -3.2489, -1.2573, 1.0523, 0.2469, -0.5082, 36.624],
    [1.158, -1.0228, 4.8973, 3.1775, 1.4225, -3.1899, 0.3573, -0.041, 41.6317],
])
# ... and infeasible (no plan keeps the vehicle in the field of view)
INFEASIBLE = np.array([
    [1.2845, 13.2843, 0.071, -0.0129, 0.3939, -0.3576, 0.1372, 0.1853, 0.1932],
    [3.5896, -0.7687, 2.4523, -0.5981, 0.7178, -0.0315, 0.1966, -0.2946, 11.8302],
    [-2.6757, -13.989, 7.5248, 2.1237, 0.1906, 3.8845, -0.2192, 0.0969, 22.208],
    [3.6701, 0.5848, 0.1259, -1.0429, 1.2724, -3.6773, -0.2002, -0.3022, 30.9286],
    [-2.206, -12.9513, 5.1458, 1.4168, 0.3758, 1.0941, 0.7827, 0.4243, 40.6127],
    [3.7549, 0.2915, 0.3107, -0.6207, 1.2056, -3.4006, 0.8145, -0.2282, 46.3684],
])


def test_soft_qp_returns_an_input_inside_the_box_where_the_hard_qp_is_infeasible():
    daqp, soft = DaqpMPC(CONFIG), OsqpSoftMPC(CONFIG)
    w = np.zeros(9)
    for x in INFEASIBLE:
        assert not daqp.solve(x, w).ok  # the hard QP has no solution here
        r = soft.solve(x, w)
        assert r.ok, r.status
        assert np.all(np.isfinite(r.u0))
        assert np.all(r.u0 >= CONFIG.u_min) and np.all(r.u0 <= CONFIG.u_max)
        raw = soft.last_x[:3]  # before the report's clip: OSQP's box holds to its tolerance
        assert np.all(raw >= CONFIG.u_min - 1e-3) and np.all(raw <= CONFIG.u_max + 1e-3)
        assert soft.last_max_slack > 1e-3  # it leaves the field of view: slack taken


def test_soft_qp_equals_the_hard_qp_where_that_is_feasible():
    """With the hard QP feasible and constraints active, the soft QP's slacks are zero and its input is the
    hard QP's (DAQP's, to OSQP's tolerance, tightened here)."""
    daqp = DaqpMPC(CONFIG)
    soft = OsqpSoftMPC(CONFIG, eps_abs=1e-8, eps_rel=1e-8, max_iter=100_000)
    w = np.zeros(9)
    _, inactive = unconstrained_optimum(daqp.qp, FEASIBLE, np.zeros_like(FEASIBLE))
    assert not inactive.any()  # constraints are active on every one
    for x in FEASIBLE:
        h = daqp.solve(x, w)
        assert h.ok
        r = soft.solve(x, w)
        assert r.ok, r.status
        assert soft.last_max_slack < 1e-6
        np.testing.assert_allclose(r.u0, h.u0, rtol=0.0, atol=1e-4)


def test_soft_qp_penalty_is_validated():
    with pytest.raises(ValueError, match="l1"):
        OsqpSoftMPC(CONFIG, l1=0.0)
    with pytest.raises(ValueError, match="l2"):
        OsqpSoftMPC(CONFIG, l2=float("nan"))
