//! The SLAM's own map while it runs: keyframes with their measured features, landmarks with
//! their observations and counters, covisibility, and matching by projection.

use crate::optimize::{Lens, Measurement};
use geometry::rigid::Pose3;
use map::build::MeasuredFeature;
use map::vocabulary::{BowVector, Vocabulary};
use map::NO_LANDMARK;
use nalgebra::Vector3;
use vision::{distinct_nearest, Descriptor, OrbOptions, PixelGrid};

pub(crate) struct Kf {
    pub stamp_s: f64,
    pub index: u32,
    pub camera_from_world: Pose3,
    pub features: Vec<MeasuredFeature>,
    pub measurements: Vec<Measurement>,
    /// The landmark each feature observes, or [`NO_LANDMARK`].
    pub landmarks: Vec<u32>,
    pub bow: BowVector,
    /// Culled: the keyframe it now hangs from and `T_camera_parent`. It observes nothing, and
    /// its pose is its parent's moved by that ([`Graph::pose`]).
    pub parent: Option<(u32, Pose3)>,
}

pub(crate) struct Lm {
    pub position_w: Vector3<f64>,
    pub descriptor: Descriptor,
    pub observations: Vec<(u32, u32)>,
    /// The keyframe that created it: a loop correction moves it with that keyframe.
    pub first_kf: u32,
    /// Frames it should have been seen in, and frames it was matched in.
    pub visible: u32,
    pub found: u32,
    pub bad: bool,
    /// Distance from the creating camera times its keypoint's level scale: the distance at
    /// which it would be seen at level 0, from which a view predicts its pyramid level.
    pub scale_distance_m: f64,
    /// The landmark it was merged into, if it was.
    pub merged_into: Option<u32>,
}

#[derive(Default)]
pub(crate) struct Graph {
    pub keyframes: Vec<Kf>,
    pub landmarks: Vec<Lm>,
    pub vocabulary: Option<Vocabulary>,
}

/// A landmark offered to a projection search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate {
    pub id: u32,
    pub position_w: Vector3<f64>,
    pub descriptor: Descriptor,
    pub scale_distance_m: f64,
}

/// Largest Hamming distance of a match by projection, and the second-best ratio it must beat.
pub(crate) const MATCH_HAMMING: u32 = 50;
pub(crate) const MATCH_RATIO: f64 = 0.8;

pub(crate) fn measurement(f: &MeasuredFeature, lens: &Lens, scale: f64) -> Measurement {
    let (u, v) = (f.ideal_px[0], f.ideal_px[1]);
    Measurement {
        u,
        v,
        ur: f.point_camera.map(|p| u - lens.bf / p.z),
        information: 1.0 / (scale * scale),
    }
}

/// The pyramid level a landmark should appear at from `distance_m` (ORB-SLAM's scale
/// prediction).
pub(crate) fn predicted_level(orb: &OrbOptions, scale_distance_m: f64, distance_m: f64) -> u8 {
    let level = (scale_distance_m / distance_m.max(1e-6)).ln() / (orb.scale_factor as f64).ln();
    level.round().clamp(0.0, (orb.levels - 1) as f64) as u8
}

/// Matches candidates to the free features (`matched[i] == NO_LANDMARK`) near where `pose`
/// projects them: at the pyramid level its distance predicts (give or take one), within
/// `radius_px` times that level's scale, agreeing in depth where the feature has one, the best
/// descriptor within [`MATCH_HAMMING`] and clearly better than the second. Returns the matches
/// made and, per candidate, whether it projected into the image.
#[allow(clippy::too_many_arguments)]
pub(crate) fn search_by_projection(
    orb: &OrbOptions,
    lens: &Lens,
    size: (u32, u32),
    features: &[MeasuredFeature],
    measurements: &[Measurement],
    grid: &PixelGrid,
    pose: &Pose3,
    candidates: &[Candidate],
    radius_px: f64,
    ratio: f64,
    matched: &mut [u32],
) -> (usize, Vec<bool>) {
    let mut best_for: Vec<(u32, usize)> = vec![(u32::MAX, usize::MAX); features.len()];
    let mut visible = vec![false; candidates.len()];
    let max_reach = radius_px * vision::level_scale(orb, orb.levels - 1) as f64;
    for (c, cand) in candidates.iter().enumerate() {
        let p_c = pose.transform_point(cand.position_w);
        let Some((u, v)) = lens.pinhole.project(p_c) else {
            continue;
        };
        if p_c.z < 0.05 || u < 0.0 || v < 0.0 || u >= size.0 as f64 || v >= size.1 as f64 {
            continue;
        }
        visible[c] = true;
        let ur_pred = u - lens.bf / p_c.z;
        let level = predicted_level(orb, cand.scale_distance_m, p_c.norm());
        // Coarse levels widen the window, but not past twice the base radius: past that the
        // grid cells hold hundreds of features and the prediction is wrong anyway.
        let reach = (radius_px * vision::level_scale(orb, level) as f64).min(2.0 * radius_px);
        let near = grid.near(u, v, reach.min(max_reach)).filter(|&i| {
            let m = &measurements[i];
            matched[i] == NO_LANDMARK
                && (features[i].keypoint.octave as i32 - level as i32).abs() <= 1
                && (m.u - u).powi(2) + (m.v - v).powi(2) <= reach * reach
                && m.ur.is_none_or(|ur| (ur - ur_pred).abs() <= reach)
        });
        let Some((best_i, best)) = distinct_nearest(
            &cand.descriptor,
            near.map(|i| (i, &features[i].descriptor)),
            MATCH_HAMMING,
            ratio,
        ) else {
            continue;
        };
        if best < best_for[best_i].0 {
            best_for[best_i] = (best, c);
        }
    }
    let mut made = 0;
    for (i, &(h, c)) in best_for.iter().enumerate() {
        if h != u32::MAX {
            matched[i] = candidates[c].id;
            made += 1;
        }
    }
    (made, visible)
}

