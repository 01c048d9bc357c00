//! Recorded camera sequences as their publishers lay them out: EuRoC MAV (`mav0/cam0`, `cam1`,
//! `sensor.yaml` with `T_BS`), TUM RGB-D (`rgb.txt`, `depth.txt`, `groundtruth.txt`) and Tello
//! flight folders ([`tello`]); frame selections (`0-94:2`); images (PNG, JPEG) read as 8-bit gray
//! and 16-bit depth; ground-truth poses looked up
//! (interpolated) at a frame's stamp.
//!
//! It knows files and calibrations, nothing of features, maps or drones.

#![warn(missing_docs)]

pub mod accelerometer;
pub mod imu;
pub mod tello;

use camera::Camera;
use eval::trajectory::{Format, Trajectory};
use geometry::rigid::Pose3;
use std::path::{Path, PathBuf};

/// Why a sequence's files or a frame selection could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file is missing, unreadable or malformed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A frame selection ([`FrameSpec`]) does not parse.
    #[error("frame selection {spec:?}: {reason}")]
    Spec {
        /// The selection as given.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn file_error(path: &Path, reason: impl ToString) -> DatasetError {
    DatasetError::File {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

/// Writes 8-bit pixels as a PNG file: one byte per pixel (gray) or three (`rgb`).
pub fn write_png(
    path: &Path,
    pixels: &[u8],
    width: usize,
    height: usize,
    rgb: bool,
) -> Result<(), DatasetError> {
    let file = std::fs::File::create(path).map_err(|e| file_error(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width as u32, height as u32);
    enc.set_color(if rgb {
        png::ColorType::Rgb
    } else {
        png::ColorType::Grayscale
    });
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut w| w.write_image_data(pixels))
        .map_err(|e| file_error(path, e))
}

fn read_text(path: &Path) -> Result<String, DatasetError> {
    std::fs::read_to_string(path).map_err(|e| file_error(path, e))
}

/// One image of a sequence: its index in the sequence's list, stamp and file.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFile {
    /// Its position in the sequence's list, from 0 (what a [`FrameSpec`] selects by).
    pub index: usize,
    /// Its stamp (seconds, the sequence's clock).
    pub stamp_s: f64,
    /// The image file.
    pub path: PathBuf,
}

/// A selection of frame indices: `all`, `7`, `0-47` (inclusive), `0-94:2` (every second), or a
/// comma-separated list of those.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSpec {
    ranges: Vec<(usize, usize, usize)>,
}

impl Default for FrameSpec {
    /// Every frame.
    fn default() -> FrameSpec {
        FrameSpec::all()
    }
}

impl FrameSpec {
    /// Every frame.
    pub fn all() -> FrameSpec {
        FrameSpec {
            ranges: vec![(0, usize::MAX, 1)],
        }
    }

    /// Whether the frame of `index` is selected.
    pub fn contains(&self, index: usize) -> bool {
        self.ranges
            .iter()
            .any(|&(a, b, step)| index >= a && index <= b && (index - a).is_multiple_of(step))
    }

    /// The selected frames of `frames`, in their order.
    pub fn select(&self, frames: &[FrameFile]) -> Vec<FrameFile> {
        frames
            .iter()
            .filter(|f| self.contains(f.index))
            .cloned()
            .collect()
    }
}

