//! Scoring a track against a trace's ground truth (DESIGN.md, "`tofu evaluate`").
//!
//! For each truth position, the latest estimate at or before it is scored (truth before the
//! first estimate is counted as `unscored`). Beside the error statistics, the 2-sigma
//! coverage checks the uncertainty is honest: at every track row inside the truth's time
//! span, truth is interpolated linearly (walks are straight between waypoints) and the
//! squared Mahalanobis distance d² = eᵀC⁻¹e is compared with 4 (the 2-sigma ellipse holds
//! 1 − e^(−2) = 86.5 % of a 2D Gaussian).

use crate::error::CoreError;
use crate::replay::Summary;
use crate::trace::{Event, EventKind};
use crate::tracker::{Source, TrackRow};

/// The scores; field names are the `--json` keys of DESIGN.md (plus extensions).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Evaluation {
    /// Truth rows scored.
    pub scored: usize,
    /// Truth rows before the first estimate.
    pub unscored: usize,
    /// Mean error, m.
    pub mean_m: f64,
    /// Median error, m.
    pub median_m: f64,
    /// 75th percentile, m.
    pub p75_m: f64,
    /// 90th percentile, m.
    pub p90_m: f64,
    /// RMSE, m.
    pub rmse_m: f64,
    /// Max error, m.
    pub max_m: f64,
    /// Error at the last truth position, m.
    pub end_m: f64,
    /// Truth path length, m.
    pub distance_m: f64,
    /// `end_m` as % of `distance_m`.
    pub end_pct_of_distance: f64,
    /// Steps in the track (last row), if the truth has steps.
    pub steps: Option<u64>,
    /// Truth steps (last truth step count), if any.
    pub truth_steps: Option<u64>,
    /// (steps − truth_steps)/truth_steps, %.
    pub step_err_pct: Option<f64>,
    /// Fraction of track rows whose true error lies inside the 2-sigma ellipse.
    pub coverage_2sigma: Option<f64>,
    /// Rows the coverage was computed on.
    pub coverage_rows: usize,
    /// Every scored error, m, in truth order (for the ECDF).
    pub errors_m: Vec<f64>,
}

/// One configuration's scores pooled over several runs or walks: every error, the 2-sigma
/// coverage over every row, and the ranging cycles used.
#[derive(Debug, Clone, Default)]
pub struct Pooled {
    /// Label.
    pub name: String,
    /// Every scored error of every run, m.
    pub errors_m: Vec<f64>,
    /// Each run's mean error, m.
    pub per_run_mean_m: Vec<f64>,
    /// Track rows whose true error lies inside their 2-sigma ellipse.
    pub inside_2sigma: u64,
    /// Track rows the coverage was computed on.
    pub coverage_rows: u64,
    /// Ranging cycles used.
    pub cycles_used: u64,
    /// Cycles holding at least one ranging measurement.
    pub cycles_available: u64,
}

