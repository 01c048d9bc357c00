//! One mapping session: its options, its input (recorded or live), the SLAM over it, the files
//! it writes and the summary it returns.

use crate::sequence::RecordedSequence;
use crate::{bail, Context, MappingError};
use eval::trajectory::{self, Alignment, Options, Relation, Trajectory};
use geometry::rigid::Pose3;
use slam::sequence;
use slam::{Estimate, Slam, SlamOptions, Tracking};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How a session shows its progress (a progress bar and notes, or nothing).
pub trait SessionProgress {
    /// The session starts: `frames` pictures selected (`None`: live, no end known).
    fn start(&self, frames: Option<u64>);
    /// One frame done; `status` (keyframes, landmarks, loops) now and then.
    fn frame(&self, status: Option<String>);
    /// Something to tell the user (a frame lost, a note on the input).
    fn note(&self, line: String);
    /// The last step before the files (global bundle adjustment).
    fn finishing(&self, what: &str);
    /// Done.
    fn done(&self);
}

/// No progress shown.
pub struct Quiet;

impl SessionProgress for Quiet {
    fn start(&self, _: Option<u64>) {}
    fn frame(&self, _: Option<String>) {}
    fn note(&self, _: String) {}
    fn finishing(&self, _: &str) {}
    fn done(&self) {}
}

/// Live ROS 2 topics as the input, and when the session ends.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The ROS domain, its interfaces and security.
    pub domain: ros::Domain,
    /// Pairs kept waiting while the SLAM is busy; a pair finding them taken is dropped.
    pub queue: usize,
    /// How long to wait for the cameras' first camera_info and pictures.
    pub wait_s: f64,
    /// Stop after this long.
    pub duration_s: Option<f64>,
    /// Stop when no message has come for this long.
    pub idle_s: f64,
}

impl Default for LiveOptions {
    fn default() -> Self {
        LiveOptions {
            domain: ros::Domain::default(),
            queue: bag::live::DEFAULT_QUEUE,
            wait_s: 30.0,
            duration_s: None,
            idle_s: 5.0,
        }
    }
}

/// What to map and what to write.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// The recording (or, with `live`, the topics and ground truth).
    pub sequence: RecordedSequence,
    /// Monocular: where the metric scale comes from.
    pub scale: slam::scale::Choice,
    /// Monocular: a distance the camera moved between two times, measured by the user.
    pub scale_between: Option<slam::scale::GivenDistance>,
    /// Live topics instead of a recording.
    pub live: Option<LiveOptions>,
    /// The map to write.
    pub out: PathBuf,
    /// Every tracked frame's pose, TUM format.
    pub trajectory: PathBuf,
    /// The keyframes' poses, TUM format.
    pub keyframes: Option<PathBuf>,
    /// The top view (default: beside the map, `.svg`).
    pub svg: Option<PathBuf>,
    /// ORB features per image.
    pub features: usize,
    /// Do not look for loops.
    pub no_loops: bool,
    /// Stereo-inertial, with the recording's IMU.
    pub inertial: bool,
    /// Tracking waits for mapping after each keyframe (repeatable results, slower).
    pub sequential: bool,
    /// Keep the first camera's frame instead of making z up.
    pub camera_frame: bool,
    /// Add the recording to this existing map, whose frame is kept.
    pub extend: Option<PathBuf>,
}

impl SessionOptions {
    /// A session that writes `out` and `trajectory`, with every other setting at its default;
    /// the caller sets the input.
    pub fn new(out: &Path, trajectory: &Path) -> SessionOptions {
        SessionOptions {
            sequence: RecordedSequence::default(),
            scale: slam::scale::Choice::Auto,
            scale_between: None,
            live: None,
            out: out.to_path_buf(),
            trajectory: trajectory.to_path_buf(),
            keyframes: None,
            svg: None,
            features: 1200,
            no_loops: false,
            inertial: false,
            sequential: false,
            camera_frame: false,
            extend: None,
        }
    }
}

/// Where the frames come from: a recording, or live topics.
enum Input {
    Recorded(Box<recording::Opened>),
    Live {
        live: Box<bag::live::Live>,
        setup: Box<bag::Setup>,
        frames: Option<Box<bag::live::LiveFrames>>,
        _listener: Box<ros::listen::Listener>,
    },
}

