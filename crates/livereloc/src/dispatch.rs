//! The station's side of remote relocalization (`run --video --map MAP --workers ros`): each
//! drone's access units relayed undecoded, the map published for workers that have none, the
//! drones given to the live workers that hold the same map, and each worker's poses handed to
//! its drone's pose source.
//!
//! A worker is gone when DDS says its participant is (its lease, [`crate::DdsSetup::lease`],
//! ran out): its drones are given to the others at once, and the new worker decodes from the
//! last keyframe its video topic kept. Every few seconds the assignment may move one drone to
//! even the load ([`crate::assign`]).

use crate::assign::{plan, Plan, WorkerLoad};
use crate::wire::{self, Assignment, WorkerStatus};
use crate::{dds, median, topic, DdsSetup, WorkerError};
use control::{PoseSample, PoseStats};
use ros::msg::{self, Time};
use ros2_client::rustdds::GUID;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, watch};
use video::receiver::{ArrivedUnit, Receiver};

/// How the dispatcher runs.
#[derive(Debug, Clone)]
pub struct DispatchOptions {
    /// The domain.
    pub dds: DdsSetup,
    /// The map file's bytes (published, and workers must hold the same).
    pub map: Vec<u8>,
    /// The video link's delay from capture to arrival: capture stamps are arrival less it.
    pub latency: Duration,
    /// How long after the first worker is heard the first assignment waits for others.
    pub settle: Duration,
    /// Least time between two load-evening moves.
    pub rebalance_every: Duration,
}

impl DispatchOptions {
    /// The defaults for the map file at `path`, reached on `dds`; a file that cannot be read
    /// or does not parse as a map is refused here, before any worker is asked to load it.
    pub fn for_map_file(
        path: &std::path::Path,
        dds: DdsSetup,
    ) -> Result<DispatchOptions, WorkerError> {
        let bytes = std::fs::read(path).map_err(|source| WorkerError::Read {
            path: path.display().to_string(),
            source,
        })?;
        map::file::from_bytes(&bytes)?;
        Ok(DispatchOptions {
            dds,
            ..DispatchOptions::new(bytes)
        })
    }

    /// The defaults for `map`'s bytes.
    pub fn new(map: Vec<u8>) -> DispatchOptions {
        DispatchOptions {
            dds: DdsSetup::default(),
            map,
            latency: Duration::ZERO,
            settle: Duration::from_secs(1),
            rebalance_every: Duration::from_secs(4),
        }
    }
}

/// One worker as the station sees it.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct WorkerView {
    /// Its last report.
    pub status: WorkerStatus,
    /// The drones the station gave it.
    pub drones: Vec<String>,
    /// Poses received from it.
    pub poses: u64,
    /// Median age of its poses on arrival at the station (capture to here), ms.
    pub pose_age_ms_p50: f64,
    /// Whether the map it holds is the station's.
    pub same_map: bool,
}

/// A worker that was lost, and what followed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WorkerLoss {
    /// Its name.
    pub name: String,
    /// When DDS said so, seconds since the dispatcher started.
    pub at_s: f64,
    /// Its drones then.
    pub drones: Vec<String>,
    /// From then to the new assignment going out, seconds (none while there was no worker
    /// to give its drones to).
    pub reassigned_s: Option<f64>,
    /// From then to the first pose of each of its drones from its new worker, seconds (the
    /// longest).
    pub first_pose_s: Option<f64>,
}

/// A drone given to a worker.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DroneMove {
    /// When, seconds since the dispatcher started.
    pub at_s: f64,
    /// The drone.
    pub drone: String,
    /// The worker it had (none at the start, or when it had none).
    pub from: Option<String>,
    /// The worker it went to.
    pub to: String,
}

