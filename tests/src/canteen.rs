//! Range-level fusion on the shared Wi-Fi RTT walks (`../shared/data/rtt-haiyaoyu-canteen`,
//! github.com/haiyaoyu/RTT-Indoor-localization-data-set, MIT): six files (walks 1–3, phones
//! M1 and M2), each scored with range biases calibrated on the other five; errors pooled
//! over all truth epochs.

use std::path::Path;

use tofu_core::calibrate::range_bias::bias_samples;
use tofu_core::evaluate::{evaluate, Pooled};
use tofu_core::ranging::range::estimate_biases;
use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};
use tofu_core::{Event, Site};

/// The six walk files: (name, events).
pub fn load(data: &Path) -> (Site, Vec<(String, Vec<Event>)>) {
    let dir = data.join("rtt-haiyaoyu-canteen");
    let aps = std::fs::read_to_string(dir.join("AP_idx_Canteen.csv")).expect("AP file");
    let site = tofu::import::rtt_haiyaoyu::site_from_aps(&aps, "rtt-haiyaoyu-canteen").unwrap();
    let walks = ["1/113", "1/124", "2/213", "2/224", "3/313", "3/324"]
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(dir.join(format!("{f}.csv"))).expect("walk file");
            let (ev, dev) = tofu::import::rtt_haiyaoyu::import(&text).unwrap();
            (format!("{f} ({dev})"), ev)
        })
        .collect();
    (site, walks)
}

/// The site with biases estimated on every walk but `skip`.
pub fn calibrated_site(base: &Site, walks: &[(String, Vec<Event>)], skip: usize) -> Site {
    let mut samples = Vec::new();
    for (j, (_, ev)) in walks.iter().enumerate() {
        if j != skip {
            samples.extend(bias_samples(ev, base, 1.2));
        }
    }
    let mut site = base.clone();
    estimate_biases(&samples, 20).apply_to(&mut site.anchors);
    site
}

/// Pooled result of one mode (`per_run_mean_m`: per walk).
pub type ModeResult = Pooled;

/// Runs `mode` on every walk, leave-one-walk-out biases.
pub fn run_mode(data: &Path, name: &str, opts: &ReplayOptions) -> ModeResult {
    let (base, walks) = load(data);
    run_mode_on(&base, &walks, name, opts)
}

/// As [`run_mode`], on loaded walks.
pub fn run_mode_on(
    base: &Site,
    walks: &[(String, Vec<Event>)],
    name: &str,
    opts: &ReplayOptions,
) -> ModeResult {
    run_with_sites(walks, |i| calibrated_site(base, walks, i), name, opts)
}

/// Runs `mode` on every walk with the site as imported: no range biases calibrated, so the
/// EKF estimates them as states (`filter::ekf`, range biases). What a user gets before
/// `tofu calibrate range-bias`.
pub fn run_mode_uncalibrated(
    base: &Site,
    walks: &[(String, Vec<Event>)],
    name: &str,
    opts: &ReplayOptions,
) -> ModeResult {
    run_with_sites(walks, |_| base.clone(), name, opts)
}

fn run_with_sites(
    walks: &[(String, Vec<Event>)],
    site_for: impl Fn(usize) -> Site,
    name: &str,
    opts: &ReplayOptions,
) -> ModeResult {
    let mut r = ModeResult::new(name);
    for (i, (_, ev)) in walks.iter().enumerate() {
        let out = replay(ev, &site_for(i), opts).expect("replay");
        r.add(evaluate(ev, &out.rows), &out.summary);
    }
    r
}

/// Without calibrated biases: tof, fused and ondemand with the EKF's range-bias states, and
/// fused without them (`range_bias_std_m` = 0).
pub fn uncalibrated(data: &Path, threshold_m: f64) -> Vec<ModeResult> {
    let (base, walks) = load(data);
    let o = |mode| ReplayOptions {
        mode,
        threshold_m,
        ..Default::default()
    };
    let mut off = o(Mode::Fused);
    off.set_range_bias_std_m(0.0);
    vec![
        run_mode_uncalibrated(&base, &walks, "tof", &o(Mode::Tof)),
        run_mode_uncalibrated(&base, &walks, "fused (ekf)", &o(Mode::Fused)),
        run_mode_uncalibrated(&base, &walks, "ondemand (ekf)", &o(Mode::Ondemand)),
        run_mode_uncalibrated(&base, &walks, "fused, no bias states", &off),
    ]
}

/// The standard comparison: tof, fused, ondemand (EKF) and the thesis KF.
pub fn standard(data: &Path, threshold_m: f64) -> Vec<ModeResult> {
    let (base, walks) = load(data);
    let o = |mode, filter| ReplayOptions {
        mode,
        filter,
        threshold_m,
        ..Default::default()
    };
    vec![
        run_mode_on(&base, &walks, "tof", &o(Mode::Tof, FilterKind::Ekf)),
        run_mode_on(
            &base,
            &walks,
            "fused (ekf)",
            &o(Mode::Fused, FilterKind::Ekf),
        ),
        run_mode_on(
            &base,
            &walks,
            "ondemand (ekf)",
            &o(Mode::Ondemand, FilterKind::Ekf),
        ),
        run_mode_on(
            &base,
            &walks,
            "fused (thesis-kf)",
            &o(Mode::Fused, FilterKind::ThesisKf),
        ),
        run_mode_on(
            &base,
            &walks,
            "ondemand (thesis-kf)",
            &o(Mode::Ondemand, FilterKind::ThesisKf),
        ),
    ]
}

/// A table of results.
pub fn table(rs: &[ModeResult]) -> String {
    let mut s =
        String::from("mode                   mean_m  cycles_used  2σ cover  per-walk mean (m)\n");
    for r in rs {
        s.push_str(&format!(
            "{:<22} {:>6.3}  {:>5.1} %    {:>5.1} %   {}\n",
            r.name,
            r.mean_m(),
            100.0 * r.cycle_fraction(),
            100.0 * r.coverage_2sigma(),
            r.per_run_mean_m
                .iter()
                .map(|m| format!("{m:.2}"))
                .collect::<Vec<_>>()
                .join(" ")
        ));
    }
    s
}
