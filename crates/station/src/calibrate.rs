//! A drone's response identified from its telemetry logs (`airswarm calibrate`): the fit, how
//! well it explains each log (R^2, on the logs it was fitted on and on others it was not), and
//! the PD loop's margins on it, the shipped gains' and the paper's.

use crate::StationError;
use identify::{evaluate, identify, AxisResponse, FitQuality, Log};
use std::fmt::Write as _;
use std::path::PathBuf;

/// A fitted response and its scores.
pub struct Calibration {
    /// The identified response.
    pub response: identify::Response,
    /// Each log's R^2, and whether the model was fitted on it.
    pub scores: Vec<(FitQuality, bool)>,
}

/// Identifies the response from `logs` and scores it on them and on `checks`.
pub fn calibrate(logs: &[PathBuf], checks: &[PathBuf]) -> Result<Calibration, StationError> {
    let load = |paths: &[PathBuf]| -> Result<Vec<Log>, StationError> {
        paths
            .iter()
            .map(|p| {
                Log::load(p).map_err(|e| StationError::Options(format!("{}: {e}", p.display())))
            })
            .collect()
    };
    let (logs, checks) = (load(logs)?, load(checks)?);
    let fitted = identify(&logs)
        .map_err(|e| StationError::Options(format!("identifying the response: {e}")))?;
    let m = fitted.response;
    let scores = fitted
        .quality
        .iter()
        .cloned()
        .map(|q| (q, true))
        .chain(checks.iter().map(|l| (evaluate(&m, l), false)))
        .collect();
    Ok(Calibration {
        response: m,
        scores,
    })
}

fn r2(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

fn quality_json(q: &FitQuality, fitted: bool) -> serde_json::Value {
    serde_json::json!({
        "log": q.log, "fitted_on": fitted, "samples": q.samples,
        "r2": {
            "forward": q.forward, "lateral": q.lateral, "yaw": q.yaw, "pitch": q.pitch,
            "roll": q.roll
        }
    })
}

/// The age of a vision pose (the paper's video path): the loop is judged with it.
const VIDEO_LATENCY_S: f64 = 0.17;

/// The shipped gains and the paper's, each on the identified drone `m`.
fn gain_sets(m: &identify::Response) -> [(&'static str, control::ControllerConfig); 2] {
    let ours = control::ControllerConfig {
        drone: m.clone(),
        ..Default::default()
    };
    let paper = control::ControllerConfig {
        gains: control::Gains {
            kp: [2.2, 2.2, 2.0, 2.0],
            kd: [0.25, 0.25, 0.2, 0.1],
        },
        ..ours.clone()
    };
    [("default", ours), ("paper", paper)]
}

fn margins_table(m: &identify::Response, out: &mut String) {
    let _ = writeln!(
        out,
        "PD loop margins on this model, poses {:.0} ms old (x/y: the worse body axis; z: the assumed vertical)",
        VIDEO_LATENCY_S * 1000.0
    );
    let _ = writeln!(
        out,
        "{:<8} {:<5} {:>5} {:>5} {:>13} {:>11} {:>12}",
        "gains", "axis", "kp", "kd", "crossover", "phase", "gain margin"
    );
    for (name, c) in gain_sets(m) {
        for (i, (axis, a)) in ["x", "y", "z", "yaw"]
            .iter()
            .zip(c.margins(VIDEO_LATENCY_S))
            .enumerate()
        {
            let verdict = if a.phase_margin_deg <= 0.0 || a.gain_margin <= 1.0 {
                "  unstable"
            } else {
                ""
            };
            let _ = writeln!(
        out,
                "{name:<8} {axis:<5} {:>5.2} {:>5.2} {:>8.2} rad/s {:>7.1} deg {:>8.2} ({:+.1} dB){verdict}",
                c.gains.kp[i],
                c.gains.kd[i],
                a.crossover_rad_s,
                a.phase_margin_deg,
                a.gain_margin,
                a.gain_margin_db()
            );
        }
    }
}

impl Calibration {
    /// The model, the scores and the margins as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let (m, scores) = (&self.response, &self.scores);
        let margins: Vec<serde_json::Value> = gain_sets(m)
            .iter()
            .map(|(name, c)| {
                let axes: Vec<serde_json::Value> = c
                    .margins(VIDEO_LATENCY_S)
                    .iter()
                    .map(|a| {
                        serde_json::json!({ "crossover_rad_s": a.crossover_rad_s,
                        "phase_margin_deg": a.phase_margin_deg, "gain_margin": a.gain_margin })
                    })
                    .collect();
                serde_json::json!({
                    "gains": name, "kp": c.gains.kp, "kd": c.gains.kd, "x_y_z_yaw": axes
                })
            })
            .collect();
        let quality: Vec<_> = scores.iter().map(|(q, f)| quality_json(q, *f)).collect();
        serde_json::json!({ "model": m, "quality": quality, "margins": margins })
    }

    /// The fit, the scores and the margins as tables.
    pub fn describe(&self) -> String {
        let (m, scores) = (&self.response, &self.scores);
        let mut out = String::new();
        let _ = writeln!(out, "identified from {}", m.from.join(", "));
        out.push('\n');
        let _ = writeln!(
            out,
            "{:<8} {:>8} {:>7} {:>9} {:>10} {:>10} {:>10}  unit",
            "axis", "delay_s", "tau_s", "deadband", "gain@25", "gain@50", "gain@100"
        );
        let row = |out: &mut String, name: &str, a: &AxisResponse, unit: &str| {
            let _ = writeln!(
            out,
            "{name:<8} {:>8.2} {:>7.2} {:>9.0} {:>10.4} {:>10.4} {:>10.4}  {unit} per stick unit",
            a.delay_s,
            a.tau_s,
            a.deadband,
            a.gain_at(25.0),
            a.gain_at(50.0),
            a.gain_at(100.0)
        );
        };
        row(&mut out, "forward", &m.forward, "m/s");
        row(&mut out, "lateral", &m.lateral, "m/s");
        row(&mut out, "yaw", &m.yaw, "deg/s");
        let _ = writeln!(
            out,
            "tilt: pitch {:+.3} deg per forward unit after {:.1} s, \
         roll {:+.3} deg per right unit after {:.1} s",
            m.pitch.deg_per_unit, m.pitch.delay_s, m.roll.deg_per_unit, m.roll.delay_s
        );
        let _ = writeln!(
            out,
            "hover (sticks at 0): velocity noise {:.3} m/s, drift {:.3} m/s, ToF noise {:.3} m",
            m.hover.velocity_std_m_s, m.hover.drift_m_s, m.hover.tof_std_m
        );
        let _ = writeln!(
            out,
            "not identified: the vertical axis (the logs hold almost no vertical stick)"
        );
        out.push('\n');
        let _ = writeln!(
            out,
            "{:<50} {:>6} {:>8} {:>8} {:>8} {:>6} {:>6}",
            "R^2 of the simulated response", "fitted", "forward", "lateral", "yaw", "pitch", "roll"
        );
        for (q, f) in scores {
            let _ = writeln!(
                out,
                "{:<50} {:>6} {:>8} {:>8} {:>8} {:>6} {:>6}",
                q.log,
                if *f { "yes" } else { "no" },
                r2(q.forward),
                r2(q.lateral),
                r2(q.yaw),
                r2(q.pitch),
                r2(q.roll)
            );
        }
        out.push('\n');
        margins_table(m, &mut out);
        out
    }
}
