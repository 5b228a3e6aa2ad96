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
