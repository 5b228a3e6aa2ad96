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

/// Above this slope standard error the line is not trusted and a scale of the default
/// profile is fitted instead, m/(step/s) (≈ 20 % of the thesis slope 0.5254).
pub const MAX_SLOPE_SE: f64 = 0.1;

/// Below this spread of cadence between segments the line is not fitted either, steps/s
/// (weighted standard deviation of the segments' mean step frequencies). With every
/// segment at one cadence the slope is only the noise's: on a noiseless walk its standard
/// error can still look small, yet a slope of 4 m/(step/s) came out of three GPS windows at
/// 1.8 steps/s. A scale of the default profile is fitted instead, which is what such walks
/// determine: the stride at that cadence.
pub const MIN_CADENCE_SPREAD_HZ: f64 = 0.1;

/// Which model a gait fit used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GaitModel {
    /// Slope and intercept both fitted.
    Linear,
    /// The default profile scaled (walks at too narrow a range of cadences for a line).
    Scale,
}

/// Result of a gait fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitFit {
    /// The fitted profile.
    pub params: GaitParams,
    /// Which model was fitted.
    pub model: GaitModel,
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
    // Normal-equation sums: Σw F², Σw F n, Σw n², Σw F D, Σw n D, Σw D², Σw, count;
    // and Σw m, Σw m² of each segment's mean cadence m = F/n, for its spread.
    sff: f64,
    sfn: f64,
    snn: f64,
    sfd: f64,
    snd: f64,
    sdd: f64,
    sw: f64,
    sm: f64,
    smm: f64,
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
        self.sm += w * f / n;
        self.smm += w * (f / n) * (f / n);
        self.segments += 1;
        self.steps += seg.step_freqs_hz.len();
        true
    }

    /// Segments added so far.
    pub fn segments(&self) -> usize {
        self.segments
    }

    /// Weighted standard deviation of the segments' mean cadences, steps/s.
    pub fn cadence_spread_hz(&self) -> f64 {
        if self.sw <= 0.0 {
            return 0.0;
        }
        let mean = self.sm / self.sw;
        (self.smm / self.sw - mean * mean).max(0.0).sqrt()
    }

    /// Solves the normal equations. The two-parameter line needs walks at several
    /// cadences: when the data leave the slope undetermined (fewer than 3 segments, a
    /// cadence spread below [`MIN_CADENCE_SPREAD_HZ`], a singular system, or a slope
    /// standard error above [`MAX_SLOPE_SE`]) only a stride scale is identifiable, and the
    /// default profile's shape is kept and scaled ([`GaitModel::Scale`]).
    pub fn fit(&self) -> Result<GaitFit, CoreError> {
        if self.segments == 0 {
            return Err(CoreError::NotEnoughData(
                "gait fit needs at least one walk segment with steps and a known distance".into(),
            ));
        }
        if self.cadence_spread_hz() >= MIN_CADENCE_SPREAD_HZ {
            if let Some(fit) = self.fit_linear().filter(|f| f.slope_se <= MAX_SLOPE_SE) {
                return Ok(fit);
            }
        }
        self.fit_scale()
    }

    /// Weighted residual sum of squares Σw(D − aF − bn)², expanded on the sums.
    fn rss(&self, a: f64, b: f64) -> f64 {
        (self.sdd - 2.0 * a * self.sfd - 2.0 * b * self.snd
            + a * a * self.sff
            + 2.0 * a * b * self.sfn
            + b * b * self.snn)
            .max(0.0)
    }

    /// Full line: [sff sfn; sfn snn]·[a b]ᵀ = [sfd snd]ᵀ; Cov(a, b) = σ²·(AᵀWA)⁻¹.
    fn fit_linear(&self) -> Option<GaitFit> {
        let det = self.sff * self.snn - self.sfn * self.sfn;
        if !(det > 1e-9 * self.sff * self.snn) || self.segments < 3 {
            return None;
        }
        let a = (self.sfd * self.snn - self.sfn * self.snd) / det;
        let b = (self.sff * self.snd - self.sfn * self.sfd) / det;
        let rss = self.rss(a, b);
        let sigma2 = rss / (self.segments as f64 - 2.0).max(1.0);
        let (slope_se, intercept_se) = (
            (sigma2 * self.snn / det).sqrt(),
            (sigma2 * self.sff / det).sqrt(),
        );
        (a.is_finite() && b.is_finite() && slope_se.is_finite()).then(|| GaitFit {
            params: GaitParams {
                slope: a,
                intercept: b,
            },
            model: GaitModel::Linear,
            residual_rms_m: (rss / self.sw).sqrt(),
            slope_se,
            intercept_se,
            segments: self.segments,
            steps: self.steps,
        })
    }

    /// Scale k of the default profile: D ≈ k·(a₀·F + b₀·n), least squares in k.
    fn fit_scale(&self) -> Result<GaitFit, CoreError> {
        let d0 = GaitParams::default();
        let num = d0.slope * self.sfd + d0.intercept * self.snd;
        let den = d0.slope * d0.slope * self.sff
            + 2.0 * d0.slope * d0.intercept * self.sfn
            + d0.intercept * d0.intercept * self.snn;
        if !(den > 0.0) {
            return Err(CoreError::NotEnoughData(
                "gait segments carry no steps".into(),
            ));
        }
        let k = num / den;
        let (a, b) = (k * d0.slope, k * d0.intercept);
        let rss = self.rss(a, b);
        let sigma2 = rss / (self.segments as f64 - 1.0).max(1.0);
        // Var(k) = σ²/den; the slope and intercept inherit it through k.
        let k_se = (sigma2 / den).sqrt();
        if !(a.is_finite() && b.is_finite()) {
            return Err(CoreError::NotEnoughData("gait fit is singular".into()));
        }
        Ok(GaitFit {
            params: GaitParams {
                slope: a,
                intercept: b,
            },
            model: GaitModel::Scale,
            residual_rms_m: (rss / self.sw).sqrt(),
            slope_se: k_se * d0.slope,
            intercept_se: k_se * d0.intercept.abs(),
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

    /// Segments at two cadences 0.01 steps/s apart whose strides differ by 2 cm (0.5 m of
    /// GPS noise over a 20 m window) lie exactly on a line of slope 2 m/(step/s): zero
    /// residual, zero slope standard error, and a profile that is nonsense at any other
    /// cadence. The fit must scale the default profile instead and get the stride at the
    /// walked cadence.
    #[test]
    fn one_cadence_scales_the_default_however_small_the_residual() {
        let mut cal = GaitCalibrator::new();
        for j in 0..4 {
            let (f, stride_m) = (1.80 + 0.01 * (j % 2) as f64, 0.74 + 0.02 * (j % 2) as f64);
            assert!(cal.add(&GaitSegment {
                distance_m: 25.0 * stride_m,
                step_freqs_hz: vec![f; 25],
                weight: 1.0
            }));
        }
        assert!(cal.cadence_spread_hz() < MIN_CADENCE_SPREAD_HZ);
        let line = cal.fit_linear().unwrap();
        assert!(
            (line.params.slope - 2.0).abs() < 1e-6 && line.slope_se < 1e-6,
            "{line:?}"
        );
        let fit = cal.fit().unwrap();
        assert_eq!(fit.model, GaitModel::Scale, "{fit:?}");
        let rel = fit.params.stride_m(1.805) / 0.75 - 1.0;
        assert!(rel.abs() < 0.01, "{rel} {fit:?}");
        // The slope keeps the default profile's shape, scaled.
        let d0 = GaitParams::default();
        assert!((fit.params.slope / fit.params.intercept - d0.slope / d0.intercept).abs() < 1e-9);
    }
}
