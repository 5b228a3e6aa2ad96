//! `tofu calibrate ...`: fit site parameters from recordings with ground truth.

use clap::builder::BoolishValueParser;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Subcommand, ValueEnum};
use tofu_core::calibrate::gait::{
    calibrate_walks, DistanceSources, MIN_HEADING_VOTES, MIN_SPREAD_WALKS,
};
use tofu_core::tracker::TrackerConfig;
use tofu_core::CoreError;

use super::files::{
    check_outputs, read_site_and_text, read_trace, refuse_repeated_inputs, write_text,
};

/// Where a gait fit takes its known distances from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GaitSource {
    /// Truth positions (waypoints) of the traces.
    Truth,
    /// GPS displacement windows of ≥ 20 m.
    Gps,
    /// Per trace: its truth positions where it has them, else its GPS.
    Auto,
}

/// Calibrations.
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Gait profile (step size = slope·f + intercept) by weighted least squares, a site
    /// heading offset folded into frame.declination_deg, and, from three walks with truth
    /// on, the walk-to-walk spread left after both (`dead_reckoning`: the tracker's
    /// stride-scale and heading-bias priors).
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
        #[arg(long, env = "TOFU_NO_HEADING", value_parser = BoolishValueParser::new())]
        no_heading: bool,
    },
    /// Range bias per anchor (bias_m) and per anchor and device (bias_by_device_m):
    /// median of measured − true distance.
    RangeBias(RangingCalArgs),
    /// ToF zero-distance offset ref0 per PHY rate: median of ToF − d/(metres per cycle)
    /// (thesis §5.2.4, Table 5.2).
    Tof(RangingCalArgs),
}

/// Arguments shared by the ranging calibrations.
#[derive(Debug, clap::Args)]
pub struct RangingCalArgs {
    /// Site file to start from.
    #[arg(long, env = "TOFU_SITE")]
    pub site: PathBuf,
    /// Traces (JSON Lines) with truth positions and ranging measurements.
    #[arg(required = true)]
    pub traces: Vec<PathBuf>,
    /// Output site file.
    #[arg(long, env = "TOFU_OUT")]
    pub out: PathBuf,
    /// Phone height above the floor, metres (used with anchors that have a height).
    #[arg(long, env = "TOFU_DEVICE_HEIGHT_M", default_value_t = 1.2)]
    pub device_height_m: f64,
    /// Fewest samples for an estimate (per anchor, per anchor and device, per rate).
    #[arg(long, env = "TOFU_MIN_SAMPLES", default_value_t = 20)]
    pub min_samples: usize,
}

/// Highest plausible phone height above the floor, m: well above a raised hand (≈ 2 m), low
/// enough to catch a height typed in centimetres.
pub const MAX_DEVICE_HEIGHT_M: f64 = 3.0;

