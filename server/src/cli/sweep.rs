//! `tofu sweep`: accuracy against ranging traffic — the trade-off the thesis set out to
//! measure. Replays a trace in `ondemand` mode at each threshold (and `fused` with every
//! k-th cycle, the thesis's Fig. 5.10), and prints and plots the mean error against the
//! fraction of ranging cycles used.

use clap::builder::BoolishValueParser;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use tofu_core::evaluate::evaluate;
use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};

use super::files::{read_site, read_trace};
use super::monte_carlo::{cell, finite, short_number};
use crate::plot::{line_plot, Series};

/// `tofu sweep --site SITE.json --trace TRACE.jsonl [--thresholds 0.5,1,2,4] [--png PATH]`
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Site file (JSON).
    #[arg(long, env = "TOFU_SITE")]
    pub site: PathBuf,
    /// Trace with ranging measurements and truth (JSON Lines).
    #[arg(long, env = "TOFU_TRACE")]
    pub trace: PathBuf,
    /// On-demand thresholds on the 1-sigma semi-major axis, metres, comma-separated.
    #[arg(
        long,
        env = "TOFU_THRESHOLDS",
        value_delimiter = ',',
        default_value = "0.25,0.5,0.75,1,1.5,2,3,4"
    )]
    pub thresholds: Vec<f64>,
    /// Also sweep `fused` using every k-th cycle, comma-separated k.
    #[arg(
        long,
        env = "TOFU_EVERY_KTH",
        value_delimiter = ',',
        default_value = "1,2,3,5,10"
    )]
    pub every_kth: Vec<u32>,
    /// ekf or thesis-kf.
    #[arg(long, env = "TOFU_FILTER", default_value = "ekf")]
    pub filter: FilterKind,
    /// Ranging cycle length, seconds.
    #[arg(long, env = "TOFU_CYCLE_S", default_value_t = 0.8)]
    pub cycle_s: f64,
    /// Network delay, seconds.
    #[arg(long, env = "TOFU_NETWORK_DELAY_S", default_value_t = 0.2)]
    pub network_delay_s: f64,
    /// Prior 1-sigma of the range bias of an anchor without a calibrated bias in the site
    /// file, metres: the EKF estimates such biases as states (0 switches them off), as in
    /// `tofu replay`.
    #[arg(long, env = "TOFU_RANGE_BIAS_STD_M", default_value_t = tofu_core::filter::ekf::RANGE_BIAS_STD_M)]
    pub range_bias_std_m: f64,
    /// Write the curve as a PNG plot.
    #[arg(long, env = "TOFU_PNG")]
    pub png: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long, env = "TOFU_JSON", value_parser = BoolishValueParser::new())]
    pub json: bool,
}

