//! `POST /api/v1/measurements`: anchors upload raw ToF echoes in batches, validated field by
//! field and stored in one transaction (all or nothing).

use std::collections::HashSet;

use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::IntoResponse;
use axum::Json;
use serde_json::{json, Value};
use tofu_core::trace::TofEcho;

use super::{authenticate, compact, ApiError, ApiResult, Item, JsonBody};
use crate::serve::app::Shared;
use crate::serve::ranging::{clock_offset, retried_key, Joined, Retried, JOIN_SLACK_S};
use crate::serve::store::{EchoRow, WriteOp};

/// Largest batch.
pub const MAX_BATCH: usize = 10_000;
/// Plausible cycles: from this far below the echo's rate's ref0 …
pub const CYCLES_BELOW_REF0: f64 = 5_000.0;
/// … to this far above it (≈ 10 km of range at 1.70 m per cycle). Raw echoes are stored as
/// measured, the thesis's kilometre outliers included; the echo pipeline rejects them.
pub const CYCLES_ABOVE_REF0: f64 = 6_000.0;

/// `{"anchor": "A1", "measurements": [{"device", "t", "rate_mbps", "cycles"}]}` →
/// `200 {"stored": n, "joined": k}` (k of them joined an open ranging cycle of their
/// device); any bad element → 4xx `{error, field, index}` and nothing stored. Echoes for a
/// device forgotten since its ranging request (`DELETE /api/v1/devices/{id}`) are not
/// stored and not an error: the answer then also has `"forgotten": m`, their number. An
/// echo repeated exactly (same device, t, rate and cycles) in the batch, or one already
/// stored (a retried batch, also after its ranging cycle closed), is stored and used once:
/// the answer then has `"duplicates": r`, the repeats skipped, and `stored` counts new rows.
/// Echoes stamped outside their device's open cycle (an anchor's clock off the server's) are
/// stored but not joined: the answer then has `"outside_cycle": o` and a `"warning"` naming
/// the cycle's window and the offset.
#[utoipa::path(post, path = "/api/v1/measurements", responses((status = 200, description = "{\"stored\": n, \"joined\": k}"), (status = 400), (status = 401), (status = 403), (status = 413)))]
pub async fn upload(
    State(s): State<Shared>,
    headers: HeaderMap,
    JsonBody(v): JsonBody,
) -> ApiResult<impl IntoResponse> {
    let p = authenticate(&s, &headers, None)?;
    let anchor = match v.get("anchor") {
        Some(Value::String(a)) => a.clone(),
        Some(_) => return Err(ApiError::field("anchor", "`anchor` must be a string")),
        None => return Err(ApiError::field("anchor", "missing `anchor`")),
    };
    if !p.may_act_as_anchor(&anchor) {
        return Err(ApiError::forbidden("upload as another anchor"));
    }
    let site = s.site();
    if site.anchor(&anchor).is_none() {
        return Err(ApiError::field(
            "anchor",
            format!("unknown anchor `{anchor}`"),
        ));
    }
    let list = match v.get("measurements") {
        Some(Value::Array(a)) => a,
        Some(_) => {
            return Err(ApiError::field(
                "measurements",
                "`measurements` must be an array",
            ))
        }
        None => return Err(ApiError::field("measurements", "missing `measurements`")),
    };
    if list.len() > MAX_BATCH {
        return Err(ApiError::field(
            "measurements",
            format!("at most {MAX_BATCH} echoes per batch, got {}", list.len()),
        ));
    }
    let now = s.clock.now();
    // The registry stays read-locked until the write is queued: a device forgotten after
    // this check has its ForgetDevice queued after these echoes, so it deletes them too.
    let (upload, n, n_joined, n_forgotten, n_duplicates, outside, joined_keys, pending) = {
        let devices = s.devices.read().unwrap_or_else(|e| e.into_inner());
        let mut rows = Vec::with_capacity(list.len());
        let mut n_forgotten = 0;
        // An echo is its anchor's measurement of (device, t, rate, cycles): the same one twice
        // in a batch is a repeat, not a second measurement (the anchor is the batch's).
        let mut seen = HashSet::with_capacity(list.len());
        let mut n_duplicates = 0;
        for (i, m) in list.iter().enumerate() {
            let it = Item {
                list: "measurements",
                i,
                v: m,
            };
            if !m.is_object() {
                return Err(it.err("", "each measurement must be an object"));
            }
            let device = match m.get("device") {
                Some(Value::String(d)) if devices.contains(d) => d.clone(),
                Some(Value::String(d)) if s.forgotten.contains(d) => {
                    n_forgotten += 1;
                    continue;
                }
                Some(Value::String(d)) => {
                    return Err(it.err("device", format!("unknown device `{d}`")))
                }
                Some(_) => return Err(it.err("device", "`device` must be a string")),
                None => return Err(it.err("device", "missing `device`")),
            };
            let t = it.time(now)?;
            let rate = it.num("rate_mbps")?;
            // Any rate the site calibrates is accepted (DESIGN.md: ref0 per rate; the
            // thesis's chipset had 1, 2, 5.5 and 11 Mb/s, a site may add others).
            let Some(ref0) = site.tof.ref0_for(rate).filter(|r| r.is_finite()) else {
                let known: Vec<&str> = site.tof.ref0_cycles.keys().map(String::as_str).collect();
                return Err(it.err(
                    "rate_mbps",
                    format!(
                        "the site has no ref0 for {} Mb/s (tof.ref0_cycles has {})",
                        compact(rate),
                        if known.is_empty() {
                            "none".to_string()
                        } else {
                            known.join(", ")
                        }
                    ),
                ));
            };
            let cycles = it.num("cycles")?;
            let (lo, hi) = (ref0 - CYCLES_BELOW_REF0, ref0 + CYCLES_ABOVE_REF0);
            if !(lo..=hi).contains(&cycles) {
                return Err(it.err(
                    "cycles",
                    format!(
                        "{} cycles is outside the plausible {lo}..{hi} for {rate} Mb/s \
                         (ref0 {ref0} − {CYCLES_BELOW_REF0} to + {CYCLES_ABOVE_REF0})",
                        compact(cycles)
                    ),
                ));
            }
            if !seen.insert((
                device.clone(),
                t.to_bits(),
                rate.to_bits(),
                cycles.to_bits(),
            )) {
                n_duplicates += 1;
                continue;
            }
            rows.push(EchoRow {
                anchor: anchor.clone(),
                device,
                t,
                rate_mbps: rate,
                cycles,
                source: "upload",
                cycle: None,
            });
        }
        // Join open ranging cycles (the cycle id is stored with each echo). The echoes wait as
        // pending until they are stored: only then does the fix use them and the anchor count
        // as answered, so no fix uses echoes that were not stored. An upload the store refuses
        // is dropped from the cycles; one whose write ends after its cycle closed (or whose
        // request went away) is stored with the cycle's id but was not used by its fix.
        let echoes: Vec<(String, f64, TofEcho)> = rows
            .iter()
            .map(|r| {
                let echo = TofEcho {
                    anchor: anchor.clone(),
                    rate_mbps: r.rate_mbps,
                    cycles: r.cycles,
                };
                (r.device.clone(), r.t, echo)
            })
            .collect();
        // One its device's open cycle already holds (a batch sent again after a lost answer)
        // is a repeat too, and is not stored.
        let (upload, joined) = s.cycles.add_uploaded(&echoes);
        let mut n_joined: usize = 0;
        let mut outside = Outside::default();
        let mut kept = Vec::with_capacity(rows.len());
        // The `Retried` key of each kept row that joined a cycle, should the store hold it
        // under another.
        let mut joined_keys = Vec::with_capacity(rows.len());
        for ((mut r, j), (_, _, e)) in rows.into_iter().zip(joined).zip(&echoes) {
            let mut key = None;
            match j {
                Joined::Cycle(c) => {
                    r.cycle = Some(c);
                    n_joined += 1;
                    key = Some(retried_key(&r.device, r.t, e));
                }
                Joined::No => {}
                Joined::Outside {
                    start_s,
                    end_s,
                    by_s,
                } => outside.add(start_s, end_s, by_s),
                Joined::Duplicate => {
                    n_duplicates += 1;
                    continue;
                }
            }
            kept.push(r);
            joined_keys.push(key);
        }
        let n = kept.len();
        let pending = s.store.write(WriteOp::Echoes(kept));
        (
            upload,
            n,
            n_joined,
            n_forgotten,
            n_duplicates,
            outside,
            joined_keys,
            pending,
        )
    };
    let written = match pending
        .await
        .map_err(ApiError::store)
        .and_then(|r| r.map_err(ApiError::store))
    {
        Ok(w) => w,
        Err(e) => {
            s.cycles.withdraw(&upload);
            return Err(e);
        }
    };
    // Echoes the table already held: a retry of a batch whose cycle has closed since (or that
    // joined none). One held under the open cycle it joined is still used by it: a first
    // upload whose request went away before it was confirmed stored it. One held under
    // another cycle (or none) is an old measurement retried within JOIN_SLACK_S of the open
    // cycle: it neither joins that cycle nor answers it for this anchor.
    let n = n - written.already_stored;
    let n_duplicates = n_duplicates + written.already_stored;
    let retried: Retried = written
        .held_under_other_cycle
        .iter()
        .filter_map(|&i| joined_keys.get(i).cloned().flatten())
        .collect();
    let n_joined = n_joined.saturating_sub(retried.len());
    s.cycles.confirm(&anchor, &upload, &retried);
    s.metrics
        .echoes_ingested
        .fetch_add(n as u64, std::sync::atomic::Ordering::Relaxed);
    let mut answer = json!({"stored": n, "joined": n_joined});
    if n_forgotten > 0 {
        answer["forgotten"] = json!(n_forgotten);
    }
    if n_duplicates > 0 {
        answer["duplicates"] = json!(n_duplicates);
    }
    if outside.n > 0 {
        answer["outside_cycle"] = json!(outside.n);
        answer["warning"] = json!(outside.message());
    }
    Ok(Json(answer))
}

