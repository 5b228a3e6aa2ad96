//! The replay driver behind `tofu replay` and `window.tofu.replay` (DESIGN.md, "`tofu replay`").
//!
//! It feeds a parsed trace through a [`Tracker`] in time order and collects the rows the
//! tracker would show. It lives in the core so that the CLI and the browser run the very
//! same code; the CLI only reads files and prints.

pub mod cycles;
pub mod thesis;

use crate::error::CoreError;
use crate::filter::ekf::RangeObs;
use crate::ranging::multilat::MultilatError;
use crate::site::Site;
use crate::trace::{Event, EventKind};
use crate::tracker::{Source, TrackRow, Tracker, TrackerConfig};
use cycles::{
    anchor_obs, arrival_s, window_fix, window_index, window_ranges, windows, CycleWindow,
    RangingConfig,
};
use thesis::ThesisDriver;

/// What the replay uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Dead reckoning only, from the first truth position, at its time ((0, 0) from the
    /// first event without one).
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

/// Shortest ranging cycle, s: 10 ms, well under the 0.8 s of the testbed (thesis §1.2.4) and
/// the ≈ 0.2 s of an FTM burst; shorter cycles would split one anchor's echoes.
pub const MIN_CYCLE_S: f64 = 0.01;
/// Period of the on-demand policy's clock, s: the web app asks its tracker every 100 ms
/// (`setInterval(policy, 100)` in `web/js/app.js`), and `replay` does the same.
pub const POLICY_TICK_S: f64 = 0.1;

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
    /// Ranging pipeline parameters.
    pub ranging: RangingConfig,
    /// In `fused` mode, use only every k-th available cycle (the thesis's Fig. 5.10 sweep);
    /// 1 uses every cycle.
    pub every_kth: u32,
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
            ranging: RangingConfig::default(),
            every_kth: 1,
        }
    }
}

impl ReplayOptions {
    /// Sets the prior 1-sigma of the range bias of an anchor without a calibrated bias, m:
    /// the EKF's range-bias states and the noise the multilateration adds for such ranges
    /// (0 switches both off).
    pub fn set_range_bias_std_m(&mut self, std_m: f64) {
        self.tracker.noise.range_bias_std_m = std_m;
        self.ranging.multilat.unknown_bias_std_m = std_m;
    }

    /// Checks the numeric options.
    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |o: &str, m: &str| {
            Err(CoreError::BadOption {
                option: o.into(),
                message: m.into(),
            })
        };
        if !crate::policy::is_threshold_m(self.threshold_m) {
            return bad("threshold_m", crate::policy::THRESHOLD_M_RULE);
        }
        if !(self.cycle_s.is_finite() && self.cycle_s >= MIN_CYCLE_S) {
            return bad(
                "cycle_s",
                "must be a number of seconds of at least 0.01 (one ranging cycle)",
            );
        }
        if !(self.network_delay_s.is_finite() && self.network_delay_s >= 0.0) {
            return bad(
                "network_delay_s",
                "must be a non-negative number of seconds",
            );
        }
        // A fix reaches the phone a cycle plus the delay after it was measured, and the
        // filter can apply it only at a time its history still holds.
        if self.cycle_s + self.network_delay_s >= self.tracker.history_s {
            return bad(
                "cycle_s + network_delay_s",
                "must stay under the filter's history (30 s), the oldest time a late fix can \
                 still be applied at",
            );
        }
        let sb = self.tracker.noise.range_bias_std_m;
        if !(sb.is_finite() && (0.0..=crate::filter::ekf::MAX_RANGE_BIAS_STD_M).contains(&sb)) {
            return bad(
                "range_bias_std_m",
                "must be a number of metres in 0..=1000 (0 switches the range-bias states off)",
            );
        }
        let tau = self.tracker.noise.range_bias_time_s;
        if !(tau > 0.0) {
            return bad(
                "range_bias_time_s",
                "must be a positive number of seconds (inf: a constant bias)",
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
    /// Why the fixes that were not applied failed.
    pub fix_failures: FixFailures,
}

/// Why fixes (or range sets) that arrived were not applied, by cause (SUMMARY.json
/// `fix_failures`, an extension of DESIGN.md's fields).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FixFailures {
    /// The requested cycle measured nothing.
    pub no_measurements: u64,
    /// Fewer usable anchors than the solve needs.
    pub too_few_anchors: u64,
    /// Anchors (nearly) on a line, or on a plane in 3D.
    pub collinear_anchors: u64,
    /// Geometry too poor at the solution.
    pub ill_conditioned: u64,
    /// The solver did not converge.
    pub not_converged: u64,
    /// The fit left residuals that no range error explains.
    pub inconsistent: u64,
    /// The filter refused the fix or every range (its gate), or they came too late.
    pub refused_by_filter: u64,
}

impl FixFailures {
    /// Counts a failed solve.
    pub fn count(&mut self, e: &MultilatError) {
        let n = match e {
            MultilatError::TooFewAnchors { .. } => &mut self.too_few_anchors,
            MultilatError::CollinearAnchors { .. } => &mut self.collinear_anchors,
            MultilatError::IllConditioned { .. } => &mut self.ill_conditioned,
            MultilatError::NotConverged { .. } => &mut self.not_converged,
            MultilatError::Inconsistent { .. } => &mut self.inconsistent,
        };
        *n += 1;
    }

