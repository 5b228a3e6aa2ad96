//! Converted ranges (Android Wi-Fi RTT / 802.11mc FTM): bias correction, std floor,
//! gating, per-anchor combination over a window, and robust bias calibration.
//!
//! Real RTT data reports std 0 on some rows and is biased per (device, anchor) by +1 to
//! +4 m (rtt-haiyaoyu-canteen, see `/work/shared/data/README.md`): subtract the calibrated
//! bias (`Anchor::bias_for`) and floor the std before a range is used.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::stats;
use super::AnchorRange;
use crate::site::Anchor;
use crate::trace::RangeMeasurement;

/// Settings of the converted-range filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeFilterConfig {
    /// Lower bound on any std, m (rows with std 0 occur in real data).
    pub std_floor_m: f64,
    /// Ranges (before bias correction) below this are rejected, m. Android RTT reports
    /// small negative distances near an AP, so the default allows a few metres.
    pub min_distance_m: f64,
    /// Ranges above this are rejected, m.
    pub max_distance_m: f64,
}

impl Default for RangeFilterConfig {
    fn default() -> Self {
        Self {
            std_floor_m: 0.3,
            min_distance_m: -3.0,
            max_distance_m: 200.0,
        }
    }
}

/// One range after bias correction and std floor.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrectedRange {
    /// Anchor id.
    pub anchor: String,
    /// measured − bias, m (may be slightly negative near an anchor).
    pub distance_m: f64,
    /// max(reported std, floor), m.
    pub std_m: f64,
    /// Whether the site file had a bias for this anchor and device.
    pub bias_calibrated: bool,
}

/// Why a range was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RangeRejection {
    /// Distance or std was NaN or infinite.
    NonFinite,
    /// Distance outside [min_distance_m, max_distance_m].
    OutOfRange,
    /// The anchor id is not in the site.
    UnknownAnchor,
}

/// Corrects one measurement: distance − `anchor.bias_for(device)`, std floored.
pub fn correct_range(
    m: &RangeMeasurement,
    anchor: &Anchor,
    cfg: &RangeFilterConfig,
) -> Result<CorrectedRange, RangeRejection> {
    if !m.distance_m.is_finite() || !m.std_m.is_finite() {
        return Err(RangeRejection::NonFinite);
    }
    if !(m.distance_m >= cfg.min_distance_m && m.distance_m <= cfg.max_distance_m) {
        return Err(RangeRejection::OutOfRange);
    }
    let bias = anchor.bias_for(m.device.as_deref());
    let bias = if bias.is_finite() { bias } else { 0.0 };
    let floor = if cfg.std_floor_m.is_finite() {
        cfg.std_floor_m.max(1e-3)
    } else {
        0.3
    };
    Ok(CorrectedRange {
        anchor: m.anchor.clone(),
        distance_m: m.distance_m - bias,
        std_m: m.std_m.abs().max(floor),
        bias_calibrated: anchor.has_bias_for(m.device.as_deref()),
    })
}

/// Combines the measurements of one window into one [`AnchorRange`] per anchor (sorted by
/// id). Per anchor, with n kept ranges d_i (bias-corrected) and reported stds σ_i:
/// distance = median(d_i), clamped at ≥ 0;
/// std = max(floor, 1.2533·1.4826·MAD(d)/√n, median(σ_i)/√n) — the MAD term is the spread
/// actually seen (1.2533: efficiency of the median, Gaussian), the σ term what the device
/// claims; with one range, std = max(σ_1, floor).
/// Measurements naming an anchor not in `anchors` are counted nowhere (they have no anchor
/// to report under); rejected ones count in `n_rejected`.
pub fn ranges_from_measurements(
    measurements: &[RangeMeasurement],
    anchors: &[Anchor],
    cfg: &RangeFilterConfig,
) -> Vec<AnchorRange> {
    let mut groups: BTreeMap<&str, (Vec<CorrectedRange>, usize)> = BTreeMap::new();
    for m in measurements {
        let Some(anchor) = anchors.iter().find(|a| a.id == m.anchor) else {
            continue;
        };
        let g = groups.entry(anchor.id.as_str()).or_default();
        match correct_range(m, anchor, cfg) {
            Ok(c) => g.0.push(c),
            Err(_) => g.1 += 1,
        }
    }
    let floor = if cfg.std_floor_m.is_finite() {
        cfg.std_floor_m.max(1e-3)
    } else {
        0.3
    };
    let mut out = Vec::with_capacity(groups.len());
    for (anchor, (kept, n_rejected)) in groups {
        if kept.is_empty() {
            continue;
        }
        let mut d: Vec<f64> = kept.iter().map(|c| c.distance_m).collect();
        let mut s: Vec<f64> = kept.iter().map(|c| c.std_m).collect();
        stats::sort(&mut d);
        stats::sort(&mut s);
        let n = d.len() as f64;
        let (Some(med), Some(med_std)) = (stats::median_sorted(&d), stats::median_sorted(&s))
        else {
            continue;
        };
        let mad = stats::mad(&d, med).unwrap_or(0.0);
        let spread_se = 1.2533 * stats::MAD_TO_SIGMA * mad / n.sqrt();
        let std_m = floor.max(spread_se).max(med_std / n.sqrt());
        out.push(AnchorRange {
            anchor: anchor.to_string(),
            distance_m: med.max(0.0),
            std_m,
            n_used: kept.len(),
            n_rejected,
            bias_unknown: kept.iter().any(|c| !c.bias_calibrated),
        });
    }
    out
}

