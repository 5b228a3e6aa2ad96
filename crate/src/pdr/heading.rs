//! Heading: tilt-compensated compass, gyro integration, absolute orientation quaternion.
//!
//! The heading is the magnetic bearing (clockwise from magnetic north, rad, wrapped to
//! [−π, π)) of the phone's *heading axis*: device +y projected on the horizontal plane for a
//! phone held flat or in portrait, blending into −z as the phone is raised upright
//! (DESIGN.md, "Coordinates and units"). Three sources are computed side by side from the
//! same samples ([`HeadingSource`]):
//!
//! - `Quaternion`: the platform's absolute orientation (Android `TYPE_ROTATION_VECTOR`, W3C
//!   `AbsoluteOrientationSensor`), a quaternion rotating device → East-North-Up.
//! - `TiltCompass`: gravity (low-passed accelerometer) and the magnetometer, as Android's
//!   `SensorManager.getRotationMatrix`: East = m × g, North = g × East.
//! - `GyroCompass`: a 1-state Kalman filter on the heading, the gyro's rate about the
//!   vertical as its input, the tilt compass as its measurement, with compass samples gated
//!   out when the field's strength or dip departs from a running reference or when the
//!   innovation is implausible against the gyro's prediction (indoor magnetic disturbances).
//!
//! ## Which source the default uses, and why
//! Measured on the six Microsoft ILC 2.0 walks (site 1, F1, Android OPPO PBCM10; data:
//! github.com/location-competition/indoor-location-competition-20, MIT) against the truth
//! direction of travel, middle half of straight segments ≥ 2 m, one constant offset per
//! source removed leave-one-walk-out (LOWO), 1618 samples (`cargo run --release -p
//! tofu-tests --example heading_eval`; method in `tests/src/heading_eval.rs`), degrees:
//!
//! | source      | raw offset | LOWO mean | LOWO p90 | white std |
//! |-------------|-----------:|----------:|---------:|----------:|
//! | Quaternion  |        5.2 |      10.4 |     30.3 |       6.3 |
//! | TiltCompass |        5.9 |      12.9 |     30.6 |      11.0 |
//! | GyroCompass |        5.8 |      10.7 |     30.8 |       6.1 |
//!
//! The default is `Quaternion`, the lowest LOWO mean, falling back to `GyroCompass`
//! (0.3° behind, a tie within the noise of 21 waypoints) when the platform gives no
//! absolute orientation; both clearly beat the raw tilt compass (half its white scatter).
//! The fused filter is insensitive to its noise figures on these walks (LOWO mean
//! 10.6–10.9° over a 30× range of the gyro's and an 8× range of the compass's starting
//! error), so they stay at their a-priori values; the compass error's correlation time was
//! chosen with these walks in view (README, "Tried and not adopted").

use core::f64::consts::PI;

use crate::angle::wrap_pi;

/// Which estimate [`HeadingFilter::heading_rad`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadingSource {
    /// The platform's absolute orientation quaternion; falls back to `GyroCompass` while
    /// no quaternion newer than [`HeadingConfig::quat_stale_s`] is at hand.
    Quaternion,
    /// Tilt-compensated compass alone (accelerometer + magnetometer).
    TiltCompass,
    /// Gyro integrated about the vertical, corrected by the gated tilt compass.
    GyroCompass,
}

/// Tunable parameters of the heading filter. Times in s, angles in rad.
///
/// The values are set a priori from sensor physics (not fitted to the evaluation walks),
/// except the `white_std_rad` figures, which are the measured within-segment scatter of
/// each source on the ILC walks (see `tests/src/heading_eval.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingConfig {
    /// The source reported by [`HeadingFilter::heading_rad`].
    pub source: HeadingSource,
    /// Time constant of the accelerometer low-pass that gives gravity for the tilt
    /// compass, s. 0.5 s attenuates the ~2 Hz walking bounce about 6× (first-order filter).
    pub gravity_tau_s: f64,
    /// Time constant of the magnetometer low-pass for the tilt compass, s.
    pub mag_tau_s: f64,
    /// Time constant with which the gyro-propagated gravity of the fused filter is pulled
    /// towards the accelerometer, s (longer than `gravity_tau_s`: the gyro carries it).
    pub fused_gravity_tau_s: f64,
    /// Time constant with which the gyro-propagated field of the fused filter is pulled
    /// towards the magnetometer, s (short: noise smoothing only, so disturbances stay steps).
    pub fused_mag_tau_s: f64,
    /// Heading random walk of the gyro prediction, rad/√s: white rate noise, scale and
    /// tilt-integration errors of a phone gyro (≈ 0.3°/s over 10 s).
    pub gyro_heading_rw_rad_per_sqrt_s: f64,
    /// Prior 1-sigma of the gyro's bias about the vertical, rad/s (≈ 0.6°/s, an
    /// uncalibrated MEMS gyro); the filter estimates it from the compass.
    pub gyro_bias_std_rad_s: f64,
    /// Random walk of that bias, rad/s/√s (it drifts with temperature and, about the
    /// vertical, with the phone's tilt).
    pub gyro_bias_rw_rad_s_per_sqrt_s: f64,
    /// RMS error of one compass reading before the filter has measured it, rad: indoor
    /// magnetic disturbances bend the compass by degrees to tens of degrees.
    pub compass_error_std_rad: f64,
    /// Smallest RMS compass error the filter will assume, rad.
    pub compass_error_floor_rad: f64,
    /// Time constant over which the compass error is measured from the innovations, s:
    /// σ_c² is the running mean of ν² − P over the accepted samples (covariance matching,
    /// Mehra, "Approaches to adaptive filtering", IEEE TAC 17(5), 1972), so that a clean
    /// building gets a strong compass and a disturbed one a weak one.
    pub compass_error_adapt_s: f64,
    /// Correlation time of the compass error, s (at least the field low-pass's
    /// `fused_mag_tau_s`). The error is modelled as a first-order Gauss–Markov process
    /// (σ_c, τ_c); below 1/τ_c its spectral density is 2σ_c²τ_c, so a sample taken Δt after
    /// the previous one is a measurement of variance max(2σ_c²τ_c/Δt, σ_c²) (its white
    /// equivalent; Maybeck, *Stochastic Models, Estimation and Control* vol. 1, 1979, ch. 4): the
    /// compass's weight is per second, whatever the sample rate.
    pub compass_error_time_s: f64,
    /// Compass samples whose innovation exceeds this many sigmas of √(P + σ_c²) are
    /// rejected.
    pub innovation_gate_sigma: f64,
    /// Compass samples whose |m| departs from the running reference by more than this
    /// fraction are rejected.
    pub field_norm_gate_frac: f64,
    /// Compass samples whose dip departs from the running reference by more than this are
    /// rejected, rad.
    pub dip_gate_rad: f64,
    /// Time constant of the running |m| and dip references, s.
    pub field_reference_tau_s: f64,
    /// A gyro sample more than this after the previous one is a gap: it is not integrated
    /// (the filter's variance still grows with the elapsed time), s.
    pub max_gyro_gap_s: f64,
    /// After every compass sample has been rejected for this long, the fused heading
    /// restarts from the compass, s (longer than a disturbance passed at walking speed).
    pub max_reject_s: f64,
    /// Without gyro samples for this long, `GyroCompass` follows the compass alone, s.
    pub gyro_stale_s: f64,
    /// A quaternion older than this (vs. the newest sample of any sensor) is stale, s.
    pub quat_stale_s: f64,
    /// Measured 1-sigma white error of each source, rad, indexed
    /// `[Quaternion, TiltCompass, GyroCompass]`.
    pub white_std_rad: [f64; 3],
}

