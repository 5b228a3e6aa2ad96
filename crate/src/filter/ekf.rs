//! The tracker's extended Kalman filter: position, heading bias, stride scale and a range
//! bias per anchor.
//!
//! State `x = [p_x, p_y, b, k, β_1 … β_M]ᵀ`: position in the site frame (m), heading bias b
//! (rad, measured − true bearing), stride scale error k (true stride = (1 + k)·profile
//! stride) and the range bias β_j of the anchor in bias slot j (m, measured − true range;
//! M = [`MAX_RANGE_BIASES`]), for anchors whose bias the site file does not have.
//! Heading error is mostly a bias (magnetic disturbances, the phone held at an angle), and
//! stride error mostly a scale (an uncalibrated gait profile is 20–30 % long, thesis §4.1),
//! so both are states: their uncertainty makes the position covariance grow with distance,
//! and fixes estimate them through the correlations the steps build up.
//!
//! Step model (PDR, thesis §3; DESIGN.md "Coordinates"): with measured site bearing ψ and
//! profile stride s,
//!   p_x' = p_x + (1 + k)·s·sin(ψ − b),  p_y' = p_y + (1 + k)·s·cos(ψ − b),
//! Jacobian F = ∂f/∂x, and per-step noise Q = σ_s²·u·uᵀ + s²·σ_ψ²·n·nᵀ on position
//! (u along the step, n across it; DESIGN.md, "Kalman filter"), plus slow random walks of
//! b and k. Between steps, a position random walk of spectral density q (m²/s) stands for
//! motion the step detector does not see.
//!
//! Range biases (state augmentation for coloured measurement noise, Bryson & Henrikson,
//! "Estimation using sampled data containing sequentially correlated noise", J. Spacecraft
//! 5(6), 1968): an RTT/FTM access point whose offset was never calibrated (`tofu calibrate
//! range-bias`) gives ranges that are all off by the same 0.5–2.5 m. Taken as white noise,
//! that offset pulls the position and the filter averages it down, so the estimate is wrong
//! and sure of itself; as a state, the offset is learned as the user walks past the anchor
//! (the geometry changes, the offset does not). Ranges from calibrated anchors and from raw
//! ToF echoes (calibrated by ref0 per rate) take no state: on the calibrated canteen walks
//! such states cost accuracy (README, "Tried and not adopted").
//! Each β_j is a first-order Gauss–Markov process, β' = φ·β + w, φ = e^{−Δt/τ},
//! Var w = σ_β²·(1 − φ²) (stationary variance σ_β², correlation time τ), and a range of the
//! anchor in slot j measures h(x) = |p − a| + β_j. With σ_β = 0 the slots stay at zero with
//! zero covariance and the filter is the plain 4-state one.

use core::ops::AddAssign;

use nalgebra::{Matrix2, Matrix4, SMatrix, SVector, Vector2, Vector4};

/// Anchors with a range-bias state (the first ones of the site; later anchors' ranges are
/// fused with white noise only).
pub const MAX_RANGE_BIASES: usize = 8;
/// Number of states.
pub const N: usize = 4 + MAX_RANGE_BIASES;
/// Index of the heading bias state.
pub const IDX_BIAS: usize = 2;
/// Index of the stride scale state.
pub const IDX_SCALE: usize = 3;
/// Index of the first range-bias state.
pub const IDX_RANGE_BIAS: usize = 4;

/// State vector.
pub type StateVec = SVector<f64, N>;
/// State covariance.
pub type StateCov = SMatrix<f64, N, N>;

/// Default stationary 1-sigma of the range-bias states, m. The states are used only for
/// anchors whose bias the site file does not have (`bias_m`, `bias_by_device_m`): Android
/// RTT / 802.11mc ranges run +0.5 to +2.5 m long per access point and phone (the shared
/// canteen walks: +0.9 to +2.5 m for one phone, more for the other; the simulator draws
/// U(0.5, 2.5) m), so a zero-mean prior of 1.5 m covers them.
pub const RANGE_BIAS_STD_M: f64 = 1.5;
/// Largest range-bias prior accepted, m (a larger one switches the states off rather than
/// overflow the covariance).
pub const MAX_RANGE_BIAS_STD_M: f64 = 1000.0;
/// Default correlation time of the range-bias states, s: an access point's offset comes
/// from its chipset and antenna path, so it is nearly constant; 1000 s lets it drift by
/// ≈ 0.07 m/√s (σ·√(2/τ)).
pub const RANGE_BIAS_TIME_S: f64 = 1000.0;

/// The variance of a range-bias prior `std_m`, when it switches the states on (a finite
/// std in (0, [`MAX_RANGE_BIAS_STD_M`]]).
fn range_bias_var(std_m: f64) -> Option<f64> {
    (std_m.is_finite() && std_m > 0.0 && std_m <= MAX_RANGE_BIAS_STD_M).then_some(std_m * std_m)
}

