"""The solver's layout table: one description that the kernels, BarrierMPC and BatchedMPC share."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fovmpc import BarrierMPC, MPCConfig
from fovmpc.solver import WorkspaceLayout
from fovmpc.solver import kernels as kn
from fovmpc.solver import layout as L
from fovmpc.solver import lp
from fovmpc.solver.batch import BatchedMPC
from fovmpc.solver.layout import ProblemBuffers


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 200), m=st.integers(1, 12))
def test_offsets_tile_each_group_and_match_the_kernels(n, m):
    """Each group's segments tile it without gaps or overlaps; the closed-form tables the kernels read
    give the same offsets; workspace_size and gain_offset are the table's."""
    lay = WorkspaceLayout(n, m)
    for name, _, _ in L.GROUPS + (("snapshot", None, None), ("newton", None, None)):
        g = lay.group(name)
        stop = 0
        for j, s in enumerate(g.segments):
            assert s.offset == stop and s.size > 0
            stop = s.stop
            if name != "work" or s.name != "lpfw":  # phase I's workspace has no closed form (the last one)
                a, b, c = L.OFFSETS[name][j]
                assert a * n + b * n * m + c == s.offset
        assert stop == g.size
    assert lay.work["lpfw"].size == lp.workspace_size(n, m)
    assert lay.work["snap"].size == lay.snapshot.size == 4 + 21 * n
    assert lay.work["fw"].size == lay.newton.size == kn.workspace_size(n, m)
    assert kn.gain_offset(n, m) == lay.newton["K"].offset and lay.newton["K"].shape == (n, 3, 9)
    assert lay.float_size == sum(lay.group(g).size for g in L.FLOAT_GROUPS)
    fo = lay.segment_offsets(np.float64)
    assert fo.shape == (len(kn.PACKED_FLOAT) + 1,) and fo[-1] == lay.float_size and np.all(np.diff(fo) > 0)
    assert kn.packed_shapes(n, m)["G"] == (n, m, 3)


def test_bad_sizes_are_rejected():
    with pytest.raises(ValueError, match="horizon must be an integer ≥ 1, got 0"):
        WorkspaceLayout(0, 6)
    with pytest.raises(ValueError, match="rows must be an integer ≥ 1, got 2.5"):
        WorkspaceLayout(10, 2.5)
    with pytest.raises(KeyError, match="no segment 'nope'"):
        WorkspaceLayout(10, 6).work["nope"]


def test_controller_arrays_are_the_layout_segments():
    """BarrierMPC's groups are views of its packed buffers, and each segment is where the layout says:
    the problem data written at construction read back through the table."""
    cfg = MPCConfig(horizon=7)
    mpc = BarrierMPC(cfg)
    lay = mpc.layout
    assert (lay.horizon, lay.rows) == (7, mpc.f_x.shape[0])
    (fb, ib, fo, io) = mpc._step[1]
    data = mpc.problem.data
    assert np.shares_memory(data, fb) and np.shares_memory(mpc.buffers.istate, ib)
    np.testing.assert_array_equal(lay.data.view(data, "Q2"), 2.0 * cfg.Q)
    np.testing.assert_array_equal(lay.data.view(data, "ubox"), np.vstack([cfg.u_min, cfg.u_max]))
    np.testing.assert_array_equal(lay.data.view(data, "bx"), np.repeat(mpc.b_x[None], 7, axis=0))
    assert mpc.problem.par[kn.P_MU_X] == cfg.mu_x and mpc.problem.ipar[kn.I_MAX_ITER] == cfg.max_iter
    r = mpc.control(np.zeros(9))
    snap = lay.work.view(mpc.buffers.work, "snap")
    np.testing.assert_array_equal(lay.snapshot.view(snap, "U"), r.solve.inputs)
    np.testing.assert_array_equal(lay.snapshot.view(snap, "u"), r.u)
    assert lay.iwork.view(mpc.buffers.iwork, "out_i")[kn.O_ITER] == r.solve.iterations


def test_bind_checks_the_buffers_and_a_batch_row_is_a_controller():
    cfg = MPCConfig(horizon=6)
    mpc = BarrierMPC(cfg)
    lay = mpc.layout
    good = ProblemBuffers(lay.work.zeros(), lay.iwork.zeros(), lay.state.zeros(), lay.istate.zeros())
    for bad in (good._replace(work=np.zeros(3)), good._replace(iwork=lay.iwork.zeros().astype(float)),
                good._replace(state=np.zeros((2, lay.state.size))[:, 0])):
        with pytest.raises(ValueError, match="buffers"):
            mpc.bind(bad)
    # row k of a batch's stacked groups, bound to a plain controller, steps as the batch's problem k
    bm = BatchedMPC(cfg, 3)
    X0 = np.zeros((3, 9))
    X0[:, 0] = [0.1, -0.2, 0.3]
    U = bm.control(X0).copy()
    solo = BarrierMPC(cfg)
    r = solo.control(X0[1])
    assert np.array_equal(U[1], r.u)
    own = solo.buffers
    solo.bind(ProblemBuffers(*(a[1] for a in bm.buffers)))
    assert solo._step[0] is kn.control_step  # other buffers: the groups are passed
    np.testing.assert_array_equal(lay.work.view(solo.buffers.work, "snap"), lay.work.view(bm.buffers.work, "snap")[1])
    solo.bind(own)
    assert solo._step[0] is kn.control_packed  # its own again: the packed call


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 60), m=st.integers(1, 8), mx=st.integers(0, 5))
def test_room_for_extra_rows_is_capacity_m_plus_m_max(n, m, mx):
    """Room for m_max extra rows: every table of m + m_max rows (the kernels read the capacity from the data
    group's length), the rows' segments (N, m + m_max, ·)."""
    lay, flat = WorkspaceLayout(n, m, mx), WorkspaceLayout(n, m + mx)
    assert lay.capacity == m + mx and lay.extra_rows == mx and lay.rows == m
    for name in L.DIMS:
        assert lay.group(name).segments == flat.group(name).segments
    assert lay.data["G"].shape == (n, m + mx, 3) and lay.data["bx"].shape == (n, m + mx)
    assert kn.packed_shapes(n, m, mx)["G"] == (n, m + mx, 3)


def test_barrier_mpc_allocates_the_room_once():
    cfg = MPCConfig()
    mpc = BarrierMPC(cfg, max_extra_rows=3)
    assert mpc.layout == WorkspaceLayout(cfg.horizon, 6, 3) and mpc.max_extra_rows == 3
    assert mpc.problem.ipar[kn.I_XMAX] == 3 and mpc.problem.ipar[kn.I_XROWS] == 0
    assert mpc.problem.data.shape == (mpc.layout.data.size,)
    with pytest.raises(ValueError, match="extra_rows must be an integer ≥ 0, got -1"):
        WorkspaceLayout(10, 6, -1)
