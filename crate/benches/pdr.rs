//! PDR pipeline and filter-update speed (criterion): `cargo bench -p tofu-core --bench pdr`.
//!
//! - `pdr_one_hour_100hz`: one hour of 100 Hz accelerometer + gyroscope + magnetometer
//!   (1.08 M samples, a synthetic walk at 1.8 steps/s with turns) through the whole
//!   tracker: step detector, heading filter, gait profile, EKF. Target ≤ 0.25 s.
//! - `ekf_range_update`, `ekf_step_predict`: one filter update. Target ≤ 2 µs.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector2;
use tofu_core::filter::ekf::{Estimate, ProcessNoise, RangeObs};
use tofu_core::tracker::{Tracker, TrackerConfig};
use tofu_core::Site;

/// [t, ax, ay, az, gx, gy, gz, mx, my, mz] rows of a synthetic walk.
fn walk(seconds: f64, hz: f64) -> Vec<[f64; 10]> {
    let n = (seconds * hz) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / hz;
            let yaw = 0.5 * libm::sin(0.05 * t);
            let bounce = 1.5 * libm::sin(core::f64::consts::TAU * 1.8 * t);
            [
                t,
                0.1 * bounce,
                0.3,
                9.81 + bounce,
                0.0,
                0.0,
                0.025 * libm::cos(0.05 * t),
                20.0 * libm::sin(yaw),
                20.0 * libm::cos(yaw),
                -40.0,
            ]
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let site = Site::default();
    let samples = walk(3600.0, 100.0);
    let mut g = c.benchmark_group("pdr");
    g.sample_size(10);
    g.bench_function("pdr_one_hour_100hz", |b| {
        b.iter(|| {
            let mut tr = Tracker::new(&site, TrackerConfig::default());
            tr.init(0.0, 0.0, 0.0, 0.3);
            for s in &samples {
                tr.accel(s[0], [s[1], s[2], s[3]]);
                tr.gyro(s[0], [s[4], s[5], s[6]]);
                tr.mag(s[0], [s[7], s[8], s[9]]);
            }
            assert!(
                tr.steps() > 5000,
                "the synthetic walk must produce steps: {}",
                tr.steps()
            );
            tr.steps()
        })
    });
    g.finish();
    let noise = ProcessNoise::default();
    let e0 = Estimate::new(Vector2::new(3.0, 4.0), 1.0, 0.1, 0.1).with_range_bias_std(0.3);
    let obs = RangeObs {
        anchor_x_m: 0.0,
        anchor_y_m: 0.0,
        dz_m: 1.3,
        distance_m: 5.2,
        std_m: 0.5,
        bias_slot: Some(0),
    };
    c.bench_function("ekf_range_update", |b| {
        b.iter(|| {
            let mut e = e0;
            e.update_range(std::hint::black_box(&obs), 10.8);
            e
        })
    });
    c.bench_function("ekf_step_predict", |b| {
        b.iter(|| {
            let mut e = e0;
            e.predict_step(std::hint::black_box(0.7), 0.3, 0.1, &noise);
            e
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
