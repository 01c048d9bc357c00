//! The Parrot Anafi driver: ARSDK over the network, as a [`drone::Drone`].
//!
//! `connect` does the JSON handshake on TCP 44444, then talks UDP: commands with ack are sent
//! on buffer 11 (emergency on 12) and sent again with the same sequence number until
//! acknowledged, so the drone, which drops a number it has seen, never performs one twice;
//! events are acknowledged and taken once; pings are answered and sent every second. Five
//! seconds without a frame is a lost link (the drone then hovers): the driver keeps
//! handshaking again until it answers.
//!
//! The Anafi is piloted by attitude (PCMD: roll, pitch, yaw rate and climb rate as percentages
//! of its maxima), so a body-velocity setpoint goes through an inner velocity loop here: a
//! feedforward from the setpoint plus a proportional term on the drone's own speed estimate
//! (SpeedChanged, turned into the body frame with its heading), sent at 20 Hz as ARSDK's own
//! controller does. A zero setpoint releases the sticks: the drone brakes and holds.

use crate::DriverError;
use anafi::ardrone3::{piloting, piloting_state, speed_settings_state};
use anafi::common::{common as common_cmd, common_state, settings};
use anafi::frame::{self, BufferId, DataType};
use anafi::handshake::{ConnectRequest, ConnectResponse};
use anafi::message::{self, Message};
use config::AnafiConfig;
use drone::{
    Connection, Drone, DroneError, DroneFuture, Family, LinkStats, Telemetry, TelemetrySample,
    VideoSource,
};
use geometry::BodyVelocity;
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;

/// Silence after which the link is lost (the drone's own rule).
const LINK_TIMEOUT: Duration = Duration::from_secs(5);
const ACK_TIMEOUT: Duration = Duration::from_millis(150);
const ACK_TRIES: u32 = 20;
const PCMD_PERIOD: Duration = Duration::from_millis(50);
/// Inner velocity loop: stick fraction per m/s of setpoint, and per m/s of error.
const FEEDFORWARD_PER_M_S: f64 = 0.1;
const GAIN_PER_M_S: f64 = 0.5;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Debug, Default, Clone, Copy)]
struct Sensed {
    attitude_rad: [f64; 3],
    speed_ned_m_s: [f64; 3],
    altitude_m: f64,
    battery_pct: i32,
}

#[derive(Debug, Default)]
struct Counters {
    commands: u64,
    datagrams_sent: u64,
    retries: u64,
    timeouts: u64,
    acks: u64,
    malformed: u64,
    events: u64,
    pcmd_sent: u64,
    reconnects: u64,
    rtt_ms: Vec<f64>,
    event_times: std::collections::VecDeque<Instant>,
}

struct Shared {
    cfg: AnafiConfig,
    socket: UdpSocket,
    c2d: Mutex<Option<SocketAddr>>,
    seq: Mutex<[u8; 256]>,
    last_in: Mutex<[Option<u8>; 256]>,
    waiting: Mutex<HashMap<(u8, u8), oneshot::Sender<()>>>,
    sensed: Mutex<Sensed>,
    telemetry: watch::Sender<Option<TelemetrySample>>,
    flying: watch::Sender<Option<piloting_state::FlyingStateChangedState>>,
    all_states: watch::Sender<u32>,
    setpoint: Mutex<BodyVelocity>,
    max_vertical_m_s: Mutex<f64>,
    max_yaw_deg_s: Mutex<f64>,
    counters: Mutex<Counters>,
    last_heard: Mutex<Option<Instant>>,
    connected_once: AtomicBool,
    tasks: Mutex<Vec<JoinHandle<()>>>,
}

impl Drop for Shared {
    fn drop(&mut self) {
        for t in lock(&self.tasks).iter() {
            t.abort();
        }
    }
}

/// A handle to one Anafi. Cheap to clone; all clones share the link.
#[derive(Clone)]
pub struct Anafi {
    shared: Arc<Shared>,
    response: Arc<identify::Response>,
}