    /// Each cause with its SUMMARY.json name.
    pub fn by_cause(&self) -> [(&'static str, u64); 7] {
        [
            ("no_measurements", self.no_measurements),
            ("too_few_anchors", self.too_few_anchors),
            ("collinear_anchors", self.collinear_anchors),
            ("ill_conditioned", self.ill_conditioned),
            ("not_converged", self.not_converged),
            ("inconsistent", self.inconsistent),
            ("refused_by_filter", self.refused_by_filter),
        ]
    }

    /// All failures.
    pub fn total(&self) -> u64 {
        self.by_cause().iter().map(|c| c.1).sum()
    }
}

/// Ranging events of a trace that a site cannot use, by anchor id and by PHY rate key.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UnusableRanging {
    /// Echoes and ranges from anchors the site does not list.
    pub unknown_anchors: std::collections::BTreeMap<String, u64>,
    /// Echoes of known anchors at PHY rates without a `tof.ref0_cycles` entry.
    pub rates_without_ref0: std::collections::BTreeMap<String, u64>,
}

/// Counts the ranging events of `events` that `site` cannot use (a replay drops them).
pub fn unusable_ranging(events: &[Event], site: &Site) -> UnusableRanging {
    let mut u = UnusableRanging::default();
    for e in events {
        let anchor = match &e.kind {
            EventKind::Tof(echo) => &echo.anchor,
            EventKind::Range(r) => &r.anchor,
            _ => continue,
        };
        if site.anchor(anchor).is_none() {
            *u.unknown_anchors.entry(anchor.clone()).or_default() += 1;
        } else if let EventKind::Tof(echo) = &e.kind {
            if site.tof.ref0_for(echo.rate_mbps).is_none() {
                *u.rates_without_ref0
                    .entry(crate::site::rate_key(echo.rate_mbps))
                    .or_default() += 1;
            }
        }
    }
    u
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

/// The fusion a replay drives: the tracker's EKF or the thesis's KF.
enum Fusion {
    Ekf(Box<Tracker>),
    Thesis(Box<ThesisDriver>),
}

impl Fusion {
    fn feed(&mut self, ev: &Event) -> Option<TrackRow> {
        match self {
            Fusion::Ekf(t) => feed_sensor(t, ev),
            Fusion::Thesis(d) => d.feed(ev),
        }
    }
    fn wants_fix(&mut self, t: f64) -> bool {
        match self {
            Fusion::Ekf(tr) => tr.wants_fix(t),
            Fusion::Thesis(d) => d.wants_fix(t),
        }
    }
    fn fix_requested(&mut self, t: f64) {
        match self {
            Fusion::Ekf(tr) => tr.fix_requested(t),
            Fusion::Thesis(d) => d.fix_requested(t),
        }
    }
    fn fix_failed(&mut self) {
        match self {
            Fusion::Ekf(tr) => tr.fix_failed(),
            Fusion::Thesis(d) => d.fix_failed(),
        }
    }
    fn position(&self) -> Option<(f64, f64)> {
        match self {
            Fusion::Ekf(tr) => tr.estimate().map(|e| (e.x[0], e.x[1])),
            Fusion::Thesis(_) => None,
        }
    }
    /// Applies what a window measured, on its arrival at `t_arrival`: ranges directly (EKF,
    /// once it has a position) or a multilateration fix, each at its measurement time; the
    /// row is the estimate at the arrival (nothing is shown before it could be known).
    /// Failures are counted in `failures`.
    fn deliver(
        &mut self,
        site: &Site,
        w: &CycleWindow,
        t_arrival: f64,
        cfg: &RangingConfig,
        failures: &mut FixFailures,
    ) -> Option<TrackRow> {
        match self {
            Fusion::Ekf(tr) => tr.advance_to(t_arrival),
            Fusion::Thesis(d) => d.advance_to(t_arrival),
        }
        let ranges = window_ranges(site, w, cfg);
        let t_m = w.measured_at_s();
        let guess = self.position();
        match self {
            Fusion::Ekf(tr) if tr.estimate().is_some() => {
                let times = w.anchor_times_s();
                let timed: Vec<(f64, RangeObs)> = ranges
                    .iter()
                    .filter_map(|r| {
                        let t = times.get(&r.anchor).copied().unwrap_or(t_m);
                        anchor_obs(site, r, cfg).map(|o| (t, o))
                    })
                    .collect();
                let row = tr.apply_timed_ranges(&timed);
                if row.is_none() {
                    failures.refused_by_filter += 1;
                    tr.fix_failed();
                }
                row
            }
            Fusion::Ekf(tr) => match window_fix(site, &ranges, guess, cfg) {
                Ok(fix) => {
                    let row = tr.apply_fix(t_m, fix.x, fix.y, fix.cov);
                    failures.refused_by_filter += u64::from(row.is_none());
                    row
                }
                Err(e) => {
                    failures.count(&e);
                    tr.fix_failed();
                    None
                }
            },
            Fusion::Thesis(d) => match window_fix(site, &ranges, guess, cfg) {
                Ok(fix) => {
                    let row = d.apply_fix(fix.x, fix.y);
                    failures.refused_by_filter += u64::from(row.is_none());
                    row
                }
                Err(e) => {
                    failures.count(&e);
                    d.fix_failed();
                    None
                }
            },
        }
    }
    fn counters(&self) -> (u64, u64, u64, f64) {
        match self {
            Fusion::Ekf(t) => (
                t.fixes_requested(),
                t.fixes_applied(),
                t.steps(),
                t.distance_walked_m(),
            ),
            Fusion::Thesis(d) => (
                d.fixes_requested(),
                d.fixes_applied,
                d.steps(),
                d.distance_walked_m(),
            ),
        }
    }
}

/// What is due to arrive at the phone: a window's measurements, or the news that the
/// requested cycle measured nothing.
#[derive(Debug, Clone, Copy)]
struct Arrival {
    t: f64,
    window: Option<usize>,
}

/// Replays a trace in any mode (DESIGN.md, "`tofu replay`").
pub fn replay(
    events: &[Event],
    site: &Site,
    opts: &ReplayOptions,
) -> Result<ReplayOutput, CoreError> {
    opts.validate()?;
    let mut cfg = opts.tracker;
    cfg.threshold_m = opts.threshold_m;
    cfg.pdr = cfg.pdr.for_trace(events);
    let wins = windows(events, opts.cycle_s);
    let mut summary = Summary {
        ranging_measurements_available: wins.iter().map(|w| w.len() as u64).sum(),
        cycles_available: wins.len() as u64,
        ..Default::default()
    };
    let mut rows = Vec::new();
    if opts.mode == Mode::Pdr {
        let mut tracker = Tracker::new(site, cfg);
        // The run starts at the first truth position, at its own time (the estimate at t
        // uses nothing after t: a review saw a truth from t = 50 s placed at t = 0); a
        // trace without one starts at (0, 0) with its first event.
        let first_truth = events
            .iter()
            .position(|e| matches!(e.kind, EventKind::TruthPosition { .. }));
        if first_truth.is_none() {
            let t0 = events.first().map_or(0.0, |e| e.t);
            rows.extend(tracker.init(t0, 0.0, 0.0, START_POS_STD_M));
        }
        for (i, ev) in events.iter().enumerate() {
            if let (true, EventKind::TruthPosition { x, y }) = (first_truth == Some(i), &ev.kind) {
                rows.extend(tracker.init(ev.t, *x, *y, START_POS_STD_M));
            }
            rows.extend(feed_sensor(&mut tracker, ev));
        }
        summary.steps = tracker.steps();
        summary.distance_walked_m = tracker.distance_walked_m();
        return Ok(ReplayOutput { rows, summary });
    }
    let rcfg = opts.ranging;
    let mut fusion = match opts.filter {
        FilterKind::Ekf => Fusion::Ekf(Box::new(Tracker::new(site, cfg))),
        FilterKind::ThesisKf => Fusion::Thesis(Box::new(ThesisDriver::new(site, cfg))),
    };
    // tof mode: a tracker only for the step count shown beside each fix.
    let mut step_counter = Tracker::new(site, cfg);
    let mut last_fix: Option<(f64, f64)> = None;
    let mut arrivals: std::collections::VecDeque<Arrival> = match opts.mode {
        Mode::Tof | Mode::Fused => wins
            .iter()
            .enumerate()
            .filter(|(i, _)| {
                opts.mode == Mode::Tof || (*i as u32).is_multiple_of(opts.every_kth.max(1))
            })
            .map(|(i, w)| Arrival {
                t: arrival_s(w, opts.network_delay_s),
                window: Some(i),
            })
            .collect(),
        _ => Default::default(),
    };
    let mut pending = false;
    let mut used = vec![false; wins.len()];
    // After the last event (`None`), what is still due arrives too: the last cycle's fix
    // lands after the trace ends, and DESIGN.md has `tof` and `fused` use every available
    // cycle (its row is past the last truth row, so it scores nothing).
    // The on-demand policy runs on its own clock, every POLICY_TICK_S as the web app's loop
    // does, not at the trace's events: checked at each event, the time of a request (so
    // its cycle) depended on whether ranging measurements were there to be checked at, in
    // cycles the phone never asked for (a review).
    let mut tick: u64 = events
        .first()
        .map_or(0, |e| (e.t / POLICY_TICK_S).ceil().clamp(0.0, 1e15) as u64);
    for ev in events.iter().map(Some).chain([None]) {
        loop {
            let due_arrival = arrivals
                .front()
                .map(|a| a.t)
                .filter(|&t| ev.is_none_or(|ev| t <= ev.t));
            let t_tick = tick as f64 * POLICY_TICK_S;
            let due_tick = (opts.mode == Mode::Ondemand)
                .then_some(t_tick)
                .filter(|&t| ev.is_some_and(|ev| t <= ev.t));
            if let Some(t) = due_tick.filter(|&t| due_arrival.is_none_or(|a| t < a)) {
                tick += 1;
                if !pending && fusion.wants_fix(t) {
                    // The request gets the first cycle window that starts at or after t.
                    let Some(k) = window_index(t, opts.cycle_s, libm::ceil) else {
                        continue;
                    };
                    let window = wins.binary_search_by_key(&k, |w| w.k).ok();
                    // A cycle with no measurements arrives (empty) when it would have.
                    let empty = CycleWindow {
                        end_s: (k + 1) as f64 * opts.cycle_s,
                        ..Default::default()
                    };
                    let w = window.map_or(&empty, |i| &wins[i]);
                    fusion.fix_requested(t);
                    arrivals.push_back(Arrival {
                        t: arrival_s(w, opts.network_delay_s),
                        window,
                    });
                    pending = true;
                }
                continue;
            }
            if due_arrival.is_none() {
                break;
            }
            let a = arrivals.pop_front().expect("checked");
            pending = false;
            let Some(i) = a.window else {
                summary.fix_failures.no_measurements += 1;
                fusion.fix_failed();
                continue;
            };
            let w = &wins[i];
            used[i] = true;
            if opts.mode == Mode::Tof {
                let ranges = window_ranges(site, w, &rcfg);
                match window_fix(site, &ranges, last_fix, &rcfg) {
                    Ok(fix) => {
                        last_fix = Some((fix.x, fix.y));
                        summary.fixes_applied += 1;
                        rows.push(TrackRow {
                            t: a.t,
                            x: fix.x,
                            y: fix.y,
                            cov_xx: fix.cov[0][0],
                            cov_xy: fix.cov[0][1],
                            cov_yy: fix.cov[1][1],
                            source: Source::Fix,
                            steps: step_counter.steps(),
                        });
                    }
                    Err(e) => summary.fix_failures.count(&e),
                }
            } else {
                rows.extend(fusion.deliver(site, w, a.t, &rcfg, &mut summary.fix_failures));
            }
        }
        let Some(ev) = ev else { break };
        if opts.mode == Mode::Tof {
            feed_sensor(&mut step_counter, ev);
            continue;
        }
        rows.extend(fusion.feed(ev));
    }
    summary.cycles_used = used.iter().filter(|u| **u).count() as u64;
    summary.ranging_measurements_used = wins
        .iter()
        .zip(&used)
        .filter(|(_, u)| **u)
        .map(|(w, _)| w.len_known(site) as u64)
        .sum();
    if opts.mode == Mode::Tof {
        summary.fixes_requested = summary.cycles_used;
        summary.steps = step_counter.steps();
        summary.distance_walked_m = step_counter.distance_walked_m();
    } else {
        let (req, app, steps, dist) = fusion.counters();
        summary.fixes_requested = if opts.mode == Mode::Fused {
            summary.cycles_used
        } else {
            req
        };
        summary.fixes_applied = app;
        summary.steps = steps;
        summary.distance_walked_m = dist;
    }
    Ok(ReplayOutput { rows, summary })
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
        "fix_failures": s
            .fix_failures
            .by_cause()
            .iter()
            .map(|&(cause, n)| (cause.to_string(), serde_json::Value::from(n)))
            .collect::<serde_json::Map<_, _>>(),
    });
    serde_json::to_string_pretty(&v).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycles_shorter_than_the_minimum_are_refused() {
        let with = |cycle_s| ReplayOptions {
            cycle_s,
            ..Default::default()
        };
        assert!(with(MIN_CYCLE_S).validate().is_ok());
        for c in [1e-300, 0.001, 0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = with(c).validate().unwrap_err().to_string();
            assert!(e.contains("cycle_s") && e.contains("0.01"), "{c}: {e}");
        }
    }

