//! Fusion on the simulated thesis testbed at the noise floor, over 20 seeds
//! (`tofu simulate --scenario thesis-testbed --runs 20 --threshold-m 0.85` prints the same
//! and more). The posterior CRB must bound the fused RMSE from below.

use tofu::cli::monte_carlo::{run, McMode, McReport, McResult};
use tofu_core::replay::{FilterKind, Mode, ReplayOptions};
use tofu_core::sim::{Scenario, SimOptions};

/// Seeds 1..=`runs` of `scenario` replayed in each named configuration; prints the table.
fn monte_carlo(scenario: Scenario, runs: u32, modes: &[(&str, ReplayOptions)]) -> McReport {
    let modes: Vec<McMode> = modes
        .iter()
        .map(|(name, opts)| McMode {
            name: (*name).into(),
            opts: *opts,
        })
        .collect();
    let rep = run(1, runs, scenario, &SimOptions::default(), &modes, false).unwrap();
    eprint!("{}", rep.table());
    rep
}

/// Asserts mean(a) ≤ ratio · mean(b).
fn assert_mean_within(a: &McResult, ratio: f64, b: &McResult) {
    assert!(
        a.mean_m() <= ratio * b.mean_m(),
        "{} {:.3} m vs {} {:.3} m: more than {ratio}×",
        a.name,
        a.mean_m(),
        b.name,
        b.mean_m()
    );
}

#[test]
fn thesis_testbed_monte_carlo_targets() {
    let o = |mode, threshold_m| ReplayOptions {
        mode,
        filter: FilterKind::Ekf,
        threshold_m,
        ..Default::default()
    };
    let rep = monte_carlo(
        Scenario::ThesisTestbed,
        20,
        &[
            ("tof", o(Mode::Tof, 1.5)),
            ("fused", o(Mode::Fused, 1.5)),
            ("ondemand", o(Mode::Ondemand, 0.85)),
        ],
    );
    let (tof, fused, od) = (
        rep.get("tof").unwrap(),
        rep.get("fused").unwrap(),
        rep.get("ondemand").unwrap(),
    );
    assert_mean_within(fused, 0.6, tof);
    assert_mean_within(od, 0.85, tof);
    assert!(
        od.cycle_fraction() <= 0.20,
        "ondemand used {:.1} % of cycles",
        100.0 * od.cycle_fraction()
    );
    // Honest uncertainty: a consistent filter has 86.5 % of its errors inside the 2-sigma
    // ellipse. Without the position walk while walking (ProcessNoise) it was 57.7 %.
    assert!(
        (0.75..=0.95).contains(&fused.coverage_2sigma()),
        "fused 2-sigma coverage {:.1} %",
        100.0 * fused.coverage_2sigma()
    );
    assert!(
        fused.rmse_m() >= rep.pcrb_gait_unknown_m && rep.pcrb_gait_unknown_m > rep.pcrb_m,
        "the PCRB ({:.3} m; {:.3} m with the gait unknown) must bound the RMSE ({:.3} m)",
        rep.pcrb_m,
        rep.pcrb_gait_unknown_m,
        fused.rmse_m()
    );
}

/// A random floor of FTM anchors whose biases (0.5–2.5 m) the site file does not have: the
/// EKF estimates them as states while the walker moves. Measured over seeds 1–20
/// (`tofu simulate --scenario random-floor-ftm --runs 20`): fused 0.55 m against tof 2.56 m,
/// 2σ coverage 89 %; without the states (`--range-bias-std-m 0`) fused is 3.62 m, worse
/// than ranging alone (2.71 m), at 1 % coverage.
#[test]
fn uncalibrated_ftm_biases_are_estimated_as_states() {
    let o = |mode, std_m| {
        let mut o = ReplayOptions {
            mode,
            threshold_m: 1.5,
            ..Default::default()
        };
        o.set_range_bias_std_m(std_m);
        o
    };
    let rep = monte_carlo(
        Scenario::RandomFloorFtm,
        6,
        &[
            ("tof", o(Mode::Tof, 1.5)),
            ("fused", o(Mode::Fused, 1.5)),
            ("fused, no bias states", o(Mode::Fused, 0.0)),
        ],
    );
    let (tof, fused, plain) = (
        rep.get("tof").unwrap(),
        rep.get("fused").unwrap(),
        rep.get("fused, no bias states").unwrap(),
    );
    assert_mean_within(fused, 0.4, tof);
    assert_mean_within(fused, 0.4, plain);
    assert!(
        (0.7..=0.97).contains(&fused.coverage_2sigma()),
        "fused 2-sigma coverage {:.1} %",
        100.0 * fused.coverage_2sigma()
    );
}

