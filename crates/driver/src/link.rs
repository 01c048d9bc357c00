//! Sockets, routing and the per-drone command path.

use crate::motion::{MotionWatch, Observed};
use crate::pairing::{Answer, Expect, Pairing};
use crate::stats::Counters;
use config::{DroneConfig, StationAddress, DEFAULT_STATE_PORT, DEFAULT_VIDEO_PORT};
use drone::{Connection, LinkStats};
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::{Duration, Instant, SystemTime};
use tello::{Command, CommandError, Direction, Query, QueryValue, Reply, Rotation, Sdk, State};
use tokio::net::UdpSocket;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// Why a driver call failed.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The command broke the drone's argument rules; it was not sent.
    #[error("{command}: {source} (nothing was sent)")]
    Invalid {
        /// The command, as it would have been sent.
        command: String,
        /// Which rule it broke.
        source: CommandError,
    },
    /// A local socket could not be bound.
    #[error("cannot bind the {what} socket on {addr}: {source}")]
    Bind {
        /// Which socket (`"command"`, `"state"`, `"Anafi data"`, ...).
        what: &'static str,
        /// The local address asked for.
        addr: SocketAddr,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A datagram (or handshake) could not be sent.
    #[error("cannot send to {addr}: {source}")]
    Send {
        /// Where it was going.
        addr: SocketAddr,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The drone never answered the command, however many times it was sent.
    #[error("{command}: no reply from drone {drone} after {attempts} tries over {waited:?}")]
    Timeout {
        /// The drone's configuration id.
        drone: String,
        /// The command, as sent.
        command: String,
        /// How many times it was sent.
        attempts: u32,
        /// Time from the first send until giving up.
        waited: Duration,
    },
    /// The drone answered, but not with success (or refused the handshake).
    #[error("{command}: drone {drone} answered {reply:?}")]
    Refused {
        /// The drone's configuration id.
        drone: String,
        /// The command, as sent.
        command: String,
        /// The drone's answer, as text.
        reply: String,
    },
    /// A `stop` ended the motion before it finished.
    #[error("{command}: cancelled by stop")]
    Cancelled {
        /// The motion that was cancelled.
        command: String,
    },
    /// `connect` got the drone into SDK mode, but no state datagram arrived.
    #[error("drone {drone} entered SDK mode but sent no state to port {port} within {waited:?} (blocked port or wrong station address?)")]
    NoState {
        /// The drone's configuration id.
        drone: String,
        /// The local state port that stayed silent.
        port: u16,
        /// How long `connect` waited.
        waited: Duration,
    },
    /// A read command's reply did not parse as its value.
    #[error("{0}")]
    Value(#[from] tello::ReplyError),
    /// Stick input had to be paced but was called outside a tokio runtime.
    #[error("no tokio runtime to pace rc commands")]
    NoRuntime,
    /// No configured drone has this id.
    #[error("unknown drone id {0:?}")]
    UnknownDrone(String),
}

/// Timing of the link; the defaults suit a Tello on its own Wi-Fi.
#[derive(Debug, Clone)]
pub struct LinkOptions {
    /// Per-try wait for commands that answer at once (set, read, `command`).
    pub reply_timeout: Duration,
    /// Extra tries for commands that are safe to repeat. Motions are never repeated.
    pub retries: u32,
    /// How long a reply may still arrive after its command gave up; no command is sent meanwhile.
    pub late_window: Duration,
    /// Pause between a reply and the next command. Drones drop commands sent too quickly, and
    /// duplicated replies that arrive within this pause are dropped as stale (DJITelloPy: 0.1 s).
    pub min_gap: Duration,
    /// Minimum interval between `rc` datagrams; faster calls are merged into the latest.
    pub rc_interval: Duration,
    /// Idle time after which the keepalive re-sends the last `rc` (the drone lands after 15 s).
    pub keepalive_after: Duration,
    /// State older than this makes a connected drone [`Connection::Lost`].
    pub state_timeout: Duration,
    /// How long `connect` waits for the first state datagram.
    pub first_state_wait: Duration,
    /// State silence after which a connected drone is sent `command` again (and `streamon` if
    /// video was on), every this often until state returns.
    pub reconnect_after: Duration,
}

impl Default for LinkOptions {
    fn default() -> Self {
        LinkOptions {
            reply_timeout: Duration::from_millis(800),
            retries: 8,
            late_window: Duration::from_millis(1000),
            min_gap: Duration::from_millis(100),
            rc_interval: Duration::from_millis(10),
            keepalive_after: Duration::from_secs(3),
            state_timeout: Duration::from_secs(1),
            first_state_wait: Duration::from_secs(3),
            reconnect_after: Duration::from_secs(3),
        }
    }
}

/// One state datagram with its receive time.
#[derive(Debug, Clone)]
pub struct StateSample {
    /// The parsed state string.
    pub state: State,
    /// When it was received (monotonic clock).
    pub received: Instant,
    /// Receive time as Unix seconds, for recordings.
    pub unix_s: f64,
    /// Number of this datagram in the drone's stream (1 = first).
    pub seq: u64,
}

/// Socket receive tasks, stopped when the last handle to them goes.
struct Tasks(Mutex<Vec<JoinHandle<()>>>);

impl Drop for Tasks {
    fn drop(&mut self) {
        if let Ok(tasks) = self.0.lock() {
            for t in tasks.iter() {
                t.abort();
            }
        }
    }
}

struct RcPacer {
    last: [i32; 4],
    last_sent: Option<Instant>,
    pending: Option<[i32; 4]>,
}

struct Shared {
    cfg: DroneConfig,
    /// The station address the sockets are bound on (state and video arrive there).
    station_ip: IpAddr,
    opts: LinkOptions,
    /// Sends go through a std handle of the command socket: a plain `sendto`, with no async
    /// readiness bookkeeping that could report a writable socket as busy.
    socket: Arc<std::net::UdpSocket>,
    pairing: Mutex<Pairing>,
    counters: Mutex<Counters>,
    state: watch::Sender<Option<StateSample>>,
    slot: tokio::sync::Mutex<()>,
    /// Last datagram sent or reply received, `rc` included: the keepalive's idle clock.
    last_activity: Mutex<Instant>,
    /// Last command (not `rc`) sent or reply received: the next command waits `min_gap` after
    /// it. `rc` must not count, or a position controller streaming sticks would hold every
    /// other command back for ever.
    last_exchange: Mutex<Instant>,
    rc: Mutex<RcPacer>,
    connected_once: AtomicBool,
    speed_cm_s: AtomicI32,
    /// True once `speed x` succeeded: only then is a move's shortest duration known.
    speed_known: AtomicBool,
    /// When a motion's end was last inferred from the state stream (its reply lost).
    inferred_at: Mutex<Option<Instant>>,
    /// Whether video was switched on, so a reconnect switches it on again.
    streaming: AtomicBool,
    last_reconnect: Mutex<Option<Instant>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic elsewhere must not take the link down with it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    fn on_state(&self, bytes: &[u8], at: Instant) {
        match State::parse(bytes) {
            Ok(state) => {
                let mut c = lock(&self.counters);
                c.state(at);
                let seq = c.states;
                drop(c);
                let unix_s = SystemTime::now()
                    .duration_since(SystemTime::UNIX_EPOCH)
                    .map_or(0.0, |d| d.as_secs_f64());
                self.state.send_replace(Some(StateSample {
                    state,
                    received: at,
                    unix_s,
                    seq,
                }));
            }
            Err(_) => lock(&self.counters).malformed_states += 1,
        }
    }

    fn send_datagram(&self, text: &str) -> Result<(), DriverError> {
        let addr = self.cfg.address;
        match self.socket.send_to(text.as_bytes(), addr) {
            Ok(_) => {}
            // A full socket buffer on UDP is rare; treat it as loss, like the air would.
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(source) => return Err(DriverError::Send { addr, source }),
        }
        lock(&self.counters).datagrams_sent += 1;
        let now = Instant::now();
        *lock(&self.last_activity) = now;
        if !text.starts_with("rc ") {
            *lock(&self.last_exchange) = now;
        }
        Ok(())
    }

    /// A reply arrived (or a motion's end was inferred).
    fn exchanged(&self, at: Instant) {
        *lock(&self.last_activity) = at;
        *lock(&self.last_exchange) = at;
    }

    fn send_rc_now(&self, v: [i32; 4], p: &mut RcPacer) -> Result<(), DriverError> {
        self.send_datagram(&format!("rc {} {} {} {}", v[0], v[1], v[2], v[3]))?;
        p.last = v;
        p.last_sent = Some(Instant::now());
        lock(&self.counters).rc_sent += 1;
        Ok(())
    }
}

/// A handle to one drone. Cheap to clone; all clones share the link.
#[derive(Clone)]
pub struct Tello {
    shared: Arc<Shared>,
    _tasks: Arc<Tasks>,
    /// How this drone answers its sticks: what a velocity setpoint is inverted through.
    response: Arc<identify::Response>,
}

/// The station's sockets and every configured drone.
pub struct Swarm {
    drones: Vec<Tello>,
    unrouted: Arc<AtomicU64>,
    _tasks: Arc<Tasks>,
}

impl Swarm {
    /// Binds the station's sockets and sets up a handle per configured drone. Sends nothing.
    pub async fn open(
        station: &StationAddress,
        drones: &[DroneConfig],
        opts: LinkOptions,
    ) -> Result<Swarm, DriverError> {
        let cmd_addr = SocketAddr::new(station.bind, station.command_port);
        let bind_err = |source| DriverError::Bind {
            what: "command",
            addr: cmd_addr,
            source,
        };
        let std_socket = std::net::UdpSocket::bind(cmd_addr).map_err(bind_err)?;
        std_socket.set_nonblocking(true).map_err(bind_err)?;
        let sender = Arc::new(std_socket.try_clone().map_err(bind_err)?);
        let socket = Arc::new(UdpSocket::from_std(std_socket).map_err(bind_err)?);
        let tasks = Arc::new(Tasks(Mutex::new(Vec::new())));
        let unrouted = Arc::new(AtomicU64::new(0));
        let mut routes: HashMap<SocketAddr, Arc<Shared>> = HashMap::new();
        let mut state_routes: HashMap<u16, HashMap<IpAddr, Arc<Shared>>> = HashMap::new();
        let mut handles = Vec::new();
        for d in drones {
            let (state, _) = watch::channel(None);
            // As if the last exchange were `min_gap` ago: the first command goes at once.
            let long_ago = Instant::now()
                .checked_sub(opts.min_gap)
                .unwrap_or_else(Instant::now);
            let shared = Arc::new(Shared {
                cfg: d.clone(),
                station_ip: station.bind,
                opts: opts.clone(),
                socket: sender.clone(),
                pairing: Mutex::new(Pairing::default()),
                counters: Mutex::new(Counters::default()),
                state,
                slot: tokio::sync::Mutex::new(()),
                last_activity: Mutex::new(long_ago),
                last_exchange: Mutex::new(long_ago),
                rc: Mutex::new(RcPacer {
                    last: [0; 4],
                    last_sent: None,
                    pending: None,
                }),
                connected_once: AtomicBool::new(false),
                speed_cm_s: AtomicI32::new(DEFAULT_MOVE_SPEED_CM_S),
                speed_known: AtomicBool::new(false),
                inferred_at: Mutex::new(None),
                streaming: AtomicBool::new(false),
                last_reconnect: Mutex::new(None),
            });
            routes.insert(d.address, shared.clone());
            state_routes
                .entry(d.state_port)
                .or_default()
                .insert(d.address.ip(), shared.clone());
            handles.push(tokio::spawn(keepalive(
                Arc::downgrade(&shared),
                Arc::downgrade(&tasks),
            )));
            // The drone's handle is made below, once every task is registered.
        }
        handles.push(tokio::spawn(receive_replies(
            socket,
            routes.clone(),
            unrouted.clone(),
        )));
        for (port, by_ip) in state_routes {
            let addr = SocketAddr::new(station.bind, port);
            let s = UdpSocket::bind(addr)
                .await
                .map_err(|source| DriverError::Bind {
                    what: "state",
                    addr,
                    source,
                })?;
            handles.push(tokio::spawn(receive_state(s, by_ip, unrouted.clone())));
        }
        lock(&tasks.0).extend(handles);
        let tello_response = Arc::new(identify::Response::tello());
        let drones = drones
            .iter()
            .filter_map(|d| {
                routes.get(&d.address).map(|s| Tello {
                    shared: s.clone(),
                    _tasks: tasks.clone(),
                    response: tello_response.clone(),
                })
            })
            .collect();
        Ok(Swarm {
            drones,
            unrouted,
            _tasks: tasks,
        })
    }

    /// Every configured drone's handle, in the configuration's order.
    pub fn drones(&self) -> &[Tello] {
        &self.drones
    }

    /// The handle of drone `id`.
    pub fn drone(&self, id: &str) -> Result<&Tello, DriverError> {
        self.drones
            .iter()
            .find(|d| d.id() == id)
            .ok_or_else(|| DriverError::UnknownDrone(id.to_string()))
    }

    /// Datagrams from addresses that belong to no configured drone (dropped).
    pub fn unrouted(&self) -> u64 {
        self.unrouted.load(Ordering::Relaxed)
    }
}

/// Until `speed x` is sent, timeouts assume the slow default speed seen in real flights.
const DEFAULT_MOVE_SPEED_CM_S: i32 = 30;

async fn receive_replies(
    socket: Arc<UdpSocket>,
    routes: HashMap<SocketAddr, Arc<Shared>>,
    unrouted: Arc<AtomicU64>,
) {
    let mut buf = vec![0u8; 2048];
    loop {
        let (n, from) = match socket.recv_from(&mut buf).await {
            Ok(r) => r,
            // ICMP errors from an earlier send surface here on some systems; keep listening.
            Err(_) => continue,
        };
        match routes.get(&from) {
            Some(d) => lock(&d.pairing).on_datagram(&buf[..n], Instant::now()),
            None => {
                unrouted.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

async fn receive_state(
    socket: UdpSocket,
    by_ip: HashMap<IpAddr, Arc<Shared>>,
    unrouted: Arc<AtomicU64>,
) {
    let mut buf = vec![0u8; 2048];
    loop {
        let (n, from) = match socket.recv_from(&mut buf).await {
            Ok(r) => r,
            Err(_) => continue,
        };
        let at = Instant::now();
        match by_ip.get(&from.ip()) {
            Some(d) => d.on_state(&buf[..n], at),
            None => {
                unrouted.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

async fn keepalive(shared: Weak<Shared>, tasks: Weak<Tasks>) {
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    loop {
        tick.tick().await;
        let Some(s) = shared.upgrade() else { return };
        if !s.connected_once.load(Ordering::Relaxed) {
            continue;
        }
        // State silence: enter SDK mode again (a rebooted drone, a long outage), in the background
        // so the keepalive goes on.
        let silent = lock(&s.counters)
            .last_state()
            .is_none_or(|t| t.elapsed() > s.opts.reconnect_after);
        let due = lock(&s.last_reconnect).is_none_or(|t| t.elapsed() > s.opts.reconnect_after);
        if silent && due {
            if let Some(tasks) = tasks.upgrade() {
                *lock(&s.last_reconnect) = Some(Instant::now());
                let drone = Tello {
                    shared: s.clone(),
                    _tasks: tasks,
                    response: Arc::new(identify::Response::tello()),
                };
                tokio::spawn(async move {
                    if drone
                        .request(&Command::Command)
                        .await
                        .is_ok_and(|r| r.is_success())
                    {
                        lock(&drone.shared.counters).reconnects += 1;
                        if drone.shared.streaming.load(Ordering::Relaxed) {
                            let _ = drone.request(&Command::StreamOn).await;
                        }
                    }
                });
            }
        }
        let idle = lock(&s.last_activity).elapsed();
        if idle < s.opts.keepalive_after {
            continue;
        }
        // Only between commands: a running command already holds off the watchdog.
        let Ok(_slot) = s.slot.try_lock() else {
            continue;
        };
        if lock(&s.pairing).orphans_until(Instant::now()).is_some() {
            continue;
        }
        let mut p = lock(&s.rc);
        let last = p.last;
        if s.send_rc_now(last, &mut p).is_ok() {
            lock(&s.counters).keepalives += 1;
        }
    }
}

impl Tello {
    /// This handle, flying velocity setpoints through another stick response (a simulated
    /// drone with the ideal response, a Tello identified on its own flights). The link is shared.
    pub fn with_response(&self, response: identify::Response) -> Tello {
        Tello {
            response: Arc::new(response),
            ..self.clone()
        }
    }

    /// The stick response velocity setpoints are inverted through.
    pub fn response(&self) -> &identify::Response {
        &self.response
    }

    /// The configuration's id.
    pub fn id(&self) -> &str {
        &self.shared.cfg.id
    }

    /// The configuration it was opened with.
    pub fn config(&self) -> &DroneConfig {
        &self.shared.cfg
    }

    /// The station's local address (where the drone's state and video arrive).
    pub fn station_ip(&self) -> IpAddr {
        self.shared.station_ip
    }

    /// The SDK version the configuration says the drone speaks.
    pub fn sdk(&self) -> Sdk {
        self.shared.cfg.sdk
    }

    /// Enters SDK mode (`command`), moves the state and video ports where the config says (SDK
    /// 3.0 `port`), and waits for the first state datagram.
    pub async fn connect(&self) -> Result<(), DriverError> {
        self.execute(&Command::Command).await?;
        let cfg = &self.shared.cfg;
        if cfg.sdk >= Sdk::V3_0
            && (cfg.state_port != DEFAULT_STATE_PORT || cfg.video_port != DEFAULT_VIDEO_PORT)
        {
            self.execute(&Command::Port {
                state_port: cfg.state_port.into(),
                video_port: cfg.video_port.into(),
            })
            .await?;
        }
        self.shared.connected_once.store(true, Ordering::Relaxed);
        let mut rx = self.shared.state.subscribe();
        let wait = self.shared.opts.first_state_wait;
        let got = tokio::time::timeout(wait, rx.wait_for(|s| s.is_some())).await;
        match got {
            Ok(Ok(_)) => Ok(()),
            _ => Err(DriverError::NoState {
                drone: self.id().to_string(),
                port: cfg.state_port,
                waited: wait,
            }),
        }
    }

    /// Applies the drone's argument rules before anything is sent, and counts the command.
    fn accept(&self, cmd: &Command) -> Result<(), DriverError> {
        cmd.check(self.shared.cfg.sdk)
            .map_err(|source| DriverError::Invalid {
                command: cmd.to_string(),
                source,
            })?;
        lock(&self.shared.counters).commands += 1;
        Ok(())
    }

    /// Sends one command and returns its reply; `None` for commands the drone never answers
    /// (`rc`, `emergency`, `reboot`). Arguments are checked first: a bad one is a
    /// [`DriverError::Invalid`] and nothing is sent.
    pub async fn send(&self, cmd: &Command) -> Result<Option<Reply>, DriverError> {
        let s = &self.shared;
        self.accept(cmd)?;
        if let Command::Rc {
            left_right,
            forward_back,
            up_down,
            yaw,
        } = *cmd
        {
            self.pace_rc([left_right, forward_back, up_down, yaw])?;
            return Ok(None);
        }
        if cmd.expects_no_reply() {
            // Emergency must not wait behind a running command.
            s.send_datagram(&cmd.to_string())?;
            return Ok(None);
        }
        if *cmd == Command::Stop && lock(&s.pairing).motion_pending() {
            return self.stop_during_motion().await.map(Some);
        }
        self.request(cmd).await.map(Some)
    }

    /// The command path of everything that gets a reply: one outstanding, retries for what is
    /// safe to repeat, timeouts that fit.
    async fn request(&self, cmd: &Command) -> Result<Reply, DriverError> {
        let s = &self.shared;
        let _slot = s.slot.lock().await;
        // A drone still finishing a motion whose end we inferred refuses with `error Not
        // joystick`: the command was not carried out, so it is safe to send it again shortly.
        let mut tries_left = 10;
        loop {
            self.quiesce().await;
            let reply = if cmd.is_motion() {
                self.motion_once(cmd).await?
            } else {
                self.request_once(cmd).await?
            };
            let busy = reply == Reply::Error(tello::ErrorReason::NotJoystick);
            let recent =
                lock(&s.inferred_at).is_some_and(|t| t.elapsed() < Duration::from_secs(10));
            tries_left -= 1;
            if !(busy && recent) || tries_left == 0 {
                return Ok(reply);
            }
            lock(&s.counters).busy_retries += 1;
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }

    /// One command that answers at once (not a motion: see [`Tello::motion_once`]), sent up to
    /// `1 + retries` times if safe to repeat.
    async fn request_once(&self, cmd: &Command) -> Result<Reply, DriverError> {
        let s = &self.shared;
        let expect = if matches!(cmd, Command::Query(_)) {
            Expect::Value
        } else {
            Expect::Ack
        };
        let tries = if cmd.is_idempotent() {
            1 + s.opts.retries
        } else {
            1
        };
        let per_try = self.timeout_for(cmd);
        let text = cmd.to_string();
        let mut rx = lock(&s.pairing).begin(expect, false);
        let started = Instant::now();
        for attempt in 0..tries {
            {
                let mut c = lock(&s.counters);
                c.expecting_reply += 1;
                if attempt > 0 {
                    c.retries += 1;
                }
            }
            s.send_datagram(&text)?;
            let sent = Instant::now();
            match tokio::time::timeout(per_try, &mut rx).await {
                Ok(Ok(Answer::Reply(reply))) => {
                    let now = Instant::now();
                    lock(&s.counters).rtt(now - sent);
                    if attempt > 0 {
                        // Earlier tries may still be answered: absorb those replies.
                        lock(&s.pairing).expect_late(expect, attempt, now + s.opts.late_window);
                    }
                    if let (Command::Speed { speed_cm_s }, true) = (cmd, reply.is_success()) {
                        s.speed_cm_s.store(*speed_cm_s, Ordering::Relaxed);
                        s.speed_known.store(true, Ordering::Relaxed);
                    }
                    if reply.is_success() && matches!(cmd, Command::StreamOn | Command::StreamOff) {
                        s.streaming
                            .store(*cmd == Command::StreamOn, Ordering::Relaxed);
                    }
                    s.exchanged(now);
                    return Ok(reply);
                }
                Ok(Ok(Answer::Cancelled)) => return Err(DriverError::Cancelled { command: text }),
                // The pairing never drops a sender it holds; treat it as a timeout all the same.
                Ok(Err(_)) | Err(_) => {}
            }
        }
        lock(&s.pairing).abandon(Instant::now() + s.opts.late_window);
        lock(&s.counters).timeouts += 1;
        Err(DriverError::Timeout {
            drone: self.id().to_string(),
            command: text,
            attempts: tries,
            waited: started.elapsed(),
        })
    }

    /// A motion: sent once, then the reply awaited while the state stream is watched. If the
    /// stream shows for long enough that the drone never started it, the command was lost and is
    /// sent again (it was not performed); if the drone moved and came to rest but the reply was
    /// lost, the motion is taken as done and the late reply, should it come, is absorbed.
    async fn motion_once(&self, cmd: &Command) -> Result<Reply, DriverError> {
        let s = &self.shared;
        let text = cmd.to_string();
        let mut states = s.state.subscribe();
        // Never send a motion into a silent link: it would be lost, and the silence would hide
        // what the drone did. Wait (a while) for the state stream to be fresh.
        let fresh = |st: &Option<StateSample>| {
            st.as_ref()
                .is_some_and(|x| x.received.elapsed() < Duration::from_millis(400))
        };
        if states.borrow().is_some() && !fresh(&states.borrow()) {
            let wait_until = Instant::now() + Duration::from_secs(5);
            while !fresh(&states.borrow()) && Instant::now() < wait_until {
                let _ = tokio::time::timeout(Duration::from_millis(100), states.changed()).await;
            }
        }
        let baseline = states.borrow_and_update().clone().map(|b| b.state);
        let mut rx = lock(&s.pairing).begin(Expect::Ack, true);
        let started_at = Instant::now();
        // Without a known speed, assume the fastest a Tello moves (100 cm/s).
        let speed = if s.speed_known.load(Ordering::Relaxed) {
            f64::from(s.speed_cm_s.load(Ordering::Relaxed))
        } else {
            100.0
        };
        let mut watch = MotionWatch::new(cmd, baseline, speed, 1 + s.opts.retries);
        let timed_out = |command: String, attempts: u32| DriverError::Timeout {
            drone: self.id().to_string(),
            command,
            attempts,
            waited: started_at.elapsed(),
        };
        // Each send gets the whole time the motion may take.
        let mut deadline = started_at + self.timeout_for(cmd);
        loop {
            if watch.send_due(Instant::now()) {
                if watch.sends() > 0 {
                    lock(&s.counters).lost_motions_resent += 1;
                }
                lock(&s.counters).expecting_reply += 1;
                s.send_datagram(&text)?;
                let now = Instant::now();
                watch.sent(now);
                deadline = now + self.timeout_for(cmd);
            }
            tokio::select! {
                r = &mut rx => {
                    return match r {
                        Ok(Answer::Reply(reply)) => {
                            if watch.sends() > 1 {
                                let until = Instant::now() + s.opts.late_window;
                                lock(&s.pairing).expect_late(Expect::Ack, watch.sends() - 1, until);
                            }
                            s.exchanged(Instant::now());
                            Ok(reply)
                        }
                        Ok(Answer::Cancelled) => Err(DriverError::Cancelled { command: text }),
                        Err(_) => Err(timed_out(text, watch.sends())),
                    };
                }
                changed = states.changed() => {
                    if changed.is_err() {
                        continue;
                    }
                    let Some(sample) = states.borrow_and_update().clone() else { continue };
                    match watch.observe(sample.received, &sample.state) {
                        Observed::Waiting => {}
                        Observed::Hidden => lock(&s.counters).hidden_motions += 1,
                        Observed::Done => {
                            // Moved, then held still: done, though its `ok` was lost.
                            lock(&s.pairing).abandon(Instant::now() + s.opts.late_window);
                            lock(&s.counters).inferred_completions += 1;
                            *lock(&s.inferred_at) = Some(Instant::now());
                            s.exchanged(Instant::now());
                            return Ok(Reply::Ok);
                        }
                    }
                }
                _ = tokio::time::sleep_until(deadline.into()) => {
                    let late = s.opts.late_window.max(self.timeout_for(cmd) / 2);
                    lock(&s.pairing).abandon(Instant::now() + late);
                    lock(&s.counters).timeouts += 1;
                    return Err(timed_out(text, watch.sends()));
                }
            }
        }
    }

    /// Sends a command and requires a success reply.
    pub async fn execute(&self, cmd: &Command) -> Result<(), DriverError> {
        match self.send(cmd).await? {
            None => Ok(()),
            Some(r) if r.is_success() => Ok(()),
            Some(r) => Err(DriverError::Refused {
                drone: self.id().to_string(),
                command: cmd.to_string(),
                reply: r.to_string(),
            }),
        }
    }

    /// Sends a read command and reads its value.
    pub async fn query(&self, q: Query) -> Result<QueryValue, DriverError> {
        let cmd = Command::Query(q);
        self.accept(&cmd)?;
        let reply = self.request(&cmd).await?;
        Ok(q.parse_value(&reply)?)
    }

    /// `takeoff`; returns once the drone answers (hovering).
    pub async fn takeoff(&self) -> Result<(), DriverError> {
        self.execute(&Command::Takeoff).await
    }

    /// `land`; returns once the drone answers (on the ground).
    pub async fn land(&self) -> Result<(), DriverError> {
        self.execute(&Command::Land).await
    }

    /// `emergency`: motors off at once. Sent without waiting behind a running command; the
    /// drone does not answer it.
    pub async fn emergency(&self) -> Result<(), DriverError> {
        self.execute(&Command::Emergency).await
    }

    /// Flies `distance_cm` (cm) in `direction`; returns when the motion is done.
    pub async fn move_by(&self, direction: Direction, distance_cm: i32) -> Result<(), DriverError> {
        self.execute(&Command::Move {
            direction,
            distance_cm,
        })
        .await
    }

    /// Turns `angle_deg` degrees clockwise or counter-clockwise; returns when the turn is done.
    pub async fn rotate(&self, rotation: Rotation, angle_deg: i32) -> Result<(), DriverError> {
        self.execute(&Command::Rotate {
            rotation,
            angle_deg,
        })
        .await
    }

    /// Stick input (each -100..=100), sent without waiting. Calls faster than
    /// [`LinkOptions::rc_interval`] are merged: the latest values go out when the interval ends.
    pub fn rc(
        &self,
        left_right: i32,
        forward_back: i32,
        up_down: i32,
        yaw: i32,
    ) -> Result<(), DriverError> {
        let cmd = Command::Rc {
            left_right,
            forward_back,
            up_down,
            yaw,
        };
        self.accept(&cmd)?;
        self.pace_rc([left_right, forward_back, up_down, yaw])
    }

    fn pace_rc(&self, v: [i32; 4]) -> Result<(), DriverError> {
        let s = &self.shared;
        let mut p = lock(&s.rc);
        let due = p.last_sent.map(|t| t + s.opts.rc_interval);
        match due {
            Some(due) if due > Instant::now() => {
                let armed = p.pending.is_some();
                p.pending = Some(v);
                if !armed {
                    let handle = tokio::runtime::Handle::try_current()
                        .map_err(|_| DriverError::NoRuntime)?;
                    let weak = Arc::downgrade(s);
                    handle.spawn(async move {
                        tokio::time::sleep_until(due.into()).await;
                        if let Some(s) = weak.upgrade() {
                            let mut p = lock(&s.rc);
                            if let Some(v) = p.pending.take() {
                                let _ = s.send_rc_now(v, &mut p);
                            }
                        }
                    });
                }
                Ok(())
            }
            _ => s.send_rc_now(v, &mut p),
        }
    }

    async fn stop_during_motion(&self) -> Result<Reply, DriverError> {
        let s = &self.shared;
        let mut rx = lock(&s.pairing).begin_stop();
        let tries = 1 + s.opts.retries;
        for attempt in 0..tries {
            lock(&s.counters).expecting_reply += 1;
            if attempt > 0 {
                lock(&s.counters).retries += 1;
            }
            s.send_datagram("stop")?;
            if let Ok(Ok(Answer::Reply(r))) =
                tokio::time::timeout(s.opts.reply_timeout, &mut rx).await
            {
                return Ok(r);
            }
        }
        lock(&s.pairing).abandon_stop(Instant::now() + s.opts.late_window);
        lock(&s.counters).timeouts += 1;
        Err(DriverError::Timeout {
            drone: self.id().to_string(),
            command: "stop".into(),
            attempts: tries,
            waited: s.opts.reply_timeout * tries,
        })
    }

    /// Waits until no earlier command can still be answered and the minimum gap has passed.
    async fn quiesce(&self) {
        let s = &self.shared;
        loop {
            let now = Instant::now();
            let orphans = lock(&s.pairing).orphans_until(now);
            let gap = *lock(&s.last_exchange) + s.opts.min_gap;
            let until = orphans.map_or(gap, |o| o.max(gap));
            if until <= now {
                return;
            }
            // Re-check soon: a late reply may end the wait early.
            tokio::time::sleep_until((until.min(now + Duration::from_millis(20))).into()).await;
        }
    }

    /// How long to wait for a command's reply: instant commands get `reply_timeout`, motions the
    /// time the manoeuvre takes at the known speed, doubled, plus margin.
    fn timeout_for(&self, cmd: &Command) -> Duration {
        let speed = f64::from(self.shared.speed_cm_s.load(Ordering::Relaxed).max(10));
        let secs = |s: f64| Duration::from_secs_f64(s);
        let path = |p: [i32; 3]| p.iter().map(|c| f64::from(*c).powi(2)).sum::<f64>().sqrt();
        match cmd {
            Command::Takeoff | Command::ThrowFly => secs(20.0),
            Command::Land => secs(15.0),
            Command::Move { distance_cm, .. } => secs(5.0 + 2.0 * f64::from(*distance_cm) / speed),
            Command::Rotate { angle_deg, .. } => secs(5.0 + 2.0 * f64::from(*angle_deg) / 45.0),
            Command::Flip(_) => secs(10.0),
            Command::Go {
                x_cm,
                y_cm,
                z_cm,
                speed_cm_s,
                ..
            } => secs(5.0 + 2.0 * path([*x_cm, *y_cm, *z_cm]) / f64::from((*speed_cm_s).max(10))),
            Command::Curve {
                p1_cm,
                p2_cm,
                speed_cm_s,
                ..
            } => {
                let chord = path(*p1_cm)
                    + path([
                        p2_cm[0] - p1_cm[0],
                        p2_cm[1] - p1_cm[1],
                        p2_cm[2] - p1_cm[2],
                    ]);
                // An arc is at most pi/2 times its two chords.
                secs(5.0 + 2.0 * 1.6 * chord / f64::from((*speed_cm_s).max(10)))
            }
            Command::Jump {
                p_cm, speed_cm_s, ..
            } => secs(15.0 + 2.0 * path(*p_cm) / f64::from((*speed_cm_s).max(10))),
            Command::MotorOn | Command::MotorOff => secs(5.0),
            _ => self.shared.opts.reply_timeout,
        }
    }

    /// The latest state datagram, if any arrived.
    pub fn state(&self) -> Option<StateSample> {
        self.shared.state.borrow().clone()
    }

    /// Sees every state datagram as it arrives.
    pub fn watch_state(&self) -> watch::Receiver<Option<StateSample>> {
        self.shared.state.subscribe()
    }

    /// Where the link stands: lost once state is older than [`LinkOptions::state_timeout`].
    pub fn connection(&self) -> Connection {
        let s = &self.shared;
        if !s.connected_once.load(Ordering::Relaxed) {
            return Connection::Disconnected;
        }
        match lock(&s.counters).last_state() {
            Some(t) if t.elapsed() <= s.opts.state_timeout => Connection::Connected,
            Some(_) => Connection::Lost,
            // Answered `command` but no state yet: `connect` is still waiting for the first, and
            // a link that never carried state was never lost.
            None => Connection::Disconnected,
        }
    }

    /// The link's counters and timings now.
    pub fn stats(&self) -> LinkStats {
        let pairing = lock(&self.shared.pairing).counts;
        let connection = self.connection();
        lock(&self.shared.counters).snapshot(pairing, connection, Instant::now())
    }
}
