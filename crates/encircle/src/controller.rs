//! The pursuers' controller: circle the estimated target at a radius and angular speed, evenly
//! spaced (two in anti-synchronisation, a phase difference of pi), with the velocity of the
//! estimate fed forward so that they move with the target.
//!
//! For pursuer i at bearing `theta_i` around the estimate, in the ring order fixed when the
//! encirclement starts:
//! - radial: `k_radial (R - r_i)`, where `R` grows beyond the desired radius while the
//!   estimate is uncertain, to keep the safety distance to wherever the target may be;
//! - tangential: `R (omega + k_phase c_i)`, with `c_i = (e_next - e_prev) / 2` and
//!   `e_next = (theta_next - theta_i mod 2 pi) - 2 pi / N`: each pursuer speeds up when it lags its
//!   share of the circle ahead and slows when it crowds the one behind (for N = 2 both terms
//!   are the same error, so the pair converges to opposite sides);
//! - vertical: hold `elevation_m` above the estimate plus an oscillation, in phase for all
//!   pursuers, which keeps the target's height observable (see the estimator);
//! - yaw: face the estimate (the camera looks at the target).
//!
//! A fresh range shorter than the safety distance plus a margin pushes the pursuer straight
//! out, whatever the estimate says. The result is a world-frame velocity that the geofence
//! limits; it is sent as the same body-frame [`BodyVelocity`] the PD controller produces.

use crate::estimator::Estimate;
use control::safety::Geofence;
use control::BodyVelocity;
use geometry::{wrap_rad, Pose, Vec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncircleConfig {
    pub radius_m: f64,
    /// Counter-clockwise, seen from above.
    pub angular_speed_rad_s: f64,
    pub k_radial: f64,
    pub k_phase: f64,
    pub k_vertical: f64,
    /// Height of the circle above the estimated target.
    pub elevation_m: f64,
    pub oscillation_m: f64,
    pub oscillation_period_s: f64,
    /// No pursuer may come closer to the target than this.
    pub safe_distance_m: f64,
    /// The radius grows to safe distance + this many standard deviations of the estimate.
    pub sigma_margin: f64,
    pub max_speed_m_s: f64,
    pub max_vertical_m_s: f64,
    pub max_yaw_rate_deg_s: f64,
    pub k_yaw: f64,
    /// How far the drone's velocity lags the command (the Tello's response and the link).
    pub response_lag_s: f64,
    /// Before the first estimate each pursuer flies a circle of this radius where it is.
    pub explore_radius_m: f64,
}

impl Default for EncircleConfig {
    fn default() -> Self {
        EncircleConfig {
            radius_m: 1.2,
            angular_speed_rad_s: 0.4,
            k_radial: 2.0,
            k_phase: 0.8,
            k_vertical: 1.5,
            elevation_m: 0.3,
            oscillation_m: 0.25,
            oscillation_period_s: 4.0,
            safe_distance_m: 0.5,
            sigma_margin: 2.0,
            max_speed_m_s: 1.0,
            max_vertical_m_s: 0.6,
            max_yaw_rate_deg_s: 90.0,
            k_yaw: 2.0,
            response_lag_s: 0.3,
            explore_radius_m: 0.3,
        }
    }
}

/// What one pursuer knows of itself this tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct PursuerInput {
    /// Its own pose (from its pose source), if known.
    pub pose: Option<Pose>,
    /// Its newest range to the target and that range's age.
    pub range: Option<(f64, f64)>,
    /// How fast its range changes (a fit over the last half second).
    pub range_rate_m_s: Option<f64>,
    /// Its own recent horizontal velocity.
    pub velocity_m_s: Option<Vec3>,
}

/// One pursuer's command, in both frames.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PursuerCommand {
    pub world_m_s: Vec3,
    pub command: BodyVelocity,
}

pub struct Encircler {
    pub cfg: EncircleConfig,
    /// Pursuer indices in counter-clockwise order, fixed when the first estimate arrives.
    order: Option<Vec<usize>>,
    home: Vec<Option<Vec3>>,
}

impl Encircler {
    pub fn new(cfg: EncircleConfig, pursuers: usize) -> Encircler {
        Encircler {
            cfg,
            order: None,
            home: vec![None; pursuers],
        }
    }

    /// The radius flown now: the desired one, or more while the estimate is uncertain.
    pub fn radius_m(&self, est: &Estimate) -> f64 {
        let s = est.sigma_position_m;
        let sigma_h = (s.x * s.x + s.y * s.y).sqrt();
        self.cfg
            .radius_m
            .max(self.cfg.safe_distance_m + self.cfg.sigma_margin * sigma_h)
    }

