//! The vision demo's prior maps, from the camera alone: a simulated stereo sweep of the
//! letters' wall (or round the room) and the SLAM over it, or one simulated Tello's survey by
//! stick, recorded as `run --video --record` records it and mapped by `slam --tello`; the
//! simulator's truth only scores the survey.

use crate::shim::Context;
use crate::HarnessError;
use geometry::Vec3;
use mapping::session::SessionProgress;
use serde::Serialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Maps the whole room for drones that look every way: a stereo rig carried round its centre
/// facing out (the `circle` sweep, 0.6 m round, 1.2 m up), then the SLAM. The sweep starts at
/// (0.6, 0) facing +x, so the SLAM's frame (z up from the level rig, the floor at 0, x along the
/// first camera) is the room's shifted 0.6 m along x: the map is moved there, as `map align
/// --transform 0.6,0,0,0` would.
pub fn build_room_map(dir: &Path, progress: &dyn SessionProgress) -> Result<PathBuf, HarnessError> {
    const RADIUS_M: f64 = 0.6;
    progress
        .note("mapping: a stereo circle round the room (160 pairs, 848x480), then the SLAM".into());
    let slam_map = sweep_and_slam(
        dir,
        160,
        RADIUS_M,
        crate::stereo::RigPath::Circle,
        "room_slam",
        progress,
    )?;
    let mut m =
        map::file::load(&slam_map).with_context(|| format!("loading {}", slam_map.display()))?;
    m.transform(&geometry::rigid::Pose3 {
        rotation: nalgebra::Matrix3::identity(),
        translation_m: nalgebra::Vector3::new(RADIUS_M, 0.0, 0.0),
    });
    let map = dir.join("room.map");
    map::file::save(&m, &map).with_context(|| format!("writing {}", map.display()))?;
    Ok(map)
}

/// Maps the room as a lab would: a stereo rig carried round the wall the letters are flown in
/// front of (the `wall` sweep, 1.8 m to either side, 0.9-1.7 m up), then the SLAM. The sweep
/// starts at the room's origin facing +x, so the SLAM's frame (z up from the level rig, the
/// floor at 0, x along the first camera) is the room's: no `map align` is needed.
pub fn build_map(dir: &Path, progress: &dyn SessionProgress) -> Result<PathBuf, HarnessError> {
    progress.note("mapping: a stereo sweep of the wall (200 pairs, 848x480), then the SLAM".into());
    sweep_and_slam(
        dir,
        200,
        1.8,
        crate::stereo::RigPath::Wall,
        "room",
        progress,
    )
}

/// A simulated stereo sweep of `frames` pairs along `path` into `dir/sweep`, and the SLAM over
/// it into `dir/NAME.map` (with its trajectory beside it); returns the map's path. The rig is
/// the lab's mapping camera, a RealSense D455 (848x480, 87 deg): at 640x480 and 90 deg (fx 320)
/// the wall 4 m away was mapped half as precisely, and single fixes from a sweep of Tello
/// pictures were 2.7 cm off instead of 1.2.
fn sweep_and_slam(
    dir: &Path,
    frames: usize,
    radius_m: f64,
    path: crate::stereo::RigPath,
    name: &str,
    progress: &dyn SessionProgress,
) -> Result<PathBuf, HarnessError> {
    let seq = dir.join("sweep");
    let _ = std::fs::remove_dir_all(&seq);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::stereo::write(
        &crate::stereo::StereoSweep {
            out: seq.clone(),
            frames,
            rate_hz: 20,
            width: 848,
            height: 480,
            hfov_deg: 87.0,
            baseline_m: 0.095,
            radius_m,
            path,
            turn_deg: 0.0,
        },
        &|| {},
    )?;
    let map = dir.join(format!("{name}.map"));
    let mut slam = mapping::session::SessionOptions::new(&map, &dir.join("sweep_slam.tum"));
    slam.sequence.euroc = Some(seq);
    let summary = mapping::session::run(&slam, progress)?;
    progress.note(summary.describe().trim_end().to_string());
    Ok(map)
}