impl Default for HeadingConfig {
    fn default() -> Self {
        Self {
            source: HeadingSource::Quaternion,
            gravity_tau_s: 0.5,
            mag_tau_s: 0.5,
            fused_gravity_tau_s: 2.0,
            fused_mag_tau_s: 0.1,
            gyro_heading_rw_rad_per_sqrt_s: 0.01,
            gyro_bias_std_rad_s: 0.01,
            gyro_bias_rw_rad_s_per_sqrt_s: 1e-4,
            compass_error_std_rad: 10f64.to_radians(),
            compass_error_floor_rad: 2f64.to_radians(),
            compass_error_adapt_s: 10.0,
            compass_error_time_s: 0.1,
            innovation_gate_sigma: 3.0,
            field_norm_gate_frac: 0.1,
            dip_gate_rad: 0.1,
            field_reference_tau_s: 10.0,
            max_gyro_gap_s: 0.5,
            max_reject_s: 10.0,
            gyro_stale_s: 0.5,
            quat_stale_s: 1.0,
            // Measured within-segment scatter on the ILC walks: 6.3°, 11.0°, 6.1°.
            white_std_rad: [0.11, 0.19, 0.106],
        }
    }
}

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn unit(a: V3) -> Option<V3> {
    let n = norm(a);
    (n > 1e-9 && n.is_finite()).then(|| scale(a, 1.0 / n))
}

/// A physically possible sensor vector: finite and below 1e6 in every axis (so products
/// cannot overflow).
fn sane(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite() && x.abs() < 1e6)
}

/// First-order low-pass gain for a step of `dt_s` with time constant `tau_s`:
/// α = 1 − exp(−dt/τ), exact for any sample spacing (a zero-order-hold input).
fn lp_gain(dt_s: f64, tau_s: f64) -> f64 {
    if tau_s <= 0.0 {
        1.0
    } else {
        1.0 - libm::exp(-dt_s / tau_s)
    }
}

fn lp(state: V3, x: V3, a: f64) -> V3 {
    [
        state[0] + a * (x[0] - state[0]),
        state[1] + a * (x[1] - state[1]),
        state[2] + a * (x[2] - state[2]),
    ]
}

/// Rotates a world-fixed vector seen in the device frame after the device turned by the
/// rate `w` (rad/s) for `dt_s`: v' = Rot(−w·dt)·v (Rodrigues' formula, exact for a constant
/// rate over the step).
fn rotate_world_vector(v: V3, w: V3, dt_s: f64) -> V3 {
    let rate = norm(w);
    let theta = -rate * dt_s;
    if rate * dt_s < 1e-12 {
        return v;
    }
    let k = scale(w, 1.0 / rate);
    let (s, c) = (libm::sin(theta), libm::cos(theta));
    let kv = cross(k, v);
    let kd = dot(k, v) * (1.0 - c);
    [
        v[0] * c + kv[0] * s + k[0] * kd,
        v[1] * c + kv[1] * s + k[1] * kd,
        v[2] * c + kv[2] * s + k[2] * kd,
    ]
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let u = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// Bearing of the heading axis from the world axes expressed in device coordinates
/// (`east`, `north`, `up` unit vectors: the rows of the device → ENU rotation matrix).
///
/// Device axis a has world components (east·a, north·a, up·a); its bearing is
/// atan2(east·a, north·a) (Android `getOrientation` azimuth for a = +y). The heading axis
/// is h = ŷ + w·(−ẑ) with w = smoothstep(0.2, 0.6, up·ŷ): pure +y while the top edge is
/// less than ~12° above the horizontal (flat or portrait, tilted forward), blending into
/// −z as the phone is raised upright (then ŷ is near vertical and its horizontal part
/// vanishes while −z points ahead). The horizontal parts of +y and −z point the same way
/// for a phone pitched about its x axis, so the blend does not jump.
pub fn heading_axis_bearing(east: V3, north: V3, up: V3) -> Option<f64> {
    let w = smoothstep(0.2, 0.6, up[1]);
    let h_e = east[1] - w * east[2];
    let h_n = north[1] - w * north[2];
    if (h_e * h_e + h_n * h_n).sqrt() < 1e-3 {
        // Top edge straight down with the blend off (phone upside down): no axis.
        return None;
    }
    let b = libm::atan2(h_e, h_n);
    b.is_finite().then(|| wrap_pi(b))
}

/// World axes (East, North, Up) in device coordinates from gravity and the magnetic field
/// (Android `SensorManager.getRotationMatrix`): Up = ĝ (the accelerometer at rest measures
/// +g upwards), East = (m × g)/|m × g|, North = Up × East. None when either vector is
/// tiny or they are (nearly) parallel.
pub fn enu_from_gravity_mag(g: V3, m: V3) -> Option<(V3, V3, V3)> {
    let up = unit(g)?;
    let e = cross(m, up);
    // |m × ĝ| / |m| = cos(dip): require a horizontal part of ≥ 5% of the field.
    if norm(e) < 0.05 * norm(m) {
        return None;
    }
    let east = unit(e)?;
    let north = cross(up, east);
    Some((east, north, up))
}

/// World axes (rows of the rotation matrix) in device coordinates from a unit quaternion
/// `[x, y, z, w]` rotating device → ENU: R = standard quaternion rotation matrix, rows
/// East, North, Up.
pub fn enu_from_quat(q: [f64; 4]) -> Option<(V3, V3, V3)> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n > 1e-6 && n.is_finite()) {
        return None;
    }
    let [x, y, z, w] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
    #[rustfmt::skip]
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w),       2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w),       1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w),       2.0 * (y * z + x * w),       1.0 - 2.0 * (x * x + y * y)],
    ];
    Some((r[0], r[1], r[2]))
}

