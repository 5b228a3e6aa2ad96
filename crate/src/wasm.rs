//! The browser binding: a thin `wasm-bindgen` shell over the core (wasm32 only).
//!
//! Nothing here computes anything the native core does not: each function parses its
//! JavaScript input, calls the core, and converts the answer into plain JS values.
//! Errors become JS `Error` objects whose message is the core error's text (which names
//! the line or field at fault). Built by `scripts/build-web` into `web/pkg/tofu_core.js`
//! (`wasm-bindgen --target web`); tested in headless Chromium by `crate/tests/wasm_*.rs`.
//!
//! JS API (see web/js/app.js for its use):
//! - `new Tracker(siteJson, {threshold_m, mode})` — one opaque handle owning the core state;
//! - per-sample `accel/gyro/mag(t, x, y, z)`, `orientation(t, x, y, z, w)`,
//!   `platform_step(t)`, `gps(t, lat, lon, accuracy_m)`, all with their own time (s);
//! - `push_batch(kind, Float64Array)` with rows `[t, x, y, z]` (`[t, x, y, z, w]` for
//!   `orientation`), `push_jsonl(text)` for trace lines (demo stream);
//! - `state()`, `wants_fix(t)`, `fix_requested(t)`, `fix_failed()`,
//!   `apply_fix(fix, measured_at)`, `apply_ranges(ranges, measured_at)`, `take_rows()`;
//! - gait calibration: `calibration_start(t)`, `gps(t, lat, lon, accuracy_m)` during the
//!   walk, `calibration_progress()`, `calibration_stop(t, distance_m)` (NaN: GPS windows),
//!   `calibration_cancel()`;
//! - free functions `replay(trace, siteJson, opts)` and `replay_csv(...)`.

use serde::{Deserialize, Serialize};
use wasm_bindgen::prelude::*;

use crate::calibrate::gait::{CalibrationWalk, MAX_GPS_ACCURACY_M, MIN_GPS_WINDOW_M};
use crate::filter::ekf::RangeObs;
use crate::pdr::gait::{GaitCalibrator, GaitModel, GaitSegment};
use crate::ranging::AnchorRange;
use crate::replay::cycles::{anchor_obs, RangingConfig};
use crate::replay::{feed_sensor, replay as core_replay, track_csv, Mode, ReplayOptions};
use crate::site::{GaitParams, Site};
use crate::trace::{parse_line, parse_trace, EventKind};
use crate::tracker::{TrackRow, Tracker, TrackerConfig};

/// The version of the core crate (`Cargo.toml`), e.g. `"0.1.0"`.
#[wasm_bindgen]
pub fn core_version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// Event counts of a trace, as returned to JavaScript by [`parse_trace_summary`].
#[derive(Debug, Default, Serialize)]
struct TraceSummary {
    /// Every parsed event (blank lines and unknown types excluded).
    events: u32,
    /// Accelerometer samples.
    accel: u32,
    /// Gyroscope samples.
    gyro: u32,
    /// Magnetometer samples.
    mag: u32,
    /// Ground-truth events (positions and step counts).
    truth: u32,
}

/// Parses a JSON Lines trace and returns `{events, accel, gyro, mag, truth}` counts.
///
/// # Errors
/// A JS `Error` whose message names the first bad line, e.g.
/// ``trace line 2: field `x`: missing``.
#[wasm_bindgen]
pub fn parse_trace_summary(text: &str) -> Result<JsValue, JsValue> {
    let events = parse_trace(text).map_err(|e| js_error(&e.to_string()))?;
    let mut s = TraceSummary::default();
    for ev in &events {
        s.events = s.events.saturating_add(1);
        let counter = match ev.kind {
            EventKind::Accel(_) => &mut s.accel,
            EventKind::Gyro(_) => &mut s.gyro,
            EventKind::Mag(_) => &mut s.mag,
            EventKind::TruthPosition { .. } | EventKind::TruthSteps(_) => &mut s.truth,
            _ => continue,
        };
        *counter = counter.saturating_add(1);
    }
    to_js(&s)
}

/// A JS `Error` carrying `message`.
fn js_error(message: &str) -> JsValue {
    js_sys::Error::new(message).into()
}

