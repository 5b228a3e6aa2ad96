//! Delayed measurements: a fix measured at t_m reaches the phone at t_m + cycle + network
//! delay. The tracker keeps a short history of every filter input with the estimate before
//! it; a late measurement rewinds to t_m, is applied there, and the later inputs are
//! re-applied ("out-of-sequence measurement" by re-propagation; Bar-Shalom, Chen & Mallick,
//! IEEE TAES 2004, call this the exact but costly solution — cheap here: the filter has 12
//! states, and a record with its estimate is about 1.3 KB).

use std::collections::VecDeque;

use nalgebra::{Matrix2, Vector2};

use crate::filter::ekf::{
    Estimate, Motion, ProcessNoise, RangeObs, UpdateOutcome, IDX_BIAS, IDX_SCALE,
};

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
    /// A measurement taken while the walker was part-way into the step after the filter's
    /// position, which is the last landed foot: the step model adds a step only at its
    /// strike. It measures p + a, a = `part`'s displacement, so it is fused as a fix at z − a
    /// or as ranges from anchors moved by −a. The tracker sets `part` from the steps it
    /// knows and restates it ([`History::restate`]) once the step in progress is known.
    InStep {
        /// The measurement.
        measurement: Measurement,
        /// Where the walker was within the step (None: at the foot).
        part: Option<StepPart>,
    },
}

/// The part of a step walked when a measurement was taken (`Input::InStep`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepPart {
    /// Profile stride of the step, m.
    pub stride_m: f64,
    /// Its measured site bearing, rad.
    pub bearing_rad: f64,
    /// The fraction of it walked (above 1 while the next strike is not yet confirmed).
    pub frac: f64,
}

impl StepPart {
    /// The walker's position less the filter's, m, by the step model of
    /// [`Estimate::predict_step`] at the estimate's stride scale k and heading bias b:
    /// frac·(1 + k)·s·(sin(ψ − b), cos(ψ − b)).
    pub fn ahead_m(&self, est: &Estimate) -> Vector2<f64> {
        let len_m = self.frac * (1.0 + est.x[IDX_SCALE]).max(0.0) * self.stride_m;
        let b = self.bearing_rad - est.x[IDX_BIAS];
        let v = Vector2::new(len_m * libm::sin(b), len_m * libm::cos(b));
        if v.iter().all(|c| c.is_finite()) {
            v
        } else {
            Vector2::zeros()
        }
    }
}

