//! Which recording a command reads, as its flags name it: one place that turns a folder, a bag
//! or a Tello's recording, the frames chosen and the ground truth given into what
//! [`recording::open`] opens, for `slam`, `map build` and `reloc eval` alike.

use crate::{bail, Context, MappingError};
use dataset::FrameSpec;
use eval::trajectory::Trajectory;
use std::path::PathBuf;

/// Where a sequence comes from: a EuRoC folder, a TUM RGB-D folder, a Tello's flight or
/// recording, or a ROS 2 bag; with the frames to use and the ground truth to score against.
#[derive(Debug, Clone, Default)]
pub struct RecordedSequence {
    /// A EuRoC MAV folder (the one holding `mav0`).
    pub euroc: Option<PathBuf>,
    /// A TUM RGB-D folder (needs `camera`).
    pub tum: Option<PathBuf>,
    /// A Tello flight folder, or a Tello's recording (MCAP or rosbag2): monocular.
    pub tello: Option<PathBuf>,
    /// A ROS 2 bag (folder, .mcap or .db3).
    pub bag: Option<PathBuf>,
    /// The bag's (or live) topics (default: found).
    pub topics: bag::TopicChoice,
    /// The camera's calibration (camera_info YAML): TUM's, or one replacing a Tello folder's.
    pub camera: Option<PathBuf>,
    /// Ground truth of the body (TUM text or EuRoC csv); for a bag, of its body frame. Only
    /// ever used to score.
    pub gt: Option<PathBuf>,
    /// Frames to use.
    pub frames: FrameSpec,
}

impl RecordedSequence {
    /// The recording these options name.
    pub fn recording(&self) -> Result<recording::Recording, MappingError> {
        if self.chose_topics() && self.bag.is_none() {
            bail!("--left, --right, --rgb, --depth, --imu and --body-frame choose topics of --bag or --ros");
        }
        Ok(match (&self.euroc, &self.tum, &self.tello, &self.bag) {
            (Some(dir), None, None, None) => recording::Recording::Euroc { dir: dir.clone() },
            (None, Some(dir), None, None) => recording::Recording::Tum {
                dir: dir.clone(),
                camera: self
                    .camera
                    .clone()
                    .context("--tum needs --camera FILE (camera_info YAML)")?,
            },
            (None, None, Some(dir), None) => recording::Recording::Tello {
                dir: dir.clone(),
                camera: self.camera.clone(),
            },
            (None, None, None, Some(path)) => recording::Recording::Bag {
                path: path.clone(),
                topics: self.topics.clone(),
            },
            _ => bail!(
                "give one sequence: --euroc DIR, --tum DIR --camera FILE, --tello DIR or --bag PATH"
            ),
        })
    }

    /// The ground truth: the file given, else the folder's own (see
    /// [`recording::folder_ground_truth`]), else none.
    pub fn ground_truth(
        &self,
        recording: &recording::Recording,
    ) -> Result<Option<Trajectory>, MappingError> {
        match &self.gt {
            Some(p) => dataset::read_ground_truth(p)
                .map(Some)
                .with_context(|| format!("reading --gt {}", p.display())),
            None => Ok(recording::folder_ground_truth(recording)),
        }
    }

    /// Whether any topic was chosen (which only a bag or live topics have).
    pub fn chose_topics(&self) -> bool {
        let t = &self.topics;
        t.left.is_some()
            || t.right.is_some()
            || t.rgb.is_some()
            || t.depth.is_some()
            || t.imu.is_some()
            || t.body_frame.is_some()
    }
}