    #[test]
    fn pdr_starts_at_the_first_truth_position_at_its_own_time() {
        let opts = crate::sim::SimOptions {
            duration_s: Some(60.0),
            ..Default::default()
        };
        let sim = crate::sim::simulate(2, crate::sim::Scenario::ThesisTestbed, &opts);
        let o = ReplayOptions::default();
        assert_eq!(o.mode, Mode::Pdr);
        // The truth of the first 30 s left out: the run starts at the first truth left, at
        // its time (a review saw the truth of t = 50 s placed at t = 0.003 s).
        let late: Vec<Event> = sim
            .events
            .iter()
            .filter(|e| !(matches!(e.kind, EventKind::TruthPosition { .. }) && e.t < 30.0))
            .cloned()
            .collect();
        let (t1, x1, y1) = late
            .iter()
            .find_map(|e| match e.kind {
                EventKind::TruthPosition { x, y } => Some((e.t, x, y)),
                _ => None,
            })
            .unwrap();
        assert!(t1 >= 30.0);
        let rows = replay(&late, &sim.site, &o).unwrap().rows;
        let first = &rows[0];
        assert_eq!(
            (first.t, first.x, first.y, first.source),
            (t1, x1, y1, Source::Init)
        );
        assert!(rows.iter().all(|r| r.t >= t1));
        // With the truth from the start, the run starts at the first event as before.
        let rows = replay(&sim.events, &sim.site, &o).unwrap().rows;
        assert_eq!(rows[0].t, sim.events[0].t);
    }

