//! The PDR front end: turns raw sensor samples into step displacements.
//!
//! accelerometer → step detector (or the platform's step events) → cadence → gait profile
//! stride; gyro + magnetometer + gravity (+ orientation quaternion) → heading → site bearing
//! (DESIGN.md "Data flow"). The Kalman filter that integrates the steps lives in
//! [`crate::filter::ekf`]; the tracker joins the two.

use crate::pdr::cadence::Cadence;
use crate::pdr::heading::{HeadingConfig, HeadingFilter};
use crate::pdr::step::{StepDetector, StepDetectorConfig};
use crate::site::{Frame, GaitParams};
use crate::trace::{Event, EventKind};

/// Where steps come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StepSource {
    /// The accelerometer step detector, until a platform step event arrives; from then on
    /// platform steps only.
    #[default]
    Auto,
    /// Only the accelerometer step detector.
    Detector,
    /// Only platform `step` events.
    Platform,
}

/// Front-end parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PdrConfig {
    /// Step detector parameters.
    pub step: StepDetectorConfig,
    /// Heading filter parameters.
    pub heading: HeadingConfig,
    /// Where steps come from.
    pub step_source: StepSource,
}

impl PdrConfig {
    /// The config for replaying `events`: a recording that carries platform `step` events
    /// uses them alone from the start (the detector would count the walk's first steps
    /// before the first platform event arrives).
    pub fn for_trace(mut self, events: &[Event]) -> Self {
        if events.iter().any(|e| matches!(e.kind, EventKind::Step)) {
            self.step_source = StepSource::Platform;
        }
        self
    }
}

/// One step, ready for the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMotion {
    /// When the step happened, s.
    pub t: f64,
    /// Step frequency, steps/s.
    pub freq_hz: f64,
    /// Profile stride, m (gait profile at `freq_hz`).
    pub stride_m: f64,
    /// Site bearing of the step, rad (clockwise from the site's +y), if a heading is known.
    pub bearing_rad: Option<f64>,
    /// 1-sigma white heading error, rad.
    pub heading_std_rad: f64,
}

/// Cadence assumed for the first step of a walk, before any interval is known, steps/s
/// (a typical walking cadence, thesis Fig. 3.2 range 1.5–2.2).
const DEFAULT_CADENCE_HZ: f64 = 1.8;

/// Sensors in, steps out.
#[derive(Debug, Clone)]
pub struct PdrFrontEnd {
    cfg: PdrConfig,
    frame: Frame,
    gait: GaitParams,
    detector: StepDetector,
    heading: HeadingFilter,
    cadence: Cadence,
    platform_seen: bool,
    last_accel: Option<[f64; 3]>,
}

impl PdrFrontEnd {
    /// A front end for a site frame and gait profile.
    pub fn new(cfg: PdrConfig, frame: Frame, gait: GaitParams) -> Self {
        Self {
            cfg,
            frame,
            gait,
            detector: StepDetector::new(cfg.step),
            heading: HeadingFilter::new(cfg.heading),
            cadence: Cadence::default(),
            platform_seen: false,
            last_accel: None,
        }
    }

    /// The gait profile in use.
    pub fn gait(&self) -> GaitParams {
        self.gait
    }

    /// Replaces the gait profile (after a calibration).
    pub fn set_gait(&mut self, gait: GaitParams) {
        self.gait = gait;
    }

    /// The site frame in use.
    pub fn frame(&self) -> Frame {
        self.frame
    }

    /// Accelerometer sample (m/s², with gravity). Returns a step when the detector confirms one.
    pub fn accel(&mut self, t: f64, a: [f64; 3]) -> Option<StepMotion> {
        if a.iter().all(|v| v.is_finite()) {
            self.last_accel = Some(a);
        }
        self.heading.accel(t, a);
        let step = self.detector.push(t, a);
        let use_detector = match self.cfg.step_source {
            StepSource::Auto => !self.platform_seen,
            StepSource::Detector => true,
            StepSource::Platform => false,
        };
        match step {
            Some(s) if use_detector => Some(self.motion(s.t, Some(s.freq_hz))),
            _ => None,
        }
    }

    /// Gyroscope sample (rad/s).
    pub fn gyro(&mut self, t: f64, w: [f64; 3]) {
        self.heading.gyro(t, w);
    }

    /// Magnetometer sample (µT).
    pub fn mag(&mut self, t: f64, m: [f64; 3]) {
        self.heading.mag(t, m);
    }

    /// Absolute orientation quaternion `[x, y, z, w]`.
    pub fn orientation(&mut self, t: f64, q: [f64; 4]) {
        self.heading.orientation(t, q);
    }

    /// A platform step event. Returns the step unless the config uses the detector only.
    pub fn platform_step(&mut self, t: f64) -> Option<StepMotion> {
        if self.cfg.step_source == StepSource::Detector || !t.is_finite() {
            return None;
        }
        self.platform_seen = true;
        let f = self.cadence.step(t);
        Some(self.motion(t, f))
    }

    /// Feeds any sensor event (other kinds are ignored); returns a step when one is applied.
    pub fn feed(&mut self, ev: &Event) -> Option<StepMotion> {
        match &ev.kind {
            EventKind::Accel(a) => self.accel(ev.t, *a),
            EventKind::Gyro(w) => {
                self.gyro(ev.t, *w);
                None
            }
            EventKind::Mag(m) => {
                self.mag(ev.t, *m);
                None
            }
            EventKind::Orientation(q) => {
                self.orientation(ev.t, *q);
                None
            }
            EventKind::Step => self.platform_step(ev.t),
            _ => None,
        }
    }

    fn motion(&self, t: f64, freq_hz: Option<f64>) -> StepMotion {
        let f = freq_hz
            .filter(|f| f.is_finite() && *f > 0.0)
            .unwrap_or(DEFAULT_CADENCE_HZ);
        StepMotion {
            t,
            freq_hz: f,
            stride_m: self.gait.stride_m(f),
            bearing_rad: self
                .heading
                .heading_rad()
                .map(|h| self.frame.site_bearing_rad(h)),
            heading_std_rad: self.heading.heading_std_rad(),
        }
    }

    /// Magnetic bearing of the phone, rad, if known.
    pub fn heading_mag_rad(&self) -> Option<f64> {
        self.heading.heading_rad()
    }

    /// Site bearing of the phone, rad, if known.
    pub fn bearing_site_rad(&self) -> Option<f64> {
        self.heading
            .heading_rad()
            .map(|h| self.frame.site_bearing_rad(h))
    }

    /// True when the accelerometer is quiet (no walking motion).
    pub fn accel_quiet(&self) -> bool {
        self.detector.is_quiet()
    }

    /// The latest finite accelerometer sample, m/s².
    pub fn last_accel(&self) -> Option<[f64; 3]> {
        self.last_accel
    }
}
