//! Kalman filtering: the tracker's EKF (position, heading bias, stride scale).

pub mod delayed;
pub mod ekf;
