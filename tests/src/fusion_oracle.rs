//! Is the posterior CRB of the simulated testbed attainable, and what keeps the tracker from
//! it? The core's EKF (`filter::ekf::Estimate` through `filter::delayed::History`, as the
//! tracker runs it) is fed what each stage *knows*, on the testbed with every phone error
//! switched off (`--ablate mag-disturbance,gyro-bias,hand-offset,accel-offset,pitch-wander`),
//! the steps at the true heel strikes, Gaussian ranges of the echo pipeline's spread (0.655 m,
//! `fusion_budget`) at each anchor's ranging time, and the filter's noise set to what the
//! simulator injected (4 % stride, 2° step direction, no random walks, no gates).
//!
//! Three things are switched:
//! - **bearing** of each step: the walker's true body heading during the step (`truth`); the
//!   front end's heading when the step is applied, at the heel strike, as the tracker does
//!   (`strike`); the front end's heading half a step period earlier (`mid-step`). The
//!   simulated body turns between steps with keyframes at mid-step (`sim/walk.rs`), so in
//!   turns the heading at the strike is already half-way to the next step's direction.
//! - **stride**: the walker's own profile at its true cadence (`truth`), the front end's
//!   (profile at the cadence it measured, the median of five step intervals, `front end`),
//!   or the profile at the cadence of the last interval alone (`last step`).
//! - **in-step motion**: the filter's position is the last landed foot; the walker and the
//!   ranges are part-way into the next stride. `none`: ranges are fused as if from the last
//!   foot and the track shows that foot (the tracker today). `exact`: the true part of the
//!   stride is known. `look-ahead`: ranges use the fraction between the two strikes of the
//!   next step's stride and bearing, applied at once, so the estimate already knows a step
//!   that has not happened yet (up to one step of look-ahead: not causal). `causal`: a range
//!   is first seen with the last step carried on for the time since its strike, and
//!   re-applied as in `look-ahead` once the next step is known, so each estimate uses only
//!   what had happened by its time. In both, the track shows the last step's stride carried
//!   on for the time since its strike (capped at one stride, dropped 1.5 periods after the
//!   strike, when the walker has stopped). `causal-now`: as `causal`, but the last stride
//!   is carried on along the front end's heading at the time, and dropped 1.1 periods after
//!   the strike (a strike that was due has not come: the walker stopped).
//!
//! The error is scored at every 10 Hz truth row against the filter's estimate at that time
//! (position plus the in-step part where the stage has one).
//!
//! **With the phone's errors back** ([`prepare_with`], [`stage_tuned`]): the same stages on
//! a simulation that keeps some of the phone's errors (the compass bends, the gyro bias, the
//! hand offset, the accelerometer offset, the pitch wander), the filter tuned as the tracker
//! is ([`Tuning::Tracker`]: its process noise, gates and priors), with its position walk
//! while walking and its heading-bias walks set. The injected-noise filter cannot take those
//! errors (its heading bias neither moves nor starts uncertain), so this is what a filter
//! that must live with them reaches, still with the true heel strikes and Gaussian ranges.
//!
//! `cargo run --release -p tofu-tests --example fusion_oracle [RUNS]` prints the table;
//! `tests/tests/sim_testbed.rs` checks that the bound is valid and attainable.

use nalgebra::Vector2;
use tofu_core::filter::delayed::{apply, Gates, History, Input, Measurement};
use tofu_core::filter::ekf::{Estimate, Motion, ProcessNoise, RangeObs};
use tofu_core::pdr::dead_reckoning::PdrFrontEnd;
use tofu_core::replay::cycles::windows;
use tofu_core::sim::echoes::{distance_3d, PHONE_HEIGHT_M};
use tofu_core::sim::imu::HAND_OFFSET_MAX_DEG;
use tofu_core::sim::pcrb::gait_unknown_prior_stds;
use tofu_core::sim::rng::SimRng;
use tofu_core::sim::walk::WalkPlan;
use tofu_core::sim::walk::STRIDE_SHORTFALL_RANGE;
use tofu_core::sim::{pcrb, simulate, Ablation, Scenario, SimOptions, Simulation};
use tofu_core::tracker::TrackerConfig;
use tofu_core::{Event, EventKind};

