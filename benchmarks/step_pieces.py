"""Where a warm closed-loop step's time goes: each piece of the step timed inside numba, and the call paths from
Python.

The bench's configuration (``MPCConfig.paper(barrier="recentred", warm_start="sensitivity", phase1_warm=True)``,
N = 10) runs the seeded Sec. IV loop; the controller's state after step ``--at`` is the sample. Each numba
piece runs in an ``@njit`` loop of ``--calls`` calls on that sample (CPU time of the whole loop / calls, best
of seven), with the memory it mutates restored from a copy where the next call would otherwise see another
state (the restore is timed on its own and subtracted). The Python paths replay the loop's first ``--replay``
states from a reset (median of 15 replays): the packed kernel of the checking path, the compiled entry
(``BarrierMPC.fast_call``), ``control_into`` and ``control``, and a no-op numba function with six array
arguments (the dispatch alone). The fit over ``max_iter`` (``tol = 0``) gives the per-call part of
``control_into``: the fixed work.

Usage::

    python benchmarks/step_pieces.py [--at 500] [--calls 3000] [--replay 1000]

Docs: docs/performance.md, *One compiled entry, the fixed cost* (the numbers there were measured with it).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
from numba import njit

from fovmpc.bench import loop as lp
from fovmpc.config import MPCConfig
from fovmpc.solver import BarrierMPC
from fovmpc.solver import kernels as kn

_J = dict(cache=False, _nrt=False)  # as the kernels: no reference counting around the calls


@njit(**_J)
def _copy1(src, dst):
    for j in range(src.shape[0]):
        dst[j] = src[j]


@njit(**_J)
def _copy2(src, dst):
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(**_J)
def _step(R, x0, w, work, iwork, state, istate, data, par, ipar, state0, istate0):
    for _ in range(R):
        _copy1(state0, state)
        _copy1(istate0, istate)
        kn.control_step(x0, w, work, iwork, state, istate, data, par, ipar)


@njit(**_J)
def _restore(R, state, istate, state0, istate0):
    for _ in range(R):
        _copy1(state0, state)
        _copy1(istate0, istate)


@njit(**_J)
def _shift(R, s, SU, SX, SX0, GU, GX, GX0, SK, GK):
    for _ in range(R):
        kn.shift_guess(s, SU, SX, SX0, GU, GX, GX0)
        kn.shift_gains(s, SK, GK)


@njit(**_J)
def _prepare(R, x0, w, U, X, V, GU, GX, GX0, hover, uin, dyn, Kfb, GK, G, bx, ubox, Usim, Xsim):
    c = 0
    for _ in range(R):
        c += kn.prepare(x0, w, U, X, V, GU, GX, GX0, True, hover, uin, dyn, Kfb, GK, True, G, bx, ubox, False, Usim,
                        Xsim)
    return c


@njit(**_J)
def _track(R, x0, w, GU, GX, GX0, hover, uin, dyn, Kfb, GK, Usim, Xsim):
    for _ in range(R):
        kn.track(x0, w, GU, GX, GX0, False, hover, uin, dyn, Kfb, GK, True, Usim, Xsim)


@njit(**_J)
def _inside(R, U, X, G, bx, ubox):
    c = 0
    for _ in range(R):
        c += kn.strictly_inside(U, X, G, bx, ubox)
    return c


@njit(**_J)
def _evaluate(R, x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx):
    a = 0.0
    for _ in range(R):
        a += kn.evaluate(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, mu_x, mu_u, ru, rx, rp, slo, shi, sx, True)
    return a


@njit(**_J)
def _direction(R, dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K, kk, Hp, P, Pn, tmp):
    for _ in range(R):
        kn.direction(dyn, Q2, R2, G, mu_x, mu_u, slo, shi, sx, ru, rx, rp, dU, dX, dV, K, kk, Hp, P, Pn, tmp, True)


@njit(**_J)
def _newton(R, x0, w, U, X, V, Uc, Xc, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, oi, of):
    for _ in range(R):
        _copy2(Uc, U)
        _copy2(Xc, X)
        V[:, :] = 0.0
        kn.newton(x0, w, U, X, V, dyn, Q2, R2, G, bx, ubox, lin, par, ipar, fw, iw, oi, of)


@njit(**_J)
def _copies(R, U, X, V, Uc, Xc):
    for _ in range(R):
        _copy2(Uc, U)
        _copy2(Xc, X)
        V[:, :] = 0.0


@njit(**_J)
def _restart(R, x0, U, X, G, bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem, u_out, K, SK):
    c = 0
    for _ in range(R):
        c += kn.restart_update(0, x0, U, X, False, True, 1.0, G, bx, ubox, hover, SU, SX, SX0, PLAN, mem, fmem, u_out,
                               K, SK)
    return c


@njit(cache=False)
def _noop6(a, b, c, d, e, f):
    return 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--at", type=int, default=500, help="sample: the controller's state after this many steps")
    ap.add_argument("--calls", type=int, default=3000, help="calls per timed numba loop")
    ap.add_argument("--replay", type=int, default=1000, help="states replayed through the Python paths")
    a = ap.parse_args()
    cfg = MPCConfig.paper(barrier="recentred", warm_start="sensitivity", phase1_warm=True)
    steps = max(a.at + 1, a.replay)
    rec = lp.closed_loop(BarrierMPC(cfg), steps, 0)
    R = a.calls

    def best(f, *args) -> float:
        f(10, *args)
        t = []
        for _ in range(7):
            t0 = time.process_time()
            f(R, *args)
            t.append((time.process_time() - t0) / R * 1e6)
        return min(t)

    B = BarrierMPC(cfg)
    for j in range(a.at):
        B.control(rec.measured[j])
    x0 = np.ascontiguousarray(rec.measured[a.at])
    lay = B.layout
    v = (lay.work.views(B.buffers.work) | lay.iwork.views(B.buffers.iwork) | lay.state.views(B.buffers.state)
         | lay.istate.views(B.buffers.istate) | lay.data.views(B.problem.data))
    _, w = B.normalise_inputs(np.zeros(9), None)
    par, ipar = B.problem.par, B.problem.ipar
    n, m = cfg.horizon, B.f_x.shape[0]
    bufs = B.buffers
    st0, ist0 = bufs.state.copy(), bufs.istate.copy()
    rows: list[tuple[str, float]] = []
    restore = best(_restore, bufs.state, bufs.istate, st0, ist0)
    rows.append(("whole step (control_step)", best(_step, x0, w, *bufs, *B.problem, st0, ist0) - restore))
    ipar0 = ipar.copy()
    ipar[kn.I_MAX_ITER] = 0
    rows.append(("whole step, max_iter = 0", best(_step, x0, w, *bufs, *B.problem, st0, ist0) - restore))
    ipar[:] = ipar0
    bufs.state[:] = st0
    bufs.istate[:] = ist0
    GU, GX, GX0, GK = v["GU"].copy(), v["GX"].copy(), v["GX0"].copy(), v["GK"].copy()
    rows.append(("shift_guess + shift_gains", best(_shift, 1.0, v["SU"], v["SX"], v["SX0"], GU, GX, GX0, v["SK"], GK)))
    Usim, Xsim = v["Usim"].copy(), v["Xsim"].copy()
    U, X, V = np.zeros((n, 3)), np.zeros((n, 9)), np.zeros((n, 9))
    rows.append(("prepare", best(_prepare, x0, w, U, X, V, GU, GX, GX0, v["hover"], v["uin"], v["dyn"], v["Kfb"], GK,
                                 v["G"], v["bx"], v["ubox"], Usim, Xsim)))
    rows.append(("  of which track", best(_track, x0, w, GU, GX, GX0, v["hover"], v["uin"], v["dyn"], v["Kfb"], GK,
                                          Usim, Xsim)))
    rows.append(("  of which strictly_inside", best(_inside, U, X, v["G"], v["bx"], v["ubox"])))
    data = (v["dyn"], v["Q2"], v["R2"], v["G"], v["bx"], v["ubox"], v["lin"])
    ws = [np.zeros((n, 3)), np.zeros((n, 9)), np.zeros((n, 9)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, m))]
    rows.append(("evaluate", best(_evaluate, x0, w, U, X, V, *data, cfg.mu_x, cfg.mu_u, *ws)))
    ru, rx, rp, slo, shi, sx = ws
    dd = [np.zeros((n, 3)), np.zeros((n, 9)), np.zeros((n, 9)), np.zeros((n, 3, 9)), np.zeros((n, 3)),
          np.zeros((n, 3, 3)), np.zeros((9, 9)), np.zeros((9, 9)), np.zeros(96)]
    rows.append(("direction", best(_direction, v["dyn"], v["Q2"], v["R2"], v["G"], cfg.mu_x, cfg.mu_u, slo, shi, sx,
                                   ru, rx, rp, *dd)))
    fw = v["fw"].copy()
    iw, oi, of = v["iw"].copy(), v["out_i"].copy(), np.zeros(1)
    Uc, Xc = U.copy(), X.copy()
    cp = best(_copies, U, X, V, Uc, Xc)
    ipar0[kn.I_MAX_ITER] = 0
    rows.append(("newton, 0 iterations", best(_newton, x0, w, U, X, V, Uc, Xc, *data, par, ipar0, fw, iw, oi, of) - cp))
    t_full = best(_newton, x0, w, U, X, V, Uc, Xc, *data, par, ipar, fw, iw, oi, of) - cp
    rows.append((f"newton, converged ({int(oi[kn.O_ITER])} iterations)", t_full))
    K = fw[kn.gain_offset(n, m):][: n * 27].reshape(n, 3, 9)
    rows.append(("restart_update", best(_restart, x0, U, X, v["G"], v["bx"], v["ubox"], v["hover"], v["SU"].copy(),
                                        v["SX"].copy(), v["SX0"].copy(), v["PLAN"].copy(), v["mem"].copy(),
                                        v["fmem"].copy(), np.zeros(3), K, v["SK"].copy())))
    print(f"load average {os.getloadavg()[0]:.2f}; numba pieces, sample after step {a.at}, µs per call (CPU, best of 7)")
    for name, t in rows:
        print(f"  {name:<40}{t:8.2f}")

    # the Python paths, replaying the loop's states from a reset
    states = [np.ascontiguousarray(x) for x in rec.measured[: a.replay]]

    def paths(c: MPCConfig) -> dict[str, object]:
        mpc = BarrierMPC(c)
        step, args = mpc.kernel_call
        entry, eargs = getattr(mpc, "fast_call", (None, args))  # (a version before the compiled entry: none)
        _, w0 = mpc.normalise_inputs(np.zeros(9), None)
        w9, u = np.zeros(9), np.empty(3)

        def kernel() -> None:
            mpc.reset()
            for x in states:
                step(x, w0, *args)

        def fast() -> None:
            mpc.reset()
            for x in states:
                entry(x, w9, u, *eargs)

        def into() -> None:
            mpc.reset()
            for x in states:
                mpc.control_into(u, x)

        def full() -> None:
            mpc.reset()
            for x in states:
                mpc.control(x)

        def noop() -> None:
            for x in states:
                _noop6(x, w9, u, *eargs[:3])

        fs = {"packed kernel (checking path's)": kernel, "compiled entry (fast_call)": fast, "control_into": into,
              "control": full, "no-op numba call, 6 arrays": noop}
        if entry is None:
            del fs["compiled entry (fast_call)"]
        return fs

    def replay(fs: dict[str, object], reps: int = 15) -> dict[str, float]:
        t: dict[str, list[float]] = {k: [] for k in fs}
        for f in fs.values():
            f()  # type: ignore[operator]
        for _ in range(reps):
            for k, f in fs.items():
                t0 = time.perf_counter_ns()
                f()  # type: ignore[operator]
                t[k].append((time.perf_counter_ns() - t0) / len(states) / 1e3)
        return {k: float(np.median(v)) for k, v in t.items()}

    print(f"Python paths, {len(states)} replayed states, µs per call (median of 15 replays)")
    for k, t in replay(paths(cfg)).items():
        print(f"  {k:<40}{t:8.2f}")
    its, meds = [], []
    for k in (1, 2, 3):
        c = dataclasses.replace(cfg, tol=0.0, max_iter=k)
        t = replay({"control_into": paths(c)["control_into"]}, reps=9)["control_into"]
        its.append(k)
        meds.append(t)
        print(f"  control_into, tol = 0, max_iter = {k}{'':<14}{t:8.2f}")
    slope, icpt = np.polyfit(its, meds, 1)
    print(f"  fit: {slope:.2f} µs per Newton iteration + {icpt:.2f} µs per call (the fixed work)")


if __name__ == "__main__":
    main()
