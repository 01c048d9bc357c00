//! Two-view initialisation of monocular SLAM, as ORB-SLAM does it: a homography and an
//! essential matrix fitted to the same RANSAC samples, the one that explains the matches
//! better chosen (a plane, or too little parallax, favours the homography), its motion
//! decomposed, and the solution kept only when one hypothesis clearly triangulates the most
//! matches in front of both cameras with enough parallax. Coordinates are normalized
//! (undistorted, divided by the focal length); errors are scored in pixels through `focal_px`.

use geometry::rigid::Pose3;
use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};

/// RANSAC draws, the same eight-match sets for both models (ORB-SLAM's 200).
const ITERATIONS: usize = 200;
/// Least-squares refits of the best essential matrix on its inliers.
const REFITS: usize = 5;
/// Chi-square 95 % bounds: one degree of freedom (a distance to an epipolar line), two (a
/// transfer error).
const CHI2_1: f64 = 3.841;
const CHI2_2: f64 = 5.991;
/// ORB-SLAM's rule: the homography when it scores above this share of both.
const HOMOGRAPHY_SHARE: f64 = 0.40;
/// A hypothesis is unique when the next best triangulates under this share of its points.
const ESSENTIAL_UNIQUE: f64 = 0.7;
const HOMOGRAPHY_UNIQUE: f64 = 0.75;
/// Matches the chosen model must explain: fewer, and the views have changed too much for their
/// matches to be trusted (a wrong model fits a quarter of them as well as any).
const MIN_INLIER_SHARE: f64 = 0.5;
/// The chosen motion must place this share of the model's inliers in front of both cameras.
const GOOD_SHARE: f64 = 0.9;

/// Which model explained the matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwoViewModel {
    /// A plane's homography (a planar scene, or little parallax).
    Homography,
    /// The essential matrix of a general scene.
    Essential,
}

/// Why two views gave no map (yet).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TwoViewRefusal {
    /// Fewer matches than the larger of [`TwoViewOptions::min_triangulated`] and 8; how many
    /// there were.
    TooFewMatches(usize),
    /// The chosen model's motion triangulates points with too little parallax (median, degrees):
    /// a hovering camera's noise or a turn on the spot.
    Parallax {
        /// The model chosen.
        model: TwoViewModel,
        /// Median parallax of its points (degrees).
        median_deg: f64,
    },
    /// Two motions explain the matches about as well (ambiguous).
    Ambiguous(TwoViewModel),
    /// The best model explains under half the matches.
    FewInliers {
        /// The model chosen.
        model: TwoViewModel,
        /// Matches it explains.
        inliers: usize,
    },
    /// Too few matches triangulated well.
    FewGood {
        /// The model chosen.
        model: TwoViewModel,
        /// Matches its best motion triangulated well.
        good: usize,
    },
}

/// The accepted two-view reconstruction: `T_second_first` (unit baseline) and the points
/// triangulated, per match (`None` where the match was an outlier or badly placed), in the
/// first camera's frame.
#[derive(Debug, Clone)]
pub struct TwoView {
    /// The model that explained the matches.
    pub model: TwoViewModel,
    /// `T_second_first`, its translation of unit length.
    pub second_from_first: Pose3,
    /// Per match, its point in the first camera's frame (units of the baseline), or `None`.
    pub points_first: Vec<Option<Vector3<f64>>>,
    /// Median parallax of the points triangulated (degrees).
    pub median_parallax_deg: f64,
    /// The homography's share of both models' scores.
    pub homography_share: f64,
}

/// What two views must show to start a map.
#[derive(Debug, Clone, Copy)]
pub struct TwoViewOptions {
    /// Pixel error standard deviation at the finest level.
    pub sigma_px: f64,
    /// Least median parallax of the triangulated points (degrees).
    pub min_parallax_deg: f64,
    /// Least number of matches, and of points triangulated well.
    pub min_triangulated: usize,
}

impl Default for TwoViewOptions {
    fn default() -> Self {
        TwoViewOptions {
            sigma_px: 1.0,
            // A hovering drone drifts a few centimetres in front of a scene metres away:
            // well under a degree. ORB-SLAM asks 1 degree; a simulated survey started at 1.1
            // (a take-off's first 20 cm before a wall 4 m away) mapped 56 cm off, at 8 %
            // scale error: one pixel at fx 920 is 6 % of a degree, 6 % of each depth at 1 deg,
            // 3 % at 2.
            min_parallax_deg: 2.0,
            min_triangulated: 50,
        }
    }
}

