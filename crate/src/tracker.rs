//! The tracker: one object that owns the PDR front end and the filter, fed with samples in
//! time order. The browser binding and the replay driver both drive this type.

use std::collections::VecDeque;

use nalgebra::Vector2;

use nalgebra::Matrix2;

use crate::filter::delayed::{Gates, History, Input, MeasureReport, Measurement};
use crate::filter::ekf::{
    Estimate, Motion, ProcessNoise, RangeObs, IDX_BIAS, IDX_RANGE_BIAS, IDX_SCALE, MAX_RANGE_BIASES,
};
use crate::pdr::dead_reckoning::{PdrConfig, PdrFrontEnd, StepMotion};
use crate::policy::FixRequests;
use crate::ranging::multilat::{solve_fix, Dimension, MultilatConfig};
use crate::ranging::AnchorRange;
use crate::site::{Anchor, Frame, GaitParams, Site};

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Front end (step detector, heading, step source).
    pub pdr: PdrConfig,
    /// Process noise of the filter.
    pub noise: ProcessNoise,
    /// Initial heading-bias 1-sigma, rad: how far the compass may be off for the whole walk
    /// (hand offset, declination error, local field).
    pub bias_std_rad: f64,
    /// Initial stride-scale 1-sigma (1): how far the gait profile may be off.
    pub scale_std: f64,
    /// No step for this long (s) counts as not walking (issue "on-demand policy": ≥ 2 s).
    pub still_after_s: f64,
    /// The filter's time-noise is applied at least this often, s.
    pub tick_s: f64,
    /// Measurement gates.
    pub gates: Gates,
    /// How long inputs are kept for late measurements, s.
    pub history_s: f64,
    /// On-demand policy: request a fix when the 1-sigma semi-major axis exceeds this, m.
    pub threshold_m: f64,
    /// Minimum time between two fix requests, s.
    pub min_request_interval_s: f64,
    /// A request with no answer after this long is dropped, s.
    pub request_timeout_s: f64,
    /// While not walking, a fix is requested at least this often, s, whatever the
    /// uncertainty says (a slow shuffle looks still; see `wants_fix`).
    pub max_quiet_interval_s: f64,
    /// After this many fixes in a row are gated, the filter trusts the fix and resets its
    /// position (the estimate had drifted outside its own uncertainty).
    pub max_gated_fixes: u32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            pdr: PdrConfig::default(),
            noise: ProcessNoise::default(),
            // Measured on the shared ILC walks (tests/examples/heading_eval.rs): the best
            // heading source is 10.4° off on average after a leave-one-walk-out offset,
            // i.e. σ ≈ 10.4°/√(2/π) ≈ 13° for a Gaussian bias.
            bias_std_rad: 13f64.to_radians(),
            // Per-walk stride ratios (walked ÷ truth distance) scatter with a sample std of
            // 19 % of their mean on the six ILC walks
            // (tests/examples/ilc_diag.rs); an uncalibrated profile is 20–30 % long
            // (thesis §4.1), which calibration removes.
            scale_std: 0.19,
            still_after_s: 2.0,
            tick_s: 0.1,
            gates: Gates::default(),
            history_s: 30.0,
            threshold_m: 1.5,
            min_request_interval_s: 1.0,
            request_timeout_s: 5.0,
            // The shared canteen walks (real, calibrated leave-one-out) at the default
            // 1.5 m threshold: ondemand 6.6 m mean with no such rule (1.3 % of cycles, the
            // estimate drifted out of its ranges' gate for minutes), 1.4 m with 20 s
            // (4.6 %), 2.8 m with 10 s (9.0 %): losing a walk is erratic at this threshold.
            // A still user then costs 1 cycle in 25.
            max_quiet_interval_s: 20.0,
            max_gated_fixes: 3,
        }
    }
}

/// Why a track row was emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The first position.
    Init,
    /// After a step.
    Step,
    /// After a ranging fix (or range set) was applied.
    Fix,
    /// A source named otherwise in a TRACK.csv another tool wrote (DESIGN.md leaves the list
    /// open); never written by Tofu, scored like any other row.
    Other,
}

impl Source {
    /// The name used in TRACK.csv.
    pub fn as_str(&self) -> &'static str {
        match self {
            Source::Init => "init",
            Source::Step => "step",
            Source::Fix => "fix",
            Source::Other => "other",
        }
    }
}

/// One estimate the tracker would show (a TRACK.csv row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackRow {
    /// Time, s.
    pub t: f64,
    /// Position x, m.
    pub x: f64,
    /// Position y, m.
    pub y: f64,
    /// Position covariance xx, m².
    pub cov_xx: f64,
    /// Position covariance xy, m².
    pub cov_xy: f64,
    /// Position covariance yy, m².
    pub cov_yy: f64,
    /// Why it was emitted.
    pub source: Source,
    /// Cumulative steps.
    pub steps: u64,
}

/// The state `window.tofu.state()` shows (DESIGN.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerState {
    /// Time of the latest sample, s.
    pub t: f64,
    /// Position, m (None before the first position).
    pub x: Option<f64>,
    /// Position, m.
    pub y: Option<f64>,
    /// Position covariance, m².
    pub cov_xx: f64,
    /// Position covariance, m².
    pub cov_xy: f64,
    /// Position covariance, m².
    pub cov_yy: f64,
    /// Site bearing of the phone, rad (psi_site).
    pub heading_rad: Option<f64>,
    /// Cumulative steps.
    pub steps: u64,
    /// Current step frequency, steps/s (0 when not walking).
    pub step_hz: f64,
    /// Current walking speed, m/s (0 when not walking or below the stop speed).
    pub speed_mps: f64,
    /// Estimated heading bias, rad.
    pub heading_bias_rad: f64,
    /// Estimated stride scale error (1).
    pub stride_scale: f64,
    /// Fix requests so far.
    pub fixes_requested: u64,
    /// Fixes (or range sets) applied so far.
    pub fixes_applied: u64,
}

