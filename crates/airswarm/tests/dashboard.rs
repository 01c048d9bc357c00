//! The web dashboard of `airswarm run` against a simulated swarm of three: driven in Debian's
//! headless Chromium by `tests/peers/dashboard_browser.js` (playwright-core), and its token
//! check when it listens beyond localhost. All traffic stays on loopback.

mod common;

use common::{root, start_reading, start_until, Proc};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

/// A swarm config for three simulated drones at `base.1 .. base.3`, station at `base.100`.
fn config(tag: &str, base: &str) -> PathBuf {
    let mut toml = format!("[station]\nbind = \"{base}.100\"\ncommand_port = 8889\n");
    for k in 1..=3 {
        toml.push_str(&format!("\n[[drone]]\nid = \"d{k}\"\naddress = \"{base}.{k}\"\nsdk = \"2.0\"\nvideo_port = {}\n", 11110 + k));
    }
    let path = std::env::temp_dir().join(format!("airswarm-dashboard-{tag}-{}.toml", std::process::id()));
    std::fs::write(&path, toml).unwrap();
    path
}

/// The simulator and `airswarm run` with its dashboard on `listen`; returns them and what `run`
/// printed up to the last drone's connection.
fn swarm(tag: &str, base: &str, listen: &str) -> (Proc, Proc, Vec<String>, String) {
    swarm_with(tag, base, listen, &[], "d3: ok")
}

fn swarm_with(tag: &str, base: &str, listen: &str, extra: &[&str], ready: &str) -> (Proc, Proc, Vec<String>, String) {
    let truth = format!("{base}.200:9999");
    let mut sim = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    sim.args(["sim", "--drones", "3", "--bind", &format!("{base}.1"), "--truth", &truth, "--seed", "4"]);
    let sim = start_until(sim, "true poses");
    let mut run = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    run.args(["run", "--config"]).arg(config(tag, base)).args(["--truth", &truth, "--listen", listen]).args(extra);
    // Commands come from standard input: an open pipe that never speaks keeps `run` serving.
    run.stdin(Stdio::piped());
    let (run, lines) = start_reading(run, ready);
    (sim, run, lines, truth)
}

fn printed<'a>(lines: &'a [String], prefix: &str) -> &'a str {
    lines.iter().find_map(|l| l.strip_prefix(prefix)).unwrap_or_else(|| panic!("no {prefix:?} in {lines:?}")).trim()
}

#[test]
fn a_real_browser_takes_off_and_lands_three_drones_from_the_page() {
    let (_sim, _run, lines, truth) = swarm("browser", "127.0.74", "127.0.74.100:0");
    let url = printed(&lines, "dashboard:").to_string();
    let artifacts = root().join("target/test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let shot = artifacts.join("dashboard.png");
    let _ = std::fs::remove_file(&shot);
    let modules = std::env::var_os("AIRSWARM_NODE_MODULES").map(PathBuf::from).unwrap_or_else(|| root().join(".node/node_modules"));
    assert!(modules.join("playwright-core").exists(), "{} has no playwright-core: run scripts/test", modules.display());
    let out = Command::new("node")
        .arg(root().join("tests/peers/dashboard_browser.js"))
        .args([&url, &truth, "3"])
        .arg(&shot)
        .env("NODE_PATH", &modules)
        .output()
        .expect("node (Node.js) must be installed");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let seen: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or("")).unwrap();
    assert_eq!(seen["ok"], true, "{seen}");
    assert!(seen["updates_per_s"].as_f64().unwrap() >= 10.0, "{seen}");
    // Each drone took off and landed exactly once, from the page's buttons.
    for m in seen["motions"].as_array().unwrap() {
        assert_eq!(m, &serde_json::json!(["takeoff", "land"]), "{seen}");
    }
    assert!(std::fs::metadata(&shot).unwrap().len() > 20_000, "screenshot {}", shot.display());
}

