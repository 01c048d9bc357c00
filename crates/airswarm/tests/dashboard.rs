//! The web dashboard of `airswarm run` against a simulated swarm of three: driven in Debian's
//! headless Chromium by `tests/peers/dashboard_browser.js` (playwright-core), attacked from a
//! hostile page in the same browser (`tests/peers/dashboard_hostile.js`), its Host / Origin /
//! content-type rules over plain HTTP, its token check when it listens beyond localhost, and
//! the truth drawn beside the flown pose (`tests/peers/dashboard_truth.js`). All traffic stays
//! on loopback.

mod common;

use common::{root, start_reading, start_until, Proc};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A swarm config for three simulated drones at `base.1 .. base.3`, station at `base.100`.
fn config(tag: &str, base: &str) -> PathBuf {
    let mut toml = format!("[station]\nbind = \"{base}.100\"\ncommand_port = 8889\n");
    for k in 1..=3 {
        toml.push_str(&format!("\n[[drone]]\nid = \"d{k}\"\naddress = \"{base}.{k}\"\nsdk = \"2.0\"\nvideo_port = {}\n", 11110 + k));
    }
    let path = common::scratch(&format!("dashboard-{tag}.toml"));
    std::fs::write(&path, toml).unwrap();
    path
}

/// The simulator and `airswarm run` with its dashboard on `listen`, flying on the simulator's
/// truth; returns them and what `run` printed up to the last drone's connection.
fn swarm(tag: &str, base: &str, listen: &str) -> (Proc, Proc, Vec<String>, String) {
    swarm_with(tag, base, listen, &[], "d3: ok")
}

fn swarm_with(
    tag: &str,
    base: &str,
    listen: &str,
    extra: &[&str],
    ready: &str,
) -> (Proc, Proc, Vec<String>, String) {
    swarm_posed(tag, base, listen, "--truth", extra, ready)
}

/// As [`swarm_with`], with `run` given the simulator's truth endpoint by `truth_flag`
/// (`--truth` to fly on it, `--truth-view` only to show it).
fn swarm_posed(
    tag: &str,
    base: &str,
    listen: &str,
    truth_flag: &str,
    extra: &[&str],
    ready: &str,
) -> (Proc, Proc, Vec<String>, String) {
    let truth = format!("{base}.200:9999");
    let mut sim = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    sim.args([
        "sim",
        "--drones",
        "3",
        "--bind",
        &format!("{base}.1"),
        "--truth",
        &truth,
        "--seed",
        "4",
    ]);
    let sim = start_until(sim, "true poses");
    let mut run = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    run.args(["run", "--config"])
        .arg(config(tag, base))
        .args([truth_flag, &truth, "--listen", listen])
        .args(extra);
    // Commands come from standard input: an open pipe that never speaks keeps `run` serving.
    run.stdin(Stdio::piped());
    let (run, lines) = start_reading(run, ready);
    (sim, run, lines, truth)
}

fn printed<'a>(lines: &'a [String], prefix: &str) -> &'a str {
    lines
        .iter()
        .find_map(|l| l.strip_prefix(prefix))
        .unwrap_or_else(|| panic!("no {prefix:?} in {lines:?}"))
        .trim()
}

/// Runs one of the browser peers under Node.js with playwright-core; its last line, as JSON.
fn browser_peer(script: &str, args: &[&str]) -> serde_json::Value {
    let modules = std::env::var_os("AIRSWARM_NODE_MODULES")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".node/node_modules"));
    assert!(
        modules.join("playwright-core").exists(),
        "{} has no playwright-core: run scripts/test",
        modules.display()
    );
    let out = Command::new("node")
        .arg(root().join("tests/peers").join(script))
        .args(args)
        .env("NODE_PATH", &modules)
        .output()
        .expect("node (Node.js) must be installed");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// Every drone's truth from the simulator's truth endpoint.
