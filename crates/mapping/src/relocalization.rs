//! Relocalization scored on a recording (`airswarm reloc eval`): each selected picture
//! relocalized against a map (per frame, or tracking from the last fixes) through an optionally
//! lossy link, its pose scored against the recording's ground truth, with the stage times; the
//! estimate, a table per frame, the summary and a top view written to a folder.

use crate::sequence::RecordedSequence;
use crate::{bail, Context, MappingError};
use camera::Camera;
use eval::trajectory::{self, Alignment, Options, Trajectory};
use geometry::rigid::Pose3;
use reloc::{Quality, RelocOptions, Relocalizer};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What `evaluate` relocalizes, against what, and how.
#[derive(Debug, Clone)]
pub struct RelocEvalOptions {
    /// The map.
    pub map: PathBuf,
    /// The queries' recording.
    pub sequence: RecordedSequence,
    /// The EuRoC camera whose pictures are the queries.
    pub cam: String,
    /// Skip frames the map was built from.
    pub exclude_map_frames: bool,
    /// The folder written.
    pub out: PathBuf,
    /// ORB features per query picture.
    pub features: usize,
    /// Threads sharing the one map; each picture is solved on one.
    pub threads: usize,
    /// How the estimate is aligned to the ground truth before scoring.
    pub align: Alignment,
    /// Per frame, or tracking (one thread).
    pub estimator: reloc::Estimator,
    /// Pictures lost on the way (loss, outages), drawn with `seed`.
    pub link: faults::FaultProfile,
    /// The link's seed.
    pub seed: u64,
}

impl RelocEvalOptions {
    /// Every picture of `sequence` (its first camera) relocalized per frame against `map` with
    /// 1 500 features on one thread, scored unaligned, nothing lost on the way; written to `out`.
    pub fn new(map: &Path, sequence: RecordedSequence, out: &Path) -> RelocEvalOptions {
        RelocEvalOptions {
            map: map.to_path_buf(),
            sequence,
            cam: "cam0".into(),
            exclude_map_frames: false,
            out: out.to_path_buf(),
            features: 1500,
            threads: 1,
            align: Alignment::None,
            estimator: reloc::Estimator::PerFrame,
            link: faults::FaultProfile::default(),
            seed: 1,
        }
    }
}

/// One query: its image, stamp and the transform from the query camera to the body.
struct QueryFrame {
    index: usize,
    stamp_s: f64,
    image: dataset::GrayImage,
}

/// Median stage times, ms.
#[derive(Debug, serde::Serialize)]
pub struct StageMedians {
    /// ORB extraction.
    pub extract: f64,
    /// Bag-of-words retrieval of candidate keyframes.
    pub retrieve: f64,
    /// Matching against the candidates' landmarks.
    pub r#match: f64,
    /// PnP and refinement.
    pub pnp: f64,
}

/// What `evaluate` measured.
#[derive(Debug, serde::Serialize)]
pub struct RelocSummary {
    /// Per frame, or tracking.
    pub estimator: reloc::Estimator,
    /// Frames selected, and those the link lost (`--loss`, `--outage-s`) before the estimator.
    pub offered: usize,
    /// Frames the link lost before the estimator.
    pub dropped: usize,
    /// Solved from the tracking prior rather than on their own.
    pub tracked: usize,
    /// Gaps of over 0.5 s between arriving pictures, the first localized picture's delay after
    /// each (from the first picture after the gap), and gaps never followed by a fix.
    pub outages: usize,
    /// Gaps never followed by a fix.
    pub never_recovered: usize,
    /// Mean delay to the first fix after a gap.
    pub recovery_mean_s: Option<f64>,
    /// Longest delay to the first fix after a gap.
    pub recovery_max_s: Option<f64>,
    /// Frames that reached the estimator.
    pub frames: usize,
    /// Frames that gave a pose.
    pub localized: usize,
    /// `localized` over `frames`.
    pub success_rate: f64,
    /// Poses of good quality (many inliers).
    pub good: usize,
    /// Poses of weak quality.
    pub weak: usize,
    /// APE against the ground truth, rms.
    pub ape_rmse_m: Option<f64>,
    /// Largest APE.
    pub ape_max_m: Option<f64>,
    /// Poses paired with the ground truth.
    pub ape_pairs: usize,
    /// Frames per second of wall time over all threads.
    pub fps: f64,
    /// Threads used.
    pub threads: usize,
    /// Median stage times.
    pub median_ms: StageMedians,
    /// Median PnP inliers of a pose.
    pub median_inliers: usize,
    /// The query pictures' width.
    pub width: u32,
    /// Their height.
    pub height: u32,
    /// How the estimate was aligned (for the table).
    #[serde(skip)]
    pub alignment: Alignment,
    /// The folder written.
    #[serde(skip)]
    pub out: PathBuf,
}

