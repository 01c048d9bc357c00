//! A simulated stereo recording of the room (`airswarm video stereo`): a rig carried along a
//! path, both cameras rendered from the room's photographs, written as a EuRoC folder with true
//! poses and a simulated IMU, for the SLAM to map as it maps a real recording.

use crate::shim::Context;
use crate::HarnessError;
use std::path::{Path, PathBuf};

/// A simulated stereo recording along `path`, written to `out` as a EuRoC folder.
#[derive(Debug, Clone)]
pub struct StereoSweep {
    /// The folder to write.
    pub out: PathBuf,
    /// Stereo pairs over the whole path.
    pub frames: usize,
    /// Pairs a second.
    pub rate_hz: u32,
    /// Each camera's width, pixels (a RealSense D455's: 848).
    pub width: usize,
    /// Each camera's height, pixels (480).
    pub height: usize,
    /// Horizontal field of view of each (rectified, undistorted) camera.
    pub hfov_deg: f64,
    /// Distance from cam0 to cam1, to the right.
    pub baseline_m: f64,
    /// The circle's radius, or the half-width of the eight or the wall loop.
    pub radius_m: f64,
    /// Where the rig goes.
    pub path: RigPath,
    /// Turns the whole path about the room's vertical axis through its centre.
    pub turn_deg: f64,
}

impl StereoSweep {
    /// `frames` pairs of a D455-like rig (848x480, 90 degrees across, 9.5 cm apart) at 20 Hz,
    /// round the room's centre on a 1 m circle, into `out`.
    pub fn new(out: &std::path::Path, frames: usize) -> StereoSweep {
        StereoSweep {
            out: out.to_path_buf(),
            frames,
            rate_hz: 20,
            width: 848,
            height: 480,
            hfov_deg: 90.0,
            baseline_m: 0.095,
            radius_m: 1.0,
            path: RigPath::Circle,
            turn_deg: 0.0,
        }
    }
}

impl std::str::FromStr for RigPath {
    type Err = String;
    fn from_str(s: &str) -> Result<RigPath, String> {
        match s {
            "circle" => Ok(RigPath::Circle),
            "eight" => Ok(RigPath::Eight),
            "wall" => Ok(RigPath::Wall),
            _ => Err(format!("{s:?}: circle, eight or wall")),
        }
    }
}

