//! `tofu simulate`: a seeded generator of a site and a trace in the stable formats, and the
//! posterior Cramér–Rao bound of the run.
//!
//! The output is a pure function of (seed, scenario, options): every noise source draws
//! from its own ChaCha8 stream and the maths goes through `libm`, so native and wasm32
//! produce the same bytes, and the server's demo walkers ([`Walker`], streaming) and
//! [`simulate`] (collecting) give identical events.
//!
//! What is simulated (defaults are the task's noise floor, not gentler):
//! - a walker ([`walk`]) whose gait differs from the default profile by 10–25%, cadence
//!   1.6–2.1 steps/s per segment with 4% per-step jitter, stopping 2–6 s at a third of the
//!   waypoints and turning;
//! - a phone ([`imu`]) in portrait at a pitch wandering in 30–50°, hand heading offset
//!   within ±8°; accelerometer with gravity, step bounce 2–4 m/s² peak-to-peak, offsets
//!   within ±0.53 m/s², noise 0.08 m/s²; gyro bias σ 0.01 rad/s, noise 0.007 rad/s; the
//!   Earth's field (48 µT, dip 63°) bent by indoor bumps by up to 20–30°; magnetometer
//!   noise 0.5 µT; 100 Hz with timing jitter;
//! - the infrastructure ([`echoes`]): raw ToF echoes or FTM ranges, and GPS on request;
//! - truth: positions at 10 Hz and the cumulative step count at each heel strike.

pub mod echoes;
pub mod imu;
pub mod pcrb;
pub mod rng;
pub mod scenario;
pub mod walk;

use std::collections::VecDeque;

use crate::site::Site;
use crate::trace::{Event, EventKind};

pub use echoes::InjectedCounts;
pub use pcrb::{pcrb, PcrbResult, PHONE_BOUND_MAX_STEPS};
pub use scenario::{FtmNoise, RangingTruth, Scenario, TofNoise};

use echoes::{FtmGen, GpsGen};
use imu::{phone_at, ImuErrors, MagField, PhoneHold};
use rng::{streams, SimRng};
use scenario::round_to;
use walk::{WalkPlan, WalkerGait};

/// Longest walk, s (24 h): `duration_s` is capped here, and so is a walk of many laps.
pub const MAX_DURATION_S: f64 = 86_400.0;
/// Most laps of a route (more are capped here, and the walk at [`MAX_DURATION_S`]).
pub const MAX_LAPS: u32 = 1000;

/// Options of a run. Non-finite or out-of-range values are replaced by the defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Also emit GPS fixes (1 Hz).
    pub gps: bool,
    /// Laps of the route (ignored when `duration_s` is set); None: the scenario's default
    /// (3 laps of the testbed, ≈ 3 min; laps of a random floor until ≥ 120 s). The walk
    /// stops at [`MAX_DURATION_S`] however many laps are asked for.
    pub laps: Option<u32>,
    /// Walk (repeating the route) for this long instead, s.
    pub duration_s: Option<f64>,
    /// Accelerometer, gyroscope and magnetometer rate, Hz.
    pub sample_hz: f64,
    /// Rate of truth positions, Hz.
    pub truth_hz: f64,
    /// Ranging cycle, s (0.8 s, thesis §1.2.4).
    pub cycle_s: f64,
    /// Error sources switched off (none by default).
    pub ablate: Ablation,
}

/// Error sources a run can switch off, to measure what each one costs the filters (an
/// ablation study, `tofu simulate --ablate`). Everything is still drawn from the seed as
/// usual and only then removed, so the other errors of a seed stay the same.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ablation {
    /// No indoor magnetic disturbances: the magnetometer sees the Earth's field only.
    pub mag_disturbance: bool,
    /// No gyroscope bias (the gyro noise stays).
    pub gyro_bias: bool,
    /// No hand heading offset: the phone points where the body walks.
    pub hand_offset: bool,
    /// No accelerometer offset (the accelerometer noise stays).
    pub accel_offset: bool,
    /// No pitch wander: the phone stays at its mean pitch.
    pub pitch_wander: bool,
}

/// The names [`Ablation`] parses, in its field order.
pub const ABLATION_NAMES: &str =
    "mag-disturbance, gyro-bias, hand-offset, accel-offset, pitch-wander";

