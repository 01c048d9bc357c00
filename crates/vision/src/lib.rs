//! Image features and camera-pose solving: ORB keypoints and descriptors ([`Orb`]), Hamming
//! distances, and PnP with RANSAC over Lambda Twist's P3P plus non-linear refinement, all in
//! Rust. The rest of AirSwarm sees plain pixels, points and poses.
//!
//! It knows nothing of maps, keyframes, datasets or drones.

#![warn(missing_docs)]

use geometry::rigid::Pose3;
use nalgebra::{Rotation3, Vector3};

mod orb;
mod p3p;
pub use orb::Orb;

/// Why feature extraction or pose solving refused its input.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// The image's buffer does not hold `width * height` bytes (or the width is 0).
    #[error("image is {width}x{height} but has {len} bytes")]
    ImageSize {
        /// Width given, pixels.
        width: usize,
        /// Height given, pixels.
        height: usize,
        /// Bytes actually in the buffer.
        len: usize,
    },
    /// Options or arguments that cannot work together; the message says which.
    #[error("{0}")]
    Invalid(String),
}

/// An 8-bit gray image, row-major, no padding.
#[derive(Debug, Clone, Copy)]
pub struct Gray<'a> {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` bytes, row after row.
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

/// The nearest of `candidates` (index, descriptor) to `descriptor` by Hamming distance, with
/// that distance, when it is within `max_hamming` and stands out: at most `ratio` times the
/// second nearest's distance (a lone candidate stands out). Ties go to the first.
pub fn distinct_nearest<'a>(
    descriptor: &Descriptor,
    candidates: impl IntoIterator<Item = (usize, &'a Descriptor)>,
    max_hamming: u32,
    ratio: f64,
) -> Option<(usize, u32)> {
    let (mut best, mut second, mut best_i) = (u32::MAX, u32::MAX, usize::MAX);
    for (i, d) in candidates {
        let h = hamming(descriptor, d);
        if h < best {
            (second, best, best_i) = (best, h, i);
        } else if h < second {
            second = h;
        }
    }
    let stands_out = second == u32::MAX || best as f64 <= ratio * second as f64;
    (best_i != usize::MAX && best <= max_hamming && stands_out).then_some((best_i, best))
}

/// A detected keypoint, in the raw (distorted) image's pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Keypoint {
    /// Column, level-0 pixels (a pixel's centre is at its integer coordinate).
    pub x_px: f32,
    /// Row, level-0 pixels.
    pub y_px: f32,
    /// Orientation, degrees in [0, 360).
    pub angle_deg: f32,
    /// Pyramid level it was found on.
    pub octave: u8,
}

/// Keypoints and their descriptors (same order).
#[derive(Debug, Clone, Default)]
pub struct Features {
    /// The keypoints found.
    pub keypoints: Vec<Keypoint>,
    /// One descriptor per keypoint, at the same index.
    pub descriptors: Vec<Descriptor>,
}

/// Settings of the ORB extractor ([`Orb`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbOptions {
    /// Most keypoints per image, over all levels (each level's share falls with its area).
    pub features: usize,
    /// Downscale from one pyramid level to the next (> 1).
    pub scale_factor: f32,
    /// Number of pyramid levels, level 0 being the full image.
    pub levels: u8,
    /// FAST threshold: least intensity difference (0-255) of a corner's arc from its centre.
    pub fast_threshold: u8,
    /// The image is split into this many columns and rows, each given its share of features, so
    /// that keypoints cover the whole view (a well-spread set gives a better-conditioned PnP).
    pub grid: (usize, usize),
}

impl Default for OrbOptions {
    fn default() -> Self {
        OrbOptions {
            features: 2000,
            scale_factor: 1.2,
            levels: 8,
            fast_threshold: 20,
            grid: (1, 1),
        }
    }
}

/// Scale of a pyramid level relative to level 0.
pub fn level_scale(options: &OrbOptions, octave: u8) -> f32 {
    options.scale_factor.powi(octave as i32)
}

