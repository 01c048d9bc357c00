//! The prior map and per-frame relocalization on real recordings (EuRoC V1_01 stereo, TUM RGB-D
//! fr3_teddy), and the SLAM's sessions on TUM, through the library (`mapping`), their written
//! trajectories checked against evo itself (from PyPI, in .venv) as the peer.

mod common;

use airswarm_mapping::prior::{self, Placement};
use airswarm_mapping::relocalization::RelocEvalOptions;
use common::*;
use std::path::Path;
use testdata::{evo, evo_stats};

#[test]
fn euroc_stereo_map_relocalizes_the_other_camera() {
    let dir = testdata::scratch("mapping-euroc");
    let euroc = data("euroc-v1-01-micro");
    let gt = euroc.join("groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt");
    let map = dir.join("euroc.map");
    build(&euroc_seq(&euroc, &gt, "0-94:2"), &map);
    let info = prior::info(&map).unwrap();
    assert!(info.contains("keyframes       48"), "{info}");

    let mut o = RelocEvalOptions::new(&map, euroc_seq(&euroc, &gt, "1-94:2"), &dir.join("cam1"));
    o.cam = "cam1".into();
    let s = reloc(&o);
    assert_eq!(s["frames"], 47);
    assert!(s["success_rate"].as_f64().unwrap() >= 0.99, "{s}");
    let rmse = s["ape_rmse_m"].as_f64().unwrap();
    assert!(rmse <= 0.010, "APE RMSE {rmse} m: {s}");
    assert_eq!(s["ape_pairs"], s["localized"]);
    for stage in ["extract", "retrieve", "match", "pnp"] {
        assert!(s["median_ms"][stage].as_f64().unwrap() > 0.0, "{s}");
    }

    // Two threads sharing the map give exactly the same poses.
    o.threads = 2;
    o.out = dir.join("cam1-2");
    let s2 = reloc(&o);
    assert_eq!(s2["localized"], s["localized"]);
    let a = std::fs::read_to_string(dir.join("cam1/estimate.tum")).unwrap();
    let b = std::fs::read_to_string(dir.join("cam1-2/estimate.tum")).unwrap();
    assert_eq!(a, b, "threads changed the result");

    // Our estimate scored against the official EuRoC ground truth (starts at frame 21) written as
    // EuRoC's state_groundtruth_estimate0/data.csv (ns stamps, w-first quaternions), by us and by
    // evo.
    let official = std::fs::read_to_string(
        euroc.join("groundtruth_external/V1_01_easy_original_tum_200hz.txt"),
    )
    .unwrap();
    let mut csv = String::from("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n");
    for l in official
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let v: Vec<&str> = l.split_whitespace().collect();
        let ns = (v[0].parse::<f64>().unwrap() * 1e9).round() as u64;
        csv.push_str(&format!(
            "{ns},{},{},{},{},{},{},{},0,0,0,0,0,0,0,0,0\n",
            v[1], v[2], v[3], v[7], v[4], v[5], v[6]
        ));
    }
    let gt_csv = dir.join("data.csv");
    std::fs::write(&gt_csv, csv).unwrap();
    let est = dir.join("cam1/estimate.tum");
    let o = ape(&gt_csv, &est, Format::Euroc, Alignment::None);
    let e = evo_stats(evo("evo_ape").arg("euroc").arg(&gt_csv).arg(&est));
    assert_same(&o, &e, "euroc ape of our estimate");
}

