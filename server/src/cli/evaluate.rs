//! `tofu evaluate` (DESIGN.md, stable interface).

use clap::builder::BoolishValueParser;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use tofu_core::evaluate::{evaluate_checked, truth_positions, Evaluation};
use tofu_core::tracker::{Source, TrackRow};

use super::files::{check_outputs, read_site, read_trace, read_track, write_text};
use crate::plot::{
    ecdf_points, ellipse_points, line_plot, map_plot, prepare_png, MapLayers, Series,
};

/// `tofu evaluate --trace TRACE.jsonl --track TRACK.csv [--json] [--ecdf-png PATH]`
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// Trace with ground truth (JSON Lines).
    #[arg(long, env = "TOFU_TRACE")]
    pub trace: PathBuf,
    /// Track to score (TRACK.csv from `tofu replay`).
    #[arg(long, env = "TOFU_TRACK")]
    pub track: PathBuf,
    /// Print the scores as one JSON object instead of a table.
    #[arg(long, env = "TOFU_JSON", value_parser = BoolishValueParser::new())]
    pub json: bool,
    /// Write the error ECDF as a PNG plot.
    #[arg(long, env = "TOFU_ECDF_PNG")]
    pub ecdf_png: Option<PathBuf>,
    /// Write the error ECDF as CSV (`error_m,fraction`).
    #[arg(long, env = "TOFU_ECDF_CSV")]
    pub ecdf_csv: Option<PathBuf>,
    /// Write a map of the track over the truth as a PNG (equal scale on both axes): the truth
    /// path, the track, the rows after fixes, 2-sigma ellipses, and the anchors of --site.
    #[arg(long, env = "TOFU_MAP_PNG")]
    pub map_png: Option<PathBuf>,
    /// Site file whose anchors the map shows (used by --map-png only; without it the site is
    /// not read, so a TOFU_SITE set for `tofu replay` does no harm here).
    #[arg(long, env = "TOFU_SITE")]
    pub site: Option<PathBuf>,
    /// Seconds between the 2-sigma ellipses on the map (0: none).
    #[arg(long, env = "TOFU_ELLIPSE_EVERY_S", default_value_t = 5.0)]
    pub ellipse_every_s: f64,
}

/// Formats the scores as a human-readable table.
pub fn table(e: &Evaluation) -> String {
    if e.scored == 0 {
        // Step truth only (evaluate_checked lets nothing else through).
        let mut s = String::from("no truth positions: position errors n/a\n");
        if let (Some(st), Some(ts), Some(p)) = (e.steps, e.truth_steps, e.step_err_pct) {
            s.push_str(&format!(
                "steps: {st} detected, {ts} true, error {p:+.2} %\n"
            ));
        }
        return s;
    }
    let mut s = format!(
        "scored {} truth rows ({} before the first estimate)\n\
         error (m): mean {:.3}  median {:.3}  p75 {:.3}  p90 {:.3}  rmse {:.3}  max {:.3}\n\
         end of walk: {:.3} m over a {:.1} m truth path = {}\n",
        e.scored,
        e.unscored,
        e.mean_m,
        e.median_m,
        e.p75_m,
        e.p90_m,
        e.rmse_m,
        e.max_m,
        e.end_m,
        e.distance_m,
        // A truth that does not move has no path to take a share of.
        if e.end_pct_of_distance.is_finite() {
            format!("{:.2} %", e.end_pct_of_distance)
        } else {
            "n/a (no path)".to_string()
        }
    );
    if let (Some(st), Some(ts), Some(p)) = (e.steps, e.truth_steps, e.step_err_pct) {
        s.push_str(&format!(
            "steps: {st} detected, {ts} true, error {p:+.2} %\n"
        ));
    }
    if let Some(c) = e.coverage_2sigma {
        s.push_str(&format!(
            "2-sigma coverage: {:.1} % of {} track rows (a Gaussian gives 86.5 %)\n",
            100.0 * c,
            e.coverage_rows
        ));
    }
    s
}

