//! Step detector on the Oxford step-counter validation data, user1
//! (github.com/Oxford-step-counter/DataSet, CC BY 4.0; `../shared/data/oxford-steps-user1`):
//! leave-one-placement-out accuracy, resampling robustness, latency, still phones, garbage.
//! These tests fail (never skip) when the data is missing.

use tofu_core::pdr::step::{StepDetector, StepDetectorConfig, MAX_REPORT_DELAY_S};
use tofu_core::EventKind;
use tofu_tests::steps_lopo::*;

fn files() -> Vec<Placement> {
    load_placements(&tofu_tests::data_dir())
}

/// The reviewer's case: the armband file with the timestamp on line 100 multiplied by 1000
/// imported 100 of 19,296 samples without a word. It is an error naming the line.
#[test]
fn importer_rejects_a_corrupted_timestamp_in_a_real_file() {
    let dir = tofu_tests::data_dir().join("oxford-steps-user1");
    let path = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("armband"))
        .expect("armband file");
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 99 {
                let (t, rest) = l.split_once(',').unwrap();
                format!("{}{},{rest}", t.trim(), "000")
            } else {
                l.to_string()
            }
        })
        .collect();
    let e = format!(
        "{:#}",
        tofu::import::oxford::import(&lines.join("\n")).unwrap_err()
    );
    assert!(e.contains("line 100") && e.contains("jumps forward"), "{e}");
}

#[test]
fn importer_reads_the_real_files() {
    let dir = tofu_tests::data_dir().join("oxford-steps-user1");
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("csv") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let rows = tofu::import::oxford::parse_rows(&text).unwrap();
        let evs = tofu::import::oxford::import(&text).unwrap();
        let accel: Vec<f64> = evs
            .iter()
            .filter(|e| matches!(e.kind, EventKind::Accel(_)))
            .map(|e| e.t)
            .collect();
        assert_eq!(accel[0], 0.0);
        assert!(
            accel.windows(2).all(|w| w[1] > w[0]),
            "{}: accel t strictly increasing",
            path.display()
        );
        assert!(evs.windows(2).all(|w| w[1].t >= w[0].t));
        let dropped = rows.len() - accel.len();
        assert!(
            dropped <= 2,
            "{}: {dropped} samples dropped",
            path.display()
        );
        let last_truth = evs.iter().rev().find_map(|e| match e.kind {
            EventKind::TruthSteps(n) => Some(n),
            _ => None,
        });
        assert_eq!(last_truth, Some(rows.last().unwrap().truth_steps));
        let duration = *accel.last().unwrap();
        assert!(
            (180.0..220.0).contains(&duration),
            "{}: {duration} s",
            path.display()
        );
    }
}

#[test]
fn lopo_meets_the_targets_and_default_is_the_all_file_choice() {
    let files = files();
    let grid = grid();
    assert!(grid.len() <= 50);
    let l = lopo(&files, &grid);
    for r in &l.rows {
        eprintln!(
            "{:<12} truth {} ours {} ({:+.2}%) algo {} ({:+.2}%) {:?}",
            r.name, r.truth_steps, r.detected, r.err_pct, r.algo_steps, r.algo_err_pct, r.cfg
        );
        assert!(
            r.max_latency_s <= MAX_REPORT_DELAY_S,
            "{}: latency {}",
            r.name,
            r.max_latency_s
        );
    }
    eprintln!(
        "mean |err| ours {:.2}% algo {:.2}%",
        l.mean_abs_err_pct, l.algo_mean_abs_err_pct
    );
    assert!(
        l.mean_abs_err_pct <= 2.0,
        "LOPO mean |err| {:.2}% > 2%",
        l.mean_abs_err_pct
    );
    let hand = l.rows.iter().find(|r| r.name == "hand").unwrap();
    assert!(hand.err_pct.abs() <= 1.0, "hand {:.2}% > 1%", hand.err_pct);
    assert_eq!(
        StepDetectorConfig::default(),
        l.all_files_cfg,
        "the default must be the configuration chosen on all six files"
    );
}

