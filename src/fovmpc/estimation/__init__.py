"""State estimation: the Kalman filter, the disturbance estimate of Eq. (8), the MPC's error state, and the
prediction of the ground robot's motion over the horizon."""

from .disturbance import DisturbanceEstimator, world_acceleration
from .kalman import KalmanConfig, KalmanFilter
from .robot_prediction import PREDICTORS, RobotOdometry, RobotPrediction, predict_odometry, predict_plan, predict_static
from .state import MPCStateBuilder

__all__ = [
    "PREDICTORS",
    "DisturbanceEstimator",
    "KalmanConfig",
    "KalmanFilter",
    "MPCStateBuilder",
    "RobotOdometry",
    "RobotPrediction",
    "predict_odometry",
    "predict_plan",
    "predict_static",
    "world_acceleration",
]
