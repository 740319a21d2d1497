"""What a picture of a run shows, whatever the run was: one :class:`RunView` from a run log or a hil log.

A :class:`RunView` holds, per sample ``k`` (K samples, in time order):

===================== ========== ==================================================================
attribute             shape      meaning
===================== ========== ==================================================================
``time``              (K,)       s since the first sample
``true_position``     (K, 3)     m, world frame (the camera frame when the robot stands still)
``estimate_position`` (K, 3)     m, what the controller believed (NaN: no estimate)
``margin_m``          (K,)       signed distance to the field-of-view boundary (positive inside)
``barrier``           (K,)       ``φ_x + φ_u`` (NaN: outside, undefined)
``status``            (K,) int   :class:`~fovmpc.SolveStatus` (−1: safe mode, no solve)
``fallback``          (K,) bool  the restart mechanism (or hover) supplied the input
``safe_mode``         (K,) bool  the controller output its safe command
``dropout``           (K,) bool  no position fix this step
``camera_position``   (K, 3)     m, origin of the camera frame (the robot's camera) in the world
``camera_heading``    (K,)       rad, the robot's heading (camera frame rotated about z)
===================== ========== ==================================================================

plus ``events`` (push times, s), ``fov`` (:class:`~fovmpc.FieldOfView`, in the camera frame), ``dt``
(s, the length of one sample), ``source`` (a one-line description), ``skipped_events`` (events of a hil
log that did not decode and are not shown) and ``origin_ns`` (the source's time stamp of ``time = 0``, ns:
the log's first ``time`` for a run log, the first controller tick's release on the host's monotonic clock for
a hil log).

The camera pose arrays are zero for a robot that stands still; a run log that carries ``camera_position``
and ``camera_heading`` (a moving robot) fills them, and the pyramid moves and turns with them
(:func:`pyramid_edges`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config import FieldOfView
from ..runs.log import RunLog

F = NDArray[np.float64]

__all__ = ["RunView", "pyramid_edges", "rotation_z", "view_from_runlog"]


@dataclass(frozen=True, eq=False)
class RunView:
    """The samples of one run that an animation or an export shows; see the module docstring."""

    time: F
    true_position: F
    estimate_position: F
    margin_m: F
    barrier: F
    status: NDArray[np.int64]
    fallback: NDArray[np.bool_]
    safe_mode: NDArray[np.bool_]
    dropout: NDArray[np.bool_]
    camera_position: F
    camera_heading: F
    fov: FieldOfView
    dt: float
    events: tuple[float, ...] = ()
    source: str = ""
    skipped_events: int = 0
    origin_ns: int = 0

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f"RunView.time must be a non-empty 1-D array, got shape {t.shape}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            raise ValueError("RunView.time must be finite and non-decreasing")
        k = t.size
        shapes = {"true_position": (k, 3), "estimate_position": (k, 3), "margin_m": (k,), "barrier": (k,),
                  "status": (k,), "fallback": (k,), "safe_mode": (k,), "dropout": (k,), "camera_position": (k, 3),
                  "camera_heading": (k,)}
        for name, shape in shapes.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"RunView.{name} must have shape {shape}, got {got}")
        if not np.all(np.isfinite(self.true_position)):
            raise ValueError("RunView.true_position must be finite")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"RunView.dt must be positive, got {self.dt!r}")
        object.__setattr__(self, "time", t)

    @property
    def samples(self) -> int:
        """K, the number of samples."""
        return int(self.time.shape[0])

    @property
    def duration(self) -> float:
        """s covered by the samples: the last one lasts ``dt``."""
        return float(self.time[-1] - self.time[0] + self.dt)

    @property
    def moving_camera(self) -> bool:
        """Whether the camera (the robot) moves or turns during the run."""
        return bool(np.ptp(self.camera_position, axis=0).max() > 0 or np.ptp(self.camera_heading) > 0)

    def index_at(self, t: float | F) -> NDArray[np.int64]:
        """The sample shown at time ``t`` (s since the start): the last one with ``time ≤ t``.

        A tolerance of 1e-9 s absorbs the rounding of ``t`` built as ``i / fps``.
        """
        idx = np.searchsorted(self.time - self.time[0], np.asarray(t, dtype=float) + 1e-9, side="right") - 1
        return np.clip(idx, 0, self.samples - 1).astype(np.int64)


def rotation_z(heading: float) -> F:
    """``R_z(heading)``, shape (3, 3): camera frame → world frame for a robot heading ``heading`` (rad)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pyramid_edges(fov: FieldOfView, z_low: float, camera_position: F | None = None, heading: float = 0.0) -> tuple[F, F]:
    """Edges of the field of view, in the world frame, for a camera at ``camera_position`` heading ``heading``.

    Parameters
    ----------
    fov : FieldOfView
    z_low : float
        m, camera-frame height where the drawn extension of the pyramid below ``z_min`` starts
        (``0 ≤ z_low ≤ z_min``; 0 draws it from the camera).
    camera_position : array, shape (3,), optional
        m, camera-frame origin in the world (default: the world origin).
    heading : float
        rad, heading of the camera frame.

    Returns
    -------
    frustum : array, shape (12, 2, 3)
        m, the segments of the volume ``z_min ≤ z ≤ z_max`` (4 bottom, 4 top, 4 side edges).
    below : array, shape (4, 2, 3)
        m, the side edges from ``z_low`` up to ``z_min``.
    """
    if not 0.0 <= z_low <= fov.z_min:
        raise ValueError(f"z_low must be in [0, z_min = {fov.z_min}] m, got {z_low!r}")
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])

    def ring(z: float) -> F:
        return np.column_stack([signs[:, 0] * fov.tan_half_x * z, signs[:, 1] * fov.tan_half_y * z, np.full(4, z)])

    lo, hi, base = ring(fov.z_min), ring(fov.z_max), ring(z_low)
    nxt = np.roll(np.arange(4), -1)
    frustum = np.concatenate([np.stack([lo, lo[nxt]], 1), np.stack([hi, hi[nxt]], 1), np.stack([lo, hi], 1)])
    below = np.stack([base, lo], 1)
    rot = rotation_z(heading)
    origin = np.zeros(3) if camera_position is None else np.asarray(camera_position, dtype=float)
    return frustum @ rot.T + origin, below @ rot.T + origin


