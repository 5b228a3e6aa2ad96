//! Delayed measurements: a fix measured at t_m reaches the phone at t_m + cycle + network
//! delay. The tracker keeps a short history of every filter input with the estimate before
//! it; a late measurement rewinds to t_m, is applied there, and the later inputs are
//! re-applied ("out-of-sequence measurement" by re-propagation; Bar-Shalom, Chen & Mallick,
//! IEEE TAES 2004, call this the exact but costly solution — cheap here: the filter has 12
//! states, and a record with its estimate is about 1.3 KB).

use std::collections::VecDeque;

use nalgebra::{Matrix2, Vector2};

use crate::filter::ekf::{Estimate, Motion, ProcessNoise, RangeObs, UpdateOutcome};

/// A measurement the filter can fuse.
#[derive(Debug, Clone, PartialEq)]
pub enum Measurement {
    /// A position fix with its covariance (m, m²).
    Fix {
        /// Position, m.
        z: Vector2<f64>,
        /// Covariance, m².
        r: Matrix2<f64>,
    },
    /// Ranges to anchors (range-level fusion; any number of anchors).
    Ranges(Vec<RangeObs>),
}

/// Gates of the measurement updates (normalised innovation squared).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gates {
    /// Position fix gate, χ²₂ (13.8 = 99.9 %).
    pub fix_nis: f64,
    /// Single range gate, χ²₁ (10.8 = 99.9 %).
    pub range_nis: f64,
}

impl Default for Gates {
    fn default() -> Self {
        Self {
            fix_nis: 13.8,
            range_nis: 10.8,
        }
    }
}

/// One filter input.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// Time noise from `from_s` to `to_s`.
    Time {
        /// Start, s.
        from_s: f64,
        /// End, s.
        to_s: f64,
        /// What the user was doing (which position random walk applies).
        motion: Motion,
    },
    /// One step.
    Step {
        /// Profile stride, m.
        stride_m: f64,
        /// Measured site bearing, rad (None: no heading yet).
        bearing_rad: Option<f64>,
        /// White heading noise, rad.
        heading_std_rad: f64,
    },
    /// A measurement.
    Measure(Measurement),
    /// The position restarted at a fix (the estimate had left its own uncertainty: see
    /// `TrackerConfig::max_gated_fixes`). In the history like any input, so the inputs after
    /// it are re-applied from it, and a later late measurement rewinds through it.
    Reset {
        /// Position, m.
        z: Vector2<f64>,
        /// Covariance, m².
        r: Matrix2<f64>,
    },
}

/// What applying a measurement did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeasureReport {
    /// Parts (fix, or ranges) fused.
    pub applied: usize,
    /// Parts rejected by the gate.
    pub gated: usize,
}

/// Applies one input to an estimate.
pub fn apply(
    est: &mut Estimate,
    input: &Input,
    noise: &ProcessNoise,
    gates: &Gates,
) -> MeasureReport {
    let mut rep = MeasureReport::default();
    match input {
        Input::Time {
            from_s,
            to_s,
            motion,
        } => est.predict_time(to_s - from_s, *motion, noise),
        Input::Step {
            stride_m,
            bearing_rad,
            heading_std_rad,
        } => match bearing_rad {
            Some(b) => est.predict_step(*stride_m, *b, *heading_std_rad, noise),
            None => {
                // No heading yet: a stride s in a direction uniform over the circle has a
                // variance E[s² sin²ψ] = s²/2 per axis.
                est.p[(0, 0)] += 0.5 * stride_m * stride_m;
                est.p[(1, 1)] += 0.5 * stride_m * stride_m;
            }
        },
        Input::Reset { z, r } => {
            if est.reset_position(*z, *r) {
                rep.applied += 1;
            }
        }
        Input::Measure(Measurement::Fix { z, r }) => {
            match est.update_position(*z, *r, gates.fix_nis) {
                UpdateOutcome::Applied { .. } => rep.applied += 1,
                UpdateOutcome::Gated { .. } => rep.gated += 1,
                UpdateOutcome::Invalid => {}
            }
        }
        Input::Measure(Measurement::Ranges(obs)) => {
            for o in obs {
                match est.update_range(o, gates.range_nis) {
                    UpdateOutcome::Applied { .. } => rep.applied += 1,
                    UpdateOutcome::Gated { .. } => rep.gated += 1,
                    UpdateOutcome::Invalid => {}
                }
            }
        }
    }
    rep
}

#[derive(Debug, Clone)]
struct Record {
    /// Time the input applies at, s (a Time input's end).
    t: f64,
    before: Estimate,
    input: Input,
}

