//! `oneshot` tests of every endpoint and its error paths (no socket).

mod common;

use axum::body::Body;
use axum::http::StatusCode;
use common::*;
use serde_json::{json, Value};
use tofu::serve::config::Config;

fn echo(device: &str, t: f64, rate: f64, cycles: f64) -> Value {
    json!({"device": device, "t": t, "rate_mbps": rate, "cycles": cycles})
}

/// One anchor's answer to a ranging request from `t0` (Unix s): 40 echoes 1 ms apart, ten at
/// each of the four rates, 7 cycles over the demo site's ref0s.
fn echo_batch(device: &str, t0: f64) -> Vec<Value> {
    (0..40)
        .map(|i| {
            echo(
                device,
                t0 + 0.001 * i as f64,
                [1.0, 2.0, 5.5, 11.0][i % 4],
                [27915.0, 23001.0, 19939.0, 19047.0][i % 4],
            )
        })
        .collect()
}

#[tokio::test]
async fn health_metrics_openapi_site() {
    let s = server(false);
    let r = call(&s.app, "GET", "/healthz", None, None).await;
    assert_eq!(r.status, 200);
    assert_eq!(r.body["status"], "ok");
    let r = call(&s.app, "GET", "/api/v1/site", None, None).await;
    assert_eq!(r.status, 200);
    assert_eq!(r.body["anchors"].as_array().unwrap().len(), 8);
    assert!(r.body["tof"]["ref0_cycles"]["11"].is_number());
    let r = call(&s.app, "GET", "/openapi.json", None, None).await;
    assert_eq!(r.status, 200);
    for p in [
        "/api/v1/devices/{id}/fixes",
        "/api/v1/measurements",
        "/api/v1/stream",
        "/api/v1/demo/walk",
    ] {
        assert!(
            r.body["paths"][p].is_object(),
            "{p} missing in the OpenAPI document"
        );
    }
    let bearer = &r.body["components"]["securitySchemes"]["bearer"];
    assert_eq!(bearer["type"], "http", "{}", r.body["components"]);
    assert_eq!(bearer["scheme"], "bearer");
    let r = call(&s.app, "GET", "/metrics", None, None).await;
    assert_eq!(r.status, 200);
    for m in [
        "tofu_fixes_computed_total",
        "tofu_echoes_ingested_total",
        "tofu_ranging_cycles_total",
        "tofu_http_requests_total{method=\"GET\",route=\"/healthz\",status=\"200\"} 1",
        "tofu_http_request_duration_seconds_bucket",
        "tofu_fix_compute_seconds_count",
    ] {
        assert!(r.text.contains(m), "{m} missing:\n{}", r.text);
    }
}

#[tokio::test]
async fn site_edits_need_the_admin() {
    let s = server(false);
    let site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    let (_, dt) = device(&s.app).await;
    call(&s.app, "PUT", "/api/v1/site", None, Some(site.clone()))
        .await
        .assert_error(401, None, None);
    call(&s.app, "PUT", "/api/v1/site", Some(&dt), Some(site.clone()))
        .await
        .assert_error(403, None, None);
    let mut edited = site.clone();
    edited["name"] = json!("renamed");
    let r = call(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(edited)).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(
        call(&s.app, "GET", "/api/v1/site", None, None).await.body["name"],
        "renamed"
    );
    call(
        &s.app,
        "PUT",
        "/api/v1/site",
        Some(ADMIN),
        Some(json!({"anchors": 3})),
    )
    .await
    .assert_error(400, None, None);
}

#[tokio::test]
async fn device_registration_open_and_closed() {
    let s = server(false);
    let (a, ta) = device(&s.app).await;
    let (b, tb) = device(&s.app).await;
    assert_ne!(a, b);
    assert_ne!(ta, tb);
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.closed_registration = true;
    let c = server_with(cfg, false);
    let r = call(&c.app, "POST", "/api/v1/devices", None, None).await;
    r.assert_error(401, None, None);
    let e = r.body["error"].as_str().unwrap();
    assert!(
        e.contains("registration is closed") && e.contains("admin"),
        "{e}"
    );
    let (_, dt) = {
        let r = call(&c.app, "POST", "/api/v1/devices", Some(ADMIN), None).await;
        assert_eq!(r.status, StatusCode::CREATED);
        (
            r.body["id"].clone(),
            r.body["token"].as_str().unwrap().to_string(),
        )
    };
    call(&c.app, "POST", "/api/v1/devices", Some(&dt), None)
        .await
        .assert_error(403, None, None);
}

/// Registration takes no fields, but its body follows the API's rules: none, or a JSON
/// object sent as JSON; anything else is refused and registers nothing.
#[tokio::test]
async fn a_registration_body_must_be_a_json_object() {
    let s = server(false);
    let post = |ct: Option<&'static str>, body: &'static str| {
        let app = s.app.clone();
        async move { call_typed(&app, "POST", "/api/v1/devices", None, ct, Body::from(body)).await }
    };
    post(Some("text/plain"), "garbage")
        .await
        .assert_error(415, None, None);
    post(None, "garbage").await.assert_error(415, None, None);
    post(Some("application/json"), "garbage")
        .await
        .assert_error(400, None, None);
    post(Some("application/json"), "[1]")
        .await
        .assert_error(400, None, None);
    assert_eq!(s.state.store.devices().unwrap().len(), 0);
    assert_eq!(post(Some("application/json"), "{}").await.status, 201);
    assert_eq!(
        post(None, "").await.status,
        201,
        "an empty body needs no type"
    );
    assert_eq!(s.state.store.devices().unwrap().len(), 2);
}

#[tokio::test]
async fn anchor_registration() {
    let s = server(false);
    let (_, dt) = device(&s.app).await;
    let a1 = json!({"id": "A1"});
    // (token, body, status, field named by the error)
    let cases: [(Option<&str>, Value, u16, Option<&str>); 8] = [
        (None, a1.clone(), 401, None),
        (Some("nope"), a1.clone(), 401, None),
        (Some(&dt), a1, 403, None),
        (Some(ADMIN), json!({}), 400, Some("id")),
        (Some(ADMIN), json!({"id": "a b"}), 400, Some("id")),
        (Some(ADMIN), json!({"id": "Z9"}), 400, Some("x")),
        (Some(ADMIN), json!({"id": "Z9", "x": 1.0}), 400, Some("y")),
        (
            Some(ADMIN),
            json!({"id": "Z9", "x": "1", "y": 2}),
            400,
            Some("x"),
        ),
    ];
    for (token, body, status, field) in cases {
        let r = call(&s.app, "POST", "/api/v1/anchors", token, Some(body)).await;
        r.assert_error(status, field, None);
    }
    let t1 = anchor(&s.app, "A1").await;
    let r = call(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": "Z9", "x": 1.5, "y": -2.0, "z": 2.5})),
    )
    .await;
    assert_eq!(r.status, 201, "{}", r.text);
    let site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    assert!(site["anchors"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a["id"] == "Z9" && a["x"] == 1.5));
    // Re-registering rotates the token: the old one stops working.
    let t1b = anchor(&s.app, "A1").await;
    let poll = "/api/v1/anchors/A1/ranging-requests?timeout_s=0";
    call(&s.app, "GET", poll, Some(&t1), None)
        .await
        .assert_error(401, None, None);
    let r = call(&s.app, "GET", poll, Some(&t1b), None).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["requests"], json!([]));
    call(
        &s.app,
        "GET",
        "/api/v1/anchors/A2/ranging-requests?timeout_s=0",
        Some(&t1b),
        None,
    )
    .await
    .assert_error(403, None, None);
    call(
        &s.app,
        "GET",
        "/api/v1/anchors/A1/ranging-requests?timeout_s=999",
        Some(&t1b),
        None,
    )
    .await
    .assert_error(400, Some("timeout_s"), None);
    call(
        &s.app,
        "GET",
        "/api/v1/anchors/NOPE/ranging-requests?timeout_s=0",
        Some(ADMIN),
        None,
    )
    .await
    .assert_error(404, None, None);
}

#[tokio::test]
async fn measurements_are_validated_and_all_or_nothing() {
    let s = server(false);
    let (d, dt) = device(&s.app).await;
    let a1 = anchor(&s.app, "A1").await;
    let t = T0 - 1.0;
    let good: Vec<Value> = (0..5)
        .map(|i| echo(&d, t + 0.01 * i as f64, 11.0, 19050.0))
        .collect();
    let up = |anchor: &str, m: Vec<Value>| Some(json!({"anchor": anchor, "measurements": m}));
    let post = |tok: Option<&str>, b: Option<Value>| {
        let app = s.app.clone();
        let tok = tok.map(str::to_string);
        async move { call(&app, "POST", "/api/v1/measurements", tok.as_deref(), b).await }
    };
    post(None, up("A1", good.clone()))
        .await
        .assert_error(401, None, None);
    post(Some(&dt), up("A1", good.clone()))
        .await
        .assert_error(403, None, None);
    post(Some(&a1), up("A2", good.clone()))
        .await
        .assert_error(403, None, None);
    post(Some(ADMIN), up("Q7", good.clone()))
        .await
        .assert_error(400, Some("anchor"), None);
    post(Some(&a1), Some(json!({"anchor": "A1"})))
        .await
        .assert_error(400, Some("measurements"), None);
    post(Some(&a1), Some(json!({"anchor": "A1", "measurements": {}})))
        .await
        .assert_error(400, Some("measurements"), None);
    let bad_cases: Vec<(Value, &str)> = vec![
        (echo(&d, t, 3.0, 19050.0), "rate_mbps"),
        (echo(&d, t, 11.0, 1.0), "cycles"),
        (echo(&d, t, 11.0, 1e9), "cycles"),
        (echo(&d, T0 + 3600.0, 11.0, 19050.0), "t"),
        (echo(&d, 12.5, 11.0, 19050.0), "t"),
        (
            json!({"device": d, "t": "soon", "rate_mbps": 11, "cycles": 19050}),
            "t",
        ),
        (json!({"device": d, "t": t, "rate_mbps": 11}), "cycles"),
        (
            json!({"device": d, "t": t, "rate_mbps": null, "cycles": 19050}),
            "rate_mbps",
        ),
        (echo("d-unknown", t, 11.0, 19050.0), "device"),
        (json!({"t": t, "rate_mbps": 11, "cycles": 19050}), "device"),
    ];
    for (bad, field) in bad_cases {
        let mut m = good.clone();
        m.insert(3, bad.clone());
        let r = post(Some(&a1), up("A1", m)).await;
        r.assert_error(400, Some(&format!("measurements[3].{field}")), Some(3));
    }
    let r = post(Some(&a1), up("A1", vec![json!(7)])).await;
    r.assert_error(400, Some("measurements[0]"), Some(0));
    assert_eq!(
        s.state.store.echoes(None).unwrap().len(),
        0,
        "a bad batch stored something"
    );
    let big: Vec<Value> = (0..10_001).map(|_| echo(&d, t, 11.0, 19050.0)).collect();
    post(Some(&a1), up("A1", big))
        .await
        .assert_error(400, Some("measurements"), None);
    let huge = format!(
        "{{\"anchor\":\"A1\",\"measurements\":[],\"pad\":\"{}\"}}",
        "x".repeat(1 << 20)
    );
    let r = call_raw(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        Body::from(huge),
    )
    .await;
    r.assert_error(413, None, None);
    let r = call_raw(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        Body::from("{not json"),
    )
    .await;
    r.assert_error(400, None, None);
    let r = post(Some(&a1), up("A1", good.clone())).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["stored"], 5);
    let r = post(Some(ADMIN), up("A2", good.clone())).await;
    assert_eq!(
        r.status, 200,
        "the admin may upload for any anchor: {}",
        r.text
    );
    let rows = s.state.store.echoes(Some("A1")).unwrap();
    assert_eq!(rows.len(), 5);
    assert_eq!(
        (rows[0].device.as_str(), rows[0].rate_mbps, rows[0].cycles),
        (d.as_str(), 11.0, 19050.0)
    );
    let m = call(&s.app, "GET", "/metrics", None, None).await.text;
    assert!(m.contains("tofu_echoes_ingested_total 10"), "{m}");
}

/// Huge numbers in error texts print compactly (a `cycles` of 1e300 printed 301 digits and
/// the cut hid the rest of the message), and a time too far ahead says the limit and whose
/// clock it is measured on.
#[tokio::test]
async fn error_texts_print_huge_numbers_compactly_and_name_the_time_limit() {
    let s = server(false);
    let (d, _) = device(&s.app).await;
    let a1 = anchor(&s.app, "A1").await;
    let up = |m: Value| Some(json!({"anchor": "A1", "measurements": [m]}));
    let r = call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        up(echo(&d, T0, 11.0, 1e300)),
    )
    .await;
    r.assert_error(400, Some("measurements[0].cycles"), Some(0));
    let e = r.body["error"].as_str().unwrap();
    assert!(
        e.starts_with("1e300 cycles is outside the plausible"),
        "{e}"
    );
    assert!(e.ends_with("+ 6000)"), "the message was cut: {e}");
    let r = call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        up(echo(&d, T0 + 301.0, 11.0, 19050.0)),
    )
    .await;
    r.assert_error(400, Some("measurements[0].t"), Some(0));
    let e = r.body["error"].as_str().unwrap();
    assert!(e.contains("301 s ahead of the server's clock"), "{e}");
    assert!(e.contains("at most 300 s ahead"), "{e}");
}

