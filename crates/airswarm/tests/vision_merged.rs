//! A map of two sessions flown on: two simulated stereo sweeps, one of the wall the letters are
//! flown in front of and one of the wall beside it (the same loop turned 90 degrees), meeting at
//! the corner, each mapped by SLAM alone and merged by `map merge` where the corner is seen in
//! both. The second sweep's SLAM frame is the room turned 90 degrees; the merge finds that turn
//! from the pictures alone. Then `demo --vision --map` flies N, T and U on the merged map.

mod common;

use common::run_ok;
use serde_json::Value;
use std::process::Command;

fn airswarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_airswarm"))
}

#[test]
fn letters_fly_on_a_map_merged_from_two_walls() {
    let dir = common::scratch("vision-merged");
    std::fs::create_dir_all(&dir).unwrap();
    for (name, turn) in [("front", "0"), ("side", "90")] {
        let seq = dir.join(name);
        run_ok(
            airswarm()
                .args(["video", "stereo", "--path", "wall", "--radius-m", "1.5"])
                .args(["--frames", "150", "--size", "848x480", "--hfov-deg", "87"])
                .arg(format!("--turn-deg={turn}"))
                .arg("--out")
                .arg(&seq),
        );
        run_ok(
            airswarm()
                .arg("slam")
                .arg("--euroc")
                .arg(&seq)
                .arg("--out")
                .arg(dir.join(format!("{name}.map")))
                .arg("--trajectory")
                .arg(dir.join(format!("{name}.tum")))
                .arg("--json"),
        );
    }
    let merged = dir.join("walls.map");
    let report: Value = serde_json::from_str(&run_ok(
        airswarm()
            .args(["map", "merge"])
            .arg(dir.join("front.map"))
            .arg(dir.join("side.map"))
            .arg("--out")
            .arg(&merged)
            .arg("--json"),
    ))
    .unwrap();
    let o = &report["overlaps"][0];
    // Only the corner is in both: some of the side sweep's keyframes, not all.
    let (localized, keyframes) = (
        o["localized"].as_u64().unwrap(),
        o["keyframes"].as_u64().unwrap(),
    );
    assert!(localized >= 5 && localized < keyframes, "{report:#}");
    let turn = o["rotation_deg"].as_f64().unwrap();
    assert!((turn - 90.0).abs() < 1.0, "turned {turn} deg: {report:#}");
    let moved: f64 = o["translation_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved < 0.05, "moved {moved} m: {report:#}");

    let demo = dir.join("demo");
    run_ok(
        airswarm()
            .args(["demo", "--vision", "--map"])
            .arg(&merged)
            // The merged map is what is tested here, at the streams it was measured with: at the
            // Tello's 960x720@30 the three rendered cameras fell to 13-14 pictures a second
            // beside the other tests, and one run had a few fixes 31 cm off (APE 4.2 cm).
            .args([
                "--no-dashboard",
                "--video",
                "480x360@20",
                "--bind",
                "127.0.96.1",
                "--station",
                "127.0.96.100",
            ])
            .arg("--report")
            .arg(&demo),
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(demo.join("summary.json")).unwrap()).unwrap();
    let drones = summary["drones"].as_array().unwrap();
    assert_eq!(drones.len(), 3);
    // The thresholds of the one-sweep demo's test (tests/vision_demo.rs).
    drones.iter().for_each(common::assert_flew_on_vision);
}