/// Filter state and covariance, as a value (adskalman's `StateAndCovariance`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// `[p_x (m), p_y (m), b (rad), k (1), β_1 (m) … β_M (m)]`.
    pub x: StateVec,
    /// Covariance of `x`, N×N, symmetric positive semi-definite (positive definite on the
    /// states in use).
    pub p: StateCov,
}

/// Process-noise parameters. Every standard deviation is a 1-sigma, named by unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// White stride noise, as a fraction of the stride (1).
    pub stride_white_frac: f64,
    /// Heading bias random walk, rad/√s.
    pub bias_walk_rad_per_sqrt_s: f64,
    /// Stride-scale random walk, 1/√s.
    pub scale_walk_per_sqrt_s: f64,
    /// Heading-bias random walk per distance walked, rad/√m: indoor magnetic disturbances
    /// are fixed in space, so the compass bias changes as the user walks through them.
    pub bias_walk_rad_per_sqrt_m: f64,
    /// Position random walk while moving without detected steps, m/√s.
    pub pos_walk_moving_m_per_sqrt_s: f64,
    /// Position random walk while walking (steps coming), m/√s, on top of the per-step
    /// terms: between two heel strikes the walker moves continuously while the step model
    /// moves the position a stride at once, so the position is off by up to a stride.
    pub pos_walk_walking_m_per_sqrt_s: f64,
    /// Position random walk while standing still, m/√s.
    pub pos_walk_still_m_per_sqrt_s: f64,
    /// Stationary 1-sigma of each anchor's range bias state, m (0: no range-bias states).
    pub range_bias_std_m: f64,
    /// Correlation time of the range bias states, s.
    pub range_bias_time_s: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        Self {
            // Step-to-step stride variation of a steady walker is ~5 % (thesis §4.1.2 used
            // exponential smoothing because single strides scatter that much).
            stride_white_frac: 0.05,
            // Indoor magnetic disturbances and hand motion change the bias over tens of
            // seconds: 1°/√s gives ~10° after 100 s.
            bias_walk_rad_per_sqrt_s: 1.0_f64.to_radians(),
            scale_walk_per_sqrt_s: 0.002,
            // Compass bends of 5–30° over corridors of ~10 m (thesis §2.3; the simulator
            // injects the same): 3°/√m gives ≈ 10° after 10 m.
            bias_walk_rad_per_sqrt_m: 3.0_f64.to_radians(),
            // A shuffling user (no steps) can drift ~0.3 m/s.
            pos_walk_moving_m_per_sqrt_s: 0.3,
            // The walker is anywhere within the step in progress, uniformly: a variance of
            // s²/12 per step period, i.e. s·√(f/12) m/√s; the default profile at 1.8 steps/s
            // (s = 0.85 m) gives 0.33. Without it the fused filter is over-confident (NEES
            // 5.0 for 2 on the simulated testbed, 20 seeds; 2.6 with it) and the ILC 2-sigma
            // coverage is 80 % (90 % with it).
            pos_walk_walking_m_per_sqrt_s: 0.3,
            // A user standing still shifts weight and moves the phone in hand, and "still"
            // is judged from a quiet accelerometer, which a slow shuffle (the canteen
            // walker, ~0.05 m/s) also gives: 0.1 m/√s ≈ 1 m after 100 s.
            pos_walk_still_m_per_sqrt_s: 0.1,
            range_bias_std_m: RANGE_BIAS_STD_M,
            range_bias_time_s: RANGE_BIAS_TIME_S,
        }
    }
}

/// What the user is doing, for the position random walk between inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// No step for a while and a quiet accelerometer.
    Still,
    /// Steps are coming (until `TrackerConfig::still_after_s` after the last one).
    Walking,
    /// No step for a while, but the accelerometer shows motion (a shuffling user).
    Unseen,
}

impl ProcessNoise {
    /// The noise of the steps alone, white stride noise `stride_white_frac`: no random walks,
    /// range-bias states off (as a bound or an oracle with known inputs wants it).
    pub fn steps_only(stride_white_frac: f64) -> Self {
        Self {
            stride_white_frac,
            bias_walk_rad_per_sqrt_s: 0.0,
            scale_walk_per_sqrt_s: 0.0,
            bias_walk_rad_per_sqrt_m: 0.0,
            pos_walk_moving_m_per_sqrt_s: 0.0,
            pos_walk_still_m_per_sqrt_s: 0.0,
            pos_walk_walking_m_per_sqrt_s: 0.0,
            range_bias_std_m: 0.0,
            range_bias_time_s: 1.0,
        }
    }

    /// The position random walk that applies, m/√s.
    pub fn pos_walk_m_per_sqrt_s(&self, motion: Motion) -> f64 {
        match motion {
            Motion::Still => self.pos_walk_still_m_per_sqrt_s,
            Motion::Walking => self.pos_walk_walking_m_per_sqrt_s,
            Motion::Unseen => self.pos_walk_moving_m_per_sqrt_s,
        }
    }
}

