//! Step detection from the accelerometer alone: causal, for irregular sampling at 20–200 Hz,
//! any phone placement and orientation.
//!
//! Pipeline, one sample at a time (every filter is defined by a time constant, so its
//! behaviour does not depend on the sampling rate):
//! 1. `m = |a|`, the magnitude, which does not depend on how the phone is held;
//! 2. two cascaded first-order low-passes (time constant `lowpass_tau_s` each) remove
//!    the impact jitter; a slow first-order low-pass (`mean_tau_s`) tracks gravity plus any
//!    sensor offset, and `s = lp(m) − mean` is the walking signal;
//! 3. a peak/valley state machine with hysteresis: a peak is confirmed when `s` has fallen
//!    by `h` below its running maximum, a valley when it has risen by `h` above its running
//!    minimum, `h = max(min_amplitude_m_s2, rel_amplitude · A)` with `A` the recent
//!    peak-to-valley amplitude of steps (an exponential average that decays with time
//!    constant `amplitude_tau_s`);
//! 4. a confirmed peak is a step if it comes at least `min_step_interval_s` after the
//!    previous step and is confirmed in time to be reported within [`MAX_REPORT_DELAY_S`].
//!
//! A first-order low-pass with time constant τ over an interval dt is
//! `y ← y + α (x − y)`, `α = 1 − exp(−dt/τ)` (exact discretisation of `τ ẏ = x − y` for a
//! input held over dt), so irregular sampling is handled exactly. Its group delay at low
//! frequency is τ, so the two cascaded stages delay the signal by `2·lowpass_tau_s`, which is
//! subtracted from the peak time to give when the step happened.

/// A step is reported at most this long after it happened (s).
pub const MAX_REPORT_DELAY_S: f64 = 0.5;

/// Step frequency reported before two steps have been seen, steps/s: a typical walking
/// cadence (user1 of the Oxford step-counter data walks at a median 0.58 s per step).
pub const DEFAULT_FREQ_HZ: f64 = 1.75;

/// Accelerometer magnitudes above this are treated as garbage, m/s² (phone accelerometers
/// saturate at 8–16 g).
const MAX_PLAUSIBLE_ACC_M_S2: f64 = 400.0;

/// Number of recent step intervals whose median gives the step frequency.
const FREQ_WINDOW: usize = 5;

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
pub struct StepDetectorConfig {
    /// Time constant of each of the two cascaded low-pass stages on |a|, s.
    pub lowpass_tau_s: f64,
    /// Time constant of the slow mean (gravity and offset) removed from |a|, s.
    pub mean_tau_s: f64,
    /// Absolute minimum hysteresis: a peak must stand this far above the valleys around
    /// it, m/s². Keeps a phone lying still from producing steps.
    pub min_amplitude_m_s2: f64,
    /// Hysteresis as a fraction of the recent step amplitude (dimensionless, 0–1).
    pub rel_amplitude: f64,
    /// Time constant of the recent step amplitude (average and decay), s.
    pub amplitude_tau_s: f64,
    /// Minimum interval between two steps, s.
    pub min_step_interval_s: f64,
    /// Longest interval between steps still used for the step frequency, s.
    pub max_step_interval_s: f64,
    /// The accelerometer is quiet when the standard deviation of |a| over the last
    /// `quiet_window_s` is below this, m/s².
    pub quiet_std_m_s2: f64,
    /// Time constant of the quiet test, s.
    pub quiet_window_s: f64,
    /// After a gap in the samples longer than this, the filters start afresh, s.
    pub max_gap_s: f64,
}

