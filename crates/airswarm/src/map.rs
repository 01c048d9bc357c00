//! `airswarm map build|info|align|merge|optimize`: the prior map's commands over
//! [`mapping::prior`] and [`mapping::merge`].

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use mapping::prior::Placement;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct MapArgs {
    #[command(subcommand)]
    pub action: MapAction,
}

#[derive(Subcommand, Debug)]
pub enum MapAction {
    /// Build a map from stereo pairs (EuRoC) or RGB-D frames (TUM) at their ground-truth poses.
    Build {
        #[command(flatten)]
        sequence: Box<crate::flags::SequenceArgs>,
        #[arg(long)]
        out: PathBuf,
        /// Reuse the vocabulary of another map instead of fitting one.
        #[arg(long)]
        vocabulary: Option<PathBuf>,
        /// ORB features per image.
        #[arg(long, default_value_t = 2000)]
        features: usize,
    },
    /// Print what a map holds.
    Info { map: PathBuf },
    /// Merge maps of one place into the first's frame: each aligned where its keyframes
    /// relocalize in those before it, shared landmarks fused, one global bundle adjustment.
    Merge(MergeArgs),
    /// The offline step: one global bundle adjustment of a map's keyframes and landmarks, then
    /// the outlying observations and the landmarks they leave unsupported culled.
    Optimize(OptimizeArgs),
    /// Move a map into the lab's frame: by a given transform, or by three or more points
    /// whose positions are known in both.
    Align {
        map: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// `x,y,z,yaw_deg`: where the map's origin goes and how far it turns about z.
        #[arg(long, conflicts_with = "points", allow_hyphen_values = true)]
        transform: Option<String>,
        /// Lines of `name map_x map_y map_z lab_x lab_y lab_z` (metres; `#` comments).
        #[arg(long)]
        points: Option<PathBuf>,
    },
}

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

pub fn run(args: MapArgs) -> Result<()> {
    match args.action {
        MapAction::Build {
            sequence,
            out,
            vocabulary,
            features,
        } => {
            let bar = crate::progress::Bar::new("mapping");
            let seq = sequence.options();
            let b = mapping::prior::build(&seq, &out, vocabulary.as_deref(), features, &bar)?;
            print!("{}", b.describe(&out));
            Ok(())
        }
        MapAction::Align {
            map,
            out,
            transform,
            points,
        } => {
            let how = (transform.map(Placement::Transform))
                .or(points.map(Placement::Points))
                .context("give --transform x,y,z,yaw_deg or --points FILE")?;
            if let Some((n, worst)) = mapping::prior::align(&map, &out, &how)? {
                println!("fit through {n} points: worst residual {worst:.3} m");
            }
            println!("wrote {}", out.display());
            Ok(())
        }
        MapAction::Merge(args) => merge(&args),
        MapAction::Optimize(args) => optimize(&args),
        MapAction::Info { map } => {
            print!("{}", mapping::prior::info(&map)?);
            Ok(())
        }
    }
}
