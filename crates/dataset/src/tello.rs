//! A Tello flight recorded as a folder: `images/` (one picture per state row, PNG or JPEG),
//! `state.csv` (a header naming the fields; `Image` and `Time` required, the rest used where
//! present) and `calib.txt` (its first line the 3x4 camera matrix of the stream). This is the
//! layout of the Tello monocular VO datasets (Yacynte/Monocular-Visual-Odometry) that the shared
//! motion-capture flight comes from.
//!
//! The Tello's state fields and their units are read here, once: `h` and `tof` in cm, `baro` in
//! m, attitude in degrees, accelerations in mg, velocities in dm/s (the SDK 3.0 guide's unit;
//! other sources say cm/s, which is why whoever uses them checks them against the pictures).

use crate::{file_error, read_text, DatasetError, FrameFile};
use camera::Camera;
use std::path::{Path, PathBuf};

/// SDK velocity unit, in m/s (SDK 3.0 guide: dm/s; contested, see the module doc).
pub const VELOCITY_UNIT_M_S: f64 = 0.1;
/// `agx`..`agz`: thousandths of g.
pub const ACCEL_UNIT_G: f64 = 0.001;

/// One state row, in SI units; `None` where the recording has no such field (or the cell did not
/// read as a number).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TelloState {
    /// Stamp (seconds, the pictures' clock).
    pub stamp_s: f64,
    /// Roll (degrees, right side down positive).
    pub roll_deg: Option<f64>,
    /// Pitch (degrees, nose up positive).
    pub pitch_deg: Option<f64>,
    /// Heading (degrees, clockwise positive, as the SDK reports it).
    pub yaw_deg: Option<f64>,
    /// The Tello's own velocity estimate (its x forward, y right, z down), m/s.
    pub velocity_m_s: Option<[f64; 3]>,
    /// Specific force in g (at rest about (0, 0, -1)).
    pub accel_g: Option<[f64; 3]>,
    /// Height above take-off (barometer and downward camera fused), m.
    pub height_m: Option<f64>,
    /// Downward time-of-flight range, m.
    pub tof_m: Option<f64>,
    /// Barometric altitude, m.
    pub baro_m: Option<f64>,
}

impl TelloState {
    /// A state from its fields by name (`get` answers the first of the names it has, as a
    /// number in the SDK's units): CSV columns and the SDK's `key:value;` strings alike.
    pub fn from_fields(stamp_s: f64, get: &dyn Fn(&[&str]) -> Option<f64>) -> TelloState {
        let triple = |names: [&[&str]; 3], unit: f64| {
            Some([
                get(names[0])? * unit,
                get(names[1])? * unit,
                get(names[2])? * unit,
            ])
        };
        TelloState {
            stamp_s,
            roll_deg: get(&["roll"]),
            pitch_deg: get(&["pitch"]),
            yaw_deg: get(&["yaw"]),
            velocity_m_s: triple(
                [&["vx", "vgx"], &["vy", "vgy"], &["vz", "vgz"]],
                VELOCITY_UNIT_M_S,
            ),
            accel_g: triple(
                [&["ax", "agx"], &["ay", "agy"], &["az", "agz"]],
                ACCEL_UNIT_G,
            ),
            height_m: get(&["h"]).map(|x| x / 100.0),
            tof_m: get(&["tof"]).map(|x| x / 100.0),
            baro_m: get(&["baro"]),
        }
    }

    /// A state from the SDK's state string (`pitch:0;roll:-1;...;agz:-993.00;`).
    pub fn from_sdk(stamp_s: f64, raw: &str) -> TelloState {
        let fields: Vec<(&str, f64)> = raw
            .split(';')
            .filter_map(|kv| {
                let (k, v) = kv.split_once(':')?;
                Some((
                    k.trim(),
                    v.trim().parse::<f64>().ok().filter(|x| x.is_finite())?,
                ))
            })
            .collect();
        TelloState::from_fields(stamp_s, &|names| {
            names
                .iter()
                .find_map(|n| fields.iter().find(|f| f.0 == *n).map(|f| f.1))
        })
    }

    /// The specific force an accelerometer level with the body would read in a hover, in the
    /// body frame (x forward, y right, z down), m/s^2: from the attitude (roll about x, pitch
    /// about y, aerospace signs) where the row has it, else the accelerations.
    pub fn hover_specific_force_m_s2(&self) -> Option<[f64; 3]> {
        const G: f64 = 9.81;
        if let (Some(r), Some(p)) = (self.roll_deg, self.pitch_deg) {
            let (r, p) = (r.to_radians(), p.to_radians());
            return Some([G * p.sin(), -G * r.sin() * p.cos(), -G * r.cos() * p.cos()]);
        }
        self.accel_g.map(|a| [a[0] * G, a[1] * G, a[2] * G])
    }
}

