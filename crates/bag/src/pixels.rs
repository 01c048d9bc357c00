//! Pixels out of `sensor_msgs/Image` and `sensor_msgs/CompressedImage`: gray for tracking
//! (colour through OpenCV's weights, as the folder input reads PNGs), depth as 16-bit units.
//! Encodings are the names of ROS's `sensor_msgs/image_encodings.hpp`; a size or step that does
//! not match width x height x encoding is refused.

use crate::cdr;
use dataset::{DepthImage, GrayImage};

/// Depth units per metre of what [`depth`] returns for an encoding: `16UC1`/`mono16` are
/// millimetres (REP 118); `32FC1` metres are stored at 0.2 mm (TUM's scale, up to 13.1 m).
pub fn depth_per_m(encoding: &str) -> Option<f64> {
    match encoding {
        "16UC1" | "mono16" => Some(1000.0),
        "32FC1" => Some(FLOAT_DEPTH_PER_M),
        _ => None,
    }
}

const FLOAT_DEPTH_PER_M: f64 = 5000.0;

fn bytes_per_pixel(encoding: &str) -> Option<(usize, usize)> {
    // (channels, bytes per channel)
    Some(match encoding {
        "mono8" | "8UC1" => (1, 1),
        "mono16" | "16UC1" => (1, 2),
        "32FC1" => (1, 4),
        "rgb8" | "bgr8" | "8UC3" => (3, 1),
        "rgba8" | "bgra8" | "8UC4" => (4, 1),
        _ => return None,
    })
}

const ENCODINGS: &str = "mono8, mono16, rgb8, bgr8, rgba8, bgra8 (depth: 16UC1, 32FC1)";

/// The rows of `image` without their padding, after checking size and step.
fn rows<'a>(image: &cdr::ImageRead<'a>) -> Result<(usize, usize, Vec<&'a [u8]>), String> {
    let Some((channels, size)) = bytes_per_pixel(&image.encoding) else {
        return Err(format!(
            "encoding {:?} is not one we read ({ENCODINGS})",
            image.encoding
        ));
    };
    let (w, h) = (image.width as usize, image.height as usize);
    if w == 0 || h == 0 {
        return Err(format!("image is {w}x{h}"));
    }
    let row = w * channels * size;
    let step = image.step as usize;
    if step < row {
        return Err(format!(
            "step {step} is less than width {w} x {channels} channels x {size} bytes ({})",
            image.encoding
        ));
    }
    if image.data.len() != step * h {
        return Err(format!(
            "{} bytes of pixels, but step {step} x height {h} is {}",
            image.data.len(),
            step * h
        ));
    }
    Ok((
        w,
        h,
        image.data.chunks_exact(step).map(|r| &r[..row]).collect(),
    ))
}

fn weigh(r: u8, g: u8, b: u8) -> u8 {
    (0.299 * r as f32 + 0.587 * g as f32 + 0.114 * b as f32)
        .round()
        .min(255.0) as u8
}

/// A raw image as gray.
pub fn gray(image: &cdr::ImageRead) -> Result<GrayImage, String> {
    let (w, h, rows) = rows(image)?;
    let mut data = Vec::with_capacity(w * h);
    let e = image.encoding.as_str();
    for r in rows {
        match e {
            "mono8" | "8UC1" => data.extend_from_slice(r),
            "mono16" => {
                data.extend(
                    r.chunks_exact(2)
                        .map(|p| if image.is_bigendian { p[0] } else { p[1] }),
                )
            }
            "rgb8" => data.extend(r.chunks_exact(3).map(|p| weigh(p[0], p[1], p[2]))),
            "rgba8" => data.extend(r.chunks_exact(4).map(|p| weigh(p[0], p[1], p[2]))),
            // OpenCV's 8UC3 is BGR.
            "bgr8" | "8UC3" => data.extend(r.chunks_exact(3).map(|p| weigh(p[2], p[1], p[0]))),
            "bgra8" | "8UC4" => data.extend(r.chunks_exact(4).map(|p| weigh(p[2], p[1], p[0]))),
            _ => return Err(format!("encoding {e:?} is depth, not a picture")),
        }
    }
    Ok(GrayImage {
        width: w,
        height: h,
        data,
    })
}