/// Spread of the Gaussian ranges, m (the echo pipeline's, measured by `fusion_budget`).
const RANGE_STD_M: f64 = 0.655;
/// Stream id of the Gaussian ranges (the same as `fusion_budget`'s).
const GAUSS_STREAM: u64 = 0x6a55;
/// Truth rows, s.
const TRUTH_DT_S: f64 = 0.1;

/// Where each step's bearing comes from.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum Bearing {
    /// The walker's true body heading during the step.
    Truth,
    /// The front end's heading when the step is applied.
    Strike,
    /// The front end's heading half a step period earlier.
    MidStep,
}

/// Where each step's length comes from.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum Stride {
    /// The walker's own profile at its true cadence.
    Truth,
    /// The front end's (profile at the cadence it measured: 1 / median of the last five
    /// step intervals).
    FrontEnd,
    /// The profile at the cadence of the last step interval alone (what a one-interval
    /// cadence window would give; the front end's where there is none within 2 s).
    LastInterval,
}

/// How the part of the stride in progress is known.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum InStep {
    /// Not at all: the position is the last landed foot.
    None,
    /// Exactly.
    Exact,
    /// Ranges placed with the next step's stride and bearing before that step is known
    /// (up to one step of look-ahead).
    LookAhead,
    /// Predicted from the last step; ranges re-seen once the next step is known.
    Causal,
    /// As `Causal`, but the last step is carried on along the front end's heading at the
    /// time (where the walker is turning now, not where the last step went), and dropped
    /// 1.1 periods after its strike, as soon as a strike that was due has not come.
    CausalNow,
}

/// The filter's noise, gates and priors.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum Tuning {
    /// What the simulator injected (the walker's stride and step-direction scatter), no
    /// random walks, no gates, the heading bias and stride scale known.
    Injected,
    /// The tracker's (`TrackerConfig::default()`: its process noise, range gate, heading-bias
    /// and stride-scale priors), with the position walk while walking (and while moving
    /// unseen) set to `pos_walk_m_per_sqrt_s` and both heading-bias walks (per second and
    /// per metre) scaled by `bias_walk_scale`.
    Tracker {
        pos_walk_m_per_sqrt_s: f64,
        bias_walk_scale: f64,
    },
}

impl Tuning {
    /// The tracker's own tuning, unchanged.
    pub fn tracker() -> Self {
        let n = TrackerConfig::default().noise;
        Tuning::Tracker {
            pos_walk_m_per_sqrt_s: n.pos_walk_walking_m_per_sqrt_s,
            bias_walk_scale: 1.0,
        }
    }

    /// Process noise, gates and (heading-bias, stride-scale) prior stds for a walker whose
    /// stride scatters by `stride_noise_frac`.
    fn filter(&self, stride_noise_frac: f64) -> (ProcessNoise, Gates, (f64, f64)) {
        match *self {
            Tuning::Injected => (
                ProcessNoise::steps_only(stride_noise_frac),
                Gates {
                    fix_nis: f64::INFINITY,
                    range_nis: f64::INFINITY,
                },
                (1e-6, 1e-6),
            ),
            Tuning::Tracker {
                pos_walk_m_per_sqrt_s,
                bias_walk_scale,
            } => {
                let cfg = TrackerConfig::default();
                let mut noise = cfg.noise;
                noise.pos_walk_walking_m_per_sqrt_s = pos_walk_m_per_sqrt_s;
                noise.pos_walk_moving_m_per_sqrt_s = pos_walk_m_per_sqrt_s;
                noise.bias_walk_rad_per_sqrt_s *= bias_walk_scale;
                noise.bias_walk_rad_per_sqrt_m *= bias_walk_scale;
                (noise, cfg.gates, (cfg.bias_std_rad, cfg.scale_std))
            }
        }
    }
}

/// Every phone error off (what [`prepare`] simulates).
pub const ALL_PHONE_ERRORS_OFF: Ablation = Ablation {
    mag_disturbance: true,
    gyro_bias: true,
    hand_offset: true,
    accel_offset: true,
    pitch_wander: true,
};

/// What the front end made of one true step.
#[derive(Clone, Copy)]
struct FrontEndStep {
    stride_m: f64,
    strike_rad: f64,
    mid_step_rad: f64,
    freq_hz: f64,
}

