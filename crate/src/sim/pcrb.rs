//! Posterior Cramér–Rao bound of a simulated run (Tichavský, Muravchik & Nehorai, "Posterior
//! Cramér–Rao bounds for discrete-time nonlinear filtering", IEEE TSP 46(5), 1998).
//!
//! State: the walker's horizontal position, one step per ranging cycle k, random walk
//! (F = I): x_{k+1} = x_k + d_k + w_k, d_k the displacement that dead reckoning knows and
//! w_k ~ N(0, Q_k) what it cannot know. The Fisher information recursion (eq. 21 of the
//! paper for additive Gaussian process noise and F = I) is
//!   J_{k+1} = (Q_k + J_k⁻¹)⁻¹ + Σ_i g_i·g_iᵀ / σ_i²,
//! and √tr(J_k⁻¹) bounds the RMSE of any (unbiased) estimator at cycle k.
//!
//! Choices (all from what the simulator injected, none from a filter's tuning):
//! - Q_k: Σ over the steps completed in cycle k of σ_s²·u·uᵀ + s²·σ_ψ²·n·nᵀ, u along the
//!   step, n across it, σ_s the injected stride noise (fraction × stride), σ_ψ the injected
//!   step-direction noise. The stride's mismatch with the default profile, the hand offset,
//!   the gyro bias and the magnetic disturbance are *systematic* errors that a calibrated
//!   filter could remove, so they are not in Q (the bound is for a calibrated system).
//! - g_i = ∂d_i/∂(x, y): the horizontal projection of the 3D unit vector from anchor i to
//!   the phone at the cycle's middle (norm d_h/d ≤ 1; it is exact for 3D ranges).
//! - σ_i: the range std after filtering (DESIGN.md), the spread of the pipeline's range
//!   under the injected model at that distance, by seeded Monte Carlo (bias about its own
//!   mean removed, as a filter knowing the model would). ToF: `ranging::tof` with its
//!   default filter on a cycle's 4 rates × 10 echoes, the true ref0s. FTM: the median of
//!   the cycle's n ranges, the per-anchor bias taken as calibrated. Anchors that dropped out
//!   of a cycle give none. (This is the information the pipeline keeps, not all the echoes
//!   hold: a review put the echoes' own Fisher information at σ 0.59–0.67 m against the
//!   pipeline's 0.64–0.71 m, so a bound on any estimator of the raw echoes would be up to
//!   8 % lower.)
//! - Prior J_0 = I / (10 m)², a weak start.
//! - A second bound, "no PDR", is for ranging with a motion model but no step information:
//!   Q_k = (|Δp_k|²/2)·I, Δp_k the true displacement over the cycle (its energy spread over
//!   both axes, direction unknown). It is the reference for `tofu replay --mode tof`-like
//!   systems; the first bound is for fused PDR + ranging.
//! - A third bound, "gait unknown", does not grant the calibration: the walker's stride
//!   scale c and the hand heading offset h are random constants, drawn per run, that no
//!   phone knows beforehand. The state is augmented to x = (p, h, c) (Bayesian bound of the
//!   joint state, Van Trees 1968, ch. 2.4; its position block bounds the position), the
//!   priors Gaussians of the variances the simulator draws them with:
//!   - h is uniform in ±A, A = [`HAND_OFFSET_MAX_DEG`]: σ_h = 2A/√12;
//!   - the walker's stride is 1 − U(a, b) of the profile's at both ends of the cadence
//!     range, drawn independently ([`STRIDE_SHORTFALL_RANGE`] = (a, b)); near mid-cadence
//!     the ratio is about the mean of the two, of std (b − a)/√12/√2 (the smallest over the
//!     cadences), so c, relative to the mean ratio 1 − (a + b)/2, has
//!     σ_c = (b − a)/√24 / (1 − (a + b)/2).
//!   - a step of true length l along ψ moves p by l·u(ψ), u = (sin ψ, cos ψ); linearised
//!     at the truth (h = c = 0) the Jacobians are ∂p/∂h = l·(−cos ψ, sin ψ) and
//!     ∂p/∂c = l·u, as in `filter::ekf::Estimate::predict_step` at k = 0. The model is then
//!     linear-Gaussian, and its bound is the covariance recursion P⁻ = F P Fᵀ + Q with a
//!     Joseph-form scalar update per range;
//!   - what it is: exact for Gaussian priors; for the simulator's uniform draws it is the
//!     error of the best *linear* estimator (a nonlinear one could use the bounded support
//!     and do slightly better; a uniform prior breaks the Van Trees regularity conditions,
//!     so no exact Bayesian bound of this form exists for it). The magnetic bends and the
//!     gyro bias are still granted (known), which only lowers the bound.
//! - A fourth bound, "phone heading", takes that grant away too: the phone knows its
//!   heading only from its gyro and its compass, as simulated. The state grows to
//!   (p, h, c, e, β, m_1 … m_N): e the error of the gyro-integrated heading (prior σ 1 rad:
//!   the compass must find it), β the gyro's heading-rate bias (prior σ
//!   [`GYRO_BIAS_STD_RAD_S`], the simulator's draw), m_j the compass bend at step j. Between
//!   steps e drifts by −β·Δt plus the gyro's white noise (σ_g²/fs rad² per s); each step
//!   brings one compass reading of e + m_j (the magnetometer's per-axis noise across the
//!   horizontal field, σ/B_h rad per sample, averaged over the step's samples), and its
//!   displacement is l·(1 + c)·u(ψ + e − h). The bends' prior is their sample covariance over
//!   [`BEND_DRAWS`] fields drawn as the simulator draws them for this walk (bumps along its
//!   path, largest bend 20–30°, `sim::imu::MagField::draw`), read at each step's midpoint:
//!   exact second moments, revisits included, so (as above) it is the error of the best
//!   linear estimator. Still granted: the tilt (accelerometer offset and noise, pitch
//!   wander), the step times, and the bend's variation within a step.

use core::ops::AddAssign;
use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector, Matrix2, Matrix4, RowVector4, Vector2, Vector4};

use super::echoes::{distance_3d, ftm_range, tof_echo};
use super::imu::{MagField, GYRO_BIAS_STD_RAD_S, HAND_OFFSET_MAX_DEG, MAX_BEND_RANGE_DEG};
use super::rng::{streams, SimRng};
use super::scenario::{RangingTruth, TOF_RATES_MBPS};
use super::walk::{TruthStep, WalkerGait, STRIDE_SHORTFALL_RANGE};
use super::Simulation;
use crate::ranging::tof::{ranges_from_echoes, TofFilterConfig};
use crate::site::TofCalibration;
use crate::trace::{EventKind, TofEcho};

