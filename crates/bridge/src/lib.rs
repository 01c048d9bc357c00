//! The fixed-IP bridge: one per drone, on a Raspberry Pi with Wi-Fi to the drone and Ethernet to
//! the station, relaying UDP so that every Tello (all of them 192.168.10.1 with fixed ports)
//! appears on the station network at its own address and ports.
//!
//! It owns the relay and nothing above it: datagrams are forwarded as bytes. The one thing it looks
//! at is whether a command is `rc` (never answered), so that command/reply transit times can be
//! paired in order (one command outstanding, as the driver does) for the latency table.
//!
//! # Brief overview
//! - station side: commands arrive on `station.bind:command_port` from the configured `peer`
//!   only; replies go back to the sender. State and video go to `peer:state_port` and
//!   `peer:video_port`.
//! - drone side: commands go to `drone.address:8889` from an ephemeral port; the drone's state
//!   (`:8890`) and video (`:11111`) arrive on the drone-side address, from the drone only.
//! - each direction has a seeded [`faults::FaultProfile`], counters and a latency histogram
//!   ([`Stats`]), served as JSON on `station.bind:stats_port`.
//! - [`BridgeConfig::iptables_rules`] prints the same relay as kernel NAT rules (the paper's path).

#![warn(missing_docs)]

use faults::{Fate, FaultProfile, Impairment};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::task::JoinHandle;

/// Why a bridge could not load its configuration or start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The configuration file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The configuration is not valid TOML for a bridge, or a fault profile is out of range.
    #[error("{path}:{line}: {message}")]
    Config {
        /// The file (or the origin given to [`BridgeConfig::parse`]).
        path: String,
        /// The line, from 1 (0 where no line applies, as for a fault profile's values).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A socket could not be bound.
    #[error("cannot bind the {what} socket on {addr}: {source}")]
    Bind {
        /// Which socket (`station command`, `drone state`, ...).
        what: &'static str,
        /// The address it was to be bound on.
        addr: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// The drone (Wi-Fi) side.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DroneSide {
    /// The drone, 192.168.10.1 for a Tello in AP mode.
    #[serde(default = "default_drone")]
    pub address: IpAddr,
    /// The bridge's own address on the drone's network (0.0.0.0: any).
    #[serde(default = "any")]
    pub bind: IpAddr,
    /// The drone's command port (a Tello's 8889).
    #[serde(default = "p8889")]
    pub command_port: u16,
    /// The port the drone sends state to, bound on `bind` (a Tello's 8890).
    #[serde(default = "p8890")]
    pub state_port: u16,
    /// The port the drone sends video to, bound on `bind` (a Tello's 11111).
    #[serde(default = "p11111")]
    pub video_port: u16,
}

/// The station (Ethernet) side.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationSide {
    /// The bridge's Ethernet address: the station's config lists this as the drone's address.
    pub bind: IpAddr,
    /// The station; datagrams from anyone else are dropped.
    pub peer: IpAddr,
    /// Where the station sends this drone's commands.
    #[serde(default = "p8889")]
    pub command_port: u16,
    /// Where this drone's state goes on the station.
    #[serde(default = "p8890")]
    pub state_port: u16,
    /// Where its video goes.
    #[serde(default = "p11111")]
    pub video_port: u16,
    /// Counters and latency histograms as JSON, for any datagram.
    #[serde(default = "p8899")]
    pub stats_port: u16,
}

/// The impairments the bridge adds, one profile per direction (default: none).
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeFaults {
    /// Seed of both directions' fates (each derives its own from it).
    #[serde(default)]
    pub seed: u64,
    /// Station to drone (commands).
    #[serde(default)]
    pub to_drone: FaultProfile,
    /// Drone to station (replies, state, video).
    #[serde(default)]
    pub to_station: FaultProfile,
}

