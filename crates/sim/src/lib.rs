//! A fleet of simulated Tellos that speak the real UDP protocol, so that any Tello client (ours,
//! DJITelloPy, tello_ros) runs without hardware.
//!
//! # Layout
//! - [`model`]: one drone as a pure state machine (commands, replies, manoeuvres, watchdog,
//!   battery, state strings), driven by explicit times.
//! - [`motion`]: manoeuvre paths and speed profiles.
//! - this file: [`Fleet`] binds one UDP socket per drone (drone k on `base + k - 1`, port
//!   8889), runs each drone in its own task, applies seeded faults to commands, replies and
//!   state, and publishes every drone's [`Truth`] (true pose and condition) to the rest of the
//!   system and, with [`Fleet::serve_truth`], over UDP as JSON.
//!
//! - [`lockstep`]: the same drones without sockets, in virtual time stepped by the caller, for
//!   seeded experiments that run faster than real time.
//!
//! - [`camera`] (cargo feature `video`, on by default): each drone's camera, a rendered room
//!   encoded as H.264 and streamed after `streamon`. Crates that only fly (the encirclement's
//!   lockstep world) leave the feature off and do not link FFmpeg.
//!
//! - [`anafi`]: simulated Parrot Anafis (ARSDK: discovery, handshake, frames with acks,
//!   attitude piloting, moveBy), after the Tellos in the same fleet, for mixed swarms.
//!
//! It depends on the protocol crates for the wire formats and on nothing of the drivers.

#![warn(missing_docs)]

pub mod anafi;
#[cfg(feature = "video")]
mod anafi_video;
#[cfg(feature = "video")]
pub mod camera;
pub mod disturbance;
pub mod lockstep;
pub mod model;
pub mod motion;
pub mod response;

pub use model::{BusyPolicy, DroneModel, DroneSpec, Dynamics, FlightPhase, Outgoing, Truth};

use faults::{Fate, FaultProfile, Impairment};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;
use tello::Sdk;
use tokio::net::UdpSocket;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

