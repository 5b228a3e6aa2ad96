//! The walker: a seeded gait, a step-by-step plan along the route, and its kinematics at
//! any time (position, body heading, yaw rate, and the body's step accelerations).
//!
//! Steering is pure pursuit: before each step the body turns towards the next waypoint by
//! at most [`MAX_TURN_RATE_RAD_S`]·(step interval), then the step moves it by its stride in
//! that direction plus a small random direction error. A waypoint is reached when the walker
//! is within 0.6 stride of it (or has just passed it within 2 m). At a third of the waypoints
//! it stops for 2–6 s and turns in place towards the next one.

use core::f64::consts::PI;

use crate::angle::wrap_pi;
use crate::site::GaitParams;

use super::rng::SimRng;
use super::scenario::dist2;
use super::MAX_DURATION_S;

/// Fastest body turn while walking, rad/s (≈ 100°/s).
pub const MAX_TURN_RATE_RAD_S: f64 = 1.75;
/// Turn rate when turning in place during a stop, rad/s.
const STOP_TURN_RATE_RAD_S: f64 = 1.5;
/// Standing still at the start and at the end of a walk, s.
pub const STAND_S: f64 = 2.0;
/// The cadence range of the walker, steps/s (task: ~1.6–2.1 steps/s).
pub const CADENCE_RANGE_HZ: (f64, f64) = (1.6, 2.1);
/// How much shorter than the default profile's the walker's stride is drawn, at each end of
/// [`CADENCE_RANGE_HZ`] (uniform, fraction of the default stride).
pub const STRIDE_SHORTFALL_RANGE: (f64, f64) = (0.11, 0.24);

/// The walker's true gait, as drawn from the seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkerGait {
    /// True step size = slope·f + intercept (f in steps/s), m.
    pub gait: GaitParams,
    /// 1-sigma of a step's stride around the gait line, fraction of the stride.
    pub stride_noise_frac: f64,
    /// 1-sigma of a step interval around 1/cadence, fraction of the interval.
    pub interval_jitter_frac: f64,
    /// 1-sigma of the direction of one step around the body heading, rad.
    pub step_direction_std_rad: f64,
    /// Probability of stopping at a waypoint.
    pub stop_prob: f64,
    /// Stop duration range, s.
    pub stop_range_s: (f64, f64),
}

/// The thesis default step size at `f` steps/s: 0.5254·f − 0.0967 m (eq. 3.3).
pub fn default_stride_m(f_hz: f64) -> f64 {
    let g = GaitParams::default();
    g.slope * f_hz + g.intercept
}

impl WalkerGait {
    /// Draws a gait whose stride is 10–25% shorter than the default profile's over the whole
    /// cadence range: the shortfall is drawn in 11–24% at both ends of [`CADENCE_RANGE_HZ`];
    /// the line through both points keeps the ratio between them everywhere in between (a
    /// ratio of two positive linear functions is monotone). Always shorter: the default is
    /// 20–30% long for an average walker (thesis §4.1), and a 10–25% *longer* stride at
    /// 2 steps/s would be a 2.2 m/s jog rather than a walk.
    pub fn draw(r: &mut SimRng) -> Self {
        let sign = -1.0;
        let (f_lo, f_hi) = CADENCE_RANGE_HZ;
        let (a, b) = STRIDE_SHORTFALL_RANGE;
        let s_lo = (1.0 + sign * r.range(a, b)) * default_stride_m(f_lo);
        let s_hi = (1.0 + sign * r.range(a, b)) * default_stride_m(f_hi);
        let slope = (s_hi - s_lo) / (f_hi - f_lo);
        Self {
            gait: GaitParams {
                slope,
                intercept: s_lo - slope * f_lo,
            },
            stride_noise_frac: 0.04,
            interval_jitter_frac: 0.04,
            step_direction_std_rad: 2f64.to_radians(),
            stop_prob: 1.0 / 3.0,
            stop_range_s: (2.0, 6.0),
        }
    }

    /// Mean stride at cadence `f_hz`, m.
    pub fn stride_m(&self, f_hz: f64) -> f64 {
        (self.gait.slope * f_hz + self.gait.intercept).max(0.0)
    }
}

