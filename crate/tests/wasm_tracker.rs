//! Browser tests of the `Tracker` binding and `replay` (crate::wasm), in headless Chromium.
//! The bit-exact native-vs-wasm comparison of whole tracks is in tests/e2e (Playwright).
#![cfg(target_arch = "wasm32")]

use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::*;

use tofu_core::calibrate::gait::{segments_from_gps, steps_of};
use tofu_core::pdr::gait::GaitCalibrator;
use tofu_core::replay::{replay as core_replay, Mode, ReplayOptions};
use tofu_core::trace::{parse_trace, Gps};
use tofu_core::tracker::TrackerConfig;
use tofu_core::wasm::{replay, WasmTracker};
use tofu_core::{Event, EventKind, Site};

wasm_bindgen_test_configure!(run_in_browser);

const SITE: &str =
    r#"{"anchors":[{"id":"A1","x":0,"y":0},{"id":"A2","x":10,"y":0},{"id":"A3","x":0,"y":10}]}"#;

fn get(obj: &JsValue, key: &str) -> JsValue {
    js_sys::Reflect::get(obj, &JsValue::from_str(key)).unwrap_or(JsValue::UNDEFINED)
}

fn num(obj: &JsValue, key: &str) -> f64 {
    get(obj, key)
        .as_f64()
        .unwrap_or_else(|| panic!("no numeric `{key}`"))
}

/// A synthetic 50 Hz walk: vertical bounce at 2 steps/s, phone facing magnetic north.
fn walk_rows(t0: f64, secs: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut a, mut g, mut m) = (vec![], vec![], vec![]);
    let n = (secs * 50.0) as usize;
    for i in 0..n {
        let t = t0 + i as f64 / 50.0;
        let bounce = 2.5 * libm::sin(2.0 * core::f64::consts::PI * 2.0 * t);
        a.extend([t, 0.0, 0.0, 9.81 + bounce]);
        g.extend([t, 0.0, 0.0, 0.0]);
        m.extend([t, 0.0, 20.0, -40.0]);
    }
    (a, g, m)
}

#[wasm_bindgen_test]
fn state_is_null_before_the_first_position_and_policy_asks() {
    let mut tr = WasmTracker::new(SITE, JsValue::UNDEFINED).expect("site");
    let s = tr.state().unwrap();
    for k in ["x", "y", "cov_xx", "heading_rad"] {
        assert!(get(&s, k).is_null(), "{k} should be null");
    }
    assert_eq!(num(&s, "steps"), 0.0);
    assert_eq!(get(&s, "mode").as_string().as_deref(), Some("ondemand"));
    assert!(tr.wants_fix(0.0), "first position is always requested");
    tr.fix_requested(0.0);
    assert!(!tr.wants_fix(0.1), "one request at a time");
}

#[wasm_bindgen_test]
fn fix_initialises_and_ranges_update() {
    let mut tr = WasmTracker::new(SITE, JsValue::UNDEFINED).unwrap();
    let fix = r#"{"fix":{"x":3.0,"y":4.0,"cov":[[0.3,0.0],[0.0,0.3]],"anchors_used":["A1"],"ranges":[],"measured_s_before_response":0.4}}"#;
    assert!(tr.apply_fix(JsValue::from_str(fix), 1.0).unwrap());
    let s = tr.state().unwrap();
    assert_eq!(num(&s, "x"), 3.0);
    assert_eq!(num(&s, "fixes_applied"), 1.0);
    // A 503 body with two ranges consistent with (3, 4): range-level fusion.
    let body = r#"{"error":"2 anchors","ranges":[{"anchor":"A1","distance_m":5.0,"std_m":0.3},{"anchor":"A2","distance_m":8.062,"std_m":0.3},{"anchor":"nope","distance_m":1.0,"std_m":0.3}],"measured_s_before_response":0.3}"#;
    assert!(tr.apply_ranges(JsValue::from_str(body), 1.5).unwrap());
    assert_eq!(num(&tr.state().unwrap(), "fixes_applied"), 2.0);
    // The same with the time each anchor ranged (the server's extension): still one fix.
    let timed = r#"{"error":"2 anchors","ranges":[{"anchor":"A1","distance_m":5.0,"std_m":0.3,"measured_s_before_response":0.7},{"anchor":"A2","distance_m":8.062,"std_m":0.3,"measured_s_before_response":0.2}],"measured_s_before_response":0.4}"#;
    assert!(tr.apply_ranges(JsValue::from_str(timed), 1.8).unwrap());
    assert_eq!(num(&tr.state().unwrap(), "fixes_applied"), 3.0);
    assert!(tr.apply_fix(JsValue::from_str("{\"x\":1}"), 2.0).is_err());
    assert!(tr.apply_ranges(JsValue::from_str("[1,2]"), 2.0).is_err());
}