#[test]
fn tum_rgbd_map_relocalizes_between_keyframes() {
    let dir = testdata::scratch("mapping-tum");
    let tum = data("tum-fr3-teddy-200");
    // Measured in release: 0.52 and 1.18 cm (2.29 cm before PnP refined several hypotheses).
    for (step, min_success, max_ape) in [("10", 0.99, 0.015), ("20", 0.95, 0.02)] {
        let map = dir.join(format!("teddy{step}.map"));
        build(&tum_seq(&tum, &format!("5-199:{step}")), &map);
        let out = dir.join(format!("every-other-{step}"));
        let mut o = RelocEvalOptions::new(&map, tum_seq(&tum, "5-199:2"), &out);
        o.exclude_map_frames = true;
        let s = reloc(&o);
        assert!(s["frames"].as_u64().unwrap() >= 78, "{s}");
        assert!(
            s["success_rate"].as_f64().unwrap() >= min_success,
            "keyframes every {step}: {s}"
        );
        let rmse = s["ape_rmse_m"].as_f64().unwrap();
        assert!(rmse <= max_ape, "keyframes every {step}: APE RMSE {rmse} m");
        let est = out.join("estimate.tum");
        let gt = tum.join("groundtruth.txt");
        let o = ape(&gt, &est, Format::Tum, Alignment::None);
        assert!(
            (o["rmse"].as_f64().unwrap() - rmse).abs() < 1e-7,
            "{o} vs {rmse}"
        );
        let e = evo_stats(evo("evo_ape").arg("tum").arg(&gt).arg(&est));
        assert_same(&o, &e, "tum ape of our estimate");
        assert!(std::fs::metadata(out.join("top_view.svg")).unwrap().len() > 500);
    }

    // Tracking on the same map, frame after frame, through a bad link: a tenth of the pictures
    // lost, and no pictures for 1 s in every 3.
    let map = dir.join("teddy10.map");
    let mut o = RelocEvalOptions::new(&map, tum_seq(&tum, "5-199"), &dir.join("tracking"));
    o.exclude_map_frames = true;
    o.estimator = reloc::Estimator::Tracking;
    o.link.loss = 0.1;
    o.link.outage_s = 1.0;
    o.link.outage_every_s = Some(3.0);
    let s = reloc(&o);
    let (offered, frames) = (
        s["offered"].as_u64().unwrap(),
        s["frames"].as_u64().unwrap(),
    );
    assert_eq!(offered, frames + s["dropped"].as_u64().unwrap(), "{s}");
    assert!(frames * 10 < offered * 7, "the link lost too little: {s}");
    assert!(s["outages"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["never_recovered"], 0, "{s}");
    // Recovered on the first picture after each outage (the prediction is dropped by then).
    assert!(s["recovery_max_s"].as_f64().unwrap() < 0.1, "{s}");
    assert!(s["tracked"].as_u64().unwrap() * 2 >= frames, "{s}");
    assert!(s["success_rate"].as_f64().unwrap() >= 0.99, "{s}");
    assert!(s["ape_rmse_m"].as_f64().unwrap() <= 0.015, "{s}");
}

#[test]
fn damaged_maps_and_bad_input_get_clear_errors() {
    let dir = testdata::scratch("mapping-damaged");
    let tum = data("tum-fr3-teddy-200");
    let map = dir.join("small.map");
    build(&tum_seq(&tum, "20-40:10"), &map);
    let good = std::fs::read(&map).unwrap();
    let fails_with = |bytes: &[u8], needle: &str| {
        let p = dir.join("bad.map");
        std::fs::write(&p, bytes).unwrap();
        let err = prior::info(&p).expect_err("a damaged map").to_string();
        assert!(err.contains(needle), "expected {needle:?}, got: {err}");
    };
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40;
    fails_with(&flipped, "damaged");
    fails_with(&good[..good.len() - 100], "truncated");
    fails_with(b"#!/bin/sh\necho not a map\n", "not an AirSwarm map");
    let mut newer = good.clone();
    newer[8] = 99;
    fails_with(&newer, "version 99");

    // A selection that runs backwards is refused by name, never a panic.
    let err = "9-3".parse::<dataset::FrameSpec>().unwrap_err();
    assert!(err.to_string().contains("backwards"), "{err}");
}

/// The SLAM maps the moving TUM sequence from the camera alone: every frame with depth is
/// tracked, the trajectory is within 1.5 cm of the motion capture (SE(3)-aligned, as evo
/// computes it), and the map it writes relocalizes the frames it was not built from.
#[test]
fn slam_maps_the_tum_sequence_and_its_map_relocalizes() {
    let dir = testdata::scratch("mapping-slam-tum");
    let tum = data("tum-fr3-teddy-200");
    // Frames 5-199: the first five precede the motion capture. The same run's map then
    // relocalizes every frame that is not one of its keyframes (0-4 included).
    let s = slam(tum_seq(&tum, "5-199"), &dir, "map5");
    // 7 of these colour frames have no depth within 20 ms: skipped, and said so.
    assert_eq!(s["skipped_no_second_image"], 7, "{s}");
    assert_eq!(s["frames"], 188, "{s}");
    assert_eq!(s["tracked"], s["frames"], "{s}");
    assert_eq!(s["lost"], 0, "{s}");
    assert!(s["up"].as_str().unwrap().starts_with("floor"), "{s}");
    // A handheld Kinect going over the same teddy: keyframes become redundant and are culled.
    assert!(s["culled_keyframes"].as_u64().unwrap() >= 20, "{s}");
    // Features with no valid depth became landmarks too, triangulated between keyframes.
    assert!(s["triangulated"].as_u64().unwrap() > 100, "{s}");
    let rmse = s["score"]["ape_rmse_m"].as_f64().unwrap();
    assert!(rmse <= 0.015, "APE {rmse} m: {s}");
    // evo, the peer, scores the written trajectory the same way.
    let gt = tum.join("groundtruth.txt");
    let est = dir.join("map5.tum");
    let e = evo_stats(evo("evo_ape").arg("tum").arg(&gt).arg(&est).arg("-a"));
    assert!(
        (e["rmse"] - rmse).abs() < 1e-4,
        "evo {} against ours {rmse}",
        e["rmse"]
    );
    let o = ape(&gt, &est, Format::Tum, Alignment::Se3);
    assert_same(&o, &e, "slam trajectory");

    // The lab's frame, as `map align` makes it from surveyed points: here each keyframe's
    // camera position and where the motion capture saw it. The relocalized poses are then
    // scored with no alignment at all.
    let gt_rows = tum_rows(&std::fs::read_to_string(&gt).unwrap());
    let mut points = String::new();
    let kf = tum_rows(&std::fs::read_to_string(dir.join("map5-kf.tum")).unwrap());
    for (k, v) in kf.iter().enumerate() {
        let g = gt_rows
            .iter()
            .min_by(|a, b| (a[0] - v[0]).abs().total_cmp(&(b[0] - v[0]).abs()))
            .unwrap();
        if (g[0] - v[0]).abs() < 0.01 {
            points.push_str(&format!(
                "kf{k} {} {} {} {} {} {}\n",
                v[1], v[2], v[3], g[1], g[2], g[3]
            ));
        }
    }
    std::fs::write(dir.join("points.txt"), points).unwrap();
    let lab = dir.join("lab.map");
    let how = Placement::Points(dir.join("points.txt"));
    prior::align(&dir.join("map5.map"), &lab, &how).unwrap();
    let mut o = RelocEvalOptions::new(&lab, tum_seq(&tum, "0-199"), &dir.join("reloc"));
    o.exclude_map_frames = true;
    let r = reloc(&o);
    // Keyframe culling leaves about 86 of 195 frames in the map (114 queries; 150 without it).
    assert!(r["frames"].as_u64().unwrap() >= 100, "{r}");
    assert!(r["success_rate"].as_f64().unwrap() >= 0.99, "{r}");
    let rmse = r["ape_rmse_m"].as_f64().unwrap();
    assert!(rmse <= 0.015, "relocalization APE {rmse} m: {r}");
}

fn blank_png(path: &Path, width: u32, height: u32) {
    dataset::write_png(
        path,
        &vec![128u8; (width * height) as usize],
        width as usize,
        height as usize,
        false,
    )
    .unwrap();
}

/// A TUM folder of frames `keep` of the real sequence, with blank colour images at `blank`.
fn damaged_tum(dir: &Path, keep: impl Fn(usize) -> bool, blank: &[usize]) -> std::path::PathBuf {
    let src = data("tum-fr3-teddy-200");
    let out = dir.join("tum");
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(out.join(sub)).unwrap();
    }
    for list in ["rgb.txt", "depth.txt"] {
        let mut text = String::new();
        let lines = std::fs::read_to_string(src.join(list)).unwrap();
        for (i, line) in lines
            .lines()
            .filter(|l| !l.starts_with('#'))
            .take(200)
            .enumerate()
        {
            // Every line stays (frame indices are positions in the list); removed frames
            // are files that are not there.
            text.push_str(line);
            text.push('\n');
            if !keep(i) {
                continue;
            }
            let file = line.split_whitespace().nth(1).unwrap();
            let to = out.join(file);
            if list == "rgb.txt" && blank.contains(&i) {
                blank_png(&to, 640, 480);
            } else if !to.exists() {
                std::os::unix::fs::symlink(src.join(file), &to).unwrap();
            }
        }
        std::fs::write(out.join(list), text).unwrap();
    }
    std::os::unix::fs::symlink(src.join("groundtruth.txt"), out.join("groundtruth.txt")).unwrap();
    std::os::unix::fs::symlink(src.join("camera.yaml"), out.join("camera.yaml")).unwrap();
    out
}

