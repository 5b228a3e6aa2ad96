//! `tofu serve`: the REST server (DESIGN.md, "REST API").
//!
//! - [`app::app`] builds the router on an [`app::AppState`]; tests call it without a socket.
//! - [`store`]: the storage trait and the embedded SQLite store (WAL, migrations).
//! - [`ranging`]: on-demand ranging cycles; [`demo`]: the virtual testbed.
//! - [`auth`]: hashed bearer tokens and the per-token rate limit.

pub mod api;
pub mod app;
pub mod auth;
pub mod client;
pub mod clock;
pub mod config;
pub mod demo;
pub mod listen;
pub mod metrics;
pub mod openapi;
pub mod ranging;
pub mod store;

use std::io::Write;

use anyhow::{Context, Result};

/// File descriptors the server needs besides its connections: the database and its
/// journal, the web files being served, the listener, the runtime.
const RESERVED_FDS: u64 = 64;

/// Raises the open-file limit to its hard bound, and warns when `--max-connections` still
/// exceeds it: connections past the limit fail (and a web file read among them answers 500),
/// whatever the flag says.
fn open_file_headroom(max_connections: usize) {
    match rlimit::increase_nofile_limit(u64::MAX) {
        Ok(limit) => {
            let wanted = max_connections as u64 + RESERVED_FDS;
            if max_connections > 0 && wanted > limit {
                errln!(
                    "warning: the open-file limit is {limit}: about {} connections fit beside \
                     the server's own files, fewer than --max-connections {max_connections} \
                     allows; lower it, or raise the limit (ulimit -n)",
                    limit.saturating_sub(RESERVED_FDS)
                );
            }
        }
        Err(e) => errln!("warning: the open-file limit could not be read: {e}"),
    }
}

/// Starts the server and runs until Ctrl-C or SIGTERM. Prints `listening on http://ADDR`
/// (the resolved address) once it accepts connections.
pub async fn run(config: config::Config) -> Result<()> {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    if config.admin_token_generated {
        // Standard output may be a pipe whose reader has gone: the server serves on.
        let _ = writeln!(
            std::io::stdout(),
            "admin token (set TOFU_ADMIN_TOKEN to choose one): {}",
            config.admin_token
        );
    }
    let addr = config.addr;
    let web_dir = config.web_dir.clone();
    let state = app::AppState::new(config).map_err(|e| anyhow::anyhow!("database: {e}"))?;
    if !web_dir.is_dir() {
        errln!(
            "warning: web directory {} not found: / serves nothing",
            web_dir.display()
        );
    }
    open_file_headroom(state.config.max_connections);
    let stopping = state.clone();
    let store = state.store.clone();
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("binding {addr}"))?;
    let local = listener.local_addr()?;
    let _ = writeln!(std::io::stdout(), "listening on http://{local}");
    let _ = std::io::stdout().flush();
    let limits = listen::Limits {
        header_timeout: std::time::Duration::from_secs_f64(state.config.header_timeout_s),
        max_connections: (state.config.max_connections > 0).then_some(state.config.max_connections),
        // Behind a trusted proxy every connection is the proxy's.
        max_per_address: (state.config.max_connections_per_address > 0
            && !state.config.trust_forwarded_for)
            .then_some(state.config.max_connections_per_address),
    };
    let server = listen::serve(listener, app::app(state), limits, {
        let s = stopping.clone();
        async move {
            shutdown().await;
            // Streams end; requests in flight finish.
            let _ = s.stop.send(true);
        }
    });
    let grace = async {
        stopping.stopping().await;
        tokio::time::sleep(SHUTDOWN_GRACE).await;
    };
    tokio::select! {
        () = server => {}
        () = grace => errln!(
            "shutdown: connections still open after {} s, closing them",
            SHUTDOWN_GRACE.as_secs()
        ),
    }
    // Answered fixes are logged without waiting (api/fixes.rs): let every queued write land
    // before the process exits.
    store
        .write(store::WriteOp::Barrier)
        .await
        .map_err(|e| anyhow::anyhow!("database: {e}"))?
        .map_err(|e| anyhow::anyhow!("database: {e}"))?;
    Ok(())
}

/// How long a shutdown waits for requests in flight (a long-poll, a fix's ranging cycle).
pub const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_secs(10);

async fn shutdown() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
