//! Maps of several sessions, the offline half of ORB-SLAM3's Atlas: [`merge`] joins
//! relocalization maps where they overlap, and [`optimize`] runs the offline step (one global
//! bundle adjustment, then landmark culling) on any map.
//!
//! A merge relocalizes every keyframe of each added map against the maps before it, as a drone's
//! picture is relocalized (bag-of-words retrieval in the first map's vocabulary, matching, PnP
//! with RANSAC), keeps the alignment most keyframes agree on (SE(3), or Sim(3) for a map known
//! only up to scale), fuses the landmarks both saw, and adjusts every keyframe and landmark
//! together. The first map's world frame is kept. Maps that share no place are refused, never
//! written as two islands.
//!
//! It knows maps, the relocalizer and the bundle adjuster; not recordings, tracking, files or the
//! terminal.

#![warn(missing_docs)]

use geometry::rigid::{rotation_angle_rad, Pose3};
use map::build::{BuildError, BuildOptions, PlacedLandmark};
use map::{Keyframe, Map, StoredPose, NO_LANDMARK};
use nalgebra::{Matrix3, Vector3};
use reloc::{Localization, Quality, RelocOptions, Relocalizer};
use slam::optimize::{BaObservation, BaProblem, Lens, Measurement};
use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use vision::{level_scale, Features, OrbOptions};