/// Joins ROS 2 and waits for the cameras' camera_info and first pictures.
fn start_live(
    o: &SessionOptions,
    l: &LiveOptions,
    progress: &dyn SessionProgress,
) -> Result<Input, MappingError> {
    let choice = o.sequence.topics.clone();
    let (topics, imu) = bag::live::topics_for(&choice).map_err(MappingError::msg)?;
    let (live, rx) = bag::live::Live::new(topics.clone(), Some(imu.clone()), choice, l.queue);
    let subscriptions = bag::live::subscriptions(&topics, Some(&imu));
    let hearer = live.clone();
    let listener = ros::listen::Listener::start(
        &l.domain,
        &subscriptions,
        Box::new(move |topic, data| hearer.hear(topic, data)),
    )
    .context("joining ROS 2")?;
    let names: Vec<&str> = subscriptions.iter().map(|(t, _)| t.as_str()).collect();
    progress.note(format!(
        "ROS 2 {}: waiting for {}",
        l.domain.describe(),
        names.join(", ")
    ));
    let stop = ctrl_c_flag();
    let waited = Instant::now();
    let limit_s = l.wait_s;
    let setup = loop {
        if let Some(s) = live.setup().ok().flatten() {
            break s;
        }
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            bail!("stopped before the cameras were heard");
        }
        if waited.elapsed().as_secs_f64() > limit_s {
            let (counts, infos) = live.heard();
            let why = live.setup().err().unwrap_or_else(|| {
                format!(
                    "{} pictures heard, camera_info from: {}",
                    counts.pictures,
                    if infos.is_empty() {
                        "none".into()
                    } else {
                        infos.join(", ")
                    }
                )
            });
            bail!("no camera set up after {limit_s:.0} s: {why}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let until = bag::live::Until {
        stop,
        duration_s: l.duration_s,
        idle_s: l.idle_s,
    };
    let frames = live.frames(rx, setup.clone(), until);
    Ok(Input::Live {
        live: Box::new(live),
        setup: Box::new(setup),
        frames: Some(Box::new(frames)),
        _listener: Box::new(listener),
    })
}

/// Set when the user presses Ctrl-C (the map is still written).
fn ctrl_c_flag() -> Arc<std::sync::atomic::AtomicBool> {
    let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let set = flag.clone();
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        else {
            return;
        };
        rt.block_on(async {
            if tokio::signal::ctrl_c().await.is_ok() {
                set.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        });
    });
    flag
}

/// Where the time went.
#[derive(Debug, serde::Serialize)]
pub struct SlamStageTimes {
    /// Feature extraction and stereo or depth measurement, milliseconds per frame.
    pub extract_ms_per_frame: f64,
    /// Tracking alone, its waits for the mapping thread not counted (those are
    /// `mapping_wait_s`).
    pub track_ms_per_frame: f64,
    /// Seconds tracking spent waiting for the mapping thread (`--sequential`, or monocular
    /// pacing), summed over the run.
    pub mapping_wait_s: f64,
    /// Seconds relocalizing by bag of words after tracking failed (part of tracking).
    pub relocalize_s: f64,
    /// Mapping thread: seconds triangulating, fusing and culling landmarks, and culling
    /// keyframes.
    pub fuse_and_cull_s: f64,
    /// Mapping thread: seconds of local bundle adjustment.
    pub local_ba_s: f64,
    /// Mapping thread: seconds looking for loops.
    pub loop_detect_s: f64,
    /// Mapping thread: seconds closing the loops found.
    pub loop_correct_s: f64,
    /// Seconds of the final fusion and global bundle adjustment, after the last frame.
    pub global_ba_s: f64,
}

/// One loop closed.
#[derive(Debug, serde::Serialize)]
pub struct LoopReport {
    /// The newer keyframe, whose view closed the loop.
    pub keyframe: u32,
    /// The older keyframe it was matched to.
    pub matched_keyframe: u32,
    /// Matches that verified the loop geometrically.
    pub inliers: usize,
    /// Translation of the correction applied to the newer keyframe (metres).
    pub correction_m: f64,
    /// Rotation of that correction (degrees).
    pub correction_deg: f64,
}

/// The trajectory against the ground truth, SE(3)-aligned.
#[derive(Debug, serde::Serialize)]
pub struct Score {
    /// Tracked frames matched to a ground-truth pose (stamps within 0.01 s).
    pub pairs: usize,
    /// Root mean square of the frames' position errors (metres).
    pub ape_rmse_m: f64,
    /// The largest position error (metres).
    pub ape_max_m: f64,
    /// The same root mean square over the keyframes alone (metres), when they could be
    /// scored.
    pub keyframe_ape_rmse_m: Option<f64>,
}