/// The bound per cycle and its average.
#[derive(Debug, Clone, PartialEq)]
pub struct PcrbResult {
    /// Cycle length used, s.
    pub cycle_s: f64,
    /// Middle of each cycle, s.
    pub t_s: Vec<f64>,
    /// Bound on the position RMSE at the end of each cycle, √tr(J⁻¹), m.
    pub rmse_bound_m: Vec<f64>,
    /// Anchors that answered in each cycle.
    pub anchors_used: Vec<usize>,
    /// √(mean over the cycles of `rmse_bound_m`²): the bound on an RMSE pooled over them, m.
    pub pooled_rmse_bound_m: f64,
    /// The bound without step information (see the module doc), per cycle, m.
    pub rmse_bound_no_pdr_m: Vec<f64>,
    /// √(mean over the cycles of `rmse_bound_no_pdr_m`²): the bound on an RMSE pooled over them, m.
    pub pooled_rmse_bound_no_pdr_m: f64,
    /// The bound with the stride scale and hand offset unknown (see the module doc), m.
    pub rmse_bound_gait_unknown_m: Vec<f64>,
    /// √(mean over the cycles of `rmse_bound_gait_unknown_m`²): the bound on an RMSE pooled over them, m.
    pub pooled_rmse_bound_gait_unknown_m: f64,
    /// The bound with the phone's heading known only through its gyro and compass as
    /// simulated, on top of the gait unknowns (see the module doc), m; empty for a walk of
    /// more than [`PHONE_BOUND_MAX_STEPS`] steps.
    pub rmse_bound_phone_m: Vec<f64>,
    /// √(mean of `rmse_bound_phone_m`²), m; None when it was not computed.
    pub pooled_rmse_bound_phone_m: Option<f64>,
    /// The same four bounds where a track is scored: at every truth row, from the cycles
    /// that have arrived by then (see [`ScoredBounds`]). The per-cycle figures above are at
    /// each cycle's end with no latency.
    pub scored: ScoredBounds,
}

/// The bounds at the instants `tofu evaluate` scores a track: every truth row from the
/// arrival of the first cycle (its end plus the network delay; the rows before have no
/// estimate and are left unscored, as `evaluate` does). A row at t uses the cycles that have
/// arrived by t, cycle k at (k + 1)·cycle + delay, and the steps until t: the recursion's
/// state after the last arrived cycle, forked and carried on by the steps since. This is the
/// like-for-like bound for an RMSE pooled over truth rows, as the simulator reports it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScoredBounds {
    /// Truth-row times, s.
    pub t_s: Vec<f64>,
    /// Fused with PDR, m.
    pub rmse_bound_m: Vec<f64>,
    /// Ranging without steps, m.
    pub no_pdr_m: Vec<f64>,
    /// Stride scale and hand offset unknown, m.
    pub gait_unknown_m: Vec<f64>,
    /// And the phone's heading from its gyro and compass, m; empty when not computed.
    pub phone_m: Vec<f64>,
    /// √(mean of `rmse_bound_m`²): the bound on the RMSE pooled over the rows, m.
    pub pooled_rmse_bound_m: f64,
    /// The same of `no_pdr_m`, m.
    pub pooled_no_pdr_m: f64,
    /// The same of `gait_unknown_m`, m.
    pub pooled_gait_unknown_m: f64,
    /// The same of `phone_m`, m; None when it was not computed.
    pub pooled_phone_m: Option<f64>,
}

impl ScoredBounds {
    fn push_m2(v: &mut Vec<f64>, cov: M2) {
        v.push((cov[0][0] + cov[1][1]).max(0.0).sqrt());
    }
}

/// Prior standard deviation of the start position per axis, m.
const PRIOR_STD_M: f64 = 10.0;
/// Monte Carlo trials per grid point of the range-std model.
const MC_TRIALS: usize = 400;
/// Distance grid step of the range-std model, m.
const GRID_STEP_M: f64 = 2.0;
/// Largest FTM range count per cycle modelled (more are treated as this many).
const MAX_FTM_N: usize = 6;

type M2 = [[f64; 2]; 2];

fn inv2(m: M2) -> Option<M2> {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    Some([
        [m[1][1] / det, -m[0][1] / det],
        [-m[1][0] / det, m[0][0] / det],
    ])
}

fn add2(a: M2, b: M2) -> M2 {
    [
        [a[0][0] + b[0][0], a[0][1] + b[0][1]],
        [a[1][0] + b[1][0], a[1][1] + b[1][1]],
    ]
}

fn outer(v: [f64; 2], w: f64) -> M2 {
    [
        [w * v[0] * v[0], w * v[0] * v[1]],
        [w * v[1] * v[0], w * v[1] * v[1]],
    ]
}

/// Prior stds of the "gait unknown" bound: (hand heading offset, rad; stride scale, relative).
pub fn gait_unknown_prior_stds() -> (f64, f64) {
    (hand_offset_std_rad(), stride_scale_std())
}

/// Prior std of the hand heading offset, rad: a uniform in ±`HAND_OFFSET_MAX_DEG`.
fn hand_offset_std_rad() -> f64 {
    (2.0 * HAND_OFFSET_MAX_DEG).to_radians() / 12f64.sqrt()
}

/// Prior std of the stride scale, relative: the spread of 1 − U(shortfall) at one end of the
/// cadence range, /√2 for the mean of the two independent ends (mid-cadence), over its mean.
fn stride_scale_std() -> f64 {
    let (a, b) = STRIDE_SHORTFALL_RANGE;
    (b - a) / 12f64.sqrt() / 2f64.sqrt() / (1.0 - 0.5 * (a + b))
}

/// What dead reckoning cannot know of one true step (module doc, Q_k): its unit direction
/// u = (sin ψ, cos ψ), the variance along u (stride noise) and across it (direction noise), m².
fn step_scatter(s: &TruthStep, w: &WalkerGait) -> ([f64; 2], f64, f64) {
    (
        [libm::sin(s.heading_rad), libm::cos(s.heading_rad)],
        (w.stride_noise_frac * s.stride_m).powi(2),
        (s.stride_m * w.step_direction_std_rad).powi(2),
    )
}

/// [`step_scatter`] as a 2 × 2 covariance: σ_along²·u·uᵀ + σ_across²·n·nᵀ, m².
fn step_scatter_cov(s: &TruthStep, w: &WalkerGait) -> Matrix2<f64> {
    let ([sn, cs], var_along, var_across) = step_scatter(s, w);
    let (u, n) = (Vector2::new(sn, cs), Vector2::new(cs, -sn));
    u * u.transpose() * var_along + n * n.transpose() * var_across
}

