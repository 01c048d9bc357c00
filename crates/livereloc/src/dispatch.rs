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
use ros::msg;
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
    /// From then to the new assignment going out, seconds.
    pub reassigned_s: f64,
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
                "worker {} lost at {:.1} s with {}: reassigned in {:.2} s, first pose from the new worker after {}",
                l.name,
                l.at_s,
                l.drones.join(","),
                l.reassigned_s,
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
        let video_qos = wire::qos(wire::VIDEO_HISTORY, true);
        let mut video = Vec::new();
        let mut poses = Vec::new();
        for r in relayed {
            let t = topic::<msg::CompressedVideo>(node, &wire::video_topic(&r.id), &video_qos)?;
            video.push(node.create_publisher(&t, None).map_err(dds)?);
            let t = topic::<msg::PoseWithCovarianceStamped>(
                node,
                &wire::pose_topic(&r.id),
                &wire::qos(5, false),
            )?;
            poses.push(
                node.create_subscription(&t, Some(wire::qos(5, false)))
                    .map_err(dds)?,
            );
        }
        let latched = wire::qos(1, true);
        let t = topic::<msg::UInt8MultiArray>(node, wire::MAP, &latched)?;
        let map = node.create_publisher(&t, None).map_err(dds)?;
        let t = topic::<msg::DiagnosticArray>(node, wire::ASSIGNMENT, &latched)?;
        let assignment = node.create_publisher(&t, None).map_err(dds)?;
        let t = topic::<msg::DiagnosticArray>(node, wire::DIAGNOSTICS, &wire::qos(10, false))?;
        let diagnostics = node
            .create_subscription(&t, Some(wire::qos(10, false)))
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
    mut relayed: Vec<Relayed>,
    options: &DispatchOptions,
    stop: &AtomicBool,
    out: &Mutex<DispatchStatus>,
) {
    let started = Instant::now();
    let map_md5 = wire::map_md5(&options.map);
    let ids: Vec<String> = relayed.iter().map(|r| r.id.clone()).collect();
    smol::block_on(async {
        let _spin = smol::spawn(async move {
            let _ = spinner.spin().await;
        });
        let _ = links.map.publish(wire::map_message(&options.map));
        let mut workers: BTreeMap<String, Known> = BTreeMap::new();
        let mut current = Plan::default();
        let mut epoch = 0u64;
        let mut first_heard: Option<Instant> = None;
        let mut last_change = Instant::now();
        let mut changed = false;
        // Per drone: the newest pose stamp delivered and when the last pose arrived.
        let mut newest: HashMap<String, (f64, Instant)> = HashMap::new();
        let mut pending_loss: Vec<(usize, Vec<String>)> = Vec::new();
        let mut last_publish = Instant::now();
        let mut last_report = Instant::now();
        while !stop.load(Relaxed) {
            let mut busy = false;
            // Units out.
            for (k, r) in relayed.iter_mut().enumerate() {
                loop {
                    match r.units.try_recv() {
                        Ok(u) => {
                            busy = true;
                            let captured =
                                u.arrival.checked_sub(options.latency).unwrap_or(u.arrival);
                            let m =
                                wire::video_message(&r.id, &u.unit.bytes, wire::unix_of(captured));
                            if links.video[k].publish(m).is_ok() {
                                r.stats.frames.fetch_add(1, Relaxed);
                                let mut s = lock(out);
                                s.units += 1;
                                s.bytes += u.unit.bytes.len() as u64;
                            }
                        }
                        Err(broadcast::error::TryRecvError::Lagged(_)) => continue,
                        Err(_) => break,
                    }
                }
            }
            // Workers' reports.
            while let Ok(Some((m, info))) = links.diagnostics.take() {
                busy = true;
                for st in m.status.iter().filter_map(WorkerStatus::from_status) {
                    let writer = info.writer_guid();
                    let name = st.name.clone();
                    match workers.get_mut(&name) {
                        Some(k) => {
                            if st.busy > crate::assign::BUSY {
                                k.strained_until = Some(Instant::now() + STRAINED_FOR);
                            }
                            k.status = st;
                            k.writer = writer;
                        }
                        None => {
                            first_heard.get_or_insert_with(Instant::now);
                            changed |= st.map_md5 == map_md5;
                            workers.insert(
                                name,
                                Known {
                                    strained_until: None,
                                    status: st,
                                    writer,
                                    poses: 0,
                                    ages_ms: VecDeque::new(),
                                },
                            );
                        }
                    }
                }
            }
            // Lost participants.
            while let Ok(ev) = links.events.try_recv() {
                use ros2_client::rustdds::dds::statusevents::DomainParticipantStatusEvent as E;
                if let ros2_client::NodeEvent::DDS(E::ParticipantLost { id, .. }) = ev {
                    let gone: Vec<String> = workers
                        .iter()
                        .filter(|(_, k)| k.writer.prefix == id)
                        .map(|(n, _)| n.clone())
                        .collect();
                    for name in gone {
                        workers.remove(&name);
                        let drones: Vec<String> = current
                            .primary
                            .iter()
                            .filter(|(_, w)| **w == name)
                            .map(|(d, _)| d.clone())
                            .collect();
                        let mut s = lock(out);
                        s.losses.push(WorkerLoss {
                            name,
                            at_s: started.elapsed().as_secs_f64(),
                            drones: drones.clone(),
                            reassigned_s: 0.0,
                            first_pose_s: None,
                        });
                        pending_loss.push((s.losses.len() - 1, drones));
                        changed = true;
                    }
                }
            }
            // The assignment.
            let settled = first_heard.is_some_and(|t| t.elapsed() >= options.settle);
            let rebalance = last_change.elapsed() >= options.rebalance_every;
            if settled && (changed || rebalance) {
                let loads: Vec<WorkerLoad> = workers
                    .values()
                    .filter(|k| k.status.map_md5 == map_md5)
                    .map(|k| WorkerLoad {
                        name: k.status.name.clone(),
                        threads: k.status.threads,
                        busy: k.status.busy,
                        strained: k.strained_until.is_some_and(|t| Instant::now() < t),
                    })
                    .collect();
                let next = plan(&ids, &loads, &current, rebalance && !changed);
                if next != current || changed {
                    if next != current {
                        epoch += 1;
                        last_change = Instant::now();
                    }
                    let at_s = started.elapsed().as_secs_f64();
                    let moves: Vec<DroneMove> = next
                        .primary
                        .iter()
                        .filter(|(d, w)| current.primary.get(*d) != Some(*w))
                        .map(|(d, w)| DroneMove {
                            at_s,
                            drone: d.clone(),
                            from: current.primary.get(d).cloned(),
                            to: w.clone(),
                        })
                        .collect();
                    current = next;
                    let _ = links
                        .assignment
                        .publish(wire::assignment_message(&current, epoch));
                    last_publish = Instant::now();
                    let mut s = lock(out);
                    s.moves.extend(moves);
                    for (k, _) in &pending_loss {
                        let at = s.losses[*k].at_s;
                        s.losses[*k].reassigned_s = started.elapsed().as_secs_f64() - at;
                    }
                } else if rebalance {
                    last_change = Instant::now();
                }
                changed = false;
            }
            // Republished now and then: a late worker gets it from the latched topic anyway.
            if last_publish.elapsed() > Duration::from_secs(5) && settled {
                let _ = links
                    .assignment
                    .publish(wire::assignment_message(&current, epoch));
                last_publish = Instant::now();
            }
            // Poses in.
            for (k, r) in relayed.iter().enumerate() {
                while let Ok(Some((m, _))) = links.poses[k].take() {
                    busy = true;
                    let now = Instant::now();
                    let stamp = m.header.stamp.unix_s();
                    let measured = wire::instant_of(m.header.stamp);
                    // Older than one delivered, or from a picture that arrived over a second
                    // ago (a worker's first solve of an old picture): of no use to a controller.
                    let recent = now.saturating_duration_since(measured + options.latency)
                        < Duration::from_secs(1);
                    let fresh = recent && newest.get(&r.id).is_none_or(|(s, _)| stamp > *s);
                    let Some(pose) = wire::pose_of(&m).filter(|_| fresh) else {
                        lock(out).stale_poses += 1;
                        continue;
                    };
                    let _ = r.pose.send(Some(PoseSample { pose, measured }));
                    r.stats.localized.fetch_add(1, Relaxed);
                    r.stats
                        .inliers
                        .fetch_add(wire::inliers_of(&m) as u64, Relaxed);
                    let mut s = lock(out);
                    if let Some((_, last)) = newest.get(&r.id) {
                        let gap = now.duration_since(*last).as_secs_f64();
                        let g = s.longest_gap_s.entry(r.id.clone()).or_insert(0.0);
                        *g = g.max(gap);
                    }
                    newest.insert(r.id.clone(), (stamp, now));
                    if let Some(w) = current.primary.get(&r.id).and_then(|w| workers.get_mut(w)) {
                        w.poses += 1;
                        w.ages_ms.push_back(
                            now.saturating_duration_since(measured).as_secs_f64() * 1000.0,
                        );
                        while w.ages_ms.len() > 200 {
                            w.ages_ms.pop_front();
                        }
                    }
                    // A lost worker's drones: the first pose from the new one.
                    let at = started.elapsed().as_secs_f64();
                    for (i, drones) in &mut pending_loss {
                        if drones.contains(&r.id) {
                            drones.retain(|d| *d != r.id);
                            let l = &mut s.losses[*i];
                            let t = at - l.at_s;
                            l.first_pose_s = Some(l.first_pose_s.map_or(t, |f| f.max(t)));
                        }
                    }
                    pending_loss.retain(|(_, d)| !d.is_empty());
                }
            }
            {
                let mut s = lock(out);
                s.assignment = current.primary.clone();
                s.standby = current.standby.clone();
                s.epoch = epoch;
                s.workers = workers
                    .values()
                    .map(|k| {
                        let name = k.status.name.clone();
                        let view = WorkerView {
                            status: k.status.clone(),
                            drones: current
                                .primary
                                .iter()
                                .filter(|(_, w)| **w == name)
                                .map(|(d, _)| d.clone())
                                .collect(),
                            poses: k.poses,
                            pose_age_ms_p50: median(&k.ages_ms.iter().copied().collect::<Vec<_>>()),
                            same_map: k.status.map_md5 == map_md5,
                        };
                        (name, view)
                    })
                    .collect();
            }
            if last_report.elapsed() >= Duration::from_secs(1) {
                last_report = Instant::now();
                let _ = links.report.publish(wire::station_report(&lock(out)));
            }
            if !busy {
                smol::Timer::after(Duration::from_millis(2)).await;
            }
        }
    });
}
