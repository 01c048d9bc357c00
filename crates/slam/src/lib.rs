//! Visual SLAM from a stereo pair, an RGB-D camera or one camera, the way ORB-SLAM2 does it
//! (with an IMU, stereo-inertial as ORB-SLAM3 initialises it: [`inertial`]; one camera starts
//! from two views, [`twoview`], and is given its metric scale after, [`scale`]): tracking
//! (motion model, matching by projection against the local map, pose-only optimization,
//! relocalization by bag of words when lost) on the caller's thread; local mapping (fusing
//! duplicate landmarks, culling landmarks, windowed bundle adjustment with a Huber kernel over
//! the covisible keyframes, culling redundant keyframes) and loop closing (bag-of-words
//! candidates, geometric verification, pose-graph optimization, global bundle adjustment) on a
//! thread of its own. It ends by
//! writing the relocalization map ([`map::Map`]) of its keyframes and adjusted landmarks.
//!
//! It owns the estimate; it knows nothing of ground truth (which only ever scores it, outside
//! this crate), drones, video links or the terminal. [`sequence`] reads recorded folders.

#![warn(missing_docs)]

pub mod align;
mod graph;
pub mod inertial;
mod mapping;
mod monocular;
pub mod optimize;
pub mod scale;
pub mod sequence;
pub mod twoview;

use camera::Camera;
use geometry::rigid::{rotation_angle_rad, Pose3};
use graph::{grid_of, measurement, search_by_projection, Candidate, Graph, Kf, Lm, MATCH_RATIO};

/// The first, RANSAC-checked search around the predicted pose, and the fine one around the
/// verified pose (level-0 pixels; each scaled by the predicted pyramid level).
const WIDE_RADIUS_PX: f64 = 30.0;
const WIDE_RATIO: f64 = 0.75;
const FINE_RADIUS_PX: f64 = 4.0;
/// Monocular tracking waits while more keyframes than this wait for the mapper: none. With
/// one left queued, a simulated survey tracked stretches of its sideways legs 10-45 cm off
/// (frames alternating between the right pose and a displaced one against a local map the
/// mapper had not grown yet; 4.0-7.0 cm APE over four runs), and the shared real flight came
/// out at 1.4-2.2 cm; waiting for each keyframe gave 1.3-2.8 cm and 0.6 cm, and the same
/// figures every run.
const MONOCULAR_MAX_PENDING: usize = 0;
use map::build::{BuildError, BuildOptions, MeasuredFeature, StereoRig};
use map::{Map, NO_LANDMARK};
use nalgebra::Vector3;
use optimize::{optimize_pose, Lens, Measurement};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use vision::{level_scale, Gray, Orb, PnpOptions, VisionError};

/// Why SLAM could not go on.
#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    /// Feature extraction refused an image or the ORB options.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// Measuring a frame or writing the final map failed.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// A dataset folder could not be read.
    #[error(transparent)]
    Dataset(#[from] dataset::DatasetError),
    /// A camera calibration could not be read.
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
    /// A recording could not be opened or read.
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
    /// The mapping thread could not start, panicked or ended early.
    #[error("the mapping thread stopped: {0}")]
    Mapping(String),
    /// Bad input (a frame of the wrong size or kind, a zero stereo baseline, a sequence that
    /// never initialized); the message says which.
    #[error("{0}")]
    Invalid(String),
}

/// What the camera is.
#[derive(Debug, Clone)]
pub enum Sensor {
    /// A colour camera with depth registered to it (`depth_per_m` units per metre).
    Rgbd {
        /// The colour camera, whose pixels the depth image is registered to.
        camera: Camera,
        /// Depth image units per metre (e.g. 5000 for TUM, 1000 for millimetres).
        depth_per_m: f64,
    },
    /// A calibrated stereo pair; the left camera is the one tracked.
    Stereo(Box<StereoRig>),
    /// One camera: the map starts from two views ([`twoview`]) and is known up to scale until
    /// [`SlamResult::scale_by`] gives it one.
    Monocular(Camera),
}

impl Sensor {
    fn camera(&self) -> &Camera {
        match self {
            Sensor::Rgbd { camera, .. } => camera,
            Sensor::Stereo(rig) => &rig.left,
            Sensor::Monocular(camera) => camera,
        }
    }
}

/// The second half of a frame: the registered depth image, or the right image.
#[derive(Debug, Clone, Copy)]
pub enum Second<'a> {
    /// RGB-D: the depth image, registered to the colour one and of its size (0 = no depth).
    Depth(&'a [u16]),
    /// Stereo: the right camera's image, taken with the left one.
    Right(Gray<'a>),
    /// A monocular frame has none.
    None,
}

/// Settings of [`Slam`]: measurement, tracking, keyframes and mapping.
#[derive(Debug, Clone, Copy)]
pub struct SlamOptions {
    /// ORB extraction and the stereo/depth measurement (shared with `map build`).
    pub build: BuildOptions,
    /// The virtual baseline that turns an RGB-D depth into a right-image column (ORB-SLAM's
    /// `bf / fx`, 7.5 cm for the Kinect); a stereo rig uses its own.
    pub rgbd_baseline_m: f64,
    /// A frame is tracked when its pose keeps this many inliers.
    pub min_inliers: usize,
    /// Keyframes in the local bundle adjustment window.
    pub local_window: usize,
    /// A new keyframe at the latest after this many frames...
    pub max_keyframe_gap: usize,
    /// ...or once the camera is this far (metres)...
    pub keyframe_distance_m: f64,
    /// ...or has turned this much (degrees) from the newest one.
    pub keyframe_angle_deg: f64,
    /// Detect and close loops (pose-graph optimization and global bundle adjustment) in the
    /// mapping thread.
    pub loop_closing: bool,
    /// Tracking waits for the mapper after each keyframe: the same input gives the same output,
    /// at the cost of the two threads' overlap.
    pub sequential: bool,
    /// Monocular: the median depth the first two views' points are placed at. Only a working
    /// scale (the distance thresholds above are in metres); the map's metric scale is given
    /// after, from what the recording says ([`SlamResult::scale_by`]).
    pub monocular_initial_depth_m: f64,
    /// Monocular: what two views must show to start the map.
    pub two_view: twoview::TwoViewOptions,
}

impl Default for SlamOptions {
    fn default() -> Self {
        let mut build = BuildOptions::default();
        build.orb.features = 1200;
        build.max_depth_m = 6.0;
        SlamOptions {
            build,
            rgbd_baseline_m: map::RGBD_VIRTUAL_BASELINE_M,
            min_inliers: 30,
            local_window: 10,
            max_keyframe_gap: 30,
            keyframe_distance_m: 0.15,
            keyframe_angle_deg: 10.0,
            loop_closing: true,
            sequential: false,
            monocular_initial_depth_m: 2.0,
            two_view: twoview::TwoViewOptions::default(),
        }
    }
}

/// How one frame went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tracking {
    /// The first keyframe was made from it.
    Initialized,
    /// Placed against the local map.
    Tracked {
        /// Landmark matches the optimized pose kept.
        inliers: usize,
    },
    /// Tracking had failed; the frame was found again in the map by bag of words.
    Relocalized {
        /// Landmark matches the optimized pose kept.
        inliers: usize,
    },
    /// Neither tracking nor relocalization placed the frame.
    Lost,
    /// Vision could not place the frame (too few of the map's landmarks in view after a gap
    /// or a fast turn); stereo-inertial tracking took the IMU's prediction, for at most
    /// [`inertial::MAX_INERTIAL_ONLY_S`], and started a keyframe of the frame's own points.
    Inertial {
        /// The frame's features with a measured (stereo or depth) point.
        points: usize,
    },
    /// No map yet and too few measured points in this frame to start one (monocular: no two
    /// views yet that start one).
    NotInitialized {
        /// Stereo and RGB-D: the frame's features with a measured point (100 start a map);
        /// monocular: its features.
        points: usize,
    },
    /// The picture was not tracked: it repeats the previous one exactly (a video link that
    /// stalled repeats its last picture, stamped anew), or it is blank (black, blown out).
    Unusable(Unusable),
}