/// Owns the PDR front end and the filter estimate.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    pdr: PdrFrontEnd,
    est: Option<Estimate>,
    /// Time the estimate is propagated to, s.
    t_filter: f64,
    /// Latest sample time, s.
    t_last: f64,
    steps: u64,
    last_step_t: Option<f64>,
    last_step: Option<StepMotion>,
    freq_hz: f64,
    distance_walked_m: f64,
    history: History,
    requests: FixRequests,
    gated_in_row: u32,
    fixes_applied: u64,
    /// Steps applied while there was no position yet: (time applied, input), oldest first.
    pending_steps: VecDeque<(f64, Input)>,
    /// The last range sets that were mostly gated and agreed among themselves, oldest
    /// first (see [`Tracker::check_lost`]).
    lost_sets: Vec<LostSet>,
}

/// A range set the gate mostly rejected, solved on its own ([`Tracker::check_lost`]).
#[derive(Debug, Clone, Copy)]
struct LostSet {
    /// Covariance of its fix, m².
    r: Matrix2<f64>,
    /// Its fix less the estimate, m.
    offset: Vector2<f64>,
}

/// Steps kept while the tracker has no position yet, to re-apply those after the first
/// fix's measurement time once it arrives (≈ 10 s of walking).
const PENDING_STEPS: usize = 20;

impl Tracker {
    /// A tracker for a site: frame and gait profile come from the site file, and so do the
    /// stride-scale and heading-bias priors when `tofu calibrate gait` measured them
    /// (`dead_reckoning`), instead of `cfg.scale_std` and `cfg.bias_std_rad`.
    pub fn new(site: &Site, mut cfg: TrackerConfig) -> Self {
        if let Some(d) = site.dead_reckoning {
            cfg.scale_std = d.stride_scale_std;
            cfg.bias_std_rad = d.heading_bias_std_deg.to_radians();
        }
        Self::with_frame(site.frame, site.gait, cfg)
    }

