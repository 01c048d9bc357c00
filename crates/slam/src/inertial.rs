//! The IMU half of stereo-inertial tracking: on-manifold preintegration of gyroscope and
//! accelerometer samples between two stamps (Forster et al., TRO 2017, as ORB-SLAM3 does it, with
//! first-order bias corrections and the propagated covariance), and the inertial estimate over
//! a window of keyframes whose poses vision fixed: gyroscope bias from the rotations, then
//! every keyframe's velocity, gravity (on the sphere of 9.81 m/s^2) and accelerometer bias from
//! the positions, as one linear least-squares problem (ORB-SLAM3's inertial-only initialisation,
//! which for a stereo rig has no scale to find). The checks that keep a wrong IMU out of the
//! map live here too: a gyroscope that disagrees with the cameras' rotation or needs an
//! implausible bias, and gravity that points where no camera could be looking.
//!
//! Frames: `R_world_imu` and positions of the IMU in the world; samples in the IMU's axes.

use dataset::imu::{ImuNoise, ImuSample};
use geometry::rigid::Pose3;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SMatrix, Vector3};

/// Standard gravity, the magnitude the estimate is held to.
pub const GRAVITY_M_S2: f64 = 9.81;

/// Samples further apart than this many periods are a gap: what lies between is not known.
pub const GAP_PERIODS: f64 = 4.0;

/// A gyroscope bias beyond this is a wrong IMU, not a bias (MEMS gyroscopes are specified to a
/// few deg/s; EuRoC's ADIS16448 needs 0.08 rad/s).
pub const MAX_GYRO_BIAS_RAD_S: f64 = 0.2;

/// An accelerometer bias beyond this is a wrong IMU (consumer parts: +-0.1..0.5 m/s^2).
pub const MAX_ACCEL_BIAS_M_S2: f64 = 1.0;

/// Rotation the gyroscope may disagree with the cameras' over the window (rms per keyframe
/// pair, after its bias is fitted): a floor for the cameras' own error and the clocks' offset,
/// and a share of the rotation itself.
pub const MAX_ROTATION_RESIDUAL_DEG: f64 = 1.0;
/// The share of the cameras' mean rotation per keyframe pair the gyroscope may disagree by,
/// where that is more than [`MAX_ROTATION_RESIDUAL_DEG`].
pub const MAX_ROTATION_RESIDUAL_SHARE: f64 = 0.1;

/// How the IMU sits on the tracked camera and how noisy it is.
#[derive(Debug, Clone, Copy)]
pub struct ImuCalibration {
    /// `T_camera_imu`.
    pub camera_from_imu: Pose3,
    /// Noise densities, random walks and sample rate of the gyroscope and accelerometer.
    pub noise: ImuNoise,
}

/// Why preintegration or the inertial estimate failed, or why the IMU was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InertialError {
    /// No sample at or before the interval's start (or an empty interval).
    #[error("the IMU has no samples from {from_s:.3} to {to_s:.3} s")]
    NoSamples {
        /// Interval start (seconds).
        from_s: f64,
        /// Interval end (seconds).
        to_s: f64,
    },
    /// Samples further apart than [`GAP_PERIODS`] periods within the interval.
    #[error("the IMU has a {gap_s:.3} s gap at {at_s:.3} s")]
    Gap {
        /// Stamp of the sample before the gap (seconds).
        at_s: f64,
        /// Length of the gap (seconds).
        gap_s: f64,
    },
    /// The gyroscope's rotations disagree with the cameras' past [`MAX_ROTATION_RESIDUAL_DEG`]
    /// (or its share).
    #[error("the gyroscope's rotation disagrees with the cameras' by {residual_deg:.2} deg rms (over {rotation_deg:.1} deg per keyframe pair): wrong axes or extrinsic?")]
    Rotation {
        /// RMS disagreement per keyframe pair (degrees).
        residual_deg: f64,
        /// The cameras' mean rotation per keyframe pair (degrees).
        rotation_deg: f64,
    },
    /// The gyroscope bias fitted exceeds [`MAX_GYRO_BIAS_RAD_S`].
    #[error("the gyroscope would need a bias of {bias_rad_s:.3} rad/s (at most {MAX_GYRO_BIAS_RAD_S}): wrong axes or extrinsic?")]
    GyroBias {
        /// Its magnitude (rad/s).
        bias_rad_s: f64,
    },
    /// The accelerometer bias fitted exceeds [`MAX_ACCEL_BIAS_M_S2`].
    #[error("the accelerometer would need a bias of {bias_m_s2:.2} m/s^2 (at most {MAX_ACCEL_BIAS_M_S2}): wrong axes, extrinsic or units?")]
    AccelBias {
        /// Its magnitude (m/s^2).
        bias_m_s2: f64,
    },
    /// Gravity estimated free is more than 20 % off [`GRAVITY_M_S2`].
    #[error("the accelerometer's gravity is {norm_m_s2:.2} m/s^2 when free, not about {GRAVITY_M_S2}: wrong units or clock?")]
    GravityNorm {
        /// Its magnitude (m/s^2).
        norm_m_s2: f64,
    },
    /// The IMU's up is further than [`crate::align::GRAVITY_MAX_FROM_CAMERAS_DEG`] from the
    /// cameras' mean up: it points where no camera could be looking.
    #[error(
        "the IMU puts up {from_cameras_deg:.0} deg from the cameras' up: wrong axes or extrinsic?"
    )]
    GravityDirection {
        /// Angle from the cameras' mean up (degrees).
        from_cameras_deg: f64,
    },
    /// The window's equations have no unique solution (or the window is malformed); the
    /// message says which part.
    #[error("{0}")]
    Singular(String),
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The rotation matrix of the rotation vector `phi` (axis times angle, radians).
pub fn exp_so3(phi: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*phi).into_inner()
}

/// The rotation vector (axis times angle, radians) of the rotation `r`.
pub fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix(r).scaled_axis()
}

/// `J_r(phi)`, the right Jacobian of SO(3).
fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t = phi.norm();
    let k = skew(phi);
    if t < 1e-5 {
        return Matrix3::identity() - 0.5 * k;
    }
    Matrix3::identity() - (1.0 - t.cos()) / (t * t) * k + (t - t.sin()) / (t * t * t) * k * k
}

