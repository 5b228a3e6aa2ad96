//! Multilateration: ranges to known anchors → a position with a covariance (thesis §1.2.4,
//! §5.2.4; improved: weighted, robust, and never NaN, where the thesis's MATLAB solver
//! returned NaN on bad geometry).
//!
//! Model, range i to anchor a_i with std σ_i:
//!   2D: d_i = √((x − x_i)² + (y − y_i)² + Δz_i²), Δz_i = z_i − h (h the device height;
//!       Δz_i = 0 for an anchor with z = 0, "height unknown"). Fitting d directly with Δz
//!       known is the exact form of "horizontal distance √(d² − Δz²)" and needs no clamping
//!       when d < Δz.
//!   3D: d_i = ‖p − a_i‖, p = (x, y, z), used when ≥ 4 anchors span ≥ `min_z_spread_m`
//!       in height (coplanar anchors cannot fix z).
//! Solve min Σ ρ_H((d_i − d̂_i(p))/σ_i) (ρ_H the Huber loss, k = `huber_k`) by
//! Levenberg–Marquardt on the IRLS normal equations (JᵀWJ + λ·diag(JᵀWJ))·δ = JᵀW·r,
//! W = diag(w_H(u_i)/σ_i²), accepting a step only when the Huber cost drops. Starts: the
//! linearised least-squares solution, the weighted centroid, and the prior if given; the
//! lowest cost wins. Then, while more than the minimum number of anchors remain, the range
//! with the largest normalised residual is dropped if it exceeds `outlier_sigma` times the
//! robust residual scale, and the fit is redone.
//! Covariance: (JᵀWJ)⁻¹·max(1, χ²/(n − dim)) at the solution (the Gauss–Newton
//! approximation, inflated when the residuals say the stds were optimistic).

use nalgebra::{Matrix2, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::AnchorRange;
use crate::site::Anchor;

/// Solve in the plane or in space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dimension {
    /// 3D when ≥ 4 anchors span ≥ `min_z_spread_m` in height, else 2D.
    Auto,
    /// Always 2D with the device at `device_height_m`.
    TwoD,
    /// Always 3D (fails on coplanar anchors).
    ThreeD,
}

/// Settings of the multilateration solver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MultilatConfig {
    /// 2D, 3D or automatic.
    pub dimension: Dimension,
    /// Device height above the floor for 2D solves, m (a phone held in front of a walker).
    pub device_height_m: f64,
    /// Height span of the anchors needed for an automatic 3D solve, m.
    pub min_z_spread_m: f64,
    /// Huber threshold, in range standard deviations (1.345 gives 95% efficiency on
    /// Gaussian data; Huber 1964).
    pub huber_k: f64,
    /// A range whose normalised residual exceeds this many robust residual scales is
    /// dropped (while enough anchors remain).
    pub outlier_sigma: f64,
    /// Iteration budget per start.
    pub max_iterations: usize,
    /// Convergence: step length below this, m.
    pub tolerance_m: f64,
    /// Largest condition number of the geometry matrix JᵀJ accepted.
    pub max_condition: f64,
    /// Anchors whose positions have a smaller spread across their best-fit line (2D) or
    /// plane (3D) than this are collinear (coplanar), m.
    pub min_anchor_spread_m: f64,
    /// Ranges longer than this are ignored, m.
    pub max_range_m: f64,
    /// Smallest range std used (smaller or zero stds are raised to it), m.
    pub min_std_m: f64,
    /// Added in quadrature to the std of a range whose bias the site file lacks
    /// ([`AnchorRange::bias_unknown`]), m: within one cycle an unknown bias is noise. The
    /// default is the prior the EKF gives such a bias (`filter::ekf::RANGE_BIAS_STD_M`), so
    /// a first fix from such ranges does not claim more than they can tell.
    #[serde(default = "default_unknown_bias_std_m")]
    pub unknown_bias_std_m: f64,
    /// A fit whose RMS range residual (outliers dropped) exceeds this is refused as
    /// [`MultilatError::Inconsistent`], m: the ranges do not fit the anchor positions. The
    /// real canteen walks reach 18.7 m at worst (p99 3.9 m); a site in millimetres or
    /// centimetres with ranges in metres gives hundreds to thousands.
    #[serde(default = "default_max_rms_residual_m")]
    pub max_rms_residual_m: f64,
}

fn default_max_rms_residual_m() -> f64 {
    30.0
}

fn default_unknown_bias_std_m() -> f64 {
    crate::filter::ekf::RANGE_BIAS_STD_M
}

impl Default for MultilatConfig {
    fn default() -> Self {
        Self {
            dimension: Dimension::Auto,
            device_height_m: 1.2,
            min_z_spread_m: 1.0,
            huber_k: 1.345,
            outlier_sigma: 4.0,
            max_iterations: 50,
            tolerance_m: 1e-6,
            max_condition: 1e6,
            min_anchor_spread_m: 0.1,
            max_range_m: 1000.0,
            min_std_m: 0.01,
            unknown_bias_std_m: default_unknown_bias_std_m(),
            max_rms_residual_m: default_max_rms_residual_m(),
        }
    }
}

/// An earlier position estimate, used as one more starting point (not as a measurement:
/// the fusion filter adds its own prior, counting it twice would be wrong).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Prior {
    /// Site x, m.
    pub x: f64,
    /// Site y, m.
    pub y: f64,
}

