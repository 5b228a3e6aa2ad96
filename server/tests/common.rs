//! Helpers shared by the server tests (each test file includes this as a module).
#![allow(dead_code)]

use std::sync::Arc;

use axum::body::Body;
use axum::http::{HeaderMap, Request, StatusCode};
use axum::Router;
use serde_json::Value;
use tofu::serve::app::{app, AppState, Shared};
use tofu::serve::clock::{Clock, ManualClock, SystemClock};
use tofu::serve::config::Config;
use tofu::serve::store::{
    AnchorRow, DeviceRow, EchoRow, SqliteStore, Store, StoreError, Track, WriteOp, Written,
};
use tokio::sync::oneshot;
use tower::ServiceExt;

pub const ADMIN: &str = "test-admin-token";
/// Start of the manual clock, Unix s (2025-12-13).
pub const T0: f64 = 1_765_621_234.0;

pub struct TestServer {
    pub state: Shared,
    pub app: Router,
    pub clock: Option<Arc<ManualClock>>,
}

/// A server on an in-memory store; a manual clock unless `real_clock`.
pub fn server_with(cfg: Config, real_clock: bool) -> TestServer {
    server_on(cfg, real_clock, ":memory:")
}

/// A server on the SQLite database `db` (a file, or `:memory:`).
pub fn server_on(cfg: Config, real_clock: bool, db: &str) -> TestServer {
    let store = Arc::new(SqliteStore::open(db).unwrap());
    let (clock, manual): (Arc<dyn Clock>, _) = if real_clock {
        (Arc::new(SystemClock), None)
    } else {
        let c = Arc::new(ManualClock::new(T0));
        (c.clone() as Arc<dyn Clock>, Some(c))
    };
    let state = AppState::with_store(cfg, store, clock).unwrap();
    TestServer {
        app: app(state.clone()),
        state,
        clock: manual,
    }
}

/// A SQLite store whose write acknowledgements come late: each write commits at once (in
/// queue order, as the real one does), and its acknowledgement is held back by the next
/// delay queued with [`SlowStore::delay_next`] (none: at once). It stands for a busy writer
/// thread, so tests can drop or interleave requests while their writes are in flight.
pub struct SlowStore {
    inner: SqliteStore,
    delays_ms: std::sync::Mutex<std::collections::VecDeque<u64>>,
}

impl SlowStore {
    /// The next write's acknowledgement comes `ms` after its commit.
    pub fn delay_next(&self, ms: u64) {
        self.delays_ms.lock().unwrap().push_back(ms);
    }
}

impl Store for SlowStore {
    fn write(&self, op: WriteOp) -> oneshot::Receiver<Result<Written, StoreError>> {
        let committed = self.inner.write(op);
        let Some(ms) = self.delays_ms.lock().unwrap().pop_front() else {
            return committed;
        };
        let (tx, rx) = oneshot::channel();
        std::thread::spawn(move || {
            let r = committed
                .blocking_recv()
                .unwrap_or_else(|e| Err(e.to_string()));
            std::thread::sleep(std::time::Duration::from_millis(ms));
            let _ = tx.send(r);
        });
        rx
    }
    fn devices(&self) -> Result<Vec<DeviceRow>, StoreError> {
        self.inner.devices()
    }
    fn anchors(&self) -> Result<Vec<AnchorRow>, StoreError> {
        self.inner.anchors()
    }
    fn track(&self, device: &str, since_t: f64, limit: usize) -> Result<Track, StoreError> {
        self.inner.track(device, since_t, limit)
    }
    fn echoes(&self, anchor: Option<&str>) -> Result<Vec<EchoRow>, StoreError> {
        self.inner.echoes(anchor)
    }
    fn max_cycle(&self) -> Result<u64, StoreError> {
        self.inner.max_cycle()
    }
    fn site(&self) -> Result<Option<(String, f64)>, StoreError> {
        self.inner.site()
    }
}

/// A server (manual clock) on an in-memory [`SlowStore`].
pub fn server_slow(cfg: Config) -> (TestServer, Arc<SlowStore>) {
    let store = Arc::new(SlowStore {
        inner: SqliteStore::open(":memory:").unwrap(),
        delays_ms: Default::default(),
    });
    let clock = Arc::new(ManualClock::new(T0));
    let state = AppState::with_store(cfg, store.clone(), clock.clone()).unwrap();
    let s = TestServer {
        app: app(state.clone()),
        state,
        clock: Some(clock),
    };
    (s, store)
}

/// Sends a request and drops it after `ms` (a client hanging up mid-request); panics if it
/// was answered by then.
pub async fn call_and_hang_up(
    app: &Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: Option<Value>,
    ms: u64,
) {
    let r = tokio::time::timeout(
        std::time::Duration::from_millis(ms),
        call(app, method, uri, token, body),
    )
    .await;
    assert!(r.is_err(), "answered before the hang-up");
}

pub fn server(demo: bool) -> TestServer {
    server_with(Config::for_tests(demo, ADMIN), false)
}

pub struct Resp {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub body: Value,
    pub text: String,
}

pub async fn call_raw(
    app: &Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: Body,
) -> Resp {
    call_typed(app, method, uri, token, Some("application/json"), body).await
}

/// A request with the given `Content-Type` (None: no such header).
pub async fn call_typed(
    app: &Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    content_type: Option<&str>,
    body: Body,
) -> Resp {
    let mut b = Request::builder().method(method).uri(uri);
    if let Some(c) = content_type {
        b = b.header("content-type", c);
    }
    if let Some(t) = token {
        b = b.header("authorization", format!("Bearer {t}"));
    }
    let resp = app.clone().oneshot(b.body(body).unwrap()).await.unwrap();
    let status = resp.status();
    let headers = resp.headers().clone();
    let bytes = axum::body::to_bytes(resp.into_body(), 64 << 20)
        .await
        .unwrap();
    let text = String::from_utf8_lossy(&bytes).into_owned();
    Resp {
        status,
        headers,
        body: serde_json::from_str(&text).unwrap_or(Value::Null),
        text,
    }
}

pub async fn call(
    app: &Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: Option<Value>,
) -> Resp {
    let b = body.map_or_else(Body::empty, |v| Body::from(v.to_string()));
    call_raw(app, method, uri, token, b).await
}

/// Registers a device: (id, token).
pub async fn device(app: &Router) -> (String, String) {
    let r = call(app, "POST", "/api/v1/devices", None, None).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    (
        r.body["id"].as_str().unwrap().to_string(),
        r.body["token"].as_str().unwrap().to_string(),
    )
}

/// Registers a site anchor: its token.
pub async fn anchor(app: &Router, id: &str) -> String {
    let r = call(
        app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(serde_json::json!({"id": id})),
    )
    .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    r.body["token"].as_str().unwrap().to_string()
}

impl Resp {
    /// Asserts a 4xx error body naming `field` and `index`.
    pub fn assert_error(&self, status: u16, field: Option<&str>, index: Option<u64>) {
        assert_eq!(self.status.as_u16(), status, "{}", self.text);
        assert!(
            self.body["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{}",
            self.text
        );
        assert_eq!(self.body["field"].as_str(), field, "{}", self.text);
        assert_eq!(self.body["index"].as_u64(), index, "{}", self.text);
    }
}
