//! APE and RPE checked against evo itself (from PyPI, in .venv), the peer, on evo's own test
//! trajectories through every alignment and relation, and a KITTI conversion.

use airswarm_eval::trajectory::{compare_files, Alignment, FileComparison, Format, Relation};
use serde_json::Value;
use std::path::Path;
use testdata::{evo, evo_stats};

/// `c` compared by us, as the JSON `airswarm eval --json` prints.
fn ours(c: &FileComparison) -> Value {
    let (found, _) = compare_files(c).expect("comparing");
    serde_json::to_value(found).unwrap()
}

fn assert_same(ours: &Value, evo: &std::collections::HashMap<String, f64>, what: &str) {
    for k in ["rmse", "mean", "median", "std", "min", "max"] {
        let (a, b) = (ours[k].as_f64().unwrap(), evo[k]);
        assert!((a - b).abs() < 1e-5, "{what}: {k} ours {a:.7}, evo {b:.6}");
    }
}

#[test]
fn eval_matches_evo_in_every_mode() {
    let traj = testdata::shared("trajectories");
    let gt = traj.join("freiburg1_xyz-groundtruth.txt");
    let est = traj.join("freiburg1_xyz-rgbdslam.txt");
    let mono = traj.join("freiburg1_xyz-ORB_kf_mono.txt");
    let cases: Vec<(&Path, Alignment, Relation, Vec<&str>)> = vec![
        (&est, Alignment::None, Relation::Trans, vec![]),
        (&est, Alignment::Se3, Relation::Trans, vec!["-a"]),
        (&mono, Alignment::Sim3, Relation::Trans, vec!["-as"]),
        (&est, Alignment::None, Relation::Rot, vec!["-r", "rot_part"]),
        (
            &est,
            Alignment::Se3,
            Relation::Full,
            vec!["-r", "full", "-a"],
        ),
    ];
    for (e, alignment, relation, flags) in cases {
        let mut c = FileComparison::ape(&gt, e);
        c.options.alignment = alignment;
        c.options.relation = relation;
        let o = ours(&c);
        let r = evo_stats(evo("evo_ape").arg("tum").arg(&gt).arg(e).args(&flags));
        assert_same(&o, &r, &format!("{alignment:?} {relation:?}"));
    }
    for (delta, relation, flag) in [
        (1, Relation::Trans, "trans_part"),
        (10, Relation::Rot, "rot_part"),
        (5, Relation::Full, "full"),
    ] {
        let mut c = FileComparison::ape(&gt, &est);
        c.relative = true;
        c.options.delta_frames = delta;
        c.options.relation = relation;
        let o = ours(&c);
        let r = evo_stats(evo("evo_rpe").arg("tum").arg(&gt).arg(&est).args([
            "-d",
            &delta.to_string(),
            "-u",
            "f",
            "-r",
            flag,
        ]));
        assert_same(&o, &r, &format!("rpe delta {delta} {relation:?}"));
    }

    // KITTI: the associated pairs written as 3x4 rows, read back by both.
    let dir = testdata::scratch("eval-kitti");
    let text_gt = std::fs::read_to_string(&gt).unwrap();
    let text_est = std::fs::read_to_string(&est).unwrap();
    let (pg, pe) = (kitti_pairs(&text_gt), kitti_pairs(&text_est));
    let n = pg.len().min(pe.len()).min(300);
    let (kg, ke) = (dir.join("gt.kitti"), dir.join("est.kitti"));
    std::fs::write(&kg, pg[..n].join("\n")).unwrap();
    std::fs::write(&ke, pe[..n].join("\n")).unwrap();
    let mut c = FileComparison::ape(&kg, &ke);
    c.format = Format::Kitti;
    c.options.alignment = Alignment::Se3;
    let o = ours(&c);
    assert_eq!(o["pairs"], n);
    let r = evo_stats(evo("evo_ape").arg("kitti").arg(&kg).arg(&ke).arg("-a"));
    assert_same(&o, &r, "kitti ape");
}

/// A trajectory file with a line that does not parse is refused, naming the line.
#[test]
fn a_broken_trajectory_file_is_refused_by_line() {
    let dir = testdata::scratch("eval-bad");
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, "0 1 2 3 0 0 0 1\n1 2 three 4 0 0 0 1\n").unwrap();
    let err = compare_files(&FileComparison::ape(&bad, &bad)).unwrap_err();
    assert!(err.to_string().contains("line 2"), "{err}");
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
            let row = |i: usize, t: f64| format!("{} {} {} {t}", r[i][0], r[i][1], r[i][2]);
            format!("{} {} {}", row(0, v[1]), row(1, v[2]), row(2, v[3]))
        })
        .collect()
}