/// One true step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthStep {
    /// Heel strike: the step is complete, s.
    pub t_s: f64,
    /// The body starts moving for this step, s.
    pub t_start_s: f64,
    /// Position before the step, site m.
    pub from: [f64; 2],
    /// Position after the step, site m.
    pub to: [f64; 2],
    /// Stride length, m.
    pub stride_m: f64,
    /// Body heading (site bearing, rad) during the step; the step's own direction differs
    /// from it by the injected direction error.
    pub heading_rad: f64,
    /// The cadence of the walking segment, steps/s.
    pub cadence_hz: f64,
    /// Vertical bounce peak-to-peak at this heel strike, m/s².
    pub bounce_m_s2: f64,
    /// Peak of the heel-strike impact transient, m/s².
    pub impact_m_s2: f64,
    /// Index of the walking bout (a run of steps between stops).
    pub bout: usize,
}

/// A stop at a waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthStop {
    /// Start, s.
    pub t_start_s: f64,
    /// End, s.
    pub t_end_s: f64,
}

/// The whole walk, planned before any sample is drawn.
#[derive(Debug, Clone)]
pub struct WalkPlan {
    /// Every step in time order.
    pub steps: Vec<TruthStep>,
    /// Stops at waypoints.
    pub stops: Vec<TruthStop>,
    /// Start position, site m.
    pub start: [f64; 2],
    /// End of the walk (and of the trace), s.
    pub end_s: f64,
    /// Heading keyframes (t, site bearing), interpolated by raised cosines.
    keys: Vec<(f64, f64)>,
    /// First and last step index of each bout.
    bouts: Vec<(usize, usize)>,
}

/// The body's state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position, site m.
    pub pos: [f64; 2],
    /// Body heading, site bearing, rad.
    pub heading_rad: f64,
    /// d(heading)/dt, rad/s (clockwise positive, as bearings).
    pub heading_rate_rad_s: f64,
    /// Vertical acceleration of the step bounce, m/s² (up positive).
    pub acc_up_m_s2: f64,
    /// Forward acceleration (along the body heading), m/s².
    pub acc_fwd_m_s2: f64,
    /// Lateral acceleration (to the right), m/s².
    pub acc_right_m_s2: f64,
}

fn bearing(from: [f64; 2], to: [f64; 2]) -> f64 {
    libm::atan2(to[0] - from[0], to[1] - from[1])
}

