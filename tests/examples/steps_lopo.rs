//! Prints the leave-one-placement-out step-count evaluation on the Oxford step-counter
//! validation data (user1; github.com/Oxford-step-counter/DataSet, CC BY 4.0), the
//! parameters chosen on all six files, and the resampling robustness of the default.
//!
//! `cargo run --release -p tofu-tests --example steps_lopo`

use tofu_core::pdr::step::StepDetectorConfig;
use tofu_tests::steps_lopo::*;

fn fmt_cfg(c: &StepDetectorConfig) -> String {
    format!(
        "lp_tau={:.2}s rel={:.1} min_amp={:.1}m/s2 min_iv={:.2}s",
        c.lowpass_tau_s, c.rel_amplitude, c.min_amplitude_m_s2, c.min_step_interval_s
    )
}

fn main() {
    let files = load_placements(&tofu_tests::data_dir());
    let grid = grid();
    let l = lopo(&files, &grid);
    println!(
        "Leave-one-placement-out, {} configurations per search",
        grid.len()
    );
    println!(
        "{:<12} {:>6} {:>6} {:>8} {:>9} {:>6} {:>8}  chosen on the other five (train err)",
        "placement", "truth", "ours", "err %", "latency", "algo", "algo %"
    );
    for r in &l.rows {
        println!(
            "{:<12} {:>6} {:>6} {:>+8.2} {:>8.3}s {:>6} {:>+8.2}  {} ({:.2}%)",
            r.name,
            r.truth_steps,
            r.detected,
            r.err_pct,
            r.max_latency_s,
            r.algo_steps,
            r.algo_err_pct,
            fmt_cfg(&r.cfg),
            r.train_err_pct
        );
    }
    println!(
        "mean |err|: ours {:.2}%  authors' algo_steps {:.2}%",
        l.mean_abs_err_pct, l.algo_mean_abs_err_pct
    );
    println!(
        "chosen on all six files: {} (in-sample mean |err| {:.2}%)",
        fmt_cfg(&l.all_files_cfg),
        l.all_files_err_pct
    );
    let d = StepDetectorConfig::default();
    println!(
        "StepDetectorConfig::default() {} the all-six choice",
        if d == l.all_files_cfg {
            "equals"
        } else {
            "DIFFERS FROM"
        }
    );

    println!("\nDefault config: step time minus the nearest foot-worn truth step");
    for p in &files {
        if let Some((med, p90)) =
            timing_offsets_s(&detect_all(d, &p.samples), &p.truth_step_times_s)
        {
            println!(
                "{:<12} median {:+.3} s, 90% of |offsets| <= {:.3} s",
                p.name, med, p90
            );
        }
    }

    println!("\nDefault config on resampled files (linear interpolation, ±20% timing jitter):");
    let sel: Vec<&Placement> = files
        .iter()
        .filter(|p| p.name == "hand" || p.name == "frontpocket")
        .collect();
    let (lowest, rows) = lowest_rate(d, &sel, 2.0);
    for &hz in &[20.0, 60.0, 200.0] {
        for p in &sel {
            let r = rate_row(d, p, hz);
            println!(
                "{:>5.0} Hz {:<12} truth {:>4} ours {:>4} err {:>+6.2}% latency {:.3}s",
                hz, r.name, r.truth_steps, r.detected, r.err_pct, r.max_latency_s
            );
        }
    }
    println!("scan (highest rate first):");
    for r in &rows {
        println!(
            "{:>5.0} Hz {:<12} err {:>+6.2}%",
            r.rate_hz, r.name, r.err_pct
        );
    }
    match lowest {
        Some(hz) => println!(
            "lowest rate with |err| <= 2% on both files (and at every rate above): {hz} Hz"
        ),
        None => println!("error > 2% already at {} Hz", SCAN_RATES_HZ[0]),
    }
}