/// The survey a pilot flies by stick in front of the letters' wall, after take-off (0.8 m):
/// (what, stick velocity forward/left/up in m/s, seconds). It covers where the letters' drones
/// fly (1.0-1.7 m up, 1.3 m either side, from 0.6 m behind the take-off) with 0.2 m to spare:
/// at the edge of the views a map was made from, fixes were 10-20 cm off. The sideways legs
/// give the monocular SLAM its parallax; the climb from 0.8 m to 1.9 m and back gives the
/// height a span (the Tello's `h` counts in 10 cm steps, too coarse to scale a flight at one
/// height); the first climb, straight up from the take-off, starts the map from two views a
/// climb apart (leaving sideways at once, it started from a weaker pair). 0.3 m/s moves the wall 4 m away about 2 px a picture at 30 a second.
const SURVEY_LEGS: [(&str, [f64; 3], f64); 9] = [
    ("up 0.3 m", [0.0, 0.0, 0.3], 1.0),
    ("left 1.5 m", [0.0, 0.3, 0.0], 5.0),
    ("up 0.8 m", [0.0, 0.0, 0.3], 2.7),
    ("right 3 m", [0.0, -0.3, 0.0], 10.0),
    ("back 0.6 m", [-0.3, 0.0, 0.0], 2.0),
    ("down 1 m", [0.0, 0.0, -0.3], 3.3),
    ("left 3 m", [0.0, 0.3, 0.0], 10.0),
    ("right 1.5 m", [0.0, -0.3, 0.0], 5.0),
    ("forward 0.6 m", [0.3, 0.0, 0.0], 2.0),
];

/// What `demo --vision --mapper tello` measured of its survey, beside the SLAM's summary.
#[derive(Serialize)]
pub struct TelloSurvey {
    /// The recording `slam --tello` read.
    pub recording: PathBuf,
    /// Its size.
    pub recorded_mb: f64,
    /// The survey's trajectory against the truth at each picture's capture (scoring only):
    /// SE(3)-aligned in metres, and the scale a Sim(3) alignment would still apply.
    pub ape_se3_rmse_m: Option<f64>,
    /// The scale a Sim(3) alignment would still apply, less one.
    pub scale_error: Option<f64>,
    /// The map's frame against the room's: the rigid motion between the survey's trajectory
    /// and the truth (how far the take-off convention put it off).
    pub frame_offset_m: Option<f64>,
    /// The SLAM's summary of the recording.
    pub slam: serde_json::Value,
}

/// The options of the survey flight.
pub struct SurveyOptions {
    /// The simulated Tello's camera and video link.
    pub video: sim::camera::VideoOptions,
    /// The simulator's seed.
    pub seed: u64,
    /// No wind, gusts or sensor noise.
    pub calm: bool,
    /// The simulated Tello's address and the station's.
    pub bind: std::net::IpAddr,
    /// The station's address.
    pub station: std::net::IpAddr,
}

/// Where the vision demo's prior map comes from.
pub enum PriorMap {
    /// A map already made, in the room's frame.
    File(PathBuf),
    /// A stereo sweep of the wall, mapped by the SLAM ([`build_map`]).
    Stereo,
    /// A simulated Tello's survey, mapped by monocular SLAM ([`build_tello_map`]).
    Tello(SurveyOptions),
}

/// The map `how` names, made into `dir` unless it is a file; with the survey's figures when a
/// Tello surveyed.
pub async fn prior_map(
    how: PriorMap,
    dir: &Path,
    progress: &dyn SessionProgress,
) -> Result<(PathBuf, Option<TelloSurvey>), HarnessError> {
    match how {
        PriorMap::File(path) => Ok((path, None)),
        PriorMap::Stereo => Ok((build_map(dir, progress)?, None)),
        PriorMap::Tello(o) => {
            let (map, survey) = build_tello_map(dir, &o, progress).await?;
            Ok((map, Some(survey)))
        }
    }
}

