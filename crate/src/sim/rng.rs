//! Seeded random numbers that are bit-identical on every platform.
//!
//! ChaCha8 (`rand_chacha`, no `getrandom`) gives the raw 64-bit words; the distributions
//! are written here with `libm`, so native and wasm32 draw exactly the same values.
//! Every noise source of the simulator has its own stream (ChaCha's 64-bit stream id), so
//! adding draws to one source never shifts the values of another.

use core::f64::consts::TAU;

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// Stream ids, one per independent noise source.
pub(crate) mod streams {
    pub const SCENARIO: u64 = 1;
    pub const GAIT: u64 = 2;
    pub const WALK: u64 = 3;
    pub const PHONE: u64 = 4;
    pub const MAG_FIELD: u64 = 5;
    pub const ACCEL: u64 = 6;
    pub const GYRO: u64 = 7;
    pub const MAG: u64 = 8;
    pub const DROPOUT: u64 = 9;
    pub const ECHO: u64 = 10;
    pub const RANGE: u64 = 11;
    pub const GPS: u64 = 12;
    pub const PCRB_MC: u64 = 13;
    pub const PCRB_BEND: u64 = 14;
}

/// A ChaCha8 generator with hand-written distributions.
#[derive(Debug, Clone)]
pub struct SimRng(ChaCha8Rng);

impl SimRng {
    /// The generator for noise source `stream` of run `seed`.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(stream);
        Self(r)
    }

    /// Uniform in [0, 1): the top 53 bits of one word, times 2⁻⁵³.
    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in (0, 1]: never 0, so its logarithm is finite.
    fn uniform_open0(&mut self) -> f64 {
        1.0 - self.uniform()
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// Uniform integer in [0, n) (n ≥ 1), by multiply-shift of a 64-bit word (bias < 2⁻³²
    /// for the small n used here).
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.0.next_u64() as u128 * n.max(1) as u128) >> 64) as u64
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// Standard normal by Box–Muller (Box & Muller 1958): z = √(−2 ln u₁)·cos(2π u₂).
    /// One value per call (the sine partner is discarded, keeping the stream simple).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform_open0();
        let u2 = self.uniform();
        (-2.0 * libm::log(u1)).sqrt() * libm::cos(TAU * u2)
    }

    /// Normal with mean `mean` and standard deviation `std`.
    pub fn gauss(&mut self, mean: f64, std: f64) -> f64 {
        mean + std * self.normal()
    }

    /// Exponential with mean `mean`, by inversion: x = −mean·ln(u), u ∈ (0, 1].
    pub fn exponential(&mut self, mean: f64) -> f64 {
        -mean * libm::log(self.uniform_open0())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = (0..5)
            .map({
                let mut r = SimRng::new(7, 3);
                move |_| r.uniform()
            })
            .collect();
        let b: Vec<f64> = (0..5)
            .map({
                let mut r = SimRng::new(7, 3);
                move |_| r.uniform()
            })
            .collect();
        let c: Vec<f64> = (0..5)
            .map({
                let mut r = SimRng::new(7, 4);
                move |_| r.uniform()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn moments_match_the_distributions() {
        let mut r = SimRng::new(1, 1);
        let n = 200_000;
        let (mut s, mut s2, mut e, mut u) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            s += z;
            s2 += z * z;
            e += r.exponential(2.0);
            u += r.uniform();
        }
        let nf = n as f64;
        assert!((s / nf).abs() < 0.01, "normal mean {}", s / nf);
        assert!((s2 / nf - 1.0).abs() < 0.02, "normal var {}", s2 / nf);
        assert!((e / nf - 2.0).abs() < 0.03, "exp mean {}", e / nf);
        assert!((u / nf - 0.5).abs() < 0.005, "uniform mean {}", u / nf);
        let k = (0..10_000).map(|_| r.below(8)).max().unwrap();
        assert_eq!(k, 7);
    }
}
