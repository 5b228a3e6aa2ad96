//! PDR on the Microsoft ILC 2.0 site1/F1 walks (`../shared/data/ilc20-site1-F1`, MIT licence,
//! github.com/location-competition/indoor-location-competition-20): dead reckoning from the
//! first waypoint, uncalibrated and with the gait profile and site heading offset
//! calibrated leave-one-walk-out (on the other five walks of the floor).
//!
//! The walks are short (2–29 m), so errors are pooled: Σ end error / Σ truth distance.

use std::path::Path;

use tofu_core::calibrate::gait::{calibrate_walks, DistanceSources};
use tofu_core::evaluate::{evaluate, Evaluation};
use tofu_core::replay::{replay, ReplayOptions};
use tofu_core::tracker::TrackerConfig;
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
    let base = Site::from_json(r#"{"name":"ilc20-site1-F1"}"#).unwrap();
    let opts = ReplayOptions::default();
    let mut out = Vec::new();
    for (i, (name, ev)) in walks.iter().enumerate() {
        let raw = evaluate(ev, &replay(ev, &base, &opts).unwrap().rows);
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
    let coverage = |f: &dyn Fn(&WalkResult) -> &Evaluation| {
        let n: usize = out.iter().map(|w| f(w).coverage_rows).sum();
        let inside: f64 = out
            .iter()
            .map(|w| f(w).coverage_2sigma.unwrap_or(0.0) * f(w).coverage_rows as f64)
            .sum();
        inside / n.max(1) as f64
    };
    Report {
        pooled_end_pct_raw: pooled(&|w| &w.raw),
        pooled_end_pct_cal: pooled(&|w| &w.cal),
        coverage_cal: coverage(&|w| &w.cal),
        coverage_raw: coverage(&|w| &w.raw),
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
    s.push_str(&format!(
        "pooled end error / distance: uncalibrated {:.1} %, calibrated (leave-one-walk-out) {:.1} %\n\
         2-sigma coverage over all step rows: uncalibrated {:.1} %, calibrated {:.1} % ({:.0} of {} rows)\n",
        r.pooled_end_pct_raw,
        r.pooled_end_pct_cal,
        100.0 * r.coverage_raw,
        100.0 * r.coverage_cal,
        r.coverage_cal * rows as f64,
        rows
    ));
    s
}
