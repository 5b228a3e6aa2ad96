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

use super::app::{Shared, BODY_LIMIT_BYTES};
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
    /// 401 for a request without a token.
    pub fn unauthorized() -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            "missing bearer token: send `Authorization: Bearer TOKEN` (or `?token=TOKEN`)",
        )
    }
    /// 401 for a token that is not a known one (also an `Authorization` header that is not
    /// `Bearer …`), saying what to do: register again without it, or, with
    /// `--closed-registration`, ask the server's operator. The same text whatever the path
    /// names, so that it tells nothing of which devices exist.
    pub fn unknown_token(closed_registration: bool) -> Self {
        let remedy = if closed_registration {
            "registration is closed (--closed-registration): ask the server's operator to \
             register this device (or anchor) with the admin token"
        } else {
            "a device registers again with POST /api/v1/devices, sent without this token; an \
             anchor's token comes from the admin (POST /api/v1/anchors)"
        };
        Self::new(
            StatusCode::UNAUTHORIZED,
            format!(
                "this bearer token is not known to this server (forgotten, or the server's \
                 database was replaced): {remedy}"
            ),
        )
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

/// Longest error text answered, characters: an error that quotes a 100 KB id or a 300-digit
/// number is cut, and says by how much.
const MAX_ERROR_CHARS: usize = 300;

/// `text`, cut after [`MAX_ERROR_CHARS`] characters.
fn shortened(text: String) -> String {
    match text.char_indices().nth(MAX_ERROR_CHARS) {
        Some((cut, _)) => {
            let more = text[cut..].chars().count();
            format!("{}… ({more} characters more)", &text[..cut])
        }
        None => text,
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let field = self.field.filter(|f| !f.is_empty()).map(shortened);
        let mut resp = (
            self.status,
            Json(json!({"error": shortened(self.error), "field": field, "index": self.index})),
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

/// A known endpoint asked with a method it does not take: `405` with the usual error body.
pub async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        format!("{} does not take {method}", uri.path()),
    )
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
    let essence = value
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

impl FromRequest<Shared> for JsonBody {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &Shared) -> Result<Self, Self::Rejection> {
        use axum::http::header::{AUTHORIZATION, CONTENT_LENGTH, CONTENT_TYPE, TRANSFER_ENCODING};
        let headers = req.headers();
        let media_type = headers
            .get(CONTENT_TYPE)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
        // What the headers alone tell is answered before a byte of the body is read (nor is
        // `100 Continue` sent): an unknown token, a body that is not JSON, or one declared
        // over the limit.
        if headers.contains_key(AUTHORIZATION)
            && bearer(headers, None).is_none_or(|t| state.tokens.lookup(&t).is_none())
        {
            return Err(ApiError::unknown_token(state.config.closed_registration));
        }
        let declared = headers
            .get(CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<u64>().ok());
        let has_body = declared.map_or(headers.contains_key(TRANSFER_ENCODING), |n| n > 0);
        if has_body && !media_type.as_deref().is_some_and(is_json_media_type) {
            return Err(not_json(media_type));
        }
        if declared.is_some_and(|n| n > BODY_LIMIT_BYTES as u64) {
            return Err(too_large());
        }
        // Bodies in flight share a memory budget: without it, clients that each send most of
        // a 1 MiB body and then stall would hold a MiB each for `--body-timeout-s`.
        let want_kib = declared.map_or(BODY_LIMIT_BYTES as u64, |n| n.min(BODY_LIMIT_BYTES as u64));
        let want_kib = u32::try_from(want_kib.div_ceil(1024)).unwrap_or(u32::MAX);
        let _budget = state.body_budget.try_acquire_many(want_kib).map_err(|_| {
            let mut e = ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                format!("the server is reading {BODY_BUDGET_MIB} MiB of request bodies already: retry in a second"),
            );
            e.retry_after_s = Some(1);
            e
        })?;
        // The whole body within `--body-timeout-s`: a client that trickles it would hold
        // its connection and task for as long as it liked.
        let timeout_s = state.config.body_timeout_s;
        let read = Bytes::from_request(req, state);
        let bytes = tokio::time::timeout(std::time::Duration::from_secs_f64(timeout_s), read)
            .await
            .map_err(|_| {
                ApiError::new(
                    StatusCode::REQUEST_TIMEOUT,
                    format!(
                        "the request body did not arrive within {timeout_s} s (--body-timeout-s)"
                    ),
                )
            })?
            .map_err(|e| {
                if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    too_large()
                } else {
                    ApiError::new(StatusCode::BAD_REQUEST, format!("unreadable body: {e}"))
                }
            })?;
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Ok(JsonBody(json!({})));
        }
        if !media_type.as_deref().is_some_and(is_json_media_type) {
            return Err(not_json(media_type));
        }
        let v: Value = serde_json::from_slice(&bytes)
            .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("invalid JSON: {e}")))?;
        // Every endpoint takes an object (an array's items go under a key: `measurements`,
        // `positions`).
        if !v.is_object() {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "the body must be a JSON object ({...}), not an array or a bare value",
            ));
        }
        Ok(JsonBody(v))
    }
}

/// Request bodies being read at once may hold this much memory, MiB, all requests together.
pub const BODY_BUDGET_MIB: u32 = 64;

/// `415` for a body sent as `media_type` (None: no `Content-Type`).
fn not_json(media_type: Option<String>) -> ApiError {
    let got = media_type.map_or("none".to_string(), |m| format!("`{m}`"));
    ApiError::new(
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        format!("the body must be sent as `Content-Type: application/json` (got {got})"),
    )
}

/// `413` for a body over [`BODY_LIMIT_BYTES`].
fn too_large() -> ApiError {
    ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "request body exceeds 1 MiB: send the items in smaller batches",
    )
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
    let token = bearer(headers, query_token).ok_or_else(|| {
        if headers.contains_key(axum::http::header::AUTHORIZATION) {
            // An `Authorization` that is not `Bearer …` (an empty one included).
            ApiError::unknown_token(s.config.closed_registration)
        } else {
            ApiError::unauthorized()
        }
    })?;
    let p = s
        .tokens
        .lookup(&token)
        .ok_or_else(|| ApiError::unknown_token(s.config.closed_registration))?;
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

/// Checks a Unix time: not before 2000, not more than [`T_FUTURE_S`] ahead of `now` (the
/// server's clock: the message says so, since it is the client's clock that is off).
pub fn check_time(t: f64, now: f64) -> Result<(), String> {
    if t < T_MIN_UNIX {
        return Err(format!(
            "`t` = {} is not a Unix time in seconds (before 2000)",
            compact(t)
        ));
    }
    if t > now + T_FUTURE_S {
        return Err(format!(
            "`t` = {} is {} s ahead of the server's clock ({now:.3} Unix s); at most \
             {T_FUTURE_S} s ahead is taken as clock skew: is the client's clock set?",
            compact(t),
            compact((t - now).round())
        ));
    }
    Ok(())
}

/// A number as an error message prints it: as Rust does (`19050`, `0.25`, `1765621234.5`)
/// unless that would be long (`1e300` prints 301 digits, which the 300-character cut of
/// error texts then hides the rest of the message behind): then in e-notation.
pub fn compact(x: f64) -> String {
    let plain = format!("{x}");
    if plain.len() > 24 {
        format!("{x:e}")
    } else {
        plain
    }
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
