//! What the "true step times" stage of `fusion_budget` gains, split (thesis testbed, 20
//! seeds, magnetic disturbance and gyro bias off as at that stage): the step detector
//! against platform step events at (a) the detector's own confirmation times, (b) the
//! heel-strike times it detected, (c) the true heel strikes. It also prints how the
//! detected steps match the truth (count, strike-time offset and spread, and the detector's
//! latency from strike to confirmation).
//!
//! A platform step is applied, with the heading read, when its event arrives; so (b) and (c)
//! see each step at its strike, which a live detector only knows ≈ 0.3 s later: (b) − (a)
//! is the worth of that look-ahead, not of a better detector.
//!
//! `cargo run --release -p tofu-tests --example step_timing`
use tofu_core::evaluate::evaluate;
use tofu_core::pdr::dead_reckoning::{PdrConfig, PdrFrontEnd};
use tofu_core::replay::{replay, Mode, ReplayOptions};
use tofu_core::sim::{pcrb, simulate, Ablation, Scenario, SimOptions};
use tofu_core::{Event, EventKind};

fn main() {
    let opts = ReplayOptions {
        mode: Mode::Fused,
        ..ReplayOptions::default()
    };
    let sim_opts = SimOptions {
        ablate: Ablation {
            mag_disturbance: true,
            gyro_bias: true,
            ..Ablation::default()
        },
        ..SimOptions::default()
    };
    for stage in [
        "detector",
        "confirmations as platform steps",
        "detected strikes as platform steps",
        "true strikes",
    ] {
        let mut lat = 0.0;
        let (mut sq, mut n, mut b) = (0.0, 0usize, 0.0);
        let (mut dt_sum, mut dt_sq, mut cnt, mut ndet, mut ntrue) =
            (0.0, 0.0, 0usize, 0usize, 0usize);
        for seed in 1..=20u64 {
            let mut sim = simulate(seed, Scenario::ThesisTestbed, &sim_opts);
            // The bound where the track is scored (truth rows, the fixes' latency).
            b += tofu_core::sim::pcrb::pooled_rms(&pcrb(&sim, 0.8).scored.rmse_bound_m);
            let mut fe = PdrFrontEnd::new(PdrConfig::default(), sim.site.frame, sim.site.gait);
            let pairs: Vec<(f64, f64)> = sim
                .events
                .iter()
                .filter_map(|e| fe.feed(e).map(|s| (s.t, e.t)))
                .collect();
            let det: Vec<f64> = pairs.iter().map(|p| p.0).collect();
            let conf: Vec<f64> = pairs.iter().map(|p| p.1).collect();
            lat += pairs.iter().map(|p| p.1 - p.0).sum::<f64>();
            let truth: Vec<f64> = sim.truth.plan.steps.iter().map(|s| s.t_s).collect();
            ndet += det.len();
            ntrue += truth.len();
            for t in &det {
                let near = truth
                    .iter()
                    .map(|u| t - u)
                    .min_by(|a, b| a.abs().total_cmp(&b.abs()))
                    .unwrap();
                if near.abs() < 0.2 {
                    dt_sum += near;
                    dt_sq += near * near;
                    cnt += 1;
                }
            }
            let times = match stage {
                "detector" => None,
                "detected strikes as platform steps" => Some(det),
                "confirmations as platform steps" => Some(conf),
                _ => Some(truth),
            };
            if let Some(ts) = times {
                for t in ts {
                    sim.events.push(Event {
                        t,
                        kind: EventKind::Step,
                    });
                }
                sim.events.sort_by(|a, b| a.t.total_cmp(&b.t));
            }
            let out = replay(&sim.events, &sim.site, &opts).expect("valid");
            let e = evaluate(&sim.events, &out.rows);
            for v in &e.errors_m {
                sq += v * v;
                n += 1;
            }
        }
        let rmse = (sq / n as f64).sqrt();
        let m = dt_sum / cnt as f64;
        println!("{stage:<40} rmse {rmse:.3} m = {:.2}× PCRB; detected {ndet} vs true {ntrue}; strike offset {:+.3} s, std {:.3} s; latency {:.3} s", rmse / (b / 20.0), m, (dt_sq / cnt as f64 - m * m).sqrt(), lat / ndet as f64);
    }
}