/// The motion the IMU measured between two stamps, at the biases it was integrated with.
#[derive(Debug, Clone)]
pub struct Preintegration {
    /// Time integrated (seconds).
    pub dt_s: f64,
    /// `Delta R`, `Delta v`, `Delta p` in the first instant's IMU axes.
    pub d_r: Matrix3<f64>,
    /// `Delta v` (m/s, gravity not included).
    pub d_v: Vector3<f64>,
    /// `Delta p` (metres, gravity not included).
    pub d_p: Vector3<f64>,
    /// Jacobian of `Delta R` (as `Delta R * exp(J dbg)`) in the gyroscope bias.
    pub j_r_bg: Matrix3<f64>,
    /// Jacobian of `Delta v` in the gyroscope bias.
    pub j_v_bg: Matrix3<f64>,
    /// Jacobian of `Delta v` in the accelerometer bias.
    pub j_v_ba: Matrix3<f64>,
    /// Jacobian of `Delta p` in the gyroscope bias.
    pub j_p_bg: Matrix3<f64>,
    /// Jacobian of `Delta p` in the accelerometer bias.
    pub j_p_ba: Matrix3<f64>,
    /// Covariance of (rotation, velocity, position).
    pub covariance: SMatrix<f64, 9, 9>,
    /// The gyroscope bias it was integrated with (rad/s).
    pub gyro_bias: Vector3<f64>,
    /// The accelerometer bias it was integrated with (m/s^2).
    pub accel_bias: Vector3<f64>,
}

impl Preintegration {
    /// Nothing integrated yet, at these biases.
    pub fn new(gyro_bias: Vector3<f64>, accel_bias: Vector3<f64>) -> Preintegration {
        Preintegration {
            dt_s: 0.0,
            d_r: Matrix3::identity(),
            d_v: Vector3::zeros(),
            d_p: Vector3::zeros(),
            j_r_bg: Matrix3::zeros(),
            j_v_bg: Matrix3::zeros(),
            j_v_ba: Matrix3::zeros(),
            j_p_bg: Matrix3::zeros(),
            j_p_ba: Matrix3::zeros(),
            covariance: SMatrix::zeros(),
            gyro_bias,
            accel_bias,
        }
    }

    /// Adds `dt` seconds of one measurement.
    pub fn integrate(
        &mut self,
        gyro_rad_s: &Vector3<f64>,
        accel_m_s2: &Vector3<f64>,
        dt: f64,
        noise: &ImuNoise,
    ) {
        if dt <= 0.0 {
            return;
        }
        let w = gyro_rad_s - self.gyro_bias;
        let a = accel_m_s2 - self.accel_bias;
        let phi = w * dt;
        let step = exp_so3(&phi);
        let jr = right_jacobian(&phi);
        // The measurement is the interval's mean: rotated by the rotation at mid-interval (the
        // start's would tilt gravity by half a step, a drift of millimetres per second).
        let d_r_mid = self.d_r * exp_so3(&(phi * 0.5));
        let ra = d_r_mid * skew(&a);
        let dt2 = dt * dt;
        // Covariance first: it needs the rotation before this step.
        let mut a_mat = SMatrix::<f64, 9, 9>::identity();
        a_mat
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&step.transpose());
        a_mat.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-ra * dt));
        a_mat
            .fixed_view_mut::<3, 3>(6, 0)
            .copy_from(&(-0.5 * ra * dt2));
        a_mat
            .fixed_view_mut::<3, 3>(6, 3)
            .copy_from(&(Matrix3::identity() * dt));
        let mut b_g = SMatrix::<f64, 9, 3>::zeros();
        b_g.fixed_view_mut::<3, 3>(0, 0).copy_from(&(jr * dt));
        let mut b_a = SMatrix::<f64, 9, 3>::zeros();
        b_a.fixed_view_mut::<3, 3>(3, 0).copy_from(&(self.d_r * dt));
        b_a.fixed_view_mut::<3, 3>(6, 0)
            .copy_from(&(0.5 * self.d_r * dt2));
        // Discrete noise of a sample held dt: density^2 / dt.
        let sg = noise.gyro_noise_density.powi(2) / dt;
        let sa = noise.accel_noise_density.powi(2) / dt;
        self.covariance = a_mat * self.covariance * a_mat.transpose()
            + b_g * b_g.transpose() * sg
            + b_a * b_a.transpose() * sa;
        self.j_p_ba += self.j_v_ba * dt - 0.5 * d_r_mid * dt2;
        self.j_p_bg += self.j_v_bg * dt - 0.5 * ra * self.j_r_bg * dt2;
        self.j_v_ba -= d_r_mid * dt;
        self.j_v_bg -= ra * self.j_r_bg * dt;
        self.d_p += self.d_v * dt + 0.5 * d_r_mid * a * dt2;
        self.d_v += d_r_mid * a * dt;
        self.d_r = orthonormal(&(self.d_r * step));
        self.j_r_bg = step.transpose() * self.j_r_bg - jr * dt;
        self.dt_s += dt;
    }

    /// `(Delta R, Delta v, Delta p)` at other biases, to first order.
    pub fn corrected(
        &self,
        gyro_bias: &Vector3<f64>,
        accel_bias: &Vector3<f64>,
    ) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
        let dg = gyro_bias - self.gyro_bias;
        let da = accel_bias - self.accel_bias;
        (
            self.d_r * exp_so3(&(self.j_r_bg * dg)),
            self.d_v + self.j_v_bg * dg + self.j_v_ba * da,
            self.d_p + self.j_p_bg * dg + self.j_p_ba * da,
        )
    }
}

fn orthonormal(r: &Matrix3<f64>) -> Matrix3<f64> {
    Rotation3::from_matrix(r).into_inner()
}