/// A position fix from ranges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fix {
    /// Site x, m.
    pub x: f64,
    /// Site y, m.
    pub y: f64,
    /// Height, m, when solved in 3D.
    pub z: Option<f64>,
    /// Covariance of (x, y), m², symmetric positive definite.
    pub cov: [[f64; 2]; 2],
    /// Geometric dilution of precision √tr((JᵀJ)⁻¹) (HDOP in 2D, PDOP in 3D).
    pub gdop: f64,
    /// Anchors whose ranges the fix used, in input order (dropped outliers excluded).
    pub anchors_used: Vec<String>,
    /// Range residuals measured − predicted, m, one per range used (same order as the
    /// used ranges).
    pub residuals_m: Vec<f64>,
    /// Solver iterations of the final fit.
    pub iterations: usize,
}

/// Why no fix could be computed. Each variant says what to do.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MultilatError {
    /// Too few anchors with a usable range (known anchor, finite numbers).
    #[error(
        "{usable} usable anchors, {needed} needed: range more anchors or fuse the ranges directly"
    )]
    TooFewAnchors {
        /// Distinct anchors with a usable range.
        usable: usize,
        /// Needed for this dimension.
        needed: usize,
    },
    /// The anchors lie (nearly) on a line (2D) or a plane (3D): the position is ambiguous.
    #[error(
        "anchors are collinear/coplanar (spread {spread_m:.3} m across): use anchors off the line"
    )]
    CollinearAnchors {
        /// Std of the anchor positions across their best-fit line or plane, m.
        spread_m: f64,
    },
    /// The geometry at the solution is too poor for a meaningful fix.
    #[error("ill-conditioned geometry (condition number {condition:.3e}): device outside the anchors' hull?")]
    IllConditioned {
        /// Condition number of JᵀJ.
        condition: f64,
    },
    /// The solver did not converge within its iteration budget.
    #[error("no convergence in {iterations} iterations: ranges inconsistent (site in metres?)")]
    NotConverged {
        /// Iterations spent.
        iterations: usize,
    },
    /// The best fit leaves residuals no range error explains
    /// ([`MultilatConfig::max_rms_residual_m`]).
    #[error("ranges do not fit the anchors (RMS residual {rms_residual_m:.0} m): site in metres?")]
    Inconsistent {
        /// RMS of the residuals of the ranges used, m.
        rms_residual_m: f64,
    },
}

/// One usable range, in coordinates relative to the weighted anchor centroid.
#[derive(Debug, Clone, Copy)]
struct Obs {
    /// Anchor position relative to the centroid (z absolute minus device height in 2D).
    a: Vector3<f64>,
    d: f64,
    sigma: f64,
    /// Index into the caller's `ranges`.
    idx: usize,
}

