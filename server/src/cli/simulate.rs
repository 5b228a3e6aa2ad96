//! `tofu simulate`: a seeded site and trace (DESIGN.md, "Other commands"), with a summary
//! of what was injected and the posterior Cramér–Rao bound. The generator is the core's
//! (`tofu_core::sim`), so the server's demo walkers and the browser run the same code.

use clap::builder::BoolishValueParser;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use tofu_core::sim::{
    pcrb, simulate, Ablation, PcrbResult, RangingTruth, Scenario, SimOptions, Simulation,
    MAX_DURATION_S, MAX_LAPS, PHONE_BOUND_MAX_STEPS,
};

use super::files::write_all;
use tofu_core::replay::ReplayOptions;

/// `tofu simulate --seed N [--scenario NAME] [--gps] --site-out SITE.json --out TRACE.jsonl`
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Seed of every random draw; the output is a pure function of seed, scenario and options.
    #[arg(long, env = "TOFU_SEED", default_value_t = 0)]
    pub seed: u64,
    /// thesis-testbed (raw ToF echoes), thesis-testbed-miscal (true ref0 at 1 Mb/s 12 cycles
    /// above the site file's), random-floor-ftm (RTT/FTM ranges with per-anchor bias).
    #[arg(long, env = "TOFU_SCENARIO", default_value = "thesis-testbed")]
    pub scenario: Scenario,
    /// Also emit GPS fixes (1 Hz, accuracy 3–8 m, occasional fixes > 10 m off).
    #[arg(long, env = "TOFU_GPS", value_parser = BoolishValueParser::new())]
    pub gps: bool,
    /// Laps of the route [default: 3 for the testbed, 1 for a random floor].
    #[arg(long, env = "TOFU_LAPS")]
    pub laps: Option<u32>,
    /// Walk for this long instead of a number of laps, seconds.
    #[arg(long, env = "TOFU_DURATION_S", conflicts_with = "laps")]
    pub duration_s: Option<f64>,
    /// Accelerometer, gyroscope and magnetometer rate, Hz.
    #[arg(long, env = "TOFU_SAMPLE_HZ", default_value_t = 100.0)]
    pub sample_hz: f64,
    /// Ranging cycle length (ToF cycles and the PCRB's time step), seconds.
    #[arg(long, env = "TOFU_CYCLE_S", default_value_t = 0.8)]
    pub cycle_s: f64,
    /// Switch error sources off, comma-separated: mag-disturbance, gyro-bias, hand-offset,
    /// accel-offset, pitch-wander (an ablation
    /// study: everything else a seed draws stays the same).
    #[arg(long, env = "TOFU_ABLATE", default_value = "")]
    pub ablate: Ablation,
    /// Where to write the site file (JSON); required without --runs.
    #[arg(long, env = "TOFU_SITE_OUT")]
    pub site_out: Option<PathBuf>,
    /// Where to write the trace (JSON Lines); required without --runs.
    #[arg(long, env = "TOFU_OUT")]
    pub out: Option<PathBuf>,
    /// Monte Carlo: simulate seeds SEED..SEED+RUNS, replay each in every mode, and print
    /// error statistics per mode beside the posterior CRB (writes no trace).
    #[arg(long, env = "TOFU_RUNS")]
    pub runs: Option<u32>,
    /// Monte Carlo: on-demand threshold on the 1-sigma semi-major axis, metres.
    #[arg(long, env = "TOFU_THRESHOLD_M", default_value_t = 1.5)]
    pub threshold_m: f64,
    /// Monte Carlo: prior 1-sigma of the range bias of an anchor without a calibrated bias,
    /// metres (the EKF's range-bias states; 0 switches them off).
    #[arg(long, env = "TOFU_RANGE_BIAS_STD_M", default_value_t = tofu_core::filter::ekf::RANGE_BIAS_STD_M)]
    pub range_bias_std_m: f64,
    /// Monte Carlo: write the error ECDFs of the modes as a PNG plot.
    #[arg(long, env = "TOFU_ECDF_PNG")]
    pub ecdf_png: Option<PathBuf>,
    /// Print the summary as JSON instead of text.
    #[arg(long, env = "TOFU_JSON", value_parser = BoolishValueParser::new())]
    pub json: bool,
}