#[tokio::test]
async fn demo_fix_has_the_stable_shape_and_devices_are_isolated() {
    let s = server(true);
    let (d, dt) = device(&s.app).await;
    let (e, et) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/fixes");
    call(&s.app, "POST", &url, None, Some(json!({})))
        .await
        .assert_error(401, None, None);
    call(&s.app, "POST", &url, Some(&et), Some(json!({})))
        .await
        .assert_error(403, None, None);
    call(
        &s.app,
        "POST",
        "/api/v1/devices/d-none/fixes",
        Some(ADMIN),
        Some(json!({})),
    )
    .await
    .assert_error(404, None, None);
    call(&s.app, "POST", &url, Some(&dt), Some(json!({"t": "now"})))
        .await
        .assert_error(400, Some("t"), None);
    call(&s.app, "POST", &url, Some(&dt), Some(json!([1])))
        .await
        .assert_error(400, None, None);
    let r = call(&s.app, "POST", &url, Some(&dt), Some(json!({"t": T0}))).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let fix = r.body["fix"].as_object().unwrap();
    let mut keys: Vec<&str> = fix.keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "anchors_used",
            "cov",
            "measured_s_before_response",
            "ranges",
            "x",
            "y"
        ]
    );
    assert_eq!(r.body.as_object().unwrap().len(), 1);
    assert!(fix["anchors_used"].as_array().unwrap().len() >= 3);
    let cov = &fix["cov"];
    assert!(cov[0][0].as_f64().unwrap() > 0.0 && cov[0][1] == cov[1][0]);
    let rg = &fix["ranges"][0];
    assert!(rg["anchor"].is_string() && rg["distance_m"].is_number() && rg["std_m"].is_number());
    // Extension: when each anchor ranged, within the cycle before the response.
    for rg in fix["ranges"].as_array().unwrap() {
        let ago = rg["measured_s_before_response"].as_f64().unwrap();
        assert!((0.0..=0.8 + 1e-9).contains(&ago), "{ago}");
    }
    let mb = fix["measured_s_before_response"].as_f64().unwrap();
    assert!((0.0..=0.8).contains(&mb), "{mb}");
    assert!(r.headers.get("server-timing").is_some());
    // The admin may ask for any device; the other device sees only its own track.
    let r = call(&s.app, "POST", &url, Some(ADMIN), None).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let r = call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{d}/track"),
        Some(&dt),
        None,
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["fixes"].as_array().unwrap().len(), 2);
    assert!(r.body["echoes_requested"].as_u64().unwrap() > 100);
    call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{d}/track"),
        Some(&et),
        None,
    )
    .await
    .assert_error(403, None, None);
    call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{d}/track?since=x"),
        Some(&dt),
        None,
    )
    .await
    .assert_error(400, Some("since"), None);
    let r = call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{e}/track?since=0&limit=5"),
        Some(&et),
        None,
    )
    .await;
    assert_eq!(r.body["fixes"], json!([]));
    let rows = s.state.store.echoes(None).unwrap();
    assert!(rows
        .iter()
        .all(|r| r.source == "virtual" && r.device == d && r.cycle.is_some()));
    let m = call(&s.app, "GET", "/metrics", None, None).await.text;
    assert!(
        m.contains("tofu_fixes_computed_total 2") && m.contains("tofu_ranging_cycles_total 2"),
        "{m}"
    );
}

/// On a demo of FTM anchors whose biases the site lacks, every range of a fix answer says
/// so (`bias_unknown`, an extension), and the testbed's ToF ranges never do.
#[tokio::test]
async fn ranges_of_uncalibrated_anchors_say_so() {
    use tofu::serve::config::builtin_site;
    use tofu_core::sim::Scenario;
    for (scenario, unknown) in [
        (Scenario::RandomFloorFtm, true),
        (Scenario::ThesisTestbed, false),
    ] {
        let mut cfg = Config::for_tests(true, ADMIN);
        cfg.scenario = scenario;
        cfg.site = builtin_site(0, scenario);
        let s = server_with(cfg, false);
        let (d, dt) = device(&s.app).await;
        let url = format!("/api/v1/devices/{d}/fixes");
        let r = call(&s.app, "POST", &url, Some(&dt), Some(json!({"t": T0}))).await;
        let ranges = if r.status == StatusCode::OK {
            r.body["fix"]["ranges"].clone()
        } else {
            assert_eq!(r.status, StatusCode::SERVICE_UNAVAILABLE, "{}", r.text);
            r.body["ranges"].clone()
        };
        let ranges = ranges.as_array().unwrap();
        assert!(!ranges.is_empty(), "{scenario}: {}", r.text);
        for rg in ranges {
            assert_eq!(
                rg.get("bias_unknown").is_some(),
                unknown,
                "{scenario}: {rg}"
            );
            if unknown {
                assert_eq!(rg["bias_unknown"], json!(true));
            }
        }
    }
}

#[tokio::test]
async fn no_anchors_answers_503_with_ranges() {
    let s = server(false);
    let (d, dt) = device(&s.app).await;
    let r = call(
        &s.app,
        "POST",
        &format!("/api/v1/devices/{d}/fixes"),
        Some(&dt),
        None,
    )
    .await;
    assert_eq!(r.status, 503, "{}", r.text);
    let mut keys: Vec<&str> = r
        .body
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort();
    assert_eq!(keys, ["error", "measured_s_before_response", "ranges"]);
    assert_eq!(r.body["ranges"], json!([]));
}

/// Two anchors long-poll, answer the cycle, and the fix fails with their two ranges
/// (real clock: the cycle closes as soon as both answered).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_polling_anchors_give_503_with_two_ranges() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cycle_s = 5.0;
    let s = server_with(cfg, true);
    let (d, dt) = device(&s.app).await;
    let mut polls = Vec::new();
    for id in ["A1", "A2"] {
        let tok = anchor(&s.app, id).await;
        // Mark the anchor active, then long-poll for the request.
        call(
            &s.app,
            "GET",
            &format!("/api/v1/anchors/{id}/ranging-requests?timeout_s=0"),
            Some(&tok),
            None,
        )
        .await;
        let app = s.app.clone();
        let d = d.clone();
        polls.push(tokio::spawn(async move {
            let r = call(
                &app,
                "GET",
                &format!("/api/v1/anchors/{id}/ranging-requests?timeout_s=30"),
                Some(&tok),
                None,
            )
            .await;
            assert_eq!(r.status, 200, "{}", r.text);
            let req = &r.body["requests"][0];
            assert_eq!(req["device"].as_str(), Some(d.as_str()));
            let t0 = req["t_start"].as_f64().unwrap();
            let m = echo_batch(&d, t0);
            let r = call(
                &app,
                "POST",
                "/api/v1/measurements",
                Some(&tok),
                Some(json!({"anchor": id, "measurements": m})),
            )
            .await;
            assert_eq!(r.status, 200, "{}", r.text);
        }));
    }
    let t = std::time::Instant::now();
    let r = call(
        &s.app,
        "POST",
        &format!("/api/v1/devices/{d}/fixes"),
        Some(&dt),
        None,
    )
    .await;
    assert_eq!(r.status, 503, "{}", r.text);
    assert!(
        t.elapsed().as_secs_f64() < 4.5,
        "the cycle did not close when both anchors answered"
    );
    let ranges = r.body["ranges"].as_array().unwrap();
    assert_eq!(ranges.len(), 2, "{}", r.text);
    assert!(
        r.body["error"]
            .as_str()
            .unwrap()
            .contains("2 usable anchors"),
        "{}",
        r.text
    );
    for p in polls {
        p.await.unwrap();
    }
    let rows = s.state.store.echoes(None).unwrap();
    assert_eq!(rows.len(), 80);
    assert!(rows.iter().all(|r| r.cycle == Some(1)));
}

/// An anchor whose clock is 3 s ahead of the server's stamps its echoes outside the open
/// cycle's window: its upload says how many and by how much, and the 503 of the fix that
/// lacks it names it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn echoes_outside_the_cycle_window_are_reported_and_named() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cycle_s = 1.0;
    let s = server_with(cfg, true);
    let (d, dt) = device(&s.app).await;
    let mut polls = Vec::new();
    for (id, clock_ahead_s) in [("A1", 0.0), ("A2", 0.0), ("A3", 3.0)] {
        let tok = anchor(&s.app, id).await;
        let url = format!("/api/v1/anchors/{id}/ranging-requests?timeout_s=0");
        assert_eq!(
            call(&s.app, "GET", &url, Some(&tok), None).await.status,
            200
        );
        let app = s.app.clone();
        let d = d.clone();
        polls.push(tokio::spawn(async move {
            let url = format!("/api/v1/anchors/{id}/ranging-requests?timeout_s=30");
            let r = call(&app, "GET", &url, Some(&tok), None).await;
            let t0 = r.body["requests"][0]["t_start"].as_f64().expect(&r.text);
            let m = echo_batch(&d, t0 + clock_ahead_s);
            let body = json!({"anchor": id, "measurements": m});
            let r = call(&app, "POST", "/api/v1/measurements", Some(&tok), Some(body)).await;
            assert_eq!(r.status, 200, "{}", r.text);
            (id, t0, r.body)
        }));
    }
    let url = format!("/api/v1/devices/{d}/fixes");
    let f = call(&s.app, "POST", &url, Some(&dt), None).await;
    assert_eq!(f.status, 503, "{}", f.text);
    let error = f.body["error"].as_str().unwrap();
    assert!(error.contains("2 usable anchors"), "{error}");
    assert!(
        error.contains("echoes of A3 were stamped outside this cycle")
            && error.contains("A3's clock is at least 2.00 s ahead of the server's"),
        "the 503 does not name A3: {error}"
    );
    assert!(
        !error.contains("A1 (") && !error.contains("A2 ("),
        "{error}"
    );
    for p in polls {
        let (id, t0, body) = p.await.unwrap();
        if id != "A3" {
            assert_eq!(body, json!({"stored": 40, "joined": 40}), "{id}");
            continue;
        }
        assert_eq!(body["stored"], 40, "{body}");
        assert_eq!(body["joined"], 0, "{body}");
        assert_eq!(body["outside_cycle"], 40, "{body}");
        let w = body["warning"].as_str().unwrap_or_default();
        // The cycle ends 1 s after t0: the echoes lie 2.00 to 2.04 s after it.
        assert!(
            w.contains(&format!("{t0:.3} to {:.3} Unix s", t0 + 1.0)),
            "{w}"
        );
        assert!(w.contains("2.00 to 2.04 s after its end"), "{w}");
        assert!(w.contains("at least 2.00 s ahead of the server's"), "{w}");
    }
}

