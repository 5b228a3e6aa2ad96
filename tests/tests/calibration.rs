//! Calibration and reference-filter replays on seeded simulations, through the real
//! commands' code paths (core functions the CLI calls).

use tofu_core::calibrate::range_bias::{median, ref0_samples};
use tofu_core::evaluate::evaluate;
use tofu_core::replay::{replay, FilterKind, Mode, ReplayOptions};
use tofu_core::sim::{simulate, Scenario, SimOptions};
use tofu_core::tracker::TrackerConfig;
use tofu_core::Site;

/// `tofu calibrate tof` on the mis-calibrated testbed (ref0 at 1 Mb/s 12 cycles off,
/// thesis Table 5.2) finds the offset.
#[test]
fn ref0_from_miscalibrated_testbed() {
    let sim = simulate(2, Scenario::ThesisTestbedMiscal, &SimOptions::default());
    let mut s = ref0_samples(&sim.events, &sim.site, 1.2);
    let site_ref0 = sim.site.tof.ref0_for(1.0).unwrap();
    let est = median(s.get_mut("1").unwrap()).unwrap();
    let est11 = median(s.get_mut("11").unwrap()).unwrap();
    eprintln!(
        "1 Mb/s: site {site_ref0}, estimated {est:.1}; 11 Mb/s: site {}, estimated {est11:.1}",
        sim.site.tof.ref0_for(11.0).unwrap()
    );
    // Multipath delays echoes, so the median sits slightly above the true ref0.
    assert!(
        (est - site_ref0 - 12.0).abs() < 2.0,
        "offset {:.1} cycles",
        est - site_ref0
    );
    assert!((est11 - sim.site.tof.ref0_for(11.0).unwrap()).abs() < 2.0);
}

/// The thesis's Table 5.1 filter replays in fused and ondemand modes, and the default EKF
/// beats it.
#[test]
fn thesis_kf_replays_and_ekf_beats_it() {
    let sim = simulate(7, Scenario::ThesisTestbed, &SimOptions::default());
    let run = |mode, filter| {
        let out = replay(
            &sim.events,
            &sim.site,
            &ReplayOptions {
                mode,
                filter,
                ..Default::default()
            },
        )
        .unwrap();
        evaluate(&sim.events, &out.rows).mean_m
    };
    let tof = run(Mode::Tof, FilterKind::Ekf);
    let thesis = run(Mode::Fused, FilterKind::ThesisKf);
    let thesis_od = run(Mode::Ondemand, FilterKind::ThesisKf);
    let ekf = run(Mode::Fused, FilterKind::Ekf);
    eprintln!("tof {tof:.3}, thesis-kf fused {thesis:.3}, thesis-kf ondemand {thesis_od:.3}, ekf fused {ekf:.3}");
    assert!(thesis.is_finite() && thesis_od.is_finite());
    assert!(thesis < tof, "the thesis KF helps on the simulation (§5.3)");
    assert!(ekf < thesis, "the range-level EKF beats the thesis KF");
}

/// `tofu import ilc` then `tofu calibrate gait` on three real ILC walks (Microsoft Indoor
/// Location Competition 2.0 sample data, MIT), through the command line: the site written
/// carries the walks' spread, and it is what the core's `calibrate_walks` gives on the same
/// traces.
#[test]
fn calibrate_gait_writes_the_walks_spread() {
    use clap::Parser;
    use tofu_core::calibrate::gait::{calibrate_walks, DistanceSources};
    let run = |args: &[&str]| {
        let mut argv = vec!["tofu"];
        argv.extend_from_slice(args);
        tofu::cli::run(tofu::cli::Cli::try_parse_from(argv).expect("valid command line"))
            .expect("command succeeds");
    };
    let dir = std::env::temp_dir().join(format!("tofu-calgait-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let names = tofu_tests::ilc::walk_paths(&tofu_tests::data_dir());
    let mut traces = Vec::new();
    for (i, p) in names.iter().take(3).enumerate() {
        let out = dir.join(format!("walk{i}.jsonl"));
        let site = dir.join("site.json");
        run(&[
            "import",
            "ilc",
            p.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--site-out",
            site.to_str().unwrap(),
        ]);
        traces.push(out);
    }
    let site_in = dir.join("site.json");
    let site_out = dir.join("calibrated.json");
    let mut args = vec![
        "calibrate",
        "gait",
        "--source",
        "truth",
        "--site",
        site_in.to_str().unwrap(),
        "--out",
        site_out.to_str().unwrap(),
    ];
    args.extend(traces.iter().map(|t| t.to_str().unwrap()));
    run(&args);
    let read = |p: &std::path::Path| std::fs::read_to_string(p).unwrap();
    let base = Site::from_json(&read(&site_in)).unwrap();
    assert_eq!(base.dead_reckoning, None);
    let cal = Site::from_json(&read(&site_out)).unwrap();
    let d = cal.dead_reckoning.expect("three walks measure the spread");
    assert_eq!(d.walks, 3);
    assert!(
        d.stride_scale_std > 0.0 && d.heading_bias_std_deg > 0.0,
        "{d:?}"
    );
    let events: Vec<Vec<tofu_core::Event>> = traces
        .iter()
        .map(|t| tofu_core::trace::parse_trace(&read(t)).unwrap())
        .collect();
    let refs: Vec<&[tofu_core::Event]> = events.iter().map(|e| e.as_slice()).collect();
    let sources = DistanceSources {
        truth: true,
        gps: false,
    };
    let core = calibrate_walks(&base, &refs, &TrackerConfig::default(), sources, true).unwrap();
    assert_eq!(core.site, cal);
    std::fs::remove_dir_all(&dir).ok();
}