/// Why a merge or an optimization failed.
#[derive(Debug, thiserror::Error)]
pub enum AtlasError {
    /// [`merge`] was given no maps.
    #[error("no maps to merge")]
    Empty,
    /// Too few of an added map's keyframes relocalized and agreed to place it.
    #[error(
        "{name} shares no place with {before}: {localized} of its {keyframes} keyframes \
         relocalized there and {agreeing} agreed on one alignment ({needed} needed). A merged \
         map would be two islands; record a pass that sees both places"
    )]
    NoOverlap {
        /// The added map.
        name: String,
        /// The maps before it, joined by ` + `.
        before: String,
        /// Keyframes of the added map.
        keyframes: usize,
        /// ...of which relocalized in the maps before it.
        localized: usize,
        /// ...of which agreed on one alignment.
        agreeing: usize,
        /// Agreeing keyframes required ([`MergeOptions::min_agreeing`]).
        needed: usize,
    },
    /// Fewer than half the relocalized keyframes agree on the alignment found.
    #[error(
        "{name} is not one alignment away from {before}: of its {localized} keyframes \
         relocalized there only {agreeing} agree on where it lies. The maps disagree in \
         geometry or scale (a map known only up to scale needs --sim3)"
    )]
    Inconsistent {
        /// The added map.
        name: String,
        /// The maps before it.
        before: String,
        /// Keyframes relocalized in the maps before it.
        localized: usize,
        /// ...of which agreed on the alignment.
        agreeing: usize,
    },
    /// A rigid (SE(3)) merge found a scale further than [`MAX_SCALE_ERROR`] from 1.
    #[error(
        "{name} is at {scale:.3} times the scale of {before} where they overlap: a metric map \
         should be at 1; merge a map known only up to scale with --sim3"
    )]
    Scale {
        /// The added map.
        name: String,
        /// The maps before it.
        before: String,
        /// The added map's scale relative to theirs.
        scale: f64,
    },
    /// The maps' features were extracted with different ORB pyramids, so they cannot be matched.
    #[error(
        "{name}'s features were extracted with ORB scale {added_scale} over {added_levels} \
         levels, {first}'s with {first_scale} over {first_levels}: rebuild one of them with the \
         other's settings"
    )]
    Features {
        /// The added map.
        name: String,
        /// The first map.
        first: String,
        /// The added map's ORB scale factor.
        added_scale: f32,
        /// The added map's ORB pyramid levels.
        added_levels: u8,
        /// The first map's ORB scale factor.
        first_scale: f32,
        /// The first map's ORB pyramid levels.
        first_levels: u8,
    },
    /// A Sim(3) alignment from agreeing keyframes too close together to fix the scale.
    #[error(
        "a Sim(3) alignment needs the overlap seen from keyframes spread over at least \
         {min_m} m; {name}'s agreeing keyframes span {span_m:.3} m"
    )]
    Degenerate {
        /// The added map.
        name: String,
        /// How far the agreeing keyframes are spread (metres of the first map).
        span_m: f64,
        /// The spread required ([`MergeOptions::min_span_m`]).
        min_m: f64,
    },
    /// Relocalizing a keyframe failed.
    #[error(transparent)]
    Reloc(#[from] reloc::RelocError),
    /// Reassembling the map (vocabulary, index, checks) failed.
    #[error(transparent)]
    Build(#[from] BuildError),
}

/// How far from 1 the scale between two metric maps may come out (their stereo or depth
/// calibrations differ by a little) before the merge is refused as a scale mismatch.
pub const MAX_SCALE_ERROR: f64 = 0.05;

/// How maps are aligned, fused and adjusted by [`merge`].
#[derive(Debug, Clone, Copy)]
pub struct MergeOptions {
    /// How an added map's keyframes are relocalized (its ORB scale and levels are taken from the
    /// map).
    pub reloc: RelocOptions,
    /// Estimate the added maps' scale as well (Sim(3)): for a map only known up to scale.
    pub with_scale: bool,
    /// Keyframes that must agree on the alignment: one relocalized keyframe is a place match,
    /// two that agree are a geometric check of it.
    pub min_agreeing: usize,
    /// Agreement: the alignments two keyframes give place each other's camera within this...
    pub agree_m: f64,
    /// ...and turn within this.
    pub agree_deg: f64,
    /// Sim(3): the agreeing keyframes must be spread over this much (metres of the first map).
    pub min_span_m: f64,
    /// Two landmarks matched across the maps are one when, aligned, they lie within this
    /// fraction of their distance from the camera that matched them (stereo depth error grows
    /// with depth squared, bundle adjustment has narrowed it).
    pub fuse_depth_ratio: f64,
    /// Iterations of the global bundle adjustment after the outliers are dropped.
    pub iterations: usize,
}

impl Default for MergeOptions {
    fn default() -> Self {
        MergeOptions {
            reloc: RelocOptions::default(),
            with_scale: false,
            min_agreeing: 2,
            agree_m: 0.05,
            agree_deg: 2.0,
            min_span_m: 0.2,
            fuse_depth_ratio: 0.1,
            iterations: 10,
        }
    }
}

/// Where one added map went.
#[derive(Debug, Clone)]
pub struct Overlap {
    /// The added map's name.
    pub name: String,
    /// Its keyframes.
    pub keyframes: usize,
    /// Keyframes relocalized in the maps before it.
    pub localized: usize,
    /// ...of which agreed on the alignment.
    pub agreeing: usize,
    /// `T_first_added`, applied after `scale`.
    pub first_from_added: Pose3,
    /// Scale of the added map in the first map's units (1 for an SE(3) merge).
    pub scale: f64,
    /// RMS distance of the agreeing keyframes' relocalized centres from their aligned ones.
    pub residual_m: f64,
    /// Its landmarks found to be landmarks of the maps before it.
    pub fused_landmarks: usize,
    /// Its keypoints without a landmark that now observe one of the maps before it.
    pub attached_observations: usize,
}

impl Overlap {
    /// A camera of the added map (`T_added_camera`) in the first map's frame.
    pub fn place(&self, world_from_camera: &Pose3) -> Pose3 {
        Pose3 {
            rotation: self.first_from_added.rotation * world_from_camera.rotation,
            translation_m: self.place_point(world_from_camera.translation_m),
        }
    }

    /// A point of the added map in the first map's frame.
    pub fn place_point(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.first_from_added.rotation * p) + self.first_from_added.translation_m
    }
}

