//! kornia-slam 0.1 (kornia-rs' Rust port of ORB-SLAM3's tracking and mapping) as a peer of
//! `airswarm slam` on the same stereo folder: a rectified pair in EuRoC layout (what
//! `airswarm video stereo` writes). Each pair gets kornia's own ORB on both images and its own
//! stereo matcher (ORB-SLAM3's row search and SAD refinement), then `SlamSystem::process_frame`.
//! It writes the body's trajectory in TUM format (as `airswarm slam` does for EuRoC) and prints
//! how many frames tracked and the frames per second of the whole per-frame work.
//!
//! `cargo run --release --manifest-path tools/kornia-peer/Cargo.toml -- DIR OUT.tum [FEATURES]`
//! (`KORNIA_DEBUG=1` prints kornia-slam's own per-frame diagnostics).
//!
//! On the simulated 752x480 circle of 480 pairs (0.75 deg a frame) it tracks every frame. On
//! the 960x720 circle of 120 pairs (3 deg a frame) its tracking rejects every frame after the
//! first (`reject: PnpFailed`) and rebuilds the map from each frame's stereo points. Probably
//! (not checked) because with no bag-of-words vocabulary (none ships with the crate) nothing
//! takes over when the projection search from the motion model finds too little.

use kornia_3d::camera::PinholeCamera;
use kornia_algebra::{Mat3F64, Vec3F64};
use kornia_image::{Image, ImageSize};
use kornia_imgproc::features::OrbDetector;
use kornia_slam::stereo::{compute_stereo_matches, StereoMatchConfig};
use kornia_slam::{Frame, SlamConfig, SlamSystem, TrackingStatus};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

const SCALE: f32 = 1.2;
const LEVELS: usize = 8;