/// The fused heading's Kalman state: the heading ψ (rad) and the gyro's bias about the
/// vertical b (rad/s), their covariance P, and the time they refer to (s).
///
/// Time update (the gyro's vertical rate ω_u over Δt; a bearing turns by −(ω_u − b)·Δt):
///   ψ ← ψ − (ω_u − b)·Δt,  F = [[1, Δt], [0, 1]],  P ← F P Fᵀ + Q,
///   Q = [[q_ψ²Δt + q_b²Δt³/3, q_b²Δt²/2], [q_b²Δt²/2, q_b²Δt]]
/// (the exact discretisation of white heading noise q_ψ² and a random-walk bias q_b², so
/// that one long step equals two short ones);
/// measurement update with the compass (H = [1, 0]): S = P₀₀ + R, K = P·Hᵀ/S,
///   x ← x + K·ν, P ← P − K·S·Kᵀ
/// (the standard two-state heading and gyro-bias filter; magnetic heading aiding as in
/// Groves, *Principles of GNSS, Inertial and Multisensor Integrated Navigation Systems*,
/// 2nd ed., 2013, ch. 6 and 16).
#[derive(Debug, Clone, Copy)]
struct HeadingKf {
    psi: f64,
    bias: f64,
    p: [[f64; 2]; 2],
    t: f64,
}

impl HeadingKf {
    /// From a compass reading of variance `var` (rad²): ψ = ψ_c, b = 0 with its prior.
    fn start(psi_c: f64, var: f64, t: f64, cfg: &HeadingConfig) -> Self {
        Self {
            psi: psi_c,
            bias: 0.0,
            p: [[var, 0.0], [0.0, cfg.gyro_bias_std_rad_s.powi(2)]],
            t,
        }
    }

    /// The heading restarted from a compass reading of variance `var`; the bias estimate
    /// is kept.
    fn restart(&mut self, psi_c: f64, var: f64, t: f64) {
        self.psi = psi_c;
        self.p = [[var, 0.0], [0.0, self.p[1][1]]];
        self.t = self.t.max(t);
    }

    /// Time update to `t`: the gyro's measured rotation `rate_up`·`dt_rate` (rad/s over the
    /// gyro's own sample interval, s), and the bias and the noise over the time since the
    /// state's own (the part of the gyro interval before a compass update was propagated
    /// there already).
    fn predict(&mut self, rate_up: f64, dt_rate: f64, t: f64, cfg: &HeadingConfig) {
        let dt = (t - self.t).max(0.0);
        self.psi = wrap_pi(self.psi - rate_up * dt_rate.max(0.0) + self.bias * dt);
        let [[a, b], [_, d]] = self.p;
        let (qp, qb) = (
            cfg.gyro_heading_rw_rad_per_sqrt_s.powi(2),
            cfg.gyro_bias_rw_rad_s_per_sqrt_s.powi(2),
        );
        let p00 = a + 2.0 * dt * b + dt * dt * d + qp * dt + qb * dt.powi(3) / 3.0;
        let p01 = b + dt * d + qb * dt * dt / 2.0;
        let p11 = d + qb * dt;
        self.p = [[p00, p01], [p01, p11]];
        self.t = self.t.max(t);
    }

    /// Measurement update with the innovation `nu` (rad) of a compass reading of variance
    /// `r` (rad²).
    fn update(&mut self, nu: f64, r: f64) {
        let [[a, b], [_, d]] = self.p;
        let s = a + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let (k0, k1) = (a / s, b / s);
        self.psi = wrap_pi(self.psi + k0 * nu);
        self.bias += k1 * nu;
        self.p = [
            [a - k0 * k0 * s, b - k0 * k1 * s],
            [b - k0 * k1 * s, d - k1 * k1 * s],
        ];
    }
}

/// Fuses gyroscope, magnetometer, gravity and (when present) the absolute orientation
/// quaternion into the phone's magnetic bearing.
#[derive(Debug, Clone)]
pub struct HeadingFilter {
    cfg: HeadingConfig,
    /// Newest time of any accepted sample, s.
    t_latest: Option<f64>,
    // Tilt compass: plain low-passes.
    g_lp: Option<(f64, V3)>,
    m_lp: Option<(f64, V3)>,
    compass_rad: Option<f64>,
    // Fused: gyro-propagated gravity and field, each with the time of its last update.
    g_f: Option<(f64, V3)>,
    m_f: Option<(f64, V3)>,
    t_gyro: Option<f64>,
    /// The fused heading's Kalman state.
    kf: Option<HeadingKf>,
    /// Running references of |m| (µT) and dip (rad), for the disturbance gate.
    field_ref: Option<(f64, f64, f64)>,
    accepted: u64,
    rejected: u64,
    /// Time of the first compass rejection in the current run of rejections, s.
    reject_since: Option<f64>,
    // Quaternion.
    quat: Option<(f64, f64)>,
    /// The compass error's variance measured from the innovations, rad².
    compass_err_var: f64,
}

impl Default for HeadingFilter {
    fn default() -> Self {
        Self::new(HeadingConfig::default())
    }
}

impl HeadingFilter {
    /// A filter with these parameters.
    pub fn new(cfg: HeadingConfig) -> Self {
        Self {
            cfg,
            t_latest: None,
            g_lp: None,
            m_lp: None,
            compass_rad: None,
            g_f: None,
            m_f: None,
            t_gyro: None,
            kf: None,
            field_ref: None,
            accepted: 0,
            rejected: 0,
            reject_since: None,
            quat: None,
            compass_err_var: cfg.compass_error_std_rad.powi(2),
        }
    }

