//! `airswarm slam`: map a recorded stereo, RGB-D or Tello (monocular) sequence from the camera
//! alone, write the
//! relocalization map, the trajectory and a top view, and score them against the folder's
//! ground truth when it has one (only to score).

use anyhow::{bail, Context, Result};
use clap::Args;
use dataset::FrameSpec;
use eval::trajectory::{self, Alignment, Options, Relation, Trajectory};
use geometry::rigid::Pose3;
use indicatif::{ProgressBar, ProgressStyle};
use recording::Recording;
use slam::sequence;
use slam::{Estimate, Slam, SlamOptions, Tracking};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct SlamArgs {
    /// A EuRoC MAV folder (the one holding `mav0`; also what `airswarm video stereo` writes).
    #[arg(long, conflicts_with_all = ["tum", "bag", "tello"])]
    pub euroc: Option<PathBuf>,
    /// A TUM RGB-D folder (rgb.txt, depth.txt).
    #[arg(long, conflicts_with_all = ["bag", "tello"])]
    pub tum: Option<PathBuf>,
    /// A Tello flight folder (images/, state.csv with a header, calib.txt), or a Tello's
    /// recording as `run --video --record` writes it (MCAP or a rosbag2 folder): monocular SLAM
    /// on the drone's own camera, levelled by its attitude, scaled by its state (see --scale).
    #[arg(long, conflicts_with = "bag")]
    pub tello: Option<PathBuf>,
    /// The camera's calibration (ROS camera_info YAML): needed with --tum; replaces a Tello
    /// folder's calib.txt.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Monocular: where the metric scale comes from. `auto`: a distance given with
    /// --scale-between, else the state's height and velocities where each moves with the
    /// pictures (fused when they agree; refused, saying why, when they do not); `height`,
    /// `velocity`, `given`: that source alone; `none`: the SLAM's own units.
    #[arg(long, default_value = "auto")]
    pub scale: slam::scale::Choice,
    /// Monocular: the camera moved METRES (straight line) between recording times T1 and T2
    /// (seconds, the recording's clock), measured by you: `T1,T2,METRES`.
    #[arg(long, value_name = "T1,T2,METRES")]
    pub scale_between: Option<slam::scale::GivenDistance>,
    #[command(flatten)]
    pub bag: crate::bag::BagArgs,
    /// Ground truth to score against (TUM text, or EuRoC csv as `.csv`): a bag has none of its
    /// own. Only ever used to score.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Frames to use: `all`, `0-47`, `0-94:2`, or a comma-separated list of those.
    #[arg(long, default_value = "all")]
    pub frames: FrameSpec,
    /// The relocalization map to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Every tracked frame's pose, TUM format (the body's for EuRoC, the camera's for TUM).
    #[arg(long)]
    pub trajectory: PathBuf,
    /// The keyframes' poses, TUM format.
    #[arg(long)]
    pub keyframes: Option<PathBuf>,
    /// Top view of the trajectory and landmarks (default: beside the map, `.svg`).
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// ORB features per image.
    #[arg(long, default_value_t = 1200)]
    pub features: usize,
    /// Do not look for loops.
    #[arg(long)]
    pub no_loops: bool,
    /// Stereo-inertial: the recording's IMU (EuRoC `imu0`, a bag's or live topic's
    /// `sensor_msgs/Imu`, `--imu`) predicts each frame and gives
    /// gravity; an IMU the cameras contradict is refused, said so, and tracking goes on
    /// visual-only.
    #[arg(long)]
    pub inertial: bool,
    /// Tracking waits for mapping after each keyframe (repeatable results, slower).
    #[arg(long)]
    pub sequential: bool,
    /// Keep the first camera's frame (x right, y down, z forward) instead of making z up.
    #[arg(long)]
    pub camera_frame: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Add this recording to an existing map, whose frame is kept: the recording is mapped,
    /// then merged where its keyframes relocalize in MAP (as `map merge`). --out gets the
    /// extended map, --trajectory the recording in MAP's frame.
    #[arg(long, value_name = "MAP")]
    pub extend: Option<PathBuf>,
    /// Map live ROS 2 topics (realsense-ros's stereo pair unless --left/--right or
    /// --rgb/--depth say otherwise) as they arrive; ends on Ctrl-C, --duration-s or --idle-s.
    #[arg(long, conflicts_with_all = ["euroc", "tum", "bag"])]
    pub ros: bool,
    #[arg(long, default_value_t = 0, requires = "ros")]
    pub ros_domain: u16,
    /// Network interface DDS uses (repeat for several; default: every non-loopback one).
    #[arg(long = "ros-interface", requires = "ros")]
    pub ros_interfaces: Vec<String>,
    /// Pairs a live run keeps waiting while SLAM is busy; a pair finding them all taken is
    /// dropped and counted. More absorbs slow frames at the cost of lag (a 752x480 stereo pair
    /// is 0.7 MB).
    #[arg(long, default_value_t = bag::live::DEFAULT_QUEUE, requires = "ros")]
    pub ros_queue: usize,
    /// How long a live run waits for the cameras' first camera_info and pictures.
    #[arg(long, default_value_t = 30.0, requires = "ros")]
    pub ros_wait_s: f64,
    /// Stop a live run after this long.
    #[arg(long, requires = "ros")]
    pub duration_s: Option<f64>,
    /// Stop a live run when no message has come for this long.
    #[arg(long, default_value_t = 5.0, requires = "ros")]
    pub idle_s: f64,
}

