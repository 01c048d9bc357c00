//! A drone's response to stick input, identified from flight telemetry (sticks sent and the
//! drone's own state), and the model that comes out: per axis a dead time, a first-order time
//! constant, a stick-dependent gain and a deadband; the tilt that comes with horizontal sticks;
//! and the noise and drift of a hover. The model is written as TOML for the simulator to load.
//!
//! It owns the telemetry reader, the fit and its quality (R^2 of the simulated against the
//! logged response); it knows nothing of sockets, the simulator or the controller.

#![warn(missing_docs)]

mod fit;
pub mod telemetry;

pub use fit::{evaluate, identify, r_squared, FitQuality, Identified};
pub use telemetry::{Log, TelemetryRow};

use serde::{Deserialize, Serialize};

/// Why telemetry could not be read or a model not converted.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A telemetry log that is not the CSV expected, or too short to identify anything.
    #[error("{log}:{line}: {why}")]
    Format {
        /// The log's name.
        log: String,
        /// The line, from 1.
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// A model that does not convert to or from TOML (the reason).
    #[error("{0}")]
    Model(String),
}

/// How one axis answers its stick: after `delay_s`, a first-order approach (time constant
/// `tau_s`) to the steady value `sign(u) * max(|u| - deadband, 0) * (gain[0] + gain[1] * |u|)`,
/// `u` the stick (-100..=100). Units: m/s (forward, lateral) or deg/s (yaw) per stick unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisResponse {
    /// Dead time before the stick takes effect, s.
    pub delay_s: f64,
    /// First-order time constant of the approach, s.
    pub tau_s: f64,
    /// Stick units about zero that do nothing (0..100).
    pub deadband: f64,
    /// `[g0, g1]`: beyond the deadband, the response per stick unit is `g0 + g1 * |u|` (units
    /// above).
    pub gain: [f64; 2],
}

impl AxisResponse {
    /// The steady response to stick `u`.
    pub fn steady(&self, u: f64) -> f64 {
        let m = (u.abs() - self.deadband).max(0.0);
        u.signum() * m * (self.gain[0] + self.gain[1] * u.abs())
    }

    /// The stick whose steady response is `value`: the inverse of [`AxisResponse::steady`],
    /// saturated at full stick. Below `RAMP` of the response the stick ramps from 0 to the
    /// deadband's edge instead of jumping there, so a controller's tiny corrections around zero
    /// do not flick the stick across the deadband.
    pub fn stick_for(&self, value: f64) -> f64 {
        const RAMP: f64 = 0.01;
        let v = value.abs();
        let full = self.steady(100.0);
        if v >= full {
            return 100.0 * value.signum();
        }
        let (g0, g1, db) = (self.gain[0], self.gain[1], self.deadband);
        // (m) * (g0 + g1 * (m + db)) = v with m = |u| - db: a quadratic in m.
        let (a, b) = (g1, g0 + g1 * db);
        let m_of = |v: f64| {
            if a.abs() < 1e-12 {
                if b > 0.0 {
                    v / b
                } else {
                    0.0
                }
            } else {
                (-b + (b * b + 4.0 * a * v).sqrt()) / (2.0 * a)
            }
        };
        let stick = if v < RAMP && db > 0.0 {
            (db + m_of(RAMP)) * v / RAMP
        } else {
            db + m_of(v)
        };
        stick.min(100.0) * value.signum()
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
    /// Dead time before the tilt follows the stick, s.
    pub delay_s: f64,
    /// Tilt per stick unit, degrees.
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
    /// Forward velocity (body x, m/s) against the forward stick.
    pub forward: AxisResponse,
    /// Rightward velocity (body, m/s) against the right stick.
    pub lateral: AxisResponse,
    /// Clockwise yaw rate (deg/s) against the yaw stick.
    pub yaw: AxisResponse,
    /// Not identified (the logs hold almost no vertical stick): an assumption, written down so
    /// the simulator and the controller share it. See [`Response::ASSUMED_VERTICAL`].
    #[serde(default = "assumed_vertical")]
    pub vertical: AxisResponse,
    /// Pitch while the forward stick is held.
    pub pitch: TiltResponse,
    /// Roll while the right stick is held.
    pub roll: TiltResponse,
    /// How a hover with the sticks at zero wanders.
    pub hover: HoverNoise,
}

fn assumed_vertical() -> AxisResponse {
    Response::ASSUMED_VERTICAL
}

/// The model shipped as the simulator's and the controller's Tello: `airswarm calibrate` on the
/// tracking flight in `shared/data/tello-telemetry` (a test refits it and compares).
const TELLO_TOML: &str = include_str!("../tello.toml");

impl Response {
    /// The vertical axis the simulator always had: 0.8 m/s at full stick, a 0.25 s lag, no dead
    /// time or deadband.
    pub const ASSUMED_VERTICAL: AxisResponse = AxisResponse {
        delay_s: 0.0,
        tau_s: 0.25,
        deadband: 0.0,
        gain: [0.008, 0.0],
    };

