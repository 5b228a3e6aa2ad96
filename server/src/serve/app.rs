//! The shared state and the router: `app(state)` serves everything without a socket, so
//! tests drive it with `tower::ServiceExt::oneshot`.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::atomic::AtomicUsize;
use std::sync::{Arc, Mutex, RwLock};
use std::time::Instant;

use axum::extract::{DefaultBodyLimit, MatchedPath, Request, State};
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{any, delete, get, post};
use axum::Router;
use tofu_core::replay::cycles::RangingConfig;
use tofu_core::site::{Anchor, Site};
use tokio::sync::{broadcast, watch};

use super::api;
use super::auth::{hash_token, Principal, RateLimiter, TokenTable};
use super::clock::{Clock, SystemClock};
use super::config::Config;
use super::demo::Demo;
use super::metrics::Metrics;
use super::ranging::Cycles;
use super::store::{SqliteStore, Store};

/// Largest request body, bytes (1 MiB).
pub const BODY_LIMIT_BYTES: usize = 1 << 20;

/// Messages the admin stream's feed holds for its slowest reader; one further behind skips
/// the oldest and is told so (`api::stream`).
pub const FEED_CAPACITY: usize = 4096;

/// A device's latest position on the admin stream (see `api::devices::publish`).
#[derive(Debug, Clone)]
pub struct Latest {
    /// Its time as stamped (the phone's clock for a report, the server's for a fix), Unix s.
    pub t_stamped_s: f64,
    /// Its time on the server's clock, Unix s: a fix's as stamped, a report's stamp plus how
    /// far the device's clock runs behind (`api::devices::ReportClock`), at most its arrival.
    pub t_kept_s: f64,
    /// A server fix (else a phone's report).
    pub from_fix: bool,
    /// The stream message (JSON).
    pub json: String,
}

/// Everything the handlers share.
pub struct AppState {
    /// Configuration.
    pub config: Config,
    /// Site (anchors may be added by the admin).
    pub site: RwLock<Site>,
    /// The JSON the site was last given as (site file or `PUT /api/v1/site`), for the
    /// fields Tofu does not know (`crate::site_fields`).
    pub site_given: RwLock<serde_json::Value>,
    /// Storage.
    pub store: Arc<dyn Store>,
    /// Token hashes.
    pub tokens: TokenTable,
    /// Registered devices.
    pub devices: RwLock<HashSet<String>>,
    /// Devices forgotten lately (`DELETE /api/v1/devices/{id}`): anchors may still upload
    /// echoes for them, which are then skipped instead of refusing the whole batch.
    pub forgotten: ForgottenDevices,
    /// Registered anchors.
    pub anchors: RwLock<HashSet<String>>,
    /// Per-token rate limit.
    pub limiter: RateLimiter,
    /// Device registrations per client address.
    pub registrations: RateLimiter,
    /// Open registrations between their `--max-devices` check and their insert into
    /// `devices`: they count against the bound, so concurrent ones cannot overshoot it.
    pub registering: AtomicUsize,
    /// Ranging cycles.
    pub cycles: Cycles,
    /// Virtual testbed (with `--demo`).
    pub demo: Option<Demo>,
    /// Clock.
    pub clock: Arc<dyn Clock>,
    /// Metrics.
    pub metrics: Metrics,
    /// Ranging pipeline settings.
    pub ranging: RangingConfig,
    /// Last fix per device (the solver's initial guess).
    pub last_fix: Mutex<HashMap<String, (f64, f64)>>,
    /// Latest position per device, for new stream subscribers.
    pub latest: Mutex<HashMap<String, Latest>>,
    /// What each device's report arrivals tell of its clock (locked under `latest`).
    pub report_clocks: Mutex<HashMap<String, api::devices::ReportClock>>,
    /// Position updates for the admin stream (JSON).
    pub feed: broadcast::Sender<String>,
    /// Set once the server is shutting down: open streams end.
    pub stop: watch::Sender<bool>,
    /// Admin edits of the site and its anchors (`POST /api/v1/anchors`, `PUT /api/v1/site`)
    /// take turns: each holds it from before its write is queued until its change is in
    /// memory, so memory changes in the order the writes commit and ends as the database.
    pub site_edits: tokio::sync::Mutex<()>,
    /// KiB of request bodies that may be read at once ([`api::BODY_BUDGET_MIB`]).
    pub body_budget: tokio::sync::Semaphore,
}

/// A shared state handle.
pub type Shared = Arc<AppState>;