/// The largest spacing of samples over `[from_s, to_s]`, counting the ends: `samples` sorted.
pub fn largest_gap_s(samples: &[ImuSample], from_s: f64, to_s: f64) -> f64 {
    let first = samples.partition_point(|s| s.stamp_s <= from_s);
    let mut previous = from_s;
    let mut largest: f64 = 0.0;
    for s in samples[first..].iter().take_while(|s| s.stamp_s < to_s) {
        largest = largest.max(s.stamp_s - previous);
        previous = s.stamp_s;
    }
    largest.max(to_s - previous)
}

/// Preintegrates `samples` (sorted by stamp) from `from_s` to `to_s`, each sample held until
/// the next; refused where the samples are missing or have a gap longer than [`GAP_PERIODS`].
pub fn preintegrate(
    samples: &[ImuSample],
    from_s: f64,
    to_s: f64,
    gyro_bias: &Vector3<f64>,
    accel_bias: &Vector3<f64>,
    noise: &ImuNoise,
) -> Result<Preintegration, InertialError> {
    let no_samples = InertialError::NoSamples { from_s, to_s };
    // The sample in force at `from_s`: the last at or before it.
    let start = samples.partition_point(|s| s.stamp_s <= from_s);
    if start == 0 || to_s <= from_s {
        return Err(no_samples);
    }
    let max_gap = GAP_PERIODS / noise.rate_hz.max(1.0);
    let mut out = Preintegration::new(*gyro_bias, *accel_bias);
    let mut t = from_s;
    let mut current = samples[start - 1];
    if from_s - current.stamp_s > max_gap {
        return Err(InertialError::Gap {
            at_s: current.stamp_s,
            gap_s: from_s - current.stamp_s,
        });
    }
    for s in &samples[start..] {
        if s.stamp_s - current.stamp_s > max_gap {
            return Err(InertialError::Gap {
                at_s: current.stamp_s,
                gap_s: s.stamp_s - current.stamp_s,
            });
        }
        let end = s.stamp_s.min(to_s);
        // The mean of the two samples over their interval (trapezoidal), held to the end.
        let (g, a) = (
            (current.gyro_rad_s + s.gyro_rad_s) * 0.5,
            (current.accel_m_s2 + s.accel_m_s2) * 0.5,
        );
        out.integrate(&g, &a, end - t, noise);
        t = end;
        current = *s;
        if s.stamp_s >= to_s {
            return Ok(out);
        }
    }
    // The newest sample is before `to_s` (a live IMU a little behind the camera): held, if
    // briefly.
    if to_s - current.stamp_s > max_gap {
        return Err(InertialError::Gap {
            at_s: current.stamp_s,
            gap_s: to_s - current.stamp_s,
        });
    }
    out.integrate(&current.gyro_rad_s, &current.accel_m_s2, to_s - t, noise);
    Ok(out)
}

/// Where the IMU is at one instant: `world_from_imu` and its velocity.
#[derive(Debug, Clone, Copy)]
pub struct ImuState {
    /// `T_world_imu`.
    pub world_from_imu: Pose3,
    /// The IMU's velocity in the world (m/s).
    pub velocity_w: Vector3<f64>,
}

/// The state `pre` later, under `gravity_w` and the biases.
pub fn predict(
    from: &ImuState,
    pre: &Preintegration,
    gravity_w: &Vector3<f64>,
    gyro_bias: &Vector3<f64>,
    accel_bias: &Vector3<f64>,
) -> ImuState {
    let (d_r, d_v, d_p) = pre.corrected(gyro_bias, accel_bias);
    let r = from.world_from_imu.rotation;
    let t = pre.dt_s;
    ImuState {
        world_from_imu: Pose3 {
            rotation: orthonormal(&(r * d_r)),
            translation_m: from.world_from_imu.translation_m
                + from.velocity_w * t
                + 0.5 * gravity_w * t * t
                + r * d_p,
        },
        velocity_w: from.velocity_w + gravity_w * t + r * d_v,
    }
}

/// What the window's estimate starts from and how strongly it is held there.
#[derive(Debug, Clone, Copy)]
pub struct InertialPrior {
    /// Gyroscope bias to start from (rad/s).
    pub gyro_bias: Vector3<f64>,
    /// Its standard deviation per axis (rad/s).
    pub gyro_bias_sigma: f64,
    /// Accelerometer bias to start from (m/s^2).
    pub accel_bias: Vector3<f64>,
    /// Its standard deviation per axis (m/s^2).
    pub accel_bias_sigma: f64,
    /// Known gravity (a window after initialisation), else found.
    pub gravity_w: Option<Vector3<f64>>,
}

impl Default for InertialPrior {
    /// The first initialisation: biases unknown within what a MEMS part has, gravity found.
    fn default() -> Self {
        InertialPrior {
            gyro_bias: Vector3::zeros(),
            gyro_bias_sigma: 0.1,
            accel_bias: Vector3::zeros(),
            accel_bias_sigma: 0.2,
            gravity_w: None,
        }
    }
}

/// The inertial estimate over a window of keyframes.
#[derive(Debug, Clone)]
pub struct InertialEstimate {
    /// Gyroscope bias (rad/s).
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer bias (m/s^2).
    pub accel_bias: Vector3<f64>,
    /// Gravity in the world (m/s^2, magnitude [`GRAVITY_M_S2`]).
    pub gravity_w: Vector3<f64>,
    /// Each keyframe's velocity (world).
    pub velocities_w: Vec<Vector3<f64>>,
    /// The gravity's magnitude when it was free (before being held to 9.81), if it was.
    pub free_gravity_m_s2: Option<f64>,
    /// Gyroscope against cameras per keyframe pair (rms after the bias, degrees)...
    pub rotation_residual_deg: f64,
    /// ...and the cameras' mean rotation per pair (degrees).
    pub rotation_per_pair_deg: f64,
    /// Position equations' rms residual.
    pub position_residual_m: f64,
}