/// Computes a fix from ranges to the `anchors` (matched by id). Ranges to unknown anchors
/// or with non-finite / out-of-range values are ignored.
pub fn solve_fix(
    anchors: &[Anchor],
    ranges: &[AnchorRange],
    prior: Option<&Prior>,
    cfg: &MultilatConfig,
) -> Result<Fix, MultilatError> {
    let h = if cfg.device_height_m.is_finite() {
        cfg.device_height_m
    } else {
        1.2
    };
    let min_std = if cfg.min_std_m.is_finite() && cfg.min_std_m > 0.0 {
        cfg.min_std_m
    } else {
        0.01
    };
    // Usable ranges with absolute anchor positions.
    let mut raw: Vec<(Vector3<f64>, f64, f64, usize)> = Vec::with_capacity(ranges.len());
    for (idx, r) in ranges.iter().enumerate() {
        let Some(a) = anchors.iter().find(|a| a.id == r.anchor) else {
            continue;
        };
        let pos = Vector3::new(a.x, a.y, a.z);
        if !pos.iter().all(|v| v.is_finite() && v.abs() <= 1e6) {
            continue;
        }
        if !(r.distance_m.is_finite() && r.distance_m <= cfg.max_range_m) || r.std_m.is_nan() {
            continue;
        }
        if r.std_m == f64::INFINITY {
            continue;
        }
        let mut std_m = r.std_m.abs().max(min_std);
        if r.bias_unknown && cfg.unknown_bias_std_m.is_finite() {
            std_m = std_m.hypot(cfg.unknown_bias_std_m);
        }
        raw.push((pos, r.distance_m.max(0.0), std_m, idx));
    }
    let distinct = distinct_positions(&raw);
    let z_span = if distinct.is_empty() {
        0.0
    } else {
        let (lo, hi) = distinct
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, u), p| {
                (l.min(p.z), u.max(p.z))
            });
        hi - lo
    };
    let dim = match cfg.dimension {
        Dimension::TwoD => 2,
        Dimension::ThreeD => 3,
        Dimension::Auto => {
            if distinct.len() >= 4 && z_span >= cfg.min_z_spread_m {
                3
            } else {
                2
            }
        }
    };
    if distinct.len() < dim + 1 {
        return Err(MultilatError::TooFewAnchors {
            usable: distinct.len(),
            needed: dim + 1,
        });
    }
    let spread_m = across_spread(&distinct, dim);
    if !at_least(spread_m, cfg.min_anchor_spread_m.max(0.0)) {
        return Err(MultilatError::CollinearAnchors {
            spread_m: if spread_m.is_finite() { spread_m } else { 0.0 },
        });
    }
    // Work relative to the weighted centroid (numerics, and the centroid start is 0).
    let wsum: f64 = raw.iter().map(|o| 1.0 / (o.2 * o.2)).sum();
    let mut c = raw
        .iter()
        .fold(Vector3::zeros(), |acc, o| acc + o.0 / (o.2 * o.2))
        / wsum;
    if !c.iter().all(|v| v.is_finite()) {
        c = raw[0].0;
    }
    let mut obs: Vec<Obs> = raw
        .iter()
        .map(|&(p, d, sigma, idx)| {
            let mut a = p - c;
            if dim == 2 {
                // Δz from the device (at height h) to the anchor; 0 when the anchor height is
                // unknown (z = 0).
                a.z = if p.z == 0.0 { 0.0 } else { p.z - h };
            }
            Obs { a, d, sigma, idx }
        })
        .collect();
    let z0 = if dim == 3 { h - c.z } else { 0.0 };
    let mut starts = vec![Vector3::new(0.0, 0.0, z0)];
    if let Some(p) = linearised_start(&obs, dim) {
        starts.push(Vector3::new(p.x, p.y, if dim == 3 { p.z } else { 0.0 }));
    }
    if let Some(p) = prior {
        if p.x.is_finite() && p.y.is_finite() {
            starts.push(Vector3::new(p.x - c.x, p.y - c.y, z0));
        }
    }

    // Fit, then drop the worst range while it is an outlier and redundancy remains.
    let mut best = fit_best(&obs, &starts, dim, cfg)?;
    loop {
        // Keep at least dim + 2 anchors: with dim + 1 there is no redundancy left to tell
        // which range is wrong.
        if distinct_positions_obs(&obs) <= dim + 2 {
            break;
        }
        let u: Vec<f64> = obs
            .iter()
            .map(|o| ((o.d - predicted(&o.a, &best.0, dim)) / o.sigma).abs())
            .collect();
        let mut sorted = u.clone();
        sorted.sort_unstable_by(|a, b| a.total_cmp(b));
        let scale = (1.4826 * sorted[sorted.len() / 2]).max(1.0);
        let (worst, &u_max) = u
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap_or((0, &0.0));
        if u_max <= cfg.outlier_sigma * scale {
            break;
        }
        let mut trial = obs.clone();
        trial.remove(worst);
        if distinct_positions_obs(&trial) < dim + 1
            || !at_least(
                across_spread(&trial.iter().map(|o| o.a).collect::<Vec<_>>(), dim),
                cfg.min_anchor_spread_m.max(0.0),
            )
        {
            break;
        }
        let restart = [best.0, Vector3::new(0.0, 0.0, z0)];
        match fit_best(&trial, &restart, dim, cfg) {
            Ok(f) => {
                obs = trial;
                best = f;
            }
            Err(_) => break,
        }
    }
    let (p, iterations) = best;
    finish(&obs, ranges, &p, &c, dim, iterations, cfg)
}

/// a ≥ b, false when either is NaN.
fn at_least(a: f64, b: f64) -> bool {
    a >= b
}

/// Distinct anchor positions among usable ranges.
fn distinct_positions(raw: &[(Vector3<f64>, f64, f64, usize)]) -> Vec<Vector3<f64>> {
    let mut out: Vec<Vector3<f64>> = Vec::new();
    for r in raw {
        if !out.contains(&r.0) {
            out.push(r.0);
        }
    }
    out
}

fn distinct_positions_obs(obs: &[Obs]) -> usize {
    let mut seen: Vec<Vector3<f64>> = Vec::new();
    for o in obs {
        if !seen.contains(&o.a) {
            seen.push(o.a);
        }
    }
    seen.len()
}

/// Std of the anchor positions across their best-fit line (2D: √ of the smaller eigenvalue
/// of the xy scatter) or plane (3D: √ of the smallest eigenvalue of the xyz scatter), m.
fn across_spread(points: &[Vector3<f64>], dim: usize) -> f64 {
    let n = points.len() as f64;
    if points.is_empty() {
        return 0.0;
    }
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mut s = Matrix3::zeros();
    for p in points {
        let d = p - mean;
        s += d * d.transpose();
    }
    s /= n;
    let lam_min = if dim == 2 {
        let m2 = Matrix2::new(s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]);
        m2.symmetric_eigenvalues().min()
    } else {
        s.symmetric_eigenvalues().min()
    };
    lam_min.max(0.0).sqrt()
}

/// Predicted range from state `p` to anchor offset `a` (2D: `a.z` is Δz, p.z unused).
fn predicted(a: &Vector3<f64>, p: &Vector3<f64>, dim: usize) -> f64 {
    let diff = if dim == 2 {
        Vector3::new(p.x - a.x, p.y - a.y, -a.z)
    } else {
        p - a
    };
    diff.norm()
}