/// What a global bundle adjustment did.
#[derive(Debug, Clone, Copy, Default)]
pub struct Adjustment {
    /// Keyframes adjusted.
    pub keyframes: usize,
    /// Landmarks left after culling.
    pub landmarks: usize,
    /// Observations of those landmarks.
    pub observations: usize,
    /// RMS reprojection error of the observations kept, before and after (pixels of the first
    /// keyframe's camera).
    pub initial_rms_px: f64,
    /// ...and after.
    pub final_rms_px: f64,
    /// Observations beyond their chi-square bound, dropped.
    pub outliers: usize,
    /// Landmarks left with fewer than two observations, culled.
    pub culled_landmarks: usize,
    /// Solver iterations run, robust and final passes together.
    pub iterations: usize,
}

/// What a [`merge`] did.
#[derive(Debug, Clone)]
pub struct MergeReport {
    /// Where each map after the first went, in order.
    pub overlaps: Vec<Overlap>,
    /// The global bundle adjustment over the union.
    pub adjustment: Adjustment,
}

/// Merges `maps` (a name for messages, the map) into one in the first map's world frame: each
/// map after the first is aligned to the union of those before it, then one global bundle
/// adjustment runs over everything.
pub fn merge(
    maps: Vec<(String, Map)>,
    options: &MergeOptions,
) -> Result<(Map, MergeReport), AtlasError> {
    let mut maps = maps.into_iter();
    let (first_name, mut merged) = maps.next().ok_or(AtlasError::Empty)?;
    let first_keyframes = merged.keyframes.len();
    let mut names = vec![first_name];
    let mut overlaps = Vec::new();
    for (name, added) in maps {
        let (a, b) = (&merged.info, &added.info);
        if a.orb_scale_factor != b.orb_scale_factor || a.orb_levels != b.orb_levels {
            return Err(AtlasError::Features {
                name,
                first: names[0].clone(),
                added_scale: b.orb_scale_factor,
                added_levels: b.orb_levels,
                first_scale: a.orb_scale_factor,
                first_levels: a.orb_levels,
            });
        }
        let (union, overlap) = merge_one(merged, added, &names.join(" + "), name.clone(), options)?;
        merged = union;
        overlaps.push(overlap);
        names.push(name);
    }
    merged.info.source = format!("merged: {}", names.join(" + "));
    let (map, adjustment) = adjust(merged, first_keyframes, options.iterations)?;
    Ok((
        map,
        MergeReport {
            overlaps,
            adjustment,
        },
    ))
}

/// The offline step on one map: a global bundle adjustment of every keyframe and landmark, the
/// outlying observations dropped and the landmarks they leave with fewer than two culled.
pub fn optimize(map: Map, iterations: usize) -> Result<(Map, Adjustment), AtlasError> {
    let n = map.keyframes.len();
    adjust(map, n, iterations)
}

fn pose_of(k: &Keyframe) -> Pose3 {
    // A loaded map was validated: every pose is a rotation.
    k.world_from_camera.pose().unwrap_or_else(Pose3::identity)
}

/// A keyframe as a relocalization query: its features, their ideal pixels, its camera.
fn query_of(k: &Keyframe) -> (Features, Vec<(f64, f64)>, camera::Camera) {
    (
        Features {
            keypoints: k.keypoints.clone(),
            descriptors: k.descriptors.clone(),
        },
        k.undistorted_px
            .iter()
            .map(|p| (p[0] as f64, p[1] as f64))
            .collect(),
        k.camera.camera(),
    )
}

/// A similarity `x -> scale * rotation * x + translation`.
#[derive(Debug, Clone, Copy)]
struct Similarity {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    scale: f64,
}

impl Similarity {
    fn point(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * p) + self.translation
    }

    /// `T_first_camera` of a camera at `T_added_camera`.
    fn camera(&self, p: &Pose3) -> Pose3 {
        Pose3 {
            rotation: self.rotation * p.rotation,
            translation_m: self.point(p.translation_m),
        }
    }
}

