//! Manoeuvres as functions of time: straight lines and arcs with trapezoidal speed profiles,
//! turns, flips. The drone model samples them; they know nothing of the protocol.

use geometry::{wrap_rad, Pose, Vec3};
use std::ops::{Add, Sub};

/// Distance covered under a trapezoidal speed profile (accelerate, cruise, brake).
#[derive(Debug, Clone, Copy)]
pub struct Profile {
    distance: f64,
    v_max: f64,
    accel: f64,
    t_accel: f64,
    duration_s: f64,
}

impl Profile {
    /// A profile over `distance` (its sign ignored) peaking at `v_max` with acceleration
    /// `accel`; units are the caller's (m or rad, per s).
    pub fn new(distance: f64, v_max: f64, accel: f64) -> Profile {
        let distance = distance.abs();
        let (v_max, t_accel, duration_s) = if distance <= v_max * v_max / accel {
            // Never reaches v_max: a triangle.
            let t = (distance / accel).sqrt();
            (accel * t, t, 2.0 * t)
        } else {
            (v_max, v_max / accel, distance / v_max + v_max / accel)
        };
        Profile {
            distance,
            v_max,
            accel,
            t_accel,
            duration_s,
        }
    }

    /// Time the profile takes, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Distance covered after `t` seconds.
    pub fn at(&self, t: f64) -> f64 {
        let t = t.clamp(0.0, self.duration_s);
        let t_brake = self.duration_s - self.t_accel;
        if t < self.t_accel {
            0.5 * self.accel * t * t
        } else if t < t_brake {
            0.5 * self.accel * self.t_accel * self.t_accel + self.v_max * (t - self.t_accel)
        } else {
            let r = self.duration_s - t;
            self.distance - 0.5 * self.accel * r * r
        }
    }
}

/// The path of one manoeuvre in world coordinates.
#[derive(Debug, Clone, Copy)]
pub enum Path {
    /// Straight line.
    Line {
        /// Start.
        from: Vec3,
        /// End.
        to: Vec3,
    },
    /// Circular arc starting at `center + u * r`, sweeping `angle` radians towards `v`.
    Arc {
        /// Centre of the circle.
        center: Vec3,
        /// Unit vector from the centre to the start.
        u: Vec3,
        /// Unit vector in the arc's plane, perpendicular to `u`, in the sweep's direction.
        v: Vec3,
        /// Radius, m.
        radius: f64,
        /// Angle swept, rad.
        angle: f64,
    },
    /// Turn on the spot by `delta_rad` (counter-clockwise positive).
    Turn {
        /// Where it turns.
        at: Vec3,
        /// Heading at the start, rad.
        from_yaw: f64,
        /// How far it turns, rad.
        delta_rad: f64,
    },
    /// A flip: back where it started, with a small hop.
    Flip {
        /// Where it flips.
        at: Vec3,
    },
}

/// One manoeuvre: a path, how fast it is covered, and the waits around it.
#[derive(Debug, Clone, Copy)]
pub struct Maneuver {
    /// Where it goes.
    pub path: Path,
    /// How the distance along the path (m, or rad for a turn) grows with time.
    pub profile: Profile,
    /// Yaw held during translations.
    pub yaw_rad: f64,
    /// Seconds of hovering after the path ends before the drone answers.
    pub settle_s: f64,
    /// Seconds before the path starts (motor spin-up at take-off).
    pub lead_s: f64,
}

impl Maneuver {
    /// Lead, path and settle together, s.
    pub fn total_s(&self) -> f64 {
        self.lead_s + self.profile.duration_s() + self.settle_s
    }

