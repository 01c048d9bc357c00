//! The least-squares solvers: pose-only optimization (tracking), bundle adjustment with a Schur
//! complement on the points (local and global mapping), and pose-graph optimization (loop
//! closing). All are Levenberg-Marquardt on nalgebra with a Huber kernel; poses are
//! `T_camera_world`, perturbed on the left by `[rho; phi]` (translation, rotation vector).

use geometry::rigid::Pose3;
use nalgebra::{
    DMatrix, DVector, Matrix2x3, Matrix3, Matrix3x6, Matrix6, Rotation3, Vector3, Vector6,
};
use std::ops::AddAssign;
use vision::Pinhole;

/// Chi-square 95 % bounds for 2 and 3 degrees of freedom: a monocular `(u, v)` observation and
/// one with its (real or virtual) right-image column `ur`.
pub const CHI2_MONO: f64 = 5.991;
/// The bound for an observation with its right-image column (3 degrees of freedom).
pub const CHI2_STEREO: f64 = 7.815;

/// How a camera measures: its ideal pinhole and `bf`, baseline times fx (pixels times metres),
/// which turns depth into the right-image column `ur = u - bf / z`.
#[derive(Debug, Clone, Copy)]
pub struct Lens {
    /// Ideal (undistorted) pinhole of the tracked camera.
    pub pinhole: Pinhole,
    /// Baseline times fx (metres times pixels); 0 for one camera, whose measurements carry no
    /// `ur`.
    pub bf: f64,
}

/// One measured keypoint of a 3D point.
#[derive(Debug, Clone, Copy)]
pub struct Measurement {
    /// Ideal (undistorted) pixel column.
    pub u: f64,
    /// Ideal pixel row.
    pub v: f64,
    /// The right-image column `u - bf / z`, when stereo or depth measured the point.
    pub ur: Option<f64>,
    /// 1 / sigma^2 of the keypoint's pyramid level.
    pub information: f64,
}

impl Measurement {
    fn chi2_bound(&self) -> f64 {
        if self.ur.is_some() {
            CHI2_STEREO
        } else {
            CHI2_MONO
        }
    }
}

/// Residual (prediction minus measurement, up to 3 rows), and the Jacobian of the prediction
/// with respect to the camera-frame point; `None` behind the camera.
fn residual(
    lens: &Lens,
    p_c: &Vector3<f64>,
    m: &Measurement,
) -> Option<(Vector3<f64>, Matrix3<f64>, usize)> {
    if p_c.z < 1e-3 {
        return None;
    }
    let Pinhole { fx, fy, cx, cy } = lens.pinhole;
    let iz = 1.0 / p_c.z;
    let (x, y) = (p_c.x * iz, p_c.y * iz);
    let u = fx * x + cx;
    let v = fy * y + cy;
    let j2 = Matrix2x3::new(fx * iz, 0.0, -fx * x * iz, 0.0, fy * iz, -fy * y * iz);
    let mut j = Matrix3::zeros();
    j.fixed_view_mut::<2, 3>(0, 0).copy_from(&j2);
    match m.ur {
        Some(ur) => {
            j[(2, 0)] = fx * iz;
            j[(2, 2)] = -fx * x * iz + lens.bf * iz * iz;
            Some((Vector3::new(u - m.u, v - m.v, u - lens.bf * iz - ur), j, 3))
        }
        None => Some((Vector3::new(u - m.u, v - m.v, 0.0), j, 2)),
    }
}

/// Squared error in units of the measurement's sigma (0 for the unused third row).
fn chi2(r: &Vector3<f64>, m: &Measurement) -> f64 {
    r.norm_squared() * m.information
}

/// Huber weight for a squared scaled error `s` at bound `delta^2`.
fn huber_weight(s: f64, bound: f64) -> f64 {
    if s <= bound {
        1.0
    } else {
        (bound / s).sqrt()
    }
}

fn huber_cost(s: f64, bound: f64) -> f64 {
    if s <= bound {
        s
    } else {
        2.0 * (bound * s).sqrt() - bound
    }
}

