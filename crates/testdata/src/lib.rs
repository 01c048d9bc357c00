//! What the tests of every crate share: where they find the real recordings they read (the
//! `shared/data` folder next to the checkout, `../shared/data` from the project root as CI lays
//! it out, or the folder `AIRSWARM_SHARED_DATA` names), a scratch folder per test, and the
//! peers' Python (`scripts/test` installs DJITelloPy, evo, rosbags, Olympe into `.venv`) with
//! evo's tools. A missing recording fails the test with a message naming the folder looked in
//! and where that dataset is published, so a user who cloned the project without the data knows
//! what to fetch. It knows nothing of what the files hold.
#![warn(missing_docs)]

use std::path::PathBuf;
use std::process::Command;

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

/// The project's root folder (the workspace's).
pub fn project_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A fresh folder for a test's files under `target/test-artifacts/scratch/TAG` (not the system's
/// temporary folder): `tag` is unique per test, and a run replaces what the last run left, so
/// the files of a failed test stay to look at until it runs again.
pub fn scratch(tag: &str) -> PathBuf {
    let dir = project_root()
        .join("target/test-artifacts/scratch")
        .join(tag);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating a scratch folder");
    dir
}

/// The Python the peers are installed in: `AIRSWARM_PEER_PYTHON`, else the project's `.venv`.
///
/// # Panics
/// When it is missing, saying how to install it.
pub fn peer_python() -> PathBuf {
    let py = std::env::var_os("AIRSWARM_PEER_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| project_root().join(".venv/bin/python"));
    assert!(
        py.exists(),
        "{} not found: run scripts/test (it installs the peers into .venv) or set AIRSWARM_PEER_PYTHON",
        py.display()
    );
    py
}

/// One of evo's tools (`evo_ape`, `evo_rpe`) beside the peers' Python, with a private `HOME`
/// (evo keeps its settings there) and a plotting backend that needs no display.
pub fn evo(tool: &str) -> Command {
    let bin = peer_python()
        .parent()
        .map(|p| p.join(tool))
        .unwrap_or_default();
    assert!(
        bin.exists(),
        "{} not found: run scripts/test (it installs evo into .venv)",
        bin.display()
    );
    let mut c = Command::new(bin);
    let home = project_root().join("target/test-artifacts/evo-home");
    std::fs::create_dir_all(&home).expect("creating evo's home");
    c.env("HOME", home).env("MPLBACKEND", "Agg");
    c
}

/// Runs an evo tool and returns the statistics it prints (`name<TAB>value` lines).
///
/// # Panics
/// When evo fails, with what it printed.
pub fn evo_stats(cmd: &mut Command) -> std::collections::HashMap<String, f64> {
    let out = cmd.output().expect("running evo");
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
