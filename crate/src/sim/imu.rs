//! Phone sensors: how the phone is held, the magnetic field of the venue, and the
//! accelerometer, gyroscope and magnetometer samples in the device frame.
//!
//! World frame: East-North-Up with true north. The phone is held in portrait in front of
//! the walker, its top edge forward, pitched up by θ (0 = flat, 90° = upright), its heading
//! (bearing of the top edge) ψ_p = body heading + hand offset + site rotation. Device axes
//! in world coordinates, with f = (sin ψ_p, cos ψ_p, 0) forward, r = (cos ψ_p, −sin ψ_p, 0)
//! right and U up:
//!   X_d = r,   Y_d = cos θ·f + sin θ·U,   Z_d = X_d × Y_d = cos θ·U − sin θ·f.
//! A world vector v reads (X_d·v, Y_d·v, Z_d·v) in the device frame.

use core::f64::consts::PI;

use super::rng::SimRng;
use super::walk::WalkPlan;

/// Standard gravity, m/s² (DESIGN.md: +9.81 on z lying face-up).
pub const GRAVITY_M_S2: f64 = 9.81;

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Largest hand heading offset, degrees (drawn uniformly in ± this).
pub const HAND_OFFSET_MAX_DEG: f64 = 8.0;

/// Range of the largest compass bend along a walk, degrees (drawn uniformly in it).
pub const MAX_BEND_RANGE_DEG: (f64, f64) = (20.0, 30.0);

/// Std of the gyro's constant bias per device axis, rad/s (drawn normal).
pub const GYRO_BIAS_STD_RAD_S: f64 = 0.01;

/// How the phone is held: a pitch wandering smoothly in 30–50° and a constant hand offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhoneHold {
    /// Heading of the phone minus the body's heading, rad (uniform in ±8°).
    pub hand_heading_offset_rad: f64,
    /// Mean pitch, rad (40°).
    pub pitch_mean_rad: f64,
    /// Pitch wander: θ = mean + a₁·sin(2πf₁t + φ₁) + a₂·sin(2πf₂t + φ₂); amplitudes rad,
    /// frequencies Hz, phases rad. a₁ + a₂ = 10°, so θ stays in 30–50°.
    pub pitch_wander: [(f64, f64, f64); 2],
}

impl PhoneHold {
    /// Draws a hold.
    pub fn draw(r: &mut SimRng) -> Self {
        Self {
            hand_heading_offset_rad: r
                .range(-HAND_OFFSET_MAX_DEG, HAND_OFFSET_MAX_DEG)
                .to_radians(),
            pitch_mean_rad: 40f64.to_radians(),
            pitch_wander: [
                (
                    6f64.to_radians(),
                    r.range(0.02, 0.05),
                    r.range(0.0, 2.0 * PI),
                ),
                (
                    4f64.to_radians(),
                    r.range(0.07, 0.15),
                    r.range(0.0, 2.0 * PI),
                ),
            ],
        }
    }

    /// Pitch (rad) and pitch rate (rad/s) at `t_s`.
    pub fn pitch_at(&self, t_s: f64) -> (f64, f64) {
        let mut th = self.pitch_mean_rad;
        let mut rate = 0.0;
        for (a, f, ph) in self.pitch_wander {
            let w = 2.0 * PI * f;
            th += a * libm::sin(w * t_s + ph);
            rate += a * w * libm::cos(w * t_s + ph);
        }
        (th, rate)
    }
}

/// One Gaussian bump of the indoor magnetic disturbance: ΔB(p) = v·exp(−|p − c|²/(2L²)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagBump {
    /// Centre, site m.
    pub centre: [f64; 2],
    /// Length scale L, m.
    pub length_m: f64,
    /// Peak field (East, North, Up), µT.
    pub peak_ut: V3,
}

/// The venue's magnetic field: the Earth's (uniform) plus smooth indoor bumps.
#[derive(Debug, Clone, PartialEq)]
pub struct MagField {
    /// Total intensity of the Earth's field, µT (~48 µT at Thun).
    pub earth_ut: f64,
    /// Inclination (dip), rad (~63° at Thun).
    pub dip_rad: f64,
    /// Declination, east-positive, rad.
    pub declination_rad: f64,
    /// Site rotation (bearing of site +y from true north), rad.
    pub rotation_rad: f64,
    /// Indoor disturbances.
    pub bumps: Vec<MagBump>,
}