    fn oscillation(&self, t_s: f64) -> (f64, f64) {
        let w = 2.0 * PI / self.cfg.oscillation_period_s.max(0.5);
        (
            self.cfg.oscillation_m * (w * t_s).sin(),
            self.cfg.oscillation_m * w * (w * t_s).cos(),
        )
    }

    /// Commands for every pursuer at `t_s`. A pursuer without a pose hovers.
    pub fn commands(
        &mut self,
        t_s: f64,
        est: Option<&Estimate>,
        inputs: &[PursuerInput],
        fence: Option<&Geofence>,
    ) -> Vec<PursuerCommand> {
        let c = self.cfg.clone();
        let (dz, dz_rate) = self.oscillation(t_s);
        let mut world: Vec<Option<Vec3>> = vec![None; inputs.len()];
        if est.is_none() && self.order.is_some() {
            // The target was lost: explore from where each pursuer is now, and take up a new
            // ring order when it is found again.
            self.order = None;
            self.home = vec![None; inputs.len()];
        }
        match est {
            None => {
                // Explore: small circles with the vertical oscillation, so that the ranges
                // see the target from several places and heights.
                for (i, inp) in inputs.iter().enumerate() {
                    let Some(pose) = inp.pose else { continue };
                    let home = *self.home[i].get_or_insert(pose.position_m);
                    let a = 0.8 * t_s + i as f64;
                    let want = home
                        + Vec3::new(
                            c.explore_radius_m * a.cos(),
                            c.explore_radius_m * a.sin(),
                            c.elevation_m + dz,
                        );
                    let ff = Vec3::new(
                        -0.8 * c.explore_radius_m * a.sin(),
                        0.8 * c.explore_radius_m * a.cos(),
                        dz_rate,
                    );
                    world[i] = Some(ff + (want - pose.position_m).scale(1.5));
                }
            }
            Some(e) => {
                let radius = self.radius_m(e);
                let bearing = |p: Vec3| (p.y - e.position_m.y).atan2(p.x - e.position_m.x);
                if self.order.is_none() {
                    let mut known: Vec<(usize, f64)> = inputs
                        .iter()
                        .enumerate()
                        .filter_map(|(i, inp)| inp.pose.map(|p| (i, bearing(p.position_m))))
                        .collect();
                    known.sort_by(|a, b| a.1.total_cmp(&b.1));
                    self.order = Some(known.into_iter().map(|(i, _)| i).collect());
                }
                let order = self.order.clone().unwrap_or_default();
                let n = order.len();
                let share = 2.0 * PI / n.max(1) as f64;
                for (slot, &i) in order.iter().enumerate() {
                    let Some(pose) = inputs[i].pose else { continue };
                    let q = pose.position_m;
                    let rel = Vec3::new(q.x - e.position_m.x, q.y - e.position_m.y, 0.0);
                    let r = rel.norm().max(1e-3);
                    let e_r = rel.scale(1.0 / r);
                    let e_t = Vec3::new(-e_r.y, e_r.x, 0.0);
                    let theta = bearing(q);
                    let angle_of =
                        |k: usize| inputs[order[k % n]].pose.map(|p| bearing(p.position_m));
                    let correction = if n < 2 {
                        0.0
                    } else {
                        // Gaps are counter-clockwise angles in [0, 2 pi): a pursuer far behind its
                        // share is not mistaken for one slightly ahead.
                        let next = angle_of(slot + 1)
                            .map_or(0.0, |a| (a - theta).rem_euclid(2.0 * PI) - share);
                        let prev = angle_of(slot + n - 1)
                            .map_or(0.0, |a| (theta - a).rem_euclid(2.0 * PI) - share);
                        (next - prev) / 2.0
                    };
                    let v_t = radius * (c.angular_speed_rad_s + c.k_phase * correction);
                    let v_r = c.k_radial * (radius - r);
                    // The oscillation must stay whole under the ceiling, or the height is lost.
                    let z_mid = match fence {
                        Some(f) => (e.position_m.z + c.elevation_m)
                            .clamp(f.min_m[2] + c.oscillation_m, f.max_m[2] - c.oscillation_m),
                        None => e.position_m.z + c.elevation_m,
                    };
                    let z_want = z_mid + dz;
                    // The drone follows a velocity command a lag behind: on a circle the
                    // command turns ahead by the angle the circle turns in that lag, or the
                    // pursuer drifts outwards.
                    let lead = (v_t / radius) * c.response_lag_s;
                    let (sl, cl) = lead.sin_cos();
                    let rel = e_r.scale(v_r) + e_t.scale(v_t);
                    let rel = Vec3::new(cl * rel.x - sl * rel.y, sl * rel.x + cl * rel.y, 0.0);
                    let mut v = Vec3::new(e.velocity_m_s.x, e.velocity_m_s.y, 0.0) + rel;
                    v.z = dz_rate + c.k_vertical * (z_want - q.z);
                    world[i] = Some(v);
                }
            }
        }
        inputs
            .iter()
            .zip(world)
            .map(|(inp, v)| {
                let (Some(pose), Some(mut v)) = (inp.pose, v) else {
                    return PursuerCommand::default();
                };
                v = guarded(&c, est, &pose, inp, v);
                let h = (v.x * v.x + v.y * v.y).sqrt();
                if h > c.max_speed_m_s {
                    v = Vec3::new(v.x * c.max_speed_m_s / h, v.y * c.max_speed_m_s / h, v.z);
                }
                v.z = v.z.clamp(-c.max_vertical_m_s, c.max_vertical_m_s);
                if let Some(f) = fence {
                    v = fenced(pose.position_m, v, f);
                }
                let yaw_rate_deg_s = match est {
                    Some(e) => {
                        let want = (e.position_m.y - pose.position_m.y)
                            .atan2(e.position_m.x - pose.position_m.x);
                        (c.k_yaw * wrap_rad(want - pose.yaw_rad) + c.angular_speed_rad_s)
                            .to_degrees()
                    }
                    None => 0.0,
                }
                .clamp(-c.max_yaw_rate_deg_s, c.max_yaw_rate_deg_s);
                PursuerCommand {
                    world_m_s: v,
                    command: to_body(&pose, v, yaw_rate_deg_s),
                }
            })
            .collect()
    }
}

