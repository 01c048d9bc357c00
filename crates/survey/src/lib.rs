//! A prior map surveyed from a recorded sequence at its recorded poses: every selected EuRoC
//! stereo pair or TUM RGB-D frame becomes a keyframe placed where the motion capture saw the
//! camera (`airswarm map build`). Frames without a right image, a depth image or a ground-truth
//! pose are counted as skipped, never guessed.
//!
//! It joins [`dataset`] (the folders) and [`map::build`] (the keyframes); it knows neither the
//! terminal (progress goes to a callback) nor drones. Mapping from the camera alone, without
//! motion capture, is a SLAM's job, not this crate's.

use camera::Camera;
use dataset::{FrameSpec, GrayImage};
use map::build::{BuildError, BuildOptions, KeyframeReport, MapBuilder, StereoRig};
use map::vocabulary::Vocabulary;
use map::Map;
use std::path::PathBuf;
use vision::Gray;

#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    #[error(transparent)]
    Dataset(#[from] dataset::DatasetError),
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("{0}")]
    NoGroundTruth(String),
}

/// A recorded sequence with the poses to place its frames at.
#[derive(Debug, Clone)]
pub enum Sequence {
    /// A EuRoC MAV folder (the one holding `mav0`) and the body's ground truth (TUM text or
    /// EuRoC csv).
    Euroc { dir: PathBuf, ground_truth: PathBuf },
    /// A TUM RGB-D folder (its own `groundtruth.txt`) and the camera's calibration (ROS
    /// camera_info YAML).
    Tum { dir: PathBuf, camera: PathBuf },
}

/// The frames skipped, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Skipped {
    /// EuRoC: no right image with the left one's stamp; TUM: no depth image.
    pub no_second_image: usize,
    /// No ground-truth pose within the gap allowed (TUM's first frames precede its ground truth).
    pub no_pose: usize,
}

/// The surveyed map and what went into it.
pub struct Survey {
    pub map: Map,
    /// Frames selected.
    pub frames: usize,
    pub skipped: Skipped,
}

/// Surveys `sequence`'s `frames` into a map; `progress` hears each frame (done, of, and what
/// its keyframe added). With `vocabulary`, the map reuses it instead of training its own.
pub fn survey(
    sequence: &Sequence,
    frames: &FrameSpec,
    options: BuildOptions,
    vocabulary: Option<Vocabulary>,
    progress: &mut dyn FnMut(usize, usize, &KeyframeReport),
) -> Result<Survey, SurveyError> {
    match sequence {
        Sequence::Euroc { dir, ground_truth } => {
            let gt = dataset::read_ground_truth(ground_truth)?;
            let left = dataset::euroc_camera(dir, "cam0")?;
            let right = dataset::euroc_camera(dir, "cam1")?;
            let rig = StereoRig {
                left: left.camera.clone(),
                right: right.camera.clone(),
                body_from_left: left.body_from_camera,
                body_from_right: right.body_from_camera,
            };
            let chosen = frames.select(&left.frames);
            let source = format!("EuRoC stereo {} frames {:?}", dir.display(), chosen.len());
            let mut builder = MapBuilder::new(options, &source)?;
            let mut skipped = Skipped::default();
            for (done, f) in chosen.iter().enumerate() {
                let Some(r) = right
                    .frames
                    .iter()
                    .find(|r| (r.stamp_s - f.stamp_s).abs() < 1e-4)
                else {
                    skipped.no_second_image += 1;
                    continue;
                };
                let Some(world_from_body) = dataset::pose_at(&gt, f.stamp_s, 0.03) else {
                    skipped.no_pose += 1;
                    continue;
                };
                let (li, ri) = (dataset::read_gray(&f.path)?, dataset::read_gray(&r.path)?);
                let rep = builder.add_stereo(
                    &rig,
                    f.stamp_s,
                    f.index as u32,
                    gray(&li),
                    gray(&ri),
                    &world_from_body,
                )?;
                progress(done + 1, chosen.len(), &rep);
            }
            Ok(Survey {
                map: builder.finish(vocabulary)?,
                frames: chosen.len(),
                skipped,
            })
        }
        Sequence::Tum { dir, camera } => {
            let camera = Camera::load(camera)?;
            let tum = dataset::tum_sequence(dir)?;
            let gt = tum.ground_truth.as_ref().ok_or_else(|| {
                SurveyError::NoGroundTruth(format!(
                    "{}: the TUM folder has no groundtruth.txt",
                    dir.display()
                ))
            })?;
            let mut builder = MapBuilder::new(options, &format!("TUM RGB-D {}", dir.display()))?;
            let chosen: Vec<usize> = (0..tum.rgb.len())
                .filter(|&i| frames.contains(tum.rgb[i].index))
                .collect();
            let mut skipped = Skipped::default();
            for (done, &i) in chosen.iter().enumerate() {
                let f = &tum.rgb[i];
                let Some(d) = &tum.depth[i] else {
                    skipped.no_second_image += 1;
                    continue;
                };
                let Some(pose) = dataset::pose_at(gt, f.stamp_s, 0.02) else {
                    skipped.no_pose += 1;
                    continue;
                };
                let image = dataset::read_gray(&f.path)?;
                let depth = dataset::read_depth(&d.path)?;
                let rep = builder.add_rgbd(
                    &camera,
                    f.stamp_s,
                    f.index as u32,
                    gray(&image),
                    &depth.data,
                    5000.0,
                    &pose,
                )?;
                progress(done + 1, chosen.len(), &rep);
            }
            Ok(Survey {
                map: builder.finish(vocabulary)?,
                frames: chosen.len(),
                skipped,
            })
        }
    }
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
    use std::path::Path;

    fn tum() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/tum-fr3-teddy-200")
    }

    #[test]
    fn every_keyframe_sits_at_its_ground_truth_pose() {
        let seq = Sequence::Tum {
            dir: tum(),
            camera: tum().join("camera.yaml"),
        };
        let frames: FrameSpec = "0-40:20".parse().unwrap();
        let mut heard = Vec::new();
        let s = survey(
            &seq,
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
        let seq = Sequence::Euroc {
            dir: PathBuf::from("/nonexistent/euroc"),
            ground_truth: tum().join("groundtruth.txt"),
        };
        let e = match survey(
            &seq,
            &FrameSpec::all(),
            BuildOptions::default(),
            None,
            &mut |_, _, _| {},
        ) {
            Err(e) => e,
            Ok(_) => panic!("a survey of a missing folder succeeded"),
        };
        assert!(matches!(e, SurveyError::Dataset(_)), "{e:?}");
        assert!(e.to_string().contains("/nonexistent/euroc"), "{e}");
    }
}