/// The velocity response the flight controller designs on: the inner loop above with the
/// drone's tilt lag. Assumed, not identified (no Anafi flight logs are at hand): 0.2 s before it
/// answers, then a 0.6 s first-order approach; setpoints up to 1 m/s and 90 deg/s.
pub fn assumed_response() -> identify::Response {
    let axis = |full: f64| identify::AxisResponse {
        delay_s: 0.2,
        tau_s: 0.6,
        deadband: 0.0,
        gain: [full / 100.0, 0.0],
    };
    identify::Response {
        from: vec!["assumed: Anafi inner velocity loop".into()],
        forward: axis(1.0),
        lateral: axis(1.0),
        yaw: axis(90.0),
        vertical: axis(1.0),
        pitch: identify::TiltResponse {
            delay_s: 0.0,
            deg_per_unit: 0.0,
        },
        roll: identify::TiltResponse {
            delay_s: 0.0,
            deg_per_unit: 0.0,
        },
        hover: identify::HoverNoise {
            velocity_std_m_s: 0.0,
            drift_m_s: 0.0,
            tof_std_m: 0.0,
        },
    }
}

impl Anafi {
    /// Binds the data socket; sends nothing.
    pub async fn open(cfg: AnafiConfig) -> Result<Anafi, DriverError> {
        let addr = SocketAddr::new(cfg.bind, 0);
        let socket = UdpSocket::bind(addr)
            .await
            .map_err(|source| DriverError::Bind {
                what: "Anafi data",
                addr,
                source,
            })?;
        let shared = Arc::new(Shared {
            cfg,
            socket,
            c2d: Mutex::new(None),
            seq: Mutex::new([0; 256]),
            last_in: Mutex::new([None; 256]),
            waiting: Mutex::new(HashMap::new()),
            sensed: Mutex::new(Sensed::default()),
            telemetry: watch::channel(None).0,
            flying: watch::channel(None).0,
            all_states: watch::channel(0).0,
            setpoint: Mutex::new(BodyVelocity::HOVER),
            max_vertical_m_s: Mutex::new(1.0),
            max_yaw_deg_s: Mutex::new(90.0),
            counters: Mutex::new(Counters::default()),
            last_heard: Mutex::new(None),
            connected_once: AtomicBool::new(false),
            tasks: Mutex::new(Vec::new()),
        });
        let weak = Arc::downgrade(&shared);
        lock(&shared.tasks).push(tokio::spawn(receive(weak)));
        Ok(Anafi {
            shared,
            response: Arc::new(assumed_response()),
        })
    }

    /// The configuration it was opened with.
    pub fn config(&self) -> &AnafiConfig {
        &self.shared.cfg
    }

    /// The flying state the drone last reported.
    pub fn flying_state(&self) -> Option<piloting_state::FlyingStateChangedState> {
        *self.shared.flying.borrow()
    }

