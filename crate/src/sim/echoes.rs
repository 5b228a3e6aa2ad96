//! The infrastructure's measurements: raw ToF echoes, converted FTM ranges, and GPS fixes.
//!
//! ToF (thesis §1.2, eq. 1.4): an echo at distance d (3D, phone at [`PHONE_HEIGHT_M`]) reads
//!   cycles = round(ref0(rate) + d / (c / (2·clock)) + jitter + multipath)
//! with jitter ~ N(0, σ_j²), multipath ~ Exp(mean·(1 + d/scale)) on a fraction of the
//! echoes, and rare huge outliers uniform over ref0 ± span. Each anchor answers in its own
//! slot of the cycle (sequential polling) with 10 echoes at each of the 4 rates, at random
//! times within the slot; an anchor misses a whole cycle with the dropout probability.

use super::imu::MagField;
use super::rng::SimRng;
use super::scenario::{round_to, FtmNoise, TofNoise, TOF_RATES_MBPS};
use super::walk::WalkPlan;
use crate::site::{rate_key, Anchor, SPEED_OF_LIGHT_MPS};
use crate::trace::{EventKind, Gps, RangeMeasurement, TofEcho};

/// Height of the phone above the floor, m.
pub const PHONE_HEIGHT_M: f64 = 1.2;

/// Counts of what the ranging and GPS generators injected.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InjectedCounts {
    /// (anchor, cycle) pairs considered.
    pub anchor_cycles: u64,
    /// Of which the anchor did not answer at all.
    pub dropouts: u64,
    /// ToF echoes emitted.
    pub echoes: u64,
    /// Echoes with a multipath excess.
    pub multipath: u64,
    /// Echoes replaced by a huge outlier.
    pub outliers: u64,
    /// FTM ranges emitted.
    pub ranges: u64,
    /// Ranges with a non-line-of-sight excess.
    pub nlos: u64,
    /// Ranges replaced by garbage.
    pub range_outliers: u64,
    /// GPS fixes emitted.
    pub gps_fixes: u64,
    /// GPS fixes more than 10 m off.
    pub gps_bad: u64,
}

/// 3D distance from the phone at site position `p` to `a`, m.
pub fn distance_3d(p: [f64; 2], a: &Anchor) -> f64 {
    let dz = a.z - PHONE_HEIGHT_M;
    ((p[0] - a.x).powi(2) + (p[1] - a.y).powi(2) + dz * dz).sqrt()
}

/// One ToF echo at distance `d_m`: (cycles, had multipath, was an outlier).
pub fn tof_echo(r: &mut SimRng, n: &TofNoise, ref0: f64, d_m: f64) -> (f64, bool, bool) {
    let m_per_cycle = SPEED_OF_LIGHT_MPS / (2.0 * n.clock_hz);
    let outlier = r.chance(n.outlier_prob);
    let multipath = r.chance(n.multipath_prob);
    let jitter = r.gauss(0.0, n.jitter_std_cycles);
    let excess = if multipath {
        r.exponential(n.multipath_mean_at(d_m))
    } else {
        0.0
    };
    let wild = r.range(-n.outlier_span_cycles, n.outlier_span_cycles);
    let cycles = if outlier {
        (ref0 + wild).round()
    } else {
        (ref0 + d_m / m_per_cycle + jitter + excess).round()
    };
    (cycles, multipath && !outlier, outlier)
}

/// One FTM range at distance `d_m`: (distance_m, reported std_m, NLOS, outlier).
pub fn ftm_range(r: &mut SimRng, n: &FtmNoise, id: &str, d_m: f64) -> (f64, f64, bool, bool) {
    let std = n.std_at(id, d_m);
    let bias = n.bias_m.get(id).copied().unwrap_or(0.0);
    let nlos = r.chance(n.nlos_prob);
    let outlier = r.chance(n.outlier_prob);
    let g = r.gauss(0.0, std);
    let excess = if nlos {
        r.exponential(n.nlos_mean_m * (1.0 + d_m / n.std_scale_m))
    } else {
        0.0
    };
    let garbage = r.range(0.0, n.outlier_max_m);
    let dist = if outlier {
        garbage
    } else {
        d_m + bias + g + excess
    };
    (dist, std, nlos && !outlier, outlier)
}