/// Plain JS objects, `None` (and non-finite numbers) as `null`. The value crosses as JSON
/// text through the browser's `JSON.parse`: serde_json prints the shortest representation
/// that round-trips, so every f64 arrives bit-exact, and the module stays small (the JSON
/// code is in it anyway for site files and traces).
fn to_js<T: Serialize>(v: &T) -> Result<JsValue, JsValue> {
    let text = serde_json::to_string(v).map_err(|e| js_error(&e.to_string()))?;
    js_sys::JSON::parse(&text)
}

/// Reads a JS value that is either a JSON string or a plain object.
fn from_js<T: for<'de> Deserialize<'de>>(v: JsValue, what: &str) -> Result<T, JsValue> {
    let text = match v.as_string() {
        Some(s) => s,
        None => js_sys::JSON::stringify(&v)
            .map_err(|_| js_error(&format!("{what}: not JSON-serialisable")))?
            .into(),
    };
    serde_json::from_str(&text).map_err(|e| js_error(&format!("{what}: {e}")))
}

// ---------------------------------------------------------------- replay

/// `opts` of [`replay`]; every field optional (DESIGN.md defaults).
#[derive(Debug, Default, Deserialize)]
struct ReplayOpts {
    mode: Option<String>,
    threshold_m: Option<f64>,
    cycle_s: Option<f64>,
    network_delay_s: Option<f64>,
    filter: Option<String>,
}

fn replay_options(opts: JsValue) -> Result<ReplayOptions, JsValue> {
    let o: ReplayOpts = if opts.is_undefined() || opts.is_null() {
        ReplayOpts::default()
    } else {
        from_js(opts, "replay options")?
    };
    let mut r = ReplayOptions::default();
    if let Some(m) = o.mode {
        r.mode = m
            .parse()
            .map_err(|e: crate::CoreError| js_error(&e.to_string()))?;
    }
    if let Some(f) = o.filter {
        r.filter = f
            .parse()
            .map_err(|e: crate::CoreError| js_error(&e.to_string()))?;
    }
    r.threshold_m = o.threshold_m.unwrap_or(r.threshold_m);
    r.cycle_s = o.cycle_s.unwrap_or(r.cycle_s);
    r.network_delay_s = o.network_delay_s.unwrap_or(r.network_delay_s);
    Ok(r)
}

fn run_replay(trace: &str, site_json: &str, opts: JsValue) -> Result<Vec<TrackRow>, JsValue> {
    let site = Site::from_json(site_json).map_err(|e| js_error(&e.to_string()))?;
    let events = parse_trace(trace).map_err(|e| js_error(&e.to_string()))?;
    let opts = replay_options(opts)?;
    core_replay(&events, &site, &opts)
        .map(|o| o.rows)
        .map_err(|e| js_error(&e.to_string()))
}

/// One TRACK.csv row as a JS object.
#[derive(Serialize)]
struct JsRow {
    t: f64,
    x: f64,
    y: f64,
    cov_xx: f64,
    cov_xy: f64,
    cov_yy: f64,
    source: &'static str,
    steps: f64,
}

impl From<&TrackRow> for JsRow {
    fn from(r: &TrackRow) -> Self {
        Self {
            t: r.t,
            x: r.x,
            y: r.y,
            cov_xx: r.cov_xx,
            cov_xy: r.cov_xy,
            cov_yy: r.cov_yy,
            source: r.source.as_str(),
            steps: r.steps as f64,
        }
    }
}

/// Replays a whole trace through the core's replay driver (the code behind `tofu replay`):
/// `replay(traceText, siteJson, {mode, threshold_m, cycle_s, network_delay_s, filter})` →
/// `[{t, x, y, cov_xx, cov_xy, cov_yy, source, steps}]`.
///
/// # Errors
/// A JS `Error` naming the bad trace line, site field or option.
#[wasm_bindgen]
pub fn replay(trace: &str, site_json: &str, opts: JsValue) -> Result<JsValue, JsValue> {
    let rows: Vec<JsRow> = run_replay(trace, site_json, opts)?
        .iter()
        .map(JsRow::from)
        .collect();
    to_js(&rows)
}

