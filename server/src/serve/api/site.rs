//! `GET /api/v1/site` (public) and `PUT /api/v1/site` (admin).

use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::IntoResponse;
use axum::Json;
use tofu_core::error::CoreError;
use tofu_core::site::Site;

use super::anchors::valid_id;
use super::{authenticate, uncancelled, ApiError, ApiResult, JsonBody};
use crate::serve::app::Shared;
use crate::serve::auth::Principal;
use crate::serve::store::WriteOp;

/// The site: anchors, frame, floor plan, calibration (the site file format).
#[utoipa::path(get, path = "/api/v1/site", responses((status = 200, description = "The site file (JSON)")))]
pub async fn get_site(State(s): State<Shared>) -> impl IntoResponse {
    Json(s.site_json())
}

/// Fewest anchors a served site may have: a position fix needs three.
pub const MIN_SERVED_ANCHORS: usize = 3;
/// Widest a served site's anchors may spread, m: Wi-Fi ranges reach a hundred metres or so,
/// and a site in millimetres spreads a few-metre room over kilometres.
pub const MAX_ANCHOR_SPAN_M: f64 = 5000.0;

/// The widest horizontal distance between two of the site's anchors, m (0 with fewer than
/// two). `PUT /api/v1/site` refuses a site over [`MAX_ANCHOR_SPAN_M`], so `POST
/// /api/v1/anchors` checks an added or moved anchor against it too.
pub fn anchor_span_m(site: &Site) -> f64 {
    let mut span_m: f64 = 0.0;
    for (i, a) in site.anchors.iter().enumerate() {
        for b in &site.anchors[i + 1..] {
            span_m = span_m.max((a.x - b.x).hypot(a.y - b.y));
        }
    }
    span_m
}

/// What the core's site check leaves to the server: a site it can range in (anchors enough
/// and in metres) and a gait profile that walks (a phone that takes the site's profile
/// with a negative or huge stride would walk nowhere, or far).
fn served_site_is_plausible(site: &Site) -> ApiResult<()> {
    use tofu_core::calibrate::gait::{implausible_stride, PLAUSIBLE_STRIDE_M};
    let n = site.anchors.len();
    if n < MIN_SERVED_ANCHORS {
        return Err(ApiError::field(
            "anchors",
            format!("a site the server ranges in needs at least {MIN_SERVED_ANCHORS} anchors (a fix needs {MIN_SERVED_ANCHORS}); got {n}"),
        ));
    }
    let span_m = anchor_span_m(site);
    if span_m > MAX_ANCHOR_SPAN_M {
        return Err(ApiError::field(
            "anchors",
            format!("the anchors spread over {span_m:.0} m, more than {MAX_ANCHOR_SPAN_M} m: are the coordinates in metres?"),
        ));
    }
    if let Some((f, stride_m)) = implausible_stride(&site.gait) {
        let (lo, hi) = PLAUSIBLE_STRIDE_M;
        return Err(ApiError::field(
            "gait",
            format!("the gait profile gives a stride of {stride_m:.2} m at {f} steps/s, outside the plausible {lo}–{hi} m"),
        ));
    }
    Ok(())
}

/// Replaces the site (admin). It is stored: the server starts with it from then on (and says
/// so), instead of the configured site file; registered anchors it no longer has lose their
/// tokens.
#[utoipa::path(put, path = "/api/v1/site", responses((status = 200), (status = 400), (status = 401), (status = 403)))]
pub async fn put_site(
    State(s): State<Shared>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<impl IntoResponse> {
    if authenticate(&s, &headers, None)? != Principal::Admin {
        return Err(ApiError::forbidden("edit the site"));
    }
    let site: Site = serde_json::from_value(v.clone())
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("not a site file: {e}")))?;
    site.validate().map_err(|e| match e {
        CoreError::SiteField { field, message } => ApiError::field(field, message),
        other => ApiError::new(StatusCode::BAD_REQUEST, other.to_string()),
    })?;
    served_site_is_plausible(&site)?;
    // The core's check bounds the coordinates; ids are also URL path segments here.
    for (i, a) in site.anchors.iter().enumerate() {
        if !valid_id(&a.id) {
            return Err(ApiError::field(
                format!("anchors[{i}].id"),
                "an anchor id must be 1-64 characters of A-Z a-z 0-9 _ . -",
            ));
        }
    }
    // Stored with the fields Tofu does not know, so that they outlive a restart.
    let json = serde_json::to_value(&site)
        .map(|c| crate::site_fields::keep_unknown_fields(&v, c).to_string())
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("not a site file: {e}")))?;
    let ids: Vec<String> = site.anchors.iter().map(|a| a.id.clone()).collect();
    // Stored first: a 200 survives a restart.
    // In turn with the site's other edits (`AppState::site_edits`): memory changes in
    // commit order.
    uncancelled(async move {
        let _turn = s.site_edits.lock().await;
        s.store
            .write(WriteOp::Site {
                json,
                t: s.clock.now(),
                anchors: ids.clone(),
            })
            .await
            .map_err(ApiError::store)?
            .map_err(ApiError::store)?;
        *s.site.write().unwrap_or_else(|e| e.into_inner()) = site;
        *s.site_given.write().unwrap_or_else(|e| e.into_inner()) = v;
        // Registered anchors the site no longer has lose their tokens.
        let mut anchors = s.anchors.write().unwrap_or_else(|e| e.into_inner());
        for gone in anchors.iter().filter(|a| !ids.contains(a)) {
            s.tokens.remove(&Principal::Anchor(gone.clone()));
        }
        anchors.retain(|a| ids.contains(a));
        drop(anchors);
        Ok(Json(s.site_json()))
    })
    .await
}
