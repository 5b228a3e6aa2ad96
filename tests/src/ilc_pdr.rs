//! PDR on the Microsoft ILC 2.0 site1/F1 walks (`../shared/data/ilc20-site1-F1`, MIT licence,
//! github.com/location-competition/indoor-location-competition-20): dead reckoning from the
//! first waypoint, uncalibrated and with the gait profile and site heading offset
//! calibrated leave-one-walk-out (on the other five walks of the floor).
//!
//! The walks are short (2–29 m), so errors are pooled: Σ end error / Σ truth distance.

use std::path::Path;

use tofu_core::angle::wrap_pi;
use tofu_core::calibrate::gait::{calibrate_walks, DistanceSources};
use tofu_core::evaluate::{evaluate, path_length_m, truth_positions, Evaluation};
use tofu_core::replay::{replay, ReplayOptions};
use tofu_core::site::GaitParams;
use tofu_core::tracker::{TrackRow, TrackerConfig};
use tofu_core::{Event, Site};

/// One walk's result.
#[derive(Debug, Clone)]
pub struct WalkResult {
    /// File stem.
    pub name: String,
    /// Uncalibrated score.
    pub raw: Evaluation,
    /// Leave-one-walk-out calibrated score.
    pub cal: Evaluation,
    /// The calibrated site used.
    pub site: Site,
}

/// Pooled figures over the walks.
#[derive(Debug, Clone)]
pub struct Report {
    /// Per walk.
    pub walks: Vec<WalkResult>,
    /// Σ end error / Σ distance, %, uncalibrated.
    pub pooled_end_pct_raw: f64,
    /// Σ end error / Σ distance, %, calibrated.
    pub pooled_end_pct_cal: f64,
    /// 2-sigma coverage over all calibrated track rows.
    pub coverage_cal: f64,
    /// 2-sigma coverage over all uncalibrated track rows.
    pub coverage_raw: f64,
    /// Mean error over every truth waypoint of every walk (the latest row at or before it;
    /// the end is one of them, where the walker has stopped), m, uncalibrated.
    pub pooled_mean_m_raw: f64,
    /// The same, calibrated.
    pub pooled_mean_m_cal: f64,
    /// The best any calibration of the issue's form could do (see [`Hindsight`]).
    pub hindsight: Hindsight,
}

/// The pooled end error of the best single gait profile and site heading offset, chosen
/// with hindsight on all six walks, the scored ones included: the best one calibration of
/// the floor can do on this data. (Each leave-one-walk-out calibration differs from the
/// others by one walk, so it is no way to fit each walk on its own.)
///
/// With a profile (a, b) and an offset θ, walk w ends at start + R(θ)·(a·F_w + b·U_w),
/// where U_w = Σ u_i and F_w = Σ f_i·u_i over its steps (u_i the step's unit direction, f_i
/// its cadence), both read off the uncalibrated replay: there the stride-scale and
/// heading-bias states stay at zero, so each step's length is the default profile's
/// exactly and gives f_i back. Grid search, θ in ±30° by 1°, a in −0.2…1 by 0.02, b in
/// −0.8…0.8 by 0.02.
#[derive(Debug, Clone, PartialEq)]
pub struct Hindsight {
    /// Σ end error / Σ distance, %.
    pub pooled_end_pct: f64,
    /// The same for the best profile alone, had every step its true heading, %: a model,
    /// which takes each walk for its truth path scaled by walked ÷ truth length (one stride
    /// error along the whole walk), so it ends |walked/dist − 1|·|T| off.
    pub pooled_end_pct_true_heading: f64,
    /// Profile slope, m/(step/s).
    pub slope: f64,
    /// Profile intercept, m.
    pub intercept: f64,
    /// Heading offset, degrees: the rotation (clockwise) taking the dead-reckoned end
    /// displacements onto the truth's.
    pub offset_deg: f64,
    /// Per walk, what it alone would need: the scale of the default profile's end
    /// displacement D, |T|/|D|, and the rotation taking D onto T, degrees. Both mix stride
    /// and heading errors along the walk's turns.
    pub per_walk: Vec<(f64, f64)>,
}