/// The dispatcher's figures now.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DispatchStatus {
    /// Live workers, by name.
    pub workers: BTreeMap<String, WorkerView>,
    /// Workers lost, in order.
    pub losses: Vec<WorkerLoss>,
    /// Drone → the worker relocalizing it.
    pub assignment: Assignment,
    /// Drone → the worker standing by for it.
    pub standby: Assignment,
    /// Changes to the assignment so far.
    pub epoch: u64,
    /// Every drone given to a worker, in order.
    pub moves: Vec<DroneMove>,
    /// Per drone, the longest time between two poses since its first, seconds.
    pub longest_gap_s: BTreeMap<String, f64>,
    /// Access units relayed.
    pub units: u64,
    /// Bytes relayed.
    pub bytes: u64,
    /// Poses refused: not finite, older than one already delivered, or from a picture that
    /// arrived over a second before.
    pub stale_poses: u64,
}

impl DispatchStatus {
    /// One line per worker and per loss, for a run's end table.
    pub fn lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (name, w) in &self.workers {
            out.push(format!(
                "worker {name}: {} threads, drones {}, {:.1} pictures/s, {:.0} % busy, pose age p50 {:.0} ms, {} poses{}",
                w.status.threads,
                if w.drones.is_empty() { "-".into() } else { w.drones.join(",") },
                w.status.pictures_per_s,
                100.0 * w.status.busy,
                w.pose_age_ms_p50,
                w.poses,
                if w.same_map { "" } else { " (another map: given nothing)" }
            ));
        }
        for m in self.moves.iter().filter(|m| m.from.is_some()) {
            out.push(format!(
                "{:.1} s: {} moved from {} to {}",
                m.at_s,
                m.drone,
                m.from.as_deref().unwrap_or("-"),
                m.to
            ));
        }
        for l in &self.losses {
            out.push(format!(
                "worker {} lost at {:.1} s with {}: reassigned after {}, first pose from the new worker after {}",
                l.name,
                l.at_s,
                l.drones.join(","),
                l.reassigned_s.map_or("-".into(), |s| format!("{s:.2} s")),
                l.first_pose_s.map_or("none".into(), |s| format!("{s:.2} s"))
            ));
        }
        let worst = self.longest_gap_s.iter().max_by(|a, b| a.1.total_cmp(b.1));
        if let Some((d, g)) = worst {
            out.push(format!("longest without a pose: {d}, {g:.2} s"));
        }
        out
    }
}

/// How long a worker that was over [`crate::assign::BUSY`] is given no drones to even the
/// load.
const STRAINED_FOR: Duration = Duration::from_secs(60);

/// A running dispatcher; dropping it stops it.
pub struct Dispatcher {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    status: Arc<Mutex<DispatchStatus>>,
    /// Per drone: pictures relayed (`frames`), poses received (`localized`) and their inliers.
    pub stats: Vec<(String, Arc<PoseStats>)>,
}

