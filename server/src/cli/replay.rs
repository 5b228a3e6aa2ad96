//! `tofu replay` (DESIGN.md, stable interface).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};

use super::files::{read_site, read_trace, write_all};

/// `tofu replay --site SITE.json --trace TRACE.jsonl --mode MODE ...`
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Site file (JSON). Optional in `pdr` mode, which then uses a site without anchors,
    /// the default gait profile and a frame with no rotation or declination (a step-count
    /// trace such as the Oxford set needs no more).
    #[arg(long, env = "TOFU_SITE")]
    pub site: Option<PathBuf>,
    /// Trace file (JSON Lines).
    #[arg(long, env = "TOFU_TRACE")]
    pub trace: PathBuf,
    /// pdr (dead reckoning only), tof (ranging fixes only), fused (a fix every cycle),
    /// ondemand (a fix only when the 1-sigma semi-major axis exceeds --threshold-m).
    #[arg(long, env = "TOFU_MODE", default_value = "pdr")]
    pub mode: Mode,
    /// ekf (range-level EKF) or thesis-kf (the thesis's linear KF on fixes, Table 5.1).
    #[arg(long, env = "TOFU_FILTER", default_value = "ekf")]
    pub filter: FilterKind,
    /// On-demand threshold on the 1-sigma semi-major axis, metres.
    #[arg(long, env = "TOFU_THRESHOLD_M", default_value_t = 1.5)]
    pub threshold_m: f64,
    /// Network delay from the end of a ranging cycle to the phone, seconds.
    #[arg(long, env = "TOFU_NETWORK_DELAY_S", default_value_t = 0.2)]
    pub network_delay_s: f64,
    /// Ranging cycle length, seconds.
    #[arg(long, env = "TOFU_CYCLE_S", default_value_t = 0.8)]
    pub cycle_s: f64,
    /// Prior 1-sigma of the range bias of an anchor without a calibrated bias in the site
    /// file, metres: the EKF estimates such biases as states (0 switches them off).
    #[arg(long, env = "TOFU_RANGE_BIAS_STD_M", default_value_t = tofu_core::filter::ekf::RANGE_BIAS_STD_M)]
    pub range_bias_std_m: f64,
    /// Where to write TRACK.csv (default: standard output).
    #[arg(long, env = "TOFU_OUT")]
    pub out: Option<PathBuf>,
    /// Where to write SUMMARY.json (default: standard error, after any warnings; give `-`
    /// for standard output to read it apart from them, with --out naming the track's file).
    #[arg(long, env = "TOFU_SUMMARY")]
    pub summary: Option<PathBuf>,
    /// The options given on the command line or in the environment, by field name (filled
    /// by [`super::parse`]; empty when parsed otherwise, which only skips the warnings of
    /// [`warn_ignored_options`]).
    #[arg(skip)]
    pub given: Vec<String>,
}

/// The options that do nothing in a run of `mode` with `filter`: field name, flag, why.
pub fn ignored_options(mode: Mode) -> Vec<(&'static str, &'static str)> {
    let mut ignored = Vec::new();
    if mode != Mode::Ondemand {
        ignored.push((
            "threshold_m",
            "only ondemand mode requests fixes on a threshold",
        ));
    }
    if matches!(mode, Mode::Pdr | Mode::Tof) {
        ignored.push(("filter", "pdr and tof modes run no fusion filter"));
    }
    if mode == Mode::Pdr {
        ignored.push(("network_delay_s", "pdr mode receives no fixes"));
    }
    if mode == Mode::Pdr {
        // Not the ekf's alone: the fixes' solver weighs ranges of uncalibrated anchors by
        // it too, so it moves tof and thesis-kf figures (a review measured 2.115 → 1.989 m).
        ignored.push(("range_bias_std_m", "pdr mode takes no ranges"));
    }
    ignored
}

/// Warns about each option given that the run ignores, so that a sweep by hand (say, of
/// `--threshold-m` in fused mode) does not read the same figures as an effect.
fn warn_ignored_options(a: &ReplayArgs) {
    let mode = format!("{:?}", a.mode).to_lowercase();
    for (field, why) in ignored_options(a.mode) {
        if a.given.iter().any(|g| g == field) {
            let flag = super::flag_name(field);
            errln!("warning: {flag} has no effect in {mode} mode: {why}");
        }
    }
}