/// How far a point is uncertain along its worst direction, in metres per pixel of keypoint
/// noise: the square root of the largest eigenvalue of its covariance, with the cameras
/// (`T_camera_world`) held. One stereo view of a wall 4 m away leaves its depth a decimetre
/// uncertain; views from a metre aside pin it to a centimetre.
pub fn point_sigma_m(lens: &Lens, point_w: &Vector3<f64>, seen: &[(Pose3, Measurement)]) -> f64 {
    let mut information = Matrix3::zeros();
    for (camera_from_world, m) in seen {
        let p_c = camera_from_world.transform_point(*point_w);
        if let Some((_, j, rows)) = residual(lens, &p_c, m) {
            let jw = j.rows(0, rows) * camera_from_world.rotation;
            information += jw.transpose() * jw * m.information;
        }
    }
    let smallest = information.symmetric_eigenvalues().min();
    if smallest > 0.0 {
        smallest.recip().sqrt()
    } else {
        f64::INFINITY
    }
}

fn skew(p: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0)
}

/// `d p_c / d [rho; phi]` for the left perturbation.
fn point_by_pose(p_c: &Vector3<f64>) -> Matrix3x6<f64> {
    let mut j = Matrix3x6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(p_c)));
    j
}

/// `Exp([rho; phi]) * pose`, first order in rho (consistent with `point_by_pose`).
pub fn perturb(pose: &Pose3, delta: &Vector6<f64>) -> Pose3 {
    let rho = Vector3::new(delta[0], delta[1], delta[2]);
    let phi = Vector3::new(delta[3], delta[4], delta[5]);
    let r = Rotation3::from_scaled_axis(phi).into_inner();
    Pose3 {
        rotation: r * pose.rotation,
        translation_m: r * pose.translation_m + rho,
    }
}

/// Each free pose's place in the solve (6 unknowns each), `None` for a held one.
fn free_slots(fixed: &[bool]) -> Vec<Option<usize>> {
    let mut next = 0;
    fixed
        .iter()
        .map(|&f| {
            (!f).then(|| {
                next += 1;
                next - 1
            })
        })
        .collect()
}

/// The poses after a step: each free one perturbed by its 6 rows of `delta`.
fn stepped(poses: &[Pose3], slot: &[Option<usize>], delta: &DVector<f64>) -> Vec<Pose3> {
    poses
        .iter()
        .zip(slot)
        .map(|(pose, k)| match k {
            Some(k) => perturb(
                pose,
                &Vector6::from_iterator(delta.rows(6 * k, 6).iter().copied()),
            ),
            None => *pose,
        })
        .collect()
}

/// The 6-vector `[t; log(R)]` of a transform near identity.
pub fn error_vector(e: &Pose3) -> Vector6<f64> {
    let phi = Rotation3::from_matrix_unchecked(e.rotation).scaled_axis();
    Vector6::new(
        e.translation_m.x,
        e.translation_m.y,
        e.translation_m.z,
        phi.x,
        phi.y,
        phi.z,
    )
}