/// Frames removed and a few blank ones (frames 5-70, every tenth gone, 40-42 blank): the blank
/// frames are counted and not tracked, the system finds its map again afterwards and finishes.
#[test]
fn slam_survives_a_damaged_sequence_and_says_when_it_cannot_start() {
    let dir = testdata::scratch("mapping-slam-damaged");
    let tum = damaged_tum(
        &dir,
        |i| (5..=70).contains(&i) && i % 10 != 3,
        &[40, 41, 42],
    );
    let o = session(tum_seq(&tum, "all"), &dir, "d");
    let notes = Notes::default();
    let s = airswarm_mapping::session::run(&o, &notes).expect("mapping the damaged sequence");
    let s = serde_json::to_value(s).unwrap();
    let said = notes.0.lock().unwrap().join("\n");
    assert_eq!(s["blank"], 3, "{s}");
    for f in [40, 41, 42] {
        assert!(
            said.contains(&format!("frame {f}: blank picture")),
            "{said}"
        );
    }
    assert_eq!(
        s["tracked"].as_u64().unwrap() + s["lost"].as_u64().unwrap() + 3,
        s["frames"].as_u64().unwrap()
    );
    assert!(
        s["tracked"].as_u64().unwrap() + 3 >= s["frames"].as_u64().unwrap(),
        "{s}"
    );
    let rmse = s["score"]["ape_rmse_m"].as_f64().unwrap();
    assert!(rmse <= 0.03, "APE {rmse} m: {s}");
    assert!(dir.join("d.map").is_file());

    // Nothing but blank pictures: no map, and the reason.
    let blank = testdata::scratch("mapping-slam-blank");
    let tum = damaged_tum(&blank, |i| (5..10).contains(&i), &[5, 6, 7, 8, 9]);
    let o = session(tum_seq(&tum, "all"), &blank, "b");
    let err = airswarm_mapping::session::run(&o, &airswarm_mapping::session::Quiet)
        .expect_err("blank pictures make no map")
        .to_string();
    assert!(err.contains("never initialized"), "{err}");
    assert!(!blank.join("b.map").exists(), "a map was written");
}

