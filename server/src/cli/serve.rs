//! `tofu serve`: the REST server (DESIGN.md, "REST API"). Flags are parsed here; the server
//! itself lives in [`crate::serve`].

use clap::builder::BoolishValueParser;
use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use tofu_core::sim::Scenario;

/// `tofu serve [--demo] [--seed N] [--scenario NAME] [--addr 127.0.0.1:8080] [--db PATH] ...`
#[derive(Debug, Clone, Args)]
#[command(
    after_help = "Authentication: every client sends `Authorization: Bearer TOKEN` (or \
`?token=TOKEN`, for EventSource). The admin token is TOFU_ADMIN_TOKEN from the environment; \
when it is unset, one is generated and printed at start. Devices get theirs from \
POST /api/v1/devices, anchors from the admin's POST /api/v1/anchors. The API is described \
at /openapi.json; Prometheus metrics at /metrics."
)]
pub struct ServeArgs {
    /// Run the virtual testbed: the built-in site, simulated walkers and in-process virtual
    /// anchors that answer ranging cycles.
    #[arg(long, env = "TOFU_DEMO", value_parser = BoolishValueParser::new())]
    pub demo: bool,
    /// Seed of the demo walkers (same walk as `tofu simulate --seed N`).
    #[arg(long, env = "TOFU_SEED", default_value_t = 0)]
    pub seed: u64,
    /// Scenario of the demo walkers (same as `tofu simulate --scenario NAME`).
    #[arg(long, env = "TOFU_SCENARIO", default_value = "thesis-testbed")]
    pub scenario: Scenario,
    /// Listen address; a port of 0 picks a free one (printed at start).
    #[arg(long, env = "TOFU_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// SQLite database file (WAL mode); `:memory:` keeps everything in memory.
    #[arg(long, env = "TOFU_DB", default_value = "tofu.db")]
    pub db: String,
    /// Site file (JSON) [default: the scenario's built-in site, the thesis testbed].
    #[arg(long, env = "TOFU_SITE")]
    pub site: Option<PathBuf>,
    /// Directory of the web app, served at `/`.
    #[arg(long, env = "TOFU_WEB_DIR", default_value = "web")]
    pub web_dir: PathBuf,
    /// Ranging cycle length: how long a fix request waits for anchors at most, seconds.
    #[arg(long, env = "TOFU_CYCLE_S", default_value_t = 0.8)]
    pub cycle_s: f64,
    /// Only the admin may register devices.
    #[arg(long, env = "TOFU_CLOSED_REGISTRATION", value_parser = BoolishValueParser::new())]
    pub closed_registration: bool,
    /// Requests per second allowed per token (token bucket; burst twice this); 0 disables.
    #[arg(long, env = "TOFU_RATE_LIMIT", default_value_t = 100.0)]
    pub rate_limit: f64,
    /// Device registrations per minute allowed per client address (token bucket; bursts of
    /// `--registration-burst`); 0 disables. The admin is not limited.
    #[arg(long, env = "TOFU_REGISTRATION_RATE", default_value_t = 30.0)]
    pub registration_rate: f64,
    /// Registrations one client address may make at once before `--registration-rate`
    /// applies (a class of phones behind one NAT registering together).
    #[arg(long, env = "TOFU_REGISTRATION_BURST", default_value_t = 60)]
    pub registration_burst: u32,
    /// Most devices open registration may create: once the server holds this many (those in
    /// its database count), only the admin registers more. Bounds what registrations from
    /// many addresses can take (a database row and an in-memory token each); 0: no bound.
    #[arg(long, env = "TOFU_MAX_DEVICES", default_value_t = 100_000)]
    pub max_devices: usize,
    /// Behind a reverse proxy: take the client address from the last `X-Forwarded-For`
    /// entry (the one the proxy appended) instead of the connection's peer. Only set it when
    /// a proxy you run fronts the server: clients can write the header themselves.
    #[arg(long, env = "TOFU_TRUST_FORWARDED_FOR", value_parser = BoolishValueParser::new())]
    pub trust_forwarded_for: bool,
    /// Durability of a 2xx: `full` (WAL fsynced at every group commit: survives power loss)
    /// or `normal` (WAL written: survives a crash or SIGKILL of the server, not power loss).
    #[arg(long, env = "TOFU_SYNC", default_value = "full")]
    pub sync: crate::serve::store::Durability,
    /// Time a client has to send a request's headers, counted from when its connection is
    /// ready for the next request (so also how long a kept-alive connection may idle),
    /// seconds; a request in progress (a fix's cycle, a long-poll, a stream) is not timed.
    #[arg(long, env = "TOFU_HEADER_TIMEOUT_S", default_value_t = 10.0)]
    pub header_timeout_s: f64,
    /// Time a request's body may take to arrive in full, seconds (the answer is then 408).
    #[arg(long, env = "TOFU_BODY_TIMEOUT_S", default_value_t = 30.0)]
    pub body_timeout_s: f64,
    /// Open connections in all; at the bound the server stops accepting until one closes
    /// (the kernel queues new ones); 0: no bound.
    #[arg(long, env = "TOFU_MAX_CONNECTIONS", default_value_t = 10_000)]
    pub max_connections: usize,
    /// Open connections from one client address (an IPv6 /64); past it a new connection is
    /// closed at once; 0: no bound. Not applied with `--trust-forwarded-for` (every
    /// connection is then the proxy's).
    #[arg(long, env = "TOFU_MAX_CONNECTIONS_PER_ADDRESS", default_value_t = 1024)]
    pub max_connections_per_address: usize,
    /// Allow this origin cross-origin (CORS is closed by default); may be repeated.
    #[arg(long, env = "TOFU_CORS_ORIGIN")]
    pub cors_origin: Vec<String>,
}

/// Runs the server until Ctrl-C / SIGTERM.
pub fn run(args: ServeArgs) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(crate::serve::run(crate::serve::config::Config::from_args(
        &args,
    )?))
}
