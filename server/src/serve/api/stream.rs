//! `GET /api/v1/stream`: Server-Sent Events of every device's latest position (admin;
//! `?token=` accepted because EventSource cannot send headers).

use std::collections::HashMap;
use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::stream::{self, Stream, StreamExt};
use serde_json::json;
use tokio_stream::wrappers::errors::BroadcastStreamRecvError;
use tokio_stream::wrappers::BroadcastStream;

use super::{authenticate, ApiError, ApiResult};
use crate::serve::app::Shared;
use crate::serve::auth::Principal;

/// Events `position` with data `{"device", "t", "x", "y", "cov", "source"}` (source `phone`
/// for reported positions, `fix` for server fixes); the latest of each device first. A
/// device forgotten (`DELETE /api/v1/devices/{id}`) sends `{"device", "removed": true}`,
/// after which nothing more of it comes. A reader that fell more than 4096 messages behind
/// (`FEED_CAPACITY`: it stopped reading, or read slower than the updates came) gets an event
/// `lagged` with data `{"skipped": n}`, the number of messages it missed, and then the latest
/// of every device again: a device not among them was forgotten meanwhile. The stream goes
/// on after it.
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
    let position = |data: String| Event::default().event("position").data(data);
    let snapshot: Vec<Event> = latest_of_every_device(&s)
        .into_iter()
        .map(position)
        .collect();
    // A reader that lagged missed updates (tokio's broadcast drops the oldest for it): it is
    // told how many, and gets every device's latest again, so that its map is right once
    // more (a missed `removed` is the device missing from these).
    let shared = s.clone();
    let live = BroadcastStream::new(rx).flat_map(move |m| {
        let events = match m {
            Ok(data) => vec![position(data)],
            Err(BroadcastStreamRecvError::Lagged(n)) => {
                let lagged = Event::default()
                    .event("lagged")
                    .data(json!({"skipped": n}).to_string());
                std::iter::once(lagged)
                    .chain(latest_of_every_device(&shared).into_iter().map(position))
                    .collect()
            }
        };
        stream::iter(events)
    });
    let all = stream::iter(snapshot).chain(live).map(Ok);
    let all = all.take_until(s.stopping());
    Ok(Sse::new(all).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

/// The stream messages of every device's latest position.
fn latest_of_every_device(s: &Shared) -> Vec<String> {
    s.latest
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .values()
        .map(|l| l.json.clone())
        .collect()
}