/// Checks `--range-bias-std-m`.
pub fn range_bias_std_m(v: f64) -> Result<f64> {
    if v.is_finite() && (0.0..=tofu_core::filter::ekf::MAX_RANGE_BIAS_STD_M).contains(&v) {
        Ok(v)
    } else {
        anyhow::bail!("--range-bias-std-m must be a number of metres in 0..=1000 (0 switches the range-bias states off), not {v}")
    }
}

/// Accelerometer rates a phone delivers, Hz: outside them the trace's times are likely
/// not in seconds (milliseconds give 0.05 Hz).
const PLAUSIBLE_IMU_HZ: (f64, f64) = (2.0, 5000.0);

/// Warns on standard error about events that repeat the one before them exactly (a line
/// written twice, a retried upload logged twice): each is used again, so a range is fused
/// twice and an IMU sample counted twice. The server drops such repeats when it stores
/// them; a trace file is replayed as it stands.
pub fn warn_repeated_events(trace_path: &std::path::Path, events: &[tofu_core::Event]) {
    let mut repeats = events.windows(2).filter(|w| w[0] == w[1]).map(|w| w[1].t);
    let Some(first_t) = repeats.next() else {
        return;
    };
    let n = 1 + repeats.count();
    errln!(
        "warning: {n} events of {} repeat the event before them exactly (the first at t = \
         {first_t:.3} s): each is used again, a range fused twice; is a line written twice?",
        trace_path.display()
    );
}

/// Warns on standard error when the accelerometer's median sample interval is outside
/// [`PLAUSIBLE_IMU_HZ`].
pub fn warn_sample_rate(trace_path: &std::path::Path, events: &[tofu_core::Event]) {
    let accel: Vec<(f64, [f64; 3])> = events
        .iter()
        .filter_map(|e| match e.kind {
            tofu_core::EventKind::Accel(a) => Some((e.t, a)),
            _ => None,
        })
        .collect();
    warn_accel_unit(trace_path, &accel);
    let times: Vec<f64> = accel.iter().map(|(t, _)| *t).collect();
    if times.len() >= 10 && times.first() == times.last() {
        errln!(
            "warning: all {} accelerometer samples of {} have the same time, {} s: no step can be \
             detected",
            times.len(),
            trace_path.display(),
            times[0]
        );
        return;
    }
    let mut dt: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if dt.len() < 10 {
        return;
    }
    dt.sort_by(f64::total_cmp);
    let hz = 1.0 / dt[dt.len() / 2];
    if !(PLAUSIBLE_IMU_HZ.0..=PLAUSIBLE_IMU_HZ.1).contains(&hz) {
        errln!(
            "warning: the accelerometer of {} samples at {hz:.3} Hz (median), outside the \
             {}–{} Hz of phones: are its times in seconds?",
            trace_path.display(),
            PLAUSIBLE_IMU_HZ.0,
            PLAUSIBLE_IMU_HZ.1
        );
    }
}

/// Plausible median magnitude of the accelerometer with gravity, m/s²: a phone carried by a
/// walker reads about 9.8; a trace in g reads about 1, one without gravity about 1–3.
const PLAUSIBLE_ACCEL_MEDIAN_MPS2: (f64, f64) = (5.0, 15.0);

/// Warns when the accelerometer's median magnitude is not gravity's (a trace in g, or
/// with gravity removed: no step is then detected).
fn warn_accel_unit(trace_path: &std::path::Path, accel: &[(f64, [f64; 3])]) {
    if accel.len() < 10 {
        return;
    }
    let mut n: Vec<f64> = accel
        .iter()
        .map(|(_, a)| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt())
        .collect();
    n.sort_by(f64::total_cmp);
    let median = n[n.len() / 2];
    let (lo, hi) = PLAUSIBLE_ACCEL_MEDIAN_MPS2;
    if !(lo..=hi).contains(&median) {
        errln!(
            "warning: the accelerometer of {} reads {median:.2} (median magnitude), where a phone \
             reads gravity, 9.81 m/s²: is it in g, or without gravity? The trace format wants m/s² \
             with gravity",
            trace_path.display()
        );
    }
}

