//! Devices: registration, reported positions and motion, stored track.

use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicUsize, Ordering};

use axum::extract::{ConnectInfo, Path, Query, State};
use axum::http::header::AUTHORIZATION;
use axum::http::{HeaderMap, StatusCode};
use axum::response::IntoResponse;
use axum::{Extension, Json};
use serde_json::{json, Value};

use super::anchors::MAX_COORD_M;
use super::{
    authenticate, compact, known_device, uncancelled, ApiError, ApiResult, Item, JsonBody,
};
use crate::serve::app::Shared;
use crate::serve::auth::{bearer, hash_token, new_id, new_token, Principal};
use crate::serve::store::{DeviceRow, MotionRow, PositionRow, WriteOp};

/// Largest batch of positions or motion reports.
pub const MAX_REPORTS: usize = 10_000;
/// Largest covariance entry of a reported position, m² (a 10 km standard deviation): the
/// positive semi-definite check cannot overflow below it.
pub const MAX_COV_M2: f64 = 1e8;

/// Registers a device: `201 {"id", "token"}` (open unless `--closed-registration`).
/// `429` when the client address registered more than `--registration-rate` allows, `503`
/// when the server holds `--max-devices` devices (the admin is held back by neither).
#[utoipa::path(post, path = "/api/v1/devices", responses((status = 201, description = "{\"id\", \"token\"}"), (status = 401), (status = 403), (status = 429), (status = 503)))]
pub async fn register(
    State(s): State<Shared>,
    peer: Option<Extension<ConnectInfo<SocketAddr>>>,
    headers: HeaderMap,
    // Registration takes no fields, but a body is held to the API's rules like any other
    // (415 unless JSON, 400 unless an object; none at all is fine): a client posting
    // something else is told so rather than registered as if it had been understood.
    JsonBody(_): JsonBody,
) -> ApiResult<impl IntoResponse> {
    let admin =
        bearer(&headers, None).is_some_and(|t| s.tokens.lookup(&t) == Some(Principal::Admin));
    if s.config.closed_registration && !admin {
        // A missing token is told why one is wanted at all (open registration needs none);
        // an unknown one is told so (`ApiError::unknown_token`, which names the closed
        // registration too); a device's or an anchor's is refused.
        if !headers.contains_key(AUTHORIZATION) {
            return Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "registration is closed (--closed-registration): only the admin's bearer \
                 token may register devices, and this request has no token",
            ));
        }
        authenticate(&s, &headers, None)?;
        return Err(ApiError::forbidden(
            "register devices (closed registration: admin only)",
        ));
    }
    let client = client_address(&s, peer.map(|Extension(ConnectInfo(a))| a), &headers);
    if !admin && !s.registrations.allow(&client, s.clock.now()) {
        let mut e = ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!(
                "too many device registrations from {client} (at most {} a minute after a \
                 burst of {}: --registration-rate, --registration-burst)",
                s.config.registration_per_min, s.config.registration_burst
            ),
        );
        // One registration's worth of the rate refills in this long.
        let per_min = s.config.registration_per_min;
        e.retry_after_s = Some((60.0 / per_min).ceil().clamp(1.0, 3600.0) as u64);
        return Err(e);
    }
    // The place, the write and the registry's update run as one task that outlives the
    // request (see `uncancelled`).
    uncancelled(async move {
        let _slot = if admin {
            None
        } else {
            Some(DeviceSlot::take(&s)?)
        };
        let id = new_id("d");
        let token = new_token("device");
        let row = DeviceRow {
            id: id.clone(),
            token_hash: hash_token(&token),
            created_t: s.clock.now(),
        };
        s.store
            .write(WriteOp::Device(row.clone()))
            .await
            .map_err(ApiError::store)?
            .map_err(ApiError::store)?;
        s.tokens
            .insert(row.token_hash, Principal::Device(id.clone()));
        s.devices
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .insert(id.clone());
        Ok((StatusCode::CREATED, Json(json!({"id": id, "token": token}))))
    })
    .await
}