/// The same replay as [`replay`], as TRACK.csv text (byte-comparable with `tofu replay --out`).
///
/// # Errors
/// As [`replay`].
#[wasm_bindgen]
pub fn replay_csv(trace: &str, site_json: &str, opts: JsValue) -> Result<String, JsValue> {
    Ok(track_csv(&run_replay(trace, site_json, opts)?))
}

// ---------------------------------------------------------------- the live tracker

/// `opts` of the [`WasmTracker`] constructor.
#[derive(Debug, Default, Deserialize)]
struct TrackerOpts {
    threshold_m: Option<f64>,
    /// `ondemand` (default), `pdr` (never ask for fixes) or `fused` (ask every cycle).
    mode: Option<String>,
}

/// A fix as the server sends it (DESIGN.md, `POST /api/v1/devices/{id}/fixes`).
#[derive(Debug, Deserialize)]
struct FixIn {
    x: f64,
    y: f64,
    cov: [[f64; 2]; 2],
}

/// Either the whole 200 body `{"fix": {...}}` or the fix object itself.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum FixBody {
    Wrapped { fix: FixIn },
    Bare(FixIn),
}

/// A range as the server sends it.
#[derive(Debug, Deserialize)]
struct RangeIn {
    anchor: String,
    distance_m: f64,
    std_m: f64,
    /// When this anchor ranged, s before the response (the server's extension).
    #[serde(default)]
    measured_s_before_response: Option<f64>,
    /// The anchor's bias is not calibrated (the server's extension; absent: calibrated).
    #[serde(default)]
    bias_unknown: bool,
}

/// Either the 503 body `{"ranges": [...], "measured_s_before_response"}` or the array itself.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum RangesBody {
    Wrapped {
        ranges: Vec<RangeIn>,
        #[serde(default)]
        measured_s_before_response: Option<f64>,
    },
    Bare(Vec<RangeIn>),
}

/// The state `window.tofu.state()` shows (DESIGN.md field names) plus a few readouts.
#[derive(Serialize)]
struct JsState {
    t: Option<f64>,
    x: Option<f64>,
    y: Option<f64>,
    cov_xx: Option<f64>,
    cov_xy: Option<f64>,
    cov_yy: Option<f64>,
    heading_rad: Option<f64>,
    steps: f64,
    step_hz: f64,
    speed_mps: f64,
    mode: &'static str,
    fixes_requested: f64,
    fixes_applied: f64,
    /// 1-sigma semi-major axis, m (null before the first position).
    semi_major_m: Option<f64>,
    /// |a| of the latest accelerometer sample, m/s².
    accel_mps2: Option<f64>,
    /// |g| of the low-passed accelerometer (gravity estimate), m/s².
    gravity_mps2: Option<f64>,
    heading_bias_rad: f64,
    stride_scale: f64,
    distance_walked_m: f64,
    gait_slope: f64,
    gait_intercept: f64,
    /// True while a gait calibration walk is being recorded.
    calibrating: bool,
}

/// Gravity low-pass time constant, s (a first-order filter separating the ~2 Hz step
/// motion from the slowly turning gravity vector).
const GRAVITY_TAU_S: f64 = 1.0;

/// The phone's tracker (JS class `Tracker`): owns the core [`Tracker`], the site, the
/// gait calibration and the rows not yet taken by the page.
#[wasm_bindgen(js_name = Tracker)]
pub struct WasmTracker {
    site: Site,
    tracker: Tracker,
    mode: Mode,
    rows: Vec<TrackRow>,
    last_accel: Option<[f64; 3]>,
    gravity: Option<(f64, [f64; 3])>,
    calibrator: GaitCalibrator,
    walk: Option<CalibrationWalk>,
    /// The cumulative fit and the gait profile from before the last calibration that
    /// applied one, for [`Self::calibration_undo`].
    undo: Option<(GaitCalibrator, GaitParams)>,
}

/// Keep at most this many untaken rows (a page that never calls `take_rows`).
const MAX_ROWS: usize = 10_000;

