//! A relocalization worker (`airswarm worker`): a process on any host that joins the domain,
//! says on `/diagnostics` what it can do (threads, the map it holds) and how it is doing,
//! takes the drones the station's assignment gives it, decodes each one's relayed H.264 and
//! relocalizes its newest picture against the map, and publishes each pose stamped with the
//! picture's capture as the station stamped it. For the drones it stands by for it only keeps
//! the units since the last keyframe, and decodes them the moment it is given the drone.
//!
//! Everything DDS lives on the calling thread (ros2-client's entities are not `Send`); the
//! decoding has a thread per drone and the solving at most `threads` blocking threads of the
//! worker's own runtime.

use crate::wire::{self, WorkerStatus};
use crate::{dds, median, topic, DdsSetup, Fix, LiveReloc, WorkerError};
use control::PoseStats;
use ros::msg::{self, Time};
use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use video::receiver::{Receiver, UnitFeed};

/// How a worker runs.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// Its name on the domain (unique among the workers).
    pub name: String,
    /// Pictures it solves at once.
    pub threads: usize,
    /// The map file; `None`: the one the station publishes on `/airswarm/map`.
    pub map: Option<PathBuf>,
    /// The drones' calibration; `None`: the Tello's, scaled to each stream.
    pub camera: Option<camera::Camera>,
    /// How pictures become poses.
    pub estimator: reloc::Estimator,
    /// The domain.
    pub dds: DdsSetup,
}

/// What a worker did for one drone.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DroneServed {
    /// The drone.
    pub drone: String,
    /// Times it was given this drone.
    pub taken: u64,
    /// Access units received.
    pub units: u64,
    /// Units skipped waiting for a keyframe after taking the drone.
    pub before_keyframe: u64,
    /// Poses published.
    pub poses: u64,
}

/// What a worker did, when it stops.
#[derive(Debug, Clone, Default)]
pub struct WorkerReport {
    /// Per drone it ever served.
    pub served: Vec<DroneServed>,
    /// Pictures it tried and the share localized.
    pub pictures: u64,
    /// Median time from a unit's arrival to its pose going out, ms.
    pub solve_ms_p50: f64,
    /// Time spent solving, summed over the pictures tried, s.
    pub solve_s: f64,
}

/// A drone's decoder and relocalizer.
struct Pipeline {
    feed: UnitFeed,
    // Decodes while it lives.
    _receiver: Receiver,
    stats: Arc<PoseStats>,
}

/// Units a standby keeps: a group of pictures from its keyframe (the simulator's and the
/// Tello's are a second long).
const STANDBY_UNITS: usize = 120;

impl WorkerReport {
    /// One line per drone served, and one for the whole.
    pub fn lines(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .served
            .iter()
            .map(|d| {
                format!(
                    "{}: taken {} times, {} units ({} before a keyframe), {} poses",
                    d.drone, d.taken, d.units, d.before_keyframe, d.poses
                )
            })
            .collect();
        out.push(format!(
            "{} pictures solved, {:.1} ms median from a unit's arrival to its pose",
            self.pictures, self.solve_ms_p50
        ));
        out
    }
}

/// A worker's name when none is given: the host's name and the process id, unique on a lab's
/// network.
pub fn default_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "worker".into());
    format!("{host}-{}", std::process::id())
}

/// One drone being served or stood by for.
struct Served {
    video: ros2_client::Subscription<msg::CompressedVideo>,
    poses: ros2_client::Publisher<msg::PoseWithCovarianceStamped>,
    /// While it is this worker's: the decoder and relocalizer.
    pipeline: Option<Pipeline>,
    /// Units since the last keyframe (none before one), with their capture stamps: kept while
    /// standing by, and while a pipeline waits for its first keyframe.
    kept: Vec<(video::annexb::AccessUnit, Time)>,
    /// The pipeline has had a keyframe.
    keyed: bool,
    /// When each recent unit arrived here, and its capture stamp from the station.
    stamps: VecDeque<(Instant, Time)>,
    /// When it was taken, and the first unit and pose after that (s).
    taken: Instant,
    first_unit_s: Option<f64>,
    first_pose_s: Option<f64>,
}