    async fn handshake(&self) -> Result<(), DriverError> {
        let s = &self.shared;
        let addr = SocketAddr::new(s.cfg.address, anafi::handshake::PORT);
        let local = s
            .socket
            .local_addr()
            .map_err(|source| DriverError::Send { addr, source })?;
        let timeout = |what: &str| DriverError::Timeout {
            drone: s.cfg.id.clone(),
            command: what.into(),
            attempts: 1,
            waited: Duration::from_secs(5),
        };
        // From the data socket's address: the drone answers UDP to where the handshake came from.
        let tcp_socket = match s.cfg.bind {
            IpAddr::V4(_) => tokio::net::TcpSocket::new_v4(),
            IpAddr::V6(_) => tokio::net::TcpSocket::new_v6(),
        }
        .and_then(|t| t.bind(SocketAddr::new(s.cfg.bind, 0)).map(|()| t))
        .map_err(|source| DriverError::Bind {
            what: "Anafi handshake",
            addr: SocketAddr::new(s.cfg.bind, 0),
            source,
        })?;
        let mut tcp: TcpStream =
            tokio::time::timeout(Duration::from_secs(5), tcp_socket.connect(addr))
                .await
                .map_err(|_| timeout("handshake"))?
                .map_err(|source| DriverError::Send { addr, source })?;
        let req = ConnectRequest {
            d2c_port: local.port(),
            controller_name: "airswarm".into(),
            controller_type: "desktop".into(),
            device_id: None,
            qos_mode: Some(0),
            proto_v_min: Some(1),
            proto_v_max: Some(1),
        };
        tcp.write_all(&req.to_bytes())
            .await
            .map_err(|source| DriverError::Send { addr, source })?;
        let mut buf = vec![0u8; 4096];
        let n = tokio::time::timeout(Duration::from_secs(5), tcp.read(&mut buf))
            .await
            .map_err(|_| timeout("handshake"))?
            .map_err(|source| DriverError::Send { addr, source })?;
        let (_, port) = ConnectResponse::parse(&buf[..n]).map_err(|e| DriverError::Refused {
            drone: s.cfg.id.clone(),
            command: "handshake".into(),
            reply: e.to_string(),
        })?;
        *lock(&s.c2d) = Some(SocketAddr::new(s.cfg.address, port));
        *lock(&s.last_in) = [None; 256];
        *lock(&s.last_heard) = Some(Instant::now());
        Ok(())
    }

    /// Handshake, the drone's states and settings, then the ping, PCMD and watchdog tasks.
    pub async fn connect(&self) -> Result<(), DriverError> {
        self.handshake().await?;
        let first = !self.shared.connected_once.swap(true, Ordering::Relaxed);
        if first {
            let weak = Arc::downgrade(&self.shared);
            let mut tasks = lock(&self.shared.tasks);
            tasks.push(tokio::spawn(pilot(weak.clone())));
            tasks.push(tokio::spawn(keep_alive(weak, self.response.clone())));
        }
        let mut states = self.shared.all_states.subscribe();
        let before = *states.borrow_and_update();
        self.send_acked(
            &common_cmd::AllStates.encode(),
            BufferId::C2D_ACK,
            "AllStates",
        )
        .await?;
        let _ = tokio::time::timeout(Duration::from_secs(5), async {
            while *states.borrow_and_update() == before {
                if states.changed().await.is_err() {
                    break;
                }
            }
        })
        .await;
        self.send_acked(
            &settings::AllSettings.encode(),
            BufferId::C2D_ACK,
            "AllSettings",
        )
        .await?;
        Ok(())
    }

    /// Sends a command with ack and waits for the acknowledgement, sending the same frame
    /// again (same sequence number: the drone takes it once) until it comes.
    async fn send_acked(&self, payload: &[u8], buffer: u8, what: &str) -> Result<(), DriverError> {
        let seq = next_seq(&self.shared, buffer);
        let (tx, mut rx) = oneshot::channel();
        lock(&self.shared.waiting).insert((buffer, seq), tx);
        lock(&self.shared.counters).commands += 1;
        let started = Instant::now();
        for attempt in 0..ACK_TRIES {
            if attempt > 0 {
                lock(&self.shared.counters).retries += 1;
            }
            send_frame(&self.shared, DataType::WithAck, buffer, seq, payload)?;
            if let Ok(r) = tokio::time::timeout(ACK_TIMEOUT, &mut rx).await {
                if r.is_ok() {
                    let ms = started.elapsed().as_secs_f64() * 1000.0;
                    let mut c = lock(&self.shared.counters);
                    c.acks += 1;
                    if c.rtt_ms.len() == 256 {
                        c.rtt_ms.remove(0);
                    }
                    c.rtt_ms.push(ms);
                    return Ok(());
                }
                break;
            }
        }
        lock(&self.shared.waiting).remove(&(buffer, seq));
        lock(&self.shared.counters).timeouts += 1;
        Err(DriverError::Timeout {
            drone: self.shared.cfg.id.clone(),
            command: what.into(),
            attempts: ACK_TRIES,
            waited: started.elapsed(),
        })
    }

