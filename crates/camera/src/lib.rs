//! Cameras: a pinhole with plumb_bob (radial-tangential) distortion, read from and written to the
//! ROS `camera_info` YAML that calibration tools produce, with the Tello's published defaults.
//!
//! It owns intrinsics, distortion, projection, undistortion of points and of gray images. It
//! knows nothing of video streams, poses of drones or maps: localization and the simulated camera
//! use it; it uses neither.

#![warn(missing_docs)]

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a `camera_info` file could not be read as a [`Camera`].
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The text is not `camera_info` YAML.
    #[error("{path}: not camera_info YAML: {source}")]
    Yaml {
        /// The file (empty when parsing text, not a file).
        path: String,
        /// The YAML error.
        source: serde_yaml::Error,
    },
    /// The YAML parsed but describes no usable camera (wrong matrix shape, unsupported
    /// distortion model, non-positive focal length or size, non-finite value).
    #[error("{path}: {what}")]
    Invalid {
        /// The file (empty when parsing text, not a file).
        path: String,
        /// What is wrong.
        what: String,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

/// The `camera_info` YAML as ROS's camera_calibration writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct CameraInfoYaml {
    image_width: u32,
    image_height: u32,
    #[serde(default)]
    camera_name: String,
    camera_matrix: Matrix,
    distortion_model: String,
    distortion_coefficients: Matrix,
    #[serde(default)]
    rectification_matrix: Option<Matrix>,
    #[serde(default)]
    projection_matrix: Option<Matrix>,
}

/// A calibrated camera. Pixel coordinates: x right, y down, the centre of the top-left pixel at
/// (0, 0), as OpenCV and ROS.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// `camera_name` from the calibration.
    pub name: String,
    /// Image width (pixels) the intrinsics hold for.
    pub width: u32,
    /// Image height (pixels) the intrinsics hold for.
    pub height: u32,
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// plumb_bob: k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
}

impl Camera {
    /// The Tello's 960x720 stream, as published with clydemcqueen/tello_ros (units differ:
    /// calibrate your own for precision).
    pub fn tello() -> Camera {
        Camera {
            name: "tello".into(),
            width: 960,
            height: 720,
            fx: 921.170702,
            fy: 919.018377,
            cx: 459.904354,
            cy: 351.238301,
            distortion: [-0.033458, 0.105152, 0.001256, -0.006647, 0.0],
        }
    }

    /// This camera for a `width` x `height` stream: itself at its calibrated size, else scaled.
    pub fn at_size(&self, width: u32, height: u32) -> Camera {
        if (self.width, self.height) == (width, height) {
            self.clone()
        } else {
            self.scaled(width, height)
        }
    }