/// `R_camera_body`: the Tello's camera looks along the body's x (forward), its x is the body's
/// y (right), its y the body's z (down).
pub fn camera_from_body() -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
}

/// Which fields the recording has (a column that never reads as a number counts as absent).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StateFields {
    /// Roll and pitch.
    pub attitude: bool,
    /// `vgx vgy vgz`.
    pub velocity: bool,
    /// `agx agy agz`.
    pub accel: bool,
    /// `h`.
    pub height: bool,
    /// `tof`.
    pub tof: bool,
    /// `baro`.
    pub baro: bool,
}

impl StateFields {
    /// The fields any of `states` has.
    pub fn of(states: &[TelloState]) -> StateFields {
        let mut f = StateFields::default();
        for s in states {
            f.attitude |= s.roll_deg.is_some() && s.pitch_deg.is_some();
            f.velocity |= s.velocity_m_s.is_some();
            f.accel |= s.accel_g.is_some();
            f.height |= s.height_m.is_some();
            f.tof |= s.tof_m.is_some();
            f.baro |= s.baro_m.is_some();
        }
        f
    }

    /// `state: attitude, h; no velocity, accelerations, tof, baro`, for messages.
    pub fn describe(&self) -> String {
        let all = [
            ("attitude", self.attitude),
            ("velocity", self.velocity),
            ("accelerations", self.accel),
            ("h", self.height),
            ("tof", self.tof),
            ("baro", self.baro),
        ];
        let has: Vec<&str> = all.iter().filter(|f| f.1).map(|f| f.0).collect();
        let lacks: Vec<&str> = all.iter().filter(|f| !f.1).map(|f| f.0).collect();
        match (has.is_empty(), lacks.is_empty()) {
            (true, _) => "state: no usable field".into(),
            (false, true) => format!("state: {}", has.join(", ")),
            (false, false) => format!("state: {}; no {}", has.join(", "), lacks.join(", ")),
        }
    }
}

/// A Tello flight folder read: its camera, pictures and state.
#[derive(Debug, Clone)]
pub struct TelloFlight {
    /// The folder.
    pub dir: PathBuf,
    /// The camera given, else the one of `calib.txt` at the pictures' size (no distortion).
    pub camera: Camera,
    /// One per readable state row whose picture exists, in the file's order.
    pub frames: Vec<FrameFile>,
    /// The state of each frame (same order and length as `frames`).
    pub states: Vec<TelloState>,
    /// Which state fields the rows carry.
    pub fields: StateFields,
    /// Rows that could not be read (no `Image` or `Time`), rows whose picture is missing, and
    /// rows whose time is not after the previous one: counted, not used.
    pub unreadable_rows: usize,
    /// Rows whose picture is not under `images/`.
    pub missing_pictures: usize,
    /// Rows whose time is not after the previous row's.
    pub out_of_order: usize,
}

/// Reads `calib.txt`'s first line: 12 numbers, the 3x4 `K [I|0]` of the stream.
pub fn read_calib(path: &Path, width: u32, height: u32) -> Result<Camera, DatasetError> {
    let text = read_text(path)?;
    let line = text.lines().next().unwrap_or("");
    let v: Vec<f64> = line
        .split([' ', ',', '\t'])
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| file_error(path, format!("line 1: {e}")))?;
    if v.len() != 12 {
        return Err(file_error(
            path,
            format!("line 1 has {} numbers, a 3x4 camera matrix 12", v.len()),
        ));
    }
    let (fx, cx, fy, cy) = (v[0], v[2], v[5], v[6]);
    if !(fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite()) || v[10] != 1.0 {
        return Err(file_error(path, "line 1 is not a camera matrix"));
    }
    Ok(Camera {
        name: "calib.txt".into(),
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion: [0.0; 5],
    })
}

/// The picture of an `Image` cell (`/rec_0096` or `rec_0096.png`): under `images/`, by its stem
/// with any of the usual extensions.
fn picture(images: &Path, cell: &str) -> Option<PathBuf> {
    let name = cell.trim().trim_start_matches('/');
    let stem = Path::new(name).file_stem()?.to_str()?;
    ["jpg", "jpeg", "png", "JPG", "PNG"]
        .iter()
        .map(|e| images.join(format!("{stem}.{e}")))
        .find(|p| p.is_file())
}