/// Solves the window: `world_from_imu` of each keyframe (from vision) and the preintegration
/// between each consecutive two (integrated at `prior`'s biases). Refuses an IMU the cameras
/// contradict.
pub fn solve_window(
    poses: &[Pose3],
    between: &[Preintegration],
    prior: &InertialPrior,
) -> Result<InertialEstimate, InertialError> {
    let n = poses.len();
    if n < 2 || between.len() != n - 1 {
        return Err(InertialError::Singular(format!(
            "{n} keyframes and {} intervals",
            between.len()
        )));
    }
    // 1. Gyroscope bias: Gauss-Newton on the rotation residuals, numeric Jacobian.
    let rotation_residual = |bg: &Vector3<f64>, i: usize| -> Vector3<f64> {
        let (d_r, _, _) = between[i].corrected(bg, &prior.accel_bias);
        log_so3(&(d_r.transpose() * poses[i].rotation.transpose() * poses[i + 1].rotation))
    };
    let mut bg = prior.gyro_bias;
    for _ in 0..4 {
        let mut h = Matrix3::identity() / prior.gyro_bias_sigma.powi(2);
        let mut b = (bg - prior.gyro_bias) / prior.gyro_bias_sigma.powi(2);
        for (i, pre) in between.iter().enumerate() {
            let cov = pre.covariance.fixed_view::<3, 3>(0, 0).trace() / 3.0;
            // The cameras' own rotation error (about 0.05 deg) besides the gyroscope's.
            let w = 1.0 / (cov + 1e-3f64.powi(2));
            let r0 = rotation_residual(&bg, i);
            let mut j = Matrix3::zeros();
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = 1e-6;
                j.set_column(k, &((rotation_residual(&(bg + d), i) - r0) / 1e-6));
            }
            h += j.transpose() * j * w;
            b += j.transpose() * r0 * w;
        }
        let step = h
            .lu()
            .solve(&(-b))
            .ok_or_else(|| InertialError::Singular("gyroscope bias".into()))?;
        bg += step;
        if step.norm() < 1e-9 {
            break;
        }
    }
    let residuals: Vec<f64> = (0..n - 1)
        .map(|i| rotation_residual(&bg, i).norm().to_degrees())
        .collect();
    let rotation_residual_deg =
        (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len() as f64).sqrt();
    let rotation_per_pair_deg = (0..n - 1)
        .map(|i| {
            log_so3(&(poses[i].rotation.transpose() * poses[i + 1].rotation))
                .norm()
                .to_degrees()
        })
        .sum::<f64>()
        / (n - 1) as f64;
    if bg.norm() > MAX_GYRO_BIAS_RAD_S {
        return Err(InertialError::GyroBias {
            bias_rad_s: bg.norm(),
        });
    }
    if rotation_residual_deg
        > MAX_ROTATION_RESIDUAL_DEG.max(MAX_ROTATION_RESIDUAL_SHARE * rotation_per_pair_deg)
    {
        return Err(InertialError::Rotation {
            residual_deg: rotation_residual_deg,
            rotation_deg: rotation_per_pair_deg,
        });
    }
    // 2. Velocities, gravity and accelerometer bias: linear in them (gravity held to its
    // magnitude by refining its direction in the tangent plane, as VINS-Mono does).
    let linear = |gravity: GravityUnknown| -> Result<(DVector<f64>, f64), InertialError> {
        let g_cols = match gravity {
            GravityUnknown::Free => 3,
            GravityUnknown::Tangent(_) => 2,
            GravityUnknown::Known(_) => 0,
        };
        let unknowns = 3 * n + g_cols + 3;
        let rows = 6 * (n - 1) + 3;
        let mut a = DMatrix::<f64>::zeros(rows, unknowns);
        let mut b = DVector::<f64>::zeros(rows);
        let ba_col = 3 * n + g_cols;
        for i in 0..n - 1 {
            let pre = &between[i];
            let (_, d_v, d_p) = pre.corrected(&bg, &prior.accel_bias);
            let ri = poses[i].rotation;
            let t = pre.dt_s;
            // Position: the cameras' few millimetres besides the IMU's own covariance.
            let sp =
                (pre.covariance.fixed_view::<3, 3>(6, 6).trace() / 3.0 + 0.003f64.powi(2)).sqrt();
            let sv = (pre.covariance.fixed_view::<3, 3>(3, 3).trace() / 3.0
                + (0.003 / t.max(0.05)).powi(2))
            .sqrt();
            let (rp, rv) = (6 * i, 6 * i + 3);
            let mut rhs_p = poses[i + 1].translation_m - poses[i].translation_m - ri * d_p;
            let mut rhs_v = ri * d_v;
            for k in 0..3 {
                a[(rp + k, 3 * i + k)] = t / sp;
                a[(rv + k, 3 * (i + 1) + k)] = 1.0 / sv;
                a[(rv + k, 3 * i + k)] = -1.0 / sv;
            }
            let g_p = Matrix3::identity() * 0.5 * t * t;
            let g_v = -Matrix3::identity() * t;
            match gravity {
                GravityUnknown::Free => {
                    a.view_mut((rp, 3 * n), (3, 3)).copy_from(&(g_p / sp));
                    a.view_mut((rv, 3 * n), (3, 3)).copy_from(&(g_v / sv));
                }
                GravityUnknown::Tangent((g0, basis)) => {
                    rhs_p -= g_p * g0;
                    rhs_v -= g_v * g0;
                    a.view_mut((rp, 3 * n), (3, 2))
                        .copy_from(&(g_p * basis / sp));
                    a.view_mut((rv, 3 * n), (3, 2))
                        .copy_from(&(g_v * basis / sv));
                }
                GravityUnknown::Known(g) => {
                    rhs_p -= g_p * g;
                    rhs_v -= g_v * g;
                }
            }
            a.view_mut((rp, ba_col), (3, 3))
                .copy_from(&(ri * pre.j_p_ba / sp));
            a.view_mut((rv, ba_col), (3, 3))
                .copy_from(&(-ri * pre.j_v_ba / sv));
            b.rows_mut(rp, 3).copy_from(&(rhs_p / sp));
            b.rows_mut(rv, 3).copy_from(&(rhs_v / sv));
        }
        // The bias's prior: the unknown is its change from the prior.
        for k in 0..3 {
            a[(rows - 3 + k, ba_col + k)] = 1.0 / prior.accel_bias_sigma;
        }
        let normal = a.transpose() * &a;
        let x = normal
            .clone()
            .cholesky()
            .map(|c| c.solve(&(a.transpose() * &b)))
            .ok_or_else(|| {
                InertialError::Singular("velocities, gravity and accelerometer bias".into())
            })?;
        let residual = &a * &x - &b;
        let mut pos = 0.0;
        for (i, pre) in between.iter().enumerate() {
            let sp =
                (pre.covariance.fixed_view::<3, 3>(6, 6).trace() / 3.0 + 0.003f64.powi(2)).sqrt();
            pos += residual.rows(6 * i, 3).norm_squared() * sp * sp;
        }
        Ok((x, (pos / (n - 1) as f64).sqrt()))
    };
    let (x, free_gravity_m_s2, gravity_w, ba_col, position_residual_m) = match prior.gravity_w {
        Some(g) => {
            let (x, res) = linear(GravityUnknown::Known(g))?;
            (x, None, g, 3 * n, res)
        }
        None => {
            let (x, _) = linear(GravityUnknown::Free)?;
            let free = Vector3::new(x[3 * n], x[3 * n + 1], x[3 * n + 2]);
            let norm = free.norm();
            if !(0.8 * GRAVITY_M_S2..=1.2 * GRAVITY_M_S2).contains(&norm) {
                return Err(InertialError::GravityNorm { norm_m_s2: norm });
            }
            let mut g = free / norm * GRAVITY_M_S2;
            let mut last = None;
            for _ in 0..4 {
                let basis = tangent_basis(&g);
                let (x, res) = linear(GravityUnknown::Tangent((g, basis)))?;
                let d = nalgebra::Vector2::new(x[3 * n], x[3 * n + 1]);
                g = (g + basis * d).normalize() * GRAVITY_M_S2;
                last = Some((x, res));
            }
            let (x, res) = last.ok_or_else(|| InertialError::Singular("gravity".into()))?;
            (x, Some(norm), g, 3 * n + 2, res)
        }
    };
    let accel_bias = prior.accel_bias + Vector3::new(x[ba_col], x[ba_col + 1], x[ba_col + 2]);
    if accel_bias.norm() > MAX_ACCEL_BIAS_M_S2 {
        return Err(InertialError::AccelBias {
            bias_m_s2: accel_bias.norm(),
        });
    }
    Ok(InertialEstimate {
        gyro_bias: bg,
        accel_bias,
        gravity_w,
        velocities_w: (0..n)
            .map(|i| Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]))
            .collect(),
        free_gravity_m_s2,
        rotation_residual_deg,
        rotation_per_pair_deg,
        position_residual_m,
    })
}

