//! The mapping thread: each new keyframe gets its bag of words and new landmarks triangulated
//! with its neighbours, its landmarks are fused with those of its neighbours, young landmarks
//! that tracking keeps missing are culled, the covisible window is bundle-adjusted and its
//! redundant keyframes culled; then the keyframe is checked for a loop, and a loop that verifies is closed by a pose graph and a
//! global bundle adjustment.

use crate::graph::{grid_of, match_descriptors, search_by_projection, Graph};
use crate::optimize::{
    optimize_pose, optimize_pose_graph, point_sigma_m, BaObservation, BaProblem, Lens, PoseEdge,
};
use crate::{LoopClosure, Shared, SlamError, SlamOptions};
use camera::Camera;
use geometry::rigid::{rotation_angle_rad, Pose3};
use map::build::BuildOptions;
use map::vocabulary::Vocabulary;
use map::{Intrinsics, Keyframe, Map, StoredPose, NO_LANDMARK};
use nalgebra::Vector3;
use std::collections::{HashMap, HashSet};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, MutexGuard};
use std::time::Instant;
use vision::distinct_nearest;
use vision::PnpOptions;

/// Keyframes before the vocabulary is fit from their descriptors (loops and relocalization by
/// bag of words start then).
const VOCABULARY_AFTER: usize = 10;
/// A loop candidate must be this many keyframes older.
const LOOP_MIN_AGE: u32 = 15;
const LOOP_MIN_INLIERS: usize = 60;

pub(crate) struct Mapper {
    pub shared: Arc<Shared>,
    pub lens: Lens,
    pub size: (u32, u32),
    pub options: SlamOptions,
    /// Landmarks made in the last keyframes, still on probation.
    pub recent: Vec<u32>,
    /// No feature has a measured depth: every landmark counts in keyframe culling.
    pub monocular: bool,
}

impl Mapper {
    pub fn run(mut self, rx: Receiver<u32>) {
        while let Ok(id) = rx.recv() {
            self.process(id);
            if let Ok(mut p) = self.shared.pending.lock() {
                *p = p.saturating_sub(1);
            }
            self.shared.idle.notify_all();
        }
    }

    fn add_seconds(&self, f: impl FnOnce(&mut crate::StageSeconds)) {
        if let Ok(mut s) = self.shared.stats.lock() {
            f(&mut s.seconds);
        }
    }

    fn process(&mut self, id: u32) {
        let t = Instant::now();
        let shared = self.shared.clone();
        self.train_vocabulary();
        let Ok(mut g) = shared.graph.lock() else {
            return;
        };
        index_words(&mut g, id);
        // Landmarks this keyframe made join probation; its matched ones get better descriptors.
        for i in 0..g.keyframes[id as usize].landmarks.len() {
            let l = g.keyframes[id as usize].landmarks[i];
            if l == NO_LANDMARK {
                continue;
            }
            if g.landmarks[l as usize].first_kf == id {
                self.recent.push(l);
            } else {
                g.update_descriptor(l);
            }
        }
        let neighbours = g.covisible_window(id, self.options.local_window);
        // The graph is let go between the steps below (each a few milliseconds), so that
        // tracking, which locks it several times a frame, waits for one step at most rather
        // than for them all (1.1 s over TUM's 70 keyframes, 3 ms a frame).
        // Features no stereo pair or depth placed, matched in a neighbour along the epipolar
        // line and triangulated, join probation too; the fusion below then merges them with
        // any landmark they duplicate.
        let mut made = Vec::new();
        for &k in neighbours.iter().take(TRIANGULATE_NEIGHBOURS) {
            let Some(again) = pause(&shared, g) else {
                return;
            };
            g = again;
            made.extend(triangulate(
                &mut g,
                &self.options.build.orb,
                &self.lens,
                id,
                &[k],
            ));
        }
        self.recent.extend_from_slice(&made);
        // Fuse both ways: the neighbours' landmarks into this keyframe, and its into theirs.
        let theirs = g.candidates_of(&neighbours);
        g.fuse(&self.options.build.orb, &self.lens, self.size, id, &theirs);
        let mine = g.candidates_of(&[id]);
        for &k in &neighbours {
            let Some(again) = pause(&shared, g) else {
                return;
            };
            g = again;
            g.fuse(&self.options.build.orb, &self.lens, self.size, k, &mine);
        }
        self.cull(&mut g, id);
        drop(g);
        // Only with the graph unlocked: `Slam::stats` takes the statistics first, then the graph.
        if let Ok(mut s) = self.shared.stats.lock() {
            s.triangulated += made.len();
        }
        self.add_seconds(|s| s.fuse_and_cull += t.elapsed().as_secs_f64());

        let t = Instant::now();
        self.local_bundle_adjustment(id);
        self.add_seconds(|s| s.local_ba += t.elapsed().as_secs_f64());
        let t = Instant::now();
        let culled = self.cull_keyframes(id);
        if let Ok(mut s) = self.shared.stats.lock() {
            s.culled_keyframes += culled;
            s.seconds.fuse_and_cull += t.elapsed().as_secs_f64();
        }

        if self.options.loop_closing {
            let t = Instant::now();
            let found = self.detect_loop(id);
            self.add_seconds(|s| s.loop_detect += t.elapsed().as_secs_f64());
            if let Some(found) = found {
                let t = Instant::now();
                self.close_loop(id, found);
                self.add_seconds(|s| s.loop_correct += t.elapsed().as_secs_f64());
            }
        }
    }

