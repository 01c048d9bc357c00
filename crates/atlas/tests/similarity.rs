//! Merging a map with a moved copy of itself (TUM fr3_teddy surveyed at its motion-capture
//! poses, ../shared/data): the alignment found is the one applied; a copy at half the scale
//! and without depths (as a map known only up to scale) is placed by Sim(3) with its scale, and
//! refused by SE(3) rather than merged at the wrong scale (without the check that most
//! relocalized keyframes agree, SE(3) merged it on 3 of its 19 keyframes).

use airswarm_atlas::{merge, AtlasError, MergeOptions};
use geometry::rigid::{rotation_angle_rad, Pose3};
use map::{Map, StoredPose};
use nalgebra::{Rotation3, Vector3};
use std::path::PathBuf;

fn tum() -> PathBuf {
    testdata::shared("tum-fr3-teddy-200")
}

fn surveyed() -> Map {
    let seq = recording::Recording::Tum {
        dir: tum(),
        camera: tum().join("camera.yaml"),
    };
    let frames: dataset::FrameSpec = "5-199:10".parse().unwrap();
    survey::survey(
        &seq,
        None,
        &frames,
        map::build::BuildOptions::default(),
        None,
        &mut |_, _, _| {},
    )
    .unwrap()
    .map
}

/// `map` moved by `moved_from_map` at `scale` (positions scaled first), depths dropped when
/// `keep_depth` is false.
fn moved(map: &Map, moved_from_map: &Pose3, scale: f64, keep_depth: bool) -> Map {
    let mut m = map.clone();
    for k in &mut m.keyframes {
        let mut p = k.world_from_camera.pose().unwrap();
        p.translation_m *= scale;
        k.world_from_camera = StoredPose::from(&moved_from_map.compose(&p));
        if !keep_depth {
            k.depth_m.iter_mut().for_each(|d| *d = f32::NAN);
            k.depth_baseline_m = 0.0;
        }
    }
    for l in &mut m.landmarks {
        let p = moved_from_map.transform_point(l.position() * scale);
        l.position_w = [p.x, p.y, p.z];
    }
    m
}

fn motion() -> Pose3 {
    Pose3 {
        rotation: Rotation3::from_euler_angles(0.1, -0.2, 0.7).into_inner(),
        translation_m: Vector3::new(1.5, -0.4, 0.3),
    }
}

#[test]
fn a_moved_copy_is_placed_where_it_was_moved_from() {
    let map = surveyed();
    let copy = moved(&map, &motion(), 1.0, true);
    let (merged, report) = merge(
        vec![("map".into(), map.clone()), ("copy".into(), copy)],
        &MergeOptions::default(),
    )
    .unwrap();
    let o = &report.overlaps[0];
    assert_eq!(o.localized, map.keyframes.len(), "{o:?}");
    // T_first_added undoes the motion.
    let back = o.first_from_added.compose(&motion());
    assert!(
        rotation_angle_rad(&back.rotation).to_degrees() < 0.2,
        "{o:?}"
    );
    assert!(back.translation_m.norm() < 0.01, "{o:?}");
    assert_eq!(o.scale, 1.0);
    // The copy's landmarks are the map's: nearly all fused, the union barely larger.
    assert!(
        o.fused_landmarks as f64 >= 0.8 * map.landmarks.len() as f64,
        "{o:?} of {}",
        map.landmarks.len()
    );
    assert!(merged.landmarks.len() < map.landmarks.len() * 13 / 10);
    assert_eq!(merged.keyframes.len(), 2 * map.keyframes.len());
    // The copy's keyframes end where the map's are.
    let n = map.keyframes.len();
    for k in 0..n {
        let (a, b) = (
            merged.keyframes[k].world_from_camera.pose().unwrap(),
            merged.keyframes[n + k].world_from_camera.pose().unwrap(),
        );
        assert!(
            (a.translation_m - b.translation_m).norm() < 0.01,
            "keyframe {k}"
        );
    }
}

#[test]
fn a_copy_known_only_up_to_scale_needs_sim3() {
    let map = surveyed();
    let copy = moved(&map, &motion(), 0.5, false);
    let maps = vec![("map".into(), map.clone()), ("copy".into(), copy)];
    let refused = merge(maps.clone(), &MergeOptions::default());
    assert!(
        matches!(
            refused,
            Err(AtlasError::Inconsistent { .. } | AtlasError::Scale { .. })
        ),
        "{:?}",
        refused.map(|r| r.1)
    );
    let (_, report) = merge(
        maps,
        &MergeOptions {
            with_scale: true,
            ..MergeOptions::default()
        },
    )
    .unwrap();
    let o = &report.overlaps[0];
    assert!((o.scale - 2.0).abs() < 0.02, "{o:?}");
    assert!(o.residual_m < 0.02, "{o:?}");
}
