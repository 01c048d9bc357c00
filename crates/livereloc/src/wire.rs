//! What the station and its workers say to each other over ROS 2: the topics, their QoS and
//! how each message carries what it does (`docs/workers.md` is the same, for readers).
//!
//! | topic | type | from | QoS |
//! |---|---|---|---|
//! | `/<drone>/video/h264` | `foxglove_msgs/CompressedVideo` | station | reliable, transient-local, last 45 |
//! | `/<drone>/vision/pose` | `geometry_msgs/PoseWithCovarianceStamped` | worker | reliable, last 5 |
//! | `/diagnostics` | `diagnostic_msgs/DiagnosticArray` | workers and station | reliable, last 10 |
//! | `/airswarm/assignment` | `diagnostic_msgs/DiagnosticArray` | station | reliable, transient-local, last 1 |
//! | `/airswarm/map` | `std_msgs/UInt8MultiArray` | station | reliable, transient-local, last 1 |
//!
//! The video keeps its last 45 access units for a reader that joins late: a worker given a
//! drone gets the pictures since the last keyframe (the Tello's and the simulator's come once
//! a second) and decodes from it at once, instead of waiting for the next. A standby
//! ([`crate::assign`]) is subscribed already and keeps those units itself.

use ros::msg::{self, KeyValue, Time};
use std::collections::BTreeMap;

/// A drone's relayed video topic.
pub fn video_topic(drone: &str) -> String {
    format!("/{drone}/video/h264")
}

/// A drone's relocalized pose topic.
pub fn pose_topic(drone: &str) -> String {
    format!("/{drone}/vision/pose")
}

/// ROS 2's diagnostics topic, where every worker reports and the station reads them.
pub const DIAGNOSTICS: &str = "/diagnostics";
/// Which worker relocalizes which drone.
pub const ASSIGNMENT: &str = "/airswarm/assignment";
/// The map file, for workers started without one.
pub const MAP: &str = "/airswarm/map";
/// A worker's status names start so on `/diagnostics`.
pub const WORKER_PREFIX: &str = "airswarm worker ";

/// Access units a video writer keeps for late readers.
pub const VIDEO_HISTORY: i32 = 45;

/// Inliers at which a pose's position is taken as 2 cm and its rotation as 1 degree (standard
/// deviations); both shrink as one over the square root of the inliers.
const REFERENCE_INLIERS: f64 = 50.0;
const REFERENCE_POSITION_M: f64 = 0.02;
const REFERENCE_ROTATION_RAD: f64 = 0.017_453_3;

/// A relocalized body pose (position and heading: the flight flies no more of it) as a ROS
/// message: stamped with its picture's capture, in the map's frame, its covariance from its
/// inliers (the rule above), so that the inliers can be read back ([`inliers_of`]).
pub fn pose_message(
    pose: &geometry::Pose,
    captured: Time,
    inliers: usize,
) -> msg::PoseWithCovarianceStamped {
    let n = inliers.max(1) as f64;
    let mut c = [0.0; 36];
    for i in 0..3 {
        c[i * 7] = REFERENCE_POSITION_M.powi(2) * REFERENCE_INLIERS / n;
        c[(i + 3) * 7] = REFERENCE_ROTATION_RAD.powi(2) * REFERENCE_INLIERS / n;
    }
    let p = pose.position_m;
    msg::PoseWithCovarianceStamped {
        header: msg::Header {
            stamp: captured,
            frame_id: "map".into(),
        },
        pose: msg::PoseWithCovariance {
            pose: msg::Pose {
                position: msg::Vector3 {
                    x: p.x,
                    y: p.y,
                    z: p.z,
                },
                orientation: msg::Quaternion::from_yaw(pose.yaw_rad),
            },
            covariance: msg::Covariance(c),
        },
    }
}