/// What a run made: printed (or as JSON), and returned to a caller that goes on with the map.
#[derive(Debug, serde::Serialize)]
pub struct SlamSummary {
    /// Frames given to the SLAM.
    pub frames: usize,
    /// Frames given a pose: initialized, tracked, relocalized or placed by the IMU.
    pub tracked: usize,
    /// ...of which relocalized against the map.
    pub relocalized: usize,
    /// Frames lost.
    pub lost: usize,
    /// Frames before the map started.
    pub not_initialized: usize,
    /// Frames skipped for lacking their second image (the right picture or the depth);
    /// not among `frames`.
    pub skipped_no_second_image: usize,
    /// Pictures not tracked: exact repeats of the previous one (a stalled video link), blank
    /// ones (black, blown out).
    pub frozen: usize,
    /// ...and blank pictures, not tracked.
    pub blank: usize,
    /// Keyframes in this recording's map (culled ones not counted; the merged map's are in
    /// `extend`).
    pub keyframes: usize,
    /// Keyframes culled as redundant (not among `keyframes`, nor in the map).
    pub culled_keyframes: usize,
    /// Landmarks in this recording's map (culled ones not counted; the merged map's are in
    /// `extend`).
    pub landmarks: usize,
    /// Landmarks triangulated across keyframes (before culling), beside those from stereo or
    /// depth.
    pub triangulated: usize,
    /// Loops closed (the length of `loops`).
    pub loops_closed: usize,
    /// The loops closed, in order.
    pub loops: Vec<LoopReport>,
    /// Frames per second of wall time over the frames, from the start of the SLAM to the
    /// last frame (the final global bundle adjustment not counted).
    pub frames_per_s: f64,
    /// Frames per second of the tracking thread's own time: extraction and tracking, its
    /// waits for the mapping thread not counted.
    pub tracking_frames_per_s: f64,
    /// The most keyframes waiting for the mapping thread at once (1 with --sequential).
    pub mapper_queue_max: usize,
    /// Seconds from the start of the SLAM until the map was ready (final bundle adjustment,
    /// levelling, scale and extending included; writing the files not).
    pub wall_s: f64,
    /// Where the time went, by stage.
    pub stages: SlamStageTimes,
    /// How the world frame was made z-up: `gravity`, `floor`, `first camera`, or `none`
    /// (the first camera's frame kept).
    pub up: String,
    /// Against the folder's ground truth, SE(3)-aligned (only when it has one).
    pub score: Option<Score>,
    /// Live runs: what was heard and why the run ended.
    pub live: Option<LiveReport>,
    /// With --extend: where the recording went in the existing map.
    pub extend: Option<ExtendReport>,
    /// Frames whose predicted pose the wide search could not confirm.
    pub prediction_missed: usize,
    /// Stereo-inertial: frames placed by the IMU alone, and relocalizations refused for
    /// disagreeing with it.
    pub inertial_only: usize,
    /// Relocalizations refused for putting the camera far from the IMU's prediction.
    pub relocalizations_refused: usize,
    /// With --inertial.
    pub imu: Option<ImuReport>,
    /// Monocular: the two views the map started from, and the tries before.
    pub initialization: Option<InitReport>,
    /// Monocular: the metric scale, from which sources, and how far each disagreed.
    pub scale: Option<slam::scale::ScaleReport>,
    /// The files written: the map, the trajectory, the top view.
    #[serde(skip)]
    pub wrote: Vec<PathBuf>,
}

/// Monocular: the two views the map started from, and the tries before.
#[derive(Debug, serde::Serialize)]
pub struct InitReport {
    /// Index of the first view's frame in its sequence.
    pub first_frame: u32,
    /// Stamp of the first view's frame (seconds).
    pub first_stamp_s: f64,
    /// Index of the second view's frame, the one that started the map.
    pub frame: u32,
    /// Stamp of the second view's frame (seconds).
    pub stamp_s: f64,
    /// The model that explained the two views: `homography` or `essential`.
    pub model: String,
    /// Median parallax of the points triangulated (degrees).
    pub median_parallax_deg: f64,
    /// The homography's share of both models' scores (0 to 1).
    pub homography_share: f64,
    /// Points triangulated from the two views.
    pub points: usize,
    /// First views replaced by a later frame (too few matches to it, or a model explaining
    /// under half of them).
    pub restarted: usize,
    /// Tries refused for too little parallax yet.
    pub refused_parallax: usize,
    /// Tries refused as ambiguous: two motions explained the matches about as well.
    pub refused_ambiguous: usize,
    /// Tries refused for too few matches, or too few of them triangulated well.
    pub refused_few_good: usize,
}

/// Stereo-inertial: the IMU's samples, its estimate and its use.
#[derive(Debug, serde::Serialize)]
pub struct ImuReport {
    /// What the SLAM counted and estimated of the IMU.
    #[serde(flatten)]
    pub stats: slam::inertial::ImuStats,
    /// Rows of the recording's IMU that could not be read, dropped (0 live).
    pub unreadable_rows: usize,
    /// Time spent on the IMU (preintegration and solves), milliseconds per frame.
    pub ms_per_frame: f64,
}

/// Where the recording went in the existing map.
#[derive(Debug, serde::Serialize)]
pub struct ExtendReport {
    /// The existing map's path.
    pub map: String,
    /// Keyframes in the existing map before.
    pub keyframes_before: usize,
    /// This recording's keyframes, those relocalized in the map, and those agreeing.
    pub keyframes_added: usize,
    /// ...of which relocalized in the existing map...
    pub localized: usize,
    /// ...of which agreed on the alignment.
    pub agreeing: usize,
    /// RMS distance of the agreeing keyframes' relocalized centres from their aligned ones
    /// (metres).
    pub residual_m: f64,
    /// This recording's landmarks found to be landmarks of the existing map.
    pub fused_landmarks: usize,
    /// Keyframes in the merged map.
    pub keyframes: usize,
    /// Landmarks in the merged map.
    pub landmarks: usize,
}