impl std::str::FromStr for Ablation {
    type Err = String;
    /// A comma-separated list of [`ABLATION_NAMES`] (empty: nothing).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut a = Ablation::default();
        for name in s.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            match name {
                "mag-disturbance" => a.mag_disturbance = true,
                "gyro-bias" => a.gyro_bias = true,
                "hand-offset" => a.hand_offset = true,
                "accel-offset" => a.accel_offset = true,
                "pitch-wander" => a.pitch_wander = true,
                _ => return Err(format!("unknown error source `{name}` ({ABLATION_NAMES})")),
            }
        }
        Ok(a)
    }
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            gps: false,
            laps: None,
            duration_s: None,
            sample_hz: 100.0,
            truth_hz: 10.0,
            cycle_s: 0.8,
            ablate: Ablation::default(),
        }
    }
}

impl SimOptions {
    fn sanitized(&self) -> Self {
        let d = Self::default();
        let pick = |v: f64, lo: f64, hi: f64, dv: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                v
            } else {
                dv
            }
        };
        Self {
            gps: self.gps,
            laps: self.laps.map(|l| l.clamp(1, MAX_LAPS)),
            duration_s: self
                .duration_s
                .filter(|v| v.is_finite() && *v > 0.0)
                .map(|v| v.min(MAX_DURATION_S)),
            sample_hz: pick(self.sample_hz, 1.0, 1000.0, d.sample_hz),
            truth_hz: pick(self.truth_hz, 0.1, 100.0, d.truth_hz),
            cycle_s: pick(self.cycle_s, 0.05, 10.0, d.cycle_s),
            ablate: self.ablate,
        }
    }
}

/// Everything the simulator injected: the ground truth behind a trace.
#[derive(Debug, Clone)]
pub struct Truth {
    /// The run's seed.
    pub seed: u64,
    /// The scenario.
    pub scenario: Scenario,
    /// The options actually used.
    pub options: SimOptions,
    /// The walker's true gait and its noise.
    pub walker: WalkerGait,
    /// How the phone is held.
    pub hold: PhoneHold,
    /// Sensor errors.
    pub imu: ImuErrors,
    /// Magnetic field of the venue (Earth plus disturbances).
    pub field: MagField,
    /// Largest compass bend along the walk, rad (drawn in 20–30°).
    pub max_bend_rad: f64,
    /// The ranging model.
    pub ranging: RangingTruth,
    /// Probability that an anchor misses a whole cycle.
    pub dropout_prob: f64,
    /// The planned walk (steps, stops).
    pub plan: WalkPlan,
    /// What the generators injected (filled in as the walker runs).
    pub counts: InjectedCounts,
}

impl Truth {
    /// True step count.
    pub fn steps(&self) -> u64 {
        self.plan.steps.len() as u64
    }

    /// Trace duration, s.
    pub fn duration_s(&self) -> f64 {
        self.plan.end_s
    }

    /// True distance walked, m.
    pub fn distance_m(&self) -> f64 {
        self.plan.distance_m()
    }

    /// Step-weighted mean cadence, steps/s.
    pub fn mean_cadence_hz(&self) -> f64 {
        let n = self.plan.steps.len().max(1) as f64;
        self.plan.steps.iter().map(|s| s.cadence_hz).sum::<f64>() / n
    }

    /// Mean stride of the true gait over the walk's steps divided by the default profile's
    /// at the same cadences, minus one (e.g. −0.18: 18% shorter).
    pub fn stride_ratio_vs_default(&self) -> f64 {
        let (mut t, mut d) = (0.0, 0.0);
        for s in &self.plan.steps {
            t += self.walker.stride_m(s.cadence_hz);
            d += walk::default_stride_m(s.cadence_hz);
        }
        if d > 0.0 {
            t / d - 1.0
        } else {
            0.0
        }
    }

    /// True position at `t_s`, site m.
    pub fn position_at(&self, t_s: f64) -> [f64; 2] {
        self.plan.position_at(t_s)
    }

    /// True magnetic bearing of the phone's heading axis at `t_s`, rad (what a perfect
    /// compass in an undisturbed field would read).
    pub fn phone_magnetic_bearing_at(&self, t_s: f64) -> f64 {
        let (h, _) = self.plan.heading_at(t_s);
        crate::angle::wrap_pi(
            h + self.field.rotation_rad + self.hold.hand_heading_offset_rad
                - self.field.declination_rad,
        )
    }

