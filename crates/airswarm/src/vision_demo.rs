//! `airswarm demo --vision`: the prior map from the camera alone (a simulated stereo sweep of the
//! letters' wall and the SLAM over it), every drone's video relocalized against it through
//! `live`, and the score of those poses against the simulator's truth at each picture's capture.

use anyhow::{Context, Result};
use control::PoseSample;
use geometry::Vec3;
use serde::Serialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::task::JoinHandle;

/// Maps the whole room for drones that look every way: a stereo rig carried round its centre
/// facing out (the `circle` sweep, 0.6 m round, 1.2 m up), then the SLAM. The sweep starts at
/// (0.6, 0) facing +x, so the SLAM's frame (z up from the level rig, the floor at 0, x along the
/// first camera) is the room's shifted 0.6 m along x: the map is moved there, as `map align
/// --transform 0.6,0,0,0` would.
pub fn build_room_map(dir: &Path) -> Result<PathBuf> {
    const RADIUS_M: f64 = 0.6;
    println!("mapping: a stereo circle round the room (160 pairs, 848x480), then the SLAM");
    let slam_map = sweep_and_slam(
        dir,
        160,
        RADIUS_M,
        crate::video::RigPath::Circle,
        "room_slam",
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
pub fn build_map(dir: &Path) -> Result<PathBuf> {
    println!("mapping: a stereo sweep of the wall (200 pairs, 848x480), then the SLAM");
    sweep_and_slam(dir, 200, 1.8, crate::video::RigPath::Wall, "room")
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
    path: crate::video::RigPath,
    name: &str,
) -> Result<PathBuf> {
    let seq = dir.join("sweep");
    let _ = std::fs::remove_dir_all(&seq);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    crate::video::stereo(&crate::video::StereoSweep {
        out: seq.clone(),
        frames,
        rate_hz: 20,
        size: "848x480".into(),
        hfov_deg: 87.0,
        baseline_m: 0.095,
        radius_m,
        path,
        turn_deg: 0.0,
    })?;
    let map = dir.join(format!("{name}.map"));
    crate::slam::run(crate::slam::SlamArgs {
        euroc: Some(seq),
        tum: None,
        tello: None,
        camera: None,
        scale: slam::scale::Choice::Auto,
        scale_between: None,
        bag: Default::default(),
        gt: None,
        frames: "all".parse()?,
        out: map.clone(),
        trajectory: dir.join("sweep_slam.tum"),
        keyframes: None,
        svg: None,
        features: 1200,
        no_loops: false,
        inertial: false,
        sequential: false,
        camera_frame: false,
        json: false,
        ros: false,
        ros_domain: 0,
        ros_interfaces: Vec::new(),
        duration_s: None,
        idle_s: 5.0,
        ros_queue: bag::live::DEFAULT_QUEUE,
        extend: None,
        ros_wait_s: 30.0,
    })?;
    Ok(map)
}

/// A simulated drone's true pose as a pose source, for the dashboard to draw beside the vision
/// pose (never flown on).
struct TruthSource(tokio::sync::watch::Receiver<sim::Truth>);

impl control::PoseSource for TruthSource {
    fn latest(&self) -> Option<PoseSample> {
        Some(PoseSample {
            pose: self.0.borrow().pose(),
            measured: Instant::now(),
        })
    }
}

/// Every drone's true pose, by id (drone k of `ids` is the fleet's drone k).
pub fn truths(fleet: &sim::Fleet, ids: &[String]) -> Vec<(String, Arc<dyn control::PoseSource>)> {
    ids.iter()
        .enumerate()
        .filter_map(|(k, id)| {
            let t: Arc<dyn control::PoseSource> = Arc::new(TruthSource(fleet.watch_truth(k)?));
            Some((id.clone(), t))
        })
        .collect()
}

/// One drone's fixes: the picture's arrival and the pose it gave.
type Fixes = Arc<Mutex<Vec<(Instant, geometry::Pose)>>>;

/// The vision side of a running demo: one receiver and one relocalizer per drone, and every
/// fix each published, with the picture's arrival.
pub struct VisionRig {
    pub receivers: Vec<(String, Arc<video::receiver::Receiver>)>,
    pub stats: Vec<(String, Arc<control::PoseStats>)>,
    fixes: Vec<Fixes>,
    recorders: Vec<JoinHandle<()>>,
    started: Instant,
}

impl VisionRig {
    /// Receives each drone's stream on the station's video port of its config, relocalizes it
    /// with `live` (its map loaded once by the caller) and publishes the poses into `feed`.
    pub async fn start(
        live: live::LiveReloc,
        latency: Duration,
        cfg: &config::SwarmConfig,
        feed: &swarm::pose::PoseFeed,
    ) -> Result<VisionRig> {
        let live = live.with_latency(latency);
        let mut rig = VisionRig {
            receivers: Vec::new(),
            stats: Vec::new(),
            fixes: Vec::new(),
            recorders: Vec::new(),
            started: Instant::now(),
        };
        for d in &cfg.drones {
            let rx = Arc::new(
                video::receiver::Receiver::start(SocketAddr::new(cfg.station.bind, d.video_port))
                    .await?,
            );
            let tx = feed
                .sender(&d.id)
                .with_context(|| format!("no pose feed for {}", d.id))?;
            let mut poses = tx.subscribe();
            rig.stats.push((d.id.clone(), live.spawn(rx.watch(), tx)));
            rig.receivers.push((d.id.clone(), rx));
            let log = Arc::new(Mutex::new(Vec::new()));
            let into = log.clone();
            rig.recorders.push(tokio::spawn(async move {
                while poses.changed().await.is_ok() {
                    let s: Option<PoseSample> = *poses.borrow_and_update();
                    if let Some(s) = s {
                        let mut v = into.lock().unwrap_or_else(|e| e.into_inner());
                        v.push((s.measured + latency, s.pose));
                    }
                }
            }));
            rig.fixes.push(log);
        }
        Ok(rig)
    }

    /// Each drone's figures, its fixes scored against the pictures the simulator took.
    pub fn score(&self, fleet: &sim::Fleet) -> Vec<VisionScore> {
        use std::sync::atomic::Ordering::Relaxed;
        let flown_s = self.started.elapsed().as_secs_f64();
        self.receivers
            .iter()
            .zip(&self.stats)
            .zip(&self.fixes)
            .enumerate()
            .map(|(k, (((id, rx), (_, st)), fixes))| {
                let v = rx.stats();
                let fixes = fixes.lock().unwrap_or_else(|e| e.into_inner()).clone();
                let shots = fleet.shots(k);
                let mut pairs = Vec::new();
                let (mut pos, mut yaw, mut not_flying) = (Vec::new(), Vec::new(), 0);
                for (arrival, p) in &fixes {
                    let Some(shot) = sim::camera::shot_arriving(&shots, *arrival) else {
                        continue;
                    };
                    // On the ground the camera sees the room from below the mapped views; the
                    // controller does not fly on those fixes, so they are counted apart.
                    if !shot.flying {
                        not_flying += 1;
                        continue;
                    }
                    pos.push((p.position_m - shot.pose.position_m).norm());
                    yaw.push(geometry::wrap_deg(p.yaw_deg() - shot.pose.yaw_deg()).abs());
                    pairs.push((shot.pose.position_m, p.position_m));
                }
                let ape = eval::ErrorStats::of(&pos);
                let (tried, localized) = (st.frames.load(Relaxed), st.localized.load(Relaxed));
                VisionScore {
                    id: id.clone(),
                    pictures_decoded: v.frames,
                    pictures_lost: v.frames_lost(),
                    pictures_damaged: v.damaged,
                    pictures_solved: tried,
                    pictures_skipped: v.frames.saturating_sub(tried),
                    localized,
                    fixes_not_flying: not_flying,
                    localized_share_of_solved: localized as f64 / tried.max(1) as f64,
                    relocalization_hz: localized as f64 / flown_s.max(1e-9),
                    mean_inliers: st.inliers.load(Relaxed) as f64 / localized.max(1) as f64,
                    ape_rmse_m: ape.map(|a| a.rms),
                    ape_max_m: ape.map(|a| a.max),
                    yaw_rmse_deg: eval::ErrorStats::of(&yaw).map(|a| a.rms),
                    truth_and_vision: pairs,
                }
            })
            .collect()
    }
}

impl Drop for VisionRig {
    fn drop(&mut self) {
        for r in &self.recorders {
            r.abort();
        }
    }
}

/// One drone's vision figures for the report (the paper's Table III, and what the link did).
#[derive(Serialize, Clone)]
pub struct VisionScore {
    pub id: String,
    pub pictures_decoded: u64,
    pub pictures_lost: u64,
    pub pictures_damaged: u64,
    /// Pictures the relocalizer took up; the rest arrived while it was busy with an older one.
    pub pictures_solved: u64,
    pub pictures_skipped: u64,
    pub localized: u64,
    /// Fixes from pictures taken on the ground, taking off or landing (not scored).
    pub fixes_not_flying: usize,
    pub localized_share_of_solved: f64,
    pub relocalization_hz: f64,
    pub mean_inliers: f64,
    /// Vision position against the true position at the picture's capture, in flight (no
    /// alignment: the map is in the room's frame).
    pub ape_rmse_m: Option<f64>,
    pub ape_max_m: Option<f64>,
    pub yaw_rmse_deg: Option<f64>,
    #[serde(skip)]
    pub truth_and_vision: Vec<(Vec3, Vec3)>,
}