#[wasm_bindgen(js_class = Tracker)]
impl WasmTracker {
    /// `new Tracker(siteJson, {threshold_m, mode})`.
    ///
    /// # Errors
    /// A JS `Error` naming the bad site field or option.
    #[wasm_bindgen(constructor)]
    pub fn new(site_json: &str, opts: JsValue) -> Result<WasmTracker, JsValue> {
        let site = Site::from_json(site_json).map_err(|e| js_error(&e.to_string()))?;
        let o: TrackerOpts = if opts.is_undefined() || opts.is_null() {
            TrackerOpts::default()
        } else {
            from_js(opts, "tracker options")?
        };
        let mode = match o.mode.as_deref().unwrap_or("ondemand") {
            "tof" => {
                return Err(js_error(
                    "mode `tof` needs no tracker (pdr, ondemand, fused)",
                ))
            }
            m => m
                .parse()
                .map_err(|e: crate::CoreError| js_error(&e.to_string()))?,
        };
        let mut cfg = TrackerConfig::default();
        if let Some(th) = o.threshold_m {
            if !crate::policy::is_threshold_m(th) {
                return Err(js_error(&format!(
                    "threshold_m {}",
                    crate::policy::THRESHOLD_M_RULE
                )));
            }
            cfg.threshold_m = th;
        }
        Ok(WasmTracker {
            tracker: Tracker::new(&site, cfg),
            site,
            mode,
            rows: Vec::new(),
            last_accel: None,
            gravity: None,
            calibrator: GaitCalibrator::new(),
            walk: None,
            undo: None,
        })
    }

    fn keep(&mut self, row: Option<TrackRow>) -> bool {
        let Some(r) = row else { return false };
        if self.rows.len() >= MAX_ROWS {
            self.rows.drain(..MAX_ROWS / 2);
        }
        self.rows.push(r);
        true
    }

    /// Hands the step the tracker applied since it had `steps_before` steps (with or
    /// without a position to move) to an ongoing calibration walk.
    fn record_step(&mut self, steps_before: u64) {
        if self.tracker.steps() > steps_before {
            if let (Some(w), Some(s)) = (self.walk.as_mut(), self.tracker.last_step()) {
                w.step(s);
            }
        }
    }

    fn note_accel(&mut self, t: f64, a: [f64; 3]) {
        if !(t.is_finite() && a.iter().all(|v| v.is_finite())) {
            return;
        }
        self.last_accel = Some(a);
        // First-order low-pass g += α(a − g), α = 1 − exp(−Δt/τ).
        self.gravity = Some(match self.gravity {
            Some((t0, g)) if t > t0 => {
                let al = 1.0 - libm::exp(-(t - t0) / GRAVITY_TAU_S);
                (t, [0, 1, 2].map(|i| g[i] + al * (a[i] - g[i])))
            }
            Some(prev) => prev,
            None => (t, a),
        });
    }

    /// Accelerometer sample at `t` (s), m/s² with gravity. True when a step was applied.
    pub fn accel(&mut self, t: f64, x: f64, y: f64, z: f64) -> bool {
        self.note_accel(t, [x, y, z]);
        let before = self.tracker.steps();
        let r = self.tracker.accel(t, [x, y, z]);
        self.record_step(before);
        self.keep(r)
    }

    /// Gyroscope sample at `t` (s), rad/s.
    pub fn gyro(&mut self, t: f64, x: f64, y: f64, z: f64) {
        self.tracker.gyro(t, [x, y, z]);
    }

    /// Magnetometer sample at `t` (s), µT.
    pub fn mag(&mut self, t: f64, x: f64, y: f64, z: f64) {
        self.tracker.mag(t, [x, y, z]);
    }

    /// Orientation quaternion `[x, y, z, w]` (device → East-North-Up) at `t` (s).
    pub fn orientation(&mut self, t: f64, x: f64, y: f64, z: f64, w: f64) {
        self.tracker.orientation(t, [x, y, z, w]);
    }

    /// A platform step event at `t` (s). True when the step was applied.
    pub fn platform_step(&mut self, t: f64) -> bool {
        let before = self.tracker.steps();
        let r = self.tracker.platform_step(t);
        self.record_step(before);
        self.keep(r)
    }

