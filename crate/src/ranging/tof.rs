//! Raw ToF echoes → one range per anchor with a standard deviation (thesis §1.2, §5.2).
//!
//! Per anchor and ranging window (one cycle ≈ 0.8 s, ~10 echoes per PHY rate, 4 rates):
//! 1. each echo is converted to cycles above its rate's zero-distance reference,
//!    x = ToF − ref0(rate) (Table 1.1); echoes with an unknown rate or non-finite cycles are
//!    dropped and counted;
//! 2. a gross gate drops echoes whose distance x·c/(2·f_clk) is absurd (below
//!    `min_distance_m` or above `max_distance_m`; the thesis saw 6 km "distances");
//! 3. outlier rejection on the pooled window ([`OutlierRejection`]);
//! 4. an estimator ([`TofEstimator`]) picks one value x̂ from the kept echoes, and
//!    d = x̂·c/(2·f_clk) (eq. 1.4).
//!
//! ## Which estimator (measured, not assumed)
//! `tof_sim` (a seeded test beside this module) simulates windows of 4 rates × 10 integer
//! echoes at 1–30 m: jitter σ = 2 cycles, multipath excess on 30% of echoes (exponential,
//! mean 1.2·(1 + d/15 m) cycles), 0.3% huge outliers uniform over ref0 ± 3000 cycles.
//! The (estimator, rejection) pair was picked on seed 1; the figures below are the hold-out
//! seed 2, 4000 windows, with the default MAD k = 5 rejection; metres
//! (`cargo test -p tofu-core --lib tof_sim -- --nocapture` prints all tables):
//!
//! | estimator                  | bias m | RMSE m | RMSE 20–30 m | z-RMS |
//! |----------------------------|-------:|-------:|-------------:|------:|
//! | median                     | +0.81  | 1.21   | 1.32         | 2.02  |
//! | percentile model (eq. 1.5) | +0.74  | 2.93   | 4.26         | 4.03  |
//! | percentile 0.40            | −0.14  | 0.88   | 0.88         | 1.48  |
//! | mean                       | +1.12  | 1.37   | 1.67         | 1.91  |
//! | trimmed mean 20%/20%       | +0.86  | 1.11   | 1.26         | 1.70  |
//! | **trimmed mean 10%/30%**   | −0.27  | 0.73   | 0.71         | 1.19  |
//! | trimmed mean 15%/35%       | −0.23  | 0.72   | 0.71         | 1.18  |
//!
//! The eq. 1.5 model, read as "take the p-th percentile, p from the window median in cycles
//! above ref0", picks high percentiles at long range (p ≈ 0.84 at 30 m) and low ones at
//! short range: its bias runs from −2.1 m (1–10 m) to +3.8 m (20–30 m), the worst here; it
//! is kept only for comparison. Multipath only ever delays an echo, so an estimator that
//! trims more of the late side wins: the 10%/30% trimmed mean is the default (15%/35% is
//! equal within noise; 10%/30% won on the tuning seed). Rejection, default estimator,
//! hold-out RMSE: none 0.715 m, MAD k = 5 0.727 m, MAD k = 3.5 0.751 m, Thompson tau
//! α = 0.001 0.737 m, Thompson tau α = 0.05 (thesis §5.2.2) 0.858 m: the thesis's test
//! trims genuine multipath tails and shrinks the spread, making the std dishonest
//! (z-RMS 1.59). MAD k = 5 is the default: 1.6% worse than none on this model, but it guards
//! short windows, where a 10% trim drops nothing, against an in-gate wild echo.
//! These choices fit this noise model; re-check them on real echoes when there are some.

//! ## The reported std
//! std_m = max(floor, SE·c/(2·f_clk)), SE the distribution-free standard error of the
//! estimator computed from the kept echoes (order-statistic interval for quantiles,
//! winsorised variance for trimmed means, s/√n for the mean). "z-RMS" above is the RMS of
//! error/std_m: 1 means an honest std; 1.19 for the default (its −0.27 m bias is not in
//! the std).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::stats;
use super::AnchorRange;
use crate::site::{PercentileModel, TofCalibration};
use crate::trace::TofEcho;

/// How one window of echoes (cycles above ref0) becomes one value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TofEstimator {
    /// The window median.
    Median,
    /// The thesis's multipath percentile filter (eq. 1.5): the p-th percentile with
    /// p = clamp((m − intercept)/slope, 0, 1), m the window median in cycles above ref0.
    PercentileModel,
    /// A fixed quantile `q` ∈ [0, 1] of the window.
    Percentile {
        /// Quantile, 0..1.
        q: f64,
    },
    /// The arithmetic mean of the kept echoes.
    Mean,
    /// The mean after dropping the fraction `low` of the smallest and `high` of the
    /// largest echoes (asymmetric, since multipath only delays echoes).
    TrimmedMean {
        /// Fraction dropped at the low end, 0..0.45.
        low: f64,
        /// Fraction dropped at the high end, 0..0.45.
        high: f64,
    },
}