/// Maps the room as a Tello owner without a stereo camera would: one simulated Tello takes
/// off from the room's origin facing +x (the map's frame is its take-off: x along its camera,
/// z up from the floor), is flown by stick along its survey legs while its video (over the
/// Tello link) and state are recorded as `run --video --record` records them, then
/// `slam --tello` maps the room from that recording alone. The simulator's truth only scores.
pub async fn build_tello_map(
    dir: &Path,
    o: &SurveyOptions,
    progress: &dyn SessionProgress,
) -> Result<(PathBuf, TelloSurvey), HarnessError> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let recording = dir.join("survey.mcap");
    let truth_path = dir.join("survey_truth.tum");
    let mut fleet = sim::FleetOptions {
        drones: 1,
        bind: o.bind,
        seed: o.seed,
        spawns: vec![geometry::Pose::new(0.0, 0.0, 0.0, 0.0)],
        video: Some(o.video),
        ..Default::default()
    };
    if o.calm {
        fleet.dynamics.disturbance = None;
    }
    progress.note(format!(
        "mapping: one Tello flies a survey by stick ({}x{}@{}), recorded to {}, then slam --tello",
        o.video.width,
        o.video.height,
        o.video.fps,
        recording.display()
    ));
    // The rig's vision mode: an SDK 3.0 Tello streaming to the station, with no pose source
    // (the flight never holds a position: the pilot's sticks fly it).
    let rig = crate::rig::SimRig::start(crate::rig::RigOptions {
        fleet,
        station: o.station,
        vision: true,
        ..Default::default()
    })
    .await?;
    let d = rig
        .config
        .drones
        .first()
        .ok_or_else(|| HarnessError::Failed("the survey rig has no drone".into()))?;
    let rx = Arc::new(
        video::receiver::Receiver::start(SocketAddr::new(rig.config.station.bind, d.video_port))
            .await
            .map_err(station::StationError::from)?,
    );
    let recorder = Arc::new(ros::record::Recorder::create(&recording)?);
    let specs = rig
        .config
        .names()
        .into_iter()
        .map(|(id, name)| ros::RosDrone {
            id,
            name,
            video: Some(rx.watch()),
            camera: camera::Camera::tello(),
        })
        .collect();
    let interface = ros::RosInterface::start(
        rig.flight.clone(),
        specs,
        ros::RosOptions {
            dds: false,
            record: Some(recorder.clone()),
            ..Default::default()
        },
        tokio::runtime::Handle::current(),
    )
    .map_err(station::StationError::from)?;
    let ids = rig.flight.ids();
    let drone = rig
        .flight
        .drone(&ids[0])
        .cloned()
        .ok_or_else(|| HarnessError::Failed("the survey rig has no drone".into()))?;
    let flown = fly_survey(&rig.flight, &ids, drone.as_ref(), progress).await;
    drop(interface);
    let written = recorder.finish()?;
    let shots = rig.fleet.shots(0);
    // The letters' drones use the same addresses: every socket of the survey closes first.
    drop(drone);
    rig.shutdown().await;
    tokio::task::yield_now().await;
    flown?;
    progress.note(format!(
        "survey: {} pictures decoded, {:.0} MB recorded",
        rx.stats().frames,
        written.bytes as f64 / 1e6
    ));
    drop(rx);
    let truth = truth_of(&shots);
    std::fs::write(&truth_path, truth.to_tum())
        .with_context(|| format!("writing {}", truth_path.display()))?;

    let map = dir.join("room.map");
    let trajectory = dir.join("survey_slam.tum");
    let mut slam = mapping::session::SessionOptions::new(&map, &trajectory);
    slam.sequence.tello = Some(recording.clone());
    slam.sequence.gt = Some(truth_path.clone());
    let summary = mapping::session::run(&slam, progress)?;
    progress.note(summary.describe().trim_end().to_string());
    let (ape_se3_rmse_m, scale_error, frame_offset_m) =
        score_survey(&trajectory, &truth).unwrap_or((None, None, None));
    Ok((
        map,
        TelloSurvey {
            recording,
            recorded_mb: written.bytes as f64 / 1e6,
            ape_se3_rmse_m,
            scale_error,
            frame_offset_m,
            slam: serde_json::to_value(&summary).context("the SLAM's summary")?,
        },
    ))
}