/// One calibration sample: a measured range with the true distance at that moment.
#[derive(Debug, Clone, PartialEq)]
pub struct BiasSample {
    /// Anchor id.
    pub anchor: String,
    /// Measuring device, if known.
    pub device: Option<String>,
    /// Measured range, m (raw, before any bias correction).
    pub measured_m: f64,
    /// True distance, m.
    pub true_m: f64,
}

/// A robust bias estimate: the median of measured − true.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BiasStat {
    /// median(measured − true), m.
    pub bias_m: f64,
    /// 1.4826·MAD of measured − true, m (the spread left after correction).
    pub spread_m: f64,
    /// Number of samples.
    pub n: usize,
}

/// Bias per anchor (all devices pooled) and per anchor and device.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BiasEstimate {
    /// Anchor id → bias over every device.
    pub per_anchor: BTreeMap<String, BiasStat>,
    /// Anchor id → device id → bias.
    pub per_anchor_device: BTreeMap<String, BTreeMap<String, BiasStat>>,
}

impl BiasEstimate {
    /// Writes the estimates into the anchors (`bias_m`, `bias_by_device_m`), as
    /// `tofu calibrate range-bias` stores them in the site file. Anchors without samples
    /// are left as they were.
    pub fn apply_to(&self, anchors: &mut [Anchor]) {
        for a in anchors {
            if let Some(b) = self.per_anchor.get(&a.id) {
                a.bias_m = Some(b.bias_m);
            }
            if let Some(per_dev) = self.per_anchor_device.get(&a.id) {
                for (dev, b) in per_dev {
                    a.bias_by_device_m.insert(dev.clone(), b.bias_m);
                }
            }
        }
    }
}

