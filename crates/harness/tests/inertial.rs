//! Stereo-inertial SLAM through the library (`mapping::session` with `inertial`): on the shared
//! EuRoC micro (a real ADIS16448 at 200 Hz; the rig is at rest through its 95 pairs, so the
//! gyroscope's bias is what it reads), on a rendered sweep (`harness::stereo`) fast enough that
//! half-second gaps in the pictures lose stereo-only tracking (a circle at 120 deg/s with the
//! sweep's simulated IMU), and with bad IMUs: rows out of order and a gap (counted, tracking
//! goes on), an IMU mounted upside down and one whose axes are turned (refused, and the map not
//! levelled by it). It lives beside the simulator because the sweep is rendered.

use mapping::sequence::RecordedSequence;
use mapping::session::{Quiet, SessionOptions};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn euroc() -> PathBuf {
    testdata::shared("euroc-v1-01-micro")
}

fn euroc_gt() -> PathBuf {
    euroc().join("groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt")
}

/// `slam --sequential` of `frames` of the EuRoC folder `input`, scored against `gt`; its
/// summary as JSON.
fn slam(dir: &Path, tag: &str, input: &Path, gt: &Path, frames: &str, inertial: bool) -> Value {
    let mut o = SessionOptions::new(
        &dir.join(format!("{tag}.map")),
        &dir.join(format!("{tag}.tum")),
    );
    o.sequence = RecordedSequence {
        euroc: Some(input.to_path_buf()),
        gt: Some(gt.to_path_buf()),
        frames: frames.parse().unwrap(),
        ..Default::default()
    };
    o.sequential = true;
    o.inertial = inertial;
    serde_json::to_value(mapping::session::run(&o, &Quiet).expect("the SLAM session")).unwrap()
}

fn ape(v: &Value) -> f64 {
    v["score"]["ape_rmse_m"].as_f64().unwrap()
}

fn count(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap()
}

/// A EuRoC folder whose cameras (and anything else named) are `from`'s, linked, and whose
/// `imu0` is written here.
fn with_imu(dir: &Path, from: &Path, data_csv: &str, sensor_yaml: &str) -> PathBuf {
    let mav = dir.join("mav0");
    std::fs::create_dir_all(mav.join("imu0")).unwrap();
    for entry in std::fs::read_dir(from.join("mav0")).unwrap() {
        let entry = entry.unwrap();
        if entry.file_name() != "imu0" {
            std::os::unix::fs::symlink(entry.path(), mav.join(entry.file_name())).unwrap();
        }
    }
    std::fs::write(mav.join("imu0/data.csv"), data_csv).unwrap();
    std::fs::write(mav.join("imu0/sensor.yaml"), sensor_yaml).unwrap();
    dir.to_path_buf()
}