/// Connects, starts the video, takes off, flies the legs and lands; the drone lands whatever
/// went wrong once it was up.
async fn fly_survey(
    flight: &flight::Flight,
    ids: &[String],
    drone: &dyn drone::Drone,
    progress: &dyn SessionProgress,
) -> Result<(), HarnessError> {
    let first = |r: Vec<(String, Result<(), flight::FlightError>)>| -> Result<(), HarnessError> {
        match r.into_iter().next() {
            Some((_, r)) => Ok(r?),
            None => Err(HarnessError::Failed("no drone answered".into())),
        }
    };
    first(flight.connect(ids).await)?;
    drone.start_video().await?;
    // The first pictures on the ground, still: as a user starts recording before take-off.
    tokio::time::sleep(Duration::from_secs(1)).await;
    first(flight.takeoff(ids).await)?;
    let mut legs = Ok(());
    for (what, v, seconds) in SURVEY_LEGS {
        progress.note(format!("survey: {what}"));
        let stick = geometry::BodyVelocity {
            body_m_s: Vec3::new(v[0], v[1], v[2]),
            yaw_rate_deg_s: 0.0,
        };
        let until = Instant::now() + Duration::from_secs_f64(seconds);
        // Sent ten times a second, as a stick is: one lost datagram must not end a leg.
        while Instant::now() < until {
            if let Err(e) = drone.set_velocity(&stick) {
                legs = Err(e);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let _ = drone.set_velocity(&geometry::BodyVelocity::HOVER);
        // The identified Tello answers a stick in about a second: let it stop.
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
    let landed = first(flight.land(ids).await);
    legs?;
    landed
}

/// Every picture's true pose stamped with its arrival in Unix time, as the recording stamps
/// it (yaw only: the truth has no roll or pitch).
fn truth_of(shots: &[sim::camera::Shot]) -> eval::trajectory::Trajectory {
    let (now, unix_now) = (
        Instant::now(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
    );
    let (stamps_s, poses) = shots
        .iter()
        .map(|s| {
            let t = unix_now - now.saturating_duration_since(s.leaves).as_secs_f64();
            let pose = geometry::rigid::Pose3 {
                rotation: nalgebra::Rotation3::from_euler_angles(0.0, 0.0, s.pose.yaw_rad)
                    .into_inner(),
                translation_m: nalgebra::Vector3::new(
                    s.pose.position_m.x,
                    s.pose.position_m.y,
                    s.pose.position_m.z,
                ),
            };
            (t, pose)
        })
        .unzip();
    eval::trajectory::Trajectory {
        stamps_s: Some(stamps_s),
        poses,
    }
}

/// The survey's trajectory against its truth: SE(3)-aligned error, the scale Sim(3) finds,
/// and how far the unaligned trajectory sits from the truth (the map's frame error).
fn score_survey(
    est: &Path,
    truth: &eval::trajectory::Trajectory,
) -> Option<(Option<f64>, Option<f64>, Option<f64>)> {
    use eval::trajectory::{ape, Alignment, Format, Options, Trajectory};
    let est = Trajectory::parse(&std::fs::read_to_string(est).ok()?, Format::Tum).ok()?;
    let with = |alignment| {
        ape(
            truth,
            &est,
            &Options {
                alignment,
                max_diff_s: 0.01,
                ..Default::default()
            },
        )
        .ok()
    };
    Some((
        with(Alignment::Se3).map(|e| e.statistics.rmse),
        with(Alignment::Sim3).map(|e| 1.0 / e.scale - 1.0),
        with(Alignment::None).map(|e| e.statistics.rmse),
    ))
}