/// A 4x4 row-major matrix in EuRoC's sensor.yaml layout.
fn t_bs(m: [[f64; 4]; 4]) -> String {
    let rows: Vec<String> = m
        .iter()
        .map(|r| {
            r.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    format!(
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n",
        rows.join(",\n         ")
    )
}

/// Where the stereo rig goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RigPath {
    /// A circle round the room's centre at 1.2 m, facing out.
    Circle,
    /// A figure of eight of that half-width, turning once as it goes (it crosses its own path
    /// in the middle, a second loop to close).
    Eight,
    /// A loop in the vertical plane x = 0 facing +x, that half-width along y and 0.9-1.7 m up,
    /// yawing +/-20 deg (where `demo --vision` flies its letters).
    Wall,
}

/// A body pose and its velocity turned by `angle_rad` about the room's vertical axis.
fn turned(
    body: geometry::Pose,
    velocity: geometry::Vec3,
    angle_rad: f64,
) -> (geometry::Pose, geometry::Vec3) {
    let turn = |v| geometry::Pose::new(0.0, 0.0, 0.0, angle_rad).body_to_world(v);
    (
        geometry::Pose {
            position_m: turn(body.position_m),
            yaw_rad: body.yaw_rad + angle_rad,
        },
        turn(velocity),
    )
}

impl RigPath {
    /// The body pose at phase `a` (0 to 2 pi over the sweep) and its velocity per radian of `a`.
    fn at(self, radius_m: f64, a: f64) -> (geometry::Pose, geometry::Vec3) {
        use geometry::{Pose, Vec3};
        match self {
            RigPath::Circle => (
                Pose::new(radius_m * a.cos(), radius_m * a.sin(), 1.2, a),
                Vec3::new(-radius_m * a.sin(), radius_m * a.cos(), 0.0),
            ),
            RigPath::Eight => (
                Pose::new(radius_m * a.sin(), radius_m * a.sin() * a.cos(), 1.2, a),
                Vec3::new(radius_m * a.cos(), radius_m * (2.0 * a).cos(), 0.0),
            ),
            // An ellipse across the letters' plane; the yaw swings twice per loop so that
            // every place is seen from a little to either side.
            RigPath::Wall => (
                Pose::new(
                    0.0,
                    radius_m * a.sin(),
                    1.3 + 0.4 * a.cos(),
                    20f64.to_radians() * (2.0 * a).sin(),
                ),
                Vec3::new(0.0, radius_m * a.cos(), -0.4 * a.sin()),
            ),
        }
    }
}

/// Renders the sweep into `out` as a EuRoC folder (`mav0/cam0`, `cam1` with `sensor.yaml`,
/// ground truth, a simulated `imu0`) and `groundtruth_tum.txt`; `tick` is called per pair.
/// Returns the cameras' focal length in pixels.
pub fn write(sweep: &StereoSweep, tick: &dyn Fn()) -> Result<f64, HarnessError> {
    let StereoSweep {
        ref out,
        frames,
        rate_hz,
        width: w,
        height: h,
        hfov_deg,
        baseline_m,
        radius_m,
        path,
        turn_deg,
    } = *sweep;
    if !(frames > 0 && rate_hz > 0 && hfov_deg > 10.0 && hfov_deg < 170.0 && baseline_m > 0.0) {
        return Err(HarnessError::Options(
            "frames, rate, field of view (10-170 deg) and baseline must be positive".into(),
        ));
    }
    let scene = scene::Scene::room(&scene::texture_dir()).context("the room")?;
    let f = (w as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
    let cam = camera::Camera {
        name: "stereo".into(),
        width: w as u32,
        height: h as u32,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        distortion: [0.0; 5],
    };
    let rays = scene::Rays::new(cam.clone());
    let mav = out.join("mav0");
    // Camera axes in the body frame (forward-left-up): x right = -y, y down = -z, z forward = x;
    // as the rows of R_BS.
    let rot = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
    let mut csv = vec![String::from("#timestamp [ns],filename\n"); 2];
    let mut gt = String::from("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n");
    let mut tum = String::from("# timestamp tx ty tz qx qy qz qw (body in world)\n");
    for (k, dy) in [(0usize, 0.0), (1, -baseline_m)] {
        let dir = mav.join(format!("cam{k}"));
        std::fs::create_dir_all(dir.join("data")).context("creating cam folders")?;
        // T_BS: sensor to body; its rotation's columns are the sensor's axes in the body frame.
        let m = [
            [rot[0][0], rot[0][1], rot[0][2], 0.0],
            [rot[1][0], rot[1][1], rot[1][2], dy],
            [rot[2][0], rot[2][1], rot[2][2], 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let yaml = format!(
            "%YAML:1.0\nsensor_type: camera\ncomment: AirSwarm simulated stereo cam{k} (rectified pinhole)\n{}rate_hz: {rate_hz}\nresolution: [{w}, {h}]\ncamera_model: pinhole\nintrinsics: [{f:.6}, {f:.6}, {:.6}, {:.6}] #fu, fv, cu, cv\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n",
            t_bs(m), cam.cx, cam.cy
        );
        std::fs::write(dir.join("sensor.yaml"), yaml).context("writing sensor.yaml")?;
    }
    std::fs::create_dir_all(mav.join("state_groundtruth_estimate0"))
        .context("creating the ground truth folder")?;
    std::fs::write(
        mav.join("body.yaml"),
        "%YAML:1.0\ncomment: AirSwarm simulated stereo rig (body: x forward, y left, z up)\n",
    )
    .context("writing body.yaml")?;
    let omega = 2.0 * std::f64::consts::PI / frames as f64;
    for i in 0..frames {
        let t_ns: u64 = 1_000_000_000 + i as u64 * 1_000_000_000 / rate_hz as u64;
        let (body, velocity) = path.at(radius_m, omega * i as f64);
        let (body, velocity) = turned(body, velocity, turn_deg.to_radians());
        let yaw = body.yaw_rad;
        for (k, dy) in [(0usize, 0.0), (1, -baseline_m)] {
            let offset = body.body_to_world(geometry::Vec3::new(0.0, dy, 0.0));
            let pose = geometry::Pose {
                position_m: body.position_m + offset,
                yaw_rad: yaw,
            };
            let (pw, ph, yuv) = scene.render(&rays, &pose);
            let name = format!("{t_ns}.png");
            let file = mav.join(format!("cam{k}/data/{name}"));
            dataset::write_png(&file, &yuv[..pw * ph], pw, ph, false)
                .context("writing a picture")?;
            csv[k].push_str(&format!("{t_ns},{name}\n"));
        }
        let (qw, qz) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
        let (p, v) = (body.position_m, velocity * (omega * rate_hz as f64));
        gt.push_str(&format!(
            "{t_ns},{:.6},{:.6},{:.6},{qw:.9},0,0,{qz:.9},{:.6},{:.6},{:.6},0,0,0,0,0,0\n",
            p.x, p.y, p.z, v.x, v.y, v.z
        ));
        tum.push_str(&format!(
            "{:.9} {:.6} {:.6} {:.6} 0 0 {qz:.9} {qw:.9}\n",
            t_ns as f64 / 1e9,
            p.x,
            p.y,
            p.z
        ));
        tick();
    }
    for (k, rows) in csv.iter().enumerate() {
        std::fs::write(mav.join(format!("cam{k}/data.csv")), rows).context("writing data.csv")?;
    }
    std::fs::write(mav.join("state_groundtruth_estimate0/data.csv"), gt)
        .context("writing the ground truth")?;
    let body_at = |t_s: f64| {
        let (body, _) = path.at(radius_m, omega * rate_hz as f64 * (t_s - 1.0));
        turned(
            body,
            geometry::Vec3::new(0.0, 0.0, 0.0),
            turn_deg.to_radians(),
        )
        .0
    };
    write_imu(
        &mav.join("imu0"),
        &body_at,
        1.0,
        1.0 + frames as f64 / rate_hz as f64,
    )?;
    std::fs::write(out.join("groundtruth_tum.txt"), tum).context("writing the TUM ground truth")?;
    Ok(f)
}

/// An IMU on the sweep's body (its axes, x forward, y left, z up), as EuRoC's `imu0`: 200
/// samples a second from half a second before `from_s` to half a second after `to_s`, with the
/// white noise of EuRoC's ADIS16448 and a constant bias (seeded: the same sweep, the same
/// samples). The rate and specific force are the path's own derivatives.
fn write_imu(
    dir: &Path,
    body_at: &dyn Fn(f64) -> geometry::Pose,
    from_s: f64,
    to_s: f64,
) -> Result<(), HarnessError> {
    const RATE_HZ: f64 = 200.0;
    const GYRO_NOISE: f64 = 1.6968e-4;
    const ACCEL_NOISE: f64 = 2.0e-3;
    let gyro_bias = [0.004, -0.003, 0.006];
    let accel_bias = [0.05, -0.04, 0.03];
    std::fs::create_dir_all(dir).context("creating imu0")?;
    let mut rng = faults::Rng::new(0x1AB0);
    let mut rows = String::from("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n");
    let (sg, sa) = (GYRO_NOISE * RATE_HZ.sqrt(), ACCEL_NOISE * RATE_HZ.sqrt());
    let h = 1e-3;
    let first = ((from_s - 0.5) * RATE_HZ).ceil() as i64;
    let last = ((to_s + 0.5) * RATE_HZ).floor() as i64;
    for k in first..=last {
        let t = k as f64 / RATE_HZ;
        let (b0, b1, b2) = (body_at(t - h), body_at(t), body_at(t + h));
        let acc_w = (b2.position_m - b1.position_m * 2.0 + b0.position_m) * (1.0 / (h * h));
        let yaw_rate = geometry::wrap_rad(b2.yaw_rad - b0.yaw_rad) / (2.0 * h);
        // Specific force: acceleration less gravity, in the body's axes.
        let f_w = acc_w + geometry::Vec3::new(0.0, 0.0, 9.81);
        let f_b = geometry::Pose::new(0.0, 0.0, 0.0, b1.yaw_rad).world_to_body(f_w);
        let gyro = [0.0, 0.0, yaw_rate];
        let accel = [f_b.x, f_b.y, f_b.z];
        let mut row = format!("{}", (t * 1e9).round() as i64);
        for i in 0..3 {
            row.push_str(&format!(
                ",{:.9}",
                gyro[i] + gyro_bias[i] + sg * rng.gaussian()
            ));
        }
        for i in 0..3 {
            row.push_str(&format!(
                ",{:.9}",
                accel[i] + accel_bias[i] + sa * rng.gaussian()
            ));
        }
        rows.push_str(&row);
        rows.push('\n');
    }
    std::fs::write(dir.join("data.csv"), rows).context("writing imu0/data.csv")?;
    std::fs::write(
        dir.join("sensor.yaml"),
        format!("%YAML:1.0\nsensor_type: imu\ncomment: AirSwarm simulated IMU on the body (bias gyro {gyro_bias:?} rad/s, accel {accel_bias:?} m/s^2)\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: {RATE_HZ}\ngyroscope_noise_density: {GYRO_NOISE:e}\ngyroscope_random_walk: 1.9393e-05\naccelerometer_noise_density: {ACCEL_NOISE:e}\naccelerometer_random_walk: 3.0000e-3\n"),
    )
    .context("writing imu0/sensor.yaml")
}
