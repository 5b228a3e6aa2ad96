//! # tofu-core
//!
//! The fusion core of Tofu (ToF + fUsion): pedestrian dead reckoning from phone sensors,
//! Wi-Fi time-of-flight ranging and Kalman fusion, after the ETH Zürich master thesis
//! "Smartphone app for Fused Indoor Localization" (2015).
//!
//! The core does no I/O and reads no clock: every update takes the sample's own time (s).
//! Replaying a recording therefore gives bit-identical output on every run and on every
//! platform (transcendental maths goes through `libm`, so native and wasm32 agree).
//!
//! Units are SI everywhere: metres, seconds, radians, m/s², rad/s, µT.
#![warn(missing_docs)]
// `!(x > 0.0)` is written on purpose throughout: it is true for NaN, so bad input fails
// the check instead of slipping through as `x <= 0.0` would.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod angle;
pub mod calibrate;
pub mod error;
pub mod evaluate;
pub mod filter;
pub mod pdr;
pub mod policy;
pub mod ranging;
pub mod replay;
pub mod sim;
pub mod site;
pub mod trace;
pub mod tracker;
#[cfg(target_arch = "wasm32")]
pub mod wasm;

pub use error::{CoreError, TraceError};
pub use site::Site;
pub use trace::{Event, EventKind};
