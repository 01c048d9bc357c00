//! The paper's PD position controller.
//!
//! With `p = (x, y, z)` and yaw `psi` of the drone in the world frame and `p_d`, `psi_d` the
//! reference:
//! - error `e = (p_d - p, wrap(psi_d - psi))`, the yaw error wrapped into (-180, 180] degrees;
//! - derivative `de(t) = (e(t) - e(t-1)) / dt`, filtered:
//!   `de_f(t) = alpha * de_f(t-1) + beta * de(t)`;
//! - per-axis `u = Kp * e + Kd * de_f` for x, y, z and yaw, in the world frame;
//! - x and y rotated into the body frame by `R(psi) = [[cos psi, sin psi], [-sin psi, cos psi]]`;
//! - the result saturated (horizontal speed as a vector, so the direction is kept) and sent as
//!   `rc`. A pose older than `pose_timeout_s` gives zero velocity (hover); no pose, no motion.
//!
//! With `predict_latency` (off by default: the feedforward and the reference taken `age` ago
//! already answer the video's latency, and the demo's letters came out no better with it at
//! 170 ms, mixed at 400 ms) a pose `age` old is first carried forward to now by
//! the motion the controller itself commanded since, through the drone's identified response
//! (dead time, then first-order lag): a Smith predictor, so the error is the drone's now, not
//! where the video saw it. The measurement still corrects every prediction error.
//!
//! Frames are those of [`geometry`]: world z up, body x forward and y left, yaw counter-clockwise.

use crate::margins::{AxisLoop, Margins};
use geometry::{wrap_deg, BodyVelocity, Vec3};
use serde::Deserialize;

/// Per-axis gains for x, y, z (1/s and dimensionless) and yaw.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Proportional gains for x, y, z, yaw (1/s: m/s per m, deg/s per deg).
    pub kp: [f64; 4],
    /// Derivative gains for x, y, z, yaw, on the filtered error rate (dimensionless).
    pub kd: [f64; 4],
}

/// Everything that tunes the controller; all of it may change while flying.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Per-axis PD gains.
    pub gains: Gains,
    /// Derivative filter: `de_f = alpha * de_f + beta * de`.
    pub alpha: f64,
    /// The derivative filter's weight of the new raw derivative (see `alpha`).
    pub beta: f64,
    /// Limit on horizontal speed, m/s (the x-y vector is scaled, keeping its direction).
    pub max_speed_m_s: f64,
    /// Limit on vertical speed, m/s.
    pub max_vertical_m_s: f64,
    /// Limit on yaw rate, deg/s.
    pub max_yaw_rate_deg_s: f64,
    /// Control loop rate, Hz.
    pub rate_hz: f64,
    /// Poses older than this give zero velocity.
    pub pose_timeout_s: f64,
    /// Gain on the reference's feedforward (its velocity, looked ahead by each axis's dead time,
    /// plus its acceleration times the axis's time constant: the identified response inverted).
    /// 0 is the paper's controller exactly; 1 removes the lag of a PD behind a moving reference.
    pub velocity_feedforward: f64,
    /// Carry an old pose forward to now with the commanded motion (see the module's notes).
    pub predict_latency: bool,
    /// How the drone answers its sticks (`airswarm calibrate`): the controller turns velocities
    /// into sticks through its inverse and looks ahead by its dead times.
    #[serde(skip, default = "identify::Response::tello")]
    pub drone: identify::Response,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        // Designed with `margins` for the identified Tello and poses 0.17 s old (the video
        // path): phase margin >= 50 deg and gain margin >= 2.5 on forward and lateral, and on
        // the vertical axis even if it turns out as slow as the forward one. The paper's gains
        // (kp 2.2, kd 0.25) are unstable on that drone.
        ControllerConfig {
            gains: Gains {
                kp: [0.65, 0.65, 0.9, 1.75],
                kd: [0.35, 0.35, 0.4, 0.2],
            },
            alpha: 0.7,
            beta: 0.3,
            max_speed_m_s: 0.6,
            max_vertical_m_s: 0.5,
            max_yaw_rate_deg_s: 60.0,
            rate_hz: 30.0,
            pose_timeout_s: 1.0,
            velocity_feedforward: 1.0,
            predict_latency: false,
            drone: identify::Response::tello(),
        }
    }
}

