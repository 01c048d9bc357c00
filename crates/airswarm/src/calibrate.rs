//! `airswarm calibrate LOG... [--check LOG...] [--out MODEL.toml] [--json]`: the fit of
//! [`station::calibrate`] printed and its model written for the simulator.

use anyhow::{Context, Result};
use clap::Args;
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

pub fn run(args: CalibrateArgs) -> Result<()> {
    let c = station::calibrate::calibrate(&args.logs, &args.check)?;
    if let Some(out) = &args.out {
        std::fs::write(out, c.response.to_toml()?)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&c.to_json())?);
        return Ok(());
    }
    print!("{}", c.describe());
    if let Some(out) = &args.out {
        println!("model written to {}", out.display());
    }
    Ok(())
}