    /// A GPS fix at `t` (s; the position's own time), latitude and longitude in degrees,
    /// `accuracy_m` its horizontal 1-sigma radius (m), every fix as the browser reports it:
    /// an ongoing gait calibration walk records it (the core skips fixes worse than 10 m
    /// when it builds its windows). True when a walk recorded it, false when no walk is
    /// in progress.
    ///
    /// # Errors
    /// A non-finite value, a latitude beyond ±90°, a longitude beyond ±180° or a negative
    /// accuracy (the message names the field); nothing is recorded.
    pub fn gps(&mut self, t: f64, lat: f64, lon: f64, accuracy_m: f64) -> Result<bool, JsValue> {
        // Validated even without a walk, so that bad input shows up at once.
        let mut probe = CalibrationWalk::new();
        let w = self.walk.as_mut().unwrap_or(&mut probe);
        w.gps(t, lat, lon, accuracy_m)
            .map_err(|e| js_error(&e.to_string()))?;
        Ok(self.walk.is_some())
    }

    /// A batch of samples of one `kind` (`accel`, `gyro`, `mag`: rows `[t, x, y, z]`;
    /// `orientation`: rows `[t, x, y, z, w]`; `step`: rows `[t]`), flat. Returns the
    /// number of steps applied.
    ///
    /// # Errors
    /// An unknown kind, or a length that is not a whole number of rows.
    pub fn push_batch(&mut self, kind: &str, flat: &[f64]) -> Result<u32, JsValue> {
        let width = match kind {
            "accel" | "gyro" | "mag" => 4,
            "orientation" => 5,
            "step" => 1,
            _ => {
                return Err(js_error(&format!(
                    "unknown sample kind `{kind}` (accel, gyro, mag, orientation, step)"
                )))
            }
        };
        if flat.len() % width != 0 {
            return Err(js_error(&format!(
                "{kind} batch: {} values is not a multiple of {width}",
                flat.len()
            )));
        }
        let mut steps = 0u32;
        for r in flat.chunks_exact(width) {
            let stepped = match kind {
                "accel" => self.accel(r[0], r[1], r[2], r[3]),
                "gyro" => {
                    self.gyro(r[0], r[1], r[2], r[3]);
                    false
                }
                "mag" => {
                    self.mag(r[0], r[1], r[2], r[3]);
                    false
                }
                "orientation" => {
                    self.orientation(r[0], r[1], r[2], r[3], r[4]);
                    false
                }
                _ => self.platform_step(r[0]),
            };
            steps += u32::from(stepped);
        }
        Ok(steps)
    }

    /// Feeds trace JSON Lines (the demo walk stream) through the same code as `tofu replay`
    /// (sensor lines only; truth, tof and range lines are left to the page). Bad lines are
    /// skipped. `t_offset_s` is added to each line's `t`. Returns the steps applied.
    pub fn push_jsonl(&mut self, text: &str, t_offset_s: f64) -> u32 {
        let off = if t_offset_s.is_finite() {
            t_offset_s
        } else {
            0.0
        };
        let mut steps = 0;
        for (i, line) in text.lines().enumerate() {
            let Ok(Some(mut ev)) = parse_line(i + 1, line) else {
                continue;
            };
            ev.t += off;
            if let EventKind::Accel(a) = ev.kind {
                self.note_accel(ev.t, a);
            }
            let before = self.tracker.steps();
            let r = feed_sensor(&mut self.tracker, &ev);
            self.record_step(before);
            steps += u32::from(self.keep(r));
        }
        steps
    }

    /// Sets the first position at `t` (s) with a 1-sigma `pos_std_m` (a known start point).
    pub fn init(&mut self, t: f64, x: f64, y: f64, pos_std_m: f64) -> bool {
        let r = self.tracker.init(t, x, y, pos_std_m);
        self.keep(r)
    }

    /// On-demand policy at `t` (s): true when a fix should be requested now.
    pub fn wants_fix(&mut self, t: f64) -> bool {
        match self.mode {
            Mode::Pdr | Mode::Tof => false,
            Mode::Ondemand => self.tracker.wants_fix(t),
            // Every cycle: the policy with a vanishing threshold (still one request at a time).
            Mode::Fused => {
                let th = self.tracker.config().threshold_m;
                self.tracker.set_threshold_m(1e-9);
                let w = self.tracker.wants_fix(t);
                self.tracker.set_threshold_m(th);
                w
            }
        }
    }

