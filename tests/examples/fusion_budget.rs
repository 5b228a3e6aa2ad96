//! Where the fused filter loses against the posterior CRB on the simulated thesis testbed: an
//! ablation study. Each stage removes one more error source the bound does not carry (the
//! bound assumes a calibrated phone: known stride, heading and step times), and prints the
//! fused error beside the bound:
//!
//! 1. the scenario as `tofu simulate --scenario thesis-testbed` makes it;
//! 2. without the indoor magnetic disturbances (`--ablate mag-disturbance`);
//! 3. and without gyro bias (`--ablate mag-disturbance,gyro-bias`);
//! 4. and with platform step events at the true heel strikes (no step detector);
//! 5. and with the walker's own gait profile in the site file (no stride mismatch);
//! 6. and with Gaussian ranges of the same spread as the echo pipeline's (no multipath or
//!    quantisation structure, no outliers), one per anchor at its own ranging time;
//! 7. and no hand heading offset (`--ablate …,hand-offset`);
//! 8. and no accelerometer offset (tilt, hence compass, errors; `accel-offset`);
//! 9. and the phone at a steady pitch (`pitch-wander`);
//! 10. and the filter's random walks nearly off (no heading-bias walk, a position walk of
//!     0.02 m/√s instead of 0.1), as the ideal inputs of stage 9 allow: what is left is the
//!     filter's motion model, a position that jumps a stride at each heel strike while the
//!     walker (and the bound's displacement) moves continuously between them.
//!
//! The error of the track as scored (every truth row against the latest estimate) is set
//! against the bound at those rows, with the fixes' latency (`pcrb_m`, `ScoredBounds`); the
//! error of the estimates at the rows that follow a fix (`fix_rmse_m`) against the bound at
//! the cycles' ends (`end_pcrb_m`).
//!
//! `cargo run --release -p tofu-tests --example fusion_budget [RUNS]` (default 20 seeds).

use tofu_core::evaluate::evaluate;
use tofu_core::replay::cycles::{window_ranges, windows, RangingConfig};
use tofu_core::replay::{replay, Mode, ReplayOptions};
use tofu_core::sim::echoes::distance_3d;
use tofu_core::sim::pcrb::pooled_rms;
use tofu_core::sim::rng::SimRng;
use tofu_core::sim::{pcrb, simulate, Ablation, Scenario, SimOptions, Simulation};
use tofu_core::trace::RangeMeasurement;
use tofu_core::tracker::Source;
use tofu_core::{Event, EventKind};

/// Stream id of the Gaussian ranges of stage 6 (apart from the simulator's own streams).
const GAUSS_STREAM: u64 = 0x6a55;

/// Steps as platform events at the true heel strikes.
fn true_steps(sim: &mut Simulation) {
    for s in &sim.truth.plan.steps {
        sim.events.push(Event {
            t: s.t_s,
            kind: EventKind::Step,
        });
    }
    sim.events.sort_by(|a, b| a.t.total_cmp(&b.t));
}

/// Residuals (pipeline range − true distance at the anchor's ranging time) of every window.
fn range_residuals(sim: &Simulation, cfg: &RangingConfig) -> Vec<f64> {
    let mut out = Vec::new();
    for w in windows(&sim.events, 0.8) {
        let times = w.anchor_times_s();
        for r in window_ranges(&sim.site, &w, cfg) {
            let (Some(a), Some(t)) = (sim.site.anchor(&r.anchor), times.get(&r.anchor)) else {
                continue;
            };
            out.push(r.distance_m - distance_3d(sim.truth.position_at(*t), a));
        }
    }
    out
}