/// Points binned into 16-pixel cells, for the radius searches of matching by projection:
/// [`PixelGrid::near`] lists the points in every cell a square of half-side `reach` around a
/// pixel touches (callers then test the exact radius).
pub struct PixelGrid {
    cols: usize,
    rows: usize,
    /// The points' indices ordered by cell (row by row), and where each cell's begin: the
    /// cells of one grid row within a search lie side by side, so a search reads one slice a
    /// row rather than one list a cell.
    order: Vec<u32>,
    starts: Vec<u32>,
}

impl PixelGrid {
    const CELL: f64 = 16.0;

    /// Bins `points` (pixels of a `width` x `height` image; ones outside go to the border cells).
    pub fn new(width: u32, height: u32, points: impl IntoIterator<Item = (f64, f64)>) -> PixelGrid {
        let cols = (width as f64 / Self::CELL).ceil() as usize + 1;
        let rows = (height as f64 / Self::CELL).ceil() as usize + 1;
        let cell_of: Vec<u32> = points
            .into_iter()
            .map(|(x, y)| {
                let cx = (x / Self::CELL).floor().clamp(0.0, (cols - 1) as f64) as usize;
                let cy = (y / Self::CELL).floor().clamp(0.0, (rows - 1) as f64) as usize;
                (cy * cols + cx) as u32
            })
            .collect();
        // Counting sort by cell.
        let mut starts = vec![0u32; cols * rows + 1];
        for &c in &cell_of {
            starts[c as usize + 1] += 1;
        }
        for k in 1..starts.len() {
            starts[k] += starts[k - 1];
        }
        let mut next = starts.clone();
        let mut order = vec![0u32; cell_of.len()];
        for (i, &c) in cell_of.iter().enumerate() {
            order[next[c as usize] as usize] = i as u32;
            next[c as usize] += 1;
        }
        PixelGrid {
            cols,
            rows,
            order,
            starts,
        }
    }

    /// Indices of the points in the cells within `reach` of `(u, v)`, row by row.
    pub fn near(&self, u: f64, v: f64, reach: f64) -> impl Iterator<Item = usize> + '_ {
        let span = |c: f64, n: usize| {
            (
                ((c - reach) / Self::CELL).floor().max(0.0) as usize,
                (((c + reach) / Self::CELL).floor().max(0.0) as usize).min(n - 1),
            )
        };
        let ((x0, x1), (y0, y1)) = (span(u, self.cols), span(v, self.rows));
        let (x0, x1) = (x0.min(x1), x1);
        (y0.min(y1)..=y1).flat_map(move |cy| {
            let (a, b) = (
                self.starts[cy * self.cols + x0] as usize,
                self.starts[cy * self.cols + x1 + 1] as usize,
            );
            self.order[a..b].iter().map(|&i| i as usize)
        })
    }
}

/// Pinhole intrinsics of undistorted pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels.
    pub fy: f64,
    /// Principal point's column, pixels.
    pub cx: f64,
    /// Principal point's row, pixels.
    pub cy: f64,
}

impl Pinhole {
    /// Pixel of a point in the camera frame; `None` behind it.
    #[inline]
    pub fn project(&self, p: Vector3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-6).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
}

/// Settings of [`solve_pnp_ransac`].
#[derive(Debug, Clone, Copy)]
pub struct PnpOptions {
    /// RANSAC draws at most this many minimal sets...
    pub max_iterations: usize,
    /// ...and at least this many, however good an early hypothesis looks.
    pub min_iterations: usize,
    /// Probability of drawing at least one all-inlier set that decides when to stop early.
    pub confidence: f64,
    /// A correspondence is an inlier when its squared reprojection error, in units of its own
    /// pixel sigma, is below this (5.991: the 95 % bound of a 2-D Gaussian).
    pub chi2: f64,
}

impl Default for PnpOptions {
    fn default() -> Self {
        PnpOptions {
            max_iterations: 300,
            min_iterations: 60,
            confidence: 0.9999,
            chi2: 5.991,
        }
    }
}

/// A solved camera pose `T_camera_world` and the correspondences that agree with it.
#[derive(Debug, Clone)]
pub struct PnpSolution {
    /// `T_camera_world`: maps world points (metres) into the camera frame.
    pub camera_from_world: Pose3,
    /// Indices of the correspondences within the chi-square bound of this pose.
    pub inliers: Vec<usize>,
}

