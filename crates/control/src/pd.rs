//! The paper's PD position controller.
//!
//! With `p = (x, y, z)` and yaw `psi` of the drone in the world frame and `p_d`, `psi_d` the
//! reference:
//! - error `e = (p_d - p, wrap(psi_d - psi))`, the yaw error wrapped into (-180, 180] degrees;
//! - derivative `de(t) = (e(t) - e(t-1)) / dt`, filtered: `de_f(t) = alpha * de_f(t-1) + beta * de(t)`;
//! - per-axis `u = Kp * e + Kd * de_f` for x, y, z and yaw, in the world frame;
//! - x and y rotated into the body frame by `R(psi) = [[cos psi, sin psi], [-sin psi, cos psi]]`;
//! - the result saturated (horizontal speed as a vector, so the direction is kept) and sent as
//!   `rc`. A pose older than `pose_timeout_s` gives zero velocity (hover); no pose, no motion.
//!
//! Frames are those of [`geometry`]: world z up, body x forward and y left, yaw counter-clockwise.

use geometry::{wrap_deg, Vec3};
use serde::Deserialize;

/// Per-axis gains for x, y, z (1/s and dimensionless) and yaw.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    pub kp: [f64; 4],
    pub kd: [f64; 4],
}

/// Everything that tunes the controller; all of it may change while flying.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    pub gains: Gains,
    /// Derivative filter: `de_f = alpha * de_f + beta * de`.
    pub alpha: f64,
    pub beta: f64,
    pub max_speed_m_s: f64,
    pub max_vertical_m_s: f64,
    pub max_yaw_rate_deg_s: f64,
    pub rate_hz: f64,
    /// Poses older than this give zero velocity.
    pub pose_timeout_s: f64,
    /// Speeds that full stick (`rc` 100) commands.
    pub rc_full_speed_m_s: f64,
    pub rc_full_vertical_m_s: f64,
    pub rc_full_yaw_deg_s: f64,
    /// Gain on the reference velocity added to the world-frame command before rotation. 0 is
    /// the paper's controller exactly; 1 removes the lag of a pure PD behind a moving reference.
    pub velocity_feedforward: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            gains: Gains {
                kp: [2.2, 2.2, 2.0, 2.0],
                kd: [0.25, 0.25, 0.2, 0.1],
            },
            alpha: 0.7,
            beta: 0.3,
            max_speed_m_s: 0.6,
            max_vertical_m_s: 0.5,
            max_yaw_rate_deg_s: 60.0,
            rate_hz: 30.0,
            pose_timeout_s: 1.0,
            rc_full_speed_m_s: 1.0,
            rc_full_vertical_m_s: 0.8,
            rc_full_yaw_deg_s: 100.0,
            velocity_feedforward: 0.0,
        }
    }
}

/// Where the drone should be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub position_m: Vec3,
    pub yaw_deg: f64,
}

/// A velocity in the body frame (x forward, y left, z up) and a yaw rate (counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocityCommand {
    pub body_m_s: Vec3,
    pub yaw_rate_deg_s: f64,
}

impl VelocityCommand {
    pub const HOVER: VelocityCommand = VelocityCommand {
        body_m_s: Vec3::ZERO,
        yaw_rate_deg_s: 0.0,
    };

    /// The Tello's `rc a b c d`: a = right, b = forward, c = up, d = clockwise, each -100..=100.
    pub fn to_rc(&self, cfg: &ControllerConfig) -> [i32; 4] {
        let stick = |v: f64, full: f64| ((v / full) * 100.0).round().clamp(-100.0, 100.0) as i32;
        [
            stick(-self.body_m_s.y, cfg.rc_full_speed_m_s),
            stick(self.body_m_s.x, cfg.rc_full_speed_m_s),
            stick(self.body_m_s.z, cfg.rc_full_vertical_m_s),
            stick(-self.yaw_rate_deg_s, cfg.rc_full_yaw_deg_s),
        ]
    }
}

