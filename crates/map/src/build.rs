//! Building a map from images at known poses: stereo pairs (features matched along epipolar lines
//! and triangulated) or colour + registered depth; each keyframe's points are fused with the
//! landmarks of the keyframes before it (projection, radius and descriptor tests), so one surface
//! point seen from many keyframes is one landmark with many observations and an averaged
//! position. Then the vocabulary is fit (or a given one used), every keyframe gets its
//! bag-of-words vector and direct index, and the inverted index is filled.

use crate::vocabulary::Vocabulary;
use crate::{Intrinsics, Keyframe, Landmark, Map, MapInfo, StoredPose, NO_LANDMARK};
use camera::Camera;
use geometry::rigid::{rotation_angle_rad, Pose3};
use nalgebra::{Matrix3, Vector3};
use vision::{
    hamming, level_scale, Descriptor, Features, Gray, Keypoint, Orb, OrbOptions, PixelGrid,
    VisionError,
};

/// Why a map could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// Feature extraction refused an image or the ORB options.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// Bad options or input (no keyframes, a depth image of the wrong size, an inconsistent
    /// result); the message says which.
    #[error("{0}")]
    Invalid(String),
}

/// How a map is built: features, vocabulary, stereo/depth limits and landmark fusion.
#[derive(Debug, Clone, Copy)]
pub struct BuildOptions {
    /// The ORB extractor's settings (recorded in [`MapInfo`] for queries to match).
    pub orb: OrbOptions,
    /// Children per node of a vocabulary trained here (at least 2).
    pub branching: u8,
    /// Levels of a vocabulary trained here (at least 1).
    pub depth: u8,
    /// Depth of the vocabulary node that groups features for matching (the direct index).
    pub node_depth: u8,
    /// Nearest depth along the optical axis a measured point may have (metres).
    pub min_depth_m: f64,
    /// Farthest depth along the optical axis a measured point may have (metres).
    pub max_depth_m: f64,
    /// Largest distance of a right keypoint from the left one's epipolar line (level-0 pixels).
    pub epipolar_px: f64,
    /// Largest reprojection error of a triangulated stereo point in either image (level-0
    /// pixels, scaled by the keypoint's pyramid level).
    pub max_reprojection_px: f64,
    /// Largest Hamming distance of a match.
    pub max_hamming: u32,
    /// Landmarks of this many previous keyframes are candidates for fusion.
    pub fuse_window: usize,
    /// ...that see from nearly the same viewpoint: landmarks are not fused across views whose
    /// ground-truth poses may disagree by their calibration error (a hand-eye offset grows with
    /// the angle between views).
    pub fuse_max_angle_deg: f64,
    /// ...and lie within this distance of the new keyframe's camera (metres).
    pub fuse_max_distance_m: f64,
    /// How far from a landmark's projection a feature may lie to be fused with it (level-0
    /// pixels, scaled by the feature's pyramid level).
    pub fuse_radius_px: f64,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            orb: OrbOptions {
                features: 2000,
                grid: (8, 6),
                ..OrbOptions::default()
            },
            branching: 10,
            depth: 4,
            node_depth: 2,
            min_depth_m: 0.2,
            max_depth_m: 8.0,
            epipolar_px: 1.5,
            max_reprojection_px: 2.0,
            max_hamming: 60,
            fuse_window: 6,
            fuse_max_angle_deg: 10.0,
            fuse_max_distance_m: 0.15,
            fuse_radius_px: 4.0,
        }
    }
}

/// A calibrated stereo pair on a body.
#[derive(Debug, Clone)]
pub struct StereoRig {
    /// The left camera, whose images become the keyframes.
    pub left: Camera,
    /// The right camera.
    pub right: Camera,
    /// `T_body_left`: the left camera's pose on the body.
    pub body_from_left: Pose3,
    /// `T_body_right`: the right camera's pose on the body.
    pub body_from_right: Pose3,
}

/// What one keyframe added.
#[derive(Debug, Clone, Copy, Default)]
pub struct KeyframeReport {
    /// Features extracted.
    pub features: usize,
    /// Features given a 3D point (stereo or depth).
    pub points: usize,
    /// Features that joined an existing landmark.
    pub fused: usize,
    /// Landmarks created from features with a point that joined none.
    pub new_landmarks: usize,
}