impl std::str::FromStr for FrameSpec {
    type Err = DatasetError;
    fn from_str(spec: &str) -> Result<FrameSpec, DatasetError> {
        let bad = |reason: &str| DatasetError::Spec {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        if spec.trim() == "all" {
            return Ok(FrameSpec::all());
        }
        let mut ranges = Vec::new();
        for part in spec.split(',').map(str::trim) {
            let (range, step) = match part.split_once(':') {
                Some((r, s)) => (
                    r,
                    s.parse::<usize>()
                        .map_err(|_| bad("the step after ':' must be a whole number"))?,
                ),
                None => (part, 1),
            };
            if step == 0 {
                return Err(bad("the step must be at least 1"));
            }
            let num = |s: &str| {
                s.trim()
                    .parse::<usize>()
                    .map_err(|_| bad("frame indices are whole numbers, as in 0-94:2"))
            };
            let (a, b) = match range.split_once('-') {
                Some((a, b)) => (num(a)?, num(b)?),
                None => (num(range)?, num(range)?),
            };
            if b < a {
                return Err(bad("a range must not run backwards"));
            }
            ranges.push((a, b, step));
        }
        Ok(FrameSpec { ranges })
    }
}

/// An 8-bit gray image.
#[derive(Debug, Clone)]
pub struct GrayImage {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// `width * height` samples, row by row from the top left.
    pub data: Vec<u8>,
}

/// A 16-bit depth image (TUM: metres = value / 5000; 0 = no depth).
#[derive(Debug, Clone)]
pub struct DepthImage {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// `width * height` depth values, row by row from the top left.
    pub data: Vec<u16>,
}

fn decode_png(
    path: &Path,
    keep_16: bool,
) -> Result<(usize, usize, png::ColorType, png::BitDepth, Vec<u8>), DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| file_error(path, e))?;
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(if keep_16 {
        png::Transformations::EXPAND
    } else {
        png::Transformations::EXPAND | png::Transformations::STRIP_16
    });
    let mut reader = dec.read_info().map_err(|e| file_error(path, e))?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| file_error(path, e))?;
    buf.truncate(info.buffer_size());
    Ok((
        info.width as usize,
        info.height as usize,
        info.color_type,
        info.bit_depth,
        buf,
    ))
}

/// Reads a PNG as gray (colour through OpenCV's weights 0.299 R + 0.587 G + 0.114 B).
/// Reads a PNG or JPEG (told by its first bytes) as 8-bit gray.
pub fn read_gray(path: &Path) -> Result<GrayImage, DatasetError> {
    let mut head = [0u8; 2];
    if std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
        .is_ok()
        && head == [0xff, 0xd8]
    {
        let bytes = std::fs::read(path).map_err(|e| file_error(path, e))?;
        return jpeg_gray(&bytes).map_err(|e| file_error(path, e));
    }
    let (width, height, color, _, buf) = decode_png(path, false)?;
    let channels = color.samples();
    let data = match channels {
        1 => buf,
        2 => buf.chunks_exact(2).map(|p| p[0]).collect(),
        _ => buf
            .chunks_exact(channels)
            .map(|p| {
                (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32)
                    .round()
                    .min(255.0) as u8
            })
            .collect(),
    };
    if data.len() != width * height {
        return Err(file_error(path, "unexpected pixel layout"));
    }
    Ok(GrayImage {
        width,
        height,
        data,
    })
}

/// Decodes a JPEG's luma.
pub fn jpeg_gray(bytes: &[u8]) -> Result<GrayImage, String> {
    let options = zune_jpeg::zune_core::options::DecoderOptions::default()
        .jpeg_set_out_colorspace(zune_jpeg::zune_core::colorspace::ColorSpace::Luma);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(
        zune_jpeg::zune_core::bytestream::ZCursor::new(bytes),
        options,
    );
    let data = dec.decode().map_err(|e| format!("JPEG: {e:?}"))?;
    let info = dec.info().ok_or("JPEG: no header")?;
    let (width, height) = (info.width as usize, info.height as usize);
    if data.len() != width * height {
        return Err("JPEG: unexpected pixel layout".into());
    }
    Ok(GrayImage {
        width,
        height,
        data,
    })
}

/// Reads a single-channel 16-bit PNG depth image.
pub fn read_depth(path: &Path) -> Result<DepthImage, DatasetError> {
    let (width, height, color, depth, buf) = decode_png(path, true)?;
    if color != png::ColorType::Grayscale || depth != png::BitDepth::Sixteen {
        return Err(file_error(
            path,
            "a depth image must be 16-bit single-channel",
        ));
    }
    let data: Vec<u16> = buf
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    Ok(DepthImage {
        width,
        height,
        data,
    })
}

/// The pose at `stamp_s`, interpolated between the two nearest samples when they lie within
/// `max_gap_s` of it (and of each other); `None` outside the trajectory or across a gap.
pub fn pose_at(trajectory: &Trajectory, stamp_s: f64, max_gap_s: f64) -> Option<Pose3> {
    let stamps = trajectory.stamps_s.as_ref()?;
    let j = stamps.partition_point(|&s| s < stamp_s);
    if j < stamps.len() && (stamps[j] - stamp_s).abs() < 1e-9 {
        return Some(trajectory.poses[j]);
    }
    if j == 0 || j >= stamps.len() {
        return None;
    }
    let (t0, t1) = (stamps[j - 1], stamps[j]);
    if t1 - t0 > 2.0 * max_gap_s || stamp_s - t0 > max_gap_s && t1 - stamp_s > max_gap_s {
        return None;
    }
    Some(trajectory.poses[j - 1].interpolate(&trajectory.poses[j], (stamp_s - t0) / (t1 - t0)))
}