impl Estimate {
    /// An estimate at `pos` with position std `pos_std_m`, heading-bias std `bias_std_rad`
    /// and stride-scale std `scale_std`; the range-bias states are off (zero, with zero
    /// covariance) until [`with_range_bias_std`](Self::with_range_bias_std).
    pub fn new(pos: Vector2<f64>, pos_std_m: f64, bias_std_rad: f64, scale_std: f64) -> Self {
        let mut p = StateCov::zeros();
        p.fixed_view_mut::<4, 4>(0, 0)
            .copy_from(&Matrix4::from_diagonal(&Vector4::new(
                pos_std_m * pos_std_m,
                pos_std_m * pos_std_m,
                bias_std_rad * bias_std_rad,
                scale_std * scale_std,
            )));
        let mut x = StateVec::zeros();
        x[0] = pos.x;
        x[1] = pos.y;
        Self { x, p }
    }

    /// Starts every range-bias state at zero with its stationary variance `std_m`² (the
    /// anchors' calibrated biases are already removed; what is left is unknown).
    pub fn with_range_bias_std(mut self, std_m: f64) -> Self {
        let var = range_bias_var(std_m).unwrap_or(0.0);
        for j in 0..MAX_RANGE_BIASES {
            let i = IDX_RANGE_BIAS + j;
            self.x[i] = 0.0;
            for c in 0..N {
                self.p[(i, c)] = 0.0;
                self.p[(c, i)] = 0.0;
            }
            self.p[(i, i)] = var;
        }
        self
    }

    /// Range-bias state of slot `j`, m (0 for a slot out of range).
    pub fn range_bias_m(&self, j: usize) -> f64 {
        if j < MAX_RANGE_BIASES {
            self.x[IDX_RANGE_BIAS + j]
        } else {
            0.0
        }
    }

    /// Position, m.
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.x[0], self.x[1])
    }

    /// Position covariance, m².
    pub fn position_cov(&self) -> Matrix2<f64> {
        self.p.fixed_view::<2, 2>(0, 0).into_owned()
    }

    /// 1-sigma semi-major axis of the position ellipse, m: √λ_max of the 2×2 covariance.
    pub fn semi_major_m(&self) -> f64 {
        semi_major_m(&self.position_cov())
    }

    /// Predicts one step of profile stride `stride_m` along measured site bearing
    /// `bearing_rad`, with white heading noise `heading_std_rad`.
    pub fn predict_step(
        &mut self,
        stride_m: f64,
        bearing_rad: f64,
        heading_std_rad: f64,
        noise: &ProcessNoise,
    ) {
        if !(stride_m.is_finite() && bearing_rad.is_finite() && heading_std_rad.is_finite()) {
            return;
        }
        let (b, k) = (self.x[IDX_BIAS], self.x[IDX_SCALE]);
        let psi = bearing_rad - b;
        let (sn, cs) = (libm::sin(psi), libm::cos(psi));
        let s_true = (1.0 + k).max(0.0) * stride_m;
        // f(x): p' = p + (1+k)·s·[sin ψ, cos ψ]
        self.x[0] += s_true * sn;
        self.x[1] += s_true * cs;
        // F = ∂f/∂x; ∂p'/∂b = (1+k)·s·[−cos ψ, sin ψ], ∂p'/∂k = s·[sin ψ, cos ψ]; the
        // range biases do not move with a step, so F = diag(F₄, I) and only the first four
        // rows and columns of P change.
        #[rustfmt::skip]
        let f = Matrix4::new(
            1.0, 0.0, -s_true * cs, stride_m * sn,
            0.0, 1.0,  s_true * sn, stride_m * cs,
            0.0, 0.0,  1.0,         0.0,
            0.0, 0.0,  0.0,         1.0,
        );
        // Q = σ_s²·u·uᵀ + s²·σ_ψ²·n·nᵀ, u = [sin ψ, cos ψ], n = [cos ψ, −sin ψ].
        let sig_s = noise.stride_white_frac * s_true;
        let sig_n = s_true * heading_std_rad;
        let u = Vector2::new(sn, cs);
        let n = Vector2::new(cs, -sn);
        let q2 = u * u.transpose() * (sig_s * sig_s) + n * n.transpose() * (sig_n * sig_n);
        let mut q = Matrix4::zeros();
        q.fixed_view_mut::<2, 2>(0, 0).copy_from(&q2);
        // Bias random walk over the distance of this step.
        q[(IDX_BIAS, IDX_BIAS)] = noise.bias_walk_rad_per_sqrt_m.powi(2) * s_true;
        // P' = F P Fᵀ + Q with F = diag(F₄, I): F₄ applied to the first four rows, then F₄ᵀ to
        // the first four columns; the range-bias block is unchanged.
        let rows = f * self.p.fixed_rows::<4>(0);
        self.p.fixed_rows_mut::<4>(0).copy_from(&rows);
        let cols = self.p.fixed_columns::<4>(0) * f.transpose();
        self.p.fixed_columns_mut::<4>(0).copy_from(&cols);
        self.p.fixed_view_mut::<4, 4>(0, 0).add_assign(&q);
        self.symmetrize();
    }

    /// Predicts `dt_s` seconds of time: random walks of position, heading bias and stride
    /// scale, Q = diag(q_pos·dt, q_pos·dt, q_b·dt, q_k·dt), q_pos by what the user is doing
    /// (see [`ProcessNoise`]); the range biases decay towards zero as Gauss–Markov
    /// processes (module doc): β' = φ·β, P' = Φ P Φᵀ + Q_β, Φ = diag(1, 1, 1, 1, φ, …, φ).
    pub fn predict_time(&mut self, dt_s: f64, motion: Motion, noise: &ProcessNoise) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let pw = noise.pos_walk_m_per_sqrt_s(motion);
        let qp = pw * pw * dt_s;
        self.p[(0, 0)] += qp;
        self.p[(1, 1)] += qp;
        self.p[(2, 2)] += noise.bias_walk_rad_per_sqrt_s.powi(2) * dt_s;
        self.p[(3, 3)] += noise.scale_walk_per_sqrt_s.powi(2) * dt_s;
        if let Some(var) = range_bias_var(noise.range_bias_std_m) {
            // τ = ∞: a random constant (φ = 1); τ ≤ 0 or NaN: white (φ = 0).
            let tau = noise.range_bias_time_s;
            let phi = if tau > 0.0 {
                libm::exp(-dt_s / tau)
            } else {
                0.0
            };
            // Only the slots `with_range_bias_std` switched on (zero variance: off).
            for i in IDX_RANGE_BIAS..N {
                if !(self.p[(i, i)] > 0.0) {
                    continue;
                }
                self.x[i] *= phi;
                for c in 0..N {
                    self.p[(i, c)] *= phi;
                    self.p[(c, i)] *= phi;
                }
                self.p[(i, i)] += var * (1.0 - phi * phi);
            }
        }
    }

    /// Keeps P exactly symmetric (numerical hygiene after each update).
    pub fn symmetrize(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

/// Result of a measurement update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UpdateOutcome {
    /// The measurement was fused; `nis` is its normalised innovation squared.
    Applied {
        /// Normalised innovation squared, yᵀS⁻¹y.
        nis: f64,
    },
    /// Rejected by the Mahalanobis gate (likely non-line-of-sight or a wrong fix).
    Gated {
        /// Normalised innovation squared that exceeded the gate.
        nis: f64,
    },
    /// Not usable (non-finite, singular, degenerate geometry).
    Invalid,
}

