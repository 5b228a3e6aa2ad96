//! Resolved server configuration (from `tofu serve` flags and `TOFU_*` environment).

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use tofu_core::sim::{Scenario, SimOptions, Walker};
use tofu_core::site::Site;

use crate::cli::serve::ServeArgs;

/// Shortest `--header-timeout-s` / `--body-timeout-s`, s.
pub const MIN_TIMEOUT_S: f64 = 0.1;
/// Longest `--header-timeout-s` / `--body-timeout-s`, s (an hour).
pub const MAX_TIMEOUT_S: f64 = 3600.0;

/// Everything the server needs to start.
#[derive(Debug, Clone)]
pub struct Config {
    /// Listen address.
    pub addr: SocketAddr,
    /// SQLite path or `:memory:`.
    pub db: String,
    /// The site served and used for fixes.
    pub site: Site,
    /// The site file's JSON as given (`Null` for the built-in site): its fields Tofu does
    /// not know are served back (`crate::site_fields`).
    pub site_given: serde_json::Value,
    /// Web app directory.
    pub web_dir: PathBuf,
    /// Ranging cycle length, s.
    pub cycle_s: f64,
    /// Virtual testbed on.
    pub demo: bool,
    /// Demo walker seed.
    pub seed: u64,
    /// SQLite durability.
    pub sync: crate::serve::store::Durability,
    /// Demo scenario.
    pub scenario: Scenario,
    /// Only the admin registers devices.
    pub closed_registration: bool,
    /// Admin bearer token (plain; only its hash is kept in memory after start).
    pub admin_token: String,
    /// True when the admin token was generated (then it is printed).
    pub admin_token_generated: bool,
    /// Requests/s per token (0: off).
    pub rate_limit_per_s: f64,
    /// Device registrations per minute per client address (0: off).
    pub registration_per_min: f64,
    /// Registrations a client address may make at once.
    pub registration_burst: u32,
    /// Devices open registration may create in all (0: no bound).
    pub max_devices: usize,
    /// Client address from the last `X-Forwarded-For` entry.
    pub trust_forwarded_for: bool,
    /// Allowed CORS origins (empty: closed).
    pub cors_origins: Vec<String>,
    /// Time a request's headers may take, and a kept-alive connection may idle, s.
    pub header_timeout_s: f64,
    /// Time a request's body may take to arrive, s.
    pub body_timeout_s: f64,
    /// Open connections in all (0: no bound).
    pub max_connections: usize,
    /// Open connections per client address (0: no bound).
    pub max_connections_per_address: usize,
}

/// Whether `o` is a web origin as browsers send it: `http(s)://host[:port]`, no path.
fn is_origin(o: &str) -> bool {
    let Some(rest) = o
        .strip_prefix("https://")
        .or_else(|| o.strip_prefix("http://"))
    else {
        return false;
    };
    !rest.is_empty()
        && !rest.contains(['/', '?', '#', ' ', '@'])
        && axum::http::HeaderValue::from_str(o).is_ok()
}

impl Config {
    /// Resolves flags: reads the site file, takes or generates the admin token.
    pub fn from_args(a: &ServeArgs) -> Result<Self> {
        if !(a.cycle_s.is_finite() && (0.05..=10.0).contains(&a.cycle_s)) {
            bail!("--cycle-s must be within 0.05..10 s, got {}", a.cycle_s);
        }
        if !(a.rate_limit.is_finite() && a.rate_limit >= 0.0) {
            bail!("--rate-limit must be ≥ 0 requests/s, got {}", a.rate_limit);
        }
        if !(a.registration_rate.is_finite() && a.registration_rate >= 0.0) {
            bail!(
                "--registration-rate must be ≥ 0 registrations/min, got {}",
                a.registration_rate
            );
        }
        for (flag, v) in [
            ("--header-timeout-s", a.header_timeout_s),
            ("--body-timeout-s", a.body_timeout_s),
        ] {
            if !(v.is_finite() && (MIN_TIMEOUT_S..=MAX_TIMEOUT_S).contains(&v)) {
                bail!("{flag} must be within {MIN_TIMEOUT_S}..{MAX_TIMEOUT_S} s, got {v}");
            }
        }
        for o in &a.cors_origin {
            if !is_origin(o) {
                bail!(
                    "--cors-origin `{o}` is not an origin: give a scheme and host (and port), \
                     like https://app.example.org or http://localhost:5173, with no path"
                );
            }
        }
        if a.registration_burst == 0 {
            bail!("--registration-burst must be ≥ 1 (--registration-rate 0 turns the limit off)");
        }
        let (site, site_given) = match &a.site {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading site file {}", p.display()))?;
                let site =
                    Site::from_json(&text).with_context(|| format!("site file {}", p.display()))?;
                (
                    site,
                    crate::site_fields::given_json(&text).unwrap_or_default(),
                )
            }
            None => (builtin_site(a.seed, a.scenario), serde_json::Value::Null),
        };
        let (admin_token, generated) = match std::env::var("TOFU_ADMIN_TOKEN") {
            Ok(t) if !t.trim().is_empty() => (t.trim().to_string(), false),
            _ => (crate::serve::auth::new_token("admin"), true),
        };
        Ok(Self {
            addr: a.addr,
            db: a.db.clone(),
            site,
            site_given,
            web_dir: a.web_dir.clone(),
            cycle_s: a.cycle_s,
            demo: a.demo,
            seed: a.seed,
            scenario: a.scenario,
            sync: a.sync,
            closed_registration: a.closed_registration,
            admin_token,
            admin_token_generated: generated,
            rate_limit_per_s: a.rate_limit,
            registration_per_min: a.registration_rate,
            registration_burst: a.registration_burst,
            max_devices: a.max_devices,
            trust_forwarded_for: a.trust_forwarded_for,
            cors_origins: a.cors_origin.clone(),
            header_timeout_s: a.header_timeout_s,
            body_timeout_s: a.body_timeout_s,
            max_connections: a.max_connections,
            max_connections_per_address: a.max_connections_per_address,
        })
    }

    /// A configuration for tests: in-memory store, given admin token, demo on or off.
    pub fn for_tests(demo: bool, admin_token: &str) -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            db: ":memory:".into(),
            site: builtin_site(0, Scenario::ThesisTestbed),
            site_given: serde_json::Value::Null,
            web_dir: PathBuf::from("web"),
            cycle_s: 0.8,
            demo,
            seed: 0,
            scenario: Scenario::ThesisTestbed,
            sync: Default::default(),
            closed_registration: false,
            admin_token: admin_token.into(),
            admin_token_generated: false,
            rate_limit_per_s: 0.0,
            registration_per_min: 0.0,
            registration_burst: 60,
            max_devices: 0,
            trust_forwarded_for: false,
            cors_origins: Vec::new(),
            header_timeout_s: 10.0,
            body_timeout_s: 30.0,
            max_connections: 0,
            max_connections_per_address: 0,
        }
    }
}

/// The scenario's site (the thesis testbed for the testbed scenarios), exactly what
/// `tofu simulate --site-out` writes for that seed.
pub fn builtin_site(seed: u64, scenario: Scenario) -> Site {
    Walker::new(seed, scenario, &SimOptions::default())
        .site()
        .clone()
}