    /// The same camera streaming at another resolution (intrinsics scaled, distortion kept).
    pub fn scaled(&self, width: u32, height: u32) -> Camera {
        let (sx, sy) = (
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        Camera {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            ..self.clone()
        }
    }

    /// Reads a `camera_info` YAML file (see [`Camera::parse`]).
    pub fn load(path: &Path) -> Result<Camera, CameraError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Read {
            path: p.clone(),
            source,
        })?;
        Camera::parse(&text).map_err(|e| match e {
            CameraError::Yaml { source, .. } => CameraError::Yaml {
                path: p.clone(),
                source,
            },
            CameraError::Invalid { what, .. } => CameraError::Invalid {
                path: p.clone(),
                what,
            },
            other => other,
        })
    }

    /// Parses `camera_info` YAML: plumb_bob with 4 or 5 coefficients, or rational_polynomial
    /// whose k4..k6 are zero.
    pub fn parse(text: &str) -> Result<Camera, CameraError> {
        let y: CameraInfoYaml = serde_yaml::from_str(text).map_err(|source| CameraError::Yaml {
            path: String::new(),
            source,
        })?;
        let bad = |what: String| CameraError::Invalid {
            path: String::new(),
            what,
        };
        let k = &y.camera_matrix;
        if (k.rows, k.cols, k.data.len()) != (3, 3, 9) {
            return Err(bad(format!(
                "camera_matrix must be 3x3 with 9 values, got {}x{} with {}",
                k.rows,
                k.cols,
                k.data.len()
            )));
        }
        if y.distortion_model != "plumb_bob" && y.distortion_model != "rational_polynomial" {
            return Err(bad(format!(
                "distortion_model {:?}: only plumb_bob is supported",
                y.distortion_model
            )));
        }
        let d = &y.distortion_coefficients.data;
        if y.distortion_model == "rational_polynomial" && d.iter().skip(5).any(|v| *v != 0.0) {
            return Err(bad(
                "rational_polynomial with k4..k6 not zero: not supported".into(),
            ));
        }
        if d.len() < 4 {
            return Err(bad(format!(
                "plumb_bob needs 4 or 5 distortion coefficients, got {}",
                d.len()
            )));
        }
        let c = Camera {
            name: y.camera_name,
            width: y.image_width,
            height: y.image_height,
            fx: k.data[0],
            fy: k.data[4],
            cx: k.data[2],
            cy: k.data[5],
            distortion: [d[0], d[1], d[2], d[3], d.get(4).copied().unwrap_or(0.0)],
        };
        let finite = [c.fx, c.fy, c.cx, c.cy]
            .iter()
            .chain(c.distortion.iter())
            .all(|v| v.is_finite());
        if !finite || c.fx <= 0.0 || c.fy <= 0.0 || c.width == 0 || c.height == 0 {
            return Err(bad(
                "focal lengths and image size must be positive and every value finite".into(),
            ));
        }
        Ok(c)
    }

    /// The camera as `camera_info` YAML (no rectification: a monocular camera).
    pub fn to_yaml(&self) -> String {
        let y = CameraInfoYaml {
            image_width: self.width,
            image_height: self.height,
            camera_name: self.name.clone(),
            camera_matrix: Matrix {
                rows: 3,
                cols: 3,
                data: vec![self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            },
            distortion_model: "plumb_bob".into(),
            distortion_coefficients: Matrix {
                rows: 1,
                cols: 5,
                data: self.distortion.to_vec(),
            },
            rectification_matrix: Some(Matrix {
                rows: 3,
                cols: 3,
                data: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            }),
            projection_matrix: Some(Matrix {
                rows: 3,
                cols: 4,
                data: vec![
                    self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
                ],
            }),
        };
        serde_yaml::to_string(&y).unwrap_or_default()
    }

    /// Distorts normalised image coordinates (x/z, y/z).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The pixel a point in the camera frame (x right, y down, z forward, metres) falls on;
    /// `None` behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        if p[2] <= 1e-9 {
            return None;
        }
        let (x, y) = self.distort(p[0] / p[2], p[1] / p[2]);
        Some((self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// Normalised, undistorted coordinates of a pixel (fixed-point iteration, as OpenCV's
    /// undistortPoints).
    pub fn undistort_point(&self, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            let (ex, ey) = (dx - x, dy - y);
            let (nx, ny) = (xd - ex, yd - ey);
            let step = (nx - x).abs() + (ny - y).abs();
            (x, y) = (nx, ny);
            if step < 1e-12 {
                break;
            }
        }
        (x, y)
    }

    /// A gray image as the same pinhole without distortion would see it (bilinear sampling;
    /// pixels whose source falls outside are 0).
    pub fn undistort_gray(&self, gray: &[u8]) -> Vec<u8> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut out = vec![0u8; w * h];
        if gray.len() < w * h {
            return out;
        }
        let at = |x: usize, y: usize| gray[y * w + x] as f64;
        for v in 0..h {
            for u in 0..w {
                let (x, y) = (
                    (u as f64 - self.cx) / self.fx,
                    (v as f64 - self.cy) / self.fy,
                );
                let (dx, dy) = self.distort(x, y);
                let (su, sv) = (self.fx * dx + self.cx, self.fy * dy + self.cy);
                if su < 0.0 || sv < 0.0 || su > (w - 1) as f64 || sv > (h - 1) as f64 {
                    continue;
                }
                let (x0, y0) = (su.floor() as usize, sv.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = (su - x0 as f64, sv - y0 as f64);
                let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                out[v * w + u] = (top * (1.0 - fy) + bottom * fy).round() as u8;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_tums_camera_info_and_writes_it_back() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../../shared/data/tum-fr3-teddy-200/camera.yaml"),
        )
        .unwrap();
        let c = Camera::parse(&text).unwrap();
        assert_eq!(
            (c.width, c.height, c.fx, c.fy, c.cx, c.cy),
            (640, 480, 535.4, 539.2, 320.1, 247.6)
        );
        assert_eq!(c.distortion, [0.0; 5]);
        assert_eq!(Camera::parse(&c.to_yaml()).unwrap(), c);
        let t = Camera::tello();
        assert_eq!(Camera::parse(&t.to_yaml()).unwrap(), t);
        // The example file holds the same defaults.
        let example = Camera::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/tello-camera.yaml"),
        )
        .unwrap();
        assert_eq!(example, t);
    }

    #[test]
    fn broken_files_are_refused_with_the_reason() {
        let good = Camera::tello().to_yaml();
        let cases = [
            (good.replace("plumb_bob", "equidistant"), "only plumb_bob"),
            (good.replace("921.170702", "-1.0"), "positive"),
            ("image_width: 3\n".to_string(), "not camera_info"),
            (good.replacen("rows: 3", "rows: 2", 1), "3x3"),
        ];
        for (text, why) in cases {
            let e = Camera::parse(&text).unwrap_err().to_string();
            assert!(e.contains(why), "{why}: {e}");
        }
    }

    #[test]
    fn undistortion_inverts_the_tello_distortion() {
        let c = Camera::tello();
        for (x, y, z) in [
            (0.0, 0.0, 1.0),
            (0.4, -0.3, 1.2),
            (-0.45, 0.35, 1.0),
            (0.2, 0.25, 3.0),
        ] {
            let (u, v) = c.project([x, y, z]).unwrap();
            let (nx, ny) = c.undistort_point(u, v);
            assert!(
                (nx - x / z).abs() < 1e-9 && (ny - y / z).abs() < 1e-9,
                "{x} {y} {z}: {nx} {ny}"
            );
        }
        assert!(c.project([0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn an_undistorted_image_puts_straight_lines_back_straight() {
        // Render a vertical line through a distorting camera, then undistort: it is one column
        // again.
        let c = Camera {
            distortion: [-0.2, 0.05, 0.0, 0.0, 0.0],
            ..Camera::tello()
        };
        let (w, h) = (c.width as usize, c.height as usize);
        let line_x = 0.4; // normalised, undistorted
        let mut img = vec![0u8; w * h];
        for v in 0..h {
            for u in 0..w {
                let (x, _) = c.undistort_point(u as f64, v as f64);
                if (x - line_x).abs() * c.fx < 1.0 {
                    img[v * w + u] = 255;
                }
            }
        }
        let flat = c.undistort_gray(&img);
        let col = (c.fx * line_x + c.cx).round() as usize;
        for v in (100..h - 100).step_by(50) {
            let row = &flat[v * w..(v + 1) * w];
            let brightest = row
                .iter()
                .enumerate()
                .max_by_key(|(_, p)| **p)
                .map(|(i, _)| i)
                .unwrap_or(0);
            assert!(
                brightest.abs_diff(col) <= 1,
                "row {v}: {brightest} vs {col}"
            );
        }
    }
}
