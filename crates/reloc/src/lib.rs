//! Per-frame monocular relocalization against a prior map: ORB features, bag-of-words retrieval
//! of candidate keyframes, matching through the vocabulary's direct index with ratio and
//! orientation checks, PnP + RANSAC (AP3P) with a projection-guided search for more matches and
//! Levenberg-Marquardt refinement, and a success rule on inliers. Every frame is solved on its
//! own, with no state from earlier frames, so a dropped link never leaves a drone lost; the
//! [`Relocalizer`] is `Sync`, so the drones of a fleet share one map across threads.
//!
//! It knows maps, cameras and images, not video links or drones.

#![warn(missing_docs)]

use camera::Camera;
use geometry::rigid::Pose3;
use map::{Map, NO_LANDMARK};
use nalgebra::{UnitQuaternion, Vector3};
use std::cell::RefCell;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vision::{
    hamming, level_scale, Features, Gray, Orb, OrbOptions, Pinhole, PixelGrid, PnpOptions,
    VisionError,
};

/// Why a frame could not be processed (a frame that does not localize is not an error:
/// [`Quality::Lost`]).
#[derive(Debug, thiserror::Error)]
pub enum RelocError {
    /// Feature extraction refused the image or the ORB options.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// The image's size is not the camera's.
    #[error("the image is {got_w}x{got_h}, the camera {want_w}x{want_h}")]
    Size {
        /// Image width, pixels.
        got_w: usize,
        /// Image height, pixels.
        got_h: usize,
        /// The camera's width, pixels.
        want_w: u32,
        /// The camera's height, pixels.
        want_h: u32,
    },
}

/// Settings of the [`Relocalizer`]: features, retrieval, matching, PnP and the success rule.
#[derive(Debug, Clone, Copy)]
pub struct RelocOptions {
    /// The query's ORB extractor (best matching the map's, [`map::MapInfo`]).
    pub orb: OrbOptions,
    /// Keyframes retrieved by bag-of-words and matched...
    pub candidates: usize,
    /// ...of those scoring at least this fraction of the best.
    pub min_score_ratio: f32,
    /// Largest Hamming distance of a match.
    pub max_hamming: u32,
    /// Best match must be this much closer than the second best.
    pub ratio: f32,
    /// PnP + RANSAC settings.
    pub pnp: PnpOptions,
    /// Search radius of the projection-guided matching (level-0 pixels, scaled by level).
    pub guided_radius_px: f64,
    /// Keyframes either side of each candidate whose landmarks the guided search also projects.
    pub neighbours: usize,
    /// Fewer inliers than this: not localized.
    pub min_inliers: usize,
    /// At least this many: a good fix (between the two: weak).
    pub good_inliers: usize,
    /// Tracking: the search radius around each landmark projected with the predicted pose
    /// (level-0 pixels, scaled by level), wide enough for the prediction's error.
    pub track_radius_px: f64,
    /// Tracking: map keyframes whose landmarks are projected, the nearest to the prediction in
    /// position and viewing direction...
    pub track_keyframes: usize,
    /// ...among those within this angle of its viewing direction.
    pub track_max_angle_deg: f64,
}

impl Default for RelocOptions {
    fn default() -> Self {
        RelocOptions {
            orb: OrbOptions {
                features: 1500,
                grid: (8, 6),
                ..OrbOptions::default()
            },
            candidates: 6,
            min_score_ratio: 0.6,
            max_hamming: 50,
            ratio: 0.8,
            pnp: PnpOptions::default(),
            guided_radius_px: 4.0,
            neighbours: 2,
            min_inliers: 25,
            good_inliers: 60,
            track_radius_px: 24.0,
            track_keyframes: 4,
            track_max_angle_deg: 60.0,
        }
    }
}

/// How well a frame localized, by its inlier count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Quality {
    /// At least [`RelocOptions::good_inliers`].
    Good,
    /// At least [`RelocOptions::min_inliers`], fewer than the good count.
    Weak,
    /// Not localized: fewer than [`RelocOptions::min_inliers`], or no consensus at all.
    Lost,
}

/// Time spent in each stage of one frame.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    /// ORB extraction and undistortion (zero when the features were given).
    pub extract: Duration,
    /// Bag-of-words retrieval, or choosing the keyframes near the prediction when tracking.
    pub retrieve: Duration,
    /// Matching features to landmarks.
    pub matching: Duration,
    /// RANSAC, guided search and refinement.
    pub pnp: Duration,
}