    /// The 1-sigma semi-major axis predicted to `t` (s), m: what `wants_fix(t)` compares with
    /// the threshold (NaN before the first position).
    pub fn semi_major_at(&self, t: f64) -> f64 {
        self.tracker.semi_major_at(t).unwrap_or(f64::NAN)
    }

    /// Records that a fix was requested at `t` (s).
    pub fn fix_requested(&mut self, t: f64) {
        self.tracker.fix_requested(t);
    }

    /// Records that the pending request failed (timeout, offline, error).
    pub fn fix_failed(&mut self) {
        self.tracker.fix_failed();
    }

    /// Applies a fix (`{"fix": {x, y, cov}}` or `{x, y, cov}`, object or JSON text)
    /// measured at phone time `measured_at` (s). True when the fix was used.
    ///
    /// # Errors
    /// A fix that is not of that shape.
    pub fn apply_fix(&mut self, fix: JsValue, measured_at: f64) -> Result<bool, JsValue> {
        let f = match from_js::<FixBody>(fix, "fix") {
            Ok(FixBody::Wrapped { fix } | FixBody::Bare(fix)) => fix,
            Err(e) => {
                self.tracker.fix_failed();
                return Err(e);
            }
        };
        let r = self.tracker.apply_fix(measured_at, f.x, f.y, f.cov);
        Ok(self.keep(r))
    }

    /// Applies ranges (`[{anchor, distance_m, std_m}]` or a 503 body carrying them)
    /// measured at phone time `measured_at` (s): range-level fusion with any number of
    /// anchors. When the body and its ranges carry `measured_s_before_response`, each range
    /// is applied at the time its anchor ranged. Unknown anchors are dropped. True when a
    /// range was used.
    ///
    /// # Errors
    /// Ranges that are not of that shape.
    pub fn apply_ranges(&mut self, ranges: JsValue, measured_at: f64) -> Result<bool, JsValue> {
        let (list, body_ago) = match from_js::<RangesBody>(ranges, "ranges") {
            Ok(RangesBody::Wrapped {
                ranges,
                measured_s_before_response,
            }) => (ranges, measured_s_before_response),
            Ok(RangesBody::Bare(ranges)) => (ranges, None),
            Err(e) => {
                self.tracker.fix_failed();
                return Err(e);
            }
        };
        let cfg = RangingConfig::default();
        let timed: Vec<(f64, RangeObs)> = list
            .into_iter()
            .filter(|r| r.distance_m.is_finite() && r.std_m.is_finite() && r.std_m > 0.0)
            .filter_map(|r| {
                // Each range at the time its anchor ranged, when the body says so: the
                // body's measured_at is `measured_s_before_response` before the answer.
                let t = match (body_ago, r.measured_s_before_response) {
                    (Some(b), Some(a)) if (b - a).is_finite() => measured_at + (b - a),
                    _ => measured_at,
                };
                let ar = AnchorRange {
                    anchor: r.anchor,
                    distance_m: r.distance_m,
                    std_m: r.std_m,
                    n_used: 1,
                    n_rejected: 0,
                    bias_unknown: r.bias_unknown,
                };
                anchor_obs(&self.site, &ar, &cfg).map(|o| (t, o))
            })
            .collect();
        // Settles the request whatever happens; no finite time or no range: nothing used.
        let r = self.tracker.apply_timed_ranges(&timed);
        Ok(self.keep(r))
    }

    /// Sets the on-demand threshold on the 1-sigma semi-major axis, m (ignored unless > 0).
    pub fn set_threshold_m(&mut self, threshold_m: f64) {
        self.tracker.set_threshold_m(threshold_m);
    }

    /// Sets the gait profile: stride = slope·f + intercept (m, f in steps/s).
    pub fn set_gait(&mut self, slope: f64, intercept: f64) {
        if slope.is_finite() && intercept.is_finite() {
            self.tracker.set_gait(GaitParams { slope, intercept });
        }
    }

