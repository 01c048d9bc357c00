//! The map's world frame made z-up: from gravity where the recording has an accelerometer
//! (EuRoC `imu0`, TUM `accelerometer.txt`); else from the cameras themselves when they all
//! stayed level (a drone's or a robot's camera: a hovering Tello's looks straight ahead), with
//! the floor found along that up; else from the dominant floor plane under the cameras. The origin goes below (or, without
//! a floor, at) the first camera, and x along its view; `airswarm map align` moves it
//! afterwards (a given transform, or three or more named points).

use geometry::rigid::Pose3;
use nalgebra::{Matrix3, Vector3};

/// How the vertical was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Up {
    /// The accelerometer's mean specific force over the run: `samples` readings, and how far
    /// (degrees) that up is from the cameras' mean up (`-y`), which is how much they looked up
    /// or down on average.
    Gravity {
        /// Accelerometer readings averaged.
        samples: usize,
        /// Angle between that up and the cameras' mean up (degrees).
        from_cameras_deg: f64,
    },
    /// Stereo-inertial tracking's gravity (estimated with the biases over the keyframes), and
    /// how far its up is from the cameras' mean up.
    Inertial {
        /// Angle between that up and the cameras' mean up (degrees).
        from_cameras_deg: f64,
    },
    /// Every camera's up (`-y`) within [`LEVEL_SPREAD_DEG`] of their mean, which is taken as
    /// up; z = 0 on the floor layer of `floor_inliers` landmarks below them, if one was found.
    LevelCameras {
        /// Landmarks in the floor layer found along that up; `None`: no floor, z = 0 at the
        /// first camera.
        floor_inliers: Option<usize>,
    },
    /// The plane holding `inliers` landmarks under every camera; its height is z = 0.
    Floor {
        /// Landmarks on the plane.
        inliers: usize,
    },
    /// Neither: the first camera's up (`-y`) is taken as up.
    FirstCamera,
}

/// How the vertical was found, and the angle of accelerometer readings that were not used
/// because their up pointed more than [`GRAVITY_MAX_FROM_CAMERAS_DEG`] from the cameras'.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levelled {
    /// How the vertical was found.
    pub up: Up,
    /// The angle (degrees) between the accelerometer's up and the cameras', when that made the
    /// readings rejected.
    pub rejected_gravity_deg: Option<f64>,
}

/// How far a camera's up may stray from the others' for the rig to count as level (degrees).
pub const LEVEL_SPREAD_DEG: f64 = 3.0;

/// The cameras' mean up (`-y` of each `T_world_camera`), if every one is within
/// [`LEVEL_SPREAD_DEG`] of it: then the rig kept its camera level, and that is the vertical to
/// better than a plane fitted to noisy far landmarks (a 3-point plane on the simulated room's
/// floor came out 6.6 degrees off).
pub fn level_up(cameras: &[Pose3]) -> Option<Vector3<f64>> {
    if cameras.len() < 3 {
        return None;
    }
    let mean = cameras_up(cameras)?;
    let cos = LEVEL_SPREAD_DEG.to_radians().cos();
    cameras
        .iter()
        .all(|c| -c.rotation.column(1).dot(&mean) >= cos)
        .then_some(mean)
}

/// The floor along a known `up`: the densest 4 cm layer of landmarks at least 0.3 m below every
/// camera (30 landmarks at least), refined to their mean height. Returns `d` (`up.p + d = 0` on
/// the floor) and the layer's landmarks.
pub fn floor_along(
    up: &Vector3<f64>,
    landmarks: &[Vector3<f64>],
    cameras: &[Pose3],
) -> Option<(f64, usize)> {
    let lowest_camera = cameras
        .iter()
        .map(|c| up.dot(&c.translation_m))
        .reduce(f64::min)?;
    let mut heights: Vec<f64> = landmarks
        .iter()
        .map(|p| up.dot(p))
        .filter(|h| *h <= lowest_camera - 0.3)
        .collect();
    heights.sort_by(f64::total_cmp);
    // Sliding window: heights[i..j] within 4 cm of heights[i].
    let (mut best, mut j) = ((0, 0), 0);
    for i in 0..heights.len() {
        while j < heights.len() && heights[j] - heights[i] <= 0.04 {
            j += 1;
        }
        if j - i > best.1 - best.0 {
            best = (i, j);
        }
    }
    let layer = &heights[best.0..best.1];
    if layer.len() < 30 {
        return None;
    }
    let h = layer.iter().sum::<f64>() / layer.len() as f64;
    Some((-h, layer.len()))
}

pub use dataset::accelerometer::Reading;

/// Readings whose up is further than this from the cameras' mean up (`-y`) are not used: no
/// handheld, robot or drone camera spends a run upside down, but an accelerometer read in the
/// wrong axes, or with the opposite sign convention, says it did.
pub const GRAVITY_MAX_FROM_CAMERAS_DEG: f64 = 120.0;

