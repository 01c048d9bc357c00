//! Recorded sequences opened one way whatever their source: EuRoC stereo folders (also what
//! `airswarm video stereo` writes), TUM RGB-D folders, Tello flight folders (one camera and
//! the drone's state) and ROS 2 bags (stereo or RGB-D topics),
//! the frames chosen by a [`FrameSpec`] and handed on as one stream of gray pictures with their
//! right picture or depth. Frames missing either are skipped and counted. SLAM, the surveyed
//! map and relocalization read recordings through it.
//!
//! It knows cameras, pictures and where the camera sits on the body; nothing of features, maps
//! or poses estimated. A folder's ground truth is found here ([`folder_ground_truth`]) but only
//! ever used to score or to survey.

#![warn(missing_docs)]

pub use bag::{Cameras, Rig, TopicChoice};
use camera::Camera;
use dataset::accelerometer::Reading;
use dataset::{DepthImage, FrameSpec, GrayImage};
use eval::trajectory::{Format, Trajectory};
use geometry::rigid::Pose3;
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};

/// Why a recording could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// A folder's files (index, images, calibration) could not be read.
    #[error(transparent)]
    Dataset(#[from] dataset::DatasetError),
    /// The camera calibration given could not be read.
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
    /// A bag could not be opened or read.
    #[error(transparent)]
    Bag(#[from] bag::BagError),
    /// The recording and its options do not fit together (a depth image of another size than
    /// its picture, a camera given where the recording has its own).
    #[error("{0}")]
    Invalid(String),
}

/// A recording to open, by kind and place.
#[derive(Debug, Clone)]
pub enum Recording {
    /// A EuRoC MAV folder (the one holding `mav0`): cam0 left, cam1 right.
    Euroc {
        /// The folder holding `mav0`.
        dir: PathBuf,
    },
    /// A TUM RGB-D folder and its camera's calibration (ROS camera_info YAML).
    Tum {
        /// The sequence folder (holding `rgb.txt` and `depth.txt`).
        dir: PathBuf,
        /// The camera_info YAML of its camera.
        camera: PathBuf,
    },
    /// A rosbag2 folder, `.mcap` or `.db3` and the topics chosen in it.
    Bag {
        /// The bag folder or its storage file.
        path: PathBuf,
        /// Which topics carry the pictures.
        topics: TopicChoice,
    },
    /// A Tello flight folder ([`dataset::tello`]; `camera`, a ROS camera_info YAML, replaces
    /// its `calib.txt`), or a Tello's recording as `airswarm run --video --record` writes it
    /// ([`bag::tello`]: MCAP or a rosbag2 folder; its camera_info gives the camera).
    Tello {
        /// The flight folder, or the recording (MCAP file or rosbag2 folder).
        dir: PathBuf,
        /// A camera_info YAML replacing a folder's `calib.txt` (refused for a recording).
        camera: Option<PathBuf>,
    },
}

impl Recording {
    /// Where it is read from, for messages.
    pub fn path(&self) -> &Path {
        match self {
            Recording::Euroc { dir }
            | Recording::Tum { dir, .. }
            | Recording::Tello { dir, .. } => dir,
            Recording::Bag { path, .. } => path,
        }
    }
}

/// A folder frame to read: its index and stamp, its image and the second image's file (none
/// for a monocular recording's, or where only the pictures are read).
#[derive(Debug, Clone)]
struct Pending {
    index: usize,
    stamp_s: f64,
    image: PathBuf,
    second: Option<PathBuf>,
}

/// A frame read: the tracked picture and the right picture or the depth.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The frame's index in the recording (what a [`FrameSpec`] selects by).
    pub index: usize,
    /// Its stamp (seconds, the recording's clock).
    pub stamp_s: f64,
    /// The tracked picture (the left one of a stereo pair).
    pub image: GrayImage,
    /// The right picture or the depth, if the recording has either.
    pub second: LoadedSecond,
}

/// What comes with a frame's tracked picture.
#[derive(Debug, Clone)]
pub enum LoadedSecond {
    /// A stereo recording's right picture.
    Right(GrayImage),
    /// An RGB-D recording's depth image (same size as the picture).
    Depth(DepthImage),
    /// A monocular recording's frame.
    None,
}