impl RangingCalArgs {
    /// Checks the numeric options.
    pub fn validate(&self) -> Result<()> {
        let h = self.device_height_m;
        if !(h.is_finite() && (0.0..=MAX_DEVICE_HEIGHT_M).contains(&h)) {
            bail!(
                "--device-height-m must be a phone height above the floor within 0..={MAX_DEVICE_HEIGHT_M} m, got {h}"
            );
        }
        Ok(())
    }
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
            check_outputs(&paths(&traces), &[&out])?;
            refuse_repeated_inputs(&paths(&traces))?;
            let site_path = site;
            let (site, site_text) = read_site_and_text(&site_path)?;
            let cfg = TrackerConfig::default();
            let mut walks = Vec::with_capacity(traces.len());
            for path in &traces {
                walks.push(read_trace(path)?);
            }
            let refs: Vec<&[tofu_core::Event]> = walks.iter().map(|w| w.as_slice()).collect();
            let sources = DistanceSources {
                truth: matches!(source, GaitSource::Truth | GaitSource::Auto),
                gps: matches!(source, GaitSource::Gps | GaitSource::Auto),
            };
            let c = match calibrate_walks(&site, &refs, &cfg, sources, !no_heading) {
                Ok(c) => c,
                Err(CoreError::NotEnoughData(m)) => bail!(
                    "gait calibration refused, {} not written: {m} (the traces need steps, and truth positions or GPS fixes of ≤ 10 m accuracy)",
                    out.display()
                ),
                Err(e) => bail!("gait calibration refused, {} not written: {e}", out.display()),
            };
            for (path, (steps, segments)) in traces.iter().zip(&c.per_walk) {
                errln!("{}: {steps} steps, {segments} segments", path.display());
            }
            let fit = &c.fit;
            // One segment fits exactly: it has no standard error (and no residual).
            let se = if fit.segments >= 2 {
                format!(
                    "slope SE {:.4}, intercept SE {:.4}; residual RMS {:.3} m",
                    fit.slope_se, fit.intercept_se, fit.residual_rms_m
                )
            } else {
                "no standard error from one segment: calibrate on more walks".to_string()
            };
            outln!(
                "gait ({:?} fit): step size = {:.4}·f {:+.4} m  ({se}; over {} segments, {} steps)",
                fit.model,
                fit.params.slope,
                fit.params.intercept,
                fit.segments,
                fit.steps
            );
            if let Some((off, votes)) = c.heading_offset {
                outln!(
                    "heading: measured bearings are {:+.2}° off truth over {votes} steps; \
                     frame.declination_deg is now {:.2}",
                    off.to_degrees(),
                    c.site.frame.declination_deg
                );
            } else if !no_heading {
                outln!(
                    "heading: fewer than {MIN_HEADING_VOTES} steps on straight truth stretches \
                     vote; frame.declination_deg left as it was"
                );
            }
            match c.spread {
                Some(d) => outln!(
                    "spread over {} walks: stride scale {:.3}, heading bias {:.1}° (1-sigma; \
                     the tracker's priors, in dead_reckoning)",
                    d.walks,
                    d.stride_scale_std,
                    d.heading_bias_std_deg
                ),
                None => outln!(
                    "spread: needs at least {MIN_SPREAD_WALKS} walks with truth segments and \
                     heading votes; dead_reckoning left as it was"
                ),
            }
            write_site(&out, &c.site, &site_path, &site_text)
        }
        CalibrateCommand::RangeBias(a) => {
            a.validate()?;
            check_outputs(&paths(&a.traces), &[&a.out])?;
            refuse_repeated_inputs(&paths(&a.traces))?;
            let (mut site, site_text) = read_site_and_text(&a.site)?;
            let mut samples = Vec::new();
            for p in &a.traces {
                let ev = read_trace(p)?;
                super::replay::warn_unusable(
                    &a.site,
                    &ev,
                    &site,
                    tofu_core::replay::Mode::Fused,
                    false,
                );
                let s =
                    tofu_core::calibrate::range_bias::bias_samples(&ev, &site, a.device_height_m);
                errln!(
                    "{}: {} range samples inside the truth",
                    p.display(),
                    s.len()
                );
                samples.extend(s);
            }
            if samples.is_empty() {
                bail!("no range events with truth positions and known anchors in the traces");
            }
            let min = a.min_samples.max(1);
            let est = tofu_core::ranging::range::estimate_biases(&samples, min);
            let mut per_anchor: std::collections::BTreeMap<&str, usize> = Default::default();
            for s in &samples {
                *per_anchor.entry(s.anchor.as_str()).or_default() += 1;
            }
            for (anchor, n) in per_anchor.iter().filter(|(_, n)| **n < min) {
                errln!("anchor {anchor}: only {n} samples (--min-samples {min}), kept as it was");
            }
            if est.per_anchor.is_empty() {
                bail!(
                    "no anchor has --min-samples {min} range samples inside the truth (most: {}); {} not written",
                    per_anchor.values().max().copied().unwrap_or(0),
                    a.out.display()
                );
            }
            outln!("anchor  device  bias_m  spread_m  n");
            for (anchor, st) in &est.per_anchor {
                outln!(
                    "{anchor:<7} {:<7} {:+.3}  {:.3}  {}",
                    "(all)",
                    st.bias_m,
                    st.spread_m,
                    st.n
                );
                for (dev, st) in est.per_anchor_device.get(anchor).into_iter().flatten() {
                    outln!(
                        "{anchor:<7} {dev:<7} {:+.3}  {:.3}  {}",
                        st.bias_m,
                        st.spread_m,
                        st.n
                    );
                }
            }
            est.apply_to(&mut site.anchors);
            write_site(&a.out, &site, &a.site, &site_text)
        }
        CalibrateCommand::Tof(a) => {
            a.validate()?;
            check_outputs(&paths(&a.traces), &[&a.out])?;
            refuse_repeated_inputs(&paths(&a.traces))?;
            let (mut site, site_text) = read_site_and_text(&a.site)?;
            let mut all: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
            for p in &a.traces {
                let ev = read_trace(p)?;
                super::replay::warn_unusable(
                    &a.site,
                    &ev,
                    &site,
                    tofu_core::replay::Mode::Fused,
                    true,
                );
                for (rate, v) in
                    tofu_core::calibrate::range_bias::ref0_samples(&ev, &site, a.device_height_m)
                {
                    all.entry(rate).or_default().extend(v);
                }
            }
            if all.is_empty() {
                bail!("no tof echoes with truth positions and known anchors in the traces");
            }
            let min = a.min_samples.max(1);
            if all.values().all(|v| v.len() < min) {
                bail!(
                    "no PHY rate has --min-samples {min} tof echoes inside the truth (most: {}); {} not written",
                    all.values().map(Vec::len).max().unwrap_or(0),
                    a.out.display()
                );
            }
            let m_per_cycle = site.tof.metres_per_cycle();
            outln!("rate_mbps  ref0_before  ref0_after  spread  n");
            for (rate, mut v) in all {
                if v.len() < min {
                    errln!(
                        "rate {rate}: only {} echoes (--min-samples {min}), kept as it was",
                        v.len()
                    );
                    continue;
                }
                let n = v.len();
                let Some(m) =
                    tofu_core::calibrate::range_bias::median(&mut v).filter(|m| m.is_finite())
                else {
                    bail!("rate {rate}: the ref0 estimate is not a finite number of cycles");
                };
                let before = site.tof.ref0_cycles.get(&rate).copied();
                // The spread (1.4826·MAD, as range-bias prints): what the user judges the
                // estimate by.
                let spread = tofu_core::calibrate::range_bias::spread(&v, m).unwrap_or(f64::NAN);
                outln!(
                    "{rate:<10} {:<12} {m:<11.1} {spread:<7.1} {n}",
                    before.map_or("-".into(), |b| format!("{b:.1}"))
                );
                // A ref0 moved by more than ±100 m of range (as `range-bias` bounds a bias)
                // is a mistake of units, not a calibration: truth ×10 moved it 67 cycles.
                if let Some(b) = before {
                    let shift_m = (m - b) * m_per_cycle;
                    if shift_m.abs() > MAX_REF0_SHIFT_M {
                        bail!(
                            "rate {rate}: ref0 would move from {b:.1} to {m:.1} cycles ({shift_m:+.0} m \
                             of range, more than ±{MAX_REF0_SHIFT_M} m): are the truth positions \
                             in metres and the echoes this site's? {} not written",
                            a.out.display()
                        );
                    }
                }
                site.tof.ref0_cycles.insert(rate, m);
            }
            write_site(&a.out, &site, &a.site, &site_text)
        }
    }
}