    /// The tracker state (DESIGN.md `window.tofu.state()` fields, plus readouts).
    ///
    /// # Errors
    /// Only if the state cannot be converted (never in practice).
    pub fn state(&self) -> Result<JsValue, JsValue> {
        let s = self.tracker.state();
        let has_pos = s.x.is_some();
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let g = self.tracker.pdr().gait();
        to_js(&JsState {
            t: s.t.is_finite().then_some(s.t),
            x: s.x,
            y: s.y,
            cov_xx: has_pos.then_some(s.cov_xx),
            cov_xy: has_pos.then_some(s.cov_xy),
            cov_yy: has_pos.then_some(s.cov_yy),
            heading_rad: s.heading_rad,
            steps: s.steps as f64,
            step_hz: s.step_hz,
            speed_mps: s.speed_mps,
            mode: match self.mode {
                Mode::Pdr => "pdr",
                Mode::Tof => "tof",
                Mode::Fused => "fused",
                Mode::Ondemand => "ondemand",
            },
            fixes_requested: s.fixes_requested as f64,
            fixes_applied: s.fixes_applied as f64,
            semi_major_m: has_pos.then(|| self.tracker.semi_major_m()),
            accel_mps2: self.last_accel.map(norm),
            gravity_mps2: self.gravity.map(|(_, g)| norm(g)),
            heading_bias_rad: s.heading_bias_rad,
            stride_scale: s.stride_scale,
            distance_walked_m: self.tracker.distance_walked_m(),
            gait_slope: g.slope,
            gait_intercept: g.intercept,
            calibrating: self.walk.is_some(),
        })
    }

    /// The rows emitted since the last call (`[{t, x, y, cov_xx, cov_xy, cov_yy, source,
    /// steps}]`), for the trail.
    ///
    /// # Errors
    /// Only if the rows cannot be converted (never in practice).
    pub fn take_rows(&mut self) -> Result<JsValue, JsValue> {
        let rows: Vec<JsRow> = self.rows.drain(..).map(|r| JsRow::from(&r)).collect();
        to_js(&rows)
    }

    /// Starts a gait calibration walk at `t` (s): the steps the tracker applies from now on,
    /// and the GPS fixes given to [`Self::gps`], are recorded (a walk in progress restarts).
    pub fn calibration_start(&mut self, _t: f64) {
        self.walk = Some(CalibrationWalk::new());
    }

    /// Takes back the last [`Self::calibration_stop`] that applied a fit (the page refuses
    /// an implausible one): its walk leaves the cumulative fit, and the gait profile from
    /// before it is applied again. True when there was one to take back.
    pub fn calibration_undo(&mut self) -> bool {
        let Some((calibrator, gait)) = self.undo.take() else {
            return false;
        };
        self.calibrator = calibrator;
        self.tracker.set_gait(gait);
        true
    }

    /// Ends a calibration walk without fitting anything. True when one was in progress.
    pub fn calibration_cancel(&mut self) -> bool {
        self.walk.take().is_some()
    }

    /// How far the calibration walk has come, or null when none is in progress:
    /// `{steps, fixes, good_fixes, walked_m, covered_m, windows, windows_m, max_accuracy_m,
    /// min_window_m}` — fixes received and those better than `max_accuracy_m` (m), the
    /// distance walked by the step model since the first good fix and between the first
    /// and last good fix (m), and the complete GPS windows of ≥ `min_window_m` walked so
    /// far with their GPS distance (m) (`crate::calibrate::gait`).
    ///
    /// # Errors
    /// Only if the object cannot be converted (never in practice).
    pub fn calibration_progress(&self) -> Result<JsValue, JsValue> {
        let Some(w) = self.walk.as_ref() else {
            return Ok(JsValue::NULL);
        };
        let p = w.progress();
        #[derive(Serialize)]
        struct Progress {
            steps: f64,
            fixes: f64,
            good_fixes: f64,
            walked_m: f64,
            covered_m: f64,
            windows: f64,
            windows_m: f64,
            max_accuracy_m: f64,
            min_window_m: f64,
        }
        to_js(&Progress {
            steps: p.steps as f64,
            fixes: p.fixes as f64,
            good_fixes: p.good_fixes as f64,
            walked_m: p.walked_m,
            covered_m: p.covered_m,
            windows: p.windows as f64,
            windows_m: p.windows_m,
            max_accuracy_m: MAX_GPS_ACCURACY_M,
            min_window_m: MIN_GPS_WINDOW_M,
        })
    }

