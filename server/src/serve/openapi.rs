//! `GET /openapi.json`: the OpenAPI 3.1 document (utoipa) of the REST API.

use axum::response::IntoResponse;
use axum::Json;
use utoipa::OpenApi;

use super::api;

/// The API document.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "Tofu",
        description = "Indoor positioning server: ToF measurement store, on-demand ranging cycles, fixes (DESIGN.md, REST API v1)."
    ),
    paths(
        api::site::get_site,
        api::site::put_site,
        api::devices::register,
        api::devices::forget,
        api::devices::positions,
        api::devices::motion,
        api::devices::track,
        api::anchors::register,
        api::anchors::ranging_requests,
        api::measurements::upload,
        api::fixes::request_fix,
        api::stream::stream,
        api::demo::walk,
    ),
    components(schemas(super::ranging::RangingRequest))
)]
pub struct ApiDoc;

/// The document as JSON.
pub async fn openapi_json() -> impl IntoResponse {
    Json(ApiDoc::openapi())
}