/// A bridge's configuration: its TOML file, sections `[drone]`, `[station]` and `[faults]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// The Wi-Fi side, to the drone.
    pub drone: DroneSide,
    /// The Ethernet side, to the station.
    pub station: StationSide,
    /// Impairments to add (none by default).
    #[serde(default)]
    pub faults: BridgeFaults,
}

fn default_drone() -> IpAddr {
    IpAddr::from([192, 168, 10, 1])
}
fn any() -> IpAddr {
    IpAddr::from([0, 0, 0, 0])
}
fn p8889() -> u16 {
    8889
}
fn p8890() -> u16 {
    8890
}
fn p11111() -> u16 {
    11111
}
fn p8899() -> u16 {
    8899
}

impl BridgeConfig {
    /// Reads and checks the configuration file at `path`.
    pub fn load(path: &std::path::Path) -> Result<BridgeConfig, BridgeError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| BridgeError::Io {
            path: name.clone(),
            source,
        })?;
        BridgeConfig::parse(&text, &name)
    }

    /// Parses and checks a configuration's TOML `text`; `origin` names it in errors (a path, or
    /// anything).
    pub fn parse(text: &str, origin: &str) -> Result<BridgeConfig, BridgeError> {
        let line_of = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
        let cfg: BridgeConfig = toml::from_str(text).map_err(|e| BridgeError::Config {
            path: origin.into(),
            line: line_of(e.span().map_or(0, |s| s.start)),
            message: e.message().to_string(),
        })?;
        for (name, p) in [
            ("faults.to_drone", &cfg.faults.to_drone),
            ("faults.to_station", &cfg.faults.to_station),
        ] {
            p.validate().map_err(|m| BridgeError::Config {
                path: origin.into(),
                line: 0,
                message: format!("{name}: {m}"),
            })?;
        }
        Ok(cfg)
    }

    /// The same relay as iptables NAT rules on the Pi (`wlan0` to the drone, `eth0` to the
    /// station), the kernel path the paper uses.
    pub fn iptables_rules(&self) -> String {
        let (d, s) = (&self.drone, &self.station);
        let mut r = String::new();
        r.push_str("# AirSwarm bridge as kernel NAT rules (run as root on the Pi).\n");
        r.push_str("sysctl -w net.ipv4.ip_forward=1\n");
        r.push_str(&format!(
            "# station -> drone: commands sent to {}:{} go to the drone's {}\n",
            s.bind, s.command_port, d.command_port
        ));
        r.push_str(&format!(
            "iptables -t nat -A PREROUTING -i eth0 -p udp -s {} -d {} --dport {} -j DNAT --to-destination {}:{}\n",
            s.peer, s.bind, s.command_port, d.address, d.command_port
        ));
        r.push_str("# replies, state and video leave through wlan0 from the Pi's Wi-Fi address, so the drone answers the Pi\n");
        r.push_str(&format!(
            "iptables -t nat -A POSTROUTING -o wlan0 -p udp -d {} -j MASQUERADE\n",
            d.address
        ));
        r.push_str(&format!(
            "# drone -> station: state to {}:{}, video to {}:{}\n",
            s.peer, s.state_port, s.peer, s.video_port
        ));
        for (dport, to) in [(d.state_port, s.state_port), (d.video_port, s.video_port)] {
            r.push_str(&format!(
                "iptables -t nat -A PREROUTING -i wlan0 -p udp -s {} --dport {dport} -j DNAT --to-destination {}:{to}\n",
                d.address, s.peer
            ));
        }
        r.push_str(&format!(
            "iptables -t nat -A POSTROUTING -o eth0 -p udp -d {} -j SNAT --to-source {}\n",
            s.peer, s.bind
        ));
        r.push_str("# forward only between the two configured peers\n");
        r.push_str(&format!(
            "iptables -A FORWARD -p udp -s {} -d {} -j ACCEPT\n",
            s.peer, d.address
        ));
        r.push_str(&format!(
            "iptables -A FORWARD -p udp -s {} -d {} -j ACCEPT\n",
            d.address, s.peer
        ));
        r.push_str("iptables -A FORWARD -p udp -j DROP\n");
        r
    }
}