    /// Bend of the compass by the indoor disturbance at the walker's position at `t_s`, rad
    /// (a tilt compass reads the true magnetic bearing minus this).
    pub fn compass_bend_at(&self, t_s: f64) -> f64 {
        self.field.bend_rad(self.position_at(t_s))
    }
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// The site file to write.
    pub site: Site,
    /// The trace, in time order.
    pub events: Vec<Event>,
    /// What was injected.
    pub truth: Truth,
}

impl Simulation {
    /// The trace as JSON Lines.
    pub fn trace_jsonl(&self) -> String {
        crate::trace::to_jsonl(&self.events)
    }
}

/// Runs a whole simulation: [`Walker`] collected.
pub fn simulate(seed: u64, scenario: Scenario, opts: &SimOptions) -> Simulation {
    let mut w = Walker::new(seed, scenario, opts);
    let events: Vec<Event> = w.by_ref().collect();
    Simulation {
        site: w.site.clone(),
        events,
        truth: w.truth,
    }
}

/// A sensor sampled at a nominal rate with timing jitter: the j-th sample is at
/// j/rate + clamp(N(0, σ²), ±3σ), j ≥ 1, so times always increase.
#[derive(Debug, Clone)]
struct SampleClock {
    j: u64,
    next_t: f64,
    rng: SimRng,
}

impl SampleClock {
    fn new(seed: u64, stream: u64, rate_hz: f64, jitter_s: f64) -> Self {
        let mut c = Self {
            j: 0,
            next_t: 0.0,
            rng: SimRng::new(seed, stream),
        };
        c.advance(rate_hz, jitter_s);
        c
    }
    fn advance(&mut self, rate_hz: f64, jitter_s: f64) {
        self.j += 1;
        let jit = (jitter_s * self.rng.normal()).clamp(-3.0 * jitter_s, 3.0 * jitter_s);
        self.next_t = self.j as f64 / rate_hz + jit;
    }
}

/// The streaming simulator: yields the trace's events in time order, one ranging cycle at
/// a time, so a server can replay a walk in real time ([`Walker::advance_to`]).
/// [`simulate`] is this iterator collected.
#[derive(Debug, Clone)]
pub struct Walker {
    site: Site,
    truth: Truth,
    accel: SampleClock,
    gyro: SampleClock,
    mag: SampleClock,
    dropout: SimRng,
    echo: SimRng,
    range: SimRng,
    gps_rng: SimRng,
    ftm: Option<FtmGen>,
    gps: Option<GpsGen>,
    next_truth: u64,
    next_step: usize,
    cycle: u64,
    buffer: VecDeque<Event>,
}

/// Earth's field at Thun, µT (IGRF-13, 2015: F ≈ 47.9 µT).
const EARTH_FIELD_UT: f64 = 48.0;
/// Magnetic inclination at Thun, degrees (IGRF: ≈ 63°).
const DIP_DEG: f64 = 63.0;