/// Merges the recording's map into the existing map at `path` (whose frame is kept) and moves
/// the trajectory and landmarks there.
fn extend(result: &mut slam::SlamResult, path: &Path) -> Result<ExtendReport, MappingError> {
    let existing = map::file::load(path).with_context(|| format!("loading {}", path.display()))?;
    let keyframes_before = existing.keyframes.len();
    let (map, report) = atlas::merge(
        vec![
            (path.display().to_string(), existing),
            ("this recording".to_string(), result.map.clone()),
        ],
        &atlas::MergeOptions::default(),
    )
    .with_context(|| format!("extending {}", path.display()))?;
    let Some(o) = report.overlaps.first() else {
        bail!("extending {}: nothing was merged", path.display());
    };
    for e in result
        .trajectory
        .iter_mut()
        .chain(result.keyframes.iter_mut())
    {
        e.world_from_camera = o.place(&e.world_from_camera);
    }
    for p in result.landmarks_w.iter_mut() {
        *p = o.place_point(*p);
    }
    let out = ExtendReport {
        map: path.display().to_string(),
        keyframes_before,
        keyframes_added: o.keyframes,
        localized: o.localized,
        agreeing: o.agreeing,
        residual_m: o.residual_m,
        fused_landmarks: o.fused_landmarks,
        keyframes: map.keyframes.len(),
        landmarks: map.landmarks.len(),
    };
    result.map = map;
    Ok(out)
}

/// A live run: what was heard and why it ended.
#[derive(Debug, serde::Serialize)]
pub struct LiveReport {
    /// Why the run ended: Ctrl-C, `--duration-s` reached, the topics fell silent
    /// (`--idle-s`), or the listener stopped (empty when not known).
    pub ended: String,
    /// Pictures heard on the camera topics (before and after set-up).
    pub pictures: u64,
    /// Pictures dropped before the cameras were set up (no camera_info yet).
    pub before_setup: u64,
    /// Picture pairs made (queued for the SLAM, or handed on at the end).
    pub paired: u64,
    /// Pairs dropped because the SLAM was busy (the queue was full).
    pub dropped_busy: u64,
    /// Pictures with no partner within the pairing tolerance.
    pub unpaired: u64,
    /// Messages that did not decode.
    pub undecodable: u64,
    /// IMU messages heard.
    pub imu: u64,
}

fn to_trajectory(poses: &[Estimate], body_from_camera: &Pose3) -> Trajectory {
    let camera_from_body = body_from_camera.inverse();
    Trajectory {
        stamps_s: Some(poses.iter().map(|e| e.stamp_s).collect()),
        poses: poses
            .iter()
            .map(|e| e.world_from_camera.compose(&camera_from_body))
            .collect(),
    }
}

fn ape(gt: &Trajectory, est: &Trajectory) -> Option<trajectory::Evaluation> {
    trajectory::ape(
        gt,
        est,
        &Options {
            alignment: Alignment::Se3,
            relation: Relation::Trans,
            max_diff_s: 0.01,
            delta_frames: 1,
        },
    )
    .ok()
}

/// Maps what `o` names and writes its files; returns the summary.
pub fn run(
    o: &SessionOptions,
    progress: &dyn SessionProgress,
) -> Result<SlamSummary, MappingError> {
    if let Some(l) = &o.live {
        return run_on(start_live(o, l, progress)?, None, o, progress);
    }
    let recording = o.sequence.recording()?;
    let opened = recording::open(&recording, &o.sequence.frames)
        .with_context(|| format!("opening {}", recording.path().display()))?;
    if opened.selected == 0 {
        bail!("no frames selected");
    }
    let gt = o.sequence.ground_truth(&recording)?;
    run_on(Input::Recorded(Box::new(opened)), gt, o, progress)
}

