//! Image features and camera-pose solving: ORB keypoints and descriptors, Hamming distances, and
//! PnP with RANSAC plus non-linear refinement. It is the only crate that knows OpenCV (through the
//! Debian libopencv and the `opencv` crate); the rest of AirSwarm sees plain pixels, points and
//! poses.
//!
//! It knows nothing of maps, keyframes, datasets or drones.

use geometry::rigid::Pose3;
use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{self as cv, Mat, MatTraitConst, Point2f, Point3f, Vector};
use opencv::features2d::{Feature2DTrait, ORB_ScoreType, ORB};
use opencv::prelude::*;

#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error("image is {width}x{height} but has {len} bytes")]
    ImageSize { width: usize, height: usize, len: usize },
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("{0}")]
    Invalid(String),
}

/// An 8-bit gray image, row-major, no padding.
#[derive(Debug, Clone, Copy)]
pub struct Gray<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [u8],
}

/// A 256-bit ORB descriptor.
pub type Descriptor = [u8; 32];

/// Hamming distance between two descriptors.
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut d = 0;
    for i in 0..4 {
        let x = u64::from_le_bytes(a[i * 8..i * 8 + 8].try_into().unwrap_or_default());
        let y = u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap_or_default());
        d += (x ^ y).count_ones();
    }
    d
}

/// A detected keypoint, in the raw (distorted) image's pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Keypoint {
    pub x_px: f32,
    pub y_px: f32,
    /// Orientation, degrees in [0, 360).
    pub angle_deg: f32,
    /// Pyramid level it was found on.
    pub octave: u8,
}

/// Keypoints and their descriptors (same order).
#[derive(Debug, Clone, Default)]
pub struct Features {
    pub keypoints: Vec<Keypoint>,
    pub descriptors: Vec<Descriptor>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbOptions {
    pub features: usize,
    pub scale_factor: f32,
    pub levels: u8,
    pub fast_threshold: u8,
    /// The image is split into this many columns and rows, each given its share of features, so
    /// that keypoints cover the whole view (a well-spread set gives a better-conditioned PnP).
    pub grid: (usize, usize),
}

impl Default for OrbOptions {
    fn default() -> Self {
        OrbOptions { features: 2000, scale_factor: 1.2, levels: 8, fast_threshold: 20, grid: (1, 1) }
    }
}

/// Scale of a pyramid level relative to level 0.
pub fn level_scale(options: &OrbOptions, octave: u8) -> f32 {
    options.scale_factor.powi(octave as i32)
}

/// An ORB extractor. Not shared between threads: make one per thread (creating one is cheap).
pub struct Orb {
    options: OrbOptions,
    inner: cv::Ptr<ORB>,
}

// The detector holds only its parameters and scratch buffers; moving it to another thread is safe.
unsafe impl Send for Orb {}

impl Orb {
    pub fn new(options: OrbOptions) -> Result<Orb, VisionError> {
        if options.features == 0 || options.levels == 0 || options.scale_factor <= 1.0 || options.grid.0 == 0 || options.grid.1 == 0 {
            return Err(VisionError::Invalid("ORB needs features > 0, levels > 0, scale factor > 1 and a grid of at least 1x1".into()));
        }
        let inner = ORB::create(
            options.features as i32,
            options.scale_factor,
            options.levels as i32,
            31,
            0,
            2,
            ORB_ScoreType::HARRIS_SCORE,
            31,
            options.fast_threshold as i32,
        )?;
        Ok(Orb { options, inner })
    }

    pub fn options(&self) -> &OrbOptions {
        &self.options
    }

