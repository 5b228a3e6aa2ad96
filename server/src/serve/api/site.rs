//! `GET /api/v1/site` (public) and `PUT /api/v1/site` (admin).

use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::IntoResponse;
use axum::Json;
use tofu_core::site::Site;

use super::{authenticate, ApiError, ApiResult, JsonBody};
use crate::serve::app::Shared;
use crate::serve::auth::Principal;

/// The site: anchors, frame, floor plan, calibration (the site file format).
#[utoipa::path(get, path = "/api/v1/site", responses((status = 200, description = "The site file (JSON)")))]
pub async fn get_site(State(s): State<Shared>) -> impl IntoResponse {
    Json(serde_json::to_value(s.site()).unwrap_or_default())
}

/// Replaces the site (admin).
#[utoipa::path(put, path = "/api/v1/site", responses((status = 200), (status = 400), (status = 401), (status = 403)))]
pub async fn put_site(
    State(s): State<Shared>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<impl IntoResponse> {
    if authenticate(&s, &headers, None)? != Principal::Admin {
        return Err(ApiError::forbidden("edit the site"));
    }
    let site: Site = serde_json::from_value(v)
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, format!("not a site file: {e}")))?;
    site.validate()
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, e.to_string()))?;
    *s.site.write().unwrap_or_else(|e| e.into_inner()) = site;
    Ok(Json(serde_json::to_value(s.site()).unwrap_or_default()))
}