    #[test]
    fn ondemand_sees_nothing_of_the_cycles_it_did_not_ask_for() {
        // DESIGN.md: only measurements inside requested cycles may be used. Whether a cycle
        // it never asked for held measurements must not change when it asks either (the
        // policy was checked at every event, ranging ones too: a review moved a fix by a
        // cycle by deleting the ranges of a cycle before it).
        let opts = crate::sim::SimOptions {
            duration_s: Some(120.0),
            ..Default::default()
        };
        let sim = crate::sim::simulate(3, crate::sim::Scenario::ThesisTestbed, &opts);
        let o = ReplayOptions {
            mode: Mode::Ondemand,
            ..Default::default()
        };
        let out = replay(&sim.events, &sim.site, &o).unwrap();
        let asked: Vec<i64> = out
            .rows
            .iter()
            .filter(|r| r.source == Source::Fix)
            .map(|r| ((r.t - o.network_delay_s) / o.cycle_s).round() as i64 - 1)
            .collect();
        assert!(asked.len() >= 3, "{asked:?}");
        assert_eq!(out.summary.fixes_applied, out.summary.fixes_requested);
        let ranging = |e: &Event| matches!(e.kind, EventKind::Tof(_) | EventKind::Range(_));
        let only_asked: Vec<Event> = sim
            .events
            .iter()
            .filter(|e| !ranging(e) || asked.contains(&((e.t / o.cycle_s).floor() as i64)))
            .cloned()
            .collect();
        assert!(only_asked.len() < sim.events.len() / 2);
        let again = replay(&only_asked, &sim.site, &o).unwrap();
        assert_eq!(again.rows, out.rows);
        assert_eq!(again.summary.fixes_requested, out.summary.fixes_requested);
        assert_eq!(
            again.summary.ranging_measurements_used,
            out.summary.ranging_measurements_used
        );
    }