/// One drone's controller and its filter state.
#[derive(Debug, Clone)]
pub struct PdController {
    pub config: ControllerConfig,
    last: Option<(f64, [f64; 4])>,
    de_f: [f64; 4],
}

impl PdController {
    pub fn new(config: ControllerConfig) -> PdController {
        PdController {
            config,
            last: None,
            de_f: [0.0; 4],
        }
    }

    /// Forgets the derivative history (after a pause, so no spike follows).
    pub fn reset(&mut self) {
        self.last = None;
        self.de_f = [0.0; 4];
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
    ) -> VelocityCommand {
        self.update_moving(t_s, pose, target, Vec3::ZERO)
    }

    /// As [`PdController::update`], for a reference moving at `reference_velocity_m_s` (world
    /// frame), used only through `velocity_feedforward`.
    pub fn update_moving(
        &mut self,
        t_s: f64,
        pose: Option<(Vec3, f64, f64)>,
        target: &Target,
        reference_velocity_m_s: Vec3,
    ) -> VelocityCommand {
        let ff = reference_velocity_m_s * self.config.velocity_feedforward;
        let Some((position_m, yaw_deg, age_s)) = pose else {
            self.reset();
            return VelocityCommand::HOVER;
        };
        if age_s > self.config.pose_timeout_s {
            self.reset();
            return VelocityCommand::HOVER;
        }
        let e = Self::error(position_m, yaw_deg, target);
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
            Some((t0, _)) if t_s <= t0 => return self.command(&e, yaw_deg, ff),
            _ => self.de_f = [0.0; 4],
        }
        self.last = Some((t_s, e));
        self.command(&e, yaw_deg, ff)
    }

    fn command(&self, e: &[f64; 4], yaw_deg: f64, ff: Vec3) -> VelocityCommand {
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
        VelocityCommand {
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
        let rc = u.to_rc(&ControllerConfig::default());
        assert_eq!(rc, [100, 0, 0, 0]);
    }

    #[test]
    fn feedforward_is_off_by_default_and_adds_the_reference_velocity() {
        let target = Target {
            position_m: Vec3::ZERO,
            yaw_deg: 0.0,
        };
        let mut c = PdController::new(ControllerConfig::default());
        let u = c.update_moving(
            0.0,
            Some((Vec3::ZERO, 0.0, 0.0)),
            &target,
            Vec3::new(0.3, 0.0, 0.0),
        );
        assert_eq!(
            u,
            VelocityCommand::HOVER,
            "the paper's controller ignores the reference velocity"
        );
        let mut c = PdController::new(ControllerConfig {
            velocity_feedforward: 1.0,
            ..Default::default()
        });
        let u = c.update_moving(
            0.0,
            Some((Vec3::ZERO, 90.0, 0.0)),
            &target,
            Vec3::new(0.3, 0.0, 0.0),
        );
        assert!(
            close(u.body_m_s.y, -0.3) && close(u.body_m_s.x, 0.0),
            "{u:?}"
        );
    }

    #[test]
    fn stale_or_missing_pose_means_hover() {
        let mut c = PdController::new(ControllerConfig::default());
        let target = Target {
            position_m: Vec3::new(1.0, 1.0, 1.0),
            yaw_deg: 45.0,
        };
        assert_eq!(c.update(0.0, None, &target), VelocityCommand::HOVER);
        assert_eq!(
            c.update(0.0, Some((Vec3::ZERO, 0.0, 1.01)), &target),
            VelocityCommand::HOVER
        );
        assert_ne!(
            c.update(0.0, Some((Vec3::ZERO, 0.0, 0.99)), &target),
            VelocityCommand::HOVER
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
        let rc = u.to_rc(&c.config);
        assert!(rc.iter().all(|v| (-100..=100).contains(v)));
        assert_eq!(
            rc[3], -60,
            "counter-clockwise yaw is a negative Tello yaw stick"
        );
    }
}