/// A small deterministic generator: the same matches give the same map.
struct SplitMix(u64);
impl SplitMix {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) % n as u64) as usize
    }
}

fn h3(p: [f64; 2]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], 1.0)
}

/// The eigenvector of the smallest eigenvalue of `a^T a` (a null vector in least squares).
fn null_vector(rows: &[[f64; 9]]) -> SMatrix<f64, 9, 1> {
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for r in rows {
        let v = SMatrix::<f64, 9, 1>::from_row_slice(r);
        ata += v * v.transpose();
    }
    let eig = SymmetricEigen::new(ata);
    let (mut k, mut best) = (0, f64::INFINITY);
    for (i, &e) in eig.eigenvalues.iter().enumerate() {
        if e < best {
            (k, best) = (i, e);
        }
    }
    eig.eigenvectors.column(k).into_owned()
}

fn to_matrix(v: &SMatrix<f64, 9, 1>) -> Matrix3<f64> {
    Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8])
}

/// The essential matrix of eight or more matches (normalized coordinates, least squares), its singular values forced
/// to (s, s, 0).
fn essential_of(pairs: &[([f64; 2], [f64; 2])]) -> Option<Matrix3<f64>> {
    let mut rows = vec![[0.0; 9]; pairs.len()];
    for (row, (a, b)) in rows.iter_mut().zip(pairs) {
        *row = [
            b[0] * a[0],
            b[0] * a[1],
            b[0],
            b[1] * a[0],
            b[1] * a[1],
            b[1],
            a[0],
            a[1],
            1.0,
        ];
    }
    let e = to_matrix(&null_vector(&rows));
    let svd = e.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let s = svd.singular_values;
    let mut sorted = [s[0], s[1], s[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    let mean = 0.5 * (sorted[0] + sorted[1]);
    // Keep the two largest (whatever their order in the decomposition), zero the smallest.
    let smallest = (0..3).min_by(|&i, &j| s[i].total_cmp(&s[j]))?;
    let mut d = Vector3::repeat(mean);
    d[smallest] = 0.0;
    Some(u * Matrix3::from_diagonal(&d) * vt)
}

/// The homography (normalized coordinates, `b ~ H a`) of four matches.
fn homography_of(pairs: &[([f64; 2], [f64; 2])]) -> Option<Matrix3<f64>> {
    let mut rows = [[0.0; 9]; 8];
    for (k, (a, b)) in pairs.iter().take(4).enumerate() {
        rows[2 * k] = [
            0.0,
            0.0,
            0.0,
            -a[0],
            -a[1],
            -1.0,
            b[1] * a[0],
            b[1] * a[1],
            b[1],
        ];
        rows[2 * k + 1] = [
            a[0],
            a[1],
            1.0,
            0.0,
            0.0,
            0.0,
            -b[0] * a[0],
            -b[0] * a[1],
            -b[0],
        ];
    }
    let h = to_matrix(&null_vector(&rows));
    (h.determinant().abs() > 1e-12).then_some(h)
}

/// ORB-SLAM's score: per match and direction, (bound - error^2/sigma^2) where within the bound.
/// Returns the score and which matches are inliers.
fn score_essential(
    e: &Matrix3<f64>,
    pairs: &[([f64; 2], [f64; 2])],
    focal_px: f64,
    sigma_px: f64,
) -> (f64, Vec<bool>) {
    let inv_s2 = 1.0 / (sigma_px * sigma_px);
    let mut score = 0.0;
    let inliers = pairs
        .iter()
        .map(|(a, b)| {
            let (x1, x2) = (h3(*a), h3(*b));
            let l2 = e * x1;
            let l1 = e.transpose() * x2;
            let num = x2.dot(&l2);
            let d2 = num * num / (l2.x * l2.x + l2.y * l2.y).max(1e-300) * focal_px * focal_px;
            let d1 = num * num / (l1.x * l1.x + l1.y * l1.y).max(1e-300) * focal_px * focal_px;
            let (c1, c2) = (d1 * inv_s2, d2 * inv_s2);
            let ok = c1 <= CHI2_1 && c2 <= CHI2_1;
            if c2 <= CHI2_1 {
                score += CHI2_2 - c2;
            }
            if c1 <= CHI2_1 {
                score += CHI2_2 - c1;
            }
            ok
        })
        .collect();
    (score, inliers)
}

fn transfer(h: &Matrix3<f64>, a: [f64; 2]) -> Option<[f64; 2]> {
    let p = h * h3(a);
    (p.z.abs() > 1e-12).then(|| [p.x / p.z, p.y / p.z])
}

fn score_homography(
    h: &Matrix3<f64>,
    pairs: &[([f64; 2], [f64; 2])],
    focal_px: f64,
    sigma_px: f64,
) -> (f64, Vec<bool>) {
    let Some(hi) = h.try_inverse() else {
        return (0.0, vec![false; pairs.len()]);
    };
    let inv_s2 = 1.0 / (sigma_px * sigma_px);
    let mut score = 0.0;
    let err = |p: Option<[f64; 2]>, q: [f64; 2]| {
        p.map_or(f64::INFINITY, |p| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)) * focal_px * focal_px * inv_s2
        })
    };
    let inliers = pairs
        .iter()
        .map(|(a, b)| {
            let c2 = err(transfer(h, *a), *b);
            let c1 = err(transfer(&hi, *b), *a);
            if c2 <= CHI2_2 {
                score += CHI2_2 - c2;
            }
            if c1 <= CHI2_2 {
                score += CHI2_2 - c1;
            }
            c1 <= CHI2_2 && c2 <= CHI2_2
        })
        .collect();
    (score, inliers)
}