/// A feature in ideal (undistorted) pixels, with the camera-frame point that stereo or depth
/// measured for it, if any.
#[derive(Debug, Clone)]
pub struct MeasuredFeature {
    /// The keypoint as detected, in raw (distorted) pixels.
    pub keypoint: Keypoint,
    /// Its undistorted pixel (ideal pinhole).
    pub ideal_px: [f64; 2],
    /// Its undistorted normalized image coordinates (x/z, y/z).
    pub normalized: [f64; 2],
    /// Its ORB descriptor.
    pub descriptor: Descriptor,
    /// The point measured for it in the camera frame (metres), if any.
    pub point_camera: Option<Vector3<f64>>,
}

struct Accumulated {
    sum_w: Vector3<f64>,
    points: u32,
    observations: Vec<(u32, u32)>,
}

/// Builds a map one keyframe at a time ([`MapBuilder::add_stereo`], [`MapBuilder::add_rgbd`]),
/// then [`MapBuilder::finish`].
pub struct MapBuilder {
    options: BuildOptions,
    orb: Orb,
    source: String,
    keyframes: Vec<Keyframe>,
    landmarks: Vec<Accumulated>,
}

/// `features` undistorted through `camera`, none yet with a measured point.
pub fn undistorted(camera: &Camera, features: Features) -> Vec<MeasuredFeature> {
    features
        .keypoints
        .into_iter()
        .zip(features.descriptors)
        .map(|(k, d)| {
            let (x, y) = camera.undistort_point(k.x_px as f64, k.y_px as f64);
            MeasuredFeature {
                keypoint: k,
                ideal_px: [camera.fx * x + camera.cx, camera.fy * y + camera.cy],
                normalized: [x, y],
                descriptor: d,
                point_camera: None,
            }
        })
        .collect()
}

