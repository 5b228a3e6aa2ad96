//! Kalman filtering: the tracker's EKF (position, heading bias, stride scale), late
//! measurements by re-propagation, and the thesis's linear KF as a reference.

pub mod delayed;
pub mod ekf;
pub mod thesis_kf;
