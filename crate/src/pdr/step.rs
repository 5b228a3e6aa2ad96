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
//! `y ← y + α (x − y)`, `α = 1 − exp(−dt/τ)` (exact discretisation of `τ ẏ = x − y` for an
//! input held over dt), so irregular sampling is handled exactly. At the step frequency f it
//! delays the signal by atan(2πfτ)/(2πf); twice that is subtracted from the filtered peak's
//! time to give when the step happened.

/// A step is reported at most this long after it happened (s).
pub const MAX_REPORT_DELAY_S: f64 = 0.5;

/// Step frequency reported before two steps have been seen, steps/s: a typical walking
/// cadence (user1 of the Oxford step-counter data walks at a median 0.58 s per step).
pub const DEFAULT_FREQ_HZ: f64 = 1.75;

/// Accelerometer magnitudes above this are treated as garbage, m/s² (phone accelerometers
/// saturate at 8–16 g).
const MAX_PLAUSIBLE_ACC_M_S2: f64 = 400.0;

/// A timestamp more than this before the previous one may mean the clock was reset (taken
/// once the next sample follows on from it), s; smaller steps back are ignored.
const CLOCK_RESET_S: f64 = 60.0;

/// Number of recent step intervals whose median gives the step frequency.
const FREQ_WINDOW: usize = 5;

/// The quiet test's window is split into this many blocks of `quiet_window_s / QUIET_BLOCKS`.
const QUIET_BLOCKS: usize = 4;

/// Count, mean and sum of squared deviations of |a| over one block (Welford 1962).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Moments {
    n: f64,
    mean: f64,
    m2: f64,
}

impl Moments {
    fn add(&mut self, x: f64) {
        self.n += 1.0;
        let d = x - self.mean;
        self.mean += d / self.n;
        self.m2 += d * (x - self.mean);
    }

    /// Pooled moments of two sets (Chan, Golub & LeVeque 1979):
    /// M2 = M2_a + M2_b + δ²·n_a·n_b/n, δ = mean_b − mean_a.
    fn merge(self, o: Moments) -> Moments {
        let n = self.n + o.n;
        if n == 0.0 {
            return Moments::default();
        }
        let d = o.mean - self.mean;
        Moments {
            n,
            mean: self.mean + d * o.n / n,
            m2: self.m2 + o.m2 + d * d * self.n * o.n / n,
        }
    }
}

/// A detected step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// When the step happened (s, trace time); reported at most 0.5 s later.
    pub t: f64,
    /// Current step frequency estimate, steps/s (for the gait profile).
    pub freq_hz: f64,
}

/// Tunable parameters of the detector. See [`Default`](#impl-Default-for-StepDetectorConfig)
/// for the values and where they come from.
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
    /// Length of the quiet test's window, s.
    pub quiet_window_s: f64,
    /// After a gap in the samples longer than this, the filters start afresh, s.
    pub max_gap_s: f64,
}

