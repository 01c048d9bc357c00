//! A simulated drone's `rc` response from an identified model (`identify::Response`, written by
//! `airswarm calibrate`): each horizontal axis and yaw answers its stick after its dead time, with
//! its own first-order lag and stick-dependent gain and deadband; the drone tilts in proportion
//! to a held stick. The vertical axis is not in the model (the logs do not identify it).

use geometry::BodyVelocity;
use identify::{AxisResponse, Response};
use std::collections::VecDeque;

/// The sticks as they arrive, and the body-frame response state.
#[derive(Debug, Clone)]
pub struct RcResponse {
    model: Response,
    /// (time, `rc a b c d`), oldest first; enough history for the longest dead time.
    sticks: VecDeque<(f64, [f64; 4])>,
    /// Right m/s, forward m/s, up m/s, clockwise deg/s: the order of the `rc` sticks.
    body: [f64; 4],
}

impl RcResponse {
    /// At rest, with no sticks received yet.
    pub fn new(model: Response) -> RcResponse {
        RcResponse {
            model,
            sticks: VecDeque::new(),
            body: [0.0; 4],
        }
    }

    fn longest_delay_s(&self) -> f64 {
        let m = &self.model;
        [
            m.forward.delay_s,
            m.lateral.delay_s,
            m.yaw.delay_s,
            m.vertical.delay_s,
            m.pitch.delay_s,
            m.roll.delay_s,
        ]
        .into_iter()
        .fold(0.0, f64::max)
    }

    /// New sticks at `now_s`.
    pub fn set(&mut self, now_s: f64, rc: [i32; 4]) {
        self.sticks.push_back((now_s, rc.map(f64::from)));
        // Keep the newest entry older than the longest delay: it is still in effect then.
        let horizon = now_s - self.longest_delay_s() - 0.5;
        while self.sticks.len() > 1 && self.sticks[1].0 <= horizon {
            self.sticks.pop_front();
        }
    }

    /// A manoeuvre or the motors took over: no stick, no motion of the drone's own.
    pub fn reset(&mut self, now_s: f64) {
        self.sticks.clear();
        self.sticks.push_back((now_s, [0.0; 4]));
        self.body = [0.0; 4];
    }

    /// Stick `i` in effect at time `t`.
    fn stick_at(&self, t: f64, i: usize) -> f64 {
        self.sticks
            .iter()
            .rev()
            .find(|(at, _)| *at <= t)
            .map_or(0.0, |(_, s)| s[i])
    }

    /// Advances the response by `dt` to `now_s`: the body velocity it gives.
    pub fn step(&mut self, now_s: f64, dt: f64) -> BodyVelocity {
        let m = &self.model;
        let axes: [&AxisResponse; 4] = [&m.lateral, &m.forward, &m.vertical, &m.yaw];
        let mut next = self.body;
        for (k, a) in axes.into_iter().enumerate() {
            let target = a.steady(self.stick_at(now_s - dt - a.delay_s, k));
            next[k] += (1.0 - (-dt / a.tau_s.max(1e-3)).exp()) * (target - next[k]);
        }
        self.body = next;
        BodyVelocity::from_tello_axes([next[0], next[1], next[2]], next[3])
    }

    /// Whether the model says how the drone tilts with its sticks.
    pub fn tilts(&self) -> bool {
        self.model.pitch.deg_per_unit != 0.0 || self.model.roll.deg_per_unit != 0.0
    }

    /// Pitch and roll (the Tello's signs) from the sticks held a tilt delay ago.
    pub fn tilt_deg(&self, now_s: f64) -> (f64, f64) {
        let m = &self.model;
        (
            m.pitch.deg_per_unit * self.stick_at(now_s - m.pitch.delay_s, 1),
            m.roll.deg_per_unit * self.stick_at(now_s - m.roll.delay_s, 0),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use identify::{HoverNoise, TiltResponse};

    fn model() -> Response {
        let axis = |delay_s, tau_s, deadband, g0| AxisResponse {
            delay_s,
            tau_s,
            deadband,
            gain: [g0, 0.0],
        };
        Response {
            from: vec![],
            forward: axis(0.5, 0.6, 0.0, 0.01),
            lateral: axis(0.7, 0.7, 0.0, 0.01),
            yaw: axis(0.1, 0.15, 4.0, 0.5),
            vertical: Response::ASSUMED_VERTICAL,
            pitch: TiltResponse {
                delay_s: 0.4,
                deg_per_unit: -0.1,
            },
            roll: TiltResponse {
                delay_s: 0.3,
                deg_per_unit: 0.15,
            },
            hover: HoverNoise {
                velocity_std_m_s: 0.0,
                drift_m_s: 0.0,
                tof_std_m: 0.0,
            },
        }
    }

    #[test]
    fn a_stick_acts_after_its_dead_time_then_approaches_its_gain() {
        let mut r = RcResponse::new(model());
        r.set(0.0, [0, 50, 0, 3]);
        let dt = 0.01;
        let mut v = BodyVelocity::default();
        let mut moved_at = None;
        for k in 1..=500 {
            let t = k as f64 * dt;
            v = r.step(t, dt);
            if moved_at.is_none() && v.body_m_s.x > 0.0 {
                moved_at = Some(t);
            }
        }
        // Nothing for 0.5 s, then 63 % of 0.5 m/s within one time constant; nearly all by 5 s.
        assert!((moved_at.unwrap() - 0.51).abs() < 0.02, "{moved_at:?}");
        let l = v.body_m_s;
        assert!(
            (l.x - 0.5).abs() < 0.01 && l.y == 0.0 && l.z == 0.0,
            "{v:?}"
        );
        // A yaw stick inside the deadband turns nothing.
        assert_eq!(v.yaw_rate_deg_s, 0.0);
        assert_eq!(r.tilt_deg(5.0), (-5.0, 0.0));
        r.reset(5.0);
        assert_eq!(r.step(5.01, 0.01), BodyVelocity::default());
    }

    #[test]
    fn old_sticks_are_forgotten_but_the_one_in_effect_is_kept() {
        let mut r = RcResponse::new(model());
        for k in 0..1000 {
            r.set(k as f64 * 0.1, [0, k % 100, 0, 0]);
        }
        assert!(r.sticks.len() < 20, "{}", r.sticks.len());
        // Between the sticks set at 99.4 s and 99.5 s, the first is in effect.
        assert_eq!(r.stick_at(99.45, 1), 94.0);
    }
}
