"""Bridges to real autopilots: PX4 and ArduPilot over MAVLink, the Crazyflie over cflib.

Layer: above :mod:`fovmpc.realtime` (a flight's LCM log is written with its encoders, the robot's state and the
Crazyflie's fixes come over its transport). The contract is the controller's: an
:class:`~fovmpc.vehicle.base.AttitudeCommand` goes out, the vehicle's state and IMU come back as
:class:`~fovmpc.sensors.base.PositionFix` and :class:`~fovmpc.sensors.base.ImuReading`; every frame and thrust
conversion is in :mod:`fovmpc.bridges.frames`. See ``docs/autopilots.md``.
"""