/// The recent inputs, oldest first.
#[derive(Debug, Clone)]
pub struct History {
    records: VecDeque<Record>,
    horizon_s: f64,
}

impl History {
    /// Keeps `horizon_s` seconds of inputs.
    pub fn new(horizon_s: f64) -> Self {
        Self {
            records: VecDeque::new(),
            horizon_s,
        }
    }

    /// Forgets everything (after a re-initialisation).
    pub fn clear(&mut self) {
        self.records.clear();
    }

    /// Applies `input` at time `t` (the newest time) and records it.
    pub fn push(
        &mut self,
        est: &mut Estimate,
        t: f64,
        input: Input,
        noise: &ProcessNoise,
        gates: &Gates,
    ) -> MeasureReport {
        let before = *est;
        let rep = apply(est, &input, noise, gates);
        self.records.push_back(Record { t, before, input });
        while self
            .records
            .front()
            .is_some_and(|r| t - r.t > self.horizon_s)
        {
            self.records.pop_front();
        }
        rep
    }

    /// The recorded inputs' times, oldest first (for tests of their order).
    #[cfg(test)]
    pub(crate) fn times_s(&self) -> Vec<f64> {
        self.records.iter().map(|r| r.t).collect()
    }

    /// Oldest time a late measurement can still be applied at, s.
    pub fn oldest_s(&self) -> Option<f64> {
        self.records.front().map(|r| match r.input {
            Input::Time { from_s, .. } => from_s,
            _ => r.t,
        })
    }

    /// Applies an input (a measurement, or a reset) that happened at `t_m`, before some
    /// recorded inputs: rewinds to `t_m`, applies it there and re-applies the later inputs,
    /// replacing `est` with the re-propagated estimate. Returns what the input itself did,
    /// or None when `t_m` is older than the history.
    pub fn insert_late(
        &mut self,
        est: &mut Estimate,
        t_m: f64,
        m: Input,
        noise: &ProcessNoise,
        gates: &Gates,
    ) -> Option<MeasureReport> {
        if self.oldest_s().is_none_or(|o| t_m < o) {
            return None;
        }
        let i = self
            .records
            .iter()
            .position(|r| r.t > t_m)
            .unwrap_or(self.records.len());
        let mut tail: Vec<Record> = self.records.drain(i..).collect();
        let mut e = tail.first().map_or(*est, |r| r.before);
        // The inputs from t_m on: the new one first, after the part before t_m of a time
        // interval that spans it (the rest of that interval follows the new input).
        let mut rest = tail.drain(..);
        let mut head: Option<(f64, Input)> = None;
        let mut after: Vec<(f64, Input)> = Vec::with_capacity(rest.len() + 1);
        if let Some(first) = rest.next() {
            match first.input {
                Input::Time {
                    from_s,
                    to_s,
                    motion,
                } if from_s < t_m => {
                    head = Some((
                        t_m,
                        Input::Time {
                            from_s,
                            to_s: t_m,
                            motion,
                        },
                    ));
                    after.push((
                        to_s,
                        Input::Time {
                            from_s: t_m,
                            to_s,
                            motion,
                        },
                    ));
                }
                other => after.push((first.t, other)),
            }
        }
        after.extend(rest.map(|r| (r.t, r.input)));
        let mut push = |t: f64, input: Input| {
            let before = e;
            let rep = apply(&mut e, &input, noise, gates);
            self.records.push_back(Record { t, before, input });
            rep
        };
        if let Some((t, input)) = head {
            push(t, input);
        }
        let report = push(t_m, m);
        for (t, input) in after {
            push(t, input);
        }
        *est = e;
        Some(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_without_heading_spreads_the_stride_over_the_circle() {
        // A stride s in a direction uniform over the circle: E[(s sin ψ)²] = s²/2 per axis.
        let mut est = Estimate::new(Vector2::new(1.0, 2.0), 0.5, 0.1, 0.05);
        let p0 = est.p;
        let step = Input::Step {
            stride_m: 0.8,
            bearing_rad: None,
            heading_std_rad: 0.1,
        };
        apply(&mut est, &step, &ProcessNoise::default(), &Gates::default());
        let d = est.p - p0;
        assert!((d[(0, 0)] - 0.32).abs() < 1e-12, "{}", d[(0, 0)]);
        assert!((d[(1, 1)] - 0.32).abs() < 1e-12, "{}", d[(1, 1)]);
        assert_eq!(d[(0, 1)], 0.0);
        assert_eq!(est.position(), Vector2::new(1.0, 2.0));
    }
}
