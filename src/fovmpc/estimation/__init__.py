"""State estimation: Kalman filter and disturbance estimate (Eq. 8)."""