/// The cameras' mean up (`-y` of each `T_world_camera`), if they agree on one.
pub fn cameras_up(cameras: &[Pose3]) -> Option<Vector3<f64>> {
    cameras
        .iter()
        .map(|c| -c.rotation.column(1).into_owned())
        .sum::<Vector3<f64>>()
        .try_normalize(1e-9)
}

/// How far (degrees) `up` is from the cameras' mean up (0 when they agree on none).
pub fn from_cameras_up_deg(cameras: &[Pose3], up: &Vector3<f64>) -> f64 {
    cameras_up(cameras).map_or(0.0, |c| c.dot(up).clamp(-1.0, 1.0).acos().to_degrees())
}

/// Up in the map's frame from accelerometer readings: each reading near a keyframe's stamp
/// is turned into the map by that keyframe's orientation and the mean taken, so the drone's
/// own accelerations average out and gravity stays.
pub fn up_from_accelerometer(
    keyframes: &[(f64, Pose3)],
    readings: &[Reading],
    camera_from_imu: &Matrix3<f64>,
) -> Option<(Vector3<f64>, usize)> {
    let mut sum = Vector3::zeros();
    let mut n = 0;
    for (stamp, world_from_camera) in keyframes {
        let i = readings.partition_point(|r| r.0 < stamp - 0.25);
        for r in readings[i..].iter().take_while(|r| r.0 <= stamp + 0.25) {
            sum += world_from_camera.rotation * camera_from_imu * r.1;
            n += 1;
        }
    }
    (n > 0 && sum.norm() > 1e-6).then(|| (sum.normalize(), n))
}

/// The dominant plane with every camera at least 0.3 m above it and its normal within 35
/// degrees of the cameras' mean up, by RANSAC over the landmarks (2 cm), refined on its
/// inliers. Returns the unit normal (pointing at the cameras), the offset `d` (`n.p + d = 0`)
/// and the inliers.
pub fn floor_plane(
    landmarks: &[Vector3<f64>],
    cameras: &[Pose3],
) -> Option<(Vector3<f64>, f64, usize)> {
    if landmarks.len() < 50 || cameras.is_empty() {
        return None;
    }
    let up_guess = cameras_up(cameras)?;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut draw = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % landmarks.len() as u64) as usize
    };
    let mut best: Option<(Vector3<f64>, f64, usize)> = None;
    for _ in 0..500 {
        let (a, b, c) = (landmarks[draw()], landmarks[draw()], landmarks[draw()]);
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-9 {
            continue;
        }
        let mut n = n.normalize();
        if n.dot(&up_guess) < 0.0 {
            n = -n;
        }
        if n.dot(&up_guess) < 35f64.to_radians().cos() {
            continue;
        }
        let d = -n.dot(&a);
        if cameras.iter().any(|c| n.dot(&c.translation_m) + d < 0.3) {
            continue;
        }
        let count = landmarks
            .iter()
            .filter(|p| (n.dot(p) + d).abs() < 0.02)
            .count();
        if best.is_none_or(|b| count > b.2) {
            best = Some((n, d, count));
        }
    }
    let (n, d, _) = best?;
    let inliers: Vec<Vector3<f64>> = landmarks
        .iter()
        .filter(|p| (n.dot(p) + d).abs() < 0.02)
        .copied()
        .collect();
    if inliers.len() < 30 {
        return None;
    }
    let mean = inliers.iter().sum::<Vector3<f64>>() / inliers.len() as f64;
    let cov = inliers
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>();
    let eig = cov.symmetric_eigen();
    let (k, _) = eig.eigenvalues.argmin();
    let mut normal = eig.eigenvectors.column(k).into_owned();
    if normal.dot(&n) < 0.0 {
        normal = -normal;
    }
    Some((normal, -normal.dot(&mean), inliers.len()))
}