/// A worker's node name: ROS 2 allows letters, digits and underscores.
fn node_name(name: &str) -> String {
    let clean: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("airswarm_worker_{clean}")
}

/// Runs the worker until `stop` is set; progress through `say`.
pub fn run(
    options: &WorkerOptions,
    stop: Arc<AtomicBool>,
    say: &mut dyn FnMut(String),
) -> Result<WorkerReport, WorkerError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .max_blocking_threads(options.threads.max(1))
        .enable_all()
        .build()
        .map_err(|source| WorkerError::Read {
            path: "the worker's runtime".into(),
            source,
        })?;
    let mut node = crate::join(&options.dds, &node_name(&options.name))?;
    let spinner = node.spinner().map_err(dds)?;
    smol::block_on(async {
        let _spin = smol::spawn(async move {
            let _ = spinner.spin().await;
        });
        let (bytes, md5) = match &options.map {
            Some(p) => {
                let b = std::fs::read(p).map_err(|source| WorkerError::Read {
                    path: p.display().to_string(),
                    source,
                })?;
                let md5 = wire::map_md5(&b);
                (b, md5)
            }
            None => {
                say("waiting for the map on /airswarm/map".into());
                match receive_map(&mut node, &stop).await? {
                    Some(got) => got,
                    None => return Ok(WorkerReport::default()),
                }
            }
        };
        let map = map::file::from_bytes(&bytes)?;
        say(format!(
            "{}: map {md5} ({} keyframes, {} landmarks), {} threads",
            options.name,
            map.keyframes.len(),
            map.landmarks.len(),
            options.threads
        ));
        let live = LiveReloc::from_map(map, options.camera.clone(), options.estimator);
        serve(&mut node, options, &live, &md5, &runtime, &stop, say).await
    })
}

/// The station's map, once it arrives whole; `None` if stopped first.
async fn receive_map(
    node: &mut ros2_client::Node,
    stop: &AtomicBool,
) -> Result<Option<(Vec<u8>, String)>, WorkerError> {
    let t = topic::<msg::UInt8MultiArray>(node, wire::MAP, &ros::latched(1))?;
    let sub = node
        .create_subscription::<msg::UInt8MultiArray>(&t, Some(ros::latched(1)))
        .map_err(dds)?;
    while !stop.load(Relaxed) {
        if let Ok(Some((m, _))) = sub.take() {
            let (b, md5) = wire::map_of(&m).map_err(WorkerError::MapMessage)?;
            return Ok(Some((b.to_vec(), md5)));
        }
        smol::Timer::after(Duration::from_millis(20)).await;
    }
    Ok(None)
}

