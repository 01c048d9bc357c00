//! Poses, frames and the conventions every AirSwarm crate shares; the only place where a Tello
//! axis is turned into a world axis.
//!
//! It knows nothing of drivers, sockets or images.
//!
//! # Conventions
//! - **World frame W**: right-handed, z up, metres. Its origin and heading are the map's (in the
//!   simulator: the arena's).
//! - **Body frame B**: x forward, y left, z up (ROS FLU). `yaw_rad` is the rotation of B about
//!   W's z axis, counter-clockwise positive seen from above.
//! - **Tello axes**: `rc a b c d` has a = right (+) / left, b = forward (+), c = up (+),
//!   d = yaw clockwise (+). The state's `yaw` and `cw`/`ccw` are clockwise-positive degrees.
//!   So Tello "right" is -y in B, and Tello yaw is -yaw of B. [`tello_yaw_deg`] and
//!   [`BodyVelocity::from_tello_axes`] are the conversions. The state's `vgx vgy` are in the frame
//!   the drone had at yaw 0 (x forward, y right); [`tello_velocity_in_body`] turns them into
//!   the body's forward and right.

#![warn(missing_docs)]

pub mod mounting;
pub mod rigid;
pub mod stats;

use std::f64::consts::PI;

/// A position in metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec3 {
    /// x component (metres).
    pub x: f64,
    /// y component (metres).
    pub y: f64,
    /// z component (metres).
    pub z: f64,
}

