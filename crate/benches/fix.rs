//! One fix from a full ranging cycle: 8 anchors × 4 PHY rates × 10 raw ToF echoes →
//! echo filter → multilateration. Target ≤ 50 µs native.
//! Run: `cargo bench -p tofu-core --bench fix`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Exp, Normal};
use tofu_core::ranging::multilat::{solve_fix, MultilatConfig};
use tofu_core::ranging::tof::{ranges_from_echoes, TofFilterConfig};
use tofu_core::site::{Anchor, TofCalibration};
use tofu_core::trace::TofEcho;

fn cycle() -> (Vec<Anchor>, Vec<TofEcho>) {
    // Illustrative anchors around the thesis testbed corridor (DESIGN.md).
    let pos = [
        (-1.0, -4.0),
        (11.0, -6.0),
        (-1.0, -14.0),
        (11.0, -16.0),
        (-1.0, -24.0),
        (11.0, -26.0),
        (-1.0, -35.0),
        (11.0, -36.0),
    ];
    let anchors: Vec<Anchor> = pos
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| Anchor {
            id: format!("A{}", i + 1),
            x,
            y,
            z: 2.5,
            bias_m: None,
            bias_by_device_m: Default::default(),
        })
        .collect();
    let cal = TofCalibration::default();
    let mut rng = StdRng::seed_from_u64(7);
    let jitter = Normal::new(0.0, 2.0).unwrap();
    let truth = (4.6630, -21.2587, 1.2); // thesis waypoint F (Table 4.1)
    let mut echoes = Vec::new();
    for a in &anchors {
        let d =
            ((a.x - truth.0).powi(2) + (a.y - truth.1).powi(2) + (a.z - truth.2).powi(2)).sqrt();
        let excess = Exp::new(1.0 / (1.2 * (1.0 + d / 15.0))).unwrap();
        for rate in [1.0, 2.0, 5.5, 11.0] {
            let ref0 = cal.ref0_for(rate).unwrap();
            for _ in 0..10 {
                let mut tof = ref0 + d / cal.metres_per_cycle() + jitter.sample(&mut rng);
                if rng.gen_bool(0.3) {
                    tof += excess.sample(&mut rng);
                }
                echoes.push(TofEcho {
                    anchor: a.id.clone(),
                    rate_mbps: rate,
                    cycles: tof.round(),
                });
            }
        }
    }
    (anchors, echoes)
}

fn bench_fix(c: &mut Criterion) {
    let (anchors, echoes) = cycle();
    let cal = TofCalibration::default();
    let tof_cfg = TofFilterConfig::default();
    let ml_cfg = MultilatConfig::default();
    c.bench_function("fix_8x4x10_echoes", |b| {
        b.iter(|| {
            let ranges = ranges_from_echoes(black_box(&echoes), &cal, &tof_cfg);
            solve_fix(&anchors, &ranges, None, &ml_cfg).unwrap()
        })
    });
    let ranges = ranges_from_echoes(&echoes, &cal, &tof_cfg);
    c.bench_function("filter_only", |b| {
        b.iter(|| ranges_from_echoes(black_box(&echoes), &cal, &tof_cfg))
    });
    c.bench_function("solve_only", |b| {
        b.iter(|| solve_fix(&anchors, black_box(&ranges), None, &ml_cfg).unwrap())
    });
}

criterion_group!(benches, bench_fix);
criterion_main!(benches);
