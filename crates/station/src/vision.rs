//! The vision rig: every drone's video received and decoded, relocalized against the shared
//! map by [`livereloc::live`], and each pose handed to that drone's source in a
//! [`swarm::pose::PoseFeed`]: the paper's pose source, as `run --video --map` and
//! `demo --vision` fly on it. With `--workers ros` the rig relocalizes nothing itself: it
//! relays the video to workers on other hosts ([`livereloc::dispatch`]) and hands on their
//! poses.

use crate::StationError;
use control::{PoseSample, PoseStats};
use livereloc::LiveReloc;
use std::net::SocketAddr;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::task::JoinHandle;
use video::receiver::{Decoding, Receiver};

/// Each drone's video receiver as its configuration says: a Tello's stream on the station's
/// address at its `video_port`, an Anafi's from its RTSP URL.
/// `decoding` says whether they decode or relay (for workers).
pub async fn open_receivers(
    cfg: &config::SwarmConfig,
    decoding: Decoding,
) -> Result<Vec<(String, Arc<Receiver>)>, StationError> {
    let mut receivers = Vec::new();
    for d in &cfg.drones {
        let addr = SocketAddr::new(cfg.station.bind, d.video_port);
        let rx = Receiver::start_with(addr, decoding).await?;
        receivers.push((d.id.clone(), Arc::new(rx)));
    }
    for a in &cfg.anafis {
        let rx = Receiver::start_rtsp(&a.video_url(), cfg.station.bind, decoding)?;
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
    ages_ms: Vec<Arc<Mutex<Vec<f64>>>>,
    recorders: Vec<JoinHandle<()>>,
    started: Instant,
    dispatcher: Option<livereloc::dispatch::Dispatcher>,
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
        let mut rig = VisionRig::empty();
        let latency = live.latency();
        for (id, rx) in receivers {
            let Some(tx) = feed.sender(id) else { continue };
            rig.keep(id, rx, &tx, keep_fixes, latency);
            rig.stats.push((id.clone(), live.spawn(rx.watch(), tx)));
        }
        rig
    }

    /// The rig on relocalization workers: `receivers` (opened with [`Decoding::Relay`]) are
    /// relayed to the workers `options` reaches and their poses go to `feed`.
    pub fn remote(
        receivers: &[(String, Arc<Receiver>)],
        feed: &swarm::pose::PoseFeed,
        keep_fixes: bool,
        options: livereloc::dispatch::DispatchOptions,
    ) -> Result<VisionRig, StationError> {
        let mut rig = VisionRig::empty();
        let mut relayed = Vec::new();
        for (id, rx) in receivers {
            let Some(tx) = feed.sender(id) else { continue };
            rig.keep(id, rx, &tx, keep_fixes, options.latency);
            relayed.push((id.clone(), rx.clone(), tx));
        }
        let d = livereloc::dispatch::Dispatcher::start(relayed, options)?;
        rig.stats = d.stats.clone();
        rig.dispatcher = Some(d);
        Ok(rig)
    }

    fn empty() -> VisionRig {
        VisionRig {
            receivers: Vec::new(),
            stats: Vec::new(),
            fixes: Vec::new(),
            ages_ms: Vec::new(),
            recorders: Vec::new(),
            started: Instant::now(),
            dispatcher: None,
        }
    }

    /// Keeps drone `id`'s receiver and, with `keep_fixes`, every pose its source is sent (at
    /// its picture's arrival: the capture stamp plus `latency`).
    fn keep(
        &mut self,
        id: &str,
        rx: &Arc<Receiver>,
        tx: &tokio::sync::watch::Sender<Option<PoseSample>>,
        keep_fixes: bool,
        latency: std::time::Duration,
    ) {
        self.receivers.push((id.to_string(), rx.clone()));
        let log = Arc::new(Mutex::new(Vec::new()));
        let ages = Arc::new(Mutex::new(Vec::new()));
        if keep_fixes {
            let (into, aged, mut poses) = (log.clone(), ages.clone(), tx.subscribe());
            self.recorders.push(tokio::spawn(async move {
                while poses.changed().await.is_ok() {
                    let s: Option<PoseSample> = *poses.borrow_and_update();
                    if let Some(s) = s {
                        let arrival = s.measured + latency;
                        let age = Instant::now().saturating_duration_since(arrival);
                        let mut v = into.lock().unwrap_or_else(|e| e.into_inner());
                        v.push((arrival, s.pose));
                        let mut a = aged.lock().unwrap_or_else(|e| e.into_inner());
                        a.push(age.as_secs_f64() * 1000.0);
                    }
                }
            }));
        }
        self.fixes.push(log);
        self.ages_ms.push(ages);
    }

    /// The workers' rows for the dashboard, when relocalizing on workers.
    pub fn worker_rows(&self) -> Option<dashboard::WorkerRows> {
        let figures = self.dispatcher.as_ref()?.figures();
        Some(Arc::new(move || {
            figures()
                .workers
                .into_values()
                .map(|w| dashboard::WorkerRow {
                    name: w.status.name,
                    drones: w.drones,
                    pictures_per_s: w.status.pictures_per_s,
                    busy: w.status.busy,
                    pose_age_ms_p50: w.pose_age_ms_p50,
                })
                .collect()
        }))
    }

    /// The workers' figures, when relocalizing on workers.
    pub fn workers(&self) -> Option<livereloc::dispatch::DispatchStatus> {
        self.dispatcher.as_ref().map(|d| d.status())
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

    /// Drone `k`'s poses' ages when they reached its pose source (with `keep_fixes`): from its
    /// picture's arrival at the station, ms.
    pub fn pose_ages_ms(&self, k: usize) -> Vec<f64> {
        self.ages_ms.get(k).map_or(Vec::new(), |a| {
            a.lock().unwrap_or_else(|e| e.into_inner()).clone()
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
        if let Some(w) = self.workers() {
            for line in w.lines() {
                say(line);
            }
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
