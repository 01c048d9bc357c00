//! The latency tables through the library (`harness::latency`): the loopback chain (simulated
//! drone, bridge, driver) splits every round trip into its segments, which add up; a simulated
//! stream is timed from capture to decoded picture.

use airswarm_harness::latency::{link_table, video_table, LinkLatencyOptions, VideoLatencyOptions};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_latency_table_splits_each_round_trip() {
    let o = LinkLatencyOptions {
        config: None,
        commands: 300,
        stats_port: 8899,
    };
    let t = link_table(&o, &|| {}).await.expect("the loopback chain");
    let text = t.table();
    assert!(
        text.contains("station <-> bridge link") && text.contains("bridge <-> drone link"),
        "{text}"
    );
    let v = serde_json::to_value(&t).unwrap();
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
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_video_table_times_a_simulated_stream_from_capture_to_picture() {
    let o = VideoLatencyOptions {
        width: 320,
        height: 240,
        fps: 15,
        frames: 30,
        link: sim::camera::VideoLink::IDEAL,
    };
    let t = video_table(&o, &|| {}).await.expect("the simulated stream");
    let v = serde_json::to_value(&t).unwrap();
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
}