/// A raw depth image in the units of [`depth_per_m`] for its encoding (0 = no depth).
pub fn depth(image: &cdr::ImageRead) -> Result<DepthImage, String> {
    let (w, h, rows) = rows(image)?;
    let mut data = Vec::with_capacity(w * h);
    let big = image.is_bigendian;
    for r in rows {
        match image.encoding.as_str() {
            "16UC1" | "mono16" => data.extend(r.chunks_exact(2).map(|p| {
                if big {
                    u16::from_be_bytes([p[0], p[1]])
                } else {
                    u16::from_le_bytes([p[0], p[1]])
                }
            })),
            "32FC1" => data.extend(r.chunks_exact(4).map(|p| {
                let b = [p[0], p[1], p[2], p[3]];
                let m = if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                metres_to_units(m as f64)
            })),
            e => {
                return Err(format!(
                    "encoding {e:?} is not depth (16UC1 millimetres or 32FC1 metres)"
                ))
            }
        }
    }
    Ok(DepthImage {
        width: w,
        height: h,
        data,
    })
}

fn metres_to_units(m: f64) -> u16 {
    let u = (m * FLOAT_DEPTH_PER_M).round();
    // NaN, negative and out-of-range depths are "no depth", as the drivers mean them.
    if u.is_finite() && u >= 1.0 && u <= u16::MAX as f64 {
        u as u16
    } else {
        0
    }
}

fn decode_png(
    data: &[u8],
    keep_16: bool,
) -> Result<(usize, usize, png::ColorType, Vec<u8>), String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(data));
    dec.set_transformations(if keep_16 {
        png::Transformations::EXPAND
    } else {
        png::Transformations::EXPAND | png::Transformations::STRIP_16
    });
    let mut reader = dec.read_info().map_err(|e| format!("PNG: {e}"))?;
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("PNG: {e}"))?;
    if keep_16
        && (info.color_type != png::ColorType::Grayscale
            || info.bit_depth != png::BitDepth::Sixteen)
    {
        return Err("a depth PNG must be 16-bit single-channel".into());
    }
    buf.truncate(info.buffer_size());
    Ok((
        info.width as usize,
        info.height as usize,
        info.color_type,
        buf,
    ))
}

/// A compressed picture (JPEG or PNG, told by its bytes rather than the format string, which
/// image_transport words several ways) as gray.
pub fn compressed_gray(image: &cdr::CompressedImageRead) -> Result<GrayImage, String> {
    let d = image.data;
    if d.starts_with(&[0xff, 0xd8]) {
        return dataset::jpeg_gray(d);
    }
    if d.starts_with(b"\x89PNG") {
        let (width, height, color, buf) = decode_png(d, false)?;
        let channels = color.samples();
        let data: Vec<u8> = match channels {
            1 => buf,
            2 => buf.chunks_exact(2).map(|p| p[0]).collect(),
            _ => buf
                .chunks_exact(channels)
                .map(|p| weigh(p[0], p[1], p[2]))
                .collect(),
        };
        if data.len() != width * height {
            return Err("PNG: unexpected pixel layout".into());
        }
        return Ok(GrayImage {
            width,
            height,
            data,
        });
    }
    Err(format!(
        "format {:?}: the data is neither JPEG nor PNG",
        image.format
    ))
}

/// The depth encoding a compressedDepth image holds (`16UC1; compressedDepth png`).
pub fn compressed_depth_encoding(format: &str) -> Option<&str> {
    let (encoding, rest) = format.split_once(';')?;
    rest.contains("compressedDepth").then(|| encoding.trim())
}

