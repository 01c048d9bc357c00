//! Safety checks over the whole swarm: a geofence box and a minimum separation.

use geometry::Vec3;
use serde::Deserialize;

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geofence {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
}

impl Geofence {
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
    /// Two drones closer than the minimum separation: both hover.
    TooClose { a: usize, b: usize, distance_m: f64 },
    /// A drone outside the geofence: it is sent back to the nearest point inside.
    OutsideFence { drone: usize, position_m: Vec3 },
}

/// Checks every pair and every drone. `positions[i]` is `None` where drone i has no pose.
pub fn check(
    positions: &[Option<Vec3>],
    min_separation_m: f64,
    fence: Option<&Geofence>,
) -> Vec<SafetyEvent> {
    let mut events = Vec::new();
    for (a, pa) in positions.iter().enumerate() {
        let Some(pa) = pa else { continue };
        if let Some(f) = fence {
            if !f.contains(*pa) {
                events.push(SafetyEvent::OutsideFence {
                    drone: a,
                    position_m: *pa,
                });
            }
        }
        for (b, pb) in positions.iter().enumerate().skip(a + 1) {
            let Some(pb) = pb else { continue };
            let distance_m = (*pa - *pb).norm();
            if distance_m < min_separation_m {
                events.push(SafetyEvent::TooClose { a, b, distance_m });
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
        let pos = [
            Some(Vec3::ZERO),
            Some(Vec3::new(0.3, 0.0, 0.0)),
            None,
            Some(Vec3::new(0.0, 0.0, 2.5)),
        ];
        let ev = check(&pos, 0.5, Some(&fence));
        assert_eq!(ev.len(), 2, "{ev:?}");
        assert!(matches!(ev[0], SafetyEvent::TooClose { a: 0, b: 1, .. }));
        assert!(matches!(ev[1], SafetyEvent::OutsideFence { drone: 3, .. }));
        assert_eq!(
            fence.clamp(Vec3::new(0.0, 0.0, 2.5)),
            Vec3::new(0.0, 0.0, 2.0)
        );
    }
}
