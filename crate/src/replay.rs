//! The replay driver behind `tofu replay` and `window.tofu.replay` (DESIGN.md, "`tofu replay`").
//!
//! It feeds a parsed trace through a [`Tracker`] in time order and collects the rows the
//! tracker would show. It lives in the core so that the CLI and the browser run the very
//! same code; the CLI only reads files and prints.

use crate::error::CoreError;
use crate::site::Site;
use crate::trace::{Event, EventKind};
use crate::tracker::{TrackRow, Tracker, TrackerConfig};

/// What the replay uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Dead reckoning only, from the first truth position ((0, 0) without one).
    Pdr,
    /// Ranging fixes only, one per cycle.
    Tof,
    /// Kalman filter with a fix every cycle.
    Fused,
    /// Kalman filter, a fix only when the 1-sigma semi-major axis exceeds the threshold.
    Ondemand,
}

impl std::str::FromStr for Mode {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pdr" => Ok(Mode::Pdr),
            "tof" => Ok(Mode::Tof),
            "fused" => Ok(Mode::Fused),
            "ondemand" => Ok(Mode::Ondemand),
            _ => Err(CoreError::BadOption {
                option: "mode".into(),
                message: format!("unknown mode `{s}` (pdr, tof, fused, ondemand)"),
            }),
        }
    }
}

/// Which fusion filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FilterKind {
    /// The range-level EKF (default).
    #[default]
    Ekf,
    /// The thesis's linear KF on position fixes (Table 5.1), as a reference.
    ThesisKf,
}

impl std::str::FromStr for FilterKind {
    type Err = CoreError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "ekf" => Ok(FilterKind::Ekf),
            "thesis-kf" => Ok(FilterKind::ThesisKf),
            _ => Err(CoreError::BadOption {
                option: "filter".into(),
                message: format!("unknown filter `{s}` (ekf, thesis-kf)"),
            }),
        }
    }
}

/// Replay options (DESIGN.md defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayOptions {
    /// Mode.
    pub mode: Mode,
    /// Filter.
    pub filter: FilterKind,
    /// On-demand threshold on the 1-sigma semi-major axis, m.
    pub threshold_m: f64,
    /// Ranging cycle length, s.
    pub cycle_s: f64,
    /// Network delay between the end of a cycle and the fix reaching the phone, s.
    pub network_delay_s: f64,
    /// Tracker parameters.
    pub tracker: TrackerConfig,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            mode: Mode::Pdr,
            filter: FilterKind::Ekf,
            threshold_m: 1.5,
            cycle_s: 0.8,
            network_delay_s: 0.2,
            tracker: TrackerConfig::default(),
        }
    }
}

impl ReplayOptions {
    /// Checks the numeric options.
    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |o: &str, m: &str| {
            Err(CoreError::BadOption {
                option: o.into(),
                message: m.into(),
            })
        };
        if !(self.threshold_m.is_finite() && self.threshold_m > 0.0) {
            return bad("threshold_m", "must be a positive number of metres");
        }
        if !(self.cycle_s.is_finite() && self.cycle_s > 0.0) {
            return bad("cycle_s", "must be a positive number of seconds");
        }
        if !(self.network_delay_s.is_finite() && self.network_delay_s >= 0.0) {
            return bad(
                "network_delay_s",
                "must be a non-negative number of seconds",
            );
        }
        Ok(())
    }
}

/// SUMMARY.json (DESIGN.md).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Summary {
    /// Fix requests the tracker sent.
    pub fixes_requested: u64,
    /// Fixes (or range sets) applied.
    pub fixes_applied: u64,
    /// Ranging measurements (echoes or ranges) used.
    pub ranging_measurements_used: u64,
    /// Ranging measurements in the trace.
    pub ranging_measurements_available: u64,
    /// Ranging cycles used.
    pub cycles_used: u64,
    /// Cycles holding at least one ranging measurement.
    pub cycles_available: u64,
    /// Steps.
    pub steps: u64,
    /// Distance walked by the step model, m.
    pub distance_walked_m: f64,
}

/// What a replay produced.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOutput {
    /// One row per estimate the tracker would show.
    pub rows: Vec<TrackRow>,
    /// Counters.
    pub summary: Summary,
}