    /// Trains the vocabulary once the map has [`VOCABULARY_AFTER`] keyframes, on their
    /// descriptors copied out, so the graph stays unlocked for the 0.2 s that takes; then
    /// indexes every keyframe with it.
    fn train_vocabulary(&self) {
        let documents: Vec<Vec<vision::Descriptor>> = {
            let Ok(g) = self.shared.graph.lock() else {
                return;
            };
            if g.vocabulary.is_some() || g.keyframes.len() < VOCABULARY_AFTER {
                return;
            }
            g.keyframes
                .iter()
                .map(|k| k.features.iter().map(|f| f.descriptor).collect())
                .collect()
        };
        let o = &self.options.build;
        let all: Vec<_> = documents.iter().flatten().copied().collect();
        let mut voc = Vocabulary::train(&all, o.branching, o.depth);
        let words: Vec<Vec<u32>> = documents.iter().map(|d| voc.words_of(d)).collect();
        voc.set_idf(&words);
        let Ok(mut g) = self.shared.graph.lock() else {
            return;
        };
        // Keyframes that came meanwhile are indexed too; culled ones stay out of the index.
        for k in g.keyframes.iter_mut().filter(|k| k.parent.is_none()) {
            let d: Vec<_> = k.features.iter().map(|f| f.descriptor).collect();
            k.bow = voc.transform(&d, 0).0;
        }
        g.vocabulary = Some(voc);
    }

    /// ORB-SLAM's culling of young landmarks: gone when tracking found them in under a quarter
    /// of the frames that should have seen them, or when two keyframes later only one keyframe
    /// observes them.
    fn cull(&mut self, g: &mut Graph, id: u32) {
        let mut keep = Vec::with_capacity(self.recent.len());
        for &l in &self.recent {
            let lm = &g.landmarks[l as usize];
            if lm.bad {
                continue;
            }
            let age = id.saturating_sub(lm.first_kf);
            let missed = lm.visible > 0 && (lm.found as f64) < 0.25 * lm.visible as f64;
            if missed || (age >= 2 && lm.observations.len() < 2) {
                g.discard(l);
            } else if age < 3 {
                keep.push(l);
            }
        }
        self.recent = keep;
    }

    /// ORB-SLAM's keyframe culling over the new keyframe's covisible window: a keyframe (not
    /// the first, not one the mapper has yet to process) goes when over 90 % of the near
    /// landmarks it measured (stereo or depth, within 40 baselines; monocular, every landmark) are seen by at least three
    /// other keyframes at the same pyramid level or finer. So the map grows with the places
    /// seen, not with the time spent: a rig that hovers adds no keyframes for long.
    /// Returns how many were culled.
    fn cull_keyframes(&self, id: u32) -> usize {
        let Ok(mut g) = self.shared.graph.lock() else {
            return 0;
        };
        let near_m = 40.0 * self.lens.bf / self.lens.pinhole.fx;
        let mut culled = 0;
        for k in g.covisible_window(id, self.options.local_window) {
            if k == 0 || k >= id || g.is_culled(k) {
                continue;
            }
            let kf = &g.keyframes[k as usize];
            let (mut near, mut redundant) = (0usize, 0usize);
            for (f, &l) in kf.features.iter().zip(&kf.landmarks) {
                if l == NO_LANDMARK || g.landmarks[l as usize].bad {
                    continue;
                }
                if !self.monocular && f.point_camera.is_none_or(|p| p.z > near_m) {
                    continue;
                }
                near += 1;
                let lm = &g.landmarks[l as usize];
                if lm.observations.len() <= 3 {
                    continue;
                }
                let finer = lm
                    .observations
                    .iter()
                    .filter(|&&(j, i)| {
                        j != k
                            && g.keyframes[j as usize].features[i as usize].keypoint.octave
                                <= f.keypoint.octave + 1
                    })
                    .count();
                if finer >= 3 {
                    redundant += 1;
                }
            }
            if near == 0 || (redundant as f64) <= 0.9 * near as f64 {
                continue;
            }
            let Some(parent) = g.covisible(k).first().map(|c| c.0) else {
                continue;
            };
            g.cull_keyframe(k, parent);
            culled += 1;
        }
        culled
    }

