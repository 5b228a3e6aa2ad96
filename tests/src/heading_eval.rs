//! Heading accuracy of each [`HeadingSource`] on the Microsoft ILC 2.0 walks (site 1, F1;
//! github.com/location-competition/indoor-location-competition-20, MIT).
//!
//! Truth: the walker goes straight between consecutive `TYPE_WAYPOINT`s, so the direction
//! of travel on a segment is the bearing of the waypoint displacement in the floor frame
//! (north-up, x right, y up: bearing = atan2(dx, dy)). Only segments of ≥ 2 m count, and
//! only heading samples in the middle half of each segment's time span (away from turns).
//! The phone's magnetic bearing differs from the floor bearing by a constant (declination,
//! the floor plan's rotation, how the phone sits in the hand): per source, one offset is the
//! circular mean of the errors on the other five walks (leave-one-walk-out, LOWO), removed
//! before scoring the sixth. Errors are wrapped by `abs_error` (thesis eq. 4.2).
//! Statistics pool every scored heading sample (one per accelerometer sample, ~50 Hz), so a
//! walk weighs by its straight-walking time.

use tofu_core::angle::{abs_error, wrap_pi};
use tofu_core::calibrate::gait::circular_mean;
use tofu_core::pdr::heading::{HeadingConfig, HeadingFilter, HeadingSource};
use tofu_core::{Event, EventKind};

/// All sources, in report order.
pub const SOURCES: [HeadingSource; 3] = [
    HeadingSource::Quaternion,
    HeadingSource::TiltCompass,
    HeadingSource::GyroCompass,
];

/// Minimum straight segment length scored, m.
pub const MIN_SEGMENT_M: f64 = 2.0;

/// A straight piece of a walk between two waypoints.
#[derive(Debug, Clone, Copy)]
pub struct Segment {
    /// Start and end time, s.
    pub t0: f64,
    /// End time, s.
    pub t1: f64,
    /// Floor-frame bearing of travel, rad.
    pub bearing_rad: f64,
    /// Length, m.
    pub length_m: f64,
}

/// Signed errors (heading − truth bearing, wrapped) of one source on one walk, with the
/// index of the segment each sample belongs to.
#[derive(Debug, Clone, Default)]
pub struct WalkErrors {
    /// Walk name (file stem).
    pub name: String,
    /// Per source (index as [`SOURCES`]): (segment index, signed error rad).
    pub errors: [Vec<(usize, f64)>; 3],
    /// Scored segments.
    pub segments: Vec<Segment>,
}

/// The straight segments (≥ [`MIN_SEGMENT_M`]) of a trace's truth positions.
pub fn segments(events: &[Event]) -> Vec<Segment> {
    let wps = tofu_core::evaluate::truth_positions(events);
    wps.windows(2)
        .filter_map(|w| {
            let (dx, dy) = (w[1].1 - w[0].1, w[1].2 - w[0].2);
            let length_m = (dx * dx + dy * dy).sqrt();
            (length_m >= MIN_SEGMENT_M && w[1].0 > w[0].0).then(|| Segment {
                t0: w[0].0,
                t1: w[1].0,
                bearing_rad: libm::atan2(dx, dy),
                length_m,
            })
        })
        .collect()
}

/// Runs one filter over a walk and collects each source's signed error in the middle half
/// of every segment, sampled at each accelerometer sample.
pub fn walk_errors(name: &str, events: &[Event], cfg: HeadingConfig) -> WalkErrors {
    let segs = segments(events);
    let mut f = HeadingFilter::new(cfg);
    let mut out = WalkErrors {
        name: name.to_string(),
        segments: segs.clone(),
        ..Default::default()
    };
    for e in events {
        match e.kind {
            EventKind::Accel(a) => f.accel(e.t, a),
            EventKind::Gyro(w) => f.gyro(e.t, w),
            EventKind::Mag(m) => f.mag(e.t, m),
            EventKind::Orientation(q) => f.orientation(e.t, q),
            _ => {}
        }
        if !matches!(e.kind, EventKind::Accel(_)) {
            continue;
        }
        let Some(si) = segs.iter().position(|s| {
            let q = 0.25 * (s.t1 - s.t0);
            e.t >= s.t0 + q && e.t <= s.t1 - q
        }) else {
            continue;
        };
        for (k, src) in SOURCES.iter().enumerate() {
            if let Some(h) = f.heading_of(*src) {
                out.errors[k].push((si, wrap_pi(h - segs[si].bearing_rad)));
            }
        }
    }
    out
}

