//! A checked reader of the CDR (XCDR1, as ROS 2's rmw layers write it) that ROS 2 messages
//! travel and are recorded in, and the `sensor_msgs`, `std_msgs` and `tf2_msgs` messages a
//! camera driver publishes, decoded field for field in their `.msg` order. Every length is
//! checked against what is left before anything is allocated: a truncated or lying message is an
//! error, never a panic or a huge allocation.

use std::fmt;

/// Why a message could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CdrError(pub String);

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CdrError {}

fn err<T>(what: impl Into<String>) -> Result<T, CdrError> {
    Err(CdrError(what.into()))
}

/// A cursor over one serialized message: its 4-byte encapsulation header says the byte order;
/// alignment counts from the end of that header.
pub struct CdrReader<'a> {
    body: &'a [u8],
    at: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader of `message` (encapsulation header included); the header must say plain CDR,
    /// big- or little-endian. Every `what` below names the field for errors.
    pub fn new(message: &'a [u8]) -> Result<CdrReader<'a>, CdrError> {
        if message.len() < 4 {
            return err(format!(
                "truncated: {} bytes, not even the 4-byte CDR header",
                message.len()
            ));
        }
        // 0x0000 CDR_BE, 0x0001 CDR_LE; the PL_ (parameter list) forms are not used by ROS 2
        // for these types.
        let little = match (message[0], message[1]) {
            (0, 0) => false,
            (0, 1) => true,
            (a, b) => return err(format!("unknown CDR encapsulation {a:#04x}{b:02x}")),
        };
        Ok(CdrReader {
            body: &message[4..],
            at: 0,
            little,
        })
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], CdrError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.body.len());
        match end {
            Some(end) => {
                let s = &self.body[self.at..end];
                self.at = end;
                Ok(s)
            }
            None => err(format!(
                "truncated at {what}: needs {n} bytes at offset {}, the message has {}",
                self.at + 4,
                self.body.len() + 4
            )),
        }
    }

    fn align(&mut self, n: usize, what: &str) -> Result<(), CdrError> {
        let pad = (n - self.at % n) % n;
        self.take(pad, what).map(|_| ())
    }

    /// One byte.
    pub fn u8(&mut self, what: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, what)?[0])
    }

    fn bytes4(&mut self, what: &str) -> Result<[u8; 4], CdrError> {
        self.align(4, what)?;
        let b = self.take(4, what)?;
        let mut a = [b[0], b[1], b[2], b[3]];
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint32`, 4-aligned.
    pub fn u32(&mut self, what: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.bytes4(what)?))
    }

    /// An `int32`, 4-aligned.
    pub fn i32(&mut self, what: &str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.bytes4(what)?))
    }

    /// A `float64`, 8-aligned.
    pub fn f64(&mut self, what: &str) -> Result<f64, CdrError> {
        self.align(8, what)?;
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        if !self.little {
            a.reverse();
        }
        Ok(f64::from_le_bytes(a))
    }

    /// A fixed-size `float64[N]`.
    pub fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }

    /// A sequence's length, checked against the bytes left at `element_size` each.
    fn length(&mut self, element_size: usize, what: &str) -> Result<usize, CdrError> {
        let n = self.u32(what)? as usize;
        let left = self.body.len() - self.at;
        if n.saturating_mul(element_size) > left {
            return err(format!(
                "truncated at {what}: says {n} elements, only {left} bytes are left"
            ));
        }
        Ok(n)
    }

    /// A `string`: its length (with the NUL) then its UTF-8 bytes.
    pub fn string(&mut self, what: &str) -> Result<String, CdrError> {
        let n = self.length(1, what)?;
        let raw = self.take(n, what)?;
        // The length counts the terminating NUL.
        let raw = raw.strip_suffix(&[0]).unwrap_or(raw);
        String::from_utf8(raw.to_vec()).or_else(|_| err(format!("{what} is not UTF-8")))
    }

    /// A `uint8[]` borrowed from the message.
    pub fn byte_sequence(&mut self, what: &str) -> Result<&'a [u8], CdrError> {
        let n = self.length(1, what)?;
        self.take(n, what)
    }

    /// A `float64[]`: its length then its values.
    pub fn f64_sequence(&mut self, what: &str) -> Result<Vec<f64>, CdrError> {
        let n = self.length(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq)]
pub struct HeaderRead {
    /// The stamp (`sec` and `nanosec` together), nanoseconds.
    pub stamp_ns: i64,
    /// The frame the data is in (a tf frame name).
    pub frame_id: String,
}

impl HeaderRead {
    /// The stamp in seconds.
    pub fn stamp_s(&self) -> f64 {
        self.stamp_ns as f64 * 1e-9
    }
}

fn header(r: &mut CdrReader) -> Result<HeaderRead, CdrError> {
    let sec = r.i32("header.stamp.sec")?;
    let nanosec = r.u32("header.stamp.nanosec")?;
    if nanosec >= 1_000_000_000 {
        return err(format!("header.stamp.nanosec {nanosec} is not below 1e9"));
    }
    Ok(HeaderRead {
        stamp_ns: sec as i64 * 1_000_000_000 + nanosec as i64,
        frame_id: r.string("header.frame_id")?,
    })
}

/// `tello_msgs/FlightData`'s header and `raw`, the SDK's state string as the drone sent it
/// (its other fields are parsed from it).
pub fn flight_data_raw(message: &[u8]) -> Result<(HeaderRead, String), CdrError> {
    let r = &mut CdrReader::new(message)?;
    Ok((header(r)?, r.string("raw")?))
}

/// `sensor_msgs/Image`, its pixels borrowed from the message.
#[derive(Debug, Clone)]
pub struct ImageRead<'a> {
    /// Stamp and camera frame.
    pub header: HeaderRead,
    /// Rows (pixels).
    pub height: u32,
    /// Columns (pixels).
    pub width: u32,
    /// Pixel encoding (`mono8`, `rgb8`, `16UC1`, ...).
    pub encoding: String,
    /// Whether multi-byte samples are big-endian.
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// The pixels, row by row (`step` bytes a row).
    pub data: &'a [u8],
}

/// Reads a `sensor_msgs/Image`.
pub fn image(message: &[u8]) -> Result<ImageRead<'_>, CdrError> {
    let r = &mut CdrReader::new(message)?;
    Ok(ImageRead {
        header: header(r)?,
        height: r.u32("height")?,
        width: r.u32("width")?,
        encoding: r.string("encoding")?,
        is_bigendian: r.u8("is_bigendian")? != 0,
        step: r.u32("step")?,
        data: r.byte_sequence("data")?,
    })
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone)]
pub struct CompressedImageRead<'a> {
    /// Stamp and camera frame.
    pub header: HeaderRead,
    /// What the data is (`jpeg`, `png`, `16UC1; compressedDepth png`, ...).
    pub format: String,
    /// The compressed picture.
    pub data: &'a [u8],
}

/// Reads a `sensor_msgs/CompressedImage`.
pub fn compressed_image(message: &[u8]) -> Result<CompressedImageRead<'_>, CdrError> {
    let r = &mut CdrReader::new(message)?;
    Ok(CompressedImageRead {
        header: header(r)?,
        format: r.string("format")?,
        data: r.byte_sequence("data")?,
    })
}

/// `sensor_msgs/CameraInfo` (binning and region of interest read and checked, not kept).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfoRead {
    /// Stamp and the camera's optical frame.
    pub header: HeaderRead,
    /// Image rows the calibration is for (pixels).
    pub height: u32,
    /// Image columns the calibration is for (pixels).
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, `equidistant`, ...
    pub distortion_model: String,
    /// Distortion coefficients, as many as the model has.
    pub d: Vec<f64>,
    /// Intrinsic matrix `K` of the raw image, 3x3 row-major.
    pub k: [f64; 9],
    /// Rectification rotation (raw camera frame to rectified), 3x3 row-major; zeros if unset.
    pub r: [f64; 9],
    /// Projection matrix of the rectified image, 3x4 row-major; for a stereo right camera
    /// `P[3] = -fx * baseline`.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning (0 or 1: none).
    pub binning_y: u32,
}

/// Reads a `sensor_msgs/CameraInfo`.
pub fn camera_info(message: &[u8]) -> Result<CameraInfoRead, CdrError> {
    let r = &mut CdrReader::new(message)?;
    let info = CameraInfoRead {
        header: header(r)?,
        height: r.u32("height")?,
        width: r.u32("width")?,
        distortion_model: r.string("distortion_model")?,
        d: r.f64_sequence("d")?,
        k: r.f64s("k")?,
        r: r.f64s("r")?,
        p: r.f64s("p")?,
        binning_x: r.u32("binning_x")?,
        binning_y: r.u32("binning_y")?,
    };
    for what in ["roi.x_offset", "roi.y_offset", "roi.height", "roi.width"] {
        r.u32(what)?;
    }
    r.u8("roi.do_rectify")?;
    Ok(info)
}

/// `sensor_msgs/Imu` (the covariances are read past).
#[derive(Debug, Clone, PartialEq)]
pub struct ImuRead {
    /// Stamp and the IMU's frame.
    pub header: HeaderRead,
    /// x, y, z, w.
    pub orientation: [f64; 4],
    /// Angular rate about the IMU frame's axes (rad/s).
    pub angular_velocity_rad_s: [f64; 3],
    /// Specific force along the IMU frame's axes (m/s^2).
    pub linear_acceleration_m_s2: [f64; 3],
}

/// Reads a `sensor_msgs/Imu`.
pub fn imu(message: &[u8]) -> Result<ImuRead, CdrError> {
    let r = &mut CdrReader::new(message)?;
    let header = header(r)?;
    let orientation = r.f64s::<4>("orientation")?;
    r.f64s::<9>("orientation_covariance")?;
    let angular_velocity_rad_s = r.f64s::<3>("angular_velocity")?;
    r.f64s::<9>("angular_velocity_covariance")?;
    let linear_acceleration_m_s2 = r.f64s::<3>("linear_acceleration")?;
    r.f64s::<9>("linear_acceleration_covariance")?;
    Ok(ImuRead {
        header,
        orientation,
        angular_velocity_rad_s,
        linear_acceleration_m_s2,
    })
}

/// One `geometry_msgs/TransformStamped`: where `child` sits in `parent` (`T_parent_child`).
#[derive(Debug, Clone, PartialEq)]
pub struct TransformRead {
    /// The parent frame (`header.frame_id`).
    pub parent: String,
    /// The child frame (`child_frame_id`).
    pub child: String,
    /// The child's origin in the parent frame (metres).
    pub translation_m: [f64; 3],
    /// x, y, z, w.
    pub rotation: [f64; 4],
}

/// `tf2_msgs/TFMessage`.
pub fn tf_message(message: &[u8]) -> Result<Vec<TransformRead>, CdrError> {
    let r = &mut CdrReader::new(message)?;
    // The smallest TransformStamped: 8 (stamp) + 4 + 4 (two empty strings) + 7 * 8.
    let n = r.length(72, "transforms")?;
    (0..n)
        .map(|_| {
            let h = header(r)?;
            Ok(TransformRead {
                parent: h.frame_id,
                child: r.string("child_frame_id")?,
                translation_m: r.f64s("transform.translation")?,
                rotation: r.f64s("transform.rotation")?,
            })
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A little-endian CDR writer for tests: the layout the rmw layers produce.
    #[derive(Default)]
    pub struct CdrWriter(pub Vec<u8>);

    impl CdrWriter {
        pub fn new() -> CdrWriter {
            CdrWriter(vec![0, 1, 0, 0])
        }
        fn align(&mut self, n: usize) {
            while !(self.0.len() - 4).is_multiple_of(n) {
                self.0.push(0);
            }
        }
        pub fn u8(&mut self, v: u8) -> &mut Self {
            self.0.push(v);
            self
        }
        pub fn u32(&mut self, v: u32) -> &mut Self {
            self.align(4);
            self.0.extend(v.to_le_bytes());
            self
        }
        pub fn f64(&mut self, v: f64) -> &mut Self {
            self.align(8);
            self.0.extend(v.to_le_bytes());
            self
        }
        pub fn string(&mut self, s: &str) -> &mut Self {
            self.u32(s.len() as u32 + 1);
            self.0.extend(s.as_bytes());
            self.0.push(0);
            self
        }
        pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
            self.u32(b.len() as u32);
            self.0.extend(b);
            self
        }
        pub fn header(&mut self, stamp_ns: i64, frame: &str) -> &mut Self {
            self.u32((stamp_ns / 1_000_000_000) as u32)
                .u32((stamp_ns % 1_000_000_000) as u32)
                .string(frame)
        }
        pub fn image(
            stamp_ns: i64,
            w: u32,
            h: u32,
            encoding: &str,
            step: u32,
            data: &[u8],
        ) -> Vec<u8> {
            let mut m = CdrWriter::new();
            m.header(stamp_ns, "cam")
                .u32(h)
                .u32(w)
                .string(encoding)
                .u8(0)
                .u32(step)
                .bytes(data);
            m.0
        }
        pub fn camera_info(
            stamp_ns: i64,
            frame: &str,
            (w, h): (u32, u32),
            model: &str,
            d: &[f64],
            k: [f64; 9],
            p: [f64; 12],
        ) -> Vec<u8> {
            let mut m = CdrWriter::new();
            m.header(stamp_ns, frame)
                .u32(h)
                .u32(w)
                .string(model)
                .u32(d.len() as u32);
            for v in d {
                m.f64(*v);
            }
            for v in k {
                m.f64(v);
            }
            for v in [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] {
                m.f64(v);
            }
            for v in p {
                m.f64(v);
            }
            m.u32(0).u32(0).u32(0).u32(0).u32(0).u32(0).u8(0);
            m.0
        }
    }

    #[test]
    fn reads_an_image_and_refuses_every_truncation_of_it() {
        let m = CdrWriter::image(1_500_000_000, 4, 2, "mono8", 4, &[1, 2, 3, 4, 5, 6, 7, 8]);
        let i = image(&m).unwrap();
        assert_eq!(
            (i.width, i.height, i.step, i.encoding.as_str()),
            (4, 2, 4, "mono8")
        );
        assert_eq!(i.header.stamp_ns, 1_500_000_000);
        assert_eq!(i.data, &[1, 2, 3, 4, 5, 6, 7, 8]);
        for n in 0..m.len() {
            let e = image(&m[..n]).unwrap_err();
            assert!(e.0.contains("truncated"), "{n}: {e}");
        }
    }

    #[test]
    fn a_length_larger_than_the_message_is_refused_before_allocating() {
        let mut m = CdrWriter::new();
        m.header(0, "cam").u32(u32::MAX);
        let e = camera_info(&m.0).unwrap_err();
        assert!(
            e.0.contains("truncated at height") || e.0.contains("truncated"),
            "{e}"
        );
        let mut m = CdrWriter::new();
        m.header(0, "cam")
            .u32(2)
            .u32(2)
            .string("plumb_bob")
            .u32(1 << 30);
        let e = camera_info(&m.0).unwrap_err();
        assert!(e.0.contains("says 1073741824 elements"), "{e}");
    }

    #[test]
    fn reads_big_endian_and_refuses_unknown_encapsulations() {
        let mut m = vec![0u8, 0, 0, 0];
        m.extend(7i32.to_be_bytes());
        m.extend(5u32.to_be_bytes());
        m.extend(2u32.to_be_bytes());
        m.extend(b"a\0");
        m.extend([0, 0]);
        m.extend(b"xyz\0"); // not a full image: stops at height
        let e = image(&m).unwrap_err();
        assert!(e.0.contains("truncated"), "{e}");
        let mut r = CdrReader::new(&m).unwrap();
        assert_eq!(header(&mut r).unwrap().stamp_ns, 7_000_000_005);
        assert!(CdrReader::new(&[0, 3, 0, 0]).is_err());
    }

    #[test]
    fn reads_a_camera_info_and_a_transform() {
        let k = [500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0];
        let p = [
            500.0, 0.0, 320.0, -25.0, 0.0, 501.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let m = CdrWriter::camera_info(
            3,
            "right",
            (640, 480),
            "plumb_bob",
            &[0.1, 0.0, 0.0, 0.0, 0.0],
            k,
            p,
        );
        let c = camera_info(&m).unwrap();
        assert_eq!((c.width, c.height, c.d.len(), c.p[3]), (640, 480, 5, -25.0));
        let mut t = CdrWriter::new();
        t.u32(1).header(0, "base").string("cam");
        for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            t.f64(v);
        }
        let tf = tf_message(&t.0).unwrap();
        assert_eq!(tf[0].parent, "base");
        assert_eq!(tf[0].child, "cam");
        assert_eq!(tf[0].translation_m, [1.0, 2.0, 3.0]);
    }
}