/// The result of one frame.
#[derive(Debug, Clone)]
pub struct Localization {
    /// `T_world_camera`, when localized.
    pub world_from_camera: Option<Pose3>,
    /// Good, weak or lost.
    pub quality: Quality,
    /// Inliers of the final pose (0 when no pose was found).
    pub inliers: usize,
    /// Correspondences the RANSAC started from.
    pub matches: usize,
    /// Features extracted from the image.
    pub features: usize,
    /// The best retrieved keyframe and its score.
    pub best_keyframe: Option<(u32, f32)>,
    /// Solved from the tracking prior (true), or on its own (false).
    pub tracked: bool,
    /// Time spent in each stage.
    pub times: StageTimes,
    /// The inliers of the final pose: (query feature, map landmark).
    pub matched: Vec<(u32, u32)>,
}

thread_local! {
    static ORB: RefCell<Option<Orb>> = const { RefCell::new(None) };
}

/// `T_camera_world` and its inliers (query feature, landmark).
type Solved = (Pose3, Vec<(u32, u32)>);

struct Query {
    ideal_px: Vec<(f64, f64)>,
    features: Features,
}

/// Localizes single frames against one prior map; shared by reference across threads.
pub struct Relocalizer {
    map: Arc<Map>,
    options: RelocOptions,
}

fn pinhole_of(camera: &Camera) -> Pinhole {
    Pinhole {
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
    }
}

fn angle_bin(delta_deg: f32) -> usize {
    ((delta_deg.rem_euclid(360.0) / 12.0) as usize).min(29)
}

impl Relocalizer {
    /// A relocalizer against `map`.
    pub fn new(map: Arc<Map>, options: RelocOptions) -> Relocalizer {
        Relocalizer { map, options }
    }

    /// The map it localizes against.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// Localizes features already extracted (another map's keyframe, when maps are merged) on
    /// their own, as [`Relocalizer::localize`]: `ideal_px` are their ideal-pinhole pixels in
    /// `camera`, in the features' order.
    pub fn localize_features(
        &self,
        features: Features,
        ideal_px: Vec<(f64, f64)>,
        camera: &Camera,
    ) -> Result<Localization, RelocError> {
        self.solve(&Query { ideal_px, features }, camera)
    }

    /// As [`Relocalizer::localize_features`] from the pose `predicted` (`T_camera_world`), as
    /// [`Relocalizer::track`] but with no fallback: None when the landmarks projected with it
    /// find no consensus.
    pub fn track_features(
        &self,
        features: Features,
        ideal_px: Vec<(f64, f64)>,
        camera: &Camera,
        predicted: &Pose3,
    ) -> Result<Option<Localization>, RelocError> {
        self.solve_tracked(&Query { ideal_px, features }, camera, predicted)
    }

    /// Localizes one image taken by `camera` (raw, distorted pixels).
    pub fn localize(&self, image: Gray<'_>, camera: &Camera) -> Result<Localization, RelocError> {
        let (q, extract) = self.query(image, camera)?;
        let mut result = self.solve(&q, camera)?;
        result.times.extract = extract;
        Ok(result)
    }

    /// As [`Relocalizer::localize`], starting from where the camera is expected to be
    /// (`T_camera_world`, predicted from earlier frames): the landmarks of the map keyframes
    /// nearest that view are projected with it and matched in a window wide enough for the
    /// prediction's error, RANSAC keeps the matches that agree, and the projection-guided
    /// refinement follows. Too few inliers, and the frame is solved on its own after all, so a
    /// wrong prediction costs time, never the fix.
    pub fn track(
        &self,
        image: Gray<'_>,
        camera: &Camera,
        predicted_camera_from_world: &Pose3,
    ) -> Result<Localization, RelocError> {
        let (q, extract) = self.query(image, camera)?;
        let mut result = match self.solve_tracked(&q, camera, predicted_camera_from_world)? {
            Some(r) => r,
            None => self.solve(&q, camera)?,
        };
        result.times.extract = extract;
        Ok(result)
    }

    /// The map keyframes nearest the view `camera_from_world`: within the tracking angle of its
    /// direction, ranked by distance plus a metre per radian of turn.
    fn keyframes_near(&self, camera_from_world: &Pose3) -> Vec<(u32, f32)> {
        let o = &self.options;
        let world_from_camera = camera_from_world.inverse();
        let centre = world_from_camera.translation_m;
        let axis = world_from_camera.rotation.column(2).into_owned();
        let cos_max = o.track_max_angle_deg.to_radians().cos();
        let mut near: Vec<(f64, u32)> = self
            .map
            .keyframes
            .iter()
            .enumerate()
            .filter_map(|(i, k)| {
                let p = k.world_from_camera.pose()?;
                let cos = p.rotation.column(2).dot(&axis);
                if cos < cos_max {
                    return None;
                }
                let turn = cos.clamp(-1.0, 1.0).acos();
                Some(((p.translation_m - centre).norm() + turn, i as u32))
            })
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near.into_iter()
            .take(o.track_keyframes)
            .map(|(_, k)| (k, 0.0))
            .collect()
    }

