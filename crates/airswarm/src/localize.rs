//! `airswarm map build|info`, `airswarm reloc eval` and `airswarm eval ape|rpe`: the prior map
//! built from a recorded sequence at known poses, every selected frame relocalized against it on
//! its own, and the estimated trajectory scored the way evo scores it.

use anyhow::{bail, Context, Result};
use camera::Camera;
use clap::{Args, Subcommand};
use dataset::FrameSpec;
use eval::trajectory::{self, Alignment, Format, Options, Relation, Trajectory};
use geometry::rigid::Pose3;
use indicatif::{ProgressBar, ProgressStyle};
use map::build::BuildOptions;
use reloc::{Quality, RelocOptions, Relocalizer};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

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

fn progress(n: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(n as u64);
    if let Ok(style) =
        ProgressStyle::with_template(&format!("{what} {{bar:30}} {{pos}}/{{len}} {{msg}}"))
    {
        bar.set_style(style);
    }
    bar
}

fn read_trajectory(path: &Path, format: Format) -> Result<Trajectory> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Trajectory::parse(&text, format).with_context(|| format!("reading {}", path.display()))
}

pub fn run_map(args: MapArgs) -> Result<()> {
    match args.action {
        MapAction::Build {
            sequence,
            out,
            vocabulary,
            features,
        } => build(&sequence, &out, vocabulary.as_deref(), features),
        MapAction::Align {
            map,
            out,
            transform,
            points,
        } => align(&map, &out, transform.as_deref(), points.as_deref()),
        MapAction::Merge(args) => crate::merge::merge(&args),
        MapAction::Optimize(args) => crate::merge::optimize(&args),
        MapAction::Info { map } => {
            let m = map::file::load(&map).with_context(|| format!("loading {}", map.display()))?;
            let observations: usize = m.landmarks.iter().map(|l| l.observations.len()).sum();
            println!("source          {}", m.info.source);
            println!("created by      {}", m.info.created_by);
            println!("keyframes       {}", m.keyframes.len());
            println!(
                "landmarks       {} ({:.1} observations each)",
                m.landmarks.len(),
                observations as f64 / m.landmarks.len().max(1) as f64
            );
            println!(
                "vocabulary      {} words (branching {}, depth {})",
                m.vocabulary.words(),
                m.vocabulary.branching(),
                m.vocabulary.depth()
            );
            println!(
                "memory          {:.1} KiB per keyframe",
                m.bytes_per_keyframe() as f64 / 1024.0
            );
            Ok(())
        }
    }
}

fn align(path: &Path, out: &Path, transform: Option<&str>, points: Option<&Path>) -> Result<()> {
    let mut m = map::file::load(path).with_context(|| format!("loading {}", path.display()))?;
    let lab_from_map = match (transform, points) {
        (Some(t), None) => {
            let v: Vec<f64> = t
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .context("--transform wants x,y,z,yaw_deg")?;
            let [x, y, z, yaw_deg] = v[..] else {
                bail!("--transform wants 4 numbers: x,y,z,yaw_deg");
            };
            Pose3 {
                rotation: nalgebra::Rotation3::from_euler_angles(0.0, 0.0, yaw_deg.to_radians())
                    .into_inner(),
                translation_m: nalgebra::Vector3::new(x, y, z),
            }
        }
        (None, Some(p)) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let (mut from, mut to) = (Vec::new(), Vec::new());
            for (n, line) in text.lines().enumerate() {
                let line = line.split('#').next().unwrap_or("").trim();
                if line.is_empty() {
                    continue;
                }
                let v: Vec<f64> = line
                    .split_whitespace()
                    .skip(1)
                    .map(str::parse)
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("{} line {}: not a number", p.display(), n + 1))?;
                let [a, b, c, d, e, f] = v[..] else {
                    bail!(
                        "{} line {}: want name map_x map_y map_z lab_x lab_y lab_z",
                        p.display(),
                        n + 1
                    );
                };
                from.push(nalgebra::Vector3::new(a, b, c));
                to.push(nalgebra::Vector3::new(d, e, f));
            }
            if from.len() < 3 {
                bail!(
                    "{}: need 3 or more points, found {}",
                    p.display(),
                    from.len()
                );
            }
            let (r, t, _) = trajectory::umeyama(&from, &to, false)
                .context("the points are degenerate (collinear?)")?;
            let fit = Pose3 {
                rotation: r,
                translation_m: t,
            };
            let worst = from
                .iter()
                .zip(&to)
                .map(|(a, b)| (fit.transform_point(*a) - b).norm())
                .fold(0.0, f64::max);
            println!(
                "fit through {} points: worst residual {worst:.3} m",
                from.len()
            );
            fit
        }
        _ => bail!("give --transform x,y,z,yaw_deg or --points FILE"),
    };
    m.transform(&lab_from_map);
    map::file::save(&m, out).with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}