    /// Ends the calibration walk and fits the gait profile. `distance_m` is the known
    /// distance walked; NaN (or no positive number) calibrates on GPS instead: the walk's
    /// fixes and steps become windows of at least 20 m walked between fixes better than
    /// 10 m, each window's GPS displacement a segment weighted by its fixes' accuracy
    /// (`calibrate::gait::segments_from_gps`, the code of `tofu calibrate gait`). The
    /// segments are added to the cumulative fit (thesis eq. 3.3 by weighted least squares,
    /// `pdr::gait`), the fitted profile is applied, and the answer is
    /// `{slope, intercept, model, segments, steps, distance_m, residual_rms_m, slope_se,
    /// intercept_se, source, windows, walk_steps, fit_steps, fixes, good_fixes}`:
    /// `segments` and `fit_steps` count everything the cumulative fit holds, `steps` and
    /// `distance_m` this walk's segments (for GPS: the steps inside its windows and the sum
    /// of their GPS distances), `windows` its number of segments, `walk_steps` every step of
    /// the walk, `source` `"distance"` or `"gps"`, the standard errors in m/(step/s) and m.
    ///
    /// # Errors
    /// No walk in progress, no steps, a GPS walk without a full window (the message says how
    /// far it got and to walk further outdoors), or a fit that fails. The walk ends either way.
    pub fn calibration_stop(&mut self, _t: f64, distance_m: f64) -> Result<JsValue, JsValue> {
        let w = self
            .walk
            .take()
            .ok_or_else(|| js_error("no calibration walk in progress"))?;
        if w.steps().is_empty() {
            return Err(js_error(
                "calibration: no steps were detected during the walk",
            ));
        }
        let gps = !(distance_m.is_finite() && distance_m > 0.0);
        let segs = if gps {
            w.gps_segments_for_fit()
                .map_err(|e| js_error(&e.to_string()))?
        } else {
            // A measured distance: ~1 % tape/floor-plan error, at least 0.1 m.
            let sigma_m = (0.01 * distance_m).max(0.1);
            vec![GaitSegment {
                distance_m,
                step_freqs_hz: w.steps().iter().map(|s| s.freq_hz).collect(),
                weight: 1.0 / (sigma_m * sigma_m),
            }]
        };
        // The walk joins the cumulative fit only when the fit succeeds.
        let mut trial = self.calibrator.clone();
        for s in &segs {
            trial.add(s);
        }
        let fit = trial.fit().map_err(|e| js_error(&e.to_string()))?;
        let before = core::mem::replace(&mut self.calibrator, trial);
        self.undo = Some((before, self.tracker.pdr().gait()));
        self.tracker.set_gait(fit.params);
        let progress = w.progress();
        #[derive(Serialize)]
        struct Out {
            slope: f64,
            intercept: f64,
            model: &'static str,
            segments: f64,
            steps: f64,
            distance_m: f64,
            residual_rms_m: f64,
            slope_se: f64,
            intercept_se: f64,
            source: &'static str,
            windows: f64,
            walk_steps: f64,
            fit_steps: f64,
            fixes: f64,
            good_fixes: f64,
        }
        to_js(&Out {
            slope: fit.params.slope,
            intercept: fit.params.intercept,
            model: match fit.model {
                GaitModel::Linear => "linear",
                GaitModel::Scale => "scale",
            },
            segments: fit.segments as f64,
            steps: segs.iter().map(|s| s.step_freqs_hz.len()).sum::<usize>() as f64,
            distance_m: segs.iter().map(|s| s.distance_m).sum(),
            residual_rms_m: fit.residual_rms_m,
            slope_se: fit.slope_se,
            intercept_se: fit.intercept_se,
            source: if gps { "gps" } else { "distance" },
            windows: segs.len() as f64,
            walk_steps: w.steps().len() as f64,
            fit_steps: fit.steps as f64,
            fixes: progress.fixes as f64,
            good_fixes: progress.good_fixes as f64,
        })
    }
}