/// Ground truth from a file: EuRoC csv (`.csv`) or TUM text (anything else).
pub fn read_ground_truth(path: &Path) -> Result<Trajectory, DatasetError> {
    let text = read_text(path)?;
    let format = if path.extension().is_some_and(|e| e == "csv") {
        Format::Euroc
    } else {
        Format::Tum
    };
    Trajectory::parse(&text, format).map_err(|e| file_error(path, e))
}

/// One EuRoC camera: calibration, where it sits on the body, and its images.
#[derive(Debug, Clone)]
pub struct EurocCamera {
    /// The calibration of `sensor.yaml` (named after the camera folder, `cam0` or `cam1`).
    pub camera: Camera,
    /// `T_BS`: camera (sensor) frame to body frame.
    pub body_from_camera: Pose3,
    /// The images of `data.csv` whose files exist, in its order.
    pub frames: Vec<FrameFile>,
}

#[derive(serde::Deserialize)]
struct SensorYaml {
    #[serde(rename = "T_BS")]
    t_bs: MatrixYaml,
    resolution: [u32; 2],
    camera_model: String,
    intrinsics: [f64; 4],
    distortion_model: String,
    distortion_coefficients: Vec<f64>,
}

#[derive(serde::Deserialize)]
struct MatrixYaml {
    data: Vec<f64>,
}

/// Reads `DIR/mav0/CAM` (DIR may also be the `mav0` folder itself): its `sensor.yaml` and the
/// images of `data.csv` that exist (EuRoC lists a few past the last file in some cuts).
pub fn euroc_camera(dir: &Path, cam: &str) -> Result<EurocCamera, DatasetError> {
    let mav0 = if dir.join("mav0").is_dir() {
        dir.join("mav0")
    } else {
        dir.to_path_buf()
    };
    let root = mav0.join(cam);
    let yaml_path = root.join("sensor.yaml");
    let text = read_text(&yaml_path)?;
    // OpenCV's YAML 1.0 directive is not YAML serde reads.
    let body: String = text
        .lines()
        .filter(|l| !l.starts_with('%'))
        .collect::<Vec<_>>()
        .join("\n");
    let y: SensorYaml = serde_yaml::from_str(&body).map_err(|e| file_error(&yaml_path, e))?;
    if y.camera_model != "pinhole"
        || y.distortion_model != "radial-tangential"
        || y.distortion_coefficients.len() < 4
    {
        return Err(file_error(
            &yaml_path,
            "only pinhole cameras with radial-tangential distortion (4 coefficients) are supported",
        ));
    }
    let body_from_camera = Pose3::from_row_major(&y.t_bs.data)
        .ok_or_else(|| file_error(&yaml_path, "T_BS must be 16 finite numbers"))?;
    let d = &y.distortion_coefficients;
    let camera = Camera {
        name: cam.to_string(),
        width: y.resolution[0],
        height: y.resolution[1],
        fx: y.intrinsics[0],
        fy: y.intrinsics[1],
        cx: y.intrinsics[2],
        cy: y.intrinsics[3],
        distortion: [d[0], d[1], d[2], d[3], d.get(4).copied().unwrap_or(0.0)],
    };
    let csv_path = root.join("data.csv");
    let mut frames = Vec::new();
    for (n, line) in read_text(&csv_path)?.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (stamp, file) = line.split_once(',').ok_or_else(|| {
            file_error(
                &csv_path,
                format!("line {}: expected 'timestamp,filename'", n + 1),
            )
        })?;
        let ns: u64 = stamp
            .trim()
            .parse()
            .map_err(|_| file_error(&csv_path, format!("line {}: bad timestamp", n + 1)))?;
        let path = root.join("data").join(file.trim());
        if path.is_file() {
            frames.push(FrameFile {
                index: frames.len(),
                stamp_s: ns as f64 / 1e9,
                path,
            });
        }
    }
    if frames.is_empty() {
        return Err(file_error(&csv_path, "no images found"));
    }
    Ok(EurocCamera {
        camera,
        body_from_camera,
        frames,
    })
}