/// Squared reprojection error of each correspondence in units of its sigma.
fn scaled_errors<'a>(
    pose: &'a Pose3,
    points: &'a [Vector3<f64>],
    pixels: &'a [(f64, f64)],
    sigmas: &'a [f64],
    camera: &'a Pinhole,
) -> impl Iterator<Item = f64> + 'a {
    points
        .iter()
        .zip(pixels)
        .zip(sigmas)
        .map(
            move |((p, &(u, v)), s)| match camera.project(pose.transform_point(*p)) {
                Some((x, y)) => ((x - u).powi(2) + (y - v).powi(2)) / (s * s),
                None => f64::INFINITY,
            },
        )
}

/// The correspondences whose reprojection error is within the chi-square bound.
pub fn inliers(
    pose: &Pose3,
    points: &[Vector3<f64>],
    pixels: &[(f64, f64)],
    sigmas: &[f64],
    camera: &Pinhole,
    chi2: f64,
) -> Vec<usize> {
    scaled_errors(pose, points, pixels, sigmas, camera)
        .enumerate()
        .filter(|(_, e)| *e <= chi2)
        .map(|(i, _)| i)
        .collect()
}

/// PnP with MSAC over Lambda Twist P3P minimal sets (each correspondence judged against its own
/// pixel sigma, e.g. its pyramid level's scale), then Levenberg-Marquardt on the inliers, twice,
/// from each of the best `TOP_HYPOTHESES` distinct hypotheses; the one that ends with the most
/// inliers wins.
/// `pixels` are undistorted (ideal pinhole) coordinates. Draws are seeded, so the same input
/// gives the same pose. `None` when no pose gathers `min_inliers`.
pub fn solve_pnp_ransac(
    points_world: &[Vector3<f64>],
    pixels: &[(f64, f64)],
    sigmas_px: &[f64],
    camera: &Pinhole,
    options: &PnpOptions,
    min_inliers: usize,
) -> Result<Option<PnpSolution>, VisionError> {
    let n = points_world.len();
    if pixels.len() != n || sigmas_px.len() != n {
        return Err(VisionError::Invalid(
            "points, pixels and sigmas differ in number".into(),
        ));
    }
    if n < min_inliers.max(4) {
        return Ok(None);
    }
    let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ n as u64;
    let mut draw = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 33) as usize) % n
    };
    // The best few distinct hypotheses by MSAC cost, best first: a scene that is mostly one
    // plane far away has two poses of nearly the same cost, and the refinement below, not the
    // minimal sample, tells them apart.
    let mut top: Vec<(f64, Pose3, usize)> = Vec::with_capacity(TOP_HYPOTHESES + 1);
    let mut needed = options.max_iterations;
    let mut iteration = 0;
    while iteration
        < needed
            .max(options.min_iterations)
            .min(options.max_iterations)
    {
        iteration += 1;
        let (a, b) = (draw(), draw());
        let c = draw();
        if a == b || b == c || a == c {
            continue;
        }
        let ray = |i: usize| {
            Vector3::new(
                (pixels[i].0 - camera.cx) / camera.fx,
                (pixels[i].1 - camera.cy) / camera.fy,
                1.0,
            )
        };
        // A degenerate triple (collinear, or with no real solution) is just a wasted draw.
        let candidates = p3p::p3p(
            &[ray(a), ray(b), ray(c)],
            &[points_world[a], points_world[b], points_world[c]],
        );
        for pose in candidates {
            let bound = if top.len() == TOP_HYPOTHESES {
                top[TOP_HYPOTHESES - 1].0
            } else {
                f64::INFINITY
            };
            let (mut cost, mut count) = (0.0, 0);
            for e in scaled_errors(&pose, points_world, pixels, sigmas_px, camera) {
                if e <= options.chi2 {
                    cost += e;
                    count += 1;
                } else {
                    cost += options.chi2;
                }
                if cost >= bound {
                    break;
                }
            }
            if cost >= bound {
                continue;
            }
            // One entry per basin: a hypothesis near a kept one replaces it only if cheaper.
            match top.iter().position(|(_, p, _)| same_basin(p, &pose)) {
                Some(k) if top[k].0 <= cost => continue,
                Some(k) => {
                    top.remove(k);
                }
                None => {}
            }
            let at = top.partition_point(|(c, _, _)| *c <= cost);
            top.insert(at, (cost, pose, count));
            top.truncate(TOP_HYPOTHESES);
            if at == 0 {
                let w = (count as f64 / n as f64).clamp(1e-6, 1.0 - 1e-12);
                needed = ((1.0 - options.confidence).ln() / (1.0 - w.powi(3)).ln())
                    .ceil()
                    .max(0.0) as usize;
            }
        }
    }
    // Each hypothesis refined once on its inliers; the one that then has the most is refined
    // again on its new set.
    let mut best: Option<(Pose3, Vec<usize>)> = None;
    for (_, start, count) in top {
        if count < min_inliers {
            continue;
        }
        let chosen = inliers(
            &start,
            points_world,
            pixels,
            sigmas_px,
            camera,
            options.chi2,
        );
        let pose = refine(points_world, pixels, sigmas_px, &chosen, camera, &start);
        let chosen = inliers(&pose, points_world, pixels, sigmas_px, camera, options.chi2);
        if best.as_ref().is_none_or(|(_, b)| chosen.len() > b.len()) {
            best = Some((pose, chosen));
        }
    }
    let Some((pose, chosen)) = best else {
        return Ok(None);
    };
    let pose = refine(points_world, pixels, sigmas_px, &chosen, camera, &pose);
    let chosen = inliers(&pose, points_world, pixels, sigmas_px, camera, options.chi2);
    if chosen.len() < min_inliers {
        return Ok(None);
    }
    Ok(Some(PnpSolution {
        camera_from_world: pose,
        inliers: chosen,
    }))
}