impl Pooled {
    /// Nothing pooled yet.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_string(),
            ..Self::default()
        }
    }

    /// Adds one run: its evaluation and its replay summary.
    pub fn add(&mut self, e: Evaluation, s: &Summary) {
        self.per_run_mean_m.push(e.mean_m);
        if let Some(c) = e.coverage_2sigma {
            self.inside_2sigma += (c * e.coverage_rows as f64).round() as u64;
            self.coverage_rows += e.coverage_rows as u64;
        }
        self.errors_m.extend(e.errors_m);
        self.cycles_used += s.cycles_used;
        self.cycles_available += s.cycles_available;
    }

    /// Pooled mean error, m; NaN when nothing was scored (not 0: no error is not a perfect
    /// track).
    pub fn mean_m(&self) -> f64 {
        if self.errors_m.is_empty() {
            return f64::NAN;
        }
        self.errors_m.iter().sum::<f64>() / self.errors_m.len() as f64
    }

    /// Pooled RMSE, m; NaN when nothing was scored.
    pub fn rmse_m(&self) -> f64 {
        if self.errors_m.is_empty() {
            return f64::NAN;
        }
        (self.errors_m.iter().map(|e| e * e).sum::<f64>() / self.errors_m.len() as f64).sqrt()
    }

    /// Pooled percentile (0–100) of the errors, m; NaN when nothing was scored.
    pub fn percentile_m(&self, pct: f64) -> f64 {
        let mut s = self.errors_m.clone();
        s.sort_by(f64::total_cmp);
        percentile(&s, pct)
    }

    /// Fraction of rows inside their 2-sigma ellipse (86.5 % for a consistent filter); NaN
    /// without rows.
    pub fn coverage_2sigma(&self) -> f64 {
        if self.coverage_rows == 0 {
            return f64::NAN;
        }
        self.inside_2sigma as f64 / self.coverage_rows as f64
    }

    /// Fraction of the available ranging cycles used.
    pub fn cycle_fraction(&self) -> f64 {
        self.cycles_used as f64 / self.cycles_available.max(1) as f64
    }
}

/// Linear percentile (0–100) of sorted values.
pub fn percentile(sorted: &[f64], pct: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = (pct / 100.0).clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let i = libm::floor(pos) as usize;
    let frac = pos - i as f64;
    if i + 1 < sorted.len() {
        sorted[i] * (1.0 - frac) + sorted[i + 1] * frac
    } else {
        sorted[i]
    }
}

/// Truth positions `(t, x, y)` of a trace.
pub fn truth_positions(events: &[Event]) -> Vec<(f64, f64, f64)> {
    events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::TruthPosition { x, y } => Some((e.t, x, y)),
            _ => None,
        })
        .collect()
}

/// Length of the polyline through truth positions `(t, x, y)`, m.
pub fn path_length_m(truth: &[(f64, f64, f64)]) -> f64 {
    truth
        .windows(2)
        .map(|w| ((w[1].1 - w[0].1).powi(2) + (w[1].2 - w[0].2).powi(2)).sqrt())
        // A fold from +0: an empty f64 sum is −0.0, which `--json` printed as "-0.0".
        .fold(0.0, |a, d| a + d)
}

/// Truth position at `t` by linear interpolation, inside the truth's time span only.
pub fn interpolate_truth(truth: &[(f64, f64, f64)], t: f64) -> Option<(f64, f64)> {
    let first = truth.first()?;
    let last = truth.last()?;
    if t < first.0 || t > last.0 {
        return None;
    }
    let i = truth.partition_point(|p| p.0 <= t);
    if i == 0 {
        return Some((first.1, first.2));
    }
    if i >= truth.len() {
        return Some((last.1, last.2));
    }
    let (a, b) = (truth[i - 1], truth[i]);
    let w = if b.0 > a.0 {
        (t - a.0) / (b.0 - a.0)
    } else {
        1.0
    };
    Some((a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2)))
}