/// The covariance recursion of the "gait unknown" bound, state (x, y, h, c).
#[derive(Clone)]
struct GaitUnknown {
    p: Matrix4<f64>,
}

impl GaitUnknown {
    fn new(pos_std_m: f64, heading_std_rad: f64, scale_std: f64) -> Self {
        Self {
            p: Matrix4::from_diagonal(&Vector4::new(
                pos_std_m.powi(2),
                pos_std_m.powi(2),
                heading_std_rad.powi(2),
                scale_std.powi(2),
            )),
        }
    }

    /// One true step: P = F P Fᵀ + Q, Q the walker's own scatter ([`step_scatter`]).
    fn step(&mut self, s: &TruthStep, w: &WalkerGait) {
        let ([sn, cs], _, _) = step_scatter(s, w);
        let l = s.stride_m;
        #[rustfmt::skip]
        let f = Matrix4::new(
            1.0, 0.0, -l * cs, l * sn,
            0.0, 1.0,  l * sn, l * cs,
            0.0, 0.0,  1.0,    0.0,
            0.0, 0.0,  0.0,    1.0,
        );
        let q = step_scatter_cov(s, w);
        self.p = f * self.p * f.transpose();
        self.p.fixed_view_mut::<2, 2>(0, 0).add_assign(&q);
    }

    /// One range of std `sigma_m` along the unit vector `g` (anchor → phone, horizontal).
    fn range(&mut self, g: [f64; 2], sigma_m: f64) {
        let h = RowVector4::new(g[0], g[1], 0.0, 0.0);
        let r = sigma_m * sigma_m;
        let k = self.p * h.transpose() / ((h * self.p * h.transpose())[0] + r);
        // Joseph form: P = (I − K H) P (I − K H)ᵀ + K R Kᵀ.
        let ikh = Matrix4::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * k.transpose() * r;
        self.p = 0.5 * (self.p + self.p.transpose());
    }

    fn rmse_bound_m(&self) -> f64 {
        (self.p[(0, 0)] + self.p[(1, 1)]).max(0.0).sqrt()
    }
}

/// The covariance recursion of the "phone heading" bound (module doc), state
/// (x, y, h, c, e, β, m_1 … m_N): position, hand offset, stride scale, the error of the
/// gyro-integrated phone heading, the heading-rate bias of the gyro, and the compass bend
/// at each of the walk's N steps.
#[derive(Clone)]
struct PhoneHeading {
    p: DMatrix<f64>,
    /// Variance growth of e from the gyro's white noise, rad²/s.
    gyro_var_rad2_s: f64,
    /// Compass variance of one step's magnetometer samples averaged, rad², per second of
    /// samples (divide by the step interval).
    compass_var_rad2_s: f64,
    /// Time of the last step (for the gyro's drift), s.
    last_t_s: Option<f64>,
    /// Index of the next step (its bend is state 6 + index).
    next: usize,
}

/// Index of e (the gyro heading error), β (the gyro bias) and the first bend in the state.
const PH_E: usize = 4;
const PH_B: usize = 5;
const PH_M0: usize = 6;

impl PhoneHeading {
    fn new(
        pos_std_m: f64,
        (heading_std_rad, scale_std): (f64, f64),
        (e0_std_rad, bias_std_rad_s): (f64, f64),
        bend_cov: &DMatrix<f64>,
        gyro_var_rad2_s: f64,
        compass_var_rad2_s: f64,
    ) -> Self {
        let n = bend_cov.nrows();
        let mut p = DMatrix::zeros(PH_M0 + n, PH_M0 + n);
        for (i, s) in [
            pos_std_m,
            pos_std_m,
            heading_std_rad,
            scale_std,
            e0_std_rad,
            bias_std_rad_s,
        ]
        .into_iter()
        .enumerate()
        {
            p[(i, i)] = s * s;
        }
        p.view_mut((PH_M0, PH_M0), (n, n)).copy_from(bend_cov);
        Self {
            p,
            gyro_var_rad2_s,
            compass_var_rad2_s,
            last_t_s: None,
            next: 0,
        }
    }

    /// x_i += a·x_j in the state: P = F P Fᵀ for F = I + a·e_i·e_jᵀ.
    fn shear(&mut self, i: usize, j: usize, a: f64) {
        if a == 0.0 {
            return;
        }
        let n = self.p.nrows();
        for k in 0..n {
            let v = self.p[(j, k)];
            self.p[(i, k)] += a * v;
        }
        for k in 0..n {
            let v = self.p[(k, j)];
            self.p[(k, i)] += a * v;
        }
    }

    /// A scalar measurement with row `h` (sparse: (index, coefficient)) and variance `r`:
    /// P = P − P hᵀ h P / (h P hᵀ + r), symmetrised.
    fn update(&mut self, h: &[(usize, f64)], r: f64) {
        let mut ph = DVector::zeros(self.p.nrows());
        for &(i, a) in h {
            ph.axpy(a, &self.p.column(i), 1.0);
        }
        let s: f64 = h.iter().map(|&(i, a)| a * ph[i]).sum::<f64>() + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        self.p.ger(-1.0 / s, &ph, &ph, 1.0);
        let pt = self.p.transpose();
        self.p += pt;
        self.p *= 0.5;
    }

    /// One true step: the gyro's drift since the last step (e += −β·Δt, plus white noise),
    /// the step's compass reading of e + m_j (its samples averaged), then the displacement
    /// l·(1 + c)·u(ψ + e − h) linearised at the truth (as [`GaitUnknown::step`], with e beside
    /// h) and the walker's scatter.
    fn step(&mut self, s: &TruthStep, w: &WalkerGait) {
        let dt = self.last_t_s.map_or(0.0, |t| (s.t_s - t).max(0.0));
        self.last_t_s = Some(s.t_s);
        self.shear(PH_E, PH_B, -dt);
        self.p[(PH_E, PH_E)] += self.gyro_var_rad2_s * dt;
        let m = PH_M0 + self.next;
        self.next += 1;
        if m < self.p.nrows() {
            let r = self.compass_var_rad2_s / (s.t_s - s.t_start_s).max(0.05);
            self.update(&[(PH_E, 1.0), (m, 1.0)], r);
        }

        let ([sn, cs], _, _) = step_scatter(s, w);
        let l = s.stride_m;
        // ∂p/∂ψ = l·(cos ψ, −sin ψ); ∂p/∂c = l·(sin ψ, cos ψ).
        for (row, d_psi, d_c) in [(0, l * cs, l * sn), (1, -l * sn, l * cs)] {
            self.shear(row, PH_E, d_psi);
            self.shear(row, 2, -d_psi);
            self.shear(row, 3, d_c);
        }
        let q = step_scatter_cov(s, w);
        self.p.view_mut((0, 0), (2, 2)).add_assign(&q);
    }

