//! A drone's response to stick input, identified from flight telemetry (sticks sent and the
//! drone's own state), and the model that comes out: per axis a dead time, a first-order time
//! constant, a stick-dependent gain and a deadband; the tilt that comes with horizontal sticks;
//! and the noise and drift of a hover. The model is written as TOML for the simulator to load.
//!
//! It owns the telemetry reader, the fit and its quality (R^2 of the simulated against the
//! logged response); it knows nothing of sockets, the simulator or the controller.

mod fit;
pub mod telemetry;

pub use fit::{evaluate, identify, r_squared, Identified, Quality};
pub use telemetry::{Log, Row};

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{log}:{line}: {why}")]
    Format {
        log: String,
        line: usize,
        why: String,
    },
    #[error("{0}")]
    Model(String),
}

/// How one axis answers its stick: after `delay_s`, a first-order approach (time constant
/// `tau_s`) to the steady value `sign(u) * max(|u| - deadband, 0) * (gain[0] + gain[1] * |u|)`,
/// `u` the stick (-100..=100). Units: m/s (forward, lateral) or deg/s (yaw) per stick unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisResponse {
    pub delay_s: f64,
    pub tau_s: f64,
    pub deadband: f64,
    pub gain: [f64; 2],
}

impl AxisResponse {
    /// The steady response to stick `u`.
    pub fn steady(&self, u: f64) -> f64 {
        let m = (u.abs() - self.deadband).max(0.0);
        u.signum() * m * (self.gain[0] + self.gain[1] * u.abs())
    }

    /// The steady response per stick unit at stick `u` (the gain a table quotes).
    pub fn gain_at(&self, u: f64) -> f64 {
        if u == 0.0 {
            0.0
        } else {
            self.steady(u) / u
        }
    }
}

/// Tilt while a horizontal stick is held: `deg_per_unit * u` after `delay_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TiltResponse {
    pub delay_s: f64,
    pub deg_per_unit: f64,
}

/// A hover with the sticks at zero.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HoverNoise {
    /// Standard deviation of each horizontal velocity about its slow mean.
    pub velocity_std_m_s: f64,
    /// The slow mean's typical size (95th percentile of a 5 s mean): wind and drift.
    pub drift_m_s: f64,
    /// Standard deviation of the height sensor's sample-to-sample noise.
    pub tof_std_m: f64,
}

/// The identified response of one drone model to `rc` sticks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// The logs it was identified from.
    pub from: Vec<String>,
    pub forward: AxisResponse,
    pub lateral: AxisResponse,
    pub yaw: AxisResponse,
    pub pitch: TiltResponse,
    pub roll: TiltResponse,
    pub hover: HoverNoise,
}

impl Response {
    pub fn to_toml(&self) -> Result<String, IdentifyError> {
        toml::to_string(self).map_err(|e| IdentifyError::Model(e.to_string()))
    }

    pub fn from_toml(text: &str) -> Result<Response, IdentifyError> {
        toml::from_str(text).map_err(|e| IdentifyError::Model(e.to_string()))
    }
}