/// What the stream yields.
#[derive(Debug, Clone)]
pub enum Item {
    /// A frame read.
    Frame(Loaded),
    /// A selected frame with no right image (stereo) or no depth (RGB-D).
    Skipped {
        /// The frame's index in the recording.
        index: usize,
    },
}

impl From<bag::BagItem> for Item {
    fn from(i: bag::BagItem) -> Item {
        match i {
            bag::BagItem::Frame(f) => Item::Frame(Loaded {
                index: f.index,
                stamp_s: f.stamp_s,
                image: f.image,
                second: match f.second {
                    bag::Partner::Right(g) => LoadedSecond::Right(g),
                    bag::Partner::Depth(d) => LoadedSecond::Depth(d),
                },
            }),
            bag::BagItem::Unpaired { index, .. } => Item::Skipped { index },
        }
    }
}

#[derive(Debug, Clone)]
enum Source {
    Folder(Vec<Pending>),
    Bag(Box<bag::Sequence>, FrameSpec),
    TelloBag(Box<bag::tello::TelloBag>, FrameSpec),
}

/// A recording's IMU as stereo-inertial tracking takes it.
#[derive(Debug, Clone)]
pub struct RecordedImu {
    /// Gyroscope and accelerometer samples, in file order (stamps on the frames' clock).
    pub samples: Vec<dataset::imu::ImuSample>,
    /// `T_camera_imu` of the tracked camera.
    pub camera_from_imu: Pose3,
    /// The IMU's noise model (a bag's is a consumer MEMS part's default at its message rate).
    pub noise: dataset::imu::ImuNoise,
    /// Rows that could not be read (counted, not used).
    pub unreadable_rows: usize,
}

/// The opened recording: the sensor, what it holds and how to read it.
#[derive(Debug, Clone)]
pub struct Opened {
    /// The cameras: a stereo rig, an RGB-D camera or a single camera.
    pub cameras: Cameras,
    /// Frames selected (for a bag: pictures on its tracked topic that the selection takes,
    /// before pairing).
    pub selected: usize,
    /// Selected folder frames with no right image or depth (a bag's are met while reading).
    pub skipped: Vec<usize>,
    /// `T_body_camera` of the tracked camera (identity for TUM, whose ground truth is the
    /// camera's; a bag's body is its IMU's frame when `/tf_static` links it, else the camera).
    pub body_from_camera: Pose3,
    /// Accelerometer readings for levelling, and `R_camera_imu`.
    pub accelerometer: Option<(Vec<Reading>, Matrix3<f64>)>,
    /// Why a recording's accelerometer was not used.
    pub accelerometer_note: Option<String>,
    /// The whole IMU (gyroscope and accelerometer, in file order) for stereo-inertial
    /// tracking, where the recording has one.
    pub imu: Option<RecordedImu>,
    /// A Tello recording's state (a folder's one per frame, a recording's as the drone sent
    /// it), stamped on the frames' clock and in order: for a monocular map's scale.
    pub tello_state: Option<Vec<dataset::tello::TelloState>>,
    /// What was opened, in words, for messages and reports.
    pub description: String,
    source: Source,
}