    #[test]
    fn tof_and_fused_use_every_available_cycle_the_last_one_too() {
        // DESIGN.md: "`tof` and `fused` use every available cycle". The last cycle's fix
        // arrives after the trace's last event (a review found 74 of 75 used): it is
        // delivered all the same, and its row comes after the trace.
        let opts = crate::sim::SimOptions {
            duration_s: Some(20.0),
            ..Default::default()
        };
        let sim = crate::sim::simulate(2, crate::sim::Scenario::ThesisTestbed, &opts);
        let t_end = sim.events.iter().map(|e| e.t).fold(f64::MIN, f64::max);
        for mode in [Mode::Tof, Mode::Fused] {
            let o = ReplayOptions {
                mode,
                ..Default::default()
            };
            let out = replay(&sim.events, &sim.site, &o).unwrap();
            let s = &out.summary;
            assert!(s.cycles_available > 20, "{mode:?}: {s:?}");
            assert_eq!(s.cycles_used, s.cycles_available, "{mode:?}");
            assert_eq!(
                s.ranging_measurements_used, s.ranging_measurements_available,
                "{mode:?}"
            );
            let last = out.rows.last().unwrap();
            assert!(
                last.source == Source::Fix && last.t > t_end,
                "{mode:?}: {last:?}"
            );
            // Measurements of an anchor the site does not list are ignored: not used.
            let mut fewer = sim.site.clone();
            let gone = fewer.anchors.pop().unwrap().id;
            let n_gone = sim
                .events
                .iter()
                .filter(|e| matches!(&e.kind, EventKind::Tof(t) if t.anchor == gone))
                .count() as u64;
            assert!(n_gone > 0);
            let s2 = replay(&sim.events, &fewer, &o).unwrap().summary;
            assert_eq!(
                s2.ranging_measurements_used,
                s2.ranging_measurements_available - n_gone,
                "{mode:?}"
            );
        }
    }

