"""The Crazyflie bridge over cflib: the controller's attitude command as ``commander.send_setpoint``.

cflib's ``Commander.send_setpoint(roll, pitch, yawrate, thrust)`` (cflib ``crazyflie/commander.py``) takes
degrees, degrees, degrees per second and an integer thrust command 0..65535, and packs
``struct.pack('<fffH', roll, -pitch, yawrate, thrust)`` on CRTP port 3 (COMMANDER; Bitcraze "CRTP — Commander"
port documentation). The signs, against fovmpc's Eq. (1) (Z-Y-X Euler angles, FLU body, z up):

- roll: the same (positive: right side down, the vehicle accelerates towards −y);
- pitch: the same (cflib's positive pitch is nose down, forward: cflib negates it and the firmware's legacy
  pitch is positive nose up, the two flips cancel), so positive θ accelerates towards +x in both;
- yaw rate: opposite. The firmware inverts the legacy rate input (``crtp_commander_rpyt.c``:
  ``setpoint->attitudeRate.yaw = -values->yaw``, "legacy rate input is inverted"), so cflib's positive yaw rate
  turns clockwise seen from above; fovmpc's ψ̇ is counter-clockwise: ``yawrate° = −degrees(ψ̇)``.

Thrust: a calibrated map (:class:`CrazyflieThrust`) from the body-z thrust acceleration ``a_b`` to the command:
per motor force ``F = a_b · m / 4``, and the command solves the motor's identified force curve
``F(c) = k2 c² + k1 c + k0`` (N per motor against the command; default: the Crazyflie 2.0 identification of
J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter", ETH Zürich 2015). A wrong mass or
curve is corrected online as for the autopilots: the map goes through the *force fraction* ``n = F / F(65535)``,
which is linear in thrust, so :class:`~fovmpc.bridges.frames.HoverThrustEstimator` estimates the hover fraction.

The Crazyflie's own safety, which the bridge respects:

- the thrust is locked after connecting until one setpoint with thrust 0 is sent (:meth:`CrazyflieBridge.unlock`);
- the commander's watchdog: without setpoints for 1 s the attitude is levelled, for 2 s the motors stop
  (cflib / firmware "commander" documentation; the exact constants, ``COMMANDER_WDT_TIMEOUT_STABILIZE`` and
  ``COMMANDER_WDT_TIMEOUT_SHUTDOWN``, vary between firmware versions — check yours). The bridge therefore sends
  at the control rate, never gaps of more than a few periods.

Our failsafe ladder on the Crazyflie: brake = level at the estimated hover thrust (:meth:`CrazyflieBridge.brake`),
land = a descent at a fixed sink rate on the vehicle's vertical velocity (:meth:`CrazyflieBridge.descend`), then
zero thrust and ``send_notify_setpoint_stop`` (:meth:`CrazyflieBridge.stop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..checks import finite_scalar, positive
from ..vehicle.base import GRAVITY, AttitudeCommand
from .frames import HoverThrustEstimator

__all__ = ["CRAZYFLIE_2_0_CURVE", "CrazyflieBridge", "CrazyflieThrust", "THRUST_COMMAND_MAX"]

#: The largest thrust command cflib accepts.
THRUST_COMMAND_MAX = 65535
#: Force per motor (N) against the thrust command: ``(k2, k1, k0)``, Crazyflie 2.0 (Förster 2015).
CRAZYFLIE_2_0_CURVE: tuple[float, float, float] = (2.130295e-11, 1.032633e-6, 5.484560e-4)


@dataclass(frozen=True)
class CrazyflieThrust:
    """Body-z thrust acceleration ↔ the Crazyflie's thrust command, through the identified motor curve.

    Parameters
    ----------
    mass_kg : float
        Take-off mass, kg (Crazyflie 2.x with battery: about 0.027-0.032).
    curve : tuple (k2, k1, k0)
        Force per motor in N at command ``c``: ``k2 c² + k1 c + k0``, increasing on [0, 65535].
    motors : int
    g : float
        m/s².
    """

    mass_kg: float = 0.027
    curve: tuple[float, float, float] = CRAZYFLIE_2_0_CURVE
    motors: int = 4
    g: float = GRAVITY

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", positive("CrazyflieThrust.mass_kg", self.mass_kg))
        object.__setattr__(self, "g", positive("CrazyflieThrust.g", self.g))
        k2, k1, k0 = (finite_scalar(f"CrazyflieThrust.curve[{i}]", v) for i, v in enumerate(self.curve))
        if k2 < 0 or k1 < 0 or (k2 == 0 and k1 == 0):
            raise ValueError(f"CrazyflieThrust.curve must increase with the command (k2, k1 ≥ 0, not both 0), got "
                             f"{self.curve!r}")
        object.__setattr__(self, "curve", (k2, k1, k0))
        if not isinstance(self.motors, int) or self.motors < 1:
            raise ValueError(f"CrazyflieThrust.motors must be a positive integer, got {self.motors!r}")
        if not self.force(THRUST_COMMAND_MAX) * self.motors > self.mass_kg * self.g:
            raise ValueError(f"CrazyflieThrust: full thrust ({self.force(THRUST_COMMAND_MAX) * self.motors:.3f} N) "
                             f"cannot lift mass_kg={self.mass_kg!r}")

    def force(self, command: float) -> float:
        """Force per motor in N at ``command`` (0..65535, real-valued)."""
        k2, k1, k0 = self.curve
        c = finite_scalar("command", command)
        return (k2 * c + k1) * c + k0

    @property
    def force_max(self) -> float:
        """Force per motor at full command, N."""
        return self.force(THRUST_COMMAND_MAX)

    @property
    def hover_fraction(self) -> float:
        """The hover force as a fraction of full force (the configured ``n_hover`` of the linear map)."""
        return self.mass_kg * self.g / (self.motors * self.force_max)

    def command_of_fraction(self, fraction: float) -> float:
        """The (real-valued) command that gives the force fraction ``fraction`` of full force, clamped to
        [0, 65535] (a fraction below the curve's zero-command force gives 0)."""
        n = finite_scalar("fraction", fraction)
        f = min(max(n, 0.0), 1.0) * self.force_max
        k2, k1, k0 = self.curve
        if f <= k0:
            return 0.0
        if k2 == 0.0:
            c = (f - k0) / k1
        else:  # the root of k2 c² + k1 c + (k0 − f) = 0 that is ≥ 0, in the cancellation-free form
            c = 2.0 * (f - k0) / (k1 + math.sqrt(k1 * k1 + 4.0 * k2 * (f - k0)))
        return min(max(c, 0.0), float(THRUST_COMMAND_MAX))

    def fraction_of_command(self, command: float) -> float:
        """The force fraction of ``command``."""
        return self.force(command) / self.force_max

    def command(self, thrust_acc: float, hover_fraction: float | None = None) -> int:
        """The integer thrust command for the body-z acceleration ``thrust_acc`` (m/s²), with the hover fraction
        ``hover_fraction`` (default: the calibrated one; pass the online estimate)."""
        h = self.hover_fraction if hover_fraction is None else positive("hover_fraction", hover_fraction)
        n = h * finite_scalar("thrust_acc", thrust_acc) / self.g
        return int(round(self.command_of_fraction(n)))


class CrazyflieBridge:
    """Attitude commands to a connected cflib ``Crazyflie`` (anything with a cflib ``commander``).

    Parameters
    ----------
    crazyflie : cflib.crazyflie.Crazyflie
        Connected (or, in tests, built on a link object).
    thrust : CrazyflieThrust, optional
    estimator : HoverThrustEstimator, optional
        Online hover fraction (default: one starting at the calibrated fraction).
    max_tilt_deg : float
        Roll and pitch are clipped to ±this, degrees.

    Attributes
    ----------
    sent : int
        Setpoints sent.
    refused : int
        Commands not sent (non-finite).
    """

    def __init__(self, crazyflie: Any, thrust: CrazyflieThrust | None = None,
                 estimator: HoverThrustEstimator | None = None, max_tilt_deg: float = 30.0) -> None:
        self.cf = crazyflie
        self.thrust = thrust if thrust is not None else CrazyflieThrust()
        self.hover = estimator if estimator is not None else HoverThrustEstimator(
            min(max(self.thrust.hover_fraction, 0.1), 0.9), g=self.thrust.g)
        self.max_tilt_deg = positive("CrazyflieBridge.max_tilt_deg", max_tilt_deg)
        self.unlocked = False
        self.sent = 0
        self.refused = 0
        self.last_command = 0

    def unlock(self) -> None:
        """The zero-thrust setpoint that unlocks the thrust after connecting."""
        self.cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        self.unlocked = True
        self.sent += 1
        self.last_command = 0

    def send(self, command: AttitudeCommand) -> bool:
        """Send ``command`` (Eq. (1)'s roll, pitch, yaw rate, thrust acceleration); ``False`` if refused
        (non-finite) or still locked (:meth:`unlock` first)."""
        vals = (command.roll, command.pitch, command.yaw_rate, command.thrust_acc)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) or not self.unlocked:
            self.refused += 1
            return False
        lim = self.max_tilt_deg
        roll = min(max(math.degrees(command.roll), -lim), lim)
        pitch = min(max(math.degrees(command.pitch), -lim), lim)
        yawrate = -math.degrees(command.yaw_rate)  # cflib's positive yaw rate is clockwise
        c = self.thrust.command(command.thrust_acc, self.hover.hover_thrust)
        self.cf.commander.send_setpoint(roll, pitch, yawrate, c)
        self.sent += 1
        self.last_command = c
        return True

    def brake(self) -> bool:
        """Level attitude at the estimated hover thrust (the ladder's brake stage)."""
        return self.send(AttitudeCommand(0.0, 0.0, 0.0, self.thrust.g))

    def descend(self, vertical_velocity: float, sink_rate: float = 0.3, gain: float = 2.0) -> bool:
        """Level, thrust for a sink at ``sink_rate`` m/s on the measured vertical velocity (m/s, up)."""
        vz = finite_scalar("vertical_velocity", vertical_velocity)
        a = self.thrust.g + gain * (-positive("sink_rate", sink_rate) - vz)
        return self.send(AttitudeCommand(0.0, 0.0, 0.0, max(a, 0.0)))

    def observe(self, specific_force_z: float, dt: float) -> bool:
        """Fold an IMU sample (FLU body-z specific force, m/s²) into the hover estimate, with the force fraction
        of the command in effect."""
        return self.hover.update(self.thrust.fraction_of_command(self.last_command), specific_force_z, dt)

    def stop(self) -> None:
        """Zero thrust, then hand the setpoint priority back (``send_notify_setpoint_stop``)."""
        self.cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        self.cf.commander.send_notify_setpoint_stop()
        self.sent += 1
        self.last_command = 0