    /// The parameters in use.
    pub fn config(&self) -> &HeadingConfig {
        &self.cfg
    }

    fn touch(&mut self, t: f64) {
        self.t_latest = Some(self.t_latest.map_or(t, |l| l.max(t)));
    }

    /// Low-pass update of `state` with sample `x` at `t`; returns false (and leaves the
    /// state) when `t` does not advance.
    fn lp_update(state: &mut Option<(f64, V3)>, t: f64, x: V3, tau_s: f64) -> bool {
        match state {
            None => {
                *state = Some((t, x));
                true
            }
            Some((t0, v)) => {
                if t <= *t0 {
                    return false;
                }
                let a = lp_gain(t - *t0, tau_s);
                *state = Some((t, lp(*v, x, a)));
                true
            }
        }
    }

    /// Accelerometer sample (m/s², with gravity) at `t` (s).
    pub fn accel(&mut self, t: f64, a: [f64; 3]) {
        if !t.is_finite() || !sane(&a) {
            return;
        }
        let ok1 = Self::lp_update(&mut self.g_lp, t, a, self.cfg.gravity_tau_s);
        let ok2 = Self::lp_update(&mut self.g_f, t, a, self.cfg.fused_gravity_tau_s);
        if ok1 || ok2 {
            self.touch(t);
        }
    }

    /// Gyroscope sample (rad/s) at `t` (s).
    ///
    /// Predicts the fused heading: a rotation about the vertical (unit up û in device
    /// coordinates) at rate ω·û turns every horizontal bearing by −ω·û·dt (bearings are
    /// clockwise, the right-hand rate about Up is counter-clockwise), at any tilt.
    /// P grows by q²·dt (heading random walk).
    pub fn gyro(&mut self, t: f64, w: [f64; 3]) {
        if !t.is_finite() || !sane(&w) {
            return;
        }
        let dt = match self.t_gyro {
            Some(t0) if t <= t0 => return,
            Some(t0) => t - t0,
            None => 0.0,
        };
        self.t_gyro = Some(t);
        self.touch(t);
        if dt > self.cfg.max_gyro_gap_s {
            // A gap: the heading is lost; restart from the next compass sample.
            self.kf = None;
            self.reject_since = None;
            return;
        }
        if dt <= 0.0 {
            return;
        }
        // Propagate the fused gravity and field with the rotation.
        for (_, v) in [&mut self.g_f, &mut self.m_f].into_iter().flatten() {
            *v = rotate_world_vector(*v, w, dt);
        }
        let Some(up) = self.g_f.and_then(|(_, g)| unit(g)) else {
            return;
        };
        let cfg = self.cfg;
        if let Some(kf) = &mut self.kf {
            kf.predict(dot(w, up), dt, t, &cfg);
        }
    }

    /// Magnetometer sample (µT) at `t` (s): updates the tilt compass and corrects the fused
    /// heading with it, unless the sample looks disturbed.
    pub fn mag(&mut self, t: f64, m: [f64; 3]) {
        if !t.is_finite() || !sane(&m) {
            return;
        }
        let ok1 = Self::lp_update(&mut self.m_lp, t, m, self.cfg.mag_tau_s);
        let ok2 = Self::lp_update(&mut self.m_f, t, m, self.cfg.fused_mag_tau_s);
        if !(ok1 || ok2) {
            return;
        }
        self.touch(t);
        if let (Some((_, g)), Some((_, mm))) = (self.g_lp, self.m_lp) {
            if let Some((e, n, u)) = enu_from_gravity_mag(g, mm) {
                if let Some(b) = heading_axis_bearing(e, n, u) {
                    self.compass_rad = Some(b);
                }
            }
        }
        if ok2 {
            self.fused_update(t);
        }
    }

    /// Kalman measurement update of the fused heading with the compass from the
    /// gyro-propagated gravity and field (H = 1, R the white equivalent of the bend for the
    /// time since the previous sample, [`HeadingConfig::compass_error_time_s`]):
    /// ν = wrap(ψ_c − ψ), S = P + R, K = P/S, ψ += K·ν, P = (1 − K)·P,
    /// after the field-strength, dip and innovation (|ν| ≤ k·√(P + σ_b²)) gates.
    fn fused_update(&mut self, t: f64) {
        let (Some((_, g)), Some((_, m))) = (self.g_f, self.m_f) else {
            return;
        };
        let Some((e, n, u)) = enu_from_gravity_mag(g, m) else {
            return;
        };
        let Some(psi_c) = heading_axis_bearing(e, n, u) else {
            return;
        };
        let m_norm = norm(m);
        // Dip: angle of the field below the horizontal, asin(−m·û/|m|).
        let dip = libm::asin((-dot(m, u) / m_norm).clamp(-1.0, 1.0));
        let dt_mag = self.field_ref.map_or(0.0, |(_, _, t0)| t - t0);
        let err_var = self
            .compass_err_var
            .max(self.cfg.compass_error_floor_rad.powi(2));
        let r = if dt_mag > 0.0 {
            (2.0 * err_var * self.cfg.compass_error_time_s / dt_mag).max(err_var)
        } else {
            err_var
        };

        // Field reference gate.
        let field_ok = match self.field_ref {
            None => true,
            Some((norm_ref, dip_ref, _)) => {
                (m_norm - norm_ref).abs() <= self.cfg.field_norm_gate_frac * norm_ref
                    && (dip - dip_ref).abs() <= self.cfg.dip_gate_rad
            }
        };
        // Update the references with every sample (slowly), so that a lasting change of
        // the local field is adopted after a few time constants.
        self.field_ref = Some(match self.field_ref {
            None => (m_norm, dip, t),
            Some((nr, dr, t0)) => {
                let a = lp_gain((t - t0).max(0.0), self.cfg.field_reference_tau_s);
                (nr + a * (m_norm - nr), dr + a * (dip - dr), t)
            }
        });

        let gyro_fresh = self
            .t_gyro
            .is_some_and(|tg| t - tg <= self.cfg.gyro_stale_s);
        let cfg = self.cfg;
        match &mut self.kf {
            // Start (or restart without gyro) from the compass itself.
            None => {
                self.kf = Some(HeadingKf::start(psi_c, err_var, t, &cfg));
                self.reject_since = None;
            }
            Some(kf) if !gyro_fresh => kf.restart(psi_c, err_var, t),
            Some(kf) => {
                // The compass carries no rotation: propagate by the bias alone.
                kf.predict(0.0, 0.0, t, &cfg);
                let nu = wrap_pi(psi_c - kf.psi);
                let gate = cfg.innovation_gate_sigma * (kf.p[0][0] + err_var).sqrt();
                if field_ok && nu.abs() <= gate {
                    // Only accepted samples measure the error: a rejected disturbance must
                    // not widen the gate that rejected it.
                    if dt_mag > 0.0 {
                        let e = nu * nu - kf.p[0][0];
                        let a = lp_gain(dt_mag, cfg.compass_error_adapt_s);
                        self.compass_err_var += a * (e - self.compass_err_var);
                    }
                    kf.update(nu, r);
                    self.accepted += 1;
                    self.reject_since = None;
                } else if t - *self.reject_since.get_or_insert(t) > cfg.max_reject_s {
                    // Every compass sample rejected for this long: the gyro-carried heading
                    // is the likelier culprit (bad start, bias); restart from the compass.
                    kf.restart(psi_c, err_var, t);
                    self.reject_since = None;
                } else {
                    self.rejected += 1;
                }
            }
        }
    }

