//! Anchors: registration (admin) and the long-poll for ranging requests.

use std::collections::HashMap;
use std::time::Duration;

use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::IntoResponse;
use axum::Json;
use serde_json::{json, Value};
use tofu_core::error::CoreError;
use tofu_core::site::Site;

use super::site::{anchor_span_m, MAX_ANCHOR_SPAN_M};
use super::{authenticate, opt_num, uncancelled, ApiError, ApiResult, JsonBody};
use crate::serve::app::{set_anchor, Shared};
use crate::serve::auth::{hash_token, new_token, Principal};
use crate::serve::store::{AnchorRow, WriteOp};

/// Longest long-poll, s.
pub const MAX_POLL_S: f64 = 60.0;

/// Farthest coordinate from the site origin, m (anchors and reported positions): the site
/// file's own bound.
pub const MAX_COORD_M: f64 = tofu_core::site::MAX_SITE_COORD_M;

/// True for ids of 1–64 characters from `[A-Za-z0-9_.-]`.
pub fn valid_id(id: &str) -> bool {
    (1..=64).contains(&id.len())
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
}

/// Registers (or re-keys) an anchor: `{"id": "A1"}` for a site anchor, or with
/// `"x", "y"[, "z"]` (site m) to add or move one, or `"z"` alone to change a site anchor's
/// height; `201 {"id", "token"}`, the token shown once. A z left out keeps the site anchor's
/// (0 for a new one).
#[utoipa::path(post, path = "/api/v1/anchors", responses((status = 201, description = "{\"id\", \"token\"}"), (status = 400), (status = 401), (status = 403)))]
pub async fn register(
    State(s): State<Shared>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<impl IntoResponse> {
    if authenticate(&s, &headers, None)? != Principal::Admin {
        return Err(ApiError::forbidden("register anchors (admin only)"));
    }
    let id = match v.get("id") {
        Some(Value::String(id)) if valid_id(id) => id.clone(),
        Some(_) => {
            return Err(ApiError::field(
                "id",
                "`id` must be 1-64 characters of A-Z a-z 0-9 _ . -",
            ))
        }
        None => return Err(ApiError::field("id", "missing `id`")),
    };
    let f = |name: &'static str| move |m: &str| ApiError::field(name.to_string(), m.to_string());
    let x = opt_num(&v, "x", &f("x"))?;
    let y = opt_num(&v, "y", &f("y"))?;
    let z = opt_num(&v, "z", &f("z"))?;
    // The site read, the write and the change in memory take their turn among the site's
    // edits: memory then changes in commit order (and the position is checked against the
    // site that the write follows).
    let id2 = id.clone();
    let token = uncancelled(async move {
        let id = id2;
        let _turn = s.site_edits.lock().await;
        let known = s.site().anchor(&id).map(|a| (a.x, a.y, a.z));
        let xyz = match (x, y, known) {
            (Some(x), Some(y), _) => Some((x, y, z.or(known.map(|k| k.2)).unwrap_or(0.0))),
            // Re-key only, or a new height for a site anchor.
            (None, None, Some((kx, ky, _))) => z.map(|z| (kx, ky, z)),
            (None, None, None) => {
                return Err(ApiError::field(
                    "x",
                    format!("anchor `{id}` is not in the site: give its x and y"),
                ))
            }
            (None, _, _) => return Err(ApiError::field("x", "missing `x` (give both x and y)")),
            (_, None, _) => return Err(ApiError::field("y", "missing `y` (give both x and y)")),
        };
        if let Some((x, y, z)) = xyz {
            // The site's own check of the changed anchor (x, y within MAX_SITE_COORD_M, z within
            // MAX_ANCHOR_HEIGHT_M): what is accepted here, GET /api/v1/site serves, and PUT
            // /api/v1/site and `tofu replay` must take back.
            let mut alone = s.site();
            alone.anchors.retain(|a| a.id == id);
            set_anchor(&mut alone, &id, x, y, z);
            alone.validate().map_err(|e| match e {
                CoreError::SiteField { field, message } => {
                    let name = field.strip_prefix("anchors[0].").unwrap_or(&field);
                    ApiError::field(name, message)
                }
                other => ApiError::new(StatusCode::BAD_REQUEST, other.to_string()),
            })?;
            check_spread(&s.site(), &id, (x, y, z))?;
        }
        let token = new_token("anchor");
        let row = AnchorRow {
            id: id.clone(),
            token_hash: hash_token(&token),
            xyz,
            created_t: s.clock.now(),
        };
        s.store
            .write(WriteOp::Anchor(row.clone()))
            .await
            .map_err(ApiError::store)?
            .map_err(ApiError::store)?;
        if let Some((x, y, z)) = xyz {
            set_anchor(
                &mut s.site.write().unwrap_or_else(|e| e.into_inner()),
                &id,
                x,
                y,
                z,
            );
        }
        s.tokens
            .insert(row.token_hash, Principal::Anchor(id.clone()));
        s.anchors
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .insert(id);
        Ok(token)
    })
    .await?;
    Ok((StatusCode::CREATED, Json(json!({"id": id, "token": token}))))
}

/// Refuses to put anchor `id` at `xyz` (site m) when that spreads the site's anchors over
/// more than [`MAX_ANCHOR_SPAN_M`]: `PUT /api/v1/site` refuses such a site, so the site
/// `GET /api/v1/site` then served could not be put back. A site that spreads that far
/// already (a site file the server started with) may still have an anchor moved inward.
fn check_spread(site: &Site, id: &str, (x, y, z): (f64, f64, f64)) -> ApiResult<()> {
    let before_m = anchor_span_m(site);
    let mut after = site.clone();
    set_anchor(&mut after, id, x, y, z);
    let after_m = anchor_span_m(&after);
    if after_m > MAX_ANCHOR_SPAN_M && after_m > before_m {
        return Err(ApiError::field(
            "x",
            format!(
                "anchor `{id}` at ({x}, {y}) would spread the site's anchors over {after_m:.0} m, \
                 more than the {MAX_ANCHOR_SPAN_M} m PUT /api/v1/site accepts: are the \
                 coordinates in metres?"
            ),
        ));
    }
    Ok(())
}

/// Long-poll: `200 {"requests": [{"cycle", "device", "t_start", "t_end"}]}` as soon as a
/// ranging request is queued for this anchor, or an empty list after `?timeout_s=` (default
/// 20, at most 60). Polling marks the anchor active: fix requests then wait for it.
#[utoipa::path(get, path = "/api/v1/anchors/{id}/ranging-requests", responses((status = 200), (status = 400), (status = 401), (status = 403)))]
pub async fn ranging_requests(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> ApiResult<impl IntoResponse> {
    let p = authenticate(&s, &headers, q.get("token").map(String::as_str))?;
    if !p.may_act_as_anchor(&id) {
        return Err(ApiError::forbidden("poll for another anchor"));
    }
    if s.site().anchor(&id).is_none() {
        return Err(ApiError::not_found(format!(
            "anchor `{id}` is not in the site"
        )));
    }
    let timeout_s = match q.get("timeout_s") {
        Some(t) => t
            .parse::<f64>()
            .ok()
            .filter(|t| t.is_finite() && (0.0..=MAX_POLL_S).contains(t))
            .ok_or_else(|| {
                ApiError::field(
                    "timeout_s",
                    format!("`timeout_s` must be within 0..{MAX_POLL_S}"),
                )
            })?,
        None => 20.0,
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(timeout_s);
    // A stopping server ends the poll at once with the usual answer, as the streams end on
    // `stopping()`: a graceful shutdown then need not wait out the poll and cut it.
    let stopping = s.stopping();
    tokio::pin!(stopping);
    loop {
        let (reqs, notify) = s.cycles.poll(&id, s.clock.now());
        if !reqs.is_empty() {
            return Ok(Json(json!({"requests": reqs})));
        }
        let notified = notify.notified();
        let woken = tokio::select! {
            r = tokio::time::timeout_at(deadline, notified) => r.is_ok(),
            () = &mut stopping => false,
        };
        if !woken {
            let (reqs, _) = s.cycles.poll(&id, s.clock.now());
            return Ok(Json(json!({"requests": reqs})));
        }
    }
}