#[derive(Clone, Copy)]
enum GravityUnknown {
    Free,
    Tangent((Vector3<f64>, SMatrix<f64, 3, 2>)),
    Known(Vector3<f64>),
}

fn tangent_basis(g: &Vector3<f64>) -> SMatrix<f64, 3, 2> {
    let n = g.normalize();
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = (helper - n * n.dot(&helper)).normalize();
    let b2 = n.cross(&b1);
    SMatrix::<f64, 3, 2>::from_columns(&[b1, b2])
}

/// The IMU's cameras-checked first estimate waits for this span of keyframes...
pub const INIT_SPAN_S: f64 = 0.5;
/// ...and this many keyframes...
pub const INIT_KEYFRAMES: usize = 3;
/// ...and is redone over everything since, gravity free again, once the map spans these (as
/// ORB-SLAM3 refines its initialisation); between, each new keyframe re-solves the newest
/// [`WINDOW_KEYFRAMES`] with gravity held.
pub const REFINE_AT_S: [f64; 2] = [5.0, 15.0];
/// Keyframes each new keyframe's window re-solves (with gravity held).
pub const WINDOW_KEYFRAMES: usize = 10;
/// Vision lost, the IMU's prediction places frames for this long after the last frame vision
/// placed (a consumer IMU's drift stays within centimetres); then tracking is lost.
pub const MAX_INERTIAL_ONLY_S: f64 = 1.0;
/// A relocalization further than this from the IMU's prediction is refused.
pub const RELOCALIZATION_AGREE_M: f64 = 0.25;
/// ...or turned further than this (degrees) from it.
pub const RELOCALIZATION_AGREE_DEG: f64 = 10.0;
/// Stereo-inertial tracking makes a keyframe at least this often.
pub const MAX_KEYFRAME_INTERVAL_S: f64 = 0.5;

/// What the IMU did over a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ImuStats {
    /// Samples taken.
    pub samples: usize,
    /// Samples dropped: stamped at or before the one before them...
    pub out_of_order: usize,
    /// ...or not finite.
    pub not_finite: usize,
    /// Spacings longer than [`GAP_PERIODS`] periods...
    pub gaps: usize,
    /// ...and the longest spacing (seconds).
    pub longest_gap_s: f64,
    /// How long after the first keyframe the inertial estimate was first accepted, over how
    /// many keyframes.
    pub initialized_after_s: Option<f64>,
    /// ...over how many keyframes.
    pub init_keyframes: usize,
    /// The latest estimate's gyroscope bias...
    pub gyro_bias_rad_s: [f64; 3],
    /// ...and accelerometer bias.
    pub accel_bias_m_s2: [f64; 3],
    /// Up from the IMU against the cameras' mean up at initialisation (degrees)...
    pub gravity_from_cameras_deg: Option<f64>,
    /// ...and gravity's magnitude when it was free there (m/s^2).
    pub free_gravity_m_s2: Option<f64>,
    /// Gyroscope against cameras, rms per keyframe pair, at the latest solve.
    pub rotation_residual_deg: Option<f64>,
    /// Why the IMU was refused for the rest of the run (tracking went on visual-only).
    pub refused: Option<String>,
    /// Windows solved after initialisation...
    pub windows: usize,
    /// ...and those refused (the estimate kept).
    pub window_failures: usize,
    /// Frames whose search started from the IMU's prediction...
    pub predicted_frames: usize,
    /// ...and frames it could not predict (a gap in the samples, or no velocity yet) once
    /// initialised.
    pub unpredicted_frames: usize,
    /// Time spent on the IMU (preintegration and solves); a report gives it per frame.
    #[serde(skip)]
    pub seconds: f64,
}

#[derive(Debug, Clone, Copy)]
struct Solved {
    gravity_w: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
}