fn run_on(
    mut input: Input,
    gt: Option<Trajectory>,
    o: &SessionOptions,
    progress: &dyn SessionProgress,
) -> Result<SlamSummary, MappingError> {
    let (cameras, body_from_camera, description, selected) = match &input {
        Input::Recorded(o) => (
            o.cameras.clone(),
            o.body_from_camera,
            o.description.clone(),
            Some(o.selected),
        ),
        Input::Live { setup, .. } => (
            setup.cameras.clone(),
            setup.body_from_camera,
            "live ROS 2 topics".to_string(),
            None,
        ),
    };
    progress.note(description.clone());
    if let Input::Recorded(r) = &input {
        if let Some(note) = &r.accelerometer_note {
            progress.note(note.clone());
        }
    }
    let items: Box<dyn Iterator<Item = Result<recording::Item, recording::RecordingError>>> =
        match &mut input {
            Input::Recorded(r) => r.read(),
            Input::Live { frames, .. } => match frames.take() {
                Some(f) => Box::new(f.map(|i| Ok(recording::Item::from(i)))),
                None => Box::new(std::iter::empty()),
            },
        };
    let mut options = SlamOptions {
        loop_closing: !o.no_loops,
        sequential: o.sequential,
        ..SlamOptions::default()
    };
    options.build.orb.features = o.features;
    let started = Instant::now();
    let recorded_imu = match (&input, o.inertial) {
        (Input::Recorded(r), true) => Some(r.imu.clone().with_context(|| {
            format!("--inertial: {description} has no IMU (a EuRoC folder's imu0, a bag's sensor_msgs/Imu)")
        })?),
        // Live: the extrinsic as set up at the start; the samples come as the frames do.
        (Input::Live { setup, .. }, true) => {
            let a = setup.accelerometer.as_ref().with_context(|| {
                format!(
                    "--inertial: no usable IMU when the cameras were set up ({})",
                    setup
                        .accelerometer_note
                        .as_deref()
                        .unwrap_or("no sensor_msgs/Imu heard on --imu's topic")
                )
            })?;
            Some(recording::RecordedImu {
                samples: Vec::new(),
                camera_from_imu: a.camera_from_imu_pose,
                noise: dataset::imu::ImuNoise {
                    rate_hz: dataset::imu::rate_hz(&a.samples),
                    ..Default::default()
                },
                unreadable_rows: 0,
            })
        }
        _ => None,
    };
    let mut live_imu_heard = 0;
    let mut slam = match &recorded_imu {
        Some(imu) => Slam::with_imu(
            sequence::sensor(&cameras),
            options,
            slam::inertial::ImuCalibration {
                camera_from_imu: imu.camera_from_imu,
                noise: imu.noise,
            },
        )
        .context("starting the SLAM")?,
        None => Slam::new(sequence::sensor(&cameras), options).context("starting the SLAM")?,
    };
    let mut imu_feed = recorded_imu
        .as_ref()
        .map(|imu| sequence::ImuFeed::new(&imu.samples, imu.noise.rate_hz));
    progress.start(selected.map(|n| n as u64));
    let mut lost_reported = 0;
    let mut done: u64 = 0;
    let mut skipped = 0;
    let missing = cameras.missing();
    let monocular = matches!(cameras, recording::Cameras::Mono(_));
    if !monocular && (o.scale_between.is_some() || o.scale != slam::scale::Choice::Auto) {
        bail!("--scale and --scale-between are for a monocular recording (--tello)");
    }
    for item in items {
        let f = match item.with_context(|| format!("reading {description}"))? {
            recording::Item::Frame(f) => f,
            recording::Item::Skipped { index } => {
                progress.note(format!("frame {index}: skipped, it has no {missing}"));
                skipped += 1;
                progress.frame(None);
                continue;
            }
        };
        if let Some(feed) = &mut imu_feed {
            feed.until(&mut slam, f.stamp_s);
        }
        if let (Input::Live { live, .. }, true) = (&input, o.inertial) {
            let heard = live.imu_samples(live_imu_heard);
            live_imu_heard += heard.len();
            for s in heard {
                slam.push_imu(s);
            }
        }
        let outcome =
            sequence::track(&mut slam, &f).with_context(|| format!("frame {}", f.index))?;
        match outcome {
            Tracking::Lost if lost_reported < 20 => {
                progress.note(format!(
                    "frame {}: lost (relocalizing against the map)",
                    f.index
                ));
                lost_reported += 1;
            }
            Tracking::Unusable(why) if lost_reported < 20 => {
                progress.note(match why {
                    slam::Unusable::Blank => {
                        format!("frame {}: blank picture, not tracked", f.index)
                    }
                    slam::Unusable::Frozen => format!(
                        "frame {}: repeats the previous picture (a stalled link?), not tracked",
                        f.index
                    ),
                });
                lost_reported += 1;
            }
            Tracking::Relocalized { inliers } => {
                progress.note(format!(
                    "frame {}: relocalized ({inliers} inliers)",
                    f.index
                ));
            }
            Tracking::Inertial { points } => {
                progress.note(format!(
                    "frame {}: placed by the IMU alone, a new keyframe of its {points} points",
                    f.index
                ));
            }
            Tracking::NotInitialized { points } if lost_reported < 20 => {
                progress.note(if monocular {
                    format!(
                        "frame {}: not initialized, no two views with enough parallax yet ({points} features)",
                        f.index
                    )
                } else {
                    format!(
                        "frame {}: not initialized, {points} measured points (100 needed)",
                        f.index
                    )
                });
                lost_reported += 1;
            }
            _ => {}
        }
        // The figures lock the map and count its landmarks: a few times a second is enough,
        // not every frame beside the mapping thread.
        done += 1;
        let status = done.is_multiple_of(10).then(|| {
            let s = slam.stats();
            format!(
                "{} keyframes, {} landmarks, {} loops, {} lost",
                s.keyframes,
                s.landmarks,
                s.loops.len(),
                s.lost
            )
        });
        progress.frame(status);
    }
    let tracking_s = started.elapsed().as_secs_f64();
    progress.finishing("global bundle adjustment");
    let mut result = slam.finish(&description).context("finishing the SLAM")?;
    progress.done();
    let up = if o.camera_frame {
        None
    } else {
        let accelerometer = match &input {
            Input::Recorded(r) => r.accelerometer.clone(),
            Input::Live { live, .. } => {
                let (a, note) = live.accelerometer();
                if let Some(n) = note {
                    progress.note(n);
                }
                a.map(|a| (a.readings, a.camera_from_imu))
            }
        };
        Some(result.level(accelerometer.as_ref().map(|(r, c)| (r.as_slice(), *c))))
    };
    // A monocular map's metric scale, from the levelled estimate (its height is along z).
    let scale = if monocular {
        let states = match &input {
            Input::Recorded(r) => r.tello_state.as_deref(),
            Input::Live { .. } => None,
        }
        .unwrap_or_default();
        Some(
            slam::scale::apply(&mut result, states, o.scale_between.as_ref(), o.scale)
                .context("no map written")?,
        )
    } else {
        None
    };
    let extended = match &o.extend {
        Some(path) => Some(extend(&mut result, path)?),
        None => None,
    };
    let wall_s = started.elapsed().as_secs_f64();

    let est = to_trajectory(&result.trajectory, &body_from_camera);
    std::fs::write(&o.trajectory, est.to_tum())
        .with_context(|| format!("writing {}", o.trajectory.display()))?;
    let kf = to_trajectory(&result.keyframes, &body_from_camera);
    if let Some(p) = &o.keyframes {
        std::fs::write(p, kf.to_tum()).with_context(|| format!("writing {}", p.display()))?;
    }
    // Written whole to a temporary file and renamed, so an interrupted run leaves no half map.
    map::file::save(&result.map, &o.out).with_context(|| format!("writing {}", o.out.display()))?;
    let svg = o.svg.clone().unwrap_or_else(|| o.out.with_extension("svg"));
    plot(&svg, &est, &result.landmarks_w, up.is_some())?;

    let s = &result.stats;
    let frames = s.frames.max(1) as f64;
    let score = gt.and_then(|gt| {
        let e = ape(&gt, &est)?;
        Some(Score {
            pairs: e.pairs,
            ape_rmse_m: e.statistics.rmse,
            ape_max_m: e.statistics.max,
            keyframe_ape_rmse_m: ape(&gt, &kf).map(|k| k.statistics.rmse),
        })
    });
    let summary = SlamSummary {
        frames: s.frames,
        tracked: s.tracked,
        relocalized: s.relocalized,
        lost: s.lost,
        not_initialized: s.not_initialized,
        skipped_no_second_image: skipped,
        frozen: s.frozen,
        blank: s.blank,
        keyframes: s.keyframes,
        culled_keyframes: s.culled_keyframes,
        landmarks: s.landmarks,
        triangulated: s.triangulated,
        loops_closed: s.loops.len(),
        loops: s
            .loops
            .iter()
            .map(|l| LoopReport {
                keyframe: l.keyframe,
                matched_keyframe: l.matched_keyframe,
                inliers: l.inliers,
                correction_m: l.correction_m,
                correction_deg: l.correction_deg,
            })
            .collect(),
        frames_per_s: frames / tracking_s,
        tracking_frames_per_s: frames
            / (s.seconds.extract + s.seconds.track - s.seconds.mapping_wait).max(1e-9),
        mapper_queue_max: s.mapper_queue_max,
        wall_s,
        stages: SlamStageTimes {
            extract_ms_per_frame: 1e3 * s.seconds.extract / frames,
            track_ms_per_frame: 1e3 * (s.seconds.track - s.seconds.mapping_wait) / frames,
            mapping_wait_s: s.seconds.mapping_wait,
            relocalize_s: s.seconds.relocalize,
            fuse_and_cull_s: s.seconds.fuse_and_cull,
            local_ba_s: s.seconds.local_ba,
            loop_detect_s: s.seconds.loop_detect,
            loop_correct_s: s.seconds.loop_correct,
            global_ba_s: s.seconds.global_ba,
        },
        up: match s.imu.as_ref().and_then(|i| i.refused.as_ref()) {
            Some(_) => format!(
                "{}; the IMU's accelerometer not used: tracking refused the IMU",
                describe_up(up)
            ),
            None => describe_up(up),
        },
        score,
        live: match &input {
            Input::Recorded(_) => None,
            Input::Live { live, .. } => {
                let (c, _) = live.heard();
                Some(LiveReport {
                    ended: live.ended().unwrap_or("").to_string(),
                    pictures: c.pictures,
                    before_setup: c.before_setup,
                    paired: c.paired,
                    dropped_busy: c.dropped_busy,
                    unpaired: c.unpaired,
                    undecodable: c.bad,
                    imu: c.imu,
                })
            }
        },
        extend: extended,
        prediction_missed: s.prediction_missed,
        inertial_only: s.inertial_only,
        relocalizations_refused: s.relocalizations_refused,
        imu: s.imu.as_ref().map(|i| ImuReport {
            stats: i.clone(),
            unreadable_rows: recorded_imu.as_ref().map_or(0, |r| r.unreadable_rows),
            ms_per_frame: 1e3 * i.seconds / frames,
        }),
        initialization: s.initialization.map(|i| {
            let t = s.initialization_tries;
            InitReport {
                first_frame: i.first_index,
                first_stamp_s: i.first_stamp_s,
                frame: i.index,
                stamp_s: i.stamp_s,
                model: format!("{:?}", i.model).to_lowercase(),
                median_parallax_deg: i.median_parallax_deg,
                homography_share: i.homography_share,
                points: i.points,
                restarted: t.restarted,
                refused_parallax: t.parallax,
                refused_ambiguous: t.ambiguous,
                refused_few_good: t.few_good,
            }
        }),
        scale,
        wrote: vec![o.out.clone(), o.trajectory.clone(), svg],
    };
    Ok(summary)
}