/// Pose-only optimization (ORB-SLAM's four rounds): each round solves with the Huber kernel,
/// then marks as outliers the observations beyond the chi-square bound; outliers are left out
/// of the next round (and may come back if the pose moves to agree with them). Returns the
/// pose and the number of inliers; `outlier[i]` says which were rejected.
pub fn optimize_pose(
    lens: &Lens,
    points_w: &[Vector3<f64>],
    measurements: &[Measurement],
    start: &Pose3,
    outlier: &mut [bool],
) -> (Pose3, usize) {
    let mut pose = *start;
    for round in 0..4 {
        let robust = round < 3;
        let cost_of = |r: &nalgebra::Vector3<f64>, m: &Measurement| {
            let s = chi2(r, m);
            if robust {
                huber_cost(s, m.chi2_bound())
            } else {
                s
            }
        };
        // The normal equations at `pose`, and its cost.
        let normal = |pose: &Pose3, outlier: &[bool]| {
            let mut h = Matrix6::zeros();
            let mut b = Vector6::zeros();
            let mut cost = 0.0;
            for (i, (p, m)) in points_w.iter().zip(measurements).enumerate() {
                if outlier[i] {
                    continue;
                }
                let p_c = pose.transform_point(*p);
                let Some((r, jp, _)) = residual(lens, &p_c, m) else {
                    continue;
                };
                let w = if robust {
                    huber_weight(chi2(&r, m), m.chi2_bound())
                } else {
                    1.0
                } * m.information;
                cost += cost_of(&r, m);
                let j = jp * point_by_pose(&p_c);
                h += j.transpose() * j * w;
                b -= j.transpose() * r * w;
            }
            (h, b, cost)
        };
        let mut lambda = 1e-4;
        let (mut h, mut b, mut cost) = normal(&pose, outlier);
        for _ in 0..10 {
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] *= 1.0 + lambda;
                damped[(k, k)] += 1e-9;
            }
            let Some(chol) = damped.cholesky() else {
                break;
            };
            let delta = chol.solve(&b);
            let trial = perturb(&pose, &delta);
            let trial_cost: f64 = points_w
                .iter()
                .zip(measurements)
                .enumerate()
                .filter(|(i, _)| !outlier[*i])
                .map(
                    |(_, (p, m))| match residual(lens, &trial.transform_point(*p), m) {
                        Some((r, _, _)) => cost_of(&r, m),
                        None => 1e6,
                    },
                )
                .sum();
            if trial_cost <= cost {
                pose = trial;
                lambda = (lambda / 3.0).max(1e-9);
                // A step that gains next to nothing ends the round: the minimum is reached.
                if delta.norm() < 1e-7 || cost - trial_cost <= 1e-7 * cost {
                    break;
                }
                (h, b, cost) = normal(&pose, outlier);
            } else {
                // The same pose: its normal equations stand, only the damping grows.
                lambda *= 8.0;
            }
        }
        for (i, (p, m)) in points_w.iter().zip(measurements).enumerate() {
            outlier[i] = match residual(lens, &pose.transform_point(*p), m) {
                Some((r, _, _)) => chi2(&r, m) > m.chi2_bound(),
                None => true,
            };
        }
    }
    let inliers = outlier.iter().filter(|o| !**o).count();
    (pose, inliers)
}

/// One observation in a bundle adjustment: camera `pose` sees `point`.
#[derive(Debug, Clone, Copy)]
pub struct BaObservation {
    /// Index into [`BaProblem::poses`].
    pub pose: usize,
    /// Index into [`BaProblem::points`].
    pub point: usize,
    /// What the camera measured of the point.
    pub measurement: Measurement,
}

/// A bundle-adjustment problem: cameras (`T_camera_world`, some held fixed), points in the
/// world and what each camera measured of them.
#[derive(Debug, Clone, Default)]
pub struct BaProblem {
    /// Each camera's `T_camera_world`.
    pub poses: Vec<Pose3>,
    /// Per pose: held where it is (true) or adjusted.
    pub fixed: Vec<bool>,
    /// Points in the world frame (metres).
    pub points: Vec<Vector3<f64>>,
    /// The measurements tying poses to points.
    pub observations: Vec<BaObservation>,
}

/// What a solve did.
#[derive(Debug, Clone, Copy, Default)]
pub struct BaReport {
    /// Levenberg-Marquardt iterations run.
    pub iterations: usize,
    /// Huber cost (sum over observations of the robustified chi-square) before...
    pub initial_cost: f64,
    /// ...and after.
    pub final_cost: f64,
}

impl BaProblem {
    fn cost(&self, lens: &Lens, poses: &[Pose3], points: &[Vector3<f64>]) -> f64 {
        self.observations
            .iter()
            .map(|o| {
                let p_c = poses[o.pose].transform_point(points[o.point]);
                match residual(lens, &p_c, &o.measurement) {
                    Some((r, _, _)) => {
                        huber_cost(chi2(&r, &o.measurement), o.measurement.chi2_bound())
                    }
                    None => o.measurement.chi2_bound() * 4.0,
                }
            })
            .sum()
    }