/// image_transport's compressedDepth: a 12-byte header (format, two quantisation floats), then
/// a 16-bit PNG of millimetres (16UC1) or of quantised inverse depth (32FC1). Returned in the
/// units of [`depth_per_m`] for the encoding its format names.
pub fn compressed_depth(image: &cdr::CompressedImageRead) -> Result<DepthImage, String> {
    let Some(encoding) = compressed_depth_encoding(&image.format) else {
        return Err(format!(
            "format {:?} is not compressedDepth (\"16UC1; compressedDepth png\")",
            image.format
        ));
    };
    if image.format.contains("rvl") {
        return Err("compressedDepth rvl is not supported (record with png)".into());
    }
    let d = image.data;
    if d.len() < 12 {
        return Err(format!(
            "compressedDepth: {} bytes, shorter than its header",
            d.len()
        ));
    }
    let quant = |at: usize| f32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]]) as f64;
    let (a, b) = (quant(4), quant(8));
    let (width, height, _, buf) = decode_png(&d[12..], true)?;
    let raw = buf
        .chunks_exact(2)
        .map(|p| u16::from_be_bytes([p[0], p[1]]));
    let data: Vec<u16> = match encoding {
        "16UC1" | "mono16" => raw.collect(),
        "32FC1" => raw
            .map(|q| {
                if q == 0 {
                    0
                } else {
                    metres_to_units(a / (q as f64 - b))
                }
            })
            .collect(),
        e => {
            return Err(format!(
                "compressedDepth of {e:?}: only 16UC1 and 32FC1 exist"
            ))
        }
    };
    Ok(DepthImage {
        width,
        height,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::tests::CdrWriter;

    #[test]
    fn colour_is_weighed_as_opencv_does_and_padding_is_dropped() {
        // 2x1 rgb8 with a step of 8 (2 bytes of padding).
        let m = CdrWriter::image(0, 2, 1, "rgb8", 8, &[255, 0, 0, 0, 0, 255, 9, 9]);
        let g = gray(&cdr::image(&m).unwrap()).unwrap();
        assert_eq!(g.data, vec![76, 29]);
        let m = CdrWriter::image(0, 2, 1, "bgr8", 6, &[255, 0, 0, 0, 0, 255]);
        assert_eq!(gray(&cdr::image(&m).unwrap()).unwrap().data, vec![29, 76]);
    }

    #[test]
    fn sizes_steps_and_encodings_that_do_not_match_are_refused() {
        let cases = [
            (
                CdrWriter::image(0, 4, 2, "mono8", 4, &[0; 7]),
                "7 bytes of pixels",
            ),
            (
                CdrWriter::image(0, 4, 2, "mono8", 3, &[0; 6]),
                "step 3 is less",
            ),
            (
                CdrWriter::image(0, 4, 2, "rgb8", 4, &[0; 8]),
                "step 4 is less",
            ),
            (
                CdrWriter::image(0, 4, 2, "yuv422", 8, &[0; 16]),
                "not one we read",
            ),
        ];
        for (m, want) in cases {
            let e = gray(&cdr::image(&m).unwrap()).unwrap_err();
            assert!(e.contains(want), "{e} / {want}");
        }
        let m = CdrWriter::image(0, 2, 1, "mono8", 2, &[0; 2]);
        assert!(depth(&cdr::image(&m).unwrap())
            .unwrap_err()
            .contains("not depth"));
    }

    #[test]
    fn depth_in_millimetres_and_metres() {
        let mut px = Vec::new();
        px.extend(1234u16.to_le_bytes());
        px.extend(0u16.to_le_bytes());
        let m = CdrWriter::image(0, 2, 1, "16UC1", 4, &px);
        assert_eq!(depth(&cdr::image(&m).unwrap()).unwrap().data, vec![1234, 0]);
        let mut px = Vec::new();
        for v in [1.5f32, f32::NAN, -1.0, 20.0] {
            px.extend(v.to_le_bytes());
        }
        let m = CdrWriter::image(0, 4, 1, "32FC1", 16, &px);
        assert_eq!(
            depth(&cdr::image(&m).unwrap()).unwrap().data,
            vec![7500, 0, 0, 0]
        );
    }
}
