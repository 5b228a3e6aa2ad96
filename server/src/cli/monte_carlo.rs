//! `tofu simulate --runs R`: Monte Carlo over seeds N..N+R of a scenario. Each run is
//! replayed in every mode; errors are pooled over runs into per-mode statistics and ECDFs,
//! beside the posterior Cramér–Rao bound of the injected noise, and the thesis's "use
//! every k-th fix" sweep (Fig. 5.10).

use std::path::Path;

use anyhow::{Context, Result};
use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressStyle};
use tofu_core::evaluate::evaluate;
use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};
use tofu_core::sim::pcrb::pcrb_delayed;
use tofu_core::sim::pcrb::pooled_rms;
use tofu_core::sim::{simulate, Scenario, SimOptions};

use crate::plot::{ecdf_points, line_plot, Series};

/// One replay configuration of the Monte Carlo.
#[derive(Debug, Clone)]
pub struct McMode {
    /// Label.
    pub name: String,
    /// Options.
    pub opts: ReplayOptions,
}

/// Pooled result of one configuration.
pub use tofu_core::evaluate::Pooled as McResult;

/// The standard set: tof, fused, ondemand (EKF and thesis KF), and fused with every k-th fix.
pub fn standard_modes(threshold_m: f64) -> Vec<McMode> {
    let o = |mode, filter| ReplayOptions {
        mode,
        filter,
        threshold_m,
        ..Default::default()
    };
    let mut v = vec![
        McMode {
            name: "tof".into(),
            opts: o(Mode::Tof, FilterKind::Ekf),
        },
        McMode {
            name: "fused".into(),
            opts: o(Mode::Fused, FilterKind::Ekf),
        },
        McMode {
            name: "ondemand".into(),
            opts: o(Mode::Ondemand, FilterKind::Ekf),
        },
        McMode {
            name: "fused thesis-kf".into(),
            opts: o(Mode::Fused, FilterKind::ThesisKf),
        },
        McMode {
            name: "ondemand thesis-kf".into(),
            opts: o(Mode::Ondemand, FilterKind::ThesisKf),
        },
        McMode {
            name: "pdr".into(),
            opts: o(Mode::Pdr, FilterKind::Ekf),
        },
    ];
    for k in [2u32, 3, 5, 10] {
        v.push(McMode {
            name: format!("fused, 1 fix in {k}"),
            opts: ReplayOptions {
                every_kth: k,
                ..o(Mode::Fused, FilterKind::Ekf)
            },
        });
    }
    v
}

/// Monte Carlo results.
#[derive(Debug, Clone)]
pub struct McReport {
    /// Scenario.
    pub scenario: Scenario,
    /// What `--ablate` switched off in every run.
    pub ablate: tofu_core::sim::Ablation,
    /// Ranging cycle of the walks and their replays, s.
    pub cycle_s: f64,
    /// Seeds used.
    pub seeds: Vec<u64>,
    /// Per configuration.
    pub results: Vec<McResult>,
    /// PCRB RMSE bound pooled over runs and the truth rows a track is scored at, with the
    /// fixes' latency (with PDR; `sim::pcrb::ScoredBounds`), m. The three below likewise.
    pub pcrb_m: f64,
    /// PCRB RMSE bound without steps, pooled, m.
    pub pcrb_no_pdr_m: f64,
    /// PCRB RMSE bound with the walker's stride scale and hand offset unknown, pooled, m.
    pub pcrb_gait_unknown_m: f64,
    /// PCRB with the phone's heading known only through its gyro and compass, m; None
    /// when a run was too long for it (`sim::pcrb::PHONE_BOUND_MAX_STEPS`).
    pub pcrb_phone_m: Option<f64>,
    /// The four bounds at the cycles' ends without latency, pooled over runs and cycles
    /// (with PDR, without steps, gait unknown, phone), m: the form before December 2026.
    pub pcrb_cycle_end_m: [Option<f64>; 4],
}

/// The last seed of `runs` runs from `seed0`; an error when it would pass `u64::MAX`.
pub fn last_seed(seed0: u64, runs: u32) -> Result<u64> {
    seed0
        .checked_add(u64::from(runs).saturating_sub(1))
        .with_context(|| {
            format!(
                "--seed {seed0} with --runs {runs} needs seeds past {}: give a smaller --seed",
                u64::MAX
            )
        })
}