/// `v` turned by the inverse of the unit quaternion `[qx, qy, qz, qw]` (world to camera).
fn unrotate(q: &[f64], v: [f64; 3]) -> [f64; 3] {
    let (x, y, z, w) = (-q[0], -q[1], -q[2], q[3]);
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// The mean angle (degrees) between world z seen from each estimated camera and seen from the
/// motion capture's camera at the same stamp: how far the map's vertical is from the lab's.
fn mean_tilt_deg(gt: &[[f64; 8]], est: &[[f64; 8]]) -> f64 {
    let mut sum = 0.0;
    for e in est {
        let g = gt
            .iter()
            .min_by(|a, b| (a[0] - e[0]).abs().total_cmp(&(b[0] - e[0]).abs()))
            .unwrap();
        let (a, b) = (
            unrotate(&e[4..], [0.0, 0.0, 1.0]),
            unrotate(&g[4..], [0.0, 0.0, 1.0]),
        );
        let cos = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        sum += cos.clamp(-1.0, 1.0).acos().to_degrees();
    }
    sum / est.len() as f64
}

/// TUM's accelerometer.txt levels the map. The shared folder has none, so the test writes what
/// the Kinect's accelerometer would have read, from the motion capture (whose z is up): the
/// specific force (acceleration, from second differences over 0.1 s, plus 9.81 m/s^2 up) in
/// the Kinect's axes (the camera's with x and y negated, as a real fr1 sequence reads: see
/// `dataset::accelerometer::tum_camera_from_kinect`). With it the map's vertical is the lab's to
/// about a degree; the floor plane alone leaves it 4-5 degrees off on the whole sequence, 7 on
/// these 66 frames. Readings in the camera's own axes would stand the map on its head, and are
/// refused.
#[test]
fn slam_levels_a_tum_map_by_its_accelerometer() {
    let dir = testdata::scratch("mapping-slam-gravity");
    let tum = damaged_tum(&dir, |i| (5..=70).contains(&i), &[]);
    let gt = tum_rows(&std::fs::read_to_string(tum.join("groundtruth.txt")).unwrap());
    let readings = |flip: f64| {
        let mut text = String::from("# accelerometer data\n# timestamp ax ay az\n");
        for w in gt.windows(21) {
            let (a, m, b) = (&w[0], &w[10], &w[20]);
            let dt = (b[0] - a[0]) / 2.0;
            let acc = |k: usize| (b[k] - 2.0 * m[k] + a[k]) / (dt * dt);
            let f = unrotate(&m[4..], [acc(1), acc(2), acc(3) + 9.81]);
            text.push_str(&format!(
                "{:.4} {:.4} {:.4} {:.4}\n",
                m[0],
                flip * f[0],
                flip * f[1],
                f[2]
            ));
        }
        text
    };

    std::fs::write(tum.join("accelerometer.txt"), readings(-1.0)).unwrap();
    let s = slam(tum_seq(&tum, "all"), &dir, "gravity");
    let up = s["up"].as_str().unwrap();
    assert!(up.starts_with("gravity ("), "{s}");
    let est = tum_rows(&std::fs::read_to_string(dir.join("gravity.tum")).unwrap());
    let tilt = mean_tilt_deg(&gt, &est);
    assert!(
        tilt < 1.5,
        "the map's vertical is {tilt:.2} deg off the lab's: {s}"
    );

    std::fs::write(tum.join("accelerometer.txt"), readings(1.0)).unwrap();
    let s = slam(tum_seq(&tum, "all"), &dir, "flipped");
    let up = s["up"].as_str().unwrap();
    assert!(!up.starts_with("gravity"), "{s}");
    assert!(up.contains("accelerometer not used"), "{s}");
    // The floor plane stood it up instead (a looser vertical, but not on its head).
    let est = tum_rows(&std::fs::read_to_string(dir.join("flipped.tum")).unwrap());
    let tilt = mean_tilt_deg(&gt, &est);
    assert!(tilt < 30.0, "{tilt:.2} deg: {s}");
}