impl Default for StepDetectorConfig {
    /// `lowpass_tau_s` 0.10 s, `rel_amplitude` 0.3, `min_amplitude_m_s2` 0.8 m/s² and
    /// `min_step_interval_s` 0.30 s are the parameters chosen on all six Oxford step-counter
    /// files (user1, CC BY 4.0) by the grid search of the leave-one-placement-out evaluation
    /// in `tofu-tests` (`cargo run --release -p tofu-tests --example steps_lopo`; the test
    /// `oxford_steps` checks that they still are). The rest were not searched: `mean_tau_s`
    /// 1 s (a few steps), `amplitude_tau_s` 3 s (about five steps), `max_step_interval_s`
    /// 2 s (slower than any walk), `quiet_std_m_s2` 0.3 m/s² over `quiet_window_s` 1 s (a
    /// still phone's noise is ≤ 0.1 m/s², walking gives 2–5 m/s²), `max_gap_s` 1 s.
    fn default() -> Self {
        Self {
            lowpass_tau_s: 0.10,
            mean_tau_s: 1.0,
            min_amplitude_m_s2: 0.8,
            rel_amplitude: 0.3,
            amplitude_tau_s: 3.0,
            min_step_interval_s: 0.3,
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
    /// A sample (time, |a|) that jumped in time, waiting for the next one to confirm it.
    pending: Option<(f64, f64)>,
    /// Time the filters (re)started, s.
    start_t: f64,
    lp1: f64,
    lp2: f64,
    mean: f64,
    /// Quiet test: moments of |a| in the current block (started at `q_block_t`) and in the
    /// last full blocks (ring buffer).
    q_cur: Moments,
    q_block_t: f64,
    q_blocks: [Moments; QUIET_BLOCKS],
    q_next: usize,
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
            pending: None,
            start_t: 0.0,
            lp1: 0.0,
            lp2: 0.0,
            mean: 0.0,
            q_cur: Moments::default(),
            q_block_t: 0.0,
            q_blocks: [Moments::default(); QUIET_BLOCKS],
            q_next: 0,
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

    /// Delay of the two low-pass stages at the current step frequency f, s: each stage
    /// shifts a sinusoid of angular frequency ω = 2πf by atan(ωτ), a delay of atan(ωτ)/ω.
    fn lowpass_delay_s(&self) -> f64 {
        let w = std::f64::consts::TAU * self.freq_hz();
        2.0 * libm::atan(w * self.cfg.lowpass_tau_s) / w
    }

    /// Restarts the filters from magnitude `m` at time `t_s` (first sample, or after a gap).
    fn restart_filters(&mut self, t_s: f64, m: f64) {
        self.start_t = t_s;
        self.lp1 = m;
        self.lp2 = m;
        self.mean = m;
        self.q_cur = Moments::default();
        self.q_cur.add(m);
        self.q_block_t = t_s;
        self.q_blocks = [Moments::default(); QUIET_BLOCKS];
        self.q_next = 0;
        // Look for a valley first, so that the first peak is measured from a real valley.
        self.phase = Phase::Falling;
        self.ext = 0.0;
        self.ext_t = t_s;
        self.valley = 0.0;
        // After a clock reset the amplitude's time stamp belongs to the old time base.
        self.amp_t = self.amp_t.min(t_s);
    }

    /// Recent step amplitude at time `t_s`, decayed since its last update, m/s².
    fn amplitude_at(&self, t_s: f64) -> f64 {
        let dt = (t_s - self.amp_t).max(0.0);
        self.amp * (1.0 - alpha(dt, self.cfg.amplitude_tau_s))
    }

    /// Feeds one accelerometer sample (m/s², device frame, with gravity) taken at `t_s` (s).
    /// Returns a step when one is confirmed. Non-finite or implausible (> 400 m/s²) samples
    /// and times that do not advance are ignored; after a gap longer than `max_gap_s` the
    /// filters restart, and a time more than 60 s back is taken as a clock reset; such a jump
    /// is only taken when the next sample follows on from it, so one outlier is dropped.
    pub fn push(&mut self, t_s: f64, acc_m_s2: [f64; 3]) -> Option<Step> {
        if !t_s.is_finite() || acc_m_s2.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let m = (acc_m_s2[0] * acc_m_s2[0] + acc_m_s2[1] * acc_m_s2[1] + acc_m_s2[2] * acc_m_s2[2])
            .sqrt();
        if !m.is_finite() || m > MAX_PLAUSIBLE_ACC_M_S2 {
            return None;
        }
        let Some(prev_t) = self.last_t else {
            self.last_t = Some(t_s);
            self.restart_filters(t_s, m);
            return None;
        };
        let max_gap = self.cfg.max_gap_s;
        let mut dt = t_s - prev_t;
        if dt > 0.0 && dt <= max_gap {
            self.pending = None;
        } else if (-CLOCK_RESET_S..=0.0).contains(&dt) {
            return None; // repeated or slightly backward timestamp
        } else {
            // A jump: a gap forward, or far back (clock reset), or a bogus time. It is taken
            // only once the next sample follows on from it; a lone outlier is dropped.
            match self.pending {
                Some((pt, pm)) if t_s - pt > 0.0 && t_s - pt <= max_gap => {
                    if pt < prev_t {
                        // New time base: step times of the old one mean nothing now.
                        self.last_step_t = None;
                        self.n_intervals = 0;
                        self.next_interval = 0;
                    }
                    self.restart_filters(pt, pm);
                    self.pending = None;
                    dt = t_s - pt;
                }
                _ => {
                    self.pending = Some((t_s, m));
                    return None;
                }
            }
        }
        self.last_t = Some(t_s);
        let c = self.cfg;

        // Quiet test: |a| statistics in blocks of quiet_window_s / QUIET_BLOCKS.
        if t_s - self.q_block_t >= c.quiet_window_s / QUIET_BLOCKS as f64 {
            self.q_blocks[self.q_next] = self.q_cur;
            self.q_next = (self.q_next + 1) % QUIET_BLOCKS;
            self.q_cur = Moments::default();
            self.q_block_t = t_s;
        }
        self.q_cur.add(m);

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
                    let step_t = self.ext_t - self.lowpass_delay_s();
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

    /// Standard deviation of |a| over the last `quiet_window_s` to `1.25·quiet_window_s`
    /// (the full blocks plus the current one), m/s²; `None` before the window has filled
    /// since the filters (re)started.
    pub fn recent_std_m_s2(&self) -> Option<f64> {
        let t = self.last_t?;
        if t - self.start_t < self.cfg.quiet_window_s {
            return None;
        }
        let all = self
            .q_blocks
            .iter()
            .fold(self.q_cur, |acc, b| acc.merge(*b));
        (all.n >= 2.0).then(|| (all.m2.max(0.0) / (all.n - 1.0)).sqrt())
    }

    /// True when the accelerometer has been quiet (no walking motion) recently: the
    /// standard deviation of |a| over about the last `quiet_window_s` is below
    /// `quiet_std_m_s2` (false until that much time has passed since the filters started).
    pub fn is_quiet(&self) -> bool {
        self.recent_std_m_s2()
            .is_some_and(|sd| sd < self.cfg.quiet_std_m_s2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Tiny seeded generator (SplitMix64) so the tests need no extra dependency.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let u1 = self.uniform().max(1e-300);
            let u2 = self.uniform();
            (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)
        }
        /// Next sample time: 1/rate with ±20% jitter.
        fn next_t(&mut self, t: f64, rate_hz: f64) -> f64 {
            t + (1.0 + 0.2 * (2.0 * self.uniform() - 1.0)) / rate_hz
        }
    }

    const G: f64 = 9.80665;

    /// Unit vector of gravity in the device frame for some tilted orientation.
    fn up(k: usize) -> [f64; 3] {
        let v: [f64; 3] = [
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0],
            [0.3, -0.8, 0.5],
            [-0.6, 0.1, -0.79],
        ][k % 4];
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    }

    /// A synthetic walk: vertical bounce at the step frequency (one sharp heel-strike peak per
    /// step), lateral sway at half of it, with noise; `skip` lists step numbers left out.
    fn walk(
        rng: &mut Rng,
        t0: f64,
        duration_s: f64,
        f_hz: f64,
        rate_hz: f64,
        k: usize,
        skip: &[usize],
    ) -> Vec<(f64, [f64; 3])> {
        let u = up(k);
        // A horizontal direction orthogonal to u.
        let h = if u[2].abs() < 0.9 {
            [u[1], -u[0], 0.0]
        } else {
            [0.0, u[2], -u[1]]
        };
        let hn = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
        let h = [h[0] / hn, h[1] / hn, h[2] / hn];
        let mut out = Vec::new();
        let mut t = t0;
        while t < t0 + duration_s {
            let ph = (t - t0) * f_hz;
            let n_step = ph as usize;
            let x = ph.fract();
            // Vertical bounce: a cosine at the step frequency (±2 m/s²) plus a sharper heel
            // strike (2 m/s²), peaking at 0.2 of the step; |a| then has a std of ~1.7 m/s²,
            // below the 2.3–4.9 m/s² of the Oxford recordings.
            let bump = if skip.contains(&n_step) {
                0.0
            } else {
                2.0 * libm::cos(std::f64::consts::TAU * (x - 0.2))
                    + 2.0 * libm::exp(-((x - 0.2) / 0.1).powi(2))
            };
            let sway = 0.8 * libm::sin(std::f64::consts::PI * ph);
            let a = [0, 1, 2].map(|i| (G + bump) * u[i] + sway * h[i] + 0.1 * rng.normal());
            out.push((t, a));
            t = rng.next_t(t, rate_hz);
        }
        out
    }

    fn still(
        rng: &mut Rng,
        t0: f64,
        duration_s: f64,
        rate_hz: f64,
        noise: f64,
        offset: f64,
        k: usize,
    ) -> Vec<(f64, [f64; 3])> {
        let u = up(k);
        let mut out = Vec::new();
        let mut t = t0;
        while t < t0 + duration_s {
            out.push((
                t,
                [0, 1, 2].map(|i| (G + offset) * u[i] + noise * rng.normal()),
            ));
            t = rng.next_t(t, rate_hz);
        }
        out
    }

    /// Runs the default detector; returns the steps with the time each was reported.
    fn detect(samples: &[(f64, [f64; 3])]) -> (StepDetector, Vec<(f64, Step)>) {
        let mut d = StepDetector::new(StepDetectorConfig::default());
        let mut steps = Vec::new();
        for &(t, a) in samples {
            if let Some(s) = d.push(t, a) {
                steps.push((t, s));
            }
        }
        (d, steps)
    }

    #[test]
    fn still_phone_gives_zero_steps_and_is_quiet() {
        let mut rng = Rng(1);
        for &rate in &[20.0, 60.0, 200.0] {
            for (k, &(noise, offset)) in [(0.05, 0.0), (0.1, 0.0), (0.1, 0.3), (0.07, -0.2)]
                .iter()
                .enumerate()
            {
                let s = still(&mut rng, 0.0, 300.0, rate, noise, offset, k);
                let (d, steps) = detect(&s);
                assert_eq!(steps.len(), 0, "{rate} Hz noise {noise} offset {offset}");
                assert!(d.is_quiet(), "{rate} Hz noise {noise}");
            }
        }
    }

    #[test]
    fn counts_a_synthetic_walk_in_any_orientation_and_rate() {
        let mut rng = Rng(2);
        for &rate in &[20.0, 60.0, 200.0] {
            for k in 0..4 {
                let f = 1.6 + 0.2 * k as f64;
                let s = walk(&mut rng, 5.0, 60.0, f, rate, k, &[]);
                let (d, steps) = detect(&s);
                let expected = (60.0 * f) as i64;
                let n = steps.len() as i64;
                assert!(
                    (n - expected).abs() <= 2,
                    "{rate} Hz orientation {k}: {n} steps, expected {expected}"
                );
                assert_eq!(d.steps(), n as u64);
                for (t_rep, st) in &steps {
                    assert!(
                        t_rep - st.t <= MAX_REPORT_DELAY_S && st.t <= *t_rep,
                        "latency"
                    );
                }
                let last = steps.last().unwrap().1;
                assert!(
                    (last.freq_hz - f).abs() < 0.05 * f,
                    "freq {} vs {f}",
                    last.freq_hz
                );
                assert!(!d.is_quiet(), "walking is not quiet");
            }
        }
    }

    #[test]
    fn step_time_is_when_the_heel_strike_happened() {
        let mut rng = Rng(3);
        let f = 2.0;
        let s = walk(&mut rng, 0.0, 30.0, f, 100.0, 0, &[]);
        let (_, steps) = detect(&s);
        // The bump peaks at 0.2 of each step period: step times should sit near n/f + 0.1 s.
        let mut off: Vec<f64> = steps.iter().map(|(_, st)| (st.t * f).fract() / f).collect();
        off.sort_by(f64::total_cmp);
        let med = off[off.len() / 2];
        assert!(
            (med - 0.1).abs() < 0.05,
            "median step phase {med} s, expected ~0.1 s"
        );
    }

    #[test]
    fn freq_is_robust_to_a_missed_step() {
        let mut rng = Rng(4);
        let f = 1.8;
        let s = walk(&mut rng, 0.0, 20.0, f, 60.0, 1, &[20]);
        let (_, steps) = detect(&s);
        for (_, st) in steps.iter().filter(|(_, st)| st.t > 5.0) {
            assert!(
                (st.freq_hz - f).abs() < 0.1 * f,
                "freq {} at {}",
                st.freq_hz,
                st.t
            );
        }
    }

    #[test]
    fn ignores_bad_samples_and_survives_long_gaps() {
        let mut rng = Rng(5);
        let f = 1.8;
        let mut s = walk(&mut rng, 0.0, 30.0, f, 60.0, 2, &[]);
        // Non-finite samples, repeated and backward timestamps sprinkled in.
        let mut bad = Vec::new();
        for (i, &(t, a)) in s.iter().enumerate() {
            bad.push((t, a));
            match i % 37 {
                0 => bad.push((t + 0.001, [f64::NAN, 1.0, 2.0])),
                1 => bad.push((t, [3.0, 0.0, 9.0])),
                2 => bad.push((t - 0.5, [0.0, 30.0, 0.0])),
                3 => bad.push((f64::INFINITY, a)),
                4 => bad.push((t + 0.002, [f64::INFINITY, 0.0, 0.0])),
                5 => bad.push((f64::NAN, a)),
                _ => {}
            }
        }
        let (_, clean) = detect(&s);
        let (_, dirty) = detect(&bad);
        assert!(
            (clean.len() as i64 - dirty.len() as i64).abs() <= 1,
            "{} vs {}",
            clean.len(),
            dirty.len()
        );
        // A gap of ten minutes, then a still phone, then walking again.
        s.extend(still(&mut rng, 630.0, 20.0, 60.0, 0.1, 0.0, 2));
        s.extend(walk(&mut rng, 650.0, 30.0, f, 60.0, 2, &[]));
        let (_, steps) = detect(&s);
        let in_still: Vec<_> = steps
            .iter()
            .filter(|(_, st)| st.t > 30.0 && st.t < 650.0)
            .collect();
        assert!(
            in_still.is_empty(),
            "no step across the gap or while still: {in_still:?}"
        );
        let after = steps.iter().filter(|(_, st)| st.t >= 650.0).count() as i64;
        assert!((after - 54).abs() <= 2, "{after} steps after the gap");
        assert!(steps
            .iter()
            .all(|(_, st)| st.freq_hz.is_finite() && st.freq_hz > 0.0));
    }

    #[test]
    fn a_lone_time_outlier_is_dropped_and_a_clock_reset_is_followed() {
        let mut rng = Rng(8);
        let f = 1.8;
        let s = walk(&mut rng, 100.0, 40.0, f, 60.0, 3, &[]);
        let (_, clean) = detect(&s);
        // One sample far ahead, one far back: neither may freeze or restart the detector.
        let mut glitchy = s.clone();
        glitchy.insert(600, (1e9, s[600].1));
        glitchy.insert(1200, (0.0, s[1200].1));
        let (_, g) = detect(&glitchy);
        assert_eq!(g.len(), clean.len());
        // The clock restarts from 0 half-way: counting goes on in the new time base.
        let mut reset = s[..1200].to_vec();
        reset.extend(s[1200..].iter().map(|&(t, a)| (t - s[1200].0, a)));
        let (_, r) = detect(&reset);
        assert!(
            (r.len() as i64 - clean.len() as i64).abs() <= 2,
            "{} vs {}",
            r.len(),
            clean.len()
        );
        assert!(r.iter().all(|(_, st)| (st.freq_hz - f).abs() < 0.2));
    }

    #[test]
    fn becomes_quiet_soon_after_walking_stops() {
        let mut rng = Rng(6);
        let mut s = walk(&mut rng, 0.0, 20.0, 1.8, 60.0, 0, &[]);
        s.extend(still(&mut rng, 20.0, 5.0, 60.0, 0.05, 0.0, 0));
        let mut d = StepDetector::new(StepDetectorConfig::default());
        let mut quiet_since = None;
        for &(t, a) in &s {
            d.push(t, a);
            if t < 19.9 {
                assert!(!d.is_quiet() || t < 1.0, "quiet while walking at {t}");
            }
            if d.is_quiet() && quiet_since.is_none() && t > 20.0 {
                quiet_since = Some(t);
            }
        }
        let q = quiet_since.expect("quiet after the walk");
        assert!(q < 23.0, "quiet only at {q}");
    }

    #[test]
    fn reset_forgets_and_bad_config_falls_back() {
        let mut rng = Rng(7);
        let s = walk(&mut rng, 0.0, 10.0, 1.8, 60.0, 0, &[]);
        let mut d = StepDetector::new(StepDetectorConfig {
            lowpass_tau_s: f64::NAN,
            min_step_interval_s: -1.0,
            ..Default::default()
        });
        assert_eq!(*d.config(), StepDetectorConfig::default());
        for &(t, a) in &s {
            d.push(t, a);
        }
        assert!(d.steps() > 10);
        d.reset();
        assert_eq!(d.steps(), 0);
        assert_eq!(d.freq_hz(), DEFAULT_FREQ_HZ);
        assert!(!d.is_quiet());
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -50.0..50.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => any::<f64>(),
            1 => Just(0.0),
        ]
    }

    proptest! {
        #[test]
        fn never_panics_never_nan(
            samples in proptest::collection::vec((0u8..6, -1.0..3.0f64, any_f64(), any_f64(), any_f64()), 0..400)
        ) {
            let mut d = StepDetector::new(StepDetectorConfig::default());
            let mut t = 0.0;
            for (mode, dt, x, y, z) in samples {
                t = match mode {
                    0 => t + dt.abs() * 0.05,   // ordinary
                    1 => t,                     // repeated
                    2 => t - dt.abs(),          // backwards
                    3 => t + dt.abs() * 200.0,  // long gap
                    4 => f64::NAN,              // garbage time (t itself keeps its value below)
                    _ => t + 0.01,
                };
                let t_in = t;
                if !t.is_finite() { t = 0.0; }
                if let Some(st) = d.push(t_in, [x, y, z]) {
                    prop_assert!(st.freq_hz.is_finite() && st.freq_hz > 0.0);
                    prop_assert!(st.t.is_finite());
                }
                prop_assert!(d.freq_hz().is_finite());
                let _ = d.is_quiet();
            }
        }
    }
}
