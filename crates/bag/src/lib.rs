//! ROS 2 recordings as camera sequences: a rosbag2 (MCAP or sqlite3) opened, its camera topics
//! chosen (realsense-ros defaults, else by type, else the user's choice), the cameras and rig
//! read from `camera_info` and `/tf_static`, the accelerometer from `sensor_msgs/Imu`, and the
//! pictures streamed as stereo or RGB-D pairs matched by stamp. [`pair`] does the matching for
//! live topics as well; [`tello`] reads one Tello's pictures and state strings as `airswarm run
//! --record` writes them.
//!
//! It knows the ROS 2 messages and bag layouts, nothing of features, maps or SLAM: what it hands
//! on are gray images, depth images, cameras and poses.

#![warn(missing_docs)]

pub mod cdr;
pub mod lens;
pub mod live;
pub mod pair;
pub mod pixels;
pub mod storage;
pub mod tello;

use camera::Camera;
use dataset::{DepthImage, FrameSpec, GrayImage};
use geometry::rigid::Pose3;
use lens::Rectifier;
use nalgebra::{Matrix3, Vector3};
use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use storage::Storage;

/// Why a bag could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The bag as a whole: unreadable storage, no messages, no usable topics.
    #[error("{path}: {what}")]
    Bag {
        /// The bag (folder or file).
        path: String,
        /// What is wrong.
        what: String,
    },
    /// One of its topics: a missing camera_info, a message that does not decode.
    #[error("{path}: topic {topic}: {what}")]
    Topic {
        /// The bag (folder or file).
        path: String,
        /// The topic.
        topic: String,
        /// What is wrong.
        what: String,
    },
}

/// ROS 2 type name of a raw picture.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// ROS 2 type name of a compressed picture (image_transport's `compressed`, `compressedDepth`).
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// ROS 2 type name of a camera calibration.
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// ROS 2 type name of an IMU reading.
pub const IMU: &str = "sensor_msgs/msg/Imu";

/// realsense-ros 4.x's topics for a D4xx (camera name and namespace `camera`).
pub mod realsense {
    /// The left infrared camera (stereo left).
    pub const LEFT: &str = "/camera/camera/infra1/image_rect_raw";
    /// The right infrared camera (stereo right).
    pub const RIGHT: &str = "/camera/camera/infra2/image_rect_raw";
    /// The colour camera.
    pub const RGB: &str = "/camera/camera/color/image_raw";
    /// Depth registered to the colour camera (`align_depth.enable:=true`).
    pub const DEPTH: &str = "/camera/camera/aligned_depth_to_color/image_raw";
    /// The combined gyroscope and accelerometer (`unite_imu_method` set).
    pub const IMU: &str = "/camera/camera/imu";
}

/// Topics the user chose (`--left`, `--right`, `--rgb`, `--depth`, `--imu`), and the frame
/// whose trajectory is written (`--body-frame`).
#[derive(Debug, Clone, Default)]
pub struct TopicChoice {
    /// Stereo left picture topic.
    pub left: Option<String>,
    /// Stereo right picture topic.
    pub right: Option<String>,
    /// RGB-D colour picture topic.
    pub rgb: Option<String>,
    /// RGB-D depth topic.
    pub depth: Option<String>,
    /// `sensor_msgs/Imu` topic.
    pub imu: Option<String>,
    /// tf frame taken as the body (default: the IMU's frame when linked to the camera, else the
    /// camera's).
    pub body_frame: Option<String>,
}

/// Which pictures make a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Topics {
    /// A stereo pair; the left is tracked.
    Stereo {
        /// Left picture topic.
        left: String,
        /// Right picture topic.
        right: String,
    },
    /// A colour camera and depth registered to it; the colour is tracked.
    Rgbd {
        /// Colour picture topic.
        rgb: String,
        /// Depth topic.
        depth: String,
    },
}

/// The camera_info topic beside a picture topic (`.../image_raw[/compressed]` ->
/// `.../camera_info`), as image_transport and the drivers lay them out.
pub fn camera_info_topic(image_topic: &str) -> String {
    let base = image_topic
        .strip_suffix("/compressed")
        .or_else(|| image_topic.strip_suffix("/compressedDepth"))
        .unwrap_or(image_topic);
    match base.rsplit_once('/') {
        Some((ns, _)) => format!("{ns}/camera_info"),
        None => "camera_info".into(),
    }
}

/// Whether a topic's pictures are rectified already (`image_rect`, `image_rect_raw`,
/// `image_rect_color`).
pub fn is_rectified(image_topic: &str) -> bool {
    let base = image_topic
        .strip_suffix("/compressed")
        .unwrap_or(image_topic);
    base.rsplit('/')
        .next()
        .is_some_and(|n| n.starts_with("image_rect"))
}

/// A picture topic offered to the choice.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// The topic name.
    pub topic: String,
    /// Its message type ([`IMAGE`] or [`COMPRESSED_IMAGE`]).
    pub type_name: String,
    /// Messages on it.
    pub count: u64,
    /// From its first message: depth (16UC1, 32FC1, compressedDepth) or a picture.
    pub depth: bool,
}

