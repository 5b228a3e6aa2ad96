//! `tofu-load`: the load target of `tofu serve` on loopback (issue "Server", Targets).
//!
//! Runs both loads at once for `--duration-s` seconds against a `tofu serve --demo`:
//! - `--anchors` anchors (default 8) each uploading `--echoes-per-s` (400) raw echoes per
//!   second in batches every 100 ms;
//! - `--devices` devices (default 200) each asking for a fix every `--fix-every-s` (2 s),
//!   answered by the virtual testbed.
//!
//! Prints throughput, errors, and p50/p99 of the server-side fix time without the
//! ranging-cycle wait (from the `Server-Timing: compute` header) and of the round trip.
//! Without `--addr` it starts the server in-process on 127.0.0.1:0 with a fresh SQLite
//! file. `--startup PATH/TO/tofu` instead measures how soon `tofu serve --demo` answers
//! `/healthz` after being spawned.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use serde_json::json;
use tofu::serve::client::HttpClient;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Load test of `tofu serve` on loopback: anchors uploading raw echoes and devices asking
/// for fixes, both at once; prints throughput, errors and latency percentiles.
#[derive(Debug, clap::Parser)]
#[command(name = "tofu-load")]
struct Args {
    /// Server to load, HOST:PORT [default: a server started in-process on 127.0.0.1:0
    /// with a fresh SQLite file and the virtual testbed].
    #[arg(long, env = "TOFU_LOAD_ADDR")]
    addr: Option<SocketAddr>,
    /// Admin token of the server (registers the anchors and devices).
    #[arg(long, env = "TOFU_ADMIN_TOKEN", default_value = "load-admin")]
    admin_token: String,
    /// Anchors uploading echoes (at most 64).
    #[arg(long, default_value_t = 8)]
    anchors: usize,
    /// Raw echoes each anchor uploads per second, in batches every 100 ms (at most 100,000).
    #[arg(long, default_value_t = 400)]
    echoes_per_s: usize,
    /// Devices asking for fixes (at most 10,000).
    #[arg(long, default_value_t = 200)]
    devices: usize,
    /// Seconds between one device's fix requests.
    #[arg(long, default_value_t = 2.0)]
    fix_every_s: f64,
    /// Length of the load, seconds (0–600).
    #[arg(long, default_value_t = 20.0)]
    duration_s: f64,
    /// Instead of a load: how soon `PATH/TO/tofu serve --demo` answers `/healthz` after
    /// being spawned.
    #[arg(long, value_name = "PATH/TO/tofu")]
    startup: Option<String>,
    /// Durability of the in-process server's database: full or normal.
    #[arg(long, default_value = "full")]
    sync: tofu::serve::store::Durability,
}

fn parse_args() -> Result<Args> {
    let a = <Args as clap::Parser>::parse();
    if !(a.duration_s > 0.0 && a.duration_s <= 600.0) {
        bail!(
            "--duration-s must be within (0, 600] seconds, got {}",
            a.duration_s
        );
    }
    if !(a.fix_every_s.is_finite() && a.fix_every_s > 0.0) {
        bail!(
            "--fix-every-s must be a positive number of seconds, got {}",
            a.fix_every_s
        );
    }
    if a.anchors > 64 || a.devices > 10_000 || a.echoes_per_s > 100_000 {
        bail!("loads are bounded: --anchors ≤ 64, --devices ≤ 10000, --echoes-per-s ≤ 100000");
    }
    Ok(a)
}

/// PHY rates of the uploaded echoes, Mb/s (802.11b).
const RATES_MBPS: [f64; 4] = [1.0, 2.0, 5.5, 11.0];
/// Range the uploaded echoes stand for, m (a room's width).
const UPLOAD_DISTANCE_M: f64 = 10.0;

/// Round trip of an echo at each of [`RATES_MBPS`] over `distance_m`, cycles: the rate's
/// ref0 from the site's calibration (`GET /api/v1/site`; the default calibration's where the
/// site has none) plus the distance at the site's metres per cycle (eq. 1.4).
fn echo_base_cycles(site: &serde_json::Value, distance_m: f64) -> [f64; 4] {
    use tofu_core::site::TofCalibration;
    let default = TofCalibration::default();
    let cal: TofCalibration = serde_json::from_value(site["tof"].clone()).unwrap_or_default();
    RATES_MBPS.map(|rate| {
        let ref0 = cal
            .ref0_for(rate)
            .or_else(|| default.ref0_for(rate))
            .unwrap_or(f64::NAN);
        (ref0 + distance_m / cal.metres_per_cycle()).round()
    })
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[i.min(v.len() - 1)]
}

fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Opens `GET /api/v1/demo/walk` (which starts the device's walker), reads the headers and
/// hangs up.
async fn start_walk(addr: SocketAddr, id: &str, token: &str) -> Result<()> {
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    let req = format!("GET /api/v1/demo/walk?device={id} HTTP/1.1\r\nhost: {addr}\r\nauthorization: Bearer {token}\r\n\r\n");
    s.write_all(req.as_bytes()).await?;
    let mut buf = [0u8; 256];
    let n = s.read(&mut buf).await?;
    if !buf[..n].starts_with(b"HTTP/1.1 200") {
        bail!("walk start failed: {}", String::from_utf8_lossy(&buf[..n]));
    }
    Ok(())
}

async fn startup(tofu: &str) -> Result<()> {
    let mut times = Vec::new();
    for _ in 0..5 {
        let t0 = Instant::now();
        let mut child = tokio::process::Command::new(tofu)
            .args([
                "serve",
                "--demo",
                "--addr",
                "127.0.0.1:0",
                "--db",
                ":memory:",
            ])
            .env("TOFU_ADMIN_TOKEN", "startup")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .kill_on_drop(true)
            .spawn()?;
        let mut out = child.stdout.take().context("stdout")?;
        let mut text = String::new();
        let mut buf = [0u8; 512];
        let addr: SocketAddr = loop {
            let n = tokio::time::timeout(Duration::from_secs(30), out.read(&mut buf)).await??;
            if n == 0 {
                bail!("server exited: {text}");
            }
            text.push_str(&String::from_utf8_lossy(&buf[..n]));
            if let Some(l) = text
                .lines()
                .find_map(|l| l.strip_prefix("listening on http://"))
            {
                break l.trim().parse()?;
            }
        };
        let listening = t0.elapsed().as_secs_f64();
        let mut c = HttpClient::new(addr);
        let r = c.request("GET", "/healthz", None, None).await?;
        let ready = t0.elapsed().as_secs_f64();
        if r.status != 200 {
            bail!("healthz {}", r.status);
        }
        // A first fix from the virtual testbed.
        let d = c
            .request("POST", "/api/v1/devices", None, None)
            .await?
            .json();
        let (id, tok) = (
            d["id"].as_str().unwrap_or(""),
            d["token"].as_str().unwrap_or(""),
        );
        let f = c
            .request(
                "POST",
                &format!("/api/v1/devices/{id}/fixes"),
                Some(tok),
                Some("{}"),
            )
            .await?;
        let first_fix = t0.elapsed().as_secs_f64();
        child.kill().await?;
        println!("startup: listening after {listening:.3} s, /healthz 200 after {ready:.3} s, first fix ({}) after {first_fix:.3} s", f.status);
        times.push(ready);
    }
    let worst = times.iter().copied().fold(0.0, f64::max);
    println!(
        "startup: worst time to ready over {} runs: {worst:.3} s",
        times.len()
    );
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    let a = parse_args()?;
    if let Some(t) = &a.startup {
        return startup(t).await;
    }
    let dir = std::env::temp_dir().join(format!("tofu-load-{}", std::process::id()));
    let addr = match a.addr {
        Some(addr) => addr,
        None => {
            std::fs::create_dir_all(&dir)?;
            let db = dir.join("load.db");
            let mut cfg = tofu::serve::config::Config::for_tests(true, &a.admin_token);
            cfg.db = db.to_string_lossy().into_owned();
            cfg.rate_limit_per_s = 100.0;
            cfg.sync = a.sync;
            let state = tofu::serve::app::AppState::new(cfg).map_err(anyhow::Error::msg)?;
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
            let addr = listener.local_addr()?;
            tokio::spawn(async move { axum::serve(listener, tofu::serve::app::app(state)).await });
            println!(
                "in-process server on http://{addr}, database {}",
                db.display()
            );
            addr
        }
    };
    let mut c = HttpClient::new(addr);
    let site = c.request("GET", "/api/v1/site", None, None).await?.json();
    let anchor_ids: Vec<String> = site["anchors"]
        .as_array()
        .context("site has no anchors")?
        .iter()
        .filter_map(|x| x["id"].as_str().map(str::to_string))
        .collect();
    // Registered as the admin, whom the per-address registration limit does not hold back.
    let mut devices = Vec::new();
    for _ in 0..a.devices.max(1) {
        let r = c
            .request("POST", "/api/v1/devices", Some(&a.admin_token), None)
            .await?;
        if r.status != 201 {
            bail!("device registration: {} {}", r.status, r.body);
        }
        let v = r.json();
        let (id, tok) = (
            v["id"].as_str().unwrap_or("").to_string(),
            v["token"].as_str().unwrap_or("").to_string(),
        );
        start_walk(addr, &id, &tok).await?;
        devices.push((id, tok));
    }
    // Uploads are tagged with devices of their own, so that they do not join the walkers'
    // ranging cycles.
    let mut recorded = Vec::new();
    for _ in 0..8 {
        let r = c
            .request("POST", "/api/v1/devices", Some(&a.admin_token), None)
            .await?;
        recorded.push(r.json()["id"].as_str().unwrap_or("").to_string());
    }
    // Each rate's echoes are sent near its own zero-distance round trip: the server refuses
    // cycles far from the rate's ref0 as implausible.
    let base_cycles = Arc::new(echo_base_cycles(&site, UPLOAD_DISTANCE_M));
    let mut anchors = Vec::new();
    for i in 0..a.anchors {
        let id = anchor_ids[i % anchor_ids.len()].clone();
        let r = c
            .request(
                "POST",
                "/api/v1/anchors",
                Some(&a.admin_token),
                Some(&json!({"id": id}).to_string()),
            )
            .await?;
        if r.status != 201 {
            bail!("anchor registration: {} {}", r.status, r.body);
        }
        anchors.push((id, r.json()["token"].as_str().unwrap_or("").to_string()));
    }
    println!(
        "load: {} anchors × {} echoes/s, {} devices × 1 fix / {} s, for {} s",
        a.anchors, a.echoes_per_s, a.devices, a.fix_every_s, a.duration_s
    );
    let errors = Arc::new(AtomicU64::new(0));
    let first_error = Arc::new(Mutex::new(None::<String>));
    let echoes_ok = Arc::new(AtomicU64::new(0));
    let upload_lat = Arc::new(Mutex::new(Vec::<f64>::new()));
    let fix_compute = Arc::new(Mutex::new(Vec::<f64>::new()));
    let fix_total = Arc::new(Mutex::new(Vec::<f64>::new()));
    let t_start = Instant::now();
    let deadline = t_start + Duration::from_secs_f64(a.duration_s);
    let mut tasks = Vec::new();
    let device_ids: Arc<Vec<String>> = Arc::new(recorded);
    for (k, (id, tok)) in anchors.into_iter().enumerate() {
        let (errors, first_error, echoes_ok, upload_lat, device_ids) = (
            errors.clone(),
            first_error.clone(),
            echoes_ok.clone(),
            upload_lat.clone(),
            device_ids.clone(),
        );
        let per_batch = (a.echoes_per_s / 10).max(1);
        let base_cycles = base_cycles.clone();
        tasks.push(tokio::spawn(async move {
            let mut c = HttpClient::new(addr);
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            let mut n: u64 = 0;
            while Instant::now() < deadline {
                tick.tick().await;
                let t = now_unix();
                let m: Vec<_> = (0..per_batch)
                    .map(|i| {
                        n += 1;
                        let dev = &device_ids[(n as usize + k) % device_ids.len()];
                        let rate = RATES_MBPS[i % 4];
                        let cycles = base_cycles[i % 4] + (n % 7) as f64;
                        json!({"device": dev, "t": t - 0.001 * i as f64, "rate_mbps": rate, "cycles": cycles})
                    })
                    .collect();
                let body = json!({"anchor": id, "measurements": m}).to_string();
                let t0 = Instant::now();
                match c.request("POST", "/api/v1/measurements", Some(&tok), Some(&body)).await {
                    Ok(r) if r.status == 200 => {
                        echoes_ok.fetch_add(per_batch as u64, Ordering::Relaxed);
                        upload_lat.lock().unwrap().push(t0.elapsed().as_secs_f64());
                    }
                    other => {
                        errors.fetch_add(1, Ordering::Relaxed);
                        first_error.lock().unwrap().get_or_insert(format!("upload: {other:?}"));
                    }
                }
            }
        }));
    }
    for (j, (id, tok)) in devices.into_iter().enumerate() {
        let (errors, first_error, fix_compute, fix_total) = (
            errors.clone(),
            first_error.clone(),
            fix_compute.clone(),
            fix_total.clone(),
        );
        let every = a.fix_every_s;
        let phase = every * j as f64 / a.devices.max(1) as f64;
        tasks.push(tokio::spawn(async move {
            let mut c = HttpClient::new(addr);
            tokio::time::sleep(Duration::from_secs_f64(phase)).await;
            let mut tick = tokio::time::interval(Duration::from_secs_f64(every));
            let url = format!("/api/v1/devices/{id}/fixes");
            loop {
                tick.tick().await;
                if Instant::now() >= deadline {
                    break;
                }
                let t0 = Instant::now();
                match c.request("POST", &url, Some(&tok), Some("{}")).await {
                    Ok(r) if r.status == 200 => {
                        fix_total.lock().unwrap().push(t0.elapsed().as_secs_f64());
                        let timing = |name: &str| {
                            r.header("server-timing")
                                .and_then(|h| {
                                    h.split(',').find_map(|p| p.trim().strip_prefix(name))
                                })
                                .and_then(|v| v.parse::<f64>().ok())
                        };
                        let compute = timing("compute;dur=");
                        match compute {
                            Some(ms) => fix_compute.lock().unwrap().push(ms / 1e3),
                            None => {
                                errors.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                    }
                    other => {
                        errors.fetch_add(1, Ordering::Relaxed);
                        first_error
                            .lock()
                            .unwrap()
                            .get_or_insert(format!("fix: {other:?}"));
                    }
                }
            }
        }));
    }
    for t in tasks {
        t.await?;
    }
    let elapsed = t_start.elapsed().as_secs_f64();
    let metrics = c.request("GET", "/metrics", None, None).await?.body;
    let mut ul = upload_lat.lock().unwrap().clone();
    let mut fc = fix_compute.lock().unwrap().clone();
    let mut ft = fix_total.lock().unwrap().clone();
    let e = errors.load(Ordering::Relaxed);
    println!("elapsed {elapsed:.1} s, errors {e}");
    if let Some(m) = first_error.lock().unwrap().as_ref() {
        println!("first error: {m}");
    }
    println!(
        "ingest: {} echoes acknowledged ({:.0} echoes/s over the {} s load), {} batches, upload latency p50 {:.2} ms p99 {:.2} ms",
        echoes_ok.load(Ordering::Relaxed),
        echoes_ok.load(Ordering::Relaxed) as f64 / a.duration_s,
        a.duration_s,
        ul.len(),
        1e3 * pct(&mut ul, 50.0),
        1e3 * pct(&mut ul, 99.0)
    );
    println!(
        "fixes: {} ({:.1} fixes/s over the load); server-side without the cycle wait p50 {:.2} ms p99 {:.2} ms max {:.2} ms; round trip p50 {:.1} ms p99 {:.1} ms",
        fc.len(),
        fc.len() as f64 / a.duration_s,
        1e3 * pct(&mut fc, 50.0),
        1e3 * pct(&mut fc, 99.0),
        1e3 * pct(&mut fc, 100.0),
        1e3 * pct(&mut ft, 50.0),
        1e3 * pct(&mut ft, 99.0)
    );
    for l in metrics.lines().filter(|l| {
        l.starts_with("tofu_fixes_computed_total")
            || l.starts_with("tofu_echoes_")
            || l.starts_with("tofu_ranging_cycles_total")
            || l.starts_with("tofu_store_errors_total")
    }) {
        println!("server metric: {l}");
    }
    if a.addr.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    if e > 0 {
        bail!("{e} errors");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tofu::serve::api::measurements::{CYCLES_ABOVE_REF0, CYCLES_BELOW_REF0};
    use tofu_core::site::Site;

    /// Every rate's echoes, jitter included, fall in the window the server accepts for
    /// that rate, for the default site and for one with its own calibration.
    #[test]
    fn every_rate_is_sent_cycles_the_server_accepts() {
        let mut own = Site::default();
        for r in own.tof.ref0_cycles.values_mut() {
            *r += 1500.0;
        }
        for site in [Site::default(), own] {
            let json = serde_json::to_value(&site).unwrap();
            let base = echo_base_cycles(&json, UPLOAD_DISTANCE_M);
            for (rate, b) in RATES_MBPS.iter().zip(base) {
                let ref0 = site.tof.ref0_for(*rate).unwrap();
                for jitter in 0..7 {
                    let c = b + f64::from(jitter);
                    assert!(
                        (ref0 - CYCLES_BELOW_REF0..=ref0 + CYCLES_ABOVE_REF0).contains(&c),
                        "{c} cycles at {rate} Mb/s, ref0 {ref0}"
                    );
                    assert!(c > ref0, "a positive distance");
                }
            }
        }
    }
}
