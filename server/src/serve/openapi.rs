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
    components(schemas(super::ranging::RangingRequest)),
    modifiers(&BearerAuth),
    // Some endpoints are open (GET /site, an open POST /devices), the rest need a token.
    security((), ("bearer" = []))
)]
pub struct ApiDoc;

/// The `bearer` security scheme: `Authorization: Bearer TOKEN` (or `?token=`), the admin's
/// from TOFU_ADMIN_TOKEN, a device's from `POST /api/v1/devices`, an anchor's from the
/// admin's `POST /api/v1/anchors`.
struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let scheme = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some(
                "The admin token (TOFU_ADMIN_TOKEN), a device's (POST /api/v1/devices) or an \
                 anchor's (POST /api/v1/anchors); also accepted as ?token=",
            ))
            .build();
        openapi
            .components
            .get_or_insert_with(Default::default)
            .add_security_scheme("bearer", SecurityScheme::Http(scheme));
    }
}

/// The document as JSON.
pub async fn openapi_json() -> impl IntoResponse {
    Json(ApiDoc::openapi())
}
