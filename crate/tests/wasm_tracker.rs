//! Browser tests of the `Tracker` binding and `replay` (crate::wasm), in headless Chromium.
//! The bit-exact native-vs-wasm comparison of whole tracks is in tests/e2e (Playwright).
#![cfg(target_arch = "wasm32")]

use wasm_bindgen::JsValue;
use wasm_bindgen_test::*;

use tofu_core::replay::{replay as core_replay, Mode, ReplayOptions};
use tofu_core::trace::parse_trace;
use tofu_core::wasm::{replay, WasmTracker};
use tofu_core::Site;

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
