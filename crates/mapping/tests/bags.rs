//! ROS 2 bags as input through the library (`mapping`), written by the `rosbags` Python library
//! (a writer nobody here wrote, in .venv) from the shared EuRoC micro (stereo + IMU) and TUM
//! teddy (RGB-D, realsense-ros topic names), in both storage plugins (and MCAP rewritten with
//! zstd chunks by Foxglove's `mcap`): mapped as their folders are, and bad bags refused with an
//! error naming the topic and what is wrong.

mod common;

use airswarm_mapping::relocalization::RelocEvalOptions;
use airswarm_mapping::sequence::RecordedSequence;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Writes a bag with tests/peers/write_bag.py.
fn write_bag(kind: &str, storage: &str, out: &Path, extra: &[&str]) {
    let src = match kind {
        "euroc" => data("euroc-v1-01-micro"),
        _ => data("tum-fr3-teddy-200"),
    };
    let status = std::process::Command::new(testdata::peer_python())
        .arg(testdata::project_root().join("tests/peers/write_bag.py"))
        .arg(kind)
        .arg(src)
        .arg(out)
        .arg(storage)
        .args(extra)
        .status()
        .expect("run write_bag.py");
    assert!(
        status.success(),
        "write_bag.py {kind} {storage} {extra:?} failed"
    );
}

fn euroc_gt() -> PathBuf {
    data("euroc-v1-01-micro/groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt")
}

/// A bag's `frames`, scored against `gt`.
fn bag_seq(bag: &Path, gt: Option<&Path>, frames: &str) -> RecordedSequence {
    RecordedSequence {
        bag: Some(bag.to_path_buf()),
        gt: gt.map(Path::to_path_buf),
        frames: frames.parse().unwrap(),
        ..Default::default()
    }
}

/// Same frames tracked and skipped, APE within `tolerance` of the folder's.
fn compare(folder: &Value, bag: &Value, what: &str, tolerance: f64) {
    for key in ["frames", "tracked", "skipped_no_second_image"] {
        assert_eq!(folder[key], bag[key], "{what}: {key}");
    }
    let (f, b) = (
        folder["score"]["ape_rmse_m"].as_f64().unwrap(),
        bag["score"]["ape_rmse_m"].as_f64().unwrap(),
    );
    assert!(
        (b - f).abs() <= tolerance * f,
        "{what}: APE {b} m from the bag against {f} m from the folder"
    );
    assert_eq!(
        folder["score"]["pairs"], bag["score"]["pairs"],
        "{what}: poses scored"
    );
}

#[test]
fn euroc_bags_map_as_the_folder_does_in_both_storages() {
    let dir = testdata::scratch("mapping-bags-euroc");
    let euroc = data("euroc-v1-01-micro");
    let gt = euroc_gt();
    let folder = slam(euroc_seq(&euroc, &gt, "all"), &dir, "folder");
    assert_eq!(folder["frames"], 95);
    // rosbag2's MCAP plugin compresses chunks with zstd by default; rosbags writes them plain.
    for (tag, storage, extra) in [
        ("mcap", "mcap", &[][..]),
        ("sqlite3", "sqlite3", &[][..]),
        ("zstd", "mcap", &["--chunks", "zstd"][..]),
    ] {
        let bag = dir.join(format!("euroc_{tag}"));
        write_bag("euroc", storage, &bag, extra);
        let got = slam(bag_seq(&bag, Some(&gt), "all"), &dir, tag);
        compare(&folder, &got, tag, 0.1);
        // Levelled by the bag's sensor_msgs/Imu through /tf_static, as the folder by imu0.
        assert!(
            got["up"].as_str().unwrap().starts_with("gravity"),
            "{}",
            got["up"]
        );
    }
    // Stereo-inertial from the bag's sensor_msgs/Imu (gyroscope and accelerometer, the
    // extrinsic through /tf_static) as from the folder's imu0.
    let inertial =
        |tag: &str, seq: RecordedSequence| slam_with(seq, &dir, tag, |o| o.inertial = true);
    let folder_vi = inertial("folder_vi", euroc_seq(&euroc, &gt, "all"));
    let bag = dir.join("euroc_mcap");
    let bag_vi = inertial("mcap_vi", bag_seq(&bag, Some(&gt), "all"));
    compare(&folder_vi, &bag_vi, "stereo-inertial", 0.1);
    for v in [&folder_vi, &bag_vi] {
        assert!(v["imu"]["refused"].is_null(), "{}", v["imu"]);
        assert!(v["up"].as_str().unwrap().starts_with("stereo-inertial"));
    }
    for k in 0..3 {
        let (f, b) = (
            folder_vi["imu"]["gyro_bias_rad_s"][k].as_f64().unwrap(),
            bag_vi["imu"]["gyro_bias_rad_s"][k].as_f64().unwrap(),
        );
        assert!((f - b).abs() < 2e-4, "gyro bias {k}: bag {b}, folder {f}");
    }
}

