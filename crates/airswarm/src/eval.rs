//! `airswarm eval ape|rpe`: trajectory errors as evo computes them
//! ([`eval::trajectory::compare_files`]).

use anyhow::Result;
use clap::{Args, Subcommand};
use eval::trajectory::{self, Alignment, Format, Options, Relation};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub action: EvalAction,
}

#[derive(Args, Debug)]
pub struct TrajectoryPair {
    /// Reference (ground truth).
    pub gt: PathBuf,
    /// Estimate.
    pub est: PathBuf,
    /// `tum`: both TUM; `kitti`: both 3x4 row-major, paired by index; `euroc`: ground truth as
    /// EuRoC csv, estimate as TUM.
    #[arg(long, default_value = "tum")]
    pub format: Format,
    #[arg(long, default_value = "none")]
    pub align: Alignment,
    #[arg(long, default_value = "trans")]
    pub relation: Relation,
    /// Largest stamp difference of an associated pair (seconds).
    #[arg(long, default_value_t = 0.01)]
    pub max_diff: f64,
    /// The reference is an OptiTrack Motive CSV export: this rigid body's track.
    #[arg(long, value_name = "BODY")]
    pub motive: Option<String>,
    /// APE: search the estimate's clock offset within +-SECONDS of starting both together, and
    /// report it (a camera's and a motion-capture take's clocks are not synchronised).
    #[arg(long, value_name = "SECONDS")]
    pub search_offset: Option<f64>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Subcommand, Debug)]
pub enum EvalAction {
    /// Absolute pose error (evo_ape).
    Ape(TrajectoryPair),
    /// Relative pose error between poses `--delta` frames apart (evo_rpe -u f).
    Rpe {
        #[command(flatten)]
        pair: TrajectoryPair,
        #[arg(long, default_value_t = 1)]
        delta: usize,
    },
}

pub fn run(args: EvalArgs) -> Result<()> {
    let (pair, delta, relative) = match args.action {
        EvalAction::Ape(p) => (p, 1, false),
        EvalAction::Rpe { pair, delta } => (pair, delta, true),
    };
    let c = trajectory::FileComparison {
        reference: &pair.gt,
        estimate: &pair.est,
        format: pair.format,
        motive_body: pair.motive.as_deref(),
        options: Options {
            alignment: pair.align,
            relation: pair.relation,
            max_diff_s: pair.max_diff,
            delta_frames: delta,
        },
        relative,
        search_offset_s: pair.search_offset,
    };
    let (found, untracked) = trajectory::compare_files(&c)?;
    if untracked > 0 {
        eprintln!(
            "{}: {untracked} frames without {} skipped",
            pair.gt.display(),
            pair.motive.as_deref().unwrap_or("the body")
        );
    }
    if pair.json {
        println!("{}", serde_json::to_string_pretty(&found)?);
    } else {
        print!("{found}");
    }
    Ok(())
}
