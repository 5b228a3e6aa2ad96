//! The tracker: one object that owns the PDR front end and the filter, fed with samples in
//! time order. The browser binding and the replay driver both drive this type.

use nalgebra::Vector2;

use crate::filter::ekf::{Estimate, ProcessNoise, IDX_BIAS, IDX_SCALE};
use crate::pdr::dead_reckoning::{PdrConfig, PdrFrontEnd, StepMotion};
use crate::site::{Frame, GaitParams, Site};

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
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            pdr: PdrConfig::default(),
            noise: ProcessNoise::default(),
            bias_std_rad: 10f64.to_radians(),
            scale_std: 0.10,
            still_after_s: 2.0,
            tick_s: 0.1,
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
}

impl Source {
    /// The name used in TRACK.csv.
    pub fn as_str(&self) -> &'static str {
        match self {
            Source::Init => "init",
            Source::Step => "step",
            Source::Fix => "fix",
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
    freq_hz: f64,
    distance_walked_m: f64,
}

impl Tracker {
    /// A tracker for a site (frame and gait profile come from the site file).
    pub fn new(site: &Site, cfg: TrackerConfig) -> Self {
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
            freq_hz: 0.0,
            distance_walked_m: 0.0,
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
        if !(t.is_finite() && x.is_finite() && y.is_finite() && pos_std_m.is_finite()) {
            return None;
        }
        let pos_std_m = pos_std_m.max(1e-3);
        self.est = Some(Estimate::new(
            Vector2::new(x, y),
            pos_std_m,
            self.cfg.bias_std_rad,
            self.cfg.scale_std,
        ));
        self.t_filter = t;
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

    /// Propagates the time noise up to `t` (random walks). Times that go back are ignored.
    fn propagate_to(&mut self, t: f64) {
        if !t.is_finite() || t <= self.t_filter {
            return;
        }
        let unseen_motion = self.not_walking(t) && !self.pdr.accel_quiet();
        if let Some(e) = self.est.as_mut() {
            e.predict_time(t - self.t_filter, unseen_motion, &self.cfg.noise);
        }
        self.t_filter = t;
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
        self.last_step_t = Some(s.t.max(self.last_step_t.unwrap_or(f64::NEG_INFINITY)));
        self.freq_hz = s.freq_hz;
        // The step happened at s.t, but the detector confirms it later; the filter is
        // already at the confirmation time, so the step is applied now (≤ 0.5 s late).
        let now = self.t_last;
        self.propagate_to(now);
        let scale = self.est.map_or(0.0, |e| e.x[IDX_SCALE]);
        self.distance_walked_m += (1.0 + scale).max(0.0) * s.stride_m;
        let est = self.est.as_mut()?;
        match s.bearing_rad {
            Some(b) => est.predict_step(s.stride_m, b, s.heading_std_rad, &self.cfg.noise),
            None => {
                // No heading yet: the step happened somewhere within a stride.
                est.p[(0, 0)] += s.stride_m * s.stride_m;
                est.p[(1, 1)] += s.stride_m * s.stride_m;
            }
        }
        self.row(Source::Step)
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
        }
    }
}