/// What [`hindsight`] needs of one walk: F = Σ f_i·u_i and U = Σ u_i (site m), Σ f_i, the
/// step count, the truth displacement T (m) and the truth path length (m).
struct WalkSums {
    f: [f64; 2],
    u: [f64; 2],
    sum_f: f64,
    steps: f64,
    t: [f64; 2],
    dist_m: f64,
}

/// [`Hindsight`] of the walks' uncalibrated evaluations and replays.
pub fn hindsight(walks: &[(&[Event], Vec<TrackRow>)], default: GaitParams) -> Hindsight {
    let sums: Vec<WalkSums> = walks
        .iter()
        .filter_map(|(ev, rows)| {
            let truth = truth_positions(ev);
            let (first, last) = (truth.first()?, truth.last()?);
            let scored: Vec<&TrackRow> = rows.iter().filter(|r| r.t <= last.0).collect();
            let mut w = WalkSums {
                f: [0.0; 2],
                u: [0.0; 2],
                sum_f: 0.0,
                steps: 0.0,
                t: [last.1 - first.1, last.2 - first.2],
                dist_m: path_length_m(&truth),
            };
            for r in scored.windows(2) {
                let (dx, dy) = (r[1].x - r[0].x, r[1].y - r[0].y);
                let len = (dx * dx + dy * dy).sqrt();
                if len < 1e-9 {
                    continue;
                }
                let cadence = (len - default.intercept) / default.slope;
                w.f = [w.f[0] + cadence * dx / len, w.f[1] + cadence * dy / len];
                w.u = [w.u[0] + dx / len, w.u[1] + dy / len];
                w.sum_f += cadence;
                w.steps += 1.0;
            }
            Some(w)
        })
        .collect();
    let total_m: f64 = sums.iter().map(|w| w.dist_m).sum();
    let end_sum = |a: f64, b: f64, theta: f64| -> f64 {
        let (sn, cs) = (libm::sin(theta), libm::cos(theta));
        sums.iter()
            .map(|w| {
                let d = [a * w.f[0] + b * w.u[0], a * w.f[1] + b * w.u[1]];
                // Bearings are clockwise from +y: rotating by θ maps (x, y) to
                // (x·cos θ + y·sin θ, −x·sin θ + y·cos θ).
                let p = [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]];
                ((p[0] - w.t[0]).powi(2) + (p[1] - w.t[1]).powi(2)).sqrt()
            })
            .sum()
    };
    // With every step's heading perfect, the walk is the truth path scaled by walked ÷
    // truth length, so it ends |walked/dist − 1|·|T| off.
    let end_sum_true_heading = |a: f64, b: f64| -> f64 {
        sums.iter()
            .map(|w| {
                ((a * w.sum_f + b * w.steps) / w.dist_m.max(1e-9) - 1.0).abs()
                    * w.t[0].hypot(w.t[1])
            })
            .sum()
    };
    let mut best = (f64::INFINITY, 0.0, 0.0, 0.0);
    let mut best_true_heading = f64::INFINITY;
    for ia in -10..=50 {
        let a = 0.02 * f64::from(ia);
        for ib in -40..=40 {
            let b = 0.02 * f64::from(ib);
            best_true_heading = best_true_heading.min(end_sum_true_heading(a, b));
            for th in -30..=30 {
                let e = end_sum(a, b, f64::from(th).to_radians());
                if e < best.0 {
                    best = (e, a, b, f64::from(th));
                }
            }
        }
    }
    let per_walk = sums
        .iter()
        .map(|w| {
            let d = [
                default.slope * w.f[0] + default.intercept * w.u[0],
                default.slope * w.f[1] + default.intercept * w.u[1],
            ];
            let scale = w.t[0].hypot(w.t[1]) / d[0].hypot(d[1]).max(1e-9);
            // The same convention as `offset_deg`: the rotation taking D onto T.
            let off = wrap_pi(libm::atan2(w.t[0], w.t[1]) - libm::atan2(d[0], d[1]));
            (scale, off.to_degrees())
        })
        .collect();
    Hindsight {
        pooled_end_pct: 100.0 * best.0 / total_m.max(1e-9),
        pooled_end_pct_true_heading: 100.0 * best_true_heading / total_m.max(1e-9),
        slope: best.1,
        intercept: best.2,
        offset_deg: best.3,
        per_walk,
    }
}

