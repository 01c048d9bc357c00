//! Multi-session maps through the library, each session mapped by SLAM alone and merged
//! (`mapping::merge`): the shared EuRoC micro as two recordings overlapping by eight pairs
//! (0-47 and 40-94; the rig barely moves in them, so each half already covers the rest), and the
//! TUM teddy sequence, whose camera circles the bear, as two recordings overlapping by twenty
//! frames (5-110 and 90-199), where each half alone relocalizes only the part it saw. The merged
//! map relocalizes every picture as the one-session map does; optimizing keeps it so; maps of two
//! different places are refused. And the real Tello flight as two monocular sessions, each in the
//! SLAM's own units, merged by Sim(3).

mod common;

use airswarm_mapping::merge;
use airswarm_mapping::relocalization::RelocEvalOptions;
use airswarm_mapping::sequence::RecordedSequence;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn euroc_gt() -> PathBuf {
    data("euroc-v1-01-micro/groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt")
}

/// Where a sequence is read from: the EuRoC micro (stereo) or TUM teddy (RGB-D).
#[derive(Clone, Copy)]
enum Input {
    Euroc,
    Tum,
}

impl Input {
    /// Its `frames`, with no ground truth given (a SLAM session scores against the folder's own).
    fn seq(self, frames: &str) -> RecordedSequence {
        let mut s = match self {
            Input::Euroc => euroc_seq(&data("euroc-v1-01-micro"), &euroc_gt(), frames),
            Input::Tum => tum_seq(&data("tum-fr3-teddy-200"), frames),
        };
        s.gt = None;
        s
    }
}

/// `slam --sequential` of `frames` into `tag.map`; the map's path.
fn slam_map(dir: &Path, tag: &str, input: Input, frames: &str) -> PathBuf {
    slam(input.seq(frames), dir, tag);
    dir.join(format!("{tag}.map"))
}

/// Pictures relocalized in `map` (EuRoC: every left one, scored against its ground truth;
/// TUM: every other one), scored SE(3)-aligned (a SLAM map has its own frame).
fn relocalize(map: &Path, dir: &Path, tag: &str, input: Input) -> Value {
    let seq = match input {
        Input::Euroc => euroc_seq(&data("euroc-v1-01-micro"), &euroc_gt(), "all"),
        Input::Tum => Input::Tum.seq("5-199:2"),
    };
    let mut o = RelocEvalOptions::new(map, seq, &dir.join(tag));
    o.align = Alignment::Se3;
    reloc(&o)
}

fn merged(dir: &Path, maps: &[&Path], out: &str) -> Result<Value, String> {
    let maps: Vec<PathBuf> = maps.iter().map(|m| m.to_path_buf()).collect();
    merge::merge(&maps, &dir.join(out), &atlas::MergeOptions::default())
        .map(|m| m.to_json())
        .map_err(|e| e.to_string())
}

#[test]
fn two_sessions_merge_into_one_map_that_relocalizes_as_one_session_does() {
    let dir = testdata::scratch("mapping-merge-euroc");
    let whole = slam_map(&dir, "whole", Input::Euroc, "all");
    let first = slam_map(&dir, "first", Input::Euroc, "0-47");
    let second = slam_map(&dir, "second", Input::Euroc, "40-94");

    let report = merged(&dir, &[&first, &second], "merged.map").unwrap();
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

    let one = relocalize(&whole, &dir, "whole", Input::Euroc);
    let merged_map = dir.join("merged.map");
    let m = relocalize(&merged_map, &dir, "merged", Input::Euroc);
    assert_eq!(m["frames"], 95, "{m}");
    assert!(m["success_rate"].as_f64().unwrap() >= 0.99, "merged: {m}");
    let (ape_one, ape_merged) = (
        one["ape_rmse_m"].as_f64().unwrap(),
        m["ape_rmse_m"].as_f64().unwrap(),
    );
    assert!(ape_merged <= 0.01, "merged map: APE {ape_merged} m");
    assert!(
        ape_merged <= 1.2 * ape_one,
        "merged map APE {ape_merged} m against one session's {ape_one} m"
    );

    // The offline step on the merged map keeps it as good.
    let optimized = dir.join("optimized.map");
    let adjustment = merge::optimize(&merged_map, &optimized, 10).expect("optimizing");
    let o = merge::adjustment_json(&adjustment);
    // Culling drops what the adjustment found outlying, not the map.
    assert!(
        o["landmarks"].as_f64().unwrap() >= 0.9 * report["landmarks"].as_f64().unwrap(),
        "{o}"
    );
    let again = relocalize(&optimized, &dir, "optimized", Input::Euroc);
    assert!(again["success_rate"].as_f64().unwrap() >= 0.99, "{again}");
    assert!(
        again["ape_rmse_m"].as_f64().unwrap() <= 1.2 * ape_one,
        "{again}"
    );
}