/// Forgets a device (the admin, or the device itself): its token stops working, everything
/// stored about it (fixes, positions, motion, echoes) is deleted, its place under
/// `--max-devices` is free again, and the admin stream gets `{"device", "removed": true}`.
/// `204`; `404` for an unknown device; `500` when the database refused, and then nothing is
/// forgotten.
#[utoipa::path(delete, path = "/api/v1/devices/{id}", responses((status = 204), (status = 401), (status = 403), (status = 404), (status = 500)))]
pub async fn forget(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> ApiResult<StatusCode> {
    device_auth(&s, &headers, q.get("token").map(String::as_str), &id)?;
    // Everything from here runs as one task that outlives the request (see `uncancelled`):
    // the registry, the delete and the tokens never disagree.
    uncancelled(async move {
        // Its place under --max-devices stays taken until the forget ends (it may fail and put
        // the device back).
        let _place = DeviceSlot::hold(&s);
        // Out of the registry first: from here on its requests answer 404 and no upload names it.
        let removed = s
            .devices
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&id);
        if !removed {
            return Err(ApiError::not_found(format!("unknown device `{id}`"))); // forgotten meanwhile
        }
        let deleted = match s.store.write(WriteOp::ForgetDevice(id.clone())).await {
            Ok(r) => r,
            Err(e) => Err(e.to_string()),
        };
        if let Err(e) = deleted {
            s.devices
                .write()
                .unwrap_or_else(|e| e.into_inner())
                .insert(id);
            return Err(ApiError::store(e));
        }
        s.tokens.remove(&Principal::Device(id.clone()));
        s.forgotten.remember(&id);
        if let Some(demo) = &s.demo {
            demo.forget(&id);
        }
        {
            // Under the `latest` lock, as in `publish`: nothing of it is remembered or sent after.
            let mut latest = s.latest.lock().unwrap_or_else(|e| e.into_inner());
            latest.remove(&id);
            s.last_fix
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .remove(&id);
            s.report_clocks
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .remove(&id);
            let _ = s
                .feed
                .send(json!({"device": id, "removed": true}).to_string());
        }
        Ok(StatusCode::NO_CONTENT)
    })
    .await
}

/// A place under `--max-devices` held by one open registration until it ends (stored and
/// inserted, or failed): `registering` counts it meanwhile.
struct DeviceSlot<'a>(&'a AtomicUsize);

impl<'a> DeviceSlot<'a> {
    /// Counts one place as taken until dropped, without checking the bound.
    fn hold(s: &'a Shared) -> Self {
        s.registering.fetch_add(1, Ordering::SeqCst);
        Self(&s.registering)
    }

    fn take(s: &'a Shared) -> ApiResult<Self> {
        let max = s.config.max_devices;
        // Counted before the registry is read: a registration that passed before this one
        // is then either still counted here or already in the registry, never neither.
        let before = s.registering.fetch_add(1, Ordering::SeqCst);
        let slot = Self(&s.registering);
        let held = s.devices.read().unwrap_or_else(|e| e.into_inner()).len();
        if max > 0 && held + before >= max {
            return Err(ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                format!(
                    "the server holds {held} devices{}, the most open registration may \
                     create (--max-devices {max}); the admin can still register devices",
                    if before > 0 {
                        format!(" and {before} being registered or forgotten")
                    } else {
                        String::new()
                    }
                ),
            ));
        }
        Ok(slot)
    }
}