/// Calibrates gait, heading offset and the dead reckoning's spread on `train` walks,
/// starting from `base`, as `tofu calibrate gait` does.
pub fn calibrate(base: &Site, train: &[&[Event]], cfg: &TrackerConfig) -> Site {
    let sources = DistanceSources {
        truth: true,
        gps: false,
    };
    calibrate_walks(base, train, cfg, sources, true)
        .expect("the ILC walks have truth segments")
        .site
}

/// Runs the whole evaluation.
pub fn run(data: &Path) -> Report {
    let walks = crate::ilc::load_walks_from(data);
    let base = Site::from_json(r#"{"name":"ilc20-site1-F1","anchors":[]}"#).unwrap();
    let opts = ReplayOptions::default();
    let mut out = Vec::new();
    let mut raw_tracks = Vec::new();
    for (i, (name, ev)) in walks.iter().enumerate() {
        let rows = replay(ev, &base, &opts).unwrap().rows;
        let raw = evaluate(ev, &rows);
        raw_tracks.push((ev.as_slice(), rows));
        let train: Vec<&[Event]> = walks
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, w)| w.1.as_slice())
            .collect();
        let site = calibrate(&base, &train, &opts.tracker);
        let cal = evaluate(ev, &replay(ev, &site, &opts).unwrap().rows);
        out.push(WalkResult {
            name: name.clone(),
            raw,
            cal,
            site,
        });
    }
    let pooled = |f: &dyn Fn(&WalkResult) -> &Evaluation| {
        let e: f64 = out.iter().map(|w| f(w).end_m).sum();
        let d: f64 = out.iter().map(|w| f(w).distance_m).sum();
        100.0 * e / d
    };
    // Σ value·weight / Σ weight over the walks' raw or calibrated evaluations.
    let weighted = |f: &dyn Fn(&WalkResult) -> &Evaluation,
                    value: fn(&Evaluation) -> f64,
                    weight: fn(&Evaluation) -> usize| {
        let n: usize = out.iter().map(|w| weight(f(w))).sum();
        let sum: f64 = out.iter().map(|w| value(f(w)) * weight(f(w)) as f64).sum();
        sum / n.max(1) as f64
    };
    let coverage = |f: &dyn Fn(&WalkResult) -> &Evaluation| {
        weighted(f, |e| e.coverage_2sigma.unwrap_or(0.0), |e| e.coverage_rows)
    };
    let mean = |f: &dyn Fn(&WalkResult) -> &Evaluation| weighted(f, |e| e.mean_m, |e| e.scored);
    Report {
        pooled_mean_m_raw: mean(&|w| &w.raw),
        pooled_mean_m_cal: mean(&|w| &w.cal),
        pooled_end_pct_raw: pooled(&|w| &w.raw),
        pooled_end_pct_cal: pooled(&|w| &w.cal),
        coverage_cal: coverage(&|w| &w.cal),
        coverage_raw: coverage(&|w| &w.raw),
        hindsight: hindsight(&raw_tracks, base.gait),
        walks: out,
    }
}

