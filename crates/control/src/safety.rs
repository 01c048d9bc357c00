//! Safety checks over the whole swarm: a geofence box and a minimum separation that looks
//! ahead by the drone's stopping time.

use geometry::Vec3;
use serde::Deserialize;

/// An axis-aligned box in the world frame that drones must stay inside.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geofence {
    /// Lowest x, y, z allowed, m.
    pub min_m: [f64; 3],
    /// Highest x, y, z allowed, m.
    pub max_m: [f64; 3],
}

impl Geofence {
    /// Whether `p` (world frame) is inside the box, faces included.
    pub fn contains(&self, p: Vec3) -> bool {
        let v = [p.x, p.y, p.z];
        (0..3).all(|i| v[i] >= self.min_m[i] && v[i] <= self.max_m[i])
    }

    /// The nearest point inside the box.
    pub fn clamp(&self, p: Vec3) -> Vec3 {
        Vec3::new(
            p.x.clamp(self.min_m[0], self.max_m[0]),
            p.y.clamp(self.min_m[1], self.max_m[1]),
            p.z.clamp(self.min_m[2], self.max_m[2]),
        )
    }
}

/// Swarm safety settings (the config file's `[safety]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Two drones closer than this both hover.
    pub min_separation_m: f64,
    /// A box no drone may leave.
    pub geofence: Option<Geofence>,
    /// Below this battery a drone lands.
    pub low_battery_pct: i32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            min_separation_m: 0.4,
            geofence: None,
            low_battery_pct: 10,
        }
    }
}

/// Something the swarm must react to.
#[derive(Debug, Clone, PartialEq)]
pub enum SafetyEvent {
    /// Two drones that are, or will be before they can stop, closer than the minimum
    /// separation: both hover. `distance_m` now, `closest_m` on their present courses.
    TooClose {
        /// Index of the first drone in the checked list.
        a: usize,
        /// Index of the second drone (always greater than `a`).
        b: usize,
        /// Their distance now, m.
        distance_m: f64,
        /// The closest they come within the horizon, m.
        closest_m: f64,
    },
    /// A drone outside the geofence: it is sent back to the nearest point inside.
    OutsideFence {
        /// Index of the drone in the checked list.
        drone: usize,
        /// Where it is, world frame, m.
        position_m: Vec3,
    },
}

/// Where a drone is and how it moves (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Position, m.
    pub position_m: Vec3,
    /// Velocity, m/s.
    pub velocity_m_s: Vec3,
}

/// How long the drone keeps going after it is told to stop: its slowest horizontal axis's dead
/// time and time constant (a first-order lag has shed 63 % of its speed after one).
pub fn stopping_time_s(drone: &identify::Response) -> f64 {
    [drone.forward, drone.lateral]
        .iter()
        .map(|a| a.delay_s + a.tau_s)
        .fold(0.0, f64::max)
}

/// The closest two drones come within `horizon_s` if each keeps its velocity.
fn closest_approach_m(a: &Motion, b: &Motion, horizon_s: f64) -> f64 {
    let dp = a.position_m - b.position_m;
    let dv = a.velocity_m_s - b.velocity_m_s;
    let vv = dv.dot(dv);
    let t = if vv > 1e-12 {
        (-dp.dot(dv) / vv).clamp(0.0, horizon_s)
    } else {
        0.0
    };
    (dp + dv * t).norm()
}

/// Checks every pair and every drone. `motions[i]` is `None` where drone i has no pose. A pair
/// is too close if it is closer than `min_separation_m` now or will be within `horizon_s` on
/// its present course (a drone with a lag cannot stop where it stands).
pub fn check(
    motions: &[Option<Motion>],
    min_separation_m: f64,
    horizon_s: f64,
    fence: Option<&Geofence>,
) -> Vec<SafetyEvent> {
    let mut events = Vec::new();
    for (a, ma) in motions.iter().enumerate() {
        let Some(ma) = ma else { continue };
        if let Some(f) = fence {
            if !f.contains(ma.position_m) {
                events.push(SafetyEvent::OutsideFence {
                    drone: a,
                    position_m: ma.position_m,
                });
            }
        }
        for (b, mb) in motions.iter().enumerate().skip(a + 1) {
            let Some(mb) = mb else { continue };
            let distance_m = (ma.position_m - mb.position_m).norm();
            let closest_m = closest_approach_m(ma, mb, horizon_s);
            if closest_m < min_separation_m {
                events.push(SafetyEvent::TooClose {
                    a,
                    b,
                    distance_m,
                    closest_m,
                });
            }
        }
    }
    events
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_close_pairs_and_fence_breaches() {
        let fence = Geofence {
            min_m: [-1.0, -1.0, 0.0],
            max_m: [1.0, 1.0, 2.0],
        };
        let still = |position_m| {
            Some(Motion {
                position_m,
                velocity_m_s: Vec3::ZERO,
            })
        };
        let pos = [
            still(Vec3::ZERO),
            still(Vec3::new(0.3, 0.0, 0.0)),
            None,
            still(Vec3::new(0.0, 0.0, 2.5)),
        ];
        let ev = check(&pos, 0.5, 1.0, Some(&fence));
        assert_eq!(ev.len(), 2, "{ev:?}");
        assert!(matches!(ev[0], SafetyEvent::TooClose { a: 0, b: 1, .. }));
        assert!(matches!(ev[1], SafetyEvent::OutsideFence { drone: 3, .. }));
        assert_eq!(
            fence.clamp(Vec3::new(0.0, 0.0, 2.5)),
            Vec3::new(0.0, 0.0, 2.0)
        );
    }

    #[test]
    fn a_pair_closing_faster_than_it_can_stop_is_too_close_already() {
        let at = |x: f64, vx: f64| {
            Some(Motion {
                position_m: Vec3::new(x, 0.0, 1.0),
                velocity_m_s: Vec3::new(vx, 0.0, 0.0),
            })
        };
        // 1 m apart, one closing at 0.5 m/s: in 1.2 s it is 0.4 m away.
        let ev = check(&[at(0.0, 0.5), at(1.0, 0.0)], 0.45, 1.2, None);
        match ev.as_slice() {
            [SafetyEvent::TooClose {
                distance_m,
                closest_m,
                ..
            }] => {
                assert!((distance_m - 1.0).abs() < 1e-9);
                assert!((closest_m - 0.4).abs() < 1e-9, "{closest_m}");
            }
            other => panic!("{other:?}"),
        }
        // Moving apart, or closing slowly enough, is fine.
        assert!(check(&[at(0.0, -0.5), at(1.0, 0.0)], 0.45, 1.2, None).is_empty());
        assert!(check(&[at(0.0, 0.1), at(1.0, 0.0)], 0.45, 1.2, None).is_empty());
        // The horizon ends the prediction: passing through each other later does not count.
        assert!(check(&[at(0.0, 0.5), at(3.0, 0.0)], 0.45, 1.2, None).is_empty());
        let t = stopping_time_s(&identify::Response::tello());
        assert!((1.2..1.6).contains(&t), "{t}");
    }
}