impl AppState {
    /// Opens the store named in the config and loads registrations.
    pub fn new(config: Config) -> Result<Shared, String> {
        let store: Arc<dyn Store> = Arc::new(SqliteStore::open_with(&config.db, config.sync)?);
        Self::with_store(config, store, Arc::new(SystemClock))
    }

    /// State on a given store and clock (tests use a manual clock).
    pub fn with_store(
        config: Config,
        store: Arc<dyn Store>,
        clock: Arc<dyn Clock>,
    ) -> Result<Shared, String> {
        let tokens = TokenTable::default();
        tokens.insert(hash_token(&config.admin_token), Principal::Admin);
        let mut site = config.site.clone();
        let mut site_given = config.site_given.clone();
        if let Some((json, t)) = store.site()? {
            site_given = serde_json::from_str(&json).unwrap_or_default();
            site = serde_json::from_str::<Site>(&json)
                .map_err(|e| e.to_string())
                .and_then(|s| s.validate().map(|()| s).map_err(|e| e.to_string()))
                .map_err(|e| {
                    format!("the site stored by PUT /api/v1/site at {t} is invalid: {e}")
                })?;
            tracing::warn!(
                "site: using the one stored by PUT /api/v1/site at {t}, not the configured one"
            );
        }
        let mut devices = HashSet::new();
        for d in store.devices()? {
            tokens.insert(d.token_hash, Principal::Device(d.id.clone()));
            devices.insert(d.id);
        }
        let mut anchors = HashSet::new();
        for a in store.anchors()? {
            tokens.insert(a.token_hash, Principal::Anchor(a.id.clone()));
            if let Some((x, y, z)) = a.xyz {
                set_anchor(&mut site, &a.id, x, y, z);
            }
            anchors.insert(a.id);
        }
        let demo = config.demo.then(|| Demo::new(config.seed, config.scenario));
        let (feed, _) = broadcast::channel(FEED_CAPACITY);
        Ok(Arc::new(Self {
            limiter: RateLimiter::new(config.rate_limit_per_s),
            registrations: RateLimiter::with_burst(
                config.registration_per_min / 60.0,
                f64::from(config.registration_burst),
            ),
            registering: AtomicUsize::new(0),
            forgotten: ForgottenDevices::default(),
            cycles: Cycles::new(store.max_cycle()?),
            site: RwLock::new(site),
            site_given: RwLock::new(site_given),
            store,
            tokens,
            devices: RwLock::new(devices),
            anchors: RwLock::new(anchors),
            demo,
            clock,
            metrics: Metrics::default(),
            ranging: RangingConfig::default(),
            last_fix: Mutex::new(HashMap::new()),
            latest: Mutex::new(HashMap::new()),
            report_clocks: Mutex::new(HashMap::new()),
            feed,
            stop: watch::channel(false).0,
            site_edits: tokio::sync::Mutex::new(()),
            body_budget: tokio::sync::Semaphore::new(api::BODY_BUDGET_MIB as usize * 1024),
            config,
        }))
    }

    /// Resolves once the server is shutting down ([`Self::stop`]); streams end on it, so
    /// that a graceful shutdown does not wait on them.
    pub fn stopping(&self) -> impl std::future::Future<Output = ()> + Send + 'static {
        let mut rx = self.stop.subscribe();
        async move {
            let _ = rx.wait_for(|stopping| *stopping).await;
        }
    }

    /// A snapshot of the site.
    pub fn site(&self) -> Site {
        self.site.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The site as served: [`Self::site`] with the fields of the JSON it was given that
    /// Tofu does not know.
    pub fn site_json(&self) -> serde_json::Value {
        let computed = serde_json::to_value(self.site()).unwrap_or_default();
        let given = self.site_given.read().unwrap_or_else(|e| e.into_inner());
        crate::site_fields::keep_unknown_fields(&given, computed)
    }
}

/// Adds or moves an anchor of the site.
pub fn set_anchor(site: &mut Site, id: &str, x: f64, y: f64, z: f64) {
    match site.anchors.iter_mut().find(|a| a.id == id) {
        Some(a) => {
            a.x = x;
            a.y = y;
            a.z = z;
        }
        None => site.anchors.push(Anchor {
            id: id.to_string(),
            x,
            y,
            z,
            bias_m: None,
            bias_by_device_m: Default::default(),
        }),
    }
}