    /// Absolute orientation quaternion `[x, y, z, w]` (device → East-North-Up) at `t` (s).
    pub fn orientation(&mut self, t: f64, q: [f64; 4]) {
        if !t.is_finite() || !q.iter().all(|v| v.is_finite() && v.abs() <= 2.0) {
            return;
        }
        if self.quat.is_some_and(|(t0, _)| t <= t0) {
            return;
        }
        if let Some(b) = enu_from_quat(q).and_then(|(e, n, u)| heading_axis_bearing(e, n, u)) {
            self.quat = Some((t, b));
            self.touch(t);
        }
    }

    /// Magnetic bearing of the phone's heading axis (rad, clockwise from magnetic north,
    /// wrapped to [−π, π)) from the configured source, once the sensors have given one.
    /// `Quaternion` falls back to `GyroCompass` while the quaternion is missing or stale;
    /// `GyroCompass` follows the compass alone while the gyro is missing.
    pub fn heading_rad(&self) -> Option<f64> {
        match self.cfg.source {
            HeadingSource::Quaternion => self
                .heading_of(HeadingSource::Quaternion)
                .or_else(|| self.heading_of(HeadingSource::GyroCompass)),
            s => self.heading_of(s),
        }
    }

    /// The bearing (as [`Self::heading_rad`]) that a given source gives now, without
    /// fallback, for comparing sources on the same samples.
    pub fn heading_of(&self, source: HeadingSource) -> Option<f64> {
        match source {
            HeadingSource::Quaternion => match (self.quat, self.t_latest) {
                (Some((tq, b)), Some(tl)) if tl - tq <= self.cfg.quat_stale_s => Some(b),
                _ => None,
            },
            HeadingSource::TiltCompass => self.compass_rad,
            HeadingSource::GyroCompass => self.kf.map(|kf| kf.psi),
        }
    }

    /// 1-sigma of the heading's fast (white) error, rad: the measured within-segment
    /// scatter of the active source on real walks ([`HeadingConfig::white_std_rad`]);
    /// π (no information) before the first heading.
    pub fn heading_std_rad(&self) -> f64 {
        if self.heading_rad().is_none() {
            return PI;
        }
        let idx = match self.cfg.source {
            HeadingSource::Quaternion if self.heading_of(HeadingSource::Quaternion).is_some() => 0,
            HeadingSource::TiltCompass => 1,
            _ => 2,
        };
        let s = self.cfg.white_std_rad[idx];
        if s.is_finite() && s > 0.0 {
            s
        } else {
            PI
        }
    }

    /// Standard deviation of the fused Kalman heading (rad): its total (white and slow)
    /// uncertainty as the filter models it, once initialised.
    pub fn fused_std_rad(&self) -> Option<f64> {
        self.kf.map(|kf| kf.p[0][0].sqrt())
    }

    /// Compass samples accepted and rejected by the fused filter's gates so far.
    pub fn compass_gate_counts(&self) -> (u64, u64) {
        (self.accepted, self.rejected)
    }

    /// The fused filter's estimate of the gyro's bias about the vertical, rad/s, once
    /// initialised.
    pub fn gyro_bias_rad_s(&self) -> Option<f64> {
        self.kf.map(|kf| kf.bias)
    }

    /// The compass error the fused filter assumes now, 1-sigma rad (measured from its
    /// innovations, [`HeadingConfig::compass_error_adapt_s`]).
    pub fn compass_error_std_rad(&self) -> f64 {
        self.compass_err_var
            .max(self.cfg.compass_error_floor_rad.powi(2))
            .sqrt()
    }

    /// Low-passed gravity in device coordinates (m/s², pointing up), once known.
    pub fn gravity(&self) -> Option<[f64; 3]> {
        self.g_lp.map(|(_, g)| g)
    }