/// How outliers are removed from a window after the gross gate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum OutlierRejection {
    /// Keep everything that passed the gross gate.
    None,
    /// Iterated modified Thompson tau (thesis §5.2.2): while the echo farthest from the
    /// mean lies more than τ·s away, drop it; τ = t·(n−1)/(√n·√(n−2+t²)),
    /// t = t_{α/2}(n−2).
    ThompsonTau {
        /// Two-sided significance level, e.g. 0.05.
        alpha: f64,
    },
    /// Keep |x − median| ≤ k·1.4826·MAD (one pass).
    Mad {
        /// Gate in robust standard deviations, e.g. 3.5.
        k: f64,
    },
}

/// Settings of the echo filter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TofFilterConfig {
    /// The estimator applied to the kept echoes.
    pub estimator: TofEstimator,
    /// Outlier rejection after the gross gate.
    pub rejection: OutlierRejection,
    /// Echoes giving a distance below this are gross outliers, m (negative: jitter of a
    /// 2-cycle σ puts single echoes a few metres below zero at short range).
    pub min_distance_m: f64,
    /// Echoes giving a distance above this are gross outliers, m.
    pub max_distance_m: f64,
    /// Lower bound on the reported std, m: jitter is correlated within a window and
    /// multipath biases, so n echoes are worth less than √n.
    pub std_floor_m: f64,
    /// Fewer kept echoes than this give no range for that anchor.
    pub min_echoes: usize,
}

impl Default for TofFilterConfig {
    fn default() -> Self {
        Self {
            // Chosen by the simulation in the module doc.
            estimator: TofEstimator::TrimmedMean {
                low: 0.10,
                high: 0.30,
            },
            rejection: OutlierRejection::Mad { k: 5.0 },
            // 8 cycles ≈ 13.6 m of 2-cycle jitter would be 4σ below zero at 0 m; -10 m keeps
            // genuine short-range echoes.
            min_distance_m: -10.0,
            // A Wi-Fi anchor indoors does not range beyond 200 m.
            max_distance_m: 200.0,
            std_floor_m: 0.3,
            min_echoes: 3,
        }
    }
}

/// Counts of what a call to [`ranges_from_echoes_detailed`] dropped, over all anchors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TofStats {
    /// Echoes whose cycles were NaN or infinite.
    pub non_finite: usize,
    /// Echoes whose PHY rate has no ref0 in the site calibration.
    pub unknown_rate: usize,
    /// Echoes outside [min_distance_m, max_distance_m].
    pub gross_outliers: usize,
    /// Echoes removed by the outlier rejection.
    pub outliers: usize,
    /// Anchors that had echoes but fewer than `min_echoes` kept, so no range.
    pub anchors_without_range: usize,
}

/// d = (ToF − ref0(rate))·c/(2·f_clk) (thesis eq. 1.4), m; `None` for an unknown rate or
/// non-finite cycles.
pub fn echo_distance_m(echo: &TofEcho, cal: &TofCalibration) -> Option<f64> {
    let ref0 = cal.ref0_for(echo.rate_mbps)?;
    let x = echo.cycles - ref0;
    x.is_finite().then(|| x * cal.metres_per_cycle())
}

/// One range per anchor (sorted by anchor id) from the echoes of one ranging window.
pub fn ranges_from_echoes(
    echoes: &[TofEcho],
    cal: &TofCalibration,
    cfg: &TofFilterConfig,
) -> Vec<AnchorRange> {
    ranges_from_echoes_detailed(echoes, cal, cfg).0
}