#[tokio::test]
async fn positions_motion_and_the_admin_stream() {
    let s = server(false);
    let (d, dt) = device(&s.app).await;
    let (_, et) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/positions");
    let p = |t: f64| json!({"t": t, "x": 1.0, "y": -2.0, "cov": [[0.5, 0.1], [0.1, 0.4]]});
    call(
        &s.app,
        "POST",
        &url,
        Some(&et),
        Some(json!({"positions": [p(T0)]})),
    )
    .await
    .assert_error(403, None, None);
    call(
        &s.app,
        "POST",
        &url,
        Some(&dt),
        Some(json!({"positions": [p(T0), {"t": T0, "x": 1}]})),
    )
    .await
    .assert_error(400, Some("positions[1].y"), Some(1));
    call(
        &s.app,
        "POST",
        &url,
        Some(&dt),
        Some(json!({"positions": [p(T0), {"t": T0, "x": 1, "y": 2, "cov": [[-1, 0], [0, 1]]}]})),
    )
    .await
    .assert_error(400, Some("positions[1].cov"), Some(1));
    call(
        &s.app,
        "POST",
        &url,
        Some(&dt),
        Some(json!({"positions": [{"t": T0, "x": 1, "y": 2, "cov_xx": 1}]})),
    )
    .await
    .assert_error(400, Some("positions[0].cov_yy"), Some(0));
    call(&s.app, "POST", &url, Some(&dt), Some(json!({"nothing": 1})))
        .await
        .assert_error(400, Some("positions"), None);
    let r = call(
        &s.app,
        "POST",
        &url,
        Some(&dt),
        Some(json!({"positions": [p(T0 - 1.0), p(T0)]})),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["stored"], 2);
    let r = call(
        &s.app,
        "POST",
        &url,
        Some(&dt),
        Some(json!({"t": T0, "x": 3, "y": 4, "cov_xx": 1, "cov_yy": 1})),
    )
    .await;
    assert_eq!(r.body["stored"], 1, "{}", r.text);
    let r = call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{d}/track"),
        Some(&dt),
        None,
    )
    .await;
    assert_eq!(
        r.body["positions"].as_array().unwrap().len(),
        3,
        "{}",
        r.text
    );

    let murl = format!("/api/v1/devices/{d}/motion");
    let r = call(
        &s.app,
        "POST",
        &murl,
        Some(&dt),
        Some(json!({"reports": [{"t": T0, "speed_mps": 1.2, "heading_rad": 0.3}]})),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    let r = call(
        &s.app,
        "POST",
        &murl,
        Some(&dt),
        Some(json!({"t": T0, "speed_mps": 1.1})),
    )
    .await;
    assert_eq!(r.body["stored"], 1, "{}", r.text);
    call(
        &s.app,
        "POST",
        &murl,
        Some(&dt),
        Some(json!({"reports": [{"t": T0, "speed_mps": -1}]})),
    )
    .await
    .assert_error(400, Some("reports[0].speed_mps"), Some(0));
    call(&s.app, "POST", &murl, Some(&et), Some(json!({"t": T0})))
        .await
        .assert_error(403, None, None);

    call(&s.app, "GET", "/api/v1/stream", None, None)
        .await
        .assert_error(401, None, None);
    call(&s.app, "GET", "/api/v1/stream", Some(&dt), None)
        .await
        .assert_error(403, None, None);
    let req = axum::http::Request::get(format!("/api/v1/stream?token={ADMIN}"))
        .body(Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(s.app.clone(), req)
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    assert!(resp.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/event-stream"));
    let mut body = resp.into_body().into_data_stream();
    let first = futures_util::StreamExt::next(&mut body)
        .await
        .unwrap()
        .unwrap();
    let text = String::from_utf8_lossy(&first);
    assert!(
        text.contains("event: position") && text.contains(&d) && text.contains("\"x\":3"),
        "{text}"
    );
}

#[tokio::test]
async fn demo_walk_streams_trace_lines() {
    let off = server(false);
    let (d0, t0) = device(&off.app).await;
    call(
        &off.app,
        "GET",
        &format!("/api/v1/demo/walk?device={d0}"),
        Some(&t0),
        None,
    )
    .await
    .assert_error(404, None, None);
    let s = server(true);
    let (d, dt) = device(&s.app).await;
    let (_, et) = device(&s.app).await;
    call(&s.app, "GET", "/api/v1/demo/walk", Some(&dt), None)
        .await
        .assert_error(400, Some("device"), None);
    call(
        &s.app,
        "GET",
        &format!("/api/v1/demo/walk?device={d}"),
        Some(&et),
        None,
    )
    .await
    .assert_error(403, None, None);
    let req = axum::http::Request::get(format!("/api/v1/demo/walk?device={d}&token={dt}"))
        .body(Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(s.app.clone(), req)
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    let mut body = resp.into_body().into_data_stream();
    let mut text = String::new();
    // The manual clock moves 50 ms per chunk: 2 s of walk.
    for _ in 0..40 {
        let c = futures_util::StreamExt::next(&mut body)
            .await
            .unwrap()
            .unwrap();
        text.push_str(&String::from_utf8_lossy(&c));
    }
    let events = tofu_core::trace::parse_trace(&text).unwrap();
    let last_t = events.last().unwrap().t;
    assert!(last_t > 1.9, "40 chunks held only {last_t} s of walk");
    assert!(events
        .iter()
        .any(|e| matches!(e.kind, tofu_core::EventKind::TruthPosition { .. })));
    assert!(events
        .iter()
        .any(|e| matches!(e.kind, tofu_core::EventKind::Accel(_))));
    // Exactly the first 2 s of `tofu simulate` with the same seed and scenario.
    let sim = tofu_core::sim::simulate(
        0,
        tofu_core::sim::Scenario::ThesisTestbed,
        &Default::default(),
    );
    let expect: Vec<_> = sim
        .events
        .iter()
        .filter(|e| e.t <= last_t)
        .cloned()
        .collect();
    assert_eq!(events, expect);
}

/// The next chunk of a streamed body (None: it ended); panics on a stream error.
async fn next(b: &mut axum::body::BodyDataStream) -> Option<axum::body::Bytes> {
    futures_util::StreamExt::next(b)
        .await
        .map(|c| c.expect("the stream failed"))
}

/// A second walk of a device takes its walker over, and the first stream ends (its fixes
/// would range the new walk, metres off the old one's lines); the new one streams on.
#[tokio::test]
async fn a_second_demo_walk_ends_the_first_stream() {
    let s = server(true);
    let (d, dt) = device(&s.app).await;
    let (e, et) = device(&s.app).await;
    let open = |dev: &str, tok: &str| {
        let req = axum::http::Request::get(format!("/api/v1/demo/walk?device={dev}&token={tok}"))
            .body(Body::empty())
            .unwrap();
        let app = s.app.clone();
        async move {
            let resp = tower::ServiceExt::oneshot(app, req).await.unwrap();
            assert_eq!(resp.status(), 200);
            resp.into_body().into_data_stream()
        }
    };
    let mut first = open(&d, &dt).await;
    let mut other = open(&e, &et).await;
    for _ in 0..5 {
        assert!(next(&mut first).await.is_some());
    }
    let first_walker = s.state.demo.as_ref().unwrap().walker(&d, T0);
    let mut second = open(&d, &dt).await;
    assert!(next(&mut second).await.is_some());
    assert!(
        next(&mut first).await.is_none(),
        "the first walk still streams after a second one took its walker"
    );
    let now = s.state.clock.now();
    let demo = s.state.demo.as_ref().unwrap();
    assert!(!std::sync::Arc::ptr_eq(
        &demo.walker(&d, now),
        &first_walker
    ));
    for _ in 0..5 {
        assert!(next(&mut second).await.is_some(), "the second walk ended");
        assert!(
            next(&mut other).await.is_some(),
            "another device's walk ended"
        );
    }
}

#[tokio::test]
async fn rate_limit_cors_and_static_files() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("index.html"), "<h1>tofu</h1>").unwrap();
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.rate_limit_per_s = 2.0;
    cfg.web_dir = dir.path().to_path_buf();
    let s = server_with(cfg, false);
    let (d, dt) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/track");
    let codes: Vec<u16> = {
        let mut v = Vec::new();
        for _ in 0..6 {
            v.push(
                call(&s.app, "GET", &url, Some(&dt), None)
                    .await
                    .status
                    .as_u16(),
            );
        }
        v
    };
    assert_eq!(codes, [200, 200, 200, 200, 429, 429]);
    s.clock.as_ref().unwrap().advance_to(T0 + 1.0);
    assert_eq!(call(&s.app, "GET", &url, Some(&dt), None).await.status, 200);
    let req = axum::http::Request::get("/healthz")
        .header("origin", "https://evil.example")
        .body(Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(s.app.clone(), req)
        .await
        .unwrap();
    assert!(resp.headers().get("access-control-allow-origin").is_none());
    let r = call(&s.app, "GET", "/", None, None).await;
    assert_eq!(r.status, 200);
    assert!(r.text.contains("<h1>tofu</h1>"));
    assert_eq!(
        call(&s.app, "GET", "/nope.js", None, None).await.status,
        404
    );
}

#[tokio::test]
async fn an_allowed_origin_may_read_the_date_and_retry_after() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cors_origins = vec!["https://app.example".to_string()];
    let s = server_with(cfg, false);
    let req = axum::http::Request::get("/healthz")
        .header("origin", "https://app.example")
        .body(Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(s.app.clone(), req)
        .await
        .unwrap();
    let h = resp.headers();
    assert_eq!(h["access-control-allow-origin"], "https://app.example");
    let exposed = h["access-control-expose-headers"]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    assert!(
        exposed.contains("date") && exposed.contains("retry-after"),
        "{exposed}"
    );
}

#[tokio::test]
async fn echoes_are_checked_against_their_own_rate() {
    let s = server(false);
    let (d, _) = device(&s.app).await;
    let a1 = anchor(&s.app, "A1").await;
    let t = T0 - 1.0;
    let up = |m: Vec<Value>| Some(json!({"anchor": "A1", "measurements": m}));
    // Within the 1 Mb/s window (ref0 ≈ 27915) but ~25 km past 11 Mb/s's (ref0 ≈ 19047), and
    // the other way round.
    for (rate, cycles) in [(11.0, 33_908.0), (1.0, 14_040.0)] {
        call(
            &s.app,
            "POST",
            "/api/v1/measurements",
            Some(&a1),
            up(vec![echo(&d, t, rate, cycles)]),
        )
        .await
        .assert_error(400, Some("measurements[0].cycles"), Some(0));
    }
    // No cycle is open: stored, none joined.
    let r = call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        up(vec![echo(&d, t, 11.0, 19_050.0)]),
    )
    .await;
    assert_eq!(
        (r.body["stored"].as_u64(), r.body["joined"].as_u64()),
        (Some(1), Some(0)),
        "{}",
        r.text
    );
    // A site without a ref0 for a rate names the rate, not an empty range; any rate the
    // site calibrates is taken, not only 802.11b's four (a review found 6 Mb/s echoes
    // refused by the server while `tofu replay` of them gave a fix).
    for (ref0s, rate, cycles) in [
        (json!({"1": 27915.0}), 11.0, 19_050.0),
        (json!({"1": 27915.0, "6": 19500.0}), 6.0, 19_505.0),
    ] {
        let mut site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
        site["tof"]["ref0_cycles"] = ref0s;
        let r = call(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(site)).await;
        assert_eq!(r.status, 200, "{}", r.text);
        let r = call(
            &s.app,
            "POST",
            "/api/v1/measurements",
            Some(&a1),
            up(vec![echo(&d, t, rate, cycles)]),
        )
        .await;
        if rate == 11.0 {
            r.assert_error(400, Some("measurements[0].rate_mbps"), Some(0));
            let says = "no ref0 for 11 Mb/s (tof.ref0_cycles has 1)";
            assert!(r.text.contains(says), "{}", r.text);
        } else {
            assert_eq!(r.body["stored"].as_u64(), Some(1), "{}", r.text);
        }
    }
}

#[tokio::test]
async fn reported_positions_and_motion_are_checked() {
    let s = server(false);
    let (d, dt) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/positions");
    let bad: [(Value, &str); 5] = [
        (
            json!({"t": T0, "x": 1, "y": 2, "cov": [[1, 0.5], [-0.9, 1]]}),
            "cov",
        ),
        (
            json!({"t": T0, "x": 1, "y": 2, "cov": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}),
            "cov",
        ),
        (
            json!({"t": T0, "x": 1, "y": 2, "cov_xx": 1e200, "cov_yy": 1e200, "cov_xy": 1e300}),
            "cov",
        ),
        (
            json!({"t": T0, "x": 1e300, "y": 2, "cov_xx": 1, "cov_yy": 1}),
            "x",
        ),
        (
            json!({"t": T0, "x": 1, "y": -2e5, "cov_xx": 1, "cov_yy": 1}),
            "y",
        ),
    ];
    for (p, field) in bad {
        call(
            &s.app,
            "POST",
            &url,
            Some(&dt),
            Some(json!({"positions": [p]})),
        )
        .await
        .assert_error(400, Some(&format!("positions[0].{field}")), Some(0));
    }
    // A late batch of old positions is stored, but the admin view keeps the newest.
    let p = |t: f64, x: f64| json!({"t": t, "x": x, "y": 0, "cov_xx": 1, "cov_yy": 1});
    for (t, x) in [(T0, 5.0), (T0 - 600.0, -7.0)] {
        let r = call(
            &s.app,
            "POST",
            &url,
            Some(&dt),
            Some(json!({"positions": [p(t, x)]})),
        )
        .await;
        assert_eq!(r.status, 200, "{}", r.text);
    }
    let latest = s.state.latest.lock().unwrap().get(&d).cloned().unwrap();
    assert_eq!(latest.t_stamped_s, T0);
    assert!(latest.json.contains("\"x\":5.0"), "{}", latest.json);

    let murl = format!("/api/v1/devices/{d}/motion");
    let r = call(
        &s.app,
        "POST",
        &murl,
        Some(&dt),
        Some(json!({"t": T0, "heading_rad": 90})),
    )
    .await;
    r.assert_error(400, Some("reports[0].heading_rad"), Some(0));
    assert!(r.text.contains("degrees"), "{}", r.text);
    call(&s.app, "POST", &murl, Some(&dt), Some(json!({"t": T0})))
        .await
        .assert_error(400, Some("reports[0].speed_mps"), Some(0));
    let r = call(
        &s.app,
        "POST",
        &murl,
        Some(&dt),
        Some(json!({"t": T0, "heading_rad": -6.0})),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
}

/// An anchor that would spread the site over more than PUT /api/v1/site accepts (a position
/// in millimetres) is refused when added or moved, so the site GET serves can always be put
/// back; nothing of it is stored.
#[tokio::test]
async fn an_added_anchor_keeps_the_site_one_put_site_accepts() {
    let s = server(false);
    let before = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    for (id, x) in [("Z9", 100_000.0), ("A1", -60_000.0)] {
        let body = json!({"id": id, "x": x, "y": 0.0});
        let r = call(&s.app, "POST", "/api/v1/anchors", Some(ADMIN), Some(body)).await;
        r.assert_error(400, Some("x"), None);
        let e = r.body["error"].as_str().unwrap();
        assert!(
            e.contains(&format!("`{id}`")) && e.contains("5000 m"),
            "{e}"
        );
    }
    let site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    assert_eq!(site, before, "a refused anchor changed the site");
    assert_eq!(s.state.store.anchors().unwrap().len(), 0);
    let r = call(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": "Z9", "x": 40.0, "y": -3.0})),
    )
    .await;
    assert_eq!(r.status, 201, "{}", r.text);
    let site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    let r = call(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(site)).await;
    assert_eq!(r.status, 200, "GET site -> PUT site: {}", r.text);
}

#[tokio::test]
async fn anchor_heights_are_kept_or_changed_as_asked() {
    let s = server(false);
    let z_of = |s: &common::TestServer, id: &str| {
        s.state.site().anchor(id).map(|a| (a.x, a.y, a.z)).unwrap()
    };
    let (x2, y2, z2) = z_of(&s, "A2");
    assert!(z2 != 0.0);
    // Moved without a z: the height stays.
    let r = call(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": "A2", "x": 10.1, "y": -5.0})),
    )
    .await;
    assert_eq!(r.status, 201, "{}", r.text);
    assert_eq!(z_of(&s, "A2"), (10.1, -5.0, z2));
    // A z alone: the height changes, the position stays.
    let r = call(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": "A3", "z": 3.0})),
    )
    .await;
    assert_eq!(r.status, 201, "{}", r.text);
    let (x3, y3, z3) = z_of(&s, "A3");
    assert_eq!(z3, 3.0);
    assert!(x3.is_finite() && y3.is_finite());
    call(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": "Q1", "z": 3.0})),
    )
    .await
    .assert_error(400, Some("x"), None);
    let _ = (x2, y2);
}

#[tokio::test]
async fn a_put_site_is_stored_and_drops_the_anchors_it_removes() {
    use std::sync::Arc;
    use tofu::serve::app::{app, AppState};
    use tofu::serve::clock::ManualClock;
    use tofu::serve::store::SqliteStore;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("site.db");
    let open = || {
        let store = Arc::new(SqliteStore::open(db.to_str().unwrap()).unwrap());
        let state = AppState::with_store(
            Config::for_tests(false, ADMIN),
            store,
            Arc::new(ManualClock::new(T0)),
        )
        .unwrap();
        (app(state.clone()), state)
    };
    let (a, state) = open();
    let t8 = anchor(&a, "A8").await;
    let t1 = anchor(&a, "A1").await;
    let mut site = call(&a, "GET", "/api/v1/site", None, None).await.body;
    site["name"] = json!("stored");
    let anchors = site["anchors"].as_array_mut().unwrap();
    anchors.retain(|x| x["id"] != "A8");
    // Ids and coordinates are checked as POST /anchors checks them.
    for (k, v, field) in [
        ("id", json!("has space"), "anchors[0].id"),
        ("x", json!(1e300), "anchors[0].x"),
    ] {
        let mut bad = site.clone();
        bad["anchors"][0][k] = v;
        call(&a, "PUT", "/api/v1/site", Some(ADMIN), Some(bad))
            .await
            .assert_error(400, Some(field), None);
    }
    let r = call(&a, "PUT", "/api/v1/site", Some(ADMIN), Some(site)).await;
    assert_eq!(r.status, 200, "{}", r.text);
    let poll = |id: &str| format!("/api/v1/anchors/{id}/ranging-requests?timeout_s=0");
    call(&a, "GET", &poll("A8"), Some(&t8), None)
        .await
        .assert_error(401, None, None);
    drop((a, state));
    // Restarted on the same database: the put site, A8 gone, A1's token alive.
    let (a, _state) = open();
    let site = call(&a, "GET", "/api/v1/site", None, None).await.body;
    assert_eq!(site["name"], "stored");
    assert!(site["anchors"]
        .as_array()
        .unwrap()
        .iter()
        .all(|x| x["id"] != "A8"));
    assert_eq!(
        call(&a, "GET", &poll("A1"), Some(&t1), None).await.status,
        200
    );
    call(&a, "GET", &poll("A8"), Some(&t8), None)
        .await
        .assert_error(401, None, None);
}

/// An upload the database refuses (here a trigger that fails every echo insert, as a full
/// disk would) answers 500 and is taken back out of the ranging cycle it joined: the anchor
/// does not count as answered, and the fix uses only the echoes that were stored.
#[tokio::test]
async fn an_upload_the_store_refuses_is_not_used_by_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("tofu.db");
    let db = db.to_str().unwrap();
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cycle_s = 5.0;
    let s = server_on(cfg, true, db);
    let (d, dt) = device(&s.app).await;
    let tok = anchor(&s.app, "A1").await;
    let poll = |timeout: u32| format!("/api/v1/anchors/A1/ranging-requests?timeout_s={timeout}");
    call(&s.app, "GET", &poll(0), Some(&tok), None).await;
    let fix = {
        let (app, d, dt) = (s.app.clone(), d.clone(), dt.clone());
        tokio::spawn(async move {
            call(
                &app,
                "POST",
                &format!("/api/v1/devices/{d}/fixes"),
                Some(&dt),
                None,
            )
            .await
        })
    };
    let r = call(&s.app, "GET", &poll(30), Some(&tok), None).await;
    let t0 = r.body["requests"][0]["t_start"].as_f64().unwrap();
    // Ten echoes per rate, all `extra` cycles above the rate's ref0 (one distance).
    let site = s.state.site();
    let batch = |extra: f64| -> Vec<Value> {
        (0..40)
            .map(|i| {
                let rate = [1.0, 2.0, 5.5, 11.0][i % 4];
                let ref0 = site.tof.ref0_for(rate).unwrap();
                echo(&d, t0 + 0.001 * i as f64, rate, ref0 + extra)
            })
            .collect()
    };
    let distance = |extra: f64| {
        let e = tofu_core::trace::TofEcho {
            anchor: "A1".into(),
            rate_mbps: 11.0,
            cycles: site.tof.ref0_for(11.0).unwrap() + extra,
        };
        tofu_core::ranging::tof::echo_distance_m(&e, &site.tof).unwrap()
    };
    let other = rusqlite::Connection::open(db).unwrap();
    other
        .execute_batch(
            "CREATE TRIGGER refuse BEFORE INSERT ON tof_echoes \
             BEGIN SELECT RAISE(ABORT, 'disk full (test)'); END;",
        )
        .unwrap();
    let upload = |extra: f64| {
        let body = json!({"anchor": "A1", "measurements": batch(extra)});
        call(
            &s.app,
            "POST",
            "/api/v1/measurements",
            Some(&tok),
            Some(body),
        )
    };
    let r = upload(4.0).await;
    assert_eq!(r.status, StatusCode::INTERNAL_SERVER_ERROR, "{}", r.text);
    assert!(r.text.contains("disk full (test)"), "{}", r.text);
    // The refused upload did not answer the cycle: the fix is still waiting.
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    assert!(
        !fix.is_finished(),
        "the cycle closed on echoes that were not stored"
    );
    other.execute_batch("DROP TRIGGER refuse;").unwrap();
    let r = upload(12.0).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["joined"], 40, "{}", r.text);
    let r = fix.await.unwrap();
    assert_eq!(r.status, 503, "{}", r.text);
    let ranges = r.body["ranges"].as_array().unwrap();
    assert_eq!(ranges.len(), 1, "{}", r.text);
    let got = ranges[0]["distance_m"].as_f64().unwrap();
    assert!(
        (got - distance(12.0)).abs() < 0.5 && (distance(12.0) - distance(4.0)).abs() > 5.0,
        "A1 at {got} m: the stored echoes give {} m, the refused ones {} m",
        distance(12.0),
        distance(4.0)
    );
    assert_eq!(s.state.store.echoes(None).unwrap().len(), 40);
}

