//! Where tests and benchmarks find the real recordings they read: the `shared/data` folder next
//! to the checkout (`../shared/data` from the project root, as CI lays it out), or the folder
//! `AIRSWARM_SHARED_DATA` names. A missing recording fails the test with a message naming the
//! folder looked in and where that dataset is published, so a user who cloned the project
//! without the data knows what to fetch. It knows nothing of what the files hold.
#![warn(missing_docs)]

use std::path::PathBuf;

/// Each shared folder and where it was published.
const ORIGINS: [(&str, &str); 7] = [
    (
        "euroc-v1-01-micro",
        "EuRoC MAV V1_01_easy, its first 95 stereo pairs: MIT-SPARK/Kimera-VIO tests/data/MicroEurocDataset (github.com/MIT-SPARK/Kimera-VIO), ground truth from rpng/open_vins ov_data/euroc_mav",
    ),
    (
        "tum-fr3-teddy-200",
        "TUM RGB-D freiburg3_teddy, its first 200 frames (cvg.cit.tum.de/data/datasets/rgbd-dataset)",
    ),
    (
        "tello-video",
        "a real Tello's H.264 stream: DevconX/Tello-Python on GitHub",
    ),
    (
        "tello-state",
        "a real Tello flight's state strings and commands: xg590/Tello-Python on GitHub (Tello_flight_log_20201018_052457.db)",
    ),
    (
        "tello-telemetry",
        "two real Tello flights' sticks and telemetry: pgminin/tello-vision-telemetry-lab data/ on GitHub",
    ),
    (
        "tello-optitrack-line",
        "a real Tello flight with its OptiTrack take: Yacynte/Monocular-Visual-Odometry data/Tello_dataset/line on GitHub",
    ),
    (
        "trajectories",
        "trajectories with evo's reference values: MichaelGrupp/evo test/data on GitHub",
    ),
];

/// The shared data folder: `AIRSWARM_SHARED_DATA` if set, else `shared/data` beside the
/// checkout.
pub fn root() -> PathBuf {
    match std::env::var_os("AIRSWARM_SHARED_DATA") {
        Some(p) => PathBuf::from(p),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    }
}

/// The shared recording at `rel` (e.g. `euroc-v1-01-micro` or `tello-video/test.h264`).
///
/// # Panics
/// When it is missing, with the folder looked in and where the dataset is published: a test
/// that reads real data must not pass, or fail obscurely, without it.
pub fn shared(rel: &str) -> PathBuf {
    let path = root().join(rel);
    if path.exists() {
        return path;
    }
    let top = rel.split('/').next().unwrap_or(rel);
    let origin = ORIGINS
        .iter()
        .find(|(name, _)| *name == top)
        .map_or("see shared/data/README.md", |(_, o)| o);
    panic!(
        "test data missing: {} does not exist. The tests read real recordings from {} \
         (set AIRSWARM_SHARED_DATA to another folder). `{top}` is {origin}.",
        path.display(),
        root().display()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_recording_names_its_folder_and_origin() {
        let err = std::panic::catch_unwind(|| shared("tum-fr3-teddy-200/no-such-file"))
            .expect_err("a missing file must panic");
        let text = err.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(text.contains("no-such-file"), "{text}");
        assert!(text.contains("TUM RGB-D"), "{text}");
    }

    #[test]
    fn every_origin_names_a_folder_of_the_readme() {
        let readme = std::fs::read_to_string(shared("README.md")).unwrap_or_default();
        for (name, _) in ORIGINS {
            assert!(readme.contains(&format!("`{name}/`")), "{name}");
        }
    }
}