/// Brute-force descriptor matching of `features` against `(landmark, descriptor)` pairs, with
/// Lowe's ratio; one feature per landmark. Returns `(feature, landmark)` pairs.
pub(crate) fn match_descriptors(
    features: &[MeasuredFeature],
    targets: &[(u32, Descriptor)],
    max_hamming: u32,
    ratio: f64,
) -> Vec<(usize, u32)> {
    let mut best_for_target: Vec<(u32, usize)> = vec![(u32::MAX, usize::MAX); targets.len()];
    for (i, f) in features.iter().enumerate() {
        let Some((best_t, best)) = distinct_nearest(
            &f.descriptor,
            targets.iter().enumerate().map(|(t, (_, d))| (t, d)),
            max_hamming,
            ratio,
        ) else {
            continue;
        };
        if best < best_for_target[best_t].0 {
            best_for_target[best_t] = (best, i);
        }
    }
    best_for_target
        .iter()
        .enumerate()
        .filter(|(_, (h, _))| *h != u32::MAX)
        .map(|(t, &(_, i))| (i, targets[t].0))
        .collect()
}

pub(crate) fn grid_of(size: (u32, u32), features: &[MeasuredFeature]) -> PixelGrid {
    PixelGrid::new(
        size.0,
        size.1,
        features.iter().map(|f| (f.ideal_px[0], f.ideal_px[1])),
    )
}

impl Graph {
    /// The good landmark `l` is now (following merges); `None` if it was culled.
    pub fn resolve(&self, mut l: u32) -> Option<u32> {
        for _ in 0..64 {
            let lm = self.landmarks.get(l as usize)?;
            if !lm.bad {
                return Some(l);
            }
            l = lm.merged_into?;
        }
        None
    }

    /// `T_camera_world` of keyframe `k`; a culled one is placed by the keyframe it hangs from.
    pub fn pose(&self, k: u32) -> Pose3 {
        let mut k = k as usize;
        let mut camera_from = Pose3::identity();
        for _ in 0..self.keyframes.len() {
            match self.keyframes[k].parent {
                Some((p, camera_from_parent)) => {
                    camera_from = camera_from.compose(&camera_from_parent);
                    k = p as usize;
                }
                None => break,
            }
        }
        camera_from.compose(&self.keyframes[k].camera_from_world)
    }

    pub fn is_culled(&self, k: u32) -> bool {
        self.keyframes[k as usize].parent.is_some()
    }

    /// Culls keyframe `k` (ORB-SLAM's keyframe culling): it lets go of its landmarks and
    /// hangs from `parent`, the keyframe sharing most of them.
    pub fn cull_keyframe(&mut self, k: u32, parent: u32) {
        let camera_from_parent = self.pose(k).compose(&self.pose(parent).inverse());
        let seen: Vec<u32> = self.keyframes[k as usize]
            .landmarks
            .iter()
            .copied()
            .filter(|&l| l != NO_LANDMARK)
            .collect();
        for l in seen {
            self.erase_observation(l, k);
        }
        let kf = &mut self.keyframes[k as usize];
        kf.bow = BowVector::new();
        kf.parent = Some((parent, camera_from_parent));
    }