impl SlamSummary {
    /// The summary as `airswarm slam` prints it, a line per topic.
    pub fn describe(&self) -> String {
        let s = self;
        let mut out = String::new();
        macro_rules! w {
            ($($t:tt)*) => {
                let _ = writeln!(out, $($t)*);
            };
        }
        if let Some(x) = &s.extend {
            w!(
                "extended        {}: {} keyframes + {} of this recording ({} relocalized there, {} agreeing within {:.3} m), {} landmarks fused: {} keyframes, {} landmarks",
                x.map, x.keyframes_before, x.keyframes_added, x.localized, x.agreeing, x.residual_m, x.fused_landmarks, x.keyframes, x.landmarks
            );
        }
        w!("frames          {} ({} tracked, {} relocalized, {} lost, {} before initializing, {} skipped, {} repeated pictures and {} blank ones not tracked)",
            s.frames, s.tracked, s.relocalized, s.lost, s.not_initialized, s.skipped_no_second_image, s.frozen, s.blank);
        w!(
            "map             {} keyframes ({} more culled), {} landmarks ({} triangulated across keyframes), {} loops closed",
            s.keyframes, s.culled_keyframes, s.landmarks, s.triangulated, s.loops_closed
        );
        for l in &s.loops {
            w!(
                "loop            keyframe {} to {}: {} inliers, corrected {:.3} m / {:.2} deg",
                l.keyframe,
                l.matched_keyframe,
                l.inliers,
                l.correction_m,
                l.correction_deg
            );
        }
        if let Some(l) = &s.live {
            w!(
                "live            {}: {} pictures heard ({} before the cameras were set up), {} paired, {} dropped (SLAM busy), {} unpaired, {} undecodable, {} IMU readings",
                l.ended, l.pictures, l.before_setup, l.paired, l.dropped_busy, l.unpaired, l.undecodable, l.imu
            );
        }
        if let Some(i) = &s.imu {
            w!("{}", describe_imu(i, s.frames));
            w!(
                "inertial        {} frames placed by the IMU alone (vision had too few landmarks in view), {} relocalizations refused (far from the IMU's prediction)",
                s.inertial_only, s.relocalizations_refused
            );
        }
        if let Some(i) = &s.initialization {
            w!(
                "initialized     frame {} ({:.2} s) with frame {} ({:.2} s): {}, {} points, median parallax {:.1} deg; {} first views replaced, {} tries refused for parallax, {} ambiguous, {} too few good points",
                i.frame, i.stamp_s, i.first_frame, i.first_stamp_s, i.model, i.points, i.median_parallax_deg,
                i.restarted, i.refused_parallax, i.refused_ambiguous, i.refused_few_good
            );
        }
        if let Some(sc) = &s.scale {
            w!("scale           {}", sc.summary);
        }
        w!("z up from       {}", s.up);
        let t = &s.stages;
        w!(
            "speed           {:.1} frames/s overall, tracking {:.1} frames/s ({:.1} ms extract + {:.1} ms track per frame; {:.1} s waiting for the mapping thread)",
            s.frames_per_s, s.tracking_frames_per_s, t.extract_ms_per_frame, t.track_ms_per_frame, t.mapping_wait_s
        );
        w!(
            "mapping thread  fuse+cull {:.2} s, local BA {:.2} s, loop detection {:.2} s, loop correction {:.2} s, global BA {:.2} s; most keyframes waiting for it: {}",
            t.fuse_and_cull_s, t.local_ba_s, t.loop_detect_s, t.loop_correct_s, t.global_ba_s, s.mapper_queue_max
        );
        if let Some(sc) = &s.score {
            w!(
                "APE (SE(3))     {:.4} m rmse, {:.4} m max over {} frames{}",
                sc.ape_rmse_m,
                sc.ape_max_m,
                sc.pairs,
                sc.keyframe_ape_rmse_m
                    .map(|k| format!("; keyframes {k:.4} m"))
                    .unwrap_or_default()
            );
        }
        let files: Vec<String> = s.wrote.iter().map(|p| p.display().to_string()).collect();
        w!("wrote           {}", files.join(", "));
        out
    }
}