impl Drop for Dispatcher {
    fn drop(&mut self) {
        self.stop.store(true, Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One drone's relay and its pose source.
struct Relayed {
    id: String,
    units: broadcast::Receiver<ArrivedUnit>,
    pose: watch::Sender<Option<PoseSample>>,
    stats: Arc<PoseStats>,
}

impl Dispatcher {
    /// Relays each of `drones` (id, a [`video::receiver::Decoding::Relay`] receiver, its pose
    /// source's sender) and starts dispatching.
    pub fn start(
        drones: Vec<(String, Arc<Receiver>, watch::Sender<Option<PoseSample>>)>,
        options: DispatchOptions,
    ) -> Result<Dispatcher, WorkerError> {
        for (id, _, _) in &drones {
            if !ros::valid_namespace(id) {
                return Err(WorkerError::Name(id.clone()));
            }
        }
        let relayed: Vec<Relayed> = drones
            .into_iter()
            .map(|(id, rx, pose)| Relayed {
                id,
                units: rx.units(),
                pose,
                stats: Arc::new(PoseStats::default()),
            })
            .collect();
        let stats = relayed
            .iter()
            .map(|r| (r.id.clone(), r.stats.clone()))
            .collect();
        let stop = Arc::new(AtomicBool::new(false));
        let status = Arc::new(Mutex::new(DispatchStatus::default()));
        let (flag, out) = (stop.clone(), status.clone());
        let (started_tx, started_rx) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("dispatch".into())
            .spawn(move || {
                let setup = || -> Result<_, WorkerError> {
                    let mut node = crate::join(&options.dds, "airswarm_dispatch")?;
                    // Status events need the spinner made first.
                    let spinner = node.spinner().map_err(dds)?;
                    let links = Links::new(&mut node, &relayed)?;
                    Ok((node, spinner, links))
                };
                match setup() {
                    Ok((node, spinner, links)) => {
                        let _ = started_tx.send(Ok(()));
                        // The node must live as long as its entities.
                        let _node = node;
                        dispatch(spinner, links, relayed, &options, &flag, &out);
                    }
                    Err(e) => {
                        let _ = started_tx.send(Err(e));
                    }
                }
            })
            .map_err(dds)?;
        match started_rx.recv() {
            Ok(Ok(())) => Ok(Dispatcher {
                stop,
                thread: Some(thread),
                status,
                stats,
            }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(WorkerError::Dds("the dispatcher's thread ended".into())),
        }
    }

    /// A handle that reads the figures, for as long as anyone keeps it.
    pub fn figures(&self) -> impl Fn() -> DispatchStatus + Send + Sync + 'static {
        let status = self.status.clone();
        move || status.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// The figures now.
    pub fn status(&self) -> DispatchStatus {
        self.status.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

/// The dispatcher's DDS entities.
struct Links {
    video: Vec<ros2_client::Publisher<msg::CompressedVideo>>,
    poses: Vec<ros2_client::Subscription<msg::PoseWithCovarianceStamped>>,
    map: ros2_client::Publisher<msg::UInt8MultiArray>,
    assignment: ros2_client::Publisher<msg::DiagnosticArray>,
    diagnostics: ros2_client::Subscription<msg::DiagnosticArray>,
    /// The station's own view of its workers, on `/diagnostics` too.
    report: ros2_client::Publisher<msg::DiagnosticArray>,
    events: async_channel::Receiver<ros2_client::NodeEvent>,
}

impl Links {
    fn new(node: &mut ros2_client::Node, relayed: &[Relayed]) -> Result<Links, WorkerError> {
        let video_qos = ros::latched(wire::VIDEO_HISTORY);
        let mut video = Vec::new();
        let mut poses = Vec::new();
        for r in relayed {
            let t = topic::<msg::CompressedVideo>(node, &wire::video_topic(&r.id), &video_qos)?;
            video.push(node.create_publisher(&t, None).map_err(dds)?);
            let t = topic::<msg::PoseWithCovarianceStamped>(
                node,
                &wire::pose_topic(&r.id),
                &ros::reliable(5),
            )?;
            poses.push(
                node.create_subscription(&t, Some(ros::reliable(5)))
                    .map_err(dds)?,
            );
        }
        let latched = ros::latched(1);
        let t = topic::<msg::UInt8MultiArray>(node, wire::MAP, &latched)?;
        let map = node.create_publisher(&t, None).map_err(dds)?;
        let t = topic::<msg::DiagnosticArray>(node, wire::ASSIGNMENT, &latched)?;
        let assignment = node.create_publisher(&t, None).map_err(dds)?;
        let t = topic::<msg::DiagnosticArray>(node, wire::DIAGNOSTICS, &ros::reliable(10))?;
        let diagnostics = node
            .create_subscription(&t, Some(ros::reliable(10)))
            .map_err(dds)?;
        let report = node.create_publisher(&t, None).map_err(dds)?;
        Ok(Links {
            video,
            poses,
            map,
            assignment,
            diagnostics,
            report,
            events: node.status_receiver(),
        })
    }
}

/// A live worker: its last report, its participant, and its poses' ages.
struct Known {
    status: WorkerStatus,
    /// Until when it counts as strained (it was over [`crate::assign::BUSY`]).
    strained_until: Option<Instant>,
    /// The writer of its reports (its participant is the GUID's prefix).
    writer: GUID,
    poses: u64,
    ages_ms: VecDeque<f64>,
}

fn lock(m: &Mutex<DispatchStatus>) -> std::sync::MutexGuard<'_, DispatchStatus> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn dispatch(
    spinner: ros2_client::Spinner,
    links: Links,
    relayed: Vec<Relayed>,
    options: &DispatchOptions,
    stop: &AtomicBool,
    out: &Mutex<DispatchStatus>,
) {
    smol::block_on(async {
        let _spin = smol::spawn(async move {
            let _ = spinner.spin().await;
        });
        let _ = links.map.publish(wire::map_message(&options.map));
        let mut d = Dispatch::new(links, relayed, options, out);
        let mut last_figures = Instant::now();
        let mut last_report = Instant::now();
        while !stop.load(Relaxed) {
            // Not `||`: every source is drained on every round.
            let busy = d.relay_units() | d.hear_workers() | d.take_poses();
            d.note_losses();
            d.reassign();
            if last_figures.elapsed() >= Duration::from_millis(100) {
                last_figures = Instant::now();
                d.figures();
            }
            if last_report.elapsed() >= Duration::from_secs(1) {
                last_report = Instant::now();
                let _ = d.links.report.publish(wire::station_report(&lock(out)));
            }
            if !busy {
                smol::Timer::after(Duration::from_millis(2)).await;
            }
        }
        d.figures();
    });
}

/// The dispatcher's state between rounds of its loop.
struct Dispatch<'a> {
    links: Links,
    relayed: Vec<Relayed>,
    options: &'a DispatchOptions,
    out: &'a Mutex<DispatchStatus>,
    started: Instant,
    map_md5: String,
    ids: Vec<String>,
    workers: BTreeMap<String, Known>,
    current: Plan,
    epoch: u64,
    first_heard: Option<Instant>,
    last_change: Instant,
    /// A worker came or went since the plan was last made.
    changed: bool,
    /// Per drone: the newest pose stamp delivered and when it arrived.
    newest: HashMap<String, (f64, Instant)>,
    /// Losses (index into the figures) whose drones have not had a pose from their new worker.
    pending_loss: Vec<(usize, Vec<String>)>,
    last_publish: Instant,
}

impl<'a> Dispatch<'a> {
    fn new(
        links: Links,
        relayed: Vec<Relayed>,
        options: &'a DispatchOptions,
        out: &'a Mutex<DispatchStatus>,
    ) -> Dispatch<'a> {
        Dispatch {
            map_md5: wire::map_md5(&options.map),
            ids: relayed.iter().map(|r| r.id.clone()).collect(),
            links,
            relayed,
            options,
            out,
            started: Instant::now(),
            workers: BTreeMap::new(),
            current: Plan::default(),
            epoch: 0,
            first_heard: None,
            last_change: Instant::now(),
            changed: false,
            newest: HashMap::new(),
            pending_loss: Vec::new(),
            last_publish: Instant::now(),
        }
    }

    fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Every access unit received since the last round, out on its drone's video topic.
    fn relay_units(&mut self) -> bool {
        let mut any = false;
        for (k, r) in self.relayed.iter_mut().enumerate() {
            loop {
                let u = match r.units.try_recv() {
                    Ok(u) => u,
                    Err(broadcast::error::TryRecvError::Lagged(_)) => continue,
                    Err(_) => break,
                };
                any = true;
                let captured = u
                    .arrival
                    .checked_sub(self.options.latency)
                    .unwrap_or(u.arrival);
                let m = wire::video_message(&r.id, &u.unit.bytes, Time::of_instant(captured));
                if self.links.video[k].publish(m).is_ok() {
                    r.stats.frames.fetch_add(1, Relaxed);
                    let mut s = lock(self.out);
                    s.units += 1;
                    s.bytes += u.unit.bytes.len() as u64;
                }
            }
        }
        any
    }

    /// The workers' reports on `/diagnostics`: a new worker, or a known one's figures.
    fn hear_workers(&mut self) -> bool {
        let mut any = false;
        while let Ok(Some((m, info))) = self.links.diagnostics.take() {
            any = true;
            let writer = info.writer_guid();
            for st in m.status.iter().filter_map(WorkerStatus::from_status) {
                match self.workers.get_mut(&st.name) {
                    Some(k) => {
                        if st.busy > crate::assign::BUSY {
                            k.strained_until = Some(Instant::now() + STRAINED_FOR);
                        }
                        (k.status, k.writer) = (st, writer);
                    }
                    None => {
                        self.first_heard.get_or_insert_with(Instant::now);
                        self.changed |= st.map_md5 == self.map_md5;
                        let known = Known {
                            strained_until: None,
                            status: st.clone(),
                            writer,
                            poses: 0,
                            ages_ms: VecDeque::new(),
                        };
                        self.workers.insert(st.name, known);
                    }
                }
            }
        }
        any
    }

    /// Workers whose participant DDS reports lost: gone, their drones to be given again.
    fn note_losses(&mut self) {
        while let Ok(ev) = self.links.events.try_recv() {
            use ros2_client::rustdds::dds::statusevents::DomainParticipantStatusEvent as E;
            let ros2_client::NodeEvent::DDS(E::ParticipantLost { id, .. }) = ev else {
                continue;
            };
            let gone: Vec<String> = self
                .workers
                .iter()
                .filter(|(_, k)| k.writer.prefix == id)
                .map(|(n, _)| n.clone())
                .collect();
            for name in gone {
                self.workers.remove(&name);
                let drones: Vec<String> = self
                    .current
                    .primary
                    .iter()
                    .filter(|(_, w)| **w == name)
                    .map(|(d, _)| d.clone())
                    .collect();
                let at_s = self.now_s();
                let mut s = lock(self.out);
                s.losses.push(WorkerLoss {
                    name,
                    at_s,
                    drones: drones.clone(),
                    reassigned_s: None,
                    first_pose_s: None,
                });
                self.pending_loss.push((s.losses.len() - 1, drones));
                self.changed = true;
            }
        }
    }

    /// A new plan when a worker came or went, or (now and then) to even the load; published
    /// when it changed, and again every 5 s.
    fn reassign(&mut self) {
        let settled = self
            .first_heard
            .is_some_and(|t| t.elapsed() >= self.options.settle);
        let rebalance = self.last_change.elapsed() >= self.options.rebalance_every;
        if settled && (self.changed || rebalance) {
            let loads: Vec<WorkerLoad> = self
                .workers
                .values()
                .filter(|k| k.status.map_md5 == self.map_md5)
                .map(|k| WorkerLoad {
                    name: k.status.name.clone(),
                    threads: k.status.threads,
                    busy: k.status.busy,
                    strained: k.strained_until.is_some_and(|t| Instant::now() < t),
                })
                .collect();
            let next = plan(&self.ids, &loads, &self.current, rebalance && !self.changed);
            if next != self.current || self.changed {
                if next != self.current {
                    self.epoch += 1;
                }
                self.last_change = Instant::now();
                let at_s = self.now_s();
                let moves: Vec<DroneMove> = next
                    .primary
                    .iter()
                    .filter(|(d, w)| self.current.primary.get(*d) != Some(*w))
                    .map(|(d, w)| DroneMove {
                        at_s,
                        drone: d.clone(),
                        from: self.current.primary.get(d).cloned(),
                        to: w.clone(),
                    })
                    .collect();
                self.current = next;
                self.publish_plan();
                let mut s = lock(self.out);
                s.moves.extend(moves);
                for (k, _) in &self.pending_loss {
                    let l = &mut s.losses[*k];
                    l.reassigned_s.get_or_insert(at_s - l.at_s);
                }
            } else if rebalance {
                self.last_change = Instant::now();
            }
            self.changed = false;
        }
        // Republished now and then: a late worker gets it from the latched topic anyway.
        if settled && self.last_publish.elapsed() > Duration::from_secs(5) {
            self.publish_plan();
        }
    }

    fn publish_plan(&mut self) {
        let m = wire::assignment_message(&self.current, self.epoch);
        let _ = self.links.assignment.publish(m);
        self.last_publish = Instant::now();
    }

    /// The workers' poses, handed to the drones' sources unless stale.
    fn take_poses(&mut self) -> bool {
        let mut any = false;
        for k in 0..self.relayed.len() {
            while let Ok(Some((m, _))) = self.links.poses[k].take() {
                any = true;
                self.pose_in(k, &m);
            }
        }
        any
    }

    fn pose_in(&mut self, k: usize, m: &msg::PoseWithCovarianceStamped) {
        let r = &self.relayed[k];
        let now = Instant::now();
        let stamp = m.header.stamp.unix_s();
        let measured = m.header.stamp.instant();
        // Older than one delivered, or from a picture that arrived over a second ago (a
        // worker's first solve of an old picture): of no use to a controller.
        let recent =
            now.saturating_duration_since(measured + self.options.latency) < Duration::from_secs(1);
        let fresh = recent && self.newest.get(&r.id).is_none_or(|(s, _)| stamp > *s);
        let Some(pose) = wire::pose_of(m).filter(|_| fresh) else {
            lock(self.out).stale_poses += 1;
            return;
        };
        let _ = r.pose.send(Some(PoseSample { pose, measured }));
        r.stats.localized.fetch_add(1, Relaxed);
        r.stats
            .inliers
            .fetch_add(wire::inliers_of(m) as u64, Relaxed);
        let at_s = self.now_s();
        let mut s = lock(self.out);
        if let Some((_, last)) = self.newest.get(&r.id) {
            let gap = now.duration_since(*last).as_secs_f64();
            let g = s.longest_gap_s.entry(r.id.clone()).or_insert(0.0);
            *g = g.max(gap);
        }
        self.newest.insert(r.id.clone(), (stamp, now));
        let worker = self.current.primary.get(&r.id);
        if let Some(w) = worker.and_then(|w| self.workers.get_mut(w)) {
            w.poses += 1;
            let age_ms = now.saturating_duration_since(measured).as_secs_f64() * 1000.0;
            w.ages_ms.push_back(age_ms);
            while w.ages_ms.len() > 200 {
                w.ages_ms.pop_front();
            }
        }
        // A lost worker's drones: the first pose from the new one.
        for (i, drones) in &mut self.pending_loss {
            if drones.contains(&r.id) {
                drones.retain(|d| *d != r.id);
                let l = &mut s.losses[*i];
                let t = at_s - l.at_s;
                l.first_pose_s = Some(l.first_pose_s.map_or(t, |f| f.max(t)));
            }
        }
        self.pending_loss.retain(|(_, d)| !d.is_empty());
    }

    /// The figures others read ([`Dispatcher::status`]).
    fn figures(&self) {
        let mut s = lock(self.out);
        s.assignment = self.current.primary.clone();
        s.standby = self.current.standby.clone();
        s.epoch = self.epoch;
        s.workers = self
            .workers
            .values()
            .map(|k| {
                let name = k.status.name.clone();
                let view = WorkerView {
                    status: k.status.clone(),
                    drones: self
                        .current
                        .primary
                        .iter()
                        .filter(|(_, w)| **w == name)
                        .map(|(d, _)| d.clone())
                        .collect(),
                    poses: k.poses,
                    pose_age_ms_p50: median(&k.ages_ms.iter().copied().collect::<Vec<_>>()),
                    same_map: k.status.map_md5 == self.map_md5,
                };
                (name, view)
            })
            .collect();
    }
}