impl ControllerConfig {
    /// The margins of each axis (x, y, z, yaw) against the drone's response, for poses
    /// `pose_latency_s` old. x and y share their gains but are flown by either body axis, so
    /// each gets the worse of forward and lateral.
    pub fn margins(&self, pose_latency_s: f64) -> [Margins; 4] {
        let axis = |i: usize| AxisLoop {
            kp: self.gains.kp[i],
            kd: self.gains.kd[i],
            alpha: self.alpha,
            beta: self.beta,
            rate_hz: self.rate_hz,
            pose_latency_s,
        };
        let d = &self.drone;
        // Each bound from whichever body axis is worse for it.
        let worse = |a: Margins, b: Margins| Margins {
            crossover_rad_s: a.crossover_rad_s.min(b.crossover_rad_s),
            phase_margin_deg: a.phase_margin_deg.min(b.phase_margin_deg),
            gain_margin: a.gain_margin.min(b.gain_margin),
        };
        [
            worse(axis(0).margins(&d.forward), axis(0).margins(&d.lateral)),
            worse(axis(1).margins(&d.forward), axis(1).margins(&d.lateral)),
            axis(2).margins(&d.vertical),
            axis(3).margins(&d.yaw),
        ]
    }
}

/// Where the drone should be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Position in the world frame, m.
    pub position_m: Vec3,
    /// Heading in the world frame, degrees, counter-clockwise positive.
    pub yaw_deg: f64,
}

/// A reference the controller follows: the target and its world velocity `offset_s` from now
/// (negative: in the past). A hold is the same target at every offset.
pub trait Reference {
    /// The target and its world velocity (m/s) `offset_s` seconds from now.
    fn at(&self, offset_s: f64) -> (Target, Vec3);
}

impl Reference for Target {
    fn at(&self, _: f64) -> (Target, Vec3) {
        (*self, Vec3::ZERO)
    }
}

impl<F: Fn(f64) -> (Target, Vec3)> Reference for F {
    fn at(&self, offset_s: f64) -> (Target, Vec3) {
        self(offset_s)
    }
}

/// One drone's controller and its filter state.
#[derive(Debug, Clone)]
pub struct PdController {
    /// Its settings; may be changed between steps.
    pub config: ControllerConfig,
    last: Option<(f64, [f64; 4])>,
    de_f: [f64; 4],
    motion: Motion,
}

/// What the controller commanded and what the drone's model made of it, tick by tick: world
/// velocity x, y, z (m/s) and yaw rate (deg/s), for the predictor.
#[derive(Debug, Clone, Default)]
struct Motion {
    /// (t_s, commanded) per tick, oldest first.
    commanded: std::collections::VecDeque<(f64, [f64; 4])>,
    /// (t_s, modelled velocity) per tick, oldest first.
    modelled: std::collections::VecDeque<(f64, [f64; 4])>,
}

/// How much history the predictor keeps: more than any pose it accepts is old.
const MOTION_HISTORY_S: f64 = 3.0;

/// Appends `(t_s, v)` and forgets what is older than the history.
fn push_recent(h: &mut std::collections::VecDeque<(f64, [f64; 4])>, t_s: f64, v: [f64; 4]) {
    h.push_back((t_s, v));
    while h.front().is_some_and(|(t, _)| *t < t_s - MOTION_HISTORY_S) {
        h.pop_front();
    }
}

impl Motion {
    /// The command in force at `t_s` (none before the first: still).
    fn commanded_at(&self, t_s: f64) -> [f64; 4] {
        self.commanded
            .iter()
            .rev()
            .find(|(t, _)| *t <= t_s)
            .map_or([0.0; 4], |(_, u)| *u)
    }

