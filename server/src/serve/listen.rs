//! Accepting connections: HTTP/1.1 through hyper, with the timeouts and bounds that
//! `axum::serve` lacks (it gives hyper no timer, so a client that never finishes its headers,
//! or idles on a kept-alive connection, held its connection and task forever).
//!
//! - `--header-timeout-s`: a request's headers must arrive within this time, counted from
//!   when the connection is ready for its next request, so it is also the keep-alive idle
//!   timeout (hyper's `header_read_timeout`, restarted before each request head). A request
//!   in progress (a fix's ranging cycle, a long-poll, the admin stream) is not timed by it.
//! - `--max-connections`: open connections in all; at the bound the server stops accepting
//!   (the kernel queues new connections) until one closes.
//! - `--max-connections-per-address`: open connections from one client address (an IPv6
//!   /64, as the registration limit keys them); past it a new connection is closed at once.
//!   Not applied with `--trust-forwarded-for`, where every connection is the proxy's.
//!
//! The request body's deadline (`--body-timeout-s`) is kept by `api::JsonBody`.

use std::collections::HashMap;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::Body;
use axum::extract::ConnectInfo;
use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::{watch, Semaphore};
use tower::ServiceExt;

/// Bounds and timeouts of the accept loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Time allowed for a request's headers, also the idle time of a kept-alive connection.
    pub header_timeout: Duration,
    /// Open connections in all (None: no bound).
    pub max_connections: Option<usize>,
    /// Open connections per client address (None: no bound).
    pub max_per_address: Option<usize>,
}

/// Open connections per client address; a slot frees itself when dropped.
#[derive(Debug, Default)]
struct PerAddress {
    open: Mutex<HashMap<String, usize>>,
}

struct AddressSlot {
    table: Arc<PerAddress>,
    key: String,
}

impl PerAddress {
    /// Takes a slot for `key`, None when it holds `max` already.
    fn take(table: &Arc<PerAddress>, key: String, max: usize) -> Option<AddressSlot> {
        let mut open = table.open.lock().unwrap_or_else(|e| e.into_inner());
        let n = open.entry(key.clone()).or_insert(0);
        if *n >= max {
            return None;
        }
        *n += 1;
        Some(AddressSlot {
            table: table.clone(),
            key,
        })
    }
}

impl Drop for AddressSlot {
    fn drop(&mut self) {
        let mut open = self.table.open.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(n) = open.get_mut(&self.key) {
            *n -= 1;
            if *n == 0 {
                open.remove(&self.key);
            }
        }
    }
}

/// A warning that may repeat thousands of times a second (a client that reconnects in a
/// loop): written at most once a second, with the number of times left unsaid.
#[derive(Default)]
struct Throttled {
    last: Option<std::time::Instant>,
    unsaid: u64,
}

impl Throttled {
    /// Calls `say(unsaid)` unless it was called less than a second ago.
    fn note(&mut self, say: impl FnOnce(u64)) {
        let now = std::time::Instant::now();
        if self
            .last
            .is_some_and(|t| now.duration_since(t) < Duration::from_secs(1))
        {
            self.unsaid += 1;
            return;
        }
        say(self.unsaid);
        self.last = Some(now);
        self.unsaid = 0;
    }
}

/// Serves `app` on `listener` until `stop` resolves; then stops accepting, lets each
/// connection finish its request in flight (graceful shutdown) and returns once all have
/// closed. The peer address reaches handlers as `ConnectInfo<SocketAddr>`.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: Limits,
    stop: impl Future<Output = ()>,
) {
    // Connections wait on `signal_tx.closed()`, which resolves once `signal_rx` is dropped;
    // each holds a `close_rx` clone, so `close_tx.closed()` resolves once all have ended.
    let (signal_tx, signal_rx) = watch::channel(());
    let (close_tx, close_rx) = watch::channel(());
    let total = limits.max_connections.map(|n| Arc::new(Semaphore::new(n)));
    let per_address = Arc::new(PerAddress::default());
    let (mut refused, mut accept_failed) = (Throttled::default(), Throttled::default());
    tokio::pin!(stop);
    loop {
        let permit = match &total {
            Some(sem) => tokio::select! {
                p = sem.clone().acquire_owned() => match p {
                    Ok(p) => Some(p),
                    Err(_) => break,
                },
                () = &mut stop => break,
            },
            None => None,
        };
        let (stream, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of file descriptors and the like: wait, as axum does, instead
                    // of spinning.
                    accept_failed.note(|more| {
                        tracing::warn!("accepting a connection failed: {e} (and {more} more times since the last such line)");
                    });
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut stop => break,
        };
        let slot = match limits.max_per_address {
            Some(max) => {
                let key = super::api::devices::client_key(peer.ip());
                match PerAddress::take(&per_address, key, max) {
                    Some(s) => Some(s),
                    None => {
                        // One line a second at most, however many are refused.
                        refused.note(|more| {
                            tracing::warn!(
                                "{peer}: too many open connections from its address \
                                 (--max-connections-per-address {max}); closed (and {more} \
                                 more connections refused so since the last such line)"
                            );
                        });
                        continue;
                    }
                }
            }
            None => None,
        };
        let _ = stream.set_nodelay(true);
        let service = app
            .clone()
            .map_request(move |mut req: axum::http::Request<Incoming>| {
                req.extensions_mut().insert(ConnectInfo(peer));
                req.map(Body::new)
            });
        let signal = signal_tx.clone();
        let close = close_rx.clone();
        let header_timeout = limits.header_timeout;
        tokio::spawn(async move {
            let _held = (permit, slot, close);
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                // A client that sends its request and then shuts its side of the socket
                // (`shutdown(SHUT_WR)`) still gets the answer.
                .half_close(true);
            let conn =
                builder.serve_connection(TokioIo::new(stream), TowerToHyperService::new(service));
            tokio::pin!(conn);
            let stopping = signal.closed();
            tokio::pin!(stopping);
            let mut shutting_down = false;
            loop {
                tokio::select! {
                    r = conn.as_mut() => {
                        if let Err(e) = r {
                            tracing::debug!("connection {peer}: {e}");
                        }
                        break;
                    }
                    () = &mut stopping, if !shutting_down => {
                        shutting_down = true;
                        conn.as_mut().graceful_shutdown();
                    }
                }
            }
        });
    }
    drop(listener);
    drop(signal_rx);
    drop(close_rx);
    close_tx.closed().await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn address_slots_are_bounded_and_freed() {
        let t = Arc::new(PerAddress::default());
        let a = PerAddress::take(&t, "1.2.3.4".into(), 2);
        let b = PerAddress::take(&t, "1.2.3.4".into(), 2);
        assert!(a.is_some() && b.is_some());
        assert!(PerAddress::take(&t, "1.2.3.4".into(), 2).is_none());
        assert!(PerAddress::take(&t, "5.6.7.8".into(), 2).is_some());
        drop(a);
        let c = PerAddress::take(&t, "1.2.3.4".into(), 2);
        assert!(c.is_some());
        drop((b, c));
        assert!(t.open.lock().unwrap().is_empty());
    }
}