/// One seed's inputs.
pub struct Run {
    /// The simulation (phone errors off).
    pub sim: Simulation,
    ranges: Vec<(f64, RangeObs)>,
    fe: Vec<FrontEndStep>,
    /// The front end's site bearing after each sensor sample, `(t, rad)`.
    headings: Vec<(f64, f64)>,
    /// The run's PCRB (mean over cycles), m.
    pub bound_m: f64,
    /// The run's PCRB with the stride scale and hand offset unknown, m.
    pub bound_gait_unknown_m: f64,
    /// A heading offset (rad) and stride scale error, drawn as the simulator draws them.
    unknown: (f64, f64),
}

/// Stream id of the drawn heading offset and stride scale.
const UNKNOWN_STREAM: u64 = 0x6a56;

/// Simulates seed `seed` with every phone error off and runs the front end over it.
pub fn prepare(seed: u64) -> Run {
    prepare_with(seed, ALL_PHONE_ERRORS_OFF)
}

/// Simulates seed `seed` with the phone errors `ablate` switches off (the rest on) and runs
/// the front end over it.
pub fn prepare_with(seed: u64, ablate: Ablation) -> Run {
    let sim = simulate(
        seed,
        Scenario::ThesisTestbed,
        &SimOptions {
            ablate,
            ..SimOptions::default()
        },
    );
    let bound = pcrb(&sim, 0.8);
    // Drawn as the simulator draws them (not from the bound's Gaussian stand-ins): the hand
    // offset uniform in ±8°, the stride ratio the mean of two independent 1 − U(a, b)
    // (mid-cadence), as an error relative to its mean ratio.
    let mut u = SimRng::new(seed, UNKNOWN_STREAM);
    let h = u
        .range(-HAND_OFFSET_MAX_DEG, HAND_OFFSET_MAX_DEG)
        .to_radians();
    let (a, b) = STRIDE_SHORTFALL_RANGE;
    let ratio = 1.0 - 0.5 * (u.range(a, b) + u.range(a, b));
    let unknown = (h, ratio / (1.0 - 0.5 * (a + b)) - 1.0);
    let mut r = SimRng::new(seed, GAUSS_STREAM);
    let mut ranges = Vec::new();
    for w in windows(&sim.events, 0.8) {
        for (anchor, t) in w.anchor_times_s() {
            let a = sim.site.anchor(&anchor).expect("simulated anchor");
            let d = distance_3d(sim.truth.position_at(t), a);
            ranges.push((
                t,
                RangeObs {
                    anchor_x_m: a.x,
                    anchor_y_m: a.y,
                    dz_m: a.z - PHONE_HEIGHT_M,
                    distance_m: d + RANGE_STD_M * r.normal(),
                    std_m: RANGE_STD_M,
                    bias_slot: None,
                },
            ));
        }
    }
    ranges.sort_by(|a, b| a.0.total_cmp(&b.0));
    // The front end on the phone's sensors, platform steps at the true heel strikes, the
    // walker's own gait profile in the site.
    let plan = &sim.truth.plan;
    let mut ev = sim.events.clone();
    ev.extend(plan.steps.iter().map(|s| Event {
        t: s.t_s,
        kind: EventKind::Step,
    }));
    ev.sort_by(|a, b| a.t.total_cmp(&b.t));
    let mut site = sim.site.clone();
    site.gait = sim.truth.walker.gait;
    let cfg = TrackerConfig::default();
    let mut front = PdrFrontEnd::new(cfg.pdr.for_trace(&ev), site.frame, site.gait);
    let mut headings: Vec<(f64, f64)> = Vec::new();
    let mut fe = Vec::new();
    for e in &ev {
        let step = front.feed(e);
        if let Some(b) = front.bearing_site_rad() {
            headings.push((e.t, b));
        }
        if let Some(m) = step {
            let t_mid = m.t - 0.5 / m.freq_hz.max(0.1);
            let strike = m.bearing_rad.unwrap_or(0.0);
            fe.push(FrontEndStep {
                stride_m: m.stride_m,
                strike_rad: strike,
                mid_step_rad: bearing_at(&headings, t_mid).unwrap_or(strike),
                freq_hz: m.freq_hz,
            });
        }
    }
    assert_eq!(
        fe.len(),
        plan.steps.len(),
        "one front-end step per true step"
    );
    Run {
        sim,
        ranges,
        fe,
        headings,
        bound_m: bound.pooled_rmse_bound_m,
        bound_gait_unknown_m: bound.pooled_rmse_bound_gait_unknown_m,
        unknown,
    }
}

