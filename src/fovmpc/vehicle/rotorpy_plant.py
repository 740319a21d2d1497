"""RotorPy's AscTec Hummingbird as a :class:`~fovmpc.vehicle.base.Plant` (optional: ``pip install fovmpc[rotorpy]``).

RotorPy (3.0.0) simulates the rigid body, the four motors (first-order lag, speed limits) and the
aerodynamics (parasitic drag, rotor H-force, translational lift) of a multirotor. This adapter drives its
``Multirotor`` model with a hand-written loop over ``Multirotor.step(state, control, h)`` at an internal
physics step ``h`` (default 5 ms, i.e. a 200 Hz inner loop; the paper's ran at 1 kHz; integrated by
``solve_ivp``, default RK23), through the
``cmd_ctatt`` control abstraction: collective thrust in N and attitude quaternion ``[i, j, k, w]``, tracked by
RotorPy's attitude PD loop (``kp_att``, ``kd_att`` of the parameter set) and motor allocation.

Frames
------
RotorPy's world frame is z up with gravity ``[0, 0, −m g]`` and its quaternion maps body → world, like
``C_gb`` here; its body z axis is the thrust axis. Both horizontal frames are arbitrary, so the camera
frame (origin on the ground robot's camera, z up, hover at (0, 0, 17) m) is used as RotorPy's world frame
unchanged. Ground contact is off (``enable_ground=False``): the camera plane ``z = 0`` is not a floor.

Inner loop
----------
Per physics step ``h`` the command is turned into ``cmd_thrust = m · thrust_acc`` and
``cmd_q = quat(C_gb(φ_des, θ_des, ψ_cmd))`` where the commanded yaw ``ψ_cmd`` integrates the yaw-rate
command (``ψ_cmd ← ψ_cmd + ψ̇_des h``), as the Hummingbird's own inner loop turns a yaw-rate set-point into
a heading. The wind of the wind model and the acceleration disturbance are sampled at each physics step's
midpoint; the wind enters RotorPy's state (``state['wind']``, used for the airspeed ``v − wind``), the
acceleration disturbance and an external force per unit mass (a push, :meth:`RotorPyPlant.set_external`) are
added to the velocity after each physics step (operator splitting, first order in ``h``).

Nothing here depends on the field of view: the vehicle may fly anywhere (no termination, no world bounds).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..checks import boolean, finite_scalar, positive, returned, vector
from ..lazy import optional_import
from .attitude import rotation_zyx, wrap_angle
from .base import AttitudeCommand, F, VehicleState
from .linear_plant import command_array

if TYPE_CHECKING:
    from .disturbances import AccelerationModel, WindModel

__all__ = ["INITIAL_STEPS", "METHODS", "RotorPyPlant", "hummingbird_params"]

#: ``solve_ivp``'s explicit Runge–Kutta methods a physics step may use.
METHODS = ("RK23", "RK45", "DOP853")
#: How a physics step's first trial step is chosen: the whole step, or ``solve_ivp``'s own estimate.
INITIAL_STEPS = ("physics", "auto")

def _import_rotorpy() -> tuple[Any, dict[str, Any]]:
    """``(Multirotor, hummingbird quad_params)``, imported on first use (RotorPy is optional:
    :class:`~fovmpc.lazy.MissingExtra` naming the ``rotorpy`` extra when it is not installed)."""
    params = optional_import("rotorpy.vehicles.hummingbird_params", "rotorpy", "RotorPyPlant")
    multirotor = optional_import("rotorpy.vehicles.multirotor", "rotorpy", "RotorPyPlant")
    return multirotor.Multirotor, params.quad_params


def hummingbird_params() -> dict[str, Any]:
    """A deep copy of RotorPy's AscTec Hummingbird parameter set (``rotorpy.vehicles.hummingbird_params``).

    Returns
    -------
    dict
        Mass 0.5 kg, inertia, rotor geometry, drag coefficients, motor and attitude-loop gains (units in
        RotorPy's parameter file).
    """
    return copy.deepcopy(_import_rotorpy()[1])


class RotorPyPlant:
    """RotorPy ``Multirotor`` (Hummingbird, aerodynamics on) driven through ``cmd_ctatt``.

    Parameters
    ----------
    wind : WindModel, optional
        ``wind(t) -> (3,)`` m/s in the camera frame, fed into RotorPy's state. None: still air.
    disturbance : AccelerationModel, optional
        ``acceleration(t) -> (3,)`` m/s², an external force per unit mass (e.g. a
        :class:`~fovmpc.vehicle.disturbances.ForcePulse`). None: none.
    physics_dt : float
        Internal physics (inner-loop) step in s, positive; each :meth:`step` of length ``dt`` is split into
        ``max(1, round(dt / physics_dt))`` equal sub-steps.
    aero : bool
        RotorPy's aerodynamic wrenches (parasitic drag, rotor drag, translational lift).
    params : mapping, optional
        Overrides of the Hummingbird parameters (RotorPy's keys and units, e.g. ``{"mass": 0.55}``).
    method : {"RK23", "RK45", "DOP853"}
        ``solve_ivp``'s explicit Runge–Kutta method for each physics step (RotorPy's own default is
        ``"RK45"``). Default ``"RK23"``: 4 evaluations of RotorPy's dynamics per 5 ms step instead of 7, with
        the same error control (``rtol`` 1e-3, ``atol`` 1e-6); measured in docs/rotorpy.md ("Physics step").
    integrator_kwargs : mapping, optional
        Further keyword arguments of ``scipy.integrate.solve_ivp`` (``rtol``, ``atol``, ``max_step``, …);
        a ``method`` here wins over ``method``.
    initial_step : {"physics", "auto"}
        ``"physics"`` (default): each physics step's integration first tries the whole step ``h``
        (``first_step=h``; RK45's error control still shortens it when its tolerance asks), unless
        ``integrator_kwargs`` sets ``first_step``; ``"auto"``: ``solve_ivp`` estimates a first step from the
        dynamics, which costs one more evaluation of them per physics step (RotorPy's own call).

    Notes
    -----
    ``state().acceleration`` is the mean net inertial acceleration over the last :meth:`step`,
    ``(v(t + dt) − v(t)) / dt`` (an external force of :meth:`set_external` enters it; a kinematic push, applied
    between steps, does not), so an IMU model reads
    the specific force the vehicle really felt, drag and motor lag included.
    """

    def __init__(
        self,
        wind: WindModel | None = None,
        disturbance: AccelerationModel | None = None,
        physics_dt: float = 0.005,
        aero: bool = True,
        params: Mapping[str, Any] | None = None,
        integrator_kwargs: Mapping[str, Any] | None = None,
        initial_step: str = "physics",
        method: str = "RK23",
    ) -> None:
        Multirotor, base_params = _import_rotorpy()
        if wind is not None and not callable(getattr(wind, "wind", None)):
            raise ValueError(f"RotorPyPlant.wind must have a wind(t) method, got {wind!r}")
        if disturbance is not None and not callable(getattr(disturbance, "acceleration", None)):
            raise ValueError(f"RotorPyPlant.disturbance must have an acceleration(t) method, got {disturbance!r}")
        qp = copy.deepcopy(base_params)
        if params is not None:
            if not isinstance(params, Mapping):
                raise ValueError(f"RotorPyPlant.params must be a mapping, got {params!r}")
            unknown = sorted(set(params) - set(qp))
            if unknown:
                raise ValueError(f"RotorPyPlant.params: unknown key(s) {', '.join(map(repr, unknown))}")
            qp.update(copy.deepcopy(dict(params)))
        self._wind_model = wind
        self._disturbance = disturbance
        self._physics_dt = positive("RotorPyPlant.physics_dt", physics_dt)
        self._params = qp
        self._mass = positive("RotorPyPlant.params['mass']", qp["mass"])
        if initial_step not in INITIAL_STEPS:
            raise ValueError(f"RotorPyPlant.initial_step must be {' or '.join(map(repr, INITIAL_STEPS))}, "
                             f"got {initial_step!r}")
        if integrator_kwargs is not None and not isinstance(integrator_kwargs, Mapping):
            raise ValueError(f"RotorPyPlant.integrator_kwargs must be a mapping, got {integrator_kwargs!r}")
        if method not in METHODS:
            raise ValueError(f"RotorPyPlant.method must be one of {', '.join(map(repr, METHODS))}, got {method!r}")
        kwargs = {"method": method, **(dict(integrator_kwargs) if integrator_kwargs is not None else {})}
        # the first trial step is set per step() to that step's h (RotorPy keeps the dict and unpacks it)
        self._whole_step = initial_step == "physics" and "first_step" not in kwargs
        self._first_h = -1.0
        self._vehicle = Multirotor(
            qp,
            control_abstraction="cmd_ctatt",
            aero=boolean("RotorPyPlant.aero", aero),
            enable_ground=False,
            integrator_kwargs=kwargs,
        )
        self._g = float(self._vehicle.g)
        # rotor speed that carries the weight: 4 k_η ω² = m g
        self._hover_speed = math.sqrt(self._mass * self._g / (qp["num_rotors"] * qp["k_eta"]))
        self.reset(np.zeros(3), np.zeros(3), 0.0)

    # ------------------------------------------------------------------ properties

    @property
    def mass(self) -> float:
        """Vehicle mass in kg."""
        return self._mass

    @property
    def physics_dt(self) -> float:
        """Nominal internal physics step in s."""
        return self._physics_dt

    @property
    def params(self) -> dict[str, Any]:
        """A copy of the RotorPy parameter set in use."""
        return copy.deepcopy(self._params)

    @property
    def rotor_speeds(self) -> F:
        """Current rotor speeds, shape (4,), rad/s."""
        return np.array(self._s["rotor_speeds"], dtype=float)

    @property
    def wind_velocity(self) -> F:
        """Wind velocity used in the last physics step, shape (3,), m/s."""
        return np.array(self._s["wind"], dtype=float)

    @property
    def commanded_yaw(self) -> float:
        """The integrated yaw set-point ``ψ_cmd`` in rad."""
        return self._yaw_cmd

    # ------------------------------------------------------------------ Plant

    def reset(self, position: F, velocity: F, yaw: float = 0.0) -> None:
        """Place the vehicle level at time 0 (``position`` (3,) m, ``velocity`` (3,) m/s, ``yaw`` rad, as
        :meth:`LinearPlant.reset`), rotors at hover speed, body rates zero."""
        p = np.array(vector("RotorPyPlant.reset: position", position, 3))
        v = np.array(vector("RotorPyPlant.reset: velocity", velocity, 3))
        psi = wrap_angle(finite_scalar("RotorPyPlant.reset: yaw", yaw))
        self._t = 0.0
        self._yaw_cmd = psi
        wind0 = self._wind(0.0)
        self._s: dict[str, F] = {
            "x": p,
            "v": v,
            "q": Rotation.from_euler("z", psi).as_quat(),
            "w": np.zeros(3),
            "wind": wind0,
            "rotor_speeds": np.full(int(self._params["num_rotors"]), self._hover_speed),
        }
        self._a = np.zeros(3)
        self._ext = np.zeros(3)
        self._ext_on = False

    def step(self, command: AttitudeCommand, dt: float) -> None:
        """Hold ``command`` for ``dt`` s (as :meth:`LinearPlant.step`) in ``round(dt / physics_dt)`` RotorPy steps."""
        roll, pitch, yaw_rate, thrust = command_array(command)
        dt = positive("RotorPyPlant.step: dt", dt)
        n = max(1, int(round(dt / self._physics_dt)))
        h = dt / n
        v0 = np.array(self._s["v"], dtype=float)
        if self._whole_step and h != self._first_h:
            self._vehicle.integrator_kwargs["first_step"] = h
            self._first_h = h
        cmd_thrust = self._mass * thrust
        s = self._s
        for i in range(n):
            t_mid = self._t + (i + 0.5) * h
            self._yaw_cmd = wrap_angle(self._yaw_cmd + yaw_rate * h)
            q_des = Rotation.from_matrix(rotation_zyx(roll, pitch, self._yaw_cmd)).as_quat()
            s["wind"] = self._wind(t_mid)
            s = self._vehicle.step(s, {"cmd_thrust": cmd_thrust, "cmd_q": q_des}, h)
            if self._disturbance is not None or self._ext_on:
                w = self._ext
                if self._disturbance is not None:
                    w_raw = self._disturbance.acceleration(t_mid)
                    w = w + returned("RotorPyPlant.disturbance.acceleration", w_raw, 3)
                s["x"] = s["x"] + 0.5 * h * h * w
                s["v"] = s["v"] + h * w
        self._s = {k: np.array(val, dtype=float) for k, val in s.items()}
        self._t += dt
        self._a = (self._s["v"] - v0) / dt

    def push(self, delta_v: F) -> None:
        """Add ``delta_v`` (3,) m/s to the velocity, instantly."""
        self._s["v"] = self._s["v"] + vector("RotorPyPlant.push: delta_v", delta_v, 3)

    def place(self, position: F, velocity: F) -> None:
        """Set position (3,) m and velocity (3,) m/s now (a hand push); time, attitude, body rates and
        rotor speeds are kept."""
        self._s["x"] = np.array(vector("RotorPyPlant.place: position", position, 3))
        self._s["v"] = np.array(vector("RotorPyPlant.place: velocity", velocity, 3))

    def set_external(self, acceleration: F) -> None:
        """An external force per unit mass (3,) m/s² (a hand, an impact) acting from now until changed, added
        like the acceleration disturbance after each physics step (RotorPy 3.0.0 has no external-force input),
        so ``state().acceleration`` and an accelerometer include it; :meth:`reset` clears it."""
        self._ext = np.array(vector("RotorPyPlant.set_external: acceleration", acceleration, 3))
        self._ext_on = bool(np.any(self._ext != 0.0))

    def state(self) -> VehicleState:
        """The true state now (copies); ``rotation`` from RotorPy's quaternion, ``angular_rate`` its body rates."""
        return VehicleState(
            time=self._t,
            position=self._s["x"].copy(),
            velocity=self._s["v"].copy(),
            acceleration=self._a.copy(),
            rotation=Rotation.from_quat(self._s["q"]).as_matrix(),
            angular_rate=self._s["w"].copy(),
        )

    # ------------------------------------------------------------------ helpers

    def _wind(self, t: float) -> F:
        if self._wind_model is None:
            return np.zeros(3)
        return returned("RotorPyPlant.wind.wind", self._wind_model.wind(t), 3)
