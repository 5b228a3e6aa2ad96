//! Wi-Fi ranging: raw ToF echoes to ranges (thesis §1.2), converted RTT/FTM ranges, and
//! multilateration into a fix with a covariance.

pub mod multilat;
pub mod range;
pub mod tof;
