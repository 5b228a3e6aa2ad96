//! `GET /api/v1/stream`: Server-Sent Events of every device's latest position (admin;
//! `?token=` accepted because EventSource cannot send headers).

use std::collections::HashMap;
use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream, StreamExt};
use tokio_stream::wrappers::BroadcastStream;

use super::{authenticate, ApiError, ApiResult};
use crate::serve::app::Shared;
use crate::serve::auth::Principal;

/// Events `position` with data `{"device", "t", "x", "y", "cov", "source"}` (source `phone`
/// for reported positions, `fix` for server fixes); the latest of each device first. A
/// device forgotten (`DELETE /api/v1/devices/{id}`) sends `{"device", "removed": true}`,
/// after which nothing more of it comes.
#[utoipa::path(get, path = "/api/v1/stream", responses((status = 200, description = "text/event-stream"), (status = 401), (status = 403)))]
pub async fn stream(
    State(s): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> ApiResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    if authenticate(&s, &headers, q.get("token").map(String::as_str))? != Principal::Admin {
        return Err(ApiError::forbidden(
            "read the all-device stream (admin only)",
        ));
    }
    let rx = s.feed.subscribe();
    let snapshot: Vec<String> = s
        .latest
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .values()
        .map(|l| l.json.clone())
        .collect();
    let live = BroadcastStream::new(rx).filter_map(|m| async move { m.ok() });
    let all = stream::iter(snapshot)
        .chain(live)
        .map(|data| Ok(Event::default().event("position").data(data)));
    let all = all.take_until(s.stopping());
    Ok(Sse::new(all).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}