/// The IMU's `sensor.yaml` with its `T_BS` rotation replaced (rows of `r`).
fn turned_yaml(yaml: &str, r: [[f64; 3]; 3]) -> String {
    let start = yaml.find("data:").unwrap();
    let end = start + yaml[start..].find(']').unwrap() + 1;
    let m = [
        r[0][0], r[0][1], r[0][2], 0.0, r[1][0], r[1][1], r[1][2], 0.0, r[2][0], r[2][1], r[2][2],
        0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    let list: Vec<String> = m.iter().map(|x| format!("{x:.1}")).collect();
    format!(
        "{}data: [{}]{}",
        &yaml[..start],
        list.join(", "),
        &yaml[end..]
    )
}

#[test]
fn euroc_stereo_inertial_is_as_accurate_as_stereo_and_finds_the_gyroscope_bias() {
    let dir = testdata::scratch("harness-inertial-euroc");
    let stereo = slam(&dir, "stereo", &euroc(), &euroc_gt(), "all", false);
    let inertial = slam(&dir, "inertial", &euroc(), &euroc_gt(), "all", true);
    assert!(stereo["imu"].is_null());
    let imu = &inertial["imu"];
    assert!(imu["refused"].is_null(), "{imu}");
    assert_eq!(count(&inertial, "tracked"), 95);
    assert_eq!(count(&inertial, "relocalized"), 0);
    assert!(
        ape(&inertial) <= ape(&stereo) * 1.05,
        "APE {} against stereo-only {}",
        ape(&inertial),
        ape(&stereo)
    );
    // The rig is at rest: a gyroscope reads its bias (Earth's 7e-5 rad/s aside).
    let csv = std::fs::read_to_string(euroc().join("mav0/imu0/data.csv")).unwrap();
    // The first and last pictures' stamps (ns).
    let (first, last) = (1403715273262142976i64, 1403715277962142976i64);
    let rest: Vec<[f64; 3]> = csv
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| {
            l.split(',')
                .next()
                .and_then(|t| t.parse::<i64>().ok())
                .is_some_and(|t| (first..=last).contains(&t))
        })
        .map(|l| {
            l.split(',')
                .map(|x| x.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .map(|v| [v[1], v[2], v[3]])
        .collect();
    for k in 0..3 {
        let mean = rest.iter().map(|v| v[k]).sum::<f64>() / rest.len() as f64;
        let estimate = imu["gyro_bias_rad_s"][k].as_f64().unwrap();
        assert!(
            (estimate - mean).abs() < 0.002,
            "gyro bias {k}: {estimate} against the rest reading {mean}"
        );
    }
    assert!(
        imu["rotation_residual_deg"].as_f64().unwrap() < 0.2,
        "{imu}"
    );
    assert!(imu["initialized_after_s"].as_f64().unwrap() <= 2.0, "{imu}");
    assert!(imu["predicted_frames"].as_u64().unwrap() >= 60, "{imu}");
    // Up from the IMU's gravity, where the accelerometer's mean put it (the cameras look
    // down about 22 deg in both).
    assert!(
        inertial["up"]
            .as_str()
            .unwrap()
            .starts_with("stereo-inertial gravity"),
        "{}",
        inertial["up"]
    );
    let accelerometer_deg: f64 = stereo["up"]
        .as_str()
        .unwrap()
        .split("mean up ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{}", stereo["up"]));
    let inertial_deg = imu["gravity_from_cameras_deg"].as_f64().unwrap();
    assert!(
        (inertial_deg - accelerometer_deg).abs() < 1.0,
        "{inertial_deg} against {accelerometer_deg}"
    );
}

#[test]
fn bad_imus_are_counted_or_refused_and_never_tilt_the_map() {
    let dir = testdata::scratch("harness-inertial-bad");
    let csv = std::fs::read_to_string(euroc().join("mav0/imu0/data.csv")).unwrap();
    let yaml = std::fs::read_to_string(euroc().join("mav0/imu0/sensor.yaml")).unwrap();
    // Five pairs of rows swapped, and 0.3 s of rows left out, 3 s into the pictures.
    let mut lines: Vec<&str> = csv.lines().collect();
    let start_ns: i64 = 1403715273262142976;
    let row_at = |lines: &[&str], s: f64| {
        lines
            .iter()
            .position(|l| {
                l.split(',')
                    .next()
                    .and_then(|t| t.parse::<i64>().ok())
                    .is_some_and(|t| t >= start_ns + (s * 1e9) as i64)
            })
            .unwrap()
    };
    for k in 0..5 {
        let i = row_at(&lines, 0.5 + 0.5 * k as f64);
        lines.swap(i, i + 1);
    }
    let (a, b) = (row_at(&lines, 3.0), row_at(&lines, 3.3));
    lines.drain(a..b);
    let shuffled = with_imu(
        &dir.join("shuffled"),
        &euroc(),
        &(lines.join("\n") + "\n"),
        &yaml,
    );
    let v = slam(&dir, "shuffled", &shuffled, &euroc_gt(), "all", true);
    let imu = &v["imu"];
    assert_eq!(imu["out_of_order"], 5, "{imu}");
    assert_eq!(imu["gaps"], 1, "{imu}");
    assert!(imu["longest_gap_s"].as_f64().unwrap() > 0.29, "{imu}");
    assert!(imu["refused"].is_null(), "{imu}");
    assert!(
        imu["unpredicted_frames"].as_u64().unwrap() > 0,
        "frames across the gap are not predicted: {imu}"
    );
    assert_eq!(count(&v, "tracked"), 95);
    assert!(ape(&v) < 0.002, "{}", ape(&v));

    // Mounted upside down (T_BS turned 180 deg about the body's y): gravity comes out of the
    // cameras' top.
    let flipped = with_imu(
        &dir.join("flipped"),
        &euroc(),
        &csv,
        &turned_yaml(&yaml, [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]),
    );
    let v = slam(&dir, "flipped", &flipped, &euroc_gt(), "all", true);
    let refused = v["imu"]["refused"].as_str().unwrap_or_default().to_string();
    assert!(refused.contains("up"), "{}", v["imu"]);
    assert_eq!(count(&v, "tracked"), 95);
    let up = v["up"].as_str().unwrap();
    assert!(
        !up.starts_with("gravity") && !up.starts_with("stereo-inertial"),
        "{up}"
    );
}

#[test]
fn a_fast_sweep_with_half_second_gaps_is_tracked_through_them_by_the_imu() {
    let dir = testdata::scratch("harness-inertial-sweep");
    let sweep = dir.join("circle");
    // Once round the room in 3 s: 120 deg/s, 2 m/s.
    let rig = airswarm_harness::stereo::StereoSweep::new(&sweep, 60);
    airswarm_harness::stereo::write(&rig, &|| {}).expect("rendering the sweep");
    let gt = sweep.join("groundtruth_tum.txt");
    let whole_stereo = slam(&dir, "whole-stereo", &sweep, &gt, "all", false);
    let whole = slam(&dir, "whole", &sweep, &gt, "all", true);
    assert!(whole["imu"]["refused"].is_null(), "{}", whole["imu"]);
    // The simulated IMU's constant bias (video stereo writes it in the comment).
    let bias = &whole["imu"]["gyro_bias_rad_s"];
    for (k, truth) in [0.004, -0.003, 0.006].iter().enumerate() {
        let b = bias[k].as_f64().unwrap();
        assert!((b - truth).abs() < 0.002, "gyro bias {k}: {b}");
    }
    assert!(
        ape(&whole) <= ape(&whole_stereo) * 1.1 + 0.0005,
        "{} against {}",
        ape(&whole),
        ape(&whole_stereo)
    );
    // Every other 10 pictures (0.5 s, 60 deg of turn) left out.
    let gaps = "0-19,30-39,50-59";
    let stereo = slam(&dir, "gaps-stereo", &sweep, &gt, gaps, false);
    assert!(
        count(&stereo, "lost") + count(&stereo, "relocalized") > 0,
        "stereo-only no longer loses the gaps: the test needs a harder sweep"
    );
    let inertial = slam(&dir, "gaps", &sweep, &gt, gaps, true);
    assert_eq!(count(&inertial, "frames"), 40);
    assert_eq!(count(&inertial, "tracked"), 40, "{inertial}");
    assert_eq!(count(&inertial, "lost"), 0);
    assert_eq!(count(&inertial, "relocalized"), 0);
    assert!(ape(&inertial) < 0.03, "{}", ape(&inertial));

    // The IMU's axes turned 90 deg about x in its extrinsic: its yaw rate lands on another
    // axis. Refused; the map is levelled without it.
    let yaml = std::fs::read_to_string(sweep.join("mav0/imu0/sensor.yaml")).unwrap();
    let csv = std::fs::read_to_string(sweep.join("mav0/imu0/data.csv")).unwrap();
    let wrong = with_imu(
        &dir.join("wrong-axes"),
        &sweep,
        &csv,
        &turned_yaml(&yaml, [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    );
    let v = slam(&dir, "wrong-axes", &wrong, &gt, "all", true);
    let refused = v["imu"]["refused"].as_str().unwrap_or_default().to_string();
    assert!(refused.contains("gyroscope"), "{}", v["imu"]);
    assert_eq!(count(&v, "tracked"), 60);
    let up = v["up"].as_str().unwrap();
    assert!(up.contains("tracking refused the IMU"), "{up}");
    assert!(!up.starts_with("gravity"), "{up}");
}