#[test]
fn two_sessions_around_the_bear_merge_into_a_map_of_the_whole_circle() {
    let dir = testdata::scratch("mapping-merge-tum");
    let whole = slam_map(&dir, "whole", Input::Tum, "5-199");
    let first = slam_map(&dir, "first", Input::Tum, "5-110");
    let second = slam_map(&dir, "second", Input::Tum, "90-199");
    let report = merged(&dir, &[&first, &second], "merged.map").unwrap();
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

    let one = relocalize(&whole, &dir, "whole", Input::Tum);
    let m = relocalize(&dir.join("merged.map"), &dir, "merged", Input::Tum);
    for half in [&first, &second] {
        let h = relocalize(half, &dir, "half", Input::Tum);
        assert!(
            h["success_rate"].as_f64().unwrap() < 0.9,
            "one session alone covers only its part of the circle: {h}"
        );
    }
    assert!(m["success_rate"].as_f64().unwrap() >= 0.99, "{m}");
    let (ape_one, ape_merged) = (
        one["ape_rmse_m"].as_f64().unwrap(),
        m["ape_rmse_m"].as_f64().unwrap(),
    );
    assert!(
        ape_merged <= 1.2 * ape_one,
        "merged map APE {ape_merged} m against one session's {ape_one} m"
    );

    // `slam --extend`: the second recording mapped into the first map, its trajectory in the
    // first map's frame (where the two overlap, within 2 cm of the first session's poses).
    let extended = slam_with(Input::Tum.seq("90-199"), &dir, "extended", |o| {
        o.extend = Some(first.clone())
    });
    assert_eq!(
        extended["extend"]["keyframes"].as_u64().unwrap(),
        extended["extend"]["keyframes_before"].as_u64().unwrap()
            + extended["extend"]["keyframes_added"].as_u64().unwrap(),
        "{extended:#}"
    );
    let rows = |path: &Path| tum_rows(&std::fs::read_to_string(path).unwrap());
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
    let ext = relocalize(&dir.join("extended.map"), &dir, "extended", Input::Tum);
    assert!(ext["success_rate"].as_f64().unwrap() >= 0.99, "{ext}");
    assert!(
        ext["ape_rmse_m"].as_f64().unwrap() <= 1.2 * ape_one,
        "{ext}"
    );
}