/// Runs the Monte Carlo with a progress bar on standard error.
pub fn run(
    seed0: u64,
    runs: u32,
    scenario: Scenario,
    sim_opts: &SimOptions,
    modes: &[McMode],
    progress: bool,
) -> Result<McReport> {
    let mut results: Vec<McResult> = modes.iter().map(|m| McResult::new(&m.name)).collect();
    let bar = if progress {
        ProgressBar::new(runs as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} runs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("simulate {}", scenario.name()));
    let (t0, every) = (std::time::Instant::now(), u64::from(runs / 10).max(1));
    // Bounds at every scored truth row of every run, pooled as the RMSEs are
    // (`sim::pcrb::pooled_rms`); and at every cycle's end.
    let (mut pc, mut pc0, mut pcu, mut pch) =
        (Vec::new(), Vec::new(), Vec::new(), Some(Vec::new()));
    let (mut ec, mut ec0, mut ecu, mut ech) =
        (Vec::new(), Vec::new(), Vec::new(), Some(Vec::new()));
    let seeds: Vec<u64> = if runs == 0 {
        Vec::new()
    } else {
        (seed0..=last_seed(seed0, runs)?).collect()
    };
    for &seed in &seeds {
        let sim = simulate(seed, scenario, sim_opts);
        let delay_s = modes.first().map_or_else(
            || tofu_core::replay::ReplayOptions::default().network_delay_s,
            |m| m.opts.network_delay_s,
        );
        let b = pcrb_delayed(&sim, sim_opts.cycle_s, delay_s);
        let phone = b.pooled_rmse_bound_phone_m.is_some();
        pc.extend(&b.scored.rmse_bound_m);
        pc0.extend(&b.scored.no_pdr_m);
        pcu.extend(&b.scored.gait_unknown_m);
        pch = pch.filter(|_| phone).map(|mut v| {
            v.extend(&b.scored.phone_m);
            v
        });
        ec.extend(&b.rmse_bound_m);
        ec0.extend(&b.rmse_bound_no_pdr_m);
        ecu.extend(&b.rmse_bound_gait_unknown_m);
        ech = ech.filter(|_| phone).map(|mut v| {
            v.extend(&b.rmse_bound_phone_m);
            v
        });
        for (m, r) in modes.iter().zip(results.iter_mut()) {
            // Replayed at the cycle the walk was simulated and its bound computed with (a
            // review saw `--cycle-s 1.6` walks replayed at the default 0.8 s).
            let opts = ReplayOptions {
                cycle_s: sim_opts.cycle_s,
                ..m.opts
            };
            let out = replay(&sim.events, &sim.site, &opts)?;
            r.add(evaluate(&sim.events, &out.rows), &out.summary);
        }
        bar.inc(1);
        // Where the bar cannot draw (standard error redirected to a log), a line now and
        // then instead: a 20-run Monte Carlo was half a minute of silence.
        let done = bar.position();
        if progress
            && !std::io::stderr().is_terminal()
            && (done % every == 0 || done == u64::from(runs))
        {
            errln!(
                "simulate {}: {done}/{runs} runs, {:.1} s",
                scenario.name(),
                t0.elapsed().as_secs_f64()
            );
        }
    }
    bar.finish_and_clear();
    Ok(McReport {
        scenario,
        ablate: sim_opts.ablate,
        cycle_s: sim_opts.cycle_s,
        seeds,
        results,
        pcrb_m: pooled_rms(&pc),
        pcrb_no_pdr_m: pooled_rms(&pc0),
        pcrb_gait_unknown_m: pooled_rms(&pcu),
        pcrb_phone_m: pch.map(|v| pooled_rms(&v)),
        pcrb_cycle_end_m: [
            Some(pooled_rms(&ec)),
            Some(pooled_rms(&ec0)),
            Some(pooled_rms(&ecu)),
            ech.map(|v| pooled_rms(&v)),
        ],
    })
}

/// A bound in metres, or "n/a" when it was not computed.
fn fmt_m(v: Option<f64>) -> String {
    v.map_or_else(
        || "n/a (walk too long)".to_string(),
        |v| format!("{v:.3} m"),
    )
}

/// A table cell with `decimals`, or "n/a" for a figure that could not be computed (a mode
/// that scored nothing: NaN, not a perfect 0).
pub fn cell(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "n/a".to_string()
    }
}

/// A number the user gave, as short as it reads: `1`, `0.85` as written (Display), and one
/// whose Display runs past 12 characters with an exponent (`1e-300`, not 300 zeros).
pub fn short_number(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() <= 12 {
        plain
    } else {
        format!("{v:e}")
    }
}