/// Mean and 90th percentile (nearest rank) of non-negative errors; (NaN, NaN) when empty.
pub fn mean_p90(errs: &[f64]) -> (f64, f64) {
    if errs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut v = errs.to_vec();
    v.sort_by(f64::total_cmp);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let rank = ((0.9 * v.len() as f64).ceil() as usize).clamp(1, v.len());
    (mean, v[rank - 1])
}

/// One source's scores. Angles in rad.
#[derive(Debug, Clone)]
pub struct SourceReport {
    /// The source.
    pub source: HeadingSource,
    /// Circular mean signed error over all six walks (the raw offset), rad.
    pub raw_offset_rad: f64,
    /// Mean and p90 |error| with no offset removed, rad.
    pub raw_mean_rad: f64,
    /// p90 of the raw |error|, rad.
    pub raw_p90_rad: f64,
    /// Pooled mean |error| after removing the LOWO offset, rad.
    pub lowo_mean_rad: f64,
    /// Pooled p90 |error| after removing the LOWO offset, rad.
    pub lowo_p90_rad: f64,
    /// Per walk: (name, LOWO offset used, LOWO mean |error|, samples).
    pub per_walk: Vec<(String, f64, f64, usize)>,
    /// RMS scatter of the error about each segment's own circular mean (the white part), rad.
    pub white_std_rad: f64,
    /// Scored samples.
    pub samples: usize,
}

/// Scores every source over the walks (LOWO offset per source).
pub fn evaluate(walks: &[WalkErrors]) -> Vec<SourceReport> {
    SOURCES
        .iter()
        .enumerate()
        .map(|(k, &source)| {
            let all = || {
                walks
                    .iter()
                    .flat_map(|w| w.errors[k].iter().map(|&(_, e)| e))
            };
            let raw_offset_rad = circular_mean(all()).unwrap_or(0.0);
            let raw: Vec<f64> = all().map(|e| e.abs()).collect();
            let (raw_mean_rad, raw_p90_rad) = mean_p90(&raw);
            let mut pooled = Vec::new();
            let mut per_walk = Vec::new();
            for (i, w) in walks.iter().enumerate() {
                let off = circular_mean(
                    walks
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| *j != i)
                        .flat_map(|(_, o)| o.errors[k].iter().map(|&(_, e)| e)),
                )
                .unwrap_or(0.0);
                let errs: Vec<f64> = w.errors[k]
                    .iter()
                    .map(|&(_, e)| abs_error(e, off))
                    .collect();
                per_walk.push((w.name.clone(), off, mean_p90(&errs).0, errs.len()));
                pooled.extend(errs);
            }
            let (lowo_mean_rad, lowo_p90_rad) = mean_p90(&pooled);
            // White part: scatter about each segment's own mean.
            let (mut ss, mut n) = (0.0, 0usize);
            for w in walks {
                for si in 0..w.segments.len() {
                    let e: Vec<f64> = w.errors[k]
                        .iter()
                        .filter(|(s, _)| *s == si)
                        .map(|&(_, e)| e)
                        .collect();
                    let m = circular_mean(e.iter().copied()).unwrap_or(0.0);
                    ss += e.iter().map(|&x| wrap_pi(x - m).powi(2)).sum::<f64>();
                    n += e.len();
                }
            }
            let white_std_rad = if n > 0 {
                (ss / n as f64).sqrt()
            } else {
                f64::NAN
            };
            SourceReport {
                source,
                raw_offset_rad,
                raw_mean_rad,
                raw_p90_rad,
                lowo_mean_rad,
                lowo_p90_rad,
                per_walk,
                white_std_rad,
                samples: pooled.len(),
            }
        })
        .collect()
}