impl SimulateArgs {
    /// The core's options for these flags.
    pub fn options(&self) -> Result<SimOptions> {
        if !(self.sample_hz.is_finite() && (1.0..=1000.0).contains(&self.sample_hz)) {
            bail!(
                "--sample-hz must be within 1..1000 Hz, got {}",
                self.sample_hz
            );
        }
        if !(self.cycle_s.is_finite() && (0.05..=10.0).contains(&self.cycle_s)) {
            bail!("--cycle-s must be within 0.05..10 s, got {}", self.cycle_s);
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0 && d <= MAX_DURATION_S) {
                bail!("--duration-s must be within (0, {MAX_DURATION_S}] s, got {d}");
            }
        }
        if let Some(l) = self.laps {
            if !(1..=MAX_LAPS).contains(&l) {
                bail!(
                    "--laps must be within 1..={MAX_LAPS} (and the walk stops at {MAX_DURATION_S} s, as --duration-s does), got {l}"
                );
            }
        }
        Ok(SimOptions {
            gps: self.gps,
            laps: self.laps,
            duration_s: self.duration_s,
            sample_hz: self.sample_hz,
            cycle_s: self.cycle_s,
            ablate: self.ablate,
            ..SimOptions::default()
        })
    }
}

/// The summary of a run as JSON (what was injected, counts, PCRB).
pub fn summary_json(sim: &Simulation, bound: &PcrbResult) -> serde_json::Value {
    let t = &sim.truth;
    let c = t.counts;
    let ranging = match &t.ranging {
        RangingTruth::Tof(n) => serde_json::json!({
            "kind": "tof",
            "ref0_cycles_true": n.ref0_cycles_true,
            "ref0_cycles_site": sim.site.tof.ref0_cycles,
            "jitter_std_cycles": n.jitter_std_cycles,
            "multipath_prob": n.multipath_prob,
            "outlier_prob": n.outlier_prob,
        }),
        RangingTruth::Ftm(n) => serde_json::json!({
            "kind": "ftm",
            "bias_m": n.bias_m,
            "std0_m": n.std0_m,
        }),
    };
    serde_json::json!({
        "seed": t.seed,
        "scenario": t.scenario.name(),
        "duration_s": t.duration_s(),
        "distance_m": t.distance_m(),
        "steps": t.steps(),
        "ablated": ablation_json(&t.options.ablate),
        "events": sim.events.len(),
        "anchors": sim.site.anchors.len(),
        "gait": { "slope": t.walker.gait.slope, "intercept": t.walker.gait.intercept },
        "mean_cadence_hz": t.mean_cadence_hz(),
        "stride_vs_default": t.stride_ratio_vs_default(),
        "hand_heading_offset_deg": t.hold.hand_heading_offset_rad.to_degrees(),
        "accel_offset_m_s2": t.imu.accel_offset_m_s2,
        "gyro_bias_rad_s": t.imu.gyro_bias_rad_s,
        "max_compass_bend_deg": t.max_bend_rad.to_degrees(),
        "ranging": ranging,
        "dropout_prob": t.dropout_prob,
        "counts": {
            "anchor_cycles": c.anchor_cycles, "dropouts": c.dropouts, "echoes": c.echoes,
            "multipath": c.multipath, "outliers": c.outliers, "ranges": c.ranges,
            "nlos": c.nlos, "range_outliers": c.range_outliers, "gps_fixes": c.gps_fixes,
            "gps_bad": c.gps_bad,
        },
        // At the truth rows a replay is scored at, with the fixes' latency
        // (`sim::pcrb::ScoredBounds`); at the cycles' ends in `pcrb_cycle_end`.
        "pcrb_rmse_m": bound.scored.pooled_rmse_bound_m,
        "pcrb_no_pdr_rmse_m": bound.scored.pooled_no_pdr_m,
        "pcrb_gait_unknown_rmse_m": bound.scored.pooled_gait_unknown_m,
        "pcrb_phone_rmse_m": bound.scored.pooled_phone_m,
        "pcrb_cycle_end": {
            "rmse_m": bound.pooled_rmse_bound_m,
            "no_pdr_rmse_m": bound.pooled_rmse_bound_no_pdr_m,
            "gait_unknown_rmse_m": bound.pooled_rmse_bound_gait_unknown_m,
            "phone_rmse_m": bound.pooled_rmse_bound_phone_m,
        },
    })
}

