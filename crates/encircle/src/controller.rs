//! The pursuers' controller: circle the estimated target at a radius and angular speed, evenly
//! spaced (two in anti-synchronisation, a phase difference of pi), with the velocity of the
//! estimate fed forward so that they move with the target.
//!
//! For pursuer i at bearing `theta_i` around the estimate, in the ring order fixed when the
//! encirclement starts:
//! - radial: `k_radial (R - r_i) - kd_radial r_i'`, where `R` grows beyond the desired radius
//!   while the estimate is uncertain, to keep the safety distance to wherever the target may be;
//! - tangential: `R (omega + k_phase c_i)`, with `c_i = (e_next - e_prev) / 2` and
//!   `e_next = (theta_next - theta_i mod 2 pi) - 2 pi / N`: each pursuer speeds up when it lags its
//!   share of the circle ahead and slows when it crowds the one behind (for N = 2 both terms
//!   are the same error, so the pair converges to opposite sides);
//! - vertical: hold `elevation_m` above the estimate plus an oscillation, in phase for all
//!   pursuers, which keeps the target's height observable (see the estimator);
//! - yaw: face the estimate (the camera looks at the target).
//!
//! The gains are designed on the drone's identified response, to the position loop's margins
//! ([`EncircleConfig::designed_for`]); the command is the velocity where the pursuer will be when
//! the drone acts on it, in the body it will have then, led through its lag. No pursuer closes in
//! faster than it could stop short of the safety distance, and a fresh range shorter than that
//! distance plus a margin, or closing too fast, pushes the pursuer out, whatever the estimate
//! says. The result is a world-frame velocity that the geofence limits; it is sent as the same
//! body-frame [`BodyVelocity`] the PD controller produces.

use crate::estimator::TargetEstimate;
use control::margins::AxisLoop;
use control::safety::Geofence;
use control::BodyVelocity;
use geometry::{wrap_rad, Pose, Vec3};
use identify::{AxisResponse, Response};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The circling controller's settings; gains are in 1/s unless said otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncircleConfig {
    /// The desired horizontal radius around the target.
    pub radius_m: f64,
    /// Counter-clockwise, seen from above.
    pub angular_speed_rad_s: f64,
    /// Gain on the radius error (m/s per m).
    pub k_radial: f64,
    /// Damping of the radius (m/s per m/s of the pursuer's own radial speed).
    pub kd_radial: f64,
    /// Gain on the spacing error (rad/s of angular speed per rad).
    pub k_phase: f64,
    /// Gain on the height error (m/s per m).
    pub k_vertical: f64,
    /// Height of the circle above the estimated target.
    pub elevation_m: f64,
    /// Amplitude of the common vertical oscillation, m.
    pub oscillation_m: f64,
    /// Its period, s.
    pub oscillation_period_s: f64,
    /// No pursuer may come closer to the target than this.
    pub safe_distance_m: f64,
    /// The radius grows to safe distance + this many standard deviations of the estimate.
    pub sigma_margin: f64,
    /// Limit on horizontal speed (the vector is scaled).
    pub max_speed_m_s: f64,
    /// Limit on vertical speed.
    pub max_vertical_m_s: f64,
    /// Limit on yaw rate.
    pub max_yaw_rate_deg_s: f64,
    /// Gain on the heading error towards the estimate (rad/s per rad).
    pub k_yaw: f64,
    /// How the pursuers answer a velocity command (dead time and lag per axis, identified from
    /// real flights for the Tello): the circle is led by it, and the gains are designed on it.
    pub drone: Response,
    /// Age of a pursuer's own pose when the controller acts on it (its pose source's latency).
    pub pose_latency_s: f64,
    /// Before the first estimate each pursuer flies a circle of this radius where it is.
    pub explore_radius_m: f64,
}

impl Default for EncircleConfig {
    /// Designed for the Tello identified from real flights, on poses 0.05 s old.
    fn default() -> Self {
        EncircleConfig::designed_for(Response::tello(), 0.05, CONTROL_RATE_HZ)
    }
}

/// How fast the small circles before the first estimate turn.
const EXPLORE_RAD_S: f64 = 0.8;

/// The rate the run loop commands the pursuers at (`Scenario::control_rate_hz`).
pub const CONTROL_RATE_HZ: f64 = 30.0;

