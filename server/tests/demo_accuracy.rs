//! A virtual-testbed device walks through on-demand fixes served by `tofu serve --demo`
//! (oneshot, manual clock) and is scored against the same walk replayed by the core in
//! `ondemand` mode (`tofu_core::replay::replay`, the engine of `tofu replay --mode ondemand`).

mod common;

use common::*;
use serde_json::{json, Value};
use tofu::serve::config::Config;
use tofu_core::evaluate::evaluate;
use tofu_core::ranging::AnchorRange;
use tofu_core::replay::cycles::{anchor_obs, RangingConfig};
use tofu_core::replay::{feed_sensor, replay, Mode, ReplayOptions};
use tofu_core::sim::{simulate, Scenario, SimOptions};
use tofu_core::tracker::{Tracker, TrackerConfig};

/// The answer's ranges with how long before the response each was measured, s.
fn ranges_of(v: &Value) -> Vec<(AnchorRange, f64)> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|r| {
                    let range = AnchorRange {
                        anchor: r["anchor"].as_str()?.to_string(),
                        distance_m: r["distance_m"].as_f64()?,
                        std_m: r["std_m"].as_f64()?,
                        n_used: 1,
                        n_rejected: 0,
                        bias_unknown: r["bias_unknown"].as_bool().unwrap_or(false),
                    };
                    Some((range, r["measured_s_before_response"].as_f64()?))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Mean error of the served walk and of the core's replay, and the number of 200 fixes.
async fn run(seed: u64) -> (f64, f64, usize) {
    // `tofu replay --mode ondemand --threshold-m 1` (a tighter threshold than the 1.5 m
    // default, so that one default walk asks for more than 10 fixes).
    let opts = ReplayOptions {
        mode: Mode::Ondemand,
        threshold_m: 1.0,
        ..Default::default()
    };
    let sim = simulate(seed, Scenario::ThesisTestbed, &SimOptions::default());
    let reference = replay(&sim.events, &sim.site, &opts).unwrap();
    let ref_mean = evaluate(&sim.events, &reference.rows).mean_m;

    let mut cfg = Config::for_tests(true, ADMIN);
    cfg.seed = seed;
    let s = server_with(cfg, false);
    let clock = s.clock.clone().unwrap();
    let (d, dt) = device(&s.app).await;
    // Start the device's walker at T0 (walk t = 0), as `GET /api/v1/demo/walk` does (that
    // endpoint's stream is checked in api.rs; reading it here would move the manual clock).
    s.state.demo.as_ref().unwrap().start(&d, T0);
    let tcfg = TrackerConfig {
        threshold_m: opts.threshold_m,
        ..TrackerConfig::default()
    };
    let mut tracker = Tracker::new(&sim.site, tcfg);
    let rcfg = RangingConfig::default();
    let mut rows = Vec::new();
    let mut pending: Option<(f64, u16, Value, f64)> = None;
    let mut fixes = 0;
    let url = format!("/api/v1/devices/{d}/fixes");
    for ev in &sim.events {
        if let Some((arrive, status, body, t_resp)) = pending.take() {
            if arrive <= ev.t {
                let (ranges, before) = if status == 200 {
                    (
                        ranges_of(&body["fix"]["ranges"]),
                        body["fix"]["measured_s_before_response"].as_f64().unwrap(),
                    )
                } else {
                    (
                        ranges_of(&body["ranges"]),
                        body["measured_s_before_response"].as_f64().unwrap_or(0.0),
                    )
                };
                let t_m = t_resp - before;
                let row = if tracker.estimate().is_some() {
                    // Each range at its own time, as the core's replay fuses them.
                    let timed: Vec<_> = ranges
                        .iter()
                        .filter_map(|(r, ago)| {
                            anchor_obs(&sim.site, r, &rcfg).map(|o| (t_resp - ago, o))
                        })
                        .collect();
                    tracker.apply_timed_ranges(&timed)
                } else if status == 200 {
                    let f = &body["fix"];
                    let c = |i: usize, j: usize| f["cov"][i][j].as_f64().unwrap();
                    tracker.apply_fix(
                        t_m,
                        f["x"].as_f64().unwrap(),
                        f["y"].as_f64().unwrap(),
                        [[c(0, 0), c(0, 1)], [c(1, 0), c(1, 1)]],
                    )
                } else {
                    None
                };
                if row.is_none() {
                    tracker.fix_failed();
                }
                rows.extend(row);
            } else {
                pending = Some((arrive, status, body, t_resp));
            }
        }
        clock.advance_to(T0 + ev.t);
        rows.extend(feed_sensor(&mut tracker, ev));
        if pending.is_none() && tracker.wants_fix(ev.t) {
            tracker.fix_requested(ev.t);
            let r = call(&s.app, "POST", &url, Some(&dt), Some(json!({}))).await;
            assert!(r.status == 200 || r.status == 503, "{}", r.text);
            fixes += (r.status == 200) as usize;
            let t_resp = clock.now_walk(T0);
            pending = Some((
                t_resp + opts.network_delay_s,
                r.status.as_u16(),
                r.body,
                t_resp,
            ));
        }
    }
    let served = evaluate(&sim.events, &rows).mean_m;
    eprintln!(
        "seed {seed}: replay requested {} fixes, applied {}",
        reference.summary.fixes_requested, reference.summary.fixes_applied
    );
    (served, ref_mean, fixes)
}

trait WalkTime {
    fn now_walk(&self, t0: f64) -> f64;
}
impl WalkTime for tofu::serve::clock::ManualClock {
    fn now_walk(&self, t0: f64) -> f64 {
        use tofu::serve::clock::Clock;
        self.now() - t0
    }
}

/// The served walk is a different draw of the same scenario (its fixes come from the
/// server's own ranging cycles, at other times than the replay's), so one walk's error
/// scatters about the replay's by ±25 %: the claim is checked on the pooled mean of six
/// walks, and each walk only against gross breakage.
#[tokio::test]
async fn served_ondemand_fixes_are_as_good_as_the_core_replay() {
    let (mut served_sum, mut reference_sum) = (0.0, 0.0);
    for seed in 1..=6 {
        let (served, reference, fixes) = run(seed).await;
        eprintln!("seed {seed}: served mean {served:.3} m over {fixes} fixes, replay ondemand mean {reference:.3} m");
        assert!(fixes >= 10, "only {fixes} fixes");
        assert!(
            served.is_finite() && served <= 1.5 * reference,
            "seed {seed}: served {served:.3} m > 1.5 × replay {reference:.3} m"
        );
        served_sum += served;
        reference_sum += reference;
    }
    assert!(
        served_sum <= 1.15 * reference_sum,
        "pooled: served {:.3} m > 1.15 × replay {:.3} m",
        served_sum / 6.0,
        reference_sum / 6.0
    );
}