impl WalkPlan {
    /// Plans a walk along `route` (a closed lap), `laps` times, or until `duration_s`; a walk
    /// of laps ends at [`MAX_DURATION_S`] at the latest.
    pub fn plan(
        route: &[[f64; 2]],
        gait: &WalkerGait,
        laps: u32,
        duration_s: Option<f64>,
        r: &mut SimRng,
    ) -> Self {
        let start = route.first().copied().unwrap_or([0.0, 0.0]);
        let n = route.len().max(1);
        let target_of = |i: usize| route.get((i + 1) % n).copied().unwrap_or(start);
        let n_targets = if duration_s.is_some() {
            usize::MAX
        } else {
            (laps.max(1) as usize) * n
        };
        let t_stop_planning = (duration_s.unwrap_or(MAX_DURATION_S) - STAND_S).max(0.0);
        let mut steps = Vec::new();
        let mut stops = Vec::new();
        let mut bouts: Vec<(usize, usize)> = Vec::new();
        let mut t = STAND_S;
        let mut pos = start;
        let mut target_i = 0usize;
        let mut psi = bearing(pos, target_of(0));
        let mut keys = vec![(0.0, psi)];
        let mut cadence = r.range(CADENCE_RANGE_HZ.0, CADENCE_RANGE_HZ.1);
        let mut bout = 0usize;
        let mut bout_first = 0usize;
        let mut seg_steps = 0usize;
        while target_i < n_targets && t < t_stop_planning && n > 1 {
            let target = target_of(target_i);
            let interval = (1.0 + gait.interval_jitter_frac * r.normal()).clamp(0.8, 1.2) / cadence;
            let desired = bearing(pos, target);
            let max_turn = MAX_TURN_RATE_RAD_S * interval;
            psi = wrap_pi(psi + wrap_pi(desired - psi).clamp(-max_turn, max_turn));
            let stride = gait.stride_m(cadence) * (1.0 + gait.stride_noise_frac * r.normal());
            let stride = stride.max(0.05);
            let dir = psi + gait.step_direction_std_rad * r.normal();
            let to = [
                pos[0] + stride * libm::sin(dir),
                pos[1] + stride * libm::cos(dir),
            ];
            let bounce = r.range(2.0, 4.0);
            let impact = r.range(3.0, 6.0);
            steps.push(TruthStep {
                t_s: t + interval,
                t_start_s: t,
                from: pos,
                to,
                stride_m: stride,
                heading_rad: psi,
                cadence_hz: cadence,
                bounce_m_s2: bounce,
                impact_m_s2: impact,
                bout,
            });
            keys.push((t + 0.5 * interval, psi));
            t += interval;
            pos = to;
            seg_steps += 1;
            let d = dist2(pos, target);
            let ahead =
                (target[0] - pos[0]) * libm::sin(psi) + (target[1] - pos[1]) * libm::cos(psi);
            let arrived =
                d < 0.6 * gait.stride_m(cadence) || (d < 2.0 && ahead < 0.0) || seg_steps > 400;
            if !arrived {
                continue;
            }
            target_i += 1;
            seg_steps = 0;
            cadence = r.range(CADENCE_RANGE_HZ.0, CADENCE_RANGE_HZ.1);
            let last = target_i >= n_targets || t >= t_stop_planning;
            if !last && r.chance(gait.stop_prob) {
                let dur = r.range(gait.stop_range_s.0, gait.stop_range_s.1);
                bouts.push((bout_first, steps.len() - 1));
                bout += 1;
                bout_first = steps.len();
                // Turn in place towards the next waypoint, starting once the bounce has died.
                let new_psi = bearing(pos, target_of(target_i));
                let turn = wrap_pi(new_psi - psi).abs();
                let t_turn = (turn / STOP_TURN_RATE_RAD_S).clamp(0.5, dur - 0.8);
                keys.push((t + 0.4, psi));
                keys.push((t + 0.4 + t_turn, new_psi));
                psi = new_psi;
                stops.push(TruthStop {
                    t_start_s: t,
                    t_end_s: t + dur,
                });
                t += dur;
            }
        }
        if steps.len() > bout_first {
            bouts.push((bout_first, steps.len() - 1));
        }
        let end_s = duration_s
            .unwrap_or((t + STAND_S).min(MAX_DURATION_S))
            .max(0.0);
        Self {
            steps,
            stops,
            start,
            end_s,
            keys,
            bouts,
        }
    }

    /// Total true distance walked, m.
    pub fn distance_m(&self) -> f64 {
        self.steps.iter().map(|s| dist2(s.from, s.to)).sum()
    }

    /// Steps completed (heel strikes) at or before `t_s`.
    pub fn steps_at(&self, t_s: f64) -> usize {
        self.steps.partition_point(|s| s.t_s <= t_s)
    }

    /// Position at `t_s`: linear within a step, still between steps.
    pub fn position_at(&self, t_s: f64) -> [f64; 2] {
        let k = self.steps.partition_point(|s| s.t_s <= t_s);
        match self.steps.get(k) {
            Some(s) if t_s >= s.t_start_s => {
                let tau = (t_s - s.t_start_s) / (s.t_s - s.t_start_s).max(1e-9);
                [
                    s.from[0] + tau * (s.to[0] - s.from[0]),
                    s.from[1] + tau * (s.to[1] - s.from[1]),
                ]
            }
            _ => k
                .checked_sub(1)
                .and_then(|i| self.steps.get(i))
                .map_or(self.start, |s| s.to),
        }
    }

