//! Ranging-cycle emulation (DESIGN.md, "`tofu replay`"): cycles tile the trace in windows
//! of `cycle_s` from t = 0; a window's `tof` and `range` lines are what the infrastructure
//! could measure in that cycle. A window's measurements become one range per anchor
//! (echo pipeline, or converted-range pipeline), and a fix when ≥ 3 anchors answer.

use crate::calibrate::range_bias::median;
use crate::filter::ekf::{RangeObs, MAX_RANGE_BIASES};
use crate::ranging::multilat::{solve_fix, Fix, MultilatConfig, MultilatError, Prior};
use crate::ranging::range::{ranges_from_measurements, RangeFilterConfig};
use crate::ranging::tof::{ranges_from_echoes, TofFilterConfig};
use crate::ranging::AnchorRange;
use crate::site::Site;
use crate::trace::{Event, EventKind, RangeMeasurement, TofEcho};

/// Settings of the ranging pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RangingConfig {
    /// Raw echo filter.
    pub tof: TofFilterConfig,
    /// Converted-range filter.
    pub range: RangeFilterConfig,
    /// Multilateration.
    pub multilat: MultilatConfig,
}

/// The measurements of one cycle window.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CycleWindow {
    /// Window index k: the window is [k·cycle_s, (k+1)·cycle_s).
    pub k: i64,
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Raw echoes.
    pub echoes: Vec<TofEcho>,
    /// Converted ranges.
    pub ranges: Vec<RangeMeasurement>,
    /// Time of every measurement, s: the echoes' times in the order of `echoes`, then the
    /// ranges' times in the order of `ranges`.
    pub times_s: Vec<f64>,
}

impl CycleWindow {
    /// Measurements in the window.
    pub fn len(&self) -> usize {
        self.times_s.len()
    }

    /// Measurements of anchors `site` lists (the others are ignored, so not used).
    pub fn len_known(&self, site: &Site) -> usize {
        let known = |id: &str| site.anchor(id).is_some();
        self.echoes.iter().filter(|e| known(&e.anchor)).count()
            + self.ranges.iter().filter(|r| known(&r.anchor)).count()
    }

    /// True for a window without measurements.
    pub fn is_empty(&self) -> bool {
        self.times_s.is_empty()
    }

    /// Measurement time t_m: the median time of the window's measurements (DESIGN.md).
    pub fn measured_at_s(&self) -> f64 {
        median(&mut self.times_s.clone()).unwrap_or(0.5 * (self.start_s + self.end_s))
    }

    /// When each anchor was measured: the median time of its echoes and ranges in the
    /// window, s. Anchors range one after another through a cycle (thesis §1.2.4), so a
    /// walker moves ~1 m between the first anchor's range and the last's; a filter applies
    /// each range at its own time. Falls back to [`CycleWindow::measured_at_s`] when
    /// `times_s` does not match the measurements.
    pub fn anchor_times_s(&self) -> std::collections::BTreeMap<String, f64> {
        let mut by: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
        let aligned = self.times_s.len() == self.echoes.len() + self.ranges.len();
        let anchors = self
            .echoes
            .iter()
            .map(|e| &e.anchor)
            .chain(self.ranges.iter().map(|r| &r.anchor));
        for (i, a) in anchors.enumerate() {
            let ts = by.entry(a.clone()).or_default();
            if aligned && self.times_s[i].is_finite() {
                ts.push(self.times_s[i]);
            }
        }
        let t_m = self.measured_at_s();
        by.into_iter()
            .map(|(a, mut ts)| (a, median(&mut ts).unwrap_or(t_m)))
            .collect()
    }
}

/// When the fix or range set of the window ending at `end_s` reaches the phone: the end
/// plus the network delay, snapped to the microsecond grid when it lies within 1 ns of it. Computed as it stands, (k + 1)·cycle +
/// delay carries the floating-point noise of the product (3 · 0.8 + 0.2 =
/// 2.6000000000000005), and a 10 Hz truth row at 2.6 s was then scored against the estimate
/// from before the fix: 36 of 75 fixes of a review's simulated walk were late by one truth
/// row, which moved its `tof` mean by 4 % and put the replay out of step with the bound
/// that `sim::pcrb` takes at the rows (a row at a fix's nominal arrival has it). Never
/// before the window's last measurement, which it carries.
pub fn arrival_s(w: &CycleWindow, delay_s: f64) -> f64 {
    let t = w.end_s + delay_s;
    let snapped = libm::round(t * 1e6) / 1e6;
    let last = w.times_s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // Only noise is snapped off: a delay of 0.1234567 s stays as given.
    if snapped.is_finite() && (snapped - t).abs() < 1e-9 {
        snapped.max(last)
    } else {
        t
    }
}