    fn solve_tracked(
        &self,
        q: &Query,
        camera: &Camera,
        predicted: &Pose3,
    ) -> Result<Option<Localization>, RelocError> {
        let o = &self.options;
        let map = &*self.map;
        let mut times = StageTimes::default();
        let t = Instant::now();
        let near = self.keyframes_near(predicted);
        times.retrieve = t.elapsed();
        if near.is_empty() {
            return Ok(None);
        }
        let t = Instant::now();
        let pinhole = pinhole_of(camera);
        let landmarks = self.landmarks_around(&near);
        let grid = PixelGrid::new(camera.width, camera.height, q.ideal_px.iter().copied());
        // (distance, landmark) of the best match per query feature.
        let mut best_for: Vec<(u32, u32)> = vec![(u32::MAX, NO_LANDMARK); q.ideal_px.len()];
        let radius2: Vec<f64> = q
            .features
            .keypoints
            .iter()
            .map(|k| (o.track_radius_px * level_scale(&o.orb, k.octave) as f64).powi(2))
            .collect();
        // Coarse levels' windows stop at twice the base radius: wider only adds look-alikes
        // and time.
        let reach = 2.0 * o.track_radius_px;
        for &l in &landmarks {
            let lm = &map.landmarks[l as usize];
            let Some((u, v)) = pinhole.project(predicted.transform_point(lm.position())) else {
                continue;
            };
            if u < 0.0 || v < 0.0 || u >= camera.width as f64 || v >= camera.height as f64 {
                continue;
            }
            let (mut d1, mut d2, mut i1) = (u32::MAX, u32::MAX, usize::MAX);
            for i in grid.near(u, v, reach) {
                let (x, y) = q.ideal_px[i];
                if (x - u).powi(2) + (y - v).powi(2) > radius2[i] {
                    continue;
                }
                let d = hamming(&q.features.descriptors[i], &lm.descriptor);
                if d < d1 {
                    (d2, d1, i1) = (d1, d, i);
                } else if d < d2 {
                    d2 = d;
                }
            }
            // A wide window holds look-alikes: the best must stand out, as in retrieval.
            if d1 <= o.max_hamming
                && (d2 == u32::MAX || (d1 as f32) < o.ratio * d2 as f32)
                && d1 < best_for[i1].0
            {
                best_for[i1] = (d1, l);
            }
        }
        let mut pairs: Vec<(usize, u32)> = best_for
            .iter()
            .enumerate()
            .filter(|(_, b)| b.1 != NO_LANDMARK)
            .map(|(i, b)| (i, b.1))
            .collect();
        pairs.sort_unstable();
        times.matching = t.elapsed();
        let t = Instant::now();
        let Some((pose, matched)) = self.verify(q, camera, &pairs, &landmarks)? else {
            return Ok(None);
        };
        let inliers = matched.len();
        times.pnp = t.elapsed();
        if inliers < o.min_inliers {
            return Ok(None);
        }
        Ok(Some(Localization {
            world_from_camera: Some(pose.inverse()),
            quality: if inliers >= o.good_inliers {
                Quality::Good
            } else {
                Quality::Weak
            },
            inliers,
            matches: pairs.len(),
            features: q.features.keypoints.len(),
            best_keyframe: near.first().copied(),
            tracked: true,
            times,
            matched,
        }))
    }

    /// The image's features and their ideal-pinhole pixels, and the time that took.
    fn query(&self, image: Gray<'_>, camera: &Camera) -> Result<(Query, Duration), RelocError> {
        if image.width != camera.width as usize || image.height != camera.height as usize {
            return Err(RelocError::Size {
                got_w: image.width,
                got_h: image.height,
                want_w: camera.width,
                want_h: camera.height,
            });
        }
        let t0 = Instant::now();
        let features = ORB.with(|cell| -> Result<Features, VisionError> {
            let mut slot = cell.borrow_mut();
            if slot
                .as_ref()
                .is_none_or(|o| *o.options() != self.options.orb)
            {
                *slot = Some(Orb::new(self.options.orb)?);
            }
            match slot.as_mut() {
                Some(orb) => orb.extract(image),
                None => Ok(Features::default()),
            }
        })?;
        let ideal_px = features
            .keypoints
            .iter()
            .map(|k| {
                let (x, y) = camera.undistort_point(k.x_px as f64, k.y_px as f64);
                (camera.fx * x + camera.cx, camera.fy * y + camera.cy)
            })
            .collect();
        Ok((Query { ideal_px, features }, t0.elapsed()))
    }

