//! `tofu simulate`: determinism, format, and that the injected noise is what the task asks
//! for, measured with the core's own step detector and heading filter. Simulated data only
//! (no recording), so nothing here needs ../shared/data.
//!
//! Figures are printed with `cargo test -p tofu-tests --test simulate -- --nocapture`.

use tofu_core::angle::wrap_pi;
use tofu_core::pdr::heading::{
    enu_from_gravity_mag, heading_axis_bearing, HeadingFilter, HeadingSource,
};
use tofu_core::pdr::step::{StepDetector, StepDetectorConfig};
use tofu_core::sim::imu::{device_axes, to_device, GRAVITY_M_S2};
use tofu_core::sim::{pcrb, simulate, RangingTruth, Scenario, SimOptions, Simulation};
use tofu_core::trace::parse_trace;
use tofu_core::EventKind;

fn opts() -> SimOptions {
    SimOptions::default()
}

#[test]
fn same_seed_same_text_different_seed_different_text() {
    for sc in Scenario::ALL {
        let a = simulate(7, sc, &opts()).trace_jsonl();
        let b = simulate(7, sc, &opts()).trace_jsonl();
        let c = simulate(8, sc, &opts()).trace_jsonl();
        assert!(a == b, "{sc}: same seed gave different traces");
        assert!(a != c, "{sc}: different seeds gave the same trace");
        let s1 = simulate(7, sc, &opts()).site.to_json();
        assert_eq!(s1, simulate(7, sc, &opts()).site.to_json());
    }
}

#[test]
fn traces_parse_in_order_with_every_stream() {
    for sc in Scenario::ALL {
        let o = SimOptions {
            gps: true,
            ..opts()
        };
        let sim = simulate(3, sc, &o);
        let text = sim.trace_jsonl();
        let evs = parse_trace(&text).unwrap_or_else(|e| panic!("{sc}: {e}"));
        assert_eq!(evs.len(), sim.events.len());
        assert!(evs.windows(2).all(|w| w[0].t <= w[1].t));
        let site = tofu_core::Site::from_json(&sim.site.to_json()).unwrap();
        assert_eq!(site, sim.site);
        let n = |f: fn(&EventKind) -> bool| evs.iter().filter(|e| f(&e.kind)).count();
        let dur = sim.truth.duration_s();
        let n_acc = n(|k| matches!(k, EventKind::Accel(_)));
        assert!(
            (n_acc as f64 - 100.0 * dur).abs() < 2.0,
            "{sc}: {n_acc} accel in {dur} s"
        );
        assert_eq!(n(|k| matches!(k, EventKind::Gyro(_))), n_acc);
        assert_eq!(n(|k| matches!(k, EventKind::Mag(_))), n_acc);
        let n_truth = n(|k| matches!(k, EventKind::TruthPosition { .. }));
        assert!((n_truth as f64 - 10.0 * dur).abs() <= 2.0);
        let last_steps = evs.iter().rev().find_map(|e| match e.kind {
            EventKind::TruthSteps(s) => Some(s),
            _ => None,
        });
        assert_eq!(last_steps, Some(sim.truth.steps()));
        let n_gps = n(|k| matches!(k, EventKind::Gps(_)));
        assert!((n_gps as f64 - dur).abs() <= 2.0, "{sc}: {n_gps} gps");
        let (tof, range) = (
            n(|k| matches!(k, EventKind::Tof(_))),
            n(|k| matches!(k, EventKind::Range(_))),
        );
        match sc {
            Scenario::RandomFloorFtm => {
                assert_eq!(tof, 0);
                // ~4 Hz per anchor, minus dropouts.
                let want = 4.0 * dur * sim.site.anchors.len() as f64 * 0.95;
                assert!((range as f64 / want - 1.0).abs() < 0.1, "{range} vs {want}");
            }
            _ => {
                assert_eq!(range, 0);
                let want = 320.0 / 0.8 * dur * 0.95;
                assert!((tof as f64 / want - 1.0).abs() < 0.05, "{tof} vs {want}");
            }
        }
        assert!(
            (120.0..=300.0).contains(&dur),
            "{sc}: a few minutes, got {dur} s"
        );
        println!(
            "{sc} seed 3: {dur:.1} s, {:.1} m, {} steps, {} anchors, {} events ({n_acc} accel, {tof} tof, {range} range, {n_gps} gps)",
            sim.truth.distance_m(),
            sim.truth.steps(),
            sim.site.anchors.len(),
            evs.len()
        );
    }
}

