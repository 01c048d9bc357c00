//! Smoke tests of the commands whose behaviour the libraries' own tests cover: each runs, takes
//! its flags, prints its JSON or table, writes its files, and refuses what clap refuses. Small
//! inputs: they check the wiring, not the figures.

mod common;

use common::{json_of, run_ok};
use std::process::Command;

fn airswarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_airswarm"))
}

/// `map build`, `map info`, `reloc eval`, `slam` and `eval ape` on a few EuRoC pairs.
#[test]
fn the_mapping_commands_run_end_to_end() {
    let dir = testdata::scratch("cli-mapping");
    let euroc = testdata::shared("euroc-v1-01-micro");
    let gt = euroc.join("groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt");
    let map = dir.join("euroc.map");
    let built = run_ok(
        airswarm()
            .args(["map", "build", "--euroc"])
            .arg(&euroc)
            .arg("--gt")
            .arg(&gt)
            .args(["--frames", "0-30:3", "--out"])
            .arg(&map),
    );
    assert!(built.contains("11 keyframes"), "{built}");
    let info = run_ok(airswarm().args(["map", "info"]).arg(&map));
    assert!(info.contains("keyframes       11"), "{info}");
    let s = json_of(
        airswarm()
            .args(["reloc", "eval", "--json", "--cam", "cam1", "--map"])
            .arg(&map)
            .arg("--euroc")
            .arg(&euroc)
            .arg("--gt")
            .arg(&gt)
            .args(["--frames", "1-29:4", "--out"])
            .arg(dir.join("reloc")),
    );
    assert_eq!(s["frames"], 8, "{s}");
    let ape = json_of(
        airswarm()
            .args(["eval", "ape", "--json"])
            .arg(&gt)
            .arg(dir.join("reloc/estimate.tum")),
    );
    assert!(ape["rmse"].as_f64().unwrap() < 0.05, "{ape}");
    let slam = json_of(
        airswarm()
            .args(["slam", "--sequential", "--json", "--euroc"])
            .arg(&euroc)
            .args(["--frames", "0-20", "--out"])
            .arg(dir.join("slam.map"))
            .arg("--trajectory")
            .arg(dir.join("slam.tum")),
    );
    assert_eq!(slam["tracked"], 21, "{slam}");
    // Mistakes in the flags are refused by clap, before anything runs.
    let out = airswarm()
        .args(["encircle", "--lockstep", "--vision"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("'--lockstep' cannot be used with '--vision'"),
        "{err}"
    );
    let out = airswarm()
        .args(["sim", "--video", "13x4"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("even, at least 16x16"),
        "{err}"
    );
}

/// `calibrate --json --out` and `latency --video --json` print and write what they say.
#[test]
fn the_measuring_commands_print_and_write_their_files() {
    let dir = testdata::scratch("cli-measuring");
    let logs = testdata::shared("tello-telemetry");
    let model = dir.join("model.toml");
    let c = json_of(
        airswarm()
            .arg("calibrate")
            .arg(logs.join("tv_telemetry_210325_122021_demo_trackMode.txt"))
            .arg("--out")
            .arg(&model)
            .arg("--json"),
    );
    assert!(c["model"]["forward"]["delay_s"].is_number(), "{c}");
    assert!(std::fs::read_to_string(&model).unwrap().contains("delay_s"));
    let json = dir.join("latency.json");
    let table = run_ok(
        airswarm()
            .args([
                "latency",
                "--video",
                "--video-size",
                "256x144",
                "--fps",
                "15",
            ])
            .args(["--frames", "10", "--json"])
            .arg(&json),
    );
    assert!(table.contains("256x144"), "{table}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["frames"], 10, "{v}");
    // Too narrow a stream for the capture stamp: refused at once, never a wait.
    let out = airswarm()
        .args(["latency", "--video", "--video-size", "160x120"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("at least 256 pixels wide"),
        "{err}"
    );
}