def view_from_runlog(log: RunLog, source: str | None = None) -> RunView:
    """The view of a :class:`~fovmpc.runs.log.RunLog` (its field of view and step from its metadata).

    Parameters
    ----------
    log : RunLog
    source : str, optional
        One-line description shown in the animation's title (default: the scenario and the plant).

    The camera pose comes from the optional ``camera_position`` (K, 3) and ``camera_heading`` (K,) of a log that
    carries them (a moving robot); otherwise the camera stands at the origin.
    """
    t = np.asarray(log.time, dtype=float)
    k = t.size
    cam = getattr(log, "camera_position", None)
    heading = getattr(log, "camera_heading", None)
    info = log.info
    return RunView(
        time=t - t[0],
        true_position=np.asarray(log.true_position, dtype=float),
        estimate_position=np.asarray(log.estimate_position, dtype=float),
        margin_m=np.asarray(log.margin_m, dtype=float),
        barrier=np.asarray(log.barrier, dtype=float),
        status=np.asarray(log.status, dtype=np.int64),
        fallback=np.asarray(log.fallback, dtype=bool),
        safe_mode=np.asarray(log.safe_mode, dtype=bool),
        dropout=~np.all(np.isfinite(np.asarray(log.measured, dtype=float)), axis=1),
        camera_position=np.zeros((k, 3)) if cam is None else np.asarray(cam, dtype=float),
        camera_heading=np.zeros(k) if heading is None else np.asarray(heading, dtype=float),
        fov=info.fov,
        dt=float(info.control_dt),
        events=tuple(float(e) - float(t[0]) for e in log.events),
        source=f"{info.scenario} ({info.plant})" if source is None else source,
        origin_ns=int(round(float(t[0]) * 1e9)),
    )
