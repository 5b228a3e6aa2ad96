//! The thesis's fusion (Table 5.1 linear KF on multilateration fixes), driven by the same
//! PDR front end as the tracker, for `--filter thesis-kf`.

use nalgebra::Vector2;

use crate::filter::ekf::semi_major_m;
use crate::filter::thesis_kf::{ThesisKf, ThesisKfParams};
use crate::pdr::dead_reckoning::{PdrFrontEnd, StepMotion};
use crate::policy::FixRequests;
use crate::site::Site;
use crate::trace::Event;
use crate::tracker::{Source, TrackRow, TrackerConfig};

/// PDR front end + Table 5.1 filter.
#[derive(Debug, Clone)]
pub struct ThesisDriver {
    fe: PdrFrontEnd,
    kf: Option<ThesisKf>,
    params: ThesisKfParams,
    t_pred: f64,
    t_last: f64,
    steps: u64,
    distance_m: f64,
    cfg: TrackerConfig,
    requests: FixRequests,
    /// Fixes applied so far.
    pub fixes_applied: u64,
}

impl ThesisDriver {
    /// A driver for a site.
    pub fn new(site: &Site, cfg: TrackerConfig) -> Self {
        Self {
            fe: PdrFrontEnd::new(cfg.pdr, site.frame, site.gait),
            kf: None,
            params: ThesisKfParams::default(),
            t_pred: f64::NEG_INFINITY,
            t_last: f64::NEG_INFINITY,
            steps: 0,
            distance_m: 0.0,
            cfg,
            requests: FixRequests::default(),
            fixes_applied: 0,
        }
    }

    fn row(&self, source: Source) -> Option<TrackRow> {
        let kf = self.kf.as_ref()?;
        Some(TrackRow {
            t: self.t_last,
            x: kf.x[0],
            y: kf.x[1],
            cov_xx: kf.p[(0, 0)],
            cov_xy: kf.p[(0, 1)],
            cov_yy: kf.p[(1, 1)],
            source,
            steps: self.steps,
        })
    }

    /// The clock reads `t` between sensor samples (a fix that arrives then); see
    /// `Tracker::advance_to`.
    pub fn advance_to(&mut self, t: f64) {
        if t.is_finite() && t > self.t_last {
            self.t_last = t;
        }
    }

    /// Feeds one sensor event.
    pub fn feed(&mut self, ev: &Event) -> Option<TrackRow> {
        if ev.t.is_finite() && ev.t > self.t_last {
            self.t_last = ev.t;
        }
        self.fe.feed(ev).and_then(|s| self.step(s))
    }

    fn step(&mut self, s: StepMotion) -> Option<TrackRow> {
        self.steps += 1;
        self.distance_m += s.stride_m;
        let b = s.bearing_rad?;
        let now = self.t_last;
        let kf = self.kf.as_mut()?;
        // x' = x + B·v with B·v the step's displacement over dT (Table 5.1).
        let d = Vector2::new(s.stride_m * libm::sin(b), s.stride_m * libm::cos(b));
        kf.predict(d, now - self.t_pred);
        self.t_pred = now;
        self.row(Source::Step)
    }

    /// The on-demand policy on the filter's own covariance.
    pub fn wants_fix(&mut self, t: f64) -> bool {
        if !self.requests.may_request(
            t,
            self.cfg.min_request_interval_s,
            self.cfg.request_timeout_s,
        ) {
            return false;
        }
        let Some(kf) = &self.kf else { return true };
        let p = kf.p
            + nalgebra::Matrix2::identity() * (self.params.q_m2_per_s * (t - self.t_pred).max(0.0));
        semi_major_m(&p) > self.cfg.threshold_m
    }

    /// Records a request.
    pub fn fix_requested(&mut self, t: f64) {
        self.requests.requested(t);
    }

    /// Applies a fix when it arrives (the thesis did not compensate the delay).
    pub fn apply_fix(&mut self, x: f64, y: f64) -> Option<TrackRow> {
        self.requests.settled();
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let now = self.t_last;
        match self.kf.as_mut() {
            None => {
                self.kf = Some(ThesisKf::new(Vector2::new(x, y), self.params));
            }
            Some(kf) => {
                kf.predict(Vector2::zeros(), now - self.t_pred);
                kf.update(Vector2::new(x, y));
            }
        }
        self.t_pred = now;
        self.fixes_applied += 1;
        self.row(Source::Fix)
    }

    /// The pending request failed.
    pub fn fix_failed(&mut self) {
        self.requests.settled();
    }

    /// Fix requests so far.
    pub fn fixes_requested(&self) -> u64 {
        self.requests.count()
    }

    /// Steps so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Distance walked by the step model, m.
    pub fn distance_walked_m(&self) -> f64 {
        self.distance_m
    }
}