impl Walker {
    /// A walker for (seed, scenario, options); nothing is sampled until it is iterated.
    pub fn new(seed: u64, scenario: Scenario, opts: &SimOptions) -> Self {
        let opts = opts.sanitized();
        let venue = scenario::venue(seed, scenario);
        let walker = WalkerGait::draw(&mut SimRng::new(seed, streams::GAIT));
        let plan_laps = |laps: u32| {
            WalkPlan::plan(
                &venue.route,
                &walker,
                laps,
                opts.duration_s,
                &mut SimRng::new(seed, streams::WALK),
            )
        };
        let mut plan = plan_laps(opts.laps.unwrap_or(venue.default_laps));
        if opts.laps.is_none() && opts.duration_s.is_none() && plan.end_s < venue.default_min_s {
            // Same stream from the start: the first laps are identical, more follow.
            let laps = (venue.default_min_s / plan.end_s.max(1.0)).ceil() as u32;
            plan = plan_laps(laps.clamp(1, 100) * venue.default_laps.max(1));
        }
        let mut pr = SimRng::new(seed, streams::PHONE);
        let mut hold = PhoneHold::draw(&mut pr);
        let mut imu = ImuErrors::draw(&mut pr, opts.sample_hz);
        if opts.ablate.gyro_bias {
            imu.gyro_bias_rad_s = [0.0; 3];
        }
        if opts.ablate.hand_offset {
            hold.hand_heading_offset_rad = 0.0;
        }
        if opts.ablate.accel_offset {
            imu.accel_offset_m_s2 = [0.0; 3];
        }
        if opts.ablate.pitch_wander {
            for w in &mut hold.pitch_wander {
                w.0 = 0.0;
            }
        }
        let mut fr = SimRng::new(seed, streams::MAG_FIELD);
        let max_bend_rad = fr
            .range(imu::MAX_BEND_RANGE_DEG.0, imu::MAX_BEND_RANGE_DEG.1)
            .to_radians();
        let mut field = MagField::draw(
            &mut fr,
            &plan,
            EARTH_FIELD_UT,
            DIP_DEG.to_radians(),
            venue.site.frame.declination_deg.to_radians(),
            venue.site.frame.rotation_deg.to_radians(),
            max_bend_rad,
        );
        let max_bend_rad = if opts.ablate.mag_disturbance {
            field.bumps.clear();
            0.0
        } else {
            max_bend_rad
        };
        let mut range = SimRng::new(seed, streams::RANGE);
        let ftm = match &venue.ranging {
            RangingTruth::Ftm(f) => Some(FtmGen::new(
                &mut range,
                venue.site.anchors.len(),
                f.period_s,
            )),
            RangingTruth::Tof(_) => None,
        };
        let mut gps_rng = SimRng::new(seed, streams::GPS);
        let gps = opts.gps.then(|| GpsGen::new(&mut gps_rng));
        let jitter = imu.time_jitter_std_s;
        Self {
            accel: SampleClock::new(seed, streams::ACCEL, opts.sample_hz, jitter),
            gyro: SampleClock::new(seed, streams::GYRO, opts.sample_hz, jitter),
            mag: SampleClock::new(seed, streams::MAG, opts.sample_hz, jitter),
            dropout: SimRng::new(seed, streams::DROPOUT),
            echo: SimRng::new(seed, streams::ECHO),
            range,
            gps_rng,
            ftm,
            gps,
            next_truth: 0,
            next_step: 0,
            cycle: 0,
            buffer: VecDeque::new(),
            truth: Truth {
                seed,
                scenario,
                options: opts,
                walker,
                hold,
                imu,
                field,
                max_bend_rad,
                ranging: venue.ranging,
                dropout_prob: venue.dropout_prob,
                plan,
                counts: InjectedCounts::default(),
            },
            site: venue.site,
        }
    }

    /// The site file of this run.
    pub fn site(&self) -> &Site {
        &self.site
    }

    /// The injected truth (counts so far).
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// Duration of the walk, s.
    pub fn duration_s(&self) -> f64 {
        self.truth.plan.end_s
    }

    /// All events with t ≤ `t_s` not yet returned, in order.
    pub fn advance_to(&mut self, t_s: f64) -> Vec<Event> {
        let mut out = Vec::new();
        loop {
            while self.buffer.front().is_some_and(|e| e.t <= t_s) {
                out.extend(self.buffer.pop_front());
            }
            if !self.buffer.is_empty() || !self.fill() {
                return out;
            }
        }
    }