/// `POST /api/v1/devices` from one client address: a burst, then the sustained rate; other
/// addresses and the admin are not held back; behind a trusted proxy the last
/// `X-Forwarded-For` entry is the client.
#[tokio::test]
async fn device_registration_is_limited_per_client_address() {
    use axum::extract::ConnectInfo;
    use std::net::SocketAddr;
    let register = |app: axum::Router, peer: &str, xff: Option<&str>, token: Option<&str>| {
        let mut b = axum::http::Request::post("/api/v1/devices");
        if let Some(x) = xff {
            b = b.header("x-forwarded-for", x);
        }
        if let Some(t) = token {
            b = b.header("authorization", format!("Bearer {t}"));
        }
        let peer: SocketAddr = peer.parse().unwrap();
        let req = b.extension(ConnectInfo(peer)).body(Body::empty()).unwrap();
        async move {
            let r = tower::ServiceExt::oneshot(app, req).await.unwrap();
            let status = r.status().as_u16();
            let body = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
            (status, String::from_utf8_lossy(&body).into_owned())
        }
    };
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.registration_per_min = 60.0;
    cfg.registration_burst = 3;
    let s = server_with(cfg.clone(), false);
    let a = "10.0.0.1:5000";
    let mut codes = Vec::new();
    for _ in 0..4 {
        codes.push(register(s.app.clone(), a, None, None).await.0);
    }
    assert_eq!(codes, [201, 201, 201, 429]);
    let (st, body) = register(s.app.clone(), a, None, None).await;
    assert_eq!(st, 429);
    assert!(
        body.contains("too many device registrations from 10.0.0.1"),
        "{body}"
    );
    // Another port of the same address is the same client; another address is not.
    assert_eq!(
        register(s.app.clone(), "10.0.0.1:6000", None, None).await.0,
        429
    );
    assert_eq!(
        register(s.app.clone(), "10.0.0.2:5000", None, None).await.0,
        201
    );
    assert_eq!(register(s.app.clone(), a, None, Some(ADMIN)).await.0, 201);
    // One a second sustained.
    s.clock.as_ref().unwrap().advance_to(T0 + 1.0);
    assert_eq!(register(s.app.clone(), a, None, None).await.0, 201);
    assert_eq!(register(s.app.clone(), a, None, None).await.0, 429);
    // The header is ignored unless the proxy is trusted ...
    let x = Some("10.0.0.1, 192.0.2.7");
    assert_eq!(register(s.app.clone(), a, x, None).await.0, 429);
    // ... and then its last entry (the proxy's) is the client, not what the client wrote.
    cfg.trust_forwarded_for = true;
    let s = server_with(cfg, false);
    let proxy = "127.0.0.1:40000";
    for _ in 0..3 {
        assert_eq!(register(s.app.clone(), proxy, x, None).await.0, 201);
    }
    let (st, body) = register(s.app.clone(), proxy, Some("203.0.113.9, 192.0.2.7"), None).await;
    assert_eq!(st, 429);
    assert!(body.contains("from 192.0.2.7"), "{body}");
    assert_eq!(
        register(s.app.clone(), proxy, Some("192.0.2.8"), None)
            .await
            .0,
        201
    );
    // An entry with a port is its address; one that is no address shares one key.
    let (st, body) = register(s.app.clone(), proxy, Some("192.0.2.7:5555"), None).await;
    assert_eq!(st, 429, "{body}");
    for _ in 0..3 {
        assert_eq!(
            register(s.app.clone(), proxy, Some("junk"), None).await.0,
            201
        );
    }
    let (st, body) = register(s.app.clone(), proxy, Some("1.2.3.4, other-junk"), None).await;
    assert_eq!(st, 429);
    assert!(body.contains("an unreadable X-Forwarded-For"), "{body}");
    // IPv6 clients are keyed by their /64; IPv4 mapped into IPv6 is the IPv4 address.
    let mut cfg = s.state.config.clone();
    cfg.trust_forwarded_for = false;
    let s = server_with(cfg, false);
    for i in 1..=3 {
        let a = format!("[2001:db8:1:2::{i}]:443");
        assert_eq!(register(s.app.clone(), &a, None, None).await.0, 201);
    }
    let (st, body) = register(s.app.clone(), "[2001:db8:1:2:ffff::9]:443", None, None).await;
    assert_eq!(st, 429);
    assert!(body.contains("from 2001:db8:1:2::/64"), "{body}");
    assert_eq!(
        register(s.app.clone(), "[2001:db8:1:3::1]:443", None, None)
            .await
            .0,
        201
    );
    for _ in 0..3 {
        assert_eq!(
            register(s.app.clone(), "192.0.2.50:1", None, None).await.0,
            201
        );
    }
    assert_eq!(
        register(s.app.clone(), "[::ffff:192.0.2.50]:1", None, None)
            .await
            .0,
        429
    );
}