/// The pose a [`pose_message`] carries; `None` if it is not finite or its orientation is no
/// rotation.
pub fn pose_of(m: &msg::PoseWithCovarianceStamped) -> Option<geometry::Pose> {
    let (p, o) = (&m.pose.pose.position, &m.pose.pose.orientation);
    let all = [p.x, p.y, p.z, o.x, o.y, o.z, o.w];
    let norm = (o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w).sqrt();
    if !all.iter().all(|v| v.is_finite()) || (norm - 1.0).abs() > 1e-3 {
        return None;
    }
    Some(geometry::Pose::new(p.x, p.y, p.z, o.yaw_rad()))
}

/// The inliers a [`pose_message`]'s covariance was made from.
pub fn inliers_of(m: &msg::PoseWithCovarianceStamped) -> usize {
    let var = m.pose.covariance.0[0];
    if var > 0.0 && var.is_finite() {
        (REFERENCE_POSITION_M.powi(2) * REFERENCE_INLIERS / var).round() as usize
    } else {
        0
    }
}

/// A relayed access unit.
pub fn video_message(drone: &str, unit: &[u8], captured: Time) -> msg::CompressedVideo {
    msg::CompressedVideo {
        timestamp: captured,
        frame_id: format!("{drone}/camera"),
        data: unit.to_vec(),
        format: "h264".into(),
    }
}

/// What a worker says of itself on `/diagnostics`, every half second.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct WorkerStatus {
    /// Its name (`--name`, else the host's).
    pub name: String,
    /// Relocalizations it runs at once (`--threads`).
    pub threads: usize,
    /// The MD5 of the map it has loaded (hex); empty while it has none.
    pub map_md5: String,
    /// The drones it relocalizes now.
    pub drones: Vec<String>,
    /// Pictures it solved a second, over the last two seconds.
    pub pictures_per_s: f64,
    /// The share of its threads' time spent solving, over the last two seconds (0 to 1).
    pub busy: f64,
    /// Median time from a picture's arrival at the worker to its pose going out, ms.
    pub solve_ms_p50: f64,
}

fn value(s: &msg::DiagnosticStatus, key: &str) -> Option<String> {
    s.values
        .iter()
        .find(|v| v.key == key)
        .map(|v| v.value.clone())
}

fn kv(key: &str, value: String) -> KeyValue {
    KeyValue {
        key: key.into(),
        value,
    }
}

impl WorkerStatus {
    /// As a diagnostics entry (level OK, WARN when busier than 90 %).
    pub fn to_status(&self) -> msg::DiagnosticStatus {
        msg::DiagnosticStatus {
            level: if self.busy > 0.9 {
                msg::DIAGNOSTIC_WARN
            } else {
                msg::DIAGNOSTIC_OK
            },
            name: format!("{WORKER_PREFIX}{}", self.name),
            message: format!(
                "{} drones, {:.1} pictures/s, {:.0} % busy",
                self.drones.len(),
                self.pictures_per_s,
                100.0 * self.busy
            ),
            hardware_id: self.name.clone(),
            values: vec![
                kv("threads", self.threads.to_string()),
                kv("map_md5", self.map_md5.clone()),
                kv("drones", self.drones.join(",")),
                kv("pictures_per_s", format!("{:.2}", self.pictures_per_s)),
                kv("busy", format!("{:.3}", self.busy)),
                kv("solve_ms_p50", format!("{:.2}", self.solve_ms_p50)),
            ],
        }
    }

    /// A worker's entry read back; `None` for any other entry on `/diagnostics`.
    pub fn from_status(s: &msg::DiagnosticStatus) -> Option<WorkerStatus> {
        let name = s.name.strip_prefix(WORKER_PREFIX)?.to_string();
        let num = |k: &str| value(s, k).and_then(|v| v.parse::<f64>().ok());
        Some(WorkerStatus {
            name,
            threads: value(s, "threads")?.parse().ok()?,
            map_md5: value(s, "map_md5").unwrap_or_default(),
            drones: value(s, "drones")
                .unwrap_or_default()
                .split(',')
                .filter(|d| !d.is_empty())
                .map(String::from)
                .collect(),
            pictures_per_s: num("pictures_per_s").unwrap_or(0.0),
            busy: num("busy").unwrap_or(0.0),
            solve_ms_p50: num("solve_ms_p50").unwrap_or(0.0),
        })
    }
}