#[test]
fn injected_stride_differs_from_default_by_10_to_25_percent() {
    for seed in 0..20 {
        let sim = simulate(
            seed,
            Scenario::ThesisTestbed,
            &SimOptions {
                duration_s: Some(60.0),
                ..opts()
            },
        );
        let r = sim.truth.stride_ratio_vs_default();
        assert!((0.10..=0.25).contains(&r.abs()), "seed {seed}: {r}");
        let f = sim.truth.mean_cadence_hz();
        assert!((1.6..=2.1).contains(&f), "seed {seed}: cadence {f}");
        // The site file keeps the default profile: the walker differs from it.
        assert_eq!(sim.site.gait, tofu_core::site::GaitParams::default());
    }
}

fn detector_steps(sim: &Simulation) -> u64 {
    let mut d = StepDetector::new(StepDetectorConfig::default());
    for e in &sim.events {
        if let EventKind::Accel(a) = e.kind {
            d.push(e.t, a);
        }
    }
    d.steps()
}

#[test]
fn the_core_step_detector_counts_the_simulated_steps_within_3_percent() {
    let mut worst: f64 = 0.0;
    for sc in Scenario::ALL {
        for seed in 0..4 {
            let sim = simulate(seed, sc, &opts());
            let got = detector_steps(&sim) as f64;
            let want = sim.truth.steps() as f64;
            let err = (got - want) / want;
            println!(
                "steps {sc} seed {seed}: detector {got} truth {want} ({:+.2}%)",
                100.0 * err
            );
            worst = worst.max(err.abs());
            assert!(err.abs() <= 0.03, "{sc} seed {seed}: {got} vs {want}");
        }
    }
    println!("step count: worst |error| {:.2}%", 100.0 * worst);
}

/// Walking straight: moving, and the body heading within 3° of what it was 0.75 s and
/// 1.5 s earlier (the compass low-passes lag in turns; that lag is the filter's, not the
/// disturbance's).
fn steady(sim: &Simulation, t: f64) -> bool {
    let p = &sim.truth.plan;
    let h = p.heading_at(t).0;
    p.speed_at(t) > 0.0
        && [0.75, 1.5]
            .iter()
            .all(|dt| wrap_pi(p.heading_at(t - dt).0 - h).abs() < 3f64.to_radians())
}

/// What a tilt compass reads given only the injected systematic errors: the accelerometer
/// offset added to gravity, and the disturbed field, both in the true device frame.
fn predicted_compass(sim: &Simulation, t: f64) -> Option<f64> {
    let tr = &sim.truth;
    let psi = tr.phone_magnetic_bearing_at(t) + tr.field.declination_rad;
    let axes = device_axes(psi, tr.hold.pitch_at(t).0);
    let mut g = to_device(&axes, [0.0, 0.0, GRAVITY_M_S2]);
    for (gi, o) in g.iter_mut().zip(tr.imu.accel_offset_m_s2) {
        *gi += o;
    }
    let m = to_device(&axes, tr.field.field_at(tr.position_at(t)));
    let (e, n, u) = enu_from_gravity_mag(g, m)?;
    heading_axis_bearing(e, n, u)
}

/// Heading errors of the core's filter against the true magnetic bearing of the phone, at
/// each truth time while walking straight (after 5 s of settling): (tilt-compass error
/// minus its prediction from the injected offset and bend, fused error, bend), radians.
fn heading_errors(sim: &Simulation) -> Vec<(f64, f64, f64)> {
    let mut f = HeadingFilter::default();
    let mut out = Vec::new();
    let truth = &sim.truth;
    for e in &sim.events {
        match e.kind {
            EventKind::Accel(a) => f.accel(e.t, a),
            EventKind::Gyro(w) => f.gyro(e.t, w),
            EventKind::Mag(m) => f.mag(e.t, m),
            EventKind::TruthPosition { .. } if e.t > 5.0 && steady(sim, e.t) => {
                let want = truth.phone_magnetic_bearing_at(e.t);
                let bend = truth.compass_bend_at(e.t);
                if let (Some(tc), Some(fused), Some(pred)) = (
                    f.heading_of(HeadingSource::TiltCompass),
                    f.heading_rad(),
                    predicted_compass(sim, e.t),
                ) {
                    out.push((wrap_pi(tc - pred), wrap_pi(fused - want), bend));
                }
            }
            _ => {}
        }
    }
    out
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0f64, 0.0f64);
    for x in v {
        s += x * x;
        n += 1.0;
    }
    (s / n.max(1.0)).sqrt()
}

