//! Small robust-statistics helpers shared by the ranging filters. All take finite data.

/// Sorts finite values ascending (total order, so no panic on any input).
pub(crate) fn sort(v: &mut [f64]) {
    v.sort_unstable_by(|a, b| a.total_cmp(b));
}

/// Quantile `q` ∈ [0, 1] of ascending `sorted` data, linear interpolation between order
/// statistics (Hyndman & Fan type 7, the default of R and NumPy). `None` when empty.
pub(crate) fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let q = if q.is_finite() {
        q.clamp(0.0, 1.0)
    } else {
        0.5
    };
    // h = (n − 1)·q; x = x_⌊h⌋ + (h − ⌊h⌋)(x_⌊h⌋+1 − x_⌊h⌋)
    let h = (n - 1) as f64 * q;
    let lo = (h.floor() as usize).min(n - 1);
    let hi = (lo + 1).min(n - 1);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// Median of ascending data.
pub(crate) fn median_sorted(sorted: &[f64]) -> Option<f64> {
    quantile_sorted(sorted, 0.5)
}

/// Median absolute deviation from `centre` (not scaled), of any-order data.
pub(crate) fn mad(values: &[f64], centre: f64) -> Option<f64> {
    let mut dev: Vec<f64> = values.iter().map(|v| (v - centre).abs()).collect();
    sort(&mut dev);
    median_sorted(&dev)
}

/// 1.4826·MAD estimates σ for Gaussian data (1/Φ⁻¹(3/4)).
pub(crate) const MAD_TO_SIGMA: f64 = 1.482_602_218_505_602;

/// Mean and sample standard deviation (n − 1), computed about the first value to limit
/// cancellation. `None` for fewer than two values.
pub(crate) fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n < 2 {
        return None;
    }
    let shift = values[0];
    let (mut s, mut ss) = (0.0, 0.0);
    for v in values {
        let d = v - shift;
        s += d;
        ss += d * d;
    }
    let nf = n as f64;
    let mean = shift + s / nf;
    let var = ((ss - s * s / nf) / (nf - 1.0)).max(0.0);
    Some((mean, var.sqrt()))
}

/// Standard normal quantile Φ⁻¹(p), p ∈ (0, 1). Acklam's rational approximation
/// (relative error < 1.2e-9), P. J. Acklam, "An algorithm for computing the inverse normal
/// cumulative distribution function" (2003).
pub(crate) fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let p_low = 0.02425;
    if p < p_low {
        let q = libm::sqrt(-2.0 * libm::log(p));
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - p_low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -normal_quantile(1.0 - p)
    }
}

/// Student-t quantile t_p(ν), p ∈ (0.5, 1), ν ≥ 1 degrees of freedom. Exact for ν = 1, 2;
/// otherwise the Cornish–Fisher expansion about the normal quantile (Abramowitz & Stegun
/// 26.7.5), within 0.003 of the tables at ν = 3 and better above.
pub(crate) fn t_quantile(p: f64, dof: usize) -> f64 {
    let p = p.clamp(0.5, 1.0 - 1e-12);
    match dof {
        0 | 1 => libm::tan(std::f64::consts::PI * (p - 0.5)),
        2 => (2.0 * p - 1.0) / libm::sqrt(2.0 * p * (1.0 - p)),
        _ => {
            let z = normal_quantile(p);
            let v = dof as f64;
            let z2 = z * z;
            let z3 = z2 * z;
            let z5 = z3 * z2;
            let z7 = z5 * z2;
            let z9 = z7 * z2;
            z + (z3 + z) / (4.0 * v)
                + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
                + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v * v * v)
                + (79.0 * z9 + 776.0 * z7 + 1482.0 * z5 - 1920.0 * z3 - 945.0 * z)
                    / (92160.0 * v * v * v * v)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(median_sorted(&v), Some(2.5));
        assert_eq!(quantile_sorted(&v, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&v, 1.0), Some(4.0));
        assert!((quantile_sorted(&v, 0.25).unwrap() - 1.75).abs() < 1e-12);
        assert_eq!(quantile_sorted(&[], 0.5), None);
        assert_eq!(mad(&[1.0, 2.0, 3.0, 4.0, 100.0], 3.0), Some(1.0));
    }

    #[test]
    fn quantile_functions_match_tables() {
        assert!((normal_quantile(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((normal_quantile(0.01) + 2.326_347_874).abs() < 1e-8);
        // Student t two-sided 5% critical values (standard tables).
        for (dof, t) in [
            (1, 12.706),
            (2, 4.303),
            (3, 3.182),
            (5, 2.571),
            (10, 2.228),
            (38, 2.024),
        ] {
            let got = t_quantile(0.975, dof);
            assert!((got - t).abs() < 0.004, "dof {dof}: {got} vs {t}");
        }
    }

    #[test]
    fn mean_std_is_sample_std() {
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap();
        assert!((m - 5.0).abs() < 1e-12);
        assert!((s - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
    }
}