async fn track_metrics(State(s): State<Shared>, req: Request, next: Next) -> Response {
    let t0 = Instant::now();
    let method = req.method().to_string();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "static".to_string(), |m| m.as_str().to_string());
    let resp = next.run(req).await;
    s.metrics.request(
        &method,
        &route,
        resp.status().as_u16(),
        t0.elapsed().as_secs_f64(),
    );
    resp
}

/// The router of the whole server.
pub fn app(state: Shared) -> Router {
    let api = Router::new()
        .route(
            "/api/v1/site",
            get(api::site::get_site).put(api::site::put_site),
        )
        .route("/api/v1/devices", post(api::devices::register))
        .route("/api/v1/devices/{id}", delete(api::devices::forget))
        .route("/api/v1/anchors", post(api::anchors::register))
        .route(
            "/api/v1/anchors/{id}/ranging-requests",
            get(api::anchors::ranging_requests),
        )
        .route("/api/v1/measurements", post(api::measurements::upload))
        .route("/api/v1/devices/{id}/fixes", post(api::fixes::request_fix))
        .route(
            "/api/v1/devices/{id}/positions",
            post(api::devices::positions),
        )
        .route("/api/v1/devices/{id}/motion", post(api::devices::motion))
        .route("/api/v1/devices/{id}/track", get(api::devices::track))
        .route("/api/v1/stream", get(api::stream::stream))
        .route("/api/v1/demo/walk", get(api::demo::walk))
        .route("/healthz", get(api::healthz))
        .route("/metrics", get(api::metrics))
        .route("/openapi.json", get(super::openapi::openapi_json))
        .route("/api/{*rest}", any(api::no_such_endpoint))
        // A known path with another method: 405 with the usual error body (axum's has none).
        .method_not_allowed_fallback(api::method_not_allowed);
    let static_files = tower_http::services::ServeDir::new(&state.config.web_dir);
    let mut r = Router::new()
        .merge(api)
        .route_layer(middleware::from_fn_with_state(state.clone(), track_metrics))
        .fallback_service(static_files)
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES));
    if !state.config.cors_origins.is_empty() {
        use axum::http::{header, HeaderValue, Method};
        let origins: Vec<HeaderValue> = state
            .config
            .cors_origins
            .iter()
            .filter_map(|o| HeaderValue::from_str(o).ok())
            .collect();
        r = r.layer(
            tower_http::cors::CorsLayer::new()
                .allow_origin(origins)
                .allow_methods([Method::GET, Method::POST, Method::PUT, Method::DELETE])
                .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE])
                // The web app sets its clock by Date (a phone clock minutes off loses its
                // position reports otherwise) and backs off by Retry-After.
                .expose_headers([header::DATE, header::RETRY_AFTER]),
        );
    }
    r.with_state(state)
}

/// How many forgotten device ids are kept; the oldest go first.
const FORGOTTEN_KEPT: usize = 10_000;

/// The ids of the last `FORGOTTEN_KEPT` devices forgotten (in memory: after a restart no
/// anchor holds a ranging request for them any more).
#[derive(Default)]
pub struct ForgottenDevices {
    ids: Mutex<(HashSet<String>, VecDeque<String>)>,
}

impl ForgottenDevices {
    /// Remembers that `id` was forgotten.
    pub fn remember(&self, id: &str) {
        let mut g = self.ids.lock().unwrap_or_else(|e| e.into_inner());
        let (set, order) = &mut *g;
        if set.insert(id.to_string()) {
            order.push_back(id.to_string());
            if order.len() > FORGOTTEN_KEPT {
                if let Some(old) = order.pop_front() {
                    set.remove(&old);
                }
            }
        }
    }

    /// True when `id` was forgotten lately.
    pub fn contains(&self, id: &str) -> bool {
        let g = self.ids.lock().unwrap_or_else(|e| e.into_inner());
        g.0.contains(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The forgotten ids are bounded: past `FORGOTTEN_KEPT` the oldest go first, and
    /// remembering an id twice keeps one entry.
    #[test]
    fn forgotten_devices_keep_the_latest_ids() {
        let f = ForgottenDevices::default();
        f.remember("d-0");
        f.remember("d-0");
        for i in 1..=FORGOTTEN_KEPT {
            f.remember(&format!("d-{i}"));
        }
        assert!(!f.contains("d-0"), "the oldest is dropped");
        assert!(f.contains("d-1") && f.contains(&format!("d-{FORGOTTEN_KEPT}")));
        let g = f.ids.lock().unwrap();
        assert_eq!((g.0.len(), g.1.len()), (FORGOTTEN_KEPT, FORGOTTEN_KEPT));
    }
}
