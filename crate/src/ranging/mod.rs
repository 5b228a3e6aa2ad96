//! Wi-Fi ranging: raw ToF echoes to ranges (thesis §1.2), converted RTT/FTM ranges, and
//! multilateration into a fix with a covariance.
//!
//! Pipeline: [`tof::ranges_from_echoes`] (raw echoes) or [`range::ranges_from_measurements`]
//! (converted ranges) give one [`AnchorRange`] per anchor and window; [`multilat::solve_fix`]
//! turns three or more of them into a [`multilat::Fix`].

use serde::{Deserialize, Serialize};

pub mod multilat;
pub mod range;
pub(crate) mod stats;
pub mod tof;

/// One filtered range to one anchor over one ranging window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnchorRange {
    /// Anchor id as in the site file.
    pub anchor: String,
    /// Estimated distance device–anchor, m (≥ 0).
    pub distance_m: f64,
    /// 1-sigma uncertainty of `distance_m`, m (> 0, floored by the filter's config).
    pub std_m: f64,
    /// Measurements that went into the estimate.
    pub n_used: usize,
    /// Measurements of this anchor that were dropped (non-finite, unknown rate, gated,
    /// outliers).
    pub n_rejected: usize,
    /// True when some of the converted ranges had no calibrated bias in the site file
    /// (`bias_m`, `bias_by_device_m`): the filter then estimates this anchor's bias as a
    /// state. Raw ToF ranges are calibrated by the site's ref0 per rate: always false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub bias_unknown: bool,
}