    /// Pitch and roll (rad) as Android `getOrientation` computes them from the rotation
    /// matrix's Up row û (unit gravity in device coordinates): pitch = asin(−û_y) (raising
    /// the top edge is negative), roll = atan2(−û_x, û_z).
    pub fn pitch_roll_rad(&self) -> Option<(f64, f64)> {
        let up = unit(self.g_lp?.1)?;
        Some((
            libm::asin((-up[1]).clamp(-1.0, 1.0)),
            libm::atan2(-up[0], up[2]),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const DEG: f64 = PI / 180.0;
    /// Field in ENU, µT, with a dip of 63° (20 µT north, 40 µT down).
    const FIELD_ENU: V3 = [0.0, 20.0, -40.0];
    const G: f64 = 9.80665;

    /// Device-frame vector of a world (ENU) vector for a device whose attitude is given
    /// by its world axes rows (east, north, up in device coordinates).
    fn to_device(rows: (V3, V3, V3), v_enu: V3) -> V3 {
        let (e, n, u) = rows;
        // v_dev = Rᵀ v_enu, R rows = e, n, u.
        [
            e[0] * v_enu[0] + n[0] * v_enu[1] + u[0] * v_enu[2],
            e[1] * v_enu[0] + n[1] * v_enu[1] + u[1] * v_enu[2],
            e[2] * v_enu[0] + n[2] * v_enu[1] + u[2] * v_enu[2],
        ]
    }

    /// Attitude from yaw (bearing of device y when flat, clockwise), then pitch about
    /// device x (top edge up positive). Returns the rows (E, N, U) in device coordinates.
    fn attitude(bearing: f64, pitch: f64) -> (V3, V3, V3) {
        // Device axes in ENU: start flat with y north, x east, z up; turn clockwise by
        // `bearing` about Up, then raise the top edge by `pitch` about device x.
        let (sb, cb) = (libm::sin(bearing), libm::cos(bearing));
        let x0 = [cb, -sb, 0.0];
        let y0 = [sb, cb, 0.0];
        let z0 = [0.0, 0.0, 1.0];
        let (sp, cp) = (libm::sin(pitch), libm::cos(pitch));
        let x = x0;
        let y = [
            y0[0] * cp + z0[0] * sp,
            y0[1] * cp + z0[1] * sp,
            y0[2] * cp + z0[2] * sp,
        ];
        let z = [
            z0[0] * cp - y0[0] * sp,
            z0[1] * cp - y0[1] * sp,
            z0[2] * cp - y0[2] * sp,
        ];
        // Columns of R (device → ENU) are x, y, z; rows are E, N, U.
        ([x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]])
    }

    fn feed_static(f: &mut HeadingFilter, rows: (V3, V3, V3), t0: f64, secs: f64) -> f64 {
        let acc = to_device(rows, [0.0, 0.0, G]);
        let mag = to_device(rows, FIELD_ENU);
        let mut t = t0;
        while t < t0 + secs {
            f.accel(t, acc);
            f.gyro(t, [0.0; 3]);
            f.mag(t, mag);
            t += 0.02;
        }
        t
    }

    fn bearing_deg(b: f64) -> f64 {
        crate::angle::wrap_two_pi(b) / DEG
    }

    #[test]
    fn flat_phone_points_north_east_south_west() {
        for src in [HeadingSource::TiltCompass, HeadingSource::GyroCompass] {
            for want in [0.0, 90.0, 180.0, 270.0] {
                let mut f = HeadingFilter::new(HeadingConfig {
                    source: src,
                    ..Default::default()
                });
                feed_static(&mut f, attitude(want * DEG, 0.0), 0.0, 2.0);
                let got = f.heading_rad().unwrap();
                assert!(
                    crate::angle::abs_error(got, want * DEG) < 1e-6,
                    "{src:?} {want}: {}",
                    bearing_deg(got)
                );
            }
        }
    }

    #[test]
    fn pitched_40_degrees_still_correct() {
        for want in [0.0, 45.0, 135.0, 250.0] {
            let mut f = HeadingFilter::new(HeadingConfig::default());
            feed_static(&mut f, attitude(want * DEG, 40.0 * DEG), 0.0, 2.0);
            for s in [HeadingSource::TiltCompass, HeadingSource::GyroCompass] {
                let got = f.heading_of(s).unwrap();
                assert!(
                    crate::angle::abs_error(got, want * DEG) < 1e-6,
                    "{want}: {}",
                    bearing_deg(got)
                );
            }
        }
    }

    #[test]
    fn upright_phone_uses_minus_z() {
        // Upright (pitch 90°): +y points up, −z points ahead.
        for want in [10.0, 100.0, 200.0, 300.0] {
            let rows = attitude(want * DEG, 90.0 * DEG);
            let (e, n, u) = rows;
            // Device y has no horizontal part; −z points at the bearing.
            assert!(u[1] > 0.999);
            assert!(crate::angle::abs_error(libm::atan2(-e[2], -n[2]), want * DEG) < 1e-9);
            let mut f = HeadingFilter::new(HeadingConfig::default());
            feed_static(&mut f, rows, 0.0, 2.0);
            assert!(
                crate::angle::abs_error(
                    f.heading_of(HeadingSource::TiltCompass).unwrap(),
                    want * DEG
                ) < 1e-6
            );
            assert!(crate::angle::abs_error(f.heading_rad().unwrap(), want * DEG) < 1e-6);
        }
        // The blend is continuous from flat to upright: the heading never leaves the bearing.
        for p in 0..=90 {
            let rows = attitude(30.0 * DEG, p as f64 * DEG);
            let b = heading_axis_bearing(rows.0, rows.1, rows.2).unwrap();
            assert!(crate::angle::abs_error(b, 30.0 * DEG) < 1e-9, "pitch {p}");
        }
    }

    #[test]
    fn quaternion_check_from_design() {
        // DESIGN.md: [0, 0, 0.7071, 0.7071] (device +y turned 90° counter-clockwise) → 270°.
        let s = core::f64::consts::FRAC_1_SQRT_2;
        let mut f = HeadingFilter::new(HeadingConfig {
            source: HeadingSource::Quaternion,
            ..Default::default()
        });
        f.orientation(0.0, [0.0, 0.0, s, s]);
        assert!((bearing_deg(f.heading_rad().unwrap()) - 270.0).abs() < 1e-9);
        // Identity: device y to magnetic north.
        f.orientation(0.1, [0.0, 0.0, 0.0, 1.0]);
        assert!(f.heading_rad().unwrap().abs() < 1e-12);
        // Quaternion and compass agree on the same attitude (pitched 40°, bearing 120°):
        // the rows from the quaternion equal the rows from gravity and field.
        let rows = attitude(120.0 * DEG, 40.0 * DEG);
        let q = quat_from_rows(rows);
        let (e, n, u) = enu_from_quat(q).unwrap();
        for (a, b) in [(e, rows.0), (n, rows.1), (u, rows.2)] {
            assert!(
                a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9),
                "{a:?} vs {b:?}"
            );
        }
        f.orientation(0.2, q);
        assert!(crate::angle::abs_error(f.heading_rad().unwrap(), 120.0 * DEG) < 1e-9);
    }

    /// Quaternion of a rotation matrix with rows E, N, U (Shepperd's method, w-dominant
    /// branch is enough for these test attitudes).
    fn quat_from_rows((e, n, u): (V3, V3, V3)) -> [f64; 4] {
        let w = (1.0 + e[0] + n[1] + u[2]).sqrt() / 2.0;
        [
            (u[1] - n[2]) / (4.0 * w),
            (e[2] - u[0]) / (4.0 * w),
            (n[0] - e[1]) / (4.0 * w),
            w,
        ]
    }

    #[test]
    fn gyro_only_rotation_integrates_at_irregular_rate() {
        // Start north, pitched 30°, then turn right (clockwise) at 45°/s about the
        // vertical for 2 s with no usable magnetometer: 90° east.
        let mut f = HeadingFilter::new(HeadingConfig::default());
        let rows = attitude(0.0, 30.0 * DEG);
        // The rotation starts at the last static sample.
        let t = feed_static(&mut f, rows, 0.0, 1.0) - 0.02;
        let up_dev = rows.2; // vertical in device coordinates
        let rate = -45.0 * DEG; // right-hand rate about Up; clockwise is negative
        let w = scale(up_dev, rate);
        let mut tt = t;
        let mut k = 0u32;
        while tt < t + 2.0 - 1e-9 {
            // Irregular spacing 10-30 ms, ending exactly at t + 2.
            let dt: f64 = [0.01, 0.03, 0.02, 0.017, 0.023][(k % 5) as usize];
            let dt = dt.min(t + 2.0 - tt);
            tt += dt;
            f.gyro(tt, w);
            k += 1;
        }
        let got = f.heading_of(HeadingSource::GyroCompass).unwrap();
        assert!(
            crate::angle::abs_error(got, 90.0 * DEG) < 0.5 * DEG,
            "{}",
            bearing_deg(got)
        );
        // The propagated gravity stays vertical after the turn (turn about the vertical).
        let g = f.g_f.unwrap().1;
        assert!(dot(unit(g).unwrap(), up_dev) > 0.9999);
    }

    /// A phone held still at bearing `bearing` for `secs` at `hz`, its gyro reading
    /// `gyro_bias` about the vertical and its compass bent by `bend(i)` at sample i.
    fn feed_biased(
        f: &mut HeadingFilter,
        bearing: f64,
        secs: f64,
        hz: f64,
        gyro_bias: f64,
        bend: impl Fn(usize) -> f64,
    ) {
        let rows = attitude(bearing, 0.0);
        let acc = to_device(rows, [0.0, 0.0, G]);
        // Flat phone: device z is up, so a rate b about +z turns the bearing by −b·t.
        for i in 0..(secs * hz) as usize {
            let t = i as f64 / hz;
            let (sb, cb) = (libm::sin(bend(i)), libm::cos(bend(i)));
            let field = [
                FIELD_ENU[0] * cb + FIELD_ENU[1] * sb,
                -FIELD_ENU[0] * sb + FIELD_ENU[1] * cb,
                FIELD_ENU[2],
            ];
            f.accel(t, acc);
            f.gyro(t, [0.0, 0.0, gyro_bias]);
            f.mag(t, to_device(rows, field));
        }
    }

    #[test]
    fn heading_kf_propagation_splits_at_a_compass_time() {
        // Propagating to a compass sample in the middle of a gyro interval and then to the
        // gyro sample must equal propagating straight there: the bias and the noise over
        // the interval count once.
        let cfg = HeadingConfig::default();
        let mut a = HeadingKf::start(0.3, 0.01, 0.0, &cfg);
        a.bias = 0.02;
        a.p[0][1] = 1e-5;
        a.p[1][0] = 1e-5;
        let mut b = a;
        a.predict(0.5, 0.01, 0.01, &cfg);
        b.predict(0.0, 0.0, 0.004, &cfg);
        b.predict(0.5, 0.01, 0.01, &cfg);
        assert!((a.psi - b.psi).abs() < 1e-15, "{} vs {}", a.psi, b.psi);
        for i in 0..2 {
            for j in 0..2 {
                let tol = 1e-12 * a.p[i][j].abs();
                assert!(
                    (a.p[i][j] - b.p[i][j]).abs() < tol,
                    "{:?} vs {:?}",
                    a.p,
                    b.p
                );
            }
        }
        assert!((a.psi - (0.3 - 0.5 * 0.01 + 0.02 * 0.01)).abs() < 1e-15);
    }

    #[test]
    fn gyro_bias_is_estimated_and_the_heading_stays() {
        // 0.6°/s of bias would carry a gyro-only heading 36° off in a minute.
        let mut f = HeadingFilter::default();
        let bias = 0.01;
        feed_biased(&mut f, 40.0 * DEG, 120.0, 50.0, bias, |_| 0.0);
        let b = f.gyro_bias_rad_s().unwrap();
        assert!((b - bias).abs() < 0.1 * bias, "bias {b} vs {bias}");
        let err = crate::angle::abs_error(
            f.heading_of(HeadingSource::GyroCompass).unwrap(),
            40.0 * DEG,
        );
        assert!(err < 0.5 * DEG, "heading off by {} deg", err / DEG);
    }

    #[test]
    fn compass_error_is_measured_from_the_innovations() {
        // A clean compass: the assumed error falls to the floor.
        let mut clean = HeadingFilter::default();
        feed_biased(&mut clean, 0.0, 60.0, 50.0, 0.0, |_| 0.0);
        let floor = clean.config().compass_error_floor_rad;
        assert!((clean.compass_error_std_rad() - floor).abs() < 1e-12);
        // A compass wobbling ±12° (a square wave of 0.5 s halves, a disturbed corridor):
        // the assumed error rises to about its RMS, and the heading holds the mean.
        // ±12° in halves of `n` samples.
        let wobble = |n: usize| {
            move |i: usize| {
                if (i / n).is_multiple_of(2) {
                    12.0 * DEG
                } else {
                    -12.0 * DEG
                }
            }
        };
        let mut bent = HeadingFilter::default();
        feed_biased(&mut bent, 0.0, 60.0, 50.0, 0.0, wobble(25));
        let s = bent.compass_error_std_rad();
        assert!(s > 8.0 * DEG && s < 14.0 * DEG, "{} deg", s / DEG);
        let psi = bent.heading_of(HeadingSource::GyroCompass).unwrap();
        assert!(
            crate::angle::abs_error(psi, 0.0) < 3.0 * DEG,
            "{} deg",
            psi / DEG
        );
        // The compass weighs per second, not per sample: at 4× the rate the same wobble
        // leaves the heading's variance about where it was.
        let mut fast = HeadingFilter::default();
        feed_biased(&mut fast, 0.0, 60.0, 200.0, 0.0, wobble(100));
        let (p50, p200) = (bent.fused_std_rad().unwrap(), fast.fused_std_rad().unwrap());
        assert!((p200 / p50 - 1.0).abs() < 0.25, "{p50} vs {p200}");
    }

    #[test]
    fn magnetic_disturbance_is_rejected() {
        // Walk straight north (phone steady) for 20 s; between 10 s and 15 s the field is
        // bent by 30° about the vertical (a steel pillar), with |m| and dip unchanged.
        let mut f = HeadingFilter::new(HeadingConfig::default());
        let rows = attitude(0.0, 20.0 * DEG);
        let acc = to_device(rows, [0.0, 0.0, G]);
        let (s, c) = (libm::sin(30.0 * DEG), libm::cos(30.0 * DEG));
        let bent = [FIELD_ENU[1] * s, FIELD_ENU[1] * c, FIELD_ENU[2]];
        let mut max_dev: f64 = 0.0;
        let mut tilt_max: f64 = 0.0;
        for i in 0..1000 {
            let t = i as f64 * 0.02;
            let field = if (10.0..15.0).contains(&t) {
                bent
            } else {
                FIELD_ENU
            };
            f.accel(t, acc);
            f.gyro(t, [0.0; 3]);
            f.mag(t, to_device(rows, field));
            if t > 5.0 {
                max_dev = max_dev.max(f.heading_of(HeadingSource::GyroCompass).unwrap().abs());
                tilt_max = tilt_max.max(f.heading_of(HeadingSource::TiltCompass).unwrap().abs());
            }
        }
        assert!(max_dev < 5.0 * DEG, "fused moved {} deg", max_dev / DEG);
        assert!(
            tilt_max > 25.0 * DEG,
            "the raw compass did see the disturbance"
        );
        assert!(
            f.compass_gate_counts().1 > 200,
            "{:?}",
            f.compass_gate_counts()
        );
    }

    #[test]
    fn field_strength_disturbance_is_rejected_and_long_gaps_survive() {
        let mut f = HeadingFilter::new(HeadingConfig::default());
        let rows = attitude(90.0 * DEG, 0.0);
        let t = feed_static(&mut f, rows, 0.0, 5.0);
        // A strong field bent 60° for 2 s: |m| +50%, caught by the field gate.
        let strong = [45.0, 15.0, -60.0];
        for i in 0..100 {
            let tt = t + i as f64 * 0.02;
            f.gyro(tt, [0.0; 3]);
            f.mag(tt, to_device(rows, strong));
        }
        assert!(
            crate::angle::abs_error(
                f.heading_of(HeadingSource::GyroCompass).unwrap(),
                90.0 * DEG
            ) < 2.0 * DEG
        );
        // A 100 s gap, then the phone is at 180°: the filter re-converges.
        let t2 = t + 102.0;
        feed_static(&mut f, attitude(180.0 * DEG, 0.0), t2, 5.0);
        assert!(
            crate::angle::abs_error(
                f.heading_of(HeadingSource::GyroCompass).unwrap(),
                180.0 * DEG
            ) < 2.0 * DEG
        );
        // Non-advancing times and NaN samples change nothing.
        let before = f.heading_rad();
        f.mag(t2, [f64::NAN, 1.0, 2.0]);
        f.gyro(t2, [10.0, 0.0, 0.0]);
        f.accel(f64::NAN, [1.0, 0.0, 0.0]);
        assert_eq!(f.heading_rad(), before);
    }

    #[test]
    fn default_quaternion_source_falls_back_to_the_fused_heading() {
        let mut f = HeadingFilter::default();
        assert_eq!(f.config().source, HeadingSource::Quaternion);
        let t = feed_static(&mut f, attitude(60.0 * DEG, 10.0 * DEG), 0.0, 1.0);
        assert_eq!(f.heading_rad(), f.heading_of(HeadingSource::GyroCompass));
        assert_eq!(f.heading_of(HeadingSource::Quaternion), None);
        f.orientation(t, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(f.heading_rad(), Some(0.0));
        // No quaternion for more than quat_stale_s: back to the fused heading.
        feed_static(&mut f, attitude(60.0 * DEG, 10.0 * DEG), t + 0.02, 1.5);
        assert!(crate::angle::abs_error(f.heading_rad().unwrap(), 60.0 * DEG) < 1e-6);
        assert!((f.heading_std_rad() - f.config().white_std_rad[2]).abs() < 1e-12);
    }

    #[test]
    fn nothing_before_the_sensors_speak() {
        let f = HeadingFilter::default();
        assert_eq!(f.heading_rad(), None);
        assert_eq!(f.heading_std_rad(), PI);
        let mut f = HeadingFilter::default();
        f.gyro(0.0, [0.0, 0.0, 1.0]);
        f.gyro(0.1, [0.0, 0.0, 1.0]);
        assert_eq!(
            f.heading_rad(),
            None,
            "gyro alone gives no absolute heading"
        );
    }

    fn arb_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            -100.0..100.0f64,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(0.0),
            Just(1e300),
            Just(-1e-300),
            any::<f64>(),
        ]
    }