impl Drop for DeviceSlot<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The client's key for per-client limits: the connection's peer address, or with
/// `--trust-forwarded-for` the last `X-Forwarded-For` entry (the one a reverse proxy in front
/// appended; the entries before it are whatever the client sent). IPv6 clients are keyed by
/// their /64, which one host commonly owns whole. An entry that is not an address (with or
/// without a port) shares one key, "an unreadable X-Forwarded-For"; "unknown" without
/// either.
fn client_address(s: &Shared, peer: Option<SocketAddr>, headers: &HeaderMap) -> String {
    if s.config.trust_forwarded_for {
        let last = headers
            .get_all("x-forwarded-for")
            .iter()
            .flat_map(|v| v.as_bytes().split(|b| *b == b','))
            .map(<[u8]>::trim_ascii)
            .rfind(|a| !a.is_empty());
        if let Some(entry) = last {
            let ip = std::str::from_utf8(entry).ok().and_then(|e| {
                e.parse::<IpAddr>()
                    .ok()
                    .or_else(|| e.parse::<SocketAddr>().ok().map(|a| a.ip()))
            });
            return ip.map_or_else(|| "an unreadable X-Forwarded-For".to_string(), client_key);
        }
    }
    peer.map_or_else(|| "unknown".to_string(), |p| client_key(p.ip()))
}

/// An IPv4 address as is (also when it came as `::ffff:a.b.c.d`), an IPv6 one as its /64.
pub fn client_key(ip: IpAddr) -> String {
    match ip.to_canonical() {
        IpAddr::V4(a) => a.to_string(),
        IpAddr::V6(a) => {
            let g = a.segments();
            format!("{:x}:{:x}:{:x}:{:x}::/64", g[0], g[1], g[2], g[3])
        }
    }
}

/// Checks that the token may act as device `id`, which must exist.
pub fn device_auth(s: &Shared, headers: &HeaderMap, q: Option<&str>, id: &str) -> ApiResult<()> {
    let p = authenticate(s, headers, q)?;
    if !p.may_act_as_device(id) {
        return Err(ApiError::forbidden("act for another device"));
    }
    known_device(s, id)
}

fn list<'a>(v: &'a Value, key: &str) -> ApiResult<Vec<&'a Value>> {
    match v.get(key) {
        Some(Value::Array(a)) => {
            if a.len() > MAX_REPORTS {
                return Err(ApiError::field(
                    key,
                    format!("at most {MAX_REPORTS} per batch, got {}", a.len()),
                ));
            }
            Ok(a.iter().collect())
        }
        Some(_) => Err(ApiError::field(key, format!("`{key}` must be an array"))),
        // A single report without the wrapper.
        None if v.get("t").is_some() => Ok(vec![v]),
        None => Err(ApiError::field(key, format!("missing `{key}`"))),
    }
}

/// Parses a batch body (`list`) item by item: `row` gets each item and its checked time
/// (Unix s); the first bad item fails the whole batch, so nothing of it is stored.
fn parse_batch<R>(
    v: &Value,
    key: &'static str,
    now: f64,
    row: impl Fn(&Item, f64) -> ApiResult<R>,
) -> ApiResult<Vec<R>> {
    list(v, key)?
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let it = Item { list: key, i, v: p };
            let t = it.time(now)?;
            row(&it, t)
        })
        .collect()
}