    fn local_bundle_adjustment(&self, id: u32) {
        let Ok(g) = self.shared.graph.lock() else {
            return;
        };
        let mut window = vec![id];
        window.extend(g.covisible_window(id, self.options.local_window));
        let snapshot = Snapshot::of(&g, &window, window.contains(&0));
        drop(g);
        let Some(mut snapshot) = snapshot else { return };
        snapshot.solve(&self.lens);
        if let Ok(mut g) = self.shared.graph.lock() {
            snapshot.write_back(&mut g, false);
        }
    }

    /// A verified loop for keyframe `id`: the older keyframe, the keyframe's pose in the old
    /// map's frame, and its features matched to the old landmarks.
    fn detect_loop(&self, id: u32) -> Option<LoopFound> {
        // The candidates and their landmarks are copied out under the lock; the brute-force
        // matching and RANSAC (tens of milliseconds a keyframe) run with the graph unlocked,
        // so tracking does not wait on them.
        struct Try {
            keyframe: u32,
            targets: Vec<(u32, vision::Descriptor)>,
            positions_w: HashMap<u32, Vector3<f64>>,
        }
        let (features, measurements, connected, tries) = {
            let g = self.shared.graph.lock().ok()?;
            g.vocabulary.as_ref()?;
            if id < LOOP_MIN_AGE {
                return None;
            }
            let kf = &g.keyframes[id as usize];
            let covisible = g.covisible(id);
            let connected: HashSet<u32> = covisible.iter().map(|c| c.0).collect();
            let min_score = covisible
                .iter()
                .take(10)
                .map(|c| Vocabulary::score(&kf.bow, &g.keyframes[c.0 as usize].bow))
                .fold(f32::INFINITY, f32::min);
            let min_score = if min_score.is_finite() {
                min_score
            } else {
                0.0
            };
            let mut ranked: Vec<(u32, f32)> = (0..id.saturating_sub(LOOP_MIN_AGE))
                .filter(|k| !connected.contains(k))
                .map(|k| (k, Vocabulary::score(&kf.bow, &g.keyframes[k as usize].bow)))
                .filter(|&(_, s)| s >= min_score && s > 0.0)
                .collect();
            ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
            let tries: Vec<Try> = ranked
                .iter()
                .take(3)
                .map(|&(cand, _)| {
                    let kept: Vec<u32> = g.keyframes[cand as usize]
                        .landmarks
                        .iter()
                        .copied()
                        .filter(|&l| l != NO_LANDMARK && !g.landmarks[l as usize].bad)
                        .collect();
                    Try {
                        keyframe: cand,
                        targets: kept
                            .iter()
                            .map(|&l| (l, g.landmarks[l as usize].descriptor))
                            .collect(),
                        positions_w: kept
                            .iter()
                            .map(|&l| (l, g.landmarks[l as usize].position_w))
                            .collect(),
                    }
                })
                .collect();
            if tries.is_empty() {
                return None;
            }
            (
                kf.features.clone(),
                kf.measurements.clone(),
                connected,
                tries,
            )
        };
        for t in tries {
            let cand = t.keyframe;
            let pairs = match_descriptors(&features, &t.targets, 50, 0.75);
            if pairs.len() < 20 {
                continue;
            }
            let points: Vec<Vector3<f64>> = pairs.iter().map(|&(_, l)| t.positions_w[&l]).collect();
            let pixels: Vec<(f64, f64)> = pairs
                .iter()
                .map(|&(i, _)| (measurements[i].u, measurements[i].v))
                .collect();
            let sigmas: Vec<f64> = pairs
                .iter()
                .map(|&(i, _)| 1.0 / measurements[i].information.sqrt())
                .collect();
            let Ok(Some(solution)) = vision::solve_pnp_ransac(
                &points,
                &pixels,
                &sigmas,
                &self.lens.pinhole,
                &PnpOptions::default(),
                20,
            ) else {
                continue;
            };
            // Verified by RANSAC: the guided search against the graph as it is now.
            let g = self.shared.graph.lock().ok()?;
            let mut local = vec![cand];
            local.extend(g.covisible_window(cand, 10));
            let candidates: Vec<_> = g
                .candidates_of(&local)
                .into_iter()
                .filter(|c| {
                    !g.landmarks[c.id as usize]
                        .observations
                        .iter()
                        .any(|(k, _)| connected.contains(k) || *k == id)
                })
                .collect();
            let grid = grid_of(self.size, &features);
            let mut pose = solution.camera_from_world;
            let mut matched = vec![NO_LANDMARK; features.len()];
            let mut inliers = 0;
            for radius in [10.0, 4.0] {
                search_by_projection(
                    &self.options.build.orb,
                    &self.lens,
                    self.size,
                    &features,
                    &measurements,
                    &grid,
                    &pose,
                    &candidates,
                    radius,
                    crate::graph::MATCH_RATIO,
                    &mut matched,
                );
                let idx: Vec<usize> = (0..matched.len())
                    .filter(|&i| matched[i] != NO_LANDMARK)
                    .collect();
                let pts: Vec<Vector3<f64>> = idx
                    .iter()
                    .map(|&i| g.landmarks[matched[i] as usize].position_w)
                    .collect();
                let ms: Vec<_> = idx.iter().map(|&i| measurements[i]).collect();
                let mut outlier = vec![false; idx.len()];
                let (p, n) = optimize_pose(&self.lens, &pts, &ms, &pose, &mut outlier);
                for (k, &i) in idx.iter().enumerate() {
                    if outlier[k] {
                        matched[i] = NO_LANDMARK;
                    }
                }
                pose = p;
                inliers = n;
            }
            if inliers >= LOOP_MIN_INLIERS {
                return Some(LoopFound {
                    matched_keyframe: cand,
                    camera_from_world: pose,
                    matched,
                    inliers,
                });
            }
        }
        None
    }

