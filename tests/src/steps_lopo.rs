//! Leave-one-placement-out (LOPO) evaluation of the step detector on the Oxford
//! step-counter validation data, user1 (github.com/Oxford-step-counter/DataSet, CC BY 4.0;
//! `../shared/data/oxford-steps-user1`).
//!
//! For each of the six placements, the detector parameters are chosen by a small grid
//! search minimising the mean absolute % step error on the other five files, then scored on
//! the held-out one. The same search on all six files gives the default parameters.

use std::path::Path;

use tofu_core::pdr::step::{Step, StepDetector, StepDetectorConfig};
use tofu_core::EventKind;

/// One accelerometer sample: time (s) and acceleration with gravity (m/s²).
pub type Sample = (f64, [f64; 3]);

/// One Oxford recording.
#[derive(Debug, Clone)]
pub struct Placement {
    /// Placement name taken from the file name (`hand`, `frontpocket`, ...).
    pub name: String,
    /// Accelerometer samples as imported.
    pub samples: Vec<Sample>,
    /// True step count at the end (foot-worn device).
    pub truth_steps: u64,
    /// Step count of the authors' own algorithm at the end (`algo_steps` column).
    pub algo_steps: u64,
    /// Times at which the truth count went up, s.
    pub truth_step_times_s: Vec<f64>,
}

/// The six placements in a fixed order.
pub const PLACEMENTS: [&str; 6] = [
    "hand",
    "frontpocket",
    "backpocket",
    "bag",
    "armband",
    "neckpouch",
];

/// Loads the six user1 files from `data_dir/oxford-steps-user1` through the importer.
/// Panics (the tests must fail) if a file is missing or does not import.
pub fn load_placements(data_dir: &Path) -> Vec<Placement> {
    let dir = data_dir.join("oxford-steps-user1");
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    PLACEMENTS
        .iter()
        .map(|p| {
            let prefix = format!("user1_{p}_");
            let file = names
                .iter()
                .find(|n| n.starts_with(&prefix) && n.ends_with(".csv"))
                .unwrap_or_else(|| panic!("no {prefix}*.csv in {}", dir.display()));
            let text = std::fs::read_to_string(dir.join(file)).expect("read oxford file");
            let rows = tofu::import::oxford::parse_rows(&text).expect("parse oxford file");
            let events = tofu::import::oxford::events_from_rows(&rows).expect("import oxford file");
            let mut samples = Vec::with_capacity(events.len());
            let mut truth_steps = 0;
            let mut truth_step_times_s = Vec::new();
            for e in &events {
                match e.kind {
                    EventKind::Accel(a) => samples.push((e.t, a)),
                    EventKind::TruthSteps(n) => {
                        if n > truth_steps {
                            truth_step_times_s.push(e.t);
                        }
                        truth_steps = n;
                    }
                    _ => {}
                }
            }
            let algo_steps = rows.last().map(|r| r.algo_steps).unwrap_or(0);
            Placement {
                name: p.to_string(),
                samples,
                truth_steps,
                algo_steps,
                truth_step_times_s,
            }
        })
        .collect()
}

/// Result of running a detector over a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunResult {
    /// Steps detected.
    pub steps: u64,
    /// Largest delay between a step's `t` and the time of the sample that reported it, s.
    pub max_latency_s: f64,
    /// True if every reported frequency was finite and positive.
    pub freqs_ok: bool,
}

/// Runs a fresh detector with `cfg` over `samples`.
pub fn run(cfg: StepDetectorConfig, samples: &[Sample]) -> RunResult {
    let mut det = StepDetector::new(cfg);
    let mut r = RunResult {
        steps: 0,
        max_latency_s: 0.0,
        freqs_ok: true,
    };
    for &(t, a) in samples {
        if let Some(Step { t: ts, freq_hz }) = det.push(t, a) {
            r.steps += 1;
            r.max_latency_s = r.max_latency_s.max(t - ts);
            r.freqs_ok &= freq_hz.is_finite() && freq_hz > 0.0;
        }
    }
    r
}

/// Every step `cfg` detects on `samples`, with the time of the sample that reported it.
pub fn detect_all(cfg: StepDetectorConfig, samples: &[Sample]) -> Vec<(f64, Step)> {
    let mut det = StepDetector::new(cfg);
    samples
        .iter()
        .filter_map(|&(t, a)| det.push(t, a).map(|s| (t, s)))
        .collect()
}