/// Counters and forwarding latency of one direction.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DirectionStats {
    /// Datagrams received, rejected ones included.
    pub received: u64,
    /// Datagram copies sent on (a duplicated datagram counts twice).
    pub forwarded: u64,
    /// Dropped by the fault profile.
    pub dropped_by_faults: u64,
    /// From an address that is not the configured peer.
    pub rejected: u64,
    /// Copies whose send failed.
    pub send_errors: u64,
    /// Bytes received, rejected datagrams included.
    pub bytes: u64,
    /// Forwarding time (receive to send, fault delays excluded), microseconds.
    pub latency_us: Histogram,
}

/// Forwarding latencies: power-of-two buckets over all time, and exact percentiles over the
/// last 4096.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Histogram {
    /// `buckets[k]` counts samples in [2^k, 2^(k+1)) microseconds.
    pub buckets: Vec<u64>,
    /// Samples over all time.
    pub count: u64,
    /// Mean over all time, microseconds (filled in when the stats are read).
    pub mean: f64,
    /// Median of the last 4096 samples, microseconds (filled in when the stats are read).
    pub p50: f64,
    /// 99th percentile of the last 4096 samples, microseconds (filled in when the stats are read).
    pub p99: f64,
    /// Largest sample over all time, microseconds.
    pub max: f64,
    #[serde(skip)]
    recent: VecDeque<f64>,
    #[serde(skip)]
    sum: f64,
}

impl Histogram {
    /// Records one latency of `us` microseconds.
    pub fn add(&mut self, us: f64) {
        let k = if us < 1.0 {
            0
        } else {
            (us.log2().floor() as usize).min(31)
        };
        if self.buckets.len() <= k {
            self.buckets.resize(k + 1, 0);
        }
        self.buckets[k] += 1;
        self.count += 1;
        self.sum += us;
        self.max = self.max.max(us);
        if self.recent.len() == 4096 {
            self.recent.pop_front();
        }
        self.recent.push_back(us);
    }

    fn finish(&mut self) {
        self.mean = if self.count > 0 {
            self.sum / self.count as f64
        } else {
            0.0
        };
        let mut v: Vec<f64> = self.recent.iter().copied().collect();
        self.p50 = geometry::stats::percentile(&mut v, 0.5).unwrap_or(0.0);
        self.p99 = geometry::stats::percentile(&mut v, 0.99).unwrap_or(0.0);
    }
}

/// One command's way through the bridge, for the latency table (microseconds).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Transit {
    /// The command's number, from 1, counting the forwarded commands that expect a reply (not
    /// `rc`).
    pub seq: u64,
    /// Station datagram in to drone datagram out.
    pub forward_command_us: f64,
    /// Drone datagram out to the drone's reply in: the Wi-Fi link and the drone.
    pub drone_round_trip_us: f64,
    /// Reply in to reply out to the station.
    pub forward_reply_us: f64,
}

/// Everything the station can read.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Stats {
    /// Station to drone: commands.
    pub commands: DirectionStats,
    /// Drone to station: replies to commands.
    pub replies: DirectionStats,
    /// Drone to station: state datagrams.
    pub state: DirectionStats,
    /// Drone to station: video datagrams.
    pub video: DirectionStats,
    /// Command transits, oldest first: empty in `stats?` answers; `transits N` asks for the last
    /// N (at most 300, to fit one datagram).
    pub transits: Vec<Transit>,
}

impl Stats {
    /// The datagrams forwarded each way, in one line.
    pub fn forwarded(&self) -> String {
        format!(
            "commands {} replies {} state {} video {} forwarded",
            self.commands.forwarded,
            self.replies.forwarded,
            self.state.forwarded,
            self.video.forwarded
        )
    }
}