/// Runs `tofu evaluate`.
pub fn run(a: EvaluateArgs) -> Result<()> {
    if !(a.ellipse_every_s.is_finite() && a.ellipse_every_s >= 0.0) {
        anyhow::bail!(
            "--ellipse-every-s must be a number of seconds ≥ 0 (0 draws no ellipses), not {}",
            a.ellipse_every_s
        );
    }
    let outputs: Vec<&std::path::Path> = [&a.ecdf_csv, &a.ecdf_png, &a.map_png]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
    let inputs: Vec<&std::path::Path> = [Some(&a.trace), Some(&a.track), a.site.as_ref()]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
    check_outputs(&inputs, &outputs)?;
    for p in [&a.ecdf_png, &a.map_png].into_iter().flatten() {
        prepare_png(p)?;
    }
    let events = read_trace(&a.trace)?;
    let rows = read_track(&a.track)?;
    // Read before anything is written, so that a bad site file leaves no partial outputs.
    let site = a
        .map_png
        .as_ref()
        .and(a.site.as_deref())
        .map(read_site)
        .transpose()?;
    let truth = truth_positions(&events);
    let scoring = || {
        format!(
            "scoring {} against {}",
            a.track.display(),
            a.trace.display()
        )
    };
    // A track that ends before the truth begins shares no time with it: its last row would
    // be scored against every truth row (a review saw a track 1000 s early scored, with a
    // warning only). The mirror case, a track after the truth, is refused by the core.
    if let (Some(first), Some(last)) = (truth.first(), rows.last()) {
        if last.t < first.0 {
            return Err(anyhow::anyhow!(
                "the track ends (t {} s) before the first truth position (t {} s): the track \
                 and the trace do not overlap in time",
                last.t,
                first.0
            ))
            .with_context(scoring);
        }
    }
    let e = evaluate_checked(&events, &rows).with_context(scoring)?;
    warn_partial_track(&truth, &rows);
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&e.to_json())?);
    } else {
        out!("{}", table(&e));
    }
    if let Some(p) = &a.ecdf_csv {
        write_text(p, &e.ecdf_csv())?;
    }
    if let Some(p) = &a.ecdf_png {
        let title = format!("Position error ECDF: {}", a.track.display());
        line_plot(
            p,
            &title,
            "error (m)",
            "fraction of truth rows",
            &[Series {
                label: "error",
                points: ecdf_points(&e.errors_m),
            }],
        )?;
    }
    if let Some(p) = &a.map_png {
        let title = format!(
            "{} over the truth of {}",
            a.track.display(),
            a.trace.display()
        );
        draw_map(p, &title, &truth, &rows, site.as_ref(), a.ellipse_every_s)?;
    }
    Ok(())
}

/// How far the truth may move after a track's end without a warning, m: a walker standing
/// still and shifting their feet (the canteen walkers drift ~0.05 m/s).
const STILL_AFTER_TRACK_M: f64 = 2.0;

/// Warns on standard error when the track stops well before the truth does (a track of
/// another or a cut trace): the truth rows past its end are scored against its last row.
fn warn_partial_track(truth: &[(f64, f64, f64)], rows: &[TrackRow]) {
    let (Some(first), Some(last), Some(end)) = (truth.first(), truth.last(), rows.last()) else {
        return;
    };
    let span_s = last.0 - first.0;
    let uncovered_s = last.0 - end.t;
    // A track ends at its last step or fix, so standing still after it is normal: a pdr
    // track of a walker who stands for the last minute ends a minute early. Only a truth
    // that moves on after the track's end makes its last row a poor stand-in.
    let at_end = truth.iter().rev().find(|p| p.0 <= end.t).unwrap_or(first);
    let moved_m = truth
        .iter()
        .filter(|p| p.0 > end.t)
        .map(|p| (p.1 - at_end.1).hypot(p.2 - at_end.2))
        .fold(0.0, f64::max);
    if uncovered_s > (0.1 * span_s).max(10.0) && moved_m > STILL_AFTER_TRACK_M {
        let held = truth.iter().filter(|p| p.0 > end.t).count();
        errln!(
            "warning: the track ends at {:.1} s, {uncovered_s:.1} s before the truth does \
             ({:.1} s), which moves {moved_m:.1} m after it: its last row is scored against \
             the {held} truth rows after it (is the track from this trace?)",
            end.t,
            last.0
        );
    }
}

/// The map of `tofu evaluate --map-png`: ellipses at the first row at or after every
/// `ellipse_every_s` seconds of track time.
fn draw_map(
    path: &std::path::Path,
    title: &str,
    truth: &[(f64, f64, f64)],
    rows: &[TrackRow],
    site: Option<&tofu_core::Site>,
    ellipse_every_s: f64,
) -> Result<()> {
    let truth: Vec<(f64, f64)> = truth.iter().map(|&(_, x, y)| (x, y)).collect();
    let track: Vec<(f64, f64)> = rows.iter().map(|r| (r.x, r.y)).collect();
    let fixes: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.source == Source::Fix)
        .map(|r| (r.x, r.y))
        .collect();
    let mut ellipses = Vec::new();
    if ellipse_every_s > 0.0 {
        let mut next_t = f64::NEG_INFINITY;
        for r in rows {
            if r.t >= next_t {
                if let Some(e) = ellipse_points((r.x, r.y), (r.cov_xx, r.cov_xy, r.cov_yy), 2.0, 48)
                {
                    ellipses.push(e);
                }
                next_t = r.t + ellipse_every_s;
            }
        }
    }
    let anchors: Vec<(String, f64, f64)> = site
        .map(|s| s.anchors.iter().map(|a| (a.id.clone(), a.x, a.y)).collect())
        .unwrap_or_default();
    map_plot(
        path,
        title,
        &MapLayers {
            truth: &truth,
            track: &track,
            fixes: &fixes,
            ellipses: &ellipses,
            anchors: &anchors,
        },
    )
}