/// One relocalized keyframe of the added map: its index, `T_first_camera` and inliers.
struct Fix {
    keyframe: usize,
    world_from_camera: Pose3,
    inliers: usize,
}

/// The rotation nearest the weighted sum of `rotations` (the chordal mean).
fn mean_rotation(rotations: &[(Matrix3<f64>, f64)]) -> Matrix3<f64> {
    let sum: Matrix3<f64> = rotations.iter().map(|(r, w)| r * *w).sum();
    let svd = sum.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut s = Matrix3::identity();
            if (u * v_t).determinant() < 0.0 {
                s[(2, 2)] = -1.0;
            }
            u * s * v_t
        }
        _ => rotations
            .first()
            .map(|r| r.0)
            .unwrap_or_else(Matrix3::identity),
    }
}

/// The alignment most fixes agree on, the fixes that agree with it, and how closely.
struct Agreement {
    sim: Similarity,
    support: Vec<usize>,
    residual_m: f64,
}

/// The alignment most fixes agree on, or how many agreed at most when too few did.
fn consensus(
    fixes: &[Fix],
    added: &Map,
    options: &MergeOptions,
    name: &str,
    before: &str,
) -> Result<Result<Agreement, usize>, AtlasError> {
    let turn_of = |f: &Fix| {
        f.world_from_camera.rotation * pose_of(&added.keyframes[f.keyframe]).rotation.transpose()
    };
    let agree_rad = options.agree_deg.to_radians();
    let mut best: Option<(usize, usize, Vec<usize>)> = None;
    for fi in fixes {
        let ri = turn_of(fi);
        let ci = fi.world_from_camera.translation_m;
        let bi = pose_of(&added.keyframes[fi.keyframe]).translation_m;
        let support: Vec<usize> = fixes
            .iter()
            .enumerate()
            .filter(|(_, fj)| {
                let rj = turn_of(fj);
                if rotation_angle_rad(&(ri * rj.transpose())) > agree_rad {
                    return false;
                }
                // With scale unknown the centres are checked after the fit.
                options.with_scale || {
                    let bj = pose_of(&added.keyframes[fj.keyframe]).translation_m;
                    let predicted = ri * (bj - bi) + ci;
                    (predicted - fj.world_from_camera.translation_m).norm() <= options.agree_m
                }
            })
            .map(|(j, _)| j)
            .collect();
        let inliers: usize = support.iter().map(|&j| fixes[j].inliers).sum();
        if best
            .as_ref()
            .is_none_or(|b| (support.len(), inliers) > (b.0, b.1))
        {
            best = Some((support.len(), inliers, support));
        }
    }
    let Some((_, _, mut support)) = best else {
        return Ok(Err(0));
    };
    // Fit, drop the keyframes the fit leaves too far, fit again until none is dropped (each
    // round drops at least one, so this ends; a fixed two rounds refused a side sweep on which
    // 17 of 19 keyframes agreed).
    loop {
        if support.len() < options.min_agreeing {
            return Ok(Err(support.len()));
        }
        let rotation = mean_rotation(
            &support
                .iter()
                .map(|&j| (turn_of(&fixes[j]), fixes[j].inliers as f64))
                .collect::<Vec<_>>(),
        );
        let from: Vec<Vector3<f64>> = support
            .iter()
            .map(|&j| pose_of(&added.keyframes[fixes[j].keyframe]).translation_m)
            .collect();
        let to: Vec<Vector3<f64>> = support
            .iter()
            .map(|&j| fixes[j].world_from_camera.translation_m)
            .collect();
        let n = support.len() as f64;
        let (mean_from, mean_to) = (
            from.iter().sum::<Vector3<f64>>() / n,
            to.iter().sum::<Vector3<f64>>() / n,
        );
        let span_m = to.iter().map(|p| (p - mean_to).norm()).fold(0.0, f64::max) * 2.0;
        let spread: f64 = from.iter().map(|p| (p - mean_from).norm_squared()).sum();
        let fitted = (span_m >= options.min_span_m && spread > 0.0).then(|| {
            from.iter()
                .zip(&to)
                .map(|(f, t)| (t - mean_to).dot(&(rotation * (f - mean_from))))
                .sum::<f64>()
                / spread
        });
        let scale = match (options.with_scale, fitted) {
            (true, Some(s)) => s,
            (true, None) => {
                return Err(AtlasError::Degenerate {
                    name: name.to_string(),
                    span_m,
                    min_m: options.min_span_m,
                })
            }
            // A metric map seen from far enough apart must come out at its own scale.
            (false, Some(s)) if (s - 1.0).abs() > MAX_SCALE_ERROR => {
                return Err(AtlasError::Scale {
                    name: name.to_string(),
                    before: before.to_string(),
                    scale: s,
                })
            }
            (false, _) => 1.0,
        };
        let sim = Similarity {
            rotation,
            translation: mean_to - scale * (rotation * mean_from),
            scale,
        };
        let residuals: Vec<f64> = from
            .iter()
            .zip(&to)
            .map(|(f, t)| (sim.point(*f) - t).norm())
            .collect();
        let kept: Vec<usize> = support
            .iter()
            .zip(&residuals)
            .filter(|(_, r)| **r <= options.agree_m)
            .map(|(j, _)| *j)
            .collect();
        if kept.len() == support.len() {
            let rms = (residuals.iter().map(|r| r * r).sum::<f64>() / n).sqrt();
            return Ok(Ok(Agreement {
                sim,
                support,
                residual_m: rms,
            }));
        }
        support = kept;
    }
}

