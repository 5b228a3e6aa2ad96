//! `POST /api/v1/devices/{id}/fixes`: one on-demand ranging cycle and its fix.

use std::sync::atomic::Ordering;
use std::time::Instant;

use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{json, Value};
use tofu_core::replay::cycles::{window_fix, window_ranges};

use super::devices::{device_auth, publish};
use super::{check_time, opt_num, ApiError, ApiResult, JsonBody};
use crate::serve::app::Shared;
use crate::serve::ranging::{clock_offset, OpenCycle, JOIN_SLACK_S};
use crate::serve::store::{EchoRow, FixRow, PositionRow, WriteOp};

/// Body `{}` or `{"t": <device Unix time>}`. Answers `200 {"fix": {...}}` or
/// `503 {"error", "ranges", "measured_s_before_response"}` (DESIGN.md). The header
/// `Server-Timing: compute;dur=<ms>, cycle;dur=<ms>` splits the server's time into its own
/// work and the ranging-cycle wait.
#[utoipa::path(post, path = "/api/v1/devices/{id}/fixes", responses((status = 200, description = "{\"fix\": {x, y, cov, anchors_used, ranges, measured_s_before_response}}"), (status = 401), (status = 403), (status = 404), (status = 409), (status = 503, description = "{error, ranges, measured_s_before_response}")))]
pub async fn request_fix(
    State(s): State<Shared>,
    Path(id): Path<String>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<Response> {
    let wall0 = Instant::now();
    device_auth(&s, &headers, None, &id)?;
    if !v.is_object() {
        return Err(ApiError::field("", "body must be {} or {\"t\": <Unix s>}"));
    }
    let t_req = s.clock.now();
    if let Some(t) = opt_num(&v, "t", &|m| ApiError::field("t", m.to_string()))? {
        check_time(t, t_req).map_err(|m| ApiError::field("t", m))?;
    }
    let cycle_s = s.config.cycle_s;
    let (cycle_id, t_end, done, n_real) = s.cycles.open(&id, t_req, cycle_s).map_err(|_| {
        ApiError::new(
            StatusCode::CONFLICT,
            "a ranging cycle for this device is already open",
        )
    })?;
    s.metrics.cycles_run.fetch_add(1, Ordering::Relaxed);
    // If the client goes away mid-cycle, the cycle must not stay open.
    let _guard = Abandon(&s, &id, cycle_id);
    let mut virtual_rows = Vec::new();
    if let Some(demo) = &s.demo {
        let vc = demo.cycle(&id, t_req, cycle_s);
        virtual_rows = vc
            .echoes
            .iter()
            .map(|(t, e)| EchoRow {
                anchor: e.anchor.clone(),
                device: id.clone(),
                t: *t,
                rate_mbps: e.rate_mbps,
                cycles: e.cycles,
                source: "virtual",
                cycle: Some(cycle_id),
            })
            .collect();
        s.cycles.add_virtual(&id, vc.echoes, vc.ranges);
    }
    let pre = wall0.elapsed();
    // Wait: until every polling anchor answered, or the cycle is over. Virtual anchors range
    // across the whole cycle, so the demo always waits for its end.
    let wait0 = Instant::now();
    if n_real > 0 && s.demo.is_none() {
        tokio::select! {
            _ = done.notified() => {}
            _ = s.clock.sleep_until(t_end) => {}
        }
    } else {
        s.clock.sleep_until(t_end).await;
    }
    let waited = wait0.elapsed();
    let wall1 = Instant::now();
    let Some(cycle) = s.cycles.close(&id) else {
        return Err(ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "ranging cycle vanished",
        ));
    };
    let site = s.site();
    let window = cycle.window();
    let ranges = window_ranges(&site, &window, &s.ranging);
    let t_m = window.measured_at_s();
    let guess = s
        .last_fix
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(&id)
        .copied();
    let mut fix = window_fix(&site, &ranges, guess, &s.ranging);
    if fix.is_err() && guess.is_some() {
        // The last fix may be far from here (a long pause between requests): try the
        // solver's own start.
        fix = window_fix(&site, &ranges, None, &s.ranging);
    }
    if fix.is_err() && ranges.len() > 3 {
        // One inconsistent range (multipath the filter let through) can stop the solver:
        // leave each anchor out in turn and keep the fit with the smallest residuals.
        let best = (0..ranges.len())
            .filter_map(|i| {
                let mut sub = ranges.clone();
                sub.remove(i);
                window_fix(&site, &sub, guess, &s.ranging).ok()
            })
            .min_by(|a, b| {
                let rss = |f: &tofu_core::ranging::multilat::Fix| {
                    f.residuals_m.iter().map(|r| r * r).sum::<f64>()
                };
                rss(a).total_cmp(&rss(b))
            });
        if let Some(f) = best {
            fix = Ok(f);
        }
    }
    let ranges_json: Vec<Value> = ranges
        .iter()
        .map(|r| {
            let mut v = json!({"anchor": r.anchor, "distance_m": r.distance_m, "std_m": r.std_m});
            // Extension: the anchor has no calibrated bias, so the phone estimates it.
            if r.bias_unknown {
                v["bias_unknown"] = json!(true);
            }
            v
        })
        .collect();
    let echoes = window.len() as u64;
    s.metrics
        .echoes_requested
        .fetch_add(echoes, Ordering::Relaxed);
    s.metrics
        .echoes_virtual
        .fetch_add(virtual_rows.len() as u64, Ordering::Relaxed);
    let mut row = FixRow {
        device: id.clone(),
        cycle: cycle_id,
        t_request: t_req,
        t_measured: t_m,
        t_response: 0.0,
        fix: None,
        anchors_used: Vec::new(),
        ranges_json: Value::Array(ranges_json.clone()).to_string(),
        echoes,
        error: None,
    };
    match &fix {
        Ok(f) => {
            row.fix = Some((f.x, f.y, f.cov));
            row.anchors_used = f.anchors_used.clone();
        }
        Err(e) => row.error = Some(e.to_string()),
    }
    row.t_response = s.clock.now();
    // The fix log is the server's own record, not data a client uploaded, so the answer does
    // not wait for its commit (an fsync: most of a fix's server time at `--sync full`). The
    // writer commits it with the next group, in queue order; `GET .../track` queues a barrier
    // first, so a device always reads its own fixes back. A failed write is logged and counted.
    let pending = s.store.write(WriteOp::Fix(row, virtual_rows));
    let bg = s.clone();
    tokio::spawn(async move {
        let err = match pending.await {
            Ok(Ok(_)) => return,
            Ok(Err(e)) => e,
            Err(_) => "the database writer stopped".to_string(),
        };
        bg.metrics.store_errors.fetch_add(1, Ordering::Relaxed);
        tracing::error!("storing a fix failed: {err}");
    });
    let now = s.clock.now();
    let measured_before = (now - t_m).max(0.0);
    // Each range also says when its anchor ranged (anchors take turns through the cycle),
    // so a phone fusing ranges applies each where the walker was (an extension of the
    // DESIGN.md body: the stable fields are unchanged).
    let anchor_t = window.anchor_times_s();
    let ranges_json: Vec<Value> = ranges
        .iter()
        .zip(ranges_json)
        .map(|(r, mut v)| {
            let t = anchor_t.get(&r.anchor).copied().unwrap_or(t_m);
            v["measured_s_before_response"] = json!((now - t).max(0.0));
            v
        })
        .collect();
    let (status, body) = match fix {
        Ok(f) => {
            s.metrics.fixes_computed.fetch_add(1, Ordering::Relaxed);
            let published = publish(
                &s,
                &id,
                PositionRow {
                    t: t_m,
                    x: f.x,
                    y: f.y,
                    cov_xx: f.cov[0][0],
                    cov_xy: f.cov[0][1],
                    cov_yy: f.cov[1][1],
                },
                "fix",
            );
            if !published {
                // Forgotten during the cycle: its fix row was dropped by the writer too.
                return Err(ApiError::not_found(format!("unknown device `{id}`")));
            }
            (
                StatusCode::OK,
                json!({"fix": {"x": f.x, "y": f.y, "cov": f.cov, "anchors_used": f.anchors_used,
                    "ranges": ranges_json, "measured_s_before_response": measured_before}}),
            )
        }
        Err(e) => {
            s.metrics.fixes_failed.fetch_add(1, Ordering::Relaxed);
            let missed = missed_window(&cycle, &ranges);
            (
                StatusCode::SERVICE_UNAVAILABLE,
                json!({"error": format!("no fix from this ranging cycle: {e}{missed}"), "ranges": ranges_json,
                    "measured_s_before_response": measured_before}),
            )
        }
    };
    let compute = pre + wall1.elapsed();
    s.metrics
        .fix_compute
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .observe(compute.as_secs_f64());
    let mut resp = (status, Json(body)).into_response();
    let timing = format!(
        "compute;dur={:.3}, cycle;dur={:.3}",
        compute.as_secs_f64() * 1e3,
        waited.as_secs_f64() * 1e3
    );
    if let Ok(h) = HeaderValue::from_str(&timing) {
        resp.headers_mut().insert("server-timing", h);
    }
    Ok(resp)
}