    /// A tracker from a frame and a gait profile.
    pub fn with_frame(frame: Frame, gait: GaitParams, cfg: TrackerConfig) -> Self {
        Self {
            cfg,
            pdr: PdrFrontEnd::new(cfg.pdr, frame, gait),
            est: None,
            t_filter: f64::NEG_INFINITY,
            t_last: f64::NEG_INFINITY,
            steps: 0,
            last_step_t: None,
            last_step: None,
            freq_hz: 0.0,
            distance_walked_m: 0.0,
            history: History::new(cfg.history_s),
            requests: FixRequests::default(),
            gated_in_row: 0,
            fixes_applied: 0,
            pending_steps: VecDeque::with_capacity(PENDING_STEPS),
            lost_sets: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// The front end (gait profile, heading).
    pub fn pdr(&self) -> &PdrFrontEnd {
        &self.pdr
    }

    /// Replaces the gait profile.
    pub fn set_gait(&mut self, gait: GaitParams) {
        self.pdr.set_gait(gait);
    }

    /// The current estimate, once initialised.
    pub fn estimate(&self) -> Option<&Estimate> {
        self.est.as_ref()
    }

    /// Sets the first position (from a fix, or the start point of a `pdr` replay) at `t`.
    pub fn init(&mut self, t: f64, x: f64, y: f64, pos_std_m: f64) -> Option<TrackRow> {
        if !pos_std_m.is_finite() {
            return None;
        }
        let var_m2 = pos_std_m.max(1e-3).powi(2);
        self.init_with_cov(t, x, y, Matrix2::new(var_m2, 0.0, 0.0, var_m2))
    }

    /// [`Self::init`] with a position covariance `r` (m², symmetric positive definite).
    fn init_with_cov(&mut self, t: f64, x: f64, y: f64, r: Matrix2<f64>) -> Option<TrackRow> {
        if !(t.is_finite() && x.is_finite() && y.is_finite() && r.iter().all(|v| v.is_finite())) {
            return None;
        }
        let mut est = Estimate::new(
            Vector2::new(x, y),
            1.0,
            self.cfg.bias_std_rad,
            self.cfg.scale_std,
        )
        .with_range_bias_std(self.cfg.noise.range_bias_std_m);
        est.p.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
        self.est = Some(est);
        self.t_filter = t;
        self.history.clear();
        // Steps the front end confirmed after `t` (a first fix arrives a cycle and the
        // network delay after it was measured) moved the walker on from the fix.
        for (ts, input) in std::mem::take(&mut self.pending_steps) {
            if ts > t {
                self.propagate_to(ts);
                if let Some(est) = self.est.as_mut() {
                    self.history
                        .push(est, ts, input, &self.cfg.noise, &self.cfg.gates);
                }
            }
        }
        // On to now (a late fix), so that the row shown at now has now's uncertainty.
        self.propagate_to(self.t_last);
        self.touch(t);
        self.row(Source::Init)
    }

    fn touch(&mut self, t: f64) {
        if t.is_finite() && t > self.t_last {
            self.t_last = t;
        }
    }

    /// True while no step has come for `still_after_s` (not walking).
    fn not_walking(&self, t: f64) -> bool {
        self.last_step_t
            .is_none_or(|ts| t - ts >= self.cfg.still_after_s)
    }

    /// What the user is doing at `t`: walking while steps come (until `still_after_s` after
    /// the last one), else still or shuffling by the accelerometer.
    fn motion(&self, t: f64) -> Motion {
        if !self.not_walking(t) {
            Motion::Walking
        } else if self.pdr.accel_quiet() {
            Motion::Still
        } else {
            Motion::Unseen
        }
    }

    /// Propagates the time noise up to `t` (random walks). Times that go back are ignored.
    fn propagate_to(&mut self, t: f64) {
        if !t.is_finite() || t <= self.t_filter {
            return;
        }
        let motion = self.motion(t);
        if let Some(e) = self.est.as_mut() {
            let input = Input::Time {
                from_s: self.t_filter,
                to_s: t,
                motion,
            };
            self.history
                .push(e, t, input, &self.cfg.noise, &self.cfg.gates);
        }
        self.t_filter = t;
    }

    /// The clock reads `t` between sensor samples (a fix that arrives then): the estimate
    /// moves on to `t`, its random walks grown, so that what is applied next is shown at `t`,
    /// not at the last sample before it. Times that go back are ignored.
    pub fn advance_to(&mut self, t: f64) {
        self.touch(t);
        self.propagate_to(t);
    }

    fn tick(&mut self, t: f64) {
        self.touch(t);
        if t.is_finite() && t - self.t_filter >= self.cfg.tick_s {
            self.propagate_to(t);
        }
    }

    /// Accelerometer sample at `t` (s), m/s² with gravity. Returns a row when a step was applied.
    pub fn accel(&mut self, t: f64, a: [f64; 3]) -> Option<TrackRow> {
        let step = self.pdr.accel(t, a);
        self.tick(t);
        step.and_then(|s| self.apply_step(s))
    }

    /// Gyroscope sample at `t` (s), rad/s.
    pub fn gyro(&mut self, t: f64, w: [f64; 3]) {
        self.pdr.gyro(t, w);
        self.tick(t);
    }

    /// Magnetometer sample at `t` (s), µT.
    pub fn mag(&mut self, t: f64, m: [f64; 3]) {
        self.pdr.mag(t, m);
        self.tick(t);
    }

    /// Orientation quaternion `[x, y, z, w]` at `t` (s).
    pub fn orientation(&mut self, t: f64, q: [f64; 4]) {
        self.pdr.orientation(t, q);
        self.tick(t);
    }

    /// A platform step event at `t` (s).
    pub fn platform_step(&mut self, t: f64) -> Option<TrackRow> {
        let step = self.pdr.platform_step(t);
        self.tick(t);
        step.and_then(|s| self.apply_step(s))
    }

    fn apply_step(&mut self, s: StepMotion) -> Option<TrackRow> {
        self.steps += 1;
        self.last_step = Some(s);
        self.last_step_t = Some(s.t.max(self.last_step_t.unwrap_or(f64::NEG_INFINITY)));
        self.freq_hz = s.freq_hz;
        // The step happened at s.t, but the detector confirms it later; the filter is
        // already at the confirmation time, so the step is applied now (≤ 0.5 s late).
        let now = self.t_last;
        self.propagate_to(now);
        let scale = self.est.map_or(0.0, |e| e.x[IDX_SCALE]);
        self.distance_walked_m += (1.0 + scale).max(0.0) * s.stride_m;
        let input = Input::Step {
            stride_m: s.stride_m,
            bearing_rad: s.bearing_rad,
            heading_std_rad: s.heading_std_rad,
        };
        let Some(est) = self.est.as_mut() else {
            if self.pending_steps.len() == PENDING_STEPS {
                self.pending_steps.pop_front();
            }
            self.pending_steps.push_back((now, input));
            return None;
        };
        self.history
            .push(est, now, input, &self.cfg.noise, &self.cfg.gates);
        self.row(Source::Step)
    }

    /// On-demand policy: true when a fix should be requested now (at `t`, s). The first
    /// position is always requested; afterwards, when the 1-sigma semi-major axis exceeds
    /// `threshold_m`. Never while a request is pending, nor sooner than
    /// `min_request_interval_s` after the last one.
    pub fn wants_fix(&mut self, t: f64) -> bool {
        if !self.requests.may_request(
            t,
            self.cfg.min_request_interval_s,
            self.cfg.request_timeout_s,
        ) {
            return false;
        }
        // A set that said the estimate is off (see `check_lost`) is checked by the next
        // cycle, not when the uncertainty has grown past the threshold: between rare
        // requests the restart never got its sets in a row (the canteen walks at the default
        // 1.5 m threshold, a review: 6.6 m mean, lost for minutes).
        if !self.lost_sets.is_empty() {
            return true;
        }
        // Not walking, a fix at least every `max_quiet_interval_s`: a quiet accelerometer
        // cannot tell a still user from a slow shuffle (the canteen walkers, ~0.05 m/s),
        // whose estimate the slow "still" walk lets drift out of its ranges' gate.
        if self.not_walking(t) && self.requests.since_last_s(t) >= self.cfg.max_quiet_interval_s {
            return true;
        }
        match self.semi_major_at(t) {
            None => true,
            Some(a) => a > self.cfg.threshold_m,
        }
    }

    /// The 1-sigma semi-major axis predicted to `t` (m), as [`wants_fix`](Self::wants_fix)
    /// compares it with the threshold, without touching the filter: P_pos + q·dt·I. None
    /// before the first position.
    pub fn semi_major_at(&self, t: f64) -> Option<f64> {
        let e = self.est.as_ref()?;
        let pw = self.cfg.noise.pos_walk_m_per_sqrt_s(self.motion(t));
        let dt = if t.is_finite() {
            (t - self.t_filter).max(0.0)
        } else {
            0.0
        };
        let p = e.position_cov() + Matrix2::identity() * (pw * pw * dt);
        Some(crate::filter::ekf::semi_major_m(&p))
    }

    /// Records that a fix was requested at `t`.
    pub fn fix_requested(&mut self, t: f64) {
        self.requests.requested(t);
    }

    /// Records that the pending request failed (timeout, offline, no anchors).
    pub fn fix_failed(&mut self) {
        self.requests.settled();
    }

    /// Fix requests so far.
    pub fn fixes_requested(&self) -> u64 {
        self.requests.count()
    }

    /// Fixes (or range sets) applied so far.
    pub fn fixes_applied(&self) -> u64 {
        self.fixes_applied
    }

    /// Sets the on-demand threshold on the 1-sigma semi-major axis, m; a value that is no
    /// threshold ([`crate::policy::is_threshold_m`]) leaves the current one.
    pub fn set_threshold_m(&mut self, threshold_m: f64) {
        if crate::policy::is_threshold_m(threshold_m) {
            self.cfg.threshold_m = threshold_m;
        }
    }

    /// Applies `input` at `t_m`: now when `t_m` is not older than the filter, else in the
    /// history at `t_m` (None when it is older than the history). A measurement stamped
    /// after the latest sample moves "now" to it, so that the inputs after it stay in time
    /// order (a phone whose server clock runs ahead).
    fn input_at(&mut self, t_m: f64, input: Input) -> Option<MeasureReport> {
        self.est.as_ref()?;
        self.touch(t_m);
        if t_m >= self.t_filter {
            self.propagate_to(t_m);
            let est = self.est.as_mut()?;
            let tt = self.t_filter;
            Some(
                self.history
                    .push(est, tt, input, &self.cfg.noise, &self.cfg.gates),
            )
        } else {
            let est = self.est.as_mut()?;
            self.history
                .insert_late(est, t_m, input, &self.cfg.noise, &self.cfg.gates)
        }
    }

    fn measure(&mut self, t_m: f64, m: Measurement) -> Option<MeasureReport> {
        self.input_at(t_m, Input::Measure(m))
    }

    /// Restarts the position at `z` (covariance `r`; [`Input::Reset`]) at `t_m`, or now
    /// when `t_m` is older than the history.
    fn reset_at(&mut self, t_m: f64, z: Vector2<f64>, r: Matrix2<f64>) {
        if self.input_at(t_m, Input::Reset { z, r }).is_none() {
            let now = self.t_filter;
            self.input_at(now, Input::Reset { z, r });
        }
    }

    /// Applies a position fix measured at `t_m` (s; may be in the past) with covariance
    /// `cov` (m²). Initialises the tracker when it has no position. Returns a `fix` row
    /// when the fix was used.
    pub fn apply_fix(&mut self, t_m: f64, x: f64, y: f64, cov: [[f64; 2]; 2]) -> Option<TrackRow> {
        self.requests.settled();
        let vals = [t_m, x, y, cov[0][0], cov[0][1], cov[1][0], cov[1][1]];
        if !vals.iter().all(|v| v.is_finite()) || cov[0][0] <= 0.0 || cov[1][1] <= 0.0 {
            return None;
        }
        let r = Matrix2::new(
            cov[0][0],
            0.5 * (cov[0][1] + cov[1][0]),
            0.5 * (cov[0][1] + cov[1][0]),
            cov[1][1],
        );
        if r.determinant() <= 0.0 {
            return None;
        }
        if self.est.is_none() {
            self.init_with_cov(t_m, x, y, r)?;
            self.fixes_applied += 1;
            self.touch(t_m);
            return self.row(Source::Fix);
        }
        let z = nalgebra::Vector2::new(x, y);
        let rep = self.measure(t_m, Measurement::Fix { z, r })?;
        if rep.applied > 0 {
            self.gated_in_row = 0;
            self.fixes_applied += 1;
            return self.row(Source::Fix);
        }
        self.gated_in_row += 1;
        if self.gated_in_row >= self.cfg.max_gated_fixes {
            // The estimate has left its own uncertainty: trust the fixes again. The position
            // restarts where the fix was measured, and the steps walked since are re-applied.
            self.gated_in_row = 0;
            self.reset_at(t_m, z, r);
            self.fixes_applied += 1;
            return self.row(Source::Fix);
        }
        None
    }

    /// Applies ranges measured at `t_m` (s; may be in the past), bias already removed.
    /// Needs a position (ranges alone cannot initialise with fewer than 3 anchors: use a
    /// fix first). Returns a `fix` row when at least one range was used.
    pub fn apply_ranges(&mut self, t_m: f64, ranges: &[RangeObs]) -> Option<TrackRow> {
        let timed: Vec<(f64, RangeObs)> = ranges.iter().map(|o| (t_m, *o)).collect();
        self.apply_timed_ranges(&timed)
    }

    /// Applies ranges each measured at its own time (s; may be in the past), bias already
    /// removed: the anchors of one cycle range one after another, so each range is fused
    /// where the walker was when it was measured (and the later inputs re-propagated, as for
    /// any late measurement). Counts as one applied fix; returns a `fix` row when at least
    /// one range was used.
    pub fn apply_timed_ranges(&mut self, ranges: &[(f64, RangeObs)]) -> Option<TrackRow> {
        self.requests.settled();
        let mut timed: Vec<&(f64, RangeObs)> =
            ranges.iter().filter(|(t, _)| t.is_finite()).collect();
        timed.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut applied, mut gated) = (0, 0);
        for (t, o) in &timed {
            if let Some(rep) = self.measure(*t, Measurement::Ranges(vec![*o])) {
                applied += rep.applied;
                gated += rep.gated;
            }
        }
        if self.check_lost(&timed, gated) {
            applied += 1;
        }
        if applied > 0 {
            self.fixes_applied += 1;
            self.row(Source::Fix)
        } else {
            None
        }
    }

    /// The range-only twin of the fix path's restart (`max_gated_fixes`). A set of which
    /// the gate rejected at least one range is solved on its own (robust multilateration,
    /// the estimate's range biases removed). If at least 3 anchors fit within 3σ and the fix
    /// lies outside the estimate's gate (χ²₂ on their summed covariances), its offset from
    /// the estimate, fix − estimate, is kept.
    /// `max_gated_fixes` such sets in a row whose offsets agree pairwise (χ²₂ gate on their
    /// summed covariances) mean the estimate is off by a steady vector, not that the ranges
    /// are: the position restarts at the last fix, at its time. Anything else (a set the
    /// gate passed whole or whose fix the estimate's gate holds, ranges that disagree
    /// among themselves, offsets that jump, as
    /// blocked lines of sight give) starts the count again. Returns whether it restarted.
    fn check_lost(&mut self, timed: &[&(f64, RangeObs)], gated: usize) -> bool {
        let gate = self.cfg.gates.fix_nis;
        // The set's own fix must also lie outside the estimate's gate: a few ranges let
        // through can hide an estimate 10 m off (a canteen walk, 3 of 6 passing).
        let lost = (gated >= 1)
            .then(|| self.set_fix(timed))
            .flatten()
            .zip(self.est.as_ref())
            .map(|((t, z, r), e)| (t, z, r, z - e.position(), e.position_cov()))
            .filter(|&(_, _, r, d, p)| nis(d, p + r).is_some_and(|n| n > gate));
        let Some((t, z, r, d, _)) = lost else {
            self.lost_sets.clear();
            return false;
        };
        let agrees = self
            .lost_sets
            .iter()
            .all(|s0| nis(d - s0.offset, r + s0.r).is_some_and(|n| n <= gate));
        if !agrees {
            self.lost_sets.clear();
        }
        self.lost_sets.push(LostSet { r, offset: d });
        if self.lost_sets.len() < self.cfg.max_gated_fixes.max(1) as usize {
            return false;
        }
        self.lost_sets.clear();
        self.reset_at(t, z, r);
        true
    }

    /// A fix from one set of ranges alone, when at least 3 anchors fit it within 3σ:
    /// (the set's middle range time, position, covariance).
    fn set_fix(&self, timed: &[&(f64, RangeObs)]) -> Option<(f64, Vector2<f64>, Matrix2<f64>)> {
        let e = self.est.as_ref()?;
        let mlat = MultilatConfig {
            dimension: Dimension::TwoD,
            ..MultilatConfig::default()
        };
        let mut anchors = Vec::with_capacity(timed.len());
        let mut ranges = Vec::with_capacity(timed.len());
        for (i, (_, o)) in timed.iter().enumerate() {
            let (bias_m, bias_var_m2) = match o.bias_slot {
                Some(j) if j < MAX_RANGE_BIASES => (
                    e.range_bias_m(j),
                    e.p[(IDX_RANGE_BIAS + j, IDX_RANGE_BIAS + j)],
                ),
                _ => (0.0, 0.0),
            };
            anchors.push(Anchor {
                id: i.to_string(),
                x: o.anchor_x_m,
                y: o.anchor_y_m,
                z: o.dz_m + mlat.device_height_m,
                bias_m: None,
                bias_by_device_m: Default::default(),
            });
            ranges.push(AnchorRange {
                anchor: i.to_string(),
                distance_m: o.distance_m - bias_m,
                std_m: (o.std_m * o.std_m + bias_var_m2).sqrt(),
                n_used: 1,
                n_rejected: 0,
                bias_unknown: false,
            });
        }
        let fix = solve_fix(&anchors, &ranges, None, &mlat).ok()?;
        let fits = fix.anchors_used.len() >= 3
            && fix
                .anchors_used
                .iter()
                .zip(&fix.residuals_m)
                .all(|(id, res)| {
                    // The ids are the indices into `ranges` given above.
                    id.parse::<usize>()
                        .ok()
                        .and_then(|i| ranges.get(i))
                        .is_some_and(|a| res.abs() <= 3.0 * a.std_m)
                });
        let r = Matrix2::new(fix.cov[0][0], fix.cov[0][1], fix.cov[1][0], fix.cov[1][1]);
        (fits && r.determinant() > 0.0)
            .then(|| (timed[timed.len() / 2].0, Vector2::new(fix.x, fix.y), r))
    }

    /// The current estimate as a track row, if initialised.
    pub fn row(&self, source: Source) -> Option<TrackRow> {
        let e = self.est.as_ref()?;
        Some(TrackRow {
            t: self.t_last,
            x: e.x[0],
            y: e.x[1],
            cov_xx: e.p[(0, 0)],
            cov_xy: e.p[(0, 1)],
            cov_yy: e.p[(1, 1)],
            source,
            steps: self.steps,
        })
    }

    /// 1-sigma semi-major axis of the position uncertainty now, m (∞ before the first position).
    pub fn semi_major_m(&self) -> f64 {
        self.est
            .as_ref()
            .map_or(f64::INFINITY, |e| e.semi_major_m())
    }

    /// Distance walked so far by the step model, m.
    pub fn distance_walked_m(&self) -> f64 {
        self.distance_walked_m
    }

    /// Cumulative steps.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The latest step applied (its time, frequency and profile stride), whether or not the
    /// tracker had a position to move: a gait calibration walk records these.
    pub fn last_step(&self) -> Option<StepMotion> {
        self.last_step
    }

    /// The displayed state.
    pub fn state(&self) -> TrackerState {
        let walking = !self.not_walking(self.t_last);
        let f = if walking { self.freq_hz } else { 0.0 };
        let scale = self.est.map_or(0.0, |e| e.x[IDX_SCALE]);
        let v = if walking {
            (1.0 + scale) * self.pdr.gait().speed_mps(f)
        } else {
            0.0
        };
        let v = if v < crate::pdr::gait::STOP_SPEED_MPS {
            0.0
        } else {
            v
        };
        let bias = self.est.map_or(0.0, |e| e.x[IDX_BIAS]);
        TrackerState {
            t: self.t_last,
            x: self.est.map(|e| e.x[0]),
            y: self.est.map(|e| e.x[1]),
            cov_xx: self.est.map_or(f64::INFINITY, |e| e.p[(0, 0)]),
            cov_xy: self.est.map_or(0.0, |e| e.p[(0, 1)]),
            cov_yy: self.est.map_or(f64::INFINITY, |e| e.p[(1, 1)]),
            heading_rad: self
                .pdr
                .bearing_site_rad()
                .map(|b| crate::angle::wrap_pi(b - bias)),
            steps: self.steps,
            step_hz: f,
            speed_mps: v,
            heading_bias_rad: bias,
            stride_scale: scale,
            fixes_requested: self.requests.count(),
            fixes_applied: self.fixes_applied,
        }
    }
}

/// The normalised innovation squared of a 2D offset `d` of covariance `s`, dᵀ s⁻¹ d; None
/// when `s` is singular.
fn nis(d: Vector2<f64>, s: Matrix2<f64>) -> Option<f64> {
    s.try_inverse().map(|si| (d.transpose() * si * d)[(0, 0)])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds a synthetic walk from `t0` to `t1` (s): 50 Hz gyro/mag/accel, a platform
    /// step every 0.5 s.
    fn feed(tr: &mut Tracker, t0: f64, t1: f64) {
        let mut k = libm::round(t0 * 50.0) as i64;
        loop {
            let t = k as f64 / 50.0;
            if t > t1 + 1e-12 {
                break;
            }
            if t >= t0 - 1e-12 {
                let yaw = 0.3 * libm::sin(0.1 * t);
                tr.accel(t, [0.0, 0.0, 9.81]);
                tr.gyro(t, [0.0, 0.0, 0.03 * libm::cos(0.1 * t)]);
                tr.mag(t, [20.0 * libm::sin(yaw), 20.0 * libm::cos(yaw), -40.0]);
                if k % 25 == 0 && t > 0.0 {
                    tr.platform_step(t);
                }
            }
            k += 1;
        }
    }

    #[test]
    fn calibrated_spread_in_the_site_sets_the_priors() {
        let cfg = TrackerConfig::default();
        let mut site = Site::default();
        let prior = |site: &Site| {
            let mut tr = Tracker::new(site, cfg);
            tr.init(0.0, 0.0, 0.0, 0.3);
            let p = tr.estimate().unwrap().p;
            (
                p[(IDX_SCALE, IDX_SCALE)].sqrt(),
                p[(IDX_BIAS, IDX_BIAS)].sqrt(),
            )
        };
        let (s, b) = prior(&site);
        assert!((s - cfg.scale_std).abs() < 1e-12 && (b - cfg.bias_std_rad).abs() < 1e-12);
        site.dead_reckoning = Some(crate::site::DeadReckoningSpread {
            stride_scale_std: 0.07,
            heading_bias_std_deg: 4.0,
            walks: 5,
        });
        let (s, b) = prior(&site);
        assert!((s - 0.07).abs() < 1e-12, "{s}");
        assert!((b - 4f64.to_radians()).abs() < 1e-12, "{b}");
    }

    #[test]
    fn delayed_fix_equals_on_time_fix() {
        let site = Site::default();
        let mk = || {
            let mut tr = Tracker::new(&site, TrackerConfig::default());
            tr.init(0.0, 0.0, 0.0, 0.3);
            tr
        };
        let cov = [[0.5, 0.1], [0.1, 0.7]];
        let (mut a, mut b) = (mk(), mk());
        // A: the fix measured at 5.0 s is applied at 5.0 s.
        feed(&mut a, 0.0, 5.0);
        a.apply_fix(5.0, 3.0, 4.0, cov).unwrap();
        feed(&mut a, 5.02, 12.0);
        // B: the same fix arrives 1.8 s late (cycle 0.8 s + network 1.0 s).
        feed(&mut b, 0.0, 6.8);
        b.apply_fix(5.0, 3.0, 4.0, cov).unwrap();
        feed(&mut b, 6.82, 12.0);
        let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
        assert!((ea.x - eb.x).amax() < 1e-9, "{} vs {}", ea.x, eb.x);
        assert!((ea.p - eb.p).amax() < 1e-9, "{} vs {}", ea.p, eb.p);
        assert_eq!(a.steps(), b.steps());
        // And the fix did something: without it the estimate differs.
        let mut c = mk();
        feed(&mut c, 0.0, 12.0);
        assert!((c.estimate().unwrap().x - ea.x).amax() > 0.1);
    }

    /// Between inputs the position walk follows what the user does: the walking one while
    /// steps come (the step in progress), the slow one once they stop and the accelerometer
    /// is quiet, the shuffling one when it is not.
    #[test]
    fn position_walk_follows_walking_still_and_shuffling() {
        let site = Site::default();
        let mut cfg = TrackerConfig::default();
        // Three different walks, so that each check can tell which one applied.
        cfg.noise.pos_walk_still_m_per_sqrt_s = 0.1;
        cfg.noise.pos_walk_walking_m_per_sqrt_s = 0.3;
        cfg.noise.pos_walk_moving_m_per_sqrt_s = 0.5;
        let noise = cfg.noise;
        let mut tr = Tracker::new(&site, cfg);
        tr.init(0.0, 0.0, 0.0, 0.3);
        let pos_var = |tr: &Tracker| tr.estimate().unwrap().p[(0, 0)];
        // Walking: steps every 0.5 s (no heading yet, so each step adds stride² too).
        for k in 1..=4 {
            tr.platform_step(0.5 * f64::from(k));
        }
        let (v0, t0) = (pos_var(&tr), tr.t_filter);
        tr.gyro(2.4, [0.0; 3]);
        let walking = pos_var(&tr) - v0;
        let q_walk = noise.pos_walk_walking_m_per_sqrt_s.powi(2) * (2.4 - t0);
        assert!((walking - q_walk).abs() < 1e-12, "{walking} vs {q_walk}");
        // Standing still, quiet accelerometer, 3 s after the last step.
        for k in 0..=100 {
            tr.accel(5.0 + 0.01 * f64::from(k), [0.0, 0.0, 9.81]);
        }
        let (v1, t1) = (pos_var(&tr), tr.t_filter);
        tr.accel(6.5, [0.0, 0.0, 9.81]);
        let still = pos_var(&tr) - v1;
        let q_still = noise.pos_walk_still_m_per_sqrt_s.powi(2) * (6.5 - t1);
        assert!((still - q_still).abs() < 1e-12, "{still} vs {q_still}");
        // Shuffling: a moving accelerometer without steps.
        for k in 0..=200 {
            let t = 7.0 + 0.01 * f64::from(k);
            tr.accel(t, [0.0, 0.0, 9.81 + libm::sin(60.0 * t)]);
        }
        let (v2, t2) = (pos_var(&tr), tr.t_filter);
        tr.accel(9.5, [0.0, 0.0, 9.81 + libm::sin(60.0 * 9.5)]);
        let shuffling = pos_var(&tr) - v2;
        let q_move = noise.pos_walk_moving_m_per_sqrt_s.powi(2) * (9.5 - t2);
        assert!(
            (shuffling - q_move).abs() < 1e-12,
            "{shuffling} vs {q_move}"
        );
    }

    #[test]
    fn last_step_is_reported_with_or_without_a_position() {
        let site = Site::default();
        let mut tr = Tracker::new(&site, TrackerConfig::default());
        assert_eq!(tr.last_step(), None);
        // No position yet (outdoors, no fix): the steps still count and are reported.
        for k in 1..=4 {
            assert!(
                tr.platform_step(0.5 * k as f64).is_none(),
                "no row without a position"
            );
        }
        let s = tr.last_step().expect("a step");
        assert_eq!(tr.steps(), 4);
        assert_eq!(s.t, 2.0);
        assert!((s.freq_hz - 2.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.stride_m, site.gait.stride_m(s.freq_hz));
        tr.init(2.0, 0.0, 0.0, 0.3);
        assert!(tr.platform_step(2.5).is_some());
        assert_eq!(tr.last_step().map(|s| s.t), Some(2.5));
    }

    #[test]
    fn policy_requests_first_position_then_on_threshold() {
        let site = Site::default();
        let mut tr = Tracker::new(
            &site,
            TrackerConfig {
                threshold_m: 1.0,
                ..Default::default()
            },
        );
        assert!(tr.wants_fix(0.0), "first position is always requested");
        tr.fix_requested(0.0);
        assert!(!tr.wants_fix(0.1), "never two requests at once");
        tr.apply_fix(0.0, 0.0, 0.0, [[0.04, 0.0], [0.0, 0.04]])
            .unwrap();
        assert!(!tr.wants_fix(0.5), "minimum interval");
        assert!(!tr.wants_fix(1.5), "uncertainty below threshold");
        feed(&mut tr, 0.0, 60.0);
        assert!(tr.semi_major_m() > 1.0);
        assert!(tr.wants_fix(60.0));
    }

    #[test]
    fn timed_ranges_apply_each_range_at_its_own_time() {
        let site = Site::default();
        let mk = || {
            let mut tr = Tracker::new(&site, TrackerConfig::default());
            tr.init(0.0, 0.0, 0.0, 0.3);
            tr
        };
        let obs = |ax: f64, ay: f64, d: f64| RangeObs {
            anchor_x_m: ax,
            anchor_y_m: ay,
            dz_m: 1.0,
            distance_m: d,
            std_m: 0.4,
            bias_slot: None,
        };
        // Ranges 0.3 m longer than the estimate predicts when they are measured.
        let near = |tr: &Tracker, ax: f64, ay: f64| {
            let p = tr.estimate().unwrap().position();
            obs(
                ax,
                ay,
                ((p.x - ax).powi(2) + (p.y - ay).powi(2) + 1.0).sqrt() + 0.3,
            )
        };
        // A: each range applied on time.
        let (mut a, mut b) = (mk(), mk());
        feed(&mut a, 0.0, 4.2);
        let r1 = near(&a, 10.0, 0.0);
        a.apply_ranges(4.2, &[r1]).unwrap();
        feed(&mut a, 4.22, 4.7);
        let r2 = near(&a, 0.0, 10.0);
        a.apply_ranges(4.7, &[r2]).unwrap();
        feed(&mut a, 4.72, 8.0);
        // B: both arrive together 1 s after the cycle, out of order; one fix counted.
        feed(&mut b, 0.0, 5.7);
        b.apply_timed_ranges(&[(4.7, r2), (4.2, r1), (f64::NAN, r1)])
            .unwrap();
        feed(&mut b, 5.72, 8.0);
        let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
        assert!((ea.x - eb.x).amax() < 1e-9, "{} vs {}", ea.x, eb.x);
        assert!((ea.p - eb.p).amax() < 1e-9, "{} vs {}", ea.p, eb.p);
        assert_eq!(b.fixes_applied(), 1);
        // Applying both at one time instead gives another estimate.
        let mut c = mk();
        feed(&mut c, 0.0, 5.7);
        c.apply_ranges(4.45, &[r1, r2]).unwrap();
        feed(&mut c, 5.72, 8.0);
        assert!((c.estimate().unwrap().x - eb.x).amax() > 1e-3);
    }

    /// Standing still at 50 Hz from `t0` to `t1` (s): a quiet accelerometer, no steps.
    fn stand(tr: &mut Tracker, t0: f64, t1: f64) {
        let mut k = libm::round(t0 * 50.0) as i64;
        while (k as f64) / 50.0 <= t1 + 1e-12 {
            tr.accel(k as f64 / 50.0, [0.0, 0.0, 9.81]);
            k += 1;
        }
    }

    fn range_to(a: (f64, f64), p: (f64, f64), bias_m: f64) -> RangeObs {
        RangeObs {
            anchor_x_m: a.0,
            anchor_y_m: a.1,
            dz_m: 0.0,
            distance_m: ((p.0 - a.0).powi(2) + (p.1 - a.1).powi(2)).sqrt() + bias_m,
            std_m: 0.3,
            bias_slot: None,
        }
    }

    fn error_m(tr: &Tracker, p: (f64, f64)) -> f64 {
        let e = tr.estimate().unwrap();
        ((e.x[0] - p.0).powi(2) + (e.x[1] - p.1).powi(2)).sqrt()
    }

    #[test]
    fn ranges_gated_cycle_after_cycle_restart_the_position() {
        let site = Site::default();
        let anchors = [(0.0, 0.0), (10.0, 0.0), (5.0, 9.0), (0.0, 9.0)];
        let truth = (5.0, 4.0);
        let mut tr = Tracker::new(&site, TrackerConfig::default());
        // 8 m off and sure of it: the ranges are gated (one may pass and pull it onto its
        // circle).
        tr.init(0.0, 13.0, 4.0, 0.3);
        let mut t = 0.0;
        for cycle in 1..=6 {
            stand(&mut tr, t + 0.02, cycle as f64 * 0.8);
            t = cycle as f64 * 0.8;
            let set: Vec<RangeObs> = anchors.iter().map(|&a| range_to(a, truth, 0.0)).collect();
            tr.apply_ranges(t, &set);
        }
        assert!(error_m(&tr, truth) < 0.3, "{} m off", error_m(&tr, truth));
    }

    #[test]
    fn one_anchor_gated_cycle_after_cycle_leaves_the_estimate_alone() {
        let site = Site::default();
        let truth = (5.0, 4.0);
        let mut tr = Tracker::new(&site, TrackerConfig::default());
        tr.init(0.0, truth.0, truth.1, 0.1);
        let mut t = 0.0;
        for cycle in 1..=10 {
            stand(&mut tr, t + 0.02, cycle as f64 * 0.8);
            t = cycle as f64 * 0.8;
            // Three good ranges and one 6 m long (a blocked line of sight).
            let mut set: Vec<RangeObs> = [(0.0, 0.0), (10.0, 0.0), (5.0, 9.0)]
                .iter()
                .map(|&a| range_to(a, truth, 0.0))
                .collect();
            set.push(range_to((0.0, 9.0), truth, 6.0));
            tr.apply_ranges(t, &set).unwrap();
        }
        let p = tr.estimate().unwrap().position_cov();
        assert!(error_m(&tr, truth) < 0.2, "{} m off", error_m(&tr, truth));
        assert!(p[(0, 0)] < 0.05 && p[(1, 1)] < 0.05, "{p}");
    }

    /// Feeds the walk to each fix's arrival time and applies it there, then on to `t_end`.
    fn walk_with_fixes(tr: &mut Tracker, fixes: &[(f64, f64, (f64, f64))], t_end: f64) {
        let cov = [[0.04, 0.0], [0.0, 0.04]];
        let mut t = 0.0;
        for &(arrive_s, measured_s, (x, y)) in fixes {
            feed(tr, t + 0.02, arrive_s);
            t = arrive_s;
            tr.apply_fix(measured_s, x, y, cov);
        }
        feed(tr, t + 0.02, t_end);
    }

    #[test]
    fn a_restart_at_a_late_fix_equals_it_on_time() {
        let site = Site::default();
        let mk = || {
            let mut tr = Tracker::new(&site, TrackerConfig::default());
            tr.init(0.0, 0.0, 0.0, 0.1);
            tr
        };
        // Fixes 30 m away: gated twice, then trusted (max_gated_fixes = 3); then one more
        // fix, measured after the restart.
        let far = |k: f64| (30.0 + k, 1.0);
        let on_time = [
            (4.0, 4.0, far(0.0)),
            (4.8, 4.8, far(0.1)),
            (5.6, 5.6, far(0.2)),
            (6.4, 6.4, far(0.3)),
        ];
        let late: Vec<_> = on_time.iter().map(|&(a, m, p)| (a + 1.8, m, p)).collect();
        let (mut a, mut b) = (mk(), mk());
        walk_with_fixes(&mut a, &on_time, 10.0);
        walk_with_fixes(&mut b, &late, 10.0);
        let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
        assert!(ea.x[0] > 25.0, "the restart happened: {}", ea.x);
        assert!((ea.x - eb.x).amax() < 1e-9, "{} vs {}", ea.x, eb.x);
        assert!((ea.p - eb.p).amax() < 1e-9, "{} vs {}", ea.p, eb.p);
        assert_eq!(a.fixes_applied(), b.fixes_applied());
    }

    #[test]
    fn steps_before_a_late_first_fix_move_the_walker_on_from_it() {
        let site = Site::default();
        let cov = [[0.04, 0.0], [0.0, 0.04]];
        let (mut a, mut b) = (
            Tracker::new(&site, TrackerConfig::default()),
            Tracker::new(&site, TrackerConfig::default()),
        );
        // A: the first fix, measured at 5.0 s, applied then.
        feed(&mut a, 0.0, 5.0);
        a.apply_fix(5.0, 3.0, 4.0, cov).unwrap();
        feed(&mut a, 5.02, 9.0);
        // B: it arrives 1.8 s late, after three more steps.
        feed(&mut b, 0.0, 6.8);
        b.apply_fix(5.0, 3.0, 4.0, cov).unwrap();
        feed(&mut b, 6.82, 9.0);
        let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
        assert!((ea.x - eb.x).amax() < 1e-9, "{} vs {}", ea.x, eb.x);
        let d = ea.p - eb.p;
        assert!(
            d.amax() < 1e-9,
            "{}",
            d.fixed_view::<4, 4>(0, 0).clone_owned()
        );
    }

    #[test]
    fn a_fix_stamped_ahead_of_the_sensors_keeps_the_inputs_in_time_order() {
        let site = Site::default();
        let mut tr = Tracker::new(&site, TrackerConfig::default());
        tr.init(0.0, 0.0, 0.0, 0.3);
        feed(&mut tr, 0.0, 5.0);
        // A server clock 0.6 s ahead of the phone's.
        let e = tr.estimate().unwrap().position();
        tr.apply_fix(5.6, e.x + 0.3, e.y, [[0.25, 0.0], [0.0, 0.25]])
            .unwrap();
        feed(&mut tr, 5.02, 8.0);
        let t = tr.history.times_s();
        assert!(t.windows(2).all(|w| w[0] <= w[1]), "{t:?}");
        assert_eq!(tr.state().t, 8.0);
    }
}
