//! `tofu calibrate ...`: fit site parameters from recordings with ground truth.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Subcommand, ValueEnum};
use tofu_core::calibrate::gait::{
    circular_mean, heading_offsets_from_truth, segments_from_gps, segments_from_truth, steps_of,
};
use tofu_core::pdr::gait::GaitCalibrator;
use tofu_core::tracker::TrackerConfig;

use super::files::{read_site, read_trace, write_text};

/// Where a gait fit takes its known distances from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GaitSource {
    /// Truth positions (waypoints) of the traces.
    Truth,
    /// GPS displacement windows of ≥ 20 m.
    Gps,
    /// Both, where present.
    Auto,
}

/// Calibrations.
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Gait profile (step size = slope·f + intercept) by weighted least squares, and a site
    /// heading offset folded into frame.declination_deg.
    Gait {
        /// Site file to start from.
        #[arg(long, env = "TOFU_SITE")]
        site: PathBuf,
        /// Traces (JSON Lines) with truth positions or GPS.
        #[arg(required = true)]
        traces: Vec<PathBuf>,
        /// Output site file.
        #[arg(long, env = "TOFU_OUT")]
        out: PathBuf,
        /// Distance source.
        #[arg(long, env = "TOFU_SOURCE", value_enum, default_value_t = GaitSource::Auto)]
        source: GaitSource,
        /// Do not fit the site heading offset (keep frame.declination_deg).
        #[arg(long, env = "TOFU_NO_HEADING")]
        no_heading: bool,
    },
}

/// Runs a calibration.
pub fn run(c: CalibrateCommand) -> Result<()> {
    match c {
        CalibrateCommand::Gait {
            site,
            traces,
            out,
            source,
            no_heading,
        } => {
            let mut site = read_site(&site)?;
            let cfg = TrackerConfig::default();
            let mut cal = GaitCalibrator::new();
            let mut offsets = Vec::new();
            for path in &traces {
                let events = read_trace(path)?;
                let steps = steps_of(&events, &site, &cfg);
                let mut n = 0;
                if matches!(source, GaitSource::Truth | GaitSource::Auto) {
                    for s in segments_from_truth(&events, &steps) {
                        n += cal.add(&s) as usize;
                    }
                    offsets.extend(heading_offsets_from_truth(&events, &steps));
                }
                if matches!(source, GaitSource::Gps | GaitSource::Auto) {
                    for s in segments_from_gps(&events, &steps) {
                        n += cal.add(&s) as usize;
                    }
                }
                eprintln!("{}: {} steps, {} segments", path.display(), steps.len(), n);
            }
            if cal.segments() == 0 {
                bail!("no usable segments: the traces need steps and truth positions or GPS fixes ≤ 10 m accuracy");
            }
            let fit = cal.fit()?;
            println!(
                "gait ({:?} fit): step size = {:.4}·f {:+.4} m  (slope SE {:.4}, intercept SE {:.4}; \
                 residual RMS {:.3} m over {} segments, {} steps)",
                fit.model,
                fit.params.slope,
                fit.params.intercept,
                fit.slope_se,
                fit.intercept_se,
                fit.residual_rms_m,
                fit.segments,
                fit.steps
            );
            site.gait = fit.params;
            if !no_heading {
                if let Some(off) = circular_mean(&offsets) {
                    let off_deg = off.to_degrees();
                    site.frame.declination_deg -= off_deg;
                    println!(
                        "heading: measured bearings are {off_deg:+.2}° off truth over {} steps; \
                         frame.declination_deg is now {:.2}",
                        offsets.len(),
                        site.frame.declination_deg
                    );
                }
            }
            write_text(&out, &site.to_json())?;
            Ok(())
        }
    }
}
