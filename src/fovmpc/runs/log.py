"""The run record: :class:`RunLog`, written by every way of running (``fovmpc run``, ``repro``, the Monte
Carlo, the model plant's Sec. IV loop, and — from its LCM recording — ``fovmpc hil``).

A log holds, for every control step ``k`` (K steps):

======================== ========== =================================================================
key                      shape      meaning
======================== ========== =================================================================
``time``                 (K,)       s, at the start of the step
``true_position``        (K, 3)     m, the plant's position at ``time`` (after the step's pushes)
``true_velocity``        (K, 3)     m/s
``measured``             (K, 3)     m, the position fix used this step (NaN: none); on the model plant
                                    the noisy position part of the fed-back state
``estimate_position``    (K, 3)     m, what the controller believed (fix, filter or noisy state)
``estimate_velocity``    (K, 3)     m/s
``mpc_state``            (K, 9)     the error state given to the MPC (NaN where not recorded: hil)
``input``                (K, 3)     m/s², the applied acceleration ``u``
``command``              (K, 4)     roll, pitch (rad), yaw rate (rad/s), thrust acceleration (m/s²);
                                    NaN on the model plant (no attitude loop)
``disturbance_estimate`` (K, 3)     m/s², the Eq. (8) estimate (model plant: what the MPC was told)
``status``               (K,) int   :class:`~fovmpc.SolveStatus` (−1: safe mode, no solve)
``iterations``           (K,) int   Newton iterations
``solve_time_s``         (K,)       wall time of ``BarrierMPC.control``
``barrier``              (K,)       ``φ_x + φ_u`` at the true position after the step and the applied
                                    input (NaN: outside, the barrier is undefined)
``fallback``             (K,) bool  restart mechanism (or hover) supplied the input
``safe_mode``            (K,) bool  controller output its safe command (lost fixes)
``margin_m``             (K,)       signed distance of the true position after the step to the boundary
``events``               (E,)       s, start times of the pushes
======================== ========== =================================================================

Optional (the model plant's Sec. IV loop records them; None elsewhere): ``planned`` (K, 3) the first input of
each solve (differs from ``input`` on fallback steps), ``backtracks`` (K,) line-search halvings, ``phase1``
(K,) whether the solve needed the phase-I program, ``disturbance`` (K, 3) the true ``w_k`` in m/s²,
``true_state`` (K + 1, 9) the plant's error state at each step start and after the last (integral included).
The vehicle loop records ``regime`` (K,) int, the controller's :class:`~fovmpc.controller.Regime` of each step
(0 tracking, 1 predicting through a fix dropout on shrunken faces, 2 braking).

A run with a driving ground robot (``[robot]``) also records, at each step's ``time``: ``camera_position``
(K, 3) m, the camera's origin in the world; ``camera_heading`` (K,) rad, its heading ``θ`` (the names
:mod:`fovmpc.viz.view` reads: the pyramid moves and turns with them); ``robot_position`` (K, 3) m, the robot's
ground point; ``reference_position`` (K, 3) m, the true moving reference ``p_ref = p_c + R_z(θ) c_ref``. In such
a log ``margin_m`` and ``barrier`` are in the moving camera frame (the position after the step seen from the
robot after the step), and ``measured`` is in the frame of the fixes (camera-frame fixes: ``c``).

A run with the camera in the loop (``[camera]``) also records per step: ``vision_frames`` (K,) int, frames
taken; ``vision_fixes`` (K,) int, of those the ones that gave a fix; ``fix_latency_s`` (K,) s, delivery minus
capture time of the fix delivered this step (NaN: none); ``fix_error_m`` (K,) m, that fix's distance to the
true centre at its capture time; ``vision_time_s`` (K,) s, wall time of rendering and detection.

The metadata (:class:`RunInfo`: field of view, control and model steps, estimator on/off, plant, scenario
name, seed) travels with the log, so :meth:`RunLog.summary` takes no arguments. :meth:`RunLog.save` writes
one compressed NPZ (the keys above, ``info_*`` for the metadata); :meth:`RunLog.load` reads it back. Files
written before the metadata existed have no ``info_*`` keys: ``load`` raises a ``ValueError`` saying so,
unless the caller supplies the metadata (``RunLog.load(path, info=RunInfo(...))``).

Summary keys (:meth:`RunLog.summary`; ``fovmpc run``, ``repro`` and ``fovmpc hil`` use these names; ``hil``
adds its real-time numbers under ``realtime``, see :mod:`fovmpc.realtime.logs`):

========================== ================================================================================
key                        meaning
========================== ================================================================================
``scenario``, ``plant``    from the metadata
``steps``                  control steps K
``violation_steps``        steps whose true position after the step is not strictly inside (``margin_m ≤ 0``)
``failed_solves``          steps with a solve that did not end ``SOLVED`` (safe-mode steps excluded)
``fallbacks``              steps whose input came from the restart mechanism (or hover)
``safe_mode_steps``        steps in safe mode (no fix for too long; no solve)
``min_margin_m``           smallest ``margin_m``, m
``max_barrier``            largest finite ``barrier`` (None: never finite)
``iterations_median``      median Newton iterations over the solved steps (None: no solve)
``iterations_max``         largest Newton iterations (None: no solve)
``excursions``             each stay outside: ``exit_s``, ``duration_s``, ``max_depth_m``, ``returned``,
                           ``return_s``, and who flew it (``fresh_plans_outside``, ``failed_solves_outside``,
                           ``fallback_steps_outside``, ``safe_mode_steps_outside``)
``position_rms_error_m``   RMS of ``estimate_position − true_position``, m (only with the estimator on)
``tracking_rms_m``         robot runs only: RMS of ``‖true_position − reference_position‖``, m (the tracking
                           error with respect to the moving reference)
``min_lateral_margin_m``   robot runs only: the smallest distance, m, of ``true_position`` (seen from the camera
                           at the same ``time``) to the four side faces of the field of view — the faces the
                           robot's motion pushes against (``min_margin_m`` is often the ``z_min`` face's)
``solver``                 ``median_us``, ``p99_us`` of ``solve_time_s`` over solved steps (wall clock: the
                           only numbers that vary between runs of the same seed)
``vision_frames``          camera-in-the-loop runs only (``[camera]``): frames rendered and searched
``detection_rate``         of those, the fraction that gave a fix
``vision_latency_s``       median of delivery time − capture time of the delivered fixes, s (the camera's
                           latency rounded up to the control step)
``fix_error_median_m``,    median and 95th percentile of the delivered fixes' distance to the true centre at
``fix_error_p95_m``        their capture time, m
``vision``                 ``frame_ms_median``, ``frame_ms_p99``: wall time to render and detect a frame
========================== ================================================================================
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import boolean, positive, seed
from ..config import FieldOfView

F = NDArray[np.float64]

__all__ = ["RunInfo", "RunLog", "STATUS_SAFE_MODE"]

#: ``status`` of a step in safe mode (no solve).
STATUS_SAFE_MODE = -1

_OPTIONAL = ("planned", "backtracks", "phase1", "disturbance", "true_state", "regime", "camera_position",
             "camera_heading", "robot_position", "reference_position", "vision_frames", "vision_fixes",
             "fix_latency_s", "fix_error_m", "vision_time_s")


@dataclass(frozen=True)
class RunInfo:
    """What a run log needs to be read on its own.

    Parameters
    ----------
    fov : FieldOfView
        The controller's field of view.
    control_dt : float
        s, the control step (the model step on the model plant).
    model_dt : float
        s, the MPC's model step ``dT``.
    estimator : bool
        Whether the controller ran its Kalman filter (``position_rms_error_m`` is reported then).
    plant : str
        ``"model"``, ``"linear"``, ``"rotorpy"``.
    scenario : str
        Scenario name.
    seed : int
        The run's seed.
    """

    fov: FieldOfView
    control_dt: float
    model_dt: float
    estimator: bool
    plant: str
    scenario: str = "scenario"
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.fov, FieldOfView):
            raise ValueError(f"RunInfo.fov must be a FieldOfView, got {self.fov!r}")
        object.__setattr__(self, "control_dt", positive("RunInfo.control_dt", self.control_dt))
        object.__setattr__(self, "model_dt", positive("RunInfo.model_dt", self.model_dt))
        object.__setattr__(self, "estimator", boolean("RunInfo.estimator", self.estimator))
        object.__setattr__(self, "seed", seed("RunInfo.seed", self.seed))
        for name in ("plant", "scenario"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"RunInfo.{name} must be a string, got {getattr(self, name)!r}")

    def to_npz(self) -> dict[str, Any]:
        """The ``info_*`` entries of a saved log."""
        f = self.fov
        return {
            "info_fov": np.array([f.tan_half_x, f.tan_half_y, f.z_min, f.z_max]),
            "info_control_dt": np.float64(self.control_dt),
            "info_model_dt": np.float64(self.model_dt),
            "info_estimator": np.bool_(self.estimator),
            "info_plant": np.str_(self.plant),
            "info_scenario": np.str_(self.scenario),
            "info_seed": np.int64(self.seed),
        }

    @classmethod
    def from_npz(cls, z: Any) -> RunInfo:
        """Read the ``info_*`` entries of a saved log."""
        tx, ty, z0, z1 = (float(v) for v in z["info_fov"])
        return cls(
            fov=FieldOfView(tan_half_x=tx, tan_half_y=ty, z_min=z0, z_max=z1),
            control_dt=float(z["info_control_dt"]),
            model_dt=float(z["info_model_dt"]),
            estimator=bool(z["info_estimator"]),
            plant=str(z["info_plant"]),
            scenario=str(z["info_scenario"]),
            seed=int(z["info_seed"]),
        )


@dataclass(frozen=True)
class RunLog:
    """Every step of one run and its metadata; see the module docstring for the schema and the summary."""

    time: F
    true_position: F
    true_velocity: F
    measured: F
    estimate_position: F
    estimate_velocity: F
    mpc_state: F
    input: F
    command: F
    disturbance_estimate: F
    status: NDArray[np.int64]
    iterations: NDArray[np.int64]
    solve_time_s: F
    barrier: F
    fallback: NDArray[np.bool_]
    safe_mode: NDArray[np.bool_]
    margin_m: F
    info: RunInfo
    events: tuple[float, ...] = ()
    planned: F | None = None
    backtracks: NDArray[np.int64] | None = None
    phase1: NDArray[np.bool_] | None = None
    disturbance: F | None = None
    true_state: F | None = None
    regime: NDArray[np.int64] | None = None
    camera_position: F | None = None
    camera_heading: F | None = None
    robot_position: F | None = None
    reference_position: F | None = None
    vision_frames: NDArray[np.int64] | None = None
    vision_fixes: NDArray[np.int64] | None = None
    fix_latency_s: F | None = None
    fix_error_m: F | None = None
    vision_time_s: F | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.info, RunInfo):
            raise ValueError(f"RunLog.info must be a RunInfo, got {self.info!r}")
        k = int(np.shape(self.time)[0])
        for f in dataclasses.fields(self):
            if f.name in ("info", "events"):
                continue
            v = getattr(self, f.name)
            if v is None:
                continue
            want = k + 1 if f.name == "true_state" else k
            if np.shape(v)[0] != want:
                raise ValueError(f"RunLog.{f.name} must have {want} rows (one per step), got shape {np.shape(v)}")
        object.__setattr__(self, "events", tuple(float(t) for t in self.events))

    def save(self, path: str | Path) -> Path:
        """Write the log as compressed NPZ (keys as in the module docstring, ``info_*`` for the metadata),
        atomically (:func:`fovmpc.io.atomic_savez`: a kill mid-save leaves the previous file, never a
        truncated one)."""
        from ..io import atomic_savez

        data: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "info" or v is None:
                continue
            data[f.name] = np.asarray(v, dtype=float) if f.name == "events" else np.asarray(v)
        data.update(self.info.to_npz())
        return atomic_savez(path, compressed=True, **data)

    @classmethod
    def load(cls, path: str | Path, info: RunInfo | None = None) -> RunLog:
        """Read a log written by :meth:`save`.

        Parameters
        ----------
        path : path
        info : RunInfo, optional
            Metadata for a file written before logs carried it (ignored when the file has its own).

        Raises
        ------
        ValueError
            The file has no metadata and ``info`` is not given, or a required key is missing.
        """
        with np.load(path) as z:
            keys = set(z.files)
            if "info_fov" in keys:
                info = RunInfo.from_npz(z)
            elif info is None:
                raise ValueError(f"{path}: a run log without metadata (written by an older fovmpc); "
                                 f"pass info=RunInfo(...) to RunLog.load")
            kw: dict[str, Any] = {}
            for f in dataclasses.fields(cls):
                if f.name == "info":
                    continue
                if f.name in keys:
                    kw[f.name] = z[f.name]
                elif f.name not in _OPTIONAL and f.name != "events":
                    raise ValueError(f"{path}: not a run log (no {f.name!r})")
        kw["events"] = tuple(float(t) for t in kw.get("events", ()))
        return cls(info=info, **kw)

    @property
    def steps(self) -> int:
        """Number of control steps K."""
        return int(self.time.shape[0])

    def summary(self) -> dict[str, Any]:
        """Scored numbers of the run (deterministic for a seed, except ``solver`` wall-clock times); the keys
        are documented in the module docstring."""
        solved = self.status >= 0
        t_us = self.solve_time_s[solved] * 1e6
        out: dict[str, Any] = {
            "scenario": self.info.scenario,
            "plant": self.info.plant,
            "steps": self.steps,
            "violation_steps": int((self.margin_m <= 0).sum()),
            "failed_solves": int(((self.status != 0) & solved).sum()),
            "fallbacks": int(self.fallback.sum()),
            "safe_mode_steps": int(self.safe_mode.sum()),
            "min_margin_m": _round(float(self.margin_m.min())) if self.steps else None,
            "max_barrier": _round(float(np.nanmax(self.barrier))) if np.isfinite(self.barrier).any() else None,
            "iterations_median": float(np.median(self.iterations[solved])) if solved.any() else None,
            "iterations_max": int(self.iterations.max()) if solved.any() else None,
            "excursions": self.excursions(),
        }
        if self.info.estimator:
            err = self.estimate_position - self.true_position
            out["position_rms_error_m"] = _round(float(np.sqrt(np.mean(err**2))))
        if self.reference_position is not None and self.steps:
            d = self.true_position - self.reference_position
            out["tracking_rms_m"] = _round(float(np.sqrt(np.mean(np.sum(d**2, axis=1)))))
        if self.camera_position is not None and self.camera_heading is not None and self.steps:
            out["min_lateral_margin_m"] = _round(float(self.lateral_margin().min()))
        out["solver"] = {
            "median_us": round(float(np.median(t_us)), 1) if t_us.size else None,
            "p99_us": round(float(np.percentile(t_us, 99)), 1) if t_us.size else None,
        }
        if self.vision_frames is not None and self.vision_fixes is not None:
            frames = int(self.vision_frames.sum())
            out["vision_frames"] = frames
            out["detection_rate"] = _round(float(self.vision_fixes.sum()) / frames) if frames else None
            lat = self.fix_latency_s[np.isfinite(self.fix_latency_s)] if self.fix_latency_s is not None else np.zeros(0)
            out["vision_latency_s"] = _round(float(np.median(lat))) if lat.size else None
            err = self.fix_error_m[np.isfinite(self.fix_error_m)] if self.fix_error_m is not None else np.zeros(0)
            out["fix_error_median_m"] = _round(float(np.median(err))) if err.size else None
            out["fix_error_p95_m"] = _round(float(np.percentile(err, 95))) if err.size else None
            if self.vision_time_s is not None:
                ms = self.vision_time_s[self.vision_frames > 0] * 1e3
                out["vision"] = {"frame_ms_median": round(float(np.median(ms)), 2) if ms.size else None,
                                 "frame_ms_p99": round(float(np.percentile(ms, 99)), 2) if ms.size else None}
        return out

    def in_camera_frame(self, position: F | None = None) -> F:
        """m, (K, 3): world positions per step (default ``true_position``) seen from the camera at that step,
        ``R_z(θ)ᵀ (p − p_c)`` (robot runs: ``camera_position``, ``camera_heading``); unchanged without a robot
        (the camera at the origin)."""
        p = np.asarray(self.true_position if position is None else position, dtype=float)
        if self.camera_position is None or self.camera_heading is None:
            return p
        d = p - self.camera_position
        c, s = np.cos(self.camera_heading), np.sin(self.camera_heading)
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])

    def lateral_margin(self) -> F:
        """m, per step (K,): the signed distance of ``true_position`` to the nearest of the four side faces of the
        field of view, in the camera frame of that step (:meth:`in_camera_frame`). Positive inside."""
        p = self.in_camera_frame()
        f = self.info.fov
        mx = (f.tan_half_x * p[:, 2] - np.abs(p[:, 0])) / np.hypot(1.0, f.tan_half_x)
        my = (f.tan_half_y * p[:, 2] - np.abs(p[:, 1])) / np.hypot(1.0, f.tan_half_y)
        return np.minimum(mx, my)

    def excursions(self) -> list[dict[str, Any]]:
        """Each stay outside the field of view: when it began, how long, how deep, how it ended."""
        dt = self.info.control_dt
        outside = self.margin_m <= 0
        spans = []
        k, n = 0, outside.size
        while k < n:
            if not outside[k]:
                k += 1
                continue
            j = k
            while j < n and outside[j]:
                j += 1
            st = self.status[k:j]
            spans.append(
                {
                    "exit_s": _round(float(self.time[k] + dt)),
                    "duration_s": _round(float((j - k) * dt)),
                    "max_depth_m": _round(float(-self.margin_m[k:j].min())),
                    "returned": bool(j < n),
                    "return_s": _round(float(self.time[j - 1] + 2 * dt)) if j < n else None,
                    # how it came back: who flew the steps outside
                    "fresh_plans_outside": int((st == 0).sum() - self.fallback[k:j][st == 0].sum()),
                    "failed_solves_outside": int(((st != 0) & (st >= 0)).sum()),
                    "fallback_steps_outside": int(self.fallback[k:j].sum()),
                    "safe_mode_steps_outside": int(self.safe_mode[k:j].sum()),
                }
            )
            k = j
        return spans


def _round(v: float) -> float:
    """Round to 12 significant digits so summaries do not depend on the last bits of libm."""
    return float(f"{v:.12g}")