impl MagField {
    /// Earth's field in ENU: horizontal part towards magnetic north (bearing D), pointing
    /// down by the dip: B = |B|·(cos I·sin D, cos I·cos D, −sin I).
    pub fn earth_enu(&self) -> V3 {
        let h = self.earth_ut * libm::cos(self.dip_rad);
        [
            h * libm::sin(self.declination_rad),
            h * libm::cos(self.declination_rad),
            -self.earth_ut * libm::sin(self.dip_rad),
        ]
    }

    /// Site (x, y) to world East/North: rotation by the site's bearing.
    pub fn site_to_en(rotation_rad: f64, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = (libm::sin(rotation_rad), libm::cos(rotation_rad));
        [v[0] * c + v[1] * s, -v[0] * s + v[1] * c]
    }

    /// Field at site position `p`, ENU µT.
    pub fn field_at(&self, p: [f64; 2]) -> V3 {
        let mut b = self.earth_enu();
        for k in &self.bumps {
            let d2 = (p[0] - k.centre[0]).powi(2) + (p[1] - k.centre[1]).powi(2);
            let w = libm::exp(-d2 / (2.0 * k.length_m * k.length_m));
            for (bi, vi) in b.iter_mut().zip(k.peak_ut) {
                *bi += w * vi;
            }
        }
        b
    }

    /// How far the disturbance turns the horizontal field at `p`, rad (clockwise positive):
    /// a compass there reads the phone's magnetic bearing *minus* this.
    pub fn bend_rad(&self, p: [f64; 2]) -> f64 {
        let b = self.field_at(p);
        let e = self.earth_enu();
        crate::angle::wrap_pi(libm::atan2(b[0], b[1]) - libm::atan2(e[0], e[1]))
    }

    /// Draws bumps centred along `plan`'s path (one per ~8 m of path, at least 4), then
    /// scales them so that the largest bend along the walked path is `max_bend_rad`
    /// (bisection on a common scale; the bend grows monotonically with it until it nears
    /// 90°, far above the targets here).
    pub fn draw(
        r: &mut SimRng,
        plan: &WalkPlan,
        earth_ut: f64,
        dip_rad: f64,
        declination_rad: f64,
        rotation_rad: f64,
        max_bend_rad: f64,
    ) -> Self {
        let path: Vec<[f64; 2]> = plan.steps.iter().map(|s| s.to).collect();
        let n = ((plan.distance_m() / 8.0) as usize).max(4);
        let mut bumps = Vec::with_capacity(n);
        for _ in 0..n {
            let c = if path.is_empty() {
                plan.start
            } else {
                path[r.below(path.len() as u64) as usize]
            };
            let dir = r.range(0.0, 2.0 * PI);
            let mag = r.range(0.5, 1.0);
            bumps.push(MagBump {
                centre: [c[0] + r.range(-1.0, 1.0), c[1] + r.range(-1.0, 1.0)],
                length_m: r.range(1.5, 4.0),
                peak_ut: [
                    mag * libm::sin(dir),
                    mag * libm::cos(dir),
                    mag * r.range(-0.5, 0.5),
                ],
            });
        }
        let unit = Self {
            earth_ut,
            dip_rad,
            declination_rad,
            rotation_rad,
            bumps,
        };
        let max_bend = |scale: f64| {
            let mut f = unit.clone();
            for b in &mut f.bumps {
                b.peak_ut = b.peak_ut.map(|v| v * scale);
            }
            let m = path
                .iter()
                .map(|&p| f.bend_rad(p).abs())
                .fold(0.0, f64::max);
            (m, f)
        };
        let (mut lo, mut hi) = (0.0, 60.0);
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if max_bend(mid).0 < max_bend_rad {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        max_bend(0.5 * (lo + hi)).1
    }
}

/// Device axes (X_d, Y_d, Z_d) in ENU for phone bearing `psi` (true north) and pitch `th`.
pub fn device_axes(psi: f64, th: f64) -> [V3; 3] {
    let (sp, cp) = (libm::sin(psi), libm::cos(psi));
    let (st, ct) = (libm::sin(th), libm::cos(th));
    let f = [sp, cp, 0.0];
    [
        [cp, -sp, 0.0],
        [ct * f[0], ct * f[1], st],
        [-st * f[0], -st * f[1], ct],
    ]
}

/// A world vector in device coordinates.
pub fn to_device(axes: &[V3; 3], v: V3) -> V3 {
    [dot(axes[0], v), dot(axes[1], v), dot(axes[2], v)]
}

/// The injected sensor errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuErrors {
    /// Constant accelerometer offset per device axis, m/s² (uniform in ±0.53, §2.2).
    pub accel_offset_m_s2: V3,
    /// White accelerometer noise, m/s² (1-sigma per axis).
    pub accel_noise_std_m_s2: f64,
    /// Constant gyro bias per device axis, rad/s (normal, σ = 0.01).
    pub gyro_bias_rad_s: V3,
    /// White gyro noise, rad/s (1-sigma per axis).
    pub gyro_noise_std_rad_s: f64,
    /// White magnetometer noise, µT (1-sigma per axis).
    pub mag_noise_std_ut: f64,
    /// Sample time jitter, s (1-sigma, clamped at ±3σ).
    pub time_jitter_std_s: f64,
}