    /// Generates the next cycle's events into the buffer; false when the walk is over.
    fn fill(&mut self) -> bool {
        let cycle_s = self.truth.options.cycle_s;
        let end = self.truth.plan.end_s;
        let t0 = self.cycle as f64 * cycle_s;
        if t0 > end {
            return false;
        }
        self.cycle += 1;
        let t1 = t0 + cycle_s;
        let mut out: Vec<(f64, EventKind)> = Vec::new();
        let plan = &self.truth.plan;
        let o = self.truth.options;

        // Truth positions at truth_hz, and the cumulative step count at each heel strike.
        loop {
            let t = self.next_truth as f64 / o.truth_hz;
            if t >= t1 || t > end {
                break;
            }
            let p = plan.position_at(t);
            out.push((
                t,
                EventKind::TruthPosition {
                    x: round_to(p[0], 1e-4),
                    y: round_to(p[1], 1e-4),
                },
            ));
            self.next_truth += 1;
        }
        while let Some(s) = plan.steps.get(self.next_step) {
            if s.t_s >= t1 || s.t_s > end {
                break;
            }
            self.next_step += 1;
            out.push((s.t_s, EventKind::TruthSteps(self.next_step as u64)));
        }

        // Phone sensors.
        let (hold, field, imu) = (&self.truth.hold, &self.truth.field, self.truth.imu);
        let jit = imu.time_jitter_std_s;
        for which in 0..3 {
            let clock = match which {
                0 => &mut self.accel,
                1 => &mut self.gyro,
                _ => &mut self.mag,
            };
            while clock.next_t < t1 && clock.next_t <= end {
                let t = clock.next_t;
                let ph = phone_at(plan, hold, field, t);
                let r = &mut clock.rng;
                let q = |v: f64| round_to(v, 1e-4);
                let kind = match which {
                    0 => {
                        let mut a = ph.specific_force_m_s2;
                        for (i, v) in a.iter_mut().enumerate() {
                            *v = q(*v
                                + imu.accel_offset_m_s2[i]
                                + r.gauss(0.0, imu.accel_noise_std_m_s2));
                        }
                        EventKind::Accel(a)
                    }
                    1 => {
                        let mut w = ph.rate_rad_s;
                        for (i, v) in w.iter_mut().enumerate() {
                            *v = q(*v
                                + imu.gyro_bias_rad_s[i]
                                + r.gauss(0.0, imu.gyro_noise_std_rad_s));
                        }
                        EventKind::Gyro(w)
                    }
                    _ => {
                        let mut m = ph.field_ut;
                        for v in m.iter_mut() {
                            *v = q(*v + r.gauss(0.0, imu.mag_noise_std_ut));
                        }
                        EventKind::Mag(m)
                    }
                };
                out.push((t, kind));
                clock.advance(o.sample_hz, jit);
            }
        }

        // Ranging: which anchors answer this cycle, then their measurements.
        let anchors = &self.site.anchors;
        let answering: Vec<bool> = anchors
            .iter()
            .map(|_| !self.dropout.chance(self.truth.dropout_prob))
            .collect();
        let counts = &mut self.truth.counts;
        counts.anchor_cycles += anchors.len() as u64;
        counts.dropouts += answering.iter().filter(|a| !**a).count() as u64;
        match &self.truth.ranging {
            RangingTruth::Tof(n) => echoes::tof_cycle(
                &mut self.echo,
                n,
                anchors,
                &answering,
                plan,
                t0,
                cycle_s,
                end,
                counts,
                &mut out,
            ),
            RangingTruth::Ftm(n) => {
                if let Some(g) = &mut self.ftm {
                    g.cycle(
                        &mut self.range,
                        n,
                        anchors,
                        &answering,
                        plan,
                        t1,
                        end,
                        counts,
                        &mut out,
                    );
                }
            }
        }
        if let Some(g) = &mut self.gps {
            g.cycle(
                &mut self.gps_rng,
                plan,
                field.rotation_rad,
                t1,
                end,
                counts,
                &mut out,
            );
        }

        // Times at 0.1 ms; a stable sort keeps the generation order for equal times.
        let mut evs: Vec<Event> = out
            .into_iter()
            .map(|(t, kind)| Event {
                t: round_to(t.max(0.0), 1e-4),
                kind,
            })
            .collect();
        evs.sort_by(|a, b| a.t.total_cmp(&b.t));
        self.buffer.extend(evs);
        true
    }
}