#[test]
fn heading_errors_are_those_of_the_injected_disturbance() {
    for sc in Scenario::ALL {
        for seed in 0..3 {
            let sim = simulate(seed, sc, &opts());
            let e = heading_errors(&sim);
            assert!(e.len() > 500);
            let resid = rms(e.iter().map(|x| x.0)).to_degrees();
            let fused = rms(e.iter().map(|x| x.1)).to_degrees();
            let bend = rms(e.iter().map(|x| x.2)).to_degrees();
            let max_bend = e.iter().map(|x| x.2.abs()).fold(0.0, f64::max).to_degrees();
            let max_fused = e.iter().map(|x| x.1.abs()).fold(0.0, f64::max).to_degrees();
            // The disturbance is as large as asked: up to 20–30° along the walk (steps are
            // where the scaling looked; truth samples between them may reach a little more),
            // several degrees typical.
            let walk_max = (0..(sim.truth.duration_s() * 10.0) as usize)
                .map(|i| sim.truth.compass_bend_at(i as f64 / 10.0).abs())
                .fold(0.0, f64::max)
                .to_degrees();
            assert!((19.5..=31.0).contains(&walk_max), "{walk_max}");
            println!(
                "heading {sc} seed {seed}: bend max along the walk {walk_max:.1}°, on straights rms {bend:.1}° max {max_bend:.1}°; tilt compass − prediction rms {resid:.1}°; fused error rms {fused:.1}° max {max_fused:.1}°"
            );
            assert!(bend >= 3.0, "{bend}");
            // The tilt compass sees exactly the injected bend and accelerometer offset, up to
            // the lateral sway leaking through its 0.5 s gravity low-pass, the lag of that
            // low-pass behind the pitch wander, and noise (≈ 3° measured).
            assert!(
                resid < 4.5,
                "{sc} seed {seed}: compass − prediction rms {resid}"
            );
            // The fused filter's error is of the size of the disturbance (it cannot beat a
            // smooth bend that it cannot tell from a turn, nor exceed it by much).
            assert!(
                fused > 0.3 * bend && fused < bend + 6.0,
                "{fused} vs {bend}"
            );
        }
    }
}