impl Solved {
    /// The state `pre` after `from`, under this estimate.
    fn carry(&self, from: &ImuState, pre: &Preintegration) -> ImuState {
        predict(
            from,
            pre,
            &self.gravity_w,
            &self.gyro_bias,
            &self.accel_bias,
        )
    }
}

/// Stereo-inertial tracking's IMU: the samples as they come, the estimate, and each keyframe's
/// velocity; it predicts the next frame's pose. The cameras' poses come from the caller.
pub struct ImuTracker {
    calibration: ImuCalibration,
    samples: Vec<ImuSample>,
    solved: Option<Solved>,
    /// Keyframes in the order made: id and stamp.
    keyframes: Vec<(u32, f64)>,
    velocities: std::collections::HashMap<u32, Vector3<f64>>,
    refined: usize,
    stats: ImuStats,
}

impl ImuTracker {
    /// No samples and no estimate yet.
    pub fn new(calibration: ImuCalibration) -> ImuTracker {
        ImuTracker {
            calibration,
            samples: Vec::new(),
            solved: None,
            keyframes: Vec::new(),
            velocities: Default::default(),
            refined: 0,
            stats: ImuStats::default(),
        }
    }

    /// What the IMU has done so far.
    pub fn stats(&self) -> &ImuStats {
        &self.stats
    }

    /// Gravity in the world, once the estimate is accepted.
    pub fn gravity_w(&self) -> Option<Vector3<f64>> {
        self.solved.map(|s| s.gravity_w)
    }

    /// Takes one sample; one out of order or not finite is counted and dropped.
    pub fn push(&mut self, sample: ImuSample) {
        let finite = sample.stamp_s.is_finite()
            && sample.gyro_rad_s.iter().all(|x| x.is_finite())
            && sample.accel_m_s2.iter().all(|x| x.is_finite());
        if !finite {
            self.stats.not_finite += 1;
            return;
        }
        if let Some(last) = self.samples.last() {
            let spacing = sample.stamp_s - last.stamp_s;
            if spacing <= 0.0 {
                self.stats.out_of_order += 1;
                return;
            }
            if spacing > GAP_PERIODS / self.calibration.noise.rate_hz.max(1.0) {
                self.stats.gaps += 1;
                self.stats.longest_gap_s = self.stats.longest_gap_s.max(spacing);
            }
        }
        self.stats.samples += 1;
        self.samples.push(sample);
    }

    fn imu_pose(&self, world_from_camera: &Pose3) -> Pose3 {
        world_from_camera.compose(&self.calibration.camera_from_imu)
    }

    fn preintegrate(&self, from_s: f64, to_s: f64, solved: &Solved) -> Option<Preintegration> {
        preintegrate(
            &self.samples,
            from_s,
            to_s,
            &solved.gyro_bias,
            &solved.accel_bias,
            &self.calibration.noise,
        )
        .ok()
    }

    /// `T_camera_world` at `stamp_s` predicted from the last tracked frame (`stamp`,
    /// `T_world_camera`) and the newest keyframe with a velocity (`T_world_camera` of each
    /// keyframe from `world_from_camera`); `None` before initialisation or across a gap.
    pub fn predict(
        &mut self,
        last: (f64, Pose3),
        stamp_s: f64,
        world_from_camera: &dyn Fn(u32) -> Pose3,
    ) -> Option<Pose3> {
        let solved = self.solved?;
        let t = std::time::Instant::now();
        let predicted = (|| {
            let &(id, kf_stamp) = self
                .keyframes
                .iter()
                .rev()
                .find(|(id, _)| self.velocities.contains_key(id))?;
            let kf = ImuState {
                world_from_imu: self.imu_pose(&world_from_camera(id)),
                velocity_w: self.velocities[&id],
            };
            let velocity_w = if last.0 > kf_stamp {
                let pre = self.preintegrate(kf_stamp, last.0, &solved)?;
                solved.carry(&kf, &pre).velocity_w
            } else {
                kf.velocity_w
            };
            let from = ImuState {
                world_from_imu: self.imu_pose(&last.1),
                velocity_w,
            };
            let pre = self.preintegrate(last.0, stamp_s, &solved)?;
            let to = solved.carry(&from, &pre);
            Some(
                to.world_from_imu
                    .compose(&self.calibration.camera_from_imu.inverse())
                    .inverse(),
            )
        })();
        match predicted {
            Some(_) => self.stats.predicted_frames += 1,
            None => self.stats.unpredicted_frames += 1,
        }
        self.stats.seconds += t.elapsed().as_secs_f64();
        predicted
    }

    /// Vision made a keyframe: the estimate starts, is refined or follows the newest window.
    /// `world_from_camera` gives every keyframe's pose as mapping has it now. Keyframes the
    /// IMU placed alone are not given: they measure nothing of it.
    pub fn keyframe_added(
        &mut self,
        id: u32,
        stamp_s: f64,
        world_from_camera: &dyn Fn(u32) -> Pose3,
    ) {
        self.keyframes.push((id, stamp_s));
        self.update(world_from_camera);
    }

    fn update(&mut self, world_from_camera: &dyn Fn(u32) -> Pose3) {
        let stamp_s = match self.keyframes.last() {
            Some(k) => k.1,
            None => return,
        };
        if self.stats.refused.is_some() {
            return;
        }
        let t = std::time::Instant::now();
        let first = self.keyframes[0].1;
        let span = stamp_s - first;
        let refine = self.solved.is_some()
            && self.refined < REFINE_AT_S.len()
            && span >= REFINE_AT_S[self.refined];
        if self.solved.is_none() || refine {
            let from_start = self.keyframes.clone();
            if let Some(r) = self.solve(&from_start, None, world_from_camera) {
                match r {
                    Ok(()) => {
                        if refine {
                            self.refined += 1;
                        }
                    }
                    Err(InertialError::Singular(_)) => {}
                    Err(_) if refine => self.stats.window_failures += 1,
                    Err(e) => self.stats.refused = Some(e.to_string()),
                }
            }
        } else {
            // The window ends at the keyframe before the newest: mapping has adjusted those,
            // while the newest still has tracking's pose. The newest's velocity is that one's
            // carried forward by the IMU.
            let n = self.keyframes.len();
            let window = self.keyframes[n.saturating_sub(WINDOW_KEYFRAMES + 1)..n - 1].to_vec();
            let solved = self.solved;
            match self.solve(&window, solved, world_from_camera) {
                Some(Ok(())) => self.stats.windows += 1,
                Some(Err(_)) => self.stats.window_failures += 1,
                None => {}
            }
            self.carry_velocity(world_from_camera);
        }
        // Samples older than the window (and the refinements still to come) are not needed.
        if self.refined >= REFINE_AT_S.len() {
            let n = self.keyframes.len();
            let oldest = self.keyframes[n.saturating_sub(WINDOW_KEYFRAMES + 1)].1;
            let keep = self.samples.partition_point(|s| s.stamp_s < oldest - 1.0);
            self.samples.drain(..keep.saturating_sub(1));
        }
        self.stats.seconds += t.elapsed().as_secs_f64();
    }