/// Largest window index magnitude, 2⁵³: up to here k and k + 1 are exact in an f64, and
/// k·cycle_s stays finite for any finite cycle.
const MAX_WINDOW_INDEX: f64 = 9_007_199_254_740_992.0;

/// Index k of the window [k·cycle_s, (k+1)·cycle_s) that holds `t_s`, with `round` the
/// rounding of t/cycle_s (`libm::floor`: the window holding t; `libm::ceil`: the first
/// window starting at or after t); None when t is not finite or k is too large for the
/// window's bounds to be computed (|k| > 2⁵³), so an index never saturates.
pub fn window_index(t_s: f64, cycle_s: f64, round: fn(f64) -> f64) -> Option<i64> {
    let k = round(t_s / cycle_s);
    (k.abs() <= MAX_WINDOW_INDEX).then_some(k as i64)
}

/// The windows that hold at least one ranging measurement, in time order; a measurement
/// whose window index cannot be computed ([`window_index`]) is left out.
pub fn windows(events: &[Event], cycle_s: f64) -> Vec<CycleWindow> {
    let mut out: Vec<CycleWindow> = Vec::new();
    for e in events {
        let (echo, range) = match &e.kind {
            EventKind::Tof(x) => (Some(x), None),
            EventKind::Range(r) => (None, Some(r)),
            _ => continue,
        };
        let Some(k) = window_index(e.t, cycle_s, libm::floor) else {
            continue;
        };
        if out.last().is_none_or(|w| w.k != k) {
            out.push(CycleWindow {
                k,
                start_s: k as f64 * cycle_s,
                end_s: (k + 1) as f64 * cycle_s,
                ..Default::default()
            });
        }
        let w = out.last_mut().expect("pushed above");
        if let Some(x) = echo {
            // Echo times come before the range times (see `times_s`).
            w.times_s.insert(w.echoes.len(), e.t);
            w.echoes.push(x.clone());
        }
        if let Some(r) = range {
            w.times_s.push(e.t);
            w.ranges.push(r.clone());
        }
    }
    out
}

/// One range per anchor of the site from a window (unknown anchors are dropped).
pub fn window_ranges(site: &Site, w: &CycleWindow, cfg: &RangingConfig) -> Vec<AnchorRange> {
    let mut out = Vec::new();
    if !w.echoes.is_empty() {
        out.extend(
            ranges_from_echoes(&w.echoes, &site.tof, &cfg.tof)
                .into_iter()
                .filter(|r| site.anchor(&r.anchor).is_some()),
        );
    }
    if !w.ranges.is_empty() {
        out.extend(ranges_from_measurements(
            &w.ranges,
            &site.anchors,
            &cfg.range,
        ));
    }
    out
}

/// One range as a filter observation: anchor position and height difference to the device
/// (2D ranges, Δz = 0, where the anchor has no height), and the anchor's range-bias state
/// when its bias is not calibrated (its index among the site's anchors without `bias_m`;
/// past [`MAX_RANGE_BIASES`] of them, none); None for an anchor the site lacks.
pub fn anchor_obs(site: &Site, r: &AnchorRange, cfg: &RangingConfig) -> Option<RangeObs> {
    let a = site.anchor(&r.anchor)?;
    // Slots go to the anchors without a bias for every device (`bias_m`), in site order:
    // calibrated anchors take none.
    let slot = site
        .anchors
        .iter()
        .filter(|b| b.bias_m.is_none())
        .position(|b| b.id == r.anchor);
    let dz = if a.z != 0.0 {
        a.z - cfg.multilat.device_height_m
    } else {
        0.0
    };
    Some(RangeObs {
        anchor_x_m: a.x,
        anchor_y_m: a.y,
        dz_m: dz,
        distance_m: r.distance_m,
        std_m: r.std_m,
        bias_slot: slot.filter(|&j| r.bias_unknown && j < MAX_RANGE_BIASES),
    })
}

