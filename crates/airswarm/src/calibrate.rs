//! `airswarm calibrate LOG... [--check LOG...] [--out MODEL.toml] [--json]`: identifies the
//! drone's response to stick input from telemetry logs (`identify`), prints the fit and how well
//! it explains each log (R^2, on the logs it was fitted on and on the `--check` ones it was not),
//! and writes the model for the simulator.

use anyhow::{Context, Result};
use clap::Args;
use identify::{evaluate, identify, AxisResponse, Log, Quality};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Telemetry logs to fit on (CSV: timestamp, trackMode, Uyaw, Uz, Ux, Uy, pitch, roll, yaw,
    /// vx, vy, vz, tof, ...).
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Logs to score the model on without fitting on them.
    #[arg(long)]
    pub check: Vec<PathBuf>,
    /// Where to write the model (TOML).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the model and the scores as JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

fn load(paths: &[PathBuf]) -> Result<Vec<Log>> {
    paths
        .iter()
        .map(|p| Log::load(p).map_err(anyhow::Error::from))
        .collect()
}

fn r2(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

fn quality_json(q: &Quality, fitted: bool) -> serde_json::Value {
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

fn margins_table(m: &identify::Response) {
    println!(
        "PD loop margins on this model, poses {:.0} ms old (x/y: the worse body axis; z: the assumed vertical)",
        VIDEO_LATENCY_S * 1000.0
    );
    println!(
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
            println!(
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

pub fn run(args: CalibrateArgs) -> Result<()> {
    let logs = load(&args.logs)?;
    let checks = load(&args.check)?;
    let fitted = identify(&logs).context("identifying the response")?;
    let m = &fitted.response;
    let scores: Vec<(Quality, bool)> = fitted
        .quality
        .iter()
        .cloned()
        .map(|q| (q, true))
        .chain(checks.iter().map(|l| (evaluate(m, l), false)))
        .collect();
    if let Some(out) = &args.out {
        std::fs::write(out, m.to_toml()?).with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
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
        let j = serde_json::json!({ "model": m, "quality": quality, "margins": margins });
        println!("{}", serde_json::to_string_pretty(&j)?);
        return Ok(());
    }
    println!("identified from {}", m.from.join(", "));
    println!();
    println!(
        "{:<8} {:>8} {:>7} {:>9} {:>10} {:>10} {:>10}  unit",
        "axis", "delay_s", "tau_s", "deadband", "gain@25", "gain@50", "gain@100"
    );
    let row = |name: &str, a: &AxisResponse, unit: &str| {
        println!(
            "{name:<8} {:>8.2} {:>7.2} {:>9.0} {:>10.4} {:>10.4} {:>10.4}  {unit} per stick unit",
            a.delay_s,
            a.tau_s,
            a.deadband,
            a.gain_at(25.0),
            a.gain_at(50.0),
            a.gain_at(100.0)
        );
    };
    row("forward", &m.forward, "m/s");
    row("lateral", &m.lateral, "m/s");
    row("yaw", &m.yaw, "deg/s");
    println!(
        "tilt: pitch {:+.3} deg per forward unit after {:.1} s, \
         roll {:+.3} deg per right unit after {:.1} s",
        m.pitch.deg_per_unit, m.pitch.delay_s, m.roll.deg_per_unit, m.roll.delay_s
    );
    println!(
        "hover (sticks at 0): velocity noise {:.3} m/s, drift {:.3} m/s, ToF noise {:.3} m",
        m.hover.velocity_std_m_s, m.hover.drift_m_s, m.hover.tof_std_m
    );
    println!("not identified: the vertical axis (the logs hold almost no vertical stick)");
    println!();
    println!(
        "{:<50} {:>6} {:>8} {:>8} {:>8} {:>6} {:>6}",
        "R^2 of the simulated response", "fitted", "forward", "lateral", "yaw", "pitch", "roll"
    );
    for (q, f) in &scores {
        println!(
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
    println!();
    margins_table(m);
    if let Some(out) = &args.out {
        println!("model written to {}", out.display());
    }
    Ok(())
}