#[wasm_bindgen_test]
fn batches_count_steps_and_reject_bad_shapes() {
    let mut tr = WasmTracker::new(SITE, JsValue::UNDEFINED).unwrap();
    tr.init(0.0, 0.0, 0.0, 0.3);
    let (a, g, m) = walk_rows(0.0, 20.0);
    // Interleave 1-s batches of each kind.
    let mut steps = 0;
    for s in 0..20 {
        let r = s * 200..(s + 1) * 200;
        tr.push_batch("gyro", &g[r.clone()]).unwrap();
        tr.push_batch("mag", &m[r.clone()]).unwrap();
        steps += tr.push_batch("accel", &a[r]).unwrap();
    }
    let s = tr.state().unwrap();
    assert_eq!(num(&s, "steps"), steps as f64);
    assert!((30..=45).contains(&steps), "2 steps/s for 20 s: {steps}");
    assert!((num(&s, "gravity_mps2") - 9.81).abs() < 0.5);
    let rows = tr.take_rows().unwrap();
    assert!(js_sys::Array::from(&rows).length() >= steps);
    assert!(tr.push_batch("accel", &[0.0, 1.0, 2.0]).is_err());
    assert!(tr.push_batch("baro", &[0.0, 1.0, 2.0, 3.0]).is_err());
    // Gait calibration: the 20 s walk again, 30 m known distance.
    tr.calibration_start(20.0);
    let (a, _, _) = walk_rows(20.0, 20.0);
    tr.push_batch("accel", &a).unwrap();
    let fit = tr.calibration_stop(40.0, 30.0).unwrap();
    assert_eq!(get(&fit, "model").as_string().as_deref(), Some("scale"));
    let st = tr.state().unwrap();
    assert_eq!(num(&st, "gait_slope"), num(&fit, "slope"));
    assert!(
        tr.calibration_stop(41.0, 30.0).is_err(),
        "no walk in progress"
    );
    // A second walk the page refuses (a fifth of the distance): undone, it leaves neither
    // the gait nor the cumulative fit, so a third walk fits as if it had never been.
    let first_slope = num(&fit, "slope");
    tr.calibration_start(40.0);
    let (a, _, _) = walk_rows(40.0, 20.0);
    tr.push_batch("accel", &a).unwrap();
    let refused = tr.calibration_stop(60.0, 6.0).unwrap();
    assert_eq!(num(&refused, "segments"), 2.0);
    assert!(num(&tr.state().unwrap(), "gait_slope") < first_slope);
    assert!(tr.calibration_undo(), "the refused walk is taken back");
    assert_eq!(num(&tr.state().unwrap(), "gait_slope"), first_slope);
    assert!(
        !tr.calibration_undo(),
        "only the last calibration can be taken back"
    );
    tr.calibration_start(60.0);
    let (a, _, _) = walk_rows(60.0, 20.0);
    tr.push_batch("accel", &a).unwrap();
    let again = tr.calibration_stop(80.0, 30.0).unwrap();
    assert_eq!(
        num(&again, "segments"),
        2.0,
        "the refused walk left the fit"
    );
    assert!((num(&again, "slope") - first_slope).abs() < 0.05 * first_slope);
}