/// The phone's fused positions (batched): `{"positions": [{"t", "x", "y", "cov": [[..],[..]]}]}`
/// (or `cov_xx`, `cov_xy`, `cov_yy`); `200 {"stored": n}`, n the positions stored. A
/// position the device already has stored, at the same time and place, is not stored
/// again (a batch re-sent after its answer was lost): the answer then also has
/// `"duplicates": r`, their number.
#[utoipa::path(post, path = "/api/v1/devices/{id}/positions", responses((status = 200), (status = 400), (status = 401), (status = 403), (status = 404)))]
pub async fn positions(
    State(s): State<Shared>,
    Path(id): Path<String>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<impl IntoResponse> {
    device_auth(&s, &headers, None, &id)?;
    let rows = parse_batch(&v, "positions", s.clock.now(), |it, t| {
        let p = it.v;
        let x = it.num("x")?;
        let y = it.num("y")?;
        for (name, c) in [("x", x), ("y", y)] {
            if c.abs() > MAX_COORD_M {
                return Err(it.err(name, "coordinate beyond 100 km of the site origin"));
            }
        }
        let (cxx, cxy, cyy) = match p.get("cov") {
            Some(c) => {
                let row = |r: usize| -> Option<[f64; 2]> {
                    let v = c.get(r)?.as_array().filter(|v| v.len() == 2)?;
                    let f = |k: usize| v[k].as_f64().filter(|x| x.is_finite());
                    Some([f(0)?, f(1)?])
                };
                let shape_ok = c.as_array().is_some_and(|rows| rows.len() == 2);
                match (shape_ok, row(0), row(1)) {
                    (true, Some([a, b]), Some([b2, d])) => {
                        if (b - b2).abs() > 1e-9 * b.abs().max(b2.abs()).max(1e-12) {
                            return Err(it.err(
                                "cov",
                                format!(
                                    "`cov` must be symmetric: xy {} but yx {}",
                                    compact(b),
                                    compact(b2)
                                ),
                            ));
                        }
                        (a, b, d)
                    }
                    _ => {
                        return Err(it.err(
                            "cov",
                            "`cov` must be [[xx, xy], [xy, yy]] of finite numbers",
                        ))
                    }
                }
            }
            None => (
                it.num("cov_xx")?,
                it.opt_num("cov_xy")?.unwrap_or(0.0),
                it.num("cov_yy")?,
            ),
        };
        if [cxx, cxy, cyy].iter().any(|c| c.abs() > MAX_COV_M2) {
            return Err(it.err(
                "cov",
                format!("covariance entries must be at most {MAX_COV_M2:e} m² (a 10 km std)"),
            ));
        }
        if !(cxx >= 0.0 && cyy >= 0.0 && cxy * cxy <= cxx * cyy * (1.0 + 1e-9)) {
            return Err(it.err("cov", "covariance must be positive semi-definite"));
        }
        Ok(PositionRow {
            t,
            x,
            y,
            cov_xx: cxx,
            cov_xy: cxy,
            cov_yy: cyy,
        })
    })?;
    let n = rows.len();
    let last = rows.iter().copied().max_by(|a, b| a.t.total_cmp(&b.t));
    // The write and the stream's update as one task that outlives the request.
    let written = uncancelled(async move {
        let written = s
            .store
            .write(WriteOp::Positions(id.clone(), rows))
            .await
            .map_err(ApiError::store)?
            .map_err(ApiError::store)?;
        // Forgotten while the write was queued: the writer dropped it, or the forget deleted it.
        known_device(&s, &id)?;
        if let Some(p) = last {
            publish(&s, &id, p, "phone");
        }
        Ok(written)
    })
    .await?;
    // As `/measurements` answers: `stored` counts new rows, the repeats (a batch sent again,
    // a position given twice) are `duplicates`.
    let mut answer = json!({"stored": n - written.already_stored});
    if written.already_stored > 0 {
        answer["duplicates"] = json!(written.already_stored);
    }
    Ok(Json(answer))
}

/// How far a phone's clock may run ahead of the server's and its reports still keep their
/// order on the admin stream, s (see [`publish`]).
const CLOCK_SKEW_S: f64 = 5.0;

/// How long a device's report arrivals count for its clock offset ([`ReportClock`]), s: a
/// clock set back is followed after at most this long.
const OFFSET_MEMORY_S: f64 = 60.0;
/// Most report arrivals remembered per device for its clock offset.
const OFFSET_ARRIVALS: usize = 16;
/// Two arrivals whose (arrival − stamp) agree within this long confirm a clock offset, s:
/// the web app uploads its positions every 2 s (`POSITIONS_EVERY_MS`, `web/js/app.js`), so
/// the newest of a batch arrives up to about that late, plus the network's delay.
const OFFSET_AGREE_S: f64 = 2.0;

/// What the arrivals of a device's position reports tell of its clock: a batch whose newest
/// report is stamped t (the phone's clock) and arrives at the server's `now` gives
/// now − t = (server − phone clock) + how late it came. The smallest of those is the clock's
/// offset plus the shortest delay; a stamp plus it is the latest server time the report can
/// have been measured at, for a clock that kept its offset.
#[derive(Debug, Default, Clone)]
pub struct ReportClock {
    /// (arrival Unix s, arrival − stamp s) of the last [`OFFSET_ARRIVALS`] batches within
    /// [`OFFSET_MEMORY_S`], oldest first.
    arrivals: VecDeque<(f64, f64)>,
}

impl ReportClock {
    /// Remembers a batch whose newest report is stamped `t_s` (the device's clock) and arrived
    /// at `now_s` (the server's), Unix s.
    pub fn observe(&mut self, t_s: f64, now_s: f64) {
        while self
            .arrivals
            .front()
            .is_some_and(|(a, _)| now_s - a > OFFSET_MEMORY_S)
            || self.arrivals.len() >= OFFSET_ARRIVALS
        {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back((now_s, now_s - t_s));
    }

    /// How far behind the server's the device's clock runs, plus the shortest delay of its
    /// reports, s: the smallest (arrival − stamp) that another arrival confirms within
    /// [`OFFSET_AGREE_S`]. 0 when none is confirmed (one late batch, or the first of a
    /// backlog uploaded after an outage, is no evidence of a slow clock: its stamps are taken
    /// as they are), and 0 for a clock ahead of the server's (its reports count as measured
    /// no later than they arrived, as the future-dated ones always have).
    pub fn behind_s(&self) -> f64 {
        let confirmed = |i: usize, o: f64| {
            self.arrivals
                .iter()
                .enumerate()
                .any(|(j, &(_, p))| j != i && (p - o).abs() <= OFFSET_AGREE_S)
        };
        self.arrivals
            .iter()
            .enumerate()
            .filter(|&(i, &(_, o))| confirmed(i, o))
            .map(|(_, &(_, o))| o)
            .min_by(f64::total_cmp)
            .unwrap_or(0.0)
            .max(0.0)
    }
}

/// Sends a position to the admin stream and remembers it as the device's latest, unless
/// the device already has a later one (an old batch uploaded late is stored, not shown).
/// "Later" compares the stamped times of two positions from one clock (two reports, or two
/// fixes). A report and a fix are compared on the server's clock: the report's stamp plus
/// how far the device's clock runs behind, as its reports' arrivals show ([`ReportClock`]),
/// and at most its arrival. So a phone whose clock is minutes behind keeps showing its
/// reports after a fix, an old report uploaded after a later fix is still not shown, and a
/// report stamped in the future cannot hold back a fix. A server fix (`source` "fix") also
/// becomes the solver's next initial guess. False, and nothing remembered or sent, when the
/// device was forgotten meanwhile.
///
/// All of it happens under the `latest` lock, which `forget` takes to clear the device and
/// send its `removed`: so a position is never remembered after the device is forgotten, nor
/// sent after its `removed`.
pub fn publish(s: &Shared, device: &str, p: PositionRow, source: &str) -> bool {
    let msg = json!({"device": device, "t": p.t, "x": p.x, "y": p.y,
        "cov": [[p.cov_xx, p.cov_xy], [p.cov_xy, p.cov_yy]], "source": source})
    .to_string();
    let mut latest = s.latest.lock().unwrap_or_else(|e| e.into_inner());
    if known_device(s, device).is_err() {
        return false;
    }
    if source == "fix" {
        s.last_fix
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(device.to_string(), (p.x, p.y));
    }
    // A report and a fix compare on the server's clock (`t_kept_s`): the report's stamp moved
    // by its clock's offset, at most its arrival. Compared as stamped, a clock 10 minutes
    // behind hid every report after a fix for 10 minutes, and one ahead hid every fix. Two
    // positions from one clock (the phone's reports, or the server's fixes) compare as
    // stamped, so an older report delivered late never replaces a newer one; unless the
    // latest is stamped further ahead of the server's clock than a clock's usual skew: then
    // the phone's clock has been corrected since, and its reports would be hidden for
    // minutes.
    let from_fix = source == "fix";
    let now = s.clock.now();
    let t_kept_s = if from_fix {
        p.t.min(now)
    } else {
        let mut clocks = s.report_clocks.lock().unwrap_or_else(|e| e.into_inner());
        let clock = clocks.entry(device.to_string()).or_default();
        clock.observe(p.t, now);
        (p.t + clock.behind_s()).min(now)
    };
    if let Some(l) = latest.get(device) {
        let newer = if l.from_fix == from_fix {
            l.t_stamped_s > p.t && l.t_stamped_s <= now + CLOCK_SKEW_S
        } else {
            l.t_kept_s > t_kept_s
        };
        if newer {
            return true;
        }
    }
    latest.insert(
        device.to_string(),
        crate::serve::app::Latest {
            t_stamped_s: p.t,
            t_kept_s,
            from_fix,
            json: msg.clone(),
        },
    );
    let _ = s.feed.send(msg);
    true
}

/// Speed/heading reports: `{"reports": [{"t", "speed_mps", "heading_rad"}]}` or one report;
/// `200 {"stored": n}`.
#[utoipa::path(post, path = "/api/v1/devices/{id}/motion", responses((status = 200), (status = 400), (status = 401), (status = 403), (status = 404)))]
pub async fn motion(
    State(s): State<Shared>,
    Path(id): Path<String>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<impl IntoResponse> {
    device_auth(&s, &headers, None, &id)?;
    let rows = parse_batch(&v, "reports", s.clock.now(), |it, t| {
        let speed = it.opt_num("speed_mps")?;
        if speed.is_some_and(|v| !(0.0..=20.0).contains(&v)) {
            return Err(it.err("speed_mps", "speed must be within 0..20 m/s"));
        }
        let heading = it.opt_num("heading_rad")?;
        if let Some(h) = heading.filter(|h| h.abs() > std::f64::consts::TAU) {
            return Err(it.err(
                "heading_rad",
                format!("heading {h} is beyond ±2π: it must be in radians, not degrees"),
            ));
        }
        if speed.is_none() && heading.is_none() {
            return Err(it.err(
                "speed_mps",
                "a motion report needs `speed_mps` or `heading_rad`",
            ));
        }
        Ok(MotionRow {
            t,
            speed_mps: speed,
            heading_rad: heading,
        })
    })?;
    let n = rows.len();
    s.store
        .write(WriteOp::Motion(id.clone(), rows))
        .await
        .map_err(ApiError::store)?
        .map_err(ApiError::store)?;
    known_device(&s, &id)?; // forgotten meanwhile: dropped or deleted, not stored
    Ok(Json(json!({"stored": n})))
}

/// The device's stored fixes and reported positions: `?since=<Unix s>&limit=<n>`, the
/// newest `limit` of each (default 10,000, at most 100,000) at or after `since`, in time
/// order; `complete` is false when the limit left older ones out (ask again with a later
/// `since`, or a larger `limit`).
#[utoipa::path(get, path = "/api/v1/devices/{id}/track", responses((status = 200), (status = 401), (status = 403), (status = 404)))]
pub async fn track(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> ApiResult<impl IntoResponse> {
    device_auth(&s, &headers, q.get("token").map(String::as_str), &id)?;
    let since = match q.get("since") {
        Some(v) => v
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| ApiError::field("since", "`since` must be a Unix time in seconds"))?,
        None => f64::NEG_INFINITY,
    };
    let limit = match q.get("limit") {
        Some(v) => v
            .parse::<usize>()
            .ok()
            .filter(|n| *n > 0)
            .ok_or_else(|| ApiError::field("limit", "`limit` must be a positive integer"))?,
        None => 10_000,
    };
    // Fix rows are written without waiting (fixes.rs): let every queued write land first.
    s.store
        .write(WriteOp::Barrier)
        .await
        .map_err(ApiError::store)?
        .map_err(ApiError::store)?;
    // A long read and its JSON (up to 2 × 100,000 rows) block: both run off the async
    // workers, so that other requests are served meanwhile (the read does hold the store's
    // connection, so writes wait).
    let store = s.store.clone();
    let body = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, crate::serve::store::StoreError> {
        let t = store.track(&id, since, limit)?;
        let fixes: Vec<Value> = t
            .fixes
            .iter()
            .map(|f| {
                let ranges: Value = serde_json::from_str(&f.ranges_json).unwrap_or(json!([]));
                match f.fix {
                    Some((x, y, cov)) => json!({"t": f.t_response, "t_measured": f.t_measured, "cycle": f.cycle,
                        "x": x, "y": y, "cov": cov, "anchors_used": f.anchors_used, "ranges": ranges, "echoes": f.echoes}),
                    None => json!({"t": f.t_response, "t_measured": f.t_measured, "cycle": f.cycle,
                        "error": f.error, "ranges": ranges, "echoes": f.echoes}),
                }
            })
            .collect();
        let positions: Vec<Value> = t
            .positions
            .iter()
            .map(|p| json!({"t": p.t, "x": p.x, "y": p.y, "cov": [[p.cov_xx, p.cov_xy], [p.cov_xy, p.cov_yy]]}))
            .collect();
        let v = json!({"device": id, "fixes": fixes, "positions": positions, "echoes_requested": t.echoes_requested,
            "complete": !t.truncated});
        Ok(serde_json::to_vec(&v).unwrap_or_default())
    })
    .await
    .map_err(|e| {
        tracing::error!("a track read failed: {e}");
        ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal error")
    })?
    .map_err(ApiError::store)?;
    Ok((
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        body,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clock 600 s behind shows as such once two arrivals agree; one late batch, or a
    /// backlog whose batches come ever less late, shows nothing; a clock ahead counts as 0;
    /// a clock set back is followed once the arrivals before it are past the memory.
    #[test]
    fn a_report_clock_is_read_from_agreeing_arrivals() {
        let t0 = 1.7e9;
        let mut c = ReportClock::default();
        assert_eq!(c.behind_s(), 0.0);
        c.observe(t0 - 600.0, t0);
        assert_eq!(c.behind_s(), 0.0, "one arrival");
        c.observe(t0 + 2.0 - 600.0, t0 + 2.5);
        assert_eq!(c.behind_s(), 600.0);
        // A batch uploaded 30 s late changes nothing.
        c.observe(t0 + 4.0 - 630.0, t0 + 4.0);
        assert_eq!(c.behind_s(), 600.0);

        let mut backlog = ReportClock::default();
        for (k, late_s) in [900.0, 600.0, 300.0].into_iter().enumerate() {
            let now = t0 + k as f64;
            backlog.observe(now - late_s, now);
            assert_eq!(backlog.behind_s(), 0.0, "backlog batch {k}");
        }
        backlog.observe(t0 + 3.0 - 0.1, t0 + 3.0);
        backlog.observe(t0 + 5.0 - 0.3, t0 + 5.0);
        assert!(
            (backlog.behind_s() - 0.1).abs() < 1e-6,
            "{}",
            backlog.behind_s()
        );

        let mut ahead = ReportClock::default();
        ahead.observe(t0 + 299.0, t0);
        ahead.observe(t0 + 301.0, t0 + 2.0);
        assert_eq!(ahead.behind_s(), 0.0);

        // Set back by 600 s at t0 + 10: followed once the earlier arrivals are forgotten.
        let mut set_back = ReportClock::default();
        for k in 0..5 {
            let now = t0 + 2.0 * k as f64;
            set_back.observe(now - 0.1, now);
        }
        let mut followed_at = None;
        for k in 5..60 {
            let now = t0 + 2.0 * k as f64;
            set_back.observe(now - 600.1, now);
            if followed_at.is_none() && set_back.behind_s() > 599.0 {
                followed_at = Some(now - t0);
            }
        }
        let at = followed_at.expect("never followed");
        assert!(
            at <= 10.0 + OFFSET_MEMORY_S,
            "followed {at} s after the start"
        );
        assert!(set_back.arrivals.len() <= OFFSET_ARRIVALS);
    }
}