/// Robust (median) range bias per anchor and per (anchor, device) from calibration
/// samples. Samples with non-finite values are ignored; groups with fewer than
/// `min_samples` samples (at least 1) are left out.
pub fn estimate_biases(samples: &[BiasSample], min_samples: usize) -> BiasEstimate {
    let mut by_anchor: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let mut by_dev: BTreeMap<(&str, &str), Vec<f64>> = BTreeMap::new();
    for s in samples {
        let e = s.measured_m - s.true_m;
        if !e.is_finite() {
            continue;
        }
        by_anchor.entry(&s.anchor).or_default().push(e);
        if let Some(d) = &s.device {
            by_dev.entry((&s.anchor, d)).or_default().push(e);
        }
    }
    let min = min_samples.max(1);
    let stat = |mut v: Vec<f64>| -> Option<BiasStat> {
        if v.len() < min {
            return None;
        }
        stats::sort(&mut v);
        let med = stats::median_sorted(&v)?;
        let mad = stats::mad(&v, med)?;
        Some(BiasStat {
            bias_m: med,
            spread_m: stats::MAD_TO_SIGMA * mad,
            n: v.len(),
        })
    };
    let mut out = BiasEstimate::default();
    for (a, v) in by_anchor {
        if let Some(s) = stat(v) {
            out.per_anchor.insert(a.to_string(), s);
        }
    }
    for ((a, d), v) in by_dev {
        if let Some(s) = stat(v) {
            out.per_anchor_device
                .entry(a.to_string())
                .or_default()
                .insert(d.to_string(), s);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn anchor(id: &str) -> Anchor {
        Anchor {
            id: id.into(),
            x: 0.0,
            y: 0.0,
            z: 0.0,
            bias_m: Some(1.0),
            bias_by_device_m: [("M2".to_string(), 3.0)].into_iter().collect(),
        }
    }

    fn meas(a: &str, d: f64, s: f64, dev: Option<&str>) -> RangeMeasurement {
        RangeMeasurement {
            anchor: a.into(),
            distance_m: d,
            std_m: s,
            device: dev.map(str::to_string),
        }
    }

    #[test]
    fn bias_is_subtracted_per_device_and_std_floored() {
        let cfg = RangeFilterConfig::default();
        let a = anchor("AP1");
        let c = correct_range(&meas("AP1", 5.0, 0.0, Some("M2")), &a, &cfg).unwrap();
        assert_eq!((c.distance_m, c.std_m), (2.0, 0.3));
        let c = correct_range(&meas("AP1", 5.0, 0.5, Some("M1")), &a, &cfg).unwrap();
        assert_eq!((c.distance_m, c.std_m), (4.0, 0.5));
        assert_eq!(
            correct_range(&meas("AP1", f64::NAN, 0.5, None), &a, &cfg),
            Err(RangeRejection::NonFinite)
        );
        assert_eq!(
            correct_range(&meas("AP1", -20.0, 0.5, None), &a, &cfg),
            Err(RangeRejection::OutOfRange)
        );
        assert_eq!(
            correct_range(&meas("AP1", 5000.0, 0.5, None), &a, &cfg),
            Err(RangeRejection::OutOfRange)
        );
    }

    #[test]
    fn ranges_without_a_calibrated_bias_say_so() {
        let cfg = RangeFilterConfig::default();
        let calibrated = anchor("AP1");
        let per_device_only = Anchor {
            bias_m: None,
            ..anchor("AP2")
        };
        let bare = Anchor {
            bias_m: None,
            bias_by_device_m: Default::default(),
            ..anchor("AP3")
        };
        let anchors = [calibrated, per_device_only, bare];
        let unknown = |ms: &[RangeMeasurement]| -> Vec<bool> {
            ranges_from_measurements(ms, &anchors, &cfg)
                .iter()
                .map(|r| r.bias_unknown)
                .collect()
        };
        assert_eq!(
            unknown(&[
                meas("AP1", 5.0, 0.1, Some("M7")),
                meas("AP2", 5.0, 0.1, Some("M2")),
                meas("AP3", 5.0, 0.1, Some("M2")),
            ]),
            [false, false, true]
        );
        // AP2 knows M2 only: a window with one M1 range has an unknown part.
        assert_eq!(
            unknown(&[
                meas("AP2", 5.0, 0.1, Some("M2")),
                meas("AP2", 5.0, 0.1, Some("M1")),
            ]),
            [true]
        );
        assert_eq!(unknown(&[meas("AP2", 5.0, 0.1, None)]), [true]);
    }

    #[test]
    fn window_combines_with_median_and_mad() {
        let cfg = RangeFilterConfig::default();
        let anchors = [anchor("AP1"), anchor("AP2")];
        let ms = vec![
            meas("AP1", 6.0, 0.1, None),
            meas("AP1", 7.0, 0.1, None),
            meas("AP1", 8.0, 0.1, None),
            meas("AP1", 40.0, 0.1, None), // wild but in the gate: the median ignores it
            meas("AP1", 9.0, 0.1, None),
            meas("AP1", f64::INFINITY, 0.1, None),
            meas("AP2", 3.0, 0.0, Some("M2")),
            meas("AP9", 3.0, 0.0, None), // unknown anchor
        ];
        let r = ranges_from_measurements(&ms, &anchors, &cfg);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].anchor, "AP1");
        // Corrected: 5, 6, 7, 8, 39 → median 7, MAD 1.
        assert_eq!(r[0].distance_m, 7.0);
        let expect = (1.2533 * stats::MAD_TO_SIGMA / 5f64.sqrt()).max(0.3);
        assert!((r[0].std_m - expect).abs() < 1e-12);
        assert_eq!((r[0].n_used, r[0].n_rejected), (5, 1));
        // AP2: 3 − 3 = 0, one sample: std = floor.
        assert_eq!((r[1].distance_m, r[1].std_m), (0.0, 0.3));
    }

    #[test]
    fn biases_are_medians_and_apply_to_site() {
        let mut samples = Vec::new();
        for (i, e) in [1.0, 1.2, 0.8, 15.0, 1.1].iter().enumerate() {
            samples.push(BiasSample {
                anchor: "AP1".into(),
                device: Some(if i % 2 == 0 { "M1" } else { "M2" }.into()),
                measured_m: 5.0 + e,
                true_m: 5.0,
            });
        }
        samples.push(BiasSample {
            anchor: "AP1".into(),
            device: None,
            measured_m: f64::NAN,
            true_m: 1.0,
        });
        let est = estimate_biases(&samples, 1);
        let b = est.per_anchor["AP1"];
        assert!((b.bias_m - 1.1).abs() < 1e-12 && b.n == 5, "{b:?}");
        // M1: 1.0, 0.8, 1.1 → 1.0; M2: 1.2, 15.0 → 8.1.
        assert!((est.per_anchor_device["AP1"]["M1"].bias_m - 1.0).abs() < 1e-12);
        assert!((est.per_anchor_device["AP1"]["M2"].bias_m - 8.1).abs() < 1e-12);
        assert!(!estimate_biases(&samples, 3).per_anchor_device["AP1"].contains_key("M2"));
        let mut anchors = vec![anchor("AP1"), anchor("AP2")];
        est.apply_to(&mut anchors);
        assert!((anchors[0].bias_for(Some("M1")) - 1.0).abs() < 1e-12);
        assert!((anchors[0].bias_for(None) - 1.1).abs() < 1e-12);
        assert_eq!(anchors[1], anchor("AP2"));
    }
}