    fn close_loop(&mut self, id: u32, found: LoopFound) {
        let Ok(mut g) = self.shared.graph.lock() else {
            return;
        };
        let n = g.keyframes.len();
        let old: Vec<Pose3> = (0..n as u32).map(|k| g.pose(k)).collect();
        // Culled keyframes stay out (held; they follow their parents).
        let live: Vec<usize> = (0..n).filter(|&k| !g.is_culled(k as u32)).collect();
        // Edges from the estimate as it was: consecutive keyframes, and strong covisibility.
        let mut edges: Vec<PoseEdge> = Vec::new();
        let mut seen: HashSet<(u32, u32)> = HashSet::new();
        for w in live.windows(2) {
            let (a, b) = (w[0], w[1]);
            edges.push(PoseEdge {
                i: a,
                j: b,
                i_from_j: old[a].compose(&old[b].inverse()),
                weight: 1.0,
            });
            seen.insert((a as u32, b as u32));
        }
        for k in 0..n as u32 {
            for (j, shared) in g.covisible(k) {
                let key = (k.min(j), k.max(j));
                if shared >= 100 && seen.insert(key) {
                    let (a, b) = (key.0 as usize, key.1 as usize);
                    edges.push(PoseEdge {
                        i: a,
                        j: b,
                        i_from_j: old[a].compose(&old[b].inverse()),
                        weight: 1.0,
                    });
                }
            }
        }
        // The keyframe and its neighbours move rigidly to where the old map puts them.
        let mut connected = vec![id];
        connected.extend(g.covisible(id).into_iter().map(|c| c.0));
        let mut init = old.clone();
        let new_id = found.camera_from_world;
        for &k in &connected {
            let k_from_id = old[k as usize].compose(&old[id as usize].inverse());
            init[k as usize] = k_from_id.compose(&new_id);
        }
        let cand = found.matched_keyframe as usize;
        for &k in &connected {
            edges.push(PoseEdge {
                i: k as usize,
                j: cand,
                i_from_j: init[k as usize].compose(&old[cand].inverse()),
                weight: 1.0,
            });
        }
        // The loop's matches join the old landmarks.
        for (i, &l) in found.matched.iter().enumerate() {
            if l != NO_LANDMARK {
                g.attach(id, i as u32, l);
            }
        }
        let mut fixed: Vec<bool> = (0..n as u32).map(|k| g.is_culled(k)).collect();
        fixed[0] = true;
        let mut poses = init;
        optimize_pose_graph(&mut poses, &fixed, &edges, 20);
        for &k in &live {
            g.keyframes[k].camera_from_world = poses[k];
        }
        let moved: Vec<Pose3> = (0..n as u32).map(|k| g.pose(k)).collect();
        for l in g.landmarks.iter_mut().filter(|l| !l.bad) {
            let r = l.first_kf as usize;
            if r < n {
                let cam = old[r].transform_point(l.position_w);
                l.position_w = moved[r].inverse().transform_point(cam);
            }
        }
        // Fuse the old neighbourhood's landmarks into the corrected keyframes.
        let mut local = vec![found.matched_keyframe];
        local.extend(
            g.covisible(found.matched_keyframe)
                .into_iter()
                .take(10)
                .map(|c| c.0),
        );
        let candidates = g.candidates_of(&local);
        for &k in &connected {
            g.fuse(
                &self.options.build.orb,
                &self.lens,
                self.size,
                k,
                &candidates,
            );
        }
        let correction = old[id as usize].inverse().compose(&found.camera_from_world);
        let closure = LoopClosure {
            keyframe: id,
            matched_keyframe: found.matched_keyframe,
            inliers: found.inliers,
            correction_m: correction.translation_m.norm(),
            correction_deg: rotation_angle_rad(&correction.rotation).to_degrees(),
        };
        let all: Vec<u32> = (0..n as u32).collect();
        let snapshot = Snapshot::of(&g, &all, true);
        drop(g);
        if let Ok(mut s) = self.shared.stats.lock() {
            s.loops.push(closure);
        }
        let t = Instant::now();
        if let Some(mut snapshot) = snapshot {
            snapshot.solve(&self.lens);
            if let Ok(mut g) = self.shared.graph.lock() {
                snapshot.write_back(&mut g, true);
            }
        }
        self.add_seconds(|s| s.global_ba += t.elapsed().as_secs_f64());
    }
}