    /// The landmarks seen by `keyframes` and their neighbours in the map's order.
    fn landmarks_around(&self, keyframes: &[(u32, f32)]) -> Vec<u32> {
        let (map, o) = (&*self.map, &self.options);
        let n_kf = map.keyframes.len();
        let mut kfs: Vec<usize> = keyframes
            .iter()
            .flat_map(|&(k, _)| {
                (k as usize).saturating_sub(o.neighbours)
                    ..=(k as usize + o.neighbours).min(n_kf - 1)
            })
            .collect();
        kfs.sort_unstable();
        kfs.dedup();
        let mut landmarks: Vec<u32> = kfs
            .iter()
            .flat_map(|&k| map.keyframes[k].landmarks.iter().copied())
            .filter(|&l| l != NO_LANDMARK)
            .collect();
        landmarks.sort_unstable();
        landmarks.dedup();
        landmarks
    }

    fn solve(&self, q: &Query, camera: &Camera) -> Result<Localization, RelocError> {
        let o = &self.options;
        let map = &*self.map;
        let mut times = StageTimes::default();
        let lost = |times, matches, best| Localization {
            world_from_camera: None,
            quality: Quality::Lost,
            inliers: 0,
            matches,
            features: q.features.keypoints.len(),
            best_keyframe: best,
            tracked: false,
            times,
            matched: Vec::new(),
        };

        let t = Instant::now();
        let (bow, nodes) = map
            .vocabulary
            .transform(&q.features.descriptors, map.node_depth);
        let mut candidates = map.retrieve(&bow, o.candidates);
        // Only keyframes that look nearly as alike as the best: a far-away view that shares some
        // words adds few true matches and, where the map's poses disagree a little between
        // distant views, pulls the pose.
        if let Some(&(_, top)) = candidates.first() {
            candidates.retain(|&(_, s)| s >= o.min_score_ratio * top);
        }
        times.retrieve = t.elapsed();
        let best = candidates.first().copied();

        // Direct-index matching against each candidate: query feature -> (landmark, distance).
        let t = Instant::now();
        let mut by_node: Vec<(u32, usize)> =
            nodes.iter().enumerate().map(|(i, &n)| (n, i)).collect();
        by_node.sort_unstable();
        let mut matched: Vec<(u32, u32)> = vec![(NO_LANDMARK, u32::MAX); q.ideal_px.len()];
        for &(kf_id, _) in &candidates {
            let kf = &map.keyframes[kf_id as usize];
            let mut kf_nodes: Vec<(u32, usize)> = (0..kf.keypoints.len())
                .filter(|&i| kf.landmarks[i] != NO_LANDMARK)
                .map(|i| (kf.nodes[i], i))
                .collect();
            kf_nodes.sort_unstable();
            let mut found: Vec<(usize, usize, u32)> = Vec::new(); // (query, kf keypoint, distance)
            let (mut a, mut b) = (0, 0);
            while a < by_node.len() && b < kf_nodes.len() {
                let (na, nb) = (by_node[a].0, kf_nodes[b].0);
                if na < nb {
                    a += 1;
                    continue;
                }
                if nb < na {
                    b += 1;
                    continue;
                }
                let a_end = a + by_node[a..].iter().take_while(|x| x.0 == na).count();
                let b_end = b + kf_nodes[b..].iter().take_while(|x| x.0 == na).count();
                for &(_, qi) in &by_node[a..a_end] {
                    let (mut d1, mut d2, mut j1) = (u32::MAX, u32::MAX, usize::MAX);
                    for &(_, kj) in &kf_nodes[b..b_end] {
                        let d = hamming(&q.features.descriptors[qi], &kf.descriptors[kj]);
                        if d < d1 {
                            (d2, d1, j1) = (d1, d, kj);
                        } else if d < d2 {
                            d2 = d;
                        }
                    }
                    if d1 <= o.max_hamming && (d2 == u32::MAX || (d1 as f32) < o.ratio * d2 as f32)
                    {
                        found.push((qi, j1, d1));
                    }
                }
                (a, b) = (a_end, b_end);
            }
            // Orientation consistency: keep the three dominant rotation bins.
            let mut hist = [0usize; 30];
            for &(qi, kj, _) in &found {
                hist[angle_bin(kf.keypoints[kj].angle_deg - q.features.keypoints[qi].angle_deg)] +=
                    1;
            }
            let mut order: Vec<usize> = (0..30).collect();
            order.sort_by_key(|&i| std::cmp::Reverse(hist[i]));
            let max = hist[order[0]];
            let keep: Vec<usize> = order
                .into_iter()
                .take(3)
                .filter(|&i| hist[i] * 10 >= max)
                .collect();
            for (qi, kj, d) in found {
                if !keep.contains(&angle_bin(
                    kf.keypoints[kj].angle_deg - q.features.keypoints[qi].angle_deg,
                )) {
                    continue;
                }
                if d < matched[qi].1 {
                    matched[qi] = (kf.landmarks[kj], d);
                }
            }
        }
        // One query feature per landmark.
        let mut owner: std::collections::HashMap<u32, (usize, u32)> =
            std::collections::HashMap::new();
        for (qi, &(l, d)) in matched.iter().enumerate() {
            if l != NO_LANDMARK && owner.get(&l).is_none_or(|&(_, od)| d < od) {
                owner.insert(l, (qi, d));
            }
        }
        let mut pairs: Vec<(usize, u32)> = owner.into_iter().map(|(l, (qi, _))| (qi, l)).collect();
        // A fixed order keeps RANSAC's draws, and so the result, the same from run to run.
        pairs.sort_unstable();
        times.matching = t.elapsed();

        let t = Instant::now();
        let Some((pose, matched)) =
            self.verify(q, camera, &pairs, &self.landmarks_around(&candidates))?
        else {
            times.pnp = t.elapsed();
            return Ok(lost(times, pairs.len(), best));
        };
        times.pnp = t.elapsed();
        let inliers = matched.len();
        let quality = if inliers >= o.good_inliers {
            Quality::Good
        } else if inliers >= o.min_inliers {
            Quality::Weak
        } else {
            return Ok(Localization {
                inliers,
                ..lost(times, pairs.len(), best)
            });
        };
        Ok(Localization {
            world_from_camera: Some(pose.inverse()),
            quality,
            inliers,
            matches: pairs.len(),
            features: q.features.keypoints.len(),
            best_keyframe: best,
            tracked: false,
            times,
            matched,
        })
    }

