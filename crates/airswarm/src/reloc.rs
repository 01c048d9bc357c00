//! `airswarm reloc eval`: a recording's pictures relocalized against a map and scored
//! ([`mapping::relocalization::evaluate`]).

use anyhow::Result;
use clap::{Args, Subcommand};
use eval::trajectory::Alignment;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RelocArgs {
    #[command(subcommand)]
    pub action: RelocAction,
}

#[derive(Subcommand, Debug)]
pub enum RelocAction {
    /// Relocalize each selected image against a map and score the result against ground truth.
    Eval(Box<RelocEvalArgs>),
}

#[derive(Args, Debug)]
pub struct RelocEvalArgs {
    #[arg(long)]
    map: PathBuf,
    #[command(flatten)]
    sequence: crate::flags::SequenceArgs,
    /// The EuRoC camera whose images are the queries.
    #[arg(long, default_value = "cam0")]
    cam: String,
    /// Skip frames the map was built from.
    #[arg(long)]
    exclude_map_frames: bool,
    #[arg(long)]
    out: PathBuf,
    /// Print the summary as JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// ORB features per query image.
    #[arg(long, default_value_t = 1500)]
    features: usize,
    /// Threads sharing the one map (as a fleet's drones do), a frame on each.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Before scoring: `se3` for a map in its own frame (a SLAM map), `none` for one built at
    /// ground-truth poses.
    #[arg(long, default_value = "none")]
    align: Alignment,
    /// `per-frame` (the paper's) or `tracking` (from the pose the last fixes predict; one thread).
    #[arg(long, default_value = "per-frame")]
    estimator: reloc::Estimator,
    /// Pictures lost on the way, 0..1, drawn with --seed (the frames are in time order).
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Video outages: no pictures for this many seconds at the end of every --outage-every-s.
    #[arg(long, default_value_t = 0.0, requires = "outage_every_s")]
    outage_s: f64,
    #[arg(long)]
    outage_every_s: Option<f64>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// `reloc eval`: the flags of [`mapping::relocalization::evaluate`], its progress and table.
pub fn run(args: RelocArgs) -> Result<()> {
    let RelocAction::Eval(a) = args.action;
    let o = mapping::relocalization::RelocEvalOptions {
        map: a.map,
        sequence: a.sequence.options(),
        cam: a.cam,
        exclude_map_frames: a.exclude_map_frames,
        out: a.out,
        features: a.features,
        threads: a.threads,
        align: a.align,
        estimator: a.estimator,
        link: faults::FaultProfile {
            loss: a.loss,
            outage_s: a.outage_s,
            outage_every_s: a.outage_every_s,
            ..Default::default()
        },
        seed: a.seed,
    };
    let summary = mapping::relocalization::evaluate(&o, &crate::progress::Bar::new("reloc"))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.describe());
    }
    Ok(())
}