/// Runs `tofu simulate`.
pub fn run(a: SimulateArgs) -> Result<()> {
    let opts = a.options()?;
    if let Some(runs) = a.runs {
        if runs == 0 {
            bail!("--runs must be at least 1");
        }
        // A Monte Carlo writes no files: a path given with it would be silently ignored.
        if a.out.is_some() || a.site_out.is_some() {
            bail!(
                "--runs writes no trace or site (a Monte Carlo of {runs} seeds): drop --out \
                 (TOFU_OUT) and --site-out (TOFU_SITE_OUT), or drop --runs to write one \
                 simulation"
            );
        }
        super::monte_carlo::last_seed(a.seed, runs)?;
        if let Some(p) = &a.ecdf_png {
            crate::plot::prepare_png(p)?;
        }
        if !tofu_core::policy::is_threshold_m(a.threshold_m) {
            bail!("--threshold-m {}", tofu_core::policy::THRESHOLD_M_RULE);
        }
        let range_bias_std_m = super::replay::range_bias_std_m(a.range_bias_std_m)?;
        let mut modes = super::monte_carlo::standard_modes(a.threshold_m);
        for m in &mut modes {
            m.opts.set_range_bias_std_m(range_bias_std_m);
        }
        let rep = super::monte_carlo::run(a.seed, runs, a.scenario, &opts, &modes, !a.json)?;
        if a.json {
            outln!("{}", serde_json::to_string_pretty(&rep.to_json())?);
        } else {
            out!("{}", rep.table());
        }
        if let Some(p) = &a.ecdf_png {
            rep.ecdf_png(p)?;
        }
        return Ok(());
    }
    // One simulation draws no ECDF (its errors come from the replays of a Monte Carlo): the
    // path was accepted and nothing written.
    if a.ecdf_png.is_some() {
        bail!("--ecdf-png plots a Monte Carlo's errors: give --runs N, or drop --ecdf-png");
    }
    let (Some(site_out), Some(out)) = (&a.site_out, &a.out) else {
        bail!("--site-out and --out are required (or --runs N for a Monte Carlo)");
    };
    let sim = simulate(a.seed, a.scenario, &opts);
    // The site and the trace together or neither.
    let site_json = sim.site.to_json() + "\n";
    use super::files::{refuse_other_kind, FileKind};
    refuse_other_kind(site_out, "--site-out (TOFU_SITE_OUT)", FileKind::Site)?;
    refuse_other_kind(out, "--out (TOFU_OUT)", FileKind::Trace)?;
    write_all(&[(site_out, &site_json), (out, &sim.trace_jsonl())])?;
    let bound = pcrb(&sim, opts.cycle_s);
    let s = summary_json(&sim, &bound);
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    let t = &sim.truth;
    outln!(
        "{} seed {}: {:.1} s, {:.1} m, {} steps, {} anchors, {} events",
        t.scenario,
        t.seed,
        t.duration_s(),
        t.distance_m(),
        t.steps(),
        sim.site.anchors.len(),
        sim.events.len()
    );
    outln!(
        "gait: stride = {:.4}·f {:+.4} m ({:+.1}% vs default at {:.2} steps/s); hand offset {:+.1}°",
        t.walker.gait.slope,
        t.walker.gait.intercept,
        100.0 * t.stride_ratio_vs_default(),
        t.mean_cadence_hz(),
        t.hold.hand_heading_offset_rad.to_degrees()
    );
    let o = t.imu.accel_offset_m_s2;
    let b = t.imu.gyro_bias_rad_s;
    outln!(
        "accel offset [{:+.3}, {:+.3}, {:+.3}] m/s², gyro bias [{:+.4}, {:+.4}, {:+.4}] rad/s, compass bend ≤ {:.1}°",
        o[0], o[1], o[2], b[0], b[1], b[2], t.max_bend_rad.to_degrees()
    );
    let c = t.counts;
    match &t.ranging {
        RangingTruth::Tof(_) => outln!(
            "tof: {} echoes, {:.1}% multipath, {:.2}% outliers, {:.1}% anchor dropouts",
            c.echoes,
            pct(c.multipath, c.echoes),
            pct(c.outliers, c.echoes),
            pct(c.dropouts, c.anchor_cycles)
        ),
        RangingTruth::Ftm(n) => outln!(
            "ftm: {} ranges, biases {} m (not in the site file), {:.1}% anchor dropouts",
            c.ranges,
            n.bias_m
                .iter()
                .map(|(k, v)| format!("{k} {v:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            pct(c.dropouts, c.anchor_cycles)
        ),
    }
    if opts.gps {
        outln!(
            "gps: {} fixes, {} more than 10 m off",
            c.gps_fixes,
            c.gps_bad
        );
    }
    outln!(
        "PCRB: RMSE bound {:.3} m fused with PDR ({:.3} m with the walker's stride scale and hand offset unknown, {}), {:.3} m ranging without steps, over the {} truth rows a replay is scored at (fixes {} s late); {:.3} m fused at the ends of {} cycles of {} s",
        bound.scored.pooled_rmse_bound_m,
        bound.scored.pooled_gait_unknown_m,
        bound.scored.pooled_phone_m.map_or_else(
            || format!(
                "none with the phone's heading unknown: more than {PHONE_BOUND_MAX_STEPS} steps"
            ),
            |v| format!(
                "{v:.3} m and the phone's heading known only from its gyro and compass"
            )
        ),
        bound.scored.pooled_no_pdr_m,
        bound.scored.t_s.len(),
        ReplayOptions::default().network_delay_s,
        bound.pooled_rmse_bound_m,
        bound.rmse_bound_m.len(),
        bound.cycle_s
    );
    Ok(())
}

fn pct(a: u64, b: u64) -> f64 {
    if b == 0 {
        0.0
    } else {
        100.0 * a as f64 / b as f64
    }
}

/// What `--ablate` switched off, as the JSON outputs (one run, and a Monte Carlo) name it.
pub fn ablation_json(a: &tofu_core::sim::Ablation) -> serde_json::Value {
    serde_json::json!({
        "mag_disturbance": a.mag_disturbance,
        "gyro_bias": a.gyro_bias,
        "hand_offset": a.hand_offset,
        "accel_offset": a.accel_offset,
        "pitch_wander": a.pitch_wander,
    })
}

/// The `--ablate` names of what `a` switched off, in [`tofu_core::sim::ABLATION_NAMES`]'
/// order.
pub fn ablated_names(a: &tofu_core::sim::Ablation) -> Vec<&'static str> {
    [
        (a.mag_disturbance, "mag-disturbance"),
        (a.gyro_bias, "gyro-bias"),
        (a.hand_offset, "hand-offset"),
        (a.accel_offset, "accel-offset"),
        (a.pitch_wander, "pitch-wander"),
    ]
    .into_iter()
    .filter_map(|(off, name)| off.then_some(name))
    .collect()
}
