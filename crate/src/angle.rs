//! Angles: wrapping in one place, and the error measure of thesis eq. 4.2.

use core::f64::consts::{PI, TAU};

/// Wraps an angle (rad) into [−π, π).
///
/// By whole turns, r = (a + π) − k·2π with k = ⌊(a + π)/2π⌋, not by `fmod`: the two agree
/// exactly within a turn either side of the range (k = −1, 0, 1: the products are exact and
/// the subtraction is the one `fmod` plus the sign fix did), within an ulp of the turn count
/// beyond, and this keeps libm's `fmod` and the 128-bit integer division it needs out of the
/// wasm module (~1.5 KB). Beyond 2⁵³ rad an f64 holds no fraction of a turn; such angles
/// still land in the range.
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let x = a + PI;
    let mut r = x - libm::floor(x / TAU) * TAU;
    // The quotient's rounding can leave r a hair outside [0, 2π).
    if r < 0.0 {
        r += TAU;
    }
    if r >= TAU {
        r -= TAU;
    }
    if !(0.0..TAU).contains(&r) {
        r = 0.0;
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

    #[test]
    fn wraps_like_fmod_and_always_into_the_range() {
        let fmod_wrap = |a: f64| {
            let mut r = libm::fmod(a + PI, TAU);
            if r < 0.0 {
                r += TAU;
            }
            r - PI
        };
        for i in -20_000..=20_000 {
            let a = i as f64 * 0.001_7;
            let w = wrap_pi(a);
            assert!((-PI..PI).contains(&w), "{a} -> {w}");
            let f = fmod_wrap(a);
            // Same angle: equal, or the two ends of the range.
            let d = (w - f).abs();
            assert!(d < 1e-12 || (TAU - d).abs() < 1e-12, "{a}: {w} vs fmod {f}");
            if a.abs() < PI {
                assert_eq!(w.to_bits(), f.to_bits(), "{a}");
            }
        }
        for a in [
            1e15,
            -1e15,
            1e300,
            -1e300,
            f64::MAX,
            f64::MIN,
            PI,
            -PI,
            TAU,
            -TAU,
        ] {
            let w = wrap_pi(a);
            assert!((-PI..PI).contains(&w), "{a} -> {w}");
        }
        assert!(wrap_pi(f64::NAN).is_nan());
    }
}