/// Warns on standard error about ranging events that the site cannot use (the replay
/// drops them), and about a site with too few anchors for a position fix. `finding_ref0`:
/// the command is `calibrate tof`, which estimates the ref0s, so echoes at rates without
/// one are what it calibrates, not dropped.
pub fn warn_unusable(
    site_path: &std::path::Path,
    events: &[tofu_core::Event],
    site: &tofu_core::Site,
    mode: Mode,
    finding_ref0: bool,
) {
    let u = tofu_core::replay::unusable_ranging(events, site);
    let site_name = site_path.display();
    const SHOWN: usize = 5;
    for (id, n) in u.unknown_anchors.iter().take(SHOWN) {
        errln!("warning: {n} ranging events name anchor `{id}`, which {site_name} does not list: ignored");
    }
    if u.unknown_anchors.len() > SHOWN {
        errln!(
            "warning: and {} more anchors that {site_name} does not list",
            u.unknown_anchors.len() - SHOWN
        );
    }
    // Ranges beyond the range filter's reach are dropped: when many are, they are likely in
    // another unit (centimetres make a 5 m range 500).
    let max_m = tofu_core::ranging::range::RangeFilterConfig::default().max_distance_m;
    let ranges: Vec<f64> = events
        .iter()
        .filter_map(|e| match &e.kind {
            tofu_core::EventKind::Range(r) => Some(r.distance_m),
            _ => None,
        })
        .collect();
    let far = ranges.iter().filter(|d| **d > max_m).count();
    if far > 0 && 10 * far >= ranges.len() {
        errln!(
            "warning: {far} of the {} ranges are beyond {max_m} m, which the range filter drops: \
             are they in centimetres?",
            ranges.len()
        );
    }
    // A per-device bias names the device as the trace does ("M2", not "m2"). A site may
    // list devices a trace lacks (calibrated on several phones); but when none of them is
    // the trace's, or one differs from a trace's device only in case, the biases are
    // never applied.
    let devices: std::collections::BTreeSet<&str> = events
        .iter()
        .filter_map(|e| match &e.kind {
            tofu_core::EventKind::Range(r) => r.device.as_deref(),
            _ => None,
        })
        .collect();
    let keyed: std::collections::BTreeSet<&str> = site
        .anchors
        .iter()
        .flat_map(|a| a.bias_by_device_m.keys().map(String::as_str))
        .collect();
    let list =
        |s: &std::collections::BTreeSet<&str>| s.iter().copied().collect::<Vec<_>>().join(", ");
    if !devices.is_empty() && !keyed.is_empty() && keyed.is_disjoint(&devices) {
        errln!(
            "warning: {site_name} has per-device biases (bias_by_device_m) for {}, and the \
             trace's ranges come from {}: none applies",
            list(&keyed),
            list(&devices)
        );
    }
    for k in &keyed {
        if let Some(d) = devices
            .iter()
            .find(|d| d != &k && d.eq_ignore_ascii_case(k))
        {
            errln!(
                "warning: {site_name} names device `{k}` in bias_by_device_m, the trace `{d}`: \
                 device names are case-sensitive, so its biases do not apply"
            );
        }
    }
    for (rate, n) in u.rates_without_ref0.iter().filter(|_| !finding_ref0) {
        errln!("warning: {n} echoes at {rate} Mb/s have no tof.ref0_cycles entry in {site_name}: ignored");
    }
    // A 2D fix needs dim + 1 = 3 anchors (`ranging::multilat`); the range-level EKF of the
    // other modes uses one or two as well.
    const MIN_FIX_ANCHORS: usize = 3;
    if mode == Mode::Tof && site.anchors.len() < MIN_FIX_ANCHORS {
        errln!(
            "warning: {site_name} lists {} anchors; a position fix needs at least {MIN_FIX_ANCHORS}",
            site.anchors.len()
        );
    }
}

