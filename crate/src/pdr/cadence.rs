//! Step frequency (cadence) from the times of recent steps, for platform step events.

/// Longest interval still counted as walking, s (a cadence below 0.5 steps/s is a stop).
const MAX_INTERVAL_S: f64 = 2.0;

/// Estimates the step frequency (steps/s) as 1 / median of the last few step intervals,
/// which is robust to one missed or doubled step.
#[derive(Debug, Clone, Default)]
pub struct Cadence {
    last_t: Option<f64>,
    intervals_s: [f64; 5],
    n: usize,
    next: usize,
}

impl Cadence {
    /// Records a step at `t_s` and returns the current frequency estimate, steps/s
    /// (None until two steps less than 2 s apart have been seen).
    pub fn step(&mut self, t_s: f64) -> Option<f64> {
        if !t_s.is_finite() {
            return self.freq_hz();
        }
        if let Some(last) = self.last_t {
            let dt = t_s - last;
            if dt > 0.0 && dt <= MAX_INTERVAL_S {
                self.intervals_s[self.next] = dt;
                self.next = (self.next + 1) % self.intervals_s.len();
                self.n = (self.n + 1).min(self.intervals_s.len());
            } else if dt > MAX_INTERVAL_S {
                // A stop: the walk resumes with a fresh window, written from its start, since
                // `freq_hz` reads `intervals_s[..n]`.
                self.n = 0;
                self.next = 0;
            }
        }
        self.last_t = Some(t_s);
        self.freq_hz()
    }

    /// Current estimate, steps/s.
    pub fn freq_hz(&self) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let mut v: Vec<f64> = self.intervals_s[..self.n].to_vec();
        v.sort_by(f64::total_cmp);
        let m = if v.len() % 2 == 1 {
            v[v.len() / 2]
        } else {
            0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
        };
        Some(1.0 / m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_cadence() {
        let mut c = Cadence::default();
        assert_eq!(c.step(0.0), None);
        for i in 1..6 {
            c.step(i as f64 * 0.5);
        }
        assert!((c.freq_hz().unwrap() - 2.0).abs() < 1e-12);
        c.step(3.6); // one missed step (1.1 s interval) does not move the median
        assert!((c.freq_hz().unwrap() - 2.0).abs() < 1e-12);
        c.step(10.0); // a long pause resets
        assert_eq!(c.freq_hz(), None);
    }

    #[test]
    fn after_a_stop_only_the_new_cadence_counts() {
        let mut c = Cadence::default();
        for i in 0..8 {
            c.step(i as f64 * 0.45);
        }
        let t0 = 7.0 * 0.45 + 5.0;
        assert_eq!(c.step(t0), None);
        for i in 1..6 {
            let f = c.step(t0 + i as f64 * 0.7).unwrap();
            assert!(
                (f - 1.0 / 0.7).abs() < 1e-9,
                "step {i} after the stop: {f} steps/s"
            );
        }
    }
}