fn build(seq: &SequenceArgs, out: &Path, vocabulary: Option<&Path>, features: usize) -> Result<()> {
    let mut options = BuildOptions::default();
    options.orb.features = features;
    let vocabulary = match vocabulary {
        Some(p) => Some(
            map::file::load(p)
                .with_context(|| format!("loading the vocabulary's map {}", p.display()))?
                .vocabulary,
        ),
        None => None,
    };
    let recording = seq.recording()?;
    let gt = match (&seq.gt, &recording) {
        (Some(p), _) => Some(dataset::read_ground_truth(p)?),
        (None, recording::Recording::Tum { .. }) => None,
        (None, _) => bail!("map build places frames at their ground truth: give --gt FILE"),
    };
    let started = Instant::now();
    let bar = progress(0, "mapping");
    let surveyed = survey::survey(
        &recording,
        gt.as_ref(),
        &seq.frames,
        options,
        vocabulary,
        &mut |done, of, rep| {
            bar.set_length(of as u64);
            bar.set_position(done as u64);
            bar.set_message(format!("{} points, {} fused", rep.points, rep.fused));
        },
    )?;
    bar.finish_and_clear();
    let skipped = surveyed.skipped;
    if skipped.no_second_image > 0 {
        eprintln!(
            "skipped {} frames without their right image or depth",
            skipped.no_second_image
        );
    }
    if skipped.no_pose > 0 {
        eprintln!(
            "skipped {} frames without ground truth (TUM's first frames precede its ground truth)",
            skipped.no_pose
        );
    }
    let map = surveyed.map;
    map::file::save(&map, out).with_context(|| format!("writing {}", out.display()))?;
    let size = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    let observations: usize = map.landmarks.iter().map(|l| l.observations.len()).sum();
    println!(
        "map {}: {} keyframes, {} landmarks ({:.1} observations each), {} words, {:.1} MiB, {:.1} s",
        out.display(),
        map.keyframes.len(),
        map.landmarks.len(),
        observations as f64 / map.landmarks.len().max(1) as f64,
        map.vocabulary.words(),
        size as f64 / (1 << 20) as f64,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

impl SequenceArgs {
    /// The recording these options name.
    pub fn recording(&self) -> Result<recording::Recording> {
        Ok(match (&self.euroc, &self.tum, &self.bag.bag) {
            (Some(dir), None, None) => recording::Recording::Euroc { dir: dir.clone() },
            (None, Some(dir), None) => recording::Recording::Tum {
                dir: dir.clone(),
                camera: self
                    .camera
                    .clone()
                    .context("--tum needs --camera FILE (camera_info YAML)")?,
            },
            (None, None, Some(path)) => recording::Recording::Bag {
                path: path.clone(),
                topics: self.bag.choice(),
            },
            _ => bail!("give a sequence: --euroc DIR --gt FILE, --tum DIR --camera FILE, or --bag PATH --gt FILE"),
        })
    }
}

/// One query: its image, stamp and the transform from the query camera to the body.
struct QueryFrame {
    index: usize,
    stamp_s: f64,
    image: QueryImage,
}

/// A folder's picture is read when needed; a bag's comes decoded.
enum QueryImage {
    File(PathBuf),
    Read(dataset::GrayImage),
}

#[derive(serde::Serialize)]
struct StageMedians {
    extract: f64,
    retrieve: f64,
    r#match: f64,
    pnp: f64,
}

#[derive(serde::Serialize)]
struct RelocSummary {
    estimator: reloc::Estimator,
    /// Frames selected, and those the link lost (`--loss`, `--outage-s`) before the estimator.
    offered: usize,
    dropped: usize,
    /// Solved from the tracking prior rather than on their own.
    tracked: usize,
    /// Gaps of over 0.5 s between arriving pictures, the first localized picture's delay after
    /// each (from the first picture after the gap), and gaps never followed by a fix.
    outages: usize,
    never_recovered: usize,
    recovery_mean_s: Option<f64>,
    recovery_max_s: Option<f64>,
    /// Frames that reached the estimator.
    frames: usize,
    localized: usize,
    success_rate: f64,
    good: usize,
    weak: usize,
    ape_rmse_m: Option<f64>,
    ape_max_m: Option<f64>,
    ape_pairs: usize,
    /// Frames per second of wall time over all threads.
    fps: f64,
    threads: usize,
    median_ms: StageMedians,
    median_inliers: usize,
    width: u32,
    height: u32,
}

fn median_ms(mut v: Vec<Duration>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort();
    v[v.len() / 2].as_secs_f64() * 1e3
}

pub fn run_reloc(args: RelocArgs) -> Result<()> {
    let RelocAction::Eval {
        map: map_path,
        sequence: seq,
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
    if threads == 0 {
        bail!("--threads must be at least 1");
    }
    if estimator == reloc::Estimator::Tracking && threads > 1 {
        bail!("--estimator tracking follows one camera frame by frame: use --threads 1");
    }
    let faults = faults::FaultProfile {
        loss,
        outage_s,
        outage_every_s,
        ..Default::default()
    };
    faults.validate().map_err(anyhow::Error::msg)?;
    let map = Arc::new(
        map::file::load(&map_path).with_context(|| format!("loading {}", map_path.display()))?,
    );
    let (camera, body_from_camera, queries, gt) = if let Some(dir) = &seq.euroc {
        let gt_path = seq.gt.as_ref().context("--euroc needs --gt FILE")?;
        let c = dataset::euroc_camera(dir, &cam)?;
        let queries = seq
            .frames
            .select(&c.frames)
            .into_iter()
            .map(|f| QueryFrame {
                index: f.index,
                stamp_s: f.stamp_s,
                image: QueryImage::File(f.path),
            })
            .collect::<Vec<_>>();
        (
            c.camera,
            c.body_from_camera,
            queries,
            dataset::read_ground_truth(gt_path)?,
        )
    } else if let Some(dir) = &seq.tum {
        let cam_path = seq.camera.as_ref().context("--tum needs --camera FILE")?;
        let camera = Camera::load(cam_path)?;
        let tum = dataset::tum_sequence(dir)?;
        let gt = match &seq.gt {
            Some(p) => dataset::read_ground_truth(p)?,
            None => tum
                .ground_truth
                .clone()
                .context("the TUM folder has no groundtruth.txt (or give --gt)")?,
        };
        let queries = seq
            .frames
            .select(&tum.rgb)
            .into_iter()
            .map(|f| QueryFrame {
                index: f.index,
                stamp_s: f.stamp_s,
                image: QueryImage::File(f.path),
            })
            .collect::<Vec<_>>();
        // TUM's ground truth is the colour camera itself.
        (camera, Pose3::identity(), queries, gt)
    } else if seq.bag.bag.is_some() {
        let gt_path = seq
            .gt
            .as_ref()
            .context("--bag needs --gt FILE (of its body frame)")?;
        let opened = recording::open(&seq.recording()?, &seq.frames)?;
        let bar = progress(opened.selected, "reading the bag");
        let mut queries = Vec::new();
        // The tracked picture of each frame (left or colour) is the query.
        for item in opened.read() {
            if let recording::Item::Frame(f) = item? {
                queries.push(QueryFrame {
                    index: f.index,
                    stamp_s: f.stamp_s,
                    image: QueryImage::Read(f.image),
                });
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        (
            opened.camera().clone(),
            opened.body_from_camera,
            queries,
            dataset::read_ground_truth(gt_path)?,
        )
    } else {
        bail!("give a sequence: --euroc DIR --gt FILE --cam cam1, --tum DIR --camera FILE, or --bag PATH --gt FILE");
    };
    let queries: Vec<QueryFrame> = if exclude_map_frames {
        queries
            .into_iter()
            .filter(|q| {
                !map.keyframes
                    .iter()
                    .any(|k| (k.stamp_s - q.stamp_s).abs() < 1e-4)
            })
            .collect()
    } else {
        queries
    };
    if queries.is_empty() {
        bail!("no frames selected");
    }
    // The video link's losses: a lost picture never reaches the estimator.
    let offered = queries.len();
    let mut link = faults::Impairment::new(faults, seed);
    let t0 = queries[0].stamp_s;
    let queries: Vec<QueryFrame> = queries
        .into_iter()
        .filter(|q| link.fate(q.stamp_s - t0) != faults::Fate::Drop)
        .collect();
    if queries.is_empty() {
        bail!("the link lost every one of the {offered} frames");
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut options = RelocOptions::default();
    options.orb.features = features;
    let relocalizer = Arc::new(Relocalizer::new(map.clone(), options));
    let camera_from_body = body_from_camera.inverse();

    // Images are read first, so the timing is of localization alone.
    let bar = progress(queries.len(), "reading");
    let images = queries
        .iter()
        .map(|q| {
            bar.inc(1);
            match &q.image {
                QueryImage::File(p) => dataset::read_gray(p),
                QueryImage::Read(g) => Ok(g.clone()),
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    bar.finish_and_clear();
    let bar = progress(queries.len(), "relocalizing");
    let started = Instant::now();
    let results: Vec<(usize, reloc::Localization)> = if threads == 1 {
        // In time order, as a drone's pictures arrive: what tracking needs.
        let mut tracker = reloc::Tracker::new(relocalizer.clone(), estimator);
        let mut all = Vec::with_capacity(images.len());
        for (i, (image, q)) in images.iter().zip(&queries).enumerate() {
            all.push((i, tracker.next(survey::gray(image), &camera, q.stamp_s)?));
            bar.inc(1);
        }
        all
    } else {
        let next = std::sync::atomic::AtomicUsize::new(0);
        std::thread::scope(|scope| {
            let workers: Vec<_> = (0..threads)
                .map(|_| {
                    scope.spawn(|| {
                        let mut done = Vec::new();
                        loop {
                            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            if i >= images.len() {
                                return Ok::<_, reloc::RelocError>(done);
                            }
                            done.push((
                                i,
                                relocalizer.localize(survey::gray(&images[i]), &camera)?,
                            ));
                            bar.inc(1);
                        }
                    })
                })
                .collect();
            let mut all = Vec::new();
            for w in workers {
                match w.join() {
                    Ok(r) => all.extend(r?),
                    Err(_) => bail!("a relocalization thread panicked"),
                }
            }
            Ok(all)
        })?
    };
    let wall = started.elapsed();
    bar.finish_and_clear();
    let mut results = results;
    results.sort_by_key(|(i, _)| *i);
    let mut estimate = Trajectory {
        stamps_s: Some(Vec::new()),
        poses: Vec::new(),
    };
    let (mut t_extract, mut t_retrieve, mut t_match, mut t_pnp) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut good, mut weak, mut tracked) = (0, 0, 0);
    let mut inliers = Vec::new();
    let mut rows = String::from("index,stamp_s,quality,tracked,inliers,matches,features,best_keyframe,extract_ms,retrieve_ms,match_ms,pnp_ms\n");
    for (i, r) in &results {
        let q = &queries[*i];
        t_extract.push(r.times.extract);
        t_retrieve.push(r.times.retrieve);
        t_match.push(r.times.matching);
        t_pnp.push(r.times.pnp);
        rows.push_str(&format!(
            "{},{:.6},{:?},{},{},{},{},{},{:.3},{:.3},{:.3},{:.3}\n",
            q.index,
            q.stamp_s,
            r.quality,
            r.tracked,
            r.inliers,
            r.matches,
            r.features,
            r.best_keyframe.map_or(-1, |b| b.0 as i64),
            r.times.extract.as_secs_f64() * 1e3,
            r.times.retrieve.as_secs_f64() * 1e3,
            r.times.matching.as_secs_f64() * 1e3,
            r.times.pnp.as_secs_f64() * 1e3
        ));
        match r.quality {
            Quality::Good => good += 1,
            Quality::Weak => weak += 1,
            Quality::Lost => {}
        }
        tracked += usize::from(r.tracked);
        if let Some(world_from_camera) = r.world_from_camera {
            inliers.push(r.inliers);
            if let Some(s) = estimate.stamps_s.as_mut() {
                s.push(q.stamp_s);
            }
            estimate
                .poses
                .push(world_from_camera.compose(&camera_from_body));
        }
    }
    bar.finish_and_clear();
    std::fs::write(out.join("estimate.tum"), estimate.to_tum())?;
    std::fs::write(out.join("frames.csv"), rows)?;
    let ape = if estimate.poses.is_empty() {
        None
    } else {
        let options = Options {
            alignment: align,
            ..Options::default()
        };
        trajectory::ape(&gt, &estimate, &options).ok()
    };
    inliers.sort_unstable();
    let localized = estimate.poses.len();
    let outcomes: Vec<(f64, bool)> = results
        .iter()
        .map(|(i, r)| (queries[*i].stamp_s, r.world_from_camera.is_some()))
        .collect();
    let recoveries = eval::recovery_after_gaps(&outcomes, 0.5);
    let recovered: Vec<f64> = recoveries.iter().filter_map(|r| *r).collect();
    let summary = RelocSummary {
        estimator,
        offered,
        dropped: offered - queries.len(),
        tracked,
        outages: recoveries.len(),
        never_recovered: recoveries.len() - recovered.len(),
        recovery_mean_s: (!recovered.is_empty())
            .then(|| recovered.iter().sum::<f64>() / recovered.len() as f64),
        recovery_max_s: recovered.iter().copied().reduce(f64::max),
        frames: queries.len(),
        localized,
        success_rate: localized as f64 / queries.len() as f64,
        good,
        weak,
        ape_rmse_m: ape.as_ref().map(|a| a.statistics.rmse),
        ape_max_m: ape.as_ref().map(|a| a.statistics.max),
        ape_pairs: ape.as_ref().map_or(0, |a| a.pairs),
        fps: queries.len() as f64 / wall.as_secs_f64().max(1e-9),
        threads,
        median_ms: StageMedians {
            extract: median_ms(t_extract),
            retrieve: median_ms(t_retrieve),
            r#match: median_ms(t_match),
            pnp: median_ms(t_pnp),
        },
        median_inliers: inliers.get(inliers.len() / 2).copied().unwrap_or(0),
        width: camera.width,
        height: camera.height,
    };
    let text = serde_json::to_string_pretty(&summary)?;
    std::fs::write(out.join("summary.json"), &text)?;
    plot_paths(&out.join("top_view.svg"), &gt, &estimate)?;
    if json {
        println!("{text}");
    } else {
        println!(
            "frames          {} ({:?}; {} offered, {} lost on the link)",
            summary.frames, estimator, offered, summary.dropped
        );
        if estimator == reloc::Estimator::Tracking {
            println!("tracked         {tracked} (the rest solved on their own)");
        }
        if summary.outages > 0 {
            println!(
                "outages         {}: recovered in {} s mean, {} s max; {} never",
                summary.outages,
                summary
                    .recovery_mean_s
                    .map_or("-".into(), |v| format!("{v:.2}")),
                summary
                    .recovery_max_s
                    .map_or("-".into(), |v| format!("{v:.2}")),
                summary.never_recovered
            );
        }
        println!(
            "localized       {} ({:.1} %; {} good, {} weak)",
            localized,
            100.0 * summary.success_rate,
            good,
            weak
        );
        match summary.ape_rmse_m {
            Some(r) => println!(
                "APE RMSE        {:.2} cm (max {:.2} cm, {} pairs, {})",
                r * 100.0,
                summary.ape_max_m.unwrap_or(0.0) * 100.0,
                summary.ape_pairs,
                match align {
                    Alignment::None => "no alignment",
                    Alignment::Se3 => "SE(3)-aligned",
                    Alignment::Sim3 => "Sim(3)-aligned",
                }
            ),
            None => println!("APE RMSE        - (no localized frame matches the ground truth)"),
        }
        println!(
            "speed           {:.1} frames/s ({}x{}, {} thread{})",
            summary.fps,
            camera.width,
            camera.height,
            threads,
            if threads == 1 { "" } else { "s" }
        );
        let m = &summary.median_ms;
        println!(
            "median ms       extract {:.2}  retrieve {:.2}  match {:.2}  pnp {:.2}",
            m.extract, m.retrieve, m.r#match, m.pnp
        );
        println!("median inliers  {}", summary.median_inliers);
        println!(
            "wrote {}/{{estimate.tum,frames.csv,summary.json,top_view.svg}}",
            out.display()
        );
    }
    Ok(())
}

fn plot_paths(path: &Path, gt: &Trajectory, est: &Trajectory) -> Result<()> {
    use eval::plot::{lines, Line};
    let (from, to) = match (&est.stamps_s, &gt.stamps_s) {
        (Some(s), Some(_)) if !s.is_empty() => (s[0] - 0.5, s[s.len() - 1] + 0.5),
        _ => (f64::MIN, f64::MAX),
    };
    let stamps = gt.stamps_s.clone().unwrap_or_default();
    let gt_points: Vec<(f64, f64)> = gt
        .poses
        .iter()
        .zip(&stamps)
        .filter(|(_, &t)| t >= from && t <= to)
        .map(|(p, _)| (p.translation_m.x, p.translation_m.y))
        .collect();
    let est_points: Vec<(f64, f64)> = est
        .poses
        .iter()
        .map(|p| (p.translation_m.x, p.translation_m.y))
        .collect();
    let svg = lines(
        "Relocalized positions (top view)",
        ("x (m)", "y (m)"),
        &[
            Line {
                label: "ground truth",
                points: &gt_points,
                dashed: true,
            },
            Line {
                label: "relocalized",
                points: &est_points,
                dashed: false,
            },
        ],
        true,
    );
    std::fs::write(path, svg)?;
    Ok(())
}

pub fn run_eval(args: EvalArgs) -> Result<()> {
    let (pair, delta, relative) = match args.action {
        EvalAction::Ape(p) => (p, 1, false),
        EvalAction::Rpe { pair, delta } => (pair, delta, true),
    };
    let (gt_format, est_format) = match pair.format {
        Format::Tum => (Format::Tum, Format::Tum),
        Format::Kitti => (Format::Kitti, Format::Kitti),
        Format::Euroc => (Format::Euroc, Format::Tum),
    };
    let gt = match &pair.motive {
        Some(body) => {
            let text = std::fs::read_to_string(&pair.gt)
                .with_context(|| format!("reading {}", pair.gt.display()))?;
            let b = eval::motive::parse(&text, body)
                .with_context(|| format!("reading {}", pair.gt.display()))?;
            if b.untracked_frames > 0 {
                eprintln!(
                    "{}: {} frames without {body} skipped",
                    pair.gt.display(),
                    b.untracked_frames
                );
            }
            b.trajectory
        }
        None => read_trajectory(&pair.gt, gt_format)?,
    };
    let est = read_trajectory(&pair.est, est_format)?;
    let options = Options {
        alignment: pair.align,
        relation: pair.relation,
        max_diff_s: pair.max_diff,
        delta_frames: delta,
    };
    if let Some(range_s) = pair.search_offset {
        if relative {
            anyhow::bail!("--search-offset is for APE");
        }
        let found = trajectory::ape_with_offset(&gt, &est, &options, range_s)?;
        if pair.json {
            println!("{}", serde_json::to_string_pretty(&found)?);
        } else {
            println!(
                "offset  {:.3} s (added to the estimate's stamps)",
                found.offset_s
            );
            print!("{}", found.evaluation);
        }
        return Ok(());
    }
    let e = if relative {
        trajectory::rpe(&gt, &est, &options)?
    } else {
        trajectory::ape(&gt, &est, &options)?
    };
    if pair.json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        print!("{e}");
    }
    Ok(())
}