/// Linear triangulation of one match with `P1 = [I|0]`, `P2 = [R|t]`.
fn triangulate_linear(a: [f64; 2], b: [f64; 2], pose: &Pose3) -> Option<Vector3<f64>> {
    let p2 = nalgebra::Matrix3x4::from_columns(&[
        pose.rotation.column(0).into_owned(),
        pose.rotation.column(1).into_owned(),
        pose.rotation.column(2).into_owned(),
        pose.translation_m,
    ]);
    let p1 = nalgebra::Matrix3x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    let mut m = nalgebra::Matrix4::zeros();
    m.set_row(0, &(a[0] * p1.row(2) - p1.row(0)));
    m.set_row(1, &(a[1] * p1.row(2) - p1.row(1)));
    m.set_row(2, &(b[0] * p2.row(2) - p2.row(0)));
    m.set_row(3, &(b[1] * p2.row(2) - p2.row(1)));
    let eig = SymmetricEigen::new(m.transpose() * m);
    let k = (0..4).min_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]))?;
    let x = eig.eigenvectors.column(k);
    (x[3].abs() > 1e-12).then(|| Vector3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}

struct Checked {
    good: usize,
    points: Vec<Option<Vector3<f64>>>,
    median_parallax_deg: f64,
}

/// ORB-SLAM's CheckRT: triangulates the inliers with a candidate motion and counts those in
/// front of both cameras, with a small reprojection error.
fn check_motion(
    pose: &Pose3,
    pairs: &[([f64; 2], [f64; 2])],
    inliers: &[bool],
    focal_px: f64,
    sigma_px: f64,
) -> Checked {
    let bound = 4.0 * sigma_px * sigma_px;
    let centre2 = -(pose.rotation.transpose() * pose.translation_m);
    let mut points = vec![None; pairs.len()];
    let mut parallax = Vec::new();
    let mut good = 0;
    for (i, (a, b)) in pairs.iter().enumerate() {
        if !inliers[i] {
            continue;
        }
        let Some(p1) = triangulate_linear(*a, *b, pose) else {
            continue;
        };
        if !p1.iter().all(|x| x.is_finite()) {
            continue;
        }
        let (n1, n2) = (p1.normalize(), (p1 - centre2).normalize());
        let cos = n1.dot(&n2);
        let p2 = pose.transform_point(p1);
        if p1.z <= 0.0 || p2.z <= 0.0 {
            continue;
        }
        let e1 =
            ((p1.x / p1.z - a[0]).powi(2) + (p1.y / p1.z - a[1]).powi(2)) * focal_px * focal_px;
        let e2 =
            ((p2.x / p2.z - b[0]).powi(2) + (p2.y / p2.z - b[1]).powi(2)) * focal_px * focal_px;
        if e1 > bound || e2 > bound {
            continue;
        }
        parallax.push(cos.clamp(-1.0, 1.0).acos().to_degrees());
        good += 1;
        points[i] = Some(p1);
    }
    Checked {
        good,
        points,
        median_parallax_deg: crate::median(&mut parallax).unwrap_or(0.0),
    }
}