/// As [`ranges_from_echoes`], with counts of what was dropped.
pub fn ranges_from_echoes_detailed(
    echoes: &[TofEcho],
    cal: &TofCalibration,
    cfg: &TofFilterConfig,
) -> (Vec<AnchorRange>, TofStats) {
    let mut stats = TofStats::default();
    let mpc = cal.metres_per_cycle();
    let mpc_ok = mpc.is_finite() && mpc > 0.0;
    // Per anchor: kept cycles above ref0, and the number dropped so far.
    let mut windows: BTreeMap<&str, (Vec<f64>, usize)> = BTreeMap::new();
    // Cache the ref0 lookups (they format a key string).
    let mut ref0_cache: Vec<(u64, Option<f64>)> = Vec::with_capacity(4);
    for e in echoes {
        // One cycle holds ~40 echoes per anchor (4 rates × 10).
        let w = windows
            .entry(e.anchor.as_str())
            .or_insert_with(|| (Vec::with_capacity(48), 0));
        if !e.cycles.is_finite() || !e.rate_mbps.is_finite() || !mpc_ok {
            stats.non_finite += 1;
            w.1 += 1;
            continue;
        }
        let bits = e.rate_mbps.to_bits();
        let ref0 = match ref0_cache.iter().find(|(b, _)| *b == bits) {
            Some((_, r)) => *r,
            None => {
                let r = cal.ref0_for(e.rate_mbps).filter(|r| r.is_finite());
                ref0_cache.push((bits, r));
                r
            }
        };
        let Some(ref0) = ref0 else {
            stats.unknown_rate += 1;
            w.1 += 1;
            continue;
        };
        let x = e.cycles - ref0;
        let d = x * mpc;
        if !(d >= cfg.min_distance_m && d <= cfg.max_distance_m) {
            stats.gross_outliers += 1;
            w.1 += 1;
            continue;
        }
        w.0.push(x);
    }
    let mut out = Vec::with_capacity(windows.len());
    for (anchor, (mut xs, dropped)) in windows {
        let before = xs.len();
        let est = estimate_window(&mut xs, &cal.percentile_model, cfg);
        stats.outliers += before - xs.len();
        let n_rejected = dropped + before - xs.len();
        match est {
            Some((x_hat, std_cycles)) if xs.len() >= cfg.min_echoes.max(1) => {
                let std_m = (std_cycles * mpc).max(cfg.std_floor_m);
                let distance_m = (x_hat * mpc).max(0.0);
                if distance_m.is_finite() && std_m.is_finite() {
                    out.push(AnchorRange {
                        anchor: anchor.to_string(),
                        distance_m,
                        std_m,
                        n_used: xs.len(),
                        n_rejected,
                        bias_unknown: false,
                    });
                    continue;
                }
                stats.anchors_without_range += 1;
            }
            _ => stats.anchors_without_range += 1,
        }
    }
    (out, stats)
}

/// Rejects outliers from `xs` in place (cycles above ref0; on return `xs` holds the kept
/// echoes, sorted) and returns (estimate, std of the estimate), both in cycles.
/// `None` when nothing is left.
pub fn estimate_window(
    xs: &mut Vec<f64>,
    model: &PercentileModel,
    cfg: &TofFilterConfig,
) -> Option<(f64, f64)> {
    xs.retain(|x| x.is_finite());
    stats::sort(xs);
    reject_outliers(xs, cfg.rejection);
    let n = xs.len();
    if n == 0 {
        return None;
    }
    let quantile = |q: f64| -> Option<(f64, f64)> {
        Some((stats::quantile_sorted(xs, q)?, quantile_std(xs, q)))
    };
    match cfg.estimator {
        TofEstimator::Median => quantile(0.5),
        TofEstimator::PercentileModel => {
            let m = stats::median_sorted(xs)?;
            // Eq. 1.5 inverted: m = intercept + slope·p  ⇒  p = (m − intercept)/slope.
            let p = (m - model.intercept) / model.slope;
            quantile(if p.is_finite() {
                p.clamp(0.0, 1.0)
            } else {
                0.5
            })
        }
        TofEstimator::Percentile { q } => quantile(if q.is_finite() { q } else { 0.5 }),
        TofEstimator::Mean => {
            let (m, s) = stats::mean_std(xs).unwrap_or((xs[0], 0.0));
            Some((m, s / (n as f64).sqrt()))
        }
        TofEstimator::TrimmedMean { low, high } => Some(trimmed_mean(xs, low, high)),
    }
}

/// Standard error of the sample q-quantile of ascending `xs`, from the order statistics
/// themselves (distribution-free): the ranks n·q ± √(n·q·(1−q)) bound a ≈ ±1σ binomial
/// interval for the quantile, so SE ≈ half the distance between those order statistics
/// (the idea behind the Maritz–Jarrett and Price–Bonett intervals).
fn quantile_std(xs: &[f64], q: f64) -> f64 {
    let n = xs.len();
    if n < 2 {
        return 0.0;
    }
    let q = q.clamp(0.0, 1.0);
    let nf = n as f64;
    let half = (nf * q * (1.0 - q)).sqrt().max(1.0);
    let at = |r: f64| stats::quantile_sorted(xs, (r / nf).clamp(0.0, 1.0)).unwrap_or(0.0);
    0.5 * (at(nf * q + half) - at(nf * q - half))
}