/// How many of MSAC's best distinct hypotheses are refined.
const TOP_HYPOTHESES: usize = 3;

/// Two camera poses within 2 cm and about 1 degree of each other.
fn same_basin(a: &Pose3, b: &Pose3) -> bool {
    let turn = (a.rotation.transpose() * b.rotation).trace();
    (a.translation_m - b.translation_m).norm() < 0.02 && turn > 1.0 + 2.0 * 0.9998
}

/// Levenberg-Marquardt refinement of `T_camera_world` over the chosen correspondences, each
/// residual scaled by its pixel sigma and Huber-weighted beyond the chi-square bound, so coarse
/// pyramid levels and the odd bad match pull less than precise level-0 points.
pub fn refine(
    points_world: &[Vector3<f64>],
    pixels: &[(f64, f64)],
    sigmas_px: &[f64],
    chosen: &[usize],
    camera: &Pinhole,
    start: &Pose3,
) -> Pose3 {
    use nalgebra::{Matrix6, Vector6};
    if chosen.len() < 4 {
        return *start;
    }
    let huber = 5.991f64.sqrt();
    let cost_of = |pose: &Pose3| -> f64 {
        chosen
            .iter()
            .map(|&i| {
                let p = pose.transform_point(points_world[i]);
                if p.z <= 1e-6 {
                    return huber * huber * 4.0;
                }
                let (u, v) = (
                    camera.fx * p.x / p.z + camera.cx,
                    camera.fy * p.y / p.z + camera.cy,
                );
                let e =
                    ((u - pixels[i].0).powi(2) + (v - pixels[i].1).powi(2)).sqrt() / sigmas_px[i];
                if e <= huber {
                    e * e
                } else {
                    2.0 * huber * e - huber * huber
                }
            })
            .sum()
    };
    let mut pose = *start;
    let mut cost = cost_of(&pose);
    let mut lambda = 1e-3;
    for _ in 0..15 {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for &i in chosen {
            let p = pose.transform_point(points_world[i]);
            if p.z <= 1e-6 {
                continue;
            }
            let (iz, s) = (1.0 / p.z, sigmas_px[i]);
            let r = nalgebra::Vector2::new(
                (camera.fx * p.x * iz + camera.cx - pixels[i].0) / s,
                (camera.fy * p.y * iz + camera.cy - pixels[i].1) / s,
            );
            let e = r.norm();
            let w = if e <= huber { 1.0 } else { huber / e };
            // d(uv)/d(p_c), then d(p_c)/d(omega, nu) = [-[p]x | I] for a left perturbation.
            let du = nalgebra::Matrix2x3::new(
                camera.fx * iz,
                0.0,
                -camera.fx * p.x * iz * iz,
                0.0,
                camera.fy * iz,
                -camera.fy * p.y * iz * iz,
            ) / s;
            let dp = nalgebra::Matrix3x6::new(
                0.0, p.z, -p.y, 1.0, 0.0, 0.0, -p.z, 0.0, p.x, 0.0, 1.0, 0.0, p.y, -p.x, 0.0, 0.0,
                0.0, 1.0,
            );
            let j = du * dp;
            h += j.transpose() * j * w;
            g += j.transpose() * r * w;
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] += lambda * (h[(k, k)] + 1e-9);
            }
            let Some(delta) = damped.lu().solve(&(-g)) else {
                break;
            };
            let step = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2]));
            let candidate = Pose3 {
                rotation: step.matrix() * pose.rotation,
                translation_m: step * pose.translation_m
                    + Vector3::new(delta[3], delta[4], delta[5]),
            };
            let c = cost_of(&candidate);
            if c < cost {
                // Converged when a step gains next to nothing: the next would only probe (up
                // to six costings) around the minimum.
                let small = delta.norm() < 1e-10 || cost - c <= 1e-7 * cost;
                (pose, cost, lambda) = (candidate, c, (lambda * 0.3).max(1e-7));
                improved = !small;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    pose
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Squares of `block` pixels of pseudo-random gray (seeded): plenty of corners.
    pub(crate) fn blocks(width: usize, height: usize, block: usize, seed: u32) -> Vec<u8> {
        let mut state = seed;
        let cells: Vec<u8> = (0..(width / block + 1) * (height / block + 1))
            .map(|_| {
                state = state.wrapping_mul(1664525).wrapping_add(1013904223);
                (state >> 24) as u8
            })
            .collect();
        (0..width * height)
            .map(|i| cells[(i / width / block) * (width / block + 1) + (i % width) / block])
            .collect()
    }

    fn textured(width: usize, height: usize) -> Vec<u8> {
        blocks(width, height, 8, 12345)
    }

    #[test]
    fn orb_finds_features_and_rejects_bad_images() {
        let img = textured(320, 240);
        let mut orb = Orb::new(OrbOptions {
            features: 500,
            ..Default::default()
        })
        .unwrap();
        let f = orb
            .extract(Gray {
                width: 320,
                height: 240,
                data: &img,
            })
            .unwrap();
        assert!(f.keypoints.len() > 300, "{}", f.keypoints.len());
        assert_eq!(f.keypoints.len(), f.descriptors.len());
        let mut grid = Orb::new(OrbOptions {
            features: 500,
            grid: (4, 3),
            ..Default::default()
        })
        .unwrap();
        let g = grid
            .extract(Gray {
                width: 320,
                height: 240,
                data: &img,
            })
            .unwrap();
        assert!(
            g.keypoints.len() > 250 && g.keypoints.iter().any(|k| k.x_px > 240.0 && k.y_px > 180.0),
            "{}",
            g.keypoints.len()
        );
        assert!(orb
            .extract(Gray {
                width: 320,
                height: 240,
                data: &img[1..]
            })
            .is_err());
        let flat = vec![128u8; 320 * 240];
        assert!(orb
            .extract(Gray {
                width: 320,
                height: 240,
                data: &flat
            })
            .unwrap()
            .keypoints
            .is_empty());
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
        let cam = Pinhole {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        };
        let truth =
            Pose3::from_quaternion(Vector3::new(0.1, -0.2, 0.3), 0.98, 0.05, 0.1, -0.1).unwrap();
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
        let sigmas = vec![1.0; pts.len()];
        let sol = solve_pnp_ransac(&pts, &px, &sigmas, &cam, &PnpOptions::default(), 30)
            .unwrap()
            .unwrap();
        assert!((sol.camera_from_world.translation_m - truth.translation_m).norm() < 1e-6);
        assert!(sol.inliers.len() >= 150 && sol.inliers.iter().all(|i| i % 4 != 0));
        assert!(solve_pnp_ransac(
            &pts[..3],
            &px[..3],
            &sigmas[..3],
            &cam,
            &PnpOptions::default(),
            30
        )
        .unwrap()
        .is_none());
    }
}