/// Scores `rows` (in time order) against the truth in `events`; with nothing scored
/// (`scored == 0`) the error statistics are NaN. [`evaluate_checked`] says why instead.
pub fn evaluate(events: &[Event], rows: &[TrackRow]) -> Evaluation {
    let truth = truth_positions(events);
    let mut ev = Evaluation::default();
    let mut j = 0usize; // rows[..j] are at or before the current truth time
    for &(t, x, y) in &truth {
        while j < rows.len() && rows[j].t <= t {
            j += 1;
        }
        if j == 0 {
            ev.unscored += 1;
            continue;
        }
        let r = &rows[j - 1];
        ev.errors_m
            .push(((r.x - x).powi(2) + (r.y - y).powi(2)).sqrt());
    }
    ev.scored = ev.errors_m.len();
    if ev.scored == 0 {
        ev.mean_m = f64::NAN;
        ev.median_m = f64::NAN;
        ev.p75_m = f64::NAN;
        ev.p90_m = f64::NAN;
        ev.rmse_m = f64::NAN;
        ev.max_m = f64::NAN;
        ev.end_m = f64::NAN;
    } else {
        let mut s = ev.errors_m.clone();
        s.sort_by(f64::total_cmp);
        let n = s.len() as f64;
        ev.mean_m = s.iter().sum::<f64>() / n;
        ev.rmse_m = (s.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        ev.median_m = percentile(&s, 50.0);
        ev.p75_m = percentile(&s, 75.0);
        ev.p90_m = percentile(&s, 90.0);
        ev.max_m = s[s.len() - 1];
        ev.end_m = ev.errors_m[ev.errors_m.len() - 1];
    }
    ev.distance_m = path_length_m(&truth);
    ev.end_pct_of_distance = if ev.distance_m > 0.0 {
        100.0 * ev.end_m / ev.distance_m
    } else {
        f64::NAN
    };
    let truth_steps = events.iter().rev().find_map(|e| match e.kind {
        EventKind::TruthSteps(n) => Some(n),
        _ => None,
    });
    if let Some(ts) = truth_steps {
        let steps = rows.last().map_or(0, |r| r.steps);
        ev.truth_steps = Some(ts);
        ev.steps = Some(steps);
        ev.step_err_pct = (ts > 0).then(|| 100.0 * (steps as f64 - ts as f64) / ts as f64);
    }
    let mut inside = 0usize;
    for r in rows.iter().filter(|r| r.source != Source::Init) {
        let Some((x, y)) = interpolate_truth(&truth, r.t) else {
            continue;
        };
        let (ex, ey) = (r.x - x, r.y - y);
        let det = r.cov_xx * r.cov_yy - r.cov_xy * r.cov_xy;
        if !(det > 0.0) {
            continue;
        }
        // d² = eᵀ C⁻¹ e with C⁻¹ = [cyy −cxy; −cxy cxx]/det
        let d2 = (ex * ex * r.cov_yy - 2.0 * ex * ey * r.cov_xy + ey * ey * r.cov_xx) / det;
        ev.coverage_rows += 1;
        if d2 <= 4.0 {
            inside += 1;
        }
    }
    if ev.coverage_rows > 0 {
        ev.coverage_2sigma = Some(inside as f64 / ev.coverage_rows as f64);
    }
    ev
}

/// The first row of `rows` that goes back in time, as an error.
pub fn check_time_order(rows: &[TrackRow]) -> Result<(), CoreError> {
    match rows.windows(2).position(|w| w[1].t < w[0].t) {
        Some(i) => Err(CoreError::UnsortedTrack {
            row: i + 1,
            t_s: rows[i + 1].t,
            prev_t_s: rows[i].t,
        }),
        None => Ok(()),
    }
}

/// [`evaluate`], but an error for rows out of time order and for a track that scores
/// nothing (no truth, no rows, or no row at or before any truth position), with the reason.
pub fn evaluate_checked(events: &[Event], rows: &[TrackRow]) -> Result<Evaluation, CoreError> {
    check_time_order(rows)?;
    let ev = evaluate(events, rows);
    if ev.scored > 0 {
        return Ok(ev);
    }
    let truth = truth_positions(events);
    // A step-count recording (the Oxford set) has step truth only: its score is the step
    // error, the position errors are n/a.
    if truth.is_empty() && ev.step_err_pct.is_some() && !rows.is_empty() {
        return Ok(ev);
    }
    let why = match (truth.first(), truth.last(), rows.first()) {
        (_, _, None) => "the track has no rows (a `fused` or `tof` replay gives none when no \
                         fix succeeds: a trace without ranging, or anchors that do not fit \
                         the ranges; the replay's warnings say which)"
            .to_string(),
        (None, _, _) | (_, None, _) => {
            "the trace has no truth positions (nor truth steps to score the step count)".to_string()
        }
        (Some(first), Some(last), Some(r)) => format!(
            "every truth position (t {} ..= {} s) comes before the track's first row \
             (t {} s): the track and the trace do not overlap in time",
            first.0, last.0, r.t
        ),
    };
    Err(CoreError::NothingToScore(why))
}

impl Evaluation {
    /// The `--json` object (DESIGN.md keys, then extensions).
    pub fn to_json(&self) -> serde_json::Value {
        let num = |v: f64| {
            if v.is_finite() {
                serde_json::json!(v)
            } else {
                serde_json::Value::Null
            }
        };
        serde_json::json!({
            "scored": self.scored,
            "unscored": self.unscored,
            "mean_m": num(self.mean_m),
            "median_m": num(self.median_m),
            "p75_m": num(self.p75_m),
            "p90_m": num(self.p90_m),
            "rmse_m": num(self.rmse_m),
            "max_m": num(self.max_m),
            "end_m": num(self.end_m),
            "distance_m": num(self.distance_m),
            "end_pct_of_distance": num(self.end_pct_of_distance),
            "steps": self.steps,
            "truth_steps": self.truth_steps,
            "step_err_pct": self.step_err_pct,
            "coverage_2sigma": self.coverage_2sigma,
            "coverage_rows": self.coverage_rows,
        })
    }

    /// ECDF of the errors as CSV `error_m,fraction`.
    pub fn ecdf_csv(&self) -> String {
        let mut s = self.errors_m.clone();
        s.sort_by(f64::total_cmp);
        let n = s.len() as f64;
        let mut out = String::from("error_m,fraction\n");
        for (i, e) in s.iter().enumerate() {
            out.push_str(&format!(
                "{},{}\n",
                crate::trace::fmt_f64(*e),
                (i + 1) as f64 / n
            ));
        }
        out
    }
}

/// Largest coordinate of a track row, m, from the site origin: the Earth's quarter
/// circumference; a row beyond it is no position in a site frame (and its squared error
/// overflows the scores).
pub const MAX_TRACK_COORD_M: f64 = 1e7;

/// One field of a TRACK.csv line: trimmed, and without the double quotes a spreadsheet's
/// export may put around every field (`"t","x",…`). Fields hold names and numbers, so a
/// quoted comma (RFC 4180) never occurs in a valid track.
fn csv_field(field: &str) -> &str {
    let f = field.trim();
    f.strip_prefix('"')
        .and_then(|g| g.strip_suffix('"'))
        .map_or(f, str::trim)
}

/// Parses TRACK.csv (header `t,x,y,cov_xx,cov_xy,cov_yy,source,steps`, more columns allowed;
/// rows in time order).
pub fn parse_track_csv(text: &str) -> Result<Vec<TrackRow>, CoreError> {
    let mut lines = text.lines().enumerate();
    let bad = |line: usize, message: String| CoreError::TrackLine { line, message };
    let mut prev: Option<(usize, f64)> = None;
    let (_, header) = lines
        .next()
        .ok_or_else(|| bad(1, "empty track file".into()))?;
    // A byte-order mark (a spreadsheet's CSV export) is skipped, as before a trace.
    let cols: Vec<&str> = header
        .trim_start_matches('\u{feff}')
        .trim()
        .split(',')
        .map(csv_field)
        .collect();
    let idx = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .ok_or_else(|| bad(1, format!("header lacks column `{name}`")))
    };
    let (it, ix, iy, ixx, ixy, iyy, isrc, isteps) = (
        idx("t")?,
        idx("x")?,
        idx("y")?,
        idx("cov_xx")?,
        idx("cov_xy")?,
        idx("cov_yy")?,
        idx("source")?,
        idx("steps")?,
    );
    let mut rows = Vec::new();
    for (i, line) in lines {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.trim().split(',').map(csv_field).collect();
        let get = |k: usize, name: &str| -> Result<f64, CoreError> {
            let s = f
                .get(k)
                .ok_or_else(|| bad(line_no, format!("missing column `{name}`")))?;
            let v: f64 = s
                .parse()
                .map_err(|_| bad(line_no, format!("`{name}` is not a number: {s}")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(line_no, format!("`{name}` is not finite")))
            }
        };
        let source = match f.get(isrc).copied() {
            Some("init") => Source::Init,
            Some("fix") => Source::Fix,
            Some("step") => Source::Step,
            // DESIGN.md's list of sources is open ("step, fix, init, ..."): a row of
            // another source is a position like any other. An empty one is a broken row.
            Some(other) if !other.is_empty() => Source::Other,
            Some(_) => return Err(bad(line_no, "`source` is empty".into())),
            None => return Err(bad(line_no, "missing column `source`".into())),
        };
        let steps = get(isteps, "steps")?;
        if steps < 0.0 || steps.fract() != 0.0 || steps > u64::MAX as f64 {
            return Err(bad(
                line_no,
                format!("`steps` must be a whole number ≥ 0, not {steps}"),
            ));
        }
        let t = get(it, "t")?;
        if let Some((prev_line, prev_t)) = prev.filter(|p| t < p.1) {
            return Err(bad(
                line_no,
                format!("`t` goes back in time: {t} s after {prev_t} s on line {prev_line} (rows must be in time order)"),
            ));
        }
        prev = Some((line_no, t));
        let (cov_xx, cov_xy, cov_yy) = (
            get(ixx, "cov_xx")?,
            get(ixy, "cov_xy")?,
            get(iyy, "cov_yy")?,
        );
        // A covariance is positive semi-definite: both variances ≥ 0 and cov_xy² ≤ cov_xx·cov_yy
        // (with room for the rounding of the written digits). Anything else would make the
        // coverage score meaningless.
        let det_room = 1e-6 * cov_xx * cov_yy + 1e-12;
        if cov_xx < 0.0 || cov_yy < 0.0 || cov_xy * cov_xy > cov_xx * cov_yy + det_room {
            return Err(bad(
                line_no,
                format!("the covariance (cov_xx {cov_xx}, cov_xy {cov_xy}, cov_yy {cov_yy}) is not positive semi-definite"),
            ));
        }
        let (x, y) = (get(ix, "x")?, get(iy, "y")?);
        if x.abs() > MAX_TRACK_COORD_M || y.abs() > MAX_TRACK_COORD_M {
            return Err(bad(
                line_no,
                format!("the position ({x}, {y}) m is beyond ±{MAX_TRACK_COORD_M} m of the site origin: not a position in a site frame"),
            ));
        }
        rows.push(TrackRow {
            t,
            x,
            y,
            cov_xx,
            cov_xy,
            cov_yy,
            source,
            steps: steps as u64,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, x: f64, y: f64, steps: u64) -> TrackRow {
        TrackRow {
            t,
            x,
            y,
            cov_xx: 1.0,
            cov_xy: 0.0,
            cov_yy: 1.0,
            source: Source::Step,
            steps,
        }
    }

    #[test]
    fn scores_latest_estimate_at_or_before_truth() {
        let events = vec![
            Event {
                t: 0.0,
                kind: EventKind::TruthPosition { x: 0.0, y: 0.0 },
            },
            Event {
                t: 1.0,
                kind: EventKind::TruthPosition { x: 3.0, y: 0.0 },
            },
            Event {
                t: 2.0,
                kind: EventKind::TruthPosition { x: 3.0, y: 4.0 },
            },
            Event {
                t: 2.0,
                kind: EventKind::TruthSteps(10),
            },
        ];
        let rows = vec![
            row(0.5, 0.0, 0.0, 1),
            row(1.0, 3.0, 1.0, 5),
            row(1.5, 0.0, 0.0, 9),
        ];
        let ev = evaluate(&events, &rows);
        assert_eq!((ev.scored, ev.unscored), (2, 1));
        assert_eq!(ev.errors_m, vec![1.0, 5.0]);
        assert_eq!(ev.end_m, 5.0);
        assert_eq!(ev.distance_m, 7.0);
        assert!((ev.end_pct_of_distance - 500.0 / 7.0).abs() < 1e-12);
        assert_eq!(ev.step_err_pct, Some(-10.0));
        assert_eq!(ev.max_m, 5.0);
        assert!((ev.rmse_m - 13f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn coverage_counts_mahalanobis_inside_two_sigma() {
        let events = vec![
            Event {
                t: 0.0,
                kind: EventKind::TruthPosition { x: 0.0, y: 0.0 },
            },
            Event {
                t: 4.0,
                kind: EventKind::TruthPosition { x: 4.0, y: 0.0 },
            },
        ];
        // at t=1 truth is (1,0): error 1.5 (inside 2σ=2); at t=2 truth (2,0): error 3 (outside)
        let rows = vec![row(1.0, 2.5, 0.0, 1), row(2.0, 5.0, 0.0, 2)];
        let ev = evaluate(&events, &rows);
        assert_eq!(ev.coverage_rows, 2);
        assert_eq!(ev.coverage_2sigma, Some(0.5));
    }

    #[test]
    fn nothing_scored_is_not_a_perfect_score() {
        let truth = |t: f64| Event {
            t,
            kind: EventKind::TruthPosition { x: 0.0, y: 0.0 },
        };
        let events = vec![truth(0.0), truth(1.0)];
        // A track that starts after the truth ends (time-shifted).
        let late = vec![row(5.0, 0.0, 0.0, 0)];
        let ev = evaluate(&events, &late);
        assert_eq!(ev.scored, 0);
        assert!(ev.mean_m.is_nan() && ev.rmse_m.is_nan() && ev.max_m.is_nan());
        assert_eq!(ev.to_json()["mean_m"], serde_json::Value::Null);
        let why = |rows: &[TrackRow], events: &[Event]| {
            evaluate_checked(events, rows).unwrap_err().to_string()
        };
        assert!(why(&late, &events).contains("do not overlap in time"));
        assert!(why(&[], &events).contains("no rows"));
        assert!(why(&late, &[]).contains("no truth positions"));
        // Step truth only: the step error is the score.
        let steps_only = vec![Event {
            t: 4.0,
            kind: EventKind::TruthSteps(10),
        }];
        let ev = evaluate_checked(&steps_only, &[row(1.0, 0.0, 0.0, 9)]).unwrap();
        assert_eq!(
            (ev.scored, ev.steps, ev.truth_steps),
            (0, Some(9), Some(10))
        );
        assert!((ev.step_err_pct.unwrap() + 10.0).abs() < 1e-9);
        assert!(why(&[], &steps_only).contains("no rows"));
        assert_eq!(
            evaluate_checked(&events, &[row(0.5, 3.0, 4.0, 0)])
                .unwrap()
                .scored,
            1
        );
        let mut pooled = Pooled::new("none");
        pooled.add(ev, &Summary::default());
        assert!(pooled.mean_m().is_nan() && pooled.rmse_m().is_nan());
    }

    #[test]
    fn rows_out_of_time_order_are_refused() {
        let text = "t,x,y,cov_xx,cov_xy,cov_yy,source,steps\n\
                    1,0,0,1,0,1,step,0\n\
                    2,0,0,1,0,1,step,0\n\
                    1.5,0,0,1,0,1,step,0\n";
        let e = parse_track_csv(text).unwrap_err().to_string();
        assert!(e.starts_with("track line 4: `t` goes back in time"), "{e}");
        assert!(e.contains("line 3"), "{e}");
        let rows = vec![row(2.0, 0.0, 0.0, 0), row(1.0, 0.0, 0.0, 0)];
        let events = vec![Event {
            t: 1.5,
            kind: EventKind::TruthPosition { x: 0.0, y: 0.0 },
        }];
        assert!(matches!(
            evaluate_checked(&events, &rows),
            Err(CoreError::UnsortedTrack { row: 1, .. })
        ));
        // Equal times (a fix and a step at one instant) are in order.
        assert!(check_time_order(&[row(1.0, 0.0, 0.0, 0), row(1.0, 1.0, 0.0, 0)]).is_ok());
    }

    #[test]
    fn track_errors_name_the_line_not_an_option() {
        let e = parse_track_csv(
            "t,x,y,cov_xx,cov_xy,cov_yy,source,steps\n1,2,3,1,0,1,step,0\ninf,2,3,1,0,1,step,0\n",
        )
        .unwrap_err();
        assert!(
            matches!(&e, CoreError::TrackLine { line: 3, message } if message == "`t` is not finite"),
            "{e:?}"
        );
        assert_eq!(e.to_string(), "track line 3: `t` is not finite");
    }

    #[test]
    fn impossible_track_rows_are_refused() {
        let head = "t,x,y,cov_xx,cov_xy,cov_yy,source,steps\n";
        for (row, what) in [
            ("1,0,0,-5,0,1,step,0", "not positive semi-definite"),
            ("1,0,0,1,0,-5,step,0", "not positive semi-definite"),
            ("1,0,0,1,2,1,step,0", "not positive semi-definite"),
            ("1,1e300,0,1,0,1,step,0", "beyond ±10000000 m"),
            ("1,0,-2e7,1,0,1,step,0", "beyond ±10000000 m"),
            ("1,0,0,1,0,1,,0", "`source` is empty"),
            ("1,0,0,1,0,1", "missing column `source`"),
            ("1,0,0,1,0,1,step,-3", "`steps` must be a whole number"),
            ("1,0,0,1,0,1,step,2.5", "`steps` must be a whole number"),
        ] {
            let e = parse_track_csv(&format!("{head}{row}\n"))
                .unwrap_err()
                .to_string();
            assert!(
                e.starts_with("track line 2") && e.contains(what),
                "{row}: {e}"
            );
        }
        // A singular covariance (a line) is still one.
        assert!(parse_track_csv(&format!("{head}1,0,0,1,1,1,fix,0\n")).is_ok());
        // DESIGN.md's sources are an open list: another tool's is scored like any row.
        let other = parse_track_csv(&format!("{head}1,0,0,1,0,1,gps,0\n")).unwrap();
        assert_eq!(other[0].source, Source::Other);
    }

    #[test]
    fn a_truth_that_does_not_move_has_a_path_of_plus_zero() {
        // An empty f64 sum is −0.0, which `evaluate --json` printed as "-0.0".
        for truth in [vec![], vec![(0.0, 1.0, 2.0)]] {
            let d = path_length_m(&truth);
            assert!(d == 0.0 && d.is_sign_positive(), "{d}");
        }
    }

    #[test]
    fn track_csv_round_trips() {
        let rows = vec![row(0.1, 1.0 / 3.0, -2.5e-7, 3)];
        let text = crate::replay::track_csv(&rows);
        assert_eq!(parse_track_csv(&text).unwrap(), rows);
        // A byte-order mark before the header is skipped (it was "header lacks column `t`").
        assert_eq!(parse_track_csv(&format!("\u{feff}{text}")).unwrap(), rows);
        // A spreadsheet's export that quotes every field reads the same (it was "header
        // lacks column `t`").
        let quoted: String = text
            .lines()
            .map(|l| {
                let q: Vec<String> = l.split(',').map(|f| format!("\"{f}\"")).collect();
                q.join(",") + "\r\n"
            })
            .collect();
        assert_eq!(parse_track_csv(&quoted).unwrap(), rows);
        assert!(parse_track_csv("t,x\n").is_err());
        assert!(
            parse_track_csv("t,x,y,cov_xx,cov_xy,cov_yy,source,steps\n1,2,x,1,0,1,step,0\n")
                .unwrap_err()
                .to_string()
                .contains("line 2")
        );
    }
}
