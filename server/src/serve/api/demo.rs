//! `GET /api/v1/demo/walk?device={id}`: starts that device's virtual walker and streams its
//! trace lines (JSON Lines, truth included) in real time; `t` = seconds since the start.
//! Chunked `application/x-ndjson`, or Server-Sent Events (one line per event) when the
//! request accepts `text/event-stream`. A second walk of the same device ends the first
//! stream (its body simply ends): the device has one walker, the one its fixes range.

use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::Arc;

use axum::body::{Body, Bytes};
use axum::extract::{Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::sse::{Event, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::stream::{self, StreamExt};
use tofu_core::trace::to_line;

use super::devices::device_auth;
use super::{known_device, ApiError, ApiResult};
use crate::serve::app::Shared;
use crate::serve::demo::DemoWalker;

/// True while `dw` is still the walker the device's fixes range (see [`crate::serve::demo::Demo::is_current`]).
fn still_walking(s: &Shared, device: &str, dw: &Arc<DemoWalker>) -> bool {
    s.demo
        .as_ref()
        .is_some_and(|d| d.is_current(device, dw, s.clock.now()))
}

/// Lines are sent every this many seconds.
const TICK_S: f64 = 0.05;

/// Most walk time one chunk holds, s (about 690 lines of the demo walk): a reader that
/// stalled gets what it missed in pieces this long, each as soon as it reads on, so that the
/// server never builds a stall's worth of lines at once (a 60 s stall came as one chunk of
/// 41,199 lines).
pub const CATCH_UP_S: f64 = 1.0;

/// Starts the device's virtual walker (`--demo` only) and streams its trace lines in real
/// time (JSON Lines, truth included; `t` = seconds since the start): chunked
/// `application/x-ndjson`, or Server-Sent Events when the request accepts
/// `text/event-stream`. Needs the device's token (header or `?token=`). Starting a walk
/// while one of the same device streams ends that one's stream (a reload or a second tab
/// takes the walker over; refusing it would lock out a page whose old stream is not yet
/// noticed as gone).
#[utoipa::path(get, path = "/api/v1/demo/walk", params(("device" = String, Query, description = "device id")), responses((status = 200, description = "trace JSON Lines"), (status = 400), (status = 401), (status = 403), (status = 404)))]
pub async fn walk(
    State(s): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let Some(demo) = &s.demo else {
        return Err(ApiError::not_found(
            "the virtual testbed is off (start with --demo)",
        ));
    };
    let device = q
        .get("device")
        .ok_or_else(|| ApiError::field("device", "missing `device`"))?;
    device_auth(&s, &headers, q.get("token").map(String::as_str), device)?;
    let dw = demo.start(device, s.clock.now());
    let start = dw.start_unix;
    let end_s = dw.walker.duration_s();
    let walk = dw.walker.clone();
    let stopping = s.stopping();
    let id = device.clone();
    // The state: the walker, the walk time its lines were sent up to (s), and whether the
    // walk is over.
    let state = (walk, s.clone(), 0.0, false);
    let chunks = stream::unfold(state, move |(mut w, s, sent_s, finished)| {
        let id = id.clone();
        let dw = dw.clone();
        async move {
            // The walk ends with the walker's route, when its device is forgotten, or when
            // another walk of the device took its walker over (a second tab, a reload): the
            // fixes then range that walk, so this one's lines would be metres off them.
            if finished || known_device(&s, &id).is_err() || !still_walking(&s, &id, &dw) {
                return None;
            }
            // In step with the walk: wait for the next tick, counted from the sent time's
            // nearest tick, so at least half a tick ahead of it (counted from `now`, a float
            // rounding could put the next tick at `now` itself, and a clock that moves only
            // when slept on, the tests' manual one, then never moved again: the stream spun
            // on empty chunks). Behind it (the reader stalled): no wait, the next piece.
            if s.clock.now() - start < sent_s + CATCH_UP_S {
                let next_s = ((sent_s / TICK_S).round() + 1.0) * TICK_S;
                s.clock.sleep_until(start + next_s).await;
            }
            let t = (s.clock.now() - start).min(sent_s + CATCH_UP_S).max(sent_s);
            let lines: Vec<String> = w.advance_to(t).iter().map(to_line).collect();
            let done = t > end_s;
            Some((lines, (w, s, t, done)))
        }
    })
    .take_until(stopping);
    let sse = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|a| a.contains("text/event-stream"));
    if sse {
        let events = chunks.flat_map(|lines| {
            stream::iter(
                lines
                    .into_iter()
                    .map(|l| Ok::<_, Infallible>(Event::default().data(l))),
            )
        });
        return Ok(Sse::new(events).into_response());
    }
    let body = chunks.map(|lines| {
        let mut b = String::new();
        for l in lines {
            b.push_str(&l);
            b.push('\n');
        }
        Ok::<_, Infallible>(Bytes::from(b))
    });
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/x-ndjson")],
        Body::from_stream(body),
    )
        .into_response())
}