    /// Sends any ARSDK command on the buffer its XML names; one with ack returns once the
    /// drone acknowledged it (sent again until then, under the same number).
    pub async fn send<M: Message>(&self, m: &M) -> Result<(), DriverError> {
        let payload = m.encode();
        match M::BUFFER {
            message::Buffer::NonAck => {
                let seq = next_seq(&self.shared, BufferId::C2D_NOACK);
                lock(&self.shared.counters).commands += 1;
                send_frame(
                    &self.shared,
                    DataType::NoAck,
                    BufferId::C2D_NOACK,
                    seq,
                    &payload,
                )
            }
            message::Buffer::Ack => self.send_acked(&payload, BufferId::C2D_ACK, M::NAME).await,
            message::Buffer::HighPrio => {
                self.send_acked(&payload, BufferId::C2D_EMERGENCY, M::NAME)
                    .await
            }
        }
    }

    async fn wait_flying(
        &self,
        what: &str,
        done: impl Fn(piloting_state::FlyingStateChangedState) -> bool,
        within: Duration,
    ) -> Result<(), DriverError> {
        let mut rx = self.shared.flying.subscribe();
        let started = Instant::now();
        let r = tokio::time::timeout(within, async {
            loop {
                if rx.borrow_and_update().is_some_and(&done) {
                    return;
                }
                if rx.changed().await.is_err() {
                    return;
                }
            }
        })
        .await;
        match r {
            Ok(()) if rx.borrow().is_some_and(&done) => Ok(()),
            _ => Err(DriverError::Timeout {
                drone: self.shared.cfg.id.clone(),
                command: what.into(),
                attempts: 1,
                waited: started.elapsed(),
            }),
        }
    }

    /// Sends TakeOff and waits (up to 20 s) until the drone reports hovering or flying.
    pub async fn takeoff(&self) -> Result<(), DriverError> {
        use piloting_state::FlyingStateChangedState as S;
        self.send_acked(&piloting::TakeOff.encode(), BufferId::C2D_ACK, "TakeOff")
            .await?;
        self.wait_flying(
            "TakeOff",
            |s| matches!(s, S::Hovering | S::Flying),
            Duration::from_secs(20),
        )
        .await
    }

    /// Zeroes the setpoint, sends Landing and waits (up to 30 s) until the drone reports landed.
    pub async fn land(&self) -> Result<(), DriverError> {
        use piloting_state::FlyingStateChangedState as S;
        *lock(&self.shared.setpoint) = BodyVelocity::HOVER;
        self.send_acked(&piloting::Landing.encode(), BufferId::C2D_ACK, "Landing")
            .await?;
        self.wait_flying("Landing", |s| s == S::Landed, Duration::from_secs(30))
            .await
    }

    /// Zeroes the setpoint and sends Emergency (motors off) on the emergency buffer; returns
    /// once it is acknowledged.
    pub async fn emergency(&self) -> Result<(), DriverError> {
        *lock(&self.shared.setpoint) = BodyVelocity::HOVER;
        self.send_acked(
            &piloting::Emergency.encode(),
            BufferId::C2D_EMERGENCY,
            "Emergency",
        )
        .await
    }

