//! APE/RPE on the trajectories of evo's own test data, against the values evo 1.38.1 printed for
//! them (../shared/data/trajectories/README): they must agree to 1e-5.

use airswarm_eval::trajectory::{
    ape, rpe, Alignment, Evaluation, Format, Options, Relation, Trajectory,
};

fn load(name: &str) -> Trajectory {
    let path = testdata::shared("trajectories").join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Trajectory::parse(&text, Format::Tum).unwrap()
}

fn check(
    got: &Evaluation,
    pairs: usize,
    scale: Option<f64>,
    rmse: f64,
    mean: f64,
    median: f64,
    max: f64,
) {
    assert_eq!(got.pairs, pairs);
    let s = &got.statistics;
    for (name, ours, evo) in [
        ("rmse", s.rmse, rmse),
        ("mean", s.mean, mean),
        ("median", s.median, median),
        ("max", s.max, max),
    ] {
        assert!(
            (ours - evo).abs() < 1e-5,
            "{name}: ours {ours:.7}, evo {evo:.6}"
        );
    }
    if let Some(scale) = scale {
        assert!(
            (got.scale - scale).abs() < 1e-5,
            "scale: ours {:.7}, evo {scale:.6}",
            got.scale
        );
    }
}

#[test]
fn fr1_xyz_rgbdslam_matches_evo() {
    let (gt, est) = (
        load("freiburg1_xyz-groundtruth.txt"),
        load("freiburg1_xyz-rgbdslam.txt"),
    );
    let o = Options::default();
    check(
        &ape(&gt, &est, &o).unwrap(),
        785,
        None,
        0.020079,
        0.018063,
        0.016518,
        0.043289,
    );
    let se3 = Options {
        alignment: Alignment::Se3,
        ..o
    };
    check(
        &ape(&gt, &est, &se3).unwrap(),
        785,
        None,
        0.013470,
        0.012024,
        0.011183,
        0.034760,
    );
    let r = rpe(
        &gt,
        &est,
        &Options {
            relation: Relation::Trans,
            delta_frames: 1,
            ..o
        },
    )
    .unwrap();
    check(&r, 784, None, 0.005764, 0.004816, 0.004139, 0.020866);
}

#[test]
fn monocular_keyframes_with_sim3_match_evo() {
    let (gt, est) = (
        load("freiburg1_xyz-groundtruth.txt"),
        load("freiburg1_xyz-ORB_kf_mono.txt"),
    );
    let e = ape(
        &gt,
        &est,
        &Options {
            alignment: Alignment::Sim3,
            ..Options::default()
        },
    )
    .unwrap();
    check(
        &e,
        32,
        Some(1.105622),
        0.009755,
        0.008219,
        0.007909,
        0.027924,
    );
}

#[test]
fn fr2_desk_orbslam_matches_evo() {
    let (gt, est) = (load("fr2_desk_groundtruth.txt"), load("fr2_desk_ORB.txt"));
    let e = ape(
        &gt,
        &est,
        &Options {
            alignment: Alignment::Se3,
            ..Options::default()
        },
    )
    .unwrap();
    check(&e, 2174, None, 0.008119, 0.007492, 0.007415, 0.024300);
}