    /// RANSAC over the (query feature, landmark) `pairs`, then the guided search over
    /// `landmarks` ([`Relocalizer::landmarks_around`] the keyframes the pairs came from):
    /// `T_camera_world` and its inlier pairs, or None with no consensus.
    fn verify(
        &self,
        q: &Query,
        camera: &Camera,
        pairs: &[(usize, u32)],
        landmarks: &[u32],
    ) -> Result<Option<Solved>, RelocError> {
        let (o, map) = (&self.options, &*self.map);
        let points: Vec<Vector3<f64>> = pairs
            .iter()
            .map(|&(_, l)| map.landmarks[l as usize].position())
            .collect();
        let pixels: Vec<(f64, f64)> = pairs.iter().map(|&(qi, _)| q.ideal_px[qi]).collect();
        let sigmas: Vec<f64> = pairs
            .iter()
            .map(|&(qi, _)| level_scale(&o.orb, q.features.keypoints[qi].octave) as f64)
            .collect();
        let pinhole = pinhole_of(camera);
        let Some(solution) = vision::solve_pnp_ransac(
            &points,
            &pixels,
            &sigmas,
            &pinhole,
            &o.pnp,
            o.min_inliers.min(12),
        )?
        else {
            return Ok(None);
        };
        let start_inliers = solution
            .inliers
            .iter()
            .map(|&i| (pairs[i].0 as u32, pairs[i].1))
            .collect();
        self.guided(
            q,
            camera,
            &pinhole,
            landmarks,
            solution.camera_from_world,
            start_inliers,
        )
        .map(Some)
    }