/// The measured range overrules everything when the target is too near: the pursuer backs away
/// from the estimate if the estimate agrees with the range, else back the way it came if that
/// brought it closer, else it stops; no part of the command may close in.
fn guarded(
    c: &EncircleConfig,
    est: Option<&Estimate>,
    pose: &Pose,
    inp: &PursuerInput,
    v: Vec3,
) -> Vec3 {
    let guard = c.safe_distance_m + 0.3;
    let Some((age, range)) = inp.range else {
        return v;
    };
    if age > 0.3 || range >= guard {
        return v;
    }
    let horizontal = |u: Vec3| Vec3::new(u.x, u.y, 0.0);
    let unit = |u: Vec3| (u.norm() > 1e-6).then(|| u.scale(1.0 / u.norm()));
    // An estimate that agrees with the range says where the target is; one that does not is
    // what is wrong, and then only the pursuer's own motion can say which way is out.
    let agrees = est.filter(|e| ((pose.position_m - e.position_m).norm() - range).abs() < 0.4);
    let own = inp.velocity_m_s.map(horizontal).filter(|u| u.norm() > 0.15);
    let closing = inp.range_rate_m_s.is_some_and(|r| r < -0.1);
    let away = match (agrees, own, closing) {
        (Some(e), _, _) => unit(horizontal(pose.position_m - e.position_m)),
        (None, Some(u), true) => unit(u.scale(-1.0)),
        // Nothing says which way is out: stop.
        _ => None,
    };
    let Some(away) = away else {
        return Vec3::new(0.0, 0.0, v.z);
    };
    let along = v.x * away.x + v.y * away.y;
    let v = if along < 0.0 {
        v - away.scale(along)
    } else {
        v
    };
    v + away.scale(c.max_speed_m_s * (guard - range) / 0.3)
}

/// A world velocity and yaw rate as the body-frame command of a drone at `pose`.
pub fn to_body(pose: &Pose, v_world: Vec3, yaw_rate_deg_s: f64) -> BodyVelocity {
    let (x, y) = control::pd::world_to_body_xy(v_world.x, v_world.y, pose.yaw_rad);
    BodyVelocity {
        body_m_s: Vec3::new(x, y, v_world.z),
        yaw_rate_deg_s,
    }
}

