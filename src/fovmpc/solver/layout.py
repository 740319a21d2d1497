"""The solver's data and workspace: one layout table, read by the numba kernels and by Python.

A controller's arrays are seven flat groups. The closed-loop kernel
(:func:`fovmpc.solver.kernels.control_step`) takes them as its arguments after ``(x0, w)``, in this order:

=========  =======  ======================================================================================
group      dtype    contents
=========  =======  ======================================================================================
``work``   float64  per-call results and scratch: the snapshot (:data:`SNAPSHOT`: the input to apply,
                    ``‖ρ‖`` and the iterate ``U, X, V``), Algorithm 1's workspace (:data:`NEWTON`), the
                    tracked start, phase I's arrays
``iwork``  int64    per-call integer outputs: whether phase I ran, status/iterations/backtracks/reason,
                    phase I's status
``state``  float64  memory carried from call to call: the guess, the stored solution and plan, the
                    stored and shifted Riccati gains, the plan's age
``istate`` int64    integer memory (``kernels.M_*``: has a guess, has a plan, failed calls, …)
``data``   float64  problem data: hover input, tracking box, dynamics, LQR gain, weights, field-of-view
                    rows and right-hand sides, input box, linear term, phase I's model, input target
``par``    float64  float scalars (``kernels.P_*``)
``ipar``   int64    integer scalars (``kernels.I_*``)
=========  =======  ======================================================================================

:class:`fovmpc.BarrierMPC` keeps the four float groups back to back in one float64 buffer
(``work | state | data | par``) and the three integer ones in one int64 buffer (``iwork | istate |
ipar``): :func:`fovmpc.solver.kernels.control_packed` takes those two and the segment offsets, so the
closed-loop step is one compiled entry on one packed workspace. A batch of K controllers
(:class:`fovmpc.solver.batch.BatchedMPC`) stacks the per-controller groups (``work``, ``iwork``,
``state``, ``istate``) with a leading K axis and shares the others.

Every segment's shape is written once, in the tables below, with the symbolic dimensions :data:`N`
(the horizon) and :data:`M` (rows per stage: the field of view and room for extra rows).
:class:`WorkspaceLayout` turns them into offsets and shapes for one ``(N, m)``; the kernels read the same tables (:data:`OFFSETS`, :data:`DIMS`: a segment's
offset is ``a·N + b·N·m + c``), so the carve inside the kernels, :func:`kernels.workspace_size` and
:func:`kernels.gain_offset` cannot disagree. Phase I's workspace (``lpfw``, :func:`fovmpc.solver.lp.workspace_size`)
has no such closed form; it is the last segment of ``work``.

The compiled kernels freeze these tables as constants, and numba's cache (``cache=True``) is keyed on
``kernels.py`` alone: after changing a table here, change ``kernels.py`` too (or clear its cache), or
the cached kernels keep the old offsets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from . import lp

__all__ = [
    "DATA", "DIMS", "GROUPS", "IPAR", "ISTATE", "IWORK", "M", "N", "NEWTON", "OFFSETS", "PAR", "SNAPSHOT", "STATE",
    "WORK", "GroupLayout", "ProblemBuffers", "ProblemData", "Segment", "WorkspaceLayout",
]

N = -1  #: symbolic dimension: the horizon N
M = -2  #: symbolic dimension: the row capacity per stage, m field-of-view rows + m_max extra rows
LP = -3  #: symbolic size of phase I's workspace, lp.workspace_size(N, m) (only as the last segment of a group)

# Sizes of the scalar vectors (their entries: kernels.P_*, kernels.I_*) and memories (kernels.M_*, F_*).
N_PAR, N_IPAR, N_MEM, N_FMEM = 7, 12, 5, 1

#: ``[u (3) | ‖ρ‖ (1) | U (N, 3) | X (N, 9) | V (N, 9)]``: the step's result, copied once per result object.
SNAPSHOT = (("u", (3,)), ("res", (1,)), ("U", (N, 3)), ("X", (N, 9)), ("V", (N, 9)))
S_U, S_RES, S_UU, S_XX, S_VV = range(5)

#: Algorithm 1's float workspace (:func:`kernels.newton`): residuals and slacks of the iterate and of the
#: trial, the trial iterate, the step, the Riccati gains ``K`` and feed-forward ``kk``, the position
#: barrier Hessians ``Hp``, the cost-to-go ``P`` and its product ``Pn``, and 96 scratch entries.
NEWTON = (
    ("ru", (N, 3)), ("rx", (N, 9)), ("rp", (N, 9)), ("slo", (N, 3)), ("shi", (N, 3)), ("sx", (N, M)),
    ("tru", (N, 3)), ("trx", (N, 9)), ("trp", (N, 9)), ("tslo", (N, 3)), ("tshi", (N, 3)), ("tsx", (N, M)),
    ("tU", (N, 3)), ("tX", (N, 9)), ("tV", (N, 9)), ("dU", (N, 3)), ("dX", (N, 9)), ("dV", (N, 9)),
    ("K", (N, 3, 9)), ("kk", (N, 3)), ("Hp", (N, 3, 3)), ("P", (9, 9)), ("Pn", (9, 9)), ("tmp", (96,)),
)
(NW_RU, NW_RX, NW_RP, NW_SLO, NW_SHI, NW_SX, NW_TRU, NW_TRX, NW_TRP, NW_TSLO, NW_TSHI, NW_TSX, NW_TU, NW_TX, NW_TV,
 NW_DU, NW_DX, NW_DV, NW_K, NW_KK, NW_HP, NW_P, NW_PN, NW_TMP) = range(len(NEWTON))

#: Per-call float results and scratch. ``Usim, Xsim``: the tracked start (kernels.prepare); ``lpU``,
#: ``lpof``, ``lpfw``: phase I's inputs, float outputs (t*, margin) and workspace (kernels.phase_one);
#: ``W``: the call's per-stage disturbance ω_i (the held ``w`` in every row; kernels.control_fast).
WORK = (("snap", SNAPSHOT), ("fw", NEWTON), ("Usim", (N, 3)), ("Xsim", (N, 9)), ("lpU", (N, 3)), ("lpof", (2,)),
        ("W", (N, 9)), ("lpfw", (LP,)))
W_SNAP, W_FW, W_USIM, W_XSIM, W_LPU, W_LPOF, W_W, W_LPFW = range(len(WORK))

#: Per-call integer outputs: ``iw[0]`` = 1 when the step ran phase I, ``iw[1]`` = 1 when the input to apply
#: was clipped into the input box; ``out_i`` = (status, iterations, backtracks, fallback reason)
#: (kernels.O_*); ``lpoi`` phase I's status and iterations.
IWORK = (("iw", (2,)), ("out_i", (4,)), ("lpoi", (2,)))
IW_IW, IW_OUT, IW_LPOI = range(len(IWORK))

#: Float memory between calls: the guess ``GU, GX, GX0`` the next start is tracked from, the stored
#: solution ``SU, SX, SX0`` it is shifted from, the stored plan ``PLAN`` (restart mechanism), the last good
#: solve's Riccati gains ``SK`` and their shift ``GK`` (``warm_start="sensitivity"``), the plan's age ``fmem``.
STATE = (("GU", (N, 3)), ("GX", (N, 9)), ("GX0", (9,)), ("SU", (N, 3)), ("SX", (N, 9)), ("SX0", (9,)),
         ("PLAN", (N, 3)), ("SK", (N, 3, 9)), ("GK", (N, 3, 9)), ("fmem", (N_FMEM,)))
ST_GU, ST_GX, ST_GX0, ST_SU, ST_SX, ST_SX0, ST_PLAN, ST_SK, ST_GK, ST_FMEM = range(len(STATE))

#: Integer memory between calls (kernels.M_*).
ISTATE = (("mem", (N_MEM,)),)
IS_MEM = 0

#: Problem data: the hover input, the tracking law's shrunk input box ``uin`` (rows lo, hi), the axis
#: dynamics ``dyn`` (``a`` in rows 0–2, ``b`` in row 3), the LQR gain ``Kfb``, ``Q2 = 2Q``, ``R2 = 2R``, the
#: field-of-view rows ``G`` and right-hand sides ``bx`` per stage, the input box ``ubox`` (rows u_lo, u_hi),
#: the linear term ``lin``, phase I's ``A_d`` (``lpA``) and lag response (``lpsl``), and the per-stage input
#: target ``uref`` (the centre of the input cost and of the recentred input barrier, already clipped; its
#: part of ``lin`` is written by :func:`kernels.set_input_target`).
#: ``G`` (N, M, 3) and ``bx`` (N, M) have room for ``M = m + m_max`` rows per stage; the kernels use their first
#: ``N·(m + k)·3`` and ``N·(m + k)`` entries as the active rows (N, m + k, 3) and (N, m + k): stage ``i``'s m
#: field-of-view rows, then its k extra rows (``k = ipar[kernels.I_XROWS] ≤ m_max = ipar[kernels.I_XMAX]``;
#: :meth:`fovmpc.BarrierMPC.control`'s ``extra_rows``). With k = 0 the active rows are the field of view
#: alone, laid out as without room for extra rows, so the arithmetic is the same.
DATA = (("hover", (3,)), ("uin", (2, 3)), ("dyn", (4, 3)), ("Kfb", (3, 9)), ("Q2", (9, 9)), ("R2", (3, 3)),
        ("G", (N, M, 3)), ("bx", (N, M)), ("ubox", (2, 3)), ("lin", (N, 6)), ("lpA", (9, 9)), ("lpsl", (N,)),
        ("uref", (N, 3)))
D_HOVER, D_UIN, D_DYN, D_KFB, D_Q2, D_R2, D_G, D_BX, D_UBOX, D_LIN, D_LPA, D_LPSL, D_UREF = range(len(DATA))

PAR = (("par", (N_PAR,)),)  #: float scalars (kernels.P_*)
IPAR = (("ipar", (N_IPAR,)),)  #: integer scalars (kernels.I_*)

#: The groups in :func:`kernels.control_step`'s argument order, with their dtypes.
GROUPS = (("work", WORK, np.float64), ("iwork", IWORK, np.int64), ("state", STATE, np.float64),
          ("istate", ISTATE, np.int64), ("data", DATA, np.float64), ("par", PAR, np.float64),
          ("ipar", IPAR, np.int64))
#: The packed buffers: float groups, then integer groups, each back to back in this order.
FLOAT_GROUPS = ("work", "state", "data", "par")
INT_GROUPS = ("iwork", "istate", "ipar")


# ---------------------------------------------------------------------------------------------
# The tables as the kernels read them: per segment, the coefficients (a, b, c) of its offset
# a·N + b·N·m + c in its group, and its dimensions padded to three with 1 (N, M symbolic).

def _coef(spec: tuple) -> tuple[int, int, int] | None:
    """Size of a shape or a nested group as ``(a, b, c)`` with size ``a·N + b·N·m + c``; None for LP."""
    if spec and isinstance(spec[0], tuple):  # a nested group
        tot = [0, 0, 0]
        for _, s in spec:
            c = _coef(s)
            if c is None:
                return None
            tot = [x + y for x, y in zip(tot, c)]
        return (tot[0], tot[1], tot[2])
    if LP in spec:
        return None
    k = math.prod(d for d in spec if d >= 0)
    has_n, has_m = spec.count(N), spec.count(M)
    if has_n > 1 or has_m > 1 or (has_m and not has_n):
        raise ValueError(f"layout: a segment's size must be c, c·N or c·N·m, got shape {spec!r}")
    return (k, 0, 0) if has_n and not has_m else (0, k, 0) if has_m else (0, 0, k)


def _offsets(group: tuple) -> tuple[tuple[int, int, int], ...]:
    out, acc = [], (0, 0, 0)
    for j, (_, spec) in enumerate(group):
        out.append(acc)
        c = _coef(spec)
        if c is None:
            if j != len(group) - 1:
                raise ValueError("layout: a segment of no closed-form size must come last in its group")
            c = (0, 0, 0)
        acc = (acc[0] + c[0], acc[1] + c[1], acc[2] + c[2])
    out.append(acc)  # the end (of the closed-form part)
    return tuple(out)


def _dims(group: tuple) -> tuple[tuple[int, int, int], ...]:
    out = []
    for _, spec in group:
        shape = (0,) if spec and isinstance(spec[0], tuple) else spec  # nested: 1-D, see the offsets
        out.append(tuple(shape) + (1,) * (3 - len(shape)))
    return tuple(out)


#: ``OFFSETS[g][j]`` = (a, b, c): segment j of group g starts at ``a·N + b·N·m + c`` (one extra entry: the end).
OFFSETS = MappingProxyType({name: _offsets(g) for name, g, _ in GROUPS} | {"snapshot": _offsets(SNAPSHOT),
                                                                          "newton": _offsets(NEWTON)})
#: ``DIMS[g][j]``: segment j's dimensions, padded with 1 (``N``, ``M`` symbolic; 0 for a nested group).
DIMS = MappingProxyType({name: _dims(g) for name, g, _ in GROUPS} | {"snapshot": _dims(SNAPSHOT),
                                                                    "newton": _dims(NEWTON)})
# the same, as module constants the numba kernels read (globals are compile-time constants there)
SNAPSHOT_OFF, NEWTON_OFF = OFFSETS["snapshot"], OFFSETS["newton"]
WORK_OFF, IWORK_OFF = OFFSETS["work"], OFFSETS["iwork"]
STATE_OFF, ISTATE_OFF, DATA_OFF = OFFSETS["state"], OFFSETS["istate"], OFFSETS["data"]
SNAPSHOT_DIMS, NEWTON_DIMS, WORK_DIMS, IWORK_DIMS = DIMS["snapshot"], DIMS["newton"], DIMS["work"], DIMS["iwork"]
STATE_DIMS, ISTATE_DIMS, DATA_DIMS = DIMS["state"], DIMS["istate"], DIMS["data"]


# ---------------------------------------------------------------------------------------------
# The same tables for one (N, m), for Python.

@dataclass(frozen=True)
class Segment:
    """One array of a group: ``buf[offset : offset + size].reshape(shape)``.

    Attributes
    ----------
    name : str
    offset : int
        Start in its group (entries).
    shape : tuple of int
    """

    name: str
    offset: int
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        """Number of entries."""
        return math.prod(self.shape)

    @property
    def stop(self) -> int:
        """End in its group (exclusive)."""
        return self.offset + self.size

    def view(self, buf: NDArray) -> NDArray:
        """This segment of ``buf`` (shape (..., group size): a group, or K stacked groups) as an array of
        shape ``(..., *shape)`` on the same memory (never a copy: a write lands in ``buf``)."""
        v = buf[..., self.offset : self.stop]
        return np.reshape(v, v.shape[:-1] + self.shape, copy=False)


@dataclass(frozen=True)
class GroupLayout:
    """A group's segments for one ``(N, m)``.

    Attributes
    ----------
    name : str
    dtype : numpy.dtype
    segments : tuple of Segment
        In memory order.
    size : int
        Entries of the group.
    """

    name: str
    dtype: np.dtype
    segments: tuple[Segment, ...]
    size: int
    _by_name: Mapping[str, Segment] = field(repr=False, compare=False)

    def __getitem__(self, name: str) -> Segment:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"group {self.name!r} has no segment {name!r}; it has {list(self._by_name)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    @property
    def names(self) -> tuple[str, ...]:
        """Segment names in memory order."""
        return tuple(s.name for s in self.segments)

    def view(self, buf: NDArray, name: str) -> NDArray:
        """Segment ``name`` of ``buf`` (see :meth:`Segment.view`)."""
        return self[name].view(buf)

    def views(self, buf: NDArray) -> dict[str, NDArray]:
        """Every segment of ``buf`` by name (for set-up and diagnostics, not the hot path)."""
        return {s.name: s.view(buf) for s in self.segments}

    def zeros(self, *lead: int) -> NDArray:
        """A zero group (with leading axes ``lead``, e.g. ``(K,)`` for a batch)."""
        return np.zeros((*lead, self.size), dtype=self.dtype)


class ProblemBuffers(NamedTuple):
    """A controller's per-controller groups (or K stacked ones, with a leading K axis), in
    :func:`kernels.control_step`'s argument order."""

    work: NDArray[np.float64]
    iwork: NDArray[np.int64]
    state: NDArray[np.float64]
    istate: NDArray[np.int64]


