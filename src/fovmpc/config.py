"""Configuration: frozen dataclasses, validated on construction.

Every invalid value raises :class:`ValueError` whose message names the field and the value, so that
``dataclasses.replace`` validates again and a bad TOML file fails with a message a user can act on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import boolean, finite_scalar, from_mapping, nonneg, positive, positive_int, spd, vector

__all__ = [
    "DEFAULT_Q_DIAG",
    "DEFAULT_R_DIAG",
    "PAPER_Q_DIAG",
    "CameraIntrinsics",
    "FieldOfView",
    "MPCConfig",
    "config_from_mapping",
    "distort_normalized",
    "undistort_normalized",
]

#: Default state weight per axis ``[e, v, I]``: the flight weights, chosen from a sweep on RotorPy
#: (docs/flying.md §5: a stiff position weight returns sooner after a push, a small integral weight stops
#: the integral wound up during it from overshooting).
DEFAULT_Q_DIAG: tuple[float, float, float] = (20.0, 4.0, 0.01)
#: The paper's state weight per axis, "small compared to μ" (:meth:`MPCConfig.paper`; docs/design.md §1).
PAPER_Q_DIAG: tuple[float, float, float] = (1.0, 1.0, 0.1)
#: Default input weight per axis (the paper's and the flight default).
DEFAULT_R_DIAG: float = 1.0


@runtime_checkable
class CameraIntrinsics(Protocol):
    """What :meth:`FieldOfView.from_camera` reads from a camera: plain numbers, so this layer needs no
    vision code (:class:`fovmpc.vision.camera.Camera` has these attributes).

    ``fx, fy, cx, cy`` in px (pixel centres at integer coordinates, OpenCV's convention); ``width,
    height`` in px; ``distortion`` OpenCV's coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...]


def _coefficients(coeffs: Any) -> NDArray[np.float64]:
    """OpenCV's 4, 5 or 8 distortion coefficients as 8 (k1, k2, p1, p2, k3, k4, k5, k6)."""
    c = np.asarray(coeffs, dtype=float).ravel()
    if c.size not in (0, 4, 5, 8) or not np.isfinite(c).all():
        raise ValueError(f"distortion must be 0, 4, 5 or 8 finite coefficients, got {np.asarray(coeffs).tolist()!r}")
    out = np.zeros(8)
    out[: c.size] = c
    return out


def distort_normalized(xy: ArrayLike, coeffs: Any) -> NDArray[np.float64]:
    """OpenCV's lens model (plumb_bob / rational) on ideal normalized coordinates.

    Parameters
    ----------
    xy : array_like, shape (n, 2)
        Ideal normalized image coordinates ``(X/Z, Y/Z)``.
    coeffs : array_like, shape (0,), (4,), (5,) or (8,)
        ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``.

    Returns
    -------
    ndarray, shape (n, 2)
        Distorted normalized coordinates (pixels are ``fx·x + cx``, ``fy·y + cy``).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = _coefficients(coeffs)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    x, y = p[:, 0], p[:, 1]
    r2 = x * x + y * y
    radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def undistort_normalized(xy_distorted: ArrayLike, coeffs: Any, iterations: int = 200) -> NDArray[np.float64]:
    """The inverse of :func:`distort_normalized` by OpenCV's fixed-point iteration (``cv2.undistortPoints``).

    Parameters
    ----------
    xy_distorted : array_like, shape (n, 2)
        Distorted normalized coordinates.
    coeffs : array_like
        As :func:`distort_normalized`.
    iterations : int, optional
        Upper bound on the iterations; it stops once distorting the result reproduces the input to 1e-12.

    Returns
    -------
    ndarray, shape (n, 2)

    Raises
    ------
    ValueError
        The iteration did not converge (the lens model folds over inside the region asked for).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = _coefficients(coeffs)
    target = np.asarray(xy_distorted, dtype=float).reshape(-1, 2)
    p = target.copy()
    for _ in range(int(iterations)):
        x, y = p[:, 0], p[:, 1]
        r2 = x * x + y * y
        radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        p = np.stack([(target[:, 0] - dx) / radial, (target[:, 1] - dy) / radial], axis=1)
        if np.abs(distort_normalized(p, (k1, k2, p1, p2, k3, k4, k5, k6)) - target).max() < 1e-12:
            return p
    raise ValueError(
        "distortion: the lens model cannot be inverted over the image (the undistortion did not converge; "
        f"coefficients {[float(c) for c in (k1, k2, p1, p2, k3, k4, k5, k6)]})"
    )


@dataclass(frozen=True)
class FieldOfView:
    """The camera's effective sensing area, Eq. (3): an inverted pyramid cut at two heights.

    ``|x| ≤ z·tan_half_x``, ``|y| ≤ z·tan_half_y``, ``z_min ≤ z ≤ z_max`` in the camera frame
    (origin on the ground robot's camera, z up, metres).

    Parameters
    ----------
    tan_half_x, tan_half_y : float
        ``tan(φ_camera/2)``, ``tan(ψ_camera/2)``; positive.
    z_min, z_max : float
        Height band in m, ``0 ≤ z_min < z_max``.
    """

    tan_half_x: float = 0.2
    tan_half_y: float = 0.2
    z_min: float = 16.0
    z_max: float = 19.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "tan_half_x", positive("FieldOfView.tan_half_x", self.tan_half_x))
        object.__setattr__(self, "tan_half_y", positive("FieldOfView.tan_half_y", self.tan_half_y))
        object.__setattr__(self, "z_min", nonneg("FieldOfView.z_min", self.z_min, unit="m"))
        object.__setattr__(self, "z_max", finite_scalar("FieldOfView.z_max", self.z_max))
        if self.z_min >= self.z_max:
            raise ValueError(
                f"FieldOfView.z_min must be below z_max, got z_min={self.z_min!r}, z_max={self.z_max!r}"
            )

    @classmethod
    def from_camera(
        cls,
        camera: CameraIntrinsics,
        vehicle_radius: float,
        margin_px: float = 10.0,
        z_min: float = 16.0,
        z_max: float = 19.0,
    ) -> FieldOfView:
        """The pyramid in which the whole vehicle stays in the image with a margin (the paper chose it by hand).

        The margin box is the image shrunk by ``margin_px`` on each side; its border is undistorted
        (:func:`undistort_normalized`) into ideal normalized coordinates, and the largest centred rectangle
        ``[−a, a] × [−b, b]`` inside it is taken (half-widths from the nearest border point on each axis,
        then shrunk until its distorted border lies in the box: this handles barrel and pincushion lenses
        and an off-centre principal point). A vehicle of radius ``r`` centred at ``|x| ≤ z·t_x`` stays inside
        while ``t_x + r/z ≤ a``; the tightest height is ``z_min``, so ``t_x = a − r/z_min`` (and ``t_y``
        likewise). The vehicle is treated as a disc at its centre's height (its tilt and thickness are
        left to the margin).

        Parameters
        ----------
        camera : CameraIntrinsics
            Anything with ``fx, fy, cx, cy, width, height, distortion`` (e.g.
            :class:`fovmpc.vision.camera.Camera`).
        vehicle_radius : float
            m, ``≥ 0``: the vehicle's radius seen from below (rotor tips).
        margin_px : float, optional
            px, ``≥ 0``: the margin kept free at the image border.
        z_min, z_max : float, optional
            m, the height band (``z_max`` is not derived here: the detection map shows where it lies).

        Raises
        ------
        ValueError
            A camera attribute is missing or not a number, the margin leaves no image, or the vehicle does
            not fit at ``z_min``.
        """
        vals = {}
        for name in ("fx", "fy", "cx", "cy", "width", "height"):
            if not hasattr(camera, name):
                raise ValueError(f"FieldOfView.from_camera: camera has no attribute {name!r}")
            vals[name] = finite_scalar(f"FieldOfView.from_camera: camera.{name}", getattr(camera, name))
        fx = positive("FieldOfView.from_camera: camera.fx", vals["fx"])
        fy = positive("FieldOfView.from_camera: camera.fy", vals["fy"])
        coeffs = _coefficients(getattr(camera, "distortion", ()))
        r = nonneg("FieldOfView.from_camera: vehicle_radius", vehicle_radius, unit="m")
        m = nonneg("FieldOfView.from_camera: margin_px", margin_px, unit="px")
        zlo = positive("FieldOfView.from_camera: z_min", z_min)
        u0, u1 = -0.5 + m, vals["width"] - 0.5 - m
        v0, v1 = -0.5 + m, vals["height"] - 0.5 - m
        if not (u0 < vals["cx"] < u1 and v0 < vals["cy"] < v1):
            raise ValueError(
                f"FieldOfView.from_camera: margin_px={margin_px!r} leaves no image around the principal point "
                f"({vals['cx']}, {vals['cy']}) of a {vals['width']:g}×{vals['height']:g} image"
            )
        n = 257
        s = np.linspace(0.0, 1.0, n)

        def border(a0: float, a1: float, b0: float, b1: float) -> NDArray[np.float64]:
            # the four edges of a box, n points each: left, right, top, bottom
            return np.concatenate([
                np.stack([np.full(n, a0), b0 + (b1 - b0) * s], 1),
                np.stack([np.full(n, a1), b0 + (b1 - b0) * s], 1),
                np.stack([a0 + (a1 - a0) * s, np.full(n, b0)], 1),
                np.stack([a0 + (a1 - a0) * s, np.full(n, b1)], 1),
            ])

        box = border((u0 - vals["cx"]) / fx, (u1 - vals["cx"]) / fx, (v0 - vals["cy"]) / fy, (v1 - vals["cy"]) / fy)
        ideal = undistort_normalized(box, coeffs)
        a = min(-ideal[:n, 0].max(), ideal[n : 2 * n, 0].min())
        b = min(-ideal[2 * n : 3 * n, 1].max(), ideal[3 * n :, 1].min())
        if not (a > 0.0 and b > 0.0):
            raise ValueError("FieldOfView.from_camera: the undistorted image does not contain the optical axis")

        def fits(scale: float) -> bool:
            d = distort_normalized(border(-scale * a, scale * a, -scale * b, scale * b), coeffs)
            u, v = fx * d[:, 0] + vals["cx"], fy * d[:, 1] + vals["cy"]
            tol = 1e-9
            return bool(((u >= u0 - tol) & (u <= u1 + tol) & (v >= v0 - tol) & (v <= v1 + tol)).all())

        lo, hi = 0.0, 1.0
        if not fits(1.0):
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if fits(mid) else (lo, mid)
            a, b = lo * a, lo * b
        tx, ty = a - r / zlo, b - r / zlo
        if tx <= 0.0 or ty <= 0.0:
            raise ValueError(
                f"FieldOfView.from_camera: a vehicle of radius {r} m does not fit in the image at z_min={z_min!r} m "
                f"(half-widths tan {a:.4g} × {b:.4g}, margin {margin_px} px)"
            )
        return cls(tan_half_x=float(tx), tan_half_y=float(ty), z_min=zlo, z_max=z_max)

    def halfspaces(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Rows ``a_j·p ≤ c_j`` in position coordinates: ``(a, c)`` of shapes (6, 3) and (6,).

        Row order as Eq. (3): ``x``, ``−x``, ``y``, ``−y``, ``z ≤ z_max``, ``−z ≤ −z_min``.
        """
        tx, ty = self.tan_half_x, self.tan_half_y
        a = np.array(
            [
                [1.0, 0.0, -tx],
                [-1.0, 0.0, -tx],
                [0.0, 1.0, -ty],
                [0.0, -1.0, -ty],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
            ]
        )
        c = np.array([0.0, 0.0, 0.0, 0.0, self.z_max, -self.z_min])
        return a, c

    def margin(self, position: ArrayLike) -> NDArray[np.float64] | float:
        """Signed distance in m from ``position`` (…, 3) to the boundary: positive inside.

        Inside, this is the exact Euclidean distance to the nearest face; outside, it is minus the
        largest distance to a violated face's plane (a lower bound on the true distance's size).
        """
        p = np.asarray(position, dtype=float)
        a, c = self.halfspaces()
        dist = (c - p @ a.T) / np.linalg.norm(a, axis=1)
        out = dist.min(axis=-1)
        return float(out) if np.ndim(out) == 0 else out

    def contains(self, position: ArrayLike) -> bool | NDArray[np.bool_]:
        """Whether ``position`` (…, 3) is strictly inside."""
        m = self.margin(position)
        return bool(m > 0.0) if np.ndim(m) == 0 else m > 0.0


MAX_DT_S = 10.0
"""s, the longest model step :class:`MPCConfig` accepts."""
MAX_HORIZON = 1000
"""The longest horizon :class:`MPCConfig` accepts (its buffers grow linearly with it)."""
MAX_MU = 1e6
"""The largest barrier weight :class:`MPCConfig` accepts (beyond it the Newton systems cannot be solved
to the tolerance in double precision)."""
MIN_INPUT_WIDTH = 1e-3
"""m/s², the narrowest input box per axis :class:`MPCConfig` accepts (a box of 1e-12 m/s² never solves)."""


@dataclass(frozen=True, eq=False)
class MPCConfig:
    """Settings of the barrier MPC. The defaults fly: Table I's horizon, step, barrier weights, field of view
    and input box, with the recentred barrier and the flight weights ``Q`` the project measured best
    (docs/flying.md). :meth:`paper` is the paper's problem exactly (Table I and Eq. (5): its barrier and the
    documented ``Q``, ``R``).

    Parameters
    ----------
    dt : float
        Model step ``dT`` in s.
    horizon : int
        Prediction horizon ``N`` (steps).
    Q : array_like, shape (9, 9) or (9,)
        State weight, symmetric positive definite (a vector means a diagonal). Default
        ``diag(20, 4, 0.01)`` per axis ``[e, v, I]`` (:data:`DEFAULT_Q_DIAG`; :meth:`paper`:
        ``diag(1, 1, 0.1)``).
    R : array_like, shape (3, 3) or (3,)
        Input weight, symmetric positive definite. Default ``I``.
    mu_x, mu_u : float
        Barrier weights of Eq. (7a) and (7b).
    fov : FieldOfView
        Field of view of Eq. (3).
    reference : array_like, shape (3,)
        Hover reference in m, strictly inside ``fov``.
    u_min, u_max : array_like, shape (3,)
        Input bounds in m/s², ``u_min < u_max`` elementwise.
    tol : float
        Stop when ``‖ρ‖₂ ≤ tol``; ``0`` gives the fixed-iteration mode (exactly ``max_iter`` Newton steps).
    max_iter : int
        Newton iteration cap per solve.
    line_search : {"feasible", "paper"}
        ``"feasible"``: backtrack into the strict interior first, then on the residual (Wang & Boyd);
        ``"paper"``: Algorithm 1 to the letter (residual only, NaN outside the barrier's domain).
    restart : bool
        The paper's restart mechanism in :meth:`BarrierMPC.control`.
    alpha, beta : float
        Backtracking parameters, ``0 < alpha < 0.5``, ``0 < beta < 1``.
    max_backtrack : int
        Cap on backtracking halvings per Newton step.
    recovery : {"phase1", "plan"}
        What :meth:`BarrierMPC.control` applies when phase I proves that no strictly feasible
        trajectory exists (e.g. the vehicle is outside the field of view or about to leave it):
        ``"phase1"`` the first input of the trajectory whose worst violation is smallest (it steers
        back); ``"plan"`` the paper's restart fallback (the last good plan, or hover). Only the
        ``"feasible"`` line search runs phase I.
    barrier : {"recentred", "paper"}
        ``"paper"``: the log barriers of Eq. (7) as they are; their analytic centre is not the
        reference, so the optimum sits between the two (the hover settles above the reference and the
        error integral winds up). ``"recentred"`` (Wills & Heath, Automatica 2004): each barrier is
        replaced by ``B(x) − B(x_r) − ∇B(x_r)ᵀ(x − x_r)`` at the reference (error 0, input 0), still
        convex and the same barrier near a face, but zero with zero gradient at the reference, which is
        then the unconstrained optimum. Only the gradient gains a constant term.
    shift : {"time", "stage"}
        How :meth:`BarrierMPC.control` advances the warm start and, after a failed solve, the stored
        plan: ``"time"`` by the time elapsed since the previous call (its ``elapsed``; a fraction of a
        stage, interpolated); ``"stage"`` by one stage per call whatever the time (the paper's
        mechanism, which assumes one call per ``dt``). Identical when calls come every ``dt``.
    warm_start : {"lqr", "sensitivity"}
        How :meth:`BarrierMPC.control` tracks the shifted previous plan from the new state (feasible
        line search only; ``"paper"`` uses the plan as it is): ``"lqr"`` with the fixed LQR gain of the
        weights (the default: the shipped reproduction and RotorPy runs keep their exact numbers),
        ``"sensitivity"`` with the last good solve's Riccati gains, shifted with its plan (the
        first-order change of the optimum with the state: fewer Newton iterations, measured in
        docs/performance.md; opt-in).
    phase1 : {"ipm", "highs"}
        How phase I's linear program (the most interior trajectory, or the least violating one) is
        solved: ``"ipm"`` by the compiled interior point method of :mod:`fovmpc.solver.lp` (no
        allocation; at N = 10 about 1/50 of HiGHS's time, but O(N³): slower than HiGHS from N ≈ 60),
        ``"highs"`` by SciPy's HiGHS (milliseconds, mostly wrapper). The LP's optimum is the same; where
        it is not unique the plans differ (HiGHS returns a vertex, the interior point method a point in
        the middle of the optimal face). Measured in docs/performance.md.
    phase1_warm : bool
        With ``phase1 = "ipm"``: start each phase-I LP from the last one's stored iterate (shifted by one
        stage like the plan, pushed into the interior), falling back to the cold start when it does not
        converge; fewer interior point iterations on consecutive recoveries (docs/performance.md). The
        same t* to the LP's tolerance, but where the optimum is not unique the recovery plan may be
        another point of the optimal face, so it is opt-in (the shipped runs keep their numbers).
    """

    #: ``preset = NAME`` in a table (:func:`fovmpc.checks.from_mapping`): the classmethod that builds it.
    PRESETS: ClassVar[dict[str, str]] = {"paper": "paper"}

    dt: float = 0.1
    horizon: int = 10
    Q: Any = field(default_factory=lambda: np.diag(np.tile(DEFAULT_Q_DIAG, 3)))
    R: Any = field(default_factory=lambda: DEFAULT_R_DIAG * np.eye(3))
    mu_x: float = 10.0
    mu_u: float = 0.6
    fov: FieldOfView = field(default_factory=FieldOfView)
    reference: Any = (0.0, 0.0, 17.0)
    u_min: Any = (-5.0, -5.0, -5.0)
    u_max: Any = (5.0, 5.0, 7.0)
    tol: float = 1e-8
    max_iter: int = 50
    line_search: Literal["feasible", "paper"] = "feasible"
    restart: bool = True
    alpha: float = 0.01
    beta: float = 0.5
    max_backtrack: int = 60
    recovery: Literal["phase1", "plan"] = "phase1"
    barrier: Literal["recentred", "paper"] = "recentred"
    shift: Literal["time", "stage"] = "time"
    warm_start: Literal["lqr", "sensitivity"] = "lqr"
    phase1: Literal["ipm", "highs"] = "ipm"
    phase1_warm: bool = False

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "dt", positive("MPCConfig.dt", self.dt))
        if self.dt > MAX_DT_S:
            raise ValueError(f"MPCConfig.dt must be at most {MAX_DT_S:g} s, got {self.dt!r}")
        s(self, "horizon", positive_int("MPCConfig.horizon", self.horizon))
        if self.horizon > MAX_HORIZON:
            raise ValueError(f"MPCConfig.horizon must be at most {MAX_HORIZON}, got {self.horizon!r}")
        s(self, "Q", spd("MPCConfig.Q", self.Q, 9))
        s(self, "R", spd("MPCConfig.R", self.R, 3))
        s(self, "mu_x", positive("MPCConfig.mu_x", self.mu_x))
        s(self, "mu_u", positive("MPCConfig.mu_u", self.mu_u))
        for name in ("mu_x", "mu_u"):
            if getattr(self, name) > MAX_MU:
                raise ValueError(f"MPCConfig.{name} must be at most {MAX_MU:g}, got {getattr(self, name)!r}")
        if isinstance(self.fov, Mapping):
            s(self, "fov", from_mapping(FieldOfView, self.fov, "MPCConfig.fov"))
        if not isinstance(self.fov, FieldOfView):
            raise ValueError(f"MPCConfig.fov must be a FieldOfView, got {self.fov!r}")
        s(self, "reference", vector("MPCConfig.reference", self.reference, 3))
        s(self, "u_min", vector("MPCConfig.u_min", self.u_min, 3))
        s(self, "u_max", vector("MPCConfig.u_max", self.u_max, 3))
        if np.any(self.u_max - self.u_min < MIN_INPUT_WIDTH):
            raise ValueError(
                f"MPCConfig.u_min must be below u_max by at least {MIN_INPUT_WIDTH:g} m/s² on every axis, got "
                f"u_min={self.u_min.tolist()!r}, u_max={self.u_max.tolist()!r}"
            )
        if not self.fov.contains(self.reference):
            raise ValueError(
                f"MPCConfig.reference must be strictly inside the field of view, got {self.reference.tolist()!r} "
                f"(margin {self.fov.margin(self.reference):.3g} m)"
            )
        s(self, "tol", nonneg("MPCConfig.tol", self.tol))
        s(self, "max_iter", positive_int("MPCConfig.max_iter", self.max_iter))
        if self.line_search not in ("feasible", "paper"):
            raise ValueError(f"MPCConfig.line_search must be 'feasible' or 'paper', got {self.line_search!r}")
        s(self, "restart", boolean("MPCConfig.restart", self.restart))
        s(self, "phase1_warm", boolean("MPCConfig.phase1_warm", self.phase1_warm))
        alpha = finite_scalar("MPCConfig.alpha", self.alpha)
        if not 0.0 < alpha < 0.5:
            raise ValueError(f"MPCConfig.alpha must be in (0, 0.5), got {self.alpha!r}")
        beta = finite_scalar("MPCConfig.beta", self.beta)
        if not 0.0 < beta < 1.0:
            raise ValueError(f"MPCConfig.beta must be in (0, 1), got {self.beta!r}")
        s(self, "alpha", alpha)
        s(self, "beta", beta)
        s(self, "max_backtrack", positive_int("MPCConfig.max_backtrack", self.max_backtrack))
        if self.recovery not in ("phase1", "plan"):
            raise ValueError(f"MPCConfig.recovery must be 'phase1' or 'plan', got {self.recovery!r}")
        if self.barrier not in ("recentred", "paper"):
            raise ValueError(f"MPCConfig.barrier must be 'recentred' or 'paper', got {self.barrier!r}")
        if self.shift not in ("time", "stage"):
            raise ValueError(f"MPCConfig.shift must be 'time' or 'stage', got {self.shift!r}")
        if self.warm_start not in ("lqr", "sensitivity"):
            raise ValueError(f"MPCConfig.warm_start must be 'lqr' or 'sensitivity', got {self.warm_start!r}")
        if self.phase1 not in ("ipm", "highs"):
            raise ValueError(f"MPCConfig.phase1 must be 'ipm' or 'highs', got {self.phase1!r}")

    @classmethod
    def paper(cls, **overrides: Any) -> MPCConfig:
        """The paper's problem: Table I and the objective of Eq. (5) exactly.

        Table I (``dt = 0.1`` s, ``N = 10``, ``μ_x = 10``, ``μ_u = 0.6``, ``tan(φ/2) = tan(ψ/2) = 0.2``,
        ``u_x, u_y ∈ [−5, 5]``, ``u_z ∈ [−5, 7]`` m/s²), the log barriers of Eq. (7) as they are
        (``barrier = "paper"``, not the recentred one), and what the paper leaves open as docs/design.md §1
        fixes it: the height band ``z ∈ [16, 19]`` m, the hover reference ``(0, 0, 17)`` m, ``Q = diag(1, 1,
        0.1)`` per axis (:data:`PAPER_Q_DIAG`) and ``R = I``. The solver's own settings (line search, warm
        start, phase I) keep their defaults; ``overrides`` replace any field (``MPCConfig.paper(shift="stage")``).
        In a scenario file: ``[controller.mpc] preset = "paper"``.
        """
        base: dict[str, Any] = dict(
            dt=0.1,
            horizon=10,
            Q=np.diag(np.tile(PAPER_Q_DIAG, 3)),
            R=DEFAULT_R_DIAG * np.eye(3),
            mu_x=10.0,
            mu_u=0.6,
            fov=FieldOfView(tan_half_x=0.2, tan_half_y=0.2, z_min=16.0, z_max=19.0),
            reference=(0.0, 0.0, 17.0),
            u_min=(-5.0, -5.0, -5.0),
            u_max=(5.0, 5.0, 7.0),
            barrier="paper",
        )
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (lists and floats), suitable for JSON or TOML."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, FieldOfView):
                v = dataclasses.asdict(v)
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            out[f.name] = v
        return out


#: The same function as :func:`fovmpc.checks.from_mapping` (the name this module has always exported).
config_from_mapping = from_mapping
