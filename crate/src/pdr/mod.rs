//! Pedestrian dead reckoning: steps, stride from a gait profile, heading, and the
//! position estimate with its uncertainty.

pub mod cadence;
pub mod dead_reckoning;
pub mod gait;
pub mod heading;
pub mod step;
