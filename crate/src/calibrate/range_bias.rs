//! Range-bias and ToF-ref0 calibration from traces with truth positions
//! (`tofu calibrate range-bias`, `tofu calibrate tof`; thesis §5.2.4).
//!
//! Truth is interpolated linearly at each measurement's time; the true distance to an
//! anchor is 3D when the anchor has a height (device at `device_height_m`), else 2D.

use std::collections::BTreeMap;

use crate::evaluate::{interpolate_truth, truth_positions};
use crate::ranging::range::BiasSample;
use crate::site::{rate_key, Site};
use crate::trace::{Event, EventKind};

/// True distance from the device at (x, y) to an anchor, m.
fn true_distance_m(site: &Site, anchor: &str, x: f64, y: f64, device_height_m: f64) -> Option<f64> {
    let a = site.anchor(anchor)?;
    let dz = if a.z != 0.0 {
        a.z - device_height_m
    } else {
        0.0
    };
    Some(((a.x - x).powi(2) + (a.y - y).powi(2) + dz * dz).sqrt())
}

/// Bias samples (measured vs true range) of every `range` event inside the truth's span.
pub fn bias_samples(events: &[Event], site: &Site, device_height_m: f64) -> Vec<BiasSample> {
    let truth = truth_positions(events);
    events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Range(r) => {
                let (x, y) = interpolate_truth(&truth, e.t)?;
                let d = true_distance_m(site, &r.anchor, x, y, device_height_m)?;
                (r.distance_m.is_finite()).then(|| BiasSample {
                    anchor: r.anchor.clone(),
                    device: r.device.clone(),
                    measured_m: r.distance_m,
                    true_m: d,
                })
            }
            _ => None,
        })
        .collect()
}

/// Per-rate samples of ToF − d/(metres per cycle), cycles (thesis §5.2.4: ref0 is their median).
pub fn ref0_samples(
    events: &[Event],
    site: &Site,
    device_height_m: f64,
) -> BTreeMap<String, Vec<f64>> {
    let truth = truth_positions(events);
    let mpc = site.tof.metres_per_cycle();
    let mut out: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for e in events {
        if let EventKind::Tof(echo) = &e.kind {
            let Some((x, y)) = interpolate_truth(&truth, e.t) else {
                continue;
            };
            let Some(d) = true_distance_m(site, &echo.anchor, x, y, device_height_m) else {
                continue;
            };
            if echo.cycles.is_finite() {
                out.entry(rate_key(echo.rate_mbps))
                    .or_default()
                    .push(echo.cycles - d / mpc);
            }
        }
    }
    out
}

/// Median of a sample (sorted in place), or None when empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(crate::evaluate::percentile(v, 50.0))
}

/// The spread of a sample about `centre`: 1.4826·MAD, σ for Gaussian data (the scale the
/// range pipeline gives its `spread_m`, `ranging::range`). None when empty.
pub fn spread(v: &[f64], centre: f64) -> Option<f64> {
    crate::ranging::stats::mad(v, centre).map(|m| crate::ranging::stats::MAD_TO_SIGMA * m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::{RangeMeasurement, TofEcho};

    #[test]
    fn recovers_bias_and_ref0() {
        let site = Site::from_json(
            r#"{"anchors":[{"id":"A","x":0,"y":0},{"id":"B","x":10,"y":0,"z":2.2}]}"#,
        )
        .unwrap();
        let mut ev = vec![
            Event {
                t: 0.0,
                kind: EventKind::TruthPosition { x: 0.0, y: 5.0 },
            },
            Event {
                t: 10.0,
                kind: EventKind::TruthPosition { x: 10.0, y: 5.0 },
            },
        ];
        // At t = 5 the device is at (5, 5): 2D distance to A √50; 3D to B √(50 + 1).
        ev.push(Event {
            t: 5.0,
            kind: EventKind::Range(RangeMeasurement {
                anchor: "A".into(),
                distance_m: 50f64.sqrt() + 1.5,
                std_m: 0.1,
                device: Some("M1".into()),
            }),
        });
        let mpc = site.tof.metres_per_cycle();
        ev.push(Event {
            t: 5.0,
            kind: EventKind::Tof(TofEcho {
                anchor: "B".into(),
                rate_mbps: 11.0,
                cycles: 19052.0 + 51f64.sqrt() / mpc,
            }),
        });
        ev.sort_by(|a, b| a.t.total_cmp(&b.t));
        let s = bias_samples(&ev, &site, 1.2);
        assert_eq!(s.len(), 1);
        assert!((s[0].measured_m - s[0].true_m - 1.5).abs() < 1e-12);
        let mut r = ref0_samples(&ev, &site, 1.2);
        assert!((median(r.get_mut("11").unwrap()).unwrap() - 19052.0).abs() < 1e-9);
    }
}
