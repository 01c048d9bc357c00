//! A `sensor_msgs/CameraInfo` as the camera the tracker uses. plumb_bob (and rational_polynomial
//! whose k4..k6 are zero) is tracked as it is; other lenses (rational_polynomial,
//! equidistant) are rectified on reading, as image_proc does, into the pinhole of the message's
//! projection `P`. Rectified topics (`image_rect*`) are already in that pinhole.

use crate::cdr::CameraInfoRead;
use camera::Camera;
use nalgebra::{Matrix3, Vector3};

/// How a stream's pictures are turned into the tracked camera's.
#[derive(Debug, Clone)]
pub struct Rectifier {
    /// The camera tracked (the pictures after [`Rectifier::apply`]).
    pub camera: Camera,
    /// `R_out_raw`: the rotation from the message frame's camera to the tracked one (the
    /// rectification `R` when the pictures are rectified, else identity).
    pub out_from_raw: Matrix3<f64>,
    /// Source pixel (x, y) of every output pixel, when pictures are remapped here.
    remap: Option<Vec<(f32, f32)>>,
}

fn matrix3(m: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8])
}

/// Distorts normalised coordinates by a ROS distortion model.
fn distort(model: &str, d: &[f64], x: f64, y: f64) -> (f64, f64) {
    let k = |i: usize| d.get(i).copied().unwrap_or(0.0);
    match model {
        "equidistant" => {
            let r = (x * x + y * y).sqrt();
            if r < 1e-12 {
                return (x, y);
            }
            let t = r.atan();
            let t2 = t * t;
            let td = t * (1.0 + t2 * (k(0) + t2 * (k(1) + t2 * (k(2) + t2 * k(3)))));
            (x * td / r, y * td / r)
        }
        // plumb_bob and rational_polynomial (k1 k2 p1 p2 k3 [k4 k5 k6]).
        _ => {
            let r2 = x * x + y * y;
            let num = 1.0 + r2 * (k(0) + r2 * (k(1) + r2 * k(4)));
            let den = 1.0 + r2 * (k(5) + r2 * (k(6) + r2 * k(7)));
            let radial = num / den;
            let (p1, p2) = (k(2), k(3));
            (
                x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
            )
        }
    }
}

impl Rectifier {
    /// The tracked camera for `info`; `rectified` when the topic's pictures are already
    /// rectified (`image_rect*`).
    pub fn new(info: &CameraInfoRead, name: &str, rectified: bool) -> Result<Rectifier, String> {
        let (w, h) = (info.width, info.height);
        if w == 0 || h == 0 {
            return Err(format!("camera_info is {w}x{h}"));
        }
        if info.binning_x > 1 || info.binning_y > 1 {
            return Err("camera_info with binning is not supported".into());
        }
        let values = info.k.iter().chain(&info.p).chain(&info.r).chain(&info.d);
        if !values.clone().all(|v| v.is_finite()) {
            return Err("camera_info holds a non-finite number".into());
        }
        let k = matrix3(&info.k);
        let p = [info.p[0], info.p[5], info.p[2], info.p[6]];
        let r = matrix3(&info.r);
        let r = if r == Matrix3::zeros() {
            Matrix3::identity()
        } else {
            r
        };
        if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-3 {
            return Err("camera_info's R is not a rotation".into());
        }
        let pinhole = |fx: f64, fy: f64, cx: f64, cy: f64, d: [f64; 5]| Camera {
            name: name.into(),
            width: w,
            height: h,
            fx,
            fy,
            cx,
            cy,
            distortion: d,
        };
        let valid = |fx: f64, fy: f64| fx > 0.0 && fy > 0.0;
        if rectified {
            // image_rect*: already in P's pinhole and R's frame.
            let (fx, fy, cx, cy) = if valid(p[0], p[1]) {
                (p[0], p[1], p[2], p[3])
            } else {
                (info.k[0], info.k[4], info.k[2], info.k[5])
            };
            if !valid(fx, fy) {
                return Err("camera_info's K and P have no positive focal length".into());
            }
            return Ok(Rectifier {
                camera: pinhole(fx, fy, cx, cy, [0.0; 5]),
                out_from_raw: if valid(p[0], p[1]) {
                    r
                } else {
                    Matrix3::identity()
                },
                remap: None,
            });
        }
        if !valid(info.k[0], info.k[4]) {
            return Err("camera_info's K has no positive focal length".into());
        }
        let d = &info.d;
        let model = info.distortion_model.as_str();
        let zero_beyond = |n: usize| d.iter().skip(n).all(|v| *v == 0.0);
        let plumb = match model {
            "plumb_bob" => {
                if !zero_beyond(5) {
                    return Err(format!("plumb_bob with {} coefficients (5 expected)", d.len()));
                }
                true
            }
            "rational_polynomial" => zero_beyond(5),
            "equidistant" => d.iter().all(|v| *v == 0.0),
            "" if d.iter().all(|v| *v == 0.0) => true,
            other => {
                return Err(format!(
                    "distortion_model {other:?}: plumb_bob, rational_polynomial or equidistant expected"
                ))
            }
        };
        if plumb {
            let c = |i: usize| d.get(i).copied().unwrap_or(0.0);
            return Ok(Rectifier {
                camera: pinhole(
                    info.k[0],
                    info.k[4],
                    info.k[2],
                    info.k[5],
                    [c(0), c(1), c(2), c(3), c(4)],
                ),
                out_from_raw: Matrix3::identity(),
                remap: None,
            });
        }
        // Rectify into P (cv::initUndistortRectifyMap): each output pixel's ray, turned back
        // by R, distorted and projected by K.
        let (fx, fy, cx, cy) = if valid(p[0], p[1]) {
            (p[0], p[1], p[2], p[3])
        } else {
            (info.k[0], info.k[4], info.k[2], info.k[5])
        };
        let rt = r.transpose();
        let mut remap = Vec::with_capacity((w * h) as usize);
        for v in 0..h {
            for u in 0..w {
                let ray = rt * Vector3::new((u as f64 - cx) / fx, (v as f64 - cy) / fy, 1.0);
                let (sx, sy) = if ray.z > 1e-9 {
                    let (x, y) = distort(model, d, ray.x / ray.z, ray.y / ray.z);
                    (
                        k[(0, 0)] * x + k[(0, 1)] * y + k[(0, 2)],
                        k[(1, 1)] * y + k[(1, 2)],
                    )
                } else {
                    (-1.0, -1.0)
                };
                remap.push((sx as f32, sy as f32));
            }
        }
        Ok(Rectifier {
            camera: pinhole(fx, fy, cx, cy, [0.0; 5]),
            out_from_raw: r,
            remap: Some(remap),
        })
    }