/// Median and 90th percentile of the signed time from each detected step to the nearest
/// truth step (detected − truth), s. `None` without steps.
pub fn timing_offsets_s(steps: &[(f64, Step)], truth_times_s: &[f64]) -> Option<(f64, f64)> {
    if truth_times_s.is_empty() || steps.is_empty() {
        return None;
    }
    let mut d: Vec<f64> = steps
        .iter()
        .map(|(_, s)| {
            let i = truth_times_s.partition_point(|&t| t < s.t);
            let mut best = f64::INFINITY;
            for j in [i.saturating_sub(1), i.min(truth_times_s.len() - 1)] {
                let x = s.t - truth_times_s[j];
                if x.abs() < best.abs() {
                    best = x;
                }
            }
            best
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let med = d[d.len() / 2];
    let mut a: Vec<f64> = d.iter().map(|x| x.abs()).collect();
    a.sort_by(f64::total_cmp);
    Some((med, a[(a.len() * 9) / 10]))
}

/// Signed step error, % of the truth.
pub fn err_pct(detected: u64, truth: u64) -> f64 {
    if truth == 0 {
        return if detected == 0 { 0.0 } else { f64::INFINITY };
    }
    100.0 * (detected as f64 - truth as f64) / truth as f64
}

/// The parameter grid of the search (48 configurations): the low-pass time constant, the
/// relative and absolute hysteresis and the minimum step interval; the other fields keep
/// their defaults.
pub fn grid() -> Vec<StepDetectorConfig> {
    let mut out = Vec::new();
    for &lowpass_tau_s in &[0.04, 0.06, 0.08, 0.10] {
        for &rel_amplitude in &[0.3, 0.5] {
            for &min_amplitude_m_s2 in &[0.4, 0.6, 0.8] {
                for &min_step_interval_s in &[0.3, 0.35] {
                    out.push(StepDetectorConfig {
                        lowpass_tau_s,
                        rel_amplitude,
                        min_amplitude_m_s2,
                        min_step_interval_s,
                        ..StepDetectorConfig::default()
                    });
                }
            }
        }
    }
    out
}

/// Signed % error of every configuration of `grid` (rows) on every file (columns).
pub fn error_table(grid: &[StepDetectorConfig], files: &[Placement]) -> Vec<Vec<f64>> {
    grid.iter()
        .map(|&cfg| {
            files
                .iter()
                .map(|p| err_pct(run(cfg, &p.samples).steps, p.truth_steps))
                .collect()
        })
        .collect()
}

/// Index of the configuration with the lowest mean absolute error over the files whose
/// indices are in `train` (the first one on ties), and that error.
pub fn choose(table: &[Vec<f64>], train: &[usize]) -> (usize, f64) {
    let n = train.len().max(1) as f64;
    let mut best = (0, f64::INFINITY);
    for (i, row) in table.iter().enumerate() {
        let e = train.iter().map(|&k| row[k].abs()).sum::<f64>() / n;
        if e < best.1 {
            best = (i, e);
        }
    }
    best
}

/// One held-out placement of the LOPO evaluation.
#[derive(Debug, Clone)]
pub struct LopoRow {
    /// Held-out placement.
    pub name: String,
    /// Truth steps of the held-out file.
    pub truth_steps: u64,
    /// Steps detected on it with the parameters chosen on the other files.
    pub detected: u64,
    /// Signed % error on it.
    pub err_pct: f64,
    /// The chosen parameters.
    pub cfg: StepDetectorConfig,
    /// Mean absolute % error of the chosen parameters on the training files.
    pub train_err_pct: f64,
    /// Largest report delay on the held-out file, s.
    pub max_latency_s: f64,
    /// The authors' algorithm (`algo_steps`) on this file.
    pub algo_steps: u64,
    /// Its signed % error.
    pub algo_err_pct: f64,
}

/// The whole LOPO evaluation.
#[derive(Debug, Clone)]
pub struct Lopo {
    /// One row per held-out placement.
    pub rows: Vec<LopoRow>,
    /// Mean absolute held-out % error.
    pub mean_abs_err_pct: f64,
    /// Mean absolute % error of the authors' algorithm.
    pub algo_mean_abs_err_pct: f64,
    /// The configuration chosen on all files (what `StepDetectorConfig::default()` should be).
    pub all_files_cfg: StepDetectorConfig,
    /// Its mean absolute % error on all files (in-sample).
    pub all_files_err_pct: f64,
}

/// Runs the LOPO evaluation over `files` with `grid`.
pub fn lopo(files: &[Placement], grid: &[StepDetectorConfig]) -> Lopo {
    let table = error_table(grid, files);
    let rows: Vec<LopoRow> = (0..files.len())
        .map(|k| {
            let train: Vec<usize> = (0..files.len()).filter(|&i| i != k).collect();
            let (ci, train_err_pct) = choose(&table, &train);
            let cfg = grid[ci];
            let p = &files[k];
            let r = run(cfg, &p.samples);
            LopoRow {
                name: p.name.clone(),
                truth_steps: p.truth_steps,
                detected: r.steps,
                err_pct: err_pct(r.steps, p.truth_steps),
                cfg,
                train_err_pct,
                max_latency_s: r.max_latency_s,
                algo_steps: p.algo_steps,
                algo_err_pct: err_pct(p.algo_steps, p.truth_steps),
            }
        })
        .collect();
    let n = rows.len().max(1) as f64;
    let all: Vec<usize> = (0..files.len()).collect();
    let (ci, all_files_err_pct) = choose(&table, &all);
    Lopo {
        mean_abs_err_pct: rows.iter().map(|r| r.err_pct.abs()).sum::<f64>() / n,
        algo_mean_abs_err_pct: rows.iter().map(|r| r.algo_err_pct.abs()).sum::<f64>() / n,
        rows,
        all_files_cfg: grid[ci],
        all_files_err_pct,
    }
}

/// A small seeded generator (SplitMix64, Steele et al. 2014), enough for timing jitter.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next uniform value in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Resamples `samples` at `rate_hz` with each interval jittered uniformly by ±`jitter`
/// (fraction of the nominal interval), by linear interpolation between the original samples.
pub fn resample(samples: &[Sample], rate_hz: f64, jitter: f64, seed: u64) -> Vec<Sample> {
    let mut out = Vec::new();
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return out;
    };
    let mut rng = SplitMix64::new(seed);
    let dt = 1.0 / rate_hz;
    let mut t = first.0;
    let mut j = 0;
    while t <= last.0 {
        while j + 1 < samples.len() && samples[j + 1].0 < t {
            j += 1;
        }
        let (t0, a0) = samples[j];
        let (t1, a1) = samples[(j + 1).min(samples.len() - 1)];
        let w = if t1 > t0 {
            ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push((t, [0, 1, 2].map(|k| a0[k] + w * (a1[k] - a0[k]))));
        t += dt * (1.0 + jitter * (2.0 * rng.next_f64() - 1.0));
    }
    out
}

/// One row of the resampling robustness test.
#[derive(Debug, Clone)]
pub struct RateRow {
    /// Placement.
    pub name: String,
    /// Nominal sampling rate, Hz.
    pub rate_hz: f64,
    /// Truth steps.
    pub truth_steps: u64,
    /// Detected steps.
    pub detected: u64,
    /// Signed % error.
    pub err_pct: f64,
    /// Largest report delay, s.
    pub max_latency_s: f64,
}

/// Runs `cfg` on `file` resampled at `rate_hz` with ±20% jitter (seed fixed per rate).
pub fn rate_row(cfg: StepDetectorConfig, file: &Placement, rate_hz: f64) -> RateRow {
    let s = resample(&file.samples, rate_hz, 0.2, 0x5eed_0000 + rate_hz as u64);
    let r = run(cfg, &s);
    RateRow {
        name: file.name.clone(),
        rate_hz,
        truth_steps: file.truth_steps,
        detected: r.steps,
        err_pct: err_pct(r.steps, file.truth_steps),
        max_latency_s: r.max_latency_s,
    }
}

/// Rates scanned for the lowest usable sampling rate, Hz (highest first).
pub const SCAN_RATES_HZ: [f64; 12] = [
    200.0, 100.0, 60.0, 40.0, 30.0, 25.0, 20.0, 15.0, 12.0, 10.0, 8.0, 6.0,
];

/// The lowest rate of [`SCAN_RATES_HZ`] down to which (every rate at or above it) the
/// absolute error stays ≤ `max_err_pct` on every file, with the rows scanned.
pub fn lowest_rate(
    cfg: StepDetectorConfig,
    files: &[&Placement],
    max_err_pct: f64,
) -> (Option<f64>, Vec<RateRow>) {
    let mut rows = Vec::new();
    let mut lowest = None;
    for &hz in &SCAN_RATES_HZ {
        let these: Vec<RateRow> = files.iter().map(|p| rate_row(cfg, p, hz)).collect();
        let ok = these.iter().all(|r| r.err_pct.abs() <= max_err_pct);
        rows.extend(these);
        if !ok {
            break;
        }
        lowest = Some(hz);
    }
    (lowest, rows)
}

/// A still phone: |a| = g + `offset_m_s2` along a fixed direction plus white noise of
/// `noise_std_m_s2` per axis, sampled at `rate_hz` with ±20% jitter for `duration_s`.
pub fn still_samples(
    rate_hz: f64,
    duration_s: f64,
    noise_std_m_s2: f64,
    offset_m_s2: f64,
    seed: u64,
) -> Vec<Sample> {
    let mut rng = SplitMix64::new(seed);
    let mut jitter = SplitMix64::new(seed ^ 0xA5A5_A5A5);
    // Box–Muller normal deviates.
    let mut normal = move || {
        let u1 = rng.next_f64().max(1e-300);
        let u2 = rng.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let g = 9.80665 + offset_m_s2;
    let dir: [f64; 3] = [0.1, 0.3, 0.95];
    let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
    let mut out = Vec::new();
    let mut t = 0.0;
    let dt = 1.0 / rate_hz;
    while t < duration_s {
        let a = [0, 1, 2].map(|k| g * dir[k] / n + noise_std_m_s2 * normal());
        out.push((t, a));
        t += dt * (1.0 + 0.2 * (2.0 * jitter.next_f64() - 1.0));
    }
    out
}