/// Opens a recording: reads its cameras, rig, IMU or Tello state, and which of the `frames`
/// selected it holds; the pictures themselves are read by [`Opened::read`].
pub fn open(recording: &Recording, frames: &FrameSpec) -> Result<Opened, RecordingError> {
    match recording {
        Recording::Euroc { dir } => {
            let left = dataset::euroc_camera(dir, "cam0")?;
            let right = dataset::euroc_camera(dir, "cam1")?;
            let rig = Rig {
                left: left.camera.clone(),
                right: right.camera.clone(),
                body_from_left: left.body_from_camera,
                body_from_right: right.body_from_camera,
            };
            let mut pending = Vec::new();
            let mut skipped = Vec::new();
            for f in frames.select(&left.frames) {
                match right
                    .frames
                    .iter()
                    .find(|r| (r.stamp_s - f.stamp_s).abs() < 1e-4)
                {
                    Some(r) => pending.push(Pending {
                        index: f.index,
                        stamp_s: f.stamp_s,
                        image: f.path.clone(),
                        second: Some(r.path.clone()),
                    }),
                    None => skipped.push(f.index),
                }
            }
            let imu = dataset::imu::euroc(dir).map(|imu| RecordedImu {
                camera_from_imu: left.body_from_camera.inverse().compose(&imu.body_from_imu),
                samples: imu.samples,
                noise: imu.noise,
                unreadable_rows: imu.unreadable_rows,
            });
            let accelerometer = imu.as_ref().map(|imu| {
                let readings = imu
                    .samples
                    .iter()
                    .map(|s| (s.stamp_s, s.accel_m_s2))
                    .collect();
                (readings, imu.camera_from_imu.rotation)
            });
            Ok(Opened {
                cameras: Cameras::Stereo(Box::new(rig)),
                selected: pending.len() + skipped.len(),
                skipped,
                body_from_camera: left.body_from_camera,
                accelerometer,
                accelerometer_note: None,
                imu,
                tello_state: None,
                description: format!("EuRoC stereo {}", dir.display()),
                source: Source::Folder(pending),
            })
        }
        Recording::Tum { dir, camera } => open_tum(dir, camera, frames, true),
        Recording::Tello { dir, camera }
            if dir.is_file() || dir.join("metadata.yaml").is_file() =>
        {
            if camera.is_some() {
                return Err(RecordingError::Invalid(format!(
                    "{}: a recording's camera_info gives its camera (--camera is for a folder's calib.txt)",
                    dir.display()
                )));
            }
            open_tello_bag(dir, frames)
        }
        Recording::Tello { dir, camera } => open_tello(dir, camera.as_deref(), frames),
        Recording::Bag { path, topics } => {
            let s = bag::Sequence::open(path, topics)?;
            let selected = (0..s.pictures as usize)
                .filter(|&i| frames.contains(i))
                .count();
            Ok(Opened {
                cameras: s.setup.cameras.clone(),
                selected,
                skipped: Vec::new(),
                body_from_camera: s.setup.body_from_camera,
                accelerometer: s
                    .setup
                    .accelerometer
                    .as_ref()
                    .map(|a| (a.readings.clone(), a.camera_from_imu)),
                accelerometer_note: s.setup.accelerometer_note.clone(),
                imu: s.setup.accelerometer.as_ref().map(|a| RecordedImu {
                    samples: a.samples.clone(),
                    camera_from_imu: a.camera_from_imu_pose,
                    // A bag carries no noise model: a consumer MEMS part's, at the rate the
                    // messages came.
                    noise: dataset::imu::ImuNoise {
                        rate_hz: dataset::imu::rate_hz(&a.samples),
                        ..Default::default()
                    },
                    unreadable_rows: 0,
                }),
                tello_state: None,
                description: s.description.clone(),
                source: Source::Bag(Box::new(s), frames.clone()),
            })
        }
    }
}

/// A Tello flight folder: its pictures, and its state for levelling (the attitude's gravity)
/// and scale.
fn open_tello(
    dir: &Path,
    camera: Option<&Path>,
    frames: &FrameSpec,
) -> Result<Opened, RecordingError> {
    let camera = camera.map(Camera::load).transpose()?;
    let flight = dataset::tello::open(dir, camera)?;
    let mut pending = Vec::new();
    let mut states = Vec::new();
    for (f, s) in flight.frames.iter().zip(&flight.states) {
        if frames.contains(f.index) {
            pending.push(Pending {
                index: f.index,
                stamp_s: f.stamp_s,
                image: f.path.clone(),
                second: None,
            });
            states.push(*s);
        }
    }
    let dropped = flight.unreadable_rows + flight.missing_pictures + flight.out_of_order;
    let note = (dropped > 0).then(|| {
        format!(
            "state.csv: {} rows unreadable, {} with no picture, {} out of order: not used",
            flight.unreadable_rows, flight.missing_pictures, flight.out_of_order
        )
    });
    Ok(Opened {
        cameras: Cameras::Mono(flight.camera.clone()),
        selected: pending.len(),
        skipped: Vec::new(),
        body_from_camera: tello_body_from_camera(),
        accelerometer: tello_gravity(&states),
        accelerometer_note: note,
        imu: None,
        tello_state: Some(states),
        description: format!(
            "Tello flight {} ({})",
            dir.display(),
            flight.fields.describe()
        ),
        source: Source::Folder(pending),
    })
}

