//! The start of a monocular map: the frames before it are matched to a first view until two
//! views explain each other with enough parallax ([`crate::twoview`]); their points become the
//! first landmarks, at a working scale.

use crate::graph::{Kf, Lm};
use crate::twoview::{self, TwoViewRefusal};
use crate::{FirstView, Initialization, Slam, SlamError, Tracking};
use geometry::rigid::Pose3;
use map::build::MeasuredFeature;
use map::NO_LANDMARK;
use vision::level_scale;

/// A first view needs this many features, and keeps its place while this many still match.
const FIRST_VIEW_MIN: usize = 100;
/// How far (level-0 pixels) a feature is looked for from where it was last matched: the
/// parallax a start needs moves the near points by tens of pixels.
const SEARCH_RADIUS_PX: f64 = 100.0;
/// Descriptor match: within this Hamming distance and under this share of the second best
/// (ORB-SLAM's initializer values).
const MATCH_HAMMING: u32 = 50;
const MATCH_RATIO: f64 = 0.9;

impl Slam {
    /// The first view no longer serves: this frame is tried as the next one.
    fn restart_first_view(
        &mut self,
        stamp_s: f64,
        index: u32,
        features: Vec<MeasuredFeature>,
        measurements: Vec<crate::Measurement>,
    ) -> Result<Tracking, SlamError> {
        self.stats.initialization_tries.restarted += 1;
        self.first_view = None;
        self.initialize_monocular(stamp_s, index, features, measurements)
    }

