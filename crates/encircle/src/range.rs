//! UWB-like range sensing: each pursuer measures its distance to the target at a fixed rate,
//! with Gaussian noise, a constant bias and random dropouts. This is the only thing a pursuer
//! learns about the target.

use faults::Rng;
use geometry::Vec3;
use serde::{Deserialize, Serialize};

/// The range sensor's model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangeConfig {
    /// Samples per second.
    pub rate_hz: f64,
    /// Standard deviation of one range.
    pub noise_m: f64,
    /// Added to every range (an uncalibrated antenna delay).
    pub bias_m: f64,
    /// Probability that a sample is lost.
    pub dropout: f64,
    /// Beyond this no range is returned.
    pub max_range_m: f64,
}

impl Default for RangeConfig {
    fn default() -> Self {
        RangeConfig {
            rate_hz: 20.0,
            noise_m: 0.05,
            bias_m: 0.0,
            dropout: 0.0,
            max_range_m: 30.0,
        }
    }
}

/// One pursuer's sensor.
#[derive(Debug, Clone)]
pub struct RangeSensor {
    cfg: RangeConfig,
    rng: Rng,
    next_s: f64,
    /// Samples that fell due.
    pub taken: u64,
    /// Of those, the ones lost (dropout or beyond `max_range_m`).
    pub dropped: u64,
}

impl RangeSensor {
    /// The first sample falls at a seeded phase within the first period, so that sensors of
    /// different pursuers do not sample in lockstep.
    pub fn new(cfg: RangeConfig, seed: u64) -> RangeSensor {
        let mut rng = Rng::new(seed);
        let next_s = rng.unit() / cfg.rate_hz.max(1e-3);
        RangeSensor {
            cfg,
            rng,
            next_s,
            taken: 0,
            dropped: 0,
        }
    }

    /// The range measured at `t_s` if a sample is due and survives, from the true positions.
    pub fn poll(&mut self, t_s: f64, sensor_m: Vec3, target_m: Vec3) -> Option<f64> {
        if t_s < self.next_s {
            return None;
        }
        let period = 1.0 / self.cfg.rate_hz.max(1e-3);
        // A late poll takes one sample, as a sensor that was not read in time would.
        self.next_s = (self.next_s + period).max(t_s + 0.5 * period);
        self.taken += 1;
        let d = (target_m - sensor_m).norm();
        if self.rng.unit() < self.cfg.dropout || d > self.cfg.max_range_m {
            self.dropped += 1;
            return None;
        }
        Some((d + self.cfg.bias_m + self.cfg.noise_m * self.rng.gaussian()).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_noise_bias_and_dropouts_are_as_configured() {
        let cfg = RangeConfig {
            rate_hz: 20.0,
            noise_m: 0.05,
            bias_m: 0.1,
            dropout: 0.2,
            max_range_m: 30.0,
        };
        let mut s = RangeSensor::new(cfg, 3);
        let (q, p) = (Vec3::ZERO, Vec3::new(3.0, 4.0, 0.0));
        let mut got = Vec::new();
        let mut t = 0.0;
        while t < 100.0 {
            if let Some(r) = s.poll(t, q, p) {
                got.push(r);
            }
            t += 0.005;
        }
        assert_eq!(s.taken, 2000);
        let loss = s.dropped as f64 / s.taken as f64;
        assert!((loss - 0.2).abs() < 0.03, "{loss}");
        let mean = got.iter().sum::<f64>() / got.len() as f64;
        let sd = (got.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / got.len() as f64).sqrt();
        assert!((mean - 5.1).abs() < 0.01, "{mean}");
        assert!((sd - 0.05).abs() < 0.005, "{sd}");
    }
}
