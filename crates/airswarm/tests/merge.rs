//! Multi-session maps, each session mapped by SLAM alone and merged with `map merge`: the
//! shared EuRoC micro as two recordings overlapping by eight pairs (0-47 and 40-94; the rig
//! barely moves in them, so each half already covers the rest), and the TUM teddy sequence,
//! whose camera circles the bear, as two recordings overlapping by twenty frames (5-110 and
//! 90-199), where each half alone relocalizes only the part it saw. The merged map relocalizes
//! every picture as the one-session map does; `map optimize` keeps it so; maps of two different
//! places are refused.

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

fn euroc() -> PathBuf {
    data("euroc-v1-01-micro")
}

fn euroc_gt() -> PathBuf {
    euroc().join("groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt")
}

use common::json_of;

/// Where a sequence is read from: the EuRoC micro (stereo) or TUM teddy (RGB-D).
#[derive(Clone, Copy)]
enum Input {
    Euroc,
    Tum,
}

impl Input {
    fn args(self) -> Vec<std::ffi::OsString> {
        match self {
            Input::Euroc => vec!["--euroc".into(), euroc().into()],
            Input::Tum => {
                let tum = data("tum-fr3-teddy-200");
                vec![
                    "--tum".into(),
                    tum.clone().into(),
                    "--camera".into(),
                    tum.join("camera.yaml").into(),
                ]
            }
        }
    }
}

/// `slam --sequential` of `frames` into `tag.map` (with `extra` arguments); its report.
fn slam_with(dir: &Path, tag: &str, input: Input, frames: &str, extra: &[&str]) -> Value {
    json_of(
        airswarm()
            .arg("slam")
            .args(input.args())
            .args(["--frames", frames, "--sequential", "--json", "--out"])
            .arg(dir.join(format!("{tag}.map")))
            .arg("--trajectory")
            .arg(dir.join(format!("{tag}.tum")))
            .args(extra),
    )
}

fn slam(dir: &Path, tag: &str, input: Input, frames: &str) -> PathBuf {
    slam_with(dir, tag, input, frames, &[]);
    dir.join(format!("{tag}.map"))
}

/// Pictures relocalized in `map` (EuRoC: every left one, scored against its ground truth;
/// TUM: every other one), scored SE(3)-aligned (a SLAM map has its own frame).
fn reloc(map: &Path, dir: &Path, tag: &str, input: Input) -> Value {
    let which: Vec<std::ffi::OsString> = match input {
        Input::Euroc => vec!["--gt".into(), euroc_gt().into()],
        Input::Tum => vec!["--frames".into(), "5-199:2".into()],
    };
    json_of(
        airswarm()
            .args(["reloc", "eval", "--map"])
            .arg(map)
            .args(input.args())
            .args(which)
            .args(["--align", "se3", "--json", "--out"])
            .arg(dir.join(tag)),
    )
}

fn merge(dir: &Path, maps: &[&Path], out: &str) -> std::process::Output {
    airswarm()
        .args(["map", "merge"])
        .args(maps)
        .arg("--out")
        .arg(dir.join(out))
        .arg("--json")
        .output()
        .unwrap()
}

/// `map merge` that must succeed; its report.
fn merge_ok(dir: &Path, maps: &[&Path], out: &str) -> Value {
    let done = merge(dir, maps, out);
    assert!(
        done.status.success(),
        "map merge: {}",
        String::from_utf8_lossy(&done.stderr)
    );
    serde_json::from_slice(&done.stdout).unwrap()
}

#[test]
fn two_sessions_merge_into_one_map_that_relocalizes_as_one_session_does() {
    let dir = common::scratch("merge-euroc");
    std::fs::create_dir_all(&dir).unwrap();
    let whole = slam(&dir, "whole", Input::Euroc, "all");
    let first = slam(&dir, "first", Input::Euroc, "0-47");
    let second = slam(&dir, "second", Input::Euroc, "40-94");

    let report = merge_ok(&dir, &[&first, &second], "merged.map");
    let overlap = &report["overlaps"][0];
    assert!(overlap["agreeing"].as_u64().unwrap() >= 2, "{report:#}");
    assert!(
        overlap["fused_landmarks"].as_u64().unwrap() >= 100,
        "the overlap's landmarks are fused, not duplicated: {report:#}"
    );
    let a = &report["adjustment"];
    assert!(
        a["final_rms_px"].as_f64().unwrap() <= a["initial_rms_px"].as_f64().unwrap(),
        "{report:#}"
    );

    let one = reloc(&whole, &dir, "whole", Input::Euroc);
    let merged = reloc(&dir.join("merged.map"), &dir, "merged", Input::Euroc);
    assert_eq!(merged["frames"], 95, "{merged}");
    assert!(
        merged["success_rate"].as_f64().unwrap() >= 0.99,
        "merged: {merged}"
    );
    let (ape_one, ape_merged) = (
        one["ape_rmse_m"].as_f64().unwrap(),
        merged["ape_rmse_m"].as_f64().unwrap(),
    );
    assert!(ape_merged <= 0.01, "merged map: APE {ape_merged} m");
    assert!(
        ape_merged <= 1.2 * ape_one,
        "merged map APE {ape_merged} m against one session's {ape_one} m"
    );

    // The offline step on the merged map keeps it as good.
    let optimized = json_of(
        airswarm()
            .args(["map", "optimize"])
            .arg(dir.join("merged.map"))
            .arg("--out")
            .arg(dir.join("optimized.map"))
            .arg("--json"),
    );
    // Culling drops what the adjustment found outlying, not the map.
    assert!(
        optimized["landmarks"].as_f64().unwrap() >= 0.9 * report["landmarks"].as_f64().unwrap(),
        "{optimized}"
    );
    let again = reloc(&dir.join("optimized.map"), &dir, "optimized", Input::Euroc);
    assert!(again["success_rate"].as_f64().unwrap() >= 0.99, "{again}");
    assert!(
        again["ape_rmse_m"].as_f64().unwrap() <= 1.2 * ape_one,
        "{again}"
    );
}