fn median_ms(v: Vec<Duration>) -> f64 {
    let mut ms: Vec<f64> = v.iter().map(|d| d.as_secs_f64() * 1e3).collect();
    geometry::stats::median(&mut ms).unwrap_or(0.0)
}

/// The recording's query pictures (read whole first, so that the timing is of localization
/// alone) from camera `cam` (`cam1`: a stereo recording's right one), that camera and its
/// `T_body_camera`, and the ground truth.
fn read_queries(
    seq: &RecordedSequence,
    cam: &str,
    progress: &dyn crate::session::SessionProgress,
) -> Result<(Camera, Pose3, Vec<QueryFrame>, Trajectory), MappingError> {
    let recording = seq.recording()?;
    let gt = seq.ground_truth(&recording)?.with_context(|| {
        format!(
            "{} has no ground truth of its own to score against: give --gt FILE",
            recording.path().display()
        )
    })?;
    let right = match cam {
        "cam0" => false,
        "cam1" => true,
        _ => bail!("--cam {cam}: cam0, or cam1 of a stereo recording"),
    };
    let opened = recording::open_pictures(&recording, &seq.frames, right)
        .with_context(|| format!("opening {}", recording.path().display()))?;
    let (camera, body_from_camera) = match (&opened.cameras, right) {
        (_, false) => (opened.camera().clone(), opened.body_from_camera),
        (recording::Cameras::Stereo(rig), true) => (rig.right.clone(), rig.body_from_right),
        _ => bail!("--cam cam1: the recording is not a stereo pair"),
    };
    progress.finishing("reading");
    progress.start(Some(opened.selected as u64));
    let mut queries = Vec::new();
    for item in opened.read() {
        if let recording::Item::Frame(f) = item.context("reading a picture")? {
            // A folder's right picture was read as the frame's own; a bag's comes second.
            let image = match f.second {
                recording::LoadedSecond::Right(r) if right => r,
                _ => f.image,
            };
            queries.push(QueryFrame {
                index: f.index,
                stamp_s: f.stamp_s,
                image,
            });
        }
        progress.frame(None);
    }
    progress.done();
    Ok((camera, body_from_camera, queries, gt))
}