/// Why the simulator could not start or serve.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A simulated drone's socket could not be bound.
    #[error("cannot bind simulated drone {index} to {addr}: {source}")]
    Bind {
        /// The drone's number (1-based).
        index: usize,
        /// The address it needed.
        addr: SocketAddr,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The base address (and drone count) cannot place every drone: not IPv4, or unspecified
    /// with more than one drone.
    #[error("--bind {0} with {1} drones: drones k > 1 need addresses base+k-1; give a specific IPv4 base such as 127.0.1.1")]
    BadBase(IpAddr, usize),
    /// A fault profile (`commands`, `replies` or `state`) is invalid, and why.
    #[error("fault profile for {0}: {1}")]
    BadFaults(&'static str, String),
    /// The simulated camera could not be set up (its room textures).
    #[cfg(feature = "video")]
    #[error("simulated camera: {0}")]
    Video(String),
    /// The truth endpoint's socket could not be bound.
    #[error("truth endpoint {addr}: {source}")]
    Truth {
        /// The address asked for.
        addr: SocketAddr,
        /// The underlying I/O error.
        source: std::io::Error,
    },
}

/// What to simulate.
#[derive(Debug, Clone)]
pub struct FleetOptions {
    /// How many Tellos.
    pub drones: usize,
    /// Drone k binds `bind + k - 1`. `0.0.0.0` (one drone) binds every interface, as a real one.
    pub bind: IpAddr,
    /// The port every Tello takes commands on (the real one's: 8889).
    pub command_port: u16,
    /// Seed of every drone's randomness (serials, battery, wind, faults).
    pub seed: u64,
    /// SDK version of each drone in order; the last one repeats (empty: SDK 2.0 for all).
    pub sdks: Vec<Sdk>,
    /// Reproduce the EDU quirk of replying only to the first client that sent `command`.
    pub latch_first_client: bool,
    /// Faults on datagrams to the drones.
    pub commands: FaultProfile,
    /// Faults on replies.
    pub replies: FaultProfile,
    /// Faults on state datagrams.
    pub state: FaultProfile,
    /// Seconds without a command after which a hovering Tello lands (the real one's: 15).
    pub watchdog_s: f64,
    /// What a Tello does with a command that arrives during a manoeuvre.
    pub busy: BusyPolicy,
    /// How every drone moves.
    pub dynamics: Dynamics,
    /// Metres between neighbouring drones at spawn (along world y).
    pub spacing_m: f64,
    /// Where drone k spawns, for the first `spawns.len()` drones (overrides `spacing_m`).
    pub spawns: Vec<geometry::Pose>,
    /// Battery at power-on for every drone (default: 85-100 %, seeded per drone).
    pub battery_pct: Option<f64>,
    /// Simulated Anafis after the Tellos: Anafi j binds `bind + drones + j` (discovery TCP
    /// 44445, handshake TCP 44444, data UDP 54321).
    pub anafi: usize,
    /// Stream rendered H.264 video after `streamon` (None: `streamon` is answered, no video).
    #[cfg(feature = "video")]
    pub video: Option<camera::VideoOptions>,
}

impl Default for FleetOptions {
    fn default() -> Self {
        FleetOptions {
            drones: 1,
            bind: IpAddr::V4(Ipv4Addr::new(127, 0, 1, 1)),
            command_port: 8889,
            seed: 0,
            sdks: vec![Sdk::V2_0],
            latch_first_client: false,
            commands: FaultProfile::default(),
            replies: FaultProfile::default(),
            state: FaultProfile::default(),
            watchdog_s: 15.0,
            busy: BusyPolicy::default(),
            dynamics: Dynamics::default(),
            spacing_m: 1.0,
            spawns: Vec::new(),
            battery_pct: None,
            anafi: 0,
            #[cfg(feature = "video")]
            video: None,
        }
    }
}

impl FleetOptions {
    /// The SDK version of drone `index` (0-based).
    pub fn sdk_of(&self, index: usize) -> Sdk {
        self.sdks
            .get(index)
            .or(self.sdks.last())
            .copied()
            .unwrap_or_default()
    }
}

/// A running fleet. Dropping it stops every drone.
pub struct Fleet {
    epoch: std::time::Instant,
    addresses: Vec<SocketAddr>,
    /// Each drone's SDK version (`None`: an Anafi), in the order of `addresses`.
    sdks: Vec<Option<Sdk>>,
    truths: Vec<watch::Receiver<Truth>>,
    #[cfg(feature = "video")]
    shots: Vec<camera::Shots>,
    shutdown: watch::Sender<bool>,
    tasks: Vec<JoinHandle<()>>,
}

impl Fleet {
    /// Checks the options, binds every drone's sockets and starts each drone in its own task.
    pub async fn start(opts: FleetOptions) -> Result<Fleet, SimError> {
        for (name, p) in [
            ("commands", &opts.commands),
            ("replies", &opts.replies),
            ("state", &opts.state),
        ] {
            p.validate().map_err(|e| SimError::BadFaults(name, e))?;
        }
        let all = opts.drones + opts.anafi;
        let base = match opts.bind {
            IpAddr::V4(b) if !(b.is_unspecified() && all > 1) => b,
            other => return Err(SimError::BadBase(other, all)),
        };
        #[cfg(feature = "video")]
        let optics = match opts.video {
            Some(v) => Some(Arc::new(camera::Optics::room(v).map_err(SimError::Video)?)),
            None => None,
        };
        let (shutdown, _) = watch::channel(false);
        let start = Instant::now();
        let mut fleet = Fleet {
            epoch: start.into_std(),
            addresses: Vec::new(),
            sdks: Vec::new(),
            truths: Vec::new(),
            #[cfg(feature = "video")]
            shots: Vec::new(),
            shutdown,
            tasks: Vec::new(),
        };
        for k in 0..opts.drones {
            let ip = Ipv4Addr::from(u32::from(base).wrapping_add(k as u32));
            let addr = SocketAddr::new(IpAddr::V4(ip), opts.command_port);
            let socket = UdpSocket::bind(addr)
                .await
                .map_err(|source| SimError::Bind {
                    index: k + 1,
                    addr,
                    source,
                })?;
            let addr = socket.local_addr().unwrap_or(addr);
            let mut spec = DroneSpec::new(k, opts.sdk_of(k), opts.seed);
            spec.latch_first_client = opts.latch_first_client;
            spec.spawn =
                opts.spawns.get(k).copied().unwrap_or_else(|| {
                    geometry::Pose::new(0.0, k as f64 * opts.spacing_m, 0.0, 0.0)
                });
            spec.watchdog_s = opts.watchdog_s;
            if let Some(b) = opts.battery_pct {
                spec.battery_pct = b;
            }
            spec.busy = opts.busy;
            spec.dynamics = opts.dynamics.clone();
            let seed = spec.seed;
            let model = DroneModel::new(spec);
            let (truth_tx, truth_rx) = watch::channel(model.truth(0.0));
            let faults = LinkFaults {
                commands: Impairment::new(opts.commands.clone(), seed ^ 1),
                replies: Impairment::new(opts.replies.clone(), seed ^ 2),
                state: Impairment::new(opts.state.clone(), seed ^ 3),
            };
            let stop = fleet.shutdown.subscribe();
            #[cfg(feature = "video")]
            #[cfg(feature = "video")]
            let shots = camera::Shots::default();
            #[cfg(feature = "video")]
            fleet.shots.push(shots.clone());
            #[cfg(feature = "video")]
            let cam = optics.clone().map(|o| {
                camera::Follower::new(
                    o,
                    truth_rx.clone(),
                    SocketAddr::new(addr.ip(), 0),
                    start,
                    shots,
                )
            });
            #[cfg(not(feature = "video"))]
            let cam: Option<NoCamera> = None;
            fleet.tasks.push(tokio::spawn(run_drone(
                socket, model, faults, start, truth_tx, stop, cam,
            )));
            fleet.addresses.push(addr);
            fleet.sdks.push(Some(opts.sdk_of(k)));
            fleet.truths.push(truth_rx);
        }
        for k in opts.drones..all {
            let ip = IpAddr::V4(Ipv4Addr::from(u32::from(base).wrapping_add(k as u32)));
            let sockets = anafi::bind(k + 1, ip).await?;
            let spawn =
                opts.spawns.get(k).copied().unwrap_or_else(|| {
                    geometry::Pose::new(0.0, k as f64 * opts.spacing_m, 0.0, 0.0)
                });
            let battery = opts
                .battery_pct
                .unwrap_or(DroneSpec::new(k, Sdk::V2_0, opts.seed).battery_pct);
            // The Tello's wind and sensor noise, or calm air where the fleet's dynamics say so.
            let model = anafi::AnafiModel::in_weather(
                spawn,
                battery,
                opts.dynamics.disturbance,
                opts.seed.wrapping_add(k as u64 * 7919),
            );
            let (truth_tx, truth_rx) = watch::channel(model.truth(false, 0));
            let stop = fleet.shutdown.subscribe();
            #[cfg(feature = "video")]
            if let Some(o) = &optics {
                let addr = SocketAddr::new(ip, video::rtsp::PORT);
                match anafi::listener(addr) {
                    Ok(l) => fleet.tasks.push(tokio::spawn(anafi_video::serve(
                        l,
                        o.clone(),
                        truth_rx.clone(),
                        fleet.epoch,
                        stop.clone(),
                    ))),
                    // Port 554 is privileged: the drone flies on without a camera.
                    Err(e) => eprintln!("simulated Anafi {}: no RTSP video on {addr}: {e}", k + 1),
                }
            }
            let seed = opts.seed ^ (k as u64).wrapping_mul(0x9E37_79B9);
            let link = (
                anafi::Faulty::new(Impairment::new(opts.commands.clone(), seed ^ 1)),
                anafi::Faulty::new(Impairment::new(opts.replies.clone(), seed ^ 2)),
            );
            fleet.tasks.push(tokio::spawn(anafi::run_anafi(
                ip, model, truth_tx, stop, sockets, link,
            )));
            fleet
                .addresses
                .push(SocketAddr::new(ip, ::anafi::handshake::PORT));
            fleet.sdks.push(None);
            fleet.truths.push(truth_rx);
        }
        Ok(fleet)
    }

    /// When the fleet started: the zero of its clock (and of video stamps).
    pub fn epoch(&self) -> std::time::Instant {
        self.epoch
    }

    /// One line per drone: where it listens and what it speaks.
    pub fn describe(&self) -> String {
        let mut out = String::new();
        for (k, (a, sdk)) in self.addresses.iter().zip(&self.sdks).enumerate() {
            let speaks = sdk.map_or("Anafi, ARSDK".to_string(), |v| format!("SDK {v}"));
            out += &format!("drone {} listening on {a} ({speaks})\n", k + 1);
        }
        out
    }

    /// The command address of each drone, in order (drone 1 first).
    pub fn addresses(&self) -> &[SocketAddr] {
        &self.addresses
    }

    /// How many drones, Tellos and Anafis.
    pub fn len(&self) -> usize {
        self.addresses.len()
    }

    /// True for a fleet of no drones.
    pub fn is_empty(&self) -> bool {
        self.addresses.is_empty()
    }

    /// Drone `index`'s (0-based) true pose and condition now.
    pub fn truth(&self, index: usize) -> Option<Truth> {
        self.truths.get(index).map(|t| t.borrow().clone())
    }

    /// The pictures Tello `index`'s camera took lately, oldest first (empty without video).
    #[cfg(feature = "video")]
    pub fn shots(&self, index: usize) -> Vec<camera::Shot> {
        self.shots.get(index).map_or(Vec::new(), |s| s.snapshot())
    }

    /// A receiver that sees every update of drone `index`'s truth (a pose source).
    pub fn watch_truth(&self, index: usize) -> Option<watch::Receiver<Truth>> {
        self.truths.get(index).cloned()
    }

    /// Answers any datagram on `addr` with a JSON array of every drone's truth, so that tests and
    /// tools in other processes can read true poses.
    pub async fn serve_truth(&mut self, addr: SocketAddr) -> Result<SocketAddr, SimError> {
        let socket = UdpSocket::bind(addr)
            .await
            .map_err(|source| SimError::Truth { addr, source })?;
        let local = socket.local_addr().unwrap_or(addr);
        let truths = Arc::new(self.truths.clone());
        let addresses = self.addresses.clone();
        let mut stop = self.shutdown.subscribe();
        self.tasks.push(tokio::spawn(async move {
            let mut buf = [0u8; 512];
            loop {
                tokio::select! {
                    _ = stop.changed() => break,
                    r = socket.recv_from(&mut buf) => {
                        let Ok((_, from)) = r else { continue };
                        let all: Vec<AddressedTruth> = truths
                            .iter()
                            .zip(&addresses)
                            .map(|(t, a)| AddressedTruth {
                                address: a.to_string(),
                                truth: t.borrow().clone(),
                            })
                            .collect();
                        let json = serde_json::to_vec(&all).unwrap_or_default();
                        let _ = socket.send_to(&json, from).await;
                    }
                }
            }
        }));
        Ok(local)
    }

    /// Stops every drone and waits for their tasks.
    pub async fn shutdown(mut self) {
        let _ = self.shutdown.send(true);
        for t in self.tasks.drain(..) {
            let _ = t.await;
        }
    }
}

/// One drone's truth as served over UDP ([`Fleet::serve_truth`] answers `truth?` with a JSON
/// array of these): its command address beside its pose and condition.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct AddressedTruth {
    /// The drone's command address, `ip:port`.
    pub address: String,
    /// Its true pose and condition.
    #[serde(flatten)]
    pub truth: Truth,
}