/// The posterior CRB is a valid and attainable bound for the core's EKF: fed what the bound
/// assumes is known (true step bearings and strides, the true part of the stride in
/// progress, noise = injected noise; `tests/src/fusion_oracle.rs`), the filter's RMSE lands
/// on it (measured 1.06× over 20 seeds; 1.01× against the bound before its December 2026
/// correction, whose ranges were noisier than the pipeline's). Below 0.9× the bound would
/// be wrong (no estimator beats it on average); above 1.2× it would not be the limit it is
/// reported as. Without the in-step part the same filter is far off (2.35×), so the check
/// can tell.
#[test]
fn pcrb_is_valid_and_attained_by_the_ekf_with_ideal_inputs() {
    use tofu_tests::fusion_oracle::{prepare, stage, stage_gait_unknown, Bearing, InStep, Stride};
    let runs: Vec<_> = (1..=5).map(prepare).collect();
    let (_, ideal) = stage(&runs, Bearing::Truth, Stride::Truth, InStep::Exact);
    assert!(
        (0.9..=1.2).contains(&ideal),
        "ideal EKF at {ideal:.3}× the PCRB"
    );
    let (_, held) = stage(&runs, Bearing::Truth, Stride::Truth, InStep::None);
    assert!(held > 1.8, "without the stride in progress: {held:.3}×");
    // Predicted causally (the last stride carried on, re-applied once the next step is
    // known), the in-step part recovers some of it: 1.55× over 20 seeds.
    let (_, causal) = stage(&runs, Bearing::Truth, Stride::Truth, InStep::Causal);
    assert!(
        ideal < causal && causal < 0.8 * held,
        "causal in-step part at {causal:.3}× (exact {ideal:.3}×, none {held:.3}×)"
    );
    // The bound with the walker's stride scale and hand offset unknown (`sim::pcrb`) is
    // higher (0.164 against 0.148 m over 20 seeds) and attained by the same EKF estimating
    // both, drawn as the simulator draws them (1.07× over 20 seeds).
    let (cal, unk) = runs.iter().fold((0.0, 0.0), |a, r| {
        (a.0 + r.bound_m, a.1 + r.bound_gait_unknown_m)
    });
    assert!(unk > 1.05 * cal, "gait-unknown bound {unk:.3} vs {cal:.3}");
    let (_, ratio) = stage_gait_unknown(&runs);
    assert!(
        (0.9..=1.2).contains(&ratio),
        "EKF estimating the drawn offset and scale at {ratio:.3}× the gait-unknown bound"
    );
}

/// A fix (or range set) arrives a cycle and the network delay after its window opened: the
/// row it gives must be shown at that arrival, never earlier (a row stamped at the last
/// sensor sample before the arrival scores the track against a truth it could not have
/// known yet). With the IMU on (100 Hz) and off (ranging alone, where the last event before
/// an arrival is an echo up to a cycle earlier), in every mode that fuses.
#[test]
fn rows_after_fixes_are_shown_at_their_arrival() {
    let sim = tofu_core::sim::simulate(3, Scenario::ThesisTestbed, &SimOptions::default());
    let ranging_only: Vec<tofu_core::Event> = sim
        .events
        .iter()
        .filter(|e| {
            matches!(
                e.kind,
                tofu_core::EventKind::Tof(_) | tofu_core::EventKind::TruthPosition { .. }
            )
        })
        .cloned()
        .collect();
    for (what, events) in [
        ("with the IMU", &sim.events),
        ("ranging only", &ranging_only),
    ] {
        for mode in [Mode::Fused, Mode::Ondemand] {
            for filter in [FilterKind::Ekf, FilterKind::ThesisKf] {
                let opts = ReplayOptions {
                    mode,
                    filter,
                    network_delay_s: 0.3,
                    ..Default::default()
                };
                let out = tofu_core::replay::replay(events, &sim.site, &opts).unwrap();
                let fixes: Vec<f64> = out
                    .rows
                    .iter()
                    .filter(|r| r.source == tofu_core::tracker::Source::Fix)
                    .map(|r| r.t)
                    .collect();
                assert!(
                    fixes.len() > 5,
                    "{what} {mode:?} {filter:?}: {} fixes",
                    fixes.len()
                );
                for t in fixes {
                    // Arrivals are at k·cycle + delay, k ≥ 1 (the end of window k − 1).
                    let k = ((t - opts.network_delay_s) / opts.cycle_s).round();
                    let arrival = k * opts.cycle_s + opts.network_delay_s;
                    assert!(
                        k >= 1.0 && (t - arrival).abs() < 1e-9,
                        "{what} {mode:?} {filter:?}: a fix row at {t} s, not at an arrival (nearest {arrival} s)"
                    );
                }
            }
        }
    }
}