fn skew(t: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// The point two normalized rays meet at (their midpoint), in the first camera's frame,
/// `left_from_right` mapping the second camera's points into the first's.
fn triangulate(a: [f64; 2], b: [f64; 2], left_from_right: &Pose3) -> Option<Vector3<f64>> {
    geometry::rigid::ray_midpoint(
        Vector3::zeros(),
        Vector3::new(a[0], a[1], 1.0),
        left_from_right.translation_m,
        left_from_right.rotation * Vector3::new(b[0], b[1], 1.0),
    )
}

/// The descriptor with the smallest median Hamming distance to the others.
pub fn medoid(descriptors: &[Descriptor]) -> Descriptor {
    let mut best = (u32::MAX, descriptors.first().copied().unwrap_or([0; 32]));
    for d in descriptors {
        let mut dist: Vec<u32> = descriptors.iter().map(|e| hamming(d, e)).collect();
        dist.sort_unstable();
        let median = dist[dist.len() / 2];
        if median < best.0 {
            best = (median, *d);
        }
    }
    best.1
}

/// Gives each left feature the point triangulated from its match in the right image (along the
/// epipolar line, one left feature per right one, within the depth and reprojection limits).
pub fn measure_stereo(
    o: &BuildOptions,
    rig: &StereoRig,
    lf: &mut [MeasuredFeature],
    rf: &[MeasuredFeature],
) {
    let right_from_left = rig.body_from_right.inverse().compose(&rig.body_from_left);
    let left_from_right = right_from_left.inverse();
    let essential = skew(&right_from_left.translation_m) * right_from_left.rotation;
    // Best right candidate for each left feature, then one left feature per right feature.
    let mut best_for_right: Vec<Option<(usize, u32)>> = vec![None; rf.len()];
    let mut chosen: Vec<Option<usize>> = vec![None; lf.len()];
    // Right features by row: a near-horizontal epipolar line only meets a band of rows, so
    // each left feature looks at that band instead of every right feature.
    let mut by_row: Vec<usize> = (0..rf.len()).collect();
    by_row.sort_by(|&a, &b| rf[a].normalized[1].total_cmp(&rf[b].normalized[1]));
    let rows: Vec<f64> = by_row.iter().map(|&j| rf[j].normalized[1]).collect();
    let (x_lo, x_hi) = rf.iter().fold((f64::MAX, f64::MIN), |(lo, hi), g| {
        (lo.min(g.normalized[0]), hi.max(g.normalized[0]))
    });
    for (i, f) in lf.iter().enumerate() {
        let line = essential * Vector3::new(f.normalized[0], f.normalized[1], 1.0);
        let norm = (line.x * line.x + line.y * line.y).sqrt();
        if norm < 1e-12 {
            continue;
        }
        let scale = level_scale(&o.orb, f.keypoint.octave) as f64;
        let band: &[usize] = if line.y.abs() > line.x.abs() && x_lo <= x_hi {
            let y_at = |x: f64| -(line.x * x + line.z) / line.y;
            let tol = o.epipolar_px * scale / rig.right.fx * norm / line.y.abs();
            let (a, b) = (y_at(x_lo), y_at(x_hi));
            let lo = rows.partition_point(|&y| y < a.min(b) - tol);
            let hi = rows.partition_point(|&y| y <= a.max(b) + tol);
            &by_row[lo..hi.max(lo)]
        } else {
            &by_row
        };
        let along_line = band.iter().copied().filter(|&j| {
            let g = &rf[j];
            let dist_px = (line.x * g.normalized[0] + line.y * g.normalized[1] + line.z).abs()
                / norm
                * rig.right.fx;
            (g.keypoint.octave as i32 - f.keypoint.octave as i32).abs() <= 1
                && dist_px <= o.epipolar_px * scale
        });
        let Some((best_j, best)) = vision::distinct_nearest(
            &f.descriptor,
            along_line.map(|j| (j, &rf[j].descriptor)),
            o.max_hamming,
            0.8,
        ) else {
            continue;
        };
        if best_for_right[best_j].is_none_or(|(_, h)| best < h) {
            if let Some((prev, _)) = best_for_right[best_j] {
                chosen[prev] = None;
            }
            best_for_right[best_j] = Some((i, best));
            chosen[i] = Some(best_j);
        }
    }
    for (i, j) in chosen.iter().enumerate() {
        let Some(j) = *j else { continue };
        let (f, g) = (&lf[i], &rf[j]);
        let Some(p) = triangulate(f.normalized, g.normalized, &left_from_right) else {
            continue;
        };
        if p.z < o.min_depth_m || p.z > o.max_depth_m {
            continue;
        }
        let q = right_from_left.transform_point(p);
        if q.z <= 0.0 {
            continue;
        }
        let err_l = ((rig.left.fx * p.x / p.z + rig.left.cx - f.ideal_px[0]).powi(2)
            + (rig.left.fy * p.y / p.z + rig.left.cy - f.ideal_px[1]).powi(2))
        .sqrt();
        let err_r = ((rig.right.fx * q.x / q.z + rig.right.cx - g.ideal_px[0]).powi(2)
            + (rig.right.fy * q.y / q.z + rig.right.cy - g.ideal_px[1]).powi(2))
        .sqrt();
        let scale = level_scale(&o.orb, f.keypoint.octave) as f64;
        if err_l > o.max_reprojection_px * scale || err_r > o.max_reprojection_px * scale {
            continue;
        }
        lf[i].point_camera = Some(p);
    }
}

/// Gives each feature the point its registered depth pixel measures (`depth_per_m` units per
/// metre, 0 = none), unless it lies on a depth edge or outside the depth limits.
pub fn measure_depth(
    o: &BuildOptions,
    features: &mut [MeasuredFeature],
    width: usize,
    height: usize,
    depth: &[u16],
    depth_per_m: f64,
) -> Result<(), BuildError> {
    if depth.len() != width * height {
        return Err(BuildError::Invalid(format!(
            "depth image has {} pixels, the colour image {}",
            depth.len(),
            width * height
        )));
    }
    let (w, h) = (width as i64, height as i64);
    let at = |x: i64, y: i64| -> Option<f64> {
        (x >= 0 && y >= 0 && x < w && y < h)
            .then(|| depth[(y * w + x) as usize])
            .filter(|&d| d > 0)
            .map(|d| d as f64 / depth_per_m)
    };
    for f in features.iter_mut() {
        let (x, y) = (
            f.keypoint.x_px.round() as i64,
            f.keypoint.y_px.round() as i64,
        );
        let Some(d) = at(x, y) else { continue };
        if d < o.min_depth_m || d > o.max_depth_m {
            continue;
        }
        // Reject depth edges: most neighbours must agree with the centre.
        let agree = (-1..=1)
            .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
            .filter(|&(dx, dy)| {
                at(x + dx, y + dy).is_some_and(|n| (n - d).abs() <= 0.02 * d + 0.01)
            })
            .count();
        if agree < 8 {
            continue;
        }
        f.point_camera = Some(Vector3::new(f.normalized[0] * d, f.normalized[1] * d, d));
    }
    Ok(())
}

impl MapBuilder {
    /// An empty builder; `source` is recorded in [`MapInfo::source`]. Fails on options that
    /// make no vocabulary or no ORB extractor.
    pub fn new(options: BuildOptions, source: &str) -> Result<MapBuilder, BuildError> {
        if options.depth == 0 || options.branching < 2 || options.node_depth > options.depth {
            return Err(BuildError::Invalid(
                "the vocabulary needs branching >= 2, depth >= 1 and node depth <= depth".into(),
            ));
        }
        Ok(MapBuilder {
            options,
            orb: Orb::new(options.orb)?,
            source: source.to_string(),
            keyframes: Vec::new(),
            landmarks: Vec::new(),
        })
    }

    /// Keyframes added so far.
    pub fn keyframes(&self) -> usize {
        self.keyframes.len()
    }

    /// Adds the left image of a stereo pair as a keyframe, with points triangulated from the pair.
    pub fn add_stereo(
        &mut self,
        rig: &StereoRig,
        stamp_s: f64,
        index: u32,
        left: Gray<'_>,
        right: Gray<'_>,
        world_from_body: &Pose3,
    ) -> Result<KeyframeReport, BuildError> {
        let mut lf = undistorted(&rig.left, self.orb.extract(left)?);
        let rf = undistorted(&rig.right, self.orb.extract(right)?);
        measure_stereo(&self.options, rig, &mut lf, &rf);
        let world_from_camera = world_from_body.compose(&rig.body_from_left);
        let baseline_m = rig
            .body_from_right
            .inverse()
            .compose(&rig.body_from_left)
            .translation_m
            .norm();
        Ok(self.add_keyframe(&rig.left, stamp_s, index, world_from_camera, lf, baseline_m))
    }

    /// Adds a colour (gray) image with its registered depth image (`depth_per_m` units per metre,
    /// 0 = none) as a keyframe.
    #[allow(clippy::too_many_arguments)]
    pub fn add_rgbd(
        &mut self,
        camera: &Camera,
        stamp_s: f64,
        index: u32,
        image: Gray<'_>,
        depth: &[u16],
        depth_per_m: f64,
        world_from_camera: &Pose3,
    ) -> Result<KeyframeReport, BuildError> {
        let mut features = undistorted(camera, self.orb.extract(image)?);
        measure_depth(
            &self.options,
            &mut features,
            image.width,
            image.height,
            depth,
            depth_per_m,
        )?;
        Ok(self.add_keyframe(
            camera,
            stamp_s,
            index,
            *world_from_camera,
            features,
            crate::RGBD_VIRTUAL_BASELINE_M,
        ))
    }

    fn add_keyframe(
        &mut self,
        camera: &Camera,
        stamp_s: f64,
        index: u32,
        world_from_camera: Pose3,
        features: Vec<MeasuredFeature>,
        depth_baseline_m: f64,
    ) -> KeyframeReport {
        let o = self.options;
        let id = self.keyframes.len() as u32;
        let camera_from_world = world_from_camera.inverse();
        let mut report = KeyframeReport {
            features: features.len(),
            points: features.iter().filter(|f| f.point_camera.is_some()).count(),
            ..Default::default()
        };
        let mut landmark_of = vec![NO_LANDMARK; features.len()];

        let grid = PixelGrid::new(
            camera.width,
            camera.height,
            features.iter().map(|f| (f.ideal_px[0], f.ideal_px[1])),
        );
        // Each feature's squared search radius, computed once rather than per landmark.
        let radius2: Vec<f64> = features
            .iter()
            .map(|f| (o.fuse_radius_px * level_scale(&o.orb, f.keypoint.octave) as f64).powi(2))
            .collect();

        // Fusion candidates: landmarks seen by the previous few keyframes.
        let near = |k: &&Keyframe| {
            k.world_from_camera.pose().is_some_and(|p| {
                let rel = camera_from_world.compose(&p);
                rotation_angle_rad(&rel.rotation).to_degrees() <= o.fuse_max_angle_deg
                    && rel.translation_m.norm() <= o.fuse_max_distance_m
            })
        };
        let mut candidates: Vec<u32> = self
            .keyframes
            .iter()
            .rev()
            .take(o.fuse_window)
            .filter(near)
            .flat_map(|k| k.landmarks.iter().copied())
            .filter(|&l| l != NO_LANDMARK)
            .collect();
        candidates.sort_unstable();
        candidates.dedup();
        let mut pairs: Vec<(u32, u32, usize)> = Vec::new(); // (distance, landmark, feature)
        let pinhole = Intrinsics::from(camera).pinhole();
        for &l in &candidates {
            let acc = &self.landmarks[l as usize];
            let p_w = acc.sum_w / acc.points as f64;
            let p_c = camera_from_world.transform_point(p_w);
            let Some((u, v)) = pinhole.project(p_c) else {
                continue;
            };
            let (k0, p0) = acc.observations[0];
            let desc = self.keyframes[k0 as usize].descriptors[p0 as usize];
            let reach = o.fuse_radius_px * level_scale(&o.orb, o.orb.levels - 1) as f64;
            let mut best = (u32::MAX, usize::MAX);
            for i in grid.near(u, v, reach) {
                let f = &features[i];
                if (f.ideal_px[0] - u).powi(2) + (f.ideal_px[1] - v).powi(2) > radius2[i] {
                    continue;
                }
                if let Some(pf) = f.point_camera {
                    if (pf - p_c).norm() > 0.05 * p_c.z + 0.03 {
                        continue;
                    }
                }
                let h = hamming(&f.descriptor, &desc);
                if h < best.0 {
                    best = (h, i);
                }
            }
            if best.0 <= o.max_hamming.min(50) {
                pairs.push((best.0, l, best.1));
            }
        }
        pairs.sort_unstable();
        let mut landmark_taken = vec![false; self.landmarks.len()];
        for (_, l, i) in pairs {
            if landmark_of[i] != NO_LANDMARK || landmark_taken[l as usize] {
                continue;
            }
            landmark_of[i] = l;
            landmark_taken[l as usize] = true;
            let acc = &mut self.landmarks[l as usize];
            acc.observations.push((id, i as u32));
            if let Some(p) = features[i].point_camera {
                acc.sum_w += world_from_camera.transform_point(p);
                acc.points += 1;
            }
            report.fused += 1;
        }
        for (i, f) in features.iter().enumerate() {
            if landmark_of[i] != NO_LANDMARK {
                continue;
            }
            if let Some(p) = f.point_camera {
                landmark_of[i] = self.landmarks.len() as u32;
                self.landmarks.push(Accumulated {
                    sum_w: world_from_camera.transform_point(p),
                    points: 1,
                    observations: vec![(id, i as u32)],
                });
                report.new_landmarks += 1;
            }
        }
        self.keyframes.push(Keyframe {
            stamp_s,
            source_index: index,
            world_from_camera: StoredPose::from(&world_from_camera),
            camera: Intrinsics::from(camera),
            undistorted_px: features
                .iter()
                .map(|f| [f.ideal_px[0] as f32, f.ideal_px[1] as f32])
                .collect(),
            keypoints: features.iter().map(|f| f.keypoint).collect(),
            descriptors: features.iter().map(|f| f.descriptor).collect(),
            landmarks: landmark_of,
            bow: Vec::new(),
            nodes: Vec::new(),
            depth_m: features
                .iter()
                .map(|f| f.point_camera.map_or(f32::NAN, |p| p.z as f32))
                .collect(),
            depth_baseline_m: depth_baseline_m as f32,
        });
        report
    }

    /// Fits the vocabulary (unless one is given), indexes every keyframe and returns the map.
    pub fn finish(self, vocabulary: Option<Vocabulary>) -> Result<Map, BuildError> {
        let landmarks = self
            .landmarks
            .into_iter()
            .map(|a| (a.sum_w / a.points as f64, a.observations))
            .collect();
        assemble(
            &self.options,
            self.source,
            self.keyframes,
            landmarks,
            vocabulary,
        )
    }
}

/// A landmark handed to [`assemble`]: its world position and its `(keyframe, keypoint)`
/// observations.
pub type PlacedLandmark = (Vector3<f64>, Vec<(u32, u32)>);

/// Makes a map of keyframes (their bag-of-words fields still empty) and landmarks (world
/// position, observations): fits the vocabulary unless one is given, indexes every keyframe and
/// gives each landmark its medoid descriptor. A SLAM hands its own keyframes and adjusted
/// landmarks over this way.
pub fn assemble(
    o: &BuildOptions,
    source: String,
    mut keyframes: Vec<Keyframe>,
    landmarks: Vec<PlacedLandmark>,
    vocabulary: Option<Vocabulary>,
) -> Result<Map, BuildError> {
    if keyframes.is_empty() {
        return Err(BuildError::Invalid("no keyframes were added".into()));
    }
    let mut vocabulary = match vocabulary {
        Some(v) => v,
        None => {
            let all: Vec<Descriptor> = keyframes
                .iter()
                .flat_map(|k| k.descriptors.iter().copied())
                .collect();
            Vocabulary::train(&all, o.branching, o.depth)
        }
    };
    let node_depth = o.node_depth.min(vocabulary.depth());
    let documents: Vec<Vec<u32>> = keyframes
        .iter()
        .map(|k| vocabulary.words_of(&k.descriptors))
        .collect();
    vocabulary.set_idf(&documents);
    let mut inverted_index: Vec<Vec<(u32, f32)>> = vec![Vec::new(); vocabulary.words()];
    for (id, k) in keyframes.iter_mut().enumerate() {
        let (bow, nodes) = vocabulary.transform(&k.descriptors, node_depth);
        for &(w, v) in &bow {
            inverted_index[w as usize].push((id as u32, v));
        }
        k.bow = bow;
        k.nodes = nodes;
    }
    let landmarks = landmarks
        .into_iter()
        .map(|(p, observations)| {
            let descriptors: Vec<Descriptor> = observations
                .iter()
                .filter_map(|&(k, i)| {
                    keyframes
                        .get(k as usize)
                        .and_then(|k| k.descriptors.get(i as usize))
                        .copied()
                })
                .collect();
            Landmark {
                position_w: [p.x, p.y, p.z],
                descriptor: medoid(&descriptors),
                observations,
            }
        })
        .collect();
    let info = MapInfo {
        source,
        created_by: format!("airswarm {}", env!("CARGO_PKG_VERSION")),
        orb_features: o.orb.features as u32,
        orb_scale_factor: o.orb.scale_factor,
        orb_levels: o.orb.levels,
    };
    let map = Map {
        info,
        vocabulary,
        node_depth,
        keyframes,
        landmarks,
        inverted_index,
    };
    map.validate().map_err(BuildError::Invalid)?;
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangulation_inverts_projection() {
        let right_from_left = Pose3 {
            rotation: Matrix3::identity(),
            translation_m: Vector3::new(-0.11, 0.0, 0.0),
        };
        let p = Vector3::new(0.4, -0.3, 3.0);
        let q = right_from_left.transform_point(p);
        let x = triangulate(
            [p.x / p.z, p.y / p.z],
            [q.x / q.z, q.y / q.z],
            &right_from_left.inverse(),
        )
        .unwrap();
        assert!((x - p).norm() < 1e-9);
    }
}