#[test]
fn default_is_causal_and_robust_to_resampling() {
    let files = files();
    let d = StepDetectorConfig::default();
    // Every step reported within 0.5 s of when it happened, on every placement.
    for p in &files {
        let r = run(d, &p.samples);
        assert!(
            r.max_latency_s <= MAX_REPORT_DELAY_S,
            "{}: {}",
            p.name,
            r.max_latency_s
        );
        assert!(r.freqs_ok, "{}", p.name);
        for (t_rep, s) in detect_all(d, &p.samples) {
            assert!(
                s.t <= t_rep,
                "{}: step at {} reported before it, at {t_rep}",
                p.name,
                s.t
            );
        }
    }
    for name in ["hand", "frontpocket"] {
        let p = files.iter().find(|p| p.name == name).unwrap();
        for hz in [20.0, 60.0, 200.0] {
            let r = rate_row(d, p, hz);
            eprintln!(
                "{name} {hz} Hz: {} vs {} ({:+.2}%)",
                r.detected, r.truth_steps, r.err_pct
            );
            assert!(
                r.max_latency_s <= MAX_REPORT_DELAY_S,
                "{name} {hz} Hz latency"
            );
            if hz == 60.0 {
                assert!(
                    r.err_pct.abs() <= 3.0,
                    "{name} at 60 Hz: {:+.2}%",
                    r.err_pct
                );
            }
        }
    }
}

#[test]
fn still_or_table_phone_gives_zero_steps() {
    for (i, &rate) in [20.0, 60.0, 200.0].iter().enumerate() {
        for (j, &(noise, offset)) in [(0.05, 0.0), (0.1, 0.0), (0.1, 0.25), (0.08, -0.15)]
            .iter()
            .enumerate()
        {
            let s = still_samples(rate, 600.0, noise, offset, (10 * i + j) as u64);
            let mut det = StepDetector::new(StepDetectorConfig::default());
            let n = s.iter().filter(|&&(t, a)| det.push(t, a).is_some()).count();
            assert_eq!(n, 0, "{rate} Hz, noise {noise}, offset {offset}");
            assert!(det.is_quiet());
        }
    }
}

#[test]
fn bad_samples_are_ignored_and_garbage_never_panics_nor_gives_nan() {
    let files = files();
    let hand = &files[0];
    let clean = run(StepDetectorConfig::default(), &hand.samples).steps;
    let mut rng = SplitMix64::new(99);
    let specials = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::MAX,
        -f64::MAX,
        1e200,
        0.0,
    ];
    let special = |rng: &mut SplitMix64| specials[(rng.next_f64() * 7.0) as usize % 7];
    // Ordinary bad input: non-finite or absurd values, repeated and backward times, inserted
    // between the real samples. The count must hardly change.
    let mut det = StepDetector::new(StepDetectorConfig::default());
    let mut n = 0u64;
    for (k, &(t, a)) in hand.samples.iter().enumerate() {
        let bad = match k % 7 {
            0 => Some((t + 1e-4, [special(&mut rng), a[1], a[2]])),
            1 => Some((t - 5.0 * rng.next_f64(), [0.0, 0.0, 40.0])),
            2 => Some((special(&mut rng), a)),
            _ => None,
        };
        n += det.push(t, a).is_some() as u64;
        n += det.push(t, a).is_some() as u64; // repeated
        if let Some((tb, ab)) = bad {
            n += det.push(tb, ab).is_some() as u64;
        }
    }
    assert!(
        (n as f64 - clean as f64).abs() <= 0.01 * clean as f64,
        "{n} vs clean {clean}"
    );
    // Wild garbage: times and values anywhere. No panic, no NaN.
    let mut det = StepDetector::new(StepDetectorConfig::default());
    for &(t, a) in &hand.samples {
        let u = rng.next_f64();
        let t = if u < 0.05 {
            t + 1e6 * rng.next_f64() - 5e5
        } else {
            t
        };
        let a = if u > 0.95 {
            [special(&mut rng), 1e150, -1e150]
        } else {
            a
        };
        if let Some(s) = det.push(t, a) {
            assert!(s.freq_hz.is_finite() && s.freq_hz > 0.0 && s.t.is_finite());
        }
        assert!(det.freq_hz().is_finite());
    }
}