    pub(crate) fn initialize_monocular(
        &mut self,
        stamp_s: f64,
        index: u32,
        features: Vec<MeasuredFeature>,
        measurements: Vec<crate::Measurement>,
    ) -> Result<Tracking, SlamError> {
        let points = features.len();
        let Some(first) = &mut self.first_view else {
            if points >= FIRST_VIEW_MIN {
                self.first_view = Some(FirstView {
                    stamp_s,
                    index,
                    last_px: features.iter().map(|f| f.ideal_px).collect(),
                    features,
                    measurements,
                });
            }
            return Ok(Tracking::NotInitialized { points });
        };
        let grid = crate::graph::grid_of(self.size, &features);
        // First-view feature -> frame feature, one to one (the nearer descriptor wins).
        let mut best_for: std::collections::HashMap<usize, (u32, usize)> = Default::default();
        for (i, f) in first.features.iter().enumerate() {
            let [u, v] = first.last_px[i];
            let near = grid.near(u, v, SEARCH_RADIUS_PX).filter(|&j| {
                let g = &features[j];
                g.keypoint.octave.abs_diff(f.keypoint.octave) <= 1
                    && (g.ideal_px[0] - u).powi(2) + (g.ideal_px[1] - v).powi(2)
                        <= SEARCH_RADIUS_PX * SEARCH_RADIUS_PX
            });
            if let Some((j, d)) = vision::distinct_nearest(
                &f.descriptor,
                near.map(|j| (j, &features[j].descriptor)),
                MATCH_HAMMING,
                MATCH_RATIO,
            ) {
                let e = best_for.entry(j).or_insert((u32::MAX, usize::MAX));
                if d < e.0 {
                    *e = (d, i);
                }
            }
        }
        let mut matches: Vec<(usize, usize)> =
            best_for.into_iter().map(|(j, (_, i))| (i, j)).collect();
        matches.sort_unstable();
        if matches.len() < FIRST_VIEW_MIN {
            return self.restart_first_view(stamp_s, index, features, measurements);
        }
        for &(i, j) in &matches {
            first.last_px[i] = features[j].ideal_px;
        }
        let pairs: Vec<([f64; 2], [f64; 2])> = matches
            .iter()
            .map(|&(i, j)| (first.features[i].normalized, features[j].normalized))
            .collect();
        let pin = &self.lens.pinhole;
        let two = match twoview::initialize(&pairs, 0.5 * (pin.fx + pin.fy), &self.options.two_view)
        {
            Ok(t) => t,
            Err(r) => {
                let tries = &mut self.stats.initialization_tries;
                match r {
                    TwoViewRefusal::Parallax { .. } => tries.parallax += 1,
                    TwoViewRefusal::Ambiguous(_) => tries.ambiguous += 1,
                    TwoViewRefusal::FewGood { .. } | TwoViewRefusal::TooFewMatches(_) => {
                        tries.few_good += 1
                    }
                    // The view has changed too much since the first: start again from here.
                    TwoViewRefusal::FewInliers { .. } => {
                        return self.restart_first_view(stamp_s, index, features, measurements);
                    }
                }
                return Ok(Tracking::NotInitialized { points });
            }
        };
        let Some(first) = self.first_view.take() else {
            return Ok(Tracking::NotInitialized { points });
        };
        // The working scale: the points' median depth in the first view.
        let mut depths: Vec<f64> = two.points_first.iter().flatten().map(|p| p.z).collect();
        let median = crate::median(&mut depths).unwrap_or(1.0);
        let s = self.options.monocular_initial_depth_m / median.max(1e-9);
        let mut second_from_first = two.second_from_first;
        second_from_first.translation_m *= s;
        let orb = self.options.build.orb;
        {
            let mut g = self.lock()?;
            for (stamp, idx, pose, f, m) in [
                (
                    first.stamp_s,
                    first.index,
                    Pose3::identity(),
                    first.features,
                    first.measurements,
                ),
                (stamp_s, index, second_from_first, features, measurements),
            ] {
                let n = f.len();
                g.keyframes.push(Kf {
                    stamp_s: stamp,
                    index: idx,
                    camera_from_world: pose,
                    features: f,
                    measurements: m,
                    landmarks: vec![NO_LANDMARK; n],
                    bow: Vec::new(),
                    parent: None,
                });
            }
            for (k, &(i, j)) in matches.iter().enumerate() {
                let Some(p) = two.points_first[k] else {
                    continue;
                };
                let p = p * s;
                let (descriptor, octave) = {
                    let f = &g.keyframes[0].features[i];
                    (f.descriptor, f.keypoint.octave)
                };
                let l = g.landmarks.len() as u32;
                g.landmarks.push(Lm {
                    position_w: p,
                    descriptor,
                    observations: Vec::new(),
                    first_kf: 0,
                    visible: 1,
                    found: 1,
                    bad: false,
                    scale_distance_m: p.norm() * level_scale(&orb, octave) as f64,
                    merged_into: None,
                });
                g.add_observation(l, 0, i as u32);
                g.add_observation(l, 1, j as u32);
            }
            // ORB-SLAM adjusts the two views at once, then puts the median depth back.
            crate::mapping::global_bundle_adjustment(&mut g, &self.lens);
            let mut depths: Vec<f64> = g
                .landmarks
                .iter()
                .filter(|l| !l.bad)
                .map(|l| l.position_w.z)
                .collect();
            let median = crate::median(&mut depths).unwrap_or(0.0);
            if median <= 0.0 {
                // Bundle adjustment folded the two views: start again from this frame.
                g.keyframes.clear();
                g.landmarks.clear();
                return Ok(Tracking::NotInitialized { points });
            }
            let rescale = self.options.monocular_initial_depth_m / median;
            for l in &mut g.landmarks {
                l.position_w *= rescale;
                l.scale_distance_m *= rescale;
            }
            g.keyframes[1].camera_from_world.translation_m *= rescale;
        }
        self.stats.initialization = Some(Initialization {
            first_index: first.index,
            first_stamp_s: first.stamp_s,
            index,
            stamp_s,
            model: two.model,
            median_parallax_deg: two.median_parallax_deg,
            homography_share: two.homography_share,
            points: two.points_first.iter().flatten().count(),
        });
        for id in [0u32, 1] {
            self.send_to_mapper(id)?;
        }
        self.pace_mapping()?;
        let pose1 = self.lock()?.keyframes[1].camera_from_world;
        self.local_keyframes = vec![0, 1];
        self.since_keyframe = 0;
        self.record(
            first.stamp_s,
            first.index,
            0,
            Pose3::identity(),
            Pose3::identity(),
            Vec::new(),
        );
        self.record(stamp_s, index, 1, pose1, pose1, Vec::new());
        self.last_world = Some(pose1);
        self.velocity = None;
        self.last_visual_s = Some(stamp_s);
        Ok(Tracking::Initialized)
    }
}