/// Opens a recording for its pictures alone (`reloc eval`'s queries): as [`open`], but each
/// folder frame reads one picture, the tracked camera's or, with `right`, a stereo pair's right
/// one (nothing else is read), and a TUM frame without depth is kept. A bag's frames come whole,
/// the right picture as their second.
pub fn open_pictures(
    recording: &Recording,
    frames: &FrameSpec,
    right: bool,
) -> Result<Opened, RecordingError> {
    let mut opened = match recording {
        Recording::Tum { dir, camera } => open_tum(dir, camera, frames, false)?,
        _ => open(recording, frames)?,
    };
    let stereo = matches!(opened.cameras, Cameras::Stereo(_));
    if let Source::Folder(pending) = &mut opened.source {
        for p in pending {
            if let Some(second) = p.second.take().filter(|_| right && stereo) {
                p.image = second;
            }
        }
    }
    Ok(opened)
}

/// A TUM RGB-D folder; frames without depth are skipped when `with_depth`.
fn open_tum(
    dir: &Path,
    camera: &Path,
    frames: &FrameSpec,
    with_depth: bool,
) -> Result<Opened, RecordingError> {
    let camera = Camera::load(camera)?;
    let tum = dataset::tum_sequence(dir)?;
    let mut pending = Vec::new();
    let mut skipped = Vec::new();
    for (f, d) in tum.rgb.iter().zip(&tum.depth) {
        if !frames.contains(f.index) {
            continue;
        }
        match (d, with_depth) {
            (None, true) => skipped.push(f.index),
            (d, _) => pending.push(Pending {
                index: f.index,
                stamp_s: f.stamp_s,
                image: f.path.clone(),
                second: d.as_ref().filter(|_| with_depth).map(|d| d.path.clone()),
            }),
        }
    }
    Ok(Opened {
        cameras: Cameras::Rgbd {
            camera,
            depth_per_m: 5000.0,
        },
        selected: pending.len() + skipped.len(),
        skipped,
        body_from_camera: Pose3::identity(),
        accelerometer: dataset::accelerometer::tum(dir)
            .map(|r| (r, dataset::accelerometer::tum_camera_from_kinect())),
        accelerometer_note: None,
        imu: None,
        tello_state: None,
        description: format!("TUM RGB-D {}", dir.display()),
        source: Source::Folder(pending),
    })
}

/// Gravity from a Tello's attitude (else accelerations), as accelerometer readings in its body
/// frame, with `R_camera_body`.
fn tello_gravity(states: &[dataset::tello::TelloState]) -> Option<(Vec<Reading>, Matrix3<f64>)> {
    let readings: Vec<Reading> = states
        .iter()
        .filter_map(|s| {
            let f = s.hover_specific_force_m_s2()?;
            Some((s.stamp_s, nalgebra::Vector3::new(f[0], f[1], f[2])))
        })
        .collect();
    (!readings.is_empty()).then(|| (readings, dataset::tello::camera_from_body()))
}

fn tello_body_from_camera() -> Pose3 {
    Pose3 {
        rotation: dataset::tello::camera_from_body().transpose(),
        translation_m: nalgebra::Vector3::zeros(),
    }
}