/// Linearised weighted least squares start. Squared ranges r_i² = |p − a_i|², minus their
/// weighted mean, are linear in p: 2(ā − a_i)ᵀp = r_i² − r̄² − (|a_i|² − mean|a|²)
/// (with horizontal r_i² = max(d_i² − Δz_i², 0) in 2D).
fn linearised_start(obs: &[Obs], dim: usize) -> Option<Vector3<f64>> {
    let w: Vec<f64> = obs.iter().map(|o| 1.0 / (o.sigma * o.sigma)).collect();
    let wsum: f64 = w.iter().sum();
    let r2 = |o: &Obs| {
        if dim == 2 {
            (o.d * o.d - o.a.z * o.a.z).max(0.0)
        } else {
            o.d * o.d
        }
    };
    let pos = |o: &Obs| {
        if dim == 2 {
            Vector3::new(o.a.x, o.a.y, 0.0)
        } else {
            o.a
        }
    };
    let abar = obs
        .iter()
        .zip(&w)
        .fold(Vector3::zeros(), |acc, (o, wi)| acc + pos(o) * *wi)
        / wsum;
    let a2bar: f64 = obs
        .iter()
        .zip(&w)
        .map(|(o, wi)| wi * pos(o).norm_squared())
        .sum::<f64>()
        / wsum;
    let r2bar: f64 = obs.iter().zip(&w).map(|(o, wi)| wi * r2(o)).sum::<f64>() / wsum;
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (o, wi) in obs.iter().zip(&w) {
        let row = (abar - pos(o)) * 2.0;
        let b = r2(o) - r2bar - (pos(o).norm_squared() - a2bar);
        ata += row * row.transpose() * *wi;
        atb += row * (b * wi);
    }
    if dim == 2 {
        ata[(2, 2)] = 1.0;
        atb[2] = 0.0;
    }
    let p = ata.cholesky()?.solve(&atb);
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// Huber weight w(u) = 1 for |u| ≤ k, k/|u| beyond (IRLS form of the Huber loss).
fn huber_w(u: f64, k: f64) -> f64 {
    let a = u.abs();
    if a <= k {
        1.0
    } else {
        k / a
    }
}

/// Huber loss ρ(u) = u²/2 for |u| ≤ k, k|u| − k²/2 beyond.
fn huber_rho(u: f64, k: f64) -> f64 {
    let a = u.abs();
    if a <= k {
        0.5 * u * u
    } else {
        k * a - 0.5 * k * k
    }
}

fn cost(obs: &[Obs], p: &Vector3<f64>, dim: usize, k: f64) -> f64 {
    obs.iter()
        .map(|o| huber_rho((o.d - predicted(&o.a, p, dim)) / o.sigma, k))
        .sum()
}

/// H = JᵀWJ (geometry-weighted), g = JᵀW·r, and the unweighted JᵀJ at `p`.
fn normal_equations(
    obs: &[Obs],
    p: &Vector3<f64>,
    dim: usize,
    k: f64,
    robust: bool,
) -> (Matrix3<f64>, Vector3<f64>, Matrix3<f64>) {
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    let mut jtj = Matrix3::zeros();
    for o in obs {
        let diff = if dim == 2 {
            Vector3::new(p.x - o.a.x, p.y - o.a.y, 0.0)
        } else {
            p - o.a
        };
        let dz2 = if dim == 2 { o.a.z * o.a.z } else { 0.0 };
        let pred = (diff.norm_squared() + dz2).sqrt();
        // ∂d̂/∂p = (p − a)/d̂; 0 at the anchor itself (any direction is as good).
        let j = if pred > 1e-9 {
            diff / pred
        } else {
            Vector3::zeros()
        };
        let r = o.d - pred;
        let u = r / o.sigma;
        let w = if robust { huber_w(u, k) } else { 1.0 } / (o.sigma * o.sigma);
        h += j * j.transpose() * w;
        g += j * (w * r);
        jtj += j * j.transpose();
    }
    if dim == 2 {
        for m in [&mut h, &mut jtj] {
            m[(2, 2)] = 1.0;
        }
        g[2] = 0.0;
    }
    (h, g, jtj)
}

/// Runs LM from each start; returns the lowest-cost solution and its iteration count.
fn fit_best(
    obs: &[Obs],
    starts: &[Vector3<f64>],
    dim: usize,
    cfg: &MultilatConfig,
) -> Result<(Vector3<f64>, usize), MultilatError> {
    let k = if cfg.huber_k.is_finite() && cfg.huber_k > 0.0 {
        cfg.huber_k
    } else {
        1.345
    };
    let mut best: Option<(f64, Vector3<f64>, usize)> = None;
    let mut last_err = MultilatError::NotConverged {
        iterations: cfg.max_iterations,
    };
    for s in starts {
        match levenberg_marquardt(obs, *s, dim, k, cfg) {
            Ok((p, it)) => {
                let c = cost(obs, &p, dim, k);
                if best.as_ref().is_none_or(|b| c < b.0) {
                    best = Some((c, p, it));
                }
            }
            Err(e) => last_err = e,
        }
    }
    best.map(|(_, p, it)| (p, it)).ok_or(last_err)
}

fn levenberg_marquardt(
    obs: &[Obs],
    start: Vector3<f64>,
    dim: usize,
    k: f64,
    cfg: &MultilatConfig,
) -> Result<(Vector3<f64>, usize), MultilatError> {
    let tol = if cfg.tolerance_m.is_finite() && cfg.tolerance_m > 0.0 {
        cfg.tolerance_m
    } else {
        1e-6
    };
    let mut p = start;
    let mut c = cost(obs, &p, dim, k);
    if !c.is_finite() {
        return Err(MultilatError::NotConverged { iterations: 0 });
    }
    let mut lambda = 1e-3;
    for it in 1..=cfg.max_iterations.max(1) {
        let (h, g, _) = normal_equations(obs, &p, dim, k, true);
        let mut accepted = None;
        while lambda <= 1e10 {
            // (H + λ·diag(H) + tiny·I)·δ = g
            let mut a = h;
            for i in 0..3 {
                a[(i, i)] += lambda * h[(i, i)] + 1e-12;
            }
            let delta = a.cholesky().map(|ch| ch.solve(&g));
            if let Some(delta) = delta.filter(|d| d.iter().all(|v| v.is_finite())) {
                let p_new = p + delta;
                let c_new = cost(obs, &p_new, dim, k);
                if c_new.is_finite() && c_new <= c {
                    accepted = Some((p_new, c_new, delta.norm()));
                    break;
                }
            }
            lambda *= 10.0;
        }
        let Some((mut p_new, mut c_new, mut step)) = accepted else {
            // No step lowers the cost: p is a (local) minimum.
            return Ok((p, it));
        };
        // Where most residuals lie beyond the Huber threshold, the IRLS curvature (weight
        // k/|u|, not the loss's own ρ'' = 0 there) is too high and the steps fall short by
        // a steady factor: convergence turns linear, a centimetre per iteration (four
        // anchors with a common 0.4 m bias used up the 50 iterations). Go on along the
        // accepted step while that lowers the cost (doubling it each time).
        let delta = p_new - p;
        for m in [2.0, 4.0, 8.0, 16.0, 32.0, 64.0] {
            let p_far = p + delta * m;
            let c_far = cost(obs, &p_far, dim, k);
            if !(c_far.is_finite() && c_far < c_new) {
                break;
            }
            (p_new, c_new, step) = (p_far, c_far, delta.norm() * m);
        }
        let dc = c - c_new;
        p = p_new;
        c = c_new;
        lambda = (lambda * 0.1).max(1e-12);
        if step < tol || dc <= 1e-15 * c.max(1e-300) {
            return Ok((p, it));
        }
    }
    Err(MultilatError::NotConverged {
        iterations: cfg.max_iterations,
    })
}

fn finish(
    obs: &[Obs],
    ranges: &[AnchorRange],
    p: &Vector3<f64>,
    c: &Vector3<f64>,
    dim: usize,
    iterations: usize,
    cfg: &MultilatConfig,
) -> Result<Fix, MultilatError> {
    let k = if cfg.huber_k.is_finite() && cfg.huber_k > 0.0 {
        cfg.huber_k
    } else {
        1.345
    };
    let (h, _, jtj) = normal_equations(obs, p, dim, k, true);
    let cond = |m: &Matrix3<f64>| -> f64 {
        let ev: Vec<f64> = if dim == 2 {
            let m2 = Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]);
            m2.symmetric_eigenvalues().iter().copied().collect()
        } else {
            m.symmetric_eigenvalues().iter().copied().collect()
        };
        let (lo, hi) = ev
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, u), &e| (l.min(e), u.max(e)));
        if lo > 0.0 && hi.is_finite() {
            hi / lo
        } else {
            f64::INFINITY
        }
    };
    let condition = cond(&jtj);
    if !at_least(cfg.max_condition, condition) {
        return Err(MultilatError::IllConditioned { condition });
    }
    let ill = |condition: f64| MultilatError::IllConditioned { condition };
    let h_inv = h.try_inverse().ok_or_else(|| ill(cond(&h)))?;
    let g_inv = jtj.try_inverse().ok_or_else(|| ill(condition))?;
    // χ² of the Huber-weighted normalised residuals; inflate the covariance when > dof.
    let residuals_m: Vec<f64> = obs.iter().map(|o| o.d - predicted(&o.a, p, dim)).collect();
    let chi2: f64 = obs
        .iter()
        .zip(&residuals_m)
        .map(|(o, r)| {
            let u = r / o.sigma;
            huber_w(u, k) * u * u
        })
        .sum();
    let rms_residual_m =
        (residuals_m.iter().map(|r| r * r).sum::<f64>() / residuals_m.len().max(1) as f64).sqrt();
    if !at_least(cfg.max_rms_residual_m, rms_residual_m) {
        return Err(MultilatError::Inconsistent { rms_residual_m });
    }
    let dof = obs.len() as f64 - dim as f64;
    let scale = if dof > 0.0 {
        (chi2 / dof).max(1.0)
    } else {
        1.0
    };
    let cxy = 0.5 * (h_inv[(0, 1)] + h_inv[(1, 0)]) * scale;
    let cov = [[h_inv[(0, 0)] * scale, cxy], [cxy, h_inv[(1, 1)] * scale]];
    let det = cov[0][0] * cov[1][1] - cov[0][1] * cov[0][1];
    let gdop_sq = if dim == 2 {
        g_inv[(0, 0)] + g_inv[(1, 1)]
    } else {
        g_inv.trace()
    };
    let x = p.x + c.x;
    let y = p.y + c.y;
    let z = (dim == 3).then_some(p.z + c.z);
    let all_finite = [
        x,
        y,
        z.unwrap_or(0.0),
        cov[0][0],
        cov[0][1],
        cov[1][1],
        gdop_sq,
    ]
    .iter()
    .all(|v| v.is_finite())
        && residuals_m.iter().all(|r| r.is_finite());
    let spd = cov[0][0] > 0.0 && cov[1][1] > 0.0 && det > 0.0 && gdop_sq > 0.0;
    if !(all_finite && spd) {
        return Err(ill(condition));
    }
    let mut anchors_used: Vec<String> = Vec::new();
    for o in obs {
        let id = &ranges[o.idx].anchor;
        if !anchors_used.contains(id) {
            anchors_used.push(id.clone());
        }
    }
    Ok(Fix {
        x,
        y,
        z,
        cov,
        gdop: gdop_sq.sqrt(),
        anchors_used,
        residuals_m,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn anchors(pos: &[(f64, f64, f64)]) -> Vec<Anchor> {
        pos.iter()
            .enumerate()
            .map(|(i, &(x, y, z))| Anchor {
                id: format!("A{}", i + 1),
                x,
                y,
                z,
                bias_m: None,
                bias_by_device_m: Default::default(),
            })
            .collect()
    }

    fn ranges_to(anchors: &[Anchor], p: (f64, f64, f64), std_m: f64) -> Vec<AnchorRange> {
        anchors
            .iter()
            .map(|a| AnchorRange {
                anchor: a.id.clone(),
                distance_m: ((a.x - p.0).powi(2) + (a.y - p.1).powi(2) + (a.z - p.2).powi(2))
                    .sqrt(),
                std_m,
                n_used: 10,
                n_rejected: 0,
                bias_unknown: false,
            })
            .collect()
    }

    /// Illustrative anchors around the thesis testbed corridor (x −1…11, y −36…−4;
    /// DESIGN.md: the real positions are not published).
    const CORRIDOR: [(f64, f64, f64); 8] = [
        (-1.0, -4.0, 2.5),
        (11.0, -6.0, 2.5),
        (-1.0, -14.0, 2.5),
        (11.0, -16.0, 2.5),
        (-1.0, -24.0, 2.5),
        (11.0, -26.0, 2.5),
        (-1.0, -35.0, 2.5),
        (11.0, -36.0, 2.5),
    ];

    #[test]
    fn ranges_with_an_unknown_bias_widen_the_fix() {
        let a = anchors(&CORRIDOR);
        let cfg = MultilatConfig::default();
        let mut r = ranges_to(&a, (5.4927, -8.5189, 1.2), 0.3);
        let known = solve_fix(&a, &r, None, &cfg).unwrap();
        for x in &mut r {
            x.bias_unknown = true;
        }
        let unknown = solve_fix(&a, &r, None, &cfg).unwrap();
        // Every std grows from 0.3 to √(0.3² + 1.5²): the covariance by (0.09 + 2.25) / 0.09.
        let ratio = unknown.cov[0][0] / known.cov[0][0];
        assert!((ratio - 2.34 / 0.09).abs() < 0.5, "{ratio}");
        assert!((unknown.x - known.x).abs() < 1e-6 && (unknown.y - known.y).abs() < 1e-6);
        let off = MultilatConfig {
            unknown_bias_std_m: 0.0,
            ..cfg
        };
        let same = solve_fix(&a, &r, None, &off).unwrap();
        assert!((same.cov[0][0] - known.cov[0][0]).abs() < 1e-12);
    }

    #[test]
    fn a_bias_common_to_every_range_does_not_stall_the_solver() {
        // A review's case: four anchors on a 10 m square, a still phone at (3, 4, 1.2), ten
        // identical echoes per anchor (std at the 0.3 m floor) all 0.25 clock cycles long.
        // The residuals sit about the Huber threshold, where the IRLS steps fell short: all
        // 50 iterations went by at a centimetre each and the fix was refused as not
        // converged. The minimum of the Huber cost, by a 1.25 cm grid search (numpy), is
        // (2.86, 4.50).
        let a = anchors(&[
            (0.0, 0.0, 2.5),
            (10.0, 0.0, 2.5),
            (10.0, 10.0, 2.5),
            (0.0, 10.0, 2.5),
        ]);
        let mpc = crate::site::SPEED_OF_LIGHT_MPS / (2.0 * 88e6);
        let mut r = ranges_to(&a, (3.0, 4.0, 1.2), 0.3);
        for x in &mut r {
            x.distance_m = ((x.distance_m / mpc).round() + 0.25) * mpc;
        }
        let f = solve_fix(&a, &r, None, &MultilatConfig::default()).unwrap();
        assert!(
            (f.x - 2.86).abs() < 0.02 && (f.y - 4.50).abs() < 0.02,
            "{f:?}"
        );
        assert!(f.iterations < 50, "{}", f.iterations);
    }

    #[test]
    fn recovers_point_noise_free_2d_with_heights() {
        let a = anchors(&CORRIDOR);
        let cfg = MultilatConfig::default();
        // Thesis waypoints B and G (Table 4.1); device at 1.2 m.
        for (x, y) in [(5.4927, -8.5189), (3.2676, -33.2057), (8.3525, -16.3599)] {
            let r = ranges_to(&a, (x, y, 1.2), 0.3);
            let f = solve_fix(&a, &r, None, &cfg).unwrap();
            assert!(f.z.is_none());
            assert!(
                ((f.x - x).powi(2) + (f.y - y).powi(2)).sqrt() < 0.01,
                "{f:?}"
            );
            assert!(f.residuals_m.iter().all(|r| r.abs() < 1e-6));
            assert_eq!(f.anchors_used.len(), 8);
            // Noise-free: covariance = (JᵀWJ)⁻¹ unscaled, of order σ²/n·GDOP².
            assert!(f.cov[0][0] > 0.0 && f.cov[0][0] < 0.3 && f.gdop > 0.0);
        }
    }

    #[test]
    fn recovers_point_in_3d_and_with_three_anchors() {
        let a = anchors(&[
            (0.0, 0.0, 0.5),
            (10.0, 0.0, 3.0),
            (0.0, 10.0, 3.0),
            (10.0, 10.0, 0.5),
            (5.0, -2.0, 2.0),
        ]);
        let f = solve_fix(
            &a,
            &ranges_to(&a, (4.0, 6.0, 1.5), 0.3),
            None,
            &MultilatConfig::default(),
        )
        .unwrap();
        assert!(
            (f.x - 4.0).abs() < 0.01 && (f.y - 6.0).abs() < 0.01,
            "{f:?}"
        );
        assert!((f.z.unwrap() - 1.5).abs() < 0.01);
        // Three anchors at z = 0 (height unknown): plain 2D.
        let a = anchors(&[(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (0.0, 10.0, 0.0)]);
        let f = solve_fix(
            &a,
            &ranges_to(&a, (3.0, 4.0, 0.0), 0.3),
            None,
            &MultilatConfig::default(),
        )
        .unwrap();
        assert!(
            (f.x - 3.0).abs() < 0.01 && (f.y - 4.0).abs() < 0.01,
            "{f:?}"
        );
    }

    #[test]
    fn ranges_that_do_not_fit_the_anchors_are_refused() {
        let cfg = MultilatConfig::default();
        // The corridor's anchors in millimetres (no heights), ranges in metres.
        let mm: Vec<(f64, f64, f64)> = CORRIDOR
            .iter()
            .map(|a| (a.0 * 1e3, a.1 * 1e3, 0.0))
            .collect();
        let metres = ranges_to(&anchors(&CORRIDOR), (5.0, -15.0, 1.2), 0.3);
        match solve_fix(&anchors(&mm), &metres, None, &cfg) {
            Err(MultilatError::Inconsistent { rms_residual_m }) => {
                assert!(rms_residual_m > 1000.0, "{rms_residual_m}")
            }
            Err(MultilatError::NotConverged { .. }) => {}
            other => panic!("{other:?}"),
        }
        // Residuals over the bound are refused, under it pass: every range 50 m long fits
        // no point when the anchors are 4 m apart (the best, the middle, leaves 47 m).
        let a = anchors(&[
            (0.0, 0.0, 0.0),
            (4.0, 0.0, 0.0),
            (0.0, 4.0, 0.0),
            (4.0, 4.0, 0.0),
        ]);
        let mut r = ranges_to(&a, (2.0, 2.0, 1.2), 0.3);
        let long = |r: &mut Vec<AnchorRange>, d: f64| r.iter_mut().for_each(|x| x.distance_m = d);
        long(&mut r, 50.0);
        let e = solve_fix(&a, &r, None, &cfg).unwrap_err();
        assert!(matches!(e, MultilatError::Inconsistent { .. }), "{e:?}");
        assert!(e.to_string().contains("in metres"), "{e}");
        let lenient = MultilatConfig {
            max_rms_residual_m: f64::INFINITY,
            ..cfg
        };
        assert!(solve_fix(&a, &r, None, &lenient).is_ok());
        long(&mut r, 3.0);
        assert!(solve_fix(&a, &r, None, &cfg).is_ok());
    }

    #[test]
    fn one_range_ten_metres_off_is_absorbed() {
        let a = anchors(&CORRIDOR[..6]);
        let cfg = MultilatConfig::default();
        for bad in 0..6 {
            let mut r = ranges_to(&a, (5.0, -15.0, 1.2), 0.3);
            r[bad].distance_m += 10.0;
            let f = solve_fix(&a, &r, None, &cfg).unwrap();
            let err = ((f.x - 5.0).powi(2) + (f.y + 15.0).powi(2)).sqrt();
            assert!(err < 0.5, "bad {bad}: err {err} {f:?}");
            assert!(!f.anchors_used.contains(&format!("A{}", bad + 1)), "{f:?}");
        }
        // Five anchors.
        let a5 = anchors(&[
            (0.0, 0.0, 0.0),
            (12.0, 0.0, 0.0),
            (0.0, 12.0, 0.0),
            (12.0, 12.0, 0.0),
            (6.0, -3.0, 0.0),
        ]);
        for bad in 0..5 {
            let mut r = ranges_to(&a5, (5.0, 7.0, 0.0), 0.3);
            r[bad].distance_m += 10.0;
            let f = solve_fix(&a5, &r, None, &cfg).unwrap();
            let err = ((f.x - 5.0).powi(2) + (f.y - 7.0).powi(2)).sqrt();
            assert!(err < 0.5, "bad {bad}: err {err} {f:?}");
        }
    }

    #[test]
    fn degenerate_inputs_are_errors_not_nan() {
        let cfg = MultilatConfig::default();
        let line = anchors(&[
            (0.0, 0.0, 0.0),
            (5.0, 0.0, 0.0),
            (10.0, 0.0, 0.0),
            (15.0, 0.0, 0.0),
        ]);
        let r = ranges_to(&line, (3.0, 4.0, 0.0), 0.3);
        assert!(matches!(
            solve_fix(&line, &r, None, &cfg),
            Err(MultilatError::CollinearAnchors { .. })
        ));
        let two = anchors(&[(0.0, 0.0, 0.0), (5.0, 0.0, 0.0)]);
        assert_eq!(
            solve_fix(&two, &ranges_to(&two, (1.0, 1.0, 0.0), 0.3), None, &cfg),
            Err(MultilatError::TooFewAnchors {
                usable: 2,
                needed: 3
            })
        );
        // Same anchor three times is one anchor.
        let a = anchors(&[(0.0, 0.0, 0.0), (5.0, 0.0, 0.0), (0.0, 5.0, 0.0)]);
        let mut r = ranges_to(&a, (1.0, 1.0, 0.0), 0.3);
        r[1].anchor = "A1".into();
        r[2].distance_m = f64::NAN;
        assert!(matches!(
            solve_fix(&a, &r, None, &cfg),
            Err(MultilatError::TooFewAnchors { usable: 1, .. })
        ));
        // Device far outside a tiny triangle: ill-conditioned, not NaN.
        let tiny = anchors(&[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]);
        let res = solve_fix(
            &tiny,
            &ranges_to(&tiny, (600.0, 600.0, 0.0), 0.3),
            None,
            &cfg,
        );
        assert!(
            matches!(res, Err(MultilatError::IllConditioned { .. })),
            "{res:?}"
        );
    }

    #[test]
    fn covariance_scales_with_inconsistent_ranges() {
        let a = anchors(&CORRIDOR);
        let cfg = MultilatConfig::default();
        let clean = ranges_to(&a, (5.0, -20.0, 1.2), 0.3);
        let mut noisy = clean.clone();
        // Offsets no position shift can absorb (not a pattern across the corridor).
        let offsets_m = [0.8, -0.5, -0.9, 0.6, 0.4, -0.7, 0.9, -0.6];
        for (r, e) in noisy.iter_mut().zip(offsets_m) {
            r.distance_m += e;
        }
        let f0 = solve_fix(&a, &clean, None, &cfg).unwrap();
        let f1 = solve_fix(&a, &noisy, None, &cfg).unwrap();
        assert!(
            f1.cov[0][0] > 2.0 * f0.cov[0][0],
            "{:?} vs {:?}",
            f1.cov,
            f0.cov
        );
    }

    #[test]
    fn prior_start_picks_the_right_mirror() {
        // Nearly collinear anchors (just above the spread limit): two mirror solutions.
        let a = anchors(&[(0.0, 0.0, 0.0), (10.0, 0.3, 0.0), (20.0, 0.0, 0.0)]);
        let r = ranges_to(&a, (8.0, -6.0, 0.0), 0.3);
        let f = solve_fix(
            &a,
            &r,
            Some(&Prior { x: 8.0, y: -5.0 }),
            &MultilatConfig::default(),
        )
        .unwrap();
        assert!(
            (f.x - 8.0).abs() < 0.05 && (f.y + 6.0).abs() < 0.05,
            "{f:?}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn never_nan_and_cov_spd(
            pos in prop::collection::vec((-1e7f64..1e7, -1e7f64..1e7, prop_oneof![Just(0.0), -5.0f64..10.0]), 0..8),
            small in prop::collection::vec((-30.0f64..30.0, -30.0f64..30.0), 0..8),
            dist in prop::collection::vec(prop_oneof![-10.0f64..60.0, any::<f64>()], 8),
            std in prop::collection::vec(prop_oneof![0.0f64..3.0, any::<f64>()], 8),
            use_small in any::<bool>(),
            prior in prop::option::of((-50.0f64..50.0, -50.0f64..50.0)),
        ) {
            let pts: Vec<(f64, f64, f64)> = if use_small {
                small.iter().zip(&pos).map(|(s, p)| (s.0, s.1, p.2)).collect()
            } else {
                pos.clone()
            };
            let a = anchors(&pts);
            let r: Vec<AnchorRange> = a.iter().enumerate().map(|(i, a)| AnchorRange {
                anchor: a.id.clone(), distance_m: dist[i], std_m: std[i], n_used: 1, n_rejected: 0,
                bias_unknown: false,
            }).collect();
            let prior = prior.map(|(x, y)| Prior { x, y });
            if let Ok(f) = solve_fix(&a, &r, prior.as_ref(), &MultilatConfig::default()) {
                prop_assert!(f.x.is_finite() && f.y.is_finite() && f.gdop.is_finite());
                prop_assert!(f.z.is_none_or(|z| z.is_finite()));
                prop_assert!(f.cov[0][1] == f.cov[1][0]);
                let det = f.cov[0][0] * f.cov[1][1] - f.cov[0][1] * f.cov[1][0];
                prop_assert!(f.cov[0][0] > 0.0 && f.cov[1][1] > 0.0 && det > 0.0, "{:?}", f.cov);
                prop_assert!(f.residuals_m.iter().all(|v| v.is_finite()));
                prop_assert!(f.anchors_used.len() >= 3);
            }
        }
    }
}