    /// The newest keyframe's velocity from the one before it and the IMU between them.
    fn carry_velocity(&mut self, world_from_camera: &dyn Fn(u32) -> Pose3) {
        let (Some(solved), [.., (before, t0), (newest, t1)]) = (self.solved, &self.keyframes[..])
        else {
            return;
        };
        let (before, t0, newest, t1) = (*before, *t0, *newest, *t1);
        let Some(&v0) = self.velocities.get(&before) else {
            return;
        };
        if let Some(pre) = self.preintegrate(t0, t1, &solved) {
            let from = ImuState {
                world_from_imu: self.imu_pose(&world_from_camera(before)),
                velocity_w: v0,
            };
            let to = solved.carry(&from, &pre);
            self.velocities.insert(newest, to.velocity_w);
        }
    }

    /// Solves over `keyframes` (the longest run of them the samples join without a gap);
    /// `None` when they are too few or too short a span.
    fn solve(
        &mut self,
        keyframes: &[(u32, f64)],
        held: Option<Solved>,
        world_from_camera: &dyn Fn(u32) -> Pose3,
    ) -> Option<Result<(), InertialError>> {
        let (bg, ba) = held
            .or(self.solved)
            .map_or((Vector3::zeros(), Vector3::zeros()), |s| {
                (s.gyro_bias, s.accel_bias)
            });
        // The newest run of keyframes whose intervals all preintegrate.
        let mut run: Vec<(u32, f64)> = Vec::new();
        let mut between: Vec<Preintegration> = Vec::new();
        for w in keyframes.windows(2).rev() {
            match preintegrate(
                &self.samples,
                w[0].1,
                w[1].1,
                &bg,
                &ba,
                &self.calibration.noise,
            ) {
                Ok(p) => {
                    if run.is_empty() {
                        run.push(w[1]);
                    }
                    run.push(w[0]);
                    between.push(p);
                }
                Err(_) => break,
            }
        }
        run.reverse();
        between.reverse();
        let span = match (run.first(), run.last()) {
            (Some(a), Some(b)) => b.1 - a.1,
            _ => 0.0,
        };
        if held.is_none() && (run.len() < INIT_KEYFRAMES || span < INIT_SPAN_S) {
            return None;
        }
        if run.len() < 2 {
            return None;
        }
        let cameras: Vec<Pose3> = run.iter().map(|(id, _)| world_from_camera(*id)).collect();
        let poses: Vec<Pose3> = cameras.iter().map(|c| self.imu_pose(c)).collect();
        let prior = match held {
            // A bias walks slowly (EuRoC's: 2e-5 rad/s^2/sqrt(Hz)); a window's few keyframes
            // are held near the estimate rather than re-finding it from their own noise.
            Some(h) => InertialPrior {
                gyro_bias: h.gyro_bias,
                gyro_bias_sigma: 0.003,
                accel_bias: h.accel_bias,
                accel_bias_sigma: 0.05,
                gravity_w: Some(h.gravity_w),
            },
            None => InertialPrior {
                gyro_bias: bg,
                accel_bias: ba,
                ..InertialPrior::default()
            },
        };
        let estimate = match solve_window(&poses, &between, &prior) {
            Ok(e) => e,
            Err(e) => return Some(Err(e)),
        };
        if held.is_none() {
            let up = -estimate.gravity_w.normalize();
            let from_cameras_deg = crate::align::from_cameras_up_deg(&cameras, &up);
            if from_cameras_deg > crate::align::GRAVITY_MAX_FROM_CAMERAS_DEG {
                return Some(Err(InertialError::GravityDirection { from_cameras_deg }));
            }
            if self.stats.initialized_after_s.is_none() {
                self.stats.initialized_after_s = run.last().map(|k| k.1 - self.keyframes[0].1);
                self.stats.init_keyframes = run.len();
            }
            self.stats.gravity_from_cameras_deg = Some(from_cameras_deg);
            self.stats.free_gravity_m_s2 = estimate.free_gravity_m_s2;
        }
        self.solved = Some(Solved {
            gravity_w: estimate.gravity_w,
            gyro_bias: estimate.gyro_bias,
            accel_bias: estimate.accel_bias,
        });
        for ((id, _), v) in run.iter().zip(&estimate.velocities_w) {
            self.velocities.insert(*id, *v);
        }
        self.stats.gyro_bias_rad_s = estimate.gyro_bias.into();
        self.stats.accel_bias_m_s2 = estimate.accel_bias.into();
        self.stats.rotation_residual_deg = Some(estimate.rotation_residual_deg);
        Some(Ok(()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An IMU on a body that turns and accelerates smoothly: exact samples at 200 Hz.
    fn motion(t: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let r = exp_so3(&Vector3::new(
            0.3 * (0.7 * t).sin(),
            0.2 * (1.1 * t).cos(),
            0.5 * t,
        ));
        let p = Vector3::new(
            (0.8 * t).sin(),
            0.5 * (0.6 * t).cos(),
            0.2 * (1.3 * t).sin(),
        );
        (r, p)
    }

    const G: Vector3<f64> = Vector3::new(0.0, 0.0, -GRAVITY_M_S2);

    fn samples(to_s: f64, bg: Vector3<f64>, ba: Vector3<f64>) -> Vec<ImuSample> {
        let h = 1e-4;
        (0..=(to_s * 200.0) as usize)
            .map(|k| {
                let t = k as f64 / 200.0;
                let (r0, p0) = motion(t - h);
                let (r1, p1) = motion(t);
                let (r2, p2) = motion(t + h);
                let acc_w = (p2 - 2.0 * p1 + p0) / (h * h);
                let omega = log_so3(&(r0.transpose() * r2)) / (2.0 * h);
                ImuSample {
                    stamp_s: t,
                    gyro_rad_s: omega + bg,
                    accel_m_s2: r1.transpose() * (acc_w - G) + ba,
                }
            })
            .collect()
    }

    fn pose(t: f64) -> Pose3 {
        let (rotation, translation_m) = motion(t);
        Pose3 {
            rotation,
            translation_m,
        }
    }

    #[test]
    fn preintegration_predicts_the_motion_and_its_bias_jacobians_hold() {
        let noise = ImuNoise::default();
        let bg = Vector3::new(0.01, -0.02, 0.015);
        let ba = Vector3::new(0.1, -0.05, 0.08);
        let s = samples(3.0, bg, ba);
        let pre = preintegrate(&s, 0.5, 1.5, &bg, &ba, &noise).unwrap();
        let h = 1e-4;
        let v0 = (motion(0.5 + h).1 - motion(0.5 - h).1) / (2.0 * h);
        let start = ImuState {
            world_from_imu: pose(0.5),
            velocity_w: v0,
        };
        let end = predict(&start, &pre, &G, &bg, &ba);
        let truth = pose(1.5);
        let error_m = (end.world_from_imu.translation_m - truth.translation_m).norm();
        assert!(error_m < 2e-3, "{error_m}");
        let angle = log_so3(&(end.world_from_imu.rotation.transpose() * truth.rotation)).norm();
        assert!(angle.to_degrees() < 0.05, "{}", angle.to_degrees());
        // Integrated at zero biases, corrected to the true ones: close to integrating at them.
        let at_zero =
            preintegrate(&s, 0.5, 1.5, &Vector3::zeros(), &Vector3::zeros(), &noise).unwrap();
        let (r, v, p) = at_zero.corrected(&bg, &ba);
        // (the correction itself is centimetres; what is left, second order)
        assert!((at_zero.d_p - pre.d_p).norm() > 0.03);
        assert!((p - pre.d_p).norm() < 1e-3, "{}", (p - pre.d_p).norm());
        assert!((v - pre.d_v).norm() < 5e-4);
        let rot_err = log_so3(&(r.transpose() * pre.d_r)).norm();
        assert!(rot_err < 1e-4, "{rot_err}");
        assert!(pre.covariance[(6, 6)] > 0.0 && pre.covariance[(0, 0)] > 0.0);
    }

    #[test]
    fn a_gap_or_no_samples_is_refused() {
        let noise = ImuNoise::default();
        let mut s = samples(2.0, Vector3::zeros(), Vector3::zeros());
        s.retain(|x| !(0.9..1.0).contains(&x.stamp_s));
        let z = Vector3::zeros();
        assert!(matches!(
            preintegrate(&s, 0.5, 1.5, &z, &z, &noise),
            Err(InertialError::Gap { .. })
        ));
        assert!(preintegrate(&s, 0.1, 0.8, &z, &z, &noise).is_ok());
        assert!(matches!(
            preintegrate(&s, -1.0, 0.5, &z, &z, &noise),
            Err(InertialError::NoSamples { .. })
        ));
        assert!(matches!(
            preintegrate(&s, 1.5, 2.5, &z, &z, &noise),
            Err(InertialError::Gap { .. })
        ));
        assert!((largest_gap_s(&s, 0.5, 1.5) - 0.105).abs() < 1e-6);
    }

    fn window(bg: Vector3<f64>, ba: Vector3<f64>) -> (Vec<Pose3>, Vec<Preintegration>) {
        let s = samples(4.0, bg, ba);
        let stamps: Vec<f64> = (0..8).map(|k| 0.2 + 0.45 * k as f64).collect();
        let z = Vector3::zeros();
        let between = stamps
            .windows(2)
            .map(|w| preintegrate(&s, w[0], w[1], &z, &z, &ImuNoise::default()).unwrap())
            .collect();
        (stamps.iter().map(|&t| pose(t)).collect(), between)
    }

    #[test]
    fn the_window_finds_biases_gravity_and_velocities() {
        let bg = Vector3::new(0.01, -0.02, 0.015);
        let ba = Vector3::new(0.1, -0.05, 0.08);
        let (poses, between) = window(bg, ba);
        let e = solve_window(&poses, &between, &InertialPrior::default()).unwrap();
        assert!((e.gyro_bias - bg).norm() < 1e-3, "{:?}", e.gyro_bias);
        assert!((e.gravity_w - G).norm() < 0.05, "{:?}", e.gravity_w);
        assert!((e.accel_bias - ba).norm() < 0.05, "{:?}", e.accel_bias);
        let h = 1e-4;
        let v = (motion(0.2 + h).1 - motion(0.2 - h).1) / (2.0 * h);
        assert!((e.velocities_w[0] - v).norm() < 0.02);
        assert!(e.rotation_residual_deg < 0.1);
        assert!((e.free_gravity_m_s2.unwrap() - GRAVITY_M_S2).abs() < 0.3);
    }

    #[test]
    fn a_gyroscope_on_other_axes_is_refused() {
        let (mut poses, between) = window(Vector3::zeros(), Vector3::zeros());
        // The cameras' rotations as an IMU turned 90 deg about x would see them.
        let turn = exp_so3(&Vector3::new(std::f64::consts::FRAC_PI_2, 0.0, 0.0));
        for p in &mut poses {
            p.rotation *= turn;
        }
        let e = solve_window(&poses, &between, &InertialPrior::default());
        assert!(
            matches!(
                e,
                Err(InertialError::Rotation { .. } | InertialError::GyroBias { .. })
            ),
            "{e:?}"
        );
    }
}