/// Names the anchors whose echoes for this cycle were all stamped outside its window (their
/// clocks off the server's, [`OpenCycle::outside`]), and by how much; empty when none. A fix
/// short of anchors says so, since otherwise the anchor looks as if it never answered.
fn missed_window(cycle: &OpenCycle, ranges: &[tofu_core::ranging::AnchorRange]) -> String {
    let mut missed: Vec<(&String, f64, f64)> = cycle
        .outside
        .iter()
        .filter(|(a, _)| !ranges.iter().any(|r| &r.anchor == *a))
        .map(|(a, &(lo, hi))| (a, lo, hi))
        .collect();
    if missed.is_empty() {
        return String::new();
    }
    missed.sort_by(|a, b| a.0.cmp(b.0));
    let names: Vec<&str> = missed.iter().map(|m| m.0.as_str()).collect();
    let clocks: Vec<String> = missed
        .iter()
        .map(|&(a, lo, hi)| match clock_offset(lo, hi) {
            Some(clock) => format!("{a}'s clock is {clock}"),
            None => format!(
                "{a}'s echoes lie from {:.2} s before it to {hi:.2} s after it",
                -lo
            ),
        })
        .collect();
    format!(
        "; echoes of {} were stamped outside this cycle ({:.3} to {:.3} Unix s on the server's \
         clock, an echo joining within {JOIN_SLACK_S} s of it) and not used: {}; set those \
         anchors' clocks (NTP)",
        names.join(", "),
        cycle.t_start,
        cycle.t_end,
        clocks.join(", ")
    )
}

struct Abandon<'a>(&'a Shared, &'a str, u64);

impl Drop for Abandon<'_> {
    fn drop(&mut self) {
        self.0.cycles.abandon(self.1, self.2);
    }
}