/// Why a picture was not tracked ([`Tracking::Unusable`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unusable {
    /// Exactly the previous picture again.
    Frozen,
    /// Next to no spread of gray levels: black, blown out or covered.
    Blank,
}

/// The upper median (the middle element, sorted; `None` when empty): the figure the monocular
/// start, its checks and the scale sources all take.
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    geometry::stats::median(v)
}

/// A picture whose gray levels spread less than this (standard deviation) is blank: black,
/// blown out, or a lens covered. A lit room's spread is tens of levels.
const BLANK_STD_LEVELS: f64 = 2.0;

/// A cheap fingerprint of a picture (FNV-1a over its words), to tell a repeated one.
fn fingerprint(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for c in data.chunks(8) {
        let mut w = [0u8; 8];
        w[..c.len()].copy_from_slice(c);
        h ^= u64::from_le_bytes(w);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The gray levels' standard deviation, over every 7th pixel.
fn level_spread(data: &[u8]) -> f64 {
    let (mut n, mut sum, mut sum2) = (0.0, 0.0, 0.0);
    for &v in data.iter().step_by(7) {
        let v = v as f64;
        n += 1.0;
        sum += v;
        sum2 += v * v;
    }
    if n == 0.0 {
        return 0.0;
    }
    let mean = sum / n;
    (sum2 / n - mean * mean).max(0.0).sqrt()
}

/// How a monocular map started: the frame and the model of its two views.
#[derive(Debug, Clone, Copy)]
pub struct Initialization {
    /// Index of the first view's frame in its sequence.
    pub first_index: u32,
    /// Stamp of the first view's frame (seconds).
    pub first_stamp_s: f64,
    /// Index of the second view's frame, the one that started the map.
    pub index: u32,
    /// Stamp of the second view's frame (seconds).
    pub stamp_s: f64,
    /// The model that explained the two views.
    pub model: twoview::TwoViewModel,
    /// Median parallax of the points triangulated (degrees).
    pub median_parallax_deg: f64,
    /// The homography's share of both models' scores.
    pub homography_share: f64,
    /// Points triangulated from the two views.
    pub points: usize,
}

/// Why monocular frames did not start the map, counted.
#[derive(Debug, Clone, Copy, Default)]
pub struct InitializationTries {
    /// Too few matches to the first view, or a model explaining under half of them: it was
    /// replaced by this frame.
    pub restarted: usize,
    /// Too little parallax yet.
    pub parallax: usize,
    /// Two motions explained the matches about as well.
    pub ambiguous: usize,
    /// Too few matches, or too few of them triangulated well.
    pub few_good: usize,
}

/// Seconds spent per stage, summed over the run.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageSeconds {
    /// Feature extraction and stereo or depth measurement.
    pub extract: f64,
    /// Tracking, the waits for the mapper below included.
    pub track: f64,
    /// Tracking waiting for the mapper (`sequential`, or monocular pacing).
    pub mapping_wait: f64,
    /// Relocalization by bag of words after tracking failed (part of `track`).
    pub relocalize: f64,
    /// Mapper: triangulating, fusing and culling landmarks, and culling keyframes.
    pub fuse_and_cull: f64,
    /// Mapper: local bundle adjustment.
    pub local_ba: f64,
    /// Mapper: looking for loops.
    pub loop_detect: f64,
    /// Mapper: closing the loops found.
    pub loop_correct: f64,
    /// The final fusion and global bundle adjustment of [`Slam::finish`].
    pub global_ba: f64,
}

/// A closed loop: the keyframes joined and how far the newer one had drifted.
#[derive(Debug, Clone, Copy)]
pub struct LoopClosure {
    /// The newer keyframe, whose view closed the loop.
    pub keyframe: u32,
    /// The older keyframe it was matched to.
    pub matched_keyframe: u32,
    /// Matches that verified the loop geometrically.
    pub inliers: usize,
    /// Translation and rotation of the correction applied to the newer keyframe.
    pub correction_m: f64,
    /// Rotation of that correction (degrees).
    pub correction_deg: f64,
}

/// What a run did, counted.
#[derive(Debug, Clone, Default)]
pub struct SlamStats {
    /// Frames given to [`Slam::track`].
    pub frames: usize,
    /// Frames given a pose: initialized, tracked, relocalized or placed by the IMU.
    pub tracked: usize,
    /// ...of which relocalized.
    pub relocalized: usize,
    /// Frames lost.
    pub lost: usize,
    /// Frames before the map started.
    pub not_initialized: usize,
    /// Keyframes in the map (culled ones not counted).
    pub keyframes: usize,
    /// Landmarks in the map (culled ones not counted).
    pub landmarks: usize,
    /// The loops closed, in order.
    pub loops: Vec<LoopClosure>,
    /// Time per stage.
    pub seconds: StageSeconds,
    /// The most keyframes ever waiting for the mapper (the one it is on included): how far
    /// mapping fell behind tracking. 1 with `sequential`; a large figure means tracking ran on a
    /// local map no bundle adjustment had touched (a busy machine), and the result may differ.
    pub mapper_queue_max: usize,
    /// Landmarks the mapper triangulated across keyframes (from features no stereo pair or
    /// depth placed), before culling.
    pub triangulated: usize,
    /// Keyframes culled as redundant (not in `keyframes`, nor in the map).
    pub culled_keyframes: usize,
    /// Tracked frames whose predicted pose (motion model or IMU) the wide search could not
    /// confirm, so that the whole local map's descriptors were matched instead.
    pub prediction_missed: usize,
    /// The IMU's part, when tracking is stereo-inertial.
    pub imu: Option<inertial::ImuStats>,
    /// Stereo-inertial: frames placed by the IMU alone ([`Tracking::Inertial`]), and
    /// relocalizations refused because they put the camera far from the IMU's prediction.
    pub inertial_only: usize,
    /// Relocalizations refused for disagreeing with the IMU's prediction.
    pub relocalizations_refused: usize,
    /// Monocular: how the map started, and the tries before.
    pub initialization: Option<Initialization>,
    /// Monocular: the tries before the map started, by why they failed.
    pub initialization_tries: InitializationTries,
    /// Pictures not tracked: repeats of the previous picture, and blank ones.
    pub frozen: usize,
    /// Blank pictures, not tracked.
    pub blank: usize,
}

/// A frame's estimated pose.
#[derive(Debug, Clone, Copy)]
pub struct Estimate {
    /// The frame's stamp (seconds).
    pub stamp_s: f64,
    /// The frame's index in its sequence.
    pub index: u32,
    /// `T_world_camera`, in the SLAM's world frame (the first keyframe's camera, until moved).
    pub world_from_camera: Pose3,
}

/// The final estimate.
pub struct SlamResult {
    /// Every tracked frame, through its keyframe, so loop corrections and bundle adjustment
    /// reach it.
    pub trajectory: Vec<Estimate>,
    /// The keyframes kept (not culled), adjusted.
    pub keyframes: Vec<Estimate>,
    /// Landmark positions (world), for plots.
    pub landmarks_w: Vec<Vector3<f64>>,
    /// The relocalization map of the keyframes and adjusted landmarks.
    pub map: Map,
    /// What the run did.
    pub stats: SlamStats,
    /// Gravity (m/s^2, world) from the IMU's estimate, when tracking was stereo-inertial and the
    /// estimate was accepted.
    pub gravity_w: Option<Vector3<f64>>,
}

impl SlamResult {
    /// Makes the world frame z-up (stereo-inertial tracking's gravity if it has one, else
    /// gravity from `accelerometer` readings (unless tracking refused that IMU) with the camera's
    /// `R_camera_imu` if given and no further than [`align::GRAVITY_MAX_FROM_CAMERAS_DEG`] from
    /// the cameras' mean up, else the cameras' own up if they stayed level, else the floor
    /// plane, else the first camera's up) and moves
    /// the trajectory, keyframes, landmarks and map into it.
    pub fn level(
        &mut self,
        accelerometer: Option<(&[align::Reading], nalgebra::Matrix3<f64>)>,
    ) -> align::Levelled {
        let Some(first) = self.keyframes.first().map(|k| k.world_from_camera) else {
            return align::Levelled {
                up: align::Up::FirstCamera,
                rejected_gravity_deg: None,
            };
        };
        let cameras: Vec<Pose3> = self.keyframes.iter().map(|k| k.world_from_camera).collect();
        let stamped: Vec<(f64, Pose3)> = self
            .keyframes
            .iter()
            .map(|k| (k.stamp_s, k.world_from_camera))
            .collect();
        let inertial = self.gravity_w.map(|g| {
            let up = -g.normalize();
            (up, align::from_cameras_up_deg(&cameras, &up))
        });
        // An IMU that stereo-inertial tracking refused (its axes contradict the cameras') is
        // not trusted for up either.
        let imu_refused = self.stats.imu.as_ref().is_some_and(|i| i.refused.is_some());
        let from_gravity = accelerometer
            .filter(|_| inertial.is_none() && !imu_refused)
            .and_then(|(r, camera_from_imu)| {
                align::up_from_accelerometer(&stamped, r, &camera_from_imu)
            })
            .map(|(up, samples)| (up, samples, align::from_cameras_up_deg(&cameras, &up)));
        let rejected_gravity_deg = from_gravity
            .filter(|g| g.2 > align::GRAVITY_MAX_FROM_CAMERAS_DEG)
            .map(|g| g.2);
        let from_gravity = from_gravity.filter(|_| rejected_gravity_deg.is_none());
        // z = 0 on the floor found along a known up, else at the first camera.
        let along = |up: &Vector3<f64>| {
            let floor = align::floor_along(up, &self.landmarks_w, &cameras);
            let height = floor.map_or(0.0, |(d, _)| up.dot(&first.translation_m) + d);
            (align::z_up(*up, &first, height), floor.map(|f| f.1))
        };
        let (new_from_old, up) = if let Some((up, from_cameras_deg)) = inertial {
            (along(&up).0, align::Up::Inertial { from_cameras_deg })
        } else if let Some((up, samples, from_cameras_deg)) = from_gravity {
            (
                along(&up).0,
                align::Up::Gravity {
                    samples,
                    from_cameras_deg,
                },
            )
        } else if let Some(up) = align::level_up(&cameras) {
            let (t, floor_inliers) = along(&up);
            (t, align::Up::LevelCameras { floor_inliers })
        } else if let Some((n, d, inliers)) = align::floor_plane(&self.landmarks_w, &cameras) {
            (
                align::z_up(n, &first, n.dot(&first.translation_m) + d),
                align::Up::Floor { inliers },
            )
        } else {
            (
                align::z_up(-first.rotation.column(1).into_owned(), &first, 0.0),
                align::Up::FirstCamera,
            )
        };
        self.transform(&new_from_old);
        align::Levelled {
            up,
            rejected_gravity_deg,
        }
    }
}

impl SlamResult {
    /// Moves the trajectory, keyframes, landmarks and map into another frame.
    pub fn transform(&mut self, new_from_old: &Pose3) {
        for e in self.trajectory.iter_mut().chain(self.keyframes.iter_mut()) {
            e.world_from_camera = new_from_old.compose(&e.world_from_camera);
        }
        for p in &mut self.landmarks_w {
            *p = new_from_old.transform_point(*p);
        }
        self.map.transform(new_from_old);
    }

    /// Scales the estimate about the world origin: a monocular map given its metric scale
    /// (`factor` metres per unit of the estimate).
    pub fn scale_by(&mut self, factor: f64) {
        for e in self.trajectory.iter_mut().chain(self.keyframes.iter_mut()) {
            e.world_from_camera.translation_m *= factor;
        }
        for p in &mut self.landmarks_w {
            *p *= factor;
        }
        self.map.scale(factor);
    }
}

/// What tracking and mapping share.
pub(crate) struct Shared {
    pub graph: Mutex<Graph>,
    /// Keyframes handed to the mapper and not yet processed (for `sequential`).
    pub pending: Mutex<usize>,
    pub idle: Condvar,
    pub stats: Mutex<SlamStats>,
}

struct FrameRecord {
    stamp_s: f64,
    index: u32,
    reference: u32,
    /// `T_camera_reference`.
    camera_from_reference: Pose3,
    /// What the frame measured of which landmark (non-keyframes only: a keyframe's pose is
    /// adjusted with the map), to solve its pose again against the final map.
    matches: Vec<(Measurement, u32)>,
}

/// A SLAM run: frames go in through [`Slam::track`] on the caller's thread, a mapping thread
/// grows and adjusts the map, and [`Slam::finish`] returns the result.
pub struct Slam {
    sensor: Sensor,
    options: SlamOptions,
    lens: Lens,
    size: (u32, u32),
    orb: Orb,
    orb_right: Option<Orb>,
    shared: Arc<Shared>,
    to_mapper: Option<mpsc::Sender<u32>>,
    mapper: Option<std::thread::JoinHandle<()>>,
    frames: Vec<FrameRecord>,
    /// The last tracked frame relative to its reference keyframe, and the motion between the
    /// last two tracked frames (`T_last_previous` applied again predicts the next).
    last: Option<(u32, Pose3)>,
    velocity: Option<Pose3>,
    last_world: Option<Pose3>,
    local_keyframes: Vec<u32>,
    since_keyframe: usize,
    lost_streak: usize,
    stats: SlamStats,
    imu: Option<inertial::ImuTracker>,
    /// The stamp of the last frame vision placed (not the IMU alone).
    last_visual_s: Option<f64>,
    /// Monocular, before the map: the first view the next frames are matched to.
    first_view: Option<FirstView>,
    /// The last picture's fingerprint.
    last_fingerprint: Option<u64>,
}

/// The first of a monocular map's two views, and where each of its features was last matched.
struct FirstView {
    stamp_s: f64,
    index: u32,
    features: Vec<MeasuredFeature>,
    measurements: Vec<Measurement>,
    last_px: Vec<[f64; 2]>,
}

impl Slam {
    /// Starts a run (and its mapping thread) for `sensor`, visual-only; fails on a stereo rig
    /// without a baseline or on ORB options that make no extractor.
    pub fn new(sensor: Sensor, options: SlamOptions) -> Result<Slam, SlamError> {
        let cam = sensor.camera().clone();
        let bf = match &sensor {
            Sensor::Rgbd { .. } => options.rgbd_baseline_m * cam.fx,
            Sensor::Stereo(rig) => {
                let right_from_left = rig.body_from_right.inverse().compose(&rig.body_from_left);
                right_from_left.translation_m.norm() * cam.fx
            }
            // No measurement carries a right column.
            Sensor::Monocular(_) => 0.0,
        };
        let monocular = matches!(sensor, Sensor::Monocular(_));
        if !monocular && (bf.is_nan() || bf <= 0.0) {
            return Err(SlamError::Invalid("the stereo baseline is zero".into()));
        }
        let lens = Lens {
            pinhole: map::Intrinsics::from(&cam).pinhole(),
            bf,
        };
        let shared = Arc::new(Shared {
            graph: Mutex::new(Graph::default()),
            pending: Mutex::new(0),
            idle: Condvar::new(),
            stats: Mutex::new(SlamStats::default()),
        });
        let (tx, rx) = mpsc::channel();
        let mapper = mapping::Mapper {
            shared: shared.clone(),
            lens,
            size: (cam.width, cam.height),
            options,
            recent: Vec::new(),
            monocular,
        };
        let handle = std::thread::Builder::new()
            .name("slam-mapping".into())
            .spawn(move || mapper.run(rx))
            .map_err(|e| SlamError::Mapping(e.to_string()))?;
        let orb_right = match &sensor {
            Sensor::Stereo(_) => Some(Orb::new(options.build.orb)?),
            Sensor::Rgbd { .. } | Sensor::Monocular(_) => None,
        };
        Ok(Slam {
            size: (cam.width, cam.height),
            sensor,
            options,
            lens,
            orb: Orb::new(options.build.orb)?,
            orb_right,
            shared,
            to_mapper: Some(tx),
            mapper: Some(handle),
            frames: Vec::new(),
            last: None,
            velocity: None,
            last_world: None,
            local_keyframes: Vec::new(),
            since_keyframe: 0,
            lost_streak: 0,
            stats: SlamStats::default(),
            imu: None,
            last_visual_s: None,
            first_view: None,
            last_fingerprint: None,
        })
    }

    /// Stereo-inertial tracking: the IMU's samples ([`Slam::push_imu`]) predict each frame's
    /// pose, and its biases, gravity and the keyframes' velocities are estimated over a
    /// window of keyframes. An IMU the cameras contradict is refused (see
    /// [`inertial::ImuStats::refused`]) and tracking goes on visual-only.
    pub fn with_imu(
        sensor: Sensor,
        options: SlamOptions,
        calibration: inertial::ImuCalibration,
    ) -> Result<Slam, SlamError> {
        let mut slam = Slam::new(sensor, options)?;
        slam.imu = Some(inertial::ImuTracker::new(calibration));
        Ok(slam)
    }

    /// One IMU sample (stamped on the cameras' clock), before the frames it precedes. Ignored
    /// without [`Slam::with_imu`]; one out of order is counted and dropped.
    pub fn push_imu(&mut self, sample: dataset::imu::ImuSample) {
        if let Some(imu) = &mut self.imu {
            imu.push(sample);
        }
    }

    fn measure(
        &mut self,
        image: Gray<'_>,
        second: Second<'_>,
    ) -> Result<Vec<MeasuredFeature>, SlamError> {
        let o = &self.options.build;
        let cam = self.sensor.camera();
        let mut features = map::build::undistorted(cam, self.orb.extract(image)?);
        match (&self.sensor, second) {
            (Sensor::Rgbd { depth_per_m, .. }, Second::Depth(depth)) => {
                map::build::measure_depth(
                    o,
                    &mut features,
                    image.width,
                    image.height,
                    depth,
                    *depth_per_m,
                )?;
            }
            (Sensor::Stereo(rig), Second::Right(right)) => {
                let orb = self.orb_right.as_mut().ok_or_else(|| {
                    SlamError::Invalid("a stereo sensor without its right extractor".into())
                })?;
                let rf = map::build::undistorted(&rig.right, orb.extract(right)?);
                map::build::measure_stereo(o, rig, &mut features, &rf);
            }
            (Sensor::Monocular(_), Second::None) => {}
            _ => {
                return Err(SlamError::Invalid(
                    "the frame's second image does not match the sensor (depth for RGB-D, a right image for stereo, none for monocular)".into(),
                ))
            }
        }
        Ok(features)
    }

    fn measurements(&self, features: &[MeasuredFeature]) -> Vec<Measurement> {
        features
            .iter()
            .map(|f| {
                measurement(
                    f,
                    &self.lens,
                    level_scale(&self.options.build.orb, f.keypoint.octave) as f64,
                )
            })
            .collect()
    }

    /// Tracks one frame (and makes a keyframe of it when the map needs one).
    pub fn track(
        &mut self,
        stamp_s: f64,
        index: u32,
        image: Gray<'_>,
        second: Second<'_>,
    ) -> Result<Tracking, SlamError> {
        if image.width != self.size.0 as usize || image.height != self.size.1 as usize {
            return Err(SlamError::Invalid(format!(
                "frame {index} is {}x{}, the camera {}x{}",
                image.width, image.height, self.size.0, self.size.1
            )));
        }
        self.stats.frames += 1;
        let print = fingerprint(image.data);
        let repeated = self.last_fingerprint.replace(print) == Some(print);
        if level_spread(image.data) < BLANK_STD_LEVELS {
            self.stats.blank += 1;
            return Ok(Tracking::Unusable(Unusable::Blank));
        }
        if repeated {
            self.stats.frozen += 1;
            return Ok(Tracking::Unusable(Unusable::Frozen));
        }
        let t0 = Instant::now();
        let features = self.measure(image, second)?;
        let measurements = self.measurements(&features);
        self.stats.seconds.extract += t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let outcome = self.track_features(stamp_s, index, features, measurements);
        self.stats.seconds.track += t1.elapsed().as_secs_f64();
        let outcome = outcome?;
        match outcome {
            Tracking::Initialized | Tracking::Tracked { .. } => self.stats.tracked += 1,
            Tracking::Relocalized { .. } => {
                self.stats.tracked += 1;
                self.stats.relocalized += 1
            }
            Tracking::Inertial { .. } => {
                self.stats.tracked += 1;
                self.stats.inertial_only += 1
            }
            Tracking::Lost => self.stats.lost += 1,
            Tracking::NotInitialized { .. } => self.stats.not_initialized += 1,
            Tracking::Unusable(_) => {}
        }
        Ok(outcome)
    }

    fn lock(&self) -> Result<std::sync::MutexGuard<'_, Graph>, SlamError> {
        self.shared
            .graph
            .lock()
            .map_err(|_| SlamError::Mapping("the mapping thread panicked".into()))
    }

    fn track_features(
        &mut self,
        stamp_s: f64,
        index: u32,
        features: Vec<MeasuredFeature>,
        measurements: Vec<Measurement>,
    ) -> Result<Tracking, SlamError> {
        let initialized = !self.lock()?.keyframes.is_empty();
        if !initialized && matches!(self.sensor, Sensor::Monocular(_)) {
            return self.initialize_monocular(stamp_s, index, features, measurements);
        }
        if !initialized {
            let points = features.iter().filter(|f| f.point_camera.is_some()).count();
            if points < 100 {
                return Ok(Tracking::NotInitialized { points });
            }
            let matched = vec![NO_LANDMARK; features.len()];
            let id = self.insert_keyframe(
                stamp_s,
                index,
                Pose3::identity(),
                features,
                measurements,
                &matched,
                true,
            )?;
            self.record(
                stamp_s,
                index,
                id,
                Pose3::identity(),
                Pose3::identity(),
                Vec::new(),
            );
            self.last_visual_s = Some(stamp_s);
            return Ok(Tracking::Initialized);
        }
        let grid = grid_of(self.size, &features);
        // The last pose, re-read through its keyframe (which the mapper may have moved).
        let (last_pose, candidates) = {
            let g = self.lock()?;
            let last_pose = self.last.map(|(r, rel)| rel.compose(&g.pose(r)));
            let candidates = g.candidates_of(&self.local_keyframes);
            (last_pose, candidates)
        };
        let mut result = None;
        let mut from_imu = None;
        if let Some(last_pose) = last_pose {
            from_imu = match (&mut self.imu, self.frames.last()) {
                (Some(imu), Some(last)) => {
                    let g =
                        self.shared.graph.lock().map_err(|_| {
                            SlamError::Mapping("the mapping thread panicked".into())
                        })?;
                    imu.predict((last.stamp_s, last_pose.inverse()), stamp_s, &|k| {
                        g.pose(k).inverse()
                    })
                }
                _ => None,
            };
            let predicted = match (from_imu, self.velocity) {
                (Some(p), _) => p,
                (None, Some(v)) => v.compose(&last_pose),
                (None, None) => last_pose,
            };
            // Matching by projection alone follows a wrong prediction on repetitive texture
            // (the teddy's fur drags the pose off frame by frame): so a wide search with a
            // strict ratio feeds RANSAC, and only its verified pose seeds the fine search.
            let mut wide = vec![NO_LANDMARK; features.len()];
            search_by_projection(
                &self.options.build.orb,
                &self.lens,
                self.size,
                &features,
                &measurements,
                &grid,
                &predicted,
                &candidates,
                WIDE_RADIUS_PX,
                WIDE_RATIO,
                &mut wide,
            );
            let pairs: Vec<(usize, u32)> = wide
                .iter()
                .enumerate()
                .filter(|(_, l)| **l != NO_LANDMARK)
                .map(|(i, &l)| (i, l))
                .collect();
            if let Some(sol) = self.solve_pairs(&measurements, &pairs)? {
                // RANSAC's inliers stay matched; the fine search adds the rest.
                let mut matched = vec![NO_LANDMARK; features.len()];
                for &k in &sol.inliers {
                    let (i, l) = pairs[k];
                    matched[i] = l;
                }
                if let Some(r) = self.refine_matched(
                    &features,
                    &measurements,
                    &grid,
                    &sol.camera_from_world,
                    &candidates,
                    &mut matched,
                )? {
                    result = Some((r, matched));
                }
            }
            // The prediction was too far off for the window: match descriptors to the whole
            // local map.
            if result.is_none() {
                self.stats.prediction_missed += 1;
                let targets: Vec<(u32, vision::Descriptor)> =
                    candidates.iter().map(|c| (c.id, c.descriptor)).collect();
                if let Some(sol) = self.solve_by_descriptors(&features, &measurements, &targets)? {
                    let mut matched = vec![NO_LANDMARK; features.len()];
                    if let Some(r) = self.track_against(
                        &features,
                        &measurements,
                        &grid,
                        &sol.camera_from_world,
                        &candidates,
                        FINE_RADIUS_PX,
                        &mut matched,
                    )? {
                        result = Some((r, matched));
                    }
                }
            }
        }
        // The IMU's prediction, while it is recent enough to trust.
        let from_imu = from_imu.filter(|_| {
            self.last_visual_s
                .is_some_and(|t| stamp_s - t <= inertial::MAX_INERTIAL_ONLY_S)
        });
        let mut relocalized = false;
        if result.is_none() {
            let t = Instant::now();
            result = self.relocalize(&features, &measurements, &grid)?;
            self.stats.seconds.relocalize += t.elapsed().as_secs_f64();
            // A place recognized far from where the IMU says the camera is, is another place
            // that looks alike.
            if let (Some(((pose, _), _)), Some(p)) = (&result, &from_imu) {
                let rel = pose.compose(&p.inverse());
                if rel.translation_m.norm() > inertial::RELOCALIZATION_AGREE_M
                    || rotation_angle_rad(&rel.rotation).to_degrees()
                        > inertial::RELOCALIZATION_AGREE_DEG
                {
                    self.stats.relocalizations_refused += 1;
                    result = None;
                }
            }
            relocalized = result.is_some();
        }
        let mut inertial_only = None;
        if result.is_none() {
            let points = features.iter().filter(|f| f.point_camera.is_some()).count();
            if let Some(p) = from_imu.filter(|_| points >= 100) {
                result = Some(((p, 0), vec![NO_LANDMARK; features.len()]));
                inertial_only = Some(points);
            }
        }
        if inertial_only.is_none() && result.is_some() {
            self.last_visual_s = Some(stamp_s);
        }
        let Some(((pose, inliers), matched)) = result else {
            self.lost_streak += 1;
            self.velocity = None;
            return Ok(Tracking::Lost);
        };
        self.lost_streak = 0;
        // The local keyframes for the next frame: those sharing this frame's landmarks.
        let (_reference, reference_tracked) = {
            let shared = self.shared.clone();
            let g = shared
                .graph
                .lock()
                .map_err(|_| SlamError::Mapping("the mapping thread panicked".into()))?;
            let mut count: std::collections::HashMap<u32, usize> = Default::default();
            for &l in matched.iter().filter(|&&l| l != NO_LANDMARK) {
                for &(k, _) in &g.landmarks[l as usize].observations {
                    *count.entry(k).or_default() += 1;
                }
            }
            let mut ranked: Vec<(u32, usize)> = count.into_iter().collect();
            ranked.sort_by(|a, b| b.1.cmp(&a.1).then(b.0.cmp(&a.0)));
            let reference = ranked.first().map(|r| r.0).unwrap_or(0);
            let mut local: Vec<u32> = ranked.iter().take(15).map(|r| r.0).collect();
            for (k, _) in g.covisible(reference).into_iter().take(5) {
                if !local.contains(&k) {
                    local.push(k);
                }
            }
            // The newest keyframe too: its fresh landmarks are not yet matched.
            let newest = g.keyframes.len() as u32 - 1;
            if !local.contains(&newest) {
                local.push(newest);
            }
            self.local_keyframes = local;
            // Landmarks of the first keyframes have had no second view yet (ORB-SLAM's nMinObs).
            let min_observations = if g.keyframes.len() <= 2 { 1 } else { 2 };
            let tracked = g.keyframes[reference as usize]
                .landmarks
                .iter()
                .filter(|&&l| {
                    l != NO_LANDMARK
                        && !g.landmarks[l as usize].bad
                        && g.landmarks[l as usize].observations.len() >= min_observations
                })
                .count();
            (reference, tracked)
        };
        let last_world = self.last_world;
        self.velocity = last_world
            .filter(|_| !relocalized)
            .map(|l| pose.compose(&l.inverse()));
        self.last_world = Some(pose);
        self.since_keyframe += 1;
        // ORB-SLAM's rule for stereo and RGB-D: a keyframe when tracking sees clearly fewer of
        // the reference keyframe's landmarks, or few near points are tracked while many could
        // be added, or it has been long.
        let near_m = 40.0 * self.lens.bf / self.lens.pinhole.fx;
        let (mut close_tracked, mut close_free) = (0, 0);
        for (l, f) in matched.iter().zip(&features) {
            if f.point_camera.is_some_and(|p| p.z < near_m) {
                if *l == NO_LANDMARK {
                    close_free += 1;
                } else {
                    close_tracked += 1;
                }
            }
        }
        // ...or when the view has moved on from the newest keyframe (a turn on the spot keeps
        // many landmarks in view, and frames far from any keyframe are only tracked, not adjusted).
        let (moved, since_keyframe_s) = {
            let g = self.lock()?;
            let newest = &g.keyframes[g.keyframes.len() - 1];
            let rel = pose.compose(&newest.camera_from_world.inverse());
            (
                rel.translation_m.norm() > self.options.keyframe_distance_m
                    || rotation_angle_rad(&rel.rotation).to_degrees()
                        > self.options.keyframe_angle_deg,
                stamp_s - newest.stamp_s,
            )
        };
        // Stereo-inertial keeps keyframes close in time, as ORB-SLAM3 does: the first-order
        // bias correction of a preintegration holds over short intervals, and the estimate
        // starts sooner.
        let inertial_due =
            self.imu.is_some() && since_keyframe_s >= inertial::MAX_KEYFRAME_INTERVAL_S;
        // A monocular map grows only by triangulating across keyframes: ORB-SLAM's monocular
        // ratio asks for one sooner.
        let reference_ratio = if matches!(self.sensor, Sensor::Monocular(_)) {
            0.9
        } else {
            0.75
        };
        let need = self.since_keyframe >= self.options.max_keyframe_gap
            || moved
            || inertial_due
            || (inliers as f64) < reference_ratio * reference_tracked as f64
            || (close_tracked < 100 && close_free > 70)
            || relocalized
            || inertial_only.is_some();
        let (reference_pose, id, matches) = if need {
            let id = self.insert_keyframe(
                stamp_s,
                index,
                pose,
                features,
                measurements,
                &matched,
                inertial_only.is_none(),
            )?;
            (pose, id, Vec::new())
        } else {
            let matches = matched
                .iter()
                .zip(&measurements)
                .filter(|(l, _)| **l != NO_LANDMARK)
                .map(|(&l, m)| (*m, l))
                .collect();
            let g = self.lock()?;
            // Stored against the newest keyframe, the one tracking last joined: a loop or
            // bundle adjustment moves a frame with its own neighbourhood, not a far one.
            let newest = g.keyframes.len() as u32 - 1;
            (
                g.keyframes[newest as usize].camera_from_world,
                newest,
                matches,
            )
        };
        self.record(stamp_s, index, id, pose, reference_pose, matches);
        Ok(if let Some(points) = inertial_only {
            Tracking::Inertial { points }
        } else if relocalized {
            Tracking::Relocalized { inliers }
        } else {
            Tracking::Tracked { inliers }
        })
    }

    fn record(
        &mut self,
        stamp_s: f64,
        index: u32,
        reference: u32,
        pose: Pose3,
        reference_pose: Pose3,
        matches: Vec<(Measurement, u32)>,
    ) {
        let camera_from_reference = pose.compose(&reference_pose.inverse());
        self.last = Some((reference, camera_from_reference));
        self.frames.push(FrameRecord {
            stamp_s,
            index,
            reference,
            camera_from_reference,
            matches,
        });
    }

    /// Projection search from `start`, pose optimization, a second finer search from the
    /// optimized pose and a final optimization. `None` below the inlier minimum.
    #[allow(clippy::too_many_arguments)]
    fn track_against(
        &self,
        features: &[MeasuredFeature],
        measurements: &[Measurement],
        grid: &vision::PixelGrid,
        start: &Pose3,
        candidates: &[Candidate],
        radius_px: f64,
        matched: &mut [u32],
    ) -> Result<Option<(Pose3, usize)>, SlamError> {
        let (made, _) = search_by_projection(
            &self.options.build.orb,
            &self.lens,
            self.size,
            features,
            measurements,
            grid,
            start,
            candidates,
            radius_px,
            MATCH_RATIO,
            matched,
        );
        if made < self.options.min_inliers {
            return Ok(None);
        }
        self.refine_matched(features, measurements, grid, start, candidates, matched)
    }

    /// Pose optimization over the matches so far, a fine projection search from the optimized
    /// pose for the rest, and a final optimization; counts each landmark's visibility. `None`
    /// below the inlier minimum.
    fn refine_matched(
        &self,
        features: &[MeasuredFeature],
        measurements: &[Measurement],
        grid: &vision::PixelGrid,
        start: &Pose3,
        candidates: &[Candidate],
        matched: &mut [u32],
    ) -> Result<Option<(Pose3, usize)>, SlamError> {
        let (pose, inliers) = self.optimize_matched(measurements, start, matched)?;
        if inliers < self.options.min_inliers {
            return Ok(None);
        }
        let (_, visible) = search_by_projection(
            &self.options.build.orb,
            &self.lens,
            self.size,
            features,
            measurements,
            grid,
            &pose,
            candidates,
            FINE_RADIUS_PX,
            MATCH_RATIO,
            matched,
        );
        let (pose, inliers) = self.optimize_matched(measurements, &pose, matched)?;
        if inliers < self.options.min_inliers {
            return Ok(None);
        }
        let mut g = self.lock()?;
        for (c, v) in candidates.iter().zip(&visible) {
            if *v {
                g.landmarks[c.id as usize].visible += 1;
            }
        }
        for &l in matched.iter().filter(|&&l| l != NO_LANDMARK) {
            g.landmarks[l as usize].found += 1;
        }
        Ok(Some((pose, inliers)))
    }

    /// Optimizes the pose over the matched landmarks and unmatches the outliers.
    fn optimize_matched(
        &self,
        measurements: &[Measurement],
        start: &Pose3,
        matched: &mut [u32],
    ) -> Result<(Pose3, usize), SlamError> {
        let idx: Vec<usize> = (0..matched.len())
            .filter(|&i| matched[i] != NO_LANDMARK)
            .collect();
        let (points, ms): (Vec<Vector3<f64>>, Vec<Measurement>) = {
            let g = self.lock()?;
            idx.iter()
                .map(|&i| (g.landmarks[matched[i] as usize].position_w, measurements[i]))
                .unzip()
        };
        let mut outlier = vec![false; idx.len()];
        let (pose, inliers) = optimize_pose(&self.lens, &points, &ms, start, &mut outlier);
        for (k, &i) in idx.iter().enumerate() {
            if outlier[k] {
                matched[i] = NO_LANDMARK;
            }
        }
        Ok((pose, inliers))
    }

    /// Finds the frame in the map again: keyframes ranked by bag of words (or the newest ones
    /// before there is a vocabulary), descriptor matches to their landmarks, PnP with RANSAC,
    /// then tracking against that keyframe's neighbourhood.
    #[allow(clippy::type_complexity)]
    fn relocalize(
        &mut self,
        features: &[MeasuredFeature],
        measurements: &[Measurement],
        grid: &vision::PixelGrid,
    ) -> Result<Option<((Pose3, usize), Vec<u32>)>, SlamError> {
        let ranked: Vec<u32> = {
            let g = self.lock()?;
            let n = g.keyframes.len() as u32;
            match &g.vocabulary {
                Some(voc) => {
                    let descriptors: Vec<_> = features.iter().map(|f| f.descriptor).collect();
                    let (bow, _) = voc.transform(&descriptors, 0);
                    let mut scored: Vec<(u32, f32)> = g
                        .keyframes
                        .iter()
                        .enumerate()
                        .map(|(k, kf)| {
                            (k as u32, map::vocabulary::Vocabulary::score(&bow, &kf.bow))
                        })
                        .collect();
                    scored.sort_by(|a, b| b.1.total_cmp(&a.1));
                    scored.into_iter().take(5).map(|s| s.0).collect()
                }
                None => (n.saturating_sub(5)..n).rev().collect(),
            }
        };
        for kf in ranked {
            let (targets, local, candidates) = {
                let g = self.lock()?;
                let k = &g.keyframes[kf as usize];
                let targets: Vec<(u32, vision::Descriptor)> = k
                    .landmarks
                    .iter()
                    .filter(|&&l| l != NO_LANDMARK && !g.landmarks[l as usize].bad)
                    .map(|&l| (l, g.landmarks[l as usize].descriptor))
                    .collect();
                let mut local = vec![kf];
                local.extend(g.covisible_window(kf, 10));
                let candidates = g.candidates_of(&local);
                (targets, local, candidates)
            };
            let Some(solution) = self.solve_by_descriptors(features, measurements, &targets)?
            else {
                continue;
            };
            let mut matched = vec![NO_LANDMARK; features.len()];
            if let Some(r) = self.track_against(
                features,
                measurements,
                grid,
                &solution.camera_from_world,
                &candidates,
                10.0,
                &mut matched,
            )? {
                if r.1 >= 50 {
                    self.local_keyframes = local;
                    return Ok(Some((r, matched)));
                }
            }
        }
        Ok(None)
    }

    /// Descriptor matches to `targets` (no geometric prior) and PnP with RANSAC.
    fn solve_by_descriptors(
        &self,
        features: &[MeasuredFeature],
        measurements: &[Measurement],
        targets: &[(u32, vision::Descriptor)],
    ) -> Result<Option<vision::PnpSolution>, SlamError> {
        let pairs = graph::match_descriptors(features, targets, 50, 0.75);
        self.solve_pairs(measurements, &pairs)
    }

    /// PnP with RANSAC over `(feature, landmark)` pairs.
    fn solve_pairs(
        &self,
        measurements: &[Measurement],
        pairs: &[(usize, u32)],
    ) -> Result<Option<vision::PnpSolution>, SlamError> {
        if pairs.len() < 15 {
            return Ok(None);
        }
        let points: Vec<Vector3<f64>> = {
            let g = self.lock()?;
            pairs
                .iter()
                .map(|&(_, l)| g.landmarks[l as usize].position_w)
                .collect()
        };
        let pixels: Vec<(f64, f64)> = pairs
            .iter()
            .map(|&(i, _)| (measurements[i].u, measurements[i].v))
            .collect();
        let sigmas: Vec<f64> = pairs
            .iter()
            .map(|&(i, _)| 1.0 / measurements[i].information.sqrt())
            .collect();
        Ok(vision::solve_pnp_ransac(
            &points,
            &pixels,
            &sigmas,
            &self.lens.pinhole,
            // Tracking's pairs are mostly right: the adaptive count stops early, and a floor
            // of 20 draws is enough to be sure.
            &PnpOptions {
                min_iterations: 20,
                ..PnpOptions::default()
            },
            12,
        )?)
    }

    #[allow(clippy::too_many_arguments)]
    fn insert_keyframe(
        &mut self,
        stamp_s: f64,
        index: u32,
        pose: Pose3,
        features: Vec<MeasuredFeature>,
        measurements: Vec<Measurement>,
        matched: &[u32],
        visual: bool,
    ) -> Result<u32, SlamError> {
        let world_from_camera = pose.inverse();
        let id = {
            let mut g = self.lock()?;
            let id = g.keyframes.len() as u32;
            let n = features.len();
            g.keyframes.push(Kf {
                stamp_s,
                index,
                camera_from_world: pose,
                features,
                measurements,
                landmarks: vec![NO_LANDMARK; n],
                bow: Vec::new(),
                parent: None,
            });
            for (i, &l) in matched.iter().enumerate() {
                if l != NO_LANDMARK && !g.landmarks[l as usize].bad {
                    g.add_observation(l, id, i as u32);
                }
            }
            for i in 0..n {
                if g.keyframes[id as usize].landmarks[i] != NO_LANDMARK {
                    continue;
                }
                let (p, d, octave) = {
                    let f = &g.keyframes[id as usize].features[i];
                    (f.point_camera, f.descriptor, f.keypoint.octave)
                };
                if let Some(p) = p {
                    let l = g.landmarks.len() as u32;
                    g.landmarks.push(Lm {
                        position_w: world_from_camera.transform_point(p),
                        descriptor: d,
                        observations: Vec::new(),
                        first_kf: id,
                        visible: 1,
                        found: 1,
                        bad: false,
                        scale_distance_m: p.norm()
                            * level_scale(&self.options.build.orb, octave) as f64,
                        merged_into: None,
                    });
                    g.add_observation(l, id, i as u32);
                }
            }
            id
        };
        self.since_keyframe = 0;
        if !self.local_keyframes.contains(&id) {
            self.local_keyframes.push(id);
        }
        self.send_to_mapper(id)?;
        self.pace_mapping()?;
        if let (Some(imu), true) = (&mut self.imu, visual) {
            let g = self
                .shared
                .graph
                .lock()
                .map_err(|_| SlamError::Mapping("the mapping thread panicked".into()))?;
            imu.keyframe_added(id, stamp_s, &|k| g.pose(k).inverse());
        }
        Ok(id)
    }

    /// Queues a new keyframe for the mapper.
    pub(crate) fn send_to_mapper(&mut self, id: u32) -> Result<(), SlamError> {
        if let Ok(mut p) = self.shared.pending.lock() {
            *p += 1;
            self.stats.mapper_queue_max = self.stats.mapper_queue_max.max(*p);
        }
        match &self.to_mapper {
            Some(tx) => tx
                .send(id)
                .map_err(|_| SlamError::Mapping("the mapping thread is gone".into())),
            None => Ok(()),
        }
    }

    /// `sequential`: waits for the mapper to finish. Monocular: waits while more than
    /// [`MONOCULAR_MAX_PENDING`] keyframes are queued, since its map grows only by the
    /// mapper's triangulation and tracking far ahead of it runs out of landmarks.
    pub(crate) fn pace_mapping(&mut self) -> Result<(), SlamError> {
        let t = Instant::now();
        let r = if self.options.sequential {
            self.wait_for_mapping(0)
        } else if matches!(self.sensor, Sensor::Monocular(_)) {
            self.wait_for_mapping(MONOCULAR_MAX_PENDING)
        } else {
            Ok(())
        };
        self.stats.seconds.mapping_wait += t.elapsed().as_secs_f64();
        r
    }

    fn wait_for_mapping(&self, queued: usize) -> Result<(), SlamError> {
        let mut p = self
            .shared
            .pending
            .lock()
            .map_err(|_| SlamError::Mapping("the mapping thread panicked".into()))?;
        while *p > queued {
            let (q, _) = self
                .shared
                .idle
                .wait_timeout(p, Duration::from_millis(200))
                .map_err(|_| SlamError::Mapping("the mapping thread panicked".into()))?;
            p = q;
            if self.mapper.as_ref().is_some_and(|h| h.is_finished()) {
                return Err(SlamError::Mapping("the mapping thread ended early".into()));
            }
        }
        Ok(())
    }

    /// The statistics so far (tracking's own, and the mapper's loops).
    pub fn stats(&self) -> SlamStats {
        let mut s = self.stats.clone();
        if let (Ok(m), Ok(g)) = (self.shared.stats.lock(), self.shared.graph.lock()) {
            s.loops = m.loops.clone();
            s.triangulated = m.triangulated;
            s.culled_keyframes = m.culled_keyframes;
            s.keyframes = g.keyframes.iter().filter(|k| k.parent.is_none()).count();
            s.landmarks = g.landmarks.iter().filter(|l| !l.bad).count();
            let t = m.seconds;
            s.seconds.fuse_and_cull = t.fuse_and_cull;
            s.seconds.local_ba = t.local_ba;
            s.seconds.loop_detect = t.loop_detect;
            s.seconds.loop_correct = t.loop_correct;
            s.seconds.global_ba = t.global_ba;
        }
        s.imu = self.imu.as_ref().map(|i| i.stats().clone());
        s
    }

    /// Lets the mapper finish its queue, runs a global bundle adjustment and returns the
    /// trajectory, the keyframes and the relocalization map.
    pub fn finish(mut self, source: &str) -> Result<SlamResult, SlamError> {
        drop(self.to_mapper.take());
        if let Some(h) = self.mapper.take() {
            h.join()
                .map_err(|_| SlamError::Mapping("the mapping thread panicked".into()))?;
        }
        let t = Instant::now();
        {
            let mut g = self.lock()?;
            if g.keyframes.is_empty() {
                return Err(SlamError::Invalid(format!(
                    "the sequence never initialized: no frame had 100 points with {} ({} frames tried)",
                    match self.sensor {
                        Sensor::Rgbd { .. } => "valid depth",
                        Sensor::Stereo(_) => "a stereo match",
                        Sensor::Monocular(_) => "enough parallax to a first view (monocular)",
                    },
                    self.stats.not_initialized
                )));
            }
            // Landmarks gain the views from a metre or two aside before the last adjustment.
            mapping::fuse_across(&mut g, &self.options.build.orb, &self.lens, self.size);
            mapping::global_bundle_adjustment(&mut g, &self.lens);
        }
        if let Ok(mut m) = self.shared.stats.lock() {
            m.seconds.global_ba += t.elapsed().as_secs_f64();
        }
        let stats = self.stats();
        let g = self.lock()?;
        // Each frame moves with its keyframe, then is solved again against the adjusted
        // landmarks it matched (tracking saw them before bundle adjustment refined them).
        let trajectory = self
            .frames
            .iter()
            .map(|f| {
                let start = f.camera_from_reference.compose(&g.pose(f.reference));
                let (points, ms): (Vec<Vector3<f64>>, Vec<Measurement>) = f
                    .matches
                    .iter()
                    .filter_map(|&(m, l)| {
                        g.resolve(l)
                            .map(|l| (g.landmarks[l as usize].position_w, m))
                    })
                    .unzip();
                let pose = if points.len() >= self.options.min_inliers {
                    let mut outlier = vec![false; points.len()];
                    let (p, n) = optimize_pose(&self.lens, &points, &ms, &start, &mut outlier);
                    if n >= self.options.min_inliers {
                        p
                    } else {
                        start
                    }
                } else {
                    start
                };
                Estimate {
                    stamp_s: f.stamp_s,
                    index: f.index,
                    world_from_camera: pose.inverse(),
                }
            })
            .collect();
        let keyframes = g
            .keyframes
            .iter()
            .filter(|k| k.parent.is_none())
            .map(|k| Estimate {
                stamp_s: k.stamp_s,
                index: k.index,
                world_from_camera: k.camera_from_world.inverse(),
            })
            .collect();
        let map = mapping::to_map(
            &g,
            &self.lens,
            self.sensor.camera(),
            &self.options.build,
            source,
        )?;
        let landmarks_w = g
            .landmarks
            .iter()
            .filter(|l| !l.bad && l.observations.len() >= 2)
            .map(|l| l.position_w)
            .collect();
        Ok(SlamResult {
            trajectory,
            keyframes,
            landmarks_w,
            map,
            stats,
            gravity_w: self.imu.as_ref().and_then(|i| i.gravity_w()),
        })
    }
}