/// The four motions of an essential matrix.
fn motions_of_essential(e: &Matrix3<f64>) -> Vec<Pose3> {
    let svd = e.svd(true, true);
    let (Some(mut u), Some(mut vt)) = (svd.u, svd.v_t) else {
        return Vec::new();
    };
    // Order the singular values descending, so the last column of U is the translation.
    let s = svd.singular_values;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    let (u0, v0) = (u, vt);
    for (k, &o) in order.iter().enumerate() {
        u.set_column(k, &u0.column(o));
        vt.set_row(k, &v0.row(o));
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let fix = |r: Matrix3<f64>| if r.determinant() < 0.0 { -r } else { r };
    let (r1, r2) = (fix(u * w * vt), fix(u * w.transpose() * vt));
    let t = u.column(2).normalize();
    [(r1, t), (r1, -t), (r2, t), (r2, -t)]
        .into_iter()
        .map(|(rotation, translation_m)| Pose3 {
            rotation,
            translation_m,
        })
        .collect()
}

/// The eight motions of a homography (Faugeras' decomposition, as ORB-SLAM writes it).
fn motions_of_homography(h: &Matrix3<f64>) -> Vec<Pose3> {
    let svd = h.svd(true, true);
    let (Some(u0), Some(vt0)) = (svd.u, svd.v_t) else {
        return Vec::new();
    };
    let s = svd.singular_values;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    let (mut u, mut vt) = (u0, vt0);
    for (k, &o) in order.iter().enumerate() {
        u.set_column(k, &u0.column(o));
        vt.set_row(k, &vt0.row(o));
    }
    let (d1, d2, d3) = (s[order[0]], s[order[1]], s[order[2]]);
    if d1 / d2 < 1.00001 || d2 / d3 < 1.00001 {
        return Vec::new();
    }
    let sign = u.determinant() * vt.determinant();
    let aux1 = ((d1 * d1 - d2 * d2) / (d1 * d1 - d3 * d3)).sqrt();
    let aux3 = ((d2 * d2 - d3 * d3) / (d1 * d1 - d3 * d3)).sqrt();
    let x1 = [aux1, aux1, -aux1, -aux1];
    let x3 = [aux3, -aux3, aux3, -aux3];
    let mut out = Vec::with_capacity(8);
    // d' = d2
    let s_theta = ((d1 * d1 - d2 * d2) * (d2 * d2 - d3 * d3)).sqrt() / ((d1 + d3) * d2);
    let c_theta = (d2 * d2 + d1 * d3) / ((d1 + d3) * d2);
    let st = [s_theta, -s_theta, -s_theta, s_theta];
    for i in 0..4 {
        let rp = Matrix3::new(c_theta, 0.0, -st[i], 0.0, 1.0, 0.0, st[i], 0.0, c_theta);
        let rotation = sign * u * rp * vt;
        let t = u * (Vector3::new(x1[i], 0.0, -x3[i]) * (d1 - d3));
        out.push(Pose3 {
            rotation,
            translation_m: t.normalize(),
        });
    }
    // d' = -d2
    let s_phi = ((d1 * d1 - d2 * d2) * (d2 * d2 - d3 * d3)).sqrt() / ((d1 - d3) * d2);
    let c_phi = (d1 * d3 - d2 * d2) / ((d1 - d3) * d2);
    let sp = [s_phi, -s_phi, -s_phi, s_phi];
    for i in 0..4 {
        let rp = Matrix3::new(c_phi, 0.0, sp[i], 0.0, -1.0, 0.0, sp[i], 0.0, -c_phi);
        let rotation = sign * u * rp * vt;
        let t = u * (Vector3::new(x1[i], 0.0, x3[i]) * (d1 + d3));
        out.push(Pose3 {
            rotation,
            translation_m: t.normalize(),
        });
    }
    out.retain(|p| p.rotation.iter().all(|x| x.is_finite()) && p.translation_m.norm() > 0.5);
    out
}

/// Fits both models to `pairs` (first view, second view; normalized) and reconstructs the
/// motion and points from the one chosen.
pub fn initialize(
    pairs: &[([f64; 2], [f64; 2])],
    focal_px: f64,
    options: &TwoViewOptions,
) -> Result<TwoView, TwoViewRefusal> {
    if pairs.len() < options.min_triangulated.max(8) {
        return Err(TwoViewRefusal::TooFewMatches(pairs.len()));
    }
    let mut rng = SplitMix(0x5EED);
    let n = pairs.len();
    let (mut best_h, mut best_e) = ((0.0, Vec::new(), None), (0.0, Vec::new(), None));
    for _ in 0..ITERATIONS {
        // Eight distinct matches.
        let mut idx = [usize::MAX; 8];
        let mut k = 0;
        while k < 8 {
            let i = rng.below(n);
            if !idx[..k].contains(&i) {
                idx[k] = i;
                k += 1;
            }
        }
        let sample: [([f64; 2], [f64; 2]); 8] = idx.map(|i| pairs[i]);
        if let Some(e) = essential_of(&sample) {
            let (score, inl) = score_essential(&e, pairs, focal_px, options.sigma_px);
            if score > best_e.0 {
                best_e = (score, inl, Some(e));
            }
        }
        if let Some(h) = homography_of(&sample[..4]) {
            let (score, inl) = score_homography(&h, pairs, focal_px, options.sigma_px);
            if score > best_h.0 {
                best_h = (score, inl, Some(h));
            }
        }
    }
    // The best sample's model, fitted again to all its inliers until they no longer grow: eight
    // matches over a floor and a far wall leave the rotation poorly fixed.
    for _ in 0..REFITS {
        if best_e.2.is_none() {
            break;
        }
        let inl: Vec<([f64; 2], [f64; 2])> = pairs
            .iter()
            .zip(&best_e.1)
            .filter(|(_, i)| **i)
            .map(|(p, _)| *p)
            .collect();
        let Some(e) = essential_of(&inl) else { break };
        let (score, inl) = score_essential(&e, pairs, focal_px, options.sigma_px);
        if score <= best_e.0 {
            break;
        }
        best_e = (score, inl, Some(e));
    }
    let share = if best_h.0 + best_e.0 > 0.0 {
        best_h.0 / (best_h.0 + best_e.0)
    } else {
        0.0
    };
    let (model, inliers, motions, unique) = if share > HOMOGRAPHY_SHARE {
        let motions = best_h
            .2
            .map(|h| motions_of_homography(&h))
            .unwrap_or_default();
        (
            TwoViewModel::Homography,
            best_h.1,
            motions,
            HOMOGRAPHY_UNIQUE,
        )
    } else {
        let motions = best_e
            .2
            .map(|e| motions_of_essential(&e))
            .unwrap_or_default();
        (TwoViewModel::Essential, best_e.1, motions, ESSENTIAL_UNIQUE)
    };
    let n_inliers = inliers.iter().filter(|i| **i).count();
    if (n_inliers as f64) < MIN_INLIER_SHARE * n as f64 {
        return Err(TwoViewRefusal::FewInliers {
            model,
            inliers: n_inliers,
        });
    }
    let mut checked: Vec<(Pose3, Checked)> = motions
        .into_iter()
        .map(|m| {
            let c = check_motion(&m, pairs, &inliers, focal_px, options.sigma_px);
            (m, c)
        })
        .collect();
    checked.sort_by_key(|c| std::cmp::Reverse(c.1.good));
    let Some((pose, best)) = checked.first() else {
        return Err(TwoViewRefusal::FewGood { model, good: 0 });
    };
    let min_good = options
        .min_triangulated
        .max((GOOD_SHARE * n_inliers as f64) as usize);
    if best.good < min_good {
        return Err(TwoViewRefusal::FewGood {
            model,
            good: best.good,
        });
    }
    if checked
        .get(1)
        .is_some_and(|s| s.1.good as f64 > unique * best.good as f64)
    {
        return Err(TwoViewRefusal::Ambiguous(model));
    }
    if best.median_parallax_deg < options.min_parallax_deg {
        return Err(TwoViewRefusal::Parallax {
            model,
            median_deg: best.median_parallax_deg,
        });
    }
    Ok(TwoView {
        model,
        second_from_first: *pose,
        points_first: best.points.clone(),
        median_parallax_deg: best.median_parallax_deg,
        homography_share: share,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn project(p: &Vector3<f64>) -> [f64; 2] {
        [p.x / p.z, p.y / p.z]
    }

    /// Points in a box 2-6 m ahead (or on a wall 3 m ahead), seen from two poses.
    fn views(planar: bool, second_from_first: &Pose3, noise_px: f64) -> Vec<([f64; 2], [f64; 2])> {
        let mut rng = SplitMix(7);
        let mut u = || rng.below(1_000_000) as f64 / 1e6;
        (0..400)
            .filter_map(|_| {
                let z = if planar { 3.0 } else { 2.0 + 4.0 * u() };
                let p = Vector3::new((u() - 0.5) * z, (u() - 0.5) * 0.75 * z, z);
                let q = second_from_first.transform_point(p);
                if q.z <= 0.1 {
                    return None;
                }
                let mut a = project(&p);
                let mut b = project(&q);
                let f = 900.0;
                a[0] += (u() - 0.5) * 2.0 * noise_px / f;
                a[1] += (u() - 0.5) * 2.0 * noise_px / f;
                b[0] += (u() - 0.5) * 2.0 * noise_px / f;
                b[1] += (u() - 0.5) * 2.0 * noise_px / f;
                Some((a, b))
            })
            .collect()
    }

    fn motion(tx: f64, tz: f64, yaw_deg: f64) -> Pose3 {
        moved(Vector3::new(tx, 0.0, tz), yaw_deg, 0.0)
    }

    /// `T_second_first` for a camera that moved by `c` in the first's frame, turned by yaw
    /// (about its y) and pitch (about its x).
    fn moved(c: Vector3<f64>, yaw_deg: f64, pitch_deg: f64) -> Pose3 {
        let world_from_second = Pose3 {
            rotation: *(nalgebra::Rotation3::from_axis_angle(
                &Vector3::y_axis(),
                yaw_deg.to_radians(),
            ) * nalgebra::Rotation3::from_axis_angle(
                &Vector3::x_axis(),
                pitch_deg.to_radians(),
            ))
            .matrix(),
            translation_m: c,
        };
        world_from_second.inverse()
    }

    fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        a.normalize()
            .dot(&b.normalize())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }

    #[test]
    fn a_general_scene_is_explained_by_the_essential_matrix() {
        let m = motion(0.3, 0.2, 5.0);
        let pairs = views(false, &m, 0.5);
        let r = initialize(&pairs, 900.0, &TwoViewOptions::default()).expect("initialised");
        assert_eq!(r.model, TwoViewModel::Essential);
        assert!(angle_deg(&r.second_from_first.translation_m, &m.translation_m) < 2.0);
        let rel = r.second_from_first.rotation * m.rotation.transpose();
        assert!(geometry::rigid::rotation_angle_rad(&rel).to_degrees() < 0.5);
        let placed = r.points_first.iter().filter(|p| p.is_some()).count();
        assert!(placed > 300, "{placed}");
    }

    #[test]
    fn a_rise_is_told_from_a_pitch() {
        for (c, pitch) in [
            (Vector3::new(0.0, -0.3, 0.05), 0.0),
            (Vector3::new(0.02, -0.25, 0.0), 2.0),
        ] {
            let m = moved(c, 1.0, pitch);
            let pairs = views(false, &m, 0.7);
            let r = initialize(&pairs, 900.0, &TwoViewOptions::default()).expect("initialised");
            let centre =
                -(r.second_from_first.rotation.transpose() * r.second_from_first.translation_m);
            assert!(angle_deg(&centre, &c) < 3.0, "{centre:?} vs {c:?}");
        }
    }

    #[test]
    fn a_wall_is_explained_by_the_homography() {
        let m = motion(0.4, 0.0, 3.0);
        let pairs = views(true, &m, 0.5);
        let r = initialize(&pairs, 900.0, &TwoViewOptions::default()).expect("initialised");
        assert_eq!(r.model, TwoViewModel::Homography);
        assert!(angle_deg(&r.second_from_first.translation_m, &m.translation_m) < 3.0);
        let rel = r.second_from_first.rotation * m.rotation.transpose();
        assert!(geometry::rigid::rotation_angle_rad(&rel).to_degrees() < 0.5);
    }

    #[test]
    fn a_hover_or_a_turn_on_the_spot_is_refused() {
        for m in [motion(0.02, 0.0, 0.0), motion(0.0, 0.0, 8.0)] {
            let pairs = views(false, &m, 0.5);
            match initialize(&pairs, 900.0, &TwoViewOptions::default()) {
                Err(TwoViewRefusal::Parallax { .. })
                | Err(TwoViewRefusal::Ambiguous(_))
                | Err(TwoViewRefusal::FewGood { .. }) => {}
                other => panic!("{other:?}"),
            }
        }
    }
}