    /// The drone the simulator had before identification: every axis a 0.25 s first-order lag
    /// with no dead time or deadband, linear sticks (1 m/s, 0.8 m/s, 100 deg/s at full), no
    /// tilt and a perfectly still hover. For tests that need exact motion.
    pub fn ideal() -> Response {
        let lag = |full: f64| AxisResponse {
            delay_s: 0.0,
            tau_s: 0.25,
            deadband: 0.0,
            gain: [full / 100.0, 0.0],
        };
        let level = TiltResponse {
            delay_s: 0.0,
            deg_per_unit: 0.0,
        };
        Response {
            from: vec!["ideal".into()],
            forward: lag(1.0),
            lateral: lag(1.0),
            yaw: lag(100.0),
            vertical: Response::ASSUMED_VERTICAL,
            pitch: level,
            roll: level,
            hover: HoverNoise {
                velocity_std_m_s: 0.0,
                drift_m_s: 0.0,
                tof_std_m: 0.0,
            },
        }
    }

    /// The Tello as identified from the real flights (the shipped `tello.toml`).
    /// Parsed once: every controller and simulated drone starts from it.
    pub fn tello() -> Response {
        static TELLO: std::sync::OnceLock<Response> = std::sync::OnceLock::new();
        TELLO
            .get_or_init(|| match Response::from_toml(TELLO_TOML) {
                Ok(r) => r,
                // The file is part of this crate and a unit test parses it.
                Err(e) => unreachable!("the shipped tello.toml does not parse: {e}"),
            })
            .clone()
    }

    /// The sticks for a body velocity, through the inverse of each axis's response (deadband
    /// and all): `[right, forward, up, clockwise]`, each -100..=100, the order of the Tello's
    /// `rc` and of ARSDK's PCMD percentages.
    pub fn sticks_for(&self, v: &geometry::BodyVelocity) -> [i32; 4] {
        let ([right, forward, up], clockwise) = v.to_tello_axes();
        let stick = |a: &AxisResponse, value: f64| a.stick_for(value).round() as i32;
        [
            stick(&self.lateral, right),
            stick(&self.forward, forward),
            stick(&self.vertical, up),
            stick(&self.yaw, clockwise),
        ]
    }

    /// The model as TOML, the form of `tello.toml` that the simulator loads.
    pub fn to_toml(&self) -> Result<String, IdentifyError> {
        toml::to_string(self).map_err(|e| IdentifyError::Model(e.to_string()))
    }

    /// A model from its TOML file (as `airswarm calibrate --out` writes it).
    pub fn load(path: &std::path::Path) -> Result<Response, IdentifyError> {
        let text = std::fs::read_to_string(path).map_err(|source| IdentifyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Response::from_toml(&text).map_err(|e| {
            IdentifyError::Model(format!("{}: not a response model: {e}", path.display()))
        })
    }

    /// A model from its TOML; without a `[vertical]` table it takes
    /// [`Response::ASSUMED_VERTICAL`].
    pub fn from_toml(text: &str) -> Result<Response, IdentifyError> {
        toml::from_str(text).map_err(|e| IdentifyError::Model(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stick_for_a_response_is_its_inverse_with_a_ramp_through_the_deadband() {
        let m = Response::tello();
        for a in [m.forward, m.lateral, m.yaw, m.vertical] {
            let full = a.steady(100.0);
            for k in 1..=99 {
                let v = full * k as f64 / 100.0;
                if v < 0.01 {
                    continue;
                }
                for v in [v, -v] {
                    let u = a.stick_for(v);
                    assert!((a.steady(u) - v).abs() < 1e-9, "{a:?} {v} -> {u}");
                }
            }
            assert_eq!(a.stick_for(10.0 * full), 100.0);
            assert_eq!(a.stick_for(-10.0 * full), -100.0);
            assert_eq!(a.stick_for(0.0), 0.0);
            // Inside the ramp the stick shrinks with the request instead of jumping to the edge.
            let small = a.stick_for(0.002);
            assert!(small > 0.0 && small < a.deadband.max(1.0), "{a:?} {small}");
        }
    }

    #[test]
    fn a_model_without_a_vertical_axis_gets_the_assumed_one() {
        let text = Response::tello().to_toml().unwrap();
        let cut: String = text
            .split("\n[")
            .filter(|t| !t.starts_with("vertical]"))
            .collect::<Vec<_>>()
            .join("\n[");
        assert!(!cut.contains("[vertical]"));
        let r = Response::from_toml(&cut).unwrap();
        assert_eq!(r.vertical, Response::ASSUMED_VERTICAL);
    }
}
