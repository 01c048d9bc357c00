//! `airswarm map merge` and `airswarm map optimize`: flags to [`mapping::merge`]'s options.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The maps, the first giving the world frame.
    #[arg(required = true, num_args = 2..)]
    pub maps: Vec<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    /// Estimate each later map's scale too (Sim(3)), for a map known only up to scale.
    #[arg(long)]
    pub sim3: bool,
    /// Keyframes of a later map that must agree on where it lies.
    #[arg(long, default_value_t = 2)]
    pub min_agreeing: usize,
    /// Iterations of the global bundle adjustment after the outliers are dropped (0: none, the
    /// maps only aligned and fused).
    #[arg(long, default_value_t = 10)]
    pub iterations: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct OptimizeArgs {
    pub map: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Iterations after the outliers are dropped.
    #[arg(long, default_value_t = 10)]
    pub iterations: usize,
    #[arg(long)]
    pub json: bool,
}

pub fn merge(args: &MergeArgs) -> Result<()> {
    let options = atlas::MergeOptions {
        with_scale: args.sim3,
        min_agreeing: args.min_agreeing.max(1),
        iterations: args.iterations,
        ..atlas::MergeOptions::default()
    };
    let merged = mapping::merge::merge(&args.maps, &args.out, &options)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&merged.to_json())?);
    } else {
        print!("{}", merged.table());
    }
    Ok(())
}

pub fn optimize(args: &OptimizeArgs) -> Result<()> {
    let a = mapping::merge::optimize(&args.map, &args.out, args.iterations)?;
    if args.json {
        let json = mapping::merge::adjustment_json(&a);
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        print!("{}", mapping::merge::describe_adjustment(&a));
        println!("wrote {}", args.out.display());
    }
    Ok(())
}