    /// Projects `landmarks` with the RANSAC pose,
    /// matches them to nearby query features, and refines on the inliers (twice).
    fn guided(
        &self,
        q: &Query,
        camera: &Camera,
        pinhole: &Pinhole,
        landmarks: &[u32],
        start: Pose3,
        start_inliers: Vec<(u32, u32)>,
    ) -> Result<Solved, RelocError> {
        let o = &self.options;
        let map = &*self.map;

        let grid = PixelGrid::new(camera.width, camera.height, q.ideal_px.iter().copied());
        let scales: Vec<f64> = (0..=255u8)
            .map(|l| level_scale(&o.orb, l.min(o.orb.levels)) as f64)
            .collect();
        let scale = |octave: u8| scales[octave as usize];
        // Each query keypoint's squared search radius, looked up once rather than per landmark.
        let radius2: Vec<f64> = q
            .features
            .keypoints
            .iter()
            .map(|k| (o.guided_radius_px * scale(k.octave)).powi(2))
            .collect();
        let mut pose = start;
        let mut inliers = start_inliers;
        for _round in 0..2 {
            let mut best_for: Vec<(u32, u32)> = vec![(u32::MAX, NO_LANDMARK); q.ideal_px.len()];
            for &l in landmarks {
                let lm = &map.landmarks[l as usize];
                let Some((u, v)) = pinhole.project(pose.transform_point(lm.position())) else {
                    continue;
                };
                if u < 0.0 || v < 0.0 || u >= camera.width as f64 || v >= camera.height as f64 {
                    continue;
                }
                let reach = o.guided_radius_px * scale(o.orb.levels - 1);
                let mut best = (u32::MAX, usize::MAX);
                for i in grid.near(u, v, reach) {
                    let (x, y) = q.ideal_px[i];
                    if (x - u).powi(2) + (y - v).powi(2) > radius2[i] {
                        continue;
                    }
                    let d = hamming(&q.features.descriptors[i], &lm.descriptor);
                    if d < best.0 {
                        best = (d, i);
                    }
                }
                if best.0 <= o.max_hamming && best.0 < best_for[best.1].0 {
                    best_for[best.1] = (best.0, l);
                }
            }
            let pairs: Vec<(usize, u32)> = best_for
                .iter()
                .enumerate()
                .filter(|(_, b)| b.1 != NO_LANDMARK)
                .map(|(i, b)| (i, b.1))
                .collect();
            let points: Vec<Vector3<f64>> = pairs
                .iter()
                .map(|&(_, l)| map.landmarks[l as usize].position())
                .collect();
            let pixels: Vec<(f64, f64)> = pairs.iter().map(|&(i, _)| q.ideal_px[i]).collect();
            let sigmas: Vec<f64> = pairs
                .iter()
                .map(|&(i, _)| scale(q.features.keypoints[i].octave))
                .collect();
            let chosen = vision::inliers(&pose, &points, &pixels, &sigmas, pinhole, o.pnp.chi2);
            if chosen.len() < 6 {
                break;
            }
            pose = vision::refine(&points, &pixels, &sigmas, &chosen, pinhole, &pose);
            inliers = vision::inliers(&pose, &points, &pixels, &sigmas, pinhole, o.pnp.chi2)
                .into_iter()
                .map(|i| (pairs[i].0 as u32, pairs[i].1))
                .collect();
        }
        Ok((pose, inliers))
    }
}

/// The pose at `t_s` moving on from `(t1, p1)` as it moved from `(t0, p0)`: constant linear and
/// angular velocity (in the world frame).
fn extrapolate((t0, p0): (f64, &Pose3), (t1, p1): (f64, &Pose3), t_s: f64) -> Pose3 {
    let k = (t_s - t1) / (t1 - t0);
    let turn = UnitQuaternion::from_matrix(&(p1.rotation * p0.rotation.transpose()));
    Pose3 {
        rotation: turn.powf(k).to_rotation_matrix().into_inner() * p1.rotation,
        translation_m: p1.translation_m + (p1.translation_m - p0.translation_m) * k,
    }
}

/// How a drone's pictures are turned into poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Estimator {
    /// Every picture solved on its own, with no state between pictures (the paper's way).
    PerFrame,
    /// From the pose the last fixes predict ([`Tracker`]), falling back to the per-frame solve.
    #[default]
    Tracking,
}

impl std::str::FromStr for Estimator {
    type Err = String;
    fn from_str(s: &str) -> Result<Estimator, String> {
        match s {
            "per-frame" => Ok(Estimator::PerFrame),
            "tracking" => Ok(Estimator::Tracking),
            other => Err(format!("unknown estimator {other:?} (per-frame, tracking)")),
        }
    }
}

/// A constant-velocity Kalman filter on a camera's position, one fix after another: each fix
/// is weighed against where the last ones say the camera is by now. Single fixes scatter by a
/// centimetre or two, mostly independently from one picture to the next (the landmarks
/// matched change), so averaging them along the motion cuts that; a fix that disagrees past
/// the gate, or one after a long gap, restarts it.
#[derive(Debug, Clone, Copy)]
pub struct PositionFilter {
    /// One fix's error, per axis.
    pub fix_sigma_m: f64,
    /// The white acceleration the motion may have (m^2/s^3): larger follows turns sooner and
    /// smooths less. The default is a drone flying letters: about 0.3 m/s^2 for a second at
    /// each corner.
    pub acceleration_density: f64,
    /// A fix more than this long (seconds) after the last one restarts the filter.
    pub max_gap_s: f64,
    state: Option<FilterState>,
}