    fn range(&mut self, g: [f64; 2], sigma_m: f64) {
        self.update(&[(0, g[0]), (1, g[1])], sigma_m * sigma_m);
    }

    fn rmse_bound_m(&self) -> f64 {
        (self.p[(0, 0)] + self.p[(1, 1)]).max(0.0).sqrt()
    }
}

/// Draws of the compass bend behind the run's steps: `draws` fields drawn as the simulator
/// draws them for this walk (largest bend 20–30°, [`MagField::draw`]), read at each step's
/// midpoint; their sample covariance (N × N). Zero when the run's disturbance was
/// ablated.
fn bend_covariance(sim: &Simulation, draws: usize) -> DMatrix<f64> {
    let t = &sim.truth;
    let pts: Vec<[f64; 2]> = t
        .plan
        .steps
        .iter()
        .map(|s| [0.5 * (s.from[0] + s.to[0]), 0.5 * (s.from[1] + s.to[1])])
        .collect();
    let n = pts.len();
    if t.max_bend_rad == 0.0 || t.field.bumps.is_empty() || draws < 2 {
        return DMatrix::zeros(n, n);
    }
    let mut r = SimRng::new(t.seed, streams::PCRB_BEND);
    let mut x = DMatrix::zeros(n, draws);
    for k in 0..draws {
        let max_bend = r
            .range(MAX_BEND_RANGE_DEG.0, MAX_BEND_RANGE_DEG.1)
            .to_radians();
        let f = MagField::draw(
            &mut r,
            &t.plan,
            t.field.earth_ut,
            t.field.dip_rad,
            t.field.declination_rad,
            t.field.rotation_rad,
            max_bend,
        );
        for (i, p) in pts.iter().enumerate() {
            x[(i, k)] = f.bend_rad(*p);
        }
    }
    let mean = x.column_mean();
    for mut c in x.column_iter_mut() {
        c -= &mean;
    }
    &x * x.transpose() / (draws - 1) as f64
}

/// Draws of the compass field for the "phone heading" bound's bend prior.
const BEND_DRAWS: usize = 100;
/// Prior std of the gyro-integrated heading's error before the first compass reading, rad.
const PHONE_HEADING_PRIOR_STD_RAD: f64 = 1.0;

/// Longest walk, in steps, that gets the "phone heading" bound: its covariance has a row per
/// step, so its cost grows with the square of the steps times the ranges (a 285-step,
/// 3-minute testbed walk takes ≈ 0.6 s; 900 s of walking over a minute).
pub const PHONE_BOUND_MAX_STEPS: usize = 600;

/// The "phone heading" recursion of run `sim`, with the gait priors `gait` (module doc);
/// None for a walk of more than [`PHONE_BOUND_MAX_STEPS`] steps.
fn phone_heading_bound(sim: &Simulation, gait: (f64, f64)) -> Option<PhoneHeading> {
    let t = &sim.truth;
    if t.plan.steps.len() > PHONE_BOUND_MAX_STEPS {
        return None;
    }
    let fs_hz = t.options.sample_hz.max(1.0);
    let bias_std = if t.options.ablate.gyro_bias {
        0.0
    } else {
        GYRO_BIAS_STD_RAD_S
    };
    // One magnetometer sample's heading noise: its per-axis noise across the horizontal
    // field, σ/B_h rad; averaged over a step's fs·Δt samples.
    let b_h_ut = t.field.earth_ut * libm::cos(t.field.dip_rad);
    let compass_var = (t.imu.mag_noise_std_ut / b_h_ut).powi(2) / fs_hz;
    // The gyro's white rate noise integrated: σ_g²/fs rad² per second.
    let gyro_var = t.imu.gyro_noise_std_rad_s.powi(2) / fs_hz;
    Some(PhoneHeading::new(
        PRIOR_STD_M,
        gait,
        (PHONE_HEADING_PRIOR_STD_RAD, bias_std),
        &bend_covariance(sim, BEND_DRAWS),
        gyro_var,
        compass_var,
    ))
}

fn median(v: &mut [f64]) -> f64 {
    crate::calibrate::range_bias::median(v).unwrap_or(0.0)
}