    proptest! {
        #[test]
        fn never_panics_never_nan(
            samples in proptest::collection::vec(
                (0u8..4, -1.0..50.0f64, arb_f64(), arb_f64(), arb_f64(), arb_f64()), 0..300),
            src in 0u8..3,
        ) {
            let source = [HeadingSource::Quaternion, HeadingSource::TiltCompass, HeadingSource::GyroCompass][src as usize];
            let mut f = HeadingFilter::new(HeadingConfig { source, ..Default::default() });
            for (kind, t, a, b, c, d) in samples {
                match kind {
                    0 => f.accel(t, [a, b, c]),
                    1 => f.gyro(t, [a, b, c]),
                    2 => f.mag(t, [a, b, c]),
                    _ => f.orientation(t, [a, b, c, d]),
                }
                if let Some(h) = f.heading_rad() {
                    prop_assert!(h.is_finite() && (-PI..PI).contains(&h), "{h}");
                }
                for s in [HeadingSource::Quaternion, HeadingSource::TiltCompass, HeadingSource::GyroCompass] {
                    if let Some(h) = f.heading_of(s) { prop_assert!(h.is_finite()); }
                }
                prop_assert!(f.heading_std_rad().is_finite());
                if let Some(s) = f.fused_std_rad() { prop_assert!(s.is_finite()); }
            }
        }
    }
}