    /// Whether observation `i` is beyond its chi-square bound (or behind the camera).
    pub fn is_outlier(&self, lens: &Lens, i: usize) -> bool {
        let o = &self.observations[i];
        let p_c = self.poses[o.pose].transform_point(self.points[o.point]);
        match residual(lens, &p_c, &o.measurement) {
            Some((r, _, _)) => chi2(&r, &o.measurement) > o.measurement.chi2_bound(),
            None => true,
        }
    }

    /// Levenberg-Marquardt over the free poses and all points, the points eliminated by the
    /// Schur complement so each step solves a dense system of 6 x free-poses unknowns.
    pub fn solve(&mut self, lens: &Lens, max_iterations: usize) -> BaReport {
        let slot = free_slots(&self.fixed);
        let free = slot.iter().flatten().count();
        let mut by_point: Vec<Vec<usize>> = vec![Vec::new(); self.points.len()];
        for (i, o) in self.observations.iter().enumerate() {
            by_point[o.point].push(i);
        }
        let mut cost = self.cost(lens, &self.poses, &self.points);
        let mut report = BaReport {
            initial_cost: cost,
            final_cost: cost,
            iterations: 0,
        };
        let mut lambda = 1e-3;
        let n = 6 * free;
        for _ in 0..max_iterations {
            report.iterations += 1;
            // Per observation: weighted Jacobian blocks and residual.
            let mut jc: Vec<Matrix3x6<f64>> = Vec::with_capacity(self.observations.len());
            let mut jq: Vec<Matrix3<f64>> = Vec::with_capacity(self.observations.len());
            let mut res: Vec<Vector3<f64>> = Vec::with_capacity(self.observations.len());
            let mut wts: Vec<f64> = Vec::with_capacity(self.observations.len());
            for o in &self.observations {
                let pose = &self.poses[o.pose];
                let p_c = pose.transform_point(self.points[o.point]);
                match residual(lens, &p_c, &o.measurement) {
                    Some((r, jp, _)) => {
                        let s = chi2(&r, &o.measurement);
                        wts.push(
                            huber_weight(s, o.measurement.chi2_bound()) * o.measurement.information,
                        );
                        jc.push(jp * point_by_pose(&p_c));
                        jq.push(jp * pose.rotation);
                        res.push(r);
                    }
                    None => {
                        wts.push(0.0);
                        jc.push(Matrix3x6::zeros());
                        jq.push(Matrix3::zeros());
                        res.push(Vector3::zeros());
                    }
                }
            }
            let mut s = DMatrix::<f64>::zeros(n, n);
            let mut rhs = DVector::<f64>::zeros(n);
            for (i, o) in self.observations.iter().enumerate() {
                if let Some(k) = slot[o.pose] {
                    let h = jc[i].transpose() * jc[i] * wts[i];
                    let b = -(jc[i].transpose() * res[i]) * wts[i];
                    let mut block = s.fixed_view_mut::<6, 6>(6 * k, 6 * k);
                    block += h;
                    let mut rb = rhs.fixed_rows_mut::<6>(6 * k);
                    rb += b;
                }
            }
            for k in 0..n {
                s[(k, k)] = s[(k, k)] * (1.0 + lambda) + 1e-9;
            }
            // Eliminate each point.
            let mut point_inv: Vec<Option<Matrix3<f64>>> = Vec::with_capacity(self.points.len());
            let mut point_b: Vec<Vector3<f64>> = Vec::with_capacity(self.points.len());
            for obs in &by_point {
                let mut hpp = Matrix3::zeros();
                let mut bp = Vector3::zeros();
                for &i in obs {
                    hpp += jq[i].transpose() * jq[i] * wts[i];
                    bp -= jq[i].transpose() * res[i] * wts[i];
                }
                for k in 0..3 {
                    hpp[(k, k)] = hpp[(k, k)] * (1.0 + lambda) + 1e-9;
                }
                let inv = hpp.try_inverse();
                if let Some(inv) = inv {
                    let w: Vec<(usize, nalgebra::Matrix6x3<f64>)> = obs
                        .iter()
                        .filter_map(|&i| {
                            slot[self.observations[i].pose]
                                .map(|k| (k, jc[i].transpose() * jq[i] * wts[i]))
                        })
                        .collect();
                    for (ka, wa) in &w {
                        let wa_inv = wa * inv;
                        let mut rb = rhs.fixed_rows_mut::<6>(6 * ka);
                        rb -= wa_inv * bp;
                        for (kb, wb) in &w {
                            let mut block = s.fixed_view_mut::<6, 6>(6 * ka, 6 * kb);
                            block -= wa_inv * wb.transpose();
                        }
                    }
                }
                point_inv.push(inv);
                point_b.push(bp);
            }
            let delta_c = if n > 0 {
                match s.cholesky() {
                    Some(c) => c.solve(&rhs),
                    None => {
                        lambda *= 10.0;
                        continue;
                    }
                }
            } else {
                DVector::zeros(0)
            };
            let poses = stepped(&self.poses, &slot, &delta_c);
            let mut points = self.points.clone();
            for (j, obs) in by_point.iter().enumerate() {
                let Some(inv) = point_inv[j] else { continue };
                let mut b = point_b[j];
                for &i in obs {
                    if let Some(k) = slot[self.observations[i].pose] {
                        let d = Vector6::from_iterator(delta_c.rows(6 * k, 6).iter().copied());
                        b -= (jc[i].transpose() * jq[i] * wts[i]).transpose() * d;
                    }
                }
                points[j] += inv * b;
            }
            let trial = self.cost(lens, &poses, &points);
            if trial < cost {
                let gain = (cost - trial) / cost.max(1e-12);
                self.poses = poses;
                self.points = points;
                cost = trial;
                lambda = (lambda / 3.0).max(1e-9);
                if gain < 1e-6 {
                    break;
                }
            } else {
                lambda *= 8.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
        report.final_cost = cost;
        report
    }
}

impl BaProblem {
    /// The same Levenberg-Marquardt on the full normal equations (poses and points together,
    /// no elimination): the baseline the Schur complement is measured against
    /// (`airswarm bench`).
    pub fn solve_dense(&mut self, lens: &Lens, max_iterations: usize) -> BaReport {
        let slot = free_slots(&self.fixed);
        let nc = 6 * slot.iter().flatten().count();
        let n = nc + 3 * self.points.len();
        let mut cost = self.cost(lens, &self.poses, &self.points);
        let mut report = BaReport {
            initial_cost: cost,
            final_cost: cost,
            iterations: 0,
        };
        let mut lambda = 1e-3;
        for _ in 0..max_iterations {
            report.iterations += 1;
            let mut h = DMatrix::<f64>::zeros(n, n);
            let mut b = DVector::<f64>::zeros(n);
            for o in &self.observations {
                let pose = &self.poses[o.pose];
                let p_c = pose.transform_point(self.points[o.point]);
                let Some((r, jp, _)) = residual(lens, &p_c, &o.measurement) else {
                    continue;
                };
                let w = huber_weight(chi2(&r, &o.measurement), o.measurement.chi2_bound())
                    * o.measurement.information;
                // The blocks go straight into the full system: pose-pose, pose-point,
                // point-point.
                let jq = jp * pose.rotation;
                let q = nc + 3 * o.point;
                {
                    let mut block = h.fixed_view_mut::<3, 3>(q, q);
                    block += jq.transpose() * jq * w;
                }
                {
                    let mut rb = b.fixed_rows_mut::<3>(q);
                    rb -= jq.transpose() * r * w;
                }
                if let Some(k) = slot[o.pose] {
                    let jc = jp * point_by_pose(&p_c);
                    let cross = jc.transpose() * jq * w;
                    h.fixed_view_mut::<6, 6>(6 * k, 6 * k)
                        .add_assign(&(jc.transpose() * jc * w));
                    h.fixed_view_mut::<6, 3>(6 * k, q).add_assign(&cross);
                    h.fixed_view_mut::<3, 6>(q, 6 * k)
                        .add_assign(&cross.transpose());
                    let mut rb = b.fixed_rows_mut::<6>(6 * k);
                    rb -= jc.transpose() * r * w;
                }
            }
            for k in 0..n {
                h[(k, k)] = h[(k, k)] * (1.0 + lambda) + 1e-9;
            }
            let Some(chol) = h.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&b);
            let poses = stepped(&self.poses, &slot, &delta);
            let points: Vec<Vector3<f64>> = self
                .points
                .iter()
                .enumerate()
                .map(|(j, p)| p + Vector3::from_iterator(delta.rows(nc + 3 * j, 3).iter().copied()))
                .collect();
            let trial = self.cost(lens, &poses, &points);
            if trial < cost {
                let gain = (cost - trial) / cost.max(1e-12);
                self.poses = poses;
                self.points = points;
                cost = trial;
                lambda = (lambda / 3.0).max(1e-9);
                if gain < 1e-6 {
                    break;
                }
            } else {
                lambda *= 8.0;
            }
        }
        report.final_cost = cost;
        report
    }
}

/// A local window as the mapper sees one, made up: `keyframes` cameras along a 10 cm-spaced
/// line (the first two held), `points` seen by all of them, a third with a depth, every
/// measurement exact and every free pose and point perturbed. For tests and the solver bench.
pub fn synthetic_window(keyframes: usize, points: usize) -> (BaProblem, Lens, Vec<Pose3>) {
    let lens = Lens {
        pinhole: Pinhole {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        },
        bf: 40.0,
    };
    let truth: Vec<Pose3> = (0..keyframes)
        .map(|k| Pose3 {
            rotation: Rotation3::from_euler_angles(0.0, 0.03 * k as f64, 0.0).into_inner(),
            translation_m: Vector3::new(0.1 * k as f64, 0.002 * k as f64, 0.0),
        })
        .collect();
    let cloud: Vec<Vector3<f64>> = (0..points)
        .map(|i| {
            let f = i as f64;
            Vector3::new(
                (f * 0.37).sin() * 1.5,
                (f * 0.91).cos() * 1.0,
                2.5 + (f * 0.13).sin(),
            )
        })
        .collect();
    let mut problem = BaProblem::default();
    for (k, t) in truth.iter().enumerate() {
        let held = k < 2;
        problem.poses.push(if held {
            *t
        } else {
            perturb(t, &Vector6::new(0.02, -0.01, 0.03, 0.01, -0.02, 0.005))
        });
        problem.fixed.push(held);
        for (j, p) in cloud.iter().enumerate() {
            let c = t.transform_point(*p);
            let u = lens.pinhole.fx * c.x / c.z + lens.pinhole.cx;
            problem.observations.push(BaObservation {
                pose: k,
                point: j,
                measurement: Measurement {
                    u,
                    v: lens.pinhole.fy * c.y / c.z + lens.pinhole.cy,
                    ur: (j % 3 == 0).then(|| u - lens.bf / c.z),
                    information: 1.0,
                },
            });
        }
    }
    problem.points = cloud
        .iter()
        .enumerate()
        .map(|(j, p)| p + Vector3::new(0.01, -0.02, 0.03) * ((j % 5) as f64 - 2.0))
        .collect();
    (problem, lens, truth)
}

/// A relative-pose constraint `T_ci_cj` between two keyframes of a pose graph.
#[derive(Debug, Clone, Copy)]
pub struct PoseEdge {
    /// Index of keyframe `i`'s pose.
    pub i: usize,
    /// Index of keyframe `j`'s pose.
    pub j: usize,
    /// The measured `T_ci_cj`.
    pub i_from_j: Pose3,
    /// Scale of this edge's squared error in the cost.
    pub weight: f64,
}

fn edge_error(poses: &[Pose3], e: &PoseEdge) -> Vector6<f64> {
    let rel = poses[e.i].compose(&poses[e.j].inverse());
    error_vector(&e.i_from_j.inverse().compose(&rel))
}

/// Gauss-Newton (with a little damping) over the free keyframe poses (`T_camera_world`) so the
/// relative poses agree with the edges; Jacobians by central differences.
pub fn optimize_pose_graph(
    poses: &mut [Pose3],
    fixed: &[bool],
    edges: &[PoseEdge],
    iterations: usize,
) {
    let slot = free_slots(fixed);
    let n = 6 * slot.iter().flatten().count();
    if n == 0 {
        return;
    }
    let total = |poses: &[Pose3]| -> f64 {
        edges
            .iter()
            .map(|e| edge_error(poses, e).norm_squared() * e.weight)
            .sum()
    };
    let mut cost = total(poses);
    let mut lambda = 1e-6;
    let eps = 1e-6;
    for _ in 0..iterations {
        let mut h = DMatrix::<f64>::zeros(n, n);
        let mut b = DVector::<f64>::zeros(n);
        let mut scratch = poses.to_vec();
        for e in edges {
            let r = edge_error(poses, e);
            let mut jac: [(Option<usize>, nalgebra::Matrix6<f64>); 2] =
                [(slot[e.i], Matrix6::zeros()), (slot[e.j], Matrix6::zeros())];
            for (side, node) in [e.i, e.j].into_iter().enumerate() {
                if jac[side].0.is_none() {
                    continue;
                }
                for k in 0..6 {
                    let mut d = Vector6::zeros();
                    d[k] = eps;
                    scratch[node] = perturb(&poses[node], &d);
                    let plus = edge_error(&scratch, e);
                    scratch[node] = perturb(&poses[node], &(-d));
                    let minus = edge_error(&scratch, e);
                    scratch[node] = poses[node];
                    jac[side].1.set_column(k, &((plus - minus) / (2.0 * eps)));
                }
            }
            for (sa, ja) in &jac {
                let Some(a) = sa else { continue };
                let mut rb = b.fixed_rows_mut::<6>(6 * a);
                rb -= ja.transpose() * r * e.weight;
                for (sb, jb) in &jac {
                    let Some(bb) = sb else { continue };
                    let mut block = h.fixed_view_mut::<6, 6>(6 * a, 6 * bb);
                    block += ja.transpose() * jb * e.weight;
                }
            }
        }
        for k in 0..n {
            h[(k, k)] = h[(k, k)] * (1.0 + lambda) + 1e-12;
        }
        let Some(chol) = h.cholesky() else { break };
        let delta = chol.solve(&b);
        let trial = stepped(poses, &slot, &delta);
        let c = total(&trial);
        if c < cost {
            poses.copy_from_slice(&trial);
            let gain = (cost - c) / cost.max(1e-15);
            cost = c;
            lambda = (lambda / 3.0).max(1e-12);
            if gain < 1e-9 {
                break;
            }
        } else {
            lambda *= 10.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> Lens {
        Lens {
            pinhole: Pinhole {
                fx: 500.0,
                fy: 500.0,
                cx: 320.0,
                cy: 240.0,
            },
            bf: 40.0,
        }
    }

    fn pose(x: f64, yaw: f64) -> Pose3 {
        Pose3 {
            rotation: Rotation3::from_euler_angles(0.0, yaw, 0.0).into_inner(),
            translation_m: Vector3::new(x, 0.02 * x, 0.0),
        }
    }

    #[test]
    fn views_from_aside_pin_a_point_that_one_stereo_view_leaves_loose_in_depth() {
        let lens = lens();
        let point = Vector3::new(0.0, 0.0, 4.0);
        let seen_from = |camera_from_world: Pose3| {
            let p_c = camera_from_world.transform_point(point);
            let (u, v) = lens.pinhole.project(p_c).unwrap();
            let m = Measurement {
                u,
                v,
                ur: Some(u - lens.bf / p_c.z),
                information: 1.0,
            };
            (camera_from_world, m)
        };
        let here = seen_from(Pose3::identity());
        // One view: depth from a disparity of bf / z = 10 px, z^2 / bf = 0.4 m per pixel of
        // disparity, which is u - ur, so sqrt(2) pixels of noise.
        let one = point_sigma_m(&lens, &point, &[here]);
        assert!((one - 0.4 * 2f64.sqrt()).abs() < 0.02, "{one}");
        // A second view 1.5 m to the side: parallax z^2 / (f b) = 2 cm per pixel.
        let aside = Pose3 {
            rotation: Matrix3::identity(),
            translation_m: Vector3::new(-1.5, 0.0, 0.0),
        };
        let two = point_sigma_m(&lens, &point, &[here, seen_from(aside)]);
        assert!(two < 0.03, "{two}");
        assert_eq!(point_sigma_m(&lens, &point, &[]), f64::INFINITY);
    }

    fn cloud() -> Vec<Vector3<f64>> {
        (0..200)
            .map(|i| {
                let f = i as f64;
                Vector3::new(
                    (f * 0.37).sin() * 1.5,
                    (f * 0.91).cos() * 1.0,
                    2.5 + (f * 0.13).sin(),
                )
            })
            .collect()
    }

    fn measure(l: &Lens, pose: &Pose3, p: &Vector3<f64>, stereo: bool) -> Measurement {
        let c = pose.transform_point(*p);
        let u = l.pinhole.fx * c.x / c.z + l.pinhole.cx;
        Measurement {
            u,
            v: l.pinhole.fy * c.y / c.z + l.pinhole.cy,
            ur: stereo.then(|| u - l.bf / c.z),
            information: 1.0,
        }
    }

    #[test]
    fn pose_optimization_recovers_the_pose_and_rejects_outliers() {
        let l = lens();
        let truth = pose(0.3, 0.1);
        let pts = cloud();
        let mut ms: Vec<Measurement> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| measure(&l, &truth, p, i % 2 == 0))
            .collect();
        for m in ms.iter_mut().step_by(10) {
            m.u += 40.0;
        }
        let mut outlier = vec![false; pts.len()];
        let (got, inliers) = optimize_pose(&l, &pts, &ms, &pose(0.2, 0.05), &mut outlier);
        assert_eq!(inliers, 180);
        assert!(outlier.iter().step_by(10).all(|o| *o));
        assert!((got.translation_m - truth.translation_m).norm() < 1e-6);
    }

    #[test]
    fn bundle_adjustment_pulls_perturbed_poses_and_points_back() {
        let (problem, l, truth) = synthetic_window(5, 200);
        let want_points = {
            let (p, _, _) = synthetic_window(5, 200);
            p.points
                .iter()
                .enumerate()
                .map(|(j, q)| q - Vector3::new(0.01, -0.02, 0.03) * ((j % 5) as f64 - 2.0))
                .collect::<Vec<_>>()
        };
        for dense in [false, true] {
            let mut p = problem.clone();
            let report = if dense {
                p.solve_dense(&l, 30)
            } else {
                p.solve(&l, 30)
            };
            assert!(report.final_cost < 1e-6 * report.initial_cost, "{report:?}");
            for (got, want) in p.poses.iter().zip(&truth) {
                assert!((got.translation_m - want.translation_m).norm() < 1e-5);
            }
            for (got, want) in p.points.iter().zip(&want_points) {
                assert!((got - want).norm() < 1e-4);
            }
        }
    }

    #[test]
    fn a_pose_graph_spreads_a_loop_correction() {
        // A square loop of 8 poses whose odometry drifted; the loop edge says the last pose is
        // next to the first.
        let truth: Vec<Pose3> = (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 8.0;
                Pose3 {
                    rotation: Rotation3::from_euler_angles(0.0, a, 0.0).into_inner(),
                    translation_m: Vector3::new(a.cos(), 0.0, a.sin()),
                }
            })
            .collect();
        let mut edges = Vec::new();
        for k in 0..8 {
            let (i, j) = (k, (k + 1) % 8);
            edges.push(PoseEdge {
                i,
                j,
                i_from_j: truth[i].compose(&truth[j].inverse()),
                weight: 1.0,
            });
        }
        let mut poses = truth.clone();
        for (k, p) in poses.iter_mut().enumerate() {
            *p = perturb(
                p,
                &Vector6::new(
                    0.02 * k as f64,
                    0.0,
                    0.01 * k as f64,
                    0.0,
                    0.01 * k as f64,
                    0.0,
                ),
            );
        }
        let mut fixed = vec![false; 8];
        fixed[0] = true;
        poses[0] = truth[0];
        optimize_pose_graph(&mut poses, &fixed, &edges, 30);
        for (got, want) in poses.iter().zip(&truth) {
            assert!((got.translation_m - want.translation_m).norm() < 1e-6);
        }
    }
}