    /// Flies a relative move with the drone's own position loop: forward, right, down (m),
    /// clockwise (rad); returns once it says it is done.
    pub async fn move_by(
        &self,
        forward_m: f32,
        right_m: f32,
        down_m: f32,
        clockwise_rad: f32,
    ) -> Result<(), DriverError> {
        use piloting_state::FlyingStateChangedState as S;
        let m = piloting::MoveBy {
            d_x: forward_m,
            d_y: right_m,
            d_z: down_m,
            d_psi: clockwise_rad,
        };
        self.send_acked(&m.encode(), BufferId::C2D_ACK, "moveBy")
            .await?;
        let mut rx = self.shared.flying.subscribe();
        // It flies (state "flying") and is done when it hovers again.
        let _ = tokio::time::timeout(Duration::from_secs(2), async {
            while rx.borrow_and_update().is_some_and(|s| s == S::Hovering) {
                if rx.changed().await.is_err() {
                    break;
                }
            }
        })
        .await;
        self.wait_flying("moveBy", |s| s == S::Hovering, Duration::from_secs(60))
            .await
    }

    /// Where the link stands: lost after 5 s without a frame.
    pub fn connection(&self) -> Connection {
        if !self.shared.connected_once.load(Ordering::Relaxed) {
            return Connection::Disconnected;
        }
        match *lock(&self.shared.last_heard) {
            Some(t) if t.elapsed() <= LINK_TIMEOUT => Connection::Connected,
            _ => Connection::Lost,
        }
    }

    /// The link's counters and timings (the Tello-only motion counters stay zero).
    pub fn stats(&self) -> LinkStats {
        let c = lock(&self.shared.counters);
        let mut sorted = c.rtt_ms.clone();
        sorted.sort_by(f64::total_cmp);
        let now = Instant::now();
        let recent: Vec<&Instant> = c
            .event_times
            .iter()
            .filter(|t| now.duration_since(**t) <= Duration::from_secs(2))
            .collect();
        let rate = match (recent.first(), recent.last()) {
            (Some(a), Some(b)) if recent.len() > 1 && b > a => {
                (recent.len() - 1) as f64 / b.duration_since(**a).as_secs_f64()
            }
            _ => 0.0,
        };
        let sent = c.acks + c.timeouts;
        LinkStats {
            connection: self.connection(),
            commands: c.commands,
            datagrams_sent: c.datagrams_sent,
            retries: c.retries,
            timeouts: c.timeouts,
            replies: c.acks,
            malformed_replies: c.malformed,
            rc_sent: c.pcmd_sent,
            reconnects: c.reconnects,
            reply_loss: if sent > 0 {
                c.timeouts as f64 / sent as f64
            } else {
                0.0
            },
            rtt_last_ms: c.rtt_ms.last().copied(),
            rtt_mean_ms: (!sorted.is_empty())
                .then(|| sorted.iter().sum::<f64>() / sorted.len() as f64),
            rtt_p50_ms: geometry::stats::median(&mut sorted),
            rtt_max_ms: sorted.last().copied(),
            states: c.events,
            malformed_states: c.malformed,
            state_rate_hz: rate,
            state_age_ms: lock(&self.shared.last_heard).map(|t| t.elapsed().as_secs_f64() * 1000.0),
            ..LinkStats::default()
        }
    }
}

fn send_frame(
    s: &Shared,
    data_type: DataType,
    buffer: u8,
    seq: u8,
    payload: &[u8],
) -> Result<(), DriverError> {
    let Some(to) = *lock(&s.c2d) else {
        return Ok(());
    };
    let mut bytes = Vec::with_capacity(frame::HEADER_LEN + payload.len());
    frame::encode_into(data_type, buffer, seq, payload, &mut bytes).map_err(|e| {
        DriverError::Refused {
            drone: s.cfg.id.clone(),
            command: "frame".into(),
            reply: e.to_string(),
        }
    })?;
    match s.socket.try_send_to(&bytes, to) {
        Ok(_) => {}
        // A full buffer on UDP is loss, as the air would lose it.
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
        Err(source) => return Err(DriverError::Send { addr: to, source }),
    }
    lock(&s.counters).datagrams_sent += 1;
    Ok(())
}

