//! The vision rig: every drone's video received and decoded, relocalized against the shared
//! map by [`crate::live`], and each pose handed to that drone's source in a
//! [`swarm::pose::PoseFeed`]: the paper's pose source, as `run --video --map` and
//! `demo --vision` fly on it.

use crate::live::LiveReloc;
use crate::StationError;
use control::{PoseSample, PoseStats};
use std::net::SocketAddr;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::task::JoinHandle;
use video::receiver::Receiver;

/// Each drone's video receiver as its configuration says: a Tello's stream on the station's
/// address at its `video_port`, an Anafi's from its RTSP URL.
pub async fn open_receivers(
    cfg: &config::SwarmConfig,
) -> Result<Vec<(String, Arc<Receiver>)>, StationError> {
    let mut receivers = Vec::new();
    for d in &cfg.drones {
        let addr = SocketAddr::new(cfg.station.bind, d.video_port);
        receivers.push((d.id.clone(), Arc::new(Receiver::start(addr).await?)));
    }
    for a in &cfg.anafis {
        let rx = Receiver::start_rtsp(&a.video_url(), cfg.station.bind)?;
        receivers.push((a.id.clone(), Arc::new(rx)));
    }
    Ok(receivers)
}

/// One drone's fixes: the picture's arrival and the pose it gave.
type Fixes = Arc<Mutex<Vec<(Instant, geometry::Pose)>>>;

/// One relocalizer per drone and, when asked, every fix each published.
pub struct VisionRig {
    /// The drones relocalized, by id, with their receivers.
    pub receivers: Vec<(String, Arc<Receiver>)>,
    /// Each drone's relocalization figures, by id (the dashboard shows them).
    pub stats: Vec<(String, Arc<PoseStats>)>,
    fixes: Vec<Fixes>,
    recorders: Vec<JoinHandle<()>>,
    started: Instant,
}

impl VisionRig {
    /// Relocalizes each receiver's pictures with `live` into its drone's source of `feed` (a
    /// receiver whose drone has no source is skipped). With `keep_fixes` every fix is kept, with
    /// its picture's arrival, for [`VisionRig::fixes`].
    pub fn start(
        live: &LiveReloc,
        receivers: &[(String, Arc<Receiver>)],
        feed: &swarm::pose::PoseFeed,
        keep_fixes: bool,
    ) -> VisionRig {
        let mut rig = VisionRig {
            receivers: Vec::new(),
            stats: Vec::new(),
            fixes: Vec::new(),
            recorders: Vec::new(),
            started: Instant::now(),
        };
        let latency = live.latency();
        for (id, rx) in receivers {
            let Some(tx) = feed.sender(id) else { continue };
            let mut poses = tx.subscribe();
            rig.stats.push((id.clone(), live.spawn(rx.watch(), tx)));
            rig.receivers.push((id.clone(), rx.clone()));
            let log = Arc::new(Mutex::new(Vec::new()));
            if keep_fixes {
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
            }
            rig.fixes.push(log);
        }
        rig
    }

    /// When the rig started.
    pub fn started(&self) -> Instant {
        self.started
    }

    /// Drone `k`'s fixes so far (with `keep_fixes`): each picture's arrival and its pose.
    pub fn fixes(&self, k: usize) -> Vec<(Instant, geometry::Pose)> {
        self.fixes.get(k).map_or(Vec::new(), |f| {
            f.lock().unwrap_or_else(|e| e.into_inner()).clone()
        })
    }

    /// One line per drone: how many of its pictures localized, and with how many inliers.
    pub fn report(&self, say: &mut dyn FnMut(String)) {
        for (id, st) in &self.stats {
            let (n, ok) = (st.frames.load(Relaxed), st.localized.load(Relaxed));
            let mean = st.inliers.load(Relaxed) as f64 / ok.max(1) as f64;
            say(format!(
                "{id}: relocalized {ok} of {n} frames ({:.1} %), {mean:.0} inliers on average",
                100.0 * ok as f64 / n.max(1) as f64
            ));
        }
    }
}

impl Drop for VisionRig {
    fn drop(&mut self) {
        for r in &self.recorders {
            r.abort();
        }
    }
}