/// `--max-devices` bounds what open registration creates in all, also when registrations
/// run concurrently (on four worker threads); the admin still registers, and devices in the
/// database count.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn open_registration_stops_at_max_devices() {
    let register = |app: axum::Router, token: Option<&str>| {
        let mut b = axum::http::Request::post("/api/v1/devices");
        if let Some(t) = token {
            b = b.header("authorization", format!("Bearer {t}"));
        }
        let req = b.body(Body::empty()).unwrap();
        async move {
            let r = tower::ServiceExt::oneshot(app, req).await.unwrap();
            let status = r.status().as_u16();
            let body = axum::body::to_bytes(r.into_body(), 1 << 20).await.unwrap();
            (status, String::from_utf8_lossy(&body).into_owned())
        }
    };
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.max_devices = 5;
    let s = server_with(cfg.clone(), false);
    // Ten at once, each its own task: each awaits its database write between the check and
    // the insert. Repeated on fresh servers, since a race shows only now and then.
    for _ in 0..20 {
        let s = server_with(cfg.clone(), false);
        let tasks: Vec<_> = (0..10)
            .map(|_| tokio::spawn(register(s.app.clone(), None)))
            .collect();
        let mut codes = Vec::new();
        for t in tasks {
            codes.push(t.await.unwrap().0);
        }
        assert_eq!(codes.iter().filter(|&&c| c == 201).count(), 5, "{codes:?}");
        assert_eq!(s.state.store.devices().unwrap().len(), 5);
    }
    let all = futures_util::future::join_all((0..10).map(|_| register(s.app.clone(), None))).await;
    let codes: Vec<u16> = all.iter().map(|r| r.0).collect();
    assert_eq!(codes.iter().filter(|&&c| c == 201).count(), 5, "{codes:?}");
    assert_eq!(codes.iter().filter(|&&c| c == 503).count(), 5, "{codes:?}");
    let (st, body) = register(s.app.clone(), None).await;
    assert_eq!(st, 503);
    assert!(
        body.contains("the server holds 5 devices") && body.contains("--max-devices 5"),
        "{body}"
    );
    assert_eq!(register(s.app.clone(), Some(ADMIN)).await.0, 201);
    assert_eq!(register(s.app.clone(), None).await.0, 503);
    assert_eq!(s.state.store.devices().unwrap().len(), 6);
    // 0 is no bound; the devices a database already holds count at the next start.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let db = db.to_str().unwrap();
    cfg.max_devices = 0;
    let s = server_on(cfg.clone(), false, db);
    for _ in 0..8 {
        assert_eq!(register(s.app.clone(), None).await.0, 201);
    }
    drop(s);
    cfg.max_devices = 8;
    let s = server_on(cfg, false, db);
    let (st, body) = register(s.app.clone(), None).await;
    assert_eq!(st, 503, "{body}");
    assert!(body.contains("the server holds 8 devices"), "{body}");
}

/// `DELETE /api/v1/devices/{id}`: the device itself or the admin forgets it; its token dies,
/// every row about it goes, other devices keep theirs, the admin stream is told, its place
/// under `--max-devices` is free, and a write still in flight for it stores nothing.
#[tokio::test]
async fn a_forgotten_device_leaves_nothing_behind() {
    use tofu::serve::store::{PositionRow, WriteOp};
    let mut cfg = Config::for_tests(true, ADMIN);
    cfg.max_devices = 2;
    let s = server_with(cfg, false);
    let (d, dt) = device(&s.app).await;
    let (e, et) = device(&s.app).await;
    call(&s.app, "POST", "/api/v1/devices", None, None)
        .await
        .assert_error(503, None, None);
    let p = json!({"positions": [{"t": T0, "x": 1.0, "y": -2.0, "cov": [[0.5, 0.1], [0.1, 0.4]]}]});
    for (id, tok) in [(&d, &dt), (&e, &et)] {
        let fix = format!("/api/v1/devices/{id}/fixes");
        let r = call(&s.app, "POST", &fix, Some(tok), Some(json!({"t": T0}))).await;
        assert_eq!(r.status, 200, "{}", r.text);
        let pos = format!("/api/v1/devices/{id}/positions");
        let r = call(&s.app, "POST", &pos, Some(tok), Some(p.clone())).await;
        assert_eq!(r.status, 200, "{}", r.text);
    }
    let echoes_of = |id: &str| {
        s.state
            .store
            .echoes(None)
            .unwrap()
            .iter()
            .filter(|r| r.device == id)
            .count()
    };
    assert!(echoes_of(&d) > 100 && echoes_of(&e) > 100);
    let url = format!("/api/v1/devices/{d}");
    call(&s.app, "DELETE", &url, None, None)
        .await
        .assert_error(401, None, None);
    call(&s.app, "DELETE", &url, Some(&et), None)
        .await
        .assert_error(403, None, None);
    let mut feed = s.state.feed.subscribe();
    let r = call(&s.app, "DELETE", &url, Some(&dt), None).await;
    assert_eq!(r.status, 204, "{}", r.text);
    let msg: Value = serde_json::from_str(&feed.try_recv().unwrap()).unwrap();
    assert_eq!(msg, json!({"device": d, "removed": true}));
    // Its token is dead, the device unknown, its rows gone; the other device keeps its own.
    let track = format!("/api/v1/devices/{d}/track");
    call(&s.app, "GET", &track, Some(&dt), None)
        .await
        .assert_error(401, None, None);
    call(&s.app, "GET", &track, Some(ADMIN), None)
        .await
        .assert_error(404, None, None);
    call(&s.app, "DELETE", &url, Some(ADMIN), None)
        .await
        .assert_error(404, None, None);
    let gone = s.state.store.track(&d, f64::NEG_INFINITY, 100).unwrap();
    assert!(gone.fixes.is_empty() && gone.positions.is_empty() && gone.echoes_requested == 0);
    assert_eq!(echoes_of(&d), 0);
    assert!(!s.state.store.devices().unwrap().iter().any(|r| r.id == d));
    assert!(!s.state.latest.lock().unwrap().contains_key(&d));
    assert!(!s.state.last_fix.lock().unwrap().contains_key(&d));
    // An anchor still holding a ranging request for it: those echoes are skipped, the
    // others of the batch stored.
    let a1 = anchor(&s.app, "A1").await;
    let batch = json!({"anchor": "A1", "measurements": [
        {"device": d, "t": T0 - 1.0, "rate_mbps": 11.0, "cycles": 19050.0},
        {"device": e, "t": T0 - 1.0, "rate_mbps": 11.0, "cycles": 19050.0},
        {"device": d, "t": T0 - 0.9, "rate_mbps": 11.0, "cycles": 19051.0}]});
    let r = call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        Some(batch),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(
        (r.body["stored"].as_u64(), r.body["forgotten"].as_u64()),
        (Some(1), Some(2))
    );
    assert_eq!(echoes_of(&d), 0);
    // A device that never was is still refused.
    let batch = json!({"anchor": "A1", "measurements": [
        {"device": "d-never", "t": T0 - 1.0, "rate_mbps": 11.0, "cycles": 19050.0}]});
    call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        Some(batch),
    )
    .await
    .assert_error(400, Some("measurements[0].device"), Some(0));
    let kept = s.state.store.track(&e, f64::NEG_INFINITY, 100).unwrap();
    assert_eq!((kept.fixes.len(), kept.positions.len()), (1, 1));
    assert!(echoes_of(&e) > 100);
    // A write that was in flight when its device was forgotten is dropped.
    let late = PositionRow {
        t: T0 + 1.0,
        x: 0.0,
        y: 0.0,
        cov_xx: 1.0,
        cov_xy: 0.0,
        cov_yy: 1.0,
    };
    s.state
        .store
        .write(WriteOp::Positions(d.clone(), vec![late]))
        .await
        .unwrap()
        .unwrap();
    assert!(s
        .state
        .store
        .track(&d, f64::NEG_INFINITY, 100)
        .unwrap()
        .positions
        .is_empty());
    // Its place under --max-devices is free again; the admin may forget any device.
    device(&s.app).await; // 201, or it panics
    let r = call(
        &s.app,
        "DELETE",
        &format!("/api/v1/devices/{e}"),
        Some(ADMIN),
        None,
    )
    .await;
    assert_eq!(r.status, 204, "{}", r.text);
    let r = call(
        &s.app,
        "POST",
        &format!("/api/v1/devices/{e}/fixes"),
        Some(&et),
        None,
    )
    .await;
    assert_eq!(r.status, 401, "{}", r.text);
}

/// A fix request waiting out its ranging cycle when its device is forgotten: it answers 404,
/// stores nothing, and neither the admin stream nor a new subscriber sees the device again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_device_forgotten_during_its_fix_stays_forgotten() {
    let s = server_with(Config::for_tests(true, ADMIN), true);
    let (d, dt) = device(&s.app).await;
    let mut feed = s.state.feed.subscribe();
    let app = s.app.clone();
    let url = format!("/api/v1/devices/{d}/fixes");
    let fix = tokio::spawn(async move { call(&app, "POST", &url, Some(&dt), None).await });
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    assert!(!fix.is_finished(), "the fix waits for its cycle (0.8 s)");
    let r = call(
        &s.app,
        "DELETE",
        &format!("/api/v1/devices/{d}"),
        Some(ADMIN),
        None,
    )
    .await;
    assert_eq!(r.status, 204, "{}", r.text);
    let r = fix.await.unwrap();
    assert_eq!(r.status, 404, "{}", r.text);
    let mut seen = Vec::new();
    while let Ok(m) = feed.try_recv() {
        seen.push(serde_json::from_str::<Value>(&m).unwrap());
    }
    assert_eq!(seen, [json!({"device": d, "removed": true})]);
    assert!(s.state.latest.lock().unwrap().is_empty());
    assert!(s.state.last_fix.lock().unwrap().is_empty());
    // Let the writer finish: no fix row, no echo of it.
    call(&s.app, "GET", "/healthz", None, None).await;
    s.state
        .store
        .write(tofu::serve::store::WriteOp::Barrier)
        .await
        .unwrap()
        .unwrap();
    let t = s.state.store.track(&d, f64::NEG_INFINITY, 100).unwrap();
    assert!(t.fixes.is_empty() && t.echoes_requested == 0);
    assert!(s.state.store.echoes(None).unwrap().is_empty());
}

/// hyper drops a handler's future when its client hangs up. An edit dropped while its
/// write is in flight still commits (the write was queued), so what it changes in memory
/// (tokens, site, registry, admin stream) must follow: the repros cancel_anchor.py and
/// cancel_forget.py.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_edit_whose_client_hangs_up_is_applied_whole() {
    use tofu::serve::auth::hash_token;
    use tofu::serve::store::Store;
    let (s, store) = server_slow(Config::for_tests(false, ADMIN));
    let settle = || tokio::time::sleep(std::time::Duration::from_millis(500));
    // An anchor re-keyed and moved.
    let old = anchor(&s.app, "A1").await;
    store.delay_next(300);
    let body = json!({"id": "A1", "x": 50.0, "y": 50.0, "z": 3.0});
    call_and_hang_up(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(body),
        50,
    )
    .await;
    settle().await;
    let row = store.anchors().unwrap().into_iter().find(|a| a.id == "A1");
    let row = row.unwrap();
    assert_eq!(row.xyz, Some((50.0, 50.0, 3.0)));
    assert_ne!(row.token_hash, hash_token(&old), "the re-key was stored");
    assert_eq!(
        s.state.tokens.lookup(&old),
        None,
        "the old token still works"
    );
    let a1 = s.state.site().anchor("A1").map(|a| (a.x, a.y, a.z));
    assert_eq!(
        a1,
        Some((50.0, 50.0, 3.0)),
        "the move was stored, not applied"
    );
    // A site put that drops a registered anchor.
    let a2 = anchor(&s.app, "A2").await;
    let mut site = serde_json::to_value(s.state.site()).unwrap();
    site["anchors"]
        .as_array_mut()
        .unwrap()
        .retain(|a| a["id"] != "A2");
    store.delay_next(300);
    call_and_hang_up(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(site), 50).await;
    settle().await;
    assert!(store.site().unwrap().is_some(), "the site was stored");
    assert!(
        s.state.site().anchor("A2").is_none(),
        "the stored site is not served"
    );
    assert_eq!(
        s.state.tokens.lookup(&a2),
        None,
        "the dropped anchor's token works"
    );
    // A device registration and a forget.
    let (d, dt) = device(&s.app).await;
    store.delay_next(300);
    call_and_hang_up(&s.app, "POST", "/api/v1/devices", None, None, 50).await;
    settle().await;
    let registry = s.state.devices.read().unwrap().len();
    assert_eq!(
        store.devices().unwrap().len(),
        registry,
        "a stored device is unknown"
    );
    let mut feed = s.state.feed.subscribe();
    store.delay_next(300);
    let url = format!("/api/v1/devices/{d}");
    call_and_hang_up(&s.app, "DELETE", &url, Some(&dt), None, 50).await;
    settle().await;
    assert!(
        store.devices().unwrap().iter().all(|r| r.id != d),
        "forgotten in the database"
    );
    assert_eq!(
        s.state.tokens.lookup(&dt),
        None,
        "the forgotten device's token works"
    );
    assert!(s.state.forgotten.contains(&d));
    let removed = feed.try_recv().expect("the stream was not told");
    assert!(removed.contains("\"removed\":true"), "{removed}");
}