/// The report as a table.
pub fn table(r: &Report) -> String {
    let mut s = String::from(
        "walk                        dist_m   rows  raw_end_m raw_%   cal_end_m cal_%   cov2σ  gait(slope,int)  decl°  scale_σ  bias_σ°\n",
    );
    for w in &r.walks {
        s.push_str(&format!(
            "{:<26} {:>7.1} {:>6} {:>9.2} {:>6.1} {:>9.2} {:>6.1} {:>6.1}%  {:.3},{:+.3}  {:+.1}  {:>7}  {:>7}\n",
            w.name,
            w.cal.distance_m,
            w.cal.coverage_rows,
            w.raw.end_m,
            w.raw.end_pct_of_distance,
            w.cal.end_m,
            w.cal.end_pct_of_distance,
            100.0 * w.cal.coverage_2sigma.unwrap_or(f64::NAN),
            w.site.gait.slope,
            w.site.gait.intercept,
            w.site.frame.declination_deg,
            w.site
                .dead_reckoning
                .map_or("-".into(), |d| format!("{:.3}", d.stride_scale_std)),
            w.site
                .dead_reckoning
                .map_or("-".into(), |d| format!("{:.1}", d.heading_bias_std_deg)),
        ));
    }
    let rows: usize = r.walks.iter().map(|w| w.cal.coverage_rows).sum();
    let waypoints: usize = r.walks.iter().map(|w| w.cal.scored).sum();
    s.push_str(&format!(
        "pooled end error / distance: uncalibrated {:.1} %, calibrated (leave-one-walk-out) {:.1} %\n\
         2-sigma coverage over all track rows: uncalibrated {:.1} %, calibrated {:.1} % ({:.0} of {} rows)\n",
        r.pooled_end_pct_raw,
        r.pooled_end_pct_cal,
        100.0 * r.coverage_raw,
        100.0 * r.coverage_cal,
        r.coverage_cal * rows as f64,
        rows
    ));
    s.push_str(&format!(
        "mean error over every truth waypoint (the latest row at or before it; {} waypoints): \
         uncalibrated {:.2} m, calibrated {:.2} m\n",
        waypoints, r.pooled_mean_m_raw, r.pooled_mean_m_cal
    ));
    let h = &r.hindsight;
    s.push_str(&format!(
        "best single profile and heading offset for the floor, chosen with hindsight on all six \
         walks (scored ones included): pooled end error {:.1} % (slope {:.2}, intercept {:+.2}, \
         offset {:+.0}°)\n",
        h.pooled_end_pct, h.slope, h.intercept, h.offset_deg
    ));
    s.push_str(&format!(
        "the same with every step's heading true (the profile alone): {:.1} %\n",
        h.pooled_end_pct_true_heading
    ));
    s.push_str(&format!(
        "what each walk alone would need (scale of the default profile's end displacement, \
         offset): {}\n",
        h.per_walk
            .iter()
            .map(|(k, o)| format!("{k:.2} {o:+.0}°"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use tofu_core::tracker::Source;
    use tofu_core::EventKind;

    /// Ten steps north at 2 steps/s under the default profile (0.9541 m each); the truth
    /// walked 8 m at 20° east of north, i.e. a profile with 2a + b = 0.8 and a 20° offset.
    #[test]
    fn hindsight_finds_the_profile_and_offset_of_a_consistent_walk() {
        let g = GaitParams::default();
        let stride = g.slope * 2.0 + g.intercept;
        let row = |i: usize| TrackRow {
            t: 0.5 * i as f64,
            x: 0.0,
            y: stride * i as f64,
            cov_xx: 1.0,
            cov_xy: 0.0,
            cov_yy: 1.0,
            source: if i == 0 { Source::Init } else { Source::Step },
            steps: i as u64,
        };
        let rows: Vec<TrackRow> = (0..=10).map(row).collect();
        let truth = |t: f64, d: f64| Event {
            t,
            kind: EventKind::TruthPosition {
                x: d * 20f64.to_radians().sin(),
                y: d * 20f64.to_radians().cos(),
            },
        };
        let ev = vec![truth(0.0, 0.0), truth(5.0, 8.0)];
        let h = hindsight(&[(ev.as_slice(), rows)], g);
        assert!(h.pooled_end_pct < 0.5, "{h:?}");
        assert!((2.0 * h.slope + h.intercept - 0.8).abs() < 0.02, "{h:?}");
        // Truth at bearing +20° (clockwise from north), the track due north: +20°.
        assert!((h.offset_deg - 20.0).abs() < 1e-9, "{h:?}");
        assert!((h.per_walk[0].1 - 20.0).abs() < 1e-6, "{h:?}");
    }
}