#[test]
fn two_sessions_around_the_bear_merge_into_a_map_of_the_whole_circle() {
    let dir = common::scratch("merge-tum");
    std::fs::create_dir_all(&dir).unwrap();
    let whole = slam(&dir, "whole", Input::Tum, "5-199");
    let first = slam(&dir, "first", Input::Tum, "5-110");
    let second = slam(&dir, "second", Input::Tum, "90-199");
    let report = merge_ok(&dir, &[&first, &second], "merged.map");
    let o = &report["overlaps"][0];
    // The overlap is twenty of the second session's frames: some of its keyframes, not all.
    let (localized, keyframes) = (
        o["localized"].as_u64().unwrap(),
        o["keyframes"].as_u64().unwrap(),
    );
    assert!(
        o["agreeing"].as_u64().unwrap() >= 5 && localized < keyframes,
        "{report:#}"
    );
    assert!(o["residual_m"].as_f64().unwrap() <= 0.03, "{report:#}");
    let a = &report["adjustment"];
    assert!(
        a["final_rms_px"].as_f64().unwrap() < a["initial_rms_px"].as_f64().unwrap(),
        "{report:#}"
    );

    let one = reloc(&whole, &dir, "whole", Input::Tum);
    let merged = reloc(&dir.join("merged.map"), &dir, "merged", Input::Tum);
    for half in [&first, &second] {
        let h = reloc(half, &dir, "half", Input::Tum);
        assert!(
            h["success_rate"].as_f64().unwrap() < 0.9,
            "one session alone covers only its part of the circle: {h}"
        );
    }
    assert!(merged["success_rate"].as_f64().unwrap() >= 0.99, "{merged}");
    let (ape_one, ape_merged) = (
        one["ape_rmse_m"].as_f64().unwrap(),
        merged["ape_rmse_m"].as_f64().unwrap(),
    );
    assert!(
        ape_merged <= 1.2 * ape_one,
        "merged map APE {ape_merged} m against one session's {ape_one} m"
    );

    // `slam --extend`: the second recording mapped into the first map, its trajectory in the
    // first map's frame (where the two overlap, within 2 cm of the first session's poses).
    let extended = slam_with(
        &dir,
        "extended",
        Input::Tum,
        "90-199",
        &["--extend", first.to_str().unwrap()],
    );
    assert_eq!(
        extended["extend"]["keyframes"].as_u64().unwrap(),
        extended["extend"]["keyframes_before"].as_u64().unwrap()
            + extended["extend"]["keyframes_added"].as_u64().unwrap(),
        "{extended:#}"
    );
    let rows = |path: &Path| -> Vec<[f64; 4]> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
                [v[0], v[1], v[2], v[3]]
            })
            .collect()
    };
    let (before, after) = (
        rows(&dir.join("first.tum")),
        rows(&dir.join("extended.tum")),
    );
    let mut shared = 0;
    for a in &after {
        if let Some(b) = before.iter().find(|b| (b[0] - a[0]).abs() < 1e-4) {
            let d = ((a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2) + (a[3] - b[3]).powi(2)).sqrt();
            assert!(
                d < 0.02,
                "frame at {}: {d} m from the first session's",
                a[0]
            );
            shared += 1;
        }
    }
    assert!(shared >= 15, "{shared} frames in both sessions");
    let ext = reloc(&dir.join("extended.map"), &dir, "extended", Input::Tum);
    assert!(ext["success_rate"].as_f64().unwrap() >= 0.99, "{ext}");
    assert!(
        ext["ape_rmse_m"].as_f64().unwrap() <= 1.2 * ape_one,
        "{ext}"
    );
}

#[test]
fn maps_of_different_places_are_refused() {
    let dir = common::scratch("merge-apart");
    std::fs::create_dir_all(&dir).unwrap();
    let room = slam(&dir, "room", Input::Euroc, "0-30");
    let teddy = slam(&dir, "teddy", Input::Tum, "5-60");
    for pair in [
        [room.as_path(), teddy.as_path()],
        [teddy.as_path(), room.as_path()],
    ] {
        let out = merge(&dir, &pair, "islands.map");
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("shares no place") && err.contains("two islands"),
            "{err}"
        );
        assert!(!dir.join("islands.map").exists());
    }

    // A map merged with itself (the same place twice) is one map, every landmark fused.
    let report = merge_ok(&dir, &[&room, &room], "twice.map");
    let o = &report["overlaps"][0];
    assert_eq!(o["localized"], o["keyframes"], "{report:#}");
    assert!(o["residual_m"].as_f64().unwrap() < 0.005, "{report:#}");
    assert!(
        o["translation_m"]
            .as_array()
            .unwrap()
            .iter()
            .all(|v| v.as_f64().unwrap().abs() < 0.01),
        "{report:#}"
    );
}