/// The latest bearing of `headings` (`(t, rad)`, in time order) at or before `t`.
fn bearing_at(headings: &[(f64, f64)], t: f64) -> Option<f64> {
    let k = headings.partition_point(|h| h.0 <= t);
    k.checked_sub(1).map(|i| headings[i].1)
}

/// The time input that takes a filter from `*t_filter` to `t`, moving `*t_filter` there;
/// None if `t` is not later.
fn time_until(t_filter: &mut f64, t: f64) -> Option<Input> {
    (t > *t_filter).then(|| {
        let from_s = core::mem::replace(t_filter, t);
        Input::Time {
            from_s,
            to_s: t,
            motion: Motion::Walking,
        }
    })
}

fn along(len_m: f64, bearing_rad: f64) -> [f64; 2] {
    [
        len_m * libm::sin(bearing_rad),
        len_m * libm::cos(bearing_rad),
    ]
}

/// Σ squared error and count over the truth rows of one run. With `gait_unknown`, every
/// step's bearing is off by the run's drawn heading offset h and its stride by the drawn
/// scale error c (stride/(1 + c)), and the filter starts from the bound's priors of both.
pub fn score(
    run: &Run,
    bearing: Bearing,
    stride: Stride,
    in_step: InStep,
    gait_unknown: bool,
    tuning: Tuning,
) -> (f64, usize) {
    let plan: &WalkPlan = &run.sim.truth.plan;
    let walker = &run.sim.truth.walker;
    let (h, c) = if gait_unknown {
        run.unknown
    } else {
        (0.0, 0.0)
    };
    let step_known = |k: usize| -> (f64, f64) {
        let s = &plan.steps[k];
        let len = match stride {
            Stride::Truth => walker.gait.stride_m(s.cadence_hz),
            Stride::FrontEnd => run.fe[k].stride_m,
            Stride::LastInterval => match k.checked_sub(1).map(|j| s.t_s - plan.steps[j].t_s) {
                Some(dt) if dt > 0.0 && dt <= 2.0 => walker.gait.stride_m(1.0 / dt),
                _ => run.fe[k].stride_m,
            },
        };
        let b = match bearing {
            Bearing::Truth => s.heading_rad,
            Bearing::Strike => run.fe[k].strike_rad,
            Bearing::MidStep => run.fe[k].mid_step_rad,
        };
        (len / (1.0 + c), b + h)
    };
    let last_foot = |t: f64| -> [f64; 2] {
        let k = plan.steps.partition_point(|s| s.t_s <= t);
        if k == 0 {
            plan.start
        } else {
            plan.steps[k - 1].to
        }
    };
    let exact = |t: f64| {
        let (p, q) = (run.sim.truth.position_at(t), last_foot(t));
        [p[0] - q[0], p[1] - q[1]]
    };
    // Ranges: the next step's stride and bearing over the fraction between the two strikes.
    let seen_in_step = |t: f64| -> [f64; 2] {
        let k = plan.steps.partition_point(|s| s.t_s <= t);
        if k == 0 || k >= plan.steps.len() {
            return [0.0; 2];
        }
        let (t0, t1) = (plan.steps[k - 1].t_s, plan.steps[k].t_s);
        if t1 - t0 > 2.0 / run.fe[k].freq_hz.max(0.1) {
            return [0.0; 2]; // a stop in between
        }
        let (len, b) = step_known(k);
        along(len * (t - t0) / (t1 - t0), b)
    };
    // The track: the last step carried on, until `drop_periods` periods after its strike.
    let drop_periods = if in_step == InStep::CausalNow {
        1.1
    } else {
        1.5
    };
    let shown_in_step = |t: f64| -> [f64; 2] {
        let k = plan.steps.partition_point(|s| s.t_s <= t);
        if k == 0 {
            return [0.0; 2];
        }
        let frac = (t - plan.steps[k - 1].t_s) * run.fe[k - 1].freq_hz;
        if frac > drop_periods {
            return [0.0; 2];
        }
        let (len, b) = step_known(k - 1);
        let b = if in_step == InStep::CausalNow {
            bearing_at(&run.headings, t).map_or(b, |x| x + h)
        } else {
            b
        };
        along(len * frac.min(1.0), b)
    };
    let (noise, gates, priors) = tuning.filter(walker.stride_noise_frac);
    let start = Vector2::new(plan.start[0], plan.start[1]);
    let (h_std, c_std) = if gait_unknown {
        gait_unknown_prior_stds()
    } else {
        priors
    };
    let mut est = Estimate::new(start, 10.0, h_std, c_std);
    let mut history = History::new(30.0);
    let (mut si, mut ri, mut t_filter) = (0usize, 0usize, 0.0f64);
    // `causal`: the ranges since the last strike, applied for good once the next step is.
    let mut pending: Vec<(f64, RangeObs)> = Vec::new();
    // A range seen from `d` past the last landed foot.
    let seen = |o: &RangeObs, d: [f64; 2]| {
        let mut o = *o;
        o.anchor_x_m -= d[0];
        o.anchor_y_m -= d[1];
        Input::Measure(Measurement::Ranges(vec![o]))
    };
    let (mut sum_sq, mut n) = (0.0, 0usize);
    let mut tt = TRUTH_DT_S;
    while tt <= plan.end_s {
        loop {
            let ts = plan.steps.get(si).map_or(f64::INFINITY, |s| s.t_s);
            let tr = run.ranges.get(ri).map_or(f64::INFINITY, |r| r.0);
            let t = ts.min(tr);
            if t > tt {
                break;
            }
            if ts > tr && matches!(in_step, InStep::Causal | InStep::CausalNow) {
                pending.push(run.ranges[ri]);
                ri += 1;
                continue;
            }
            for (t_r, o) in pending.drain(..) {
                if let Some(time) = time_until(&mut t_filter, t_r) {
                    history.push(&mut est, t_r, time, &noise, &gates);
                }
                history.push(&mut est, t_r, seen(&o, seen_in_step(t_r)), &noise, &gates);
            }
            if let Some(time) = time_until(&mut t_filter, t) {
                history.push(&mut est, t, time, &noise, &gates);
            }
            if ts <= tr {
                let (stride_m, b) = step_known(si);
                let step = Input::Step {
                    stride_m,
                    bearing_rad: Some(b),
                    heading_std_rad: walker.step_direction_std_rad,
                };
                history.push(&mut est, t, step, &noise, &gates);
                si += 1;
            } else {
                let d = match in_step {
                    InStep::None => [0.0; 2],
                    InStep::Exact => exact(t),
                    InStep::LookAhead | InStep::Causal | InStep::CausalNow => seen_in_step(t),
                };
                let m = seen(&run.ranges[ri].1, d);
                history.push(&mut est, t, m, &noise, &gates);
                ri += 1;
            }
        }
        // `causal`: what is known at `tt`, the ranges since the last strike seen from the
        // last step carried on (a copy; `est` gets them once the next step is known).
        let mut now = est;
        let mut t_now = t_filter;
        for (t_r, o) in &pending {
            if let Some(time) = time_until(&mut t_now, *t_r) {
                apply(&mut now, &time, &noise, &gates);
            }
            apply(&mut now, &seen(o, shown_in_step(*t_r)), &noise, &gates);
        }
        let d = match in_step {
            InStep::None => [0.0; 2],
            InStep::Exact => exact(tt),
            InStep::LookAhead | InStep::Causal | InStep::CausalNow => shown_in_step(tt),
        };
        let p = run.sim.truth.position_at(tt);
        sum_sq += (now.x[0] + d[0] - p[0]).powi(2) + (now.x[1] + d[1] - p[1]).powi(2);
        n += 1;
        tt += TRUTH_DT_S;
    }
    (sum_sq, n)
}

