//! When does a real phone turn, against the walk's truth? On the six Microsoft ILC 2.0 walks
//! (site 1, F1; github.com/location-competition/indoor-location-competition-20, MIT), at
//! every waypoint where the truth turns by 30° or more: the time the front end's bearing
//! (the tracker's default heading source) is half-way from its mean over the middle third of
//! the incoming segment to its mean over the middle third of the outgoing one, less the
//! waypoint's time. Positive: the phone turns after the truth's corner. Read it with care:
//! a walker who stops at a waypoint to mark it and then turns towards the next one also
//! turns after the mark, so this cannot tell a phone that lags the walking direction from
//! a collection protocol (README, "Tried and not adopted").
//!
//! `cargo run --release -p tofu-tests --example ilc_turn_lag`

use tofu_core::angle::wrap_pi;
use tofu_core::calibrate::gait::circular_mean;
use tofu_core::calibrate::range_bias::median;
use tofu_core::evaluate::truth_positions;
use tofu_core::pdr::dead_reckoning::PdrFrontEnd;
use tofu_core::site::{Frame, GaitParams};
use tofu_core::tracker::TrackerConfig;

/// A step gap across a waypoint longer than this many median step intervals is a pause.
const PAUSE_INTERVALS: f64 = 2.0;
/// Smallest truth turn at a waypoint that is scored, degrees.
const MIN_TURN_DEG: f64 = 30.0;

/// Circular mean of the bearings recorded in `[t0, t1]`, rad.
fn mean_bearing(hist: &[(f64, f64)], t0: f64, t1: f64) -> Option<f64> {
    circular_mean(hist.iter().filter(|h| h.0 >= t0 && h.0 <= t1).map(|h| h.1))
}

fn main() {
    let walks = tofu_tests::ilc::load_walks();
    let mut lags = Vec::new();
    let mut gaps = Vec::new();
    println!("walk                      waypoint_s  turn_deg  phone_half_turn_minus_waypoint_s");
    for (name, ev) in &walks {
        let truth = truth_positions(ev);
        let cfg = TrackerConfig::default();
        let mut fe = PdrFrontEnd::new(
            cfg.pdr.for_trace(ev),
            Frame::default(),
            GaitParams::default(),
        );
        let mut hist: Vec<(f64, f64)> = Vec::new();
        let mut strikes: Vec<f64> = Vec::new();
        for e in ev {
            strikes.extend(fe.feed(e).map(|s| s.t));
            if let Some(b) = fe.bearing_site_rad() {
                if hist.last().is_none_or(|h| e.t > h.0) {
                    hist.push((e.t, b));
                }
            }
        }
        // Did the walker pause at the waypoints? The gap between the steps either side of each
        // inner waypoint's time, against the walk's median step interval.
        let mut intervals: Vec<f64> = strikes.windows(2).map(|w| w[1] - w[0]).collect();
        let typical = median(&mut intervals).unwrap_or(f64::NAN);
        for w in truth.windows(3) {
            let k = strikes.partition_point(|&t| t <= w[1].0);
            if let (Some(a), Some(b)) = (k.checked_sub(1).map(|i| strikes[i]), strikes.get(k)) {
                gaps.push((b - a) / typical);
            }
        }
        let dir = |a: (f64, f64, f64), b: (f64, f64, f64)| libm::atan2(b.1 - a.1, b.2 - a.2);
        for w in truth.windows(3) {
            let turn = wrap_pi(dir(w[1], w[2]) - dir(w[0], w[1]));
            if turn.abs() < MIN_TURN_DEG.to_radians() {
                continue;
            }
            let third = |a: f64, b: f64| (a + (b - a) / 3.0, a + 2.0 * (b - a) / 3.0);
            let (i0, i1) = third(w[0].0, w[1].0);
            let (o0, o1) = third(w[1].0, w[2].0);
            let (Some(h_in), Some(h_out)) =
                (mean_bearing(&hist, i0, i1), mean_bearing(&hist, o0, o1))
            else {
                continue;
            };
            let half = wrap_pi(h_out - h_in) / 2.0;
            let t_half = hist
                .iter()
                .filter(|h| h.0 >= i1 && h.0 <= o0)
                .find(|h| wrap_pi(h.1 - h_in) / half >= 1.0)
                .map(|h| h.0);
            let Some(t_half) = t_half else {
                continue;
            };
            let lag = t_half - w[1].0;
            lags.push(lag);
            println!(
                "{name:<25} {:>10.1} {:>9.0} {:>10.2}",
                w[1].0,
                turn.to_degrees(),
                lag
            );
        }
    }
    let paused = gaps.iter().filter(|&&g| g > PAUSE_INTERVALS).count();
    println!(
        "\nthe step gap across each inner waypoint, in the walk's median step intervals: {} \
         ({paused} of {} over {PAUSE_INTERVALS}: the walker paused there)",
        gaps.iter()
            .map(|g| format!("{g:.1}"))
            .collect::<Vec<_>>()
            .join(" "),
        gaps.len()
    );
    let Some(median) = median(&mut lags) else {
        println!("no turns of {MIN_TURN_DEG}° or more");
        return;
    };
    let n = lags.len();
    println!(
        "\n{n} turns: the phone is half-way through the turn {median:.2} s after the waypoint \
         (median; range {:.2} to {:.2} s)",
        lags[0],
        lags[n - 1]
    );
}
