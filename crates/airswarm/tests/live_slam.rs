//! Live ROS 2 topics mapped by the binary (`airswarm slam --ros`) in a network namespace of its
//! own, from a Cyclone DDS publisher (tests/peers/publish_camera.py), against the same recording
//! mapped offline: an end-to-end smoke test of the command, its DDS and its JSON.

mod common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn airswarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_airswarm"))
}

fn data(rel: &str) -> PathBuf {
    testdata::shared(rel)
}

fn euroc_gt() -> PathBuf {
    data("euroc-v1-01-micro/groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt")
}

fn slam(dir: &Path, tag: &str, input: &[&str]) -> Value {
    let out = airswarm()
        .arg("slam")
        .args(input)
        .arg("--out")
        .arg(dir.join(format!("{tag}.map")))
        .arg("--trajectory")
        .arg(dir.join(format!("{tag}.tum")))
        .args(["--sequential", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "slam {input:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn live_topics_from_a_cyclone_dds_camera_map_as_the_recording_does() {
    // A loopback-only host: the publisher and the mapper discover each other over lo.
    let mut net = common::Net::new("lv");
    let a = net.host("a");
    common::ip(&["-n", &a, "link", "set", "lo", "multicast", "on"]);
    common::ip(&["-n", &a, "route", "add", "224.0.0.0/4", "dev", "lo"]);
    let dir = testdata::scratch("live-slam");
    let gt = euroc_gt();
    let offline = slam(
        &dir,
        "offline",
        &[
            "--euroc",
            data("euroc-v1-01-micro").to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
        ],
    );
    let mut mapper = net.exec(&a);
    mapper
        .arg(env!("CARGO_BIN_EXE_airswarm"))
        .args(["slam", "--ros", "--ros-interface", "lo"])
        // A queue for the whole recording: how many pairs a busy SLAM drops depends on the
        // machine's load, whether the network delivered every message does not.
        .args(["--ros-queue", "100", "--ros-wait-s", "120"])
        .args(["--left", "/cam0/image_raw", "--right", "/cam1/image_raw"])
        .args([
            "--imu",
            "/imu0",
            "--inertial",
            "--idle-s",
            "3",
            "--json",
            "--out",
        ])
        .arg(dir.join("live.map"))
        .arg("--trajectory")
        .arg(dir.join("live.tum"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mapper = mapper.spawn().unwrap();
    let mut publisher = net.exec(&a);
    let published = publisher
        .arg(common::python())
        .arg(common::root().join("tests/peers/publish_camera.py"))
        .arg(data("euroc-v1-01-micro"))
        .args(["--wait-s", "120"])
        .output()
        .unwrap();
    assert!(
        published.status.success(),
        "{}",
        String::from_utf8_lossy(&published.stderr)
    );
    let out = mapper.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let live: Value = serde_json::from_slice(&out.stdout).unwrap();
    let heard = &live["live"];
    assert_eq!(heard["pictures"], 95, "{heard}");
    assert_eq!(heard["paired"], 95, "{heard}");
    assert_eq!(heard["dropped_busy"], 0, "{heard}");
    assert_eq!(heard["ended"], "the topics fell silent (--idle-s)");
    let off = offline["score"]["ape_rmse_m"].as_f64().unwrap();
    assert!(
        live["score"].is_null(),
        "a live run has no ground truth of its own"
    );
    // Scored afterwards against the ground truth, as a user would with evo.
    let ape = airswarm()
        .args(["eval", "ape", "--json", "--align", "se3"])
        .arg(&gt)
        .arg(dir.join("live.tum"))
        .output()
        .unwrap();
    assert!(
        ape.status.success(),
        "{}",
        String::from_utf8_lossy(&ape.stderr)
    );
    let ape: Value = serde_json::from_slice(&ape.stdout).unwrap();
    let rmse = ape["rmse"].as_f64().unwrap();
    assert!(
        rmse <= 1.5 * off,
        "live APE {rmse} m against offline {off} m"
    );
    // Stereo-inertial on the live sensor_msgs/Imu: every sample heard (the publisher sends
    // each frame's before it), the estimate accepted, the map levelled by it.
    let imu = &live["imu"];
    assert!(imu["refused"].is_null(), "{imu}");
    assert!(imu["initialized_after_s"].as_f64().is_some(), "{imu}");
    assert!(imu["samples"].as_u64().unwrap() >= 940, "{imu}");
    assert!(imu["predicted_frames"].as_u64().unwrap() >= 60, "{imu}");
    assert!(
        live["up"]
            .as_str()
            .unwrap()
            .starts_with("stereo-inertial gravity"),
        "{}",
        live["up"]
    );
}
