//! Step detection from the accelerometer alone (causal, irregular sampling 20–200 Hz).
//! OWNED BY: step-detector work. Interface fixed; implementation to come.

/// A detected step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// When the step happened (s, trace time); reported at most 0.5 s later.
    pub t: f64,
    /// Current step frequency estimate, steps/s (for the gait profile).
    pub freq_hz: f64,
}

/// Tunable parameters of the detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDetectorConfig {}

impl Default for StepDetectorConfig {
    fn default() -> Self {
        Self {}
    }
}

/// Causal step detector.
#[derive(Debug, Clone)]
pub struct StepDetector {
    cfg: StepDetectorConfig,
}

impl StepDetector {
    /// A detector with these parameters.
    pub fn new(cfg: StepDetectorConfig) -> Self {
        Self { cfg }
    }

    /// The parameters in use.
    pub fn config(&self) -> &StepDetectorConfig {
        &self.cfg
    }

    /// Feeds one accelerometer sample (m/s², device frame, with gravity) taken at `t` (s).
    /// Returns a step when one is confirmed. Non-finite samples and times that do not
    /// advance are ignored.
    pub fn push(&mut self, _t: f64, _acc: [f64; 3]) -> Option<Step> {
        None
    }

    /// True when the accelerometer has been quiet (no walking motion) recently.
    pub fn is_quiet(&self) -> bool {
        false
    }
}