    /// Detects keypoints and computes their descriptors.
    pub fn extract(&mut self, image: Gray<'_>) -> Result<Features, VisionError> {
        if image.width * image.height != image.data.len() || image.width == 0 {
            return Err(VisionError::ImageSize { width: image.width, height: image.height, len: image.data.len() });
        }
        let mat = Mat::new_rows_cols_with_data::<u8>(image.height as i32, image.width as i32, image.data)?;
        let mut keypoints = Vector::<cv::KeyPoint>::new();
        let mut descriptors = Mat::default();
        let (gx, gy) = self.options.grid;
        if gx * gy == 1 {
            self.inner.detect_and_compute(&mat, &cv::no_array(), &mut keypoints, &mut descriptors, false)?;
        } else {
            // Detect three times the wanted number once, keep the strongest of each cell, then
            // describe only those: one pyramid for detection instead of one per cell.
            self.inner.set_max_features((self.options.features * 3) as i32)?;
            let mut all = Vector::<cv::KeyPoint>::new();
            let detected = self.inner.detect(&mat, &mut all, &cv::no_array());
            self.inner.set_max_features(self.options.features as i32)?;
            detected?;
            let per_cell = self.options.features.div_ceil(gx * gy);
            let mut cells: Vec<Vec<cv::KeyPoint>> = vec![Vec::new(); gx * gy];
            for k in all.iter() {
                let p = k.pt();
                let cx = ((p.x.max(0.0) as usize) * gx / image.width).min(gx - 1);
                let cy = ((p.y.max(0.0) as usize) * gy / image.height).min(gy - 1);
                cells[cy * gx + cx].push(k);
            }
            for mut cell in cells {
                cell.sort_by(|a, b| b.response().total_cmp(&a.response()));
                keypoints.extend(cell.into_iter().take(per_cell));
            }
            self.inner.compute(&mat, &mut keypoints, &mut descriptors)?;
        }
        if keypoints.is_empty() || descriptors.empty() {
            return Ok(Features::default());
        }
        let bytes = descriptors.data_bytes()?;
        if bytes.len() != keypoints.len() * 32 {
            return Err(VisionError::Invalid(format!("{} keypoints but {} descriptor bytes", keypoints.len(), bytes.len())));
        }
        let mut out = Features { keypoints: Vec::with_capacity(keypoints.len()), descriptors: Vec::with_capacity(keypoints.len()) };
        for (k, d) in keypoints.iter().zip(bytes.chunks_exact(32)) {
            let p = k.pt();
            out.keypoints.push(Keypoint { x_px: p.x, y_px: p.y, angle_deg: k.angle(), octave: k.octave().clamp(0, 255) as u8 });
            let mut desc = [0u8; 32];
            desc.copy_from_slice(d);
            out.descriptors.push(desc);
        }
        Ok(out)
    }
}

/// Limits OpenCV's own worker threads (1: every call runs on the caller's thread).
pub fn set_threads(n: usize) -> Result<(), VisionError> {
    cv::set_num_threads(n as i32)?;
    Ok(())
}

/// Pinhole intrinsics of undistorted pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    fn matrix(&self) -> Result<Mat, VisionError> {
        Ok(Mat::from_slice_2d(&[[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])?)
    }

    /// Pixel of a point in the camera frame; `None` behind it.
    pub fn project(&self, p: Vector3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-6).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
}

#[derive(Debug, Clone, Copy)]
pub struct PnpOptions {
    pub iterations: usize,
    pub reprojection_px: f64,
    pub confidence: f64,
}

impl Default for PnpOptions {
    fn default() -> Self {
        PnpOptions { iterations: 200, reprojection_px: 3.0, confidence: 0.999 }
    }
}

/// A solved camera pose `T_camera_world` and the correspondences that agree with it.
#[derive(Debug, Clone)]
pub struct PnpSolution {
    pub camera_from_world: Pose3,
    pub inliers: Vec<usize>,
}

fn to_cv(points: &[Vector3<f64>], pixels: &[(f64, f64)]) -> (Vector<Point3f>, Vector<Point2f>) {
    let obj = points.iter().map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    let img = pixels.iter().map(|&(u, v)| Point2f::new(u as f32, v as f32)).collect();
    (obj, img)
}

fn pose_from_rt(rvec: &Mat, tvec: &Mat) -> Result<Pose3, VisionError> {
    let r = [*rvec.at::<f64>(0)?, *rvec.at::<f64>(1)?, *rvec.at::<f64>(2)?];
    let t = Vector3::new(*tvec.at::<f64>(0)?, *tvec.at::<f64>(1)?, *tvec.at::<f64>(2)?);
    let rotation: Matrix3<f64> = Rotation3::from_scaled_axis(Vector3::new(r[0], r[1], r[2])).into_inner();
    Ok(Pose3 { rotation, translation_m: t })
}

fn rt_from_pose(pose: &Pose3) -> Result<(Mat, Mat), VisionError> {
    let axis = Rotation3::from_matrix_unchecked(pose.rotation).scaled_axis();
    let t = pose.translation_m;
    Ok((Mat::from_slice(&[axis.x, axis.y, axis.z])?.try_clone()?, Mat::from_slice(&[t.x, t.y, t.z])?.try_clone()?))
}

/// PnP with RANSAC over AP3P minimal sets, then Levenberg-Marquardt on the inliers. `pixels` are
/// undistorted (ideal pinhole) coordinates. `None` when no pose gathers at least `min_inliers`.
pub fn solve_pnp_ransac(
    points_world: &[Vector3<f64>],
    pixels: &[(f64, f64)],
    camera: &Pinhole,
    options: &PnpOptions,
    min_inliers: usize,
) -> Result<Option<PnpSolution>, VisionError> {
    if points_world.len() != pixels.len() {
        return Err(VisionError::Invalid("points and pixels differ in number".into()));
    }
    if points_world.len() < min_inliers.max(4) {
        return Ok(None);
    }
    let (obj, img) = to_cv(points_world, pixels);
    let k = camera.matrix()?;
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    let mut inliers = Vector::<i32>::new();
    let found = opencv::calib3d::solve_pnp_ransac(
        &obj,
        &img,
        &k,
        &cv::no_array(),
        &mut rvec,
        &mut tvec,
        false,
        options.iterations as i32,
        options.reprojection_px as f32,
        options.confidence,
        &mut inliers,
        opencv::calib3d::SOLVEPNP_AP3P,
    )?;
    if !found || inliers.len() < min_inliers {
        return Ok(None);
    }
    let pose = pose_from_rt(&rvec, &tvec)?;
    let inliers: Vec<usize> = inliers.iter().map(|i| i as usize).collect();
    let refined = refine(points_world, pixels, &inliers, camera, &pose)?;
    Ok(Some(PnpSolution { camera_from_world: refined, inliers }))
}