#[test]
fn tum_bags_with_realsense_topics_map_as_the_folder_does() {
    let dir = testdata::scratch("mapping-bags-tum");
    let tum = data("tum-fr3-teddy-200");
    let gt = tum.join("groundtruth.txt");
    let folder = slam(tum_seq(&tum, "0-119"), &dir, "folder");
    // Raw pictures in both storages; then as image_transport's plugins publish them (JPEG
    // colour at quality 95, compressedDepth PNG), which moves the pictures and so the APE.
    for (tag, storage, extra, tolerance) in [
        ("mcap", "mcap", &[][..], 0.1),
        ("sqlite3", "sqlite3", &[][..], 0.1),
        (
            "compressed",
            "mcap",
            &["--compressed", "--frames", "120"][..],
            0.25,
        ),
    ] {
        let bag = dir.join(format!("tum_{tag}"));
        write_bag("tum", storage, &bag, extra);
        let got = slam(bag_seq(&bag, Some(&gt), "0-119"), &dir, tag);
        compare(&folder, &got, tag, tolerance);
    }
}

#[test]
fn map_build_and_reloc_eval_read_a_bag() {
    let dir = testdata::scratch("mapping-bags-reloc");
    let bag = dir.join("euroc");
    write_bag("euroc", "mcap", &bag, &[]);
    let gt = euroc_gt();
    let map = dir.join("survey.map");
    build(&bag_seq(&bag, Some(&gt), "0-94:5"), &map);
    let s = reloc(&RelocEvalOptions::new(
        &map,
        bag_seq(&bag, Some(&gt), "all"),
        &dir.join("reloc"),
    ));
    assert_eq!(s["frames"], 95);
    assert!(s["success_rate"].as_f64().unwrap() >= 0.99, "{s}");
    assert!(s["ape_rmse_m"].as_f64().unwrap() <= 0.01, "{s}");
    // A bag has no ground truth of its own: map build says what it needs.
    let seq = bag_seq(&bag, None, "all");
    let err = airswarm_mapping::prior::build(
        &seq,
        &dir.join("x.map"),
        None,
        2000,
        &airswarm_mapping::session::Quiet,
    )
    .expect_err("a bag without --gt")
    .to_string();
    assert!(err.contains("give --gt FILE"), "{err}");
}

fn slam_error(bag: &Path) -> String {
    let dir = bag.parent().unwrap();
    let o = session(bag_seq(bag, None, "all"), dir, "bad");
    let err = airswarm_mapping::session::run(&o, &airswarm_mapping::session::Quiet)
        .expect_err("a bad bag")
        .to_string();
    assert!(!dir.join("bad.map").exists(), "a map was written");
    err
}

#[test]
fn bad_bags_are_clear_errors_naming_the_topic() {
    let dir = testdata::scratch("mapping-bags-bad");
    let colour = "topic /camera/camera/color/image_raw";
    let cases: [(&str, &str, &[&str], &[&str]); 4] = [
        (
            "no_info",
            "sqlite3",
            &["--frames", "3", "--no-camera-info"],
            &[colour, "no camera_info", "/camera/camera/color/camera_info"],
        ),
        (
            "encoding",
            "mcap",
            &["--frames", "3", "--encoding", "yuv422"],
            &[colour, "encoding \"yuv422\" is not one we read"],
        ),
        (
            "depth_size",
            "mcap",
            &["--frames", "3", "--depth-half"],
            &[
                "topic /camera/camera/aligned_depth_to_color/image_raw",
                "depth is 320x240, the colour picture 640x480",
            ],
        ),
        ("empty", "sqlite3", &["--empty"], &["holds no messages"]),
    ];
    for (tag, storage, extra, want) in cases {
        let bag = dir.join(tag);
        write_bag("tum", storage, &bag, extra);
        let e = slam_error(&bag);
        for w in want {
            assert!(e.contains(w), "{tag}: {w:?} not in:\n{e}");
        }
    }
    // An MCAP cut short inside a chunk (a recorder killed, a copy interrupted).
    let bag = dir.join("cut");
    write_bag("euroc", "mcap", &bag, &["--frames", "20"]);
    let file = bag.join("cut.mcap");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let e = slam_error(&bag);
    assert!(
        e.contains("cut.mcap") && e.contains("truncated or corrupt MCAP"),
        "{e}"
    );
    // Not a bag at all.
    let junk = dir.join("junk.db3");
    std::fs::write(&junk, b"not a database").unwrap();
    let e = slam_error(&junk);
    assert!(e.contains("junk.db3") && e.contains("sqlite"), "{e}");
}