#[derive(Debug, Clone, Copy)]
struct FilterState {
    stamp_s: f64,
    position_m: Vector3<f64>,
    velocity_m_s: Vector3<f64>,
    /// Covariance of (position, velocity), the same on every axis.
    covariance: nalgebra::Matrix2<f64>,
}

/// A fix further than this many sigmas from the prediction (three axes together) restarts the
/// filter: the drone was knocked, or the fix before was wrong.
const FILTER_GATE_CHI2: f64 = 16.3;

impl Default for PositionFilter {
    fn default() -> Self {
        PositionFilter {
            fix_sigma_m: 0.012,
            acceleration_density: 0.05,
            max_gap_s: 0.5,
            state: None,
        }
    }
}

impl PositionFilter {
    fn restart(&mut self, stamp_s: f64, position_m: Vector3<f64>) {
        self.state = Some(FilterState {
            stamp_s,
            position_m,
            velocity_m_s: Vector3::zeros(),
            covariance: nalgebra::Matrix2::new(self.fix_sigma_m.powi(2), 0.0, 0.0, 1.0),
        });
    }

    /// Where the filter puts the camera at `stamp_s`, if its state is recent enough.
    pub fn predict(&self, stamp_s: f64) -> Option<Vector3<f64>> {
        let s = self.state?;
        let dt = stamp_s - s.stamp_s;
        (0.0..=self.max_gap_s)
            .contains(&dt)
            .then(|| s.position_m + s.velocity_m_s * dt)
    }

    /// Takes the fix `position_m` at `stamp_s` (in time order) and returns the filtered
    /// position.
    pub fn update(&mut self, stamp_s: f64, position_m: Vector3<f64>) -> Vector3<f64> {
        let Some(s) = self.state else {
            self.restart(stamp_s, position_m);
            return position_m;
        };
        let dt = stamp_s - s.stamp_s;
        if !(dt > 0.0 && dt <= self.max_gap_s) {
            self.restart(stamp_s, position_m);
            return position_m;
        }
        let f = nalgebra::Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = self.acceleration_density
            * nalgebra::Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt);
        let p = f * s.covariance * f.transpose() + q;
        let predicted = s.position_m + s.velocity_m_s * dt;
        let r = position_m - predicted;
        let innovation = p[(0, 0)] + self.fix_sigma_m.powi(2);
        if r.norm_squared() / innovation > FILTER_GATE_CHI2 {
            self.restart(stamp_s, position_m);
            return position_m;
        }
        let k = nalgebra::Vector2::new(p[(0, 0)], p[(1, 0)]) / innovation;
        let filtered = predicted + r * k[0];
        self.state = Some(FilterState {
            stamp_s,
            position_m: filtered,
            velocity_m_s: s.velocity_m_s + r * k[1],
            covariance: (nalgebra::Matrix2::identity()
                - nalgebra::Matrix2::new(k[0], 0.0, k[1], 0.0))
                * p,
        });
        filtered
    }
}

/// One camera's relocalization, picture after picture. With [`Estimator::Tracking`] each
/// picture's pose is predicted from the last fixes at constant velocity and
/// [`Relocalizer::track`]ed from there, which falls back to the per-frame solve, and its
/// position is filtered along the motion ([`PositionFilter`]); with no fix for `max_gap_s` the
/// prediction is dropped and pictures are solved on their own until one localizes. With
/// [`Estimator::PerFrame`] every picture is solved on its own and published as it is.
pub struct Tracker {
    relocalizer: Arc<Relocalizer>,
    estimator: Estimator,
    /// `(stamp_s, T_world_camera)` of the last fix and the one before.
    last: Option<(f64, Pose3)>,
    before: Option<(f64, Pose3)>,
    /// With no fix for this long (seconds), pictures are solved on their own again.
    pub max_gap_s: f64,
    /// Smooths the tracked positions ([`Estimator::Tracking`] only).
    pub filter: PositionFilter,
}

impl Tracker {
    /// With [`Estimator::PerFrame`] it never predicts: every frame is solved on its own.
    pub fn new(relocalizer: Arc<Relocalizer>, estimator: Estimator) -> Tracker {
        Tracker {
            relocalizer,
            estimator,
            last: None,
            before: None,
            max_gap_s: 0.5,
            filter: PositionFilter::default(),
        }
    }