#[wasm_bindgen_test]
fn replay_binding_returns_the_core_rows() {
    let mut lines = String::from("{\"t\":0.0,\"type\":\"truth\",\"x\":1.0,\"y\":2.0}\n");
    let (a, _, m) = walk_rows(0.0, 10.0);
    for (ra, rm) in a.chunks(4).zip(m.chunks(4)) {
        lines.push_str(&format!(
            "{{\"t\":{},\"type\":\"accel\",\"x\":{},\"y\":{},\"z\":{}}}\n",
            ra[0], ra[1], ra[2], ra[3]
        ));
        lines.push_str(&format!(
            "{{\"t\":{},\"type\":\"mag\",\"x\":{},\"y\":{},\"z\":{}}}\n",
            rm[0], rm[1], rm[2], rm[3]
        ));
    }
    let opts = js_sys::JSON::parse("{\"mode\":\"pdr\"}").unwrap();
    let rows = js_sys::Array::from(&replay(&lines, SITE, opts).unwrap());
    let core = core_replay(
        &parse_trace(&lines).unwrap(),
        &Site::from_json(SITE).unwrap(),
        &ReplayOptions {
            mode: Mode::Pdr,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(rows.length() as usize, core.rows.len());
    for (i, r) in core.rows.iter().enumerate() {
        let o = rows.get(i as u32);
        assert_eq!(num(&o, "x").to_bits(), r.x.to_bits(), "row {i}");
        assert_eq!(num(&o, "cov_yy").to_bits(), r.cov_yy.to_bits(), "row {i}");
        assert_eq!(
            get(&o, "source").as_string().as_deref(),
            Some(r.source.as_str())
        );
    }
    let bad = js_sys::JSON::parse("{\"mode\":\"warp\"}").unwrap();
    assert!(replay(&lines, SITE, bad).is_err());
}

/// The message of a JS `Error` returned by the binding.
fn message(e: JsValue) -> String {
    e.dyn_into::<js_sys::Error>()
        .map(|e| String::from(e.message()))
        .unwrap_or_else(|v| format!("not an Error: {v:?}"))
}

/// Degrees of latitude for `m` metres north (IUGG mean Earth radius, as the core uses).
fn north_deg(m: f64) -> f64 {
    (m / 6_371_008.8f64).to_degrees()
}

/// One second of a GPS calibration walk through the binding and into `events` (the same
/// samples as a trace): 50 Hz accelerometer at 2 steps/s, then a GPS fix at the end of the
/// second, `north_m` north of (46.75, 7.63) with `accuracy_m`.
fn walk_second(
    tr: &mut WasmTracker,
    events: &mut Vec<Event>,
    sec: usize,
    north_m: f64,
    accuracy_m: f64,
) {
    let (a, _, _) = walk_rows(sec as f64, 1.0);
    tr.push_batch("accel", &a).unwrap();
    for r in a.chunks(4) {
        events.push(Event {
            t: r[0],
            kind: EventKind::Accel([r[1], r[2], r[3]]),
        });
    }
    let t = sec as f64 + 0.99;
    let (lat, lon) = (46.75 + north_deg(north_m), 7.63);
    assert!(
        tr.gps(t, lat, lon, accuracy_m).unwrap(),
        "recorded by the walk"
    );
    events.push(Event {
        t,
        kind: EventKind::Gps(Gps {
            lat,
            lon,
            accuracy_m,
            speed_mps: None,
        }),
    });
}

/// A straight GPS walk at 1.4 m/s (2 steps/s, true stride 0.70 m) with good 2 m fixes and
/// a coarse 25 m fix 30 m off every 10th second: the binding's fit is the core's windowed
/// fit (`segments_from_gps` over the steps `tofu calibrate gait` finds in the same
/// samples, into a `GaitCalibrator`), bit for bit, and close to the true stride.
#[wasm_bindgen_test]
fn gps_calibration_is_the_core_windowed_fit() {
    let mut tr = WasmTracker::new(SITE, JsValue::UNDEFINED).unwrap();
    assert!(
        !tr.gps(0.5, 46.75, 7.63, 3.0).unwrap(),
        "no walk: not recorded"
    );
    assert!(tr.calibration_progress().unwrap().is_null());
    // No position: outdoors, the phone may have no fix; its steps count all the same.
    tr.calibration_start(0.0);
    let mut events = Vec::new();
    for sec in 0..90 {
        let north = 1.4 * (sec as f64 + 0.99);
        let (north, acc) = if sec % 10 == 9 {
            (north + 30.0, 25.0)
        } else {
            (north, 2.0)
        };
        walk_second(&mut tr, &mut events, sec, north, acc);
    }
    let p = tr.calibration_progress().unwrap();
    assert_eq!((num(&p, "fixes"), num(&p, "good_fixes")), (90.0, 81.0));
    assert_eq!(num(&p, "max_accuracy_m"), 10.0);
    assert_eq!(num(&p, "min_window_m"), 20.0);
    let r = tr.calibration_stop(90.0, f64::NAN).unwrap();
    assert!(
        tr.calibration_progress().unwrap().is_null(),
        "the walk ended"
    );

    let site = Site::from_json(SITE).unwrap();
    let steps = steps_of(&events, &site, &TrackerConfig::default());
    let segs = segments_from_gps(&events, &steps);
    let mut cal = GaitCalibrator::new();
    for s in &segs {
        cal.add(s);
    }
    let fit = cal.fit().unwrap();
    assert!(segs.len() >= 4, "{} windows", segs.len());
    assert_eq!(get(&r, "source").as_string().as_deref(), Some("gps"));
    assert_eq!(num(&r, "windows"), segs.len() as f64);
    assert_eq!(num(&r, "segments"), segs.len() as f64);
    assert_eq!(num(&r, "walk_steps"), steps.len() as f64);
    assert_eq!(
        num(&r, "steps"),
        segs.iter().map(|s| s.step_freqs_hz.len()).sum::<usize>() as f64
    );
    assert_eq!(
        num(&r, "distance_m").to_bits(),
        segs.iter().map(|s| s.distance_m).sum::<f64>().to_bits()
    );
    for (k, v) in [
        ("slope", fit.params.slope),
        ("intercept", fit.params.intercept),
        ("residual_rms_m", fit.residual_rms_m),
        ("slope_se", fit.slope_se),
        ("intercept_se", fit.intercept_se),
    ] {
        assert_eq!(
            num(&r, k).to_bits(),
            v.to_bits(),
            "{k}: {} vs {v}",
            num(&r, k)
        );
    }
    let stride = num(&r, "slope") * 2.0 + num(&r, "intercept");
    assert!(
        (stride / 0.70 - 1.0).abs() < 0.03,
        "stride {stride} m at 2 steps/s"
    );
    assert!(num(&r, "slope_se").is_finite() && num(&r, "residual_rms_m").is_finite());
    let st = tr.state().unwrap();
    assert_eq!(num(&st, "gait_slope"), num(&r, "slope"), "profile applied");

    // Cumulative: a second walk adds its windows to the same fit.
    tr.calibration_start(90.0);
    for sec in 90..150 {
        walk_second(&mut tr, &mut events, sec, 1.4 * (sec as f64 + 0.99), 2.0);
    }
    let r2 = tr.calibration_stop(150.0, f64::NAN).unwrap();
    assert!(num(&r2, "windows") >= 2.0);
    assert_eq!(
        num(&r2, "segments"),
        num(&r, "windows") + num(&r2, "windows")
    );
}

#[wasm_bindgen_test]
fn gps_calibration_shorter_than_a_window_is_a_clear_error() {
    let mut tr = WasmTracker::new(SITE, JsValue::UNDEFINED).unwrap();
    let before = num(&tr.state().unwrap(), "gait_slope");
    tr.calibration_start(0.0);
    let mut events = Vec::new();
    // 9 s at 2 steps/s: ~18 steps, ~17 m by the default profile (< 20 m).
    for sec in 0..9 {
        walk_second(&mut tr, &mut events, sec, 1.4 * (sec as f64 + 0.99), 3.0);
    }
    let p = tr.calibration_progress().unwrap();
    assert!(num(&p, "covered_m") > 5.0 && num(&p, "covered_m") < 20.0);
    assert_eq!(num(&p, "windows"), 0.0);
    let msg = message(tr.calibration_stop(9.0, f64::NAN).unwrap_err());
    assert!(
        msg.contains("at least 20 m walked between GPS fixes better than ±10 m"),
        "{msg}"
    );
    assert!(msg.contains("walk further outdoors"), "{msg}");
    let st = tr.state().unwrap();
    assert_eq!(num(&st, "gait_slope"), before, "profile unchanged");
    assert_eq!(
        get(&st, "calibrating").as_bool(),
        Some(false),
        "the walk ended"
    );
    // Impossible fixes are JS errors naming the field, with or without a walk.
    for (lat, lon, acc, field) in [
        (f64::NAN, 7.0, 3.0, "gps.lat"),
        (95.0, 7.0, 3.0, "gps.lat"),
        (46.0, 181.0, 3.0, "gps.lon"),
        (46.0, 7.0, -2.0, "gps.accuracy_m"),
    ] {
        let e = tr.gps(1.0, lat, lon, acc).unwrap_err();
        assert!(message(e).starts_with(field), "{field}");
    }
    tr.calibration_start(9.0);
    assert!(message(tr.gps(f64::NAN, 46.0, 7.0, 3.0).unwrap_err()).starts_with("gps.t"));
    assert!(tr.calibration_cancel());
    assert!(!tr.calibration_cancel());
}

/// The phone reads the server's `bias_unknown` extension: ranges whose anchor has no
/// calibrated bias feed that anchor's range-bias state, so the same ranges leave the
/// position less certain than calibrated ones do.
#[wasm_bindgen_test]
fn ranges_with_unknown_bias_inform_less() {
    let site = r#"{"anchors":[{"id":"A1","x":0,"y":0},{"id":"A2","x":10,"y":0},
        {"id":"A3","x":10,"y":10},{"id":"A4","x":0,"y":10}]}"#;
    let cov_after = |bias_unknown: bool| -> f64 {
        let mut tr = WasmTracker::new(site, JsValue::UNDEFINED).expect("site");
        assert!(tr.init(0.0, 4.0, 5.0, 1.0));
        let ranges: Vec<String> = [
            ("A1", 0.0, 0.0),
            ("A2", 10.0, 0.0),
            ("A3", 10.0, 10.0),
            ("A4", 0.0, 10.0),
        ]
        .iter()
        .map(|(id, x, y): &(&str, f64, f64)| {
            let d = ((x - 4.0).powi(2) + (y - 5.0).powi(2)).sqrt();
            format!(
                r#"{{"anchor":"{id}","distance_m":{d},"std_m":0.3,"bias_unknown":{bias_unknown}}}"#
            )
        })
        .collect();
        let body = format!("[{}]", ranges.join(","));
        assert!(tr.apply_ranges(JsValue::from_str(&body), 0.5).unwrap());
        num(&tr.state().unwrap(), "cov_xx")
    };
    let (calibrated, unknown) = (cov_after(false), cov_after(true));
    assert!(
        unknown > 2.0 * calibrated,
        "cov_xx {unknown} with unknown biases vs {calibrated} calibrated"
    );
}
