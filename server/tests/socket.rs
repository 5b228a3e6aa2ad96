//! Real-socket tests: the `tofu` binary as a child process on 127.0.0.1:0, anchors
//! long-polling over TCP, and durability across SIGKILL.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tofu::serve::client::HttpClient;

const ADMIN: &str = "socket-test-admin";

/// Starts `tofu serve` and waits (generously) for `listening on http://ADDR`.
fn start(db: &str, extra: &[&str]) -> (Child, SocketAddr) {
    let web = std::env::temp_dir();
    let mut child = Command::new(env!("CARGO_BIN_EXE_tofu"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db", db, "--web-dir"])
        .arg(&web)
        .args(extra)
        .env("TOFU_ADMIN_TOKEN", ADMIN)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn tofu serve");
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(a) = line.strip_prefix("listening on http://") {
                let _ = tx.send(a.trim().to_string());
            }
        }
    });
    let addr = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("server did not start");
    (child, addr.parse().unwrap())
}

async fn req(
    c: &mut HttpClient,
    m: &str,
    p: &str,
    tok: Option<&str>,
    body: Option<Value>,
) -> (u16, Value) {
    let b = body.map(|v| v.to_string());
    let r = c.request(m, p, tok, b.as_deref()).await.expect("http");
    (r.status, r.json())
}