impl Measurement {
    /// The measurement of p + `ahead_m` as one of p (the fix or the anchors moved by
    /// −`ahead_m`).
    fn seen_from(&self, ahead_m: Vector2<f64>) -> Measurement {
        match self {
            Measurement::Fix { z, r } => Measurement::Fix {
                z: z - ahead_m,
                r: *r,
            },
            Measurement::Ranges(obs) => Measurement::Ranges(
                obs.iter()
                    .map(|o| RangeObs {
                        anchor_x_m: o.anchor_x_m - ahead_m.x,
                        anchor_y_m: o.anchor_y_m - ahead_m.y,
                        ..*o
                    })
                    .collect(),
            ),
        }
    }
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
        Input::InStep { measurement, part } => {
            let ahead_m = part.map_or(Vector2::zeros(), |p| p.ahead_m(est));
            let seen = Input::Measure(measurement.seen_from(ahead_m));
            return apply(est, &seen, noise, gates);
        }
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
                // No heading yet: the step went somewhere within a stride.
                est.p[(0, 0)] += stride_m * stride_m;
                est.p[(1, 1)] += stride_m * stride_m;
            }
        },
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

    /// Oldest time a late measurement can still be applied at, s.
    pub fn oldest_s(&self) -> Option<f64> {
        self.records.front().map(|r| match r.input {
            Input::Time { from_s, .. } => from_s,
            _ => r.t,
        })
    }

    /// Applies an input that happened at `t_m`, before some recorded inputs (a late
    /// measurement, or a step confirmed after its strike): rewinds to `t_m`, applies it there
    /// and re-applies the later inputs, replacing `est` with the re-propagated estimate.
    /// Returns None when `t_m` is older than the history.
    pub fn insert_late(
        &mut self,
        est: &mut Estimate,
        t_m: f64,
        input: Input,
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
        let mut new_inputs: Vec<(f64, Input)> = Vec::with_capacity(tail.len() + 2);
        // Split a time interval that spans t_m; `k_new` is where the new input goes.
        let mut rest = tail.drain(..);
        let k_new;
        if let Some(first) = rest.next() {
            match first.input {
                Input::Time {
                    from_s,
                    to_s,
                    motion,
                } if from_s < t_m => {
                    let head = Input::Time {
                        from_s,
                        to_s: t_m,
                        motion,
                    };
                    new_inputs.push((t_m, head));
                    k_new = new_inputs.len();
                    new_inputs.push((t_m, input));
                    let tail = Input::Time {
                        from_s: t_m,
                        to_s,
                        motion,
                    };
                    new_inputs.push((to_s, tail));
                }
                other => {
                    k_new = 0;
                    new_inputs.push((t_m, input));
                    new_inputs.push((first.t, other));
                }
            }
        } else {
            k_new = 0;
            new_inputs.push((t_m, input));
        }
        new_inputs.extend(rest.map(|r| (r.t, r.input)));
        let mut report = None;
        for (k, (t, input)) in new_inputs.into_iter().enumerate() {
            let before = e;
            let rep = apply(&mut e, &input, noise, gates);
            if k == k_new {
                report = Some(rep);
            }
            self.records.push_back(Record { t, before, input });
        }
        *est = e;
        report
    }

    /// Re-applies every input recorded after `t_from` (s), first letting `restate` change
    /// each (the tracker restates the in-step offsets of its measurements once the step in
    /// progress is known), and replaces `est` with the re-propagated estimate. Does nothing
    /// when no input is later than `t_from`; re-applies the whole history when `t_from` is
    /// older than it.
    pub fn restate(
        &mut self,
        est: &mut Estimate,
        t_from: f64,
        mut restate: impl FnMut(f64, &mut Input),
        noise: &ProcessNoise,
        gates: &Gates,
    ) {
        let Some(i) = self.records.iter().position(|r| r.t > t_from) else {
            return;
        };
        let tail: Vec<Record> = self.records.drain(i..).collect();
        let mut e = tail[0].before;
        for mut r in tail {
            restate(r.t, &mut r.input);
            r.before = e;
            apply(&mut e, &r.input, noise, gates);
            self.records.push_back(r);
        }
        *est = e;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn time(from_s: f64, to_s: f64) -> Input {
        Input::Time {
            from_s,
            to_s,
            motion: Motion::Walking,
        }
    }

    fn step() -> Input {
        Input::Step {
            stride_m: 0.7,
            bearing_rad: Some(0.3),
            heading_std_rad: 0.05,
        }
    }

    fn range(part: Option<StepPart>) -> Input {
        Input::InStep {
            measurement: Measurement::Ranges(vec![RangeObs {
                anchor_x_m: 5.0,
                anchor_y_m: 1.0,
                dz_m: 0.0,
                distance_m: 4.0,
                std_m: 0.3,
                bias_slot: None,
            }]),
            part,
        }
    }

    fn start() -> Estimate {
        Estimate::new(Vector2::new(0.0, 0.0), 1.0, 0.1, 0.1)
    }

    /// Applies `(t, input)` in order with `push`, returning the estimate and the history.
    fn run(inputs: &[(f64, Input)]) -> (Estimate, History) {
        let (noise, gates) = (ProcessNoise::default(), Gates::default());
        let (mut est, mut h) = (start(), History::new(30.0));
        for (t, i) in inputs {
            h.push(&mut est, *t, i.clone(), &noise, &gates);
        }
        (est, h)
    }

    const PART: StepPart = StepPart {
        stride_m: 0.7,
        bearing_rad: 0.3,
        frac: 0.4,
    };

    #[test]
    fn a_step_inserted_late_equals_the_step_on_time() {
        let (noise, gates) = (ProcessNoise::default(), Gates::default());
        let (on_time, _) = run(&[
            (0.5, time(0.0, 0.5)),
            (0.5, step()),
            (0.8, time(0.5, 0.8)),
            (0.8, range(None)),
        ]);
        let (mut late, mut h) = run(&[(0.8, time(0.0, 0.8)), (0.8, range(None))]);
        h.insert_late(&mut late, 0.5, step(), &noise, &gates)
            .expect("inside the history");
        assert!((late.x - on_time.x).amax() < 1e-12);
        assert!((late.p - on_time.p).amax() < 1e-12);
    }

    #[test]
    fn restate_equals_the_history_built_with_the_restated_inputs() {
        let (noise, gates) = (ProcessNoise::default(), Gates::default());
        let inputs = |part| {
            vec![
                (0.5, time(0.0, 0.5)),
                (0.5, step()),
                (0.8, time(0.5, 0.8)),
                (0.8, range(part)),
                (1.0, time(0.8, 1.0)),
            ]
        };
        let (want, _) = run(&inputs(Some(PART)));
        let (mut est, mut h) = run(&inputs(None));
        assert!((est.x - want.x).amax() > 1e-3, "the part moves the estimate");
        h.restate(
            &mut est,
            0.5,
            |_, i| {
                if let Input::InStep { part, .. } = i {
                    *part = Some(PART);
                }
            },
            &noise,
            &gates,
        );
        assert!((est.x - want.x).amax() < 1e-12);
        assert!((est.p - want.p).amax() < 1e-12);
        // Nothing later than the end: a no-op.
        let before = est;
        h.restate(&mut est, 5.0, |_, _| unreachable!(), &noise, &gates);
        assert_eq!(est, before);
    }

    #[test]
    fn a_step_part_measures_the_walker_ahead_of_the_foot() {
        // Ranges from where the walker is (0.4 of a 0.7 m stride along 0.3 rad past the
        // foot) to an anchor: fused as in-step, they agree with a foot at the origin.
        let est = start();
        let ahead = PART.ahead_m(&est);
        let walker = Vector2::new(0.28 * 0.3f64.sin(), 0.28 * 0.3f64.cos());
        assert!((ahead - walker).amax() < 1e-12);
        let obs = RangeObs {
            anchor_x_m: 5.0,
            anchor_y_m: 1.0,
            dz_m: 0.0,
            distance_m: ((5.0 - walker.x).powi(2) + (1.0 - walker.y).powi(2)).sqrt(),
            std_m: 0.3,
            bias_slot: None,
        };
        let (noise, gates) = (ProcessNoise::default(), Gates::default());
        let mut seen = est;
        apply(
            &mut seen,
            &Input::InStep {
                measurement: Measurement::Ranges(vec![obs]),
                part: Some(PART),
            },
            &noise,
            &gates,
        );
        assert!(seen.position().norm() < 1e-9, "{}", seen.position());
        let mut at_foot = est;
        apply(
            &mut at_foot,
            &Input::Measure(Measurement::Ranges(vec![obs])),
            &noise,
            &gates,
        );
        assert!(at_foot.position().norm() > 0.05);
    }
}
