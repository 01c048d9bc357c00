//! ROS 2 bags as input, written by the `rosbags` Python library (a writer nobody here wrote,
//! in .venv) from the shared EuRoC micro (stereo + IMU) and TUM teddy (RGB-D, realsense-ros
//! topic names), in both storage plugins (and MCAP rewritten with zstd chunks by Foxglove's
//! `mcap`): mapped as their folders are, and bad bags refused with an error naming the topic and
//! what is wrong. Live topics come from a Cyclone DDS publisher.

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

fn tmp(tag: &str) -> PathBuf {
    let d = common::root().join("target/test-artifacts/bags").join(tag);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes a bag with tests/peers/write_bag.py.
fn write_bag(kind: &str, storage: &str, out: &Path, extra: &[&str]) {
    let src = match kind {
        "euroc" => data("euroc-v1-01-micro"),
        _ => data("tum-fr3-teddy-200"),
    };
    let status = Command::new(common::python())
        .arg(common::root().join("tests/peers/write_bag.py"))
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
    let dir = tmp("euroc");
    let euroc = data("euroc-v1-01-micro");
    let gt = euroc_gt();
    let folder = slam(
        &dir,
        "folder",
        &[
            "--euroc",
            euroc.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
        ],
    );
    assert_eq!(folder["frames"], 95);
    // rosbag2's MCAP plugin compresses chunks with zstd by default; rosbags writes them plain.
    for (tag, storage, extra) in [
        ("mcap", "mcap", &[][..]),
        ("sqlite3", "sqlite3", &[][..]),
        ("zstd", "mcap", &["--chunks", "zstd"][..]),
    ] {
        let bag = dir.join(format!("euroc_{tag}"));
        write_bag("euroc", storage, &bag, extra);
        let got = slam(
            &dir,
            tag,
            &["--bag", bag.to_str().unwrap(), "--gt", gt.to_str().unwrap()],
        );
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
    let inertial = |tag: &str, input: &[&str]| {
        let mut args = input.to_vec();
        args.extend(["--gt", gt.to_str().unwrap(), "--inertial"]);
        slam(&dir, tag, &args)
    };
    let folder_vi = inertial("folder_vi", &["--euroc", euroc.to_str().unwrap()]);
    let bag = dir.join("euroc_mcap");
    let bag_vi = inertial("mcap_vi", &["--bag", bag.to_str().unwrap()]);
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
    let dir = tmp("tum");
    let tum = data("tum-fr3-teddy-200");
    let camera = tum.join("camera.yaml");
    let gt = tum.join("groundtruth.txt");
    let frames = ["--frames", "0-119"];
    let mut args = vec![
        "--tum",
        tum.to_str().unwrap(),
        "--camera",
        camera.to_str().unwrap(),
    ];
    args.extend(frames);
    let folder = slam(&dir, "folder", &args);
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
        let mut args = vec!["--bag", bag.to_str().unwrap(), "--gt", gt.to_str().unwrap()];
        args.extend(frames);
        let got = slam(&dir, tag, &args);
        compare(&folder, &got, tag, tolerance);
    }
}

#[test]
fn map_build_and_reloc_eval_read_a_bag() {
    let dir = tmp("reloc");
    let bag = dir.join("euroc");
    write_bag("euroc", "mcap", &bag, &[]);
    let gt = euroc_gt();
    let map = dir.join("survey.map");
    let out = airswarm()
        .args(["map", "build", "--bag"])
        .arg(&bag)
        .arg("--gt")
        .arg(&gt)
        .args(["--frames", "0-94:5", "--out"])
        .arg(&map)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = airswarm()
        .args(["reloc", "eval", "--json", "--map"])
        .arg(&map)
        .arg("--bag")
        .arg(&bag)
        .arg("--gt")
        .arg(&gt)
        .arg("--out")
        .arg(dir.join("reloc"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["frames"], 95);
    assert!(s["success_rate"].as_f64().unwrap() >= 0.99, "{s}");
    assert!(s["ape_rmse_m"].as_f64().unwrap() <= 0.01, "{s}");
    // A bag has no ground truth of its own: map build says what it needs.
    let out = airswarm()
        .args(["map", "build", "--bag"])
        .arg(&bag)
        .arg("--out")
        .arg(dir.join("x.map"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("give --gt FILE"));
}

fn slam_error(bag: &Path) -> String {
    let dir = bag.parent().unwrap();
    let out = airswarm()
        .arg("slam")
        .arg("--bag")
        .arg(bag)
        .arg("--out")
        .arg(dir.join("bad.map"))
        .arg("--trajectory")
        .arg(dir.join("bad.tum"))
        .output()
        .unwrap();
    assert!(!out.status.success(), "slam on {} succeeded", bag.display());
    assert!(!dir.join("bad.map").exists(), "a map was written");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

#[test]
fn bad_bags_are_clear_errors_naming_the_topic() {
    let dir = tmp("bad");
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

#[test]
fn live_topics_from_a_cyclone_dds_camera_map_as_the_recording_does() {
    // A loopback-only host: the publisher and the mapper discover each other over lo.
    let mut net = common::Net::new("lv");
    let a = net.host("a");
    common::ip(&["-n", &a, "link", "set", "lo", "multicast", "on"]);
    common::ip(&["-n", &a, "route", "add", "224.0.0.0/4", "dev", "lo"]);
    let dir = tmp("live");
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