fn std_of(x: &[f64]) -> f64 {
    let n = x.len().max(2) as f64;
    let m = x.iter().sum::<f64>() / x.len().max(1) as f64;
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

/// σ of the reference estimator on a distance grid: ToF one row; FTM per anchor, one row
/// per range count 1..=[`MAX_FTM_N`].
struct RangeStdModel {
    tof: Vec<f64>,
    ftm: BTreeMap<String, Vec<Vec<f64>>>,
}

impl RangeStdModel {
    fn build(sim: &Simulation, max_d_m: f64) -> Self {
        let mut r = SimRng::new(sim.truth.seed, streams::PCRB_MC);
        let n_grid = (max_d_m / GRID_STEP_M).ceil() as usize + 2;
        let mut model = Self {
            tof: Vec::new(),
            ftm: BTreeMap::new(),
        };
        match &sim.truth.ranging {
            RangingTruth::Tof(n) => {
                // The pipeline itself (`ranging::tof`, default filter) on a cycle's echoes
                // of every rate, with the true ref0s: σ_i is "the range std after filtering"
                // (DESIGN.md). Until December 2026 this was a stand-in (the mean of the
                // rates' medians), 1.15× the pipeline's spread (a review's Monte Carlo:
                // 0.72 against 0.64 m at 2 m, 0.82 against 0.71 m at 30 m).
                let cal = TofCalibration {
                    clock_hz: n.clock_hz,
                    ref0_cycles: n.ref0_cycles_true.clone(),
                    percentile_model: Default::default(),
                };
                let cfg = TofFilterConfig::default();
                model.tof = (0..n_grid)
                    .map(|g| {
                        let d = g as f64 * GRID_STEP_M;
                        let est: Vec<f64> = (0..MC_TRIALS)
                            .filter_map(|_| {
                                let echoes: Vec<TofEcho> = TOF_RATES_MBPS
                                    .iter()
                                    .flat_map(|&rate| {
                                        let ref0 = cal.ref0_for(rate).unwrap_or(0.0);
                                        (0..n.echoes_per_rate)
                                            .map(|_| TofEcho {
                                                anchor: String::new(),
                                                rate_mbps: rate,
                                                cycles: tof_echo(&mut r, n, ref0, d).0,
                                            })
                                            .collect::<Vec<_>>()
                                    })
                                    .collect();
                                ranges_from_echoes(&echoes, &cal, &cfg)
                                    .first()
                                    .map(|a| a.distance_m)
                            })
                            .collect();
                        std_of(&est)
                    })
                    .collect();
            }
            RangingTruth::Ftm(n) => {
                for a in &sim.site.anchors {
                    let rows = (1..=MAX_FTM_N)
                        .map(|k| {
                            (0..n_grid)
                                .map(|g| {
                                    let d = g as f64 * GRID_STEP_M;
                                    let est: Vec<f64> = (0..MC_TRIALS)
                                        .map(|_| {
                                            let mut v: Vec<f64> = (0..k)
                                                .map(|_| ftm_range(&mut r, n, &a.id, d).0)
                                                .collect();
                                            median(&mut v)
                                        })
                                        .collect();
                                    std_of(&est)
                                })
                                .collect()
                        })
                        .collect();
                    model.ftm.insert(a.id.clone(), rows);
                }
            }
        }
        model
    }

    /// σ at distance `d_m` with `count` measurements, m (linear in distance between grid
    /// points); None for an anchor without a model.
    fn sigma(&self, id: &str, d_m: f64, count: usize) -> Option<f64> {
        let row = if self.tof.is_empty() {
            self.ftm.get(id)?.get(count.clamp(1, MAX_FTM_N) - 1)?
        } else {
            &self.tof
        };
        if row.len() < 2 {
            return None;
        }
        let x = (d_m / GRID_STEP_M).max(0.0);
        let i = (x.floor() as usize).min(row.len() - 2);
        let f = (x - i as f64).clamp(0.0, 1.0);
        Some((row[i] + f * (row[i + 1] - row[i])).max(1e-3))
    }
}

/// The posterior CRB of a run with ranging cycles of `cycle_s` (see the module doc), its
/// scored form ([`ScoredBounds`]) with the replay's default network delay.
/// Measurements of anchors the site does not list are ignored; a non-finite or
/// non-positive `cycle_s` falls back to 0.8 s.
pub fn pcrb(sim: &Simulation, cycle_s: f64) -> PcrbResult {
    pcrb_delayed(
        sim,
        cycle_s,
        crate::replay::ReplayOptions::default().network_delay_s,
    )
}

/// [`pcrb`] with fixes arriving `delay_s` after their cycle's end (a negative or non-finite
/// delay counts as 0).
pub fn pcrb_delayed(sim: &Simulation, cycle_s: f64, delay_s: f64) -> PcrbResult {
    pcrb_with(sim, cycle_s, delay_s, gait_unknown_prior_stds())
}

/// [`pcrb_delayed`] with the priors (hand offset, rad; stride scale) of the "gait unknown"
/// bound.
fn pcrb_with(
    sim: &Simulation,
    cycle_s: f64,
    delay_s: f64,
    (h_std_rad, c_std): (f64, f64),
) -> PcrbResult {
    let cycle_s = if cycle_s.is_finite() && cycle_s > 0.0 {
        cycle_s
    } else {
        0.8
    };
    let delay_s = if delay_s.is_finite() {
        delay_s.max(0.0)
    } else {
        0.0
    };
    let truth = &sim.truth;
    let plan = &truth.plan;
    let anchors = &sim.site.anchors;
    let end = plan.end_s;
    let n_cycles = ((end / cycle_s).ceil() as usize).max(1);

    // Measurements per (cycle, anchor).
    let mut counts = vec![vec![0usize; anchors.len()]; n_cycles];
    for e in &sim.events {
        let id = match &e.kind {
            EventKind::Tof(t) => &t.anchor,
            EventKind::Range(r) => &r.anchor,
            _ => continue,
        };
        let k = ((e.t / cycle_s).floor().max(0.0) as usize).min(n_cycles - 1);
        if let Some(i) = anchors.iter().position(|a| &a.id == id) {
            counts[k][i] += 1;
        }
    }

    let max_d = plan
        .steps
        .iter()
        .map(|s| s.to)
        .chain([plan.start])
        .flat_map(|p| anchors.iter().map(move |a| distance_3d(p, a)))
        .fold(0.0, f64::max);
    let model = RangeStdModel::build(sim, max_d + GRID_STEP_M);

    let w = &truth.walker;
    let mut j: M2 = [
        [1.0 / PRIOR_STD_M.powi(2), 0.0],
        [0.0, 1.0 / PRIOR_STD_M.powi(2)],
    ];
    let mut next_step = 0usize;
    let mut out = PcrbResult {
        cycle_s,
        t_s: Vec::with_capacity(n_cycles),
        rmse_bound_m: Vec::with_capacity(n_cycles),
        anchors_used: Vec::with_capacity(n_cycles),
        pooled_rmse_bound_m: 0.0,
        rmse_bound_no_pdr_m: Vec::with_capacity(n_cycles),
        pooled_rmse_bound_no_pdr_m: 0.0,
        rmse_bound_gait_unknown_m: Vec::with_capacity(n_cycles),
        pooled_rmse_bound_gait_unknown_m: 0.0,
        rmse_bound_phone_m: Vec::with_capacity(n_cycles),
        pooled_rmse_bound_phone_m: None,
        scored: ScoredBounds::default(),
    };
    let mut j_np = j;
    let mut unknown = GaitUnknown::new(PRIOR_STD_M, h_std_rad, c_std);
    let mut phone = phone_heading_bound(sim, (h_std_rad, c_std));
    // Truth rows, for the bounds where a track is scored.
    let rows = truth_row_times(sim);
    let mut next_row = 0usize;
    // The steps of [next_step, until) into Q and the augmented recursions.
    let take_steps = |until_s: f64,
                      next_step: &mut usize,
                      unknown: &mut GaitUnknown,
                      phone: &mut Option<PhoneHeading>|
     -> M2 {
        let mut q: M2 = [[1e-12, 0.0], [0.0, 1e-12]];
        while let Some(s) = plan.steps.get(*next_step).filter(|s| s.t_s < until_s) {
            let (u, var_along, var_across) = step_scatter(s, w);
            q = add2(q, outer(u, var_along));
            q = add2(q, outer([u[1], -u[0]], var_across));
            unknown.step(s, w);
            if let Some(ph) = phone {
                ph.step(s, w);
            }
            *next_step += 1;
        }
        q
    };
    // Prediction of an information matrix: (Q + J⁻¹)⁻¹.
    let predict = |j: M2, q: M2| inv2(j).and_then(|jinv| inv2(add2(q, jinv)));
    // Q of the no-PDR bound between two times: the true displacement's energy over both axes.
    let no_pdr_q = |ta: f64, tb: f64| -> M2 {
        let (pa, pb) = (plan.position_at(ta.min(end)), plan.position_at(tb.min(end)));
        let half_d2 = 0.5 * ((pb[0] - pa[0]).powi(2) + (pb[1] - pa[1]).powi(2)) + 1e-12;
        [[half_d2, 0.0], [0.0, half_d2]]
    };
    for (k, row) in counts.iter().enumerate() {
        let t_start = k as f64 * cycle_s;
        let t_end = (k + 1) as f64 * cycle_s;
        // The ranges are spread over the cycle: taken at its middle, the steps before it
        // come first and those after it widen the state before the cycle's end (until
        // December 2026 every step of the cycle came before its ranges).
        let t_mid = ((k as f64 + 0.5) * cycle_s).min(end);
        let q = take_steps(t_mid, &mut next_step, &mut unknown, &mut phone);
        let (Some(jp), Some(jp_np)) = (predict(j, q), predict(j_np, no_pdr_q(t_start, t_mid)))
        else {
            break;
        };
        (j, j_np) = (jp, jp_np);
        // Measurement information at the cycle's middle.
        let p = plan.position_at(t_mid);
        let mut used = 0;
        for (a, &c) in anchors.iter().zip(row) {
            if c == 0 {
                continue;
            }
            let d = distance_3d(p, a).max(1e-3);
            let g = [(p[0] - a.x) / d, (p[1] - a.y) / d];
            let Some(s) = model.sigma(&a.id, d, c) else {
                continue;
            };
            j = add2(j, outer(g, 1.0 / (s * s)));
            j_np = add2(j_np, outer(g, 1.0 / (s * s)));
            unknown.range(g, s);
            if let Some(ph) = &mut phone {
                ph.range(g, s);
            }
            used += 1;
        }
        let q = take_steps(t_end, &mut next_step, &mut unknown, &mut phone);
        let (Some(jp), Some(jp_np)) = (predict(j, q), predict(j_np, no_pdr_q(t_mid, t_end))) else {
            break;
        };
        (j, j_np) = (jp, jp_np);
        let (Some(cov), Some(cov_np)) = (inv2(j), inv2(j_np)) else {
            break;
        };
        out.rmse_bound_no_pdr_m
            .push((cov_np[0][0] + cov_np[1][1]).max(0.0).sqrt());
        out.t_s.push(t_mid);
        out.rmse_bound_m
            .push((cov[0][0] + cov[1][1]).max(0.0).sqrt());
        out.anchors_used.push(used);
        out.rmse_bound_gait_unknown_m.push(unknown.rmse_bound_m());
        if let Some(ph) = &phone {
            out.rmse_bound_phone_m.push(ph.rmse_bound_m());
        }
        // The truth rows this cycle's arrival serves: until the next cycle arrives (or, for
        // the last cycle, every row left). Fork the recursions and carry them on by the steps
        // up to each row.
        let arrive_s = t_end + delay_s;
        let next_arrive_s = if k + 1 < n_cycles {
            arrive_s + cycle_s
        } else {
            f64::INFINITY
        };
        while rows.get(next_row).is_some_and(|&t| t < arrive_s - 1e-9) {
            next_row += 1; // before the first arrival: unscored
        }
        let (mut fork_step, mut fork_u, mut fork_ph) = (next_step, unknown.clone(), phone.clone());
        let mut fork_q = [[0.0; 2]; 2];
        while let Some(&t) = rows.get(next_row).filter(|&&t| t < next_arrive_s - 1e-9) {
            let q = take_steps(t, &mut fork_step, &mut fork_u, &mut fork_ph);
            fork_q = add2(fork_q, q);
            // A row past the walk's end sees no steps; the no-PDR walk stops there too.
            let sc = &mut out.scored;
            sc.t_s.push(t);
            ScoredBounds::push_m2(&mut sc.rmse_bound_m, add2(cov, fork_q));
            ScoredBounds::push_m2(
                &mut sc.no_pdr_m,
                add2(cov_np, no_pdr_q(t_end, t.max(t_end))),
            );
            sc.gait_unknown_m.push(fork_u.rmse_bound_m());
            if let Some(ph) = &fork_ph {
                sc.phone_m.push(ph.rmse_bound_m());
            }
            next_row += 1;
        }
    }
    // MSE_k ≥ tr J_k⁻¹ at every cycle, so an RMSE pooled over the cycles is bounded by
    // √(mean_k tr J_k⁻¹). (Until December 2026 this was the mean of √tr J_k⁻¹, by Jensen's
    // inequality a lower and so looser figure, which a review pointed out.)
    out.pooled_rmse_bound_m = pooled_rms(&out.rmse_bound_m);
    out.pooled_rmse_bound_no_pdr_m = pooled_rms(&out.rmse_bound_no_pdr_m);
    out.pooled_rmse_bound_gait_unknown_m = pooled_rms(&out.rmse_bound_gait_unknown_m);
    out.pooled_rmse_bound_phone_m = phone.is_some().then(|| pooled_rms(&out.rmse_bound_phone_m));
    let sc = &mut out.scored;
    sc.pooled_rmse_bound_m = pooled_rms(&sc.rmse_bound_m);
    sc.pooled_no_pdr_m = pooled_rms(&sc.no_pdr_m);
    sc.pooled_gait_unknown_m = pooled_rms(&sc.gait_unknown_m);
    sc.pooled_phone_m = phone.is_some().then(|| pooled_rms(&sc.phone_m));
    out
}

/// Times of the run's truth rows (`truth` lines with a position), s.
fn truth_row_times(sim: &Simulation) -> Vec<f64> {
    sim.events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::TruthPosition { .. }))
        .map(|e| e.t)
        .collect()
}