fn truth_of(addr: &str) -> serde_json::Value {
    let s = std::net::UdpSocket::bind((addr.rsplit_once(':').unwrap().0, 0)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s.send_to(b"truth?", addr).unwrap();
    let mut buf = vec![0u8; 65536];
    let n = s.recv(&mut buf).unwrap();
    serde_json::from_slice(&buf[..n]).unwrap()
}

fn port_of(url: &str) -> u16 {
    url.trim_start_matches("http://")
        .split(['/', ':'])
        .nth(1)
        .and_then(|p| p.parse().ok())
        .unwrap()
}

#[test]
fn a_hostile_page_in_the_operators_browser_moves_no_drone() {
    let (_sim, _run, lines, truth) = swarm("hostile", "127.0.77", "127.0.77.100:0");
    let url = printed(&lines, "dashboard:").to_string();
    let seen = browser_peer("dashboard_hostile.js", &["attack", &url, "127.0.77.50"]);
    eprintln!("the hostile page saw: {seen}");
    assert_eq!(seen["ok"], true, "{seen}");
    let x = &seen["cross_site"];
    // The no-cors fetch and the forms are sent (a browser does not stop them); the CORS fetch
    // is stopped at its preflight; the WebSocket reads nothing.
    assert_eq!(x["no_cors"], "sent, opaque=true", "{seen}");
    assert!(
        x["cors_json"].as_str().unwrap().starts_with("blocked"),
        "{seen}"
    );
    assert_eq!(x["form_text_plain"], "submitted", "{seen}");
    assert!(
        !x["websocket"].as_str().unwrap().starts_with("read"),
        "{seen}"
    );
    // Rebinding: same-origin for the browser, refused by the dashboard's Host check.
    let r = &seen["rebinding"];
    assert_eq!(r["page"], 403, "{seen}");
    assert!(
        r["takeoff"].as_str().unwrap().starts_with("403")
            && r["takeoff"]
                .as_str()
                .unwrap()
                .contains("not this dashboard"),
        "{seen}"
    );
    assert_eq!(r["state"], 403, "{seen}");
    assert!(
        !r["websocket"].as_str().unwrap().starts_with("read"),
        "{seen}"
    );
    // No drone moved, none was even commanded.
    for d in truth_of(&truth).as_array().unwrap() {
        assert_eq!(d["flight"], "Landed", "{d}");
        assert_eq!(d["motions"], serde_json::json!([]), "{d}");
    }
    // The dashboard counted every refusal and shows them on the page's event list.
    let (_, body) = http_to("127.0.77.100", port_of(&url), "GET", "/api/state", None, "");
    let state: serde_json::Value = serde_json::from_str(&body).unwrap();
    let refused = &state["refused"];
    eprintln!("the dashboard refused: {refused}");
    // Origin: the no-cors POST, the preflight, two forms, the WebSocket. Host: the rebound
    // page, its POST, its GET and its WebSocket.
    assert!(refused["origin"].as_u64().unwrap_or(0) >= 5, "{state}");
    assert!(refused["host"].as_u64().unwrap_or(0) >= 4, "{state}");
    let events = state["events"].as_array().unwrap();
    assert!(
        events.iter().any(|e| e
            .as_str()
            .unwrap()
            .contains("refused POST /api/takeoff: Origin \"http://127.0.77.50")),
        "{state}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.as_str().unwrap().contains("Host \"evil.test")),
        "{state}"
    );
}