/// Concurrent admin edits of the site commit in one order; memory must change in the same
/// one (race_anchor.py: after 16 parallel re-keys of an anchor, the token it accepted was
/// not the one stored, which is the one that works after a restart). A slow acknowledgement
/// of the first edit lets the second one overtake it in memory unless they take turns.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_site_edits_end_in_memory_as_in_the_database() {
    use tofu::serve::auth::hash_token;
    use tofu::serve::store::Store;
    let (s, store) = server_slow(Config::for_tests(false, ADMIN));
    let app = s.app.clone();
    let later = |method: &'static str, uri: &'static str, body: Value| {
        let app = app.clone();
        tokio::spawn(async move { call(&app, method, uri, Some(ADMIN), Some(body)).await })
    };
    let pause = || tokio::time::sleep(std::time::Duration::from_millis(50));
    // Two re-keys of one anchor.
    anchor(&s.app, "A1").await;
    store.delay_next(300);
    let first = later("POST", "/api/v1/anchors", json!({"id": "A1"}));
    pause().await;
    let second = later("POST", "/api/v1/anchors", json!({"id": "A1"}));
    let tokens: Vec<String> = [first.await.unwrap(), second.await.unwrap()]
        .iter()
        .map(|r| {
            assert_eq!(r.status, 201, "{}", r.text);
            r.body["token"].as_str().unwrap().to_string()
        })
        .collect();
    let stored = store.anchors().unwrap().into_iter().find(|a| a.id == "A1");
    let stored = stored.unwrap().token_hash;
    let live: Vec<&String> = tokens
        .iter()
        .filter(|t| s.state.tokens.lookup(t).is_some())
        .collect();
    let in_db: Vec<&String> = tokens.iter().filter(|t| hash_token(t) == stored).collect();
    assert_eq!(live, in_db, "the token accepted is not the one stored");
    // A new anchor, then a site without it.
    let mut site = serde_json::to_value(s.state.site()).unwrap();
    site["anchors"]
        .as_array_mut()
        .unwrap()
        .retain(|a| a["id"] != "A9");
    store.delay_next(300);
    let add = later(
        "POST",
        "/api/v1/anchors",
        json!({"id": "A9", "x": 1.0, "y": 2.0}),
    );
    pause().await;
    let put = later("PUT", "/api/v1/site", site);
    let (add, put) = (add.await.unwrap(), put.await.unwrap());
    assert_eq!(
        (add.status.as_u16(), put.status.as_u16()),
        (201, 200),
        "{}",
        add.text
    );
    let a9 = add.body["token"].as_str().unwrap();
    assert!(
        store.anchors().unwrap().iter().all(|a| a.id != "A9"),
        "the put dropped A9"
    );
    assert!(s.state.site().anchor("A9").is_none(), "A9 is served");
    assert_eq!(s.state.tokens.lookup(a9), None, "A9's token works");
}

/// An anchor's height is bounded as the site format bounds it (`MAX_ANCHOR_HEIGHT_M`), so
/// the site that POST /api/v1/anchors leaves is one PUT /api/v1/site and `tofu replay` take
/// back; x and y stay within `MAX_SITE_COORD_M`.
#[tokio::test]
async fn an_anchor_height_beyond_the_site_format_is_refused() {
    use tofu_core::site::{MAX_ANCHOR_HEIGHT_M, MAX_SITE_COORD_M};
    let s = server(false);
    let post = |body: Value| call(&s.app, "POST", "/api/v1/anchors", Some(ADMIN), Some(body));
    let too_high = 2.0 * MAX_ANCHOR_HEIGHT_M;
    post(json!({"id": "A1", "z": too_high}))
        .await
        .assert_error(400, Some("z"), None);
    post(json!({"id": "N1", "x": 1.0, "y": 2.0, "z": -too_high}))
        .await
        .assert_error(400, Some("z"), None);
    post(json!({"id": "N2", "x": 2.0 * MAX_SITE_COORD_M, "y": 0.0}))
        .await
        .assert_error(400, Some("x"), None);
    assert!(s.state.site().anchor("N1").is_none());
    let r = post(json!({"id": "A1", "z": MAX_ANCHOR_HEIGHT_M})).await;
    assert_eq!(r.status, 201, "{}", r.text);
    let site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    let r = call(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(site)).await;
    assert_eq!(r.status, 200, "the served site is refused: {}", r.text);
}

/// A long-poll ends as soon as the server is stopping (`AppState::stop`, set on SIGTERM),
/// with the usual empty answer, instead of holding the graceful shutdown until it cuts the
/// connection.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_long_poll_ends_when_the_server_stops() {
    let s = server_with(Config::for_tests(false, ADMIN), true);
    let tok = anchor(&s.app, "A1").await;
    let app = s.app.clone();
    let poll = tokio::spawn(async move {
        let url = "/api/v1/anchors/A1/ranging-requests?timeout_s=60";
        call(&app, "GET", url, Some(&tok), None).await
    });
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    assert!(!poll.is_finished());
    let _ = s.state.stop.send(true);
    let r = tokio::time::timeout(std::time::Duration::from_secs(2), poll)
        .await
        .expect("the long-poll outlived the shutdown")
        .unwrap();
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body, json!({"requests": []}));
}

/// A phone report stamped in the future (accepted up to `T_FUTURE_S` ahead, as clock skew)
/// must not hide the device's later reports and server fixes from the admin stream
/// (clockjump.py: for up to 5 minutes nothing more of the device was sent).
#[tokio::test]
async fn a_future_dated_report_does_not_hold_back_later_positions() {
    use tofu::serve::api::devices::publish;
    use tofu::serve::store::PositionRow;
    let s = server(false);
    let (d, dt) = device(&s.app).await;
    let mut feed = s.state.feed.subscribe();
    let url = format!("/api/v1/devices/{d}/positions");
    let report =
        |t: f64| json!({"positions": [{"t": t, "x": 1.0, "y": 2.0, "cov_xx": 0.5, "cov_yy": 0.5}]});
    let post = |t: f64| call(&s.app, "POST", &url, Some(&dt), Some(report(t)));
    assert_eq!(post(T0 + 299.0).await.status, 200);
    assert!(feed.try_recv().is_ok());
    s.clock.as_ref().unwrap().advance_to(T0 + 2.0);
    // A server fix measured after that report arrived.
    let fix = PositionRow {
        t: T0 + 1.5,
        x: 3.0,
        y: 4.0,
        cov_xx: 0.2,
        cov_xy: 0.0,
        cov_yy: 0.2,
    };
    assert!(publish(&s.state, &d, fix, "fix"));
    let sent = feed.try_recv().expect("the fix was not sent");
    assert!(sent.contains("\"source\":\"fix\""), "{sent}");
    assert_eq!(post(T0 + 2.0).await.status, 200);
    assert!(feed.try_recv().is_ok(), "a later report was not sent");
    // An older report uploaded late is still stored, not shown.
    assert_eq!(post(T0 + 1.0).await.status, 200);
    assert!(feed.try_recv().is_err());
    // Reports alone: one from a clock minutes ahead does not hide those after it…
    assert_eq!(post(T0 + 290.0).await.status, 200);
    assert!(feed.try_recv().is_ok());
    assert_eq!(post(T0 + 2.5).await.status, 200);
    assert!(
        feed.try_recv().is_ok(),
        "a report after a future-dated one was not sent"
    );
    // …while a clock half a second fast keeps its reports in order: an older one sent
    // concurrently and delivered later is not shown over the newer.
    assert_eq!(post(T0 + 2.9).await.status, 200);
    assert!(feed.try_recv().is_ok());
    assert_eq!(post(T0 + 2.7).await.status, 200);
    assert!(
        feed.try_recv().is_err(),
        "an older report replaced a newer one"
    );
}

/// An echo repeated in a batch, or sent again into the same open ranging cycle (a batch
/// retried after a lost answer), is one measurement: stored once, used once, and counted in
/// the answer's `duplicates` (dup_batch.py: one echo per anchor sent 3× made a fix whose
/// std sat at the floor).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn repeated_echoes_are_stored_and_used_once() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cycle_s = 2.0;
    let s = server_with(cfg, true);
    let (d, dt) = device(&s.app).await;
    let (other, _) = device(&s.app).await;
    let upload = |tok: String, m: Vec<Value>| {
        let app = s.app.clone();
        async move {
            let body = json!({"anchor": "A1", "measurements": m});
            let r = call(&app, "POST", "/api/v1/measurements", Some(&tok), Some(body)).await;
            assert_eq!(r.status, 200, "{}", r.text);
            r.body
        }
    };
    // Out of any cycle.
    let a1 = anchor(&s.app, "A1").await;
    let now = s.state.clock.now();
    let e = echo(&other, now, 11.0, 19047.0);
    let r = upload(
        a1.clone(),
        vec![e.clone(), e.clone(), echo(&other, now, 11.0, 19048.0)],
    )
    .await;
    assert_eq!(r, json!({"stored": 2, "joined": 0, "duplicates": 1}));
    // Into an open cycle; A2 polls too but never answers, so the cycle stays open.
    let a2 = anchor(&s.app, "A2").await;
    for (id, tok) in [("A1", &a1), ("A2", &a2)] {
        let url = format!("/api/v1/anchors/{id}/ranging-requests?timeout_s=0");
        assert_eq!(call(&s.app, "GET", &url, Some(tok), None).await.status, 200);
    }
    let app = s.app.clone();
    let fix = tokio::spawn(async move {
        let url = format!("/api/v1/devices/{d}/fixes");
        call(&app, "POST", &url, Some(&dt), None).await
    });
    let url = "/api/v1/anchors/A1/ranging-requests?timeout_s=5";
    let r = call(&s.app, "GET", url, Some(&a1), None).await;
    let t0 = r.body["requests"][0]["t_start"].as_f64().expect(&r.text);
    let d = r.body["requests"][0]["device"]
        .as_str()
        .unwrap()
        .to_string();
    let e = echo(&d, t0 + 0.01, 11.0, 19047.0);
    let r = upload(a1.clone(), vec![e.clone(), e.clone(), e.clone()]).await;
    assert_eq!(r, json!({"stored": 1, "joined": 1, "duplicates": 2}));
    let r = upload(a1.clone(), vec![e.clone()]).await;
    assert_eq!(
        r,
        json!({"stored": 0, "joined": 0, "duplicates": 1}),
        "the retry"
    );
    let f = fix.await.unwrap();
    assert_eq!(f.status, 503, "{}", f.text);
    let rows = s.state.store.echoes(None).unwrap();
    assert_eq!(rows.iter().filter(|r| r.device == d).count(), 1);
    let r = call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{d}/track"),
        Some(ADMIN),
        None,
    )
    .await;
    assert_eq!(r.body["fixes"][0]["echoes"], 1, "{}", r.text);
}

/// The batch that closes a ranging cycle (its last active anchor answering), sent again after
/// a lost answer, finds the cycle closed: it is still a repeat of stored echoes, counted in
/// `duplicates` and not stored twice.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_retried_after_its_cycle_closed_is_stored_once() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cycle_s = 5.0;
    let s = server_with(cfg, true);
    let (d, dt) = device(&s.app).await;
    let a1 = anchor(&s.app, "A1").await;
    let url = "/api/v1/anchors/A1/ranging-requests?timeout_s=0";
    assert_eq!(call(&s.app, "GET", url, Some(&a1), None).await.status, 200);
    let app = s.app.clone();
    let fix_url = format!("/api/v1/devices/{d}/fixes");
    let fix = tokio::spawn(async move { call(&app, "POST", &fix_url, Some(&dt), None).await });
    let url = "/api/v1/anchors/A1/ranging-requests?timeout_s=5";
    let r = call(&s.app, "GET", url, Some(&a1), None).await;
    let t0 = r.body["requests"][0]["t_start"].as_f64().expect(&r.text);
    let m = echo_batch(&d, t0);
    let body = json!({"anchor": "A1", "measurements": m});
    let r = call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        Some(body.clone()),
    )
    .await;
    assert_eq!(r.body, json!({"stored": 40, "joined": 40}), "{}", r.text);
    // Its only anchor answered: the cycle closes (a 503: one anchor gives no fix).
    let f = fix.await.unwrap();
    assert_eq!(f.status, 503, "{}", f.text);
    let r = call(
        &s.app,
        "POST",
        "/api/v1/measurements",
        Some(&a1),
        Some(body),
    )
    .await;
    assert_eq!(
        r.body,
        json!({"stored": 0, "joined": 0, "duplicates": 40}),
        "the retry after the close: {}",
        r.text
    );
    let rows = s.state.store.echoes(None).unwrap();
    assert_eq!(rows.iter().filter(|r| r.device == d).count(), 40);
}