async fn serve(
    node: &mut ros2_client::Node,
    options: &WorkerOptions,
    live: &LiveReloc,
    md5: &str,
    runtime: &tokio::runtime::Runtime,
    stop: &AtomicBool,
    say: &mut dyn FnMut(String),
) -> Result<WorkerReport, WorkerError> {
    let t = topic::<msg::DiagnosticArray>(node, wire::DIAGNOSTICS, &ros::reliable(10))?;
    let diagnostics = node
        .create_publisher::<msg::DiagnosticArray>(&t, None)
        .map_err(dds)?;
    let t = topic::<msg::DiagnosticArray>(node, wire::ASSIGNMENT, &ros::latched(1))?;
    let assignment = node
        .create_subscription::<msg::DiagnosticArray>(&t, Some(ros::latched(1)))
        .map_err(dds)?;
    let (fixes_tx, fixes) = mpsc::channel::<(String, Fix)>();
    let mut w = Serving {
        options,
        live,
        runtime,
        fixes_tx,
        served: BTreeMap::new(),
        totals: BTreeMap::new(),
        solve_ms: VecDeque::new(),
        all_solve_ms: Vec::new(),
        counts: VecDeque::new(),
        done: (0, 0),
    };
    let mut last_status: Option<Instant> = None;
    let mut last_said = Instant::now();
    while !stop.load(Relaxed) {
        let mut busy = false;
        while let Ok(Some((m, _))) = assignment.take() {
            busy = true;
            w.assigned(node, &m, say)?;
        }
        busy |= w.take_units();
        while let Ok((d, fix)) = fixes.try_recv() {
            busy = true;
            w.pose_out(&d, fix, say);
        }
        if last_status.is_none_or(|t| t.elapsed() >= Duration::from_millis(500)) {
            last_status = Some(Instant::now());
            let status = w.status(md5).to_status();
            if last_said.elapsed() >= Duration::from_secs(5) {
                last_said = Instant::now();
                say(format!("{}: {}", options.name, status.message));
            }
            let _ = diagnostics.publish(msg::DiagnosticArray {
                header: msg::Header {
                    stamp: Time::now(),
                    frame_id: String::new(),
                },
                status: vec![status],
            });
        }
        if !busy {
            smol::Timer::after(Duration::from_millis(2)).await;
        }
    }
    Ok(w.report())
}

/// A serving worker's state between rounds of its loop.
struct Serving<'a> {
    options: &'a WorkerOptions,
    live: &'a LiveReloc,
    runtime: &'a tokio::runtime::Runtime,
    fixes_tx: mpsc::Sender<(String, Fix)>,
    served: BTreeMap<String, Served>,
    totals: BTreeMap<String, DroneServed>,
    /// (when the pose went out, ms from its unit's arrival), over the last two seconds.
    solve_ms: VecDeque<(Instant, f64)>,
    all_solve_ms: Vec<f64>,
    /// (when, pictures tried, µs solving) since the start, over the last two seconds.
    counts: VecDeque<(Instant, u64, u64)>,
    /// Pictures tried and solving time (µs) of pipelines since closed.
    done: (u64, u64),
}