/// √(mean of the squares) of per-cycle RMSE bounds (0 for none): the bound on the RMSE
/// pooled over those cycles.
pub fn pooled_rms(bounds_m: &[f64]) -> f64 {
    let n = bounds_m.len().max(1) as f64;
    (bounds_m.iter().map(|b| b * b).sum::<f64>() / n).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{simulate, Scenario, SimOptions};

    /// The thesis testbed of `seed`, walked for `duration_s`.
    fn testbed(seed: u64, duration_s: f64) -> Simulation {
        simulate(
            seed,
            Scenario::ThesisTestbed,
            &SimOptions {
                duration_s: Some(duration_s),
                ..SimOptions::default()
            },
        )
    }

    fn drop_anchors(sim: &Simulation, keep: usize) -> Simulation {
        let mut s = sim.clone();
        s.site.anchors.truncate(keep);
        let ids: Vec<String> = s.site.anchors.iter().map(|a| a.id.clone()).collect();
        s.events.retain(|e| match &e.kind {
            EventKind::Tof(t) => ids.contains(&t.anchor),
            EventKind::Range(r) => ids.contains(&r.anchor),
            _ => true,
        });
        s
    }

    #[test]
    fn bound_is_finite_and_falls_with_more_anchors() {
        let opts = SimOptions {
            duration_s: Some(60.0),
            ..SimOptions::default()
        };
        for sc in [Scenario::ThesisTestbed, Scenario::RandomFloorFtm] {
            let sim = simulate(4, sc, &opts);
            let all = pcrb(&sim, 0.8);
            assert_eq!(all.rmse_bound_m.len(), 75);
            assert!(all.rmse_bound_m.iter().all(|v| v.is_finite() && *v > 0.0));
            let few = pcrb(&drop_anchors(&sim, 3), 0.8);
            let none = pcrb(&drop_anchors(&sim, 0), 0.8);
            assert!(
                all.pooled_rmse_bound_m < few.pooled_rmse_bound_m
                    && few.pooled_rmse_bound_m < none.pooled_rmse_bound_m,
                "{sc}: {} {} {}",
                all.pooled_rmse_bound_m,
                few.pooled_rmse_bound_m,
                none.pooled_rmse_bound_m
            );
            assert!(all.pooled_rmse_bound_m < all.pooled_rmse_bound_no_pdr_m);
            // Without anchors the bound only grows.
            assert!(none.rmse_bound_m.windows(2).all(|w| w[1] >= w[0] - 1e-12));
        }
    }

    #[test]
    fn gait_unknown_bound_is_higher_and_is_the_first_with_the_gait_known() {
        let sim = testbed(5, 90.0);
        let b = pcrb(&sim, 0.8);
        assert_eq!(b.rmse_bound_gait_unknown_m.len(), b.rmse_bound_m.len());
        for (u, c) in b.rmse_bound_gait_unknown_m.iter().zip(&b.rmse_bound_m) {
            assert!(u.is_finite() && *u >= c - 1e-9, "{u} < {c}");
        }
        assert!(b.pooled_rmse_bound_gait_unknown_m > 1.02 * b.pooled_rmse_bound_m);
        // With both constants known (zero prior) the covariance recursion must give the
        // information recursion's bound, cycle by cycle (same steps, ranges and order).
        let known = pcrb_with(&sim, 0.8, 0.2, (0.0, 0.0));
        for (k, (u, c)) in known
            .rmse_bound_gait_unknown_m
            .iter()
            .zip(&known.rmse_bound_m)
            .enumerate()
        {
            assert!((u - c).abs() < 1e-9 * (1.0 + c), "cycle {k}: {u} vs {c}");
        }
        // The priors are the simulator's draws: ±8° uniform, stride 11–24 % short.
        let (h, c) = gait_unknown_prior_stds();
        assert!((h.to_degrees() - 16.0 / 12f64.sqrt()).abs() < 1e-12);
        assert!((c - 0.13 / 24f64.sqrt() / 0.825).abs() < 1e-12);
    }

    #[test]
    fn gait_unknown_step_is_the_ekf_step_and_the_closed_form() {
        use crate::filter::ekf::{Estimate, ProcessNoise};
        let sim = simulate(
            6,
            Scenario::ThesisTestbed,
            &SimOptions {
                duration_s: Some(30.0),
                ..SimOptions::default()
            },
        );
        let w = sim.truth.walker;
        let (h_std, c_std) = (0.08, 0.05);
        // The EKF's step prediction at h = c = 0 with only the white step noise.
        let noise = ProcessNoise::steps_only(w.stride_noise_frac);
        let mut ekf = Estimate::new(nalgebra::Vector2::new(0.0, 0.0), 1.0, h_std, c_std);
        let mut bound = GaitUnknown::new(1.0, h_std, c_std);
        for s in sim.truth.plan.steps.iter().take(40) {
            ekf.predict_step(s.stride_m, s.heading_rad, w.step_direction_std_rad, &noise);
            bound.step(s, &w);
            let e = ekf.p.fixed_view::<4, 4>(0, 0);
            assert!((e - bound.p).abs().max() < 1e-9, "{e} vs {}", bound.p);
        }
        // A straight walk of n steps of length l along ψ from a known start, no ranges:
        // cross-track variance (n·l·σ_h)² + n·(l·σ_ψ)², along-track (n·l·σ_c)² + n·(σ_s·l)².
        let (n, l, psi) = (25usize, 0.7, 0.3);
        let mut b = GaitUnknown::new(0.0, h_std, c_std);
        let mut step = sim.truth.plan.steps[0];
        step.stride_m = l;
        step.heading_rad = psi;
        for _ in 0..n {
            b.step(&step, &w);
        }
        let (u, nrm) = ([psi.sin(), psi.cos()], [psi.cos(), -psi.sin()]);
        let var_along = |p: &Matrix4<f64>, v: [f64; 2]| {
            v[0] * v[0] * p[(0, 0)] + 2.0 * v[0] * v[1] * p[(0, 1)] + v[1] * v[1] * p[(1, 1)]
        };
        let nf = n as f64;
        let along = (nf * l * c_std).powi(2) + nf * (w.stride_noise_frac * l).powi(2);
        let cross = (nf * l * h_std).powi(2) + nf * (l * w.step_direction_std_rad).powi(2);
        assert!(
            (var_along(&b.p, u) - along).abs() < 1e-9,
            "{} vs {along}",
            var_along(&b.p, u)
        );
        assert!(
            (var_along(&b.p, nrm) - cross).abs() < 1e-9,
            "{} vs {cross}",
            var_along(&b.p, nrm)
        );
    }

    /// Runs `sim`'s first `n` steps, with one range after each, through both recursions.
    fn side_by_side(sim: &Simulation, n: usize, a: &mut GaitUnknown, b: &mut PhoneHeading) {
        let w = sim.truth.walker;
        for (i, s) in sim.truth.plan.steps.iter().take(n).enumerate() {
            a.step(s, &w);
            b.step(s, &w);
            let ang = 0.7 * i as f64;
            a.range([ang.sin(), ang.cos()], 0.5);
            b.range([ang.sin(), ang.cos()], 0.5);
        }
    }

    #[test]
    fn phone_heading_bound_is_the_gait_unknown_bound_with_the_heading_known() {
        let sim = simulate(
            7,
            Scenario::ThesisTestbed,
            &SimOptions {
                duration_s: Some(40.0),
                ..SimOptions::default()
            },
        );
        let n = sim.truth.plan.steps.len();
        let (h_std, c_std) = gait_unknown_prior_stds();
        let mut a = GaitUnknown::new(1.0, h_std, c_std);
        // No heading error, no bias, no bends, no gyro noise: e stays 0 and the compass
        // readings carry no information.
        let mut b = PhoneHeading::new(
            1.0,
            (h_std, c_std),
            (0.0, 0.0),
            &DMatrix::zeros(n, n),
            0.0,
            1e-4,
        );
        side_by_side(&sim, n, &mut a, &mut b);
        let pb = b.p.view((0, 0), (4, 4));
        assert!((pb - a.p).abs().max() < 1e-9, "{pb} vs {}", a.p);
        // A heading that must be found adds error, and more of it when the compass is bent.
        let mut c = PhoneHeading::new(
            1.0,
            (h_std, c_std),
            (1.0, 0.01),
            &DMatrix::zeros(n, n),
            1e-6,
            1e-4,
        );
        let mut d = PhoneHeading::new(
            1.0,
            (h_std, c_std),
            (1.0, 0.01),
            &DMatrix::from_diagonal_element(n, n, 0.2f64.powi(2)),
            1e-6,
            1e-4,
        );
        let mut a2 = GaitUnknown::new(1.0, h_std, c_std);
        side_by_side(&sim, n, &mut a2, &mut c);
        let mut a3 = GaitUnknown::new(1.0, h_std, c_std);
        side_by_side(&sim, n, &mut a3, &mut d);
        assert!(
            a2.rmse_bound_m() < c.rmse_bound_m(),
            "{} {}",
            a2.rmse_bound_m(),
            c.rmse_bound_m()
        );
        assert!(
            c.rmse_bound_m() < d.rmse_bound_m(),
            "{} {}",
            c.rmse_bound_m(),
            d.rmse_bound_m()
        );
    }

    #[test]
    fn bend_prior_is_the_simulators_and_the_phone_bound_the_highest_with_steps() {
        let opts = SimOptions {
            duration_s: Some(60.0),
            ..SimOptions::default()
        };
        let sim = simulate(8, Scenario::ThesisTestbed, &opts);
        let n = sim.truth.plan.steps.len();
        let c = bend_covariance(&sim, 50);
        assert_eq!((c.nrows(), c.ncols()), (n, n));
        let max_std = (0..n).map(|i| c[(i, i)].sqrt()).fold(0.0, f64::max);
        // Largest bends of 20–30° along the path: the spread at a step is below that.
        assert!(
            max_std > 1f64.to_radians() && max_std < 30f64.to_radians(),
            "{max_std}"
        );
        assert!((c.clone() - c.transpose()).abs().max() < 1e-12);
        let b = pcrb(&sim, 0.8);
        for (ph, gu) in b
            .rmse_bound_phone_m
            .iter()
            .zip(&b.rmse_bound_gait_unknown_m)
        {
            assert!(ph.is_finite() && *ph >= gu - 1e-9, "{ph} < {gu}");
        }
        assert!(b.pooled_rmse_bound_phone_m.unwrap() > b.pooled_rmse_bound_gait_unknown_m);
        assert_eq!(b.rmse_bound_phone_m.len(), b.rmse_bound_m.len());
        // A walk too long for it gets none, and the other bounds as before.
        let long = simulate(
            8,
            Scenario::ThesisTestbed,
            &SimOptions {
                duration_s: Some(600.0),
                ..SimOptions::default()
            },
        );
        assert!(long.truth.plan.steps.len() > PHONE_BOUND_MAX_STEPS);
        let lb = pcrb(&long, 0.8);
        assert!(lb.pooled_rmse_bound_phone_m.is_none() && lb.rmse_bound_phone_m.is_empty());
        assert!(lb.pooled_rmse_bound_gait_unknown_m.is_finite());
        // Without the disturbance there is no bend to learn.
        let mut ab = opts;
        ab.ablate.mag_disturbance = true;
        let quiet = simulate(8, Scenario::ThesisTestbed, &ab);
        assert_eq!(bend_covariance(&quiet, 50).abs().max(), 0.0);
    }

    #[test]
    fn more_noise_gives_a_higher_bound() {
        let sim = testbed(4, 30.0);
        let mut noisy = sim.clone();
        if let RangingTruth::Tof(n) = &mut noisy.truth.ranging {
            n.jitter_std_cycles *= 3.0;
        }
        assert!(pcrb(&noisy, 0.8).pooled_rmse_bound_m > pcrb(&sim, 0.8).pooled_rmse_bound_m);
    }

    #[test]
    fn scored_bounds_are_at_the_truth_rows_after_the_first_arrival_and_never_below_their_cycle() {
        let sim = testbed(6, 40.0);
        let rows = truth_row_times(&sim);
        let mut last = None;
        for delay_s in [0.0, 0.2, 1.0] {
            let b = pcrb_delayed(&sim, 0.8, delay_s);
            let sc = &b.scored;
            // Every truth row from the first cycle's arrival on, as `evaluate` scores a
            // track whose first estimate is that fix.
            let want: Vec<f64> = rows
                .iter()
                .copied()
                .filter(|&t| t >= 0.8 + delay_s - 1e-9)
                .collect();
            assert_eq!(sc.t_s, want, "delay {delay_s}");
            for v in [
                &sc.rmse_bound_m,
                &sc.no_pdr_m,
                &sc.gait_unknown_m,
                &sc.phone_m,
            ] {
                assert_eq!(v.len(), want.len());
                assert!(v.iter().all(|x| x.is_finite() && *x > 0.0));
            }
            // A row is served by the last cycle that arrived before it, carried on by the
            // steps since: in the random-walk bounds never tighter than that cycle's end.
            // (In the augmented ones a step can tighten the position: its compass reading,
            // or a position error correlated against the heading's.)
            for (i, &t) in sc.t_s.iter().enumerate() {
                let k = (((t - delay_s) / 0.8 + 1e-9).floor() as usize - 1)
                    .min(b.rmse_bound_m.len() - 1);
                for (scored, end) in [
                    (sc.rmse_bound_m[i], b.rmse_bound_m[k]),
                    (sc.no_pdr_m[i], b.rmse_bound_no_pdr_m[k]),
                ] {
                    assert!(
                        scored >= end - 1e-12,
                        "delay {delay_s}, row {t} s, cycle {k}: {scored} < {end}"
                    );
                }
            }
            for (scored, end) in [
                (&sc.gait_unknown_m, &b.rmse_bound_gait_unknown_m),
                (&sc.phone_m, &b.rmse_bound_phone_m),
            ] {
                assert!(pooled_rms(scored) > pooled_rms(end), "delay {delay_s}");
            }
            // Later fixes can only loosen the bound where it is scored.
            let pooled = pooled_rms(&sc.rmse_bound_m);
            if let Some(prev) = last {
                assert!(pooled > prev, "delay {delay_s}: {pooled} vs {prev}");
            }
            last = Some(pooled);
        }
    }
}