/// The per-token 429 names its limit and flag and says when to retry; an unknown path under
/// /api/ answers 404 with the usual error body (not the static files' bodiless 405); a
/// track's `limit=0` is refused as its message says.
#[tokio::test]
async fn rate_limit_unknown_endpoint_and_track_limit_answers() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.rate_limit_per_s = 0.5;
    let s = server_with(cfg, false);
    let (d, dt) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/track");
    call(&s.app, "GET", &format!("{url}?limit=0"), Some(&dt), None)
        .await
        .assert_error(400, Some("limit"), None);
    let r = call(&s.app, "GET", &url, Some(&dt), None).await;
    r.assert_error(429, None, None);
    let e = r.body["error"].as_str().unwrap();
    assert!(e.contains("0.5") && e.contains("--rate-limit"), "{e}");
    let retry = r.headers.get("retry-after").expect("no Retry-After");
    assert_eq!(retry.to_str().unwrap(), "2");
    for method in ["POST", "GET", "DELETE"] {
        let r = call(&s.app, method, "/api/v1/nonexist", Some(ADMIN), None).await;
        r.assert_error(404, None, None);
        assert!(r.body["error"]
            .as_str()
            .unwrap()
            .contains("/api/v1/nonexist"));
    }
}

#[tokio::test]
async fn a_body_must_be_sent_as_json() {
    let s = server_with(Config::for_tests(false, ADMIN), false);
    let (d, dt) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/positions");
    // Each at its own time: a position at a time already stored is stored once.
    let body = |i: usize| {
        json!({"positions": [{"t": T0 + i as f64, "x": 1.0, "y": 2.0, "cov_xx": 0.5, "cov_yy": 0.5}]})
            .to_string()
    };
    let stored = || s.state.store.track(&d, 0.0, 100).unwrap().positions.len();
    let mut expected = 0;
    for (i, (media_type, status)) in [
        (Some("text/plain"), 415),
        (Some("application/x-www-form-urlencoded"), 415),
        (None, 415),
        (Some("application/json; charset=utf-8"), 200),
        (Some("Application/JSON"), 200),
        (Some("application/merge-patch+json"), 200),
    ]
    .into_iter()
    .enumerate()
    {
        let r = call_typed(
            &s.app,
            "POST",
            &url,
            Some(&dt),
            media_type,
            Body::from(body(i)),
        )
        .await;
        assert_eq!(r.status.as_u16(), status, "{media_type:?}: {}", r.text);
        if status == 415 {
            let e = r.body["error"].as_str().unwrap();
            assert!(e.contains("application/json"), "{e}");
            assert!(e.contains(media_type.unwrap_or("none")), "{e}");
        } else {
            expected += 1;
        }
        assert_eq!(stored(), expected, "{media_type:?}");
    }
    // An empty body needs no type (the fix request takes `{}` or nothing).
    let r = call_typed(&s.app, "POST", &url, Some(&dt), None, Body::empty()).await;
    assert_ne!(r.status.as_u16(), 415, "{}", r.text);
    // A site edit sent as text changes nothing.
    let before = call(&s.app, "GET", "/api/v1/site", None, None).await;
    let mut edited = before.body.clone();
    edited["anchors"].as_array_mut().unwrap().truncate(3);
    let r = call_typed(
        &s.app,
        "PUT",
        "/api/v1/site",
        Some(ADMIN),
        Some("text/plain"),
        Body::from(edited.to_string()),
    )
    .await;
    assert_eq!(r.status.as_u16(), 415, "{}", r.text);
    let after = call(&s.app, "GET", "/api/v1/site", None, None).await;
    assert!(before.body["anchors"].as_array().unwrap().len() > 3);
    assert_eq!(before.body, after.body);
}

#[tokio::test]
async fn answers_are_json_and_positions_are_stored_once() {
    let s = server_with(Config::for_tests(false, ADMIN), false);
    let (d, dt) = device(&s.app).await;
    // A known path asked with another method: 405 with the error body.
    let r = call(&s.app, "DELETE", "/api/v1/site", Some(ADMIN), None).await;
    assert_eq!(r.status.as_u16(), 405, "{}", r.text);
    assert!(
        r.body["error"]
            .as_str()
            .unwrap()
            .contains("does not take DELETE"),
        "{}",
        r.text
    );
    // A body that is not an object is refused as such, and stores nothing.
    let url = format!("/api/v1/devices/{d}/positions");
    for body in ["[]", "null", "3", "\"positions\""] {
        let r = call_raw(&s.app, "POST", &url, Some(&dt), Body::from(body)).await;
        assert_eq!(r.status.as_u16(), 400, "{body}: {}", r.text);
        assert!(
            r.body["error"].as_str().unwrap().contains("JSON object"),
            "{}",
            r.text
        );
        assert!(r.body["field"].is_null(), "{}", r.text);
    }
    // A long id is not echoed back whole.
    let long = "x".repeat(20_000);
    let r = call(
        &s.app,
        "DELETE",
        &format!("/api/v1/devices/{long}"),
        Some(ADMIN),
        None,
    )
    .await;
    assert!(r.status.is_client_error(), "{}", r.status);
    assert!(
        r.text.len() < 1000 && r.text.contains("characters more"),
        "{}",
        &r.text[..200.min(r.text.len())]
    );
    // The same batch twice (its answer lost, the phone sends it again): stored once.
    let batch = json!({"positions": (0..10).map(|i| json!({"t": T0 + i as f64, "x": i as f64, "y": 0.0,
        "cov_xx": 0.5, "cov_xy": 0.0, "cov_yy": 0.5})).collect::<Vec<_>>()});
    let r = call(&s.app, "POST", &url, Some(&dt), Some(batch.clone())).await;
    assert_eq!(r.body, json!({"stored": 10}), "{}", r.text);
    // The answer says so, as /measurements does: `stored` counts new rows only.
    for _ in 0..2 {
        let r = call(&s.app, "POST", &url, Some(&dt), Some(batch.clone())).await;
        assert_eq!(r.body, json!({"stored": 0, "duplicates": 10}), "{}", r.text);
    }
    let track = |q: &str| {
        let app = s.app.clone();
        let (d, dt) = (d.clone(), dt.clone());
        let q = q.to_string();
        async move {
            call(
                &app,
                "GET",
                &format!("/api/v1/devices/{d}/track{q}"),
                Some(&dt),
                None,
            )
            .await
        }
    };
    let r = track("").await;
    assert_eq!(
        r.body["positions"].as_array().unwrap().len(),
        10,
        "{}",
        r.text
    );
    assert_eq!(r.body["complete"], true);
    // A limit that leaves rows out says so: the newest, in time order.
    let r = track(&format!("?since={}&limit=3", T0 + 4.0)).await;
    let xs: Vec<f64> = r.body["positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["x"].as_f64().unwrap())
        .collect();
    assert_eq!(xs, [7.0, 8.0, 9.0]);
    assert_eq!(r.body["complete"], false, "{}", r.text);
    let r = track(&format!("?since={}&limit=6", T0 + 4.0)).await;
    assert_eq!(r.body["positions"].as_array().unwrap().len(), 6);
    assert_eq!(r.body["complete"], true, "{}", r.text);
    // One stored already, one new given twice: one row stored, two repeats.
    let p = |i: f64| json!({"t": T0 + i, "x": i, "y": 0.0, "cov_xx": 0.5, "cov_yy": 0.5});
    let mixed = json!({"positions": [p(9.0), p(20.0), p(20.0)]});
    let r = call(&s.app, "POST", &url, Some(&dt), Some(mixed)).await;
    assert_eq!(r.body, json!({"stored": 1, "duplicates": 2}), "{}", r.text);
    let r = track("").await;
    assert_eq!(r.body["positions"].as_array().unwrap().len(), 11);
}

#[tokio::test]
async fn a_put_site_must_be_one_the_server_can_range_in() {
    let s = server_with(Config::for_tests(false, ADMIN), false);
    let site = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    let bad = |edit: &dyn Fn(&mut Value)| {
        let mut v = site.clone();
        edit(&mut v);
        v
    };
    for (body, field, says) in [
        (
            bad(&|v| v["anchors"] = json!([])),
            "anchors",
            "at least 3 anchors",
        ),
        (
            bad(&|v| {
                for a in v["anchors"].as_array_mut().unwrap() {
                    a["x"] = json!(a["x"].as_f64().unwrap() * 1000.0);
                    a["y"] = json!(a["y"].as_f64().unwrap() * 1000.0);
                }
            }),
            "anchors",
            "in metres",
        ),
        (
            bad(&|v| v["gait"] = json!({"slope": -5.0, "intercept": 0.1})),
            "gait",
            "plausible",
        ),
    ] {
        let r = call(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(body)).await;
        r.assert_error(400, Some(field), None);
        assert!(r.text.contains(says), "{}", r.text);
    }
    assert_eq!(
        call(&s.app, "GET", "/api/v1/site", None, None).await.body,
        site
    );
    // Fields Tofu does not know are served back, after an anchor moves too (DESIGN.md's
    // formats are extended compatibly; a review found them dropped).
    let mut extended = site.clone();
    extended["vendor_note"] = json!({"by": "other tool"});
    extended["anchors"][0]["mac"] = json!("aa:bb");
    let r = call(&s.app, "PUT", "/api/v1/site", Some(ADMIN), Some(extended)).await;
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["vendor_note"]["by"], "other tool", "{}", r.text);
    let id = site["anchors"][0]["id"].as_str().unwrap().to_string();
    let r = call(
        &s.app,
        "POST",
        "/api/v1/anchors",
        Some(ADMIN),
        Some(json!({"id": id, "x": 1.0, "y": -5.0, "z": 2.5})),
    )
    .await;
    assert!(r.status == 200 || r.status == 201, "{}", r.text);
    let got = call(&s.app, "GET", "/api/v1/site", None, None).await.body;
    assert_eq!(got["vendor_note"]["by"], "other tool", "{got}");
    assert_eq!(got["anchors"][0]["mac"], "aa:bb", "{got}");
    assert_eq!(got["anchors"][0]["x"], 1.0, "{got}");
}

/// A bearer token the server does not know answers a 401 that says so and what to do (with
/// `--closed-registration`: ask the operator; otherwise: register again without it), the
/// same for every path, so it tells nothing of which device ids exist. A request without a
/// token is told to send one.
#[tokio::test]
async fn an_unknown_token_is_told_so_and_what_to_do() {
    let unknown = "tofu_device_0000000000000000000000000000000000000000000000000000000000000000";
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.closed_registration = true;
    let c = server_with(cfg, false);
    let r = call(&c.app, "POST", "/api/v1/devices", Some(ADMIN), None).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.text);
    let d = r.body["id"].as_str().unwrap().to_string();

    let r = call(&c.app, "POST", "/api/v1/devices", Some(unknown), None).await;
    r.assert_error(401, None, None);
    let e = r.body["error"].as_str().unwrap();
    assert!(
        e.contains("not known to this server")
            && e.contains("registration is closed")
            && e.contains("operator"),
        "{e}"
    );
    // The same answer for a device that exists and one that does not, with or without a body,
    // and for `?token=`.
    let body = || Some(json!({"positions": [{"t": T0, "x": 1, "y": 2, "cov_xx": 1, "cov_yy": 1}]}));
    for (method, path, b) in [
        ("GET", format!("/api/v1/devices/{d}/track"), None),
        (
            "GET",
            "/api/v1/devices/d-000000000000/track".to_string(),
            None,
        ),
        ("POST", format!("/api/v1/devices/{d}/positions"), body()),
        (
            "POST",
            "/api/v1/devices/d-000000000000/positions".to_string(),
            body(),
        ),
        ("POST", format!("/api/v1/devices/{d}/fixes"), None),
    ] {
        let r2 = call(&c.app, method, &path, Some(unknown), b).await;
        assert_eq!(r2.body, r.body, "{method} {path}");
    }
    let q = call(
        &c.app,
        "GET",
        &format!("/api/v1/stream?token={unknown}"),
        None,
        None,
    )
    .await;
    assert_eq!(q.body, r.body, "?token=");
    assert!(!r.text.contains(&d), "{}", r.text);

    // Open registration: register again, without the token.
    let o = server(false);
    let r = call(
        &o.app,
        "GET",
        "/api/v1/devices/d-000000000000/track",
        Some(unknown),
        None,
    )
    .await;
    r.assert_error(401, None, None);
    let e = r.body["error"].as_str().unwrap();
    assert!(
        e.contains("not known to this server") && e.contains("POST /api/v1/devices"),
        "{e}"
    );
    let r = call(&o.app, "POST", "/api/v1/devices", Some(unknown), None).await;
    assert_eq!(r.body["error"].as_str(), Some(e), "{}", r.text);
    // No token at all.
    let r = call(
        &o.app,
        "GET",
        "/api/v1/devices/d-000000000000/track",
        None,
        None,
    )
    .await;
    r.assert_error(401, None, None);
    let e = r.body["error"].as_str().unwrap();
    assert!(
        e.contains("missing bearer token") && e.contains("Authorization: Bearer"),
        "{e}"
    );
}