/// Aligns `added` to `base` (the maps before it, named `before`) and returns their union, not
/// yet adjusted.
fn merge_one(
    base: Map,
    added: Map,
    before: &str,
    name: String,
    options: &MergeOptions,
) -> Result<(Map, Overlap), AtlasError> {
    let reloc_options = RelocOptions {
        orb: OrbOptions {
            scale_factor: added.info.orb_scale_factor,
            levels: added.info.orb_levels,
            ..options.reloc.orb
        },
        ..options.reloc
    };
    let base = Arc::new(base);
    let relocalizer = Relocalizer::new(base.clone(), reloc_options);
    let mut fixes = Vec::new();
    for (k, kf) in added.keyframes.iter().enumerate() {
        let (features, ideal, camera) = query_of(kf);
        let found = relocalizer.localize_features(features, ideal, &camera)?;
        if let (Some(p), true) = (found.world_from_camera, found.quality != Quality::Lost) {
            fixes.push(Fix {
                keyframe: k,
                world_from_camera: p,
                inliers: found.inliers,
            });
        }
    }
    let no_overlap = |agreeing| AtlasError::NoOverlap {
        name: name.clone(),
        before: before.to_string(),
        keyframes: added.keyframes.len(),
        localized: fixes.len(),
        agreeing,
        needed: options.min_agreeing,
    };
    let Agreement {
        sim,
        support,
        residual_m,
    } = match consensus(&fixes, &added, options, &name, before)? {
        Ok(found) => found,
        Err(agreeing) => return Err(no_overlap(agreeing)),
    };
    // Look-alike places relocalize a few keyframes wrongly; most must agree.
    if 2 * support.len() < fixes.len() {
        return Err(AtlasError::Inconsistent {
            name,
            before: before.to_string(),
            localized: fixes.len(),
            agreeing: support.len(),
        });
    }

    // Every added keyframe, aligned, looks for the base's landmarks around where it now is.
    let mut votes: HashMap<u32, HashMap<u32, usize>> = HashMap::new();
    let mut attach: Vec<(usize, usize, u32)> = Vec::new();
    let aligned: Vec<Pose3> = added
        .keyframes
        .iter()
        .map(|k| sim.camera(&pose_of(k)))
        .collect();
    for (k, kf) in added.keyframes.iter().enumerate() {
        let (features, ideal, camera) = query_of(kf);
        let predicted = aligned[k].inverse();
        let Some(found) = relocalizer.track_features(features, ideal, &camera, &predicted)? else {
            continue;
        };
        if !agrees(&found, &aligned[k], options.agree_m) {
            continue;
        }
        let centre = aligned[k].translation_m;
        for &(f, la) in &found.matched {
            let lb = kf.landmarks[f as usize];
            let pa = base.landmarks[la as usize].position();
            if lb == NO_LANDMARK {
                attach.push((k, f as usize, la));
                continue;
            }
            let pb = sim.point(added.landmarks[lb as usize].position());
            if (pb - pa).norm() <= options.fuse_depth_ratio * (pa - centre).norm() {
                *votes.entry(lb).or_default().entry(la).or_default() += 1;
            }
        }
    }
    drop(relocalizer);
    let base = Arc::try_unwrap(base).unwrap_or_else(|shared| (*shared).clone());

    // The union: the base as it is, the added map's keyframes aligned and renumbered, its
    // landmarks fused into the base's or appended.
    let first_added = base.keyframes.len();
    let mut landmarks: Vec<PlacedLandmark> = base
        .landmarks
        .iter()
        .map(|l| (l.position(), l.observations.clone()))
        .collect();
    let mut target = vec![NO_LANDMARK; added.landmarks.len()];
    let mut fused_landmarks = 0;
    for (lb, l) in added.landmarks.iter().enumerate() {
        let winner = votes.get(&(lb as u32)).and_then(|v| {
            v.iter()
                .max_by_key(|(la, n)| (**n, std::cmp::Reverse(**la)))
        });
        target[lb] = match winner {
            Some((&la, _)) => {
                fused_landmarks += 1;
                la
            }
            None => {
                landmarks.push((sim.point(l.position()), Vec::new()));
                (landmarks.len() - 1) as u32
            }
        };
    }
    let mut keyframes = base.keyframes.clone();
    for (k, kf) in added.keyframes.iter().enumerate() {
        let mut kf = kf.clone();
        kf.world_from_camera = StoredPose::from(&aligned[k]);
        for l in kf.landmarks.iter_mut() {
            if *l != NO_LANDMARK {
                *l = target[*l as usize];
            }
        }
        keyframes.push(kf);
    }
    let mut attached_observations = 0;
    for (k, f, la) in attach {
        let l = &mut keyframes[first_added + k].landmarks[f];
        if *l == NO_LANDMARK {
            *l = la;
            attached_observations += 1;
        }
    }
    // Observations of the added keyframes, one per landmark per keyframe (two of its landmarks
    // may have been fused into one).
    for (k, kf) in keyframes.iter_mut().enumerate().skip(first_added) {
        let mut seen = HashSet::new();
        for (f, l) in kf.landmarks.iter_mut().enumerate() {
            if *l == NO_LANDMARK {
                continue;
            }
            if seen.insert(*l) {
                landmarks[*l as usize].1.push((k as u32, f as u32));
            } else {
                *l = NO_LANDMARK;
            }
        }
    }
    let map = reassemble(&base, base.info.source.clone(), keyframes, landmarks)?;
    Ok((
        map,
        Overlap {
            name,
            keyframes: added.keyframes.len(),
            localized: fixes.len(),
            agreeing: support.len(),
            first_from_added: Pose3 {
                rotation: sim.rotation,
                translation_m: sim.translation,
            },
            scale: sim.scale,
            residual_m,
            fused_landmarks,
            attached_observations,
        },
    ))
}