#[test]
fn maps_of_different_places_are_refused() {
    let dir = testdata::scratch("mapping-merge-apart");
    let room = slam_map(&dir, "room", Input::Euroc, "0-30");
    let teddy = slam_map(&dir, "teddy", Input::Tum, "5-60");
    for pair in [
        [room.as_path(), teddy.as_path()],
        [teddy.as_path(), room.as_path()],
    ] {
        let err = merged(&dir, &pair, "islands.map").expect_err("two islands");
        assert!(
            err.contains("shares no place") && err.contains("two islands"),
            "{err}"
        );
        assert!(!dir.join("islands.map").exists());
    }

    // A map merged with itself (the same place twice) is one map, every landmark fused.
    let report = merged(&dir, &[&room, &room], "twice.map").unwrap();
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

/// The shared real Tello flight's `frames`, from its own camera.
fn tello_seq(frames: &str) -> RecordedSequence {
    RecordedSequence {
        tello: Some(data("tello-optitrack-line")),
        frames: frames.parse().unwrap(),
        ..Default::default()
    }
}

/// `slam --tello --sequential` of `frames` into `TAG.map` and `TAG.tum`, in the SLAM's own
/// units or (`metric`) at the scale the drone's state gives. (Not [`slam`]: monocular
/// initialisation makes two keyframes at once, so the mapper's queue reaches two.)
fn slam_tello(dir: &Path, tag: &str, frames: &str, metric: bool) {
    let mut o = session(tello_seq(frames), dir, tag);
    o.sequential = true;
    if !metric {
        o.scale = slam::scale::Choice::None;
    }
    airswarm_mapping::session::run(&o, &airswarm_mapping::session::Quiet)
        .expect("the SLAM session");
}

/// The Sim(3) scale that carries `est`'s trajectory onto `gt`'s.
fn sim3_scale(gt: &Path, est: &Path) -> f64 {
    let a = ape(gt, est, Format::Tum, Alignment::Sim3);
    a["scale"].as_f64().unwrap_or_else(|| panic!("{a}"))
}

#[test]
fn two_monocular_tello_sessions_in_their_own_units_merge_by_sim3() {
    // Monocular maps of the real flight's first and second parts (frames 0-130 and 80-210),
    // each left in the SLAM's own units: two maps whose scales differ, the case Sim(3) merging
    // is for. The whole flight, mapped at the scale of its height, is what they are scored
    // against.
    let dir = testdata::scratch("mapping-merge-tello");
    slam_tello(&dir, "first", "0-130", false);
    slam_tello(&dir, "second", "80-210", false);
    slam_tello(&dir, "whole", "all", true);
    let (first, second) = (dir.join("first.map"), dir.join("second.map"));
    let options = atlas::MergeOptions {
        with_scale: true,
        ..Default::default()
    };
    let report = merge::merge(&[first, second], &dir.join("merged.map"), &options)
        .map(|m| m.to_json())
        .expect("the merge");
    let overlap = &report["overlaps"][0];
    assert!(overlap["agreeing"].as_u64().unwrap() >= 2, "{report:#}");
    // The scale the merge found for the second map against the first, and the one the two
    // sessions' trajectories give (each Sim(3)-aligned to the whole flight's).
    let merged_scale = overlap["scale"].as_f64().unwrap();
    let whole = dir.join("whole.tum");
    let to_whole = |tag: &str| sim3_scale(&whole, &dir.join(format!("{tag}.tum")));
    let (s1, s2) = (to_whole("first"), to_whole("second"));
    let trajectories = s2 / s1;
    // Every picture of the flight relocalized in the merged map, scored against the whole
    // flight's SLAM trajectory after a Sim(3) alignment (a self-consistency check; the map's
    // units are the first session's).
    let mut seq = tello_seq("all");
    seq.gt = Some(whole.clone());
    let o = RelocEvalOptions::new(&dir.join("merged.map"), seq, &dir.join("reloc"));
    let r = reloc(&o);
    let localized = r["localized"].as_u64().unwrap();
    let est = dir.join("reloc/estimate.tum");
    let fit = ape(&whole, &est, Format::Tum, Alignment::Sim3);
    let rmse = fit["rmse"].as_f64().unwrap();
    let kept = fit["scale"].as_f64().unwrap();
    println!(
        "merge scale {merged_scale:.4} (trajectories: {trajectories:.4}); {localized} of 211 pictures localized, {:.2} cm after Sim(3); the merged map's units {kept:.4} against the first session's {s1:.4}",
        100.0 * rmse
    );
    assert!(
        (merged_scale / trajectories - 1.0).abs() < 0.02,
        "the merge's scale {merged_scale} against the trajectories' {trajectories}"
    );
    assert!(localized >= 200, "{r}");
    assert!(rmse <= 0.01, "{fit}");
    // The merged map keeps the first map's frame, units included.
    assert!((kept / s1 - 1.0).abs() < 0.02, "{kept} against {s1}");
}
