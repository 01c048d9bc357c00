//! What moves a hovering simulated drone besides its sticks, and what its sensors add: a slow
//! wind (drift) and quick gusts as two seeded Ornstein-Uhlenbeck velocities in the world plane,
//! noise on the ToF height and on the attitude in the state string. Sized from a real hover
//! (`identify::HoverNoise`); the velocity in the state string is already rounded to the real
//! drone's 0.1 m/s, so only the part of the logged noise that rounding does not explain is
//! motion.

use faults::Rng;
use geometry::Vec3;
use serde::Serialize;

/// Sizes and time scales of the disturbances.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Disturbance {
    /// Slow drift per horizontal axis: standard deviation and correlation time.
    pub wind_std_m_s: f64,
    /// The drift's correlation time.
    pub wind_tau_s: f64,
    /// Quick gusts per horizontal axis.
    pub gust_std_m_s: f64,
    /// The gusts' correlation time.
    pub gust_tau_s: f64,
    /// Noise of the state string's `tof` (before its centimetre rounding).
    pub tof_std_m: f64,
    /// Noise of the state string's pitch and roll (before their degree rounding).
    pub attitude_std_deg: f64,
}

/// Standard deviation of rounding to 0.1 m/s: 0.1 / sqrt(12).
const VELOCITY_ROUNDING_STD_M_S: f64 = 0.028_867_513;

impl Disturbance {
    /// From a hover identified on real flights. The drift's size is the 95th percentile of a
    /// 5 s mean there, about two standard deviations of a slow process.
    pub fn from_hover(h: &identify::HoverNoise) -> Disturbance {
        let motion = (h.velocity_std_m_s.powi(2) - VELOCITY_ROUNDING_STD_M_S.powi(2))
            .max(0.0)
            .sqrt();
        Disturbance {
            wind_std_m_s: h.drift_m_s / 2.0,
            wind_tau_s: 10.0,
            gust_std_m_s: motion,
            gust_tau_s: 0.5,
            tof_std_m: h.tof_std_m,
            attitude_std_deg: 0.5,
        }
    }
}

/// The disturbances' state for one drone.
#[derive(Debug, Clone)]
pub struct Weather {
    /// The disturbances' sizes and time scales.
    pub size: Disturbance,
    rng: Rng,
    wind: [f64; 2],
    gust: [f64; 2],
}

impl Weather {
    /// Starts with a wind drawn from its own distribution, so a drone drifts from the start.
    pub fn new(size: Disturbance, seed: u64) -> Weather {
        let mut rng = Rng::new(seed ^ 0x3A1D_5EED);
        let wind = [
            rng.gaussian() * size.wind_std_m_s,
            rng.gaussian() * size.wind_std_m_s,
        ];
        Weather {
            size,
            rng,
            wind,
            gust: [0.0; 2],
        }
    }

    /// Advances by `dt` (exact discretisation of each process); the world velocity it adds.
    pub fn step(&mut self, dt: f64) -> Vec3 {
        let s = self.size;
        let mut ou = |x: &mut [f64; 2], std: f64, tau: f64| {
            if tau <= 0.0 || std <= 0.0 {
                *x = [0.0; 2];
                return;
            }
            let a = (-dt / tau).exp();
            let k = std * (1.0 - a * a).sqrt();
            for c in x.iter_mut() {
                *c = a * *c + k * self.rng.gaussian();
            }
        };
        ou(&mut self.wind, s.wind_std_m_s, s.wind_tau_s);
        ou(&mut self.gust, s.gust_std_m_s, s.gust_tau_s);
        Vec3::new(
            self.wind[0] + self.gust[0],
            self.wind[1] + self.gust[1],
            0.0,
        )
    }

    /// One draw of the ToF height noise, m.
    pub fn tof_noise_m(&mut self) -> f64 {
        self.rng.gaussian() * self.size.tof_std_m
    }

    /// One draw of the pitch or roll noise, degrees.
    pub fn attitude_noise_deg(&mut self) -> f64 {
        self.rng.gaussian() * self.size.attitude_std_deg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_processes_have_the_sizes_they_were_given_and_repeat_with_the_seed() {
        let size = Disturbance {
            wind_std_m_s: 0.02,
            wind_tau_s: 10.0,
            gust_std_m_s: 0.017,
            gust_tau_s: 0.5,
            tof_std_m: 0.01,
            attitude_std_deg: 0.5,
        };
        let dt = 0.01;
        let run = |seed| {
            let mut w = Weather::new(size, seed);
            (0..200_000).map(|_| w.step(dt)).collect::<Vec<Vec3>>()
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a, run(8));
        let var = a.iter().map(|v| v.x * v.x).sum::<f64>() / a.len() as f64;
        let expected = size.wind_std_m_s.powi(2) + size.gust_std_m_s.powi(2);
        // 2000 s is 200 wind correlation times: the variance is within about 20 %.
        assert!((var / expected - 1.0).abs() < 0.3, "{var} vs {expected}");
        assert!(a.iter().all(|v| v.z == 0.0));
    }

    #[test]
    fn a_real_hover_gives_drift_and_gusts_without_the_rounding() {
        let d = Disturbance::from_hover(&identify::HoverNoise {
            velocity_std_m_s: 0.034,
            drift_m_s: 0.018,
            tof_std_m: 0.01,
        });
        assert!((d.gust_std_m_s - 0.018).abs() < 0.001, "{d:?}");
        assert!((d.wind_std_m_s - 0.009).abs() < 1e-9);
        let quiet = Disturbance::from_hover(&identify::HoverNoise {
            velocity_std_m_s: 0.02,
            drift_m_s: 0.0,
            tof_std_m: 0.0,
        });
        assert_eq!(quiet.gust_std_m_s, 0.0, "all of it is rounding");
    }
}
