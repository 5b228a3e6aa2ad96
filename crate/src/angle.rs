//! Angles: wrapping in one place, and the error measure of thesis eq. 4.2.

use core::f64::consts::{PI, TAU};

/// Wraps an angle (rad) into [−π, π).
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let mut r = libm::fmod(a + PI, TAU);
    if r < 0.0 {
        r += TAU;
    }
    r - PI
}

/// Wraps an angle (rad) into [0, 2π).
pub fn wrap_two_pi(a: f64) -> f64 {
    let w = wrap_pi(a);
    if w < 0.0 {
        w + TAU
    } else {
        w
    }
}

/// Absolute angle error wrapped into [0, π] (thesis eq. 4.2: |ψ − ψ̂| folded at 180°).
pub fn abs_error(a: f64, b: f64) -> f64 {
    wrap_pi(a - b).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps() {
        assert!((wrap_pi(3.0 * PI) - (-PI)).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_two_pi(-0.5) - (TAU - 0.5)).abs() < 1e-12);
        assert!((abs_error(0.1, TAU - 0.1) - 0.2).abs() < 1e-12);
        assert!((abs_error(PI, 0.0) - PI).abs() < 1e-12);
    }
}