class ProblemData(NamedTuple):
    """The groups a controller's problems share (a batch's K problems too), in :func:`kernels.control_step`'s
    argument order after :class:`ProblemBuffers`."""

    data: NDArray[np.float64]
    par: NDArray[np.float64]
    ipar: NDArray[np.int64]


def _shape(spec: tuple, n: int, m: int, lp_size: int) -> tuple[int, ...]:
    if spec and isinstance(spec[0], tuple):
        return (sum(math.prod(_shape(s, n, m, lp_size)) for _, s in spec),)
    return tuple(n if d == N else m if d == M else lp_size if d == LP else d for d in spec)


@dataclass(frozen=True)
class WorkspaceLayout:
    """Offsets and shapes of every group and segment for a horizon N, m field-of-view rows and room for
    m_max extra rows per stage.

    Parameters
    ----------
    horizon : int
        N ≥ 1.
    rows : int
        m ≥ 1, the field-of-view rows per stage.
    extra_rows : int, optional
        m_max ≥ 0, the most extra rows per stage (:meth:`fovmpc.BarrierMPC.control`'s ``extra_rows``), fixed
        at construction: the segments of shape ``M`` have ``m + m_max`` (:attr:`capacity`) per stage. The
        tables depend on the sum only (a layout read back from a ``data`` group's length has
        ``rows = m + m_max`` and no extra rows, and the same offsets).

    Attributes
    ----------
    work, iwork, state, istate, data, par, ipar : GroupLayout
        The groups of :func:`kernels.control_step` (see the module docstring).
    snapshot, newton : GroupLayout
        The nested layouts of ``work``'s ``snap`` and ``fw`` segments.
    float_size, int_size : int
        Lengths of the packed float and integer buffers.
    """

    horizon: int
    rows: int
    extra_rows: int = 0
    work: GroupLayout = field(init=False)
    iwork: GroupLayout = field(init=False)
    state: GroupLayout = field(init=False)
    istate: GroupLayout = field(init=False)
    data: GroupLayout = field(init=False)
    par: GroupLayout = field(init=False)
    ipar: GroupLayout = field(init=False)
    snapshot: GroupLayout = field(init=False)
    newton: GroupLayout = field(init=False)
    float_size: int = field(init=False)
    int_size: int = field(init=False)

    def __post_init__(self) -> None:
        for name, low in (("horizon", 1), ("rows", 1), ("extra_rows", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"WorkspaceLayout: {name} must be an integer ≥ {low}, got {v!r}")
        n, m0, mx = int(self.horizon), int(self.rows), int(self.extra_rows)
        object.__setattr__(self, "horizon", n)
        object.__setattr__(self, "rows", m0)
        object.__setattr__(self, "extra_rows", mx)
        m = m0 + mx  # the row capacity M
        lp_size = lp.workspace_size(n, m)
        tables = [(name, g, dt) for name, g, dt in GROUPS] + [("snapshot", SNAPSHOT, np.float64),
                                                              ("newton", NEWTON, np.float64)]
        for name, g, dt in tables:
            segs, off = [], 0
            for seg_name, spec in g:
                shape = _shape(spec, n, m, lp_size)
                segs.append(Segment(seg_name, off, shape))
                off += math.prod(shape)
            by = MappingProxyType({s.name: s for s in segs})
            object.__setattr__(self, name, GroupLayout(name, np.dtype(dt), tuple(segs), off, by))
        object.__setattr__(self, "float_size", sum(getattr(self, g).size for g in FLOAT_GROUPS))
        object.__setattr__(self, "int_size", sum(getattr(self, g).size for g in INT_GROUPS))

    @property
    def capacity(self) -> int:
        """M = m + m_max: the rows per stage the ``G`` and ``bx`` segments (and the slacks) have room for."""
        return self.rows + self.extra_rows

    def group(self, name: str) -> GroupLayout:
        """The group ``name`` (one of :data:`GROUPS`, or ``"snapshot"`` / ``"newton"``)."""
        if name not in DIMS:
            raise KeyError(f"no group {name!r}; the groups are {list(DIMS)}")
        return getattr(self, name)

    def packed_offset(self, group: str) -> int:
        """Start of ``group`` in its packed buffer (float groups in the float one, integer in the integer one)."""
        order = FLOAT_GROUPS if group in FLOAT_GROUPS else INT_GROUPS
        if group not in order:
            raise KeyError(f"no packed group {group!r}")
        return sum(getattr(self, g).size for g in order[: order.index(group)])

    def segment_offsets(self, dtype: type) -> NDArray[np.int64]:
        """Start of every segment of the packed float (``np.float64``) or integer (``np.int64``) buffer in
        memory order, and its end: the ``fo`` / ``io`` of :func:`kernels.control_packed`."""
        order = FLOAT_GROUPS if np.dtype(dtype) == np.float64 else INT_GROUPS
        out = []
        for g in order:
            base = self.packed_offset(g)
            out += [base + s.offset for s in getattr(self, g).segments]
        out.append(self.float_size if order is FLOAT_GROUPS else self.int_size)
        return np.asarray(out, dtype=np.int64)

    def allocate(self) -> tuple[NDArray[np.float64], NDArray[np.int64], ProblemBuffers, ProblemData]:
        """Zero packed float and integer buffers and the seven group views of them."""
        fb = np.zeros(self.float_size)
        ib = np.zeros(self.int_size, dtype=np.int64)

        def part(buf: NDArray, g: str) -> NDArray:
            o = self.packed_offset(g)
            return buf[o : o + getattr(self, g).size]

        bufs = ProblemBuffers(part(fb, "work"), part(ib, "iwork"), part(fb, "state"), part(ib, "istate"))
        data = ProblemData(part(fb, "data"), part(fb, "par"), part(ib, "ipar"))
        return fb, ib, bufs, data
