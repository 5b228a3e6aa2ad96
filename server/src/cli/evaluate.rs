//! `tofu evaluate` (DESIGN.md, stable interface).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use tofu_core::evaluate::{evaluate_checked, Evaluation};

use super::files::{read_trace, read_track, write_text};
use crate::plot::{ecdf_points, line_plot, Series};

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
    #[arg(long, env = "TOFU_JSON")]
    pub json: bool,
    /// Write the error ECDF as a PNG plot.
    #[arg(long, env = "TOFU_ECDF_PNG")]
    pub ecdf_png: Option<PathBuf>,
    /// Write the error ECDF as CSV (`error_m,fraction`).
    #[arg(long, env = "TOFU_ECDF_CSV")]
    pub ecdf_csv: Option<PathBuf>,
}

/// Formats the scores as a human-readable table.
pub fn table(e: &Evaluation) -> String {
    let mut s = format!(
        "scored {} truth rows ({} before the first estimate)\n\
         error (m): mean {:.3}  median {:.3}  p75 {:.3}  p90 {:.3}  rmse {:.3}  max {:.3}\n\
         end of walk: {:.3} m over a {:.1} m truth path = {:.2} %\n",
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
        e.end_pct_of_distance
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
    let events = read_trace(&a.trace)?;
    let rows = read_track(&a.track)?;
    let e = evaluate_checked(&events, &rows).with_context(|| {
        format!(
            "scoring {} against {}",
            a.track.display(),
            a.trace.display()
        )
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&e.to_json())?);
    } else {
        print!("{}", table(&e));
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
    Ok(())
}