    /// Body heading and its rate at `t_s`: raised-cosine interpolation between keyframes,
    /// ψ = ψa + Δ·(1 − cos πτ)/2, ψ̇ = Δ·π·sin(πτ)/(2·(tb − ta)), Δ = wrap(ψb − ψa).
    pub fn heading_at(&self, t_s: f64) -> (f64, f64) {
        let k = self.keys.partition_point(|kf| kf.0 <= t_s);
        if k == 0 {
            return (self.keys.first().map_or(0.0, |kf| kf.1), 0.0);
        }
        let (ta, pa) = self.keys[k - 1];
        let Some(&(tb, pb)) = self.keys.get(k) else {
            return (pa, 0.0);
        };
        let span = (tb - ta).max(1e-9);
        let tau = ((t_s - ta) / span).clamp(0.0, 1.0);
        let delta = wrap_pi(pb - pa);
        let psi = wrap_pi(pa + delta * 0.5 * (1.0 - libm::cos(PI * tau)));
        let rate = delta * PI * libm::sin(PI * tau) / (2.0 * span);
        (psi, rate)
    }

    /// Step accelerations at `t_s` (up, forward, right), m/s²: a vertical bounce at the step
    /// frequency, peaking at each heel strike, with a second harmonic; a forward surge at the
    /// step frequency; a lateral sway at half of it (left and right steps alternate). Inside
    /// a bout the gait phase φ runs from k−1 to k over step k; the amplitude is interpolated
    /// between heel strikes; it fades in over the first step and out over half a step after
    /// the last heel strike, so every bounce peak is one step.
    ///   up    = e·(A/2)·(cos 2πφ + 0.25·cos(4πφ + 0.8))
    ///   fwd   = e·0.3·A·sin(2πφ + 0.3)
    ///   right = e·0.25·A·sin(πφ)
    /// plus a heel-strike impact after each heel strike t_h (Δ = t − t_h, τ = 30 ms):
    ///   up += I·(Δ/τ)·exp(1 − Δ/τ)
    /// (vertical only: a mean horizontal push would tilt every gravity estimate)
    /// (peak I = 3–6 m/s² at Δ = τ). A handheld phone in the Oxford step data (user1, hand,
    /// CC BY 4.0) shows a median |a| peak-to-peak of 7.4 m/s² per 0.6 s, 2.3 m/s² after the
    /// step detector's low-pass; the bounce alone gives 3.2 and 1.0.
    pub fn step_accel_at(&self, t_s: f64) -> [f64; 3] {
        let mut a = self.bounce_at(t_s);
        let k = self.steps.partition_point(|s| s.t_s <= t_s);
        if let Some(s) = k.checked_sub(1).and_then(|i| self.steps.get(i)) {
            const TAU_S: f64 = 0.03;
            let x = (t_s - s.t_s) / TAU_S;
            if x < 12.0 {
                let pulse = s.impact_m_s2 * x * libm::exp(1.0 - x);
                a[0] += pulse;
            }
        }
        a
    }

    /// The bounce, surge and sway of [`Self::step_accel_at`] without the impact.
    fn bounce_at(&self, t_s: f64) -> [f64; 3] {
        let b = self
            .bouts
            .partition_point(|&(first, _)| self.steps[first].t_start_s <= t_s);
        let Some(&(i0, i1)) = b.checked_sub(1).and_then(|i| self.bouts.get(i)) else {
            return [0.0; 3];
        };
        let last = &self.steps[i1];
        let t_last = last.t_s - last.t_start_s;
        let (phi, env, amp) = if t_s > last.t_s {
            let tau = (t_s - last.t_s) / t_last.max(1e-9);
            if tau >= 0.5 {
                return [0.0; 3];
            }
            (
                (i1 - i0) as f64 + tau,
                0.5 * (1.0 + libm::cos(2.0 * PI * tau)),
                last.bounce_m_s2,
            )
        } else {
            let k = self.steps.partition_point(|s| s.t_s < t_s).clamp(i0, i1);
            let s = &self.steps[k];
            let tau = ((t_s - s.t_start_s) / (s.t_s - s.t_start_s).max(1e-9)).clamp(0.0, 1.0);
            let phi = (k - i0) as f64 - 1.0 + tau;
            if k == i0 {
                (phi, 0.5 * (1.0 - libm::cos(PI * tau)), s.bounce_m_s2)
            } else {
                let a0 = self.steps[k - 1].bounce_m_s2;
                (phi, 1.0, a0 + tau * (s.bounce_m_s2 - a0))
            }
        };
        let w = 2.0 * PI * phi;
        [
            env * 0.5 * amp * (libm::cos(w) + 0.25 * libm::cos(2.0 * w + 0.8)),
            env * 0.3 * amp * libm::sin(w + 0.3),
            env * 0.25 * amp * libm::sin(PI * phi),
        ]
    }