    /// Keyframes sharing landmarks with `kf`, most shared first.
    pub fn covisible(&self, kf: u32) -> Vec<(u32, usize)> {
        let mut count = vec![0usize; self.keyframes.len()];
        for &l in &self.keyframes[kf as usize].landmarks {
            if l == NO_LANDMARK || self.landmarks[l as usize].bad {
                continue;
            }
            for &(k, _) in &self.landmarks[l as usize].observations {
                count[k as usize] += 1;
            }
        }
        count[kf as usize] = 0;
        let mut out: Vec<(u32, usize)> = count
            .into_iter()
            .enumerate()
            .filter(|(_, c)| *c > 0)
            .map(|(k, c)| (k as u32, c))
            .collect();
        out.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        out
    }

    /// The `n` keyframes most covisible with `kf`: its local window.
    pub fn covisible_window(&self, kf: u32, n: usize) -> Vec<u32> {
        self.covisible(kf)
            .into_iter()
            .take(n)
            .map(|c| c.0)
            .collect()
    }

    /// The good landmarks the given keyframes observe, each once.
    pub fn candidates_of(&self, keyframes: &[u32]) -> Vec<Candidate> {
        let mut seen = vec![false; self.landmarks.len()];
        let mut out = Vec::new();
        for &k in keyframes {
            for &l in &self.keyframes[k as usize].landmarks {
                if l == NO_LANDMARK || seen[l as usize] || self.landmarks[l as usize].bad {
                    continue;
                }
                seen[l as usize] = true;
                let lm = &self.landmarks[l as usize];
                out.push(Candidate {
                    id: l,
                    position_w: lm.position_w,
                    descriptor: lm.descriptor,
                    scale_distance_m: lm.scale_distance_m,
                });
            }
        }
        out
    }

    pub fn add_observation(&mut self, l: u32, kf: u32, feature: u32) {
        self.landmarks[l as usize].observations.push((kf, feature));
        self.keyframes[kf as usize].landmarks[feature as usize] = l;
    }

    pub fn erase_observation(&mut self, l: u32, kf: u32) {
        let lm = &mut self.landmarks[l as usize];
        if let Some(pos) = lm.observations.iter().position(|&(k, _)| k == kf) {
            let (_, f) = lm.observations.swap_remove(pos);
            self.keyframes[kf as usize].landmarks[f as usize] = NO_LANDMARK;
        }
        if lm.observations.is_empty() {
            lm.bad = true;
        }
    }

    /// Marks a landmark bad and detaches it from every keyframe.
    pub fn discard(&mut self, l: u32) {
        let obs = std::mem::take(&mut self.landmarks[l as usize].observations);
        for (k, f) in obs {
            self.keyframes[k as usize].landmarks[f as usize] = NO_LANDMARK;
        }
        self.landmarks[l as usize].bad = true;
    }

    /// Folds landmark `gone` into `kept`: its observations move over (where the keyframe does
    /// not already see `kept`), its counters add up.
    pub fn merge(&mut self, kept: u32, gone: u32) {
        if kept == gone {
            return;
        }
        let obs = std::mem::take(&mut self.landmarks[gone as usize].observations);
        for (k, f) in obs {
            let already = self.landmarks[kept as usize]
                .observations
                .iter()
                .any(|&(kk, _)| kk == k);
            if already {
                self.keyframes[k as usize].landmarks[f as usize] = NO_LANDMARK;
            } else {
                self.add_observation(kept, k, f);
            }
        }
        let (v, fnd) = {
            let g = &mut self.landmarks[gone as usize];
            g.bad = true;
            g.merged_into = Some(kept);
            (g.visible, g.found)
        };
        let k = &mut self.landmarks[kept as usize];
        k.visible += v;
        k.found += fnd;
        self.update_descriptor(kept);
    }

    /// The landmark's descriptor becomes the medoid of its observations' descriptors.
    pub fn update_descriptor(&mut self, l: u32) {
        let descriptors: Vec<Descriptor> = self.landmarks[l as usize]
            .observations
            .iter()
            .map(|&(k, f)| self.keyframes[k as usize].features[f as usize].descriptor)
            .collect();
        if !descriptors.is_empty() {
            self.landmarks[l as usize].descriptor = map::build::medoid(&descriptors);
        }
    }

    /// Makes feature `i` of keyframe `kf` observe landmark `l`: a free feature gains the
    /// observation, one that sees another landmark has the two merged (the better-observed
    /// kept). Whether anything changed.
    pub fn attach(&mut self, kf: u32, i: u32, l: u32) -> bool {
        if self.landmarks[l as usize].bad {
            return false;
        }
        let current = self.keyframes[kf as usize].landmarks[i as usize];
        if current == NO_LANDMARK {
            if self.landmarks[l as usize]
                .observations
                .iter()
                .any(|&(k, _)| k == kf)
            {
                return false;
            }
            self.add_observation(l, kf, i);
            return true;
        }
        if current == l || self.landmarks[current as usize].bad {
            return false;
        }
        if self.landmarks[l as usize].observations.len()
            >= self.landmarks[current as usize].observations.len()
        {
            self.merge(l, current);
        } else {
            self.merge(current, l);
        }
        true
    }