/// The margins every loop is designed to: those of the position controller's gains
/// (docs/identify.md), so that a gain that holds on the model holds on a drone a little slower.
pub const PHASE_MARGIN_DEG: f64 = 50.0;
/// The gain margin every loop is designed to (see [`PHASE_MARGIN_DEG`]).
pub const GAIN_MARGIN: f64 = 2.5;

/// The largest proportional gain (in steps of 0.05, at most `cap`) whose loop through `axis`,
/// acting on a pose `latency_s` old at `rate_hz`, keeps [`PHASE_MARGIN_DEG`] and [`GAIN_MARGIN`].
pub fn designed_gain(axis: &AxisResponse, latency_s: f64, rate_hz: f64, cap: f64) -> f64 {
    designed_pd(axis, latency_s, rate_hz, cap, 0.0).0
}

/// The loop of a gain pair: the damping acts on a speed measured over a few pose periods,
/// modelled as the position controller's derivative filter with a slower pole.
pub fn axis_loop(kp: f64, kd: f64, latency_s: f64, rate_hz: f64) -> AxisLoop {
    AxisLoop {
        kp,
        kd,
        alpha: 0.8,
        beta: 0.2,
        rate_hz,
        pose_latency_s: latency_s,
    }
}

/// As [`designed_gain`] with damping up to `kd_cap` (steps of 0.05): the largest
/// proportional gain any damping lets keep the margins, with the least damping that does.
pub fn designed_pd(
    axis: &AxisResponse,
    latency_s: f64,
    rate_hz: f64,
    cap: f64,
    kd_cap: f64,
) -> (f64, f64) {
    let holds = |kp: f64, kd: f64| {
        let m = axis_loop(kp, kd, latency_s, rate_hz).margins(axis);
        m.phase_margin_deg >= PHASE_MARGIN_DEG && m.gain_margin >= GAIN_MARGIN
    };
    let steps = |to: f64| {
        (0..)
            .map(|k| k as f64 * 0.05)
            .take_while(move |v| *v <= to + 1e-9)
    };
    let mut best = (0.05, 0.0);
    for kp in steps(cap).skip(1) {
        if let Some(kd) = steps(kd_cap).find(|&kd| holds(kp, kd)) {
            best = (kp, kd);
        }
    }
    best
}

impl EncircleConfig {
    /// The controller for pursuers that answer as `drone`, on poses `pose_latency_s` old,
    /// commanded at `rate_hz`. Each gain is the largest that keeps the design margins on its
    /// axis ([`designed_gain`]), capped at what the undelayed drone was tuned with:
    /// - radial: the slower horizontal axis (the Tello's lateral one: 0.7 s dead time, 0.7 s
    ///   lag), cap 2, damped by the pursuer's own radial speed where that lets it be stiffer;
    /// - phase: the same axis, halved: a pursuer's correction moves the gaps on both its sides,
    ///   so the spacing closes at up to twice the gain (two pursuers: exactly twice), cap 0.8;
    /// - vertical and yaw: their own axes, caps 1.5 and 2.
    pub fn designed_for(drone: Response, pose_latency_s: f64, rate_hz: f64) -> EncircleConfig {
        let h = slower_horizontal(&drone);
        let gain = |axis: &AxisResponse, cap| designed_gain(axis, pose_latency_s, rate_hz, cap);
        let radial = designed_pd(&h, pose_latency_s, rate_hz, 2.0, 1.0);
        EncircleConfig {
            radius_m: 1.2,
            angular_speed_rad_s: 0.4,
            k_radial: radial.0,
            kd_radial: radial.1,
            k_phase: gain(&h, 1.6) / 2.0,
            k_vertical: gain(&drone.vertical, 1.5),
            elevation_m: 0.3,
            oscillation_m: 0.25,
            oscillation_period_s: 4.0,
            safe_distance_m: 0.5,
            sigma_margin: 2.0,
            max_speed_m_s: 1.0,
            max_vertical_m_s: 0.6,
            max_yaw_rate_deg_s: 90.0,
            k_yaw: gain(&drone.yaw, 2.0),
            drone,
            pose_latency_s,
            explore_radius_m: 0.3,
        }
    }

    /// How long a horizontal velocity command takes to show: dead time, pose age and lag.
    pub fn response_time_s(&self) -> f64 {
        let h = slower_horizontal(&self.drone);
        h.delay_s + h.tau_s + self.pose_latency_s
    }

    /// How far ahead of the pose a command acts: the pose's age and the dead time. The circle's
    /// velocity is taken where the pursuer will be then, and turned into the body it will have
    /// then (the drone's velocity lives in its body frame, which yaws with it).
    fn ahead_s(&self) -> f64 {
        slower_horizontal(&self.drone).delay_s + self.pose_latency_s
    }