/// A Tello's recording: its pictures and its state strings.
fn open_tello_bag(path: &Path, frames: &FrameSpec) -> Result<Opened, RecordingError> {
    let b = bag::tello::open(path, None)?;
    let mut states: Vec<dataset::tello::TelloState> = Vec::new();
    let mut out_of_order = 0;
    for (stamp_s, raw) in &b.states {
        if states.last().is_some_and(|s| s.stamp_s >= *stamp_s) {
            out_of_order += 1;
            continue;
        }
        states.push(dataset::tello::TelloState::from_sdk(*stamp_s, raw));
    }
    let fields = dataset::tello::StateFields::of(&states);
    let selected = (0..b.pictures as usize)
        .filter(|&i| frames.contains(i))
        .count();
    let mut notes = Vec::new();
    if b.unreadable_states + out_of_order > 0 {
        notes.push(format!(
            "{}: {} state messages unreadable, {} out of order: not used",
            b.state_topic, b.unreadable_states, out_of_order
        ));
    }
    if !b.others.is_empty() {
        notes.push(format!(
            "mapping {}; the recording also has {}",
            b.image_topic,
            b.others.join(", ")
        ));
    }
    Ok(Opened {
        cameras: Cameras::Mono(b.camera.clone()),
        selected,
        skipped: Vec::new(),
        body_from_camera: tello_body_from_camera(),
        accelerometer: tello_gravity(&states),
        accelerometer_note: (!notes.is_empty()).then(|| notes.join("; ")),
        imu: None,
        description: format!(
            "Tello recording {} ({}, {} state messages; {})",
            path.display(),
            b.image_topic,
            states.len(),
            fields.describe()
        ),
        tello_state: Some(states),
        source: Source::TelloBag(Box::new(b), frames.clone()),
    })
}

impl Opened {
    /// The frames in order (a bag's read and decoded on a thread of its own, a few ahead).
    pub fn read(&self) -> Box<dyn Iterator<Item = Result<Item, RecordingError>> + Send> {
        match &self.source {
            Source::Folder(pending) => {
                let depth = matches!(self.cameras, Cameras::Rgbd { .. });
                let skipped = self.skipped.clone();
                let frames = pending.clone().into_iter().map(move |f| {
                    let image = dataset::read_gray(&f.image)?;
                    let second = match f.second {
                        None => LoadedSecond::None,
                        Some(second) if depth => {
                            let d = dataset::read_depth(&second)?;
                            if (d.width, d.height) != (image.width, image.height) {
                                return Err(RecordingError::Invalid(format!(
                                    "{}: depth is {}x{}, the image {}x{}",
                                    second.display(),
                                    d.width,
                                    d.height,
                                    image.width,
                                    image.height
                                )));
                            }
                            LoadedSecond::Depth(d)
                        }
                        Some(second) => LoadedSecond::Right(dataset::read_gray(&second)?),
                    };
                    Ok(Item::Frame(Loaded {
                        index: f.index,
                        stamp_s: f.stamp_s,
                        image,
                        second,
                    }))
                });
                Box::new(
                    skipped
                        .into_iter()
                        .map(|index| Ok(Item::Skipped { index }))
                        .chain(frames),
                )
            }
            Source::Bag(s, spec) => Box::new(s.frames(spec).map(|r| Ok(Item::from(r?)))),
            Source::TelloBag(b, spec) => Box::new(b.pictures(spec).map(|r| {
                let p = r?;
                Ok(Item::Frame(Loaded {
                    index: p.index,
                    stamp_s: p.stamp_s,
                    image: p.image,
                    second: LoadedSecond::None,
                }))
            })),
        }
    }
}

impl Opened {
    /// The tracked camera (the left one of a stereo pair).
    pub fn camera(&self) -> &Camera {
        match &self.cameras {
            Cameras::Stereo(rig) => &rig.left,
            Cameras::Rgbd { camera, .. } | Cameras::Mono(camera) => camera,
        }
    }
}

/// A folder's own ground truth (TUM's `groundtruth.txt`; EuRoC's `groundtruth_tum.txt`, which
/// `airswarm video stereo` writes, or `state_groundtruth_estimate0`), if it has one. A bag has
/// none.
pub fn folder_ground_truth(recording: &Recording) -> Option<Trajectory> {
    let (path, format) = match recording {
        Recording::Bag { .. } | Recording::Tello { .. } => return None,
        Recording::Tum { dir, .. } => (dir.join("groundtruth.txt"), Format::Tum),
        Recording::Euroc { dir } => {
            let tum = dir.join("groundtruth_tum.txt");
            if tum.is_file() {
                (tum, Format::Tum)
            } else {
                (
                    dir.join("mav0/state_groundtruth_estimate0/data.csv"),
                    Format::Euroc,
                )
            }
        }
    };
    let text = std::fs::read_to_string(path).ok()?;
    Trajectory::parse(&text, format).ok()
}