impl ImuErrors {
    /// Draws the constant errors; the noise levels are the task's floor.
    pub fn draw(r: &mut SimRng, sample_hz: f64) -> Self {
        let mut off = [0.0; 3];
        for o in &mut off {
            *o = r.range(-0.53, 0.53);
        }
        let mut bias = [0.0; 3];
        for b in &mut bias {
            *b = r.gauss(0.0, GYRO_BIAS_STD_RAD_S);
        }
        Self {
            accel_offset_m_s2: off,
            accel_noise_std_m_s2: 0.08,
            gyro_bias_rad_s: bias,
            gyro_noise_std_rad_s: 0.007,
            mag_noise_std_ut: 0.5,
            time_jitter_std_s: 0.1 / sample_hz.max(1.0),
        }
    }
}

/// The noise-free phone at one instant: specific force, angular rate and field, device
/// frame, and the phone's true-north bearing.
pub struct PhoneState {
    /// Specific force (acceleration minus gravity, i.e. + g up at rest), m/s².
    pub specific_force_m_s2: V3,
    /// Angular rate, rad/s.
    pub rate_rad_s: V3,
    /// Magnetic field, µT.
    pub field_ut: V3,
    /// Bearing of the phone's heading axis from true north, rad.
    pub bearing_true_rad: f64,
}

/// The noise-free phone at `t_s`.
///
/// Specific force: f = a + g·U with a = up·U + fwd·f_b + right·r_b (body axes from the
/// body heading). Angular rate: a bearing turning clockwise at ψ̇ is a rotation of −ψ̇ about
/// Up; the pitch rate θ̇ turns Y_d towards Up, a rotation about X_d: ω = −ψ̇·U + θ̇·X_d.
pub fn phone_at(plan: &WalkPlan, hold: &PhoneHold, field: &MagField, t_s: f64) -> PhoneState {
    let k = plan.kinematics_at(t_s);
    let (th, th_rate) = hold.pitch_at(t_s);
    let psi_body = k.heading_rad + field.rotation_rad;
    let psi = psi_body + hold.hand_heading_offset_rad;
    let axes = device_axes(psi, th);
    let (sb, cb) = (libm::sin(psi_body), libm::cos(psi_body));
    let f = [
        k.acc_fwd_m_s2 * sb + k.acc_right_m_s2 * cb,
        k.acc_fwd_m_s2 * cb - k.acc_right_m_s2 * sb,
        k.acc_up_m_s2 + GRAVITY_M_S2,
    ];
    let w = [
        th_rate * axes[0][0],
        th_rate * axes[0][1],
        -k.heading_rate_rad_s,
    ];
    PhoneState {
        specific_force_m_s2: to_device(&axes, f),
        rate_rad_s: to_device(&axes, w),
        field_ut: to_device(&axes, field.field_at(k.pos)),
        bearing_true_rad: psi,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pdr::heading::{enu_from_gravity_mag, heading_axis_bearing};

    #[test]
    fn device_axes_are_orthonormal_and_compass_reads_the_bearing() {
        let field = MagField {
            earth_ut: 48.0,
            dip_rad: 63f64.to_radians(),
            declination_rad: 1.8f64.to_radians(),
            rotation_rad: 0.0,
            bumps: vec![],
        };
        for (psi_deg, th_deg) in [(0.0, 30.0), (123.0, 45.0), (-100.0, 50.0)] {
            let psi: f64 = f64::to_radians(psi_deg);
            let ax = device_axes(psi, f64::to_radians(th_deg));
            for i in 0..3 {
                for j in 0..3 {
                    let d = dot(ax[i], ax[j]);
                    assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
                }
            }
            let g = to_device(&ax, [0.0, 0.0, GRAVITY_M_S2]);
            let m = to_device(&ax, field.earth_enu());
            let (e, n, u) = enu_from_gravity_mag(g, m).unwrap();
            let b = heading_axis_bearing(e, n, u).unwrap();
            // The compass gives the magnetic bearing: true bearing − declination.
            let want = psi - field.declination_rad;
            assert!(crate::angle::abs_error(b, want) < 1e-9, "{b} vs {want}");
        }
    }
}
