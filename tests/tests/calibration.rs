//! Calibration and reference-filter replays on seeded simulations, through the real
//! commands' code paths (core functions the CLI calls).

use tofu_core::calibrate::range_bias::{median, ref0_samples};
use tofu_core::evaluate::evaluate;
use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};
use tofu_core::sim::{simulate, Scenario, SimOptions};

/// `tofu calibrate tof` on the mis-calibrated testbed (ref0 at 1 Mb/s 12 cycles off,
/// thesis Table 5.2) finds the offset.
#[test]
fn ref0_from_miscalibrated_testbed() {
    let sim = simulate(2, Scenario::ThesisTestbedMiscal, &SimOptions::default());
    let mut s = ref0_samples(&sim.events, &sim.site, 1.2);
    let site_ref0 = sim.site.tof.ref0_for(1.0).unwrap();
    let est = median(s.get_mut("1").unwrap()).unwrap();
    let est11 = median(s.get_mut("11").unwrap()).unwrap();
    eprintln!(
        "1 Mb/s: site {site_ref0}, estimated {est:.1}; 11 Mb/s: site {}, estimated {est11:.1}",
        sim.site.tof.ref0_for(11.0).unwrap()
    );
    // Multipath delays echoes, so the median sits slightly above the true ref0.
    assert!(
        (est - site_ref0 - 12.0).abs() < 2.0,
        "offset {:.1} cycles",
        est - site_ref0
    );
    assert!((est11 - sim.site.tof.ref0_for(11.0).unwrap()).abs() < 2.0);
}

/// The thesis's Table 5.1 filter replays in fused and ondemand modes, and the default EKF
/// beats it.
#[test]
fn thesis_kf_replays_and_ekf_beats_it() {
    let sim = simulate(7, Scenario::ThesisTestbed, &SimOptions::default());
    let run = |mode, filter| {
        let out = replay(
            &sim.events,
            &sim.site,
            &ReplayOptions {
                mode,
                filter,
                ..Default::default()
            },
        )
        .unwrap();
        evaluate(&sim.events, &out.rows).mean_m
    };
    let tof = run(Mode::Tof, FilterKind::Ekf);
    let thesis = run(Mode::Fused, FilterKind::ThesisKf);
    let thesis_od = run(Mode::Ondemand, FilterKind::ThesisKf);
    let ekf = run(Mode::Fused, FilterKind::Ekf);
    eprintln!("tof {tof:.3}, thesis-kf fused {thesis:.3}, thesis-kf ondemand {thesis_od:.3}, ekf fused {ekf:.3}");
    assert!(thesis.is_finite() && thesis_od.is_finite());
    assert!(thesis < tof, "the thesis KF helps on the simulation (§5.3)");
    assert!(ekf < thesis, "the range-level EKF beats the thesis KF");
}