/// Opens a Tello flight folder; `camera` replaces `calib.txt` when given.
pub fn open(dir: &Path, camera: Option<Camera>) -> Result<TelloFlight, DatasetError> {
    let state_path = dir.join("state.csv");
    let text = read_text(&state_path)?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| file_error(&state_path, "empty"))?
        .split(',')
        .map(|h| h.trim().to_ascii_lowercase())
        .collect();
    let col = |names: &[&str]| {
        names
            .iter()
            .find_map(|n| header.iter().position(|h| h == n))
    };
    let (Some(image_col), Some(time_col)) = (col(&["image"]), col(&["time"])) else {
        return Err(file_error(
            &state_path,
            "the header names no `Image` and `Time` columns",
        ));
    };
    let images = dir.join("images");
    let (mut frames, mut states) = (Vec::new(), Vec::new());
    let (mut unreadable_rows, mut missing_pictures, mut out_of_order) = (0, 0, 0);
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        let num = |i: Option<usize>| {
            i.and_then(|i| cells.get(i))
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|x| x.is_finite())
        };
        let (Some(cell), Some(stamp_s)) = (cells.get(image_col), num(Some(time_col))) else {
            unreadable_rows += 1;
            continue;
        };
        let Some(path) = picture(&images, cell) else {
            missing_pictures += 1;
            continue;
        };
        if states
            .last()
            .is_some_and(|s: &TelloState| s.stamp_s >= stamp_s)
        {
            out_of_order += 1;
            continue;
        }
        let s = TelloState::from_fields(stamp_s, &|names| num(col(names)));
        frames.push(FrameFile {
            index: frames.len(),
            stamp_s,
            path,
        });
        states.push(s);
    }
    let Some(first) = frames.first() else {
        return Err(file_error(
            &state_path,
            format!(
                "no row with a picture in {} ({unreadable_rows} unreadable, {missing_pictures} pictures missing)",
                images.display()
            ),
        ));
    };
    let camera = match camera {
        Some(c) => c,
        None => {
            let image = crate::read_gray(&first.path)?;
            read_calib(
                &dir.join("calib.txt"),
                image.width as u32,
                image.height as u32,
            )?
        }
    };
    Ok(TelloFlight {
        dir: dir.to_path_buf(),
        camera,
        frames,
        fields: StateFields::of(&states),
        states,
        unreadable_rows,
        missing_pictures,
        out_of_order,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_absent_or_unreadable_are_none_and_bad_rows_counted() {
        let dir = std::env::temp_dir().join(format!("airswarm-tello-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("images")).unwrap();
        let png = {
            let mut out = Vec::new();
            let mut enc = png::Encoder::new(&mut out, 4, 3);
            enc.set_color(png::ColorType::Grayscale);
            let mut w = enc.write_header().unwrap();
            w.write_image_data(&[0u8; 12]).unwrap();
            drop(w);
            out
        };
        for n in ["a", "b", "c"] {
            std::fs::write(dir.join("images").join(format!("{n}.png")), &png).unwrap();
        }
        std::fs::write(
            dir.join("state.csv"),
            "Image,Time,roll,pitch,h,vx,vy\n/a,0.1,1,2,30,10,x\n/b,nan,0,0,0,0,0\n/zz,0.3,0,0,0,0,0\n/c,0.05,0,0,0,0,0\n/c,0.4,0,0,,5,5\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("calib.txt"),
            "900 0 2 0 0 900 1.5 0 0 0 1 0\n1 2 3\n",
        )
        .unwrap();
        let f = open(&dir, None).unwrap();
        assert_eq!(f.frames.len(), 2);
        assert_eq!(
            (f.unreadable_rows, f.missing_pictures, f.out_of_order),
            (1, 1, 1)
        );
        assert_eq!(f.states[0].height_m, Some(0.3));
        // vy did not read, vz is absent: no velocity.
        assert_eq!(f.states[0].velocity_m_s, None);
        assert_eq!(f.states[1].height_m, None);
        assert!(f.fields.attitude && f.fields.height && !f.fields.velocity && !f.fields.accel);
        assert_eq!(
            f.fields.describe(),
            "state: attitude, h; no velocity, accelerations, tof, baro"
        );
        assert_eq!(
            (f.camera.width, f.camera.height, f.camera.fx),
            (4, 3, 900.0)
        );
        std::fs::write(dir.join("calib.txt"), "900 0 2\n").unwrap();
        assert!(open(&dir, None).unwrap_err().to_string().contains("12"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn an_sdk_state_string_reads_as_a_csv_row_does() {
        let s = TelloState::from_sdk(
            1.5,
            "mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:2;roll:-1;yaw:7;vgx:3;vgy:0;vgz:-1;templ:58;temph:60;tof:71;h:50;bat:82;baro:-57.14;time:14;agx:17.00;agy:-4.00;agz:-956.00;\r\n",
        );
        assert_eq!(
            (s.pitch_deg, s.roll_deg, s.yaw_deg),
            (Some(2.0), Some(-1.0), Some(7.0))
        );
        assert_eq!(s.height_m, Some(0.5));
        assert_eq!(s.tof_m, Some(0.71));
        let v = s.velocity_m_s.unwrap();
        assert!((v[0] - 0.3).abs() < 1e-12 && (v[2] + 0.1).abs() < 1e-12);
        assert!((s.accel_g.unwrap()[2] + 0.956).abs() < 1e-12);
        assert_eq!(TelloState::from_sdk(0.0, "garbage").height_m, None);
    }
}