/// The echoes of a batch stamped outside their device's open ranging cycle (more than
/// [`JOIN_SLACK_S`] from its span): an anchor whose clock is seconds off the server's
/// misses every cycle, and without this its uploads look accepted (`"joined": 0`) while the
/// fixes lack it.
#[derive(Debug, Default)]
struct Outside {
    /// How many.
    n: usize,
    /// Smallest and largest signed offset from the span, s (negative: before its start).
    by_s: (f64, f64),
    /// The first such cycle's span, Unix s (the server's clock).
    span_s: (f64, f64),
}

impl Outside {
    fn add(&mut self, start_s: f64, end_s: f64, by_s: f64) {
        if self.n == 0 {
            self.by_s = (by_s, by_s);
            self.span_s = (start_s, end_s);
        }
        self.by_s = (self.by_s.0.min(by_s), self.by_s.1.max(by_s));
        self.n += 1;
    }

    /// Names the window, how far outside it the echoes were, and what that says of the
    /// anchor's clock.
    fn message(&self) -> String {
        let (lo, hi) = self.by_s;
        let range = |a: f64, b: f64| {
            if (a - b).abs() < 0.005 {
                format!("{a:.2} s")
            } else {
                format!("{a:.2} to {b:.2} s")
            }
        };
        let offsets = if lo >= 0.0 {
            format!("{} after its end", range(lo, hi))
        } else if hi <= 0.0 {
            format!("{} before its start", range(-hi, -lo))
        } else {
            format!(
                "from {:.2} s before its start to {hi:.2} s after its end",
                -lo
            )
        };
        let clock = clock_offset(lo, hi)
            .unwrap_or_else(|| "off the server's, or they were measured in other cycles".into());
        let (start, end) = self.span_s;
        format!(
            "{n} echo{es} stamped outside the open ranging cycle of {their} device \
             ({start:.3} to {end:.3} Unix s on the server's clock; an echo joins within \
             {JOIN_SLACK_S} s of it), {offsets}: this anchor's clock is {clock}. Stored, but no \
             fix uses {them}: set the anchor's clock (NTP)",
            n = self.n,
            es = if self.n == 1 { " was" } else { "es were" },
            their = if self.n == 1 { "its" } else { "their" },
            them = if self.n == 1 { "it" } else { "them" },
        )
    }
}
