"""The control pipeline shared by the offline simulator and the real-time node.

One :meth:`Controller.step` runs the whole data flow once::

    fix, IMU ──► Kalman filter (predict with the IMU's inertial acceleration, update with the fix)
             ──► 9-state (error, rate, integral)          ──► BarrierMPC.control(x, ω)
             ──► Eq. (8) disturbance ω (previous applied u) ─┘        │
                                                                      ▼
                                             acceleration_to_attitude(u) ──► AttitudeCommand

The control rate (default 100 Hz) differs from the MPC's model step (``dT = 0.1`` s, ``N = 10``): the MPC
is called every control step with the current state, and ω is built with ``B_d`` for ``dT``.

The MPC is told the time since the previous call, so its warm start (and, after a failed solve, the
stored plan it falls back on) advances by that time, not by one model step per call.

Dropouts of the position fixes, three regimes (:class:`Regime`, reported in every output):

- ``TRACKING``: a fix was fused within ``fix_timeout_s``; the MPC flies the estimate.
- ``PREDICTING``: no fix for longer than ``fix_timeout_s``: the MPC keeps flying the Kalman filter's
  prediction (IMU only), with every face of the field of view moved in by ``tighten_k`` standard
  deviations of the estimate along its normal, ``k·√(fᵀPf)``: a growing covariance is a growing margin.
- ``BRAKING`` (the safe behaviour): once the shrunken field of view can no longer hold the vehicle (the
  MPC finds no strictly feasible trajectory in it) or after ``dropout_limit_s`` without a fix: the MPC is
  not called, the command drives the estimated velocity to zero within the input box
  (``u = clip(−v̂/τ, u_min, u_max)``, τ = ``brake_time_constant_s``; unless ``disturbance = "none"``
  ``clip(−v̂/τ − d̂, …)``, so that a steady disturbance does not leave ``v̂ = τ·d``) and then holds a
  level hover; the error integral is frozen. Kept until the next fused fix, after which the MPC starts from a cold guess.

A driving ground robot (docs/design.md §6): :meth:`Controller.step` also takes the robot's reading
(:class:`~fovmpc.sensors.base.RobotReading`: odometry, and its plan for the ``plan`` predictor). Once one is
accepted, the error state is relative to the moving reference ``p_ref = p_c + R_z(θ) c_ref`` (position and
velocity, :class:`~fovmpc.estimation.moving_reference.MovingReference`), and the MPC gets the per-stage
disturbance ``ω_i = −B_d a_ref,i`` (plus the Eq. (8) estimate unless ``disturbance = "none"``), the
per-stage heading ``θ_i`` of ``[controller.prediction]``'s predictor and, with ``prediction.input_target``, the
per-stage input target ``u_ref,i = a_ref,i`` (minus the estimate ``d̂`` with ``disturbance = "offset_free"``).
Camera-frame fixes are mapped into the world with the robot's pose at their capture time. Without an accepted reading for ``prediction.timeout_s`` the
controller brakes (``BRAKING``) until readings come back.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import InitVar, dataclass, field
from enum import IntEnum
from typing import Any, ClassVar, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import checks
from .checks import boolean, finite_scalar, known_keys, positive, vector
from .config import MPCConfig
from .estimation.disturbance import DisturbanceEstimator
from .estimation.gates import FixGate, GateConfig, ImuGate
from .estimation.delayed import DelayedFusion
from .estimation.kalman import KalmanConfig, KalmanFilter
from .estimation.moving_reference import MovingReference, PredictionConfig
from .estimation.state import MPCStateBuilder
from .sensors.base import FRAMES, ImuReading, PositionFix, RobotReading
from .model import POS
from .separation import SeparationConfig, SharedPlan, plan_at, separating_rows
from .solver import BarrierMPC, ControlResult, SolveStatus
from .vehicle.attitude import AttitudeLimits, attitude_to_acceleration_unchecked, rotation_zyx_unchecked, acceleration_to_attitude
from .vehicle.base import AttitudeCommand
from .vehicle.ground_robot import rotation_z

__all__ = ["DISTURBANCE_MODES", "Controller", "ControllerConfig", "ControllerOutput", "Regime"]

#: What the controller does with the Eq. (8) estimate (:attr:`ControllerConfig.disturbance`).
DISTURBANCE_MODES = ("offset_free", "feedforward", "none")

F = NDArray[np.float64]


class Regime(IntEnum):
    """Which regime a control step was in (see the module docstring)."""

    TRACKING = 0  #: a fresh fix; the MPC on the estimate
    PREDICTING = 1  #: fixes missing; the MPC on the Kalman prediction, faces shrunk by k·√(fᵀPf)
    BRAKING = 2  #: the safe behaviour: brake to zero estimated velocity, then hold


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """Settings of :class:`Controller`.

    Nested settings may be given as mappings (e.g. from TOML); unknown keys raise ``ValueError``.

    Parameters
    ----------
    mpc : MPCConfig
        The barrier MPC (model step, horizon, weights, field of view, input bounds).
    rate_hz : float
        Nominal control rate in Hz (the loop that calls :meth:`Controller.step`); the step itself uses
        the actual time between calls.
    use_estimator : bool
        ``True``: Kalman filter on fix + IMU. ``False``: the paper's "perfect measurement" test — the
        position is the fix itself and the velocity the difference quotient of successive fixes (over
        their time stamps); between fixes the position is extrapolated with that velocity. Only sensible
        with precise fixes: with 0.25 m noise at 100 Hz the difference quotient is useless.
    kalman : KalmanConfig
    disturbance : {"offset_free", "feedforward", "none"}
        What the controller does with the Eq. (8) estimate ω (computed and reported either way).
        ``"offset_free"`` (default): pass it to the MPC's model and centre the MPC's input cost (and the
        recentred input barrier) on the steady-state input that holds the reference against it,
        ``u_ref = −d̂`` (``BarrierMPC.control(…, u_ref=…)``), so that a steady disturbance leaves no offset
        (offset-free MPC, Muske & Badgwell 2002). ``"feedforward"``: pass it to the model only; the cost
        penalises ``u`` itself, and a steady disturbance ``d`` leaves the offset where that penalty balances
        the state weight (0.6 m in a 2 m/s wind on RotorPy, ``docs/flying.md``) until the slow integral
        removes it — the paper's Sec. III, which Fig. 5 pins. ``"none"``: the MPC is not told (Fig. 4).
        (Replaces the booleans ``disturbance_compensation`` and ``offset_free``: those give an error naming
        this key.)
    disturbance_time_constant : float or None
        Low-pass time constant of the disturbance estimate in s (``None``: raw Eq. (8)). Default 0.2 s:
        two model steps, enough to average the IMU noise of 100 Hz samples by ~6×.
    attitude : AttitudeLimits, optional
        Default: :meth:`AttitudeLimits.from_input_bounds` of ``mpc.u_min``, ``mpc.u_max`` (every MPC input
        realisable). A mapping overrides fields of that default. Its ``g`` is used throughout.
    yaw_des : float
        Desired yaw in rad.
    fix_timeout_s : float
        A fix older than this (s) is missing: ``PREDICTING`` from then on.
    integral_limit : float, optional
        Anti-windup clamp of the error integral in m·s (see :class:`MPCStateBuilder`); ``None``: none.
        Default 60 m·s: above what any of the paper's runs reaches (42.5 m·s, z of ``fig5_noisy``, so they
        are unchanged), far below what an hour of a steady push winds up. The integral is also frozen
        while fixes are gated.
    gates : GateConfig
        Input gates on fixes and IMU samples (:mod:`fovmpc.estimation.gates`); ``enabled = false``
        turns them off.
    law : {"mpc", "se3"}
        ``"mpc"``: the barrier MPC. ``"se3"``: the baseline a RotorPy user would pick instead, RotorPy's
        SE3 geometric controller's position loop with its own gains, clipped to the same input box
        (:class:`fovmpc.baselines.se3.ClippedSE3`); same estimation, dropout regimes and attitude mapping.
    dropout_limit_s : float
        ``BRAKING`` after this long without a fused fix, s (≥ ``fix_timeout_s``; equal: brake as soon as
        the fix is missing).
    tighten_k : float
        ``k`` of the face shrink ``k·√(fᵀPf)`` while ``PREDICTING`` (≥ 0; 0: no shrink). Only with the
        estimator (the direct mode has no covariance).
    brake_time_constant_s : float
        τ of the braking law ``u = clip(−v̂/τ, u_min, u_max)`` (``−v̂/τ − d̂`` unless ``disturbance =
        "none"``), s.
    prediction : PredictionConfig
        The ground robot's motion over the horizon (``[controller.prediction]``: predictor ``static``,
        ``odometry`` or ``plan``, the reading timeout and the jump checks); used only when robot readings
        arrive.
    delayed_fixes : bool
        Fuse a fix at its capture time (``fix.time``): the filter keeps a short history and re-runs from
        there (:class:`~fovmpc.estimation.delayed.DelayedFusion`, as far back as ``gates.max_fix_age_s``).
        ``False``: fuse every fix as if it measured the position now (the latency ignored, as before).
    separation : SeparationConfig or None
        Several vehicles in one view (docs/design.md §7, docs/teams.md): the MPC gets room for
        ``max_neighbours`` extra rows and :meth:`Controller.step` builds them from the neighbours' shared
        plans (its ``neighbours``). None (default): a vehicle alone, the MPC without room for rows.
    """

    mpc: MPCConfig = field(default_factory=MPCConfig)
    rate_hz: float = 100.0
    use_estimator: bool = True
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    disturbance: Literal["offset_free", "feedforward", "none"] = "offset_free"
    disturbance_time_constant: float | None = 0.2
    attitude: AttitudeLimits | None = None
    yaw_des: float = 0.0
    fix_timeout_s: float = 0.2
    integral_limit: float | None = 60.0
    gates: GateConfig = field(default_factory=GateConfig)
    law: Literal["mpc", "se3"] = "mpc"
    dropout_limit_s: float = 1.5
    tighten_k: float = 2.0
    brake_time_constant_s: float = 0.3
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
    delayed_fixes: bool = True
    separation: SeparationConfig | None = None
    disturbance_compensation: InitVar[Any] = None
    offset_free: InitVar[Any] = None

    #: Keys that are gone (old key → what replaces it): a table naming one fails in one line.
    RENAMED: ClassVar[dict[str, str]] = {
        "disturbance_compensation": 'use disturbance = "offset_free" | "feedforward" | "none" (false: "none")',
        "offset_free": 'use disturbance = "offset_free" | "feedforward" | "none" (with compensation, '
                       'offset_free = false: "feedforward")',
    }

    def __post_init__(self, disturbance_compensation: Any = None, offset_free: Any = None) -> None:
        for old, value in (("disturbance_compensation", disturbance_compensation), ("offset_free", offset_free)):
            if value is not None:
                raise ValueError(f"ControllerConfig.{old} is gone: {self.RENAMED[old]}")
        s = object.__setattr__
        if isinstance(self.mpc, Mapping):
            s(self, "mpc", checks.from_mapping(MPCConfig, self.mpc, "ControllerConfig.mpc"))
        if not isinstance(self.mpc, MPCConfig):
            raise ValueError(f"ControllerConfig.mpc must be an MPCConfig, got {self.mpc!r}")
        s(self, "rate_hz", positive("ControllerConfig.rate_hz", self.rate_hz))
        s(self, "delayed_fixes", checks.boolean("ControllerConfig.delayed_fixes", self.delayed_fixes))
        if not 0.1 <= self.rate_hz <= 10_000.0:
            raise ValueError(f"ControllerConfig.rate_hz must be in [0.1, 10000] Hz, got {self.rate_hz!r}")
        s(self, "use_estimator", boolean("ControllerConfig.use_estimator", self.use_estimator))
        if isinstance(self.kalman, Mapping):
            s(self, "kalman", checks.from_mapping(KalmanConfig, self.kalman, "ControllerConfig.kalman"))
        if not isinstance(self.kalman, KalmanConfig):
            raise ValueError(f"ControllerConfig.kalman must be a KalmanConfig, got {self.kalman!r}")
        if self.disturbance not in DISTURBANCE_MODES:
            raise ValueError(f"ControllerConfig.disturbance must be one of {', '.join(map(repr, DISTURBANCE_MODES))}, "
                             f"got {self.disturbance!r}")
        if self.disturbance_time_constant is not None:
            s(
                self,
                "disturbance_time_constant",
                positive("ControllerConfig.disturbance_time_constant", self.disturbance_time_constant),
            )
        if self.attitude is None or isinstance(self.attitude, Mapping):
            base = AttitudeLimits.from_input_bounds(self.mpc.u_min, self.mpc.u_max)
            if isinstance(self.attitude, Mapping):
                known_keys(AttitudeLimits, self.attitude, "ControllerConfig.attitude")
                if "g" in self.attitude:
                    base = AttitudeLimits.from_input_bounds(self.mpc.u_min, self.mpc.u_max, self.attitude["g"])
                base = dataclasses.replace(base, **dict(self.attitude))
            s(self, "attitude", base)
        if not isinstance(self.attitude, AttitudeLimits):
            raise ValueError(f"ControllerConfig.attitude must be an AttitudeLimits, got {self.attitude!r}")
        s(self, "yaw_des", finite_scalar("ControllerConfig.yaw_des", self.yaw_des))
        s(self, "fix_timeout_s", positive("ControllerConfig.fix_timeout_s", self.fix_timeout_s))
        if self.integral_limit is not None:
            s(self, "integral_limit", positive("ControllerConfig.integral_limit", self.integral_limit))
        if isinstance(self.gates, Mapping):
            s(self, "gates", checks.from_mapping(GateConfig, self.gates, "ControllerConfig.gates"))
        if not isinstance(self.gates, GateConfig):
            raise ValueError(f"ControllerConfig.gates must be a GateConfig, got {self.gates!r}")
        if self.law not in ("mpc", "se3"):
            raise ValueError(f"ControllerConfig.law must be 'mpc' or 'se3', got {self.law!r}")
        s(self, "dropout_limit_s", positive("ControllerConfig.dropout_limit_s", self.dropout_limit_s))
        if self.dropout_limit_s < self.fix_timeout_s:
            raise ValueError(
                f"ControllerConfig.dropout_limit_s must be ≥ fix_timeout_s ({self.fix_timeout_s!r} s), "
                f"got {self.dropout_limit_s!r}"
            )
        k = finite_scalar("ControllerConfig.tighten_k", self.tighten_k)
        if k < 0.0:
            raise ValueError(f"ControllerConfig.tighten_k must be ≥ 0, got {self.tighten_k!r}")
        s(self, "tighten_k", k)
        s(self, "brake_time_constant_s", positive("ControllerConfig.brake_time_constant_s", self.brake_time_constant_s))
        if isinstance(self.prediction, Mapping):
            s(self, "prediction", checks.from_mapping(PredictionConfig, self.prediction, "ControllerConfig.prediction"))
        if not isinstance(self.prediction, PredictionConfig):
            raise ValueError(f"ControllerConfig.prediction must be a PredictionConfig, got {self.prediction!r}")
        if isinstance(self.separation, Mapping):
            s(self, "separation", checks.from_mapping(SeparationConfig, self.separation, "ControllerConfig.separation"))
        if self.separation is not None and not isinstance(self.separation, SeparationConfig):
            raise ValueError(f"ControllerConfig.separation must be a SeparationConfig or None, got {self.separation!r}")

    @property
    def period_s(self) -> float:
        """Nominal control period ``1 / rate_hz`` in s."""
        return 1.0 / self.rate_hz

    @property
    def limits(self) -> AttitudeLimits:
        """The attitude limits (never None after construction)."""
        return cast(AttitudeLimits, self.attitude)  # always set by __post_init__

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "controller") -> ControllerConfig:
        """Build from a (TOML) table; unknown keys at any level raise ``ValueError`` naming the table.

        The same as :func:`fovmpc.checks.from_mapping` (nested tables ``mpc``, ``mpc.fov`` and ``kalman``
        are built with their own ``where``, e.g. ``controller.mpc``), plus a clear error for a nested
        setting that is neither a table nor the config object.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"{where} must be a table, got {data!r}")
        for name, sub in (("mpc", MPCConfig), ("kalman", KalmanConfig), ("gates", GateConfig),
                          ("prediction", PredictionConfig)):
            value = data.get(name)
            if value is not None and not isinstance(value, (Mapping, sub)):
                raise ValueError(f"{where}.{name} must be a table, got {value!r}")
        return checks.from_mapping(cls, data, where)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists, floats, nested tables), suitable for JSON or TOML."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, MPCConfig):
                v = v.to_dict()
            elif isinstance(v, (KalmanConfig, AttitudeLimits, GateConfig, PredictionConfig, SeparationConfig)):
                v = dataclasses.asdict(v)
            out[f.name] = v
        return out


