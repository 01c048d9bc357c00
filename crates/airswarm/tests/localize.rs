//! The prior map and per-frame relocalization on real recordings (EuRoC V1_01 stereo, TUM RGB-D
//! fr3_teddy), and `airswarm eval` checked against evo itself (from PyPI, in .venv) as the peer.

mod common;

use common::run_ok;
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
    let d = common::root()
        .join("target/test-artifacts/localize")
        .join(tag);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn evo(tool: &str) -> Command {
    let bin = common::python().parent().map(|p| p.join(tool)).unwrap();
    assert!(
        bin.exists(),
        "{} not found: run scripts/test (it installs evo into .venv)",
        bin.display()
    );
    let mut c = Command::new(bin);
    // evo keeps its settings under $HOME; a private one keeps runs independent.
    let home = common::root().join("target/test-artifacts/evo-home");
    std::fs::create_dir_all(&home).unwrap();
    c.env("HOME", home).env("MPLBACKEND", "Agg");
    c
}

/// The statistics evo prints: `name<TAB>value` lines.
fn evo_stats(cmd: &mut Command) -> std::collections::HashMap<String, f64> {
    let out = cmd.output().expect("run evo");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{cmd:?}: {text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text.lines()
        .filter_map(|l| {
            let mut it = l.split('\t');
            let (k, v) = (it.next()?.trim(), it.next()?.trim());
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

fn ours(args: &[&str]) -> Value {
    let mut c = airswarm();
    c.arg("eval").args(args).arg("--json");
    serde_json::from_str(&run_ok(&mut c)).unwrap()
}

fn assert_same(ours: &Value, evo: &std::collections::HashMap<String, f64>, what: &str) {
    for k in ["rmse", "mean", "median", "std", "min", "max"] {
        let (a, b) = (ours[k].as_f64().unwrap(), evo[k]);
        assert!((a - b).abs() < 1e-5, "{what}: {k} ours {a:.7}, evo {b:.6}");
    }
}

fn eval_reloc(map: &Path, args: &[&str], out: &Path) -> Value {
    let mut c = airswarm();
    c.args(["reloc", "eval", "--map"])
        .arg(map)
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--json");
    serde_json::from_str(&run_ok(&mut c)).unwrap()
}

#[test]
fn euroc_stereo_map_relocalizes_the_other_camera() {
    let dir = tmp("euroc");
    let euroc = data("euroc-v1-01-micro");
    let gt = euroc.join("groundtruth_external/V1_01_easy_openvins_vicon2gt_tum_20hz.txt");
    let map = dir.join("euroc.map");
    run_ok(
        airswarm()
            .args(["map", "build", "--euroc"])
            .arg(&euroc)
            .arg("--gt")
            .arg(&gt)
            .args(["--frames", "0-94:2", "--out"])
            .arg(&map),
    );
    let info = run_ok(airswarm().args(["map", "info"]).arg(&map));
    assert!(info.contains("keyframes       48"), "{info}");

    let s = eval_reloc(
        &map,
        &[
            "--euroc",
            euroc.to_str().unwrap(),
            "--cam",
            "cam1",
            "--gt",
            gt.to_str().unwrap(),
            "--frames",
            "1-94:2",
        ],
        &dir.join("cam1"),
    );
    assert_eq!(s["frames"], 47);
    assert!(s["success_rate"].as_f64().unwrap() >= 0.99, "{s}");
    let ape = s["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.010, "APE RMSE {ape} m: {s}");
    assert_eq!(s["ape_pairs"], s["localized"]);
    for stage in ["extract", "retrieve", "match", "pnp"] {
        assert!(s["median_ms"][stage].as_f64().unwrap() > 0.0, "{s}");
    }

    // Two threads sharing the map give exactly the same poses.
    let s2 = eval_reloc(
        &map,
        &[
            "--euroc",
            euroc.to_str().unwrap(),
            "--cam",
            "cam1",
            "--gt",
            gt.to_str().unwrap(),
            "--frames",
            "1-94:2",
            "--threads",
            "2",
        ],
        &dir.join("cam1-2"),
    );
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
    let o = ours(&[
        "ape",
        gt_csv.to_str().unwrap(),
        est.to_str().unwrap(),
        "--format",
        "euroc",
    ]);
    let e = evo_stats(evo("evo_ape").arg("euroc").arg(&gt_csv).arg(&est));
    assert_same(&o, &e, "euroc ape of our estimate");
}

#[test]
fn tum_rgbd_map_relocalizes_between_keyframes() {
    let dir = tmp("tum");
    let tum = data("tum-fr3-teddy-200");
    let cam = tum.join("camera.yaml");
    let seq = [
        "--tum",
        tum.to_str().unwrap(),
        "--camera",
        cam.to_str().unwrap(),
    ];
    // Measured in release: 0.52 and 1.18 cm (2.29 cm before PnP refined several hypotheses).
    for (step, min_success, max_ape) in [("10", 0.99, 0.015), ("20", 0.95, 0.02)] {
        let map = dir.join(format!("teddy{step}.map"));
        run_ok(
            airswarm()
                .args(["map", "build"])
                .args(seq)
                .args(["--frames", &format!("5-199:{step}"), "--out"])
                .arg(&map),
        );
        let out = dir.join(format!("every-other-{step}"));
        let mut args = seq.to_vec();
        args.extend(["--frames", "5-199:2", "--exclude-map-frames"]);
        let s = eval_reloc(&map, &args, &out);
        assert!(s["frames"].as_u64().unwrap() >= 78, "{s}");
        assert!(
            s["success_rate"].as_f64().unwrap() >= min_success,
            "keyframes every {step}: {s}"
        );
        let ape = s["ape_rmse_m"].as_f64().unwrap();
        assert!(ape <= max_ape, "keyframes every {step}: APE RMSE {ape} m");
        let est = out.join("estimate.tum");
        let gt = tum.join("groundtruth.txt");
        let o = ours(&["ape", gt.to_str().unwrap(), est.to_str().unwrap()]);
        assert!(
            (o["rmse"].as_f64().unwrap() - ape).abs() < 1e-7,
            "{o} vs {ape}"
        );
        let e = evo_stats(evo("evo_ape").arg("tum").arg(&gt).arg(&est));
        assert_same(&o, &e, "tum ape of our estimate");
        assert!(std::fs::metadata(out.join("top_view.svg")).unwrap().len() > 500);
    }

    // Tracking on the same map, frame after frame, through a bad link: a tenth of the pictures
    // lost, and no pictures for 1 s in every 3.
    let mut args = seq.to_vec();
    args.extend([
        "--frames",
        "5-199",
        "--exclude-map-frames",
        "--estimator",
        "tracking",
        "--loss",
        "0.1",
        "--outage-s",
        "1",
        "--outage-every-s",
        "3",
    ]);
    let s = eval_reloc(&dir.join("teddy10.map"), &args, &dir.join("tracking"));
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

/// evo's own test trajectories through every alignment and relation, and a KITTI conversion.
#[test]
fn eval_matches_evo_in_every_mode() {
    let traj = data("trajectories");
    let gt = traj.join("freiburg1_xyz-groundtruth.txt");
    let est = traj.join("freiburg1_xyz-rgbdslam.txt");
    let mono = traj.join("freiburg1_xyz-ORB_kf_mono.txt");
    let (g, e, m) = (
        gt.to_str().unwrap(),
        est.to_str().unwrap(),
        mono.to_str().unwrap(),
    );
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec!["ape", g, e], vec![]),
        (vec!["ape", g, e, "--align", "se3"], vec!["-a"]),
        (vec!["ape", g, m, "--align", "sim3"], vec!["-as"]),
        (
            vec!["ape", g, e, "--relation", "rot"],
            vec!["-r", "rot_part"],
        ),
        (
            vec!["ape", g, e, "--relation", "full", "--align", "se3"],
            vec!["-r", "full", "-a"],
        ),
    ];
    for (args, flags) in cases {
        let o = ours(&args);
        let r = evo_stats(
            evo("evo_ape")
                .arg("tum")
                .arg(args[1])
                .arg(args[2])
                .args(&flags),
        );
        assert_same(&o, &r, &format!("{args:?}"));
    }
    for (delta, rel, flag) in [
        ("1", "trans", "trans_part"),
        ("10", "rot", "rot_part"),
        ("5", "full", "full"),
    ] {
        let o = ours(&["rpe", g, e, "--delta", delta, "--relation", rel]);
        let r = evo_stats(evo("evo_rpe").args(["tum", g, e, "-d", delta, "-u", "f", "-r", flag]));
        assert_same(&o, &r, &format!("rpe delta {delta} {rel}"));
    }

    // KITTI: the associated pairs written as 3x4 rows, read back by both.
    let dir = tmp("kitti");
    let text_gt = std::fs::read_to_string(&gt).unwrap();
    let text_est = std::fs::read_to_string(&est).unwrap();
    let (pg, pe) = (kitti_pairs(&text_gt), kitti_pairs(&text_est));
    let n = pg.len().min(pe.len()).min(300);
    std::fs::write(dir.join("gt.kitti"), pg[..n].join("\n")).unwrap();
    std::fs::write(dir.join("est.kitti"), pe[..n].join("\n")).unwrap();
    let (kg, ke) = (dir.join("gt.kitti"), dir.join("est.kitti"));
    let o = ours(&[
        "ape",
        kg.to_str().unwrap(),
        ke.to_str().unwrap(),
        "--format",
        "kitti",
        "--align",
        "se3",
    ]);
    assert_eq!(o["pairs"], n);
    let r = evo_stats(evo("evo_ape").arg("kitti").arg(&kg).arg(&ke).arg("-a"));
    assert_same(&o, &r, "kitti ape");
}

/// Each TUM pose as a KITTI row (3x4 row-major), for the KITTI round trip.
fn kitti_pairs(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            let (x, y, z, w) = (v[4], v[5], v[6], v[7]);
            let n = (x * x + y * y + z * z + w * w).sqrt();
            let (x, y, z, w) = (x / n, y / n, z / n, w / n);
            let r = [
                [
                    1.0 - 2.0 * (y * y + z * z),
                    2.0 * (x * y - z * w),
                    2.0 * (x * z + y * w),
                ],
                [
                    2.0 * (x * y + z * w),
                    1.0 - 2.0 * (x * x + z * z),
                    2.0 * (y * z - x * w),
                ],
                [
                    2.0 * (x * z - y * w),
                    2.0 * (y * z + x * w),
                    1.0 - 2.0 * (x * x + y * y),
                ],
            ];
            format!(
                "{} {} {} {} {} {} {} {} {} {} {} {}",
                r[0][0],
                r[0][1],
                r[0][2],
                v[1],
                r[1][0],
                r[1][1],
                r[1][2],
                v[2],
                r[2][0],
                r[2][1],
                r[2][2],
                v[3]
            )
        })
        .collect()
}

#[test]
fn damaged_maps_and_bad_input_get_clear_errors() {
    let dir = tmp("damaged");
    let tum = data("tum-fr3-teddy-200");
    let map = dir.join("small.map");
    run_ok(
        airswarm()
            .args(["map", "build", "--tum"])
            .arg(&tum)
            .arg("--camera")
            .arg(tum.join("camera.yaml"))
            .args(["--frames", "20-40:10", "--out"])
            .arg(&map),
    );
    let good = std::fs::read(&map).unwrap();
    let fails_with = |bytes: &[u8], needle: &str| {
        let p = dir.join("bad.map");
        std::fs::write(&p, bytes).unwrap();
        let out = airswarm().args(["map", "info"]).arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle),
            "expected {needle:?}, got: {err}"
        );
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

    // Bad selections and files are refused by name, never a panic.
    let out = airswarm()
        .args(["map", "build", "--tum"])
        .arg(&tum)
        .arg("--camera")
        .arg(tum.join("camera.yaml"))
        .args(["--frames", "9-3", "--out"])
        .arg(dir.join("x.map"))
        .output()
        .unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("backwards"));
    let bad_traj = dir.join("bad.txt");
    std::fs::write(&bad_traj, "0 1 2 3 0 0 0 1\n1 2 three 4 0 0 0 1\n").unwrap();
    let out = airswarm()
        .args(["eval", "ape"])
        .arg(&bad_traj)
        .arg(&bad_traj)
        .output()
        .unwrap();
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("line 2"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The simulated camera flies a full circle in the room of photographs: a moving sequence with
/// true poses, mapped from every third stereo pair and relocalized on the other camera's frames.
#[test]
fn simulated_circle_relocalizes_all_the_way_round() {
    let dir = tmp("sim");
    let seq = dir.join("seq");
    run_ok(
        airswarm()
            .args(["video", "stereo", "--out"])
            .arg(&seq)
            .args(["--frames", "60", "--size", "640x480"]),
    );
    let gt = seq.join("groundtruth_tum.txt");
    let map = dir.join("sim.map");
    run_ok(
        airswarm()
            .args(["map", "build", "--euroc"])
            .arg(&seq)
            .arg("--gt")
            .arg(&gt)
            .args(["--frames", "0-59:3", "--out"])
            .arg(&map),
    );
    let s = eval_reloc(
        &map,
        &[
            "--euroc",
            seq.to_str().unwrap(),
            "--cam",
            "cam1",
            "--gt",
            gt.to_str().unwrap(),
            "--exclude-map-frames",
        ],
        &dir.join("reloc"),
    );
    assert_eq!(s["frames"], 40);
    assert!(s["success_rate"].as_f64().unwrap() >= 0.95, "{s}");
    let ape = s["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.01, "APE RMSE {ape} m: {s}");
}

/// `--sequential`: tracking waits for the mapper after each keyframe, so a test scores what the
/// SLAM computes from its input, not how its two threads interleaved on a busy machine (on a
/// loaded CI host, with local BA taking 86 s, the TUM APE went from 0.6 to 2.4 cm).
fn slam(args: &[&str], dir: &Path, tag: &str) -> Value {
    let mut c = airswarm();
    c.arg("slam")
        .arg("--sequential")
        .args(args)
        .arg("--out")
        .arg(dir.join(format!("{tag}.map")))
        .arg("--trajectory")
        .arg(dir.join(format!("{tag}.tum")))
        .arg("--keyframes")
        .arg(dir.join(format!("{tag}-kf.tum")))
        .arg("--json");
    let s: Value = serde_json::from_str(&run_ok(&mut c)).unwrap();
    // No keyframe ever waited behind another for the mapper.
    assert_eq!(s["mapper_queue_max"], 1, "{s}");
    s
}

fn tum_args(dir: &Path) -> Vec<String> {
    vec![
        "--tum".into(),
        dir.display().to_string(),
        "--camera".into(),
        data("tum-fr3-teddy-200/camera.yaml").display().to_string(),
    ]
}

/// The SLAM maps the moving TUM sequence from the camera alone: every frame with depth is
/// tracked, the trajectory is within 1.5 cm of the motion capture (SE(3)-aligned, as evo
/// computes it), and the map it writes relocalizes the frames it was not built from.
#[test]
fn slam_maps_the_tum_sequence_and_its_map_relocalizes() {
    let dir = tmp("slam-tum");
    let tum = data("tum-fr3-teddy-200");
    let args = tum_args(&tum);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    // Frames 5-199: the first five precede the motion capture. The same run's map then
    // relocalizes every frame that is not one of its keyframes (0-4 included).
    let mut args5 = args.clone();
    args5.extend(["--frames", "5-199"]);
    let s = slam(&args5, &dir, "map5");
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
    let ape = s["score"]["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.015, "APE {ape} m: {s}");
    // evo, the peer, scores the written trajectory the same way.
    let gt = tum.join("groundtruth.txt");
    let est = dir.join("map5.tum");
    let e = evo_stats(evo("evo_ape").arg("tum").arg(&gt).arg(&est).arg("-a"));
    assert!(
        (e["rmse"] - ape).abs() < 1e-4,
        "evo {} against ours {ape}",
        e["rmse"]
    );
    let o = ours(&[
        "ape",
        gt.to_str().unwrap(),
        est.to_str().unwrap(),
        "--align",
        "se3",
    ]);
    assert_same(&o, &e, "slam trajectory");

    // The lab's frame, as `map align` makes it from surveyed points: here each keyframe's
    // camera position and where the motion capture saw it. The relocalized poses are then
    // scored with no alignment at all.
    let gt_poses = std::fs::read_to_string(&gt).unwrap();
    let gt_rows: Vec<Vec<f64>> = gt_poses
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    let mut points = String::new();
    for (k, line) in std::fs::read_to_string(dir.join("map5-kf.tum"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .enumerate()
    {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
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
    run_ok(
        airswarm()
            .args(["map", "align"])
            .arg(dir.join("map5.map"))
            .arg("--points")
            .arg(dir.join("points.txt"))
            .arg("--out")
            .arg(dir.join("lab.map")),
    );
    let mut query = args.clone();
    query.extend(["--frames", "0-199", "--exclude-map-frames"]);
    let r = eval_reloc(&dir.join("lab.map"), &query, &dir.join("reloc"));
    // Keyframe culling leaves about 86 of 195 frames in the map (114 queries; 150 without it).
    assert!(r["frames"].as_u64().unwrap() >= 100, "{r}");
    assert!(r["success_rate"].as_f64().unwrap() >= 0.99, "{r}");
    let ape = r["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.015, "relocalization APE {ape} m: {r}");
}

/// A simulated stereo circle round the room must come back to where it started and close
/// its loop.
#[test]
fn slam_closes_the_loop_of_a_simulated_stereo_circle() {
    let dir = tmp("slam-sim");
    let seq = dir.join("seq");
    run_ok(
        airswarm()
            .args(["video", "stereo", "--out"])
            .arg(&seq)
            .args(["--frames", "160", "--size", "848x480"]),
    );
    let s = slam(&["--euroc", seq.to_str().unwrap()], &dir, "circle");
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
    // The sweep's simulated IMU (video stereo writes imu0) gives up, within a degree of the
    // level cameras'.
    assert!(s["up"].as_str().unwrap().starts_with("gravity"), "{s}");
    // With no ground truth, the map stands on the room's floor: the rig flew level at 1.2 m.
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

fn blank_png(path: &Path, width: u32, height: u32) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().unwrap();
    w.write_image_data(&vec![128u8; (width * height) as usize])
        .unwrap();
}

/// A TUM folder of frames `keep` of the real sequence, with blank colour images at `blank`.
fn damaged_tum(dir: &Path, keep: impl Fn(usize) -> bool, blank: &[usize]) -> PathBuf {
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
    out
}

/// Frames removed and a few blank ones (frames 5-70, every tenth gone, 40-42 blank): the blank
/// frames are counted and not tracked, the system finds its map again afterwards and finishes.
#[test]
fn slam_survives_a_damaged_sequence_and_says_when_it_cannot_start() {
    let dir = tmp("slam-damaged");
    let tum = damaged_tum(
        &dir,
        |i| (5..=70).contains(&i) && i % 10 != 3,
        &[40, 41, 42],
    );
    let args = tum_args(&tum);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut c = airswarm();
    c.arg("slam").args(&args).args([
        "--out",
        dir.join("d.map").to_str().unwrap(),
        "--trajectory",
        dir.join("d.tum").to_str().unwrap(),
        "--json",
    ]);
    let out = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["blank"], 3, "{s}");
    for f in [40, 41, 42] {
        assert!(
            stderr.contains(&format!("frame {f}: blank picture")),
            "{stderr}"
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
    let ape = s["score"]["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.03, "APE {ape} m: {s}");
    assert!(dir.join("d.map").is_file());

    // Nothing but blank pictures: no map, and the reason.
    let blank = tmp("slam-blank");
    let tum = damaged_tum(&blank, |i| (5..10).contains(&i), &[5, 6, 7, 8, 9]);
    let args = tum_args(&tum);
    let mut c = airswarm();
    c.arg("slam").args(&args).args([
        "--out",
        blank.join("b.map").to_str().unwrap(),
        "--trajectory",
        blank.join("b.tum").to_str().unwrap(),
    ]);
    let out = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("never initialized"), "{stderr}");
    assert!(!blank.join("b.map").exists(), "a map was written");
}

/// A TUM pose line's `[t, x, y, z, qx, qy, qz, qw]`.
fn tum_rows(text: &str) -> Vec<[f64; 8]> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|s| s.parse().unwrap()).collect();
            v.try_into().unwrap()
        })
        .collect()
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
    let dir = tmp("slam-gravity");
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
    let args = tum_args(&tum);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();

    std::fs::write(tum.join("accelerometer.txt"), readings(-1.0)).unwrap();
    let s = slam(&args, &dir, "gravity");
    let up = s["up"].as_str().unwrap();
    assert!(up.starts_with("gravity ("), "{s}");
    let est = tum_rows(&std::fs::read_to_string(dir.join("gravity.tum")).unwrap());
    let tilt = mean_tilt_deg(&gt, &est);
    assert!(
        tilt < 1.5,
        "the map's vertical is {tilt:.2} deg off the lab's: {s}"
    );

    std::fs::write(tum.join("accelerometer.txt"), readings(1.0)).unwrap();
    let s = slam(&args, &dir, "flipped");
    let up = s["up"].as_str().unwrap();
    assert!(!up.starts_with("gravity"), "{s}");
    assert!(up.contains("accelerometer not used"), "{s}");
    // The floor plane stood it up instead (a looser vertical, but not on its head).
    let est = tum_rows(&std::fs::read_to_string(dir.join("flipped.tum")).unwrap());
    let tilt = mean_tilt_deg(&gt, &est);
    assert!(tilt < 30.0, "{tilt:.2} deg: {s}");
}
