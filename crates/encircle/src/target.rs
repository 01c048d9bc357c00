//! The non-cooperative target: a simulated drone that hovers, wanders, or evades.
//!
//! The evader sees the pursuers (it is adversarial) and now and then dashes at full speed for a
//! short time toward the widest gap between them, as long as the dash keeps it inside the room.

use control::safety::Geofence;
use faults::Rng;
use geometry::Vec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::str::FromStr;

/// How the target flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Behaviour {
    /// Holds where it first is, at its altitude.
    Hover,
    /// A random walk that turns away from the walls.
    Walk,
    /// Cruises (or holds) and dashes through the widest gap between the pursuers.
    Evader,
}

impl FromStr for Behaviour {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "hover" => Ok(Behaviour::Hover),
            "walk" => Ok(Behaviour::Walk),
            "evader" => Ok(Behaviour::Evader),
            other => Err(format!(
                "unknown target behaviour {other:?} (hover, walk, evader)"
            )),
        }
    }
}

/// The target's behaviour and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetConfig {
    /// Which behaviour.
    pub behaviour: Behaviour,
    /// The height it holds, m.
    pub altitude_m: f64,
    /// Typical speed of the random walk (standard deviation per axis).
    pub walk_speed_m_s: f64,
    /// How long the walk keeps a velocity (time constant).
    pub walk_turn_s: f64,
    /// The evader between dashes walks at this fraction of the walk speed.
    pub evader_cruise: f64,
    /// Horizontal speed of a dash.
    pub dash_speed_m_s: f64,
    /// How long a dash lasts, s.
    pub dash_s: f64,
    /// Seconds between the end of one dash and the next, uniform in this range.
    pub dash_every_s: [f64; 2],
    /// Earliest time of the first dash, s.
    pub first_dash_s: f64,
    /// No dash starts after this time (so the last one can be answered before the end).
    pub last_dash_s: f64,
    /// Distance from the walls that the target keeps.
    pub wall_margin_m: f64,
    /// Gain of its position hold (m/s per m): a target that holds its place comes back to it
    /// at this rate. Designed for the drone's response as the pursuers' gains are.
    pub k_hold: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        TargetConfig {
            behaviour: Behaviour::Evader,
            altitude_m: 1.2,
            walk_speed_m_s: 0.15,
            walk_turn_s: 4.0,
            evader_cruise: 0.0,
            dash_speed_m_s: 1.0,
            dash_s: 1.5,
            dash_every_s: [10.0, 14.0],
            first_dash_s: 20.0,
            last_dash_s: f64::INFINITY,
            wall_margin_m: 1.5,
            k_hold: 1.0,
        }
    }
}

/// One dash of the evader.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Dash {
    /// When it started, s.
    pub start_s: f64,
    /// When it ends, s.
    pub end_s: f64,
    /// Its direction, world frame, degrees counter-clockwise from +x.
    pub direction_deg: f64,
    /// The angular gap between pursuers it aimed through, seen from the target.
    pub gap_deg: f64,
}

/// Flies the target: turns its behaviour into a velocity each tick.
pub struct TargetPilot {
    cfg: TargetConfig,
    room: Geofence,
    rng: Rng,
    hold: Option<Vec3>,
    walk: (f64, f64),
    next_dash_s: f64,
    active: Option<Dash>,
    last_s: Option<f64>,
    /// Every dash so far.
    pub dashes: Vec<Dash>,
}

impl TargetPilot {
    /// A pilot for `cfg` inside `room`; `seed` drives its walk and dash timing.
    pub fn new(cfg: TargetConfig, room: Geofence, seed: u64) -> TargetPilot {
        let next_dash_s = cfg.first_dash_s;
        TargetPilot {
            cfg,
            room,
            rng: Rng::new(seed),
            hold: None,
            walk: (0.0, 0.0),
            next_dash_s,
            active: None,
            last_s: None,
            dashes: Vec::new(),
        }
    }

    /// True during a dash.
    pub fn dashing(&self) -> bool {
        self.active.is_some()
    }