/// The ToF echoes of one cycle window [t0, t0 + cycle_s): per answering anchor, its slot.
#[allow(clippy::too_many_arguments)]
pub fn tof_cycle(
    r: &mut SimRng,
    noise: &TofNoise,
    anchors: &[Anchor],
    answering: &[bool],
    plan: &WalkPlan,
    t0: f64,
    cycle_s: f64,
    end_s: f64,
    counts: &mut InjectedCounts,
    out: &mut Vec<(f64, EventKind)>,
) {
    let slot = cycle_s / anchors.len().max(1) as f64;
    let per_anchor = noise.echoes_per_rate * TOF_RATES_MBPS.len();
    for (i, a) in anchors.iter().enumerate() {
        if !answering[i] {
            continue;
        }
        let mut times: Vec<f64> = (0..per_anchor)
            .map(|_| t0 + slot * (i as f64 + r.uniform()))
            .collect();
        times.sort_by(f64::total_cmp);
        for (j, t) in times.into_iter().enumerate() {
            let rate = TOF_RATES_MBPS[j % TOF_RATES_MBPS.len()];
            let ref0 = noise
                .ref0_cycles_true
                .get(&rate_key(rate))
                .copied()
                .unwrap_or(0.0);
            let d = distance_3d(plan.position_at(t), a);
            let (cycles, mp, ol) = tof_echo(r, noise, ref0, d);
            if t > end_s {
                continue;
            }
            counts.echoes += 1;
            counts.multipath += mp as u64;
            counts.outliers += ol as u64;
            out.push((
                t,
                EventKind::Tof(TofEcho {
                    anchor: a.id.clone(),
                    rate_mbps: rate,
                    cycles,
                }),
            ));
        }
    }
}

/// Per-anchor FTM clocks: each anchor ranges every `period_s` (± 10% jitter) from a random
/// phase.
#[derive(Debug, Clone)]
pub(crate) struct FtmGen {
    next_t: Vec<f64>,
}

impl FtmGen {
    pub fn new(r: &mut SimRng, n_anchors: usize, period_s: f64) -> Self {
        Self {
            next_t: (0..n_anchors).map(|_| r.range(0.0, period_s)).collect(),
        }
    }

    /// The ranges with t in [.., t1) (and ≤ end_s); anchors that are not answering in this
    /// cycle skip their slots.
    #[allow(clippy::too_many_arguments)]
    pub fn cycle(
        &mut self,
        r: &mut SimRng,
        noise: &FtmNoise,
        anchors: &[Anchor],
        answering: &[bool],
        plan: &WalkPlan,
        t1: f64,
        end_s: f64,
        counts: &mut InjectedCounts,
        out: &mut Vec<(f64, EventKind)>,
    ) {
        for (i, a) in anchors.iter().enumerate() {
            while self.next_t[i] < t1 {
                let t = self.next_t[i];
                self.next_t[i] += noise.period_s * r.range(0.9, 1.1);
                let d = distance_3d(plan.position_at(t), a);
                let (dist, std, nlos, ol) = ftm_range(r, noise, &a.id, d);
                if !answering[i] || t > end_s {
                    continue;
                }
                counts.ranges += 1;
                counts.nlos += nlos as u64;
                counts.range_outliers += ol as u64;
                out.push((
                    t,
                    EventKind::Range(RangeMeasurement {
                        anchor: a.id.clone(),
                        distance_m: round_to(dist, 1e-3),
                        std_m: round_to(std, 1e-3),
                        device: None,
                    }),
                ));
            }
        }
    }
}

/// Latitude and longitude of the site origin for GPS, degrees (Thun area, near the thesis's
/// testbed).
pub const GPS_ORIGIN_DEG: (f64, f64) = (46.75, 7.63);
/// Mean Earth radius, m (IUGG), as in `calibrate::gait`.
const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// GPS at 1 Hz: a Gauss–Markov error (σ 2.5 m per axis, τ 20 s) plus white 1 m, a reported
/// accuracy wandering in 3–8 m, and 4% bad fixes 10–30 m off.
#[derive(Debug, Clone)]
pub(crate) struct GpsGen {
    next_t: f64,
    err: [f64; 2],
    acc_m: f64,
}