/// Whether a tracked fix stayed near where it was predicted (a fix elsewhere matched a look-alike).
fn agrees(found: &Localization, predicted_world_from_camera: &Pose3, within_m: f64) -> bool {
    found.world_from_camera.is_some_and(|p| {
        (p.translation_m - predicted_world_from_camera.translation_m).norm() <= 2.0 * within_m
    })
}

/// A map of `keyframes` and `landmarks` in `like`'s vocabulary and feature settings: the
/// bag-of-words vectors, weights, index and landmark descriptors made again.
fn reassemble(
    like: &Map,
    source: String,
    keyframes: Vec<Keyframe>,
    landmarks: Vec<PlacedLandmark>,
) -> Result<Map, AtlasError> {
    let options = BuildOptions {
        orb: OrbOptions {
            features: like.info.orb_features as usize,
            scale_factor: like.info.orb_scale_factor,
            levels: like.info.orb_levels,
            ..OrbOptions::default()
        },
        node_depth: like.node_depth,
        ..BuildOptions::default()
    };
    let mut map = map::build::assemble(
        &options,
        source,
        keyframes,
        landmarks,
        Some(like.vocabulary.clone()),
    )?;
    map.info.created_by = like.info.created_by.clone();
    Ok(map)
}

/// Reprojection error (pixels) of `point` seen by `camera_from_world` at `m`.
fn reprojection_px(
    lens: &Lens,
    camera_from_world: &Pose3,
    point: &Vector3<f64>,
    m: &Measurement,
) -> Option<f64> {
    let p = camera_from_world.transform_point(*point);
    (p.z > 1e-3).then(|| {
        let u = lens.pinhole.fx * p.x / p.z + lens.pinhole.cx;
        let v = lens.pinhole.fy * p.y / p.z + lens.pinhole.cy;
        ((u - m.u).powi(2) + (v - m.v).powi(2)).sqrt()
    })
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

/// One global bundle adjustment over every keyframe and landmark, keyframe 0 held. Keypoints
/// with a measured depth are observed as a stereo rig's (the right-image column that depth
/// gives, as SLAM adjusts them), which holds the map's scale; a map without depths is adjusted
/// monocularly, its scale held by a second keyframe of the first map (the one farthest from
/// keyframe 0).
fn adjust(
    map: Map,
    first_keyframes: usize,
    iterations: usize,
) -> Result<(Map, Adjustment), AtlasError> {
    let Some(first) = map.keyframes.first() else {
        return Err(BuildError::Invalid("the map has no keyframes".into()).into());
    };
    let lens = Lens {
        pinhole: first.camera.pinhole(),
        bf: first.depth_baseline_m as f64 * first.camera.fx,
    };
    let orb = OrbOptions {
        scale_factor: map.info.orb_scale_factor,
        levels: map.info.orb_levels,
        ..OrbOptions::default()
    };
    let mut problem = BaProblem::default();
    for k in &map.keyframes {
        problem.poses.push(pose_of(k).inverse());
        problem.fixed.push(false);
    }
    problem.fixed[0] = true;
    let has_depth = lens.bf > 0.0
        && map
            .keyframes
            .iter()
            .any(|k| k.depth_m.iter().any(|d| *d > 0.0));
    let origin = pose_of(first).translation_m;
    if let (false, Some((far, d))) = (
        has_depth,
        map.keyframes[..first_keyframes.min(map.keyframes.len())]
            .iter()
            .enumerate()
            .map(|(i, k)| (i, (pose_of(k).translation_m - origin).norm()))
            .max_by(|a, b| a.1.total_cmp(&b.1)),
    ) {
        if d > 0.01 {
            problem.fixed[far] = true;
        }
    }
    let mut links = Vec::new();
    for (j, l) in map.landmarks.iter().enumerate() {
        problem.points.push(l.position());
        for &(k, f) in &l.observations {
            let kf = &map.keyframes[k as usize];
            let c = &kf.camera;
            let [u, v] = kf.undistorted_px[f as usize];
            // In the first keyframe's pinhole, so one lens serves maps from different cameras.
            let (x, y) = ((u as f64 - c.cx) / c.fx, (v as f64 - c.cy) / c.fy);
            let u = lens.pinhole.fx * x + lens.pinhole.cx;
            let depth_m = kf.depth_m[f as usize] as f64;
            let sigma_px =
                level_scale(&orb, kf.keypoints[f as usize].octave) as f64 * lens.pinhole.fx / c.fx;
            problem.observations.push(BaObservation {
                pose: k as usize,
                point: j,
                measurement: Measurement {
                    u,
                    v: lens.pinhole.fy * y + lens.pinhole.cy,
                    ur: (lens.bf > 0.0 && depth_m > 0.0).then(|| u - lens.bf / depth_m),
                    information: 1.0 / (sigma_px * sigma_px),
                },
            });
            links.push((k, f));
        }
    }
    let errors = |p: &BaProblem| {
        rms(p.observations.iter().filter_map(|o| {
            reprojection_px(&lens, &p.poses[o.pose], &p.points[o.point], &o.measurement)
        }))
    };
    let mut report = Adjustment {
        keyframes: map.keyframes.len(),
        ..Adjustment::default()
    };
    // Five robust iterations, the outliers left out, then the rest (as SLAM's global BA);
    // none at all when asked for none (the maps as aligned, for comparison).
    if iterations > 0 {
        report.iterations += problem.solve(&lens, 5).iterations;
    }
    let outlier: Vec<bool> = (0..problem.observations.len())
        .map(|i| iterations > 0 && problem.is_outlier(&lens, i))
        .collect();
    let mut dropped = HashSet::new();
    let mut kept = Vec::new();
    for (i, o) in problem.observations.iter().enumerate() {
        if outlier[i] {
            dropped.insert(links[i]);
        } else {
            kept.push(*o);
        }
    }
    report.outliers = dropped.len();
    problem.observations = kept;
    report.initial_rms_px = {
        // The kept observations as the maps had them, before any adjustment.
        let mut before = problem.clone();
        before.poses = map.keyframes.iter().map(|k| pose_of(k).inverse()).collect();
        before.points = map.landmarks.iter().map(|l| l.position()).collect();
        errors(&before)
    };
    if iterations > 0 {
        report.iterations += problem.solve(&lens, iterations).iterations;
    }
    report.final_rms_px = errors(&problem);

    let mut keyframes = map.keyframes.clone();
    for (k, kf) in keyframes.iter_mut().enumerate() {
        kf.world_from_camera = StoredPose::from(&problem.poses[k].inverse());
    }
    let mut renumber = vec![NO_LANDMARK; map.landmarks.len()];
    let mut landmarks: Vec<PlacedLandmark> = Vec::new();
    for (j, l) in map.landmarks.iter().enumerate() {
        let observations: Vec<(u32, u32)> = l
            .observations
            .iter()
            .filter(|o| !dropped.contains(o))
            .copied()
            .collect();
        if observations.len() < 2 {
            report.culled_landmarks += 1;
            continue;
        }
        renumber[j] = landmarks.len() as u32;
        landmarks.push((problem.points[j], observations));
    }
    for (k, kf) in keyframes.iter_mut().enumerate() {
        for (f, l) in kf.landmarks.iter_mut().enumerate() {
            if *l != NO_LANDMARK
                && (dropped.contains(&(k as u32, f as u32)) || renumber[*l as usize] == NO_LANDMARK)
            {
                *l = NO_LANDMARK;
            } else if *l != NO_LANDMARK {
                *l = renumber[*l as usize];
            }
        }
    }
    report.landmarks = landmarks.len();
    report.observations = landmarks.iter().map(|l| l.1.len()).sum();
    let source = map.info.source.clone();
    Ok((reassemble(&map, source, keyframes, landmarks)?, report))
}