/// Replaces the echoes with one Gaussian range (σ = `std_m`) per anchor and window. They have
/// no bias, and the site says so (`bias_m` 0): otherwise the filter would take them for
/// uncalibrated FTM ranges and give each anchor a range-bias state.
fn gaussian_ranges(sim: &mut Simulation, std_m: f64) {
    for a in &mut sim.site.anchors {
        a.bias_m = Some(0.0);
    }
    let mut r = SimRng::new(sim.truth.seed, GAUSS_STREAM);
    let wins = windows(&sim.events, 0.8);
    sim.events.retain(|e| !matches!(e.kind, EventKind::Tof(_)));
    for w in &wins {
        for (anchor, t) in w.anchor_times_s() {
            let Some(a) = sim.site.anchor(&anchor) else {
                continue;
            };
            let d = distance_3d(sim.truth.position_at(t), a);
            sim.events.push(Event {
                t,
                kind: EventKind::Range(RangeMeasurement {
                    anchor,
                    distance_m: (d + std_m * r.normal()).max(0.0),
                    std_m,
                    device: None,
                }),
            });
        }
    }
    sim.events.sort_by(|a, b| a.t.total_cmp(&b.t));
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

fn main() {
    let runs: u64 = tofu_tests::first_arg_or(20);
    let opts = ReplayOptions {
        mode: Mode::Fused,
        ..ReplayOptions::default()
    };
    // The spread the Gaussian ranges of stage 6 get: the echo pipeline's own, measured.
    let mut res = Vec::new();
    for seed in 1..=runs {
        let sim = simulate(seed, Scenario::ThesisTestbed, &SimOptions::default());
        res.extend(range_residuals(&sim, &opts.ranging));
    }
    let (bias_m, std_m) = mean_std(&res);
    println!(
        "thesis-testbed, seeds 1..={runs}; echo pipeline ranges: bias {bias_m:+.3} m, std {std_m:.3} m ({} ranges)",
        res.len()
    );
    let stages = [
        "as simulated",
        "no magnetic disturbance",
        "+ no gyro bias",
        "+ true step times",
        "+ the walker's own gait",
        "+ Gaussian ranges (same std)",
        "+ no hand offset",
        "+ no accelerometer offset",
        "+ steady pitch",
        "+ filter random walks ~off",
    ];
    println!(
        "{:<32} {:>8} {:>8} {:>10} {:>8} {:>10} {:>9} {:>9}",
        "stage", "mean_m", "rmse_m", "fix_rmse_m", "pcrb_m", "end_pcrb_m", "rmse/pcrb", "fix/end"
    );
    for (i, name) in stages.iter().enumerate() {
        let mut opts = opts;
        if i >= 9 {
            opts.tracker.noise.pos_walk_still_m_per_sqrt_s = 0.02;
            opts.tracker.noise.pos_walk_walking_m_per_sqrt_s = 0.02;
            opts.tracker.noise.bias_walk_rad_per_sqrt_m = 0.0;
            opts.tracker.noise.bias_walk_rad_per_sqrt_s = 0.0;
        }
        let ablate = Ablation {
            mag_disturbance: i >= 1,
            gyro_bias: i >= 2,
            hand_offset: i >= 6,
            accel_offset: i >= 7,
            pitch_wander: i >= 8,
        };
        let sim_opts = SimOptions {
            ablate,
            ..SimOptions::default()
        };
        let (mut errs, mut fix_sq, mut bound, mut end_bound) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for seed in 1..=runs {
            let mut sim = simulate(seed, Scenario::ThesisTestbed, &sim_opts);
            let b = pcrb(&sim, 0.8);
            bound.extend(b.scored.rmse_bound_m);
            end_bound.extend(b.rmse_bound_m);
            if i >= 3 {
                true_steps(&mut sim);
            }
            if i >= 4 {
                sim.site.gait = sim.truth.walker.gait;
            }
            if i >= 5 {
                gaussian_ranges(&mut sim, std_m);
            }
            let out = replay(&sim.events, &sim.site, &opts).expect("valid options");
            let e = evaluate(&sim.events, &out.rows);
            errs.extend(e.errors_m);
            for r in out.rows.iter().filter(|r| r.source == Source::Fix) {
                let p = sim.truth.position_at(r.t);
                fix_sq.push((r.x - p[0]).powi(2) + (r.y - p[1]).powi(2));
            }
        }
        let n = errs.len().max(1) as f64;
        let mean = errs.iter().sum::<f64>() / n;
        let rmse = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        let fix_rmse = (fix_sq.iter().sum::<f64>() / fix_sq.len().max(1) as f64).sqrt();
        let (bound, end_bound) = (pooled_rms(&bound), pooled_rms(&end_bound));
        println!(
            "{name:<32} {mean:>8.3} {rmse:>8.3} {fix_rmse:>10.3} {bound:>8.3} {end_bound:>10.3} {:>9.2} {:>9.2}",
            rmse / bound,
            fix_rmse / end_bound
        );
    }
}