    /// The picture as the tracked camera sees it (unchanged unless this lens rectifies).
    pub fn apply(&self, image: dataset::GrayImage) -> dataset::GrayImage {
        let Some(remap) = &self.remap else {
            return image;
        };
        let (w, h) = (image.width, image.height);
        let at = |x: usize, y: usize| image.data[y * w + x] as f32;
        let data = remap
            .iter()
            .map(|&(sx, sy)| {
                if !(sx >= 0.0 && sy >= 0.0 && sx <= (w - 1) as f32 && sy <= (h - 1) as f32) {
                    return 0;
                }
                let (x0, y0) = (sx as usize, sy as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
                let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                (top * (1.0 - fy) + bottom * fy).round() as u8
            })
            .collect();
        dataset::GrayImage {
            width: w,
            height: h,
            data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::HeaderRead;

    fn info(model: &str, d: Vec<f64>) -> CameraInfoRead {
        CameraInfoRead {
            header: HeaderRead {
                stamp_ns: 0,
                frame_id: "cam".into(),
            },
            width: 64,
            height: 48,
            distortion_model: model.into(),
            d,
            k: [50.0, 0.0, 32.0, 0.0, 50.0, 24.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                40.0, 0.0, 30.0, 0.0, 0.0, 40.0, 22.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
        }
    }

    #[test]
    fn plumb_bob_is_tracked_as_it_is_and_rectified_topics_take_p() {
        let l = Rectifier::new(
            &info("plumb_bob", vec![0.1, 0.01, 0.0, 0.0, 0.0]),
            "c",
            false,
        )
        .unwrap();
        assert_eq!((l.camera.fx, l.camera.distortion[0]), (50.0, 0.1));
        let l = Rectifier::new(
            &info("plumb_bob", vec![0.1, 0.01, 0.0, 0.0, 0.0]),
            "c",
            true,
        )
        .unwrap();
        assert_eq!(
            (l.camera.fx, l.camera.cx, l.camera.distortion),
            (40.0, 30.0, [0.0; 5])
        );
    }

    #[test]
    fn an_equidistant_lens_is_rectified_into_p() {
        let l =
            Rectifier::new(&info("equidistant", vec![0.05, 0.0, 0.0, 0.0]), "c", false).unwrap();
        assert_eq!((l.camera.fx, l.camera.distortion), (40.0, [0.0; 5]));
        // The output's principal point samples the input's.
        let (sx, sy) = l.remap.as_ref().unwrap()[22 * 64 + 30];
        assert!((sx - 32.0).abs() < 1e-4 && (sy - 24.0).abs() < 1e-4);
        let img = dataset::GrayImage {
            width: 64,
            height: 48,
            data: (0..64 * 48).map(|i| (i % 64) as u8).collect(),
        };
        let out = l.apply(img);
        assert_eq!(out.data[22 * 64 + 30], 32);
        assert!(Rectifier::new(&info("fisheye", vec![0.1]), "c", false).is_err());
    }
}
