#![cfg(not(target_arch = "wasm32"))]
//! Property tests: no sample sequence panics the tracker or makes it output NaN, and the
//! covariance stays symmetric positive definite (issue "Core: workspace, PDR ...", targets).

use proptest::prelude::*;
use tofu_core::replay::{replay, Mode, ReplayOptions};
use tofu_core::trace::{Event, EventKind};
use tofu_core::Site;

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -20.0f64..20.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(0.0), Just(1e-300)],
    ]
}

fn kind() -> impl Strategy<Value = EventKind> {
    prop_oneof![
        4 => (value(), value(), value()).prop_map(|(x, y, z)| EventKind::Accel([x, y, 9.81 + z])),
        2 => (value(), value(), value()).prop_map(|(x, y, z)| EventKind::Gyro([x * 0.1, y * 0.1, z * 0.1])),
        2 => (value(), value(), value()).prop_map(|(x, y, z)| EventKind::Mag([x * 2.0, y * 2.0, z * 2.0])),
        1 => (value(), value(), value(), value()).prop_map(|(a, b, c, d)| EventKind::Orientation([a, b, c, d])),
        1 => Just(EventKind::Step),
    ]
}

/// Time increments: mostly ~100 Hz, with repeats, jumps backwards and gaps of minutes.
fn dt() -> impl Strategy<Value = f64> {
    prop_oneof![
        20 => 0.0f64..0.05,
        2 => Just(0.0),
        1 => -3.0f64..0.0,
        1 => 60.0f64..600.0,
        1 => Just(f64::NAN),
    ]
}

fn trace() -> impl Strategy<Value = Vec<Event>> {
    prop::collection::vec((dt(), kind()), 1..400).prop_map(|v| {
        let mut t = 0.0;
        v.into_iter()
            .map(|(d, kind)| {
                t += if d.is_finite() { d } else { 0.0 };
                let tt = if d.is_nan() { f64::NAN } else { t };
                Event { t: tt, kind }
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn tracker_never_panics_or_outputs_nan(events in trace(), x0 in -50.0f64..50.0) {
        let mut ev = events;
        ev.insert(0, Event { t: 0.0, kind: EventKind::TruthPosition { x: x0, y: -x0 } });
        let site = Site::default();
        let opts = ReplayOptions { mode: Mode::Pdr, ..Default::default() };
        let out = replay(&ev, &site, &opts).unwrap();
        prop_assert!(!out.rows.is_empty());
        for r in &out.rows {
            prop_assert!(r.t.is_finite() && r.x.is_finite() && r.y.is_finite(), "{r:?}");
            prop_assert!(r.cov_xx > 0.0 && r.cov_yy > 0.0, "{r:?}");
            // 2x2 positive definite: det > 0 (symmetric by construction of the row).
            prop_assert!(r.cov_xx * r.cov_yy - r.cov_xy * r.cov_xy > 0.0, "{r:?}");
        }
        prop_assert!(out.summary.distance_walked_m.is_finite());
    }
}

/// Feeds a synthetic walk of samples k0..=k1 (50 Hz): accel, gyro, mag, a platform step
/// every 0.5 s.
fn feed(tr: &mut tofu_core::tracker::Tracker, k0: i64, k1: i64) {
    for k in k0..=k1 {
        let t = k as f64 / 50.0;
        let yaw = 0.3 * libm::sin(0.1 * t);
        tr.accel(t, [0.0, 0.0, 9.81]);
        tr.gyro(t, [0.0, 0.0, 0.03 * libm::cos(0.1 * t)]);
        tr.mag(t, [20.0 * libm::sin(yaw), 20.0 * libm::cos(yaw), -40.0]);
        if k % 25 == 0 && k > 0 {
            tr.platform_step(t);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// A fix (or a range set) measured at t_m and applied late, after `delay` seconds of
    /// further samples, gives the same state (1e-9) as the same measurement applied on time.
    #[test]
    fn delayed_and_on_time_measurements_agree(
        km in 50i64..450, delay_k in 0i64..150, x in -20.0f64..20.0, y in -20.0f64..20.0,
        sxx in 0.05f64..4.0, syy in 0.05f64..4.0, rho in -0.8f64..0.8, ranges in any::<bool>(),
    ) {
        use tofu_core::filter::ekf::RangeObs;
        use tofu_core::tracker::{Tracker, TrackerConfig};
        let site = Site::default();
        let mk = || {
            let mut tr = Tracker::new(&site, TrackerConfig::default());
            tr.init(0.0, 0.0, 0.0, 0.5);
            tr
        };
        let t_m = km as f64 / 50.0;
        let sxy = rho * (sxx * syy).sqrt();
        let cov = [[sxx, sxy], [sxy, syy]];
        let obs: Vec<RangeObs> = [(0.0, 10.0), (10.0, 0.0)].iter().enumerate().map(|(j, &(ax, ay)): (usize, &(f64, f64))| RangeObs {
            anchor_x_m: ax, anchor_y_m: ay, dz_m: 1.3,
            distance_m: ((ax - x).powi(2) + (ay - y).powi(2) + 1.69).sqrt(), std_m: 0.5,
            bias_slot: Some(j),
        }).collect();
        let apply = |tr: &mut Tracker| if ranges { tr.apply_ranges(t_m, &obs); } else { tr.apply_fix(t_m, x, y, cov); };
        let (mut a, mut b) = (mk(), mk());
        feed(&mut a, 0, km);
        apply(&mut a);
        feed(&mut a, km + 1, 600);
        feed(&mut b, 0, km + delay_k);
        apply(&mut b);
        feed(&mut b, km + delay_k + 1, 600);
        let (ea, eb) = (a.estimate().unwrap(), b.estimate().unwrap());
        prop_assert!((ea.x - eb.x).amax() < 1e-9, "{} vs {}", ea.x, eb.x);
        prop_assert!((ea.p - eb.p).amax() < 1e-9, "{} vs {}", ea.p, eb.p);
    }
}