impl SlamArgs {
    /// The command line's defaults for a run that writes `out` and `trajectory`, for a caller
    /// (the demo) to set its input on.
    pub fn with_defaults(out: &Path, trajectory: &Path) -> Result<SlamArgs> {
        #[derive(clap::Parser)]
        struct Line {
            #[command(flatten)]
            args: SlamArgs,
        }
        let line: [&std::ffi::OsStr; 5] = [
            "slam".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
            "--trajectory".as_ref(),
            trajectory.as_os_str(),
        ];
        Ok(<Line as clap::Parser>::try_parse_from(line)?.args)
    }
}

/// Where the frames come from: a recording, or live topics.
enum Input {
    Recorded(Box<recording::Opened>),
    Live {
        live: Box<bag::live::Live>,
        setup: Box<bag::Setup>,
        frames: Option<Box<bag::live::Frames>>,
        _listener: Box<ros::listen::Listener>,
    },
}

/// Joins ROS 2 and waits for the cameras' camera_info and first pictures.
fn start_live(args: &SlamArgs) -> Result<Input> {
    let choice = args.bag.choice();
    let (topics, imu) = bag::live::topics_for(&choice).map_err(anyhow::Error::msg)?;
    let (live, rx) =
        bag::live::Live::new(topics.clone(), Some(imu.clone()), choice, args.ros_queue);
    let subscriptions = bag::live::subscriptions(&topics, Some(&imu));
    let options = ros::listen::ListenOptions {
        domain_id: args.ros_domain,
        interfaces: (!args.ros_interfaces.is_empty()).then(|| args.ros_interfaces.clone()),
    };
    let hearer = live.clone();
    let listener = ros::listen::Listener::start(
        &options,
        &subscriptions,
        Box::new(move |topic, data| hearer.hear(topic, data)),
    )?;
    let names: Vec<&str> = subscriptions.iter().map(|(t, _)| t.as_str()).collect();
    eprintln!(
        "ROS 2 domain {}: waiting for {}",
        args.ros_domain,
        names.join(", ")
    );
    let stop = ctrl_c_flag();
    let waited = Instant::now();
    let limit_s = args.ros_wait_s;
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
        duration_s: args.duration_s,
        idle_s: args.idle_s,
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

#[derive(serde::Serialize)]
struct StageTimes {
    extract_ms_per_frame: f64,
    /// Tracking alone, its waits for the mapping thread not counted (those are
    /// `mapping_wait_s`).
    track_ms_per_frame: f64,
    mapping_wait_s: f64,
    relocalize_s: f64,
    fuse_and_cull_s: f64,
    local_ba_s: f64,
    loop_detect_s: f64,
    loop_correct_s: f64,
    global_ba_s: f64,
}

#[derive(serde::Serialize)]
struct LoopReport {
    keyframe: u32,
    matched_keyframe: u32,
    inliers: usize,
    correction_m: f64,
    correction_deg: f64,
}

#[derive(serde::Serialize)]
struct Score {
    pairs: usize,
    ape_rmse_m: f64,
    ape_max_m: f64,
    keyframe_ape_rmse_m: Option<f64>,
}

/// What a run made: printed (or as JSON), and returned to a caller that goes on with the map.
#[derive(serde::Serialize)]
pub struct Summary {
    frames: usize,
    tracked: usize,
    relocalized: usize,
    lost: usize,
    not_initialized: usize,
    skipped_no_second_image: usize,
    /// Pictures not tracked: exact repeats of the previous one (a stalled video link), blank
    /// ones (black, blown out).
    frozen: usize,
    blank: usize,
    keyframes: usize,
    /// Keyframes culled as redundant (not among `keyframes`, nor in the map).
    culled_keyframes: usize,
    landmarks: usize,
    /// Landmarks triangulated across keyframes (before culling), beside those from stereo or
    /// depth.
    triangulated: usize,
    loops_closed: usize,
    loops: Vec<LoopReport>,
    frames_per_s: f64,
    tracking_frames_per_s: f64,
    /// The most keyframes waiting for the mapping thread at once (1 with --sequential).
    mapper_queue_max: usize,
    wall_s: f64,
    stages: StageTimes,
    /// How the world frame was made z-up: `gravity`, `floor`, `first camera`, or `none`
    /// (the first camera's frame kept).
    up: String,
    /// Against the folder's ground truth, SE(3)-aligned (only when it has one).
    score: Option<Score>,
    /// Live runs: what was heard and why the run ended.
    live: Option<LiveReport>,
    /// With --extend: where the recording went in the existing map.
    extend: Option<ExtendReport>,
    /// Frames whose predicted pose the wide search could not confirm.
    prediction_missed: usize,
    /// Stereo-inertial: frames placed by the IMU alone, and relocalizations refused for
    /// disagreeing with it.
    inertial_only: usize,
    relocalizations_refused: usize,
    /// With --inertial.
    imu: Option<ImuReport>,
    /// Monocular: the two views the map started from, and the tries before.
    initialization: Option<InitReport>,
    /// Monocular: the metric scale, from which sources, and how far each disagreed.
    scale: Option<slam::scale::ScaleReport>,
}

#[derive(serde::Serialize)]
struct InitReport {
    first_frame: u32,
    first_stamp_s: f64,
    frame: u32,
    stamp_s: f64,
    model: String,
    median_parallax_deg: f64,
    homography_share: f64,
    points: usize,
    restarted: usize,
    refused_parallax: usize,
    refused_ambiguous: usize,
    refused_few_good: usize,
}

#[derive(serde::Serialize)]
struct ImuReport {
    samples: usize,
    unreadable_rows: usize,
    out_of_order: usize,
    not_finite: usize,
    gaps: usize,
    longest_gap_s: f64,
    initialized_after_s: Option<f64>,
    init_keyframes: usize,
    gyro_bias_rad_s: [f64; 3],
    accel_bias_m_s2: [f64; 3],
    gravity_from_cameras_deg: Option<f64>,
    free_gravity_m_s2: Option<f64>,
    rotation_residual_deg: Option<f64>,
    refused: Option<String>,
    windows: usize,
    window_failures: usize,
    predicted_frames: usize,
    unpredicted_frames: usize,
    ms_per_frame: f64,
}

#[derive(serde::Serialize)]
struct ExtendReport {
    map: String,
    keyframes_before: usize,
    /// This recording's keyframes, those relocalized in the map, and those agreeing.
    keyframes_added: usize,
    localized: usize,
    agreeing: usize,
    residual_m: f64,
    fused_landmarks: usize,
    keyframes: usize,
    landmarks: usize,
}

/// Merges the recording's map into the existing map at `path` (whose frame is kept) and moves
/// the trajectory and landmarks there.
fn extend(result: &mut slam::SlamResult, path: &Path) -> Result<ExtendReport> {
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

#[derive(serde::Serialize)]
struct LiveReport {
    ended: String,
    pictures: u64,
    before_setup: u64,
    paired: u64,
    dropped_busy: u64,
    unpaired: u64,
    undecodable: u64,
    imu: u64,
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

fn ground_truth(recording: &Recording, given: Option<&Path>) -> Result<Option<Trajectory>> {
    match given {
        Some(p) => dataset::read_ground_truth(p)
            .map(Some)
            .with_context(|| format!("reading --gt {}", p.display())),
        None => Ok(recording::folder_ground_truth(recording)),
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

pub fn run(args: SlamArgs) -> Result<Summary> {
    if args.ros {
        return run_on(start_live(&args)?, None, &args);
    }
    if args.bag.chose_topics() && args.bag.bag.is_none() {
        bail!("--left, --right, --rgb, --depth, --imu and --body-frame choose topics of --bag or --ros");
    }
    let recording = match (&args.euroc, &args.tum, &args.bag.bag) {
        _ if let Some(dir) = &args.tello => Recording::Tello {
            dir: dir.clone(),
            camera: args.camera.clone(),
        },
        (Some(dir), None, None) => Recording::Euroc { dir: dir.clone() },
        (None, Some(dir), None) => Recording::Tum {
            dir: dir.clone(),
            camera: args
                .camera
                .clone()
                .context("--tum needs --camera FILE (camera_info YAML)")?,
        },
        (None, None, Some(path)) => Recording::Bag {
            path: path.clone(),
            topics: args.bag.choice(),
        },
        _ => bail!(
            "give a sequence: --euroc DIR, --tum DIR --camera FILE, --tello DIR or --bag PATH"
        ),
    };
    let opened = recording::open(&recording, &args.frames)
        .with_context(|| format!("opening {}", recording.path().display()))?;
    if opened.selected == 0 {
        bail!("no frames selected");
    }
    let gt = ground_truth(&recording, args.gt.as_deref())?;
    run_on(Input::Recorded(Box::new(opened)), gt, &args)
}

fn run_on(mut input: Input, gt: Option<Trajectory>, args: &SlamArgs) -> Result<Summary> {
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
    eprintln!("{description}");
    if let Input::Recorded(o) = &input {
        if let Some(note) = &o.accelerometer_note {
            eprintln!("{note}");
        }
    }
    let items: Box<dyn Iterator<Item = Result<recording::Item, recording::RecordingError>>> =
        match &mut input {
            Input::Recorded(o) => o.read(),
            Input::Live { frames, .. } => match frames.take() {
                Some(f) => Box::new(f.map(|i| Ok(recording::Item::from(i)))),
                None => Box::new(std::iter::empty()),
            },
        };
    let mut options = SlamOptions {
        loop_closing: !args.no_loops,
        sequential: args.sequential,
        ..SlamOptions::default()
    };
    options.build.orb.features = args.features;
    let started = Instant::now();
    let recorded_imu = match (&input, args.inertial) {
        (Input::Recorded(o), true) => Some(o.imu.clone().with_context(|| {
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
        )?,
        None => Slam::new(sequence::sensor(&cameras), options)?,
    };
    let mut imu_feed = recorded_imu
        .as_ref()
        .map(|imu| sequence::ImuFeed::new(&imu.samples, imu.noise.rate_hz));
    let bar = match selected {
        Some(n) => {
            let bar = ProgressBar::new(n as u64);
            if let Ok(style) = ProgressStyle::with_template("slam {bar:30} {pos}/{len} {msg}") {
                bar.set_style(style);
            }
            bar
        }
        None => {
            let bar = ProgressBar::new_spinner();
            if let Ok(style) =
                ProgressStyle::with_template("slam live {spinner} {pos} frames {msg}")
            {
                bar.set_style(style);
            }
            bar
        }
    };
    let mut lost_reported = 0;
    let mut skipped = 0;
    let missing = cameras.missing();
    let monocular = matches!(cameras, recording::Cameras::Mono(_));
    if !monocular && (args.scale_between.is_some() || args.scale != slam::scale::Choice::Auto) {
        bail!("--scale and --scale-between are for a monocular recording (--tello)");
    }
    for item in items {
        let f = match item.with_context(|| format!("reading {description}"))? {
            recording::Item::Frame(f) => f,
            recording::Item::Skipped { index } => {
                bar.suspend(|| eprintln!("frame {index}: skipped, it has no {missing}"));
                skipped += 1;
                bar.inc(1);
                continue;
            }
        };
        if let Some(feed) = &mut imu_feed {
            feed.until(&mut slam, f.stamp_s);
        }
        if let (Input::Live { live, .. }, true) = (&input, args.inertial) {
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
                bar.suspend(|| eprintln!("frame {}: lost (relocalizing against the map)", f.index));
                lost_reported += 1;
            }
            Tracking::Unusable(why) if lost_reported < 20 => {
                bar.suspend(|| match why {
                    slam::Unusable::Blank => {
                        eprintln!("frame {}: blank picture, not tracked", f.index)
                    }
                    slam::Unusable::Frozen => eprintln!(
                        "frame {}: repeats the previous picture (a stalled link?), not tracked",
                        f.index
                    ),
                });
                lost_reported += 1;
            }
            Tracking::Relocalized { inliers } => {
                bar.suspend(|| eprintln!("frame {}: relocalized ({inliers} inliers)", f.index));
            }
            Tracking::Inertial { points } => {
                bar.suspend(|| {
                    eprintln!(
                        "frame {}: placed by the IMU alone, a new keyframe of its {points} points",
                        f.index
                    )
                });
            }
            Tracking::NotInitialized { points } if lost_reported < 20 => {
                bar.suspend(|| {
                    if monocular {
                        eprintln!(
                            "frame {}: not initialized, no two views with enough parallax yet ({points} features)",
                            f.index
                        )
                    } else {
                        eprintln!(
                            "frame {}: not initialized, {points} measured points (100 needed)",
                            f.index
                        )
                    }
                });
                lost_reported += 1;
            }
            _ => {}
        }
        // The figures lock the map and count its landmarks: a few times a second is enough,
        // not every frame beside the mapping thread.
        if bar.position().is_multiple_of(10) {
            let s = slam.stats();
            bar.set_message(format!(
                "{} keyframes, {} landmarks, {} loops, {} lost",
                s.keyframes,
                s.landmarks,
                s.loops.len(),
                s.lost
            ));
        }
        bar.inc(1);
    }
    let tracking_s = started.elapsed().as_secs_f64();
    bar.set_message("global bundle adjustment");
    let mut result = slam.finish(&description)?;
    bar.finish_and_clear();
    let up = if args.camera_frame {
        None
    } else {
        let accelerometer = match &input {
            Input::Recorded(o) => o.accelerometer.clone(),
            Input::Live { live, .. } => {
                let (a, note) = live.accelerometer();
                if let Some(n) = note {
                    eprintln!("{n}");
                }
                a.map(|a| (a.readings, a.camera_from_imu))
            }
        };
        Some(result.level(accelerometer.as_ref().map(|(r, c)| (r.as_slice(), *c))))
    };
    // A monocular map's metric scale, from the levelled estimate (its height is along z).
    let scale = if monocular {
        let states = match &input {
            Input::Recorded(o) => o.tello_state.as_deref(),
            Input::Live { .. } => None,
        }
        .unwrap_or_default();
        Some(
            slam::scale::apply(&mut result, states, args.scale_between.as_ref(), args.scale)
                .context("no map written")?,
        )
    } else {
        None
    };
    let extended = match &args.extend {
        Some(path) => Some(extend(&mut result, path)?),
        None => None,
    };
    let wall_s = started.elapsed().as_secs_f64();

    let est = to_trajectory(&result.trajectory, &body_from_camera);
    std::fs::write(&args.trajectory, est.to_tum())
        .with_context(|| format!("writing {}", args.trajectory.display()))?;
    let kf = to_trajectory(&result.keyframes, &body_from_camera);
    if let Some(p) = &args.keyframes {
        std::fs::write(p, kf.to_tum()).with_context(|| format!("writing {}", p.display()))?;
    }
    // Written whole to a temporary file and renamed, so an interrupted run leaves no half map.
    map::file::save(&result.map, &args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let svg = args
        .svg
        .clone()
        .unwrap_or_else(|| args.out.with_extension("svg"));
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
    let summary = Summary {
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
        stages: StageTimes {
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
            samples: i.samples,
            unreadable_rows: recorded_imu.as_ref().map_or(0, |r| r.unreadable_rows),
            out_of_order: i.out_of_order,
            not_finite: i.not_finite,
            gaps: i.gaps,
            longest_gap_s: i.longest_gap_s,
            initialized_after_s: i.initialized_after_s,
            init_keyframes: i.init_keyframes,
            gyro_bias_rad_s: i.gyro_bias_rad_s,
            accel_bias_m_s2: i.accel_bias_m_s2,
            gravity_from_cameras_deg: i.gravity_from_cameras_deg,
            free_gravity_m_s2: i.free_gravity_m_s2,
            rotation_residual_deg: i.rotation_residual_deg,
            refused: i.refused.clone(),
            windows: i.windows,
            window_failures: i.window_failures,
            predicted_frames: i.predicted_frames,
            unpredicted_frames: i.unpredicted_frames,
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
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(summary);
    }
    if let Some(x) = &summary.extend {
        println!(
            "extended        {}: {} keyframes + {} of this recording ({} relocalized there, {} agreeing within {:.3} m), {} landmarks fused: {} keyframes, {} landmarks",
            x.map, x.keyframes_before, x.keyframes_added, x.localized, x.agreeing, x.residual_m, x.fused_landmarks, x.keyframes, x.landmarks
        );
    }
    println!("frames          {} ({} tracked, {} relocalized, {} lost, {} before initializing, {} skipped, {} repeated pictures and {} blank ones not tracked)",
        summary.frames, summary.tracked, summary.relocalized, summary.lost, summary.not_initialized, summary.skipped_no_second_image, summary.frozen, summary.blank);
    println!(
        "map             {} keyframes ({} more culled), {} landmarks ({} triangulated across keyframes), {} loops closed",
        summary.keyframes, summary.culled_keyframes, summary.landmarks, summary.triangulated, summary.loops_closed
    );
    for l in &summary.loops {
        println!(
            "loop            keyframe {} to {}: {} inliers, corrected {:.3} m / {:.2} deg",
            l.keyframe, l.matched_keyframe, l.inliers, l.correction_m, l.correction_deg
        );
    }
    if let Some(l) = &summary.live {
        println!(
            "live            {}: {} pictures heard ({} before the cameras were set up), {} paired, {} dropped (SLAM busy), {} unpaired, {} undecodable, {} IMU readings",
            l.ended, l.pictures, l.before_setup, l.paired, l.dropped_busy, l.unpaired, l.undecodable, l.imu
        );
    }
    if let Some(i) = &summary.imu {
        println!("{}", describe_imu(i, summary.frames));
        println!(
            "inertial        {} frames placed by the IMU alone (vision had too few landmarks in view), {} relocalizations refused (far from the IMU's prediction)",
            summary.inertial_only, summary.relocalizations_refused
        );
    }
    if let Some(i) = &summary.initialization {
        println!(
            "initialized     frame {} ({:.2} s) with frame {} ({:.2} s): {}, {} points, median parallax {:.1} deg; {} first views replaced, {} tries refused for parallax, {} ambiguous, {} too few good points",
            i.frame, i.stamp_s, i.first_frame, i.first_stamp_s, i.model, i.points, i.median_parallax_deg,
            i.restarted, i.refused_parallax, i.refused_ambiguous, i.refused_few_good
        );
    }
    if let Some(sc) = &summary.scale {
        println!("scale           {}", sc.summary);
    }
    println!("z up from       {}", summary.up);
    let t = &summary.stages;
    println!(
        "speed           {:.1} frames/s overall, tracking {:.1} frames/s ({:.1} ms extract + {:.1} ms track per frame; {:.1} s waiting for the mapping thread)",
        summary.frames_per_s, summary.tracking_frames_per_s, t.extract_ms_per_frame, t.track_ms_per_frame, t.mapping_wait_s
    );
    println!(
        "mapping thread  fuse+cull {:.2} s, local BA {:.2} s, loop detection {:.2} s, loop correction {:.2} s, global BA {:.2} s; most keyframes waiting for it: {}",
        t.fuse_and_cull_s, t.local_ba_s, t.loop_detect_s, t.loop_correct_s, t.global_ba_s, summary.mapper_queue_max
    );
    if let Some(sc) = &summary.score {
        println!(
            "APE (SE(3))     {:.4} m rmse, {:.4} m max over {} frames{}",
            sc.ape_rmse_m,
            sc.ape_max_m,
            sc.pairs,
            sc.keyframe_ape_rmse_m
                .map(|k| format!("; keyframes {k:.4} m"))
                .unwrap_or_default()
        );
    }
    println!(
        "wrote           {}, {}, {}",
        args.out.display(),
        args.trajectory.display(),
        svg.display()
    );
    Ok(summary)
}

fn plot(
    path: &Path,
    est: &Trajectory,
    landmarks: &[nalgebra::Vector3<f64>],
    z_up: bool,
) -> Result<()> {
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
        i.samples, i.out_of_order, i.not_finite, i.unreadable_rows, i.gaps, i.longest_gap_s
    );
    let estimate = match (&i.refused, i.initialized_after_s) {
        (Some(why), _) => format!("refused, tracked visual-only: {why}"),
        (None, None) => "never initialized (too short or no gap-free span of keyframes)".into(),
        (None, Some(t)) => format!(
            "initialized {t:.2} s after the first keyframe, over {} keyframes; gyro bias [{:.4}, {:.4}, {:.4}] rad/s, accel bias [{:.3}, {:.3}, {:.3}] m/s^2, gyro against cameras {:.3} deg rms, up {:.1} deg from the cameras'; {} of {frames} frames predicted by it ({} could not be), {} windows ({} refused), {:.2} ms per frame",
            i.init_keyframes,
            i.gyro_bias_rad_s[0], i.gyro_bias_rad_s[1], i.gyro_bias_rad_s[2],
            i.accel_bias_m_s2[0], i.accel_bias_m_s2[1], i.accel_bias_m_s2[2],
            i.rotation_residual_deg.unwrap_or(f64::NAN),
            i.gravity_from_cameras_deg.unwrap_or(f64::NAN),
            i.predicted_frames, i.unpredicted_frames, i.windows, i.window_failures, i.ms_per_frame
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