    /// Advances the model to `t_s`: each axis answers the command one dead time old through
    /// its first-order lag.
    fn step(&mut self, t_s: f64, axes: &[identify::AxisResponse; 4]) {
        let (t0, v0) = self.modelled.back().copied().unwrap_or((t_s, [0.0; 4]));
        let dt = (t_s - t0).max(0.0);
        let mut v = v0;
        for (i, a) in axes.iter().enumerate() {
            let u = self.commanded_at(t_s - a.delay_s)[i];
            let k = if a.tau_s > 0.0 {
                (dt / a.tau_s).min(1.0)
            } else {
                1.0
            };
            v[i] += k * (u - v[i]);
        }
        push_recent(&mut self.modelled, t_s, v);
    }

    fn record(&mut self, t_s: f64, u: [f64; 4]) {
        push_recent(&mut self.commanded, t_s, u);
    }

    /// The modelled displacement (x, y, z in metres, yaw in degrees) from `from_s` to the
    /// newest tick.
    fn since(&self, from_s: f64) -> [f64; 4] {
        let mut d = [0.0; 4];
        let mut prev: Option<f64> = None;
        for (t, v) in &self.modelled {
            if let Some(p) = prev {
                let (a, b) = (p.max(from_s), *t);
                if b > a {
                    for i in 0..4 {
                        d[i] += v[i] * (b - a);
                    }
                }
            }
            prev = Some(*t);
        }
        d
    }
}

impl PdController {
    /// A controller with no history: its first step has no derivative term.
    pub fn new(config: ControllerConfig) -> PdController {
        PdController {
            config,
            last: None,
            de_f: [0.0; 4],
            motion: Motion::default(),
        }
    }

    /// Forgets the derivative history (after a pause, so no spike follows).
    pub fn reset(&mut self) {
        self.last = None;
        self.de_f = [0.0; 4];
    }

    /// The model of each world axis: x and y by the slower of the forward and lateral axes.
    fn axes(&self) -> [identify::AxisResponse; 4] {
        let d = &self.config.drone;
        let slower = if d.forward.delay_s + d.forward.tau_s >= d.lateral.delay_s + d.lateral.tau_s {
            &d.forward
        } else {
            &d.lateral
        };
        [*slower, *slower, d.vertical, d.yaw]
    }

    /// Records what was sent at `t_s` (hover included), in the world frame.
    fn sent(&mut self, t_s: f64, cmd: BodyVelocity, yaw_deg: f64) -> BodyVelocity {
        let (s, c) = yaw_deg.to_radians().sin_cos();
        let b = cmd.body_m_s;
        self.motion.record(
            t_s,
            [
                c * b.x - s * b.y,
                s * b.x + c * b.y,
                b.z,
                cmd.yaw_rate_deg_s,
            ],
        );
        cmd
    }

    /// The error vector: position in metres, yaw in degrees wrapped into (-180, 180].
    pub fn error(position_m: Vec3, yaw_deg: f64, target: &Target) -> [f64; 4] {
        let d = target.position_m - position_m;
        [d.x, d.y, d.z, wrap_deg(target.yaw_deg - yaw_deg)]
    }

    /// One control step at time `t_s` with the drone's pose (`position_m`, `yaw_deg`) and its age.
    /// `None`, or a pose older than the timeout: hover.
    pub fn update(
        &mut self,
        t_s: f64,
        pose: Option<(Vec3, f64, f64)>,
        target: &Target,
    ) -> BodyVelocity {
        self.follow(t_s, pose, target)
    }