/// The station's view of its workers, for `/diagnostics`: one status per live worker
/// (`airswarm station: worker <name>`, its drones, the poses received and their age when
/// they reached the drones' controllers) and one for the whole (`airswarm station:
/// relocalization`: workers lost, the longest any drone went without a pose).
pub fn station_report(s: &crate::dispatch::DispatchStatus) -> msg::DiagnosticArray {
    let mut status: Vec<msg::DiagnosticStatus> = s
        .workers
        .iter()
        .map(|(name, w)| msg::DiagnosticStatus {
            level: if w.same_map {
                msg::DIAGNOSTIC_OK
            } else {
                msg::DIAGNOSTIC_WARN
            },
            name: format!("airswarm station: worker {name}"),
            message: format!(
                "{} drones, pose age p50 {:.0} ms",
                w.drones.len(),
                w.pose_age_ms_p50
            ),
            hardware_id: name.clone(),
            values: vec![
                kv("drones", w.drones.join(",")),
                kv("poses", w.poses.to_string()),
                kv("pose_age_ms_p50", format!("{:.1}", w.pose_age_ms_p50)),
                kv("same_map", w.same_map.to_string()),
            ],
        })
        .collect();
    let gap = s.longest_gap_s.values().copied().fold(0.0, f64::max);
    status.push(msg::DiagnosticStatus {
        level: if s.workers.is_empty() {
            msg::DIAGNOSTIC_ERROR
        } else {
            msg::DIAGNOSTIC_OK
        },
        name: "airswarm station: relocalization".into(),
        message: format!(
            "{} workers, {} lost, longest without a pose {gap:.2} s",
            s.workers.len(),
            s.losses.len()
        ),
        hardware_id: "station".into(),
        values: vec![
            kv("workers", s.workers.len().to_string()),
            kv("lost", s.losses.len().to_string()),
            kv("longest_gap_s", format!("{gap:.3}")),
            kv("units", s.units.to_string()),
            kv("stale_poses", s.stale_poses.to_string()),
        ],
    });
    msg::DiagnosticArray {
        header: msg::Header {
            stamp: Time::now(),
            frame_id: String::new(),
        },
        status,
    }
}

/// Drone id → worker name, as the station decided.
pub type Assignment = BTreeMap<String, String>;

/// The plan as a message: one status per worker, the drones it relocalizes as `drone` values
/// and those it stands by for as `standby` values; the `epoch` counts the station's changes.
pub fn assignment_message(plan: &crate::assign::Plan, epoch: u64) -> msg::DiagnosticArray {
    let mut by_worker: BTreeMap<&str, Vec<KeyValue>> = BTreeMap::new();
    for (key, a) in [("drone", &plan.primary), ("standby", &plan.standby)] {
        for (d, w) in a {
            by_worker.entry(w).or_default().push(kv(key, d.clone()));
        }
    }
    msg::DiagnosticArray {
        header: msg::Header {
            stamp: Time::now(),
            frame_id: format!("epoch {epoch}"),
        },
        status: by_worker
            .into_iter()
            .map(|(w, values)| msg::DiagnosticStatus {
                level: msg::DIAGNOSTIC_OK,
                name: format!("airswarm assignment {w}"),
                message: format!(
                    "{} drones",
                    values.iter().filter(|v| v.key == "drone").count()
                ),
                hardware_id: w.into(),
                values,
            })
            .collect(),
    }
}

/// The drones an assignment message gives worker `name`, and those it stands by for.
pub fn drones_for(m: &msg::DiagnosticArray, name: &str) -> (Vec<String>, Vec<String>) {
    let values: Vec<&KeyValue> = m
        .status
        .iter()
        .filter(|s| s.hardware_id == name)
        .flat_map(|s| s.values.iter())
        .collect();
    let of = |key: &str| {
        values
            .iter()
            .filter(|v| v.key == key)
            .map(|v| v.value.clone())
            .collect()
    };
    (of("drone"), of("standby"))
}

