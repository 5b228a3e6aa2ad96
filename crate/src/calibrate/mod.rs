//! Calibration from recordings with ground truth (`tofu calibrate ...`).

pub mod gait;
pub mod range_bias;