/// A TUM RGB-D sequence: colour frames, each with its nearest depth frame (within 20 ms; `None`
/// where there is none), and the ground truth if the folder has one.
#[derive(Debug, Clone)]
pub struct TumSequence {
    /// The colour frames of `rgb.txt` whose files exist.
    pub rgb: Vec<FrameFile>,
    /// Per colour frame, the depth frame nearest in time (within 20 ms), if any.
    pub depth: Vec<Option<FrameFile>>,
    /// `groundtruth.txt`, where the folder has it.
    pub ground_truth: Option<Trajectory>,
}

fn tum_list(dir: &Path, name: &str) -> Result<Vec<FrameFile>, DatasetError> {
    let path = dir.join(name);
    let mut frames = Vec::new();
    for (n, line) in read_text(&path)?.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let (Some(stamp), Some(file)) = (it.next(), it.next()) else {
            return Err(file_error(
                &path,
                format!("line {}: expected 'timestamp filename'", n + 1),
            ));
        };
        let stamp_s: f64 = stamp
            .parse()
            .map_err(|_| file_error(&path, format!("line {}: bad timestamp", n + 1)))?;
        // Index by position in the whole list, so indices mean the same in every cut of it.
        let index = frames.len();
        frames.push(FrameFile {
            index,
            stamp_s,
            path: dir.join(file),
        });
    }
    Ok(frames)
}

/// Reads the TUM RGB-D sequence in `dir`: its `rgb.txt`, `depth.txt` and `groundtruth.txt`.
pub fn tum_sequence(dir: &Path) -> Result<TumSequence, DatasetError> {
    let rgb: Vec<FrameFile> = tum_list(dir, "rgb.txt")?
        .into_iter()
        .filter(|f| f.path.is_file())
        .collect();
    if rgb.is_empty() {
        return Err(file_error(&dir.join("rgb.txt"), "no colour images found"));
    }
    let depth_all: Vec<FrameFile> = match tum_list(dir, "depth.txt") {
        Ok(d) => d.into_iter().filter(|f| f.path.is_file()).collect(),
        Err(_) => Vec::new(),
    };
    let depth = rgb
        .iter()
        .map(|f| {
            depth_all
                .iter()
                .min_by(|a, b| {
                    (a.stamp_s - f.stamp_s)
                        .abs()
                        .total_cmp(&(b.stamp_s - f.stamp_s).abs())
                })
                .filter(|d| (d.stamp_s - f.stamp_s).abs() <= 0.02)
                .cloned()
        })
        .collect();
    let gt_path = dir.join("groundtruth.txt");
    let ground_truth = if gt_path.is_file() {
        Some(read_ground_truth(&gt_path)?)
    } else {
        None
    };
    Ok(TumSequence {
        rgb,
        depth,
        ground_truth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_specs() {
        let s: FrameSpec = "0-94:2".parse().unwrap();
        assert!(s.contains(0) && s.contains(94) && !s.contains(1) && !s.contains(96));
        let s: FrameSpec = "5-199:10, 3".parse().unwrap();
        assert!(s.contains(15) && s.contains(3) && !s.contains(16) && !s.contains(205));
        assert!(FrameSpec::all().contains(123456));
        for bad in ["", "a-3", "5-1", "0-9:0", "1-2-3"] {
            assert!(bad.parse::<FrameSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn poses_interpolate_only_inside_the_trajectory() {
        let t = Trajectory::parse(
            "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n3 5 0 0 0 0 0 1\n",
            Format::Tum,
        )
        .unwrap();
        assert!((pose_at(&t, 0.25, 0.6).unwrap().translation_m.x - 0.25).abs() < 1e-12);
        assert!(pose_at(&t, -0.1, 0.6).is_none() && pose_at(&t, 3.1, 0.6).is_none());
        assert!(pose_at(&t, 2.0, 0.6).is_none(), "across a 2 s gap");
        assert_eq!(pose_at(&t, 3.0, 0.6).unwrap().translation_m.x, 5.0);
    }
}