/// The MD5 of a map file's bytes, hex.
pub fn map_md5(bytes: &[u8]) -> String {
    format!("{:x}", md5::compute(bytes))
}

/// A map file as a message: its bytes, and their MD5 as the one dimension's label.
pub fn map_message(bytes: &[u8]) -> msg::UInt8MultiArray {
    msg::UInt8MultiArray {
        layout: msg::MultiArrayLayout {
            dim: vec![msg::MultiArrayDimension {
                label: format!("md5:{}", map_md5(bytes)),
                size: bytes.len() as u32,
                stride: 1,
            }],
            data_offset: 0,
        },
        data: bytes.to_vec(),
    }
}

/// A map message's bytes and their MD5, if the bytes are whole and match it.
pub fn map_of(m: &msg::UInt8MultiArray) -> Result<(&[u8], String), String> {
    let label = m.layout.dim.first().map(|d| d.label.as_str()).unwrap_or("");
    let want = label
        .strip_prefix("md5:")
        .ok_or_else(|| format!("the map message has no md5 label ({label:?})"))?;
    let got = map_md5(&m.data);
    if got != want {
        return Err(format!(
            "the map's bytes hash to {got}, its label says {want}"
        ));
    }
    Ok((&m.data, got))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_and_its_inliers_come_back_from_the_message() {
        let pose = geometry::Pose::new(1.0, -2.0, 0.5, 2.9);
        let m = pose_message(&pose, Time::from_unix_s(100.25), 137);
        let back = pose_of(&m).expect("a pose");
        assert!((back.position_m - pose.position_m).norm() < 1e-12);
        assert!((back.yaw_rad - pose.yaw_rad).abs() < 1e-12);
        assert_eq!(inliers_of(&m), 137);
        assert_eq!(m.header.stamp, Time::from_unix_s(100.25));
        let mut bad = m.clone();
        bad.pose.pose.orientation.w = 3.0;
        assert!(pose_of(&bad).is_none());
        bad.pose.pose.position.x = f64::NAN;
        assert!(pose_of(&bad).is_none());
    }

    #[test]
    fn worker_status_and_assignment_round_trip() {
        let s = WorkerStatus {
            name: "w1".into(),
            threads: 2,
            map_md5: "abc".into(),
            drones: vec!["d1".into(), "d3".into()],
            pictures_per_s: 29.5,
            busy: 0.42,
            solve_ms_p50: 7.25,
        };
        assert_eq!(WorkerStatus::from_status(&s.to_status()), Some(s));
        let other = msg::DiagnosticStatus {
            name: "tello1 link".into(),
            ..Default::default()
        };
        assert_eq!(WorkerStatus::from_status(&other), None);
        let of = |pairs: &[(&str, &str)]| -> Assignment {
            pairs
                .iter()
                .map(|(d, w)| (d.to_string(), w.to_string()))
                .collect()
        };
        let plan = crate::assign::Plan {
            primary: of(&[("d1", "w1"), ("d2", "w2"), ("d3", "w1")]),
            standby: of(&[("d1", "w2"), ("d2", "w1"), ("d3", "w2")]),
        };
        let m = assignment_message(&plan, 4);
        let strings = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(
            drones_for(&m, "w1"),
            (strings(&["d1", "d3"]), strings(&["d2"]))
        );
        assert_eq!(
            drones_for(&m, "w2"),
            (strings(&["d2"]), strings(&["d1", "d3"]))
        );
        assert_eq!(drones_for(&m, "w3"), (vec![], vec![]));
    }

    #[test]
    fn a_map_whose_bytes_do_not_match_its_hash_is_refused() {
        let m = map_message(b"map bytes");
        assert_eq!(
            map_of(&m).map(|(b, _)| b.to_vec()),
            Ok(b"map bytes".to_vec())
        );
        let mut cut = m.clone();
        cut.data.pop();
        assert!(map_of(&cut).unwrap_err().contains("hash to"));
        let mut unlabelled = m;
        unlabelled.layout.dim.clear();
        assert!(map_of(&unlabelled).is_err());
    }
}