fn next_seq(s: &Shared, buffer: u8) -> u8 {
    let mut seq = lock(&s.seq);
    let v = seq[buffer as usize];
    seq[buffer as usize] = v.wrapping_add(1);
    v
}

/// Frames from the drone: acks, pings, events.
async fn receive(shared: std::sync::Weak<Shared>) {
    let mut buf = vec![0u8; 65536];
    loop {
        let Some(s) = shared.upgrade() else { return };
        let r =
            tokio::time::timeout(Duration::from_millis(500), s.socket.recv_from(&mut buf)).await;
        let Ok(Ok((n, from))) = r else { continue };
        if lock(&s.c2d).is_none_or(|c| c.ip() != from.ip()) {
            continue;
        }
        *lock(&s.last_heard) = Some(Instant::now());
        for f in frame::frames(&buf[..n]) {
            let Ok(f) = f else {
                lock(&s.counters).malformed += 1;
                break;
            };
            match (f.data_type, f.buffer) {
                (DataType::Ack, _) => {
                    if let Ok((buffer, seq)) = f.acknowledges() {
                        if let Some(tx) = lock(&s.waiting).remove(&(buffer, seq)) {
                            let _ = tx.send(());
                        }
                    }
                }
                (_, BufferId::PING) => {
                    let seq = next_seq(&s, BufferId::PONG);
                    let _ = send_frame(&s, f.data_type, BufferId::PONG, seq, f.payload);
                }
                (_, BufferId::PONG) => {}
                (t, b) => {
                    if t == DataType::WithAck {
                        let seq = next_seq(&s, b.wrapping_add(BufferId::ACK_OFFSET));
                        let _ = send_frame(
                            &s,
                            DataType::Ack,
                            b.wrapping_add(BufferId::ACK_OFFSET),
                            seq,
                            &[f.seq],
                        );
                    }
                    let new = {
                        let mut last = lock(&s.last_in);
                        let new = frame::is_new(last[b as usize], f.seq);
                        if new {
                            last[b as usize] = Some(f.seq);
                        }
                        new
                    };
                    if new {
                        on_event(&s, f.payload);
                    }
                }
            }
        }
    }
}

fn on_event(s: &Shared, payload: &[u8]) {
    let Ok((id, _)) = message::split(payload) else {
        lock(&s.counters).malformed += 1;
        return;
    };
    let mut telemetry = false;
    match id {
        piloting_state::FlyingStateChanged::ID => {
            if let Ok(e) = piloting_state::FlyingStateChanged::decode(payload) {
                s.flying.send_replace(Some(e.state));
            }
        }
        piloting_state::AttitudeChanged::ID => {
            if let Ok(e) = piloting_state::AttitudeChanged::decode(payload) {
                lock(&s.sensed).attitude_rad = [e.roll.into(), e.pitch.into(), e.yaw.into()];
                telemetry = true;
            }
        }
        piloting_state::SpeedChanged::ID => {
            if let Ok(e) = piloting_state::SpeedChanged::decode(payload) {
                lock(&s.sensed).speed_ned_m_s =
                    [e.speed_x.into(), e.speed_y.into(), e.speed_z.into()];
            }
        }
        piloting_state::AltitudeChanged::ID => {
            if let Ok(e) = piloting_state::AltitudeChanged::decode(payload) {
                lock(&s.sensed).altitude_m = e.altitude;
            }
        }
        common_state::BatteryStateChanged::ID => {
            if let Ok(e) = common_state::BatteryStateChanged::decode(payload) {
                lock(&s.sensed).battery_pct = e.percent.into();
            }
        }
        common_state::AllStatesChanged::ID => {
            s.all_states.send_modify(|n| *n += 1);
        }
        speed_settings_state::MaxVerticalSpeedChanged::ID => {
            if let Ok(e) = speed_settings_state::MaxVerticalSpeedChanged::decode(payload) {
                *lock(&s.max_vertical_m_s) = f64::from(e.current).max(0.1);
            }
        }
        speed_settings_state::MaxRotationSpeedChanged::ID => {
            if let Ok(e) = speed_settings_state::MaxRotationSpeedChanged::decode(payload) {
                *lock(&s.max_yaw_deg_s) = f64::from(e.current).max(1.0);
            }
        }
        _ => {}
    }
    let mut c = lock(&s.counters);
    c.events += 1;
    if telemetry {
        let now = Instant::now();
        c.event_times.push_back(now);
        while c.event_times.len() > 64 {
            c.event_times.pop_front();
        }
        let seq = c.events;
        drop(c);
        let m = *lock(&s.sensed);
        let unix_s = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        s.telemetry.send_replace(Some(TelemetrySample {
            telemetry: Telemetry {
                battery_pct: m.battery_pct,
                height_m: m.altitude_m,
                roll_deg: m.attitude_rad[0].to_degrees(),
                pitch_deg: m.attitude_rad[1].to_degrees(),
                yaw_deg: m.attitude_rad[2].to_degrees(),
                velocity_m_s: m.speed_ned_m_s,
                range_m: None,
                temperature_c: None,
            },
            received: now,
            unix_s,
            seq,
        }));
    }
}