/// Largest change of a ref0 that `calibrate tof` writes, in metres of range (the bound
/// `calibrate range-bias` puts on a bias, `site::MAX_RANGE_BIAS_M`).
const MAX_REF0_SHIFT_M: f64 = 100.0;

/// The paths as `&Path`s.
fn paths(v: &[PathBuf]) -> Vec<&Path> {
    v.iter().map(PathBuf::as_path).collect()
}

/// Writes a calibrated site only if every other command will read it: an estimate outside
/// the site format's plausible range (a bias of 150 m from ranges in the wrong unit) leaves
/// the old file as it was.
/// Fields of the `given` site file that Tofu does not know are kept (`site_fields`).
fn write_site(out: &Path, site: &tofu_core::Site, given: &Path, given_text: &str) -> Result<()> {
    super::files::refuse_other_kind(out, "--out (TOFU_OUT)", super::files::FileKind::Site)?;
    site.validate().map_err(|e| {
        anyhow::anyhow!(
            "the calibration is implausible, so {} was not written: {e}",
            out.display()
        )
    })?;
    let mut site = site.clone();
    super::files::rebase_floorplan(&mut site, given, out);
    let given = crate::site_fields::given_json(given_text)
        .with_context(|| format!("in {}", given.display()))?;
    let json = crate::site_fields::keep_unknown_fields(&given, serde_json::to_value(&site)?);
    write_text(out, &(serde_json::to_string_pretty(&json)? + "\n"))
}