impl Iterator for Walker {
    type Item = Event;
    fn next(&mut self) -> Option<Event> {
        loop {
            if let Some(e) = self.buffer.pop_front() {
                return Some(e);
            }
            if !self.fill() {
                return None;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short() -> SimOptions {
        SimOptions {
            duration_s: Some(30.0),
            gps: true,
            ..SimOptions::default()
        }
    }

    #[test]
    fn streaming_equals_collecting() {
        for sc in Scenario::ALL {
            let sim = simulate(11, sc, &short());
            let mut w = Walker::new(11, sc, &short());
            let mut streamed = Vec::new();
            let mut t = 0.0;
            while t < 40.0 {
                t += 0.37;
                streamed.extend(w.advance_to(t));
            }
            assert_eq!(streamed, sim.events, "{sc}");
            assert_eq!(w.truth().counts, sim.truth.counts);
        }
    }

    #[test]
    fn times_are_ordered_and_values_finite() {
        let sim = simulate(2, Scenario::RandomFloorFtm, &short());
        assert!(sim.events.windows(2).all(|w| w[0].t <= w[1].t));
        assert!(sim.events.last().unwrap().t <= 30.0);
        let text = sim.trace_jsonl();
        let back = crate::trace::parse_trace(&text).unwrap();
        assert_eq!(back, sim.events);
        assert!(sim.truth.counts.ranges > 0 && sim.truth.counts.gps_fixes > 20);
    }

    #[test]
    fn bad_options_fall_back_to_defaults() {
        let o = SimOptions {
            sample_hz: f64::NAN,
            cycle_s: -1.0,
            duration_s: Some(f64::INFINITY),
            laps: Some(0),
            ..SimOptions::default()
        }
        .sanitized();
        assert_eq!(o.sample_hz, 100.0);
        assert_eq!(o.cycle_s, 0.8);
        assert_eq!(o.duration_s, None);
        assert_eq!(o.laps, Some(1));
    }

    #[test]
    fn ablation_removes_only_what_it_names() {
        let base = simulate(5, Scenario::ThesisTestbed, &short());
        let opts = SimOptions {
            ablate: "mag-disturbance, gyro-bias".parse().unwrap(),
            ..short()
        };
        let abl = simulate(5, Scenario::ThesisTestbed, &opts);
        // Gone: every compass bend and the gyro bias.
        let ts: Vec<f64> = (0..300).map(|i| i as f64 * 0.1).collect();
        assert!(ts
            .iter()
            .any(|t| base.truth.compass_bend_at(*t).abs() > 1e-3));
        assert!(ts.iter().all(|t| abl.truth.compass_bend_at(*t) == 0.0));
        assert_eq!(abl.truth.imu.gyro_bias_rad_s, [0.0; 3]);
        assert_ne!(base.truth.imu.gyro_bias_rad_s, [0.0; 3]);
        assert_eq!(abl.truth.max_bend_rad, 0.0);
        // Kept: the walk, the hand, the other IMU errors and the ranging.
        assert_eq!(abl.truth.plan.steps.len(), base.truth.plan.steps.len());
        assert_eq!(abl.truth.hold, base.truth.hold);
        assert_eq!(
            abl.truth.imu.accel_offset_m_s2,
            base.truth.imu.accel_offset_m_s2
        );
        let tof = |s: &Simulation| -> Vec<Event> {
            s.events
                .iter()
                .filter(|e| matches!(e.kind, EventKind::Tof(_)))
                .cloned()
                .collect()
        };
        assert_eq!(tof(&abl), tof(&base));
        assert!("gyro-bias,wind"
            .parse::<Ablation>()
            .unwrap_err()
            .contains("wind"));
        // The phone's own errors, one by one.
        let opts = SimOptions {
            ablate: "hand-offset,accel-offset,pitch-wander".parse().unwrap(),
            ..short()
        };
        let abl = simulate(5, Scenario::ThesisTestbed, &opts);
        assert_eq!(abl.truth.hold.hand_heading_offset_rad, 0.0);
        assert_ne!(base.truth.hold.hand_heading_offset_rad, 0.0);
        assert_eq!(abl.truth.imu.accel_offset_m_s2, [0.0; 3]);
        assert_ne!(base.truth.imu.accel_offset_m_s2, [0.0; 3]);
        assert!(ts
            .iter()
            .all(|t| abl.truth.hold.pitch_at(*t).0 == abl.truth.hold.pitch_mean_rad));
        assert!(ts
            .iter()
            .any(|t| base.truth.hold.pitch_at(*t).0 != base.truth.hold.pitch_mean_rad));
        assert_eq!(
            abl.truth.imu.gyro_bias_rad_s,
            base.truth.imu.gyro_bias_rad_s
        );
        assert_eq!(tof(&abl), tof(&base));
        assert_eq!("".parse::<Ablation>().unwrap(), Ablation::default());
    }
}