impl Vec3 {
    /// The origin (the zero vector).
    pub const ZERO: Vec3 = Vec3 {
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };
    /// A vector from its components.
    pub fn new(x: f64, y: f64, z: f64) -> Vec3 {
        Vec3 { x, y, z }
    }
    /// Euclidean length.
    pub fn norm(self) -> f64 {
        (self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }
    /// Every component multiplied by `k`.
    pub fn scale(self, k: f64) -> Vec3 {
        Vec3::new(self.x * k, self.y * k, self.z * k)
    }
    /// Dot product with `o`.
    pub fn dot(self, o: Vec3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
}

impl std::ops::Add for Vec3 {
    type Output = Vec3;
    fn add(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl std::ops::Sub for Vec3 {
    type Output = Vec3;
    fn sub(self, o: Vec3) -> Vec3 {
        Vec3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl std::ops::Mul<f64> for Vec3 {
    type Output = Vec3;
    fn mul(self, k: f64) -> Vec3 {
        self.scale(k)
    }
}

/// A drone's pose in the world: position and heading (Tellos fly level, so roll and pitch are
/// left out). This is `T_world_body` restricted to yaw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position of the body origin in the world frame (metres).
    pub position_m: Vec3,
    /// Heading: rotation of the body about the world's z axis, counter-clockwise positive
    /// (radians, kept in (-pi, pi] by [`Pose::new`]).
    pub yaw_rad: f64,
}

impl Pose {
    /// A pose from a world position (metres) and a yaw (radians, wrapped into (-pi, pi]).
    pub fn new(x_m: f64, y_m: f64, z_m: f64, yaw_rad: f64) -> Pose {
        Pose {
            position_m: Vec3::new(x_m, y_m, z_m),
            yaw_rad: wrap_rad(yaw_rad),
        }
    }

    /// A vector given in the body frame, expressed in the world frame.
    pub fn body_to_world(&self, v_body: Vec3) -> Vec3 {
        let (s, c) = self.yaw_rad.sin_cos();
        Vec3::new(
            c * v_body.x - s * v_body.y,
            s * v_body.x + c * v_body.y,
            v_body.z,
        )
    }

    /// A world-frame vector expressed in the body frame.
    pub fn world_to_body(&self, v_world: Vec3) -> Vec3 {
        let (s, c) = self.yaw_rad.sin_cos();
        Vec3::new(
            c * v_world.x + s * v_world.y,
            -s * v_world.x + c * v_world.y,
            v_world.z,
        )
    }

    /// The yaw in degrees, counter-clockwise positive.
    pub fn yaw_deg(&self) -> f64 {
        self.yaw_rad.to_degrees()
    }
}

/// Distance from `p` to the nearest point of the polyline `path` (infinite for an empty path).
pub fn distance_to_polyline(p: Vec3, path: &[Vec3]) -> f64 {
    match path {
        [] => f64::INFINITY,
        [only] => (p - *only).norm(),
        _ => path
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                let len2 = d.x * d.x + d.y * d.y + d.z * d.z;
                let q = p - w[0];
                let t = if len2 < 1e-18 {
                    0.0
                } else {
                    ((q.x * d.x + q.y * d.y + q.z * d.z) / len2).clamp(0.0, 1.0)
                };
                (p - (w[0] + d * t)).norm()
            })
            .fold(f64::INFINITY, f64::min),
    }
}

/// Whether a view from above shows these paths as more than lines: some path spans at least a
/// fifth as much in y as in x or z. Letters flown upright in the x-z plane do not, and are shown
/// from the front instead; the report's plots and the dashboard both choose their view by this.
pub fn top_view_shows<'a, P>(paths: impl IntoIterator<Item = P>) -> bool
where
    P: IntoIterator<Item = &'a Vec3>,
{
    paths.into_iter().any(|path| {
        let (mut lo, mut hi) = (
            Vec3::new(f64::MAX, f64::MAX, f64::MAX),
            Vec3::new(f64::MIN, f64::MIN, f64::MIN),
        );
        for p in path {
            lo = Vec3::new(lo.x.min(p.x), lo.y.min(p.y), lo.z.min(p.z));
            hi = Vec3::new(hi.x.max(p.x), hi.y.max(p.y), hi.z.max(p.z));
        }
        let span = |a: f64, b: f64| (b - a).max(0.0);
        let y = span(lo.y, hi.y);
        y > 0.0 && y >= 0.2 * span(lo.x, hi.x).max(span(lo.z, hi.z))
    })
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_rad(a: f64) -> f64 {
    let mut r = a % (2.0 * PI);
    if r <= -PI {
        r += 2.0 * PI;
    } else if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// Wraps an angle into (-180, 180] degrees.
pub fn wrap_deg(a: f64) -> f64 {
    let mut r = a % 360.0;
    if r <= -180.0 {
        r += 360.0;
    } else if r > 180.0 {
        r -= 360.0;
    }
    r
}

/// The Tello's clockwise-positive heading for a body yaw (counter-clockwise positive), in
/// (-180, 180] degrees as the state string reports it.
pub fn tello_yaw_deg(yaw_rad: f64) -> f64 {
    wrap_deg(-yaw_rad.to_degrees())
}

/// The state's horizontal velocity (`vgx vgy`: the frame of yaw 0, x forward, y right) as
/// (forward, right) in the body at the state's clockwise `yaw_deg`.
pub fn tello_velocity_in_body(v_xy: [f64; 2], yaw_deg: f64) -> [f64; 2] {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    [v_xy[0] * c + v_xy[1] * s, -v_xy[0] * s + v_xy[1] * c]
}

/// The inverse of [`tello_velocity_in_body`]: (forward, right) in the body at the clockwise
/// `yaw_deg`, as the state's `vgx vgy`.
pub fn tello_velocity_from_body(forward_right: [f64; 2], yaw_deg: f64) -> [f64; 2] {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    let [f, r] = forward_right;
    [f * c - r * s, f * s + r * c]
}

/// A velocity in the body frame (x forward, y left, z up, m/s) and a yaw rate (deg/s,
/// counter-clockwise positive): what the controller commands and a drone answers with.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyVelocity {
    /// Linear velocity in the body frame (x forward, y left, z up; m/s).
    pub body_m_s: Vec3,
    /// Yaw rate (deg/s, counter-clockwise positive).
    pub yaw_rate_deg_s: f64,
}

impl BodyVelocity {
    /// No motion: hold position and heading.
    pub const HOVER: BodyVelocity = BodyVelocity {
        body_m_s: Vec3::ZERO,
        yaw_rate_deg_s: 0.0,
    };

    /// A velocity along the Tello's stick axes (right, forward, up, in the order of `rc a b c`)
    /// and a clockwise yaw rate (`rc d`).
    pub fn from_tello_axes(right_forward_up_m_s: [f64; 3], clockwise_deg_s: f64) -> Self {
        let [right, forward, up] = right_forward_up_m_s;
        BodyVelocity {
            body_m_s: Vec3::new(forward, -right, up),
            yaw_rate_deg_s: -clockwise_deg_s,
        }
    }

    /// The inverse of [`BodyVelocity::from_tello_axes`]: (right, forward, up) and clockwise deg/s.
    pub fn to_tello_axes(&self) -> ([f64; 3], f64) {
        let v = self.body_m_s;
        ([-v.y, v.x, v.z], -self.yaw_rate_deg_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_half_open_interval() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(720.0), 0.0);
        assert!((wrap_rad(-PI) - PI).abs() < 1e-12);
    }

    #[test]
    fn a_top_view_shows_paths_that_spread_in_y_only() {
        // An upright letter in the x-z plane, with a centimetre of wobble in y: lines from above.
        let upright = [
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.0, 0.01, 1.7),
            Vec3::new(0.6, 0.0, 1.0),
        ];
        assert!(!top_view_shows([&upright[..]]));
        assert!(!top_view_shows(std::iter::empty::<&[Vec3]>()));
        // A square flown at one height: a top view shows it, even beside an upright letter.
        let flat = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.5, 0.6, 1.0)];
        assert!(top_view_shows([&upright[..], &flat[..]]));
    }

    #[test]
    fn the_tello_state_velocity_turns_into_the_body_and_back() {
        // Yawed 90 degrees clockwise (facing the old right), moving along the old +y is forward.
        let [f, r] = tello_velocity_in_body([0.0, 1.0], 90.0);
        assert!((f - 1.0).abs() < 1e-12 && r.abs() < 1e-12);
        let v = tello_velocity_from_body([0.3, -0.7], 37.0);
        let [f, r] = tello_velocity_in_body(v, 37.0);
        assert!((f - 0.3).abs() < 1e-12 && (r + 0.7).abs() < 1e-12);
    }

    #[test]
    fn rotates_between_body_and_world() {
        let p = Pose::new(0.0, 0.0, 0.0, PI / 2.0);
        let w = p.body_to_world(Vec3::new(1.0, 0.0, 0.0));
        assert!((w.x).abs() < 1e-12 && (w.y - 1.0).abs() < 1e-12);
        let b = p.world_to_body(w);
        assert!((b.x - 1.0).abs() < 1e-12 && b.y.abs() < 1e-12);
    }

    #[test]
    fn tello_axes() {
        // rc: right is -y, yaw stick clockwise is negative yaw rate.
        let v = BodyVelocity::from_tello_axes([1.0, 0.5, -0.5], 30.0);
        assert_eq!(v.body_m_s, Vec3::new(0.5, -1.0, -0.5));
        assert_eq!(v.yaw_rate_deg_s, -30.0);
        assert_eq!(v.to_tello_axes(), ([1.0, 0.5, -0.5], 30.0));
        // Turning left (counter-clockwise) by 90 degrees reads as Tello yaw -90.
        assert!((tello_yaw_deg(PI / 2.0) + 90.0).abs() < 1e-9);
    }
}