@dataclass(frozen=True)
class ControllerOutput:
    """What one :meth:`Controller.step` produced.

    Attributes
    ----------
    time : float
        s (the step's ``t``).
    command : AttitudeCommand
        For the inner loop.
    u : ndarray, shape (3,)
        Net inertial acceleration asked for, m/s² (the MPC's input, the braking law's, or the baseline's).
    control : ControlResult or None
        The MPC step (solve status, iterations, fallback); ``None`` when the MPC was not called (braking,
        or ``law="se3"``).
    position_estimate : ndarray, shape (3,)
        m.
    velocity_estimate : ndarray, shape (3,)
        m/s.
    state : ndarray, shape (9,)
        The error state given to the MPC (in safe mode: built, with the integral frozen, but not used).
    disturbance : ndarray, shape (9,)
        The Eq. (8) estimate ω for the model step; given to the MPC only with
        ``disturbance`` other than ``"none"``.
    fix_age_s : float
        Time since the last fused fix on the controller's clock (``t`` of the step that fused it), s.
    safe_mode : bool
        Whether the safe behaviour (braking) was output: ``regime is Regime.BRAKING``.
    fix_gated : bool
        The last fix handed to the controller was refused by a gate (the integral is frozen until a fix
        passes).
    imu_silent : bool
        No IMU sample was accepted for longer than ``gates.imu_timeout_s``.
    regime : Regime
        ``TRACKING``, ``PREDICTING`` or ``BRAKING``.
    tightening_m : float
        The largest face shrink applied this step, m (0 unless ``PREDICTING``).
    reference_position, reference_velocity : ndarray, shape (3,), or None
        m and m/s, the moving reference ``p_ref``, ``ṗ_ref`` the state was built against (None: no robot
        readings, the fixed reference).
    camera_heading : float or None
        rad, the robot camera's heading ``θ`` the controller believed (None: no robot readings).
    predictor : str or None
        The predictor that made this step's per-stage data (``"odometry"`` where ``"plan"`` had no usable
        plan); None without robot readings or when the MPC was not called.
    robot_stale : bool
        No robot reading was accepted for longer than ``prediction.timeout_s`` (the controller brakes).
    separation_rows : int
        Neighbours that got separating rows this step (``ControllerConfig.separation``; 0 without).
    separation_recovering : int
        Of those, the pairs closer than the buffers allow (their buffer ramps over the horizon).
    """

    time: float
    command: AttitudeCommand
    u: F
    control: ControlResult | None
    position_estimate: F
    velocity_estimate: F
    state: F
    disturbance: F
    fix_age_s: float
    safe_mode: bool
    fix_gated: bool = False
    imu_silent: bool = False
    regime: Regime = Regime.TRACKING
    tightening_m: float = 0.0
    reference_position: F | None = None
    reference_velocity: F | None = None
    camera_heading: float | None = None
    predictor: str | None = None
    robot_stale: bool = False
    separation_rows: int = 0
    separation_recovering: int = 0