#[test]
fn a_real_browser_takes_off_and_lands_three_drones_from_the_page() {
    let (_sim, _run, lines, truth) = swarm("browser", "127.0.74", "127.0.74.100:0");
    let url = printed(&lines, "dashboard:").to_string();
    let artifacts = root().join("target/test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let shot = artifacts.join("dashboard.png");
    let _ = std::fs::remove_file(&shot);
    let seen = browser_peer(
        "dashboard_browser.js",
        &[&url, &truth, "3", shot.to_str().unwrap()],
    );
    assert_eq!(seen["ok"], true, "{seen}");
    assert!(seen["updates_per_s"].as_f64().unwrap() >= 10.0, "{seen}");
    // At 1280 px wide the table fits and every Emergency button is in sight (the peer checks
    // each against the viewport); hovering drones are drawn from the front.
    assert_eq!(
        seen["layout"]["buttons"].as_array().map(Vec::len),
        Some(4),
        "{seen}"
    );
    assert_eq!(seen["plan_view"][0], "front", "{seen}");
    // Each drone took off once from the page's buttons; all but the last, whose emergency was
    // held, landed once; a single click on "Emergency all" cut nothing.
    let motions = seen["motions"].as_array().unwrap();
    assert_eq!(motions.len(), 3, "{seen}");
    for m in &motions[..2] {
        assert_eq!(m, &serde_json::json!(["takeoff", "land"]), "{seen}");
    }
    assert_eq!(motions[2], serde_json::json!(["takeoff"]), "{seen}");
    let held = &seen["after_hold"];
    assert!(
        held[0] == "Flying" && held[1] == "Flying" && (held[2] == "Falling" || held[2] == "Landed"),
        "{seen}"
    );
    assert!(
        std::fs::metadata(&shot).unwrap().len() > 20_000,
        "screenshot {}",
        shot.display()
    );
}

/// One HTTP/1.1 request to `addr:port` (on loopback) with exactly these headers; the status
/// code and body.
fn raw(
    addr: &str,
    port: u16,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &str,
) -> (u16, String) {
    let mut s = TcpStream::connect((addr, port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    let upgrade = headers
        .iter()
        .any(|(k, _)| k.eq_ignore_ascii_case("upgrade"));
    req.push_str(&format!(
        "Content-Length: {}\r\n{}\r\n{body}",
        body.len(),
        if upgrade { "" } else { "Connection: close\r\n" }
    ));
    s.write_all(req.as_bytes()).unwrap();
    // Until the server closes, or the whole answer is in (a connection asking to upgrade stays
    // open): the head of a switch to WebSocket, or the head and Content-Length bytes.
    let mut resp = String::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = s.read(&mut buf).unwrap();
        resp.push_str(&String::from_utf8_lossy(&buf[..n]));
        let complete = resp.split_once("\r\n\r\n").is_some_and(|(head, body)| {
            let length = head.lines().find_map(|l| {
                l.to_ascii_lowercase()
                    .strip_prefix("content-length:")
                    .and_then(|v| v.trim().parse::<usize>().ok())
            });
            head.starts_with("HTTP/1.1 101") || length.is_some_and(|l| body.len() >= l)
        });
        if n == 0 || complete {
            break;
        }
    }
    let code = resp
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (
        code,
        resp.split_once("\r\n\r\n")
            .map_or(String::new(), |(_, b)| b.to_string()),
    )
}

/// A script's request: Host 127.0.0.1, a JSON body, the token when given, no Origin.
fn http_to(
    host: &str,
    port: u16,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: &str,
) -> (u16, String) {
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut headers = vec![("Host", "127.0.0.1"), ("Content-Type", "application/json")];
    if let Some(a) = &auth {
        headers.push(("Authorization", a));
    }
    raw(host, port, method, path, &headers, body)
}

fn http(port: u16, method: &str, path: &str, token: Option<&str>, body: &str) -> (u16, String) {
    http_to("127.0.0.1", port, method, path, token, body)
}

#[test]
fn beyond_localhost_every_action_needs_the_token() {
    let (_sim, _run, lines, _) = swarm("token", "127.0.75", "0.0.0.0:0");
    let token = printed(&lines, "dashboard token:").to_string();
    let url = printed(&lines, "dashboard:");
    assert!(url.contains(&format!("#token={token}")), "{url}");
    let port = port_of(url);
    let stop = r#"{"drones":"all"}"#;
    assert_eq!(http(port, "POST", "/api/stop", None, stop).0, 401);
    assert_eq!(
        http(
            port,
            "POST",
            "/api/takeoff",
            Some("0123456789abcdef0123456789abcdef"),
            stop
        )
        .0,
        401
    );
    assert_eq!(
        http(port, "POST", "/api/gains", None, r#"{"alpha":0.1}"#).0,
        401
    );
    // Reading is open; it says a token is needed.
    let (code, body) = http(port, "GET", "/api/state", None, "");
    assert_eq!(code, 200);
    assert!(body.contains("\"token_required\":true"), "{body}");
    // With the token the action is carried out: all three drones answer.
    let (code, body) = http(port, "POST", "/api/stop", Some(&token), stop);
    assert_eq!(code, 200, "{body}");
    assert!(body.contains("\"d1\"") && body.contains("\"d3\""), "{body}");
    // Bad requests get a reason, not a crash.
    let (code, body) = http(
        port,
        "POST",
        "/api/land",
        Some(&token),
        r#"{"drones":["d9"]}"#,
    );
    assert_eq!(code, 400, "{body}");
    assert!(body.contains("no drone"), "{body}");
    let (code, _) = http(port, "POST", "/api/letters", Some(&token), "not json");
    assert_eq!(code, 400);
    // Nothing uploaded yet, so there is nothing to start.
    let (code, body) = http(port, "POST", "/api/start", Some(&token), stop);
    assert_eq!(code, 409, "{body}");
    // The page itself, opened with the printed URL, acts with the token it carries.
    let page = browser_peer("dashboard_hostile.js", &["page", url]);
    assert_eq!(page["ok"], true, "{page}");
    assert!(
        page["answer"].as_str().unwrap().contains("\"d3\":\"ok\""),
        "{page}"
    );
}

#[test]
fn requests_not_from_the_dashboards_page_are_refused() {
    let (_sim, _run, lines, truth) = swarm_with(
        "rules",
        "127.0.78",
        "127.0.78.100:0",
        &["--allow-host", "lab-pc.local"],
        "d3: ok",
    );
    let port = port_of(printed(&lines, "dashboard:"));
    let own_host = format!("127.0.78.100:{port}");
    let own = format!("http://{own_host}");
    let all = r#"{"drones":"all"}"#;
    let json = ("Content-Type", "application/json");
    let req = |method: &str, path: &str, headers: &[(&str, &str)]| {
        raw(
            "127.0.78.100",
            port,
            method,
            path,
            headers,
            if method == "POST" { all } else { "" },
        )
    };
    // A hostile page's no-cors fetch: text/plain from another origin.
    let (code, body) = req(
        "POST",
        "/api/takeoff",
        &[
            ("Host", &own_host),
            ("Origin", "http://evil.example"),
            ("Content-Type", "text/plain;charset=UTF-8"),
        ],
    );
    assert_eq!(code, 403, "{body}");
    assert!(body.contains("\"refused\":\"origin\""), "{body}");
    // DNS rebinding: the hostile name in Host, and an Origin that matches it.
    let (code, body) = req(
        "POST",
        "/api/emergency",
        &[
            ("Host", &format!("evil.example:{port}")),
            ("Origin", &format!("http://evil.example:{port}")),
            json,
        ],
    );
    assert_eq!(code, 403, "{body}");
    assert!(body.contains("\"refused\":\"host\""), "{body}");
    assert_eq!(
        req(
            "GET",
            "/api/state",
            &[("Host", &format!("evil.example:{port}"))]
        )
        .0,
        403
    );
    // No Origin and no Referer (without a token).
    assert_eq!(
        req("POST", "/api/takeoff", &[("Host", &own_host), json]).0,
        403
    );
    // The dashboard's own origin, but not JSON (what a form can send).
    let (code, body) = req(
        "POST",
        "/api/takeoff",
        &[
            ("Host", &own_host),
            ("Origin", &own),
            ("Content-Type", "application/x-www-form-urlencoded"),
        ],
    );
    assert_eq!(code, 403, "{body}");
    assert!(body.contains("content_type"), "{body}");
    // The WebSocket from another site.
    let ws = [
        ("Host", own_host.as_str()),
        ("Origin", "http://evil.example"),
        ("Upgrade", "websocket"),
        ("Connection", "Upgrade"),
        ("Sec-WebSocket-Version", "13"),
        ("Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="),
    ];
    assert_eq!(raw("127.0.78.100", port, "GET", "/ws", &ws, "").0, 403);
    // Nothing moved.
    for d in truth_of(&truth).as_array().unwrap() {
        assert_eq!(d["motions"], serde_json::json!([]), "{d}");
    }
    // What the page sends is served: own Origin, or own Referer; the allowed name; localhost.
    assert_eq!(
        req(
            "POST",
            "/api/stop",
            &[("Host", &own_host), ("Origin", &own), json]
        )
        .0,
        200
    );
    assert_eq!(
        req(
            "POST",
            "/api/stop",
            &[("Host", &own_host), ("Referer", &format!("{own}/")), json]
        )
        .0,
        200
    );
    assert_eq!(
        req(
            "GET",
            "/api/state",
            &[("Host", &format!("lab-pc.local:{port}"))]
        )
        .0,
        200
    );
    assert_eq!(
        req(
            "GET",
            "/api/state",
            &[("Host", &format!("localhost:{port}"))]
        )
        .0,
        200
    );
    let mut ws_own = ws;
    ws_own[1].1 = &own;
    let (code, _) = raw("127.0.78.100", port, "GET", "/ws", &ws_own, "");
    assert_eq!(code, 101);
    let (_, body) = req("GET", "/api/state", &[("Host", &own_host)]);
    let state: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        state["refused"],
        serde_json::json!({"host": 2, "origin": 3, "content_type": 1}),
        "{state}"
    );
}

#[test]
fn the_table_shows_a_thumbnail_of_each_drones_video() {
    let (_sim, _run, lines, _) = swarm_with(
        "video",
        "127.0.76",
        "127.0.76.100:0",
        &["--video"],
        "d3: video on",
    );
    let port = port_of(printed(&lines, "dashboard:"));
    // The real Tello clip, datagram by datagram at about 30 frames a second, into d1's video port.
    let capture = testdata::shared("tello-video/test_udp_payloads.lenprefixed.bin");
    let bytes = std::fs::read(&capture).expect("shared data present");
    let replay = std::thread::spawn(move || {
        let s = std::net::UdpSocket::bind("127.0.76.1:0").unwrap();
        let mut at = 0;
        while at + 4 <= bytes.len() {
            let n = u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
                as usize;
            let d = &bytes[at + 4..at + 4 + n];
            s.send_to(d, "127.0.76.100:11111").unwrap();
            std::thread::sleep(Duration::from_micros(if d.len() < 1458 {
                30_000
            } else {
                300
            }));
            at += 4 + n;
        }
    });
    let mut state = serde_json::Value::Null;
    for _ in 0..60 {
        let (_, body) = http_to("127.0.76.100", port, "GET", "/api/state", None, "");
        state = serde_json::from_str(&body).unwrap();
        if state["drones"][0]["video"]
            .as_str()
            .is_some_and(|v| v.starts_with("data:image/png;base64,"))
            && state["drones"][0]["video_fps"].as_f64().unwrap_or(0.0) > 5.0
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    replay.join().unwrap();
    let d = &state["drones"];
    assert!(
        d[0]["video"].as_str().is_some_and(|v| v.len() > 1000),
        "{}",
        d[0]
    );
    assert!(d[0]["video_fps"].as_f64().unwrap() > 5.0, "{}", d[0]);
    assert_eq!(d[0]["video_frames_lost"], 0, "{}", d[0]);
    // The others receive nothing: no thumbnail, and no frame rate.
    assert!(
        d[1]["video"].is_null() && d[1]["video_fps"] == 0.0,
        "{}",
        d[1]
    );
}

#[test]
fn the_page_draws_each_drones_truth_beside_the_pose_it_flies_on() {
    // Poses come from tracker datagrams, 0.4 m east of the truth; the truth is only shown.
    let poses = "127.0.73.150:7010";
    let (_sim, _run, lines, truth) = swarm_posed(
        "truthview",
        "127.0.73",
        "127.0.73.100:0",
        "--truth-view",
        &["--pose-listen", poses],
        "d3: ok",
    );
    let url = printed(&lines, "dashboard:").to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let sender = {
        let (stop, truth) = (stop.clone(), truth.clone());
        std::thread::spawn(move || {
            let s = std::net::UdpSocket::bind("127.0.73.151:0").unwrap();
            while !stop.load(Ordering::Relaxed) {
                let offset: Vec<_> = truth_of(&truth)
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| {
                        let ip = d["address"].as_str().unwrap().split(':').next().unwrap();
                        let k = ip.rsplit('.').next().unwrap();
                        serde_json::json!({
                            "id": format!("d{k}"),
                            "x_m": d["x_m"].as_f64().unwrap() + 0.4,
                            "y_m": d["y_m"],
                            "z_m": d["z_m"],
                            "yaw_deg": 0.0,
                        })
                    })
                    .collect();
                s.send_to(serde_json::to_string(&offset).unwrap().as_bytes(), poses)
                    .unwrap();
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };
    let seen = browser_peer("dashboard_truth.js", &[&url, "3"]);
    stop.store(true, Ordering::Relaxed);
    sender.join().unwrap();
    assert_eq!(seen["ok"], true, "{seen}");
    for k in 0..3 {
        // The table gives the distance, the plan view draws it at the view's scale...
        let off_cm = seen["off_cm"][k].as_f64().unwrap();
        assert!((off_cm - 40.0).abs() < 0.5, "{seen}");
        let drawn_m = seen["drawn_apart_m"][k].as_f64().unwrap();
        assert!((drawn_m - 0.4).abs() < 0.02, "{seen}");
        // ...as a ring in the drone's colour (inked on most of its circle, empty inside) and
        // a filled dot.
        assert!(seen["ring_inked"][k].as_f64().unwrap() >= 0.75, "{seen}");
        assert_eq!(seen["ring_hollow"][k], true, "{seen}");
        assert_eq!(seen["dot_filled"][k], true, "{seen}");
    }
}