pub(crate) struct LoopFound {
    matched_keyframe: u32,
    camera_from_world: Pose3,
    matched: Vec<u32>,
    inliers: usize,
}

/// A bundle-adjustment problem copied out of the graph, so the solve runs without the lock.
struct Snapshot {
    problem: BaProblem,
    keyframes: Vec<u32>,
    landmarks: Vec<u32>,
    /// `(keyframe, landmark)` of each observation.
    links: Vec<(u32, u32)>,
    /// Keyframes that existed when it was taken.
    known: usize,
    /// Observations the solve found to be outliers.
    dropped: Vec<(u32, u32)>,
}

impl Snapshot {
    /// The window's keyframes (free, except keyframe 0 when `fix_first`), every good landmark
    /// they see, and the other keyframes seeing those (fixed).
    fn of(g: &Graph, window: &[u32], fix_first: bool) -> Option<Snapshot> {
        let mut slot: HashMap<u32, usize> = HashMap::new();
        let mut problem = BaProblem::default();
        let mut keyframes = Vec::new();
        for &k in window {
            slot.insert(k, keyframes.len());
            keyframes.push(k);
            problem
                .poses
                .push(g.keyframes[k as usize].camera_from_world);
            problem.fixed.push(fix_first && k == 0);
        }
        let mut lslot: HashMap<u32, usize> = HashMap::new();
        let mut landmarks = Vec::new();
        for &k in window {
            for &l in &g.keyframes[k as usize].landmarks {
                if l == NO_LANDMARK || g.landmarks[l as usize].bad || lslot.contains_key(&l) {
                    continue;
                }
                lslot.insert(l, landmarks.len());
                landmarks.push(l);
                problem.points.push(g.landmarks[l as usize].position_w);
            }
        }
        let mut links = Vec::new();
        for (j, &l) in landmarks.iter().enumerate() {
            for &(k, f) in &g.landmarks[l as usize].observations {
                let p = *slot.entry(k).or_insert_with(|| {
                    keyframes.push(k);
                    problem
                        .poses
                        .push(g.keyframes[k as usize].camera_from_world);
                    problem.fixed.push(true);
                    keyframes.len() - 1
                });
                problem.observations.push(BaObservation {
                    pose: p,
                    point: j,
                    measurement: g.keyframes[k as usize].measurements[f as usize],
                });
                links.push((k, l));
            }
        }
        if problem.fixed.iter().all(|f| *f) || problem.observations.is_empty() {
            return None;
        }
        // A gauge: with nothing fixed (a window holding every keyframe but not keyframe 0),
        // hold the oldest.
        if !problem.fixed.iter().any(|f| *f) {
            let oldest = (0..keyframes.len()).min_by_key(|&i| keyframes[i])?;
            problem.fixed[oldest] = true;
        }
        Some(Snapshot {
            problem,
            keyframes,
            landmarks,
            links,
            known: g.keyframes.len(),
            dropped: Vec::new(),
        })
    }

    /// Five robust iterations, the outliers left out, then ten more (ORB-SLAM's local BA).
    fn solve(&mut self, lens: &Lens) {
        self.problem.solve(lens, 5);
        let outliers: Vec<bool> = (0..self.problem.observations.len())
            .map(|i| self.problem.is_outlier(lens, i))
            .collect();
        let mut kept = Vec::new();
        let mut kept_links = Vec::new();
        let mut dropped = Vec::new();
        for (i, o) in self.problem.observations.iter().enumerate() {
            if outliers[i] {
                dropped.push(self.links[i]);
            } else {
                kept.push(*o);
                kept_links.push(self.links[i]);
            }
        }
        self.problem.observations = kept;
        self.links = kept_links;
        self.problem.solve(lens, 10);
        for i in 0..self.problem.observations.len() {
            if self.problem.is_outlier(lens, i) {
                dropped.push(self.links[i]);
            }
        }
        self.dropped = dropped;
    }