/// The PCMD a body-velocity setpoint needs now, through the inner velocity loop.
fn pcmd_for(
    v: &BodyVelocity,
    sensed: &Sensed,
    max_vertical_m_s: f64,
    max_yaw_deg_s: f64,
) -> piloting::Pcmd {
    if *v == BodyVelocity::HOVER {
        return piloting::Pcmd::default();
    }
    // The drone's speed (NED) in its body frame: forward and right, with its clockwise heading.
    let yaw = sensed.attitude_rad[2];
    let (s, c) = yaw.sin_cos();
    let [n, e, _] = sensed.speed_ned_m_s;
    let forward = c * n + s * e;
    let right = -s * n + c * e;
    let want_forward = v.body_m_s.x;
    let want_right = -v.body_m_s.y;
    let pct = |want: f64, have: f64| {
        let u = FEEDFORWARD_PER_M_S * want + GAIN_PER_M_S * (want - have);
        (100.0 * u.clamp(-1.0, 1.0)).round() as i8
    };
    let frac = |x: f64| (100.0 * x.clamp(-1.0, 1.0)).round() as i8;
    piloting::Pcmd {
        flag: 1,
        roll: pct(want_right, right),
        pitch: pct(want_forward, forward),
        yaw: frac(-v.yaw_rate_deg_s / max_yaw_deg_s),
        gaz: frac(v.body_m_s.z / max_vertical_m_s),
        timestamp_and_seq_num: 0,
    }
}

/// Sends the setpoint's PCMD at 20 Hz while connected.
async fn pilot(shared: std::sync::Weak<Shared>) {
    let mut tick = tokio::time::interval(PCMD_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut n: u32 = 0;
    loop {
        tick.tick().await;
        let Some(s) = shared.upgrade() else { return };
        let v = *lock(&s.setpoint);
        let sensed = *lock(&s.sensed);
        let mut p = pcmd_for(
            &v,
            &sensed,
            *lock(&s.max_vertical_m_s),
            *lock(&s.max_yaw_deg_s),
        );
        n = n.wrapping_add(1);
        let ms = (n.wrapping_mul(50)) & 0x00ff_ffff;
        p.timestamp_and_seq_num = ms | ((n & 0xff) << 24);
        let seq = next_seq(&s, BufferId::C2D_NOACK);
        if send_frame(&s, DataType::NoAck, BufferId::C2D_NOACK, seq, &p.encode()).is_ok() {
            lock(&s.counters).pcmd_sent += 1;
        }
    }
}

/// Pings every second; after a silence longer than the drone's, handshakes again until it
/// answers.
async fn keep_alive(shared: std::sync::Weak<Shared>, response: Arc<identify::Response>) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tick.tick().await;
        let Some(s) = shared.upgrade() else { return };
        // The drone echoes the payload unread; a clock reading, as ARSDK sends.
        let stamp = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let seq = next_seq(&s, BufferId::PING);
        let _ = send_frame(
            &s,
            DataType::NoAck,
            BufferId::PING,
            seq,
            &stamp.to_le_bytes(),
        );
        let silent = lock(&s.last_heard).is_none_or(|t| t.elapsed() > LINK_TIMEOUT);
        if silent {
            let a = Anafi {
                shared: s.clone(),
                response: response.clone(),
            };
            drop(s);
            if a.handshake().await.is_ok() {
                lock(&a.shared.counters).reconnects += 1;
            }
        }
    }
}

