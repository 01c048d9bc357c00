//! The prior map drones localize against: keyframes (pose, camera, keypoints, descriptors, their
//! landmarks and bag-of-words vectors), 3D landmarks with their observations, the vocabulary and
//! the inverted index; the versioned file that holds them ([`mod@file`], documented in
//! docs/map-format.md); and building one from images at known poses ([`build`]: stereo pairs or
//! RGB-D frames).
//!
//! It knows features and geometry, not datasets, video links or drones.

#![warn(missing_docs)]

pub mod build;
pub mod file;
pub mod vocabulary;

use geometry::rigid::Pose3;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use vision::{Descriptor, Keypoint, Pinhole};
use vocabulary::{BowVector, Vocabulary};

/// Marks a keypoint that observes no landmark.
pub const NO_LANDMARK: u32 = u32::MAX;

/// A pose as stored: translation (m) and unit quaternion (w, x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StoredPose {
    /// Translation x, y, z (metres).
    pub translation_m: [f64; 3],
    /// Rotation as a quaternion w, x, y, z (unit when written; normalised when read).
    pub rotation_wxyz: [f64; 4],
}

impl From<&Pose3> for StoredPose {
    fn from(p: &Pose3) -> StoredPose {
        let t = p.translation_m;
        StoredPose {
            translation_m: [t.x, t.y, t.z],
            rotation_wxyz: p.quaternion_wxyz(),
        }
    }
}

impl StoredPose {
    /// The pose; `None` for a zero or non-finite quaternion or a non-finite translation.
    pub fn pose(&self) -> Option<Pose3> {
        let [w, x, y, z] = self.rotation_wxyz;
        let [tx, ty, tz] = self.translation_m;
        Pose3::from_quaternion(Vector3::new(tx, ty, tz), w, x, y, z)
    }
}

/// A calibrated camera as stored: pinhole plus plumb_bob distortion of the raw image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels.
    pub fy: f64,
    /// Principal point's column, pixels.
    pub cx: f64,
    /// Principal point's row, pixels.
    pub cy: f64,
    /// plumb_bob coefficients k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
}

impl From<&camera::Camera> for Intrinsics {
    fn from(c: &camera::Camera) -> Intrinsics {
        Intrinsics {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            distortion: c.distortion,
        }
    }
}

impl Intrinsics {
    /// As a [`camera::Camera`] (with an empty name), to undistort with.
    pub fn camera(&self) -> camera::Camera {
        camera::Camera {
            name: String::new(),
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: self.distortion,
        }
    }

    /// The pinhole part, for undistorted pixels.
    pub fn pinhole(&self) -> Pinhole {
        Pinhole {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }
}

/// One image of the map: its pose, camera and features, with the landmark each feature sees.
/// The per-keypoint vectors all have the same length and order.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Keyframe {
    /// Stamp of the image it was made from (seconds) and its index in that sequence.
    pub stamp_s: f64,
    /// Index of that image in its sequence.
    pub source_index: u32,
    /// `T_world_camera`.
    pub world_from_camera: StoredPose,
    /// The camera that took the image (raw, distorted pixels).
    pub camera: Intrinsics,
    /// ORB keypoints, in the raw image's pixels.
    pub keypoints: Vec<Keypoint>,
    /// Keypoints in undistorted (ideal pinhole) pixels, same order.
    pub undistorted_px: Vec<[f32; 2]>,
    /// Each keypoint's ORB descriptor.
    pub descriptors: Vec<Descriptor>,
    /// The landmark each keypoint observes, or [`NO_LANDMARK`].
    pub landmarks: Vec<u32>,
    /// TF-IDF bag-of-words vector of the descriptors, sorted by word, L1-normalised.
    pub bow: BowVector,
    /// Each keypoint's vocabulary node at [`Map::node_depth`] (the direct index).
    pub nodes: Vec<u32>,
    /// Each keypoint's depth along the optical axis as measured when the keyframe was made (a
    /// stereo match or the depth image; metres), NaN where none: what holds a map's scale when
    /// it is adjusted again (`map merge`, `map optimize`).
    pub depth_m: Vec<f32>,
    /// The baseline whose pixel noise those depths carry: the stereo rig's, or a depth camera's
    /// virtual one ([`RGBD_VIRTUAL_BASELINE_M`]); 0 when there are none.
    pub depth_baseline_m: f32,
}

/// A depth camera's depth error modelled as a stereo rig's of this baseline (ORB-SLAM's
/// `bf / fx` for the Kinect).
pub const RGBD_VIRTUAL_BASELINE_M: f64 = 0.075;

/// A 3D point of the scene and the keyframe keypoints that observe it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Landmark {
    /// Position in the world frame (metres).
    pub position_w: [f64; 3],
    /// The observation descriptor closest to all the others.
    pub descriptor: Descriptor,
    /// `(keyframe, keypoint)` pairs.
    pub observations: Vec<(u32, u32)>,
}

impl Landmark {
    /// [`Landmark::position_w`] as a vector.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.position_w[0], self.position_w[1], self.position_w[2])
    }
}

/// Where a map came from, for people reading it later.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct MapInfo {
    /// What it was built from, in words (e.g. `TUM RGB-D <folder>`).
    pub source: String,
    /// The program and version that wrote it.
    pub created_by: String,
    /// How the features were extracted (so queries can match it): ORB's feature count...
    pub orb_features: u32,
    /// ...its pyramid's scale factor...
    pub orb_scale_factor: f32,
    /// ...and its number of pyramid levels.
    pub orb_levels: u8,
}

