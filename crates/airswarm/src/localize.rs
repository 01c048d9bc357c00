//! `airswarm map build|info`, `airswarm reloc eval` and `airswarm eval ape|rpe`: the prior map
//! built from a recorded sequence at known poses, every selected frame relocalized against it on
//! its own, and the estimated trajectory scored the way evo scores it.

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use dataset::FrameSpec;
use eval::trajectory::{self, Alignment, Format, Options, Relation};
use std::path::PathBuf;

/// Where a sequence comes from (shared by `map build` and `reloc eval`).
#[derive(Args, Debug, Clone)]
pub struct SequenceArgs {
    /// A EuRoC MAV folder (the one holding `mav0`).
    #[arg(long, conflicts_with_all = ["tum", "bag"])]
    pub euroc: Option<PathBuf>,
    /// Ground truth of the body: TUM text or EuRoC csv (`.csv`). For a bag, of the frame its
    /// trajectory is of (see --body-frame).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// A TUM RGB-D folder (rgb.txt, depth.txt, groundtruth.txt).
    #[arg(long, conflicts_with = "bag")]
    pub tum: Option<PathBuf>,
    #[command(flatten)]
    pub bag: crate::bag::BagArgs,
    /// The TUM camera's calibration (ROS camera_info YAML).
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Frames to use: `all`, `0-47`, `0-94:2`, or a comma-separated list of those.
    #[arg(long, default_value = "all")]
    pub frames: FrameSpec,
}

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
        sequence: Box<SequenceArgs>,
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
    /// Merge maps of the same place made from several recordings into one, in the first map's
    /// frame: each later map is aligned where its keyframes relocalize in the maps before it,
    /// shared landmarks are fused, and one global bundle adjustment runs over the union.
    Merge(crate::merge::MergeArgs),
    /// The offline step: one global bundle adjustment of a map's keyframes and landmarks, then
    /// the outlying observations and the landmarks they leave unsupported culled.
    Optimize(crate::merge::OptimizeArgs),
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
pub struct RelocArgs {
    #[command(subcommand)]
    pub action: RelocAction,
}

#[derive(Subcommand, Debug)]
pub enum RelocAction {
    /// Relocalize each selected image against a map and score the result against ground truth.
    Eval {
        #[arg(long)]
        map: PathBuf,
        #[command(flatten)]
        sequence: SequenceArgs,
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
        /// Worker threads sharing the one map (as a fleet's drones do); each frame is still
        /// solved on one core.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Align the estimate to the ground truth before scoring: `se3` for a map in its own
        /// frame (a SLAM map), `none` for one built at ground-truth poses.
        #[arg(long, default_value = "none")]
        align: Alignment,
        /// `per-frame`: every picture solved on its own (the paper's way); `tracking`: from the
        /// pose the last fixes predict, falling back to the per-frame solve (one thread).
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
    },
}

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
    /// APE: search the estimate's clock offset within +-SECONDS of the one that starts both
    /// together, and report it (the clocks of a camera and of a motion-capture take are not
    /// synchronised).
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

pub fn run_map(args: MapArgs) -> Result<()> {
    match args.action {
        MapAction::Build {
            sequence,
            out,
            vocabulary,
            features,
        } => {
            let bar = crate::slam::Bar::new("mapping");
            let b = mapping::prior::build(
                &sequence.options(),
                &out,
                vocabulary.as_deref(),
                features,
                &bar,
            )?;
            if b.skipped_no_second_image > 0 {
                eprintln!(
                    "skipped {} frames without their right image or depth",
                    b.skipped_no_second_image
                );
            }
            if b.skipped_no_pose > 0 {
                eprintln!(
                    "skipped {} frames without ground truth (TUM's first frames precede its ground truth)",
                    b.skipped_no_pose
                );
            }
            println!(
                "map {}: {} keyframes, {} landmarks ({:.1} observations each), {} words, {:.1} MiB, {:.1} s",
                out.display(),
                b.keyframes,
                b.landmarks,
                b.observations_per_landmark,
                b.words,
                b.bytes as f64 / (1 << 20) as f64,
                b.seconds
            );
            Ok(())
        }
        MapAction::Align {
            map,
            out,
            transform,
            points,
        } => {
            let how = match (transform, points) {
                (Some(t), None) => mapping::prior::Placement::Transform(t),
                (None, Some(p)) => mapping::prior::Placement::Points(p),
                _ => bail!("give --transform x,y,z,yaw_deg or --points FILE"),
            };
            if let Some((n, worst)) = mapping::prior::align(&map, &out, &how)? {
                println!("fit through {n} points: worst residual {worst:.3} m");
            }
            println!("wrote {}", out.display());
            Ok(())
        }
        MapAction::Merge(args) => crate::merge::merge(&args),
        MapAction::Optimize(args) => crate::merge::optimize(&args),
        MapAction::Info { map } => {
            print!("{}", mapping::prior::info(&map)?);
            Ok(())
        }
    }
}

impl SequenceArgs {
    /// The sequence these flags name.
    pub fn options(&self) -> mapping::relocalization::RecordedSequence {
        mapping::relocalization::RecordedSequence {
            euroc: self.euroc.clone(),
            tum: self.tum.clone(),
            bag: self.bag.bag.clone(),
            topics: self.bag.choice(),
            camera: self.camera.clone(),
            gt: self.gt.clone(),
            frames: self.frames.clone(),
        }
    }
}

/// `reloc eval`: the flags of [`mapping::relocalization::evaluate`], its progress and table.
pub fn run_reloc(args: RelocArgs) -> Result<()> {
    let RelocAction::Eval {
        map,
        sequence,
        cam,
        exclude_map_frames,
        out,
        json,
        features,
        threads,
        align,
        estimator,
        loss,
        outage_s,
        outage_every_s,
        seed,
    } = args.action;
    let o = mapping::relocalization::RelocEvalOptions {
        map,
        sequence: sequence.options(),
        cam,
        exclude_map_frames,
        out,
        features,
        threads,
        align,
        estimator,
        link: faults::FaultProfile {
            loss,
            outage_s,
            outage_every_s,
            ..Default::default()
        },
        seed,
    };
    let summary = mapping::relocalization::evaluate(&o, &crate::slam::Bar::new("reloc"))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.describe());
    }
    Ok(())
}

pub fn run_eval(args: EvalArgs) -> Result<()> {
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
    match (found, pair.json) {
        (trajectory::Comparison::Offset(o), true) => {
            println!("{}", serde_json::to_string_pretty(&o)?)
        }
        (trajectory::Comparison::Offset(o), false) => {
            println!(
                "offset  {:.3} s (added to the estimate's stamps)",
                o.offset_s
            );
            print!("{}", o.evaluation);
        }
        (trajectory::Comparison::Evaluation(e), true) => {
            println!("{}", serde_json::to_string_pretty(&e)?)
        }
        (trajectory::Comparison::Evaluation(e), false) => print!("{e}"),
    }
    Ok(())
}