    /// The first-order lag acts on the body-frame command: where that turns at `rate_rad_s`
    /// (the circle's turn less the drone's own yaw rate: none for a pursuer that faces the
    /// target), the command leads by the phase the lag loses, and is larger by the amplitude.
    fn lag_lead(&self, rate_rad_s: f64) -> (f64, f64) {
        let x = rate_rad_s * slower_horizontal(&self.drone).tau_s;
        (x.atan(), (1.0 + x * x).sqrt())
    }
}

/// The horizontal axis that answers later (dead time plus lag).
pub fn slower_horizontal(drone: &Response) -> AxisResponse {
    let (f, l) = (drone.forward, drone.lateral);
    if f.delay_s + f.tau_s >= l.delay_s + l.tau_s {
        f
    } else {
        l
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
    /// The velocity wanted, world frame (m/s).
    pub world_m_s: Vec3,
    /// What is sent: that velocity in the body the drone will have when it acts, led through
    /// its lag.
    pub command: BodyVelocity,
}

/// The circling controller of all pursuers, with the ring order it keeps.
pub struct Encircler {
    /// Its settings.
    pub cfg: EncircleConfig,
    /// Pursuer indices in counter-clockwise order, fixed when the first estimate arrives.
    order: Option<Vec<usize>>,
    home: Vec<Option<Vec3>>,
}

impl Encircler {
    /// A controller for `pursuers` pursuers; the ring order is fixed at the first estimate.
    pub fn new(cfg: EncircleConfig, pursuers: usize) -> Encircler {
        Encircler {
            cfg,
            order: None,
            home: vec![None; pursuers],
        }
    }

    /// The radius flown now: the desired one, or more while the estimate is uncertain.
    pub fn radius_m(&self, est: &TargetEstimate) -> f64 {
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
        est: Option<&TargetEstimate>,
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
                    let a = EXPLORE_RAD_S * t_s + i as f64;
                    let want = home
                        + Vec3::new(
                            c.explore_radius_m * a.cos(),
                            c.explore_radius_m * a.sin(),
                            c.elevation_m + dz,
                        );
                    // The small circle's velocity where the pursuer will be when it acts.
                    let lead = EXPLORE_RAD_S * c.ahead_s();
                    let speed = EXPLORE_RAD_S * c.explore_radius_m;
                    let ff =
                        Vec3::new(-speed * (a + lead).sin(), speed * (a + lead).cos(), dz_rate);
                    let err = want - pose.position_m;
                    let fb =
                        Vec3::new(err.x * c.k_radial, err.y * c.k_radial, err.z * c.k_vertical);
                    world[i] = Some(ff + fb);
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
                    // The pursuer's radial speed relative to the target, for the damping.
                    let r_rate = inputs[i].velocity_m_s.map_or(0.0, |u| {
                        (u.x - e.velocity_m_s.x) * e_r.x + (u.y - e.velocity_m_s.y) * e_r.y
                    });
                    let v_r = c.k_radial * (radius - r) - c.kd_radial * r_rate;
                    // The oscillation must stay whole under the ceiling, or the height is lost.
                    let z_mid = match fence {
                        Some(f) => (e.position_m.z + c.elevation_m)
                            .clamp(f.min_m[2] + c.oscillation_m, f.max_m[2] - c.oscillation_m),
                        None => e.position_m.z + c.elevation_m,
                    };
                    let z_want = z_mid + dz;
                    // The drone acts on a command a dead time after its pose was taken: on a
                    // circle the command is the velocity where it will be then, turned ahead
                    // by the angle the circle turns meanwhile, or it drifts out and lags.
                    let lead = (v_t / radius) * c.ahead_s();
                    let rel = turned(e_r.scale(v_r) + e_t.scale(v_t), lead);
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
                if let Some(e) = est {
                    v = no_faster_than_it_stops(&c, e, &pose, v);
                }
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
                // Turned into the body the drone will have when it acts on the command, then
                // led through the lag by how fast the command turns in that body.
                let yaw_rate = yaw_rate_deg_s.to_radians();
                let ahead = Pose {
                    yaw_rad: pose.yaw_rad + yaw_rate * c.ahead_s(),
                    ..pose
                };
                let mut command = to_body(&ahead, v, yaw_rate_deg_s);
                let turn = if est.is_some() {
                    c.angular_speed_rad_s
                } else {
                    EXPLORE_RAD_S
                };
                let (lead, gain) = c.lag_lead(turn - yaw_rate);
                let b = turned(command.body_m_s, lead);
                command.body_m_s = Vec3::new(gain * b.x, gain * b.y, b.z);
                PursuerCommand {
                    world_m_s: v,
                    command,
                }
            })
            .collect()
    }
}

