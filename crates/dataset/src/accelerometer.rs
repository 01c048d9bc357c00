//! Accelerometer readings as the datasets record them: TUM's `accelerometer.txt` (EuRoC's
//! come with its gyroscope from [`crate::imu`]).

use nalgebra::Vector3;
use std::path::Path;

/// One accelerometer reading: stamp (s) and specific force (m/s^2) in the IMU's frame.
pub type Reading = (f64, Vector3<f64>);

/// `R_camera_kinect`: the Kinect's accelerometer reads in the device's axes (x left, y up, z
/// forward, as libfreenect reports them), the colour camera's turned 180 deg about the optical
/// axis. A real fr1 sequence at rest, the camera pitched down at a desk, reads about
/// (0.7, 7.8, -5.6) m/s^2: up along the device's +y and out of its back, which in the camera's
/// axes (y down) is (-0.7, -7.8, -5.6), up and behind a camera looking down. Read in the
/// camera's own axes those readings put up 148 deg from the cameras' and were refused.
pub fn tum_camera_from_kinect() -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))
}

/// TUM's `accelerometer.txt` (`timestamp ax ay az`, m/s^2, `#` comments): the Kinect's own
/// accelerometer, in its axes ([`tum_camera_from_kinect`] turns them into the camera's). The
/// levelling's check still catches a recording whose axes differ (gravity would point out of
/// the cameras' top).
pub fn tum(dir: &Path) -> Option<Vec<Reading>> {
    let text = std::fs::read_to_string(dir.join("accelerometer.txt")).ok()?;
    let out: Vec<Reading> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|line| {
            let v: Vec<f64> = line
                .split_whitespace()
                .map_while(|s| s.parse().ok())
                .collect();
            (v.len() == 4 && v.iter().all(|x| x.is_finite()))
                .then(|| (v[0], Vector3::new(v[1], v[2], v[3])))
        })
        .collect();
    (!out.is_empty()).then_some(out)
}
