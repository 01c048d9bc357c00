//! A prior map surveyed from a recorded sequence at its recorded poses: every selected stereo
//! pair or RGB-D frame (EuRoC, TUM, a ROS 2 bag) becomes a keyframe placed where the motion capture saw the
//! camera (`airswarm map build`). Frames without a right image, a depth image or a ground-truth
//! pose are counted as skipped, never guessed.
//!
//! It joins [`recording`] (folders and bags) and [`map::build`] (the keyframes); it knows neither the
//! terminal (progress goes to a callback) nor drones. Mapping from the camera alone, without
//! motion capture, is a SLAM's job, not this crate's.

#![warn(missing_docs)]

use dataset::{FrameSpec, GrayImage};
use eval::trajectory::Trajectory;
use map::build::{BuildError, BuildOptions, KeyframeReport, MapBuilder, StereoRig};
use map::vocabulary::Vocabulary;
use map::Map;
use recording::{Cameras, Item, LoadedSecond, Recording};
use vision::Gray;

/// Why a survey failed.
#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    /// The recording could not be opened or read.
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
    /// Building the map's keyframes failed.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// No ground truth was given and the folder has none of its own.
    #[error("{0}")]
    NoGroundTruth(String),
    /// The recording has one camera, which measures no depth to place landmarks at.
    #[error("{0}")]
    Monocular(String),
}

/// The frames skipped, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Skipped {
    /// No right image with the left one's stamp (stereo), or no depth image (RGB-D).
    pub no_second_image: usize,
    /// No ground-truth pose within the gap allowed (TUM's first frames precede its ground truth).
    pub no_pose: usize,
}

/// The surveyed map and what went into it.
pub struct Survey {
    /// The map built, in the ground truth's world frame.
    pub map: Map,
    /// Frames selected.
    pub frames: usize,
    /// Selected frames left out, and why.
    pub skipped: Skipped,
}

/// Surveys `recording`'s `frames` into a map at the poses of `ground_truth` (the body's, as
/// the recording defines its body; `None`: the folder's own ground truth); `progress` hears
/// each frame (done, of, and what its keyframe added). With `vocabulary`, the map reuses it
/// instead of training its own.
pub fn survey(
    recording: &Recording,
    ground_truth: Option<&Trajectory>,
    frames: &FrameSpec,
    options: BuildOptions,
    vocabulary: Option<Vocabulary>,
    progress: &mut dyn FnMut(usize, usize, &KeyframeReport),
) -> Result<Survey, SurveyError> {
    let own;
    let gt = match ground_truth {
        Some(gt) => gt,
        None => {
            own = recording::folder_ground_truth(recording).ok_or_else(|| {
                SurveyError::NoGroundTruth(format!(
                    "{}: no ground truth to place the frames at (give one)",
                    recording.path().display()
                ))
            })?;
            &own
        }
    };
    let opened = recording::open(recording, frames)?;
    let mut builder = MapBuilder::new(options, &opened.description)?;
    let mut skipped = Skipped::default();
    // Motion capture at 100-200 Hz, or EuRoC's 20 Hz estimate on the pictures' own stamps.
    let max_gap_s = match opened.cameras {
        Cameras::Stereo(_) => 0.03,
        Cameras::Rgbd { .. } => 0.02,
        Cameras::Mono(_) => {
            return Err(SurveyError::Monocular(format!(
                "{}: one camera measures no depth to survey landmarks at (map it with slam)",
                recording.path().display()
            )))
        }
    };
    let of = opened.selected;
    for (done, item) in opened.read().enumerate() {
        let f = match item? {
            Item::Frame(f) => f,
            Item::Skipped { .. } => {
                skipped.no_second_image += 1;
                continue;
            }
        };
        let Some(world_from_body) = dataset::pose_at(gt, f.stamp_s, max_gap_s) else {
            skipped.no_pose += 1;
            continue;
        };
        let rep = match (&opened.cameras, &f.second) {
            (Cameras::Stereo(rig), LoadedSecond::Right(right)) => builder.add_stereo(
                &StereoRig {
                    left: rig.left.clone(),
                    right: rig.right.clone(),
                    body_from_left: rig.body_from_left,
                    body_from_right: rig.body_from_right,
                },
                f.stamp_s,
                f.index as u32,
                gray(&f.image),
                gray(right),
                &world_from_body,
            )?,
            (
                Cameras::Rgbd {
                    camera,
                    depth_per_m,
                },
                LoadedSecond::Depth(depth),
            ) => builder.add_rgbd(
                camera,
                f.stamp_s,
                f.index as u32,
                gray(&f.image),
                &depth.data,
                *depth_per_m,
                &world_from_body.compose(&opened.body_from_camera),
            )?,
            _ => continue,
        };
        progress(done + 1, of, &rep);
    }
    Ok(Survey {
        map: builder.finish(vocabulary)?,
        frames: of,
        skipped,
    })
}

/// A dataset image as the feature extractor reads it.
pub fn gray(img: &GrayImage) -> Gray<'_> {
    Gray {
        width: img.width,
        height: img.height,
        data: &img.data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    fn tum() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/tum-fr3-teddy-200")
    }

    #[test]
    fn every_keyframe_sits_at_its_ground_truth_pose() {
        let seq = Recording::Tum {
            dir: tum(),
            camera: tum().join("camera.yaml"),
        };
        let frames: FrameSpec = "0-40:20".parse().unwrap();
        let mut heard = Vec::new();
        let s = survey(
            &seq,
            None,
            &frames,
            BuildOptions::default(),
            None,
            &mut |done, of, rep| heard.push((done, of, rep.points)),
        )
        .unwrap();
        assert_eq!(s.frames, 3);
        assert_eq!(
            s.map.keyframes.len() + s.skipped.no_pose + s.skipped.no_second_image,
            3
        );
        assert!(!s.map.keyframes.is_empty() && s.map.landmarks.len() > 100);
        assert!(
            heard.iter().all(|&(_, of, points)| of == 3 && points > 100),
            "{heard:?}"
        );
        let gt = dataset::tum_sequence(&tum()).unwrap().ground_truth.unwrap();
        for kf in &s.map.keyframes {
            let want = dataset::pose_at(&gt, kf.stamp_s, 0.02).unwrap();
            let got = kf.world_from_camera.pose().unwrap();
            assert!(
                (got.translation_m - want.translation_m).norm() < 1e-6,
                "keyframe {}",
                kf.source_index
            );
        }
    }

    #[test]
    fn a_missing_folder_is_a_clear_error() {
        let seq = Recording::Euroc {
            dir: PathBuf::from("/nonexistent/euroc"),
        };
        let gt = dataset::read_ground_truth(&tum().join("groundtruth.txt")).unwrap();
        let e = match survey(
            &seq,
            Some(&gt),
            &FrameSpec::all(),
            BuildOptions::default(),
            None,
            &mut |_, _, _| {},
        ) {
            Err(e) => e,
            Ok(_) => panic!("a survey of a missing folder succeeded"),
        };
        assert!(matches!(e, SurveyError::Recording(_)), "{e:?}");
        assert!(e.to_string().contains("/nonexistent/euroc"), "{e}");
    }
}