/// Never closes in on the estimate faster than the drone can stop short of the safety distance:
/// a command shows only after [`EncircleConfig::response_time_s`], so the closing speed (relative
/// to the estimate's own velocity) is at most the room left over that time.
fn no_faster_than_it_stops(c: &EncircleConfig, e: &TargetEstimate, pose: &Pose, v: Vec3) -> Vec3 {
    // In three dimensions: a pursuer above the target must not descend onto it either.
    let rel = pose.position_m - e.position_m;
    let r = rel.norm();
    if r < 1e-6 {
        return v;
    }
    let out = rel.scale(1.0 / r);
    let u = v - e.velocity_m_s;
    let closing = -(u.x * out.x + u.y * out.y + u.z * out.z);
    let allowed = ((r - c.safe_distance_m) / c.response_time_s()).max(0.0);
    if closing > allowed {
        v + out.scale(closing - allowed)
    } else {
        v
    }
}

/// The measured range overrules everything when the target is too near, or closing faster than
/// the drone can stop short of the safety distance (a command shows only after
/// [`EncircleConfig::response_time_s`]): the pursuer backs away from the estimate if the estimate
/// agrees with the range, else back the way it came if that brought it closer, else it stops; no
/// part of its command may close in.
fn guarded(
    c: &EncircleConfig,
    est: Option<&TargetEstimate>,
    pose: &Pose,
    inp: &PursuerInput,
    v: Vec3,
) -> Vec3 {
    let guard = c.safe_distance_m + 0.3;
    let Some((age, range)) = inp.range else {
        return v;
    };
    let closing_m_s = (-inp.range_rate_m_s.unwrap_or(0.0)).max(0.0);
    let stoppable_m_s = ((range - c.safe_distance_m) / c.response_time_s()).max(0.0);
    if age > 0.3 || (range >= guard && closing_m_s <= stoppable_m_s) {
        return v;
    }
    let horizontal = |u: Vec3| Vec3::new(u.x, u.y, 0.0);
    let unit = |u: Vec3| (u.norm() > 1e-6).then(|| u.scale(1.0 / u.norm()));
    // An estimate that agrees with the range says where the target is; one that does not is
    // what is wrong, and then only the pursuer's own motion can say which way is out: out in
    // three dimensions from an estimate that agrees (a pursuer above the target stops
    // descending), horizontally the way it came otherwise.
    let agrees = est.filter(|e| ((pose.position_m - e.position_m).norm() - range).abs() < 0.4);
    let own = inp.velocity_m_s.map(horizontal).filter(|u| u.norm() > 0.15);
    let closing = inp.range_rate_m_s.is_some_and(|r| r < -0.1);
    let away = match (agrees, own, closing) {
        (Some(e), _, _) => unit(pose.position_m - e.position_m),
        (None, Some(u), true) => unit(u.scale(-1.0)),
        // Nothing says which way is out: stop.
        _ => None,
    };
    let Some(away) = away else {
        return Vec3::new(0.0, 0.0, v.z.max(0.0));
    };
    let along = v.x * away.x + v.y * away.y + v.z * away.z;
    let v = if along < 0.0 {
        v - away.scale(along)
    } else {
        v
    };
    // Inside the guard: out at up to full speed; beyond it: brake off the closing speed the
    // drone could not stop from in time.
    let push = c.max_speed_m_s * ((guard - range) / 0.3).clamp(0.0, 1.0);
    v + away.scale(push.max(closing_m_s - stoppable_m_s))
}