/// Ideal echoes (no noise) for a device at `p`: `ref0 + d / (metres per cycle)`.
fn echoes_for(
    site: &tofu_core::site::Site,
    anchor: &str,
    device: &str,
    p: (f64, f64),
    t0: f64,
) -> Vec<Value> {
    let a = site.anchor(anchor).unwrap();
    let dz = a.z - 1.2;
    let d = ((p.0 - a.x).powi(2) + (p.1 - a.y).powi(2) + dz * dz).sqrt();
    let mpc = site.tof.metres_per_cycle();
    (0..40)
        .map(|i| {
            let rate = [1.0, 2.0, 5.5, 11.0][i % 4];
            let ref0 = site.tof.ref0_for(rate).unwrap();
            json!({"device": device, "t": t0 + 0.001 * i as f64, "rate_mbps": rate, "cycles": (ref0 + d / mpc).round()})
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn end_to_end_with_long_polling_anchors() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("e2e.db");
    let (mut child, addr) = start(db.to_str().unwrap(), &["--cycle-s", "5"]);
    let mut c = HttpClient::new(addr);
    let (st, site_json) = req(&mut c, "GET", "/api/v1/site", None, None).await;
    assert_eq!(st, 200);
    let site: tofu_core::site::Site = serde_json::from_value(site_json).unwrap();
    let (st, dev) = req(&mut c, "POST", "/api/v1/devices", None, None).await;
    assert_eq!(st, 201);
    let (id, dtok) = (
        dev["id"].as_str().unwrap().to_string(),
        dev["token"].as_str().unwrap().to_string(),
    );
    let truth = (4.0, -12.0);
    let stop = Arc::new(AtomicBool::new(false));
    let mut anchors = Vec::new();
    for a in &site.anchors {
        let (st, r) = req(
            &mut c,
            "POST",
            "/api/v1/anchors",
            Some(ADMIN),
            Some(json!({"id": a.id})),
        )
        .await;
        assert_eq!(st, 201);
        let tok = r["token"].as_str().unwrap().to_string();
        let poll = format!("/api/v1/anchors/{}/ranging-requests", a.id);
        let (st, _) = req(
            &mut c,
            "GET",
            &format!("{poll}?timeout_s=0"),
            Some(&tok),
            None,
        )
        .await;
        assert_eq!(st, 200);
        let (site, aid, stop) = (site.clone(), a.id.clone(), stop.clone());
        anchors.push(tokio::spawn(async move {
            let mut c = HttpClient::new(addr);
            let mut answered = 0;
            while !stop.load(Ordering::Relaxed) {
                let (st, r) = req(
                    &mut c,
                    "GET",
                    &format!("{poll}?timeout_s=1"),
                    Some(&tok),
                    None,
                )
                .await;
                assert_eq!(st, 200, "{r}");
                for q in r["requests"].as_array().unwrap() {
                    let dev = q["device"].as_str().unwrap();
                    let m = echoes_for(&site, &aid, dev, truth, q["t_start"].as_f64().unwrap());
                    let (st, r) = req(
                        &mut c,
                        "POST",
                        "/api/v1/measurements",
                        Some(&tok),
                        Some(json!({"anchor": aid, "measurements": m})),
                    )
                    .await;
                    assert_eq!(st, 200, "{r}");
                    answered += 1;
                }
            }
            answered
        }));
    }
    for _ in 0..3 {
        let t = Instant::now();
        let (st, r) = req(
            &mut c,
            "POST",
            &format!("/api/v1/devices/{id}/fixes"),
            Some(&dtok),
            Some(json!({})),
        )
        .await;
        assert_eq!(st, 200, "{r}");
        assert!(
            t.elapsed() < Duration::from_millis(4500),
            "the cycle waited for its deadline although every anchor answered"
        );
        let f = &r["fix"];
        assert_eq!(f["anchors_used"].as_array().unwrap().len(), 8, "{r}");
        let err = (f["x"].as_f64().unwrap() - truth.0).hypot(f["y"].as_f64().unwrap() - truth.1);
        assert!(err < 1.0, "fix {err:.2} m off: {r}");
    }
    stop.store(true, Ordering::Relaxed);
    for a in anchors {
        assert_eq!(a.await.unwrap(), 3);
    }
    let (st, tr) = req(
        &mut c,
        "GET",
        &format!("/api/v1/devices/{id}/track"),
        Some(&dtok),
        None,
    )
    .await;
    assert_eq!(st, 200);
    assert_eq!(tr["fixes"].as_array().unwrap().len(), 3);
    assert_eq!(tr["echoes_requested"], 3 * 8 * 40);
    child.kill().unwrap();
    child.wait().unwrap();
}

/// The per-client registration limit over a real connection (the peer address is the key).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn device_registration_is_limited_per_client_address() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("reg.db");
    let args = ["--registration-rate", "1", "--registration-burst", "2"];
    let (mut child, addr) = start(db.to_str().unwrap(), &args);
    let mut c = HttpClient::new(addr);
    let mut codes = Vec::new();
    for _ in 0..3 {
        codes.push(req(&mut c, "POST", "/api/v1/devices", None, None).await.0);
    }
    let (st, admin) = req(&mut c, "POST", "/api/v1/devices", Some(ADMIN), None).await;
    let (_, body) = req(&mut c, "POST", "/api/v1/devices", None, None).await;
    child.kill().unwrap();
    let _ = child.wait();
    assert_eq!(codes, [201, 201, 429]);
    assert_eq!(st, 201, "the admin is not limited: {admin}");
    let e = body["error"].as_str().unwrap_or_default();
    assert!(
        e.contains("too many device registrations from 127.0.0.1"),
        "{body}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_acknowledged_echo_survives_sigkill() {
    // Both durability levels promise this (`normal` only loses data on power loss).
    for sync in ["full", "normal"] {
        sigkill_run(sync).await;
    }
}

async fn sigkill_run(sync: &str) {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("durable.db");
    let dbs = db.to_str().unwrap().to_string();
    // Rate limit off: four uploaders as fast as they can go.
    let (mut child, addr) = start(&dbs, &["--rate-limit", "0", "--sync", sync]);
    let mut c = HttpClient::new(addr);
    let (_, dev) = req(&mut c, "POST", "/api/v1/devices", None, None).await;
    let device = dev["id"].as_str().unwrap().to_string();
    let dtok = dev["token"].as_str().unwrap().to_string();
    let (st, a) = req(
        &mut c,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": "A1"})),
    )
    .await;
    assert_eq!(st, 201);
    let atok = a["token"].as_str().unwrap().to_string();
    let t0 = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
        - 10_000.0;
    // Four uploaders; each echo has a unique time. Killed while they are in flight.
    let mut tasks = Vec::new();
    for k in 0..4 {
        let (atok, device) = (atok.clone(), device.clone());
        tasks.push(tokio::spawn(async move {
            let mut c = HttpClient::new(addr);
            let mut acked = Vec::new();
            for b in 0..100_000u64 {
                let ts: Vec<f64> = (0..20)
                    .map(|i| t0 + (k as f64) * 1000.0 + (b * 20 + i) as f64 * 1e-5)
                    .collect();
                let m: Vec<Value> = ts
                    .iter()
                    .map(|t| json!({"device": device, "t": t, "rate_mbps": 11, "cycles": 19050}))
                    .collect();
                let body = json!({"anchor": "A1", "measurements": m}).to_string();
                match c
                    .request("POST", "/api/v1/measurements", Some(&atok), Some(&body))
                    .await
                {
                    Ok(r) if r.status == 200 => acked.extend(ts),
                    Ok(r) => panic!("upload failed: {} {}", r.status, r.body),
                    Err(_) => break, // the server is gone
                }
            }
            acked
        }));
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let mut acked = Vec::new();
    for t in tasks {
        acked.extend(t.await.unwrap());
    }
    assert!(
        acked.len() >= 100,
        "only {} echoes acknowledged before the kill",
        acked.len()
    );
    // Restart on the same database: registrations are still there.
    let (mut child, addr) = start(&dbs, &[]);
    let mut c = HttpClient::new(addr);
    let (st, _) = req(
        &mut c,
        "GET",
        &format!("/api/v1/devices/{device}/track"),
        Some(&dtok),
        None,
    )
    .await;
    assert_eq!(st, 200, "the device token did not survive the restart");
    let (st, _) = req(
        &mut c,
        "GET",
        "/api/v1/anchors/A1/ranging-requests?timeout_s=0",
        Some(&atok),
        None,
    )
    .await;
    assert_eq!(st, 200, "the anchor token did not survive the restart");
    child.kill().unwrap();
    child.wait().unwrap();
    let store = tofu::serve::store::SqliteStore::open(&dbs).unwrap();
    // Rows are keyed by their time in µs after t0 (JSON number parsing may move the last bit).
    let key = |t: f64| ((t - t0) * 1e6).round() as i64;
    let stored: std::collections::HashSet<i64> =
        tofu::serve::store::Store::echoes(&store, Some("A1"))
            .unwrap()
            .iter()
            .map(|r| key(r.t))
            .collect();
    let missing = acked.iter().filter(|t| !stored.contains(&key(**t))).count();
    eprintln!(
        "{} echoes acknowledged, {} stored, {missing} acknowledged but missing",
        acked.len(),
        stored.len()
    );
    assert_eq!(missing, 0);
}

/// SIGTERM while an admin stream is open: the stream ends, the server exits at once (it
/// waited for the stream's keep-alive before), and every fix answered 200 is in the
/// database (the fix log is written without waiting; it is drained before the exit).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_streams_and_keeps_every_answered_fix() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("term.db");
    let dbs = db.to_str().unwrap().to_string();
    let (mut child, addr) = start(&dbs, &["--demo", "--rate-limit", "0"]);
    let mut c = HttpClient::new(addr);
    let (_, dev) = req(&mut c, "POST", "/api/v1/devices", None, None).await;
    let device = dev["id"].as_str().unwrap().to_string();
    let dtok = dev["token"].as_str().unwrap().to_string();
    // An admin stream, read in the background until the server closes it.
    let mut sse = tokio::net::TcpStream::connect(addr).await.unwrap();
    sse.write_all(
        format!("GET /api/v1/stream?token={ADMIN} HTTP/1.1\r\nHost: x\r\nAccept: text/event-stream\r\n\r\n")
            .as_bytes(),
    )
    .await
    .unwrap();
    let reader = tokio::spawn(async move {
        let mut buf = vec![0u8; 4096];
        while let Ok(n) = sse.read(&mut buf).await {
            if n == 0 {
                break;
            }
        }
    });
    let mut answered = 0;
    for _ in 0..40 {
        let (st, _) = req(
            &mut c,
            "POST",
            &format!("/api/v1/devices/{device}/fixes"),
            Some(&dtok),
            Some(json!({})),
        )
        .await;
        assert_eq!(st, 200);
        answered += 1;
    }
    let t = Instant::now();
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
    let took = t.elapsed();
    assert!(status.success(), "exit status {status}");
    assert!(
        took < Duration::from_secs(5),
        "the server took {took:?} to stop with a stream open"
    );
    tokio::time::timeout(Duration::from_secs(5), reader)
        .await
        .expect("the stream was not closed")
        .unwrap();
    let store = tofu::serve::store::SqliteStore::open(&dbs).unwrap();
    let track =
        tofu::serve::store::Store::track(&store, &device, f64::NEG_INFINITY, 10_000).unwrap();
    assert_eq!(
        track.fixes.len(),
        answered,
        "answered fixes missing after SIGTERM"
    );
}

/// Reads from `s` until EOF or `limit`; the bytes read and whether the server closed.
async fn read_until_closed(s: &mut tokio::net::TcpStream, limit: Duration) -> (String, bool) {
    use tokio::io::AsyncReadExt;
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + limit;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&got).into_owned(), true),
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&got).into_owned(), false),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_and_idle_clients_are_timed_out() {
    use tokio::io::AsyncWriteExt;
    use tokio::net::TcpStream;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("slow.db");
    let args = [
        "--demo",
        "--header-timeout-s",
        "0.5",
        "--body-timeout-s",
        "0.5",
    ];
    let (mut child, addr) = start(db.to_str().unwrap(), &args);
    // Headers that never end: closed after the header timeout.
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n")
        .await
        .unwrap();
    let t0 = Instant::now();
    let (_, closed) = read_until_closed(&mut s, Duration::from_secs(5)).await;
    let slow_headers = (closed, t0.elapsed());
    // A kept-alive connection answered once, then idle: closed too.
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
        .await
        .unwrap();
    let t0 = Instant::now();
    let (answer, closed) = read_until_closed(&mut s, Duration::from_secs(5)).await;
    let idle = (answer, closed, t0.elapsed());
    // A body that stops short: 408, naming the flag.
    let mut c = HttpClient::new(addr);
    let (_, dev) = req(&mut c, "POST", "/api/v1/devices", None, None).await;
    let (id, token) = (dev["id"].as_str().unwrap(), dev["token"].as_str().unwrap());
    let mut s = TcpStream::connect(addr).await.unwrap();
    let head = format!(
        "POST /api/v1/devices/{id}/positions HTTP/1.1\r\nhost: x\r\nauthorization: Bearer \
         {token}\r\ncontent-type: application/json\r\ncontent-length: 100\r\n\r\n{{\"posit"
    );
    s.write_all(head.as_bytes()).await.unwrap();
    let (slow_body, _) = read_until_closed(&mut s, Duration::from_secs(5)).await;
    // A request that takes longer than the header timeout (a fix waits for its 0.8 s
    // cycle) is answered: only waiting for a request is timed.
    let t0 = Instant::now();
    let (fix_status, fix) = req(
        &mut c,
        "POST",
        &format!("/api/v1/devices/{id}/fixes"),
        Some(token),
        None,
    )
    .await;
    let fix_took = t0.elapsed();
    child.kill().unwrap();
    let _ = child.wait();
    assert!(
        slow_headers.0,
        "a client that never ends its headers was not closed"
    );
    assert!(
        slow_headers.1 < Duration::from_secs(4),
        "{:?}",
        slow_headers.1
    );
    assert!(idle.0.starts_with("HTTP/1.1 200"), "{}", idle.0);
    assert!(idle.1, "an idle kept-alive connection was not closed");
    assert!(slow_body.starts_with("HTTP/1.1 408"), "{slow_body}");
    assert!(slow_body.contains("--body-timeout-s"), "{slow_body}");
    assert_eq!(fix_status, 200, "{fix}");
    assert!(fix_took > Duration::from_millis(500), "{fix_took:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_per_address_are_bounded() {
    use tokio::io::AsyncWriteExt;
    use tokio::net::TcpStream;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("conns.db");
    let args = [
        "--max-connections-per-address",
        "3",
        "--header-timeout-s",
        "30",
    ];
    let (mut child, addr) = start(db.to_str().unwrap(), &args);
    let mut open = Vec::new();
    for _ in 0..3 {
        open.push(TcpStream::connect(addr).await.unwrap());
    }
    // Let the server accept all three before the fourth arrives.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut fourth = TcpStream::connect(addr).await.unwrap();
    let _ = fourth
        .write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
        .await;
    let (refused, refused_closed) = read_until_closed(&mut fourth, Duration::from_secs(5)).await;
    // One of the three still answers; once one closes, a new connection is served.
    open[0]
        .write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n")
        .await
        .unwrap();
    let (first, _) = read_until_closed(&mut open[0], Duration::from_secs(5)).await;
    drop(open.remove(0));
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut later = TcpStream::connect(addr).await.unwrap();
    later
        .write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n")
        .await
        .unwrap();
    let (again, _) = read_until_closed(&mut later, Duration::from_secs(5)).await;
    child.kill().unwrap();
    let _ = child.wait();
    assert!(
        refused_closed && refused.is_empty(),
        "the fourth connection got {refused:?}"
    );
    assert!(first.starts_with("HTTP/1.1 200"), "{first}");
    assert!(again.starts_with("HTTP/1.1 200"), "{again}");
}

/// Reads until the answer's head has come (or `limit`): its status line and headers.
async fn read_head(s: &mut tokio::net::TcpStream, limit: Duration) -> String {
    use tokio::io::AsyncReadExt;
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + limit;
    while !got.windows(4).any(|w| w == b"\r\n\r\n") {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, s.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => got.extend_from_slice(&buf[..n]),
            _ => break,
        }
    }
    String::from_utf8_lossy(&got).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bodies_are_judged_by_their_headers_first_and_share_a_memory_budget() {
    use tokio::io::AsyncWriteExt;
    use tokio::net::TcpStream;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("bodies.db");
    // The default 30 s body timeout: every answer below comes long before it.
    let (mut child, addr) = start(db.to_str().unwrap(), &[]);
    let mut c = HttpClient::new(addr);
    let (_, dev) = req(&mut c, "POST", "/api/v1/devices", None, None).await;
    let (id, token) = (
        dev["id"].as_str().unwrap().to_string(),
        dev["token"].as_str().unwrap().to_string(),
    );
    let positions = format!("/api/v1/devices/{id}/positions");
    // Headers that tell enough are answered before the body comes, without `100 Continue`.
    let head = |auth: &str, ctype: &str, len: usize| {
        format!(
            "POST {positions} HTTP/1.1\r\nhost: x\r\nauthorization: Bearer {auth}\r\n\
             content-type: {ctype}\r\ncontent-length: {len}\r\nexpect: 100-continue\r\n\r\n"
        )
    };
    let mut early = Vec::new();
    for (auth, ctype, len) in [
        ("no-such-token", "application/json", 1000),
        (token.as_str(), "text/plain", 1000),
        (token.as_str(), "application/json", 5_000_000),
    ] {
        let mut s = TcpStream::connect(addr).await.unwrap();
        s.write_all(head(auth, ctype, len).as_bytes())
            .await
            .unwrap();
        let t0 = Instant::now();
        early.push((
            read_head(&mut s, Duration::from_secs(10)).await,
            t0.elapsed(),
        ));
    }
    // A client that sends its request and shuts its side of the socket gets the answer.
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
        .await
        .unwrap();
    s.shutdown().await.unwrap();
    let (half_closed, _) = read_until_closed(&mut s, Duration::from_secs(5)).await;
    // 64 bodies of a MiB on their way fill the budget: the next is told to retry, and once
    // they are gone a body is read again.
    let mut stalled = Vec::new();
    for _ in 0..64 {
        let mut s = TcpStream::connect(addr).await.unwrap();
        let h = head(&token, "application/json", 1 << 20).replace("expect: 100-continue\r\n", "");
        s.write_all(h.as_bytes()).await.unwrap();
        s.write_all(b"{\"positions\": [").await.unwrap();
        stalled.push(s);
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let one = json!({"positions": [{"t": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64(), "x": 1.0, "y": 2.0, "cov_xx": 0.5, "cov_yy": 0.5}]});
    let mut c2 = HttpClient::new(addr);
    let (busy, busy_body) = req(&mut c2, "POST", &positions, Some(&token), Some(one.clone())).await;
    drop(stalled);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut c3 = HttpClient::new(addr);
    let (after, after_body) = req(&mut c3, "POST", &positions, Some(&token), Some(one)).await;
    child.kill().unwrap();
    let _ = child.wait();
    for ((answer, took), status) in early.iter().zip(["401", "415", "413"]) {
        assert!(
            answer.starts_with(&format!("HTTP/1.1 {status}")),
            "{status}: {answer}"
        );
        assert!(!answer.contains("100 Continue"), "{answer}");
        assert!(*took < Duration::from_secs(5), "{status} took {took:?}");
    }
    assert!(half_closed.starts_with("HTTP/1.1 200"), "{half_closed}");
    assert_eq!(busy, 503, "{busy_body}");
    assert!(
        busy_body["error"].as_str().unwrap().contains("MiB"),
        "{busy_body}"
    );
    assert_eq!(after, 200, "{after_body}");
}