    /// As [`PdController::update`] for a moving reference. The error is taken against where the
    /// reference was when the pose was measured (`age` ago), so an old pose of a drone on its
    /// track reads as on track; with `velocity_feedforward`, each body axis also gets the
    /// reference's velocity one dead time ahead plus its acceleration times the time constant,
    /// which is what the identified drone needs to be on the reference now.
    pub fn follow(
        &mut self,
        t_s: f64,
        pose: Option<(Vec3, f64, f64)>,
        reference: &impl Reference,
    ) -> BodyVelocity {
        let axes = self.axes();
        self.motion.step(t_s, &axes);
        let Some((position_m, yaw_deg, age_s)) = pose else {
            self.reset();
            return self.sent(t_s, BodyVelocity::HOVER, 0.0);
        };
        if age_s > self.config.pose_timeout_s {
            self.reset();
            return self.sent(t_s, BodyVelocity::HOVER, yaw_deg);
        }
        let (position_m, yaw_deg, then) = if self.config.predict_latency {
            // Where the commanded motion has taken the drone since the pose was measured.
            let d = self.motion.since(t_s - age_s);
            let now = position_m + Vec3::new(d[0], d[1], d[2]);
            (now, wrap_deg(yaw_deg + d[3]), reference.at(0.0).0)
        } else {
            (position_m, yaw_deg, reference.at(-age_s).0)
        };
        let e = Self::error(position_m, yaw_deg, &then);
        let ff = self.feedforward(reference, yaw_deg);
        let c = &self.config;
        match self.last {
            // A gap of more than a few periods restarts the derivative rather than spike it.
            Some((t0, e0)) if t_s > t0 && t_s - t0 < 5.0 / c.rate_hz => {
                let dt = t_s - t0;
                for i in 0..4 {
                    let diff = if i == 3 {
                        wrap_deg(e[i] - e0[i])
                    } else {
                        e[i] - e0[i]
                    };
                    self.de_f[i] = c.alpha * self.de_f[i] + c.beta * diff / dt;
                }
            }
            Some((t0, _)) if t_s <= t0 => {
                let cmd = self.command(&e, yaw_deg, ff);
                return self.sent(t_s, cmd, yaw_deg);
            }
            _ => self.de_f = [0.0; 4],
        }
        self.last = Some((t_s, e));
        let cmd = self.command(&e, yaw_deg, ff);
        self.sent(t_s, cmd, yaw_deg)
    }

    /// The world-frame feedforward: per body axis `v(d) + tau * a(d)` of that axis's response,
    /// turned back into the world frame so [`PdController::command`] treats it as before.
    fn feedforward(&self, reference: &impl Reference, yaw_deg: f64) -> Vec3 {
        let k = self.config.velocity_feedforward;
        if k == 0.0 {
            return Vec3::ZERO;
        }
        let d = &self.config.drone;
        let psi = yaw_deg.to_radians();
        let ahead = |a: &identify::AxisResponse| {
            const H: f64 = 0.05;
            let v = reference.at(a.delay_s).1;
            let dv = reference.at(a.delay_s + H).1 - reference.at(a.delay_s - H).1;
            v + dv * (a.tau_s / (2.0 * H))
        };
        let fwd = ahead(&d.forward);
        let lat = ahead(&d.lateral);
        let forward = world_to_body_xy(fwd.x, fwd.y, psi).0;
        let left = world_to_body_xy(lat.x, lat.y, psi).1;
        let (s, c) = psi.sin_cos();
        Vec3::new(
            c * forward - s * left,
            s * forward + c * left,
            ahead(&d.vertical).z,
        ) * k
    }

    fn command(&self, e: &[f64; 4], yaw_deg: f64, ff: Vec3) -> BodyVelocity {
        let c = &self.config;
        let mut u: Vec<f64> = (0..4)
            .map(|i| c.gains.kp[i] * e[i] + c.gains.kd[i] * self.de_f[i])
            .collect();
        u[0] += ff.x;
        u[1] += ff.y;
        u[2] += ff.z;
        let body = world_to_body_xy(u[0], u[1], yaw_deg.to_radians());
        let horizontal = (body.0 * body.0 + body.1 * body.1).sqrt();
        let k = if horizontal > c.max_speed_m_s {
            c.max_speed_m_s / horizontal
        } else {
            1.0
        };
        BodyVelocity {
            body_m_s: Vec3::new(
                body.0 * k,
                body.1 * k,
                u[2].clamp(-c.max_vertical_m_s, c.max_vertical_m_s),
            ),
            yaw_rate_deg_s: u[3].clamp(-c.max_yaw_rate_deg_s, c.max_yaw_rate_deg_s),
        }
    }
}