/// A JSON figure: None (null) for one that could not be computed.
pub fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl McReport {
    /// The result named `name`.
    pub fn get(&self, name: &str) -> Option<&McResult> {
        self.results.iter().find(|r| r.name == name)
    }

    /// What sets this run apart from a default one, for the table's header: the cycle
    /// when it is not the default, and what `--ablate` switched off (a saved table did not
    /// say, a review).
    fn setting(&self) -> String {
        let mut s = String::new();
        if self.cycle_s != ReplayOptions::default().cycle_s {
            s += &format!(", {} s cycles", self.cycle_s);
        }
        let off = super::simulate::ablated_names(&self.ablate);
        if !off.is_empty() {
            s += &format!(", without {}", off.join(", "));
        }
        s
    }

    /// A text table, with ratios to `tof` and to the PCRB.
    pub fn table(&self) -> String {
        let tof = self.get("tof").map_or(f64::NAN, |r| r.mean_m());
        let mut s = format!(
            "{} Monte Carlo, {} runs (seeds {}..={}){}; PCRB RMSE bound at the scored truth rows, with the fixes' latency, {:.3} m (gait and hand offset unknown: {:.3} m; and the phone's heading from its gyro and compass: {}; no steps: {:.3} m; at the cycles' ends without latency: {})\n\
             mode                  mean_m  median  p90     rmse   ×tof   rmse×PCRB  (gait unknown)  (phone)  cycles used  2σ cover\n",
            self.scenario.name(),
            self.seeds.len(),
            self.seeds.first().unwrap_or(&0),
            self.seeds.last().unwrap_or(&0),
            self.setting(),
            self.pcrb_m,
            self.pcrb_gait_unknown_m,
            fmt_m(self.pcrb_phone_m),
            self.pcrb_no_pdr_m,
            self.pcrb_cycle_end_m
                .iter()
                .map(|v| v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.3}")))
                .collect::<Vec<_>>()
                .join(" / ")
                + " m"
        );
        for r in &self.results {
            s.push_str(&format!(
                "{:<20} {:>7} {:>7} {:>7} {:>7} {:>6} {:>9} {:>15} {:>8} {:>9.1} % {:>7} %\n",
                r.name,
                cell(r.mean_m(), 3),
                cell(r.percentile_m(50.0), 3),
                cell(r.percentile_m(90.0), 3),
                cell(r.rmse_m(), 3),
                cell(r.mean_m() / tof, 2),
                cell(r.rmse_m() / self.pcrb_m, 2),
                cell(r.rmse_m() / self.pcrb_gait_unknown_m, 2),
                cell(self.pcrb_phone_m.map_or(f64::NAN, |b| r.rmse_m() / b), 2),
                100.0 * r.cycle_fraction(),
                cell(100.0 * r.coverage_2sigma(), 1)
            ));
        }
        s
    }

    /// JSON form.
    pub fn to_json(&self) -> serde_json::Value {
        let tof = self.get("tof").map_or(f64::NAN, |r| r.mean_m());
        serde_json::json!({
            "scenario": self.scenario.name(),
            "seeds": self.seeds,
            "cycle_s": self.cycle_s,
            "ablated": super::simulate::ablation_json(&self.ablate),
            "pcrb_rmse_m": self.pcrb_m,
            "pcrb_no_pdr_rmse_m": self.pcrb_no_pdr_m,
            "pcrb_gait_unknown_rmse_m": self.pcrb_gait_unknown_m,
            "pcrb_phone_rmse_m": self.pcrb_phone_m,
            "pcrb_cycle_end": {
                "rmse_m": self.pcrb_cycle_end_m[0],
                "no_pdr_rmse_m": self.pcrb_cycle_end_m[1],
                "gait_unknown_rmse_m": self.pcrb_cycle_end_m[2],
                "phone_rmse_m": self.pcrb_cycle_end_m[3],
            },
            "modes": self.results.iter().map(|r| serde_json::json!({
                "name": r.name,
                "mean_m": finite(r.mean_m()),
                "median_m": finite(r.percentile_m(50.0)),
                "p90_m": finite(r.percentile_m(90.0)),
                "rmse_m": finite(r.rmse_m()),
                "ratio_to_tof": finite(r.mean_m() / tof),
                "rmse_over_pcrb": finite(r.rmse_m() / self.pcrb_m),
                "rmse_over_pcrb_gait_unknown": finite(r.rmse_m() / self.pcrb_gait_unknown_m),
                "rmse_over_pcrb_phone": self.pcrb_phone_m.and_then(|b| finite(r.rmse_m() / b)),
                "cycle_fraction": r.cycle_fraction(),
                "coverage_2sigma": finite(r.coverage_2sigma()),
                "scored": r.errors_m.len(),
            })).collect::<Vec<_>>(),
        })
    }

    /// ECDF plot of the main modes.
    pub fn ecdf_png(&self, path: &Path) -> Result<()> {
        let series: Vec<Series> = self
            .results
            .iter()
            .filter(|r| !r.name.starts_with("fused, 1 fix in") && r.name != "pdr")
            .map(|r| Series {
                label: &r.name,
                points: ecdf_points(&r.errors_m),
            })
            .collect();
        line_plot(
            path,
            &format!(
                "{}: error ECDF over {} runs (simulated)",
                self.scenario.name(),
                self.seeds.len()
            ),
            "error (m)",
            "fraction of truth rows",
            &series,
        )
    }
}
