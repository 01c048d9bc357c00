//! The simulated stereo rig's sequences (`airswarm video stereo`) through the mapping library:
//! a map built at their true poses relocalizes the other camera all the way round, and the SLAM
//! closes the loop of a circle and stands the map on the room's floor.

use airswarm_harness::stereo::{write, StereoSweep};
use mapping::relocalization::RelocEvalOptions;
use mapping::sequence::RecordedSequence;
use mapping::session::{Quiet, SessionOptions};
use serde_json::Value;
use std::path::Path;

/// A sweep of `frames` pairs of `width` x 480 into `dir/seq`; the folder as a recording.
fn sweep(dir: &Path, frames: usize, width: usize) -> RecordedSequence {
    let seq = dir.join("seq");
    let mut s = StereoSweep::new(&seq, frames);
    (s.width, s.height) = (width, 480);
    write(&s, &|| {}).expect("rendering the sweep");
    RecordedSequence {
        euroc: Some(seq.clone()),
        gt: Some(seq.join("groundtruth_tum.txt")),
        ..Default::default()
    }
}

/// The simulated camera flies a full circle in the room of photographs: a moving sequence with
/// true poses, mapped from every third stereo pair and relocalized on the other camera's frames.
#[test]
fn simulated_circle_relocalizes_all_the_way_round() {
    let dir = testdata::scratch("harness-sim-reloc");
    let mut seq = sweep(&dir, 60, 640);
    let map = dir.join("sim.map");
    seq.frames = "0-59:3".parse().unwrap();
    mapping::prior::build(&seq, &map, None, 2000, &Quiet).expect("building the map");
    seq.frames = dataset::FrameSpec::all();
    let mut o = RelocEvalOptions::new(&map, seq, &dir.join("reloc"));
    o.cam = "cam1".into();
    o.exclude_map_frames = true;
    let s = mapping::relocalization::evaluate(&o, &Quiet).expect("relocalizing");
    let s = serde_json::to_value(s).unwrap();
    assert_eq!(s["frames"], 40);
    assert!(s["success_rate"].as_f64().unwrap() >= 0.95, "{s}");
    let ape = s["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.01, "APE RMSE {ape} m: {s}");
}

/// A simulated stereo circle round the room must come back to where it started and close
/// its loop. `sequential`: tracking waits for the mapper after each keyframe, so the test scores
/// what the SLAM computes, not how its threads interleaved on a busy machine.
#[test]
fn slam_closes_the_loop_of_a_simulated_stereo_circle() {
    let dir = testdata::scratch("harness-sim-slam");
    let mut seq = sweep(&dir, 160, 848);
    // With no ground truth given the folder's own scores, and the map stands on the floor.
    seq.gt = None;
    let mut o = SessionOptions::new(&dir.join("circle.map"), &dir.join("circle.tum"));
    o.sequence = seq;
    o.sequential = true;
    let s = mapping::session::run(&o, &Quiet).expect("the SLAM session");
    let s: Value = serde_json::to_value(s).unwrap();
    assert_eq!(s["mapper_queue_max"], 1, "{s}");
    assert_eq!(s["tracked"], 160, "{s}");
    assert!(s["loops_closed"].as_u64().unwrap() >= 1, "{s}");
    assert!(s["triangulated"].as_u64().unwrap() > 100, "{s}");
    let correction = s["loops"][0]["correction_m"].as_f64().unwrap();
    assert!(
        correction > 0.01,
        "the loop corrected only {correction} m: {s}"
    );
    // Measured 0.3 cm (keyframes) and 0.5 cm (every frame); 1.1 cm without loop closing.
    let kf = s["score"]["keyframe_ape_rmse_m"].as_f64().unwrap();
    assert!(kf <= 0.01, "keyframe APE {kf} m: {s}");
    let ape = s["score"]["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.01, "APE {ape} m: {s}");
    // The sweep's simulated IMU (imu0) gives up, within a degree of the level cameras'.
    assert!(s["up"].as_str().unwrap().starts_with("gravity"), "{s}");
    // The rig flew level at 1.2 m: the map's first camera is there.
    let first: Vec<f64> = std::fs::read_to_string(dir.join("circle.tum"))
        .unwrap()
        .lines()
        .find(|l| !l.starts_with('#'))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (first[3] - 1.2).abs() < 0.03,
        "first camera at z {}",
        first[3]
    );
    let tilt_deg = 2.0 * first[4].hypot(first[5]).asin().to_degrees();
    assert!(tilt_deg < 1.0, "first camera tilted {tilt_deg} deg");
}
