//! Rigid 3D transforms `T_a_b` (maps points in frame b into frame a), the one 6-DoF pose type
//! that maps, localization and evaluation share.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// A rigid pose `T_a_b`: rotation and translation (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose3 {
    /// Rotation taking frame b's axes into frame a's.
    pub rotation: Matrix3<f64>,
    /// Origin of frame b expressed in frame a (metres).
    pub translation_m: Vector3<f64>,
}

impl Pose3 {
    /// The identity transform (frames a and b coincide).
    pub fn identity() -> Pose3 {
        Pose3 {
            rotation: Matrix3::identity(),
            translation_m: Vector3::zeros(),
        }
    }

    /// From a quaternion in any scale (normalised here); `None` for a zero or non-finite one.
    pub fn from_quaternion(
        translation_m: Vector3<f64>,
        w: f64,
        x: f64,
        y: f64,
        z: f64,
    ) -> Option<Pose3> {
        let q = Quaternion::new(w, x, y, z);
        if q.norm().is_nan() || q.norm() <= 1e-12 || !translation_m.iter().all(|v| v.is_finite()) {
            return None;
        }
        let rotation = UnitQuaternion::from_quaternion(q)
            .to_rotation_matrix()
            .into_inner();
        Some(Pose3 {
            rotation,
            translation_m,
        })
    }

    /// From a row-major 4x4 (or 3x4) matrix, as EuRoC's `T_BS` lists it.
    pub fn from_row_major(m: &[f64]) -> Option<Pose3> {
        if m.len() < 12 || !m.iter().all(|v| v.is_finite()) {
            return None;
        }
        let rotation = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
        Some(Pose3 {
            rotation,
            translation_m: Vector3::new(m[3], m[7], m[11]),
        })
    }

    /// The rotation as a unit quaternion `(w, x, y, z)`.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        let q = UnitQuaternion::from_matrix(&self.rotation);
        [q.w, q.i, q.j, q.k]
    }

    /// The inverse transform: `T_b_a` from `T_a_b`.
    #[inline]
    pub fn inverse(&self) -> Pose3 {
        let rt = self.rotation.transpose();
        Pose3 {
            rotation: rt,
            translation_m: -(rt * self.translation_m),
        }
    }

    /// `self * other`: `T_a_b * T_b_c = T_a_c`.
    #[inline]
    pub fn compose(&self, other: &Pose3) -> Pose3 {
        Pose3 {
            rotation: self.rotation * other.rotation,
            translation_m: self.rotation * other.translation_m + self.translation_m,
        }
    }

    /// A point given in frame b, expressed in frame a.
    #[inline]
    pub fn transform_point(&self, p: Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation_m
    }

    /// Frobenius norm of `self - I` as a 4x4 matrix.
    pub fn distance_from_identity(&self) -> f64 {
        ((self.rotation - Matrix3::identity()).norm_squared() + self.translation_m.norm_squared())
            .sqrt()
    }

    /// Interpolates between two poses (linear in translation, slerp in rotation), `s` in [0, 1].
    pub fn interpolate(&self, other: &Pose3, s: f64) -> Pose3 {
        let qa = UnitQuaternion::from_matrix(&self.rotation);
        let qb = UnitQuaternion::from_matrix(&other.rotation);
        let q = qa.try_slerp(&qb, s, 1e-9).unwrap_or(qa);
        Pose3 {
            rotation: q.to_rotation_matrix().into_inner(),
            translation_m: self.translation_m * (1.0 - s) + other.translation_m * s,
        }
    }
}

/// Rotation angle of a rotation matrix, radians in [0, pi].
pub fn rotation_angle_rad(r: &Matrix3<f64>) -> f64 {
    let s = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    )
    .norm()
        / 2.0;
    let c = (r.trace() - 1.0) / 2.0;
    s.atan2(c)
}

/// The point two rays `centre + s * direction` (s > 0; directions need not be unit) meet at:
/// the midpoint of their closest points. None when they are parallel or it lies behind either
/// centre. It is the triangulation of every two-view match (a stereo pair, two keyframes):
/// exact without noise, and its error along the rays is what the reprojection checks after it
/// bound.
#[inline]
pub fn ray_midpoint(
    centre1: Vector3<f64>,
    direction1: Vector3<f64>,
    centre2: Vector3<f64>,
    direction2: Vector3<f64>,
) -> Option<Vector3<f64>> {
    let d = centre2 - centre1;
    let (a, b, c) = (
        direction1.dot(&direction1),
        direction1.dot(&direction2),
        direction2.dot(&direction2),
    );
    let (e, f) = (direction1.dot(&d), direction2.dot(&d));
    let denom = a * c - b * b;
    if denom.abs() <= 1e-12 * a * c {
        return None;
    }
    let (s1, s2) = ((e * c - b * f) / denom, (b * e - a * f) / denom);
    (s1 > 0.0 && s2 > 0.0).then(|| (centre1 + direction1 * s1 + centre2 + direction2 * s2) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_meet_where_they_were_cast_from() {
        let p = Vector3::new(0.4, -0.3, 3.0);
        let (c1, c2) = (Vector3::zeros(), Vector3::new(0.11, 0.01, -0.02));
        let x = ray_midpoint(c1, (p - c1) * 0.5, c2, (p - c2) * 2.0).unwrap();
        assert!((x - p).norm() < 1e-12, "{x}");
        // Behind the second centre, and parallel rays: no point.
        assert!(ray_midpoint(c1, p - c1, c2, c2 - p).is_none());
        assert!(ray_midpoint(c1, p, c2, p * 3.0).is_none());
        // Skew rays: halfway between their closest points.
        let x = ray_midpoint(
            Vector3::zeros(),
            Vector3::z(),
            Vector3::new(1.0, 0.0, 2.0),
            Vector3::new(1.0, 0.0, 0.0),
        );
        assert!(
            x.is_none(),
            "the closest point lies behind the second ray's centre"
        );
        let x = ray_midpoint(
            Vector3::new(0.0, -0.1, 0.0),
            Vector3::z(),
            Vector3::new(1.0, 0.1, 2.0),
            Vector3::new(-1.0, 0.0, 0.0),
        )
        .unwrap();
        assert!((x - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-12, "{x}");
    }

    #[test]
    fn inverse_compose_and_interpolate() {
        let a = Pose3::from_quaternion(Vector3::new(1.0, 2.0, 3.0), 0.9, 0.1, -0.3, 0.2).unwrap();
        let i = a.compose(&a.inverse());
        assert!(i.distance_from_identity() < 1e-12);
        let half = Pose3::identity().interpolate(&a, 0.5);
        assert!(
            (rotation_angle_rad(&half.rotation) * 2.0 - rotation_angle_rad(&a.rotation)).abs()
                < 1e-9
        );
        assert!((half.translation_m - Vector3::new(0.5, 1.0, 1.5)).norm() < 1e-12);
        assert!(Pose3::from_quaternion(Vector3::zeros(), 0.0, 0.0, 0.0, 0.0).is_none());
    }
}