impl GpsGen {
    pub fn new(r: &mut SimRng) -> Self {
        Self {
            next_t: 1.0,
            err: [r.gauss(0.0, 2.5), r.gauss(0.0, 2.5)],
            acc_m: r.range(3.0, 8.0),
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub fn cycle(
        &mut self,
        r: &mut SimRng,
        plan: &WalkPlan,
        rotation_rad: f64,
        t1: f64,
        end_s: f64,
        counts: &mut InjectedCounts,
        out: &mut Vec<(f64, EventKind)>,
    ) {
        const TAU_S: f64 = 20.0;
        const SIGMA_M: f64 = 2.5;
        let rho = libm::exp(-1.0 / TAU_S);
        while self.next_t < t1 && self.next_t <= end_s {
            let t = self.next_t;
            self.next_t += 1.0;
            for e in &mut self.err {
                *e = rho * *e + (1.0 - rho * rho).sqrt() * SIGMA_M * r.normal();
            }
            self.acc_m = (self.acc_m + r.gauss(0.0, 0.3)).clamp(3.0, 8.0);
            let mut e = [
                self.err[0] + r.gauss(0.0, 1.0),
                self.err[1] + r.gauss(0.0, 1.0),
            ];
            let bad = r.chance(0.04);
            let (bad_m, bad_dir) = (r.range(10.0, 30.0), r.range(0.0, core::f64::consts::TAU));
            if bad {
                e = [bad_m * libm::sin(bad_dir), bad_m * libm::cos(bad_dir)];
            }
            let p = plan.position_at(t);
            let en = MagField::site_to_en(rotation_rad, [p[0] + e[0], p[1] + e[1]]);
            let (lat0, lon0) = GPS_ORIGIN_DEG;
            let lat = lat0 + (en[1] / EARTH_RADIUS_M).to_degrees();
            let lon = lon0 + (en[0] / (EARTH_RADIUS_M * libm::cos(lat0.to_radians()))).to_degrees();
            let speed = (plan.speed_at(t) + r.gauss(0.0, 0.1)).max(0.0);
            counts.gps_fixes += 1;
            counts.gps_bad += (e[0].hypot(e[1]) > 10.0) as u64;
            out.push((
                t,
                EventKind::Gps(Gps {
                    lat: round_to(lat, 1e-8),
                    lon: round_to(lon, 1e-8),
                    accuracy_m: round_to(self.acc_m, 0.1),
                    speed_mps: Some(round_to(speed, 0.01)),
                }),
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::streams;
    use crate::sim::scenario::{venue, RangingTruth, Scenario};

    #[test]
    fn echo_statistics_follow_the_model() {
        let RangingTruth::Tof(n) = venue(0, Scenario::ThesisTestbed).ranging else {
            panic!()
        };
        let mut r = SimRng::new(9, streams::ECHO);
        let d = 15.0;
        let mpc = SPEED_OF_LIGHT_MPS / (2.0 * n.clock_hz);
        let (mut mp, mut ol, mut sum, mut k) = (0, 0, 0.0, 0);
        let total = 100_000;
        for _ in 0..total {
            let (c, m, o) = tof_echo(&mut r, &n, 19040.0, d);
            assert_eq!(c.fract(), 0.0);
            mp += m as u32;
            ol += o as u32;
            if !o {
                sum += c - 19040.0 - d / mpc;
                k += 1;
            }
        }
        let f_mp = mp as f64 / total as f64;
        let f_ol = ol as f64 / total as f64;
        assert!((f_mp - 0.3).abs() < 0.01, "{f_mp}");
        assert!((f_ol - 0.003).abs() < 0.001, "{f_ol}");
        // Mean excess = P(mp)·mean(d) = 0.3·1.2·2 = 0.72 cycles.
        let mean = sum / k as f64;
        assert!((mean - 0.72).abs() < 0.05, "{mean}");
    }
}