#[derive(Default)]
struct Shared {
    stats: Stats,
    transits: VecDeque<Transit>,
    /// Commands sent to the drone and not yet answered: (seq, in, out).
    pending: VecDeque<(u64, Instant, Instant)>,
    seq: u64,
}

/// A running bridge. Dropping it stops the relay.
pub struct Bridge {
    shared: Arc<Mutex<Shared>>,
    tasks: Vec<JoinHandle<()>>,
    /// Where the station sends commands, as bound (the real port where the config said 0).
    pub station_command: SocketAddr,
    /// Where the station asks for [`Stats`], as bound (the real port where the config said 0).
    pub stats_addr: SocketAddr,
}

impl Drop for Bridge {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

fn lock(m: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

async fn bind(
    what: &'static str,
    addr: SocketAddr,
) -> Result<(UdpSocket, Arc<std::net::UdpSocket>), BridgeError> {
    let err = |source| BridgeError::Bind { what, addr, source };
    let std = std::net::UdpSocket::bind(addr).map_err(err)?;
    std.set_nonblocking(true).map_err(err)?;
    let sender = Arc::new(std.try_clone().map_err(err)?);
    Ok((UdpSocket::from_std(std).map_err(err)?, sender))
}

#[derive(Clone, Copy)]
enum Dir {
    Commands,
    Replies,
    State,
    Video,
}

impl Shared {
    fn dir(&mut self, d: Dir) -> &mut DirectionStats {
        match d {
            Dir::Commands => &mut self.stats.commands,
            Dir::Replies => &mut self.stats.replies,
            Dir::State => &mut self.stats.state,
            Dir::Video => &mut self.stats.video,
        }
    }
}

/// Counts a received datagram; false (counted as rejected) when it is not from the expected peer.
fn admit(shared: &Arc<Mutex<Shared>>, d: Dir, bytes: usize, from_peer: bool) -> bool {
    let mut g = lock(shared);
    let st = g.dir(d);
    st.received += 1;
    st.bytes += bytes as u64;
    if !from_peer {
        st.rejected += 1;
    }
    from_peer
}

/// Sends `bytes` now or after the fault delays; records the forwarding time of the first copy.
/// When a datagram with this fate first leaves, if it leaves: `now` plus its first delay.
fn first_departure(fate: &Fate, now: Instant) -> Option<Instant> {
    match fate {
        Fate::Drop => None,
        Fate::Deliver(delays) => delays.first().map(|d| now + *d),
    }
}

fn forward(
    shared: &Arc<Mutex<Shared>>,
    d: Dir,
    fate: Fate,
    out: &Arc<std::net::UdpSocket>,
    to: SocketAddr,
    bytes: &[u8],
    received: Instant,
) -> Option<Instant> {
    let delays = match fate {
        Fate::Drop => {
            lock(shared).dir(d).dropped_by_faults += 1;
            return None;
        }
        Fate::Deliver(delays) => delays,
    };
    let mut first_out = None;
    for delay in delays {
        if delay.is_zero() {
            let ok = out.send_to(bytes, to).is_ok();
            let now = Instant::now();
            let mut s = lock(shared);
            let st = s.dir(d);
            if ok {
                st.forwarded += 1;
                st.latency_us
                    .add(now.duration_since(received).as_secs_f64() * 1e6);
            } else {
                st.send_errors += 1;
            }
            first_out.get_or_insert(now);
        } else {
            let (out, shared, bytes) = (out.clone(), shared.clone(), bytes.to_vec());
            tokio::spawn(async move {
                tokio::time::sleep(delay).await;
                let ok = out.send_to(&bytes, to).is_ok();
                let mut s = lock(&shared);
                let st = s.dir(d);
                if ok {
                    st.forwarded += 1;
                } else {
                    st.send_errors += 1;
                }
            });
            first_out.get_or_insert(received + delay);
        }
    }
    first_out
}

impl Bridge {
    /// Binds every socket and starts relaying.
    pub async fn start(cfg: BridgeConfig) -> Result<Bridge, BridgeError> {
        let (d, s) = (cfg.drone.clone(), cfg.station.clone());
        let (st_cmd, st_cmd_tx) =
            bind("station command", SocketAddr::new(s.bind, s.command_port)).await?;
        let (st_stats, _) = bind("stats", SocketAddr::new(s.bind, s.stats_port)).await?;
        let (_, st_out) = bind("station output", SocketAddr::new(s.bind, 0)).await?;
        let (dr_cmd, dr_cmd_tx) = bind("drone command", SocketAddr::new(d.bind, 0)).await?;
        let (dr_state, _) = bind("drone state", SocketAddr::new(d.bind, d.state_port)).await?;
        let (dr_video, _) = bind("drone video", SocketAddr::new(d.bind, d.video_port)).await?;
        let station_command = st_cmd
            .local_addr()
            .unwrap_or(SocketAddr::new(s.bind, s.command_port));
        let stats_addr = st_stats
            .local_addr()
            .unwrap_or(SocketAddr::new(s.bind, s.stats_port));
        let shared = Arc::new(Mutex::new(Shared::default()));
        let start = Instant::now();
        let seed = cfg.faults.seed;
        let to_drone = Arc::new(Mutex::new(Impairment::new(
            cfg.faults.to_drone.clone(),
            seed ^ 0x11,
        )));
        let to_station = Arc::new(Mutex::new(Impairment::new(
            cfg.faults.to_station.clone(),
            seed ^ 0x22,
        )));
        let fate = move |i: &Arc<Mutex<Impairment>>| {
            i.lock()
                .unwrap_or_else(|e| e.into_inner())
                .fate(start.elapsed().as_secs_f64())
        };
        let last_station: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
        let drone_cmd_addr = SocketAddr::new(d.address, d.command_port);
        let mut tasks = Vec::new();

        // Station -> drone: commands.
        {
            let (shared, last, to_drone) = (shared.clone(), last_station.clone(), to_drone.clone());
            tasks.push(tokio::spawn(async move {
                let mut buf = vec![0u8; 2048];
                loop {
                    let Ok((n, from)) = st_cmd.recv_from(&mut buf).await else {
                        continue;
                    };
                    let at = Instant::now();
                    if !admit(&shared, Dir::Commands, n, from.ip() == s.peer) {
                        continue;
                    }
                    *last.lock().unwrap_or_else(|e| e.into_inner()) = Some(from);
                    let answered = !buf[..n].starts_with(b"rc ");
                    let fate = fate(&to_drone);
                    // Booked before the datagram leaves: a drone that answers at once must find
                    // its command pending.
                    let booked = match (first_departure(&fate, at), answered) {
                        (Some(leaves), true) => {
                            let mut g = lock(&shared);
                            g.seq += 1;
                            let seq = g.seq;
                            g.pending.push_back((seq, at, leaves));
                            while g.pending.len() > 64 {
                                g.pending.pop_front();
                            }
                            Some(seq)
                        }
                        _ => None,
                    };
                    let sent = forward(
                        &shared,
                        Dir::Commands,
                        fate,
                        &dr_cmd_tx,
                        drone_cmd_addr,
                        &buf[..n],
                        at,
                    );
                    // The real departure, unless the reply was quicker than this bookkeeping.
                    if let (Some(seq), Some(out)) = (booked, sent) {
                        let mut g = lock(&shared);
                        if let Some(p) = g.pending.iter_mut().find(|p| p.0 == seq) {
                            p.2 = out;
                        }
                    }
                }
            }));
        }
        // Drone -> station: replies, back to whoever sent the last command.
        {
            let (shared, last, to_station) =
                (shared.clone(), last_station.clone(), to_station.clone());
            tasks.push(tokio::spawn(async move {
                let mut buf = vec![0u8; 2048];
                loop {
                    let Ok((n, from)) = dr_cmd.recv_from(&mut buf).await else {
                        continue;
                    };
                    let at = Instant::now();
                    if !admit(&shared, Dir::Replies, n, from == drone_cmd_addr) {
                        continue;
                    }
                    let Some(to) = *last.lock().unwrap_or_else(|e| e.into_inner()) else {
                        continue;
                    };
                    let fate = fate(&to_station);
                    // Recorded before the reply leaves: once the station has it, a stats
                    // request already sees its transit.
                    if let Some(out) = first_departure(&fate, Instant::now()) {
                        let mut g = lock(&shared);
                        if let Some((seq, cin, cout)) = g.pending.pop_front() {
                            let us = |a: Instant, b: Instant| {
                                b.saturating_duration_since(a).as_secs_f64() * 1e6
                            };
                            let t = Transit {
                                seq,
                                forward_command_us: us(cin, cout),
                                drone_round_trip_us: us(cout, at),
                                forward_reply_us: us(at, out),
                            };
                            g.transits.push_back(t);
                            while g.transits.len() > 1024 {
                                g.transits.pop_front();
                            }
                        }
                    }
                    forward(&shared, Dir::Replies, fate, &st_cmd_tx, to, &buf[..n], at);
                }
            }));
        }
        // Drone -> station: state and video.
        for (sock, dir, port) in [
            (dr_state, Dir::State, s.state_port),
            (dr_video, Dir::Video, s.video_port),
        ] {
            let (shared, to_station, out) = (shared.clone(), to_station.clone(), st_out.clone());
            let dest = SocketAddr::new(s.peer, port);
            let drone = d.address;
            tasks.push(tokio::spawn(async move {
                let mut buf = vec![0u8; 65536];
                loop {
                    let Ok((n, from)) = sock.recv_from(&mut buf).await else {
                        continue;
                    };
                    let at = Instant::now();
                    if !admit(&shared, dir, n, from.ip() == drone) {
                        continue;
                    }
                    forward(&shared, dir, fate(&to_station), &out, dest, &buf[..n], at);
                }
            }));
        }
        // Stats for the station (its peer only).
        {
            let shared = shared.clone();
            tasks.push(tokio::spawn(async move {
                let mut buf = [0u8; 64];
                loop {
                    let Ok((n, from)) = st_stats.recv_from(&mut buf).await else {
                        continue;
                    };
                    if from.ip() != s.peer {
                        continue;
                    }
                    let want = std::str::from_utf8(&buf[..n])
                        .ok()
                        .and_then(|t| t.trim().strip_prefix("transits "))
                        .and_then(|k| k.trim().parse::<usize>().ok())
                        .map_or(0, |k| k.min(300));
                    let json = {
                        let g = lock(&shared);
                        let skip = g.transits.len().saturating_sub(want);
                        let transits: Vec<Transit> =
                            g.transits.iter().skip(skip).copied().collect();
                        let mut st = g.stats.clone();
                        st.transits = transits;
                        for d in [
                            &mut st.commands,
                            &mut st.replies,
                            &mut st.state,
                            &mut st.video,
                        ] {
                            d.latency_us.finish();
                        }
                        serde_json::to_vec(&st).unwrap_or_default()
                    };
                    let _ = st_stats.send_to(&json, from).await;
                }
            }));
        }
        Ok(Bridge {
            shared,
            tasks,
            station_command,
            stats_addr,
        })
    }

    /// Where this bridge relays, for people to read: its station side and the drone's.
    pub fn describe(&self, cfg: &BridgeConfig) -> String {
        format!(
            "bridge: station {} <-> drone {}:{}; state to {}:{}, video to {}:{}; stats on {}",
            self.station_command,
            cfg.drone.address,
            cfg.drone.command_port,
            cfg.station.peer,
            cfg.station.state_port,
            cfg.station.peer,
            cfg.station.video_port,
            self.stats_addr
        )
    }

    /// The counters now.
    pub fn stats(&self) -> Stats {
        let g = lock(&self.shared);
        let mut st = g.stats.clone();
        st.transits = g.transits.iter().copied().collect();
        for d in [
            &mut st.commands,
            &mut st.replies,
            &mut st.state,
            &mut st.video,
        ] {
            d.latency_us.finish();
        }
        st
    }
}

/// Reads a bridge's stats, with its last `transits` command transits (at most 300), from the
/// station at `from` (`stats_addr` = bridge:stats_port); the bridge answers its peer only.
pub async fn fetch_stats(
    from: IpAddr,
    stats_addr: SocketAddr,
    transits: usize,
    timeout: Duration,
) -> Option<serde_json::Value> {
    let sock = UdpSocket::bind(SocketAddr::new(from, 0)).await.ok()?;
    let ask = if transits > 0 {
        format!("transits {transits}")
    } else {
        "stats?".to_string()
    };
    sock.send_to(ask.as_bytes(), stats_addr).await.ok()?;
    let mut buf = vec![0u8; 1 << 20];
    let (n, _) = tokio::time::timeout(timeout, sock.recv_from(&mut buf))
        .await
        .ok()?
        .ok()?;
    serde_json::from_slice(&buf[..n]).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bridge's statistics once `settled` holds of them, or after 5 s: the relay counts a
    /// datagram just after handling it, and a busy host lets the test's peers get ahead.
    async fn stats_when(b: &Bridge, settled: impl Fn(&Stats) -> bool) -> Stats {
        let mut st = b.stats();
        for _ in 0..500 {
            if settled(&st) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
            st = b.stats();
        }
        st
    }

    #[test]
    fn config_defaults_rules_and_errors() {
        let cfg = BridgeConfig::parse(
            "[drone]\n[station]\nbind = \"10.0.0.11\"\npeer = \"10.0.0.2\"\n",
            "b.toml",
        )
        .unwrap();
        assert_eq!(cfg.drone.address, IpAddr::from([192, 168, 10, 1]));
        assert_eq!(cfg.station.state_port, 8890);
        let rules = cfg.iptables_rules();
        assert!(rules.contains("--to-destination 192.168.10.1:8889"));
        assert!(rules.contains("--dport 8890 -j DNAT --to-destination 10.0.0.2:8890"));
        assert!(rules.contains("iptables -A FORWARD -p udp -j DROP"));
        match BridgeConfig::parse(
            "[drone]\n[station]\nbind = \"10.0.0.11\"\npeer = \"x\"\n",
            "b.toml",
        ) {
            Err(BridgeError::Config { line, .. }) => assert_eq!(line, 4),
            other => panic!("{other:?}"),
        }
        let bad = "[drone]\n[station]\nbind = \"10.0.0.11\"\npeer = \"10.0.0.2\"\n[faults.to_drone]\nloss = 3\n";
        assert!(BridgeConfig::parse(bad, "b.toml").is_err());
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn injects_faults_per_direction() {
        let drone = std::net::UdpSocket::bind("127.0.8.14:0").unwrap();
        drone
            .set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        let mut faults = BridgeFaults {
            seed: 1,
            ..Default::default()
        };
        faults.to_drone.loss = 1.0;
        let cfg = BridgeConfig {
            drone: DroneSide {
                address: "127.0.8.14".parse().unwrap(),
                bind: "127.0.8.13".parse().unwrap(),
                command_port: drone.local_addr().unwrap().port(),
                state_port: 0,
                video_port: 0,
            },
            station: StationSide {
                bind: "127.0.8.12".parse().unwrap(),
                peer: "127.0.8.11".parse().unwrap(),
                command_port: 0,
                state_port: 9892,
                video_port: 9893,
                stats_port: 0,
            },
            faults,
        };
        let b = Bridge::start(cfg).await.unwrap();
        let station = std::net::UdpSocket::bind("127.0.8.11:0").unwrap();
        for _ in 0..20 {
            station.send_to(b"battery?", b.station_command).unwrap();
        }
        let mut buf = [0u8; 64];
        assert!(
            tokio::task::block_in_place(|| drone.recv_from(&mut buf)).is_err(),
            "all lost on the way to the drone"
        );
        // A busy host may still be reading them after the drone's timeout.
        let st = stats_when(&b, |st| st.commands.dropped_by_faults == 20).await;
        assert_eq!(st.commands.dropped_by_faults, 20);
        assert_eq!(st.commands.forwarded, 0);
    }

    #[test]
    fn histogram_percentiles() {
        let mut h = Histogram::default();
        for k in 1..=100 {
            h.add(k as f64);
        }
        h.finish();
        assert_eq!(h.count, 100);
        assert!((h.mean - 50.5).abs() < 1e-9);
        assert_eq!(h.p50, 51.0);
        assert_eq!(h.p99, 99.0);
        assert_eq!(h.buckets.iter().sum::<u64>(), 100);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn relays_between_the_configured_peers_only() {
        // Station at 127.0.8.1, bridge station side 127.0.8.2, bridge drone side 127.0.8.3, drone
        // 127.0.8.4.
        let drone = std::net::UdpSocket::bind("127.0.8.4:0").unwrap();
        drone
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let cfg = BridgeConfig {
            drone: DroneSide {
                address: "127.0.8.4".parse().unwrap(),
                bind: "127.0.8.3".parse().unwrap(),
                command_port: drone.local_addr().unwrap().port(),
                state_port: 0,
                video_port: 0,
            },
            station: StationSide {
                bind: "127.0.8.2".parse().unwrap(),
                peer: "127.0.8.1".parse().unwrap(),
                command_port: 0,
                state_port: 9890,
                video_port: 9891,
                stats_port: 0,
            },
            faults: BridgeFaults::default(),
        };
        let b = Bridge::start(cfg).await.unwrap();
        let station = std::net::UdpSocket::bind("127.0.8.1:0").unwrap();
        station
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let stranger = std::net::UdpSocket::bind("127.0.8.9:0").unwrap();
        stranger.send_to(b"takeoff", b.station_command).unwrap();
        station.send_to(b"battery?", b.station_command).unwrap();
        let mut buf = [0u8; 64];
        let (n, from) = tokio::task::block_in_place(|| drone.recv_from(&mut buf)).unwrap();
        assert_eq!(
            &buf[..n],
            b"battery?",
            "the stranger's datagram was not relayed"
        );
        drone.send_to(b"87", from).unwrap();
        let (n, rfrom) = tokio::task::block_in_place(|| station.recv_from(&mut buf)).unwrap();
        assert_eq!(&buf[..n], b"87");
        assert_eq!(
            rfrom, b.station_command,
            "replies come from the bridge's command port"
        );
        // The relay counts a datagram just after sending it: the drone, its reply and the
        // station can all be faster (a busy CI host saw the reply forwarded and the command
        // not yet counted). And UDP keeps no order between two senders: the stranger's
        // datagram, sent first, can be read after the station's.
        let st = stats_when(&b, |st| {
            st.commands.forwarded == 1
                && st.replies.forwarded == 1
                && st.transits.len() == 1
                && st.commands.rejected == 1
        })
        .await;
        assert_eq!(st.commands.rejected, 1);
        assert_eq!(st.commands.forwarded, 1);
        assert_eq!(st.replies.forwarded, 1);
        assert_eq!(st.transits.len(), 1);
        let stats = fetch_stats(
            "127.0.8.9".parse().unwrap(),
            b.stats_addr,
            0,
            Duration::from_millis(300),
        )
        .await;
        assert!(stats.is_none(), "stats answer the configured peer only");
        let stats = fetch_stats(
            "127.0.8.1".parse().unwrap(),
            b.stats_addr,
            10,
            Duration::from_secs(1),
        )
        .await
        .unwrap();
        assert_eq!(stats["replies"]["forwarded"], 1);
        assert_eq!(stats["transits"].as_array().unwrap().len(), 1);
    }
}