/// Limits `v` so that half a second of it ends inside the fence; outside, it points back in.
fn fenced(p: Vec3, v: Vec3, f: &Geofence) -> Vec3 {
    const LOOKAHEAD_S: f64 = 0.5;
    let axis = |p: f64, v: f64, lo: f64, hi: f64| {
        let next = p + v * LOOKAHEAD_S;
        if next > hi {
            ((hi - p) / LOOKAHEAD_S).min(v)
        } else if next < lo {
            ((lo - p) / LOOKAHEAD_S).max(v)
        } else {
            v
        }
    };
    Vec3::new(
        axis(p.x, v.x, f.min_m[0], f.max_m[0]),
        axis(p.y, v.y, f.min_m[1], f.max_m[1]),
        axis(p.z, v.z, f.min_m[2], f.max_m[2]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn est(p: Vec3) -> Estimate {
        Estimate {
            t_s: 0.0,
            position_m: p,
            velocity_m_s: Vec3::ZERO,
            bias_m: 0.0,
            sigma_position_m: Vec3::new(0.01, 0.01, 0.01),
            maneuvering: false,
        }
    }

    fn at(x: f64, y: f64, z: f64) -> PursuerInput {
        PursuerInput {
            pose: Some(Pose::new(x, y, z, 0.0)),
            ..Default::default()
        }
    }

    #[test]
    fn two_pursuers_on_the_circle_but_not_opposite_are_pushed_apart() {
        let mut c = Encircler::new(
            EncircleConfig {
                oscillation_m: 0.0,
                ..Default::default()
            },
            2,
        );
        let e = est(Vec3::new(0.0, 0.0, 1.0));
        // Both on the circle (radius 1.2, height 1.3), 90 degrees apart: east and north.
        let cmds = c.commands(0.0, Some(&e), &[at(1.2, 0.0, 1.3), at(0.0, 1.2, 1.3)], None);
        // Flying counter-clockwise, north is only 90 degrees ahead of east: north speeds up
        // (westward faster than 1.2 * 0.4) and east slows down.
        assert!(-cmds[1].world_m_s.x > 0.48 + 0.1, "{:?}", cmds[1]);
        assert!(cmds[0].world_m_s.y < 0.48 - 0.1, "{:?}", cmds[0]);
        assert!(cmds.iter().all(|c| c.world_m_s.z.abs() < 1e-9));
        // At the pi spacing both fly exactly the nominal speed (no lag to lead).
        let mut c = Encircler::new(
            EncircleConfig {
                oscillation_m: 0.0,
                response_lag_s: 0.0,
                ..Default::default()
            },
            2,
        );
        let cmds = c.commands(
            0.0,
            Some(&e),
            &[at(1.2, 0.0, 1.3), at(-1.2, 0.0, 1.3)],
            None,
        );
        assert!(
            (cmds[0].world_m_s.y - 0.48).abs() < 1e-9 && (cmds[1].world_m_s.y + 0.48).abs() < 1e-9,
            "{cmds:?}"
        );
    }

    #[test]
    fn a_short_range_pushes_out_and_the_fence_holds() {
        let mut c = Encircler::new(
            EncircleConfig {
                oscillation_m: 0.0,
                angular_speed_rad_s: 0.0,
                ..Default::default()
            },
            1,
        );
        // The range agrees with the estimate: the target is 0.4 m west.
        let e = est(Vec3::new(0.8, 0.0, 1.3));
        let near = PursuerInput {
            pose: Some(Pose::new(1.2, 0.0, 1.3, 0.0)),
            range: Some((0.0, 0.4)),
            ..Default::default()
        };
        let cmds = c.commands(0.0, Some(&e), &[near], None);
        assert!(cmds[0].world_m_s.x > 0.9, "{cmds:?}");
        let fence = Geofence {
            min_m: [-3.0, -3.0, 0.3],
            max_m: [1.25, 3.0, 2.5],
        };
        let cmds = c.commands(0.0, Some(&e), &[near], Some(&fence));
        assert!(cmds[0].world_m_s.x <= 0.1 + 1e-9, "{cmds:?}");
    }

    #[test]
    fn closing_in_on_the_target_backs_off_the_way_it_came_whatever_the_estimate() {
        let mut c = Encircler::new(
            EncircleConfig {
                oscillation_m: 0.0,
                ..Default::default()
            },
            1,
        );
        // The estimate says the target is far west, which the range of 0.45 m denies; the
        // pursuer flew east and its range shrinks.
        let e = est(Vec3::new(-3.0, 0.0, 1.0));
        let p = PursuerInput {
            pose: Some(Pose::new(0.0, 0.0, 1.3, 0.0)),
            range: Some((0.05, 0.45)),
            range_rate_m_s: Some(-0.4),
            velocity_m_s: Some(Vec3::new(0.5, 0.0, 0.0)),
        };
        let cmds = c.commands(0.0, Some(&e), &[p], None);
        assert!(cmds[0].world_m_s.x < -0.5, "{cmds:?}");
    }

    #[test]
    fn an_uncertain_estimate_widens_the_circle() {
        let c = Encircler::new(EncircleConfig::default(), 2);
        let mut e = est(Vec3::ZERO);
        assert_eq!(c.radius_m(&e), 1.2);
        e.sigma_position_m = Vec3::new(0.3, 0.4, 0.0);
        assert!((c.radius_m(&e) - 1.5).abs() < 1e-9);
    }
}