/// Asymmetric trimmed mean of ascending `xs` and its standard error from the winsorised
/// variance, SE = s_w/((1 − low − high)·√n) (Tukey & McLaughlin 1963, two-sided form).
fn trimmed_mean(xs: &[f64], low: f64, high: f64) -> (f64, f64) {
    let n = xs.len();
    let low = if low.is_finite() {
        low.clamp(0.0, 0.45)
    } else {
        0.0
    };
    let high = if high.is_finite() {
        high.clamp(0.0, 0.45)
    } else {
        0.0
    };
    let k_lo = ((low * n as f64).floor() as usize).min(n - 1);
    let k_hi = ((high * n as f64).floor() as usize).min(n - 1 - k_lo);
    let core = &xs[k_lo..n - k_hi];
    let m = core.iter().sum::<f64>() / core.len() as f64;
    let (a, b) = (core[0], core[core.len() - 1]);
    let wins: Vec<f64> = xs.iter().map(|x| x.clamp(a, b)).collect();
    let s_w = stats::mean_std(&wins).map_or(0.0, |(_, s)| s);
    let kept = core.len() as f64 / n as f64;
    (m, s_w / (kept * (n as f64).sqrt()))
}

/// Quantisation floor for the MAD scale, cycles: echoes are whole cycles, so a window can
/// have MAD = 0; uniform rounding noise alone has σ = 1/√12 ≈ 0.29 cycle.
const MAD_SCALE_FLOOR_CYCLES: f64 = 0.5;

