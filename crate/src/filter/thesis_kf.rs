//! The thesis's linear Kalman filter on position fixes (Table 5.1), kept as a reference.
//!
//! State: position only. Predict with the PDR velocity over dT:
//!   x' = x + B·v, B = dT·I;  P' = P + Q, Q = diag(q·dT)
//! Update with a multilateration fix D:
//!   K = P'(P' + R)⁻¹;  x = x' + K(D − x');  P = (I − K)P', R = diag(r).
//! No heading-bias state, no per-step noise shape, a fixed R whatever the fix's geometry,
//! and fixes applied when they arrive rather than when they were measured: the thesis's
//! choices, which the range-level EKF ([`crate::filter::ekf`]) improves on.

use nalgebra::{Matrix2, Vector2};

/// Noise parameters of Table 5.1's filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThesisKfParams {
    /// Process noise spectral density q, m²/s (Q = diag(q·dT)).
    pub q_m2_per_s: f64,
    /// Fix variance r, m² (R = diag(r)).
    pub r_m2: f64,
}

impl Default for ThesisKfParams {
    fn default() -> Self {
        // The thesis tuned q and r by hand; these give a walker's ~1 m/s of unmodelled
        // motion per second and a 2 m fix std (its testbed's ToF accuracy was a few metres).
        Self {
            q_m2_per_s: 0.5,
            r_m2: 4.0,
        }
    }
}

/// Position and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThesisKf {
    /// Position, m.
    pub x: Vector2<f64>,
    /// Covariance, m².
    pub p: Matrix2<f64>,
    /// Noise parameters.
    pub params: ThesisKfParams,
}

impl ThesisKf {
    /// Starts at a fix.
    pub fn new(x: Vector2<f64>, params: ThesisKfParams) -> Self {
        Self {
            x,
            p: Matrix2::identity() * params.r_m2,
            params,
        }
    }

    /// x' = x + displacement, P' = P + q·dT·I.
    pub fn predict(&mut self, displacement_m: Vector2<f64>, dt_s: f64) {
        if displacement_m.iter().all(|v| v.is_finite()) {
            self.x += displacement_m;
        }
        if dt_s.is_finite() && dt_s > 0.0 {
            self.p += Matrix2::identity() * (self.params.q_m2_per_s * dt_s);
        }
    }

    /// K = P'(P' + R)⁻¹, x = x' + K(D − x'), P = (I − K)P'.
    pub fn update(&mut self, d: Vector2<f64>) {
        if !d.iter().all(|v| v.is_finite()) {
            return;
        }
        let r = Matrix2::identity() * self.params.r_m2;
        let Some(s_inv) = (self.p + r).try_inverse() else {
            return;
        };
        let k = self.p * s_inv;
        self.x += k * (d - self.x);
        self.p = (Matrix2::identity() - k) * self.p;
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_5_1_equations() {
        let params = ThesisKfParams {
            q_m2_per_s: 1.0,
            r_m2: 2.0,
        };
        let mut kf = ThesisKf::new(Vector2::zeros(), params);
        kf.predict(Vector2::new(1.0, 0.0), 2.0);
        // P' = 2 + 1·2 = 4; K = 4/(4+2) = 2/3
        assert!((kf.p[(0, 0)] - 4.0).abs() < 1e-12);
        kf.update(Vector2::new(4.0, 0.0));
        assert!((kf.x[0] - (1.0 + 2.0 / 3.0 * 3.0)).abs() < 1e-12);
        assert!((kf.p[(0, 0)] - 4.0 / 3.0).abs() < 1e-12);
    }
}
