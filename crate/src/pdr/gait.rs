//! Gait profile: stride length from step frequency (thesis §3, eq. 3.1-3.3), and its
//! least-squares calibration from walks with known distance.

use crate::error::CoreError;
use crate::site::GaitParams;

/// Speeds below this are a stop, m/s (thesis §4.3).
pub const STOP_SPEED_MPS: f64 = 0.5;

/// Step frequencies are clamped into this range before the profile is applied, steps/s.
/// Human walking and running cadence lies inside it; outside it the linear model is
/// an extrapolation.
pub const FREQ_RANGE_HZ: (f64, f64) = (0.5, 3.5);

impl GaitParams {
    /// Step size, m: slope·f + intercept, clamped at ≥ 0 (thesis eq. 3.3).
    pub fn stride_m(&self, freq_hz: f64) -> f64 {
        let f = freq_hz.clamp(FREQ_RANGE_HZ.0, FREQ_RANGE_HZ.1);
        (self.slope * f + self.intercept).max(0.0)
    }

    /// Walking speed, m/s: stride · f (thesis eq. 3.2).
    pub fn speed_mps(&self, freq_hz: f64) -> f64 {
        self.stride_m(freq_hz) * freq_hz.clamp(FREQ_RANGE_HZ.0, FREQ_RANGE_HZ.1)
    }
}

/// One calibration segment: a stretch of walk with a known length and the steps in it.
#[derive(Debug, Clone, PartialEq)]
pub struct GaitSegment {
    /// Known distance walked, m (truth path or GPS displacement).
    pub distance_m: f64,
    /// Step frequency of every step in the segment, steps/s.
    pub step_freqs_hz: Vec<f64>,
    /// Weight of the segment in the fit (1/σ² of its distance, 1/m²).
    pub weight: f64,
}

/// Result of a gait fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitFit {
    /// The fitted profile.
    pub params: GaitParams,
    /// Weighted RMS residual of segment distances, m.
    pub residual_rms_m: f64,
    /// Standard error of the slope, m/(step/s).
    pub slope_se: f64,
    /// Standard error of the intercept, m.
    pub intercept_se: f64,
    /// Segments used.
    pub segments: usize,
    /// Steps used.
    pub steps: usize,
}

/// Accumulates the normal equations of the gait fit, so calibration is cumulative:
/// segments from several walks (and sessions) add up.
///
/// Model: the distance of segment j is D_j = Σ_i (a·f_i + b) = a·Σf_i + b·n_j, linear in
/// (a, b); weighted least squares minimises Σ w_j (D_j − a·F_j − b·n_j)².
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GaitCalibrator {
    // Normal-equation sums: Σw F², Σw F n, Σw n², Σw F D, Σw n D, Σw D², Σw, count.
    sff: f64,
    sfn: f64,
    snn: f64,
    sfd: f64,
    snd: f64,
    sdd: f64,
    sw: f64,
    segments: usize,
    steps: usize,
}

impl GaitCalibrator {
    /// An empty calibrator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one segment. Segments with no steps, a non-finite distance or weight are skipped
    /// (returns false).
    pub fn add(&mut self, seg: &GaitSegment) -> bool {
        let n = seg.step_freqs_hz.len() as f64;
        if seg.step_freqs_hz.is_empty()
            || !seg.distance_m.is_finite()
            || seg.distance_m < 0.0
            || !seg.weight.is_finite()
            || seg.weight <= 0.0
        {
            return false;
        }
        let f: f64 = seg
            .step_freqs_hz
            .iter()
            .map(|f| f.clamp(FREQ_RANGE_HZ.0, FREQ_RANGE_HZ.1))
            .sum();
        let (w, d) = (seg.weight, seg.distance_m);
        self.sff += w * f * f;
        self.sfn += w * f * n;
        self.snn += w * n * n;
        self.sfd += w * f * d;
        self.snd += w * n * d;
        self.sdd += w * d * d;
        self.sw += w;
        self.segments += 1;
        self.steps += seg.step_freqs_hz.len();
        true
    }

    /// Segments added so far.
    pub fn segments(&self) -> usize {
        self.segments
    }

