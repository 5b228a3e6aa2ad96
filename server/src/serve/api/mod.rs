//! Handlers of the REST API (DESIGN.md, "REST API"), the error body `{error, field, index}`,
//! authentication and field validation helpers.

pub mod anchors;
pub mod demo;
pub mod devices;
pub mod fixes;
pub mod measurements;
pub mod site;
pub mod stream;

use axum::body::Bytes;
use axum::extract::{FromRequest, Request, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{json, Value};

use super::app::Shared;
use super::auth::{bearer, hash_token, Principal};

/// A 4xx/5xx answer: `{"error": "...", "field": "measurements[3].rate_mbps", "index": 3}`.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// What was wrong.
    pub error: String,
    /// The offending field (JSON path), if any.
    pub field: Option<String>,
    /// Index of the offending batch element, if any.
    pub index: Option<usize>,
    /// Seconds after which a retry may succeed (`Retry-After`), for a 429.
    pub retry_after_s: Option<u64>,
}

impl ApiError {
    /// An error without a field.
    pub fn new(status: StatusCode, error: impl Into<String>) -> Self {
        Self {
            status,
            error: error.into(),
            field: None,
            index: None,
            retry_after_s: None,
        }
    }
    /// 400 naming a field.
    pub fn field(field: impl Into<String>, error: impl Into<String>) -> Self {
        Self {
            status: StatusCode::BAD_REQUEST,
            error: error.into(),
            field: Some(field.into()),
            index: None,
            retry_after_s: None,
        }
    }
    /// 400 naming an element of a batch: field `{list}[{i}].{name}`.
    pub fn at(list: &str, i: usize, name: &str, error: impl Into<String>) -> Self {
        let field = if name.is_empty() {
            format!("{list}[{i}]")
        } else {
            format!("{list}[{i}].{name}")
        };
        Self {
            status: StatusCode::BAD_REQUEST,
            error: error.into(),
            field: Some(field),
            index: Some(i),
            retry_after_s: None,
        }
    }
    /// 401.
    pub fn unauthorized() -> Self {
        Self::new(StatusCode::UNAUTHORIZED, "missing or unknown bearer token")
    }
    /// 403.
    pub fn forbidden(what: &str) -> Self {
        Self::new(StatusCode::FORBIDDEN, format!("this token may not {what}"))
    }
    /// 404.
    pub fn not_found(what: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, what)
    }
    /// 500 from a store failure.
    pub fn store(e: impl std::fmt::Display) -> Self {
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("storage failed: {e}"),
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut resp = (
            self.status,
            Json(json!({"error": self.error, "field": self.field, "index": self.index})),
        )
            .into_response();
        if let Some(s) = self.retry_after_s {
            resp.headers_mut()
                .insert(axum::http::header::RETRY_AFTER, s.into());
        }
        resp
    }
}

/// Any other path under `/api/`: `404` with the usual error body (the static files'
/// fallback would answer other methods `405` with no body).
pub async fn no_such_endpoint(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no API endpoint {method} {}", uri.path()))
}

/// Result of a handler.
pub type ApiResult<T> = Result<T, ApiError>;

/// A JSON body as a `Value` (empty body = `{}`), with size, media type and syntax errors as
/// [`ApiError`]. A body that is not empty must be sent as `Content-Type: application/json`
/// (or a `+json` type): anything else, a form post included, gets `415`.
pub struct JsonBody(pub Value);

/// Whether a `Content-Type` value names JSON: `application/json` or `application/…+json`,
/// parameters (`; charset=utf-8`) allowed, case-insensitive.
pub fn is_json_media_type(value: &str) -> bool {
    let essence = value.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

impl FromRequest<Shared> for JsonBody {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &Shared) -> Result<Self, Self::Rejection> {
        let media_type = req
            .headers()
            .get(axum::http::header::CONTENT_TYPE)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
        // The whole body within `--body-timeout-s`: a client that trickles it would hold
        // its connection and task for as long as it liked.
        let timeout_s = state.config.body_timeout_s;
        let read = Bytes::from_request(req, state);
        let bytes = tokio::time::timeout(std::time::Duration::from_secs_f64(timeout_s), read)
            .await
            .map_err(|_| {
                ApiError::new(
                    StatusCode::REQUEST_TIMEOUT,
                    format!("the request body did not arrive within {timeout_s} s (--body-timeout-s)"),
                )
            })?
            .map_err(|e| {
                if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::new(StatusCode::PAYLOAD_TOO_LARGE, "request body exceeds 1 MiB")
                } else {
                    ApiError::new(StatusCode::BAD_REQUEST, format!("unreadable body: {e}"))
                }
            })?;
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Ok(JsonBody(json!({})));
        }
        match media_type {
            Some(m) if is_json_media_type(&m) => {}
            other => {
                let got = other.map_or("none".to_string(), |m| format!("`{m}`"));
                return Err(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    format!("the body must be sent as `Content-Type: application/json` (got {got})"),
                ));
            }
        }
        serde_json::from_slice(&bytes)
            .map(JsonBody)
            .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("invalid JSON: {e}")))
    }
}