fn candidate_list(c: &[Candidate]) -> String {
    c.iter()
        .map(|c| {
            format!(
                "  {} ({}, {} messages{})",
                c.topic,
                c.type_name,
                c.count,
                if c.depth { ", depth" } else { "" }
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Whether a picture topic's message is depth (16UC1, 32FC1, compressedDepth).
pub fn is_depth(type_name: &str, message: &[u8]) -> bool {
    if type_name == IMAGE {
        cdr::image(message)
            .is_ok_and(|i| pixels::depth_per_m(&i.encoding).is_some() && i.encoding != "mono16")
    } else {
        cdr::compressed_image(message)
            .is_ok_and(|i| pixels::compressed_depth_encoding(&i.format).is_some())
    }
}

/// Chooses the topics: the user's, else realsense-ros's when present, else the one stereo pair
/// or RGB-D pair the candidates allow; several candidates and no choice is an error listing
/// them. Stereo is preferred when a bag holds both realsense pairs.
pub fn choose(candidates: &[Candidate], choice: &TopicChoice) -> Result<Topics, String> {
    let has = |t: &str| candidates.iter().any(|c| c.topic == t);
    let check = |t: &str, role: &str| -> Result<String, String> {
        if has(t) {
            Ok(t.to_string())
        } else {
            Err(format!(
                "--{role} {t}: no picture topic of that name; the bag's are:\n{}",
                candidate_list(candidates)
            ))
        }
    };
    let stereo = choice.left.is_some() || choice.right.is_some();
    let rgbd = choice.rgb.is_some() || choice.depth.is_some();
    if stereo && rgbd {
        return Err(
            "give --left and --right (stereo) or --rgb and --depth (RGB-D), not both".into(),
        );
    }
    if stereo {
        let (Some(l), Some(r)) = (&choice.left, &choice.right) else {
            return Err("stereo needs both --left and --right".into());
        };
        return Ok(Topics::Stereo {
            left: check(l, "left")?,
            right: check(r, "right")?,
        });
    }
    if rgbd {
        let (Some(c), Some(d)) = (&choice.rgb, &choice.depth) else {
            return Err("RGB-D needs both --rgb and --depth".into());
        };
        return Ok(Topics::Rgbd {
            rgb: check(c, "rgb")?,
            depth: check(d, "depth")?,
        });
    }
    if has(realsense::LEFT) && has(realsense::RIGHT) {
        return Ok(Topics::Stereo {
            left: realsense::LEFT.into(),
            right: realsense::RIGHT.into(),
        });
    }
    if has(realsense::RGB) && has(realsense::DEPTH) {
        return Ok(Topics::Rgbd {
            rgb: realsense::RGB.into(),
            depth: realsense::DEPTH.into(),
        });
    }
    let pictures: Vec<&Candidate> = candidates.iter().filter(|c| !c.depth).collect();
    let depths: Vec<&Candidate> = candidates.iter().filter(|c| c.depth).collect();
    if candidates.is_empty() {
        return Err("the bag has no sensor_msgs/Image or CompressedImage topic".into());
    }
    match (pictures.as_slice(), depths.as_slice()) {
        ([p], [d]) => Ok(Topics::Rgbd {
            rgb: p.topic.clone(),
            depth: d.topic.clone(),
        }),
        ([a, b], []) => {
            let side = |t: &str| {
                let t = t.to_lowercase();
                if t.contains("left") || t.contains("infra1") || t.contains("cam0") {
                    Some(0)
                } else if t.contains("right") || t.contains("infra2") || t.contains("cam1") {
                    Some(1)
                } else {
                    None
                }
            };
            match (side(&a.topic), side(&b.topic)) {
                (Some(0), Some(1)) => Ok(Topics::Stereo {
                    left: a.topic.clone(),
                    right: b.topic.clone(),
                }),
                (Some(1), Some(0)) => Ok(Topics::Stereo {
                    left: b.topic.clone(),
                    right: a.topic.clone(),
                }),
                _ => Err(format!(
                    "two picture topics and their names do not say which is left: give --left and --right:\n{}",
                    candidate_list(candidates)
                )),
            }
        }
        ([_], []) => Err(format!(
            "one picture topic and no depth: mapping needs a stereo pair or RGB-D:\n{}",
            candidate_list(candidates)
        )),
        _ => Err(format!(
            "several camera topics: choose with --left/--right (stereo) or --rgb/--depth (RGB-D):\n{}",
            candidate_list(candidates)
        )),
    }
}

/// `/tf_static` as a tree: the pose of any frame in any other linked to it.
#[derive(Debug, Clone, Default)]
pub struct Transforms {
    /// `T_parent_child` by (parent, child).
    edges: Vec<(String, String, Pose3)>,
}

impl Transforms {
    /// The tree of `/tf_static`'s transforms (those with a zero or non-finite rotation left out).
    pub fn from_messages(transforms: &[cdr::TransformRead]) -> Transforms {
        let mut edges = Vec::new();
        for t in transforms {
            let [x, y, z, w] = t.rotation;
            let v = Vector3::new(t.translation_m[0], t.translation_m[1], t.translation_m[2]);
            if let Some(p) = Pose3::from_quaternion(v, w, x, y, z) {
                edges.push((t.parent.clone(), t.child.clone(), p));
            }
        }
        Transforms { edges }
    }

    /// `T_a_b` (frame b's pose in frame a), through any chain of static transforms.
    pub fn lookup(&self, a: &str, b: &str) -> Option<Pose3> {
        let mut seen: HashMap<&str, Pose3> = HashMap::new();
        seen.insert(a, Pose3::identity());
        let mut queue: VecDeque<&str> = VecDeque::from([a]);
        while let Some(f) = queue.pop_front() {
            let a_f = seen[f];
            if f == b {
                return Some(a_f);
            }
            for (parent, child, t) in &self.edges {
                let next = if parent == f {
                    Some((child.as_str(), a_f.compose(t)))
                } else if child == f {
                    Some((parent.as_str(), a_f.compose(&t.inverse())))
                } else {
                    None
                };
                if let Some((n, pose)) = next {
                    if !seen.contains_key(n) {
                        seen.insert(n, pose);
                        queue.push_back(n);
                    }
                }
            }
        }
        None
    }
}

/// A stereo pair: the tracked cameras and where they sit on the body.
#[derive(Debug, Clone)]
pub struct Rig {
    /// The left (tracked) camera.
    pub left: Camera,
    /// The right camera.
    pub right: Camera,
    /// `T_body_left`.
    pub body_from_left: Pose3,
    /// `T_body_right`.
    pub body_from_right: Pose3,
}

/// The cameras of a sequence, in the tracked (output) cameras' frames.
#[derive(Debug, Clone)]
pub enum Cameras {
    /// A stereo pair.
    Stereo(Box<Rig>),
    /// `depth_per_m`: units per metre of the depth images handed on.
    Rgbd {
        /// The colour camera, which the depth is registered to.
        camera: Camera,
        /// Depth image units per metre (1000 for millimetres).
        depth_per_m: f64,
    },
    /// One camera (a Tello's): no right picture, no depth.
    Mono(Camera),
}

impl Cameras {
    /// What a frame skipped lacks, for messages.
    pub fn missing(&self) -> &'static str {
        match self {
            Cameras::Stereo(_) => "a right image",
            Cameras::Rgbd { .. } => "depth",
            Cameras::Mono(_) => "picture",
        }
    }
}

/// Accelerometer readings (stamp, m/s^2 in the IMU's frame) and the rotation from that frame
/// to the tracked camera's (`R_camera_imu`).
#[derive(Debug, Clone)]
pub struct Accelerometer {
    /// The `sensor_msgs/Imu` topic read.
    pub topic: String,
    /// (stamp in seconds, specific force in m/s^2): finite readings in increasing stamp order.
    pub readings: Vec<(f64, Vector3<f64>)>,
    /// `R_camera_imu`, into the tracked (output) camera's frame.
    pub camera_from_imu: Matrix3<f64>,
    /// Every message's gyroscope and accelerometer in message order, for stereo-inertial
    /// tracking (which counts and drops what is out of order).
    pub samples: Vec<dataset::imu::ImuSample>,
    /// `T_camera_imu`: the rotation above with the translation.
    pub camera_from_imu_pose: Pose3,
}

/// A `sensor_msgs/Imu` as an IMU sample.
pub fn imu_sample(m: &cdr::ImuRead) -> dataset::imu::ImuSample {
    dataset::imu::ImuSample {
        stamp_s: m.header.stamp_s(),
        gyro_rad_s: Vector3::from(m.angular_velocity_rad_s),
        accel_m_s2: Vector3::from(m.linear_acceleration_m_s2),
    }
}

/// One frame: the tracked picture and its partner.
#[derive(Debug, Clone)]
pub struct BagFrame {
    /// Position of the picture among its topic's messages (what `--frames` selects).
    pub index: usize,
    /// The tracked picture's header stamp (seconds).
    pub stamp_s: f64,
    /// The tracked picture, gray, as the tracked camera sees it (see [`Rectifier::apply`]).
    pub image: GrayImage,
    /// The right picture or the depth paired with it.
    pub second: Partner,
}

/// A frame's partner picture.
#[derive(Debug, Clone)]
pub enum Partner {
    /// The stereo right picture.
    Right(GrayImage),
    /// The depth image (units of [`Cameras::Rgbd`]'s `depth_per_m`).
    Depth(DepthImage),
}

/// What the frame stream yields: a frame, or a selected picture that had no partner.
#[derive(Debug, Clone)]
pub enum BagItem {
    /// A paired frame.
    Frame(BagFrame),
    /// A selected picture with no partner within the pairing tolerance.
    Unpaired {
        /// Its position among its topic's messages.
        index: usize,
        /// Its header stamp (seconds).
        stamp_s: f64,
    },
}

/// How a stream's messages become pictures (shared with the live reader).
#[derive(Debug, Clone)]
pub struct ImageDecoder {
    /// The topic it decodes.
    pub topic: String,
    /// The messages are `CompressedImage`s, not `Image`s.
    pub compressed: bool,
    /// `None` for depth.
    pub lens: Option<Arc<Rectifier>>,
    /// Depth: the encoding every message must have.
    pub depth_encoding: Option<String>,
    /// Depth: the colour picture's size it must have.
    pub size: (u32, u32),
}

impl ImageDecoder {
    /// The header stamp of one of this stream's messages.
    pub fn stamp_ns(&self, data: &[u8]) -> Result<i64, String> {
        if self.compressed {
            Ok(cdr::compressed_image(data)
                .map_err(|e| e.0)?
                .header
                .stamp_ns)
        } else {
            Ok(cdr::image(data).map_err(|e| e.0)?.header.stamp_ns)
        }
    }

    /// A message as a gray picture, checked against the camera_info's size and put through its
    /// lens (remapped where the lens rectifies).
    pub fn gray(&self, data: &[u8]) -> Result<GrayImage, String> {
        let g = if self.compressed {
            pixels::compressed_gray(&cdr::compressed_image(data).map_err(|e| e.0)?)?
        } else {
            pixels::gray(&cdr::image(data).map_err(|e| e.0)?)?
        };
        let (w, h) = self.size;
        if (g.width, g.height) != (w as usize, h as usize) {
            return Err(format!(
                "picture is {}x{}, its camera_info says {w}x{h}",
                g.width, g.height
            ));
        }
        Ok(match &self.lens {
            Some(l) => l.apply(g),
            None => g,
        })
    }

    /// A message as a depth image, checked against the first message's encoding and the colour
    /// picture's size.
    pub fn depth(&self, data: &[u8]) -> Result<DepthImage, String> {
        let (d, encoding) = if self.compressed {
            let m = cdr::compressed_image(data).map_err(|e| e.0)?;
            let e = pixels::compressed_depth_encoding(&m.format)
                .unwrap_or("")
                .to_string();
            (pixels::compressed_depth(&m)?, e)
        } else {
            let m = cdr::image(data).map_err(|e| e.0)?;
            (pixels::depth(&m)?, m.encoding.clone())
        };
        if let Some(want) = &self.depth_encoding {
            if &encoding != want {
                return Err(format!("encoding changed from {want} to {encoding}"));
            }
        }
        let (w, h) = self.size;
        if (d.width, d.height) != (w as usize, h as usize) {
            return Err(format!(
                "depth is {}x{}, the colour picture {w}x{h} (give depth aligned to colour: realsense-ros align_depth.enable:=true)",
                d.width, d.height
            ));
        }
        Ok(d)
    }
}

/// The messages a sequence's cameras are read from, from a bag or live: the chosen topics'
/// camera_info, a first message of each picture topic, `/tf_static` and the IMU's messages.
pub struct Heard<'a> {
    /// The topics chosen.
    pub topics: &'a Topics,
    /// The tracked camera's (left or colour).
    pub first_info: &'a cdr::CameraInfoRead,
    /// The right camera's (stereo).
    pub second_info: Option<&'a cdr::CameraInfoRead>,
    /// Whether each picture topic is a CompressedImage.
    pub compressed: (bool, bool),
    /// A message of the tracked picture topic, to check against its camera_info.
    pub first_sample: Option<&'a [u8]>,
    /// Needed for depth (its encoding).
    pub second_sample: Option<&'a [u8]>,
    /// Every `/tf_static` transform.
    pub transforms: &'a [cdr::TransformRead],
    /// The IMU topic and its messages, if one is used.
    pub imu: Option<(&'a str, &'a [cdr::ImuRead])>,
}

/// What [`setup`] makes of them.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The tracked cameras, as the pictures handed on see them.
    pub cameras: Cameras,
    /// `T_body_camera` of the tracked camera; the body is `body_frame`.
    pub body_from_camera: Pose3,
    /// The tf frame taken as the body.
    pub body_frame: String,
    /// The IMU, where one is linked to the camera by `/tf_static` (or shares its frame).
    pub accelerometer: Option<Accelerometer>,
    /// Why an IMU was not used (no `/tf_static` path to the camera, say).
    pub accelerometer_note: Option<String>,
    /// Decodes the tracked picture topic.
    pub first: ImageDecoder,
    /// Decodes the right picture or depth topic.
    pub second: ImageDecoder,
}

/// Why [`setup`] failed, and on which topic.
#[derive(Debug, Clone)]
pub struct SetupError {
    /// The topic at fault; `None` for the bag as a whole.
    pub topic: Option<String>,
    /// What is wrong.
    pub what: String,
}

/// The cameras, rig, body and accelerometer from what was heard.
pub fn setup(h: &Heard, choice: &TopicChoice) -> Result<Setup, SetupError> {
    let te = |topic: &str, what: String| SetupError {
        topic: Some(topic.to_string()),
        what,
    };
    let general = |what: String| SetupError { topic: None, what };
    let first_topic = match h.topics {
        Topics::Stereo { left, .. } => left.clone(),
        Topics::Rgbd { rgb, .. } => rgb.clone(),
    };
    let first_info = h.first_info;
    let first_lens = Rectifier::new(first_info, &first_topic, is_rectified(&first_topic))
        .map_err(|e| te(&camera_info_topic(&first_topic), e))?;
    let first_size = (first_info.width, first_info.height);
    // Check the first picture against its camera_info now, not a minute into the run.
    let first = ImageDecoder {
        topic: first_topic.clone(),
        compressed: h.compressed.0,
        lens: Some(Arc::new(first_lens.clone())),
        depth_encoding: None,
        size: first_size,
    };
    if let Some(d) = h.first_sample {
        first.gray(d).map_err(|e| te(&first_topic, e))?;
    }
    let tf = Transforms::from_messages(h.transforms);
    let camera_frame = first_info.header.frame_id.clone();

    let mut readings = Vec::new();
    let mut samples = Vec::new();
    let mut imu_frame = None;
    let mut last_stamp = f64::NEG_INFINITY;
    if let Some((_, messages)) = h.imu {
        for m in messages {
            let a = Vector3::from(m.linear_acceleration_m_s2);
            let s = m.header.stamp_s();
            samples.push(imu_sample(m));
            if a.iter().all(|v| v.is_finite()) && s > last_stamp {
                readings.push((s, a));
                last_stamp = s;
            }
            imu_frame.get_or_insert(m.header.frame_id.clone());
        }
    }
    let body_frame = match (&choice.body_frame, &imu_frame) {
        (Some(b), _) => b.clone(),
        (None, Some(f)) if tf.lookup(f, &camera_frame).is_some() => f.clone(),
        _ => camera_frame.clone(),
    };
    let body_from_raw = if body_frame == camera_frame {
        Pose3::identity()
    } else {
        tf.lookup(&body_frame, &camera_frame).ok_or_else(|| {
            general(format!(
                "--body-frame {body_frame}: /tf_static has no path from it to the camera's frame {camera_frame}"
            ))
        })?
    };
    // The tracked camera may be the rectified one: turn the raw camera's frame into it.
    let raw_from_out = Pose3 {
        rotation: first_lens.out_from_raw.transpose(),
        translation_m: Vector3::zeros(),
    };
    let body_from_camera = body_from_raw.compose(&raw_from_out);
    let (mut accelerometer, mut accelerometer_note) = (None, None);
    if let (Some((t, _)), Some(f)) = (h.imu, &imu_frame) {
        let camera_from_imu = if f == &camera_frame {
            Some(Pose3::identity())
        } else {
            tf.lookup(&camera_frame, f)
        };
        match camera_from_imu {
            Some(c) if !readings.is_empty() => {
                let out_from_raw = Pose3 {
                    rotation: first_lens.out_from_raw,
                    translation_m: Vector3::zeros(),
                };
                accelerometer = Some(Accelerometer {
                    topic: t.to_string(),
                    readings,
                    camera_from_imu: first_lens.out_from_raw * c.rotation,
                    samples,
                    camera_from_imu_pose: out_from_raw.compose(&c),
                })
            }
            Some(_) => accelerometer_note = Some(format!("{t}: no finite readings")),
            None => {
                accelerometer_note = Some(format!(
                    "{t} not used: /tf_static has no path from its frame {f} to the camera's {camera_frame}"
                ))
            }
        }
    }

    let (cameras, second) = match h.topics {
        Topics::Stereo { right, .. } => {
            let info = h
                .second_info
                .ok_or_else(|| te(right, "no camera_info".into()))?;
            let lens = Rectifier::new(info, right, is_rectified(right))
                .map_err(|e| te(&camera_info_topic(right), e))?;
            let left_out_from_right_out =
                stereo_extrinsic(first_info, &first_lens, info, &lens, &tf)
                    .map_err(|e| te(right, e))?;
            let second = ImageDecoder {
                topic: right.clone(),
                compressed: h.compressed.1,
                lens: Some(Arc::new(lens.clone())),
                depth_encoding: None,
                size: (info.width, info.height),
            };
            if let Some(d) = h.second_sample {
                second.gray(d).map_err(|e| te(right, e))?;
            }
            (
                Cameras::Stereo(Box::new(Rig {
                    left: first_lens.camera.clone(),
                    right: lens.camera,
                    body_from_left: body_from_camera,
                    body_from_right: body_from_camera.compose(&left_out_from_right_out),
                })),
                second,
            )
        }
        Topics::Rgbd { depth, .. } => {
            if first_lens.out_from_raw != Matrix3::identity() {
                return Err(te(
                    &first_topic,
                    "a rectifying rotation on an RGB-D camera would misalign its depth".into(),
                ));
            }
            let sample = h
                .second_sample
                .ok_or_else(|| te(depth, "no message".into()))?;
            let encoding = if h.compressed.1 {
                let m = cdr::compressed_image(sample).map_err(|e| te(depth, e.0))?;
                pixels::compressed_depth_encoding(&m.format)
                    .ok_or_else(|| {
                        te(
                            depth,
                            format!("format {:?} is not compressedDepth", m.format),
                        )
                    })?
                    .to_string()
            } else {
                cdr::image(sample).map_err(|e| te(depth, e.0))?.encoding
            };
            let depth_per_m = pixels::depth_per_m(&encoding).ok_or_else(|| {
                te(
                    depth,
                    format!(
                        "encoding {encoding:?} is not depth (16UC1 millimetres or 32FC1 metres)"
                    ),
                )
            })?;
            let second = ImageDecoder {
                topic: depth.clone(),
                compressed: h.compressed.1,
                lens: None,
                depth_encoding: Some(encoding),
                size: first_size,
            };
            second.depth(sample).map_err(|e| te(depth, e))?;
            (
                Cameras::Rgbd {
                    camera: first_lens.camera.clone(),
                    depth_per_m,
                },
                second,
            )
        }
    };
    Ok(Setup {
        cameras,
        body_from_camera,
        body_frame,
        accelerometer,
        accelerometer_note,
        first,
        second,
    })
}

/// An opened bag with its topics chosen.
#[derive(Debug, Clone)]
pub struct Sequence {
    path: PathBuf,
    storage: Storage,
    /// The topics chosen.
    pub topics: Topics,
    /// Cameras, rig, body and IMU as read from the bag.
    pub setup: Setup,
    /// Messages on the tracked picture topic.
    pub pictures: u64,
    /// What was opened, in words (bag, mode, topics), for messages.
    pub description: String,
}

pub(crate) fn info_of(
    storage: &Storage,
    path: &Path,
    image_topic: &str,
) -> Result<cdr::CameraInfoRead, BagError> {
    let info_topic = camera_info_topic(image_topic);
    let topic_error = |what: String| BagError::Topic {
        path: path.display().to_string(),
        topic: image_topic.to_string(),
        what,
    };
    if storage.type_of(&info_topic) != Some(CAMERA_INFO) {
        return Err(topic_error(format!(
            "no camera_info: the bag has no {info_topic} ({CAMERA_INFO}); record it with the pictures"
        )));
    }
    let kept = storage
        .kept
        .iter()
        .find(|k| k.topic == info_topic)
        .ok_or_else(|| topic_error(format!("{info_topic} has no message")))?;
    cdr::camera_info(&kept.data).map_err(|e| BagError::Topic {
        path: path.display().to_string(),
        topic: info_topic,
        what: e.0,
    })
}

impl Sequence {
    /// Opens `path` (a bag folder, an `.mcap` or a `.db3`) and chooses its topics.
    pub fn open(path: &Path, choice: &TopicChoice) -> Result<Sequence, BagError> {
        let storage = Storage::open(path)?;
        let p = path.display().to_string();
        let bag_error = |what: String| BagError::Bag {
            path: p.clone(),
            what,
        };
        let topic_error = |topic: &str, what: String| BagError::Topic {
            path: p.clone(),
            topic: topic.to_string(),
            what,
        };
        if storage.topics.iter().all(|t| t.count == 0) {
            return Err(bag_error("the bag holds no messages".into()));
        }
        let first_of = |topic: &str| storage.kept.iter().find(|k| k.topic == topic);
        let candidates: Vec<Candidate> = storage
            .topics
            .iter()
            .filter(|t| (t.type_name == IMAGE || t.type_name == COMPRESSED_IMAGE) && t.count > 0)
            .map(|t| Candidate {
                topic: t.name.clone(),
                type_name: t.type_name.clone(),
                count: t.count,
                depth: first_of(&t.name).is_some_and(|k| is_depth(&t.type_name, &k.data)),
            })
            .collect();
        let topics = choose(&candidates, choice).map_err(bag_error)?;
        let (first_topic, second_topic) = match &topics {
            Topics::Stereo { left, right } => (left.clone(), right.clone()),
            Topics::Rgbd { rgb, depth } => (rgb.clone(), depth.clone()),
        };
        let compressed = |t: &str| storage.type_of(t) == Some(COMPRESSED_IMAGE);
        let first_info = info_of(&storage, path, &first_topic)?;
        let second_info = match &topics {
            Topics::Stereo { right, .. } => Some(info_of(&storage, path, right)?),
            Topics::Rgbd { .. } => None,
        };
        let transforms = storage
            .kept
            .iter()
            .filter(|k| k.topic == "/tf_static")
            .map(|k| cdr::tf_message(&k.data).map_err(|e| topic_error("/tf_static", e.0)))
            .collect::<Result<Vec<_>, _>>()?
            .concat();
        // The IMU: the chosen topic, realsense's, or the only one.
        let imus: Vec<&storage::TopicInfo> = storage
            .topics
            .iter()
            .filter(|t| t.type_name == IMU && t.count > 0)
            .collect();
        let imu_topic = match &choice.imu {
            Some(t) if imus.iter().any(|i| &i.name == t) => Some(t.clone()),
            Some(t) => {
                return Err(bag_error(format!(
                    "--imu {t}: no {IMU} topic of that name (the bag has: {})",
                    imus.iter()
                        .map(|i| i.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )))
            }
            None if imus.iter().any(|i| i.name == realsense::IMU) => Some(realsense::IMU.into()),
            None if imus.len() == 1 => Some(imus[0].name.clone()),
            None => None,
        };
        let imu_messages = match &imu_topic {
            Some(t) => storage
                .kept
                .iter()
                .filter(|k| &k.topic == t)
                .map(|k| cdr::imu(&k.data).map_err(|e| topic_error(t, e.0)))
                .collect::<Result<Vec<_>, _>>()?,
            None => Vec::new(),
        };
        let heard = Heard {
            topics: &topics,
            first_info: &first_info,
            second_info: second_info.as_ref(),
            compressed: (compressed(&first_topic), compressed(&second_topic)),
            first_sample: first_of(&first_topic).map(|k| k.data.as_slice()),
            second_sample: first_of(&second_topic).map(|k| k.data.as_slice()),
            transforms: &transforms,
            imu: imu_topic.as_deref().map(|t| (t, imu_messages.as_slice())),
        };
        let setup = setup(&heard, choice).map_err(|e| match e.topic {
            Some(topic) => BagError::Topic {
                path: p.clone(),
                topic,
                what: e.what,
            },
            None => bag_error(e.what),
        })?;
        let pictures = storage
            .topics
            .iter()
            .find(|t| t.name == first_topic)
            .map_or(0, |t| t.count);
        let description = match &topics {
            Topics::Stereo { left, right } => {
                format!("bag {} stereo {left} + {right}", path.display())
            }
            Topics::Rgbd { rgb, depth } => format!("bag {} RGB-D {rgb} + {depth}", path.display()),
        };
        Ok(Sequence {
            path: path.to_path_buf(),
            storage,
            topics,
            setup,
            pictures,
            description,
        })
    }

    /// The bag's path as opened.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The selected frames, read and paired on a thread of their own while the caller works
    /// (a few frames ahead). Dropping the stream stops the reading.
    pub fn frames(&self, spec: &FrameSpec) -> BagFrames {
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        let storage = self.storage.clone();
        let path = self.path.display().to_string();
        let first = self.setup.first.clone();
        let second = self.setup.second.clone();
        let spec = spec.clone();
        let tolerance_ns = match self.topics {
            Topics::Stereo { .. } => pair::STEREO_TOLERANCE_NS,
            Topics::Rgbd { .. } => pair::RGBD_TOLERANCE_NS,
        };
        let depth = matches!(self.topics, Topics::Rgbd { .. });
        let reader = std::thread::spawn(move || {
            let mut pairer = pair::Pairer::new(tolerance_ns);
            let mut index = 0usize;
            let topic_error = |topic: &str, what: String| BagError::Topic {
                path: path.clone(),
                topic: topic.to_string(),
                what,
            };
            let send_ready = |pairer: &mut pair::Pairer, flush: bool| -> Result<bool, BagError> {
                for p in pairer.ready(flush) {
                    let item = match p {
                        pair::Paired::Both {
                            index,
                            first: a,
                            second: b,
                        } => {
                            let image = first
                                .gray(&a.data)
                                .map_err(|e| topic_error(&first.topic, e))?;
                            let second_image = if depth {
                                Partner::Depth(
                                    second
                                        .depth(&b.data)
                                        .map_err(|e| topic_error(&second.topic, e))?,
                                )
                            } else {
                                Partner::Right(
                                    second
                                        .gray(&b.data)
                                        .map_err(|e| topic_error(&second.topic, e))?,
                                )
                            };
                            BagItem::Frame(BagFrame {
                                index,
                                stamp_s: a.stamp_ns as f64 * 1e-9,
                                image,
                                second: second_image,
                            })
                        }
                        pair::Paired::Alone { index, first: a } => BagItem::Unpaired {
                            index,
                            stamp_s: a.stamp_ns as f64 * 1e-9,
                        },
                    };
                    if tx.send(Ok(item)).is_err() {
                        return Ok(false);
                    }
                }
                Ok(true)
            };
            let run = storage.read(&[&first.topic, &second.topic], &mut |m| {
                if m.topic == first.topic {
                    let stamp = first
                        .stamp_ns(m.data)
                        .map_err(|e| topic_error(m.topic, e))?;
                    let i = index;
                    index += 1;
                    if spec.contains(i) {
                        pairer.first(i, stamp, m.data.to_vec());
                    } else {
                        pairer.passed(stamp);
                    }
                } else {
                    let stamp = second
                        .stamp_ns(m.data)
                        .map_err(|e| topic_error(m.topic, e))?;
                    pairer.second(stamp, m.data.to_vec());
                }
                send_ready(&mut pairer, false)
            });
            let end = run.and_then(|_| send_ready(&mut pairer, true).map(|_| ()));
            if let Err(e) = end {
                let _ = tx.send(Err(e));
            }
        });
        BagFrames {
            rx,
            _reader: reader,
        }
    }
}

/// The selected frames in order (see [`Sequence::frames`]).
pub struct BagFrames {
    rx: std::sync::mpsc::Receiver<Result<BagItem, BagError>>,
    _reader: std::thread::JoinHandle<()>,
}

impl Iterator for BagFrames {
    type Item = Result<BagItem, BagError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.rx.recv().ok()
    }
}

/// `T_leftout_rightout`: from the right projection's `P[3] = -fx * baseline` (rectified
/// cameras, as stereo_image_proc and realsense-ros write it), else from `/tf_static` between the
/// two camera_infos' frames.
fn stereo_extrinsic(
    left: &cdr::CameraInfoRead,
    left_lens: &Rectifier,
    right: &cdr::CameraInfoRead,
    right_lens: &Rectifier,
    tf: &Transforms,
) -> Result<Pose3, String> {
    let r = |i: &cdr::CameraInfoRead| {
        let m = Matrix3::from_row_slice(&i.r);
        if m == Matrix3::zeros() {
            Matrix3::identity()
        } else {
            m
        }
    };
    let (tx, ty) = (right.p[3], right.p[7]);
    if (tx != 0.0 || ty != 0.0) && right.p[0] > 0.0 && right.p[5] > 0.0 {
        // Rectified frames differ by a translation only: x_right = x_left - baseline.
        let baseline = Vector3::new(-tx / right.p[0], -ty / right.p[5], 0.0);
        let left_rect_from_right_rect = Pose3 {
            rotation: Matrix3::identity(),
            translation_m: baseline,
        };
        // Output frame to rectified frame: R (raw -> rect) times R_out_raw^T.
        let rect_from_out = |i: &cdr::CameraInfoRead, l: &Rectifier| Pose3 {
            rotation: r(i) * l.out_from_raw.transpose(),
            translation_m: Vector3::zeros(),
        };
        return Ok(rect_from_out(left, left_lens)
            .inverse()
            .compose(&left_rect_from_right_rect)
            .compose(&rect_from_out(right, right_lens)));
    }
    let (lf, rf) = (&left.header.frame_id, &right.header.frame_id);
    let raw = tf.lookup(lf, rf).ok_or_else(|| {
        format!("where is the right camera? its camera_info's P[3] is 0 (not rectified) and /tf_static has no path from {lf} to {rf}")
    })?;
    if raw.translation_m.norm() < 1e-4 {
        return Err(format!(
            "/tf_static puts {rf} on {lf}: a stereo pair needs a baseline"
        ));
    }
    let out_from_raw = |l: &Rectifier| Pose3 {
        rotation: l.out_from_raw,
        translation_m: Vector3::zeros(),
    };
    Ok(out_from_raw(left_lens)
        .compose(&raw)
        .compose(&out_from_raw(right_lens).inverse()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(topic: &str, depth: bool) -> Candidate {
        Candidate {
            topic: topic.into(),
            type_name: IMAGE.into(),
            count: 10,
            depth,
        }
    }

    #[test]
    fn realsense_topics_first_then_the_one_pair_then_an_error_listing_them() {
        let all = [
            candidate(realsense::LEFT, false),
            candidate(realsense::RIGHT, false),
            candidate(realsense::RGB, false),
            candidate(realsense::DEPTH, true),
        ];
        let none = TopicChoice::default();
        assert!(matches!(choose(&all, &none), Ok(Topics::Stereo { .. })));
        assert!(matches!(choose(&all[2..], &none), Ok(Topics::Rgbd { .. })));
        let pair = [
            candidate("/stereo/right/image_raw", false),
            candidate("/stereo/left/image_raw", false),
        ];
        assert_eq!(
            choose(&pair, &none),
            Ok(Topics::Stereo {
                left: "/stereo/left/image_raw".into(),
                right: "/stereo/right/image_raw".into()
            })
        );
        let mixed = [
            candidate("/a/image", false),
            candidate("/b/image", false),
            candidate("/c/depth", true),
        ];
        let e = choose(&mixed, &none).unwrap_err();
        assert!(
            e.contains("several camera topics")
                && e.contains("/c/depth (sensor_msgs/msg/Image, 10 messages, depth)"),
            "{e}"
        );
        let chosen = TopicChoice {
            rgb: Some("/b/image".into()),
            depth: Some("/c/depth".into()),
            ..Default::default()
        };
        assert!(matches!(choose(&mixed, &chosen), Ok(Topics::Rgbd { .. })));
        let wrong = TopicChoice {
            left: Some("/x".into()),
            right: Some("/b/image".into()),
            ..Default::default()
        };
        assert!(choose(&mixed, &wrong)
            .unwrap_err()
            .contains("--left /x: no picture topic"));
    }

    #[test]
    fn topic_names_beside_a_picture() {
        assert_eq!(
            camera_info_topic("/camera/camera/infra1/image_rect_raw"),
            "/camera/camera/infra1/camera_info"
        );
        assert_eq!(
            camera_info_topic("/cam/image_raw/compressed"),
            "/cam/camera_info"
        );
        assert_eq!(
            camera_info_topic("/d/image_raw/compressedDepth"),
            "/d/camera_info"
        );
        assert!(
            is_rectified("/camera/camera/infra2/image_rect_raw")
                && !is_rectified("/cam0/image_raw")
        );
    }

    fn info(frame: &str, p3: f64) -> cdr::CameraInfoRead {
        cdr::CameraInfoRead {
            header: cdr::HeaderRead {
                stamp_ns: 0,
                frame_id: frame.into(),
            },
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [400.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                400.0, 0.0, 320.0, p3, 0.0, 400.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
        }
    }

    #[test]
    fn the_right_camera_from_p3_or_from_tf_static() {
        // realsense-ros: P[3] = -fx * baseline (0.095 m) on the right camera.
        let (l, r) = (info("infra1", 0.0), info("infra2", -400.0 * 0.095));
        let (ll, rl) = (
            Rectifier::new(&l, "l", true).unwrap(),
            Rectifier::new(&r, "r", true).unwrap(),
        );
        let t = stereo_extrinsic(&l, &ll, &r, &rl, &Transforms::default()).unwrap();
        assert!((t.translation_m - Vector3::new(0.095, 0.0, 0.0)).norm() < 1e-12);
        // No P[3]: /tf_static through a common parent.
        let r = info("cam1", 0.0);
        let rl = Rectifier::new(&r, "r", false).unwrap();
        let l = info("cam0", 0.0);
        let tf = Transforms::from_messages(&[
            cdr::TransformRead {
                parent: "imu".into(),
                child: "cam0".into(),
                translation_m: [0.0, -0.05, 0.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
            },
            cdr::TransformRead {
                parent: "imu".into(),
                child: "cam1".into(),
                translation_m: [0.11, -0.05, 0.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
            },
        ]);
        let t = stereo_extrinsic(&l, &ll, &r, &rl, &tf).unwrap();
        assert!((t.translation_m - Vector3::new(0.11, 0.0, 0.0)).norm() < 1e-12);
        let e = stereo_extrinsic(&l, &ll, &r, &rl, &Transforms::default()).unwrap_err();
        assert!(e.contains("no path from cam0 to cam1"), "{e}");
    }
}
