//! Kalman filtering: the tracker's EKF (position, heading bias, stride scale).

pub mod ekf;
