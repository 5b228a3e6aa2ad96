//! Seeded simulation that picks the ToF estimator and outlier rejection (see the `tof`
//! module doc for the table). Run with
//! `cargo test -p tofu-core --lib tof_sim -- --nocapture` to print the figures.
//!
//! Echo model (task brief, after thesis §1.2 / §5.2): integer cycles; Gaussian jitter
//! σ = 2 cycles; on 30% of echoes a multipath excess, exponential with mean
//! 1.2·(1 + d/15 m) cycles; 0.3% huge outliers uniform over ref0 ± 3000 cycles;
//! distances uniform in 1–30 m; 4 PHY rates × 10 echoes per window.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Exp, Normal};

use super::*;

const RATES: [f64; 4] = [1.0, 2.0, 5.5, 11.0];
const WINDOWS: usize = 4000;
const TUNING_SEED: u64 = 1;
const HOLDOUT_SEED: u64 = 2;

/// One simulated window: (true distance m, echoes).
fn window(rng: &mut StdRng, cal: &TofCalibration) -> (f64, Vec<TofEcho>) {
    let mpc = cal.metres_per_cycle();
    let d = rng.gen_range(1.0..30.0);
    let jitter = Normal::new(0.0, 2.0).unwrap();
    let excess = Exp::new(1.0 / (1.2 * (1.0 + d / 15.0))).unwrap();
    let mut ev = Vec::with_capacity(40);
    for rate in RATES {
        let ref0 = cal.ref0_for(rate).unwrap();
        for _ in 0..10 {
            let mut tof = ref0 + d / mpc + jitter.sample(rng);
            if rng.gen_bool(0.3) {
                tof += excess.sample(rng);
            }
            if rng.gen_bool(0.003) {
                tof = ref0 + rng.gen_range(-3000.0..3000.0);
            }
            ev.push(TofEcho {
                anchor: "A".into(),
                rate_mbps: rate,
                cycles: tof.round(),
            });
        }
    }
    (d, ev)
}

#[derive(Debug, Default, Clone, Copy)]
struct Score {
    n: usize,
    bias_m: f64,
    rmse_m: f64,
    rmse_far_m: f64,
    z_rms: f64,
    missing: usize,
    band_bias_m: [f64; 3],
}

fn score(cfg: &TofFilterConfig, seed: u64) -> Score {
    let cal = TofCalibration::default();
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut s, mut ss, mut zz, mut far_ss, mut far_n, mut n, mut missing) =
        (0.0, 0.0, 0.0, 0.0, 0usize, 0usize, 0usize);
    let (mut bb, mut bn) = ([0.0; 3], [0usize; 3]);
    for _ in 0..WINDOWS {
        let (d, ev) = window(&mut rng, &cal);
        let r = ranges_from_echoes(&ev, &cal, cfg);
        let Some(r) = r.first() else {
            missing += 1;
            continue;
        };
        let e = r.distance_m - d;
        s += e;
        ss += e * e;
        zz += (e / r.std_m).powi(2);
        let band = ((d / 10.0) as usize).min(2);
        bb[band] += e;
        bn[band] += 1;
        if d >= 20.0 {
            far_ss += e * e;
            far_n += 1;
        }
        n += 1;
    }
    let nf = n.max(1) as f64;
    Score {
        n,
        bias_m: s / nf,
        rmse_m: (ss / nf).sqrt(),
        rmse_far_m: (far_ss / far_n.max(1) as f64).sqrt(),
        z_rms: (zz / nf).sqrt(),
        missing,
        band_bias_m: [0, 1, 2].map(|i| bb[i] / bn[i].max(1) as f64),
    }
}

fn candidates() -> Vec<(&'static str, TofEstimator)> {
    vec![
        ("median", TofEstimator::Median),
        ("percentile model (eq. 1.5)", TofEstimator::PercentileModel),
        ("percentile 0.25", TofEstimator::Percentile { q: 0.25 }),
        ("percentile 0.30", TofEstimator::Percentile { q: 0.30 }),
        ("percentile 0.35", TofEstimator::Percentile { q: 0.35 }),
        ("percentile 0.40", TofEstimator::Percentile { q: 0.40 }),
        ("percentile 0.45", TofEstimator::Percentile { q: 0.45 }),
        ("mean", TofEstimator::Mean),
        (
            "trimmed mean 20%/20%",
            TofEstimator::TrimmedMean {
                low: 0.2,
                high: 0.2,
            },
        ),
        (
            "trimmed mean 10%/30%",
            TofEstimator::TrimmedMean {
                low: 0.1,
                high: 0.3,
            },
        ),
        (
            "trimmed mean 10%/40%",
            TofEstimator::TrimmedMean {
                low: 0.1,
                high: 0.4,
            },
        ),
        (
            "trimmed mean 5%/35%",
            TofEstimator::TrimmedMean {
                low: 0.05,
                high: 0.35,
            },
        ),
        (
            "trimmed mean 15%/35%",
            TofEstimator::TrimmedMean {
                low: 0.15,
                high: 0.35,
            },
        ),
    ]
}