    /// The pose `t` seconds after the manoeuvre started.
    pub fn pose_at(&self, t: f64) -> Pose {
        let s = self.profile.at(t - self.lead_s);
        let p = |v: Vec3| Pose {
            position_m: v,
            yaw_rad: self.yaw_rad,
        };
        match self.path {
            Path::Line { from, to } => {
                let d = to.sub(from);
                let len = d.norm();
                if len < 1e-9 {
                    p(from)
                } else {
                    p(from.add(d.scale(s / len)))
                }
            }
            Path::Arc {
                center,
                u,
                v,
                radius,
                ..
            } => {
                let a = s / radius;
                p(center
                    .add(u.scale(radius * a.cos()))
                    .add(v.scale(radius * a.sin())))
            }
            Path::Turn {
                at,
                from_yaw,
                delta_rad,
            } => Pose {
                position_m: at,
                yaw_rad: wrap_rad(from_yaw + delta_rad.signum() * s),
            },
            Path::Flip { at } => {
                let frac = s / self.profile.distance.max(1e-9);
                p(at.add(Vec3::new(
                    0.0,
                    0.0,
                    0.3 * (std::f64::consts::PI * frac).sin(),
                )))
            }
        }
    }
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    Vec3::new(
        a.y * b.z - a.z * b.y,
        a.z * b.x - a.x * b.z,
        a.x * b.y - a.y * b.x,
    )
}

/// The arc from `p0` through `p1` to `p2` (world coordinates), or `None` if they are collinear.
pub fn arc_through(p0: Vec3, p1: Vec3, p2: Vec3) -> Option<(Path, f64)> {
    let a = p1.sub(p0);
    let b = p2.sub(p0);
    let axb = cross(a, b);
    let denom = 2.0 * axb.dot(axb);
    if denom < 1e-12 {
        return None;
    }
    // Circumcentre of the triangle p0 p1 p2.
    let offset = cross(axb, a)
        .scale(b.dot(b))
        .add(cross(b, axb).scale(a.dot(a)))
        .scale(1.0 / denom);
    let center = p0.add(offset);
    let radius = offset.norm();
    let u = p0.sub(center).scale(1.0 / radius);
    let n = axb.scale(1.0 / axb.norm());
    let v = cross(n, u);
    let angle_of = |q: Vec3| {
        let w = q.sub(center);
        let ang = w.dot(v).atan2(w.dot(u));
        if ang < 0.0 {
            ang + 2.0 * std::f64::consts::PI
        } else {
            ang
        }
    };
    let angle = angle_of(p2);
    debug_assert!(angle_of(p1) <= angle + 1e-9);
    Some((
        Path::Arc {
            center,
            u,
            v,
            radius,
            angle,
        },
        radius * angle,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_covers_the_distance() {
        let p = Profile::new(0.5, 0.3, 0.5);
        assert!((p.at(p.duration_s()) - 0.5).abs() < 1e-12);
        assert!((p.duration_s() - (0.5 / 0.3 + 0.3 / 0.5)).abs() < 1e-12);
        let tri = Profile::new(0.01, 1.0, 1.0);
        assert!((tri.at(tri.duration_s()) - 0.01).abs() < 1e-12);
        // Monotone.
        let mut last = 0.0;
        for k in 0..=100 {
            let s = p.at(p.duration_s() * k as f64 / 100.0);
            assert!(s >= last - 1e-12);
            last = s;
        }
    }

    #[test]
    fn arc_passes_through_its_three_points() {
        let p0 = Vec3::new(0.0, 0.0, 1.0);
        let p1 = Vec3::new(1.0, 1.0, 1.0);
        let p2 = Vec3::new(2.0, 0.0, 1.0);
        let (path, len) = arc_through(p0, p1, p2).unwrap();
        assert!((len - std::f64::consts::PI).abs() < 1e-9);
        let m = Maneuver {
            path,
            profile: Profile::new(len, 0.3, 0.5),
            yaw_rad: 0.0,
            settle_s: 0.0,
            lead_s: 0.0,
        };
        let end = m.pose_at(m.total_s()).position_m;
        assert!(end.sub(p2).norm() < 1e-9);
        let mid = m.pose_at(m.total_s() / 2.0).position_m;
        assert!(mid.sub(p1).norm() < 1e-9);
        assert!(arc_through(p0, Vec3::new(1.0, 0.0, 1.0), p2).is_none());
    }
}