#[test]
fn echo_statistics_match_the_spec() {
    // One-sided binomial tolerance: the injected probability is the floor itself, so the
    // realised fraction may sit a little below it; 3 sigma of the binomial.
    let at_least = |k: u64, n: u64, p: f64| {
        let f = k as f64 / n as f64;
        let sd = (p * (1.0 - p) / n as f64).sqrt();
        assert!(f >= p - 3.0 * sd, "fraction {f} below {p} (n {n})");
        f
    };
    for sc in [Scenario::ThesisTestbed, Scenario::ThesisTestbedMiscal] {
        let sim = simulate(5, sc, &opts());
        let c = sim.truth.counts;
        let RangingTruth::Tof(n) = &sim.truth.ranging else {
            panic!()
        };
        assert!(n.jitter_std_cycles >= 2.0 && n.echoes_per_rate == 10);
        let f_mp = at_least(c.multipath, c.echoes, 0.30);
        let f_ol = at_least(c.outliers, c.echoes, 0.003);
        let f_do = at_least(c.dropouts, c.anchor_cycles, 0.05);
        // From the trace itself: dropouts are (cycle, anchor) pairs without echoes; the mean
        // excess of the non-outlier echoes over ref0 + d/mpc is P(mp)·mean_mp(d) ≥ 0.3·1.2·(1 + d/15).
        let mpc = sim.site.tof.metres_per_cycle();
        let n_cycles = (sim.truth.duration_s() / 0.8).ceil() as usize;
        let mut seen = vec![vec![false; sim.site.anchors.len()]; n_cycles];
        let (mut excess, mut floor, mut n_in, mut wild) = (0.0, 0.0, 0u64, 0u64);
        for e in &sim.events {
            let EventKind::Tof(t) = &e.kind else { continue };
            let i = sim
                .site
                .anchors
                .iter()
                .position(|a| a.id == t.anchor)
                .unwrap();
            seen[((e.t / 0.8) as usize).min(n_cycles - 1)][i] = true;
            let a = &sim.site.anchors[i];
            let p = sim.truth.position_at(e.t);
            let d = ((p[0] - a.x).powi(2) + (p[1] - a.y).powi(2) + (a.z - 1.2).powi(2)).sqrt();
            let r =
                t.cycles - n.ref0_cycles_true[&tofu_core::site::rate_key(t.rate_mbps)] - d / mpc;
            if r.abs() > 100.0 {
                wild += 1;
            } else {
                excess += r;
                floor += 0.3 * 1.2 * (1.0 + d / 15.0);
                n_in += 1;
            }
        }
        let missing = seen.iter().flatten().filter(|s| !**s).count() as u64;
        let f_do_trace = at_least(missing, (n_cycles * sim.site.anchors.len()) as u64, 0.05);
        let f_wild = at_least(wild, n_in + wild, 0.003 * 0.95);
        let mean_excess = excess / n_in as f64;
        let mean_floor = floor / n_in as f64;
        println!(
            "echoes {sc}: {} echoes; injected multipath {:.2}%, outliers {:.3}%, dropouts {:.2}%; trace: dropouts {:.2}%, >100-cycle outliers {:.3}%, mean excess {mean_excess:.3} cycles (floor {mean_floor:.3})",
            c.echoes,
            100.0 * f_mp,
            100.0 * f_ol,
            100.0 * f_do,
            100.0 * f_do_trace,
            100.0 * f_wild
        );
        // Rounding and jitter are zero-mean; the excess must reach the multipath floor
        // within its standard error (jitter 2 cycles over ~60k echoes: ±0.01 cycles).
        assert!(
            mean_excess > mean_floor - 0.05,
            "{mean_excess} vs {mean_floor}"
        );
    }
    let sim = simulate(5, Scenario::RandomFloorFtm, &opts());
    let c = sim.truth.counts;
    at_least(c.dropouts, c.anchor_cycles, 0.05);
    let RangingTruth::Ftm(f) = &sim.truth.ranging else {
        panic!()
    };
    assert!(f.bias_m.values().all(|b| (0.5..=2.5).contains(b)));
    assert!(sim.site.anchors.iter().all(|a| a.bias_m.is_none()));
}

#[test]
fn miscal_moves_only_the_1_mbps_echoes_by_12_cycles() {
    let a = simulate(9, Scenario::ThesisTestbed, &opts());
    let b = simulate(9, Scenario::ThesisTestbedMiscal, &opts());
    assert_eq!(a.site.tof, b.site.tof, "the site files agree");
    let (mut d1, mut d_other, mut n) = (0.0, 0.0, 0);
    for (x, y) in a.events.iter().zip(&b.events) {
        if let (EventKind::Tof(p), EventKind::Tof(q)) = (&x.kind, &y.kind) {
            if p.rate_mbps == 1.0 {
                d1 += q.cycles - p.cycles;
                n += 1;
            } else {
                d_other += (q.cycles - p.cycles).abs();
            }
        }
    }
    // Same seed, same draws: the only difference is +12 on 1 Mb/s (outliers too).
    assert_eq!(d_other, 0.0);
    assert_eq!(d1 / n as f64, 12.0);
}

#[test]
fn gps_option_gives_plausible_fixes() {
    let sim = simulate(
        2,
        Scenario::RandomFloorFtm,
        &SimOptions {
            gps: true,
            ..opts()
        },
    );
    let c = sim.truth.counts;
    assert!(c.gps_bad >= 1, "occasional bad fixes");
    for e in &sim.events {
        if let EventKind::Gps(g) = e.kind {
            assert!((3.0..=8.0).contains(&g.accuracy_m));
            assert!((g.lat - 46.75).abs() < 0.01 && (g.lon - 7.63).abs() < 0.01);
        }
    }
}

#[test]
fn pcrb_is_finite_and_falls_with_more_anchors() {
    for sc in Scenario::ALL {
        let sim = simulate(1, sc, &opts());
        let all = pcrb(&sim, 0.8);
        assert!(all.rmse_bound_m.iter().all(|v| v.is_finite() && *v > 0.0));
        let mut prev = all.pooled_rmse_bound_m;
        let mut line = format!(
            "pcrb {sc}: {} anchors {:.3} m",
            sim.site.anchors.len(),
            prev
        );
        for keep in [4, 3, 2] {
            let mut s = sim.clone();
            s.site.anchors.truncate(keep);
            let b = pcrb(&s, 0.8);
            assert!(b.pooled_rmse_bound_m > prev, "{sc}: {keep} anchors");
            prev = b.pooled_rmse_bound_m;
            line += &format!(", {keep}: {prev:.3} m");
        }
        println!(
            "{line}; without steps {:.3} m",
            all.pooled_rmse_bound_no_pdr_m
        );
    }
}

