//! Range-level fusion on the real Wi-Fi RTT walks of the haiyaoyu canteen data set
//! (`../shared/data/rtt-haiyaoyu-canteen`, github.com/haiyaoyu/RTT-Indoor-localization-data-set,
//! MIT). Six files, each scored with range biases calibrated on the other five, errors
//! pooled over all truth epochs (issue "Core: ToF ranging pipeline ...", targets).
//! The same figures print with `cargo run --release -p tofu-tests --example canteen 0.4`.

use tofu_core::replay::{FilterKind, Mode, ReplayOptions};
use tofu_tests::canteen::{load, run_mode_on, run_mode_uncalibrated};

#[test]
fn canteen_targets() {
    let (base, walks) = load(&tofu_tests::data_dir());
    let o = |mode, threshold_m| ReplayOptions {
        mode,
        filter: FilterKind::Ekf,
        threshold_m,
        ..Default::default()
    };
    let tof = run_mode_on(&base, &walks, "tof", &o(Mode::Tof, 1.5));
    let fused = run_mode_on(&base, &walks, "fused", &o(Mode::Fused, 1.5));
    // Threshold 0.4 m: the canteen walker shuffles at ~0.05 m/s without steps, so only the
    // slow random walk grows the uncertainty; see `tofu sweep` for the whole trade-off.
    let ondemand = run_mode_on(&base, &walks, "ondemand", &o(Mode::Ondemand, 0.4));
    eprintln!(
        "tof {:.3} m, fused {:.3} m, ondemand {:.3} m at {:.1} % of cycles",
        tof.mean_m(),
        fused.mean_m(),
        ondemand.mean_m(),
        100.0 * ondemand.cycle_fraction()
    );
    assert!(
        tof.errors_m.len() > 5000,
        "all epochs scored: {}",
        tof.errors_m.len()
    );
    assert!(
        tof.mean_m() <= 1.0,
        "tof mean {:.3} m > 1.0 m",
        tof.mean_m()
    );
    assert!(
        fused.mean_m() <= 0.8,
        "fused mean {:.3} m > 0.8 m",
        fused.mean_m()
    );
    assert!(
        fused.mean_m() < tof.mean_m(),
        "fusion must beat ranging alone"
    );
    assert!(
        ondemand.mean_m() <= 1.2,
        "ondemand mean {:.3} m > 1.2 m",
        ondemand.mean_m()
    );
    assert!(
        ondemand.cycle_fraction() <= 0.25,
        "ondemand used {:.1} % of cycles",
        100.0 * ondemand.cycle_fraction()
    );
}

/// Without any calibrated bias (the site as imported; the ranges run +0.9 to +4.4 m long per
/// access point), the EKF estimates each anchor's bias as a state. It must still beat ranging
/// alone, and do far better than the same filter taking the biased ranges as they come.
#[test]
fn uncalibrated_biases_are_estimated_as_states() {
    let (base, walks) = load(&tofu_tests::data_dir());
    let o = |mode| ReplayOptions {
        mode,
        threshold_m: 0.4,
        ..Default::default()
    };
    let tof = run_mode_uncalibrated(&base, &walks, "tof", &o(Mode::Tof));
    let fused = run_mode_uncalibrated(&base, &walks, "fused", &o(Mode::Fused));
    let mut off = o(Mode::Fused);
    off.set_range_bias_std_m(0.0);
    let plain = run_mode_uncalibrated(&base, &walks, "fused, no bias states", &off);
    eprintln!(
        "uncalibrated: tof {:.3} m, fused {:.3} m (2σ cover {:.1} %), without bias states {:.3} m",
        tof.mean_m(),
        fused.mean_m(),
        100.0 * fused.coverage_2sigma(),
        plain.mean_m()
    );
    assert!(
        fused.mean_m() < tof.mean_m(),
        "fusion must beat ranging alone"
    );
    assert!(
        fused.mean_m() < 0.6 * plain.mean_m(),
        "the bias states must earn their keep: {:.3} vs {:.3} m",
        fused.mean_m(),
        plain.mean_m()
    );
}