fn plot(
    path: &Path,
    est: &Trajectory,
    landmarks: &[nalgebra::Vector3<f64>],
    z_up: bool,
) -> Result<(), MappingError> {
    use eval::plot::{lines_and_dots, Line};
    // Seen from above: x against y when z is up, else the first camera's x against its z.
    let flat = |p: &nalgebra::Vector3<f64>| if z_up { (p.x, p.y) } else { (p.x, p.z) };
    let path_2d: Vec<(f64, f64)> = est.poses.iter().map(|p| flat(&p.translation_m)).collect();
    let dots: Vec<(f64, f64)> = landmarks.iter().map(flat).collect();
    let svg = lines_and_dots(
        "SLAM trajectory and landmarks (top view)",
        if z_up {
            ("x (m)", "y (m)")
        } else {
            ("x (m)", "z (m)")
        },
        &[Line {
            label: "trajectory",
            points: &path_2d,
            dashed: false,
        }],
        ("landmarks", &dots),
        true,
    );
    std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))
}

/// The summary's line on the IMU.
fn describe_imu(i: &ImuReport, frames: usize) -> String {
    let samples = format!(
        "{} samples ({} out of order, {} not finite, {} unreadable rows dropped; {} gaps, longest {:.3} s)",
        i.stats.samples, i.stats.out_of_order, i.stats.not_finite, i.unreadable_rows, i.stats.gaps, i.stats.longest_gap_s
    );
    let estimate = match (&i.stats.refused, i.stats.initialized_after_s) {
        (Some(why), _) => format!("refused, tracked visual-only: {why}"),
        (None, None) => "never initialized (too short or no gap-free span of keyframes)".into(),
        (None, Some(t)) => format!(
            "initialized {t:.2} s after the first keyframe, over {} keyframes; gyro bias [{:.4}, {:.4}, {:.4}] rad/s, accel bias [{:.3}, {:.3}, {:.3}] m/s^2, gyro against cameras {:.3} deg rms, up {:.1} deg from the cameras'; {} of {frames} frames predicted by it ({} could not be), {} windows ({} refused), {:.2} ms per frame",
            i.stats.init_keyframes,
            i.stats.gyro_bias_rad_s[0], i.stats.gyro_bias_rad_s[1], i.stats.gyro_bias_rad_s[2],
            i.stats.accel_bias_m_s2[0], i.stats.accel_bias_m_s2[1], i.stats.accel_bias_m_s2[2],
            i.stats.rotation_residual_deg.unwrap_or(f64::NAN),
            i.stats.gravity_from_cameras_deg.unwrap_or(f64::NAN),
            i.stats.predicted_frames, i.stats.unpredicted_frames, i.stats.windows, i.stats.window_failures, i.ms_per_frame
        ),
    };
    format!("imu             {samples}; {estimate}")
}