/// A prior map: keyframes, landmarks, the vocabulary and the inverted index (the payload of a
/// `.map` file; see docs/map-format.md).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Map {
    /// Where the map came from.
    pub info: MapInfo,
    /// The bag-of-words vocabulary the keyframes' vectors and nodes refer to.
    pub vocabulary: Vocabulary,
    /// The vocabulary level whose nodes group features for matching ([`Keyframe::nodes`]).
    pub node_depth: u8,
    /// The keyframes; landmarks and the index refer to them by position.
    pub keyframes: Vec<Keyframe>,
    /// The landmarks; keyframes refer to them by position.
    pub landmarks: Vec<Landmark>,
    /// For each word, the keyframes containing it and its weight there.
    pub inverted_index: Vec<Vec<(u32, f32)>>,
}

impl Map {
    /// Keyframes sharing words with `bow`, best first, with their L1 scores.
    pub fn retrieve(&self, bow: &BowVector, max: usize) -> Vec<(u32, f32)> {
        let mut score = vec![0.0f32; self.keyframes.len()];
        let mut shared = vec![false; self.keyframes.len()];
        for &(w, q) in bow {
            for &(kf, v) in self
                .inverted_index
                .get(w as usize)
                .map(Vec::as_slice)
                .unwrap_or(&[])
            {
                score[kf as usize] += q.abs() + v.abs() - (q - v).abs();
                shared[kf as usize] = true;
            }
        }
        let mut out: Vec<(u32, f32)> = (0..self.keyframes.len())
            .filter(|&i| shared[i])
            .map(|i| (i as u32, score[i] / 2.0))
            .collect();
        out.sort_by(|a, b| b.1.total_cmp(&a.1));
        out.truncate(max);
        out
    }

    /// Moves the map into another frame: `new_from_old` applied to every keyframe pose and
    /// landmark (`map align`).
    pub fn transform(&mut self, new_from_old: &Pose3) {
        for k in &mut self.keyframes {
            if let Some(p) = k.world_from_camera.pose() {
                k.world_from_camera = StoredPose::from(&new_from_old.compose(&p));
            }
        }
        for l in &mut self.landmarks {
            let p = new_from_old.transform_point(l.position());
            l.position_w = [p.x, p.y, p.z];
        }
    }

    /// Scales the map about its origin (a monocular map given its metric scale): every
    /// keyframe's position, landmark and measured depth.
    pub fn scale(&mut self, factor: f64) {
        for k in &mut self.keyframes {
            if let Some(mut p) = k.world_from_camera.pose() {
                p.translation_m *= factor;
                k.world_from_camera = StoredPose::from(&p);
            }
            for d in &mut k.depth_m {
                *d *= factor as f32;
            }
            k.depth_baseline_m *= factor as f32;
        }
        for l in &mut self.landmarks {
            let p = l.position() * factor;
            l.position_w = [p.x, p.y, p.z];
        }
    }

    /// Bytes the map holds in memory per keyframe (its own arrays plus its share of landmarks
    /// and index), for sizing a fleet's shared map.
    pub fn bytes_per_keyframe(&self) -> usize {
        let kf: usize = self
            .keyframes
            .iter()
            .map(|k| {
                k.keypoints.len() * (std::mem::size_of::<Keypoint>() + 8 + 32 + 4 + 4)
                    + k.bow.len() * 8
                    + std::mem::size_of::<Keyframe>()
            })
            .sum();
        let lm: usize = self
            .landmarks
            .iter()
            .map(|l| std::mem::size_of::<Landmark>() + l.observations.len() * 8)
            .sum();
        let inv: usize = self.inverted_index.iter().map(|v| v.len() * 8 + 24).sum();
        (kf + lm + inv) / self.keyframes.len().max(1)
    }

    /// Checks every internal reference, so a damaged or hand-edited file fails on load, not in
    /// the middle of a flight.
    pub fn validate(&self) -> Result<(), String> {
        self.vocabulary.validate()?;
        let (nk, nl) = (self.keyframes.len() as u32, self.landmarks.len() as u32);
        if nk == 0 {
            return Err("the map has no keyframes".into());
        }
        for (i, k) in self.keyframes.iter().enumerate() {
            let n = k.keypoints.len();
            if k.descriptors.len() != n
                || k.landmarks.len() != n
                || k.nodes.len() != n
                || k.undistorted_px.len() != n
                || k.depth_m.len() != n
            {
                return Err(format!(
                    "keyframe {i}: per-keypoint arrays differ in length"
                ));
            }
            if k.landmarks.iter().any(|&l| l != NO_LANDMARK && l >= nl) {
                return Err(format!("keyframe {i} refers to a missing landmark"));
            }
            if !(k.depth_baseline_m.is_finite() && k.depth_baseline_m >= 0.0) {
                return Err(format!("keyframe {i}: invalid depth baseline"));
            }
            if k.world_from_camera.pose().is_none() || !(k.camera.fx > 0.0 && k.camera.fy > 0.0) {
                return Err(format!("keyframe {i}: invalid pose or camera"));
            }
        }
        for (i, l) in self.landmarks.iter().enumerate() {
            if !l.position_w.iter().all(|v| v.is_finite()) {
                return Err(format!("landmark {i}: position is not finite"));
            }
            if l.observations
                .iter()
                .any(|&(k, p)| k >= nk || p as usize >= self.keyframes[k as usize].keypoints.len())
            {
                return Err(format!("landmark {i} refers to a missing observation"));
            }
        }
        if self.inverted_index.len() != self.vocabulary.words() {
            return Err("the inverted index does not match the vocabulary".into());
        }
        if self.inverted_index.iter().flatten().any(|&(k, _)| k >= nk) {
            return Err("the inverted index refers to a missing keyframe".into());
        }
        Ok(())
    }
}
