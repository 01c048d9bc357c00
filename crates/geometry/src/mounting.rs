//! Where a drone's camera sits on its body, and the body pose a camera pose means: the Tello's
//! camera looks straight ahead (body x forward, y left, z up; camera x right, y down, z
//! forward), fixed to the body.

use crate::rigid::Pose3;
use nalgebra::Matrix3;

/// The body (x forward, y left, z up) seen from the camera (x right, y down, z forward): the
/// Tello's camera looks straight ahead.
pub fn camera_from_body() -> Pose3 {
    let body_from_camera = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    Pose3 {
        rotation: body_from_camera.transpose(),
        translation_m: nalgebra::Vector3::zeros(),
    }
}

/// A camera pose `T_world_camera` as the flight's pose (position and yaw of the body).
pub fn body_pose(world_from_camera: &Pose3) -> crate::Pose {
    let b = world_from_camera.compose(&camera_from_body());
    let r = b.rotation;
    crate::Pose::new(
        b.translation_m.x,
        b.translation_m.y,
        b.translation_m.z,
        r[(1, 0)].atan2(r[(0, 0)]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_looking_along_world_y_is_a_body_yawed_90_degrees() {
        // Facing world +y: the camera's z (forward) is +y, its x (right) is +x, its y (down) -z.
        let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
        let p = body_pose(&Pose3 {
            rotation: r,
            translation_m: nalgebra::Vector3::new(1.0, 2.0, 1.5),
        });
        assert!((p.yaw_deg() - 90.0).abs() < 1e-9, "{}", p.yaw_deg());
        assert_eq!(
            (p.position_m.x, p.position_m.y, p.position_m.z),
            (1.0, 2.0, 1.5)
        );
    }
}