    /// The world-frame velocity the target wants at `t_s`, from where it is and where it sees
    /// the pursuers.
    pub fn velocity(&mut self, t_s: f64, position_m: Vec3, pursuers_m: &[Vec3]) -> Vec3 {
        let dt = self.last_s.map_or(0.0, |l| (t_s - l).max(0.0));
        self.last_s = Some(t_s);
        let c = self.cfg.clone();
        let climb = (1.5 * (c.altitude_m - position_m.z)).clamp(-0.5, 0.5);
        if let Some(d) = self.active {
            if t_s < d.end_s {
                let a = d.direction_deg.to_radians();
                return Vec3::new(
                    c.dash_speed_m_s * a.cos(),
                    c.dash_speed_m_s * a.sin(),
                    climb,
                );
            }
            self.active = None;
            // It stays where the dash took it.
            self.hold = None;
            let [lo, hi] = c.dash_every_s;
            self.next_dash_s = t_s + lo + (hi - lo) * self.rng.unit();
            self.walk = (0.0, 0.0);
        }
        let walk_scale = match c.behaviour {
            Behaviour::Hover => 0.0,
            Behaviour::Walk => 1.0,
            Behaviour::Evader => c.evader_cruise,
        };
        if c.behaviour == Behaviour::Evader && t_s >= self.next_dash_s && t_s <= c.last_dash_s {
            if let Some((dir, gap)) = self.widest_gap(position_m, pursuers_m) {
                let d = Dash {
                    start_s: t_s,
                    end_s: t_s + c.dash_s,
                    direction_deg: dir.to_degrees(),
                    gap_deg: gap.to_degrees(),
                };
                self.active = Some(d);
                self.dashes.push(d);
                return Vec3::new(
                    c.dash_speed_m_s * dir.cos(),
                    c.dash_speed_m_s * dir.sin(),
                    climb,
                );
            }
            // Cornered: try again shortly.
            self.next_dash_s = t_s + 1.0;
        }
        if walk_scale == 0.0 {
            let hold =
                *self
                    .hold
                    .get_or_insert(Vec3::new(position_m.x, position_m.y, c.altitude_m));
            let v = (hold - position_m).scale(c.k_hold);
            let h = (v.x * v.x + v.y * v.y).sqrt();
            let k = if h > 0.5 { 0.5 / h } else { 1.0 };
            return Vec3::new(v.x * k, v.y * k, climb);
        }
        // Ornstein-Uhlenbeck velocity: a walk that keeps a heading for about walk_turn_s.
        let (tau, sigma) = (c.walk_turn_s.max(0.1), c.walk_speed_m_s * walk_scale);
        let kick = sigma * (2.0 * dt / tau).sqrt();
        self.walk.0 += -self.walk.0 * dt / tau + kick * self.rng.gaussian();
        self.walk.1 += -self.walk.1 * dt / tau + kick * self.rng.gaussian();
        // Within the margin of a wall the walk turns away from it.
        let m = c.wall_margin_m;
        let away = |w: &mut f64, p: f64, lo: f64, hi: f64| {
            if p < lo + m {
                *w = w.abs().max(0.5 * sigma);
            } else if p > hi - m {
                *w = -w.abs().max(0.5 * sigma);
            }
        };
        away(
            &mut self.walk.0,
            position_m.x,
            self.room.min_m[0],
            self.room.max_m[0],
        );
        away(
            &mut self.walk.1,
            position_m.y,
            self.room.min_m[1],
            self.room.max_m[1],
        );
        Vec3::new(self.walk.0, self.walk.1, climb)
    }

    /// The bisector of the widest angular gap between pursuers (seen from the target) along which
    /// a whole dash stays a margin inside the room; with its width.
    fn widest_gap(&self, p: Vec3, pursuers: &[Vec3]) -> Option<(f64, f64)> {
        let mut angles: Vec<f64> = pursuers
            .iter()
            .map(|q| (q.y - p.y).atan2(q.x - p.x))
            .collect();
        if angles.is_empty() {
            return None;
        }
        angles.sort_by(f64::total_cmp);
        let n = angles.len();
        let mut gaps: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                let a = angles[i];
                let b = if i + 1 < n {
                    angles[i + 1]
                } else {
                    angles[0] + 2.0 * PI
                };
                (a + (b - a) / 2.0, b - a)
            })
            .collect();
        gaps.sort_by(|x, y| y.1.total_cmp(&x.1));
        let len = self.cfg.dash_speed_m_s * self.cfg.dash_s;
        let m = self.cfg.wall_margin_m;
        let inner = Geofence {
            min_m: [self.room.min_m[0] + m, self.room.min_m[1] + m, f64::MIN],
            max_m: [self.room.max_m[0] - m, self.room.max_m[1] - m, f64::MAX],
        };
        // Within a gap, the bisector first, then directions nearer its edges.
        for (mid, width) in gaps {
            for off in [0.0, 0.15, -0.15, 0.3, -0.3] {
                let a = mid + off * width;
                if inner.contains(p + Vec3::new(len * a.cos(), len * a.sin(), 0.0)) {
                    return Some((geometry::wrap_rad(a), width));
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> Geofence {
        Geofence {
            min_m: [-3.0, -3.0, 0.3],
            max_m: [3.0, 3.0, 2.5],
        }
    }

    #[test]
    fn the_evader_dashes_through_the_widest_gap_and_stays_in_the_room() {
        let cfg = TargetConfig {
            first_dash_s: 1.0,
            ..Default::default()
        };
        let mut t = TargetPilot::new(cfg, room(), 1);
        // Pursuers at east, north and west: the widest gap is south.
        let p = Vec3::new(0.0, 0.0, 1.2);
        let pursuers = [
            Vec3::new(1.0, 0.0, 1.2),
            Vec3::new(0.0, 1.0, 1.2),
            Vec3::new(-1.0, 0.0, 1.2),
        ];
        t.velocity(0.0, p, &pursuers);
        let v = t.velocity(1.0, p, &pursuers);
        assert!((v.x.abs() < 1e-9) && (v.y + 1.0).abs() < 1e-9, "{v:?}");
        assert_eq!(t.dashes.len(), 1);
        assert!((t.dashes[0].gap_deg - 180.0).abs() < 1e-6);
        // Near the south wall the same gap would leave the room: it picks another.
        let mut t = TargetPilot::new(
            TargetConfig {
                first_dash_s: 0.0,
                ..Default::default()
            },
            room(),
            1,
        );
        let p = Vec3::new(0.0, -2.2, 1.2);
        let pursuers: Vec<Vec3> = pursuers
            .iter()
            .map(|q| *q + Vec3::new(0.0, -2.2, 0.0))
            .collect();
        let v = t.velocity(0.0, p, &pursuers);
        let end = p + v.scale(1.5);
        assert!(end.y > -2.5, "{v:?}");
    }

    #[test]
    fn the_walk_keeps_off_the_walls() {
        let mut t = TargetPilot::new(
            TargetConfig {
                behaviour: Behaviour::Walk,
                walk_speed_m_s: 0.5,
                ..Default::default()
            },
            room(),
            2,
        );
        let mut p = Vec3::new(0.0, 0.0, 1.2);
        let mut s = 0.0;
        while s < 600.0 {
            let v = t.velocity(s, p, &[]);
            p = p + v.scale(0.05);
            assert!(room().contains(p), "{p:?} at {s}");
            s += 0.05;
        }
    }
}