    /// Solves the normal equations. With one segment (or all at one cadence) only a
    /// stride scale is identifiable: the default profile's shape is then kept and scaled.
    pub fn fit(&self) -> Result<GaitFit, CoreError> {
        if self.segments == 0 {
            return Err(CoreError::NotEnoughData(
                "gait fit needs at least one walk segment with steps and a known distance".into(),
            ));
        }
        // [sff sfn; sfn snn] [a b]^T = [sfd snd]^T
        let det = self.sff * self.snn - self.sfn * self.sfn;
        let cond_ok = det > 1e-9 * self.sff * self.snn && self.segments >= 3;
        let (a, b, dof_params) = if cond_ok {
            let a = (self.sfd * self.snn - self.sfn * self.snd) / det;
            let b = (self.sff * self.snd - self.sfn * self.sfd) / det;
            (a, b, 2.0)
        } else {
            // Scale k of the default profile: D ≈ k·(a0·F + b0·n).
            let d0 = GaitParams::default();
            let num = d0.slope * self.sfd + d0.intercept * self.snd;
            let den = d0.slope * d0.slope * self.sff
                + 2.0 * d0.slope * d0.intercept * self.sfn
                + d0.intercept * d0.intercept * self.snn;
            if den <= 0.0 {
                return Err(CoreError::NotEnoughData(
                    "gait segments carry no steps".into(),
                ));
            }
            let k = num / den;
            (k * d0.slope, k * d0.intercept, 1.0)
        };
        // Weighted residual sum of squares: Σw(D − aF − bn)² expanded on the sums.
        let rss = (self.sdd - 2.0 * a * self.sfd - 2.0 * b * self.snd
            + a * a * self.sff
            + 2.0 * a * b * self.sfn
            + b * b * self.snn)
            .max(0.0);
        let dof = (self.segments as f64 - dof_params).max(1.0);
        let sigma2 = rss / dof;
        let (slope_se, intercept_se) = if cond_ok {
            // Cov(a, b) = σ² (AᵀWA)⁻¹
            (
                (sigma2 * self.snn / det).sqrt(),
                (sigma2 * self.sff / det).sqrt(),
            )
        } else {
            (f64::NAN, f64::NAN)
        };
        let residual_rms_m = (rss / self.sw).sqrt();
        if !(a.is_finite() && b.is_finite()) {
            return Err(CoreError::NotEnoughData("gait fit is singular".into()));
        }
        Ok(GaitFit {
            params: GaitParams {
                slope: a,
                intercept: b,
            },
            residual_rms_m,
            slope_se: if slope_se.is_finite() {
                slope_se
            } else {
                f64::INFINITY
            },
            intercept_se: if intercept_se.is_finite() {
                intercept_se
            } else {
                f64::INFINITY
            },
            segments: self.segments,
            steps: self.steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_profile_matches_thesis() {
        let g = GaitParams::default();
        // 0.5254·2 − 0.0967 = 0.9541 m at 2 steps/s (eq. 3.3).
        assert!((g.stride_m(2.0) - 0.9541).abs() < 1e-12);
        assert!((g.speed_mps(2.0) - 1.9082).abs() < 1e-12);
        assert!(g.stride_m(0.0) >= 0.0);
    }

    #[test]
    fn recovers_a_known_profile() {
        let truth = GaitParams {
            slope: 0.42,
            intercept: 0.05,
        };
        let mut cal = GaitCalibrator::new();
        for j in 0..6 {
            let f = 1.4 + 0.15 * j as f64;
            let freqs = vec![f; 30 + j];
            let d: f64 = freqs.iter().map(|&f| truth.stride_m(f)).sum();
            assert!(cal.add(&GaitSegment {
                distance_m: d,
                step_freqs_hz: freqs,
                weight: 1.0
            }));
        }
        let fit = cal.fit().unwrap();
        assert!((fit.params.slope - 0.42).abs() < 1e-9, "{fit:?}");
        assert!((fit.params.intercept - 0.05).abs() < 1e-9);
        assert!(fit.residual_rms_m < 1e-6);
    }

    #[test]
    fn one_segment_scales_the_default() {
        let mut cal = GaitCalibrator::new();
        let freqs = vec![1.8; 20];
        let d0: f64 = freqs
            .iter()
            .map(|&f| GaitParams::default().stride_m(f))
            .sum();
        cal.add(&GaitSegment {
            distance_m: 0.8 * d0,
            step_freqs_hz: freqs,
            weight: 1.0,
        });
        let fit = cal.fit().unwrap();
        assert!(
            (fit.params.stride_m(1.8) - 0.8 * GaitParams::default().stride_m(1.8)).abs() < 1e-9
        );
        assert!(GaitCalibrator::new().fit().is_err());
    }
}