impl Default for StepDetectorConfig {
    /// The filter and threshold parameters here are those chosen by the grid search of
    /// `tofu-tests`' leave-one-placement-out evaluation when it is run on all six Oxford
    /// files (`cargo run --release -p tofu-tests --example steps_lopo`); the rest are
    /// physical choices (a walking step lasts 0.3–2 s; a still phone's noise is ≤ 0.1 m/s²).
    fn default() -> Self {
        Self {
            lowpass_tau_s: 0.10,
            mean_tau_s: 1.0,
            min_amplitude_m_s2: 0.6,
            rel_amplitude: 0.3,
            amplitude_tau_s: 3.0,
            min_step_interval_s: 0.35,
            max_step_interval_s: 2.0,
            quiet_std_m_s2: 0.3,
            quiet_window_s: 1.0,
            max_gap_s: 1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Looking for a peak: tracking the running maximum.
    Rising,
    /// Looking for a valley: tracking the running minimum.
    Falling,
}

/// Causal step detector.
#[derive(Debug, Clone)]
pub struct StepDetector {
    cfg: StepDetectorConfig,
    /// Time of the last accepted sample, s.
    last_t: Option<f64>,
    /// Time the filters (re)started, s.
    start_t: f64,
    lp1: f64,
    lp2: f64,
    mean: f64,
    /// Exponentially weighted mean and variance of |a| for the quiet test.
    q_mean: f64,
    q_var: f64,
    phase: Phase,
    /// Running extreme of the current phase (value, time).
    ext: f64,
    ext_t: f64,
    /// Last confirmed valley value.
    valley: f64,
    /// Recent step amplitude (m/s²) as of `amp_t`.
    amp: f64,
    amp_t: f64,
    last_step_t: Option<f64>,
    intervals_s: [f64; FREQ_WINDOW],
    n_intervals: usize,
    next_interval: usize,
    steps: u64,
}

/// `1 − exp(−dt/τ)`, the weight of a first-order low-pass over `dt`.
fn alpha(dt_s: f64, tau_s: f64) -> f64 {
    if tau_s <= 0.0 {
        1.0
    } else {
        1.0 - libm::exp(-dt_s / tau_s)
    }
}

impl StepDetector {
    /// A detector with these parameters. Non-finite or negative parameters are replaced by
    /// their defaults.
    pub fn new(cfg: StepDetectorConfig) -> Self {
        let d = StepDetectorConfig::default();
        let fix = |v: f64, dv: f64| if v.is_finite() && v >= 0.0 { v } else { dv };
        let cfg = StepDetectorConfig {
            lowpass_tau_s: fix(cfg.lowpass_tau_s, d.lowpass_tau_s),
            mean_tau_s: fix(cfg.mean_tau_s, d.mean_tau_s),
            min_amplitude_m_s2: fix(cfg.min_amplitude_m_s2, d.min_amplitude_m_s2),
            rel_amplitude: fix(cfg.rel_amplitude, d.rel_amplitude),
            amplitude_tau_s: fix(cfg.amplitude_tau_s, d.amplitude_tau_s),
            min_step_interval_s: fix(cfg.min_step_interval_s, d.min_step_interval_s),
            max_step_interval_s: fix(cfg.max_step_interval_s, d.max_step_interval_s),
            quiet_std_m_s2: fix(cfg.quiet_std_m_s2, d.quiet_std_m_s2),
            quiet_window_s: fix(cfg.quiet_window_s, d.quiet_window_s),
            max_gap_s: fix(cfg.max_gap_s, d.max_gap_s),
        };
        Self {
            cfg,
            last_t: None,
            start_t: 0.0,
            lp1: 0.0,
            lp2: 0.0,
            mean: 0.0,
            q_mean: 0.0,
            q_var: 0.0,
            phase: Phase::Rising,
            ext: 0.0,
            ext_t: 0.0,
            valley: 0.0,
            amp: 0.0,
            amp_t: 0.0,
            last_step_t: None,
            intervals_s: [0.0; FREQ_WINDOW],
            n_intervals: 0,
            next_interval: 0,
            steps: 0,
        }
    }

    /// The parameters in use.
    pub fn config(&self) -> &StepDetectorConfig {
        &self.cfg
    }

    /// Steps detected since creation or the last [`reset`](Self::reset).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Forgets everything (filters, step count, frequency), keeping the parameters.
    pub fn reset(&mut self) {
        *self = Self::new(self.cfg);
    }

    /// Current step frequency, steps/s: the median of the last few step intervals (so one
    /// missed or extra step does not move it), [`DEFAULT_FREQ_HZ`] before there are any.
    pub fn freq_hz(&self) -> f64 {
        if self.n_intervals == 0 {
            return DEFAULT_FREQ_HZ;
        }
        let mut v = self.intervals_s;
        let v = &mut v[..self.n_intervals];
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let med = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        if med > 0.0 {
            1.0 / med
        } else {
            DEFAULT_FREQ_HZ
        }
    }

    /// Restarts the filters from magnitude `m` at time `t_s` (first sample, or after a gap).
    fn restart_filters(&mut self, t_s: f64, m: f64) {
        self.start_t = t_s;
        self.lp1 = m;
        self.lp2 = m;
        self.mean = m;
        self.q_mean = m;
        self.q_var = 0.0;
        self.phase = Phase::Rising;
        self.ext = 0.0;
        self.ext_t = t_s;
        self.valley = 0.0;
    }

    /// Recent step amplitude at time `t_s`, decayed since its last update, m/s².
    fn amplitude_at(&self, t_s: f64) -> f64 {
        let dt = (t_s - self.amp_t).max(0.0);
        self.amp * (1.0 - alpha(dt, self.cfg.amplitude_tau_s))
    }

    /// Feeds one accelerometer sample (m/s², device frame, with gravity) taken at `t_s` (s).
    /// Returns a step when one is confirmed. Non-finite samples and times that do not
    /// advance are ignored.
    pub fn push(&mut self, t_s: f64, acc_m_s2: [f64; 3]) -> Option<Step> {
        if !t_s.is_finite() || acc_m_s2.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let m = (acc_m_s2[0] * acc_m_s2[0] + acc_m_s2[1] * acc_m_s2[1] + acc_m_s2[2] * acc_m_s2[2])
            .sqrt();
        if !m.is_finite() || m > MAX_PLAUSIBLE_ACC_M_S2 {
            return None;
        }
        let dt = match self.last_t {
            None => {
                self.last_t = Some(t_s);
                self.restart_filters(t_s, m);
                return None;
            }
            Some(p) => t_s - p,
        };
        if !(dt > 0.0) {
            return None; // repeated or backward timestamp
        }
        self.last_t = Some(t_s);
        if !dt.is_finite() || dt > self.cfg.max_gap_s {
            self.restart_filters(t_s, m);
            return None;
        }
        let c = self.cfg;

        // Quiet test: exponentially weighted variance of |a| (West 1979 incremental form).
        let aq = alpha(dt, c.quiet_window_s);
        let d = m - self.q_mean;
        self.q_mean += aq * d;
        self.q_var = (1.0 - aq) * (self.q_var + aq * d * d);

        // Walking signal s = lp(lp(m)) − mean(m).
        let a_lp = alpha(dt, c.lowpass_tau_s);
        self.lp1 += a_lp * (m - self.lp1);
        self.lp2 += a_lp * (self.lp1 - self.lp2);
        self.mean += alpha(dt, c.mean_tau_s) * (m - self.mean);
        let s = self.lp2 - self.mean;

        let h = c
            .min_amplitude_m_s2
            .max(c.rel_amplitude * self.amplitude_at(t_s));
        match self.phase {
            Phase::Rising => {
                if s > self.ext {
                    self.ext = s;
                    self.ext_t = t_s;
                } else if s < self.ext - h && self.ext - self.valley >= h {
                    // Peak confirmed.
                    let peak = self.ext;
                    let step_t = self.ext_t - 2.0 * c.lowpass_tau_s;
                    self.phase = Phase::Falling;
                    self.ext = s;
                    self.ext_t = t_s;
                    return self.on_peak(t_s, step_t, peak);
                }
            }
            Phase::Falling => {
                if s < self.ext {
                    self.ext = s;
                    self.ext_t = t_s;
                } else if s > self.ext + h {
                    self.valley = self.ext;
                    self.phase = Phase::Rising;
                    self.ext = s;
                    self.ext_t = t_s;
                }
            }
        }
        None
    }

    /// A peak of height `peak` confirmed at `now_s`, placed at `step_t`: decide whether it is a step.
    fn on_peak(&mut self, now_s: f64, step_t: f64, peak: f64) -> Option<Step> {
        let c = self.cfg;
        let step_t = step_t.max(self.start_t);
        if now_s - step_t > MAX_REPORT_DELAY_S {
            return None; // too late to report: a slow swell, not a step
        }
        if let Some(prev) = self.last_step_t {
            if step_t - prev < c.min_step_interval_s {
                return None;
            }
        }
        // Update the recent amplitude with this step's peak-to-valley height.
        let amp_now = self.amplitude_at(now_s);
        let w = alpha((now_s - self.amp_t).max(0.0), c.amplitude_tau_s);
        self.amp = if amp_now <= 0.0 {
            peak - self.valley
        } else {
            amp_now + w * (peak - self.valley - amp_now)
        };
        self.amp_t = now_s;

        if let Some(prev) = self.last_step_t {
            let iv = step_t - prev;
            if iv <= c.max_step_interval_s {
                self.intervals_s[self.next_interval] = iv;
                self.next_interval = (self.next_interval + 1) % FREQ_WINDOW;
                self.n_intervals = (self.n_intervals + 1).min(FREQ_WINDOW);
            }
        }
        self.last_step_t = Some(step_t);
        self.steps += 1;
        Some(Step {
            t: step_t,
            freq_hz: self.freq_hz(),
        })
    }

    /// True when the accelerometer has been quiet (no walking motion) recently: the
    /// standard deviation of |a| over about the last `quiet_window_s` is below
    /// `quiet_std_m_s2`, and at least that much time has passed since the filters started.
    pub fn is_quiet(&self) -> bool {
        match self.last_t {
            None => false,
            Some(t) => {
                t - self.start_t >= self.cfg.quiet_window_s
                    && self.q_var.sqrt() < self.cfg.quiet_std_m_s2
            }
        }
    }
}
