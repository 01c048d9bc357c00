//! Relocalization of real frames (TUM fr3_teddy, ../shared/data) against a map surveyed from
//! other frames of the same recording: the frames between keyframes are found where the motion
//! capture saw them; a blank picture is lost, not misplaced; a picture of the wrong size is an
//! error.

use airswarm_reloc::{Quality, RelocError, RelocOptions, Relocalizer};
use camera::Camera;
use dataset::FrameSpec;
use std::path::PathBuf;
use std::sync::Arc;
use vision::Gray;

fn tum() -> PathBuf {
    testdata::shared("tum-fr3-teddy-200")
}

fn relocalizer() -> (Relocalizer, Camera) {
    let seq = recording::Recording::Tum {
        dir: tum(),
        camera: tum().join("camera.yaml"),
    };
    let frames: FrameSpec = "5-199:10".parse().unwrap();
    let s = survey::survey(
        &seq,
        None,
        &frames,
        map::build::BuildOptions::default(),
        None,
        &mut |_, _, _| {},
    )
    .unwrap();
    let camera = Camera::load(&tum().join("camera.yaml")).unwrap();
    (
        Relocalizer::new(Arc::new(s.map), RelocOptions::default()),
        camera,
    )
}

#[test]
fn frames_between_keyframes_are_found_where_the_motion_capture_saw_them() {
    let (reloc, camera) = relocalizer();
    let tum = dataset::tum_sequence(&tum()).unwrap();
    let gt = tum.ground_truth.as_ref().unwrap();
    let mut tried = 0;
    for f in tum.rgb.iter().filter(|f| f.index % 40 == 20) {
        let Some(want) = dataset::pose_at(gt, f.stamp_s, 0.02) else {
            continue;
        };
        tried += 1;
        let image = dataset::read_gray(&f.path).unwrap();
        let l = reloc.localize(survey::gray(&image), &camera).unwrap();
        assert_eq!(l.quality, Quality::Good, "frame {}: {l:?}", f.index);
        let got = l.world_from_camera.unwrap();
        let error_m = (got.translation_m - want.translation_m).norm();
        assert!(error_m < 0.03, "frame {}: {error_m:.3} m off", f.index);
    }
    assert!(tried >= 4, "only {tried} frames had ground truth");
}

#[test]
fn a_blank_picture_is_lost_and_a_wrong_size_is_an_error() {
    let (reloc, camera) = relocalizer();
    let (w, h) = (camera.width as usize, camera.height as usize);
    let blank = vec![128u8; w * h];
    let l = reloc
        .localize(
            Gray {
                width: w,
                height: h,
                data: &blank,
            },
            &camera,
        )
        .unwrap();
    assert_eq!(l.quality, Quality::Lost);
    assert!(l.world_from_camera.is_none() && l.inliers == 0, "{l:?}");
    let small = vec![0u8; 320 * 240];
    let e = reloc
        .localize(
            Gray {
                width: 320,
                height: 240,
                data: &small,
            },
            &camera,
        )
        .unwrap_err();
    assert!(matches!(e, RelocError::Size { got_w: 320, .. }), "{e}");
}
