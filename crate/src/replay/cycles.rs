//! Ranging-cycle emulation (DESIGN.md, "`tofu replay`"): cycles tile the trace in windows
//! of `cycle_s` from t = 0; a window's `tof` and `range` lines are what the infrastructure
//! could measure in that cycle. A window's measurements become one range per anchor
//! (echo pipeline, or converted-range pipeline), and a fix when ≥ 3 anchors answer.

use crate::filter::ekf::RangeObs;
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
    /// Time of every measurement, s.
    pub times_s: Vec<f64>,
}

impl CycleWindow {
    /// Measurements in the window.
    pub fn len(&self) -> usize {
        self.times_s.len()
    }

    /// True for a window without measurements.
    pub fn is_empty(&self) -> bool {
        self.times_s.is_empty()
    }

    /// Measurement time t_m: the median time of the window's measurements (DESIGN.md).
    pub fn measured_at_s(&self) -> f64 {
        let mut t = self.times_s.clone();
        t.sort_by(f64::total_cmp);
        match t.len() {
            0 => 0.5 * (self.start_s + self.end_s),
            n if n % 2 == 1 => t[n / 2],
            n => 0.5 * (t[n / 2 - 1] + t[n / 2]),
        }
    }
}

/// The windows that hold at least one ranging measurement, in time order.
pub fn windows(events: &[Event], cycle_s: f64) -> Vec<CycleWindow> {
    let mut out: Vec<CycleWindow> = Vec::new();
    for e in events {
        let (echo, range) = match &e.kind {
            EventKind::Tof(x) => (Some(x), None),
            EventKind::Range(r) => (None, Some(r)),
            _ => continue,
        };
        if !e.t.is_finite() {
            continue;
        }
        let k = libm::floor(e.t / cycle_s) as i64;
        if out.last().is_none_or(|w| w.k != k) {
            out.push(CycleWindow {
                k,
                start_s: k as f64 * cycle_s,
                end_s: (k + 1) as f64 * cycle_s,
                ..Default::default()
            });
        }
        let w = out.last_mut().expect("pushed above");
        w.times_s.push(e.t);
        if let Some(x) = echo {
            w.echoes.push(x.clone());
        }
        if let Some(r) = range {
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

/// Ranges as filter observations: anchor position and height difference to the device
/// (2D ranges, Δz = 0, where the anchor has no height).
pub fn range_obs(site: &Site, ranges: &[AnchorRange], cfg: &RangingConfig) -> Vec<RangeObs> {
    ranges
        .iter()
        .filter_map(|r| {
            let a = site.anchor(&r.anchor)?;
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
            })
        })
        .collect()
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
