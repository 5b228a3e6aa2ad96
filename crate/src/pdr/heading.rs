//! Heading: tilt-compensated compass, gyro integration, absolute orientation quaternion.
//! OWNED BY: heading work. Interface fixed; implementation to come.

/// Tunable parameters of the heading filter.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeadingConfig {}

/// Fuses gyroscope, magnetometer, gravity and (when present) the absolute orientation
/// quaternion into the phone's magnetic bearing.
#[derive(Debug, Clone, Default)]
pub struct HeadingFilter {
    cfg: HeadingConfig,
}

impl HeadingFilter {
    /// A filter with these parameters.
    pub fn new(cfg: HeadingConfig) -> Self {
        Self { cfg }
    }

    /// The parameters in use.
    pub fn config(&self) -> &HeadingConfig {
        &self.cfg
    }

    /// Accelerometer sample (m/s², with gravity) at `t` (s).
    pub fn accel(&mut self, _t: f64, _a: [f64; 3]) {}

    /// Gyroscope sample (rad/s) at `t` (s).
    pub fn gyro(&mut self, _t: f64, _w: [f64; 3]) {}

    /// Magnetometer sample (µT) at `t` (s).
    pub fn mag(&mut self, _t: f64, _m: [f64; 3]) {}

    /// Absolute orientation quaternion `[x, y, z, w]` (device → East-North-Up) at `t` (s).
    pub fn orientation(&mut self, _t: f64, _q: [f64; 4]) {}

    /// Magnetic bearing of the phone's heading axis (rad, clockwise from magnetic north,
    /// wrapped to [−π, π)), once the sensors have given one.
    pub fn heading_rad(&self) -> Option<f64> {
        None
    }

    /// 1-sigma of the heading's fast (white) error, rad.
    pub fn heading_std_rad(&self) -> f64 {
        0.1
    }
}