    /// Everything about the body at `t_s`.
    pub fn kinematics_at(&self, t_s: f64) -> Kinematics {
        let (heading_rad, heading_rate_rad_s) = self.heading_at(t_s);
        let [up, fwd, right] = self.step_accel_at(t_s);
        Kinematics {
            pos: self.position_at(t_s),
            heading_rad,
            heading_rate_rad_s,
            acc_up_m_s2: up,
            acc_fwd_m_s2: fwd,
            acc_right_m_s2: right,
        }
    }

    /// Ground speed at `t_s`, m/s.
    pub fn speed_at(&self, t_s: f64) -> f64 {
        let k = self.steps.partition_point(|s| s.t_s <= t_s);
        match self.steps.get(k) {
            Some(s) if t_s >= s.t_start_s => dist2(s.from, s.to) / (s.t_s - s.t_start_s).max(1e-9),
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::streams;

    fn plan(seed: u64) -> (WalkerGait, WalkPlan) {
        let mut r = SimRng::new(seed, streams::GAIT);
        let g = WalkerGait::draw(&mut r);
        let route = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let p = WalkPlan::plan(&route, &g, 2, None, &mut SimRng::new(seed, streams::WALK));
        (g, p)
    }

    #[test]
    fn gait_differs_from_default_by_10_to_25_percent() {
        for seed in 0..200 {
            let g = WalkerGait::draw(&mut SimRng::new(seed, streams::GAIT));
            for f in [1.6, 1.75, 1.9, 2.1] {
                let ratio = g.stride_m(f) / default_stride_m(f) - 1.0;
                assert!(
                    (0.10..=0.25).contains(&ratio.abs()),
                    "seed {seed} f {f}: {ratio}"
                );
            }
        }
    }

    #[test]
    fn many_laps_stop_at_the_longest_walk() {
        let mut r = SimRng::new(3, streams::GAIT);
        let g = WalkerGait::draw(&mut r);
        // A 1 km lap takes ≈ 12 min, so 1000 laps would take ≈ 8 days.
        let route = [[0.0, 0.0], [500.0, 0.0]];
        let p = WalkPlan::plan(&route, &g, 1000, None, &mut SimRng::new(3, streams::WALK));
        assert!(p.end_s <= MAX_DURATION_S, "{}", p.end_s);
        assert!(p.end_s > MAX_DURATION_S - 60.0, "{}", p.end_s);
        assert!(p.steps.last().unwrap().t_s <= MAX_DURATION_S);
    }

    #[test]
    fn the_walk_visits_every_waypoint_and_is_continuous() {
        let (_, p) = plan(5);
        assert!(p.steps.len() > 60, "{}", p.steps.len());
        for w in p.steps.windows(2) {
            assert!(w[1].t_start_s >= w[0].t_s - 1e-12);
            assert_eq!(w[1].from, w[0].to);
        }
        // Passes within a stride of each corner.
        for c in [[10.0, 0.0], [10.0, 10.0], [0.0, 10.0]] {
            let best = p
                .steps
                .iter()
                .map(|s| dist2(s.to, c))
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1.0, "{c:?} {best}");
        }
        // Heading is continuous in time.
        let mut prev = p.heading_at(0.0).0;
        let mut t = 0.0;
        while t < p.end_s {
            let h = p.heading_at(t).0;
            assert!(wrap_pi(h - prev).abs() < 0.1, "jump at {t}");
            prev = h;
            t += 0.01;
        }
    }
}