/// Runs the whole evaluation with `cfg` on the ILC walks.
pub fn evaluate_ilc(cfg: HeadingConfig) -> Vec<SourceReport> {
    let walks: Vec<WalkErrors> = crate::ilc::load_walks()
        .iter()
        .map(|(n, evs)| walk_errors(n, evs, cfg))
        .collect();
    evaluate(&walks)
}

/// The report as a plain-text table, degrees.
pub fn format_table(reports: &[SourceReport]) -> String {
    let d = |r: f64| r.to_degrees();
    let mut s = String::new();
    s.push_str("source        samples  raw_offset  raw_mean  raw_p90  LOWO_mean  LOWO_p90  white_std   (deg)\n");
    for r in reports {
        s.push_str(&format!(
            "{:<12} {:>8} {:>11.1} {:>9.1} {:>8.1} {:>10.1} {:>9.1} {:>10.1}\n",
            format!("{:?}", r.source),
            r.samples,
            d(r.raw_offset_rad),
            d(r.raw_mean_rad),
            d(r.raw_p90_rad),
            d(r.lowo_mean_rad),
            d(r.lowo_p90_rad),
            d(r.white_std_rad)
        ));
    }
    s.push_str("\nper walk: LOWO mean |error| (offset used), deg\n");
    s.push_str(&format!("{:<26}", "walk"));
    for r in reports {
        s.push_str(&format!("{:>22}", format!("{:?}", r.source)));
    }
    s.push('\n');
    if let Some(first) = reports.first() {
        for (i, (name, _, _, n)) in first.per_walk.iter().enumerate() {
            s.push_str(&format!("{:<20}{:>6}", name, n));
            for r in reports {
                let (_, off, m, _) = &r.per_walk[i];
                s.push_str(&format!("{:>14.1} ({:>5.1})", d(*m), d(*off)));
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn p90_is_the_nearest_rank() {
        assert_eq!(
            mean_p90(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]),
            (5.5, 9.0)
        );
    }

    #[test]
    fn segments_skip_short_hops() {
        let ev = |t, x, y| Event {
            t,
            kind: EventKind::TruthPosition { x, y },
        };
        let s = segments(&[ev(0.0, 0.0, 0.0), ev(1.0, 0.0, 1.0), ev(3.0, 3.0, 1.0)]);
        assert_eq!(s.len(), 1);
        assert!(
            (s[0].bearing_rad - core::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "east"
        );
    }
}

/// When in a step its bearing is read, scored against the direction the truth moved over
/// that step ([`step_bearing_timing`]).
#[derive(Debug, Clone, Default)]
pub struct StepBearingTiming {
    /// Walk name (file stem).
    pub name: String,
    /// Steps scored.
    pub steps: usize,
    /// RMS error of the heading when the step is applied (the tracker's choice), rad.
    pub at_step_rad: f64,
    /// RMS error of the heading at the detected heel strike (the detector confirms a step
    /// ≈ 0.3 s after it), rad.
    pub at_strike_rad: f64,
    /// RMS error of the heading half-way between the previous step and this one, rad.
    pub mid_step_rad: f64,
    /// RMS error of the circular mean of the heading over the step, rad.
    pub mean_over_step_rad: f64,
}

/// For every step the PDR front end applies (default configuration, the tracker's heading
/// source), the truth displacement from the previous step's time to this one's (waypoints
/// interpolated linearly) gives the direction the walker moved; the step's bearing read at
/// the step, half a step earlier, and averaged over the step is compared with it. Steps whose
/// truth moved < 0.2 m are skipped. Each walk's own mean offset is removed per reading (the
/// site offset is not what is measured here), and errors are RMS weighted by the truth step
/// length. The last row pools all walks.
///
/// On the simulator the body turns with keyframes at mid-step, so there the mid-step reading
/// is right (`tests/examples/fusion_oracle.rs`); this measures which one real walks favour.
pub fn step_bearing_timing(walks: &[(String, Vec<Event>)]) -> Vec<StepBearingTiming> {
    use tofu_core::evaluate::{interpolate_truth, truth_positions};
    use tofu_core::pdr::dead_reckoning::PdrFrontEnd;
    use tofu_core::tracker::TrackerConfig;
    let cfg = TrackerConfig::default();
    let site = tofu_core::Site::default();
    // (truth step length, error at step, mid-step, mean, at strike) of every walk
    let mut per_walk: Vec<(String, Vec<[f64; 5]>)> = Vec::new();
    for (name, ev) in walks {
        let truth = truth_positions(ev);
        let (Some(first), Some(last)) = (truth.first(), truth.last()) else {
            continue;
        };
        let (t_first, t_last) = (first.0, last.0);
        let mut fe = PdrFrontEnd::new(cfg.pdr.for_trace(ev), site.frame, site.gait);
        let mut headings: Vec<(f64, f64)> = Vec::new();
        let mut prev_step_t: Option<f64> = None;
        let mut rows = Vec::new();
        for e in ev {
            let step = fe.feed(e);
            if let Some(b) = fe.bearing_site_rad() {
                headings.push((e.t, b));
            }
            let Some(m) = step else { continue };
            let period_s = 1.0 / m.freq_hz.max(0.1);
            let t0 = prev_step_t
                .unwrap_or(m.t - period_s)
                .max(m.t - 2.0 * period_s);
            prev_step_t = Some(m.t);
            let (Some(b_at), true) = (m.bearing_rad, t0 >= t_first && m.t <= t_last) else {
                continue;
            };
            let (Some(a), Some(b)) = (
                interpolate_truth(&truth, t0),
                interpolate_truth(&truth, m.t),
            ) else {
                continue;
            };
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let len = (dx * dx + dy * dy).sqrt();
            if len < 0.2 {
                continue;
            }
            let moved = libm::atan2(dx, dy);
            let t_mid = 0.5 * (t0 + m.t);
            let k = headings.partition_point(|h| h.0 <= t_mid);
            let b_mid = headings.get(k.saturating_sub(1)).map_or(b_at, |h| h.1);
            let b_mean = circular_mean(
                headings
                    .iter()
                    .filter(|h| h.0 >= t0 && h.0 <= m.t)
                    .map(|h| h.1),
            )
            .unwrap_or(0.0);
            let k = headings.partition_point(|h| h.0 <= m.t);
            let b_strike = headings.get(k.saturating_sub(1)).map_or(b_at, |h| h.1);
            rows.push([
                len,
                wrap_pi(b_at - moved),
                wrap_pi(b_mid - moved),
                wrap_pi(b_mean - moved),
                wrap_pi(b_strike - moved),
            ]);
        }
        // Each reading about the walk's own mean offset.
        for i in 1..5 {
            let off = circular_mean(rows.iter().map(|r| r[i])).unwrap_or(0.0);
            for r in rows.iter_mut() {
                r[i] = wrap_pi(r[i] - off);
            }
        }
        per_walk.push((name.clone(), rows));
    }
    let summarise = |name: &str, rows: &[[f64; 5]]| {
        let w: f64 = rows.iter().map(|r| r[0]).sum::<f64>().max(1e-12);
        let rms = |i: usize| (rows.iter().map(|r| r[0] * r[i] * r[i]).sum::<f64>() / w).sqrt();
        StepBearingTiming {
            name: name.to_string(),
            steps: rows.len(),
            at_step_rad: rms(1),
            mid_step_rad: rms(2),
            mean_over_step_rad: rms(3),
            at_strike_rad: rms(4),
        }
    };
    let mut out: Vec<StepBearingTiming> = per_walk.iter().map(|(n, r)| summarise(n, r)).collect();
    let all: Vec<[f64; 5]> = per_walk
        .iter()
        .flat_map(|(_, r)| r.iter().copied())
        .collect();
    out.push(summarise("all walks", &all));
    out
}