/// An echo an anchor sent for one cycle, retried after that cycle closed and landing within
/// `JOIN_SLACK_S` of the next cycle's start, is a repeat the store already holds: it neither
/// enters the new cycle nor counts its anchor as answering there (it did: the anchor's next
/// fix used old echoes, and a cycle could close on them without the anchor's new answer).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_old_echo_retried_into_the_next_cycle_is_not_used_by_it() {
    let mut cfg = Config::for_tests(false, ADMIN);
    cfg.cycle_s = 3.0;
    let s = server_with(cfg, true);
    let (d, dt) = device(&s.app).await;
    let a1 = anchor(&s.app, "A1").await;
    let url = "/api/v1/anchors/A1/ranging-requests?timeout_s=0";
    assert_eq!(call(&s.app, "GET", url, Some(&a1), None).await.status, 200);
    let open_fix = || {
        let (app, url, dt) = (
            s.app.clone(),
            format!("/api/v1/devices/{d}/fixes"),
            dt.clone(),
        );
        tokio::spawn(async move { call(&app, "POST", &url, Some(&dt), None).await })
    };
    let request = || async {
        let url = "/api/v1/anchors/A1/ranging-requests?timeout_s=5";
        let r = call(&s.app, "GET", url, Some(&a1), None).await;
        r.body["requests"][0]["t_start"].as_f64().expect(&r.text)
    };
    let upload = |m: Vec<Value>| {
        let body = json!({"anchor": "A1", "measurements": m});
        call(
            &s.app,
            "POST",
            "/api/v1/measurements",
            Some(&a1),
            Some(body),
        )
    };
    let fix = open_fix();
    let t1 = request().await;
    let old = echo_batch(&d, t1);
    assert_eq!(
        upload(old.clone()).await.body,
        json!({"stored": 40, "joined": 40})
    );
    let f = fix.await.unwrap();
    assert_eq!(f.status, 503, "{}", f.text);
    // The next cycle opens at once: the old batch's times lie within 1 s of its start.
    let t_open = std::time::Instant::now();
    let fix = open_fix();
    let t2 = request().await;
    assert!(
        t2 - t1 < 0.9,
        "the second cycle opened {} s after the first",
        t2 - t1
    );
    let r = upload(old).await;
    assert_eq!(
        r.body,
        json!({"stored": 0, "joined": 0, "duplicates": 40}),
        "the retry: {}",
        r.text
    );
    // The retry did not answer for A1: the cycle is still open.
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    assert!(
        !fix.is_finished(),
        "the cycle closed on the retried old echoes"
    );
    // A1's own answer to this cycle (12 cycles further) closes it, and is all the fix uses.
    let new: Vec<Value> = (0..40)
        .map(|i| {
            let rate = [1.0, 2.0, 5.5, 11.0][i % 4];
            let cycles = [27915.0, 23001.0, 19939.0, 19047.0][i % 4] + 12.0;
            echo(&d, t2 + 0.1 + 0.001 * i as f64, rate, cycles)
        })
        .collect();
    assert_eq!(upload(new).await.body, json!({"stored": 40, "joined": 40}));
    let f = fix.await.unwrap();
    assert_eq!(f.status, 503, "{}", f.text);
    assert!(
        t_open.elapsed().as_secs_f64() < 2.5,
        "the cycle waited for its end"
    );
    let r = call(
        &s.app,
        "GET",
        &format!("/api/v1/devices/{d}/track"),
        Some(ADMIN),
        None,
    )
    .await;
    let fixes = r.body["fixes"].as_array().unwrap();
    assert_eq!(fixes.len(), 2, "{}", r.text);
    assert_eq!(
        fixes[1]["echoes"], 40,
        "the second cycle used old echoes: {}",
        r.text
    );
    let rows = s.state.store.echoes(None).unwrap();
    assert_eq!(rows.len(), 80);
    assert_eq!(rows.iter().filter(|r| r.cycle == Some(1)).count(), 40);
    assert_eq!(rows.iter().filter(|r| r.cycle == Some(2)).count(), 40);
}

/// One Server-Sent Event: its `event:` type and its `data:`.
#[derive(Debug)]
struct SseEvent {
    event: String,
    data: String,
}

/// Reads the next `n` events of an SSE body (comments skipped), fewer when the body ends or
/// stays silent for 2 s first.
async fn sse_events(
    body: &mut axum::body::BodyDataStream,
    buf: &mut String,
    n: usize,
) -> Vec<SseEvent> {
    let mut out = Vec::new();
    while out.len() < n {
        if let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let mut e = SseEvent {
                event: "message".into(),
                data: String::new(),
            };
            let mut any = false;
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("event:") {
                    e.event = v.trim().to_string();
                    any = true;
                } else if let Some(v) = line.strip_prefix("data:") {
                    e.data.push_str(v.trim_start());
                    any = true;
                }
            }
            if any {
                out.push(e);
            }
            continue;
        }
        match tokio::time::timeout(std::time::Duration::from_secs(2), next(body)).await {
            Ok(Some(chunk)) => buf.push_str(&String::from_utf8_lossy(&chunk)),
            _ => break,
        }
    }
    out
}

/// The admin stream (`GET /api/v1/stream`), not yet read.
async fn admin_stream(s: &TestServer) -> axum::body::BodyDataStream {
    let req = axum::http::Request::get(format!("/api/v1/stream?token={ADMIN}"))
        .body(Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(s.app.clone(), req)
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    resp.into_body().into_data_stream()
}

/// A phone whose clock runs 600 s behind the server's: its report after a server fix is
/// newer than the fix, and the admin stream shows it (it was hidden for 10 minutes: compared
/// with the fix, its stamp looked 600 s older). The offset its reports show is used, not
/// guessed: a report measured before a later fix (stamped after the phone's last report)
/// and uploaded after that fix is still hidden.
#[tokio::test]
async fn a_phone_clock_behind_the_servers_keeps_its_reports_after_a_fix() {
    const BEHIND_S: f64 = 600.0;
    let s = server(true);
    let clock = s.clock.clone().unwrap();
    let (d, dt) = device(&s.app).await;
    let mut stream = admin_stream(&s).await;
    let mut buf = String::new();
    let url = format!("/api/v1/devices/{d}/positions");
    let report = |t: f64, x: f64| {
        let body = json!({"positions": [{"t": t, "x": x, "y": 0.0, "cov_xx": 0.5, "cov_yy": 0.5}]});
        call(&s.app, "POST", &url, Some(&dt), Some(body))
    };
    let phone_now = || s.state.clock.now() - BEHIND_S;
    let fix_url = format!("/api/v1/devices/{d}/fixes");
    let fix = || call(&s.app, "POST", &fix_url, Some(&dt), None);
    let event = |e: &SseEvent| -> Value {
        assert_eq!(e.event, "position", "{e:?}");
        serde_json::from_str(&e.data).unwrap()
    };

    assert_eq!(report(phone_now(), 1.0).await.status, 200);
    clock.advance_to(T0 + 1.0);
    let f = fix().await;
    assert_eq!(f.status, 200, "{}", f.text);
    clock.advance_to(s.state.clock.now() + 0.5);
    let t_report2 = phone_now();
    assert_eq!(report(t_report2, 2.0).await.status, 200);
    let got = sse_events(&mut stream, &mut buf, 3).await;
    let got: Vec<Value> = got.iter().map(event).collect();
    assert_eq!(
        got.iter()
            .map(|v| v["source"].as_str().unwrap())
            .collect::<Vec<_>>(),
        ["phone", "fix", "phone"],
        "the report after the fix is not on the stream: {got:?}"
    );
    assert_eq!(got[2]["x"], 2.0, "{got:?}");

    // Another fix; then a report the phone measured 0.3 s before it, uploaded after it.
    clock.advance_to(s.state.clock.now() + 2.0);
    let f = fix().await;
    assert_eq!(f.status, 200, "{}", f.text);
    let fix2 = sse_events(&mut stream, &mut buf, 1).await;
    let fix2 = event(fix2.first().expect("the second fix is not on the stream"));
    assert_eq!(fix2["source"], "fix", "{fix2}");
    let t_fix2 = fix2["t"].as_f64().unwrap();
    assert!(
        t_fix2 - BEHIND_S - 0.3 > t_report2,
        "stamped after the last report"
    );
    clock.advance_to(s.state.clock.now() + 0.5);
    assert_eq!(report(t_fix2 - BEHIND_S - 0.3, 3.0).await.status, 200);
    assert_eq!(report(phone_now(), 4.0).await.status, 200);
    let next = sse_events(&mut stream, &mut buf, 1).await;
    let next = event(next.first().expect("the newer report is not on the stream"));
    assert_eq!(
        next["x"], 4.0,
        "a report older than the fix replaced it, or the newer one is missing: {next}"
    );
}

/// The admin stream of a reader that stalled (its socket full, so the server stopped
/// reading the feed for it) and fell more than the feed's `FEED_CAPACITY` messages behind: it is told
/// how many it missed (`event: lagged`, `{"skipped": n}`), gets every device's latest again,
/// and the stream goes on. It skipped them silently, so a device's last move, or its
/// removal, could stay missing from the map.
#[tokio::test]
async fn a_stalled_admin_stream_is_told_what_it_missed_and_goes_on() {
    let s = server(false);
    let (d, dt) = device(&s.app).await;
    let url = format!("/api/v1/devices/{d}/positions");
    let p = json!({"t": T0, "x": 1.5, "y": 2.5, "cov_xx": 0.5, "cov_yy": 0.5});
    assert_eq!(
        call(&s.app, "POST", &url, Some(&dt), Some(p)).await.status,
        200
    );
    // Subscribed, and not read while 100 messages more than the feed holds are sent: the
    // oldest 100 are dropped for this reader.
    let capacity = tofu::serve::app::FEED_CAPACITY;
    let mut stream = admin_stream(&s).await;
    for i in 0..capacity + 100 {
        s.state.feed.send(format!("{{\"n\":{i}}}")).unwrap();
    }
    let mut buf = String::new();
    let got = sse_events(&mut stream, &mut buf, 3).await;
    assert_eq!(got[0].event, "position", "{got:?}");
    assert!(got[0].data.contains(&d), "the snapshot: {got:?}");
    assert_eq!(
        got[1].event, "lagged",
        "no word of the skipped messages: {got:?}"
    );
    let lag: Value = serde_json::from_str(&got[1].data).unwrap();
    assert_eq!(lag["skipped"], 100, "{lag}");
    assert_eq!(got[2].event, "position", "{got:?}");
    assert!(
        got[2].data.contains(&d) && got[2].data.contains("1.5"),
        "the latest again: {got:?}"
    );
    let rest = sse_events(&mut stream, &mut buf, capacity).await;
    assert_eq!(rest.len(), capacity);
    for (k, e) in rest.iter().enumerate() {
        assert_eq!(e.data, format!("{{\"n\":{}}}", 100 + k), "{e:?}");
    }
    s.state.feed.send("{\"after\":1}".into()).unwrap();
    let after = sse_events(&mut stream, &mut buf, 1).await;
    assert_eq!(
        after.first().map(|e| e.data.as_str()),
        Some("{\"after\":1}"),
        "the stream did not go on"
    );
}

/// A demo walk whose reader stalls for a minute loses no line and goes on: the walk is
/// generated as it is read (no channel to fall behind in). The minute it missed comes in
/// pieces of at most `CATCH_UP_S` (1 s) of walk, not as one chunk of 60 s of lines (about
/// 19,000, built at once on the server).
#[tokio::test]
async fn a_demo_walk_after_a_reader_stall_loses_nothing_and_comes_in_bounded_chunks() {
    let s = server(true);
    let clock = s.clock.clone().unwrap();
    let (d, dt) = device(&s.app).await;
    let req = axum::http::Request::get(format!("/api/v1/demo/walk?device={d}&token={dt}"))
        .body(Body::empty())
        .unwrap();
    let resp = tower::ServiceExt::oneshot(s.app.clone(), req)
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    let mut body = resp.into_body().into_data_stream();
    let mut text = String::new();
    for _ in 0..10 {
        text.push_str(&String::from_utf8_lossy(&next(&mut body).await.unwrap()));
    }
    // The reader stalls for 60 s.
    clock.advance_to(s.state.clock.now() + 60.0);
    // 60 pieces of 1 s and some ticks; a bound, so that a stream spinning on empty chunks
    // fails instead of hanging.
    let mut last_t = 0.0;
    for _ in 0..2000 {
        if last_t >= 61.5 {
            break;
        }
        let c = next(&mut body)
            .await
            .expect("the walk ended after the stall");
        let c = String::from_utf8_lossy(&c);
        if c.trim().is_empty() {
            continue;
        }
        let lines = tofu_core::trace::parse_trace(&c).unwrap();
        let (first, last) = (lines[0].t, lines[lines.len() - 1].t);
        assert!(
            last - first <= tofu::serve::api::demo::CATCH_UP_S + 1e-9,
            "a chunk spans {first:.3} to {last:.3} s of walk ({} lines)",
            lines.len()
        );
        last_t = last;
        text.push_str(&c);
    }
    assert!(
        last_t >= 61.5,
        "2000 chunks reached only {last_t} s of walk"
    );
    let events = tofu_core::trace::parse_trace(&text).unwrap();
    let sim = tofu_core::sim::simulate(
        0,
        tofu_core::sim::Scenario::ThesisTestbed,
        &Default::default(),
    );
    let last_t = events.last().unwrap().t;
    let expect: Vec<_> = sim
        .events
        .iter()
        .filter(|e| e.t <= last_t)
        .cloned()
        .collect();
    assert_eq!(events.len(), expect.len());
    assert!(
        events == expect,
        "lines were lost or changed across the stall"
    );
}
