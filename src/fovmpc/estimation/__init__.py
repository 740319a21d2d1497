"""State estimation: the Kalman filter, the disturbance estimate of Eq. (8), and the MPC's error state."""

from .disturbance import DisturbanceEstimator, world_acceleration
from .kalman import KalmanConfig, KalmanFilter
from .state import MPCStateBuilder

__all__ = ["DisturbanceEstimator", "KalmanConfig", "KalmanFilter", "MPCStateBuilder", "world_acceleration"]