class Controller:
    """Sensors → estimation → MPC → attitude mapping, one call per control step.

    Parameters
    ----------
    config : ControllerConfig, optional
    vehicle_id : int
        This vehicle's id in a team (``config.separation``): its shared plans carry it, and it breaks the
        tie between two coinciding plans (:func:`fovmpc.separation.separating_rows`).

    Attributes
    ----------
    mpc : BarrierMPC
    kf : KalmanFilter
    builder : MPCStateBuilder
    disturbance : DisturbanceEstimator
    imu_rejected : int
        Non-finite IMU samples skipped since :meth:`reset` (``kalman.skip_invalid``).
    fix_rejected : int
        Non-finite fixes skipped since :meth:`reset` (``kalman.skip_invalid``).
    fix_gate, imu_gate : FixGate, ImuGate
        The input gates; their ``refused`` counts what they refused since :meth:`reset`.
    robot : MovingReference
        The ground robot as the controller sees it; ``robot.rejected`` / ``robot.rejected_by`` count the refused
        readings since :meth:`reset`.
    """

    def __init__(self, config: ControllerConfig | None = None, *, vehicle_id: int = 0) -> None:
        self.config = cfg = config if config is not None else ControllerConfig()
        if isinstance(vehicle_id, bool) or not isinstance(vehicle_id, (int, np.integer)) or vehicle_id < 0:
            raise ValueError(f"vehicle_id must be an integer ≥ 0, got {vehicle_id!r}")
        self.vehicle_id = int(vehicle_id)
        self._g = cfg.limits.g
        sep = cfg.separation
        self.mpc = BarrierMPC(cfg.mpc) if sep is None else BarrierMPC(cfg.mpc, max_extra_rows=sep.max_neighbours)
        self.kf = KalmanFilter(cfg.kalman)
        # fixes fused at their capture time, as far back as the time gate lets them in (+ a step)
        self.delayed = DelayedFusion(self.kf, cfg.gates.max_fix_age_s + 1.0 / cfg.rate_hz,
                                     max(2, int(math.ceil(2.0 * cfg.gates.max_fix_age_s * cfg.rate_hz)) + 2))
        self.builder = MPCStateBuilder(cfg.mpc.reference, cfg.integral_limit)
        self.disturbance = DisturbanceEstimator(cfg.mpc.dt, self._g, cfg.disturbance_time_constant)
        self.fix_gate = FixGate(cfg.gates)
        self.imu_gate = ImuGate(cfg.gates)
        self._normals = np.ascontiguousarray(self.mpc.f_x[:, POS])  # faces a_j·p ≤ c_j of the field of view
        self._normal_len = np.linalg.norm(self._normals, axis=1)
        self.robot = MovingReference(cfg.prediction, cfg.mpc.reference, cfg.mpc.horizon, cfg.mpc.dt)
        self._Bd_T = np.ascontiguousarray(self.mpc.model.B.T)  # (3, 9): ω_i = −a_ref,i B_dᵀ
        self._w_stages = np.zeros((cfg.mpc.horizon, self.mpc.model.B.shape[0]))
        self._u_stages = np.zeros((cfg.mpc.horizon, 3))  # u_ref,i = a_ref,i (− d̂): the input targets
        self._baseline: Any = None
        if cfg.law == "se3":
            from .baselines.se3 import ClippedSE3

            self._baseline = ClippedSE3(cfg.mpc.reference, cfg.mpc.u_min, cfg.mpc.u_max, cfg.yaw_des)
        self.reset(cfg.mpc.reference)

    def barrier(self, x: ArrayLike, u: ArrayLike) -> float | NDArray[np.float64]:
        """``φ_x(x) + φ_u(u)`` of Eq. (7) with this controller's MPC (``x`` (9,) or (K, 9), ``u`` (3,) or (K, 3)
        m/s²; NaN outside the barrier's domain): how a run record scores its steps."""
        return self.mpc.barrier(x, u)

    # ------------------------------------------------------------------ lifecycle
    def reset(
        self,
        position: ArrayLike,
        velocity: ArrayLike | None = None,
        time: float | None = None,
        yaw: float = 0.0,
    ) -> None:
        """Start over from ``position`` (3,) m and ``velocity`` (3,) m/s (default zeros).

        Parameters
        ----------
        position, velocity : array_like, shape (3,)
        time : float, optional
            Time in s the initial position counts as fixed (default: the first step's ``t``).
        yaw : float
            Yaw in rad assumed until the first IMU sample.
        """
        p = vector("position", position, 3)
        v = np.zeros(3) if velocity is None else vector("velocity", velocity, 3)
        self.kf.reset(p, v)
        self.delayed.reset()
        self.builder.reset()
        self.disturbance.reset()
        self.mpc.reset()
        self._t: float | None = None
        self._t_fix: float | None = None if time is None else finite_scalar("time", time)
        self._yaw = finite_scalar("yaw", yaw)
        self._u_applied = np.zeros(3)
        self._was_safe = False
        self._braking = False
        # direct mode (use_estimator=False)
        self._v_direct = v.copy()
        self._fix_stamp: float | None = None
        self._p_fix = p.copy()
        self.imu_rejected = 0
        self.fix_rejected = 0
        self.fix_gate.reset()
        self.imu_gate.reset()
        self._gated = False
        self._t_imu: float | None = None
        self.robot.reset()
        # the own plan (world positions, N + 1 points from the time it was made): the estimate held until
        # the first good solve
        n = self.config.mpc.horizon
        self._plan_time = self._t_fix if self._t_fix is not None else 0.0
        self._plan = np.tile(p, (n + 1, 1))
        self._r_stages = np.zeros((n, 3))  # a moving reference's stage positions (separation only)

    @property
    def shared_plan(self) -> SharedPlan:
        """This vehicle's plan as it publishes it to its neighbours (docs/teams.md): the last good solve's
        planned positions in the world frame (before the first, the estimate held at every stage), the time
        it was made and ``sigma = separation.sigma_m + separation.sigma_k·σ_p`` (σ_p the largest axis's
        standard deviation of the position estimate; 0 in the direct mode). After a failed solve or while
        braking the plan is the last good one, ageing: neighbours treat it as stale after ``stale_s``."""
        sep = self.config.separation
        sigma = 0.0
        if sep is not None:
            sigma = sep.sigma_m
            if self.config.use_estimator:
                sigma += sep.sigma_k * float(self.kf.position_std_along(np.eye(3)).max())
        return SharedPlan(self.vehicle_id, self._plan_time, self.config.mpc.dt, self._plan.copy(), sigma)

    def _stage_references(self, p_ref: F, v_ref: F, a_ref: F) -> F:
        """The model's reference positions ``r_{i+1}`` (N, 3) m at the stage times of a moving reference: the
        double integral of ``a_ref,i`` (N, 3) from ``p_ref``, ``v_ref`` (the true position is ``e + r``;
        docs/design.md §6)."""
        dt = self.config.mpc.dt
        out = self._r_stages
        r, v = p_ref.copy(), v_ref.copy()
        for i in range(out.shape[0]):
            r += dt * v + 0.5 * dt * dt * a_ref[i]
            v += dt * a_ref[i]
            out[i] = r
        return out

    def _separating_rows(self, now: float, neighbours: Sequence[SharedPlan],
                         reference: F) -> tuple[Any, Any, int, int]:
        """The extra rows (N, k, 3), their right-hand sides (N, k) (None, None: no neighbour in reach), the
        number of neighbours with rows and of recovering pairs, from the neighbours' shared plans
        (``reference``: the MPC's reference positions, (3,) or (N, 3) m)."""
        sep = self.config.separation
        if sep is None or not neighbours:
            return None, None, 0, 0
        cfg = self.config.mpc
        n, dt = cfg.horizon, cfg.dt
        own = plan_at(SharedPlan(self.vehicle_id, self._plan_time, dt, self._plan, 0.0), now, n, dt)
        q = np.zeros((len(neighbours), n, 3))
        sig = np.zeros(len(neighbours))
        ids = np.zeros(len(neighbours), dtype=np.int64)
        for j, nb in enumerate(neighbours):
            age = now - nb.time
            ids[j] = nb.vehicle
            if age > sep.stale_s:  # its plan's point for now (the last once it has run out), held; sigma grown
                q[j] = plan_at(nb, now - dt, 1, dt)[0]
                sig[j] = min(nb.sigma + sep.stale_growth_m_s * (age - sep.stale_s), max(sep.stale_sigma_max, nb.sigma))
            else:
                q[j] = plan_at(nb, now, n, dt)
                sig[j] = nb.sigma
        if len(neighbours) > sep.max_neighbours:  # the nearest plans first
            keep = np.argsort(np.linalg.norm(q - own[None], axis=2).min(axis=1), kind="stable")[: sep.max_neighbours]
            q, sig, ids = q[keep], sig[keep], ids[keep]
        out = separating_rows(own, q, sep.d_min, sig, reach=sep.reach, reference=reference,
                              mode=cast(Any, sep.mode), deadlock_angle=sep.deadlock_angle, own_id=self.vehicle_id,
                              neighbour_ids=ids)
        k = int(out.neighbours.size)
        if k == 0:
            return None, None, 0, 0
        return out.rows, out.b, k, int(out.recovering.sum())

    # ------------------------------------------------------------------ one step
    def step(self, t: float, fix: PositionFix | None, imu: ImuReading | None,
             robot: RobotReading | None = None, *, neighbours: Sequence[SharedPlan] | None = None) -> ControllerOutput:
        """Run the pipeline once.

        Parameters
        ----------
        t : float
            Controller time in s, non-decreasing.
        fix : PositionFix or None
            A position fix that arrived since the last step (None: none).
        imu : ImuReading or None
            The latest IMU sample (None: none; the previous applied acceleration stands in for the
            Kalman filter's input and the disturbance estimate is held).
        robot : RobotReading or None
            The ground robot's latest reading (None: none this step; a robot that never reports is a robot
            that stands at the origin, the paper's setting). Refused readings are counted in
            ``self.robot.rejected_by``.
        neighbours : sequence of SharedPlan, optional
            The other vehicles' latest shared plans as they reached this one (``config.separation``; its
            own are skipped): the MPC keeps ``d_min`` from them through extra rows (docs/teams.md). With a
            driving robot the rows act on the error against the moving reference's predicted stage positions.

        Returns
        -------
        ControllerOutput
        """
        cfg = self.config
        now = finite_scalar("t", t)
        if self._t is None:
            dt = 0.0
        else:
            dt = now - self._t
            if dt < 0.0:
                raise ValueError(f"t must not decrease, got t={t!r} after {self._t!r}")
        # --- IMU: inertial acceleration C_gb f − g e_z and yaw (checked before any state changes)
        imu_parts = self._imu(imu)
        if fix is not None and fix.frame not in FRAMES:
            raise ValueError(f"fix.frame must be one of {', '.join(FRAMES)}, got {fix.frame!r}")
        self._t = now
        # --- the ground robot: its reading, and camera-frame fixes mapped into the world
        mref = self.robot
        if robot is not None:
            mref.update(robot, now)
        if fix is not None and fix.frame == "camera":
            fix = mref.to_world(fix) if mref.active else None
            if fix is None:
                self.fix_rejected += 1  # no robot pose for its capture time
        if self._t_fix is None:
            self._t_fix = now
        if self._t_imu is None or imu_parts is not None:
            self._t_imu = now
        if imu_parts is not None:
            f, R, yaw = imu_parts
            self._yaw = yaw
            a_world = R @ f
            a_world[2] -= self._g
        else:
            a_world = self._u_applied

        # --- estimation
        if cfg.use_estimator:
            if dt > 0.0:
                # a finite (3,) array, dt > 0: checked above; recorded for fixes that arrive late
                if cfg.delayed_fixes:
                    self.delayed.predict(a_world, dt, now)
                else:
                    self.kf.predict_unchecked(a_world, dt)
            fused = False
            if fix is not None:
                fused = self._fuse(fix, now)
            p, v = self.kf.position, self.kf.velocity
        else:
            fused, p, v = self._direct(fix, now)
        if fused:
            self._t_fix = now
        fix_age = now - self._t_fix
        moving = mref.active
        stale = moving and mref.age(now) > cfg.prediction.timeout_s
        if fix_age <= cfg.fix_timeout_s:
            regime = Regime.TRACKING
            self._braking = False
        elif fix_age <= cfg.dropout_limit_s and not self._braking:
            regime = Regime.PREDICTING
        else:
            regime = Regime.BRAKING
        if stale:
            regime = Regime.BRAKING
        p_ref = v_ref = None
        heading = None
        if moving:
            p_ref, v_ref, heading = mref.reference(now)

        # --- Eq. (8) with the input applied over the interval the IMU sample measures
        if imu_parts is not None and dt > 0.0:
            # the sample was checked in _imu
            omega = self.disturbance.update_unchecked(imu_parts[0], imu_parts[1], self._u_applied, dt)
        else:
            omega = self.disturbance.omega

        # --- MPC (or the baseline, or the braking law) and attitude mapping
        control: ControlResult | None = None
        shrink = 0.0
        predictor = None
        n_rows = n_rec = 0
        if neighbours is not None:
            if cfg.separation is None:
                raise ValueError("neighbours need ControllerConfig.separation (the MPC's room for rows)")
            neighbours = [nb for nb in neighbours if nb.vehicle != self.vehicle_id]
        if regime is not Regime.BRAKING:
            if self._was_safe:  # the stored plan and warm start are stale
                self.mpc.reset()
                self._was_safe = False
            # the integral is frozen while the fixes are gated (the estimate runs on the IMU alone)
            # (the filter's and the robot's finite estimates: the builder's unchecked path)
            x = self.builder.update_unchecked(p, v, 0.0 if self._gated else dt, p_ref, v_ref)
            if self._baseline is not None:
                u = self._baseline.acceleration(p if p_ref is None else p - p_ref + cfg.mpc.reference,
                                                v if v_ref is None else v - v_ref)
            else:
                tighten = None
                if regime is Regime.PREDICTING and cfg.use_estimator and cfg.tighten_k > 0.0:
                    normals = self._normals if heading is None else self._normals @ rotation_z(heading).T
                    tighten = cfg.tighten_k * self.kf.position_std_along(normals)
                    shrink = float(np.max(tighten / self._normal_len))
                w: Any = omega if cfg.disturbance != "none" else None
                # offset-free: the input cost and input barrier centred on the steady-state input −d̂
                u_ref = -self.disturbance.acceleration if cfg.disturbance == "offset_free" else None
                if heading is None:
                    rows, rb, n_rows, n_rec = self._separating_rows(now, neighbours or (), cfg.mpc.reference)
                    control = self.mpc.control(x, w, dt, tighten, u_ref=u_ref, extra_rows=rows, extra_b=rb)
                else:
                    pred = mref.prediction(now)
                    predictor = mref.predictor_used
                    # ω_i = −B_d a_ref,i (+ the Eq. (8) estimate, held over the horizon)
                    np.matmul(pred.accelerations, self._Bd_T, out=self._w_stages)
                    np.negative(self._w_stages, out=self._w_stages)
                    if w is not None:
                        self._w_stages += w
                    if cfg.prediction.input_target:  # following the robot costs no input
                        np.copyto(self._u_stages, pred.accelerations)
                        if u_ref is not None:
                            self._u_stages += u_ref
                        u_ref = self._u_stages
                    rows = rb = None
                    if cfg.separation is not None:  # the rows against the moving reference's stage positions
                        r_stages = self._stage_references(p_ref, v_ref, pred.accelerations)
                        rows, rb, n_rows, n_rec = self._separating_rows(now, neighbours or (), r_stages)
                    control = self.mpc.control(x, self._w_stages, dt, tighten, heading=pred.headings,
                                                u_ref=u_ref, extra_rows=rows, extra_b=rb)
                u = control.u
                if regime is Regime.PREDICTING and control.solve.status is SolveStatus.INFEASIBLE:
                    regime = Regime.BRAKING  # the shrunken field of view can no longer hold the vehicle
                    self._braking = True
        else:
            # the integral frozen while the estimate is not trusted
            x = self.builder.update_unchecked(p, v, 0.0, p_ref, v_ref)
        if regime is Regime.BRAKING:
            self._braking = True
            self._was_safe = True
            u = -v / cfg.brake_time_constant_s
            if cfg.disturbance != "none":  # a steady disturbance would leave v = τ·d
                u -= self.disturbance.acceleration
            u = np.clip(u, cfg.mpc.u_min, cfg.mpc.u_max)
        if control is not None and not control.fallback and (p_ref is None or cfg.separation is not None):
            # the plan to share: the estimate now, then the stages (world positions: e + the reference, fixed
            # or the moving reference's stage positions)
            self._plan_time = now
            self._plan[0] = p
            np.add(control.solve.states[:, POS], cfg.mpc.reference if p_ref is None else self._r_stages,
                   out=self._plan[1:])
        command = acceleration_to_attitude(u, cfg.yaw_des, self._yaw, cfg.limits)
        # the net acceleration the command realises (= u unless saturated): u_{k−1} of the next Eq. (8)
        # (the command is finite: acceleration_to_attitude checked u)
        self._u_applied = attitude_to_acceleration_unchecked(command.roll, command.pitch, self._yaw, command.thrust_acc, self._g)
        return ControllerOutput(
            time=now,
            command=command,
            u=u,
            control=control,
            position_estimate=p,
            velocity_estimate=v,
            state=x,
            disturbance=omega,
            fix_age_s=fix_age,
            safe_mode=regime is Regime.BRAKING,
            fix_gated=self._gated,
            imu_silent=now - self._t_imu > cfg.gates.imu_timeout_s,
            regime=regime,
            tightening_m=shrink,
            reference_position=p_ref,
            reference_velocity=v_ref,
            camera_heading=heading,
            predictor=predictor,
            robot_stale=stale,
            separation_rows=n_rows,
            separation_recovering=n_rec,
        )

    # ------------------------------------------------------------------ helpers
    def _fuse(self, fix: PositionFix, now: float) -> bool:
        """Time gate, innovation gate, Kalman update and re-acquisition of one fix; whether it was fused."""
        gate = self.fix_gate
        stamp = float(fix.time)
        if not math.isfinite(stamp) or gate.check_time(stamp, now) is not None:
            self._gated = gate.config.enabled
            return False
        kf = self.kf
        before, gated_before = kf.rejected, kf.gated
        if self.config.delayed_fixes:  # at its capture time (docs/vision.md, "Delayed fixes")
            fused = self.delayed.update(fix.position, fix.covariance, gate.threshold, stamp)
        else:
            fused = kf.update(fix.position, fix.covariance, gate.threshold)
        self.fix_rejected += kf.rejected - before
        if fused:
            gate.passed(stamp)
            self._gated = False
            return True
        if kf.gated == gated_before:  # non-finite, skipped (kalman.skip_invalid)
            return False
        self._gated = True
        R0 = kf.config.position_std**2 * np.eye(3)
        R = R0 if fix.covariance is None else np.asarray(fix.covariance, dtype=float)
        found = gate.innovation_refused(stamp, now, np.asarray(fix.position, dtype=float), float(np.trace(R)) / 3.0)
        if found is None:
            return False
        # persistent refusals that agree with each other: the fixes, not the prediction, are right (EKF2's
        # reset to GNSS); position and velocity from the fit of the refused fixes, inflated: R + σ² I
        kf.reacquire(found.position, R + R0, gate.config.reacquire_velocity_std, found.velocity)
        self.delayed.mark(now)
        gate.passed(stamp)
        self._gated = False
        return True

    def _imu(self, imu: ImuReading | None) -> tuple[F, F, float] | None:
        """``(specific_force, C_gb, yaw)`` of a usable IMU sample, else None."""
        if imu is None:
            return None
        f = vector("imu.specific_force", imu.specific_force, 3, finite=False)
        att = vector("imu.attitude", imu.attitude, 3, finite=False)
        if not (np.isfinite(f).all() and np.isfinite(att).all()):
            if self.config.kalman.skip_invalid:
                self.imu_rejected += 1
                return None
            raise ValueError(
                f"imu must be finite, got specific_force={f.tolist()!r}, attitude={att.tolist()!r}"
            )
        w = np.asarray(imu.angular_rate, dtype=float).reshape(-1)
        if w.shape != (3,) or not np.isfinite(w).all():
            w = np.zeros(3)  # the rate is not used downstream; the gate judges the rest
        if self.imu_gate.check(float(imu.time), f, w, att) is not None:
            return None
        roll, pitch, yaw = att.tolist()
        return f, rotation_zyx_unchecked(roll, pitch, yaw), yaw

    def _direct(self, fix: PositionFix | None, now: float) -> tuple[bool, F, F]:
        """``use_estimator=False``: position = fix, velocity = difference quotient of the fixes."""
        if fix is not None:
            z = vector("fix.position", fix.position, 3, finite=False)
            stamp = finite_scalar("fix.time", fix.time)
            if np.all(np.isfinite(z)):
                if self._fix_stamp is not None and stamp > self._fix_stamp:
                    self._v_direct = (z - self._p_fix) / (stamp - self._fix_stamp)
                self._fix_stamp = stamp
                self._p_fix = z.copy()
                return True, z.copy(), self._v_direct.copy()
            if not self.config.kalman.skip_invalid:
                raise ValueError(f"fix.position must be finite, got {z.tolist()!r}")
            self.fix_rejected += 1
        # no fix: extrapolate the last fix with the last velocity
        t_fix = now if self._t_fix is None else self._t_fix  # step() sets it before calling this
        p = self._p_fix + (now - t_fix) * self._v_direct
        return False, p, self._v_direct.copy()