/// Warns when many of the fixes that arrived were not applied, with their causes
/// (SUMMARY.json `fix_failures`): most often a site whose anchor positions do not match
/// the ranges (millimetres, another frame).
/// `run` names the replay (sweep runs several), or is empty.
pub fn warn_failed_fixes(
    site_path: &std::path::Path,
    summary: &tofu_core::replay::Summary,
    run: &str,
) {
    let f = &summary.fix_failures;
    let failed = f.total();
    let arrived = failed + summary.fixes_applied;
    // One failure is normal (a cycle that heard two anchors); a quarter of them is not, nor
    // is a replay in which none applied.
    let none_applied = failed > 0 && summary.fixes_applied == 0;
    if !none_applied && (failed < 2 || 4 * failed < arrived) {
        return;
    }
    let mut causes: Vec<(&str, u64)> = f.by_cause().into_iter().filter(|c| c.1 > 0).collect();
    causes.sort_by_key(|c| std::cmp::Reverse(c.1));
    let list: Vec<String> = causes.iter().map(|(c, n)| format!("{c} {n}")).collect();
    errln!(
        "warning: {run}{failed} of the {arrived} fixes that arrived were not applied ({})",
        list.join(", ")
    );
    if 2 * (f.not_converged + f.inconsistent) > failed {
        errln!(
            "warning: the ranges do not fit the anchor positions of {}: are its coordinates in \
             metres, in the frame the ranges were measured in?",
            site_path.display()
        );
    }
}

/// Runs `tofu replay`.
pub fn run(a: ReplayArgs) -> Result<()> {
    let outputs: Vec<&std::path::Path> = [&a.out, &a.summary]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
    let inputs: Vec<&std::path::Path> = a
        .site
        .iter()
        .chain([&a.trace])
        .map(PathBuf::as_path)
        .collect();
    super::files::check_outputs(&inputs, &outputs)?;
    let site = match &a.site {
        Some(p) => read_site(p)?,
        None if a.mode == Mode::Pdr => tofu_core::Site::default(),
        None => anyhow::bail!(
            "--site is required in tof, fused and ondemand modes: the fixes need the \
             anchors' positions"
        ),
    };
    let events = read_trace(&a.trace)?;
    let mut opts = ReplayOptions {
        mode: a.mode,
        filter: a.filter,
        threshold_m: a.threshold_m,
        cycle_s: a.cycle_s,
        network_delay_s: a.network_delay_s,
        ..Default::default()
    };
    opts.set_range_bias_std_m(range_bias_std_m(a.range_bias_std_m)?);
    warn_ignored_options(&a);
    warn_sample_rate(&a.trace, &events);
    warn_repeated_events(&a.trace, &events);
    if let (Some(path), true) = (&a.site, a.mode != Mode::Pdr) {
        warn_unusable(path, &events, &site, a.mode, false);
    }
    let out = replay(&events, &site, &opts)?;
    if let Some(path) = &a.site {
        warn_failed_fixes(path, &out.summary, "");
    }
    let csv = tofu_core::replay::track_csv(&out.rows);
    let summary = tofu_core::replay::summary_json(&out.summary) + "\n";
    // Both files or neither: a failed summary must not leave a fresh track beside it. The
    // track's default, standard output, goes through the same writer as `--out -`, so that
    // `--summary -` follows it there whole (it was written first, and the track then
    // overwrote it in a redirected file, or was glued to its closing brace in a pipe).
    let stdout = PathBuf::from("-");
    let track_to = a.out.as_ref().unwrap_or(&stdout);
    let files: Vec<(&std::path::Path, &str)> =
        [(Some(track_to), &csv), (a.summary.as_ref(), &summary)]
            .into_iter()
            .filter_map(|(p, text)| p.map(|p| (p.as_path(), text.as_str())))
            .collect();
    if let Some(out) = &a.out {
        super::files::refuse_other_kind(out, "--out (TOFU_OUT)", super::files::FileKind::Track)?;
    }
    write_all(&files)?;
    if a.summary.is_none() {
        errprint!("{summary}");
    }
    Ok(())
}
