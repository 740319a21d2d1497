"""Side-by-side runs of one scenario: the barrier MPC against RotorPy's clipped SE3 controller, and the
paper's barrier against the recentred one and against the library's defaults.

Every arm flies the same scenario with the same seed (same plant, sensors, disturbances and pushes); only
the controller setting differs. The numbers are the ones docs/flying.md reports:

- ``position_rms_m``: RMS of the 3-D distance to the hover reference, away from the pushes (each hand push
  from its start to ``settle_s`` after its release, each impulse for ``settle_s``);
- ``mean_offset_m``: mean position minus reference over the same steps (the hover offset);
- ``integral_end``, ``integral_max_abs``: the error integral (m·s) the MPC was given, at the end and its
  largest magnitude per axis (its growth);
- ``z_rise_m``: the climb in the 5 s after the first hand push is released (Fig. 4), as ``fovmpc repro``;
- ``min_margin_m``, ``violation_steps``: the distance to the field of view's boundary.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config import MPCConfig
from ..controller import ControllerConfig
from ..runs.log import RunLog
from ..runs.loop import run_scenario
from ..runs.scenario import Scenario

__all__ = [
    "ARMS", "BARRIERS", "away_from_pushes", "compare_barriers", "compare_laws", "push_metrics", "run_metrics", "with_arm",
    "with_barrier", "with_defaults",
]

#: s after a push's release (or an impulse) left out of the tracking numbers.
SETTLE_S = 3.0


def away_from_pushes(log: RunLog, sc: Scenario, settle_s: float = SETTLE_S) -> NDArray[np.bool_]:
    """Mask (K,) of the steps not within a push: ``[start, release + settle_s)`` for each push."""
    keep = np.ones(log.steps, dtype=bool)
    for p in sc.pushes:
        carry = p.duration if p.face is not None else 0.0
        keep &= ~((log.time >= p.time) & (log.time < p.time + carry + settle_s))
    return keep


def push_metrics(log: RunLog, sc: Scenario) -> dict[str, float]:
    """For a scenario with a hand push (Fig. 4): the first hand push's release (s), how much the vehicle
    climbed in the 5 s after it (m), and when the barrier peaked (s); empty without a hand push."""
    hand = [p for p in sc.pushes if p.face is not None]
    if not hand:
        return {}
    p = hand[0]
    release = p.time + p.duration
    k0 = int(np.searchsorted(log.time, release))
    k1 = int(np.searchsorted(log.time, release + 5.0))
    z = log.true_position[:, 2]
    finite = np.where(np.isfinite(log.barrier), log.barrier, -np.inf)
    return {
        "release_s": round(release, 6),
        "z_rise_m": round(float(z[k0:k1].max() - z[k0]), 6) if k1 > k0 else 0.0,
        "max_barrier_time_s": round(float(log.time[int(np.argmax(finite))]), 6),
    }


def run_metrics(log: RunLog, sc: Scenario, settle_s: float = SETTLE_S) -> dict[str, Any]:
    """The numbers of the module docstring for one run of ``sc``."""
    ref = sc.mpc.reference
    keep = away_from_pushes(log, sc, settle_s)
    err = log.true_position[keep] - ref
    integral = log.mpc_state[:, [2, 5, 8]]
    out: dict[str, Any] = {
        "position_rms_m": round(float(np.sqrt(np.mean(np.sum(err**2, axis=1)))), 4),
        "mean_offset_m": np.round(err.mean(axis=0), 4).tolist(),
        "integral_end": np.round(integral[-1], 3).tolist(),
        "integral_max_abs": np.round(np.nanmax(np.abs(integral), axis=0), 3).tolist(),
        "min_margin_m": round(float(log.margin_m.min()), 4),
        "violation_steps": int((log.margin_m <= 0).sum()),
        "braking_steps": int(log.safe_mode.sum()),
    }
    rise = push_metrics(log, sc).get("z_rise_m")
    if rise is not None:
        out["z_rise_m"] = round(float(rise), 4)
    return out


def _with_controller(sc: Scenario, **changes: Any) -> Scenario:
    mpc_changes = {k: changes.pop(k) for k in ("barrier", "Q") if k in changes}
    ctrl = sc.controller
    if mpc_changes:
        ctrl = dataclasses.replace(ctrl, mpc=dataclasses.replace(ctrl.mpc, **mpc_changes))
    return dataclasses.replace(sc, controller=dataclasses.replace(ctrl, **changes))


def compare_laws(sc: Scenario, seed: int | None = None, settle_s: float = SETTLE_S) -> dict[str, Any]:
    """``sc`` flown by the barrier MPC (as configured) and by RotorPy's SE3 controller clipped to the same
    input box (``law="se3"``), same seed.

    Returns
    -------
    dict
        ``{"mpc": metrics, "se3": metrics, "rms_ratio": mpc RMS / se3 RMS}`` (see :func:`run_metrics`).
    """
    out: dict[str, Any] = {"scenario": sc.name, "barrier": sc.mpc.barrier}
    for law in ("mpc", "se3"):
        run = _with_controller(sc, law=law)
        out[law] = run_metrics(run_scenario(run, seed=seed), run, settle_s)
    den = out["se3"]["position_rms_m"]
    out["rms_ratio"] = round(out["mpc"]["position_rms_m"] / den, 3) if den > 0 else float("nan")
    return out


BARRIERS: tuple[str, str] = ("paper", "recentred")


def with_barrier(sc: Scenario, barrier: str) -> Scenario:
    """``sc`` with ``controller.mpc.barrier`` set to ``barrier`` (everything else as it is)."""
    return _with_controller(sc, barrier=barrier)


#: The arms of :func:`compare_barriers`: the two barriers (nothing else changed), then the library's defaults.
ARMS: tuple[str, str, str] = ("paper", "recentred", "defaults")


def with_defaults(sc: Scenario) -> Scenario:
    """``sc`` flown by the library's default controller: ``MPCConfig()``'s weights and barrier and
    ``ControllerConfig()``'s disturbance handling, in place of the scenario's (its field of view, reference,
    horizon, limits, estimator and sensors as they are; docs/design.md §1 and docs/flying.md §7 say what the
    defaults are and which measurements chose them)."""
    mpc, ctrl = MPCConfig(), ControllerConfig()
    return _with_controller(sc, barrier=mpc.barrier, Q=mpc.Q, disturbance=ctrl.disturbance)


def with_arm(sc: Scenario, arm: str) -> Scenario:
    """``sc`` as the arm ``arm`` of :data:`ARMS` flies it (:func:`with_barrier` or :func:`with_defaults`)."""
    if arm == "defaults":
        return with_defaults(sc)
    if arm in BARRIERS:
        return with_barrier(sc, arm)
    raise ValueError(f"arm: {arm!r} is not one of {', '.join(ARMS)}")


def compare_barriers(
    sc: Scenario,
    seed: int | None = None,
    settle_s: float = SETTLE_S,
    logs: Mapping[str, RunLog] | None = None,
    arms: tuple[str, ...] = ARMS,
) -> dict[str, Any]:
    """``sc`` flown as each arm of ``arms`` (by default ``barrier="paper"``, ``barrier="recentred"`` and the
    library's defaults, :func:`with_defaults`), same seed.

    Parameters
    ----------
    sc : Scenario
    seed : int, optional
        Default: the scenario's.
    settle_s : float
        s after each push left out of the tracking numbers.
    logs : mapping, optional
        Runs already flown, by arm (``{"paper": log}``, e.g. the reproduction's own run of a scenario
        that uses ``MPCConfig.paper()``): used instead of flying that arm again.
    arms : tuple of str
        Arms of :data:`ARMS`, in the order they are reported.

    Returns
    -------
    dict
        ``{"scenario": name, "paper": metrics, "recentred": metrics, "defaults": metrics}`` (see
        :func:`run_metrics`), what ``fovmpc repro`` reports side by side (Fig. 4's climb ``z_rise_m``,
        ``position_rms_m``, ``integral_max_abs``).
    """
    out: dict[str, Any] = {"scenario": sc.name}
    for barrier in arms:
        run = with_arm(sc, barrier)
        log = logs.get(barrier) if logs is not None else None
        if log is None:
            log = run_scenario(run, seed=seed)
        out[barrier] = run_metrics(log, run, settle_s)
    return out