    /// Writes the adjusted poses and points back and removes the outlier observations.
    /// With `carry`, keyframes added since the snapshot move with the newest adjusted one.
    fn write_back(&self, g: &mut Graph, carry: bool) {
        let last_known = self.known as u32 - 1;
        let mut before_last = None;
        for (s, &k) in self.keyframes.iter().enumerate() {
            if self.problem.fixed[s] {
                continue;
            }
            if k == last_known {
                before_last = Some(g.keyframes[k as usize].camera_from_world);
            }
            g.keyframes[k as usize].camera_from_world = self.problem.poses[s];
        }
        for (j, &l) in self.landmarks.iter().enumerate() {
            if !g.landmarks[l as usize].bad {
                g.landmarks[l as usize].position_w = self.problem.points[j];
            }
        }
        for &(k, l) in &self.dropped {
            if (l as usize) < g.landmarks.len() {
                g.erase_observation(l, k);
            }
        }
        if carry {
            if let Some(before) = before_last {
                let after = g.keyframes[last_known as usize].camera_from_world;
                // T_cw_after = T_cw_before * C^-1 for the newest adjusted keyframe; the same
                // world correction applies to what came after it.
                let world_fix = after.inverse().compose(&before);
                for k in self.known..g.keyframes.len() {
                    let p = g.keyframes[k].camera_from_world;
                    g.keyframes[k].camera_from_world = p.compose(&world_fix.inverse());
                }
                let moved: HashSet<u32> = self.landmarks.iter().copied().collect();
                for l in g.landmarks.iter_mut().enumerate() {
                    if (l.1.first_kf as usize) >= self.known && !moved.contains(&(l.0 as u32)) {
                        l.1.position_w = world_fix.transform_point(l.1.position_w);
                    }
                }
            }
        }
    }
}

/// Least distance between the two cameras, and least angle between the two rays (ORB-SLAM's
/// cos 0.9998, about 1.1 deg), for a landmark triangulated across keyframes.
const TRIANGULATE_MIN_BASELINE_M: f64 = 0.02;
const TRIANGULATE_MAX_COS_PARALLAX: f64 = 0.9998;
/// The most covisible neighbours a keyframe is triangulated with.
const TRIANGULATE_NEIGHBOURS: usize = 5;

/// Indexes keyframe `id` with the vocabulary, once there is one.
fn index_words(g: &mut Graph, id: u32) {
    if let Some(voc) = &g.vocabulary {
        let d: Vec<_> = g.keyframes[id as usize]
            .features
            .iter()
            .map(|f| f.descriptor)
            .collect();
        let bow = voc.transform(&d, 0).0;
        g.keyframes[id as usize].bow = bow;
    }
}

/// Lets go of the graph for a moment, so that a tracker waiting on it gets it first, and
/// takes it back (None if a thread panicked holding it).
fn pause<'a>(shared: &'a Shared, g: MutexGuard<'a, Graph>) -> Option<MutexGuard<'a, Graph>> {
    drop(g);
    std::thread::yield_now();
    shared.graph.lock().ok()
}

