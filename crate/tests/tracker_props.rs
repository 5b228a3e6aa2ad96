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
        let site = Site::from_json("{}").unwrap();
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
