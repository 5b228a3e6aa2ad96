//! The browser binding: a thin `wasm-bindgen` shell over the core (wasm32 only).
//!
//! Nothing here computes anything the native core does not: each function parses its
//! JavaScript input, calls the core, and converts the answer into plain JS values.
//! Errors become JS `Error` objects whose message is the core error's text (which names
//! the line or field at fault). Built by `scripts/build-web` into `web/pkg/tofu_core.js`
//! (`wasm-bindgen --target web`); tested in headless Chromium by `crate/tests/wasm_smoke.rs`.

use serde::Serialize;
use wasm_bindgen::prelude::*;

use crate::trace::{parse_trace, EventKind};

/// The version of the core crate (`Cargo.toml`), e.g. `"0.1.0"`.
#[wasm_bindgen]
pub fn core_version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// Event counts of a trace, as returned to JavaScript by [`parse_trace_summary`].
#[derive(Debug, Default, Serialize)]
struct TraceSummary {
    /// Every parsed event (blank lines and unknown types excluded).
    events: u32,
    /// Accelerometer samples.
    accel: u32,
    /// Gyroscope samples.
    gyro: u32,
    /// Magnetometer samples.
    mag: u32,
    /// Ground-truth events (positions and step counts).
    truth: u32,
}

/// Parses a JSON Lines trace and returns `{events, accel, gyro, mag, truth}` counts.
///
/// # Errors
/// A JS `Error` whose message names the first bad line, e.g.
/// ``trace line 2: field `x`: missing``.
#[wasm_bindgen]
pub fn parse_trace_summary(text: &str) -> Result<JsValue, JsValue> {
    let events = parse_trace(text).map_err(|e| js_error(&e.to_string()))?;
    let mut s = TraceSummary::default();
    for ev in &events {
        s.events = s.events.saturating_add(1);
        let counter = match ev.kind {
            EventKind::Accel(_) => &mut s.accel,
            EventKind::Gyro(_) => &mut s.gyro,
            EventKind::Mag(_) => &mut s.mag,
            EventKind::TruthPosition { .. } | EventKind::TruthSteps(_) => &mut s.truth,
            _ => continue,
        };
        *counter = counter.saturating_add(1);
    }
    serde_wasm_bindgen::to_value(&s).map_err(|e| js_error(&e.to_string()))
}

/// A JS `Error` carrying `message`.
fn js_error(message: &str) -> JsValue {
    js_sys::Error::new(message).into()
}