    /// Where the camera should be at `stamp_s` (`T_world_camera`), if a recent fix says.
    pub fn predict(&self, stamp_s: f64) -> Option<Pose3> {
        if self.estimator == Estimator::PerFrame {
            return None;
        }
        let (t1, p1) = self.last?;
        let ahead = stamp_s - t1;
        if !(0.0..=self.max_gap_s).contains(&ahead) {
            return None;
        }
        let Some((t0, p0)) = self
            .before
            .filter(|(t0, _)| t1 - t0 > 1e-6 && t1 - t0 <= self.max_gap_s)
        else {
            return Some(p1);
        };
        let mut p = extrapolate((t0, &p0), (t1, &p1), stamp_s);
        if let Some(at) = self.filter.predict(stamp_s) {
            p.translation_m = at;
        }
        Some(p)
    }

    /// Localizes the frame taken at `stamp_s` (frames in time order) and remembers the fix.
    pub fn next(
        &mut self,
        image: Gray<'_>,
        camera: &Camera,
        stamp_s: f64,
    ) -> Result<Localization, RelocError> {
        let mut r = match self.predict(stamp_s) {
            Some(world_from_camera) => {
                self.relocalizer
                    .track(image, camera, &world_from_camera.inverse())?
            }
            None => self.relocalizer.localize(image, camera)?,
        };
        if let Some(p) = r.world_from_camera.as_mut() {
            if self.estimator == Estimator::Tracking {
                p.translation_m = self.filter.update(stamp_s, p.translation_m);
            }
            self.before = self.last;
            self.last = Some((stamp_s, *p));
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prediction_goes_on_at_the_last_linear_and_angular_velocity() {
        let yawed = |deg: f64, x: f64| Pose3 {
            rotation: nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
                .into_inner(),
            translation_m: Vector3::new(x, 0.0, 1.0),
        };
        let (a, b) = (yawed(30.0, 0.5), yawed(40.0, 0.6));
        let p = extrapolate((2.0, &a), (2.1, &b), 2.25);
        let want = yawed(55.0, 0.75);
        assert!((p.rotation - want.rotation).norm() < 1e-9);
        assert!((p.translation_m - want.translation_m).norm() < 1e-9);
    }

    /// Deterministic noise, uniform in [-1, 1) (splitmix64 of `k`).
    fn noise(k: u64) -> f64 {
        let mut x = k.wrapping_add(0x9e37_79b9_7f4a_7c15);
        x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        x ^= x >> 31;
        ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn the_filter_cuts_the_scatter_of_fixes_along_a_steady_motion_without_lag_and_restarts_on_a_jump(
    ) {
        let mut f = PositionFilter::default();
        let (mut raw, mut filtered, mut along) = (Vec::new(), Vec::new(), 0.0);
        for k in 0..200u64 {
            let t = k as f64 * 0.1;
            let truth = Vector3::new(0.3 * t, 1.0, 1.2);
            // Uniform noise of 2 cm half-width: a sigma of 1.15 cm per axis.
            let fix = truth + Vector3::new(noise(3 * k), noise(3 * k + 1), noise(3 * k + 2)) * 0.02;
            let out = f.update(t, fix);
            if k >= 20 {
                raw.push((fix - truth).norm_squared());
                filtered.push((out - truth).norm_squared());
                along += (out - truth).x / 180.0;
            }
        }
        let rms = |v: &[f64]| (v.iter().sum::<f64>() / v.len() as f64).sqrt();
        // The steady-state gain at 10 Hz leaves 0.81 of the scatter (Kalman's P against R).
        assert!(
            rms(&filtered) < 0.85 * rms(&raw),
            "{} vs {}",
            rms(&filtered),
            rms(&raw)
        );
        // At a steady 0.3 m/s it does not trail behind.
        assert!(along.abs() < 0.002, "{along}");
        // Half a metre off: not averaged in, the filter starts again from it.
        let jumped = Vector3::new(6.0, 1.5, 1.2);
        assert_eq!(f.update(20.0, jumped), jumped);
        // So does the first fix after a gap.
        let later = Vector3::new(6.0, 1.5, 1.0);
        assert_eq!(f.update(21.0, later), later);
        assert_eq!(f.predict(21.2), Some(later));
        assert_eq!(f.predict(22.0), None);
    }

    #[test]
    fn orientation_differences_fall_in_thirty_bins_of_twelve_degrees() {
        assert_eq!(angle_bin(0.0), 0);
        assert_eq!(angle_bin(11.9), 0);
        assert_eq!(angle_bin(12.0), 1);
        // Negative differences wrap: -1 degree is 359.
        assert_eq!(angle_bin(-1.0), 29);
        assert_eq!(angle_bin(359.99), 29);
        assert_eq!(angle_bin(720.0 + 25.0), 2);
    }
}