impl Anafi {
    /// The Anafi behind an interface handle; `None` for another family.
    pub fn of(drone: &dyn Drone) -> Option<&Anafi> {
        drone.as_any().downcast_ref::<Anafi>()
    }
}

impl Drone for Anafi {
    fn id(&self) -> &str {
        &self.shared.cfg.id
    }

    fn family(&self) -> Family {
        Family::Anafi
    }

    fn address(&self) -> String {
        SocketAddr::new(self.shared.cfg.address, anafi::handshake::PORT).to_string()
    }

    fn connect(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Anafi::connect(self).await?) })
    }

    fn takeoff(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Anafi::takeoff(self).await?) })
    }

    fn land(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Anafi::land(self).await?) })
    }

    fn emergency(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Anafi::emergency(self).await?) })
    }

    fn set_velocity(&self, v: &BodyVelocity) -> Result<(), DroneError> {
        *lock(&self.shared.setpoint) = *v;
        Ok(())
    }

    fn response(&self) -> &identify::Response {
        &self.response
    }

    fn telemetry(&self) -> Option<TelemetrySample> {
        *self.shared.telemetry.borrow()
    }

    fn connection(&self) -> Connection {
        Anafi::connection(self)
    }

    fn link_stats(&self) -> LinkStats {
        self.stats()
    }

    fn start_video(&self) -> DroneFuture<'_, VideoSource> {
        // The Anafi streams RTSP on its own; nothing to switch on.
        let url = self.shared.cfg.video_url();
        Box::pin(async move { Ok(VideoSource::Rtsp { url }) })
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::Vec3;

    #[test]
    fn the_inner_loop_tilts_toward_the_setpoint_and_releases_at_zero() {
        let still = Sensed::default();
        assert_eq!(
            pcmd_for(&BodyVelocity::HOVER, &still, 1.0, 90.0),
            piloting::Pcmd::default()
        );
        // 0.5 m/s forward from rest: feedforward 5 % plus 25 % for the error; nose down.
        let fwd = BodyVelocity {
            body_m_s: Vec3::new(0.5, 0.0, 0.0),
            yaw_rate_deg_s: 0.0,
        };
        let p = pcmd_for(&fwd, &still, 1.0, 90.0);
        assert_eq!((p.flag, p.pitch, p.roll), (1, 30, 0));
        // Already at 0.5 m/s forward (heading east: NED speed east): only the feedforward.
        let moving = Sensed {
            attitude_rad: [0.0, 0.0, std::f64::consts::FRAC_PI_2],
            speed_ned_m_s: [0.0, 0.5, 0.0],
            ..Sensed::default()
        };
        assert_eq!(pcmd_for(&fwd, &moving, 1.0, 90.0).pitch, 5);
        // Left is negative roll; counter-clockwise yaw is negative yaw; up is positive gaz.
        let left_up_ccw = BodyVelocity {
            body_m_s: Vec3::new(0.0, 0.2, 0.5),
            yaw_rate_deg_s: 45.0,
        };
        let p = pcmd_for(&left_up_ccw, &still, 1.0, 90.0);
        assert_eq!((p.roll, p.yaw, p.gaz), (-12, -50, 50));
    }
}