/// Runs `tofu sweep`.
pub fn run(a: SweepArgs) -> Result<()> {
    if let Some(p) = &a.png {
        super::files::check_outputs(&[&a.site, &a.trace], &[p])?;
        crate::plot::prepare_png(p)?;
    }
    let site = read_site(&a.site)?;
    let events = read_trace(&a.trace)?;
    // A sweep scores every run against the truth, and spends the ranging cycles: without
    // either it has nothing to show (it printed n/a or 0 % everywhere and exited 0).
    if tofu_core::evaluate::truth_positions(&events).is_empty() {
        bail!(
            "{}: the trace has no truth positions, so no run of the sweep can be scored \
             (`tofu replay` runs without them)",
            a.trace.display()
        );
    }
    if !events.iter().any(|e| {
        matches!(
            e.kind,
            tofu_core::EventKind::Tof(_) | tofu_core::EventKind::Range(_)
        )
    }) {
        bail!(
            "{}: the trace has no ranging (`tof` or `range` events): there are no cycles to \
             sweep over",
            a.trace.display()
        );
    }
    super::replay::warn_sample_rate(&a.trace, &events);
    super::replay::warn_repeated_events(&a.trace, &events);
    // Tof: the sweep's first run solves every cycle, so a site without enough anchors warns.
    super::replay::warn_unusable(&a.site, &events, &site, Mode::Tof, false);
    if let Some(t) = a
        .thresholds
        .iter()
        .find(|t| !tofu_core::policy::is_threshold_m(**t))
    {
        bail!(
            "--thresholds: {} is no threshold: each {}",
            short_number(*t),
            tofu_core::policy::THRESHOLD_M_RULE
        );
    }
    if a.every_kth.contains(&0) {
        bail!("--every-kth must be whole numbers of cycles of at least 1 (1 uses every cycle)");
    }
    let mut base = ReplayOptions {
        filter: a.filter,
        cycle_s: a.cycle_s,
        network_delay_s: a.network_delay_s,
        ..Default::default()
    };
    base.set_range_bias_std_m(super::replay::range_bias_std_m(a.range_bias_std_m)?);
    // (fraction of cycles used, mean error in m; NaN when the replay scored nothing)
    let point = |opts: &ReplayOptions| -> Result<(f64, f64)> {
        let out = replay(&events, &site, opts)?;
        let run = match opts.mode {
            Mode::Tof => "tof: ".to_string(),
            Mode::Ondemand => format!("ondemand at {} m: ", short_number(opts.threshold_m)),
            _ => format!("fused every {}: ", opts.every_kth),
        };
        super::replay::warn_failed_fixes(&a.site, &out.summary, &run);
        let e = evaluate(&events, &out.rows);
        let frac = out.summary.cycles_used as f64 / out.summary.cycles_available.max(1) as f64;
        Ok((frac, e.mean_m))
    };
    let tof = point(&ReplayOptions {
        mode: Mode::Tof,
        ..base
    })?;
    let mut ondemand = Vec::new();
    for &t in &a.thresholds {
        ondemand.push((
            t,
            point(&ReplayOptions {
                mode: Mode::Ondemand,
                threshold_m: t,
                ..base
            })?,
        ));
    }
    let mut kth = Vec::new();
    for &k in &a.every_kth {
        kth.push((
            k,
            point(&ReplayOptions {
                mode: Mode::Fused,
                every_kth: k,
                ..base
            })?,
        ));
    }
    if a.json {
        let v = serde_json::json!({
            "tof": {"cycle_fraction": tof.0, "mean_m": finite(tof.1)},
            "ondemand": ondemand.iter().map(|(t, (f, m))| serde_json::json!({"threshold_m": t, "cycle_fraction": f, "mean_m": finite(*m)})).collect::<Vec<_>>(),
            "fused_every_kth": kth.iter().map(|(k, (f, m))| serde_json::json!({"k": k, "cycle_fraction": f, "mean_m": finite(*m)})).collect::<Vec<_>>(),
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        outln!("mode        setting      cycles used  mean error (m)");
        outln!(
            "tof         every cycle  {:>9.1} %  {}",
            100.0 * tof.0,
            cell(tof.1, 3)
        );
        for (t, (f, m)) in &ondemand {
            outln!(
                "ondemand    {:<5} m      {:>9.1} %  {}",
                short_number(*t),
                100.0 * f,
                cell(*m, 3)
            );
        }
        for (k, (f, m)) in &kth {
            outln!(
                "fused       every {k:<3}    {:>9.1} %  {}",
                100.0 * f,
                cell(*m, 3)
            );
        }
    }
    if let Some(p) = &a.png {
        // Settings that scored nothing have no point on the curve.
        let pct = |v: &[(f64, f64)]| {
            v.iter()
                .filter(|(_, m)| m.is_finite())
                .map(|(f, m)| (100.0 * f, *m))
                .collect::<Vec<_>>()
        };
        let od: Vec<(f64, f64)> = ondemand.iter().map(|(_, p)| *p).collect();
        let kt: Vec<(f64, f64)> = kth.iter().map(|(_, p)| *p).collect();
        let mut od_sorted = pct(&od);
        od_sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut kt_sorted = pct(&kt);
        kt_sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        line_plot(
            p,
            &format!("Accuracy vs ranging traffic: {}", a.trace.display()),
            "ranging cycles used (%)",
            "mean error (m)",
            &[
                Series {
                    label: "ondemand (thresholds)",
                    points: od_sorted,
                },
                Series {
                    label: "fused, every k-th cycle",
                    points: kt_sorted,
                },
                Series {
                    label: "tof only",
                    points: pct(&[(0.0, tof.1), (1.0, tof.1)]),
                },
            ],
        )?;
    }
    Ok(())
}