/// Relocalizes, scores and writes `estimate.tum`, `frames.csv`, `summary.json` and
/// `top_view.svg` into `o.out`.
pub fn evaluate(
    o: &RelocEvalOptions,
    progress: &dyn crate::session::SessionProgress,
) -> Result<RelocSummary, MappingError> {
    let RelocEvalOptions {
        map: ref map_path,
        sequence: ref seq,
        ref cam,
        exclude_map_frames,
        ref out,
        features,
        threads,
        align,
        estimator,
        link: ref faults,
        seed,
    } = *o;
    if threads == 0 {
        bail!("--threads must be at least 1");
    }
    if estimator == reloc::Estimator::Tracking && threads > 1 {
        bail!("--estimator tracking follows one camera frame by frame: use --threads 1");
    }
    faults.validate().map_err(MappingError::msg)?;
    let map = Arc::new(
        map::file::load(map_path).with_context(|| format!("loading {}", map_path.display()))?,
    );
    let (camera, body_from_camera, queries, gt) = read_queries(seq, cam, progress)?;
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
    let mut link = faults::Impairment::new(faults.clone(), seed);
    let t0 = queries[0].stamp_s;
    let queries: Vec<QueryFrame> = queries
        .into_iter()
        .filter(|q| link.fate(q.stamp_s - t0) != faults::Fate::Drop)
        .collect();
    if queries.is_empty() {
        bail!("the link lost every one of the {offered} frames");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut options = RelocOptions::default();
    options.orb.features = features;
    let relocalizer = Arc::new(Relocalizer::new(map.clone(), options));
    let camera_from_body = body_from_camera.inverse();

    progress.finishing("relocalizing");
    progress.start(Some(queries.len() as u64));
    let started = Instant::now();
    let results: Vec<(usize, reloc::Localization)> = if threads == 1 {
        // In time order, as a drone's pictures arrive: what tracking needs.
        let mut tracker = reloc::Tracker::new(relocalizer.clone(), estimator);
        let mut all = Vec::with_capacity(queries.len());
        for (i, q) in queries.iter().enumerate() {
            let fix = tracker.next(survey::gray(&q.image), &camera, q.stamp_s);
            all.push((i, fix.context("relocalizing")?));
            progress.frame(None);
        }
        all
    } else {
        let next = std::sync::atomic::AtomicUsize::new(0);
        // Worker threads count; the caller's progress is told from this thread.
        let tick = std::sync::atomic::AtomicUsize::new(0);
        std::thread::scope(|scope| {
            let workers: Vec<_> = (0..threads)
                .map(|_| {
                    scope.spawn(|| {
                        let mut done = Vec::new();
                        loop {
                            let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            if i >= queries.len() {
                                return Ok::<_, reloc::RelocError>(done);
                            }
                            done.push((
                                i,
                                relocalizer.localize(survey::gray(&queries[i].image), &camera)?,
                            ));
                            tick.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        }
                    })
                })
                .collect();
            let mut shown = 0;
            while workers.iter().any(|w| !w.is_finished()) {
                let now = tick.load(std::sync::atomic::Ordering::Relaxed);
                for _ in shown..now {
                    progress.frame(None);
                }
                shown = now;
                std::thread::sleep(Duration::from_millis(50));
            }
            let mut all = Vec::new();
            for w in workers {
                match w.join() {
                    Ok(r) => all.extend(r.context("relocalizing")?),
                    Err(_) => bail!("a relocalization thread panicked"),
                }
            }
            Ok(all)
        })?
    };
    let wall = started.elapsed();
    progress.done();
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
    std::fs::write(out.join("estimate.tum"), estimate.to_tum()).context("writing estimate.tum")?;
    std::fs::write(out.join("frames.csv"), rows).context("writing frames.csv")?;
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
        alignment: align,
        out: out.clone(),
    };
    let text = serde_json::to_string_pretty(&summary).context("the summary")?;
    std::fs::write(out.join("summary.json"), &text).context("writing summary.json")?;
    plot_paths(&out.join("top_view.svg"), &gt, &estimate)?;
    Ok(summary)
}

impl RelocSummary {
    /// The summary as `airswarm reloc eval` prints it.
    pub fn describe(&self) -> String {
        let summary = self;
        let (estimator, offered, tracked, localized) =
            (self.estimator, self.offered, self.tracked, self.localized);
        let (good, weak, threads, align, out) = (
            self.good,
            self.weak,
            self.threads,
            self.alignment,
            &self.out,
        );
        let mut text = String::new();
        macro_rules! println {
            ($($t:tt)*) => {{
                let _ = writeln!(text, $($t)*);
            }};
        }
        {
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
                summary.width,
                summary.height,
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
        text
    }
}

fn plot_paths(path: &Path, gt: &Trajectory, est: &Trajectory) -> Result<(), MappingError> {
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
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}
