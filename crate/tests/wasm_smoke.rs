//! Smoke tests of the browser binding, run in headless Chromium by `scripts/test`
//! (wasm-bindgen-test-runner + chromedriver, `crate/webdriver.json`).
//!
//! They check that the wasm module loads, that `crate::wasm` converts values and errors
//! into JS, and that core maths gives the very same bits in the browser as natively (the
//! expected bit patterns were printed by the same calls in a native x86_64 build).
//! Natively this file compiles to nothing.
#![cfg(target_arch = "wasm32")]

use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::*;

use tofu_core::angle::wrap_pi;
use tofu_core::wasm::{core_version, parse_trace_summary};
use tofu_core::{CoreError, Site};

wasm_bindgen_test_configure!(run_in_browser);

/// Reads `obj[key]` as a number, panicking with the key name when absent.
fn num(obj: &JsValue, key: &str) -> f64 {
    js_sys::Reflect::get(obj, &JsValue::from_str(key))
        .ok()
        .and_then(|v| v.as_f64())
        .unwrap_or_else(|| panic!("summary has no numeric `{key}`"))
}

#[wasm_bindgen_test]
fn version_is_the_crate_version() {
    assert_eq!(core_version(), env!("CARGO_PKG_VERSION"));
    assert!(!core_version().is_empty());
}

#[wasm_bindgen_test]
fn trace_summary_counts_each_kind() {
    let trace = concat!(
        "{\"t\":0.0,\"type\":\"accel\",\"x\":0.1,\"y\":0.2,\"z\":9.8}\n",
        "{\"t\":0.01,\"type\":\"gyro\",\"x\":0.0,\"y\":0.0,\"z\":0.1}\n",
        "\n",
        "{\"t\":0.02,\"type\":\"accel\",\"x\":0.1,\"y\":0.2,\"z\":9.7}\n",
        "{\"t\":0.03,\"type\":\"mag\",\"x\":20.0,\"y\":-5.0,\"z\":-40.0}\n",
        "{\"t\":0.04,\"type\":\"step\"}\n",
        "{\"t\":0.05,\"type\":\"some_future_sensor\",\"v\":1}\n",
        "{\"t\":0.06,\"type\":\"truth\",\"x\":1.5,\"y\":2.5}\n",
        "{\"t\":0.07,\"type\":\"truth\",\"steps\":3}\n",
    );
    let s = parse_trace_summary(trace).expect("valid trace");
    // Blank lines and unknown types are not events; the step is an event of no listed kind.
    assert_eq!(num(&s, "events"), 7.0);
    assert_eq!(num(&s, "accel"), 2.0);
    assert_eq!(num(&s, "gyro"), 1.0);
    assert_eq!(num(&s, "mag"), 1.0);
    assert_eq!(num(&s, "truth"), 2.0);
}

#[wasm_bindgen_test]
fn empty_trace_is_an_error() {
    let err = parse_trace_summary("").expect_err("a trace without events");
    let err: js_sys::Error = err.dyn_into().expect("a JS Error object");
    let msg: String = err.message().into();
    assert!(msg.contains("empty"), "message: {msg}");
}

#[wasm_bindgen_test]
fn bad_trace_is_a_js_error_naming_the_line() {
    let trace = "{\"t\":0.0,\"type\":\"accel\",\"x\":0,\"y\":0,\"z\":9.8}\n{\"t\":0.1,\"type\":\"gyro\",\"x\":0,\"y\":0}\n";
    let err = parse_trace_summary(trace).expect_err("line 2 has no z");
    let err: js_sys::Error = err.dyn_into().expect("a JS Error object");
    let msg: String = err.message().into();
    assert!(msg.contains("line 2"), "message: {msg}");
    assert!(msg.contains("`z`"), "message: {msg}");

    let err = parse_trace_summary("not json").expect_err("malformed");
    assert!(err.is_instance_of::<js_sys::Error>());
}

#[wasm_bindgen_test]
fn angle_wrap_is_bit_identical_to_native() {
    // Bits printed by a native build of the same calls (since wrap_pi wraps by whole turns
    // with a floor, December 2026; 1e6 rad, 159,155 turns, differs from the fmod wrap in
    // its last bits: 0xbfd6e254d0ed6540 before).
    assert_eq!(wrap_pi(7.0).to_bits(), 0x3fe6f0255dde9740);
    assert_eq!(wrap_pi(-123.456).to_bits(), 0x4001a961d6af3ce8);
    assert_eq!(wrap_pi(1e6).to_bits(), 0xbfd6e254d0e168c0);
    assert!((wrap_pi(3.0 * core::f64::consts::PI) + core::f64::consts::PI).abs() < 1e-12);
    assert!(wrap_pi(f64::NAN).is_nan());
}

#[wasm_bindgen_test]
fn site_parses_with_thesis_defaults() {
    let site = Site::from_json(
        r#"{"name":"t","frame":{"rotation_deg":30.0,"declination_deg":1.8},
            "anchors":[{"id":"a","x":0.0,"y":0.0}]}"#,
    )
    .expect("valid site");
    assert_eq!(site.anchors.len(), 1);
    // 88 MHz clock (thesis §1.2.2): c / (2 · 88 MHz) = 1.70337 m per cycle.
    assert_eq!(site.tof.metres_per_cycle().to_bits(), 0x3ffb40fcf500dc03);
    assert_eq!(
        site.frame.site_bearing_rad(2.5).to_bits(),
        0x40001002703cffc4
    );

    let dup =
        Site::from_json(r#"{"anchors":[{"id":"a","x":0.0,"y":0.0},{"id":"a","x":1.0,"y":0.0}]}"#);
    match dup {
        Err(CoreError::SiteField { field, .. }) => assert_eq!(field, "anchors[1].id"),
        other => panic!("expected a duplicate-id error, got {other:?}"),
    }
}
