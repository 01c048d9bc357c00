//! Stability margins of one axis of the position loop, in the frequency domain: the PD
//! controller as the discrete filter it is (its derivative filter, at its rate, a half-period
//! hold), the pose's age, and the drone's identified response (dead time, first-order lag, an
//! integrator from velocity to position). A design tool: the default gains are chosen with it,
//! and a test holds them to their margins.

use identify::AxisResponse;

/// How far one axis is from oscillating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    /// Where the loop gain falls through 1.
    pub crossover_rad_s: f64,
    /// 180 deg plus the loop's phase at the crossover; negative: the loop is unstable.
    pub phase_margin_deg: f64,
    /// 1 / loop gain where the phase reaches -180 deg (below 1: unstable).
    pub gain_margin: f64,
}

impl Margins {
    /// The gain margin in decibels (`20 log10`; negative: unstable).
    pub fn gain_margin_db(&self) -> f64 {
        20.0 * self.gain_margin.log10()
    }
}

/// One axis's controller: gains, derivative filter `de_f = alpha de_f + beta de`, rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLoop {
    /// Proportional gain (1/s).
    pub kp: f64,
    /// Derivative gain (dimensionless).
    pub kd: f64,
    /// Derivative filter's memory: weight of the previous filtered derivative.
    pub alpha: f64,
    /// Derivative filter's weight of the new raw derivative.
    pub beta: f64,
    /// Control loop rate, Hz.
    pub rate_hz: f64,
    /// Age of the pose the controller acts on (the video path: about 0.17 s).
    pub pose_latency_s: f64,
}

#[derive(Clone, Copy)]
struct C(f64, f64);

impl C {
    fn div(self, o: C) -> C {
        let d = o.0 * o.0 + o.1 * o.1;
        C(
            (self.0 * o.0 + self.1 * o.1) / d,
            (self.1 * o.0 - self.0 * o.1) / d,
        )
    }
    fn abs(self) -> f64 {
        self.0.hypot(self.1)
    }
    fn arg(self) -> f64 {
        self.1.atan2(self.0)
    }
}

impl AxisLoop {
    /// The controller's response at `w`: `kp + kd * beta (1 - z^-1) / dt / (1 - alpha z^-1)`.
    fn controller(&self, w: f64) -> C {
        let dt = 1.0 / self.rate_hz;
        let zi = C((-w * dt).cos(), (-w * dt).sin());
        let num = C(1.0 - zi.0, -zi.1);
        let den = C(1.0 - self.alpha * zi.0, -self.alpha * zi.1);
        let d = num.div(den);
        C(
            self.kp + self.kd * self.beta / dt * d.0,
            self.kd * self.beta / dt * d.1,
        )
    }

    /// Loop gain and (unwrapped) phase at `w` with the drone answering as `drone`.
    fn open_loop(&self, drone: &AxisResponse, w: f64) -> (f64, f64) {
        let c = self.controller(w);
        let delay = drone.delay_s + self.pose_latency_s + 0.5 / self.rate_hz;
        // The stick map is inverted by the controller, so the plant's steady gain is 1.
        let plant_mag = 1.0 / (w * (1.0 + (w * drone.tau_s).powi(2)).sqrt());
        let plant_phase = -std::f64::consts::FRAC_PI_2 - (w * drone.tau_s).atan() - w * delay;
        (c.abs() * plant_mag, c.arg() + plant_phase)
    }

    /// Gain and phase margins against `drone`, by a fine sweep up to the Nyquist frequency.
    pub fn margins(&self, drone: &AxisResponse) -> Margins {
        let nyquist = std::f64::consts::PI * self.rate_hz;
        let (lo, hi) = (1e-3f64.ln(), nyquist.ln());
        let n = 20_000;
        let mut crossover = None;
        let mut phase_cross = None;
        let mut prev: Option<(f64, f64, f64)> = None;
        for k in 0..=n {
            let w = (lo + (hi - lo) * k as f64 / n as f64).exp();
            let (mag, ph) = self.open_loop(drone, w);
            if let Some((w0, m0, p0)) = prev {
                if crossover.is_none() && m0 >= 1.0 && mag < 1.0 {
                    let f = (m0.ln()) / (m0.ln() - mag.ln());
                    crossover = Some((w0 + f * (w - w0), p0 + f * (ph - p0)));
                }
                let pi = -std::f64::consts::PI;
                if phase_cross.is_none() && p0 >= pi && ph < pi {
                    let f = (p0 - pi) / (p0 - ph);
                    phase_cross = Some(m0 + f * (mag - m0));
                }
            }
            prev = Some((w, mag, ph));
        }
        let (crossover_rad_s, phase) = crossover.unwrap_or((0.0, -std::f64::consts::PI));
        Margins {
            crossover_rad_s,
            phase_margin_deg: 180.0 + phase.to_degrees(),
            gain_margin: phase_cross.map_or(f64::INFINITY, |m| 1.0 / m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(delay_s: f64, tau_s: f64) -> AxisResponse {
        AxisResponse {
            delay_s,
            tau_s,
            deadband: 0.0,
            gain: [0.01, 0.0],
        }
    }

    fn p_only(kp: f64) -> AxisLoop {
        AxisLoop {
            kp,
            kd: 0.0,
            alpha: 0.0,
            beta: 0.0,
            rate_hz: 1e6,
            pose_latency_s: 0.0,
        }
    }

    #[test]
    fn a_pure_delay_integrator_has_the_textbook_margins() {
        // L = k e^{-sT} / s: crossover at w = k, phase margin 90 deg - k T, and the phase reaches
        // -180 deg at w = pi / (2T), where the gain is 2 k T / pi.
        let (k, t) = (1.0, 0.5);
        let m = p_only(k).margins(&axis(t, 0.0));
        assert!((m.crossover_rad_s - k).abs() < 1e-3, "{m:?}");
        assert!(
            (m.phase_margin_deg - (90.0 - (k * t).to_degrees())).abs() < 0.1,
            "{m:?}"
        );
        let gm = std::f64::consts::PI / (2.0 * k * t);
        assert!((m.gain_margin - gm).abs() < 1e-3 * gm, "{m:?}");
    }

    #[test]
    fn a_lag_costs_phase_and_the_derivative_buys_it_back() {
        let drone = axis(0.5, 0.55);
        let p = p_only(0.8).margins(&drone);
        let lagless = p_only(0.8).margins(&axis(0.5, 0.0));
        assert!(p.phase_margin_deg < lagless.phase_margin_deg - 10.0);
        let pd = AxisLoop {
            kd: 0.4,
            alpha: 0.7,
            beta: 0.3,
            rate_hz: 30.0,
            ..p_only(0.8)
        }
        .margins(&drone);
        assert!(
            pd.phase_margin_deg > p.phase_margin_deg + 10.0,
            "{p:?} {pd:?}"
        );
    }
}