impl Drop for Fleet {
    fn drop(&mut self) {
        let _ = self.shutdown.send(true);
    }
}

struct LinkFaults {
    commands: Impairment,
    replies: Impairment,
    state: Impairment,
}

/// A datagram waiting for its (fault-injected) delay.
enum Pending {
    In { from: SocketAddr, bytes: Vec<u8> },
    Out { to: SocketAddr, bytes: Vec<u8> },
}

struct Queue {
    heap: BinaryHeap<Reverse<(Instant, u64)>>,
    items: std::collections::HashMap<u64, Pending>,
    seq: u64,
}

impl Queue {
    fn push(&mut self, due: Instant, p: Pending) {
        self.seq += 1;
        self.heap.push(Reverse((due, self.seq)));
        self.items.insert(self.seq, p);
    }
    fn next_due(&self) -> Option<Instant> {
        self.heap.peek().map(|Reverse((t, _))| *t)
    }
    fn pop_due(&mut self, now: Instant) -> Option<Pending> {
        match self.heap.peek() {
            Some(Reverse((t, _))) if *t <= now => {
                let Reverse((_, seq)) = self.heap.pop()?;
                self.items.remove(&seq)
            }
            _ => None,
        }
    }
}

#[cfg(feature = "video")]
type Camera = camera::Follower;
#[cfg(not(feature = "video"))]
type Camera = NoCamera;