/// `R(psi) * (x, y)` with `R(psi) = [[cos psi, sin psi], [-sin psi, cos psi]]`.
pub fn world_to_body_xy(x: f64, y: f64, psi_rad: f64) -> (f64, f64) {
    let (s, c) = psi_rad.sin_cos();
    (c * x + s * y, -s * x + c * y)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn yaw_error_wraps_at_plus_minus_180() {
        let t = Target {
            position_m: Vec3::ZERO,
            yaw_deg: 170.0,
        };
        // From -170 to +170 is 20 degrees clockwise, not 340 counter-clockwise.
        assert!(close(PdController::error(Vec3::ZERO, -170.0, &t)[3], -20.0));
        let t = Target {
            position_m: Vec3::ZERO,
            yaw_deg: -170.0,
        };
        assert!(close(PdController::error(Vec3::ZERO, 170.0, &t)[3], 20.0));
        let t = Target {
            position_m: Vec3::ZERO,
            yaw_deg: 180.0,
        };
        assert!(
            close(PdController::error(Vec3::ZERO, 0.0, &t)[3], 180.0),
            "the interval is (-180, 180]"
        );
        let t = Target {
            position_m: Vec3::ZERO,
            yaw_deg: 0.0,
        };
        assert!(close(PdController::error(Vec3::ZERO, 180.0, &t)[3], 180.0));
    }

    #[test]
    fn world_to_body_rotation_at_0_90_180() {
        let (x, y) = world_to_body_xy(1.0, 0.0, 0.0);
        assert!(close(x, 1.0) && close(y, 0.0));
        // Facing +y (yaw 90): world +x is to the drone's right, body -y.
        let (x, y) = world_to_body_xy(1.0, 0.0, 90f64.to_radians());
        assert!(close(x, 0.0) && close(y, -1.0));
        let (x, y) = world_to_body_xy(0.0, 1.0, 90f64.to_radians());
        assert!(close(x, 1.0) && close(y, 0.0));
        let (x, y) = world_to_body_xy(1.0, 0.0, 180f64.to_radians());
        assert!(close(x, -1.0) && close(y, 0.0));
    }

    fn pd_only(alpha: f64, beta: f64) -> PdController {
        let mut cfg = ControllerConfig {
            alpha,
            beta,
            max_speed_m_s: 100.0,
            max_vertical_m_s: 100.0,
            ..Default::default()
        };
        cfg.gains = Gains {
            kp: [1.0; 4],
            kd: [1.0; 4],
        };
        PdController::new(cfg)
    }

    #[test]
    fn the_derivative_filter_follows_the_seed_equation() {
        let mut c = pd_only(0.8, 0.2);
        let target = Target {
            position_m: Vec3::new(1.0, 0.0, 0.0),
            yaw_deg: 0.0,
        };
        // First step: no derivative yet. u = Kp * e.
        let u0 = c.update(0.0, Some((Vec3::ZERO, 0.0, 0.0)), &target);
        assert!(close(u0.body_m_s.x, 1.0));
        // Drone moves 0.1 m in 0.1 s: de = -1 m/s, de_f = 0.8*0 + 0.2*(-1) = -0.2.
        let u1 = c.update(0.1, Some((Vec3::new(0.1, 0.0, 0.0), 0.0, 0.0)), &target);
        assert!(close(u1.body_m_s.x, 0.9 - 0.2), "{u1:?}");
        // Again: de_f = 0.8*(-0.2) + 0.2*(-1) = -0.36.
        let u2 = c.update(0.2, Some((Vec3::new(0.2, 0.0, 0.0), 0.0, 0.0)), &target);
        assert!(close(u2.body_m_s.x, 0.8 - 0.36), "{u2:?}");
    }

    #[test]
    fn the_world_command_is_rotated_into_the_body_frame() {
        let mut c = pd_only(0.0, 0.0);
        let target = Target {
            position_m: Vec3::new(1.0, 0.0, 0.0),
            yaw_deg: 90.0,
        };
        let u = c.update(0.0, Some((Vec3::ZERO, 90.0, 0.0)), &target);
        // Facing +y, the target at +x is to the right: body -y, Tello stick a = right = +.
        assert!(close(u.body_m_s.x, 0.0) && close(u.body_m_s.y, -1.0));
        let drone = identify::Response::tello();
        let rc = drone.sticks_for(&u);
        assert_eq!(rc, [drone.lateral.stick_for(1.0).round() as i32, 0, 0, 0]);
        assert!(rc[0] > 50, "{rc:?}");
    }

    #[test]
    fn feedforward_looks_ahead_by_the_dead_time_and_zero_is_the_papers_controller() {
        let start = Target {
            position_m: Vec3::ZERO,
            yaw_deg: 0.0,
        };
        // A reference that starts moving along world x at 0.3 m/s 0.6 s from now.
        let moving = |offset_s: f64| {
            let v = if offset_s >= 0.6 { 0.3 } else { 0.0 };
            (start, Vec3::new(v, 0.0, 0.0))
        };
        let paper = ControllerConfig {
            velocity_feedforward: 0.0,
            ..Default::default()
        };
        let mut c = PdController::new(paper);
        let u = c.follow(0.0, Some((Vec3::ZERO, 0.0, 0.0)), &moving);
        assert_eq!(
            u,
            BodyVelocity::HOVER,
            "the paper's PD ignores the reference velocity"
        );
        // Facing +y, world +x is the drone's right: the lateral axis (0.7 s dead time) already
        // sees the motion, the forward one (0.5 s) would not; the command is -y in the body.
        let mut c = PdController::new(ControllerConfig::default());
        let u = c.follow(0.0, Some((Vec3::ZERO, 90.0, 0.0)), &moving);
        assert!(
            close(u.body_m_s.y, -0.3) && close(u.body_m_s.x, 0.0),
            "{u:?}"
        );
        let mut c = PdController::new(ControllerConfig::default());
        let u = c.follow(0.0, Some((Vec3::ZERO, 0.0, 0.0)), &moving);
        assert_eq!(
            u,
            BodyVelocity::HOVER,
            "forward looks only 0.5 s ahead: {u:?}"
        );
    }

    #[test]
    fn an_old_pose_is_compared_with_where_the_reference_was_then() {
        let cfg = ControllerConfig {
            velocity_feedforward: 0.0,
            ..Default::default()
        };
        // The reference moves at 0.3 m/s along x and is at x = 0.3 t; the pose, 0.2 s old, is
        // where the reference was 0.2 s ago: on track, no correction.
        let track = |offset_s: f64| {
            (
                Target {
                    position_m: Vec3::new(0.3 * (1.0 + offset_s), 0.0, 1.0),
                    yaw_deg: 0.0,
                },
                Vec3::new(0.3, 0.0, 0.0),
            )
        };
        let mut c = PdController::new(cfg);
        let u = c.follow(1.0, Some((Vec3::new(0.24, 0.0, 1.0), 0.0, 0.2)), &track);
        assert!(u.body_m_s.norm() < 1e-9, "{u:?}");
    }

    #[test]
    fn an_old_pose_is_carried_forward_by_the_commanded_motion() {
        let mut c = PdController::new(ControllerConfig {
            velocity_feedforward: 0.0,
            predict_latency: true,
            ..Default::default()
        });
        let far = Target {
            position_m: Vec3::new(10.0, 0.0, 1.0),
            yaw_deg: 0.0,
        };
        // Three seconds flying at the speed limit along x, facing +x, on fresh poses.
        let mut t = 0.0;
        while t < 3.0 {
            let u = c.follow(t, Some((Vec3::new(0.0, 0.0, 1.0), 0.0, 0.0)), &far);
            assert!(close(u.body_m_s.x, 0.6), "{u:?}");
            t += 1.0 / 30.0;
        }
        // The model has settled at 0.6 m/s: a pose 0.3 s older than the last tick is 0.18 m
        // behind the drone.
        let last = t - 1.0 / 30.0;
        let d = c.motion.since(last - 0.3);
        assert!((d[0] - 0.18).abs() < 0.025 && d[1].abs() < 1e-9, "{d:?}");
        // Two seconds after a hover command the model has mostly stopped (the dead time, then
        // the identified lag).
        let mut c2 = c.clone();
        for k in 1..=60 {
            c2.follow(last + k as f64 / 30.0, None, &far);
        }
        let d = c2.motion.since(last + 2.0 - 0.3);
        assert!(d[0] > 0.0 && d[0] < 0.05, "{d:?}");
    }

    #[test]
    fn the_default_gains_keep_their_margins_on_the_identified_tello_and_the_papers_do_not() {
        let cfg = ControllerConfig::default();
        let m = cfg.margins(0.17);
        for (i, m) in m.iter().enumerate() {
            assert!(
                m.phase_margin_deg >= 50.0 && m.gain_margin >= 2.5,
                "axis {i}: {m:?}"
            );
        }
        // The vertical axis is not identified: the gains hold 45 deg even if it is as slow as
        // the forward one.
        let slow_z = AxisLoop {
            kp: cfg.gains.kp[2],
            kd: cfg.gains.kd[2],
            alpha: cfg.alpha,
            beta: cfg.beta,
            rate_hz: cfg.rate_hz,
            pose_latency_s: 0.17,
        }
        .margins(&cfg.drone.forward);
        assert!(
            slow_z.phase_margin_deg >= 45.0 && slow_z.gain_margin >= 2.0,
            "{slow_z:?}"
        );
        let paper = ControllerConfig {
            gains: Gains {
                kp: [2.2, 2.2, 2.0, 2.0],
                kd: [0.25, 0.25, 0.2, 0.1],
            },
            ..Default::default()
        };
        let m = paper.margins(0.17);
        assert!(
            m[0].phase_margin_deg < 0.0 && m[0].gain_margin < 1.0,
            "{:?}",
            m[0]
        );
    }

    #[test]
    fn stale_or_missing_pose_means_hover() {
        let mut c = PdController::new(ControllerConfig::default());
        let target = Target {
            position_m: Vec3::new(1.0, 1.0, 1.0),
            yaw_deg: 45.0,
        };
        assert_eq!(c.update(0.0, None, &target), BodyVelocity::HOVER);
        assert_eq!(
            c.update(0.0, Some((Vec3::ZERO, 0.0, 1.01)), &target),
            BodyVelocity::HOVER
        );
        assert_ne!(
            c.update(0.0, Some((Vec3::ZERO, 0.0, 0.99)), &target),
            BodyVelocity::HOVER
        );
    }

    #[test]
    fn saturation_keeps_the_direction() {
        let mut c = PdController::new(ControllerConfig::default());
        let target = Target {
            position_m: Vec3::new(3.0, 4.0, 9.0),
            yaw_deg: 170.0,
        };
        let u = c.update(0.0, Some((Vec3::ZERO, 0.0, 0.0)), &target);
        let h = (u.body_m_s.x.powi(2) + u.body_m_s.y.powi(2)).sqrt();
        assert!(close(h, 0.6));
        assert!(close(u.body_m_s.x / u.body_m_s.y, 3.0 / 4.0));
        assert!(close(u.body_m_s.z, 0.5));
        assert!(close(u.yaw_rate_deg_s, 60.0));
        let rc = c.config.drone.sticks_for(&u);
        assert!(rc.iter().all(|v| (-100..=100).contains(v)));
        // Counter-clockwise yaw is a negative Tello yaw stick, sized to turn 60 deg/s.
        assert!(rc[3] < 0, "{rc:?}");
        let yaw = &c.config.drone.yaw;
        assert!(
            (yaw.steady(f64::from(rc[3])) + 60.0).abs() < yaw.gain_at(50.0),
            "{rc:?}"
        );
    }
}