impl UpdateOutcome {
    /// True when the measurement changed the estimate.
    pub fn applied(&self) -> bool {
        matches!(self, UpdateOutcome::Applied { .. })
    }
}

/// A range to a fixed anchor, ready for the filter (bias already removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeObs {
    /// Anchor position in the site frame, m.
    pub anchor_x_m: f64,
    /// Anchor position, m.
    pub anchor_y_m: f64,
    /// Height difference anchor − device, m (0 for 2D ranges).
    pub dz_m: f64,
    /// Measured range, m.
    pub distance_m: f64,
    /// 1-sigma, m.
    pub std_m: f64,
    /// Range-bias state of this anchor (its index among the site's anchors, when below
    /// [`MAX_RANGE_BIASES`]); None: the range error is taken as white.
    pub bias_slot: Option<usize>,
}

impl Estimate {
    /// Restarts the position at `z` with covariance `r` (m, m²), uncorrelated with the other
    /// states, which keep their values and covariances: for an estimate that has left its
    /// own uncertainty (the tracker's fixes gated several times in a row). A
    /// non-finite `z` or `r` leaves the estimate as it is and returns false.
    pub fn reset_position(&mut self, z: Vector2<f64>, r: Matrix2<f64>) -> bool {
        if !(z.iter().all(|v| v.is_finite()) && r.iter().all(|v| v.is_finite())) {
            return false;
        }
        self.x[0] = z.x;
        self.x[1] = z.y;
        for i in 0..2 {
            for j in 0..N {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
        }
        self.p.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
        true
    }

    /// Fuses a position fix z with covariance R (m²). H = [I₂ 0].
    /// Gate: reject when yᵀS⁻¹y > `gate_nis` (χ²₂: 13.8 is the 99.9 % point), S = H P Hᵀ + R.
    ///
    /// The update itself runs as two scalar updates on the whitened fix (R = L Lᵀ, Cholesky;
    /// z' = L⁻¹ z, H' = L⁻¹ H, unit noise): for a linear H this is exactly the joint update
    /// x + K y, K = P Hᵀ S⁻¹ (Bierman, "Factorization methods for discrete sequential
    /// estimation", 1977, ch. II), and each step uses the Joseph form (see [`Self::scalar`]).
    pub fn update_position(
        &mut self,
        z: Vector2<f64>,
        r: Matrix2<f64>,
        gate_nis: f64,
    ) -> UpdateOutcome {
        if !(z.iter().all(|v| v.is_finite()) && r.iter().all(|v| v.is_finite())) {
            return UpdateOutcome::Invalid;
        }
        let y = z - self.position();
        let s = self.position_cov() + r;
        let Some(s_inv) = s.try_inverse() else {
            return UpdateOutcome::Invalid;
        };
        let nis = (y.transpose() * s_inv * y)[(0, 0)];
        if !nis.is_finite() || nis < 0.0 {
            return UpdateOutcome::Invalid;
        }
        if nis > gate_nis {
            return UpdateOutcome::Gated { nis };
        }
        // Cholesky of R: l₁₁ = √r₁₁, l₂₁ = r₂₁/l₁₁, l₂₂ = √(r₂₂ − l₂₁²).
        let l11 = r[(0, 0)].sqrt();
        let l21 = 0.5 * (r[(0, 1)] + r[(1, 0)]) / l11;
        let l22 = (r[(1, 1)] - l21 * l21).sqrt();
        if !(l11 > 0.0 && l22 > 0.0) {
            return UpdateOutcome::Invalid;
        }
        // Row 1: z'₁ = z_x / l₁₁, h'₁ = [1/l₁₁, 0].
        let (h1x, z1) = (1.0 / l11, z.x / l11);
        let (pht, s1) = self.pht(h1x, 0.0, None, 1.0);
        self.scalar(&pht, s1, z1 - h1x * self.x[0], 1.0);
        // Row 2: z'₂ = (z_y − l₂₁ z'₁) / l₂₂, h'₂ = [−l₂₁/(l₁₁ l₂₂), 1/l₂₂].
        let (h2x, h2y) = (-l21 / (l11 * l22), 1.0 / l22);
        let z2 = (z.y - l21 * z1) / l22;
        let (pht, s2) = self.pht(h2x, h2y, None, 1.0);
        self.scalar(&pht, s2, z2 - h2x * self.x[0] - h2y * self.x[1], 1.0);
        UpdateOutcome::Applied { nis }
    }

    /// P Hᵀ and the innovation variance s = H P Hᵀ + r for a sparse
    /// H = [h_x, h_y, 0, 0, … 1 (state `slot`) …].
    fn pht(&self, hx: f64, hy: f64, slot: Option<usize>, r: f64) -> (StateVec, f64) {
        let mut pht: StateVec = self.p.column(0) * hx + self.p.column(1) * hy;
        if let Some(i) = slot {
            pht += self.p.column(i);
        }
        let s = hx * pht[0] + hy * pht[1] + slot.map_or(0.0, |i| pht[i]) + r;
        (pht, s)
    }

    /// One scalar update with `pht` = P Hᵀ, innovation variance `s` = H P Hᵀ + r (> 0),
    /// innovation `y` and noise variance `r`: K = P Hᵀ / s, x = x + K y, and the Joseph form
    /// P' = (I − KH) P (I − KH)ᵀ + K r Kᵀ (Bucy & Joseph 1968; FilterPy `update`), which
    /// stays symmetric positive semi-definite under rounding. It is computed without the
    /// N×N matrix I − KH: A = (I − KH) P = P − K (PHᵀ)ᵀ, A Hᵀ = PHᵀ − K (s − r), then
    /// P' = A − (A Hᵀ) Kᵀ + r K Kᵀ: O(N²).
    fn scalar(&mut self, pht: &StateVec, s: f64, y: f64, r: f64) {
        let k = pht / s;
        self.x += k * y;
        let a = self.p - k * pht.transpose();
        let aht = pht - k * (s - r);
        self.p = a - aht * k.transpose() + k * k.transpose() * r;
        self.symmetrize();
    }

    /// Fuses one range (EKF, SAIL-style range-level fusion: works with one or two anchors).
    /// h(x) = √((p_x − a_x)² + (p_y − a_y)² + Δz²) + β_j, H = [(p_x − a_x)/ρ, (p_y − a_y)/ρ,
    /// 0, 0, 0 … 1 (slot j) … 0], ρ the geometric range; β_j only when the range has a bias
    /// slot.
    /// Gate: reject when y²/S > `gate_nis` (χ²₁: 10.8 is the 99.9 % point).
    pub fn update_range(&mut self, obs: &RangeObs, gate_nis: f64) -> UpdateOutcome {
        let vals = [
            obs.anchor_x_m,
            obs.anchor_y_m,
            obs.dz_m,
            obs.distance_m,
            obs.std_m,
        ];
        if !vals.iter().all(|v| v.is_finite()) || obs.std_m <= 0.0 {
            return UpdateOutcome::Invalid;
        }
        let (dx, dy) = (self.x[0] - obs.anchor_x_m, self.x[1] - obs.anchor_y_m);
        let pred = (dx * dx + dy * dy + obs.dz_m * obs.dz_m).sqrt();
        if pred < 1e-3 {
            // At the anchor the direction is undefined: no information on position.
            return UpdateOutcome::Invalid;
        }
        let (hx, hy) = (dx / pred, dy / pred);
        let slot = obs
            .bias_slot
            .filter(|&j| j < MAX_RANGE_BIASES)
            .map(|j| IDX_RANGE_BIAS + j);
        let expected = pred + slot.map_or(0.0, |i| self.x[i]);
        let y = obs.distance_m - expected;
        let r = obs.std_m * obs.std_m;
        let (pht, s) = self.pht(hx, hy, slot, r);
        if !(s > 0.0) {
            return UpdateOutcome::Invalid;
        }
        let nis = y * y / s;
        if nis > gate_nis {
            return UpdateOutcome::Gated { nis };
        }
        self.scalar(&pht, s, y, r);
        UpdateOutcome::Applied { nis }
    }
}

/// √λ_max of a 2×2 symmetric covariance, m.
pub fn semi_major_m(c: &Matrix2<f64>) -> f64 {
    let (a, b, d) = (c[(0, 0)], c[(0, 1)], c[(1, 1)]);
    let tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (tr + disc).max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_moves_along_bearing() {
        let mut e = Estimate::new(Vector2::new(1.0, 2.0), 0.5, 0.1, 0.1);
        let noise = ProcessNoise::default();
        e.predict_step(0.8, core::f64::consts::FRAC_PI_2, 0.05, &noise);
        assert!((e.x[0] - 1.8).abs() < 1e-12 && (e.x[1] - 2.0).abs() < 1e-12);
        // East-going step: the bias uncertainty spreads across the track (y).
        let c = e.position_cov();
        assert!(c[(1, 1)] > c[(0, 0)] - 0.01, "{c}");
    }

    #[test]
    fn bias_makes_uncertainty_grow_linearly_with_distance() {
        let noise = ProcessNoise {
            stride_white_frac: 0.0,
            bias_walk_rad_per_sqrt_m: 0.0,
            ..Default::default()
        };
        let mut e = Estimate::new(Vector2::zeros(), 0.0, 0.1, 0.0);
        for _ in 0..100 {
            e.predict_step(1.0, 0.0, 0.0, &noise);
        }
        // 100 m along north with σ_b = 0.1 rad: cross-track σ = 10 m (linear, not √N).
        assert!(
            (e.p[(0, 0)].sqrt() - 10.0).abs() < 1e-9,
            "{}",
            e.p[(0, 0)].sqrt()
        );
        assert!(e.p[(1, 1)] < 1e-9);
    }

    #[test]
    fn position_update_pulls_and_shrinks() {
        let mut e = Estimate::new(Vector2::new(0.0, 0.0), 2.0, 0.1, 0.1);
        let out = e.update_position(Vector2::new(1.0, 0.0), Matrix2::identity() * 4.0, 13.8);
        assert!(out.applied());
        // Equal variances: halfway, variance halved.
        assert!((e.x[0] - 0.5).abs() < 1e-12);
        assert!((e.p[(0, 0)] - 2.0).abs() < 1e-12);
        let gated = e.update_position(Vector2::new(100.0, 0.0), Matrix2::identity(), 13.8);
        assert!(matches!(gated, UpdateOutcome::Gated { .. }));
        assert!((e.x[0] - 0.5).abs() < 1e-12, "gated fix leaves the state");
        let bad = e.update_position(Vector2::new(f64::NAN, 0.0), Matrix2::identity(), 13.8);
        assert_eq!(bad, UpdateOutcome::Invalid);
    }

    #[test]
    fn ranges_from_three_anchors_converge() {
        let anchors: [(f64, f64); 3] = [(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)];
        let truth: (f64, f64) = (3.0, 4.0);
        let mut e = Estimate::new(Vector2::new(5.0, 5.0), 5.0, 0.1, 0.1);
        for _ in 0..5 {
            for a in anchors {
                let d = ((truth.0 - a.0).powi(2) + (truth.1 - a.1).powi(2)).sqrt();
                let obs = RangeObs {
                    anchor_x_m: a.0,
                    anchor_y_m: a.1,
                    dz_m: 0.0,
                    distance_m: d,
                    std_m: 0.1,
                    bias_slot: None,
                };
                assert!(e.update_range(&obs, 1e9).applied());
            }
        }
        assert!(
            (e.x[0] - 3.0).abs() < 0.05 && (e.x[1] - 4.0).abs() < 0.05,
            "{}",
            e.x
        );
        assert!(e.semi_major_m() < 0.2);
    }

    /// Four anchors around a 10 m square, the walker going round it; anchor 0's ranges
    /// run 1.5 m long and the site does not know it.
    fn biased_square_walk(slot: Option<usize>, noise: &ProcessNoise) -> (Estimate, f64) {
        let anchors = [(-2.0, -2.0), (12.0, -2.0), (12.0, 12.0), (-2.0, 12.0)];
        let mut e = Estimate::new(Vector2::new(0.0, 0.0), 0.3, 0.01, 0.01)
            .with_range_bias_std(noise.range_bias_std_m);
        let (mut p, mut worst) = (Vector2::new(0.0, 0.0), 0.0_f64);
        for k in 0..200 {
            // 0.5 m steps: north, east, south, west, 20 steps each side, twice round.
            let b = match (k / 20) % 4 {
                0 => 0.0,
                1 => core::f64::consts::FRAC_PI_2,
                2 => core::f64::consts::PI,
                _ => -core::f64::consts::FRAC_PI_2,
            };
            p += Vector2::new(libm::sin(b), libm::cos(b)) * 0.5;
            e.predict_step(0.5, b, 0.01, noise);
            e.predict_time(0.5, Motion::Walking, noise);
            for (j, a) in anchors.iter().enumerate() {
                let d = ((p.x - a.0).powi(2) + (p.y - a.1).powi(2)).sqrt();
                let obs = RangeObs {
                    anchor_x_m: a.0,
                    anchor_y_m: a.1,
                    dz_m: 0.0,
                    distance_m: d + if j == 0 { 1.5 } else { 0.0 },
                    std_m: 0.2,
                    bias_slot: slot.filter(|_| j == 0),
                };
                e.update_range(&obs, 1e9);
            }
            if k >= 100 {
                worst = worst.max((e.position() - p).norm());
            }
        }
        (e, worst)
    }

    #[test]
    fn an_unknown_range_bias_is_learned_while_walking() {
        let noise = ProcessNoise::default();
        let (e, worst) = biased_square_walk(Some(0), &noise);
        assert!(
            (e.range_bias_m(0) - 1.5).abs() < 0.1,
            "bias {}",
            e.range_bias_m(0)
        );
        assert!(worst < 0.15, "second lap, worst position error {worst}");
        // The same ranges without the state pull the position off.
        let (_, worst_white) = biased_square_walk(None, &noise);
        assert!(worst_white > 0.4, "{worst_white}");
        // Slots not used keep their prior and no correlation with the position.
        assert!((e.p[(IDX_RANGE_BIAS + 1, IDX_RANGE_BIAS + 1)] - 1.5f64.powi(2)).abs() < 1e-9);
        assert!(e.p[(0, IDX_RANGE_BIAS + 1)].abs() < 1e-12);
    }

    #[test]
    fn range_bias_states_off_leave_the_filter_unchanged() {
        let noise = ProcessNoise {
            range_bias_std_m: 0.0,
            ..Default::default()
        };
        let (with_slot, _) = biased_square_walk(Some(0), &noise);
        let (without, _) = biased_square_walk(None, &noise);
        assert!((with_slot.x - without.x).amax() < 1e-12);
        assert!((with_slot.p - without.p).amax() < 1e-12);
        assert_eq!(with_slot.range_bias_m(0), 0.0);
        assert!(
            with_slot
                .p
                .fixed_view::<MAX_RANGE_BIASES, MAX_RANGE_BIASES>(IDX_RANGE_BIAS, IDX_RANGE_BIAS)
                .amax()
                == 0.0
        );
    }

    /// A full, well-conditioned SPD covariance with every cross term non-zero, and a state.
    fn dense_estimate() -> Estimate {
        let mut seed = 0x2545_f491_u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let l = StateCov::from_fn(|_, _| rnd());
        let mut x = StateVec::from_fn(|_, _| rnd());
        x[0] += 3.0;
        x[1] += 4.0;
        Estimate {
            x,
            p: l * l.transpose() * 0.2 + StateCov::identity() * 0.05,
        }
    }

    fn dense_joseph(e: &Estimate, h: &SMatrix<f64, 1, N>, r: f64, y: f64) -> Estimate {
        let s = (h * e.p * h.transpose())[(0, 0)] + r;
        let k = e.p * h.transpose() / s;
        let ikh = StateCov::identity() - k * h;
        Estimate {
            x: e.x + k * y,
            p: ikh * e.p * ikh.transpose() + k * k.transpose() * r,
        }
    }

    #[test]
    fn structured_updates_match_the_dense_formulas() {
        let noise = ProcessNoise::default();
        // Step: F = diag(F₄, I), P' = F P Fᵀ + Q.
        let mut e = dense_estimate();
        let d = e;
        e.predict_step(0.7, 0.4, 0.05, &noise);
        let (b, k) = (d.x[IDX_BIAS], d.x[IDX_SCALE]);
        let psi = 0.4 - b;
        let st = (1.0 + k) * 0.7;
        let mut f = StateCov::identity();
        f[(0, 2)] = -st * psi.cos();
        f[(0, 3)] = 0.7 * psi.sin();
        f[(1, 2)] = st * psi.sin();
        f[(1, 3)] = 0.7 * psi.cos();
        let u = Vector2::new(psi.sin(), psi.cos());
        let n = Vector2::new(psi.cos(), -psi.sin());
        let mut q = StateCov::zeros();
        let q2 = u * u.transpose() * (0.05 * st).powi(2) + n * n.transpose() * (st * 0.05).powi(2);
        q.fixed_view_mut::<2, 2>(0, 0).copy_from(&q2);
        q[(IDX_BIAS, IDX_BIAS)] = noise.bias_walk_rad_per_sqrt_m.powi(2) * st;
        assert!((e.p - (f * d.p * f.transpose() + q)).amax() < 1e-12);
        // Range with a bias slot: the sparse H and the product Joseph form.
        let mut e = dense_estimate();
        let obs = RangeObs {
            anchor_x_m: -2.0,
            anchor_y_m: 1.0,
            dz_m: 0.5,
            distance_m: 6.5,
            std_m: 0.4,
            bias_slot: Some(3),
        };
        let (dx, dy) = (e.x[0] + 2.0, e.x[1] - 1.0);
        let rho = (dx * dx + dy * dy + 0.25).sqrt();
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[0] = dx / rho;
        h[1] = dy / rho;
        h[IDX_RANGE_BIAS + 3] = 1.0;
        let want = dense_joseph(&e, &h, 0.16, 6.5 - rho - e.x[IDX_RANGE_BIAS + 3]);
        assert!(e.update_range(&obs, 1e9).applied());
        assert!((e.x - want.x).amax() < 1e-12 && (e.p - want.p).amax() < 1e-12);
        // A 2-D fix: H = [I₂ 0].
        let mut e = dense_estimate();
        let d = e;
        let (z, r) = (Vector2::new(3.2, 3.9), Matrix2::new(0.3, 0.05, 0.05, 0.2));
        assert!(e.update_position(z, r, 1e9).applied());
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h[(0, 0)] = 1.0;
        h[(1, 1)] = 1.0;
        let s = h * d.p * h.transpose() + r;
        let k = d.p * h.transpose() * s.try_inverse().unwrap();
        let ikh = StateCov::identity() - k * h;
        let p = ikh * d.p * ikh.transpose() + k * r * k.transpose();
        assert!((e.x - (d.x + k * (z - h * d.x))).amax() < 1e-12);
        assert!((e.p - p).amax() < 1e-12);
        // Time: Φ P Φᵀ + Q with φ on the bias states.
        let noise = ProcessNoise {
            range_bias_time_s: 20.0,
            ..Default::default()
        };
        let mut e = dense_estimate();
        let d = e;
        e.predict_time(2.0, Motion::Walking, &noise);
        let phi = (-0.1f64).exp();
        let mut f = StateCov::identity();
        let mut q = StateCov::zeros();
        let pw = noise.pos_walk_walking_m_per_sqrt_s;
        q[(0, 0)] = pw * pw * 2.0;
        q[(1, 1)] = pw * pw * 2.0;
        q[(2, 2)] = noise.bias_walk_rad_per_sqrt_s.powi(2) * 2.0;
        q[(3, 3)] = noise.scale_walk_per_sqrt_s.powi(2) * 2.0;
        for i in IDX_RANGE_BIAS..N {
            f[(i, i)] = phi;
            q[(i, i)] = noise.range_bias_std_m.powi(2) * (1.0 - phi * phi);
        }
        assert!((e.x - f * d.x).amax() < 1e-12);
        assert!((e.p - (f * d.p * f.transpose() + q)).amax() < 1e-12);
    }

    #[test]
    fn range_bias_decays_as_gauss_markov() {
        let noise = ProcessNoise {
            range_bias_std_m: 1.0,
            range_bias_time_s: 10.0,
            ..Default::default()
        };
        let mut e = Estimate::new(Vector2::zeros(), 1.0, 0.1, 0.1).with_range_bias_std(1.0);
        e.x[IDX_RANGE_BIAS] = 2.0;
        e.p[(IDX_RANGE_BIAS, IDX_RANGE_BIAS)] = 0.25;
        e.predict_time(10.0, Motion::Still, &noise);
        // β' = e^{-1}·β; P' = e^{-2}·0.25 + 1·(1 − e^{-2}).
        let phi = (-1.0f64).exp();
        assert!((e.x[IDX_RANGE_BIAS] - 2.0 * phi).abs() < 1e-12);
        let want = phi * phi * 0.25 + (1.0 - phi * phi);
        assert!((e.p[(IDX_RANGE_BIAS, IDX_RANGE_BIAS)] - want).abs() < 1e-12);
    }

    #[test]
    fn semi_major() {
        let c = Matrix2::new(4.0, 0.0, 0.0, 1.0);
        assert!((semi_major_m(&c) - 2.0).abs() < 1e-12);
    }
}