/// RMS of the front end's bearing against the body heading during each step, rad: read at
/// the strike, and half a period before it.
pub fn bearing_rms_rad(runs: &[Run]) -> (f64, f64) {
    let (mut a, mut b, mut n) = (0.0, 0.0, 0usize);
    for r in runs {
        for (s, f) in r.sim.truth.plan.steps.iter().zip(&r.fe) {
            a += tofu_core::angle::wrap_pi(f.strike_rad - s.heading_rad).powi(2);
            b += tofu_core::angle::wrap_pi(f.mid_step_rad - s.heading_rad).powi(2);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    ((a / n).sqrt(), (b / n).sqrt())
}

/// Pooled RMSE over `runs` of one stage, m, and its ratio to the mean PCRB.
pub fn stage(runs: &[Run], bearing: Bearing, stride: Stride, in_step: InStep) -> (f64, f64) {
    pooled(runs, bearing, stride, in_step, false, Tuning::Injected)
}

/// As [`stage`], with the filter tuned by `tuning`.
pub fn stage_tuned(
    runs: &[Run],
    bearing: Bearing,
    stride: Stride,
    in_step: InStep,
    tuning: Tuning,
) -> (f64, f64) {
    pooled(runs, bearing, stride, in_step, false, tuning)
}

/// The EKF with the true bearings, strides and in-step motion, but each run's bearings off
/// by a heading offset and its strides by a scale error drawn as the simulator draws them,
/// its heading-bias and stride-scale states started from the "gait unknown" bound's priors
/// (`sim::pcrb`): pooled RMSE, m, and its ratio to the mean "gait unknown" bound.
pub fn stage_gait_unknown(runs: &[Run]) -> (f64, f64) {
    pooled(
        runs,
        Bearing::Truth,
        Stride::Truth,
        InStep::Exact,
        true,
        Tuning::Injected,
    )
}

/// Pooled RMSE of [`score`] over `runs`, m, and its ratio to the mean of the matching bound
/// (the "gait unknown" one with `gait_unknown`).
fn pooled(
    runs: &[Run],
    bearing: Bearing,
    stride: Stride,
    in_step: InStep,
    gait_unknown: bool,
    tuning: Tuning,
) -> (f64, f64) {
    let (sq, n) = runs
        .iter()
        .map(|r| score(r, bearing, stride, in_step, gait_unknown, tuning))
        .fold((0.0, 0), |a, x| (a.0 + x.0, a.1 + x.1));
    let rmse = (sq / n.max(1) as f64).sqrt();
    let bound_of = |r: &Run| {
        if gait_unknown {
            r.bound_gait_unknown_m
        } else {
            r.bound_m
        }
    };
    let bound = runs.iter().map(bound_of).sum::<f64>() / runs.len().max(1) as f64;
    (rmse, rmse / bound)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Tuning::tracker()` is the tracker's own filter: the "tracker's inputs" rows of the
    /// phone-errors table run what the tracker runs, not a look-alike.
    #[test]
    fn the_tracker_tuning_is_the_trackers_filter() {
        let cfg = TrackerConfig::default();
        let (noise, gates, priors) = Tuning::tracker().filter(0.04);
        assert_eq!(noise, cfg.noise);
        assert_eq!(gates, cfg.gates);
        assert_eq!(priors, (cfg.bias_std_rad, cfg.scale_std));
        // And a changed tuning changes what it says it does, and nothing else.
        let (tuned, _, _) = Tuning::Tracker {
            pos_walk_m_per_sqrt_s: 0.05,
            bias_walk_scale: 0.5,
        }
        .filter(0.04);
        assert_eq!(tuned.pos_walk_walking_m_per_sqrt_s, 0.05);
        assert_eq!(tuned.pos_walk_moving_m_per_sqrt_s, 0.05);
        assert_eq!(
            tuned.pos_walk_still_m_per_sqrt_s,
            cfg.noise.pos_walk_still_m_per_sqrt_s
        );
        assert_eq!(
            tuned.bias_walk_rad_per_sqrt_s,
            0.5 * cfg.noise.bias_walk_rad_per_sqrt_s
        );
        assert_eq!(
            tuned.bias_walk_rad_per_sqrt_m,
            0.5 * cfg.noise.bias_walk_rad_per_sqrt_m
        );
        assert_eq!(tuned.stride_white_frac, cfg.noise.stride_white_frac);
    }
}