/// Removes outliers from ascending `xs` in place, keeping it sorted.
fn reject_outliers(xs: &mut Vec<f64>, how: OutlierRejection) {
    match how {
        OutlierRejection::None => {}
        OutlierRejection::ThompsonTau { alpha } => {
            let alpha = if alpha.is_finite() {
                alpha.clamp(1e-9, 0.5)
            } else {
                0.05
            };
            // Sorted data: the point farthest from the mean is the first or the last.
            let (mut lo, mut hi) = (0usize, xs.len());
            while hi - lo >= 3 {
                let Some((mean, s)) = stats::mean_std(&xs[lo..hi]) else {
                    break;
                };
                if s <= 0.0 {
                    break;
                }
                let n = (hi - lo) as f64;
                let t = stats::t_quantile(1.0 - alpha / 2.0, hi - lo - 2);
                // Modified Thompson tau (thesis §5.2.2).
                let tau = t * (n - 1.0) / (n.sqrt() * (n - 2.0 + t * t).sqrt());
                let d_lo = mean - xs[lo];
                let d_hi = xs[hi - 1] - mean;
                if d_lo.max(d_hi) > tau * s {
                    if d_hi >= d_lo {
                        hi -= 1;
                    } else {
                        lo += 1;
                    }
                } else {
                    break;
                }
            }
            xs.truncate(hi);
            xs.drain(..lo);
        }
        OutlierRejection::Mad { k } => {
            let Some(med) = stats::median_sorted(xs) else {
                return;
            };
            let Some(mad) = stats::mad(xs, med) else {
                return;
            };
            let scale = (stats::MAD_TO_SIGMA * mad).max(MAD_SCALE_FLOOR_CYCLES);
            let k = if k.is_finite() && k > 0.0 { k } else { 3.5 };
            xs.retain(|x| (x - med).abs() <= k * scale);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn echo(anchor: &str, rate: f64, cycles: f64) -> TofEcho {
        TofEcho {
            anchor: anchor.into(),
            rate_mbps: rate,
            cycles,
        }
    }

    #[test]
    fn converts_thesis_example() {
        let cal = TofCalibration::default();
        // Rate 11 Mb/s, ref0 19040 (Table 1.1): (19052 − 19040)·c/(2·88 MHz).
        let d = echo_distance_m(&echo("A1", 11.0, 19052.0), &cal).unwrap();
        assert!((d - 12.0 * 1.703_366_238_636).abs() < 1e-9, "{d}");
        assert!((d - 20.44).abs() < 0.01);
        // 1 Mb/s: ref0 27908.
        let d = echo_distance_m(&echo("A1", 1.0, 27910.0), &cal).unwrap();
        assert!((d - 2.0 * cal.metres_per_cycle()).abs() < 1e-12);
        assert_eq!(echo_distance_m(&echo("A1", 54.0, 27910.0), &cal), None);
        assert_eq!(echo_distance_m(&echo("A1", 11.0, f64::NAN), &cal), None);
    }

    #[test]
    fn constant_window_gives_exact_range_and_floor_std() {
        let cal = TofCalibration::default();
        let mut ev = Vec::new();
        for (rate, r0) in [
            (1.0, 27908.0),
            (2.0, 22994.0),
            (5.5, 19932.0),
            (11.0, 19040.0),
        ] {
            for _ in 0..10 {
                ev.push(echo("A1", rate, r0 + 6.0));
            }
        }
        let cfg = TofFilterConfig::default();
        let r = ranges_from_echoes(&ev, &cal, &cfg);
        assert_eq!(r.len(), 1);
        assert!((r[0].distance_m - 6.0 * cal.metres_per_cycle()).abs() < 1e-9);
        assert_eq!(r[0].std_m, cfg.std_floor_m);
        assert_eq!((r[0].n_used, r[0].n_rejected), (40, 0));
    }

    #[test]
    fn gross_outliers_unknown_rates_and_nan_never_reach_the_estimate() {
        let cal = TofCalibration::default();
        let mut ev: Vec<TofEcho> = [5.0, 6.0, 5.0, 7.0, 6.0, 5.0]
            .iter()
            .map(|x| echo("B", 11.0, 19040.0 + x))
            .collect();
        ev.push(echo("B", 11.0, 19040.0 + 3600.0)); // ≈ 6 km, thesis §5.2
        ev.push(echo("B", 11.0, 19040.0 - 500.0)); // far negative
        ev.push(echo("B", 48.0, 19045.0)); // unknown rate
        ev.push(echo("B", 11.0, f64::INFINITY));
        ev.push(echo("C", 11.0, f64::NAN)); // anchor with nothing usable
        let cfg = TofFilterConfig {
            estimator: TofEstimator::Median,
            ..Default::default()
        };
        let (r, st) = ranges_from_echoes_detailed(&ev, &cal, &cfg);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].anchor, "B");
        assert!((r[0].distance_m - 5.5 * cal.metres_per_cycle()).abs() < 1e-9);
        assert_eq!(r[0].n_used, 6);
        assert_eq!(r[0].n_rejected, 4);
        assert_eq!(st.gross_outliers, 2);
        assert_eq!(st.unknown_rate, 1);
        assert_eq!(st.non_finite, 2);
        assert_eq!(st.anchors_without_range, 1);
    }

    #[test]
    fn thompson_tau_drops_a_gated_but_wrong_echo() {
        let mut xs: Vec<f64> = vec![10.0, 11.0, 9.0, 10.0, 11.0, 10.0, 11.0, 9.0, 10.0, 60.0];
        let cfg = TofFilterConfig {
            estimator: TofEstimator::Mean,
            rejection: OutlierRejection::ThompsonTau { alpha: 0.05 },
            ..Default::default()
        };
        let (m, _) = estimate_window(&mut xs, &PercentileModel::default(), &cfg).unwrap();
        assert_eq!(xs.len(), 9);
        assert!((m - 91.0 / 9.0).abs() < 1e-12, "{m}");
        let mut xs: Vec<f64> = vec![10.0, 11.0, 9.0, 10.0, 11.0, 10.0, 11.0, 9.0, 10.0, 60.0];
        let cfg = TofFilterConfig {
            rejection: OutlierRejection::Mad { k: 3.5 },
            ..cfg
        };
        estimate_window(&mut xs, &PercentileModel::default(), &cfg).unwrap();
        assert_eq!(xs.len(), 9);
    }

    #[test]
    fn percentile_model_follows_eq_1_5() {
        // Median 10 cycles ⇒ p = (10 + 0.341668)/21.384868 = 0.48359...
        let mut xs: Vec<f64> = (0..21).map(|i| i as f64).collect(); // median 10
        let cfg = TofFilterConfig {
            estimator: TofEstimator::PercentileModel,
            rejection: OutlierRejection::None,
            ..Default::default()
        };
        let (x, _) = estimate_window(&mut xs, &PercentileModel::default(), &cfg).unwrap();
        let p = (10.0 + 0.341668) / 21.384868;
        assert!((x - 20.0 * p).abs() < 1e-9, "{x}");
    }

    #[test]
    fn too_few_echoes_give_no_range() {
        let cal = TofCalibration::default();
        let ev = vec![echo("A", 11.0, 19045.0), echo("A", 11.0, 19046.0)];
        let (r, st) = ranges_from_echoes_detailed(&ev, &cal, &TofFilterConfig::default());
        assert!(r.is_empty());
        assert_eq!(st.anchors_without_range, 1);
    }
}

#[cfg(test)]
#[path = "tof_sim.rs"]
mod tof_sim;