/// ORB-SLAM's new map points: keyframe `id`'s features that observe no landmark, matched to
/// those of each neighbour (in turn) that observe none either, by descriptor (best within
/// Hamming 50 and under 0.8 of the second) among the neighbour's features within 2 sigma of the
/// epipolar line and a pyramid level of it; each pair is triangulated (midpoint of the rays) and
/// kept if in front of both cameras, seen at 1.1 deg of parallax or more, reprojected within the
/// chi-square bound in both, and at distances that agree with the two pyramid levels. Returns
/// the new landmarks.
pub(crate) fn triangulate(
    g: &mut Graph,
    orb: &vision::OrbOptions,
    lens: &Lens,
    id: u32,
    neighbours: &[u32],
) -> Vec<u32> {
    let scale = |octave: u8| vision::level_scale(orb, octave) as f64;
    let ray = |pose: &Pose3, n: [f64; 2]| pose.rotation.transpose() * Vector3::new(n[0], n[1], 1.0);
    let pin = &lens.pinhole;
    let mut made = Vec::new();
    let pose1 = g.keyframes[id as usize].camera_from_world;
    let centre1 = pose1.inverse().translation_m;
    // A stereo rig's own baseline already placed what a shorter one could (ORB-SLAM's rule).
    let min_baseline_m = TRIANGULATE_MIN_BASELINE_M.max(lens.bf / pin.fx);
    for &k in neighbours.iter().take(TRIANGULATE_NEIGHBOURS) {
        let pose2 = g.keyframes[k as usize].camera_from_world;
        let centre2 = pose2.inverse().translation_m;
        if (centre2 - centre1).norm() < min_baseline_m {
            continue;
        }
        // Camera 1 to camera 2, and its essential matrix [t]x R (normalized coordinates).
        let r21 = pose2.rotation * pose1.rotation.transpose();
        let t21 = pose2.translation_m - r21 * pose1.translation_m;
        let e21 = t21.cross_matrix() * r21;
        let free2: Vec<usize> = (0..g.keyframes[k as usize].features.len())
            .filter(|&j| g.keyframes[k as usize].landmarks[j] == NO_LANDMARK)
            .collect();
        let mut best_for: HashMap<usize, (u32, usize)> = HashMap::new();
        let kf1 = &g.keyframes[id as usize];
        let kf2 = &g.keyframes[k as usize];
        for (i, f1) in kf1.features.iter().enumerate() {
            if kf1.landmarks[i] != NO_LANDMARK {
                continue;
            }
            let line = e21 * Vector3::new(f1.normalized[0], f1.normalized[1], 1.0);
            let norm = (line.x * line.x + line.y * line.y).sqrt();
            if norm < 1e-12 {
                continue;
            }
            let along_line = free2.iter().copied().filter(|&j| {
                let f2 = &kf2.features[j];
                let off = (line.x * f2.normalized[0] + line.y * f2.normalized[1] + line.z).abs()
                    / norm
                    * pin.fx;
                // 3.84: the 95 % bound of one degree of freedom.
                f2.keypoint.octave.abs_diff(f1.keypoint.octave) <= 1
                    && off * off <= 3.84 * scale(f2.keypoint.octave).powi(2)
            });
            let Some((best_j, best)) = distinct_nearest(
                &f1.descriptor,
                along_line.map(|j| (j, &kf2.features[j].descriptor)),
                crate::graph::MATCH_HAMMING,
                crate::graph::MATCH_RATIO,
            ) else {
                continue;
            };
            let e = best_for.entry(best_j).or_insert((u32::MAX, usize::MAX));
            if best < e.0 {
                *e = (best, i);
            }
        }
        let mut pairs: Vec<(usize, usize)> =
            best_for.into_iter().map(|(j, (_, i))| (i, j)).collect();
        pairs.sort_unstable();
        for (i, j) in pairs {
            let (f1, f2) = (
                &g.keyframes[id as usize].features[i],
                &g.keyframes[k as usize].features[j],
            );
            let (r1, r2) = (ray(&pose1, f1.normalized), ray(&pose2, f2.normalized));
            let cos = r1.dot(&r2) / (r1.norm() * r2.norm());
            if cos > TRIANGULATE_MAX_COS_PARALLAX {
                continue;
            }
            let Some(point_w) = geometry::rigid::ray_midpoint(centre1, r1, centre2, r2) else {
                continue;
            };
            let fits = |pose: &Pose3, px: [f64; 2], octave: u8| -> Option<f64> {
                let p = pose.transform_point(point_w);
                let (u, v) = pin.project(p)?;
                let err2 = (u - px[0]).powi(2) + (v - px[1]).powi(2);
                (err2 <= 5.991 * scale(octave).powi(2)).then(|| p.norm())
            };
            let (Some(dist1), Some(dist2)) = (
                fits(&pose1, f1.ideal_px, f1.keypoint.octave),
                fits(&pose2, f2.ideal_px, f2.keypoint.octave),
            ) else {
                continue;
            };
            // Seen nearer, a point shows at a finer level: the distances' ratio must agree with
            // the levels' (within 1.5 scale steps), or the match is between different things.
            let by_distance = dist1 / dist2;
            let by_levels = scale(f2.keypoint.octave) / scale(f1.keypoint.octave);
            let slack = 1.5 * orb.scale_factor as f64;
            if by_distance * slack < by_levels || by_distance > by_levels * slack {
                continue;
            }
            let (descriptor, octave1) = (f1.descriptor, f1.keypoint.octave);
            let l = g.landmarks.len() as u32;
            g.landmarks.push(crate::graph::Lm {
                position_w: point_w,
                descriptor,
                observations: Vec::new(),
                first_kf: id,
                visible: 1,
                found: 1,
                bad: false,
                scale_distance_m: dist1 * scale(octave1),
                merged_into: None,
            });
            g.add_observation(l, id, i as u32);
            g.add_observation(l, k, j as u32);
            made.push(l);
        }
    }
    made
}

/// Fuses every keyframe with the landmarks of the keyframes that look the same way from
/// nearby, not only its covisible window: a landmark first seen at 4 m from one stereo
/// keyframe has its depth good to a decimetre, and only observations from keyframes a metre or
/// two aside triangulate it to a centimetre.
pub(crate) fn fuse_across(g: &mut Graph, orb: &vision::OrbOptions, lens: &Lens, size: (u32, u32)) {
    let n = g.keyframes.len();
    let centre_and_axis: Vec<(Vector3<f64>, Vector3<f64>)> = g
        .keyframes
        .iter()
        .map(|k| {
            let w = k.camera_from_world.inverse();
            (w.translation_m, w.rotation * Vector3::z())
        })
        .collect();
    let culled: Vec<bool> = (0..n as u32).map(|k| g.is_culled(k)).collect();
    for k in (0..n).filter(|&k| !culled[k]) {
        let (c, a) = centre_and_axis[k];
        let near: Vec<u32> = (0..n)
            .filter(|&j| j != k && !culled[j])
            .filter(|&j| {
                let (cj, aj) = centre_and_axis[j];
                (cj - c).norm() < FUSE_ACROSS_M && aj.dot(&a) > FUSE_ACROSS_COS
            })
            .map(|j| j as u32)
            .collect();
        let candidates = g.candidates_of(&near);
        g.fuse(orb, lens, size, k as u32, &candidates);
    }
}