impl Serving<'_> {
    /// Follows an assignment: drones released, subscribed to, taken (decoding from what a
    /// standby kept) or stood by for.
    fn assigned(
        &mut self,
        node: &mut ros2_client::Node,
        m: &msg::DiagnosticArray,
        say: &mut dyn FnMut(String),
    ) -> Result<(), WorkerError> {
        let name = &self.options.name;
        let (mine, standing) = wire::drones_for(m, name);
        let known: Vec<String> = self.served.keys().cloned().collect();
        for d in known {
            if !mine.contains(&d) && !standing.contains(&d) {
                if let Some(p) = self.served.remove(&d).and_then(|s| s.pipeline) {
                    retire(&mut self.done, &p.stats);
                }
                say(format!("{name}: released {d}"));
            }
        }
        for d in mine.iter().chain(&standing) {
            if !self.served.contains_key(d) {
                self.served.insert(d.clone(), subscribe(node, d)?);
            }
        }
        for (d, s) in self.served.iter_mut() {
            let primary = mine.contains(d);
            if primary && s.pipeline.is_none() {
                let fixes = self.fixes_tx.clone();
                s.pipeline = Some(pipeline(d, self.live, self.runtime, fixes)?);
                s.taken = Instant::now();
                (s.keyed, s.first_unit_s, s.first_pose_s) = (false, None, None);
                let t = self.totals.entry(d.clone()).or_insert_with(|| DroneServed {
                    drone: d.clone(),
                    ..Default::default()
                });
                t.taken += 1;
                say(format!("{name}: took {d} ({} units kept)", s.kept.len()));
                for (au, stamp) in std::mem::take(&mut s.kept) {
                    s.feed_unit(au, stamp);
                }
            } else if !primary && s.pipeline.is_some() {
                if let Some(p) = s.pipeline.take() {
                    retire(&mut self.done, &p.stats);
                }
                s.keyed = false;
                say(format!("{name}: standing by for {d}"));
            }
        }
        Ok(())
    }

    /// Every unit received since the last round: decoded for the drones this worker serves,
    /// kept for those it stands by for.
    fn take_units(&mut self) -> bool {
        let mut any = false;
        for (d, s) in self.served.iter_mut() {
            while let Ok(Some((m, _))) = s.video.take() {
                any = true;
                if m.format != "h264" {
                    continue;
                }
                let au = video::annexb::AccessUnit::from_annexb(m.data);
                if s.pipeline.is_none() {
                    s.keep(au, m.timestamp);
                    continue;
                }
                let t = self.totals.entry(d.clone()).or_default();
                t.units += 1;
                s.first_unit_s
                    .get_or_insert_with(|| s.taken.elapsed().as_secs_f64());
                if s.keyed {
                    s.feed_unit(au, m.timestamp);
                    continue;
                }
                // Not decoding yet: a fresh subscription's history comes in a burst, and
                // decoding starts from its last keyframe, not its first (seconds old).
                if s.kept.is_empty() && !au.keyframe {
                    t.before_keyframe += 1;
                }
                s.keep(au, m.timestamp);
            }
            if s.pipeline.is_some() && !s.keyed {
                for (au, stamp) in std::mem::take(&mut s.kept) {
                    s.feed_unit(au, stamp);
                }
            }
        }
        any
    }

    /// Publishes drone `d`'s fix, stamped with its picture's capture.
    fn pose_out(&mut self, d: &str, fix: Fix, say: &mut dyn FnMut(String)) {
        let Some(s) = self.served.get_mut(d) else {
            return;
        };
        if s.first_pose_s.is_none() {
            let t = s.taken.elapsed().as_secs_f64();
            s.first_pose_s = Some(t);
            say(format!(
                "{}: {d}'s first unit {:.2} s after taking it, first pose {t:.2} s",
                self.options.name,
                s.first_unit_s.unwrap_or(t)
            ));
        }
        let arrived = fix.sample.measured;
        let Some(&(_, stamp)) = s.stamps.iter().find(|(at, _)| *at == arrived) else {
            return;
        };
        let m = wire::pose_message(&fix.sample.pose, stamp, fix.inliers);
        if s.poses.publish(m).is_ok() {
            self.totals.entry(d.to_string()).or_default().poses += 1;
        }
        let ms = arrived.elapsed().as_secs_f64() * 1000.0;
        self.solve_ms.push_back((Instant::now(), ms));
        self.all_solve_ms.push(ms);
    }

    /// What this worker says of itself now (rates over the last two seconds).
    fn status(&mut self, md5: &str) -> WorkerStatus {
        let two_s = Duration::from_secs(2);
        while self
            .solve_ms
            .front()
            .is_some_and(|(at, _)| at.elapsed() > two_s)
        {
            self.solve_ms.pop_front();
        }
        let live = || self.served.values().filter_map(|s| s.pipeline.as_ref());
        let frames = self.done.0 + live().map(|p| p.stats.frames.load(Relaxed)).sum::<u64>();
        let solve_us = self.done.1 + live().map(|p| p.stats.solve_us.load(Relaxed)).sum::<u64>();
        self.counts.push_back((Instant::now(), frames, solve_us));
        while self.counts.len() > 2 && self.counts.get(1).is_some_and(|c| c.0.elapsed() >= two_s) {
            self.counts.pop_front();
        }
        let (t0, f0, u0) = self
            .counts
            .front()
            .copied()
            .unwrap_or((Instant::now(), 0, 0));
        let dt = t0.elapsed().as_secs_f64().max(1e-3);
        let threads = self.options.threads.max(1);
        WorkerStatus {
            name: self.options.name.clone(),
            threads,
            map_md5: md5.to_string(),
            drones: self
                .served
                .iter()
                .filter(|(_, s)| s.pipeline.is_some())
                .map(|(d, _)| d.clone())
                .collect(),
            pictures_per_s: frames.saturating_sub(f0) as f64 / dt,
            busy: (solve_us.saturating_sub(u0) as f64 / 1e6 / dt / threads as f64).min(1.0),
            solve_ms_p50: median(&self.solve_ms.iter().map(|s| s.1).collect::<Vec<_>>()),
        }
    }

    /// What was done, the pipelines still open included.
    fn report(mut self) -> WorkerReport {
        for p in self.served.values().filter_map(|s| s.pipeline.as_ref()) {
            retire(&mut self.done, &p.stats);
        }
        WorkerReport {
            served: self.totals.into_values().collect(),
            pictures: self.done.0,
            solve_s: self.done.1 as f64 / 1e6,
            solve_ms_p50: median(&self.all_solve_ms),
        }
    }
}

