//! Heading accuracy of the default source on the six Microsoft ILC 2.0 walks (site 1, F1;
//! github.com/location-competition/indoor-location-competition-20, MIT). Method and table:
//! `tests/src/heading_eval.rs`, `cargo run --release -p tofu-tests --example heading_eval`.

use tofu_core::pdr::heading::{HeadingConfig, HeadingSource};
use tofu_tests::heading_eval::evaluate_ilc;

#[test]
fn default_source_is_accurate_and_measured_best() {
    let cfg = HeadingConfig::default();
    let reports = evaluate_ilc(cfg);
    let get = |s: HeadingSource| reports.iter().find(|r| r.source == s).unwrap();
    let chosen = get(cfg.source);
    let tilt = get(HeadingSource::TiltCompass);
    let deg = f64::to_degrees;
    assert!(chosen.samples > 1500, "scored samples: {}", chosen.samples);

    // Measured 10.4° LOWO mean and 30.3° p90 (Quaternion). The tolerance of 12° leaves
    // ~15% for platform differences in float summation or a re-ordered import, and is still
    // below the raw tilt compass (12.9°): a real regression of the heading path fails it.
    assert!(
        deg(chosen.lowo_mean_rad) < 12.0,
        "LOWO mean {:.2}°",
        deg(chosen.lowo_mean_rad)
    );
    assert!(
        deg(chosen.lowo_p90_rad) < 33.0,
        "LOWO p90 {:.2}°",
        deg(chosen.lowo_p90_rad)
    );
    assert!(
        chosen.lowo_mean_rad <= tilt.lowo_mean_rad,
        "chosen {:.2}° worse than the raw compass {:.2}°",
        deg(chosen.lowo_mean_rad),
        deg(tilt.lowo_mean_rad)
    );
    // The default is the measured best (ties within 0.5° allowed).
    let best = reports
        .iter()
        .map(|r| r.lowo_mean_rad)
        .fold(f64::INFINITY, f64::min);
    assert!(chosen.lowo_mean_rad <= best + 0.5f64.to_radians());
    // The gyro-compass fusion, the fallback, also beats the raw compass.
    let fused = get(HeadingSource::GyroCompass);
    assert!(fused.lowo_mean_rad <= tilt.lowo_mean_rad && fused.white_std_rad < tilt.white_std_rad);
    // heading_std_rad() reports the measured white scatter of each source (within 25%).
    for (i, r) in reports.iter().enumerate() {
        let (cfg_std, meas) = (cfg.white_std_rad[i], r.white_std_rad);
        assert!(
            (cfg_std / meas - 1.0).abs() < 0.25,
            "{:?}: config {cfg_std}, measured {meas}",
            r.source
        );
    }
    // The raw offset (declination + floor-plan rotation + hand) is a few degrees, as the
    // data README expects for China; all sources agree on it within 2°.
    for r in &reports {
        assert!(deg(r.raw_offset_rad).abs() < 15.0, "{:?}", r.source);
        assert!((r.raw_offset_rad - chosen.raw_offset_rad).abs() < 2f64.to_radians());
    }
}

/// The tracker reads a step's bearing when it applies the step. On the real walks that
/// matches the direction the truth moved over the step better than the heading half a step
/// earlier or the mean over the step (measured 12.3° against 22.5° and 22.0° RMS, pooled),
/// although the simulator favours the mid-step reading: this guards the choice on real data.
#[test]
fn step_bearing_read_at_the_step_fits_real_walks_best() {
    let walks = tofu_tests::ilc::load_walks();
    let r = tofu_tests::heading_eval::step_bearing_timing(&walks);
    let all = r.last().expect("a pooled row");
    assert_eq!(all.name, "all walks");
    assert!(all.steps >= 80, "{} steps scored", all.steps);
    let deg = f64::to_degrees;
    assert!(
        all.at_step_rad < 0.8 * all.mid_step_rad.min(all.mean_over_step_rad),
        "at step {:.1}°, mid-step {:.1}°, mean {:.1}°",
        deg(all.at_step_rad),
        deg(all.mid_step_rad),
        deg(all.mean_over_step_rad)
    );
}