#[test]
fn cli_writes_both_files() {
    let dir = std::env::temp_dir().join(format!("tofu-sim-test-{}", std::process::id()));
    let site = dir.join("site.json");
    let trace = dir.join("trace.jsonl");
    tofu::cli::simulate::run(tofu::cli::simulate::SimulateArgs {
        seed: 4,
        scenario: Scenario::RandomFloorFtm,
        gps: false,
        laps: None,
        duration_s: Some(20.0),
        sample_hz: 100.0,
        cycle_s: 0.8,
        ablate: Default::default(),
        site_out: Some(site.clone()),
        out: Some(trace.clone()),
        runs: None,
        threshold_m: 1.5,
        range_bias_std_m: 1.5,
        ecdf_png: None,
        json: false,
    })
    .unwrap();
    let text = std::fs::read_to_string(&trace).unwrap();
    let want = simulate(
        4,
        Scenario::RandomFloorFtm,
        &SimOptions {
            duration_s: Some(20.0),
            ..opts()
        },
    );
    assert_eq!(text, want.trace_jsonl());
    let s = tofu_core::Site::from_json(&std::fs::read_to_string(&site).unwrap()).unwrap();
    assert_eq!(s, want.site);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_ablate_switches_sources_off_and_names_unknown_ones() {
    use clap::Parser;
    let parse = |v: &str| {
        tofu::cli::Cli::try_parse_from(["tofu", "simulate", "--seed", "3", "--ablate", v])
    };
    let err = parse("mag-disturbance,wind").unwrap_err().to_string();
    assert!(err.contains("wind") && err.contains("gyro-bias"), "{err}");
    let cli = parse("mag-disturbance").unwrap();
    let tofu::cli::Command::Simulate(a) = cli.command else {
        panic!("not simulate");
    };
    let o = a.options().unwrap();
    assert!(o.ablate.mag_disturbance && !o.ablate.gyro_bias);
    let sim = simulate(3, Scenario::ThesisTestbed, &o);
    assert_eq!(sim.truth.max_bend_rad, 0.0);
}

/// `simulate --runs` replays each walk at the cycle it was simulated with (a review saw
/// `--cycle-s 1.6` walks replayed at 0.8 s beside a bound at 1.6 s), and its report says
/// the cycle and what was ablated.
#[test]
fn monte_carlo_replays_at_the_simulated_cycle_and_names_its_setting() {
    use tofu::cli::monte_carlo::{run, standard_modes};
    use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};
    let o = SimOptions {
        duration_s: Some(30.0),
        cycle_s: 1.6,
        ablate: tofu_core::sim::Ablation {
            gyro_bias: true,
            ..Default::default()
        },
        ..opts()
    };
    let modes: Vec<_> = standard_modes(1.5)
        .into_iter()
        .filter(|m| m.name == "fused")
        .collect();
    let rep = run(1, 1, Scenario::ThesisTestbed, &o, &modes, false).unwrap();
    let sim = simulate(1, Scenario::ThesisTestbed, &o);
    let at = |cycle_s| {
        let opts = ReplayOptions {
            mode: Mode::Fused,
            filter: FilterKind::Ekf,
            cycle_s,
            ..Default::default()
        };
        let out = replay(&sim.events, &sim.site, &opts).unwrap();
        tofu_core::evaluate::evaluate(&sim.events, &out.rows).mean_m
    };
    let (mc, at_1_6, at_0_8) = (rep.results[0].mean_m(), at(1.6), at(0.8));
    assert!(
        (mc - at_1_6).abs() < 1e-12,
        "{mc} vs {at_1_6} (at 0.8 s: {at_0_8})"
    );
    assert!((at_1_6 - at_0_8).abs() > 1e-6, "the cycle must matter here");
    let head = rep.table().lines().next().unwrap().to_string();
    assert!(head.contains("1.6 s cycles, without gyro-bias;"), "{head}");
    let j = rep.to_json();
    assert_eq!(j["cycle_s"], 1.6);
    assert_eq!(j["ablated"]["gyro_bias"], true);
}