fn print_row(name: &str, rej: &str, sc: &Score) {
    println!(
        "| {name:<26} | {rej:<20} | {:+.3} | {:.3} | {:.3} | {:+.2} {:+.2} {:+.2} | {:.2} | {} |",
        sc.bias_m,
        sc.rmse_m,
        sc.rmse_far_m,
        sc.band_bias_m[0],
        sc.band_bias_m[1],
        sc.band_bias_m[2],
        sc.z_rms,
        sc.missing
    );
}

fn rejections() -> Vec<(&'static str, OutlierRejection)> {
    vec![
        ("none", OutlierRejection::None),
        (
            "Thompson tau a=0.05",
            OutlierRejection::ThompsonTau { alpha: 0.05 },
        ),
        (
            "Thompson tau a=0.001",
            OutlierRejection::ThompsonTau { alpha: 0.001 },
        ),
        ("MAD k=3.5", OutlierRejection::Mad { k: 3.5 }),
        ("MAD k=5", OutlierRejection::Mad { k: 5.0 }),
    ]
}

#[test]
fn tof_sim_estimator_choice() {
    let default = TofFilterConfig::default();
    let header = "| estimator | rejection | bias m | RMSE m | RMSE 20-30 m | bias 1-10, 10-20, 20-30 m | z-RMS | no range |";
    // Tuning seed: which (estimator, rejection) has the lowest RMSE?
    println!("tuning seed {TUNING_SEED}, {WINDOWS} windows\n{header}");
    let mut best = (f64::INFINITY, "", "");
    for (rname, rej) in rejections() {
        for (name, est) in candidates() {
            let sc = score(
                &TofFilterConfig {
                    estimator: est,
                    rejection: rej,
                    ..default
                },
                TUNING_SEED,
            );
            print_row(name, rname, &sc);
            if sc.rmse_m < best.0 {
                best = (sc.rmse_m, name, rname);
            }
        }
    }
    println!(
        "best on tuning seed: {} + {} ({:.3} m)",
        best.1, best.2, best.0
    );
    let def = score(&default, TUNING_SEED);
    assert!(
        def.rmse_m <= best.0 * 1.02,
        "default {:?} + {:?}: RMSE {:.3} m, best {best:?}: re-pick the default",
        default.estimator,
        default.rejection,
        def.rmse_m
    );

    // Hold-out seed: the figures reported in the module doc.
    println!("\nhold-out seed {HOLDOUT_SEED}, default rejection\n{header}");
    let mut hold = Vec::new();
    for (name, est) in candidates() {
        let sc = score(
            &TofFilterConfig {
                estimator: est,
                ..default
            },
            HOLDOUT_SEED,
        );
        print_row(name, "default", &sc);
        hold.push((est, default.rejection, sc));
    }
    println!("\nhold-out seed {HOLDOUT_SEED}, default estimator\n{header}");
    for (rname, rej) in rejections() {
        let sc = score(
            &TofFilterConfig {
                rejection: rej,
                ..default
            },
            HOLDOUT_SEED,
        );
        print_row("default", rname, &sc);
    }
    let get = |e: TofEstimator| {
        hold.iter()
            .find(|(x, r, _)| *x == e && *r == default.rejection)
            .unwrap()
            .2
    };
    let d = get(default.estimator);
    assert!(d.rmse_m < get(TofEstimator::Median).rmse_m);
    assert!(d.rmse_m < get(TofEstimator::PercentileModel).rmse_m);
    assert!(d.missing == 0 && d.n == WINDOWS);
    // Honest std: normalised errors have RMS near 1.
    assert!((0.7..1.4).contains(&d.z_rms), "z-RMS {}", d.z_rms);
}