/// The summary's line on how the world frame was made z-up.
fn describe_up(up: Option<slam::align::Levelled>) -> String {
    let text = match up.map(|l| l.up) {
        Some(slam::align::Up::Gravity {
            samples,
            from_cameras_deg,
        }) => format!(
            "gravity ({samples} accelerometer readings; the cameras' mean up {from_cameras_deg:.1} deg from it)"
        ),
        Some(slam::align::Up::Inertial { from_cameras_deg }) => format!(
            "stereo-inertial gravity (the cameras' mean up {from_cameras_deg:.1} deg from it)"
        ),
        Some(slam::align::Up::LevelCameras { floor_inliers }) => match floor_inliers {
            Some(n) => format!("level cameras, floor below them ({n} landmarks)"),
            None => "level cameras (no floor found: z = 0 at the first camera)".into(),
        },
        Some(slam::align::Up::Floor { inliers }) => {
            format!("floor plane ({inliers} landmarks)")
        }
        Some(slam::align::Up::FirstCamera) => "first camera (no gravity, no floor)".into(),
        None => "none (first camera's frame)".into(),
    };
    match up.and_then(|l| l.rejected_gravity_deg) {
        Some(deg) => format!("{text}; accelerometer not used: its up is {deg:.0} deg from the cameras' (axes or sign other than the camera's?)"),
        None => text,
    }
}