/// Without the `video` feature a drone has no camera: `streamon` is answered, nothing is sent.
#[cfg(not(feature = "video"))]
struct NoCamera;

#[cfg(not(feature = "video"))]
impl NoCamera {
    fn follow(&mut self, _: &DroneModel) {}
}

async fn run_drone(
    socket: UdpSocket,
    mut model: DroneModel,
    mut faults: LinkFaults,
    start: Instant,
    truth: watch::Sender<Truth>,
    mut stop: watch::Receiver<bool>,
    mut camera: Option<Camera>,
) {
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut queue = Queue {
        heap: BinaryHeap::new(),
        items: Default::default(),
        seq: 0,
    };
    let mut buf = vec![0u8; 2048];
    loop {
        let due = queue.next_due();
        let mut received = None;
        tokio::select! {
            _ = stop.changed() => break,
            r = socket.recv_from(&mut buf) => {
                if let Ok((n, from)) = r {
                    received = Some((from, buf[..n].to_vec()));
                }
            }
            _ = tick.tick() => {}
            _ = tokio::time::sleep_until(due.unwrap_or_else(Instant::now)), if due.is_some() => {}
        }
        let now = Instant::now();
        let t = |i: Instant| i.duration_since(start).as_secs_f64();
        let mut out = Vec::new();
        if let Some((from, bytes)) = received {
            if let Fate::Deliver(delays) = faults.commands.fate(t(now)) {
                for d in delays {
                    if d.is_zero() {
                        out.extend(model.on_datagram(t(now), from, &bytes));
                    } else {
                        queue.push(
                            now + d,
                            Pending::In {
                                from,
                                bytes: bytes.clone(),
                            },
                        );
                    }
                }
            }
        }
        while let Some(p) = queue.pop_due(now) {
            match p {
                Pending::In { from, bytes } => out.extend(model.on_datagram(t(now), from, &bytes)),
                Pending::Out { to, bytes } => {
                    let _ = socket.send_to(&bytes, to).await;
                }
            }
        }
        out.extend(model.step(t(now)));
        out.extend(model.state_due(t(now)));
        // The truth first, the replies after: a client that hears "ok" to `land` and then asks
        // the truth must find the drone landed (sending can yield, and the client's task runs).
        truth.send_replace(model.truth(t(now)));
        for o in out {
            let link = if o.is_state {
                &mut faults.state
            } else {
                &mut faults.replies
            };
            if let Fate::Deliver(delays) = link.fate(t(now)) {
                for d in delays {
                    if d.is_zero() {
                        // A send error (no route, buffer full) is the drone's loss, as on Wi-Fi.
                        let _ = socket.send_to(&o.bytes, o.to).await;
                    } else {
                        queue.push(
                            now + d,
                            Pending::Out {
                                to: o.to,
                                bytes: o.bytes.clone(),
                            },
                        );
                    }
                }
            }
        }
        // The camera follows `streamon`/`streamoff` and the client's video port.
        if let Some(c) = &mut camera {
            c.follow(&model);
        }
    }
}