/// A fix from a window's ranges, with an optional initial guess.
pub fn window_fix(
    site: &Site,
    ranges: &[AnchorRange],
    guess: Option<(f64, f64)>,
    cfg: &RangingConfig,
) -> Result<Fix, MultilatError> {
    let prior = guess.map(|(x, y)| Prior { x, y });
    solve_fix(&site.anchors, ranges, prior.as_ref(), &cfg.multilat)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::parse_trace;

    #[test]
    fn only_ranges_with_an_unknown_bias_get_a_bias_state() {
        let anchors: String = (0..MAX_RANGE_BIASES + 1)
            .map(|i| format!(r#"{{"id":"A{i}","x":{i}.0,"y":0.0}}"#))
            .collect::<Vec<_>>()
            .join(",");
        let site = Site::from_json(&format!(r#"{{"anchors":[{anchors}]}}"#)).unwrap();
        let cfg = RangingConfig::default();
        let slot = |id: &str, bias_unknown: bool| {
            let r = AnchorRange {
                anchor: id.into(),
                distance_m: 3.0,
                std_m: 0.3,
                n_used: 1,
                n_rejected: 0,
                bias_unknown,
            };
            anchor_obs(&site, &r, &cfg).map(|o| o.bias_slot)
        };
        assert_eq!(slot("A2", true), Some(Some(2)));
        assert_eq!(slot("A2", false), Some(None));
        // Past the last slot: white noise only.
        let last = format!("A{MAX_RANGE_BIASES}");
        assert_eq!(slot(&last, true), Some(None));
        assert_eq!(slot("nope", true), None);
    }

    #[test]
    fn window_indices_never_saturate() {
        assert_eq!(window_index(1.7, 0.8, libm::floor), Some(2));
        assert_eq!(window_index(1.7, 0.8, libm::ceil), Some(3));
        assert_eq!(window_index(-0.1, 0.8, libm::floor), Some(-1));
        assert_eq!(window_index(0.2, 1e-300, libm::floor), None);
        assert_eq!(window_index(1e300, 0.01, libm::ceil), None);
        assert_eq!(window_index(f64::NAN, 0.8, libm::floor), None);
        // Two measurements 1e300 s apart used to share the saturated window i64::MAX.
        let text = r#"{"t":0.5,"type":"range","anchor":"A","distance_m":4.0,"std_m":0.2}
{"t":1e300,"type":"range","anchor":"A","distance_m":4.0,"std_m":0.2}
{"t":2e300,"type":"range","anchor":"A","distance_m":4.0,"std_m":0.2}"#;
        // (parse_trace refuses such clock jumps; the windows must not rely on that.)
        let events: Vec<Event> = text
            .lines()
            .enumerate()
            .filter_map(|(i, l)| crate::trace::parse_line(i + 1, l).unwrap())
            .collect();
        let w = windows(&events, 0.25);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].k, 2);
        assert!(w[0].end_s.is_finite());
    }

    #[test]
    fn each_anchor_gets_the_median_time_of_its_own_measurements() {
        // Anchor A ranges early in the cycle, B late; a range of C between them.
        let text = r#"{"t":0.05,"type":"tof","anchor":"A","rate_mbps":11,"cycles":19060}
{"t":0.10,"type":"tof","anchor":"A","rate_mbps":11,"cycles":19061}
{"t":0.12,"type":"range","anchor":"C","distance_m":4.0,"std_m":0.2}
{"t":0.15,"type":"tof","anchor":"A","rate_mbps":1,"cycles":19062}
{"t":0.70,"type":"tof","anchor":"B","rate_mbps":11,"cycles":19063}
{"t":0.74,"type":"tof","anchor":"B","rate_mbps":11,"cycles":19064}"#;
        let events = parse_trace(text).unwrap();
        let w = &windows(&events, 0.8)[0];
        assert_eq!(w.echoes.len(), 5);
        assert_eq!(w.ranges.len(), 1);
        let t = w.anchor_times_s();
        assert!((t["A"] - 0.10).abs() < 1e-12, "{t:?}");
        assert!((t["B"] - 0.72).abs() < 1e-12, "{t:?}");
        assert!((t["C"] - 0.12).abs() < 1e-12, "{t:?}");
        assert!((w.measured_at_s() - 0.135).abs() < 1e-12);
        // Without per-measurement times every anchor falls back to the window's time.
        let mut bare = w.clone();
        bare.times_s.clear();
        assert!(bare
            .anchor_times_s()
            .values()
            .all(|v| (*v - 0.4).abs() < 1e-12));
    }
}