    #[test]
    fn fixes_arrive_at_their_nominal_times_so_a_truth_row_there_has_them() {
        // (k + 1)·0.8 + 0.2 in floating point is 2.6000000000000005 for k = 2: a truth row
        // at 2.6 s was scored against the estimate before the fix (a review).
        let opts = crate::sim::SimOptions {
            duration_s: Some(20.0),
            ..Default::default()
        };
        let sim = crate::sim::simulate(2, crate::sim::Scenario::ThesisTestbed, &opts);
        for mode in [Mode::Tof, Mode::Fused, Mode::Ondemand] {
            let o = ReplayOptions {
                mode,
                ..Default::default()
            };
            let out = replay(&sim.events, &sim.site, &o).unwrap();
            let fixes: Vec<f64> = out
                .rows
                .iter()
                .filter(|r| r.source == Source::Fix)
                .map(|r| r.t)
                .collect();
            assert!(!fixes.is_empty(), "{mode:?}");
            for t in fixes {
                let k = ((t - o.network_delay_s) / o.cycle_s).round();
                let nominal: f64 = format!("{:.1}", k * 0.8 + 0.2).parse().unwrap();
                assert_eq!(t.to_bits(), nominal.to_bits(), "{mode:?}: {t} vs {nominal}");
            }
        }
        let w = CycleWindow {
            end_s: 3.0 * 0.8,
            times_s: vec![2.0],
            ..Default::default()
        };
        assert_ne!(w.end_s + 0.2, 2.6);
        assert_eq!(arrival_s(&w, 0.2), 2.6);
        // Never before the window's last measurement, nor snapped by more than noise.
        let late = CycleWindow {
            end_s: 1.0,
            times_s: vec![1.000_000_000_1],
            ..Default::default()
        };
        assert_eq!(arrival_s(&late, 0.0), 1.000_000_000_1);
        assert_eq!(arrival_s(&w, 0.123_456_7), w.end_s + 0.123_456_7);
    }

    #[test]
    fn a_fix_must_arrive_within_the_filter_history() {
        let with = |cycle_s, network_delay_s| ReplayOptions {
            cycle_s,
            network_delay_s,
            ..Default::default()
        };
        assert!(with(0.8, 29.0).validate().is_ok());
        for (c, d) in [(0.8, 29.2), (0.8, 1e20), (30.0, 0.0), (1e300, 0.0)] {
            let e = with(c, d).validate().unwrap_err().to_string();
            assert!(
                e.contains("network_delay_s") && e.contains("history"),
                "{c} {d}: {e}"
            );
        }
    }
}