/// Adds a closed pipeline's pictures and solving time to `done`.
fn retire(done: &mut (u64, u64), stats: &PoseStats) {
    done.0 += stats.frames.load(Relaxed);
    done.1 += stats.solve_us.load(Relaxed);
}

impl Served {
    /// Keeps `au` while standing by: from a keyframe on, the group of pictures it starts.
    fn keep(&mut self, au: video::annexb::AccessUnit, stamp: Time) {
        if au.keyframe {
            self.kept.clear();
        }
        if (au.keyframe || !self.kept.is_empty()) && self.kept.len() < STANDBY_UNITS {
            self.kept.push((au, stamp));
        }
    }

    /// Hands `au` to the decoder, noting when it arrived and its capture stamp.
    fn feed_unit(&mut self, au: video::annexb::AccessUnit, stamp: Time) {
        let Some(p) = self.pipeline.as_mut() else {
            return;
        };
        self.keyed |= au.keyframe;
        let now = Instant::now();
        self.stamps.push_back((now, stamp));
        while self.stamps.len() > 2 * STANDBY_UNITS {
            self.stamps.pop_front();
        }
        p.feed.push(au, now, false);
    }
}

/// Subscribes to drone `d`'s video and opens its pose topic.
fn subscribe(node: &mut ros2_client::Node, d: &str) -> Result<Served, WorkerError> {
    let video_qos = ros::latched(wire::VIDEO_HISTORY);
    let t = topic::<msg::CompressedVideo>(node, &wire::video_topic(d), &video_qos)?;
    let video = node
        .create_subscription::<msg::CompressedVideo>(&t, Some(video_qos))
        .map_err(dds)?;
    let t = topic::<msg::PoseWithCovarianceStamped>(node, &wire::pose_topic(d), &ros::reliable(5))?;
    let poses = node
        .create_publisher::<msg::PoseWithCovarianceStamped>(&t, None)
        .map_err(dds)?;
    Ok(Served {
        video,
        poses,
        pipeline: None,
        kept: Vec::new(),
        keyed: false,
        stamps: VecDeque::new(),
        taken: Instant::now(),
        first_unit_s: None,
        first_pose_s: None,
    })
}

/// A decoder and relocalizer for drone `d`, its fixes sent to `fixes`.
fn pipeline(
    d: &str,
    live: &LiveReloc,
    runtime: &tokio::runtime::Runtime,
    fixes: mpsc::Sender<(String, Fix)>,
) -> Result<Pipeline, WorkerError> {
    let (feed, receiver) = Receiver::fed(&format!("decode {d}"), 2 * STANDBY_UNITS)?;
    let id = d.to_string();
    let stats = {
        // The relocalizer's tasks run on the worker's runtime.
        let _inside = runtime.enter();
        live.spawn_fixes(receiver.watch(), move |fix| {
            let _ = fixes.send((id.clone(), fix));
        })
    };
    Ok(Pipeline {
        feed,
        _receiver: receiver,
        stats,
    })
}