/// Keyframes within this distance and viewing angle (cosine) are fused by [`fuse_across`].
const FUSE_ACROSS_M: f64 = 3.0;
const FUSE_ACROSS_COS: f64 = 0.7;

/// Landmarks placed worse than this (per pixel of keypoint noise) stay out of the
/// relocalization map, unless they are among the better-placed half: a drone a metre aside from
/// where they were seen would read them as centimetres of error. The wall sweep of
/// `demo --vision` keeps half its landmarks (single Tello fixes 0.9 cm off, 1.2 with all);
/// a sweep with little baseline, whose landmarks are all loose, keeps its better half, not a
/// few near the rig (a 0.5 m circle at 5 cm alone could not localize a drone on the floor).
const MAP_MAX_SIGMA_M: f64 = 0.05;
const MAP_SIGMA_OVER_MEDIAN: f64 = 1.0;

/// Bundle adjustment of every keyframe and landmark, keyframe 0 held.
pub(crate) fn global_bundle_adjustment(g: &mut Graph, lens: &Lens) {
    let all: Vec<u32> = (0..g.keyframes.len() as u32)
        .filter(|&k| !g.is_culled(k))
        .collect();
    if let Some(mut s) = Snapshot::of(g, &all, true) {
        s.solve(lens);
        s.write_back(g, false);
    }
}

/// The relocalization map of the graph's keyframes and of the landmarks seen at least twice.
pub(crate) fn to_map(
    g: &Graph,
    lens: &Lens,
    camera: &Camera,
    build: &BuildOptions,
    source: &str,
) -> Result<Map, SlamError> {
    let kept: Vec<(usize, f64)> = g
        .landmarks
        .iter()
        .enumerate()
        .filter(|(_, lm)| !lm.bad && lm.observations.len() >= 2)
        .map(|(l, lm)| {
            let seen: Vec<_> = lm
                .observations
                .iter()
                .map(|&(k, f)| {
                    let k = &g.keyframes[k as usize];
                    (k.camera_from_world, k.measurements[f as usize])
                })
                .collect();
            (l, point_sigma_m(lens, &lm.position_w, &seen))
        })
        .collect();
    let mut sigmas: Vec<f64> = kept.iter().map(|k| k.1).collect();
    sigmas.sort_by(f64::total_cmp);
    let median = sigmas.get(sigmas.len() / 2).copied().unwrap_or(0.0);
    let bound = MAP_MAX_SIGMA_M.max(MAP_SIGMA_OVER_MEDIAN * median);
    let mut renumber = vec![NO_LANDMARK; g.landmarks.len()];
    // Culled keyframes observe nothing and stay out of the map.
    let mut kf_renumber = vec![u32::MAX; g.keyframes.len()];
    for (new, k) in (0..g.keyframes.len())
        .filter(|&k| g.keyframes[k].parent.is_none())
        .enumerate()
    {
        kf_renumber[k] = new as u32;
    }
    let mut landmarks = Vec::new();
    for (l, sigma) in kept {
        if sigma > bound {
            continue;
        }
        let lm = &g.landmarks[l];
        renumber[l] = landmarks.len() as u32;
        // (A culled keyframe lets go of all its observations; none should be left to drop.)
        let observations = lm
            .observations
            .iter()
            .filter(|&&(k, _)| kf_renumber[k as usize] != u32::MAX)
            .map(|&(k, f)| (kf_renumber[k as usize], f))
            .collect();
        landmarks.push((lm.position_w, observations));
    }
    let keyframes = g
        .keyframes
        .iter()
        .filter(|k| k.parent.is_none())
        .map(|k| Keyframe {
            stamp_s: k.stamp_s,
            source_index: k.index,
            world_from_camera: StoredPose::from(&k.camera_from_world.inverse()),
            camera: Intrinsics::from(camera),
            keypoints: k.features.iter().map(|f| f.keypoint).collect(),
            undistorted_px: k
                .features
                .iter()
                .map(|f| [f.ideal_px[0] as f32, f.ideal_px[1] as f32])
                .collect(),
            descriptors: k.features.iter().map(|f| f.descriptor).collect(),
            landmarks: k
                .landmarks
                .iter()
                .map(|&l| {
                    if l == NO_LANDMARK {
                        l
                    } else {
                        renumber[l as usize]
                    }
                })
                .collect(),
            bow: Vec::new(),
            nodes: Vec::new(),
            // The right-image column (stereo, or the depth camera's virtual one) as depth.
            depth_m: k
                .measurements
                .iter()
                .map(|m| match m.ur {
                    Some(ur) if m.u - ur > 0.0 => (lens.bf / (m.u - ur)) as f32,
                    _ => f32::NAN,
                })
                .collect(),
            depth_baseline_m: (lens.bf / lens.pinhole.fx) as f32,
        })
        .collect();
    Ok(map::build::assemble(
        build,
        source.to_string(),
        keyframes,
        landmarks,
        None,
    )?)
}