/// Levenberg-Marquardt refinement of `T_camera_world` over the chosen correspondences.
pub fn refine(
    points_world: &[Vector3<f64>],
    pixels: &[(f64, f64)],
    chosen: &[usize],
    camera: &Pinhole,
    start: &Pose3,
) -> Result<Pose3, VisionError> {
    if chosen.len() < 4 {
        return Ok(*start);
    }
    let p: Vec<_> = chosen.iter().map(|&i| points_world[i]).collect();
    let q: Vec<_> = chosen.iter().map(|&i| pixels[i]).collect();
    let (obj, img) = to_cv(&p, &q);
    let (mut rvec, mut tvec) = rt_from_pose(start)?;
    let criteria = cv::TermCriteria::new(cv::TermCriteria_COUNT + cv::TermCriteria_EPS, 30, 1e-10)?;
    opencv::calib3d::solve_pnp_refine_lm(&obj, &img, &camera.matrix()?, &cv::no_array(), &mut rvec, &mut tvec, criteria)?;
    pose_from_rt(&rvec, &tvec)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(width: usize, height: usize) -> Vec<u8> {
        // Squares of pseudo-random gray: plenty of corners.
        let mut state = 12345u32;
        let cells: Vec<u8> = (0..(width / 8 + 1) * (height / 8 + 1))
            .map(|_| {
                state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                (state >> 24) as u8
            })
            .collect();
        (0..width * height).map(|i| cells[(i / width / 8) * (width / 8 + 1) + (i % width) / 8]).collect()
    }

    #[test]
    fn orb_finds_features_and_rejects_bad_images() {
        let img = textured(320, 240);
        let mut orb = Orb::new(OrbOptions { features: 500, ..Default::default() }).unwrap();
        let f = orb.extract(Gray { width: 320, height: 240, data: &img }).unwrap();
        assert!(f.keypoints.len() > 300, "{}", f.keypoints.len());
        assert_eq!(f.keypoints.len(), f.descriptors.len());
        let mut grid = Orb::new(OrbOptions { features: 500, grid: (4, 3), ..Default::default() }).unwrap();
        let g = grid.extract(Gray { width: 320, height: 240, data: &img }).unwrap();
        assert!(g.keypoints.len() > 250 && g.keypoints.iter().any(|k| k.x_px > 240.0 && k.y_px > 180.0), "{}", g.keypoints.len());
        assert!(orb.extract(Gray { width: 320, height: 240, data: &img[1..] }).is_err());
        let flat = vec![128u8; 320 * 240];
        assert!(orb.extract(Gray { width: 320, height: 240, data: &flat }).unwrap().keypoints.is_empty());
    }

    #[test]
    fn hamming_counts_bits() {
        let a = [0u8; 32];
        let mut b = [0u8; 32];
        b[0] = 0b1011;
        b[31] = 0x80;
        assert_eq!(hamming(&a, &b), 4);
    }

    #[test]
    fn pnp_recovers_a_pose_among_outliers() {
        let cam = Pinhole { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };
        let truth = Pose3::from_quaternion(Vector3::new(0.1, -0.2, 0.3), 0.98, 0.05, 0.1, -0.1).unwrap();
        let mut pts = Vec::new();
        let mut px = Vec::new();
        let mut s = 7u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f64 / (1u32 << 24) as f64
        };
        for i in 0..200 {
            let p_c = Vector3::new(rnd() * 4.0 - 2.0, rnd() * 3.0 - 1.5, 2.0 + rnd() * 4.0);
            let p_w = truth.inverse().transform_point(p_c);
            let (mut u, mut v) = cam.project(p_c).unwrap();
            if i % 4 == 0 {
                u += 40.0 + rnd() * 100.0; // a wrong match
                v -= 30.0;
            }
            pts.push(p_w);
            px.push((u, v));
        }
        let sol = solve_pnp_ransac(&pts, &px, &cam, &PnpOptions::default(), 30).unwrap().unwrap();
        assert!((sol.camera_from_world.translation_m - truth.translation_m).norm() < 1e-6);
        assert!(sol.inliers.len() >= 150 && sol.inliers.iter().all(|i| i % 4 != 0));
        assert!(solve_pnp_ransac(&pts[..3], &px[..3], &cam, &PnpOptions::default(), 30).unwrap().is_none());
    }
}