/// `v` turned counter-clockwise by `angle_rad` about the vertical (its height unchanged).
fn turned(v: Vec3, angle_rad: f64) -> Vec3 {
    let (s, c) = angle_rad.sin_cos();
    Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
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

    /// A drone that does what it is told at once: the controller's own geometry alone.
    fn instant() -> Response {
        let mut r = Response::ideal();
        for a in [&mut r.forward, &mut r.lateral, &mut r.vertical, &mut r.yaw] {
            a.delay_s = 0.0;
            a.tau_s = 0.0;
        }
        r
    }

    #[test]
    fn the_gains_keep_their_margins_on_the_identified_tello_where_the_old_ones_did_not() {
        let c = EncircleConfig::default();
        let h = slower_horizontal(&c.drone);
        assert_eq!(
            (h.delay_s, h.tau_s),
            (c.drone.lateral.delay_s, c.drone.lateral.tau_s)
        );
        let margins = |kp: f64, axis: &AxisResponse| {
            axis_loop(kp, 0.0, c.pose_latency_s, CONTROL_RATE_HZ).margins(axis)
        };
        let m = axis_loop(c.k_radial, c.kd_radial, c.pose_latency_s, CONTROL_RATE_HZ).margins(&h);
        assert!(
            m.phase_margin_deg >= PHASE_MARGIN_DEG && m.gain_margin >= GAIN_MARGIN,
            "{m:?}"
        );
        // The spacing loop closes at twice k_phase.
        for (k, axis) in [
            (2.0 * c.k_phase, h),
            (c.k_vertical, c.drone.vertical),
            (c.k_yaw, c.drone.yaw),
        ] {
            let m = margins(k, &axis);
            assert!(
                m.phase_margin_deg >= PHASE_MARGIN_DEG && m.gain_margin >= GAIN_MARGIN,
                "{k}: {m:?}"
            );
        }
        // The gains tuned on the ideal drone (radial 2, spacing 2 x 0.8) are unstable on it.
        assert!(margins(2.0, &h).phase_margin_deg < 0.0);
        assert!(margins(1.6, &h).phase_margin_deg < 15.0);
        // ...and on the ideal drone the design gives them back.
        let ideal = EncircleConfig::designed_for(Response::ideal(), 0.05, CONTROL_RATE_HZ);
        assert_eq!(
            (ideal.k_radial, ideal.kd_radial, ideal.k_phase),
            (2.0, 0.0, 0.8)
        );
        assert!(c.k_radial < 1.0 && c.k_phase < 0.3, "{c:?}");
    }

    #[test]
    fn on_the_slow_drone_the_circle_is_led_by_its_response() {
        let mut c = Encircler::new(
            EncircleConfig {
                oscillation_m: 0.0,
                ..Default::default()
            },
            2,
        );
        let e = est(Vec3::new(0.0, 0.0, 1.0));
        // East of the target facing it (yaw pi), flying counter-clockwise: the world command
        // is north turned ahead (west) by the angle the circle turns over the dead time and
        // the pose's age.
        let facing = |x: f64| PursuerInput {
            pose: Some(Pose::new(x, 0.0, 1.3, if x > 0.0 { PI } else { 0.0 })),
            ..Default::default()
        };
        let cmds = c.commands(0.0, Some(&e), &[facing(1.2), facing(-1.2)], None);
        let v = cmds[0].world_m_s;
        let lead = 0.4 * c.cfg.ahead_s();
        assert!(lead > 0.25, "{lead}");
        assert!((v.y.atan2(v.x) - (PI / 2.0 + lead)).abs() < 1e-6, "{v:?}");
        assert!(
            ((v.x * v.x + v.y * v.y).sqrt() - 0.48).abs() < 1e-6,
            "{v:?}"
        );
        // The body command is for the yaw it will have then, and led through the lag only by
        // what turns in the body: facing the target it yaws with the circle, so hardly at all.
        let yaw_rate = cmds[0].command.yaw_rate_deg_s.to_radians();
        assert!((yaw_rate - 0.4).abs() < 1e-9, "{yaw_rate}");
        let ahead = Pose::new(1.2, 0.0, 1.3, PI + yaw_rate * c.cfg.ahead_s());
        let body = to_body(&ahead, v, 0.0).body_m_s;
        let got = cmds[0].command.body_m_s;
        assert!(
            (body.x - got.x).abs() < 1e-9 && (body.y - got.y).abs() < 1e-9,
            "{body:?} {got:?}"
        );
        // A pursuer that does not turn (exploring, no estimate) leads by the lag's phase too.
        let (phase, gain) = c.cfg.lag_lead(0.8);
        let h = slower_horizontal(&c.cfg.drone);
        assert!((phase - (0.8 * h.tau_s).atan()).abs() < 1e-12 && gain > 1.1);
    }

    fn est(p: Vec3) -> TargetEstimate {
        TargetEstimate {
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
                ..EncircleConfig::designed_for(instant(), 0.0, CONTROL_RATE_HZ)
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
                ..EncircleConfig::designed_for(instant(), 0.0, CONTROL_RATE_HZ)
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
