//! Imports the six real ILC 2.0 walks (Microsoft Indoor Location Competition 2.0 sample
//! data, site 1 floor F1, github.com/location-competition/indoor-location-competition-20,
//! MIT) and checks what the importer promises.

use tofu_core::trace::{parse_trace, to_jsonl};
use tofu_core::EventKind;

fn walks() -> Vec<std::path::PathBuf> {
    let dir = tofu_tests::data_dir()
        .join("ilc20-site1-F1")
        .join("path_data_files");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .collect();
    v.sort();
    assert_eq!(v.len(), 6, "six ILC walks expected in {}", dir.display());
    v
}

#[test]
fn imports_all_six_walks() {
    let mut waypoints_total = 0;
    for path in walks() {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let text = std::fs::read_to_string(&path).unwrap();
        let evs = tofu::import::ilc::import(&text).unwrap();
        // Expected counts straight from the file, by line type.
        let count = |ty: &str| {
            text.lines()
                .filter(|l| l.split('\t').nth(1) == Some(ty))
                .count()
        };
        let n = |f: fn(&EventKind) -> bool| evs.iter().filter(|e| f(&e.kind)).count();
        let n_acc = n(|k| matches!(k, EventKind::Accel(_)));
        assert_eq!(n_acc, count("TYPE_ACCELEROMETER"), "{name}");
        assert_eq!(
            n(|k| matches!(k, EventKind::Gyro(_))),
            count("TYPE_GYROSCOPE"),
            "{name}"
        );
        assert_eq!(
            n(|k| matches!(k, EventKind::Mag(_))),
            count("TYPE_MAGNETIC_FIELD"),
            "{name}"
        );
        assert_eq!(
            n(|k| matches!(k, EventKind::Orientation(_))),
            count("TYPE_ROTATION_VECTOR"),
            "{name}"
        );
        let n_wp = n(|k| matches!(k, EventKind::TruthPosition { .. }));
        assert_eq!(n_wp, count("TYPE_WAYPOINT"), "{name}");
        assert!(n_wp >= 2, "{name}: waypoints present");
        waypoints_total += n_wp;
        assert_eq!(
            evs.len(),
            4 * n_acc + n_wp,
            "{name}: nothing else (equal sensor counts)"
        );

        // Monotonic t from 0.
        assert_eq!(evs[0].t, 0.0, "{name}");
        assert!(
            evs.windows(2).all(|w| w[0].t <= w[1].t),
            "{name}: t non-decreasing"
        );
        // Unit quaternions.
        for e in &evs {
            if let EventKind::Orientation(q) = e.kind {
                let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                assert!((norm - 1.0).abs() < 1e-9, "{name}: |q| = {norm}");
                assert!(q[3] >= 0.0);
            }
        }
        // ~50 Hz accelerometer (Android SENSOR_DELAY_GAME, 20 ms).
        let acc_t: Vec<f64> = evs
            .iter()
            .filter(|e| matches!(e.kind, EventKind::Accel(_)))
            .map(|e| e.t)
            .collect();
        let rate_hz = (acc_t.len() - 1) as f64 / (acc_t[acc_t.len() - 1] - acc_t[0]);
        assert!(
            (45.0..=55.0).contains(&rate_hz),
            "{name}: accel rate {rate_hz} Hz"
        );
        // The result is a valid trace that round-trips through the stable format.
        // (Quaternions are re-normalised on reading, so compare them to 1e-12.)
        let back = parse_trace(&to_jsonl(&evs)).unwrap();
        assert_eq!(back.len(), evs.len(), "{name}");
        for (a, b) in back.iter().zip(&evs) {
            match (&a.kind, &b.kind) {
                (EventKind::Orientation(p), EventKind::Orientation(q)) => {
                    assert!(a.t == b.t && p.iter().zip(q).all(|(u, v)| (u - v).abs() < 1e-12))
                }
                _ => assert!(a == b, "{name}: {a:?} != {b:?}"),
            }
        }
    }
    assert_eq!(waypoints_total, 21, "21 waypoints in all (data README)");
}

#[test]
fn site_for_the_floor() {
    let site = tofu::import::ilc::site_for(&walks()[0]).unwrap();
    assert_eq!(site.name, "ilc20-site1-F1");
    assert_eq!(site.frame.rotation_deg, 0.0);
    assert!(site.anchors.is_empty());
    let fp = site.floorplan.unwrap();
    assert!((fp.width_m - 239.817).abs() < 1e-3 && (fp.height_m - 176.441).abs() < 1e-3);
    assert!(std::path::Path::new(&fp.image).exists(), "{}", fp.image);
}

/// `tofu import ilc --site-out` on a walk whose floor has no `floor_info.json`: an error,
/// and no trace written (it used to write the trace, then fail on the site). A file with
/// nothing to import is an error too, not "wrote 0 events".
#[test]
fn import_fails_before_writing_anything() {
    use clap::Parser;
    let run = |args: &[&str]| {
        let mut argv = vec!["tofu", "import", "ilc"];
        argv.extend_from_slice(args);
        tofu::cli::run(tofu::cli::Cli::try_parse_from(argv).expect("valid command line"))
    };
    let dir = std::env::temp_dir().join(format!("tofu-ilc-nofloor-{}", std::process::id()));
    let files = dir.join("floor").join("path_data_files");
    std::fs::create_dir_all(&files).unwrap();
    let walk = files.join("w.txt");
    // A real walk, without its floor's floor_info.json next to it.
    std::fs::copy(&walks()[0], &walk).unwrap();
    let (out, site) = (dir.join("w.jsonl"), dir.join("site.json"));
    let (w, o, s) = (
        walk.to_str().unwrap(),
        out.to_str().unwrap(),
        site.to_str().unwrap(),
    );
    let e = run(&[w, "--out", o, "--site-out", s]).unwrap_err();
    assert!(format!("{e:#}").contains("floor_info.json"), "{e:#}");
    assert!(!out.exists() && !site.exists(), "nothing written");
    // Without --site-out the walk imports.
    run(&[w, "--out", o]).unwrap();
    assert!(out.exists());
    std::fs::remove_file(&out).unwrap();
    std::fs::write(&walk, "#\tstartTime:1\n1\tTYPE_WIFI\tx\n#\tendTime:2\n").unwrap();
    let e = run(&[w, "--out", o]).unwrap_err();
    assert!(format!("{e:#}").contains("nothing to import"), "{e:#}");
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).ok();
}