/// Position std given to the start point of a `pdr` replay, m (a surveyed start mark).
pub const START_POS_STD_M: f64 = 0.3;

/// Feeds one sensor event to the tracker; returns the row it produced, if any.
pub fn feed_sensor(tracker: &mut Tracker, ev: &Event) -> Option<TrackRow> {
    match &ev.kind {
        EventKind::Accel(a) => tracker.accel(ev.t, *a),
        EventKind::Gyro(w) => {
            tracker.gyro(ev.t, *w);
            None
        }
        EventKind::Mag(m) => {
            tracker.mag(ev.t, *m);
            None
        }
        EventKind::Orientation(q) => {
            tracker.orientation(ev.t, *q);
            None
        }
        EventKind::Step => tracker.platform_step(ev.t),
        _ => None,
    }
}

/// Replays a trace. Only `pdr` is available until the ranging filters land; the other
/// modes answer a clear error.
pub fn replay(
    events: &[Event],
    site: &Site,
    opts: &ReplayOptions,
) -> Result<ReplayOutput, CoreError> {
    opts.validate()?;
    let mut cfg = opts.tracker;
    if events.iter().any(|e| matches!(e.kind, EventKind::Step)) {
        cfg.pdr.step_source = crate::pdr::dead_reckoning::StepSource::Platform;
    }
    let mut tracker = Tracker::new(site, cfg);
    let mut rows = Vec::new();
    let mut summary = Summary::default();
    summary.ranging_measurements_available = events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Tof(_) | EventKind::Range(_)))
        .count() as u64;
    summary.cycles_available = count_cycles(events, opts.cycle_s);
    match opts.mode {
        Mode::Pdr => {
            let t0 = events.first().map_or(0.0, |e| e.t);
            let (x0, y0) = events
                .iter()
                .find_map(|e| match e.kind {
                    EventKind::TruthPosition { x, y } => Some((x, y)),
                    _ => None,
                })
                .unwrap_or((0.0, 0.0));
            rows.extend(tracker.init(t0, x0, y0, START_POS_STD_M));
            for ev in events {
                rows.extend(feed_sensor(&mut tracker, ev));
            }
        }
        other => {
            return Err(CoreError::BadOption {
                option: "mode".into(),
                message: format!("mode {other:?} needs the ranging filters, not built yet"),
            })
        }
    }
    summary.steps = tracker.steps();
    summary.distance_walked_m = tracker.distance_walked_m();
    Ok(ReplayOutput { rows, summary })
}

/// Number of `cycle_s` windows, tiling the trace from t = 0, that hold at least one
/// ranging measurement.
pub fn count_cycles(events: &[Event], cycle_s: f64) -> u64 {
    let mut n = 0;
    let mut last: Option<i64> = None;
    for e in events {
        if matches!(e.kind, EventKind::Tof(_) | EventKind::Range(_)) {
            let k = libm::floor(e.t / cycle_s) as i64;
            if last != Some(k) {
                n += 1;
                last = Some(k);
            }
        }
    }
    n
}

/// TRACK.csv text: header `t,x,y,cov_xx,cov_xy,cov_yy,source,steps`, floats that round-trip.
pub fn track_csv(rows: &[TrackRow]) -> String {
    use crate::trace::fmt_f64 as f;
    let mut s = String::from("t,x,y,cov_xx,cov_xy,cov_yy,source,steps\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            f(r.t),
            f(r.x),
            f(r.y),
            f(r.cov_xx),
            f(r.cov_xy),
            f(r.cov_yy),
            r.source.as_str(),
            r.steps
        ));
    }
    s
}

/// SUMMARY.json text.
pub fn summary_json(s: &Summary) -> String {
    let v = serde_json::json!({
        "fixes_requested": s.fixes_requested,
        "fixes_applied": s.fixes_applied,
        "ranging_measurements_used": s.ranging_measurements_used,
        "ranging_measurements_available": s.ranging_measurements_available,
        "cycles_used": s.cycles_used,
        "cycles_available": s.cycles_available,
        "steps": s.steps,
        "distance_walked_m": s.distance_walked_m,
    });
    serde_json::to_string_pretty(&v).unwrap_or_default()
}