/// Runs `work` to its end even when the request is dropped: hyper drops a handler's future
/// when its client hangs up, and a handler dropped between its store write (queued, so it
/// commits anyway) and the change to memory would leave the two disagreeing. A handler that
/// writes and then applies runs both in here (a spawned task), so either both happen or
/// neither.
pub async fn uncancelled<T: Send + 'static>(
    work: impl std::future::Future<Output = ApiResult<T>> + Send + 'static,
) -> ApiResult<T> {
    tokio::spawn(work).await.map_err(|e| {
        tracing::error!("a request's store-and-apply task failed: {e}");
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal error")
    })?
}

/// Resolves the bearer token (header, else `?token=`) and applies the rate limit.
pub fn authenticate(
    s: &Shared,
    headers: &HeaderMap,
    query_token: Option<&str>,
) -> ApiResult<Principal> {
    let token = bearer(headers, query_token).ok_or_else(ApiError::unauthorized)?;
    let p = s.tokens.lookup(&token).ok_or_else(ApiError::unauthorized)?;
    if p != Principal::Admin && !s.limiter.allow(&hash_token(&token), s.clock.now()) {
        let rate = s.config.rate_limit_per_s;
        let mut e = ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!(
                "rate limit exceeded for this token: at most {rate} requests a second after a \
                 burst of {} (--rate-limit)",
                (2.0 * rate).max(1.0)
            ),
        );
        // One request's worth refills in 1/rate s; Retry-After counts whole seconds, at most
        // an hour (a tiny --rate-limit would otherwise give an absurd number).
        e.retry_after_s = Some((1.0 / rate).ceil().clamp(1.0, 3600.0) as u64);
        return Err(e);
    }
    Ok(p)
}

/// A required finite number.
pub fn num(obj: &Value, name: &str, field: &dyn Fn(&str) -> ApiError) -> ApiResult<f64> {
    match obj.get(name) {
        None | Some(Value::Null) => Err(field(&format!("missing `{name}`"))),
        Some(v) => v
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| field(&format!("`{name}` must be a finite number"))),
    }
}

/// An optional finite number.
pub fn opt_num(
    obj: &Value,
    name: &str,
    field: &dyn Fn(&str) -> ApiError,
) -> ApiResult<Option<f64>> {
    match obj.get(name) {
        None | Some(Value::Null) => Ok(None),
        Some(_) => num(obj, name, field).map(Some),
    }
}

/// Earliest plausible Unix time on the wire (2000-01-01), s.
pub const T_MIN_UNIX: f64 = 946_684_800.0;
/// How far in the future a timestamp may be, s (clock skew).
pub const T_FUTURE_S: f64 = 300.0;

/// Element `i` of the batch `list` (a JSON object): its fields are read with errors that
/// name `list[i].field` (`{error, field, index}` on the wire).
pub struct Item<'a> {
    /// Name of the batch array, e.g. `measurements`.
    pub list: &'static str,
    /// Index in the batch.
    pub i: usize,
    /// The element.
    pub v: &'a Value,
}

impl Item<'_> {
    /// An error about field `name` of this element (`""`: the element itself).
    pub fn err(&self, name: &str, message: impl Into<String>) -> ApiError {
        ApiError::at(self.list, self.i, name, message)
    }

    /// A required finite number.
    pub fn num(&self, name: &str) -> ApiResult<f64> {
        num(self.v, name, &|m| self.err(name, m))
    }

    /// An optional finite number.
    pub fn opt_num(&self, name: &str) -> ApiResult<Option<f64>> {
        opt_num(self.v, name, &|m| self.err(name, m))
    }

    /// The element's `t`: a Unix time not in the far future of `now` (see [`check_time`]).
    pub fn time(&self, now: f64) -> ApiResult<f64> {
        let t = self.num("t")?;
        check_time(t, now).map_err(|m| self.err("t", m))?;
        Ok(t)
    }
}

/// Checks a Unix time: not before 2000, not more than [`T_FUTURE_S`] ahead of `now`.
pub fn check_time(t: f64, now: f64) -> Result<(), String> {
    if t < T_MIN_UNIX {
        return Err(format!(
            "`t` = {t} is not a Unix time in seconds (before 2000)"
        ));
    }
    if t > now + T_FUTURE_S {
        return Err(format!("`t` = {t} is {:.0} s in the future", t - now));
    }
    Ok(())
}

/// `GET /healthz`.
pub async fn healthz() -> impl IntoResponse {
    Json(json!({"status": "ok"}))
}

/// `GET /metrics` (Prometheus text).
pub async fn metrics(State(s): State<Shared>) -> impl IntoResponse {
    (
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4",
        )],
        s.metrics.render(),
    )
}

/// A device id in a path must be registered.
pub fn known_device(s: &Shared, id: &str) -> ApiResult<()> {
    if s.devices
        .read()
        .unwrap_or_else(|e| e.into_inner())
        .contains(id)
    {
        Ok(())
    } else {
        Err(ApiError::not_found(format!("unknown device `{id}`")))
    }
}