    /// Projects `candidates` into keyframe `kf` and fuses: a feature with no landmark gains the
    /// observation, one whose landmark differs has the two merged (the better-observed kept).
    pub fn fuse(
        &mut self,
        orb: &OrbOptions,
        lens: &Lens,
        size: (u32, u32),
        kf: u32,
        candidates: &[Candidate],
    ) -> usize {
        let k = &self.keyframes[kf as usize];
        let pose = k.camera_from_world;
        let grid = grid_of(size, &k.features);
        let mut matched = vec![NO_LANDMARK; k.features.len()];
        let already: std::collections::HashSet<u32> = k
            .landmarks
            .iter()
            .copied()
            .filter(|&l| l != NO_LANDMARK)
            .collect();
        let fresh: Vec<Candidate> = candidates
            .iter()
            .filter(|c| !already.contains(&c.id) && !self.landmarks[c.id as usize].bad)
            .copied()
            .collect();
        search_by_projection(
            orb,
            lens,
            size,
            &k.features,
            &k.measurements,
            &grid,
            &pose,
            &fresh,
            3.0,
            MATCH_RATIO,
            &mut matched,
        );
        let mut fused = 0;
        for (i, &l) in matched.iter().enumerate() {
            if l != NO_LANDMARK && self.attach(kf, i as u32, l) {
                fused += 1;
            }
        }
        fused
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn keyframe(x_m: f64, features: usize) -> Kf {
        let feature = MeasuredFeature {
            keypoint: vision::Keypoint {
                x_px: 0.0,
                y_px: 0.0,
                angle_deg: 0.0,
                octave: 0,
            },
            ideal_px: [0.0; 2],
            normalized: [0.0; 2],
            descriptor: [0; 32],
            point_camera: None,
        };
        Kf {
            stamp_s: x_m,
            index: 0,
            camera_from_world: Pose3 {
                rotation: Matrix3::identity(),
                translation_m: Vector3::new(-x_m, 0.0, 0.0),
            },
            features: vec![feature; features],
            measurements: Vec::new(),
            landmarks: vec![NO_LANDMARK; features],
            bow: vec![(1, 1.0)],
            parent: None,
        }
    }

    #[test]
    fn a_culled_keyframe_lets_go_of_its_landmarks_and_follows_its_parent() {
        let mut g = Graph::default();
        for x in [0.0, 1.0, 2.0] {
            g.keyframes.push(keyframe(x, 2));
        }
        for _ in 0..2 {
            g.landmarks.push(Lm {
                position_w: Vector3::new(1.0, 0.0, 3.0),
                descriptor: [0; 32],
                observations: Vec::new(),
                first_kf: 0,
                visible: 1,
                found: 1,
                bad: false,
                scale_distance_m: 3.0,
                merged_into: None,
            });
        }
        // Landmark 0 is seen by all three keyframes, landmark 1 by keyframe 1 alone.
        for k in 0..3 {
            g.add_observation(0, k, 0);
        }
        g.add_observation(1, 1, 1);
        assert_eq!(g.covisible(0), vec![(1, 1), (2, 1)]);

        g.cull_keyframe(1, 2);
        assert!(g.is_culled(1) && !g.is_culled(2));
        assert_eq!(g.keyframes[1].landmarks, vec![NO_LANDMARK; 2]);
        assert!(g.keyframes[1].bow.is_empty());
        assert_eq!(g.landmarks[0].observations, vec![(0, 0), (2, 0)]);
        // Seen by nobody now.
        assert!(g.landmarks[1].bad);
        assert_eq!(g.covisible(0), vec![(2, 1)]);
        // Where it was, then wherever its parent goes; and through a culled parent too.
        assert!((g.pose(1).translation_m - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        g.keyframes[2].camera_from_world.translation_m = Vector3::new(-2.5, 0.1, 0.0);
        assert!((g.pose(1).translation_m - Vector3::new(-1.5, 0.1, 0.0)).norm() < 1e-12);
        g.cull_keyframe(2, 0);
        g.keyframes[0].camera_from_world.translation_m = Vector3::new(0.0, 0.0, 1.0);
        assert!((g.pose(2).translation_m - Vector3::new(-2.5, 0.1, 1.0)).norm() < 1e-12);
        assert!((g.pose(1).translation_m - Vector3::new(-1.5, 0.1, 1.0)).norm() < 1e-12);
    }
}