/// `T_new_map`: z along `up`, x along the first camera's view (made horizontal), the origin
/// under the first camera at `height_m` below it (0 without a floor).
pub fn z_up(up: Vector3<f64>, first: &Pose3, height_m: f64) -> Pose3 {
    let z = up.normalize();
    let forward = first.rotation.column(2).into_owned();
    let mut x = forward - z * forward.dot(&z);
    if x.norm() < 1e-6 {
        x = first.rotation.column(0).into_owned() - z * first.rotation.column(0).dot(&z);
    }
    let x = x.normalize();
    let y = z.cross(&x);
    // Rows are the new axes in the map's frame.
    let rotation = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let origin = first.translation_m - z * height_m;
    Pose3 {
        rotation,
        translation_m: -(rotation * origin),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_under_tilted_cameras_becomes_z_0() {
        // Cameras at 1.2 m looking along +x, tilted 10 degrees; a floor and a wall of points.
        let tilt = nalgebra::Rotation3::from_euler_angles(10f64.to_radians(), 0.0, 0.0);
        // Camera axes (x right, y down, z forward) in a z-up world looking along +x.
        let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let cams: Vec<Pose3> = (0..5)
            .map(|i| Pose3 {
                rotation: tilt.into_inner() * base,
                translation_m: Vector3::new(0.3 * i as f64, 0.0, 1.2),
            })
            .collect();
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..10 {
                pts.push(Vector3::new(i as f64 * 0.1, j as f64 * 0.1 - 0.5, 0.0));
                pts.push(Vector3::new(4.0, j as f64 * 0.1 - 0.5, i as f64 * 0.05));
            }
        }
        let (n, d, inliers) = floor_plane(&pts, &cams).unwrap();
        assert!(inliers >= 400, "{inliers}");
        let t = z_up(n, &cams[0], n.dot(&cams[0].translation_m) + d);
        for p in pts.iter().step_by(2) {
            assert!(t.transform_point(*p).z.abs() < 1e-6);
        }
        let c = t.transform_point(cams[0].translation_m);
        assert!((c - Vector3::new(0.0, 0.0, 1.2)).norm() < 1e-6, "{c}");
    }

    #[test]
    fn level_cameras_give_up_and_the_floor_layer_its_height() {
        // A level rig turning on the spot 1.2 m up, in a world tilted 5 degrees: up is the
        // tilted z. Points: a floor (2 cm noise) and a crate top 0.4 m below the cameras.
        let tilt = nalgebra::Rotation3::from_euler_angles(0.0, 5f64.to_radians(), 0.0);
        let base = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let cams: Vec<Pose3> = (0..12)
            .map(|i| {
                let yaw = nalgebra::Rotation3::from_axis_angle(
                    &Vector3::z_axis(),
                    i as f64 * 30f64.to_radians(),
                );
                Pose3 {
                    rotation: tilt.into_inner() * yaw.into_inner() * base,
                    translation_m: tilt * Vector3::new(0.0, 0.0, 1.2),
                }
            })
            .collect();
        let up = level_up(&cams).unwrap();
        assert!((up - tilt * Vector3::z()).norm() < 1e-9, "{up}");
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let noise = 0.02 * (((i * 7 + j * 13) % 11) as f64 / 10.0 - 0.5);
                pts.push(tilt * Vector3::new(i as f64 * 0.2 - 3.0, j as f64 * 0.2 - 3.0, noise));
            }
        }
        for i in 0..10 {
            for j in 0..10 {
                pts.push(tilt * Vector3::new(1.0 + i as f64 * 0.05, j as f64 * 0.05, 0.8));
            }
        }
        let (d, n) = floor_along(&up, &pts, &cams).unwrap();
        assert!(n >= 800, "{n}");
        assert!(d.abs() < 0.005, "{d}");
        // A camera tipped 10 degrees: not a level rig.
        let mut tipped = cams.clone();
        tipped[3].rotation = nalgebra::Rotation3::from_euler_angles(10f64.to_radians(), 0.0, 0.0)
            .into_inner()
            * tipped[3].rotation;
        assert!(level_up(&tipped).is_none());
    }

    #[test]
    fn accelerometer_readings_average_to_up_in_the_map() {
        // A file with comments, a short line and a non-number: three readings remain.
        let dir = std::env::temp_dir().join(format!("airswarm-acc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("accelerometer.txt"),
            "# accelerometer data\n# timestamp ax ay az\n1.0 0 -9.81 0\n1.1 0 -9.8\n1.2 0 x 0\n1.3 0.5 -9.7 0.1\n1.4 -0.5 -9.9 -0.1\n",
        )
        .unwrap();
        let r = dataset::accelerometer::tum(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(r.len(), 3);
        assert!((r[1].1 - Vector3::new(0.5, -9.7, 0.1)).norm() < 1e-12);
        // Cameras turning about a tilted vertical while accelerating back and forth: the
        // readings (specific force in the camera's axes) average to that vertical.
        let up = Vector3::new(0.1, -0.2, 1.0).normalize();
        let turn = |i: usize| {
            nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(up), i as f64 * 0.3)
                .into_inner()
        };
        let base = nalgebra::Rotation3::rotation_between(&Vector3::z(), &up)
            .unwrap()
            .into_inner()
            * Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let keyframes: Vec<(f64, Pose3)> = (0..20)
            .map(|i| {
                let pose = Pose3 {
                    rotation: turn(i) * base,
                    translation_m: Vector3::zeros(),
                };
                (i as f64, pose)
            })
            .collect();
        let mut readings = Vec::new();
        for (stamp, pose) in &keyframes {
            for k in 0..10 {
                let shake = Vector3::new(1.0, -0.5, 0.3) * if k % 2 == 0 { 1.0 } else { -1.0 };
                let world = up * 9.81 + shake;
                readings.push((
                    stamp - 0.2 + k as f64 * 0.04,
                    pose.rotation.transpose() * world,
                ));
            }
        }
        let (found, n) =
            up_from_accelerometer(&keyframes, &readings, &Matrix3::identity()).unwrap();
        assert_eq!(n, 200);
        assert!(found.dot(&up) > (0.1f64).to_radians().cos(), "{found}");
        let cams: Vec<Pose3> = keyframes.iter().map(|k| k.1).collect();
        assert!(cameras_up(&cams).unwrap().dot(&found) > 0.99);
    }
}
