//! `airswarm latency` on its loopback chain (simulated drone, bridge, driver): the table splits
//! every round trip into its segments, and the segments add up.

mod common;

#[test]
fn the_latency_table_splits_each_round_trip() {
    let json = common::scratch("latency.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_airswarm"))
        .args(["latency", "--commands", "300", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("station <-> bridge link") && stdout.contains("bridge <-> drone link"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["milliseconds"].as_array().unwrap();
    let mean = |i: usize| rows[i]["mean_ms"].as_f64().unwrap();
    assert!(rows.iter().take(4).all(|r| r["n"] == 300));
    // link + forwarding + drone side = total, command by command, so also on average.
    assert!(
        (mean(0) + mean(1) + mean(2) - mean(3)).abs() < 1e-6,
        "{rows:?}"
    );
    assert!(
        rows.iter().all(|r| r["min_ms"].as_f64().unwrap() >= 0.0),
        "{rows:?}"
    );
    assert!(
        v["per_datagram_microseconds"][0]["p50_ms"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert!(v["bridge_adds_round_trip_us"]["p50"].is_number());
    let _ = std::fs::remove_file(&json);
}

#[test]
fn the_video_table_times_a_simulated_stream_from_capture_to_picture() {
    let json = common::scratch("latency-video.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_airswarm"))
        .args([
            "latency",
            "--video",
            "--video-size",
            "320x240",
            "--fps",
            "15",
            "--frames",
            "30",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["resolution"], "320x240");
    assert_eq!(v["frames"], 30);
    let (min, mean, max) = (
        v["latency_min_ms"].as_f64().unwrap(),
        v["latency_mean_ms"].as_f64().unwrap(),
        v["latency_max_ms"].as_f64().unwrap(),
    );
    assert!(
        min >= 0.0 && min <= mean && mean <= max && max < 1000.0,
        "{v}"
    );
    assert!(
        v["fps_received"].as_f64().unwrap() > 10.0 && v["bitrate_kbit_s"].as_f64().unwrap() > 50.0,
        "{v}"
    );
    let _ = std::fs::remove_file(&json);
}
