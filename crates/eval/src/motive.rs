//! OptiTrack Motive's CSV export (format 1.2x) as a [`Trajectory`] of one rigid body: header
//! rows (settings, then per column its Type, Name, ID, kind and axis), then one row per frame
//! (`Frame, Time (Seconds), ...`). Positions are in the export's length unit (metres asked);
//! rotations as the export's `Rotation Type` says (Euler `XYZ` in degrees, applied as
//! `R = Rx Ry Rz`, or a quaternion `X Y Z W`). Frames where the body was not tracked (empty
//! cells) are skipped and counted.

use crate::trajectory::{Pose3, Trajectory, TrajectoryError};
use nalgebra::{Rotation3, Vector3};

/// The body's trajectory and how many of its frames were empty.
#[derive(Debug, Clone)]
pub struct MotiveBody {
    /// The body's poses in Motive's frame (metres), stamped by the export's `Time (Seconds)`.
    pub trajectory: Trajectory,
    /// Frames skipped because the body's position or rotation cells were empty.
    pub untracked_frames: usize,
    /// The rigid bodies the export holds (for messages).
    pub bodies: Vec<String>,
}

fn invalid(s: String) -> TrajectoryError {
    TrajectoryError::Invalid(s)
}

/// Reads the rigid body named `body` from a Motive CSV export's text.
pub fn parse(text: &str, body: &str) -> Result<MotiveBody, TrajectoryError> {
    let rows: Vec<Vec<&str>> = text
        .lines()
        .map(|l| l.trim_end_matches('\r').split(',').collect())
        .collect();
    let settings = rows
        .first()
        .ok_or_else(|| invalid("an empty Motive export".into()))?;
    let setting = |name: &str| {
        settings
            .iter()
            .position(|c| c.trim() == name)
            .and_then(|i| settings.get(i + 1))
            .map(|s| s.trim().to_string())
    };
    if setting("Format Version").is_none() {
        return Err(invalid(
            "not a Motive CSV export (its first row names no Format Version)".into(),
        ));
    }
    let rotation_type = setting("Rotation Type").unwrap_or_else(|| "XYZ".into());
    let unit = match setting("Length Units").as_deref() {
        None | Some("Meters") => 1.0,
        Some("Centimeters") => 0.01,
        Some("Millimeters") => 0.001,
        Some(u) => return Err(invalid(format!("unknown Motive length unit {u:?}"))),
    };
    let find = |first: &str| {
        rows.iter()
            .position(|r| r.get(1).map(|c| c.trim()) == Some(first))
            .ok_or_else(|| invalid(format!("the export has no {first:?} header row")))
    };
    let (types, names) = (find("Type")?, find("Name")?);
    let header = rows
        .iter()
        .position(|r| r.first().map(|c| c.trim()) == Some("Frame"))
        .ok_or_else(|| invalid("the export has no Frame header row".into()))?;
    if header < 2 {
        return Err(invalid("the export's header rows are out of order".into()));
    }
    let kinds = &rows[header - 1];
    let axes = &rows[header];
    fn cell<'a>(r: &[&'a str], i: usize) -> &'a str {
        r.get(i).map(|c| c.trim()).unwrap_or("")
    }
    let mut bodies: Vec<String> = Vec::new();
    let mut position = [None; 3];
    let mut rotation = [None; 4];
    for i in 0..rows[names].len() {
        if cell(&rows[types], i) != "Rigid Body" {
            continue;
        }
        let name = cell(&rows[names], i).to_string();
        if !bodies.contains(&name) {
            bodies.push(name.clone());
        }
        if name != body {
            continue;
        }
        let axis = match cell(axes, i) {
            "X" => 0,
            "Y" => 1,
            "Z" => 2,
            "W" => 3,
            _ => continue,
        };
        match cell(kinds, i) {
            "Position" if axis < 3 => position[axis] = Some(i),
            "Rotation" => rotation[axis] = Some(i),
            _ => {}
        }
    }
    let (Some(px), Some(py), Some(pz)) = (position[0], position[1], position[2]) else {
        return Err(invalid(format!(
            "the export has no rigid body {body:?} with a position (it has {})",
            bodies.join(", ")
        )));
    };
    let quaternion = rotation_type == "Quaternion";
    let mut stamps = Vec::new();
    let mut poses = Vec::new();
    let mut untracked_frames = 0;
    for r in &rows[header + 1..] {
        let num = |i: Option<usize>| i.and_then(|i| cell(r, i).parse::<f64>().ok());
        let Some(t) = num(Some(1)) else {
            continue;
        };
        let (Some(x), Some(y), Some(z)) = (num(Some(px)), num(Some(py)), num(Some(pz))) else {
            untracked_frames += 1;
            continue;
        };
        let rot = if quaternion {
            match (
                num(rotation[0]),
                num(rotation[1]),
                num(rotation[2]),
                num(rotation[3]),
            ) {
                (Some(qx), Some(qy), Some(qz), Some(qw)) => {
                    Pose3::from_quaternion(Vector3::zeros(), qw, qx, qy, qz).map(|p| p.rotation)
                }
                _ => None,
            }
        } else {
            match (num(rotation[0]), num(rotation[1]), num(rotation[2])) {
                (Some(a), Some(b), Some(c)) => Some(
                    (Rotation3::from_axis_angle(&Vector3::x_axis(), a.to_radians())
                        * Rotation3::from_axis_angle(&Vector3::y_axis(), b.to_radians())
                        * Rotation3::from_axis_angle(&Vector3::z_axis(), c.to_radians()))
                    .into_inner(),
                ),
                _ => None,
            }
        };
        let Some(rotation) = rot else {
            untracked_frames += 1;
            continue;
        };
        stamps.push(t);
        poses.push(Pose3 {
            rotation,
            translation_m: Vector3::new(x, y, z) * unit,
        });
    }
    if poses.is_empty() {
        return Err(TrajectoryError::Empty);
    }
    Ok(MotiveBody {
        trajectory: Trajectory {
            stamps_s: Some(stamps),
            poses,
        },
        untracked_frames,
        bodies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXPORT: &str = "Format Version,1.23,Take Name,t,Rotation Type,XYZ,Length Units,Meters\n\
\n\
,Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body\n\
,Name,stool,stool,stool,tello,tello,tello,tello,tello,tello\n\
,ID,1,1,1,2,2,2,2,2,2\n\
,,Position,Position,Position,Rotation,Rotation,Rotation,Position,Position,Position\n\
Frame,Time (Seconds),X,Y,Z,X,Y,Z,X,Y,Z\n\
0,0,9,9,9,0,90,0,1,2,3\n\
1,0.01,9,9,9,,,,,,\n\
2,0.02,9,9,9,0,0,0,1.5,2,3\n";

    #[test]
    fn a_body_is_read_by_name_and_untracked_frames_counted() {
        let b = parse(EXPORT, "tello").unwrap();
        assert_eq!(b.trajectory.poses.len(), 2);
        assert_eq!(b.untracked_frames, 1);
        assert_eq!(b.trajectory.stamps_s.as_deref(), Some(&[0.0, 0.02][..]));
        assert!((b.trajectory.poses[1].translation_m.x - 1.5).abs() < 1e-12);
        // 90 degrees about y takes x to -z.
        let x = b.trajectory.poses[0].rotation * Vector3::x();
        assert!((x - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
        let e = parse(EXPORT, "bucket").unwrap_err().to_string();
        assert!(e.contains("stool, tello"), "{e}");
        assert!(parse("1,2,3\n", "tello").is_err());
    }
}