/// One HTTP/1.1 request to `host:port` (on loopback); the status code and body.
fn http_to(host: &str, port: u16, method: &str, path: &str, token: Option<&str>, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect((host, port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let req = format!("{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
    s.write_all(req.as_bytes()).unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    let code = resp.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (code, resp.split_once("\r\n\r\n").map_or(String::new(), |(_, b)| b.to_string()))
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
    let port: u16 = url.trim_start_matches("http://").split(['/', ':']).nth(1).and_then(|p| p.parse().ok()).unwrap();
    let stop = r#"{"drones":"all"}"#;
    assert_eq!(http(port, "POST", "/api/stop", None, stop).0, 401);
    assert_eq!(http(port, "POST", "/api/takeoff", Some("0123456789abcdef0123456789abcdef"), stop).0, 401);
    assert_eq!(http(port, "POST", "/api/gains", None, r#"{"alpha":0.1}"#).0, 401);
    // Reading is open; it says a token is needed.
    let (code, body) = http(port, "GET", "/api/state", None, "");
    assert_eq!(code, 200);
    assert!(body.contains("\"token_required\":true"), "{body}");
    // With the token the action is carried out: all three drones answer.
    let (code, body) = http(port, "POST", "/api/stop", Some(&token), stop);
    assert_eq!(code, 200, "{body}");
    assert!(body.contains("\"d1\"") && body.contains("\"d3\""), "{body}");
    // Bad requests get a reason, not a crash.
    let (code, body) = http(port, "POST", "/api/land", Some(&token), r#"{"drones":["d9"]}"#);
    assert_eq!(code, 400, "{body}");
    assert!(body.contains("no drone"), "{body}");
    let (code, _) = http(port, "POST", "/api/letters", Some(&token), "not json");
    assert_eq!(code, 400);
    // Nothing uploaded yet, so there is nothing to start.
    let (code, body) = http(port, "POST", "/api/start", Some(&token), stop);
    assert_eq!(code, 409, "{body}");
}

#[test]
fn the_table_shows_a_thumbnail_of_each_drones_video() {
    let (_sim, _run, lines, _) = swarm_with("video", "127.0.76", "127.0.76.100:0", &["--video"], "d3: video on");
    let url = printed(&lines, "dashboard:");
    let port: u16 = url.trim_start_matches("http://").split(['/', ':']).nth(1).and_then(|p| p.parse().ok()).unwrap();
    // The real Tello clip, datagram by datagram at about 30 frames a second, into d1's video port.
    let capture = root().join("../shared/data/tello-video/test_udp_payloads.lenprefixed.bin");
    let bytes = std::fs::read(&capture).expect("shared data present");
    let replay = std::thread::spawn(move || {
        let s = std::net::UdpSocket::bind("127.0.76.1:0").unwrap();
        let mut at = 0;
        while at + 4 <= bytes.len() {
            let n = u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as usize;
            let d = &bytes[at + 4..at + 4 + n];
            s.send_to(d, "127.0.76.100:11111").unwrap();
            std::thread::sleep(Duration::from_micros(if d.len() < 1458 { 30_000 } else { 300 }));
            at += 4 + n;
        }
    });
    let mut state = serde_json::Value::Null;
    for _ in 0..60 {
        let (_, body) = http_to("127.0.76.100", port, "GET", "/api/state", None, "");
        state = serde_json::from_str(&body).unwrap();
        if state["drones"][0]["video"].as_str().is_some_and(|v| v.starts_with("data:image/png;base64,")) && state["drones"][0]["video_fps"].as_f64().unwrap_or(0.0) > 5.0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    replay.join().unwrap();
    let d = &state["drones"];
    assert!(d[0]["video"].as_str().is_some_and(|v| v.len() > 1000), "{}", d[0]);
    assert!(d[0]["video_fps"].as_f64().unwrap() > 5.0, "{}", d[0]);
    assert_eq!(d[0]["video_frames_lost"], 0, "{}", d[0]);
    // The others receive nothing: no thumbnail, and no frame rate.
    assert!(d[1]["video"].is_null() && d[1]["video_fps"] == 0.0, "{}", d[1]);
}
