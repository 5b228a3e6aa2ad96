//! Prints the heading accuracy of each source on the six Microsoft ILC 2.0 walks
//! (site 1, F1; github.com/location-competition/indoor-location-competition-20, MIT).
//!
//! `cargo run --release -p tofu-tests --example heading_eval`

use tofu_core::pdr::heading::HeadingConfig;
use tofu_tests::heading_eval::{evaluate_ilc, format_table};

fn main() {
    let cfg = HeadingConfig::default();
    let reports = evaluate_ilc(cfg);
    println!("Heading error vs. truth direction of travel, ILC 2.0 site 1 F1, 6 walks");
    println!("(middle half of straight segments >= 2 m; offset removed leave-one-walk-out)\n");
    print!("{}", format_table(&reports));
    let best = reports
        .iter()
        .min_by(|a, b| a.lowo_mean_rad.total_cmp(&b.lowo_mean_rad))
        .map(|r| r.source);
    println!(
        "\nlowest LOWO mean: {best:?}; HeadingConfig::default().source = {:?}",
        cfg.source
    );

    // Sensitivity of the fused filter to its two a-priori noise figures (for information
    // only: the defaults were not chosen from this, which would be tuning on the test set).
    println!("\nGyroCompass sensitivity (LOWO mean / p90, deg):");
    println!("{:<19}  compass error at start:", "");
    println!(
        "{:<19}{:>11}{:>11}{:>11}{:>11}",
        "gyro_rw rad/sqrt(s)", "2.5°", "5°", "10°", "20°"
    );
    for rw in [0.003, 0.01, 0.03, 0.1] {
        let mut line = format!("{rw:>19}");
        for bend_deg in [2.5f64, 5.0, 10.0, 20.0] {
            let c = HeadingConfig {
                gyro_heading_rw_rad_per_sqrt_s: rw,
                compass_error_std_rad: bend_deg.to_radians(),
                ..HeadingConfig::default()
            };
            let r = &evaluate_ilc(c)[2];
            line.push_str(&format!(
                "  {:>4.1}/{:<4.1}",
                r.lowo_mean_rad.to_degrees(),
                r.lowo_p90_rad.to_degrees()
            ));
        }
        println!("{line}");
    }

    // When in a step to read its bearing (the simulator says mid-step, see fusion_oracle).
    println!(
        "\nStep bearing vs the truth direction over each step, RMS about each walk's offset (deg):"
    );
    println!(
        "{:<26} {:>5} {:>8} {:>10} {:>9} {:>10}",
        "walk", "steps", "at step", "at strike", "mid-step", "mean over"
    );
    for r in tofu_tests::heading_eval::step_bearing_timing(&tofu_tests::ilc::load_walks()) {
        println!(
            "{:<26} {:>5} {:>8.1} {:>10.1} {:>9.1} {:>10.1}",
            r.name,
            r.steps,
            r.at_step_rad.to_degrees(),
            r.at_strike_rad.to_degrees(),
            r.mid_step_rad.to_degrees(),
            r.mean_over_step_rad.to_degrees()
        );
    }
}