/// The ORB pyramid's levels (scale 1.2, bilinear) for the stereo matcher's SAD refinement.
fn pyramid(img: &dataset::GrayImage) -> Vec<Image<u8, 1>> {
    (0..LEVELS)
        .map(|k| {
            let s = SCALE.powi(k as i32);
            let (w, h) = (
                ((img.width as f32 / s).round() as usize).max(1),
                ((img.height as f32 / s).round() as usize).max(1),
            );
            let (fx, fy) = (img.width as f32 / w as f32, img.height as f32 / h as f32);
            let mut out = vec![0u8; w * h];
            for y in 0..h {
                let sy = ((y as f32 + 0.5) * fy - 0.5).clamp(0.0, (img.height - 1) as f32);
                let y0 = (sy as usize).min(img.height.saturating_sub(2));
                let ay = sy - y0 as f32;
                for x in 0..w {
                    let sx = ((x as f32 + 0.5) * fx - 0.5).clamp(0.0, (img.width - 1) as f32);
                    let x0 = (sx as usize).min(img.width.saturating_sub(2));
                    let ax = sx - x0 as f32;
                    let p = |dx: usize, dy: usize| {
                        img.data[(y0 + dy).min(img.height - 1) * img.width
                            + (x0 + dx).min(img.width - 1)] as f32
                    };
                    let top = p(0, 0) * (1.0 - ax) + p(1, 0) * ax;
                    let bottom = p(0, 1) * (1.0 - ax) + p(1, 1) * ax;
                    out[y * w + x] = (top * (1.0 - ay) + bottom * ay).round() as u8;
                }
            }
            Image::new(
                ImageSize {
                    width: w,
                    height: h,
                },
                out,
            )
            .expect("sizes agree")
        })
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: kornia-peer DIR OUT.tum [FEATURES]".into());
    }
    let dir = PathBuf::from(&args[1]);
    let out = PathBuf::from(&args[2]);
    let features: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(1200);
    let left = dataset::euroc_camera(&dir, "cam0")?;
    let right = dataset::euroc_camera(&dir, "cam1")?;
    let right_from_left = right
        .body_from_camera
        .inverse()
        .compose(&left.body_from_camera);
    let cam = &left.camera;
    // Its stereo matcher searches along rows.
    let rectified = cam.distortion.iter().all(|d| *d == 0.0)
        && (right_from_left.rotation - nalgebra::Matrix3::identity()).amax() < 1e-9
        && right_from_left.translation_m.y.abs() < 1e-9
        && right_from_left.translation_m.z.abs() < 1e-9;
    if !rectified {
        return Err("kornia-slam's stereo matcher needs a rectified, row-aligned pair".into());
    }
    let baseline = right_from_left.translation_m.norm();
    let camera = PinholeCamera {
        fx: cam.fx,
        fy: cam.fy,
        cx: cam.cx,
        cy: cam.cy,
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
    };
    let mut config = SlamConfig {
        // ORB-SLAM3's close-point depth for stereo: 35 baselines.
        stereo_close_depth_m: Some(35.0 * baseline),
        ..Default::default()
    };
    // Tracking keeps only the matches within this many pixels of where the predicted pose
    // puts them (25 by default), and has no RANSAC: the second frame of a map, which has no
    // velocity to predict with, fails when the camera moved further than that between frames.
    if let Some(px) = std::env::var("KORNIA_PRIOR_GATE_PX")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        config.map_projection.pnp.prior_reproj_threshold_px = px;
    }
    let mut slam = SlamSystem::new(camera, config);
    slam.set_debug(std::env::var_os("KORNIA_DEBUG").is_some());
    let orb = OrbDetector {
        n_keypoints: features,
        ..Default::default()
    };
    let match_config = StereoMatchConfig::new(baseline as f32, cam.fx as f32, SCALE, LEVELS);
    let body_from_camera = left.body_from_camera;
    let mut file = std::io::BufWriter::new(std::fs::File::create(&out)?);
    let (mut tracked, mut skipped, mut total_s) = (0usize, 0usize, 0.0f64);
    // Seconds in kornia's ORB (both images), in its stereo matcher (with this tool's pyramids)
    // and in `process_frame`.
    let mut stage_s = [0.0f64; 3];
    let mut previous: Option<Image<u8, 1>> = None;
    let n = left.frames.len().min(right.frames.len());
    for (idx, (lf, rf)) in left.frames.iter().zip(&right.frames).take(n).enumerate() {
        let (l, r) = (dataset::read_gray(&lf.path)?, dataset::read_gray(&rf.path)?);
        let size = ImageSize {
            width: l.width,
            height: l.height,
        };
        let limg: Image<u8, 1> = Image::new(size, l.data.clone())?;
        let rimg: Image<u8, 1> = Image::new(
            ImageSize {
                width: r.width,
                height: r.height,
            },
            r.data.clone(),
        )?;
        // Reading the images is not timed; everything from features to pose is.
        let started = Instant::now();
        let lfeat = orb.detect_and_extract_u8(&limg)?;
        let rfeat = orb.detect_and_extract_u8(&rimg)?;
        stage_s[0] += started.elapsed().as_secs_f64();
        let t = Instant::now();
        let stereo =
            compute_stereo_matches(&pyramid(&l), &pyramid(&r), &lfeat, &rfeat, &match_config);
        stage_s[1] += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let count = lfeat.keypoints_xy.len();
        if std::env::var_os("KORNIA_DEBUG").is_some() {
            let mut d: Vec<f32> = stereo.depth.iter().copied().filter(|d| *d > 0.0).collect();
            d.sort_by(f32::total_cmp);
            eprintln!(
                "{idx}: {} right, {} stereo, depth median {:?}",
                rfeat.keypoints_xy.len(),
                d.len(),
                d.get(d.len() / 2)
            );
        }
        let frame = Frame {
            idx,
            features: lfeat,
            pose_world_to_cam: kornia_3d::pose::Pose3d::IDENTITY,
            image_size: size,
            keypoint_colors: vec![[128; 3]; count],
            u_right: stereo.u_right,
            depth: stereo.depth,
            keypoints_undist: Vec::new(),
        };
        let result = slam.process_frame(frame, previous.as_ref(), &limg, lf.stamp_s, Vec::new());
        stage_s[2] += t.elapsed().as_secs_f64();
        total_s += started.elapsed().as_secs_f64();
        if std::env::var_os("KORNIA_DEBUG").is_some() {
            for m in slam.drain_debug_messages() {
                eprintln!("{idx}: {m}");
            }
            eprintln!("{idx}: {:?} stereo {}", result.status, count);
        }
        previous = Some(limg);
        if matches!(result.status, TrackingStatus::Skipped) {
            skipped += 1;
            continue;
        }
        tracked += 1;
        let cam_from_world = to_pose(&result.pose_world_to_cam);
        // The body's pose, as `airswarm slam` writes it for EuRoC.
        let world_from_body = cam_from_world
            .inverse()
            .compose(&body_from_camera.inverse());
        let q = nalgebra::UnitQuaternion::from_matrix(&world_from_body.rotation);
        let t = world_from_body.translation_m;
        writeln!(
            file,
            "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
            lf.stamp_s, t.x, t.y, t.z, q.i, q.j, q.k, q.w
        )?;
    }
    file.flush()?;
    let per_frame_ms = stage_s.map(|s| s * 1e3 / n.max(1) as f64);
    println!(
        "kornia-slam 0.1: {n} pairs, {tracked} tracked, {skipped} skipped; {:.1} frames/s (per frame: ORB of both images {:.1} ms, stereo matching {:.1} ms, process_frame {:.1} ms; mapping on its own thread); wrote {}",
        n as f64 / total_s,
        per_frame_ms[0],
        per_frame_ms[1],
        per_frame_ms[2],
        out.display()
    );
    Ok(())
}

fn to_pose(p: &kornia_3d::pose::Pose3d) -> geometry::rigid::Pose3 {
    let (r, t): (Mat3F64, Vec3F64) = p.to_rt();
    let c = r.0.to_cols_array();
    let t = t.to_array();
    geometry::rigid::Pose3 {
        rotation: nalgebra::Matrix3::from_column_slice(&c),
        translation_m: nalgebra::Vector3::new(t[0], t[1], t[2]),
    }
}
