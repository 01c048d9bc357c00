//! Simulated Parrot Anafis that speak ARSDK as the real drone does, so that Parrot's own Olympe
//! (and our Anafi driver) fly them: discovery on TCP 44445 (a JSON description, the connection
//! held open while the controller wants the drone), the JSON handshake on TCP 44444, and the
//! UDP frame layer: pings answered, frames with ack acknowledged and not processed twice, the
//! drone's own acknowledged events sent one at a time per buffer and retransmitted until
//! acknowledged, telemetry at 5 Hz, and a link taken as lost after 5 s of silence (the drone
//! then hovers). The fleet's command and reply fault profiles drop, duplicate, delay and
//! reorder its datagrams and cut the link for their outages (seeded), as for a Tello.
//!
//! The drone is attitude-piloted like the real one: PCMD's roll and pitch are percentages of the
//! maximum tilt, reached with a first-order lag, and the tilt accelerates the drone against
//! drag; yaw is a percentage of the maximum rotation speed, gaz of the maximum vertical speed.
//! With the sticks released (flag 0) it brakes and holds. `moveBy` is flown by its own position
//! loop and ends with `moveByEnd`. The same [`Truth`] as a simulated Tello's is published.

use crate::disturbance::{Disturbance, Weather};
use crate::{FlightPhase, SimError, Truth};
use anafi::ardrone3::{
    piloting, piloting_event, piloting_settings, piloting_settings_state, piloting_state,
    speed_settings, speed_settings_state,
};
use anafi::common::{common as common_cmd, common_state, settings, settings_state};
use anafi::frame::{self, BufferId, DataType};
use anafi::handshake::{ConnectRequest, ConnectResponse};
use anafi::message::{self, Message};
use faults::{Fate, Impairment};
use geometry::{wrap_rad, Pose};
use std::collections::VecDeque;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::watch;
use tokio::time::{Duration, Instant};

const G: f64 = 9.81;
/// The Anafi's command port (its handshake answer says so).
pub const C2D_PORT: u16 = 54321;
/// The controller's silence after which the link is lost.
const LINK_TIMEOUT: Duration = Duration::from_secs(5);
const TELEMETRY_PERIOD: Duration = Duration::from_millis(200);
const RETRANSMIT_AFTER: Duration = Duration::from_millis(150);
const MAX_RETRANSMITS: u32 = 20;

/// The settings' ranges the drone announces (AllSettings) and clamps a setter to: Parrot's
/// published limits for the Anafi (max tilt 5-40 deg, vertical speed up to 4 m/s, rotation up
/// to 200 deg/s).
const MAX_TILT_DEG: (f64, f64) = (5.0, 40.0);
const MAX_VERTICAL_M_S: (f64, f64) = (0.1, 4.0);
const MAX_ROTATION_DEG_S: (f64, f64) = (3.0, 200.0);
/// Parrot's published top horizontal speed (55 km/h).
const TOP_SPEED_M_S: f64 = 15.0;
/// Linear drag, per second: 10 m/s at the default 15 deg of tilt. The airframe's, so a larger
/// max tilt flies faster, up to the top speed.
const DRAG_PER_S: f64 = G * 0.267_949_192_431_122_7 / 10.0;

/// One simulated Anafi's flight state, as ARSDK names it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AnafiPhase {
    Landed,
    TakingOff { until_s: f64 },
    Hovering,
    Flying,
    Landing,
    Emergency,
}

#[derive(Debug, Clone, Copy, Default)]
struct Sticks {
    flag: bool,
    roll: f64,
    pitch: f64,
    yaw: f64,
    gaz: f64,
}

#[derive(Debug, Clone, Copy)]
struct MoveBy {
    target: [f64; 3],
    yaw_rad: f64,
    start: [f64; 3],
    start_yaw: f64,
}

/// One Anafi as a pure state machine over explicit times.
#[derive(Debug, Clone)]
pub struct AnafiModel {
    t_s: f64,
    /// World frame: z up, yaw counter-clockwise.
    position_m: [f64; 3],
    velocity_m_s: [f64; 3],
    yaw_rad: f64,
    /// Tilts, rad: roll positive to the right, pitch positive nose down (forward).
    roll_rad: f64,
    pitch_rad: f64,
    flying: AnafiPhase,
    sticks: Sticks,
    move_by: Option<MoveBy>,
    battery_pct: f64,
    max_tilt_deg: f64,
    max_vertical_m_s: f64,
    max_yaw_deg_s: f64,
    motions: Vec<String>,
    /// Wind, gusts and sensor noise (the Tello's, from its identified hover): None, calm air.
    weather: Option<Weather>,
    /// The wind blowing now (world frame, horizontal).
    wind_m_s: [f64; 2],
    /// The attitude and altitude sensors' noise on the newest telemetry.
    sensed: [f64; 3],
}

/// What a command changed: events to send (acknowledged buffer).
type Events = Vec<Vec<u8>>;

impl AnafiModel {
    /// An Anafi at `spawn` in calm air.
    pub fn new(spawn: Pose, battery_pct: f64) -> AnafiModel {
        AnafiModel::in_weather(spawn, battery_pct, None, 0)
    }

    /// An Anafi in wind and with noisy sensors of the given size (seeded).
    pub fn in_weather(
        spawn: Pose,
        battery_pct: f64,
        disturbance: Option<Disturbance>,
        seed: u64,
    ) -> AnafiModel {
        AnafiModel {
            t_s: 0.0,
            position_m: [spawn.position_m.x, spawn.position_m.y, spawn.position_m.z],
            velocity_m_s: [0.0; 3],
            yaw_rad: spawn.yaw_rad,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            flying: AnafiPhase::Landed,
            sticks: Sticks::default(),
            move_by: None,
            battery_pct,
            max_tilt_deg: 15.0,
            max_vertical_m_s: 1.0,
            max_yaw_deg_s: 90.0,
            motions: Vec::new(),
            weather: disturbance.map(|d| Weather::new(d, seed)),
            wind_m_s: [0.0; 2],
            sensed: [0.0; 3],
        }
    }

    /// A setting's new value clamped to its range; a value that is not a number keeps the old.
    fn set(old: f64, new: f32, (lo, hi): (f64, f64)) -> f64 {
        let new = f64::from(new);
        if new.is_finite() {
            new.clamp(lo, hi)
        } else {
            old
        }
    }

    fn max_tilt_changed(&self) -> Vec<u8> {
        piloting_settings_state::MaxTiltChanged {
            current: self.max_tilt_deg as f32,
            min: MAX_TILT_DEG.0 as f32,
            max: MAX_TILT_DEG.1 as f32,
        }
        .encode()
    }

    fn max_vertical_changed(&self) -> Vec<u8> {
        speed_settings_state::MaxVerticalSpeedChanged {
            current: self.max_vertical_m_s as f32,
            min: MAX_VERTICAL_M_S.0 as f32,
            max: MAX_VERTICAL_M_S.1 as f32,
        }
        .encode()
    }

    fn max_rotation_changed(&self) -> Vec<u8> {
        speed_settings_state::MaxRotationSpeedChanged {
            current: self.max_yaw_deg_s as f32,
            min: MAX_ROTATION_DEG_S.0 as f32,
            max: MAX_ROTATION_DEG_S.1 as f32,
        }
        .encode()
    }

    fn flying_state(&self) -> piloting_state::FlyingStateChangedState {
        use piloting_state::FlyingStateChangedState as S;
        match self.flying {
            AnafiPhase::Landed => S::Landed,
            AnafiPhase::TakingOff { .. } => S::Takingoff,
            AnafiPhase::Hovering => S::Hovering,
            AnafiPhase::Flying => S::Flying,
            AnafiPhase::Landing => S::Landing,
            AnafiPhase::Emergency => S::Emergency,
        }
    }

    fn flying_event(&self) -> Vec<u8> {
        piloting_state::FlyingStateChanged {
            state: self.flying_state(),
        }
        .encode()
    }

    fn airborne(&self) -> bool {
        matches!(
            self.flying,
            AnafiPhase::TakingOff { .. } | AnafiPhase::Hovering | AnafiPhase::Flying
        )
    }

    /// One command from the controller; the events it causes at once.
    pub fn command(&mut self, payload: &[u8]) -> Events {
        let Ok((id, _)) = message::split(payload) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        match id {
            common_cmd::AllStates::ID => {
                out.extend(self.all_states());
                out.push(common_state::AllStatesChanged.encode());
            }
            settings::AllSettings::ID => {
                out.extend(self.all_settings());
                out.push(settings_state::AllSettingsChanged.encode());
            }
            piloting::TakeOff::ID
                if self.flying == AnafiPhase::Landed && self.battery_pct > 5.0 =>
            {
                self.motions.push("takeoff".into());
                self.flying = AnafiPhase::TakingOff {
                    until_s: self.t_s + 2.5,
                };
                out.push(self.flying_event());
            }
            piloting::Landing::ID if self.airborne() => {
                self.motions.push("landing".into());
                self.move_by = None;
                self.flying = AnafiPhase::Landing;
                out.push(self.flying_event());
            }
            piloting::Emergency::ID => {
                self.motions.push("emergency".into());
                self.move_by = None;
                if self.flying != AnafiPhase::Landed {
                    self.flying = AnafiPhase::Emergency;
                    out.push(self.flying_event());
                }
            }
            piloting::Pcmd::ID => {
                if let Ok(p) = piloting::Pcmd::decode(payload) {
                    let pct = |v: i8| f64::from(v.clamp(-100, 100)) / 100.0;
                    self.sticks = Sticks {
                        flag: p.flag != 0,
                        roll: pct(p.roll),
                        pitch: pct(p.pitch),
                        yaw: pct(p.yaw),
                        gaz: pct(p.gaz),
                    };
                }
            }
            piloting::MoveBy::ID => {
                if let Ok(m) = piloting::MoveBy::decode(payload) {
                    out.extend(self.start_move_by(m));
                }
            }
            // Settings answer with their ...Changed event (what Olympe waits for), clamped
            // to the announced range.
            piloting_settings::MaxTilt::ID => {
                if let Ok(m) = piloting_settings::MaxTilt::decode(payload) {
                    self.max_tilt_deg = Self::set(self.max_tilt_deg, m.current, MAX_TILT_DEG);
                    out.push(self.max_tilt_changed());
                }
            }
            speed_settings::MaxVerticalSpeed::ID => {
                if let Ok(m) = speed_settings::MaxVerticalSpeed::decode(payload) {
                    self.max_vertical_m_s =
                        Self::set(self.max_vertical_m_s, m.current, MAX_VERTICAL_M_S);
                    out.push(self.max_vertical_changed());
                }
            }
            speed_settings::MaxRotationSpeed::ID => {
                if let Ok(m) = speed_settings::MaxRotationSpeed::decode(payload) {
                    self.max_yaw_deg_s =
                        Self::set(self.max_yaw_deg_s, m.current, MAX_ROTATION_DEG_S);
                    out.push(self.max_rotation_changed());
                }
            }
            _ => {}
        }
        out
    }

    fn start_move_by(&mut self, m: piloting::MoveBy) -> Events {
        let asked = [m.d_x, m.d_y, m.d_z, m.d_psi];
        if !matches!(self.flying, AnafiPhase::Hovering | AnafiPhase::Flying) {
            return vec![move_by_end(
                asked,
                piloting_event::MoveByEndError::NotAvailable,
            )];
        }
        let mut out = Vec::new();
        if let Some(old) = self.move_by.take() {
            out.push(self.move_by_end_of(&old, piloting_event::MoveByEndError::Interrupted));
        }
        self.motions.push(format!(
            "moveBy {:.2} {:.2} {:.2} {:.2}",
            m.d_x, m.d_y, m.d_z, m.d_psi
        ));
        // Body frame at the start: x forward, y right, z down; psi clockwise.
        let (s, c) = self.yaw_rad.sin_cos();
        let (f, r, d) = (f64::from(m.d_x), f64::from(m.d_y), f64::from(m.d_z));
        let p = self.position_m;
        self.move_by = Some(MoveBy {
            target: [p[0] + c * f + s * r, p[1] + s * f - c * r, p[2] - d],
            yaw_rad: wrap_rad(self.yaw_rad - f64::from(m.d_psi)),
            start: p,
            start_yaw: self.yaw_rad,
        });
        self.flying = AnafiPhase::Flying;
        out.push(self.flying_event());
        out
    }

    fn move_by_end_of(&self, m: &MoveBy, error: piloting_event::MoveByEndError) -> Vec<u8> {
        // What was flown, in the body frame of the start.
        let (s, c) = m.start_yaw.sin_cos();
        let dx = self.position_m[0] - m.start[0];
        let dy = self.position_m[1] - m.start[1];
        let flown = [
            (c * dx + s * dy) as f32,
            (s * dx - c * dy) as f32,
            (m.start[2] - self.position_m[2]) as f32,
            wrap_rad(m.start_yaw - self.yaw_rad) as f32,
        ];
        move_by_end(flown, error)
    }

    /// Advances to `t_s`; the events of what happened (taken off, landed, moveBy done).
    pub fn step(&mut self, t_s: f64) -> Events {
        let dt = (t_s - self.t_s).clamp(0.0, 0.1);
        self.t_s = t_s;
        let mut out = Vec::new();
        if self.airborne() || self.flying == AnafiPhase::Landing {
            self.battery_pct = (self.battery_pct - dt * 100.0 / (25.0 * 60.0)).max(0.0);
        }
        let tau_tilt = 0.15;
        let mut tilt_target = [0.0, 0.0];
        let mut v_target: Option<[f64; 3]> = None;
        let mut yaw_rate = 0.0;
        match self.flying {
            AnafiPhase::Landed => {
                self.velocity_m_s = [0.0; 3];
            }
            AnafiPhase::TakingOff { until_s } => {
                // The Anafi climbs to about a metre and holds there.
                v_target = Some([
                    0.0,
                    0.0,
                    (1.5 * (1.0 - self.position_m[2])).clamp(-0.6, 0.6),
                ]);
                if t_s >= until_s && (self.position_m[2] - 1.0).abs() < 0.05 {
                    self.flying = AnafiPhase::Hovering;
                    out.push(self.flying_event());
                }
            }
            AnafiPhase::Landing => {
                v_target = Some([0.0, 0.0, -0.5]);
                if self.position_m[2] <= 0.0 {
                    self.position_m[2] = 0.0;
                    self.flying = AnafiPhase::Landed;
                    self.velocity_m_s = [0.0; 3];
                    out.push(self.flying_event());
                }
            }
            AnafiPhase::Emergency => {
                self.velocity_m_s[2] -= G * dt;
                if self.position_m[2] <= 0.0 {
                    self.position_m[2] = 0.0;
                    self.velocity_m_s = [0.0; 3];
                    self.flying = AnafiPhase::Landed;
                    out.push(self.flying_event());
                }
            }
            AnafiPhase::Hovering | AnafiPhase::Flying => {
                if let Some(m) = self.move_by {
                    let e = [
                        m.target[0] - self.position_m[0],
                        m.target[1] - self.position_m[1],
                        m.target[2] - self.position_m[2],
                    ];
                    let horizontal = (e[0] * e[0] + e[1] * e[1]).sqrt();
                    let scale = if horizontal > 1e-9 {
                        (0.8 * horizontal).min(1.0) / horizontal
                    } else {
                        0.0
                    };
                    v_target = Some([e[0] * scale, e[1] * scale, (0.8 * e[2]).clamp(-0.5, 0.5)]);
                    let e_yaw = wrap_rad(m.yaw_rad - self.yaw_rad);
                    yaw_rate = (1.5 * e_yaw).clamp(-0.8, 0.8);
                    let speed = self.velocity_m_s.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if horizontal < 0.03 && e[2].abs() < 0.03 && e_yaw.abs() < 0.02 && speed < 0.05
                    {
                        self.move_by = None;
                        self.flying = AnafiPhase::Hovering;
                        out.push(self.move_by_end_of(&m, piloting_event::MoveByEndError::Ok));
                        out.push(self.flying_event());
                    }
                } else if self.sticks.flag {
                    let max = self.max_tilt_deg.to_radians();
                    tilt_target = [self.sticks.roll * max, self.sticks.pitch * max];
                } else {
                    // Sticks released: the drone brakes and holds.
                    v_target = Some([0.0, 0.0, self.sticks.gaz * self.max_vertical_m_s]);
                }
                if self.move_by.is_none() {
                    yaw_rate = -self.sticks.yaw * self.max_yaw_deg_s.to_radians();
                    if self.sticks.flag {
                        self.velocity_m_s[2] += (self.sticks.gaz * self.max_vertical_m_s
                            - self.velocity_m_s[2])
                            * (dt / 0.3).min(1.0);
                    }
                    let tilting =
                        self.sticks.flag && (self.sticks.roll != 0.0 || self.sticks.pitch != 0.0);
                    let moving = tilting || self.sticks.yaw != 0.0 || self.sticks.gaz != 0.0;
                    let next = if moving {
                        AnafiPhase::Flying
                    } else {
                        AnafiPhase::Hovering
                    };
                    if next != self.flying {
                        self.flying = next;
                        out.push(self.flying_event());
                    }
                }
            }
        }
        // A velocity target is flown by tilting toward it (the drone's own velocity loop).
        if let Some(v) = v_target {
            let (s, c) = self.yaw_rad.sin_cos();
            let ex = v[0] - self.velocity_m_s[0];
            let ey = v[1] - self.velocity_m_s[1];
            let max = self.max_tilt_deg.to_radians();
            let forward = (c * ex + s * ey).clamp(-1.0, 1.0);
            let right = (s * ex - c * ey).clamp(-1.0, 1.0);
            tilt_target = [right * max, forward * max];
            self.velocity_m_s[2] += (v[2] - self.velocity_m_s[2]) * (dt / 0.3).min(1.0);
        }
        let k = (dt / tau_tilt).min(1.0);
        self.roll_rad += (tilt_target[0] - self.roll_rad) * k;
        self.pitch_rad += (tilt_target[1] - self.pitch_rad) * k;
        if let Some(w) = &mut self.weather {
            let wind = w.step(dt);
            self.wind_m_s = [wind.x, wind.y];
            self.sensed = [
                w.attitude_noise_deg().to_radians(),
                w.attitude_noise_deg().to_radians(),
                w.tof_noise_m(),
            ];
        }
        if self.flying != AnafiPhase::Landed && self.flying != AnafiPhase::Emergency {
            // Tilt accelerates against drag on the air speed: the wind pushes the drone until
            // its own velocity loop tilts against it.
            let (s, c) = self.yaw_rad.sin_cos();
            let a_fwd = G * self.pitch_rad.tan();
            let a_right = G * self.roll_rad.tan();
            let air = [
                self.velocity_m_s[0] - self.wind_m_s[0],
                self.velocity_m_s[1] - self.wind_m_s[1],
            ];
            let ax = c * a_fwd + s * a_right - DRAG_PER_S * air[0];
            let ay = s * a_fwd - c * a_right - DRAG_PER_S * air[1];
            self.velocity_m_s[0] += ax * dt;
            self.velocity_m_s[1] += ay * dt;
            let h = self.velocity_m_s[0].hypot(self.velocity_m_s[1]);
            if h > TOP_SPEED_M_S {
                self.velocity_m_s[0] *= TOP_SPEED_M_S / h;
                self.velocity_m_s[1] *= TOP_SPEED_M_S / h;
            }
            self.yaw_rad = wrap_rad(self.yaw_rad + yaw_rate * dt);
        }
        for (p, v) in self.position_m.iter_mut().zip(self.velocity_m_s) {
            *p += v * dt;
        }
        if self.position_m[2] < 0.0 {
            self.position_m[2] = 0.0;
            self.velocity_m_s[2] = self.velocity_m_s[2].max(0.0);
        }
        out
    }

    /// What the drone streams without ack: attitude, speed, altitude.
    pub fn telemetry(&self) -> Events {
        // ARSDK reports in NED: x north (world x), y east (world -y), z down; yaw clockwise.
        let v = self.velocity_m_s;
        vec![
            piloting_state::AttitudeChanged {
                roll: (self.roll_rad + self.sensed[0]) as f32,
                pitch: -(self.pitch_rad + self.sensed[1]) as f32,
                yaw: -self.yaw_rad as f32,
            }
            .encode(),
            piloting_state::SpeedChanged {
                speed_x: v[0] as f32,
                speed_y: -v[1] as f32,
                speed_z: -v[2] as f32,
            }
            .encode(),
            piloting_state::AltitudeChanged {
                altitude: (self.position_m[2] + self.sensed[2]).max(0.0),
            }
            .encode(),
        ]
    }

    fn battery_event(&self) -> Vec<u8> {
        common_state::BatteryStateChanged {
            percent: self.battery_pct.round().clamp(0.0, 100.0) as u8,
        }
        .encode()
    }

    fn all_states(&self) -> Events {
        let mut out = vec![self.battery_event(), self.flying_event()];
        out.extend(self.telemetry());
        out
    }

    fn all_settings(&self) -> Events {
        vec![
            self.max_tilt_changed(),
            self.max_vertical_changed(),
            self.max_rotation_changed(),
        ]
    }

    /// Its true pose and condition; `connected` and `datagrams_ignored` come from the link.
    pub fn truth(&self, connected: bool, datagrams_ignored: u64) -> Truth {
        Truth {
            t_s: self.t_s,
            x_m: self.position_m[0],
            y_m: self.position_m[1],
            z_m: self.position_m[2],
            yaw_rad: self.yaw_rad,
            // The Anafi's camera hangs in a stabilised gimbal: it stays level.
            pitch_deg: 0.0,
            roll_deg: 0.0,
            velocity_m_s: self.velocity_m_s,
            flight: match self.flying {
                AnafiPhase::Landed => FlightPhase::Landed,
                AnafiPhase::TakingOff { .. } => FlightPhase::TakingOff,
                AnafiPhase::Hovering | AnafiPhase::Flying => FlightPhase::Flying,
                AnafiPhase::Landing => FlightPhase::Landing,
                AnafiPhase::Emergency => FlightPhase::Falling,
            },
            battery_pct: self.battery_pct,
            sdk_mode: connected,
            motions: self.motions.clone(),
            auto_landings: 0,
            datagrams_ignored,
        }
    }

    /// The link is lost: the drone stops following sticks and holds where it is.
    pub fn link_lost(&mut self) {
        self.sticks = Sticks::default();
    }
}

fn move_by_end(d: [f32; 4], error: piloting_event::MoveByEndError) -> Vec<u8> {
    piloting_event::MoveByEnd {
        d_x: d[0],
        d_y: d[1],
        d_z: d[2],
        d_psi: d[3],
        error,
    }
    .encode()
}

/// The drone's side of the frame layer: sequence numbers, its acknowledged queue, duplicates.
struct Link {
    controller: Option<SocketAddr>,
    last_heard: Instant,
    seq: [u8; 256],
    last_in: [Option<u8>; 256],
    /// Acknowledged events waiting, the head in flight with its sequence number and tries.
    queue: VecDeque<Vec<u8>>,
    in_flight: Option<(u8, Instant, u32)>,
    ignored: u64,
}

impl Link {
    fn new() -> Link {
        Link {
            controller: None,
            last_heard: Instant::now(),
            seq: [0; 256],
            last_in: [None; 256],
            queue: VecDeque::new(),
            in_flight: None,
            ignored: 0,
        }
    }

    fn next_seq(&mut self, buffer: u8) -> u8 {
        let s = self.seq[buffer as usize];
        self.seq[buffer as usize] = s.wrapping_add(1);
        s
    }

    async fn send(
        &mut self,
        socket: &Arc<UdpSocket>,
        faults: &mut Faulty,
        data_type: DataType,
        buffer: u8,
        payload: &[u8],
    ) {
        let Some(to) = self.controller else { return };
        let seq = self.next_seq(buffer);
        let mut bytes = Vec::with_capacity(frame::HEADER_LEN + payload.len());
        if frame::encode_into(data_type, buffer, seq, payload, &mut bytes).is_ok() {
            faults.send(socket, &bytes, to).await;
        }
    }

    /// Sends the head of the acknowledged queue if nothing is in flight, or again if its ack is
    /// overdue.
    async fn pump(&mut self, socket: &Arc<UdpSocket>, faults: &mut Faulty) {
        let Some(to) = self.controller else { return };
        let now = Instant::now();
        let resend = match self.in_flight {
            None => None,
            Some((seq, at, tries)) if now.duration_since(at) >= RETRANSMIT_AFTER => {
                if tries >= MAX_RETRANSMITS {
                    self.queue.pop_front();
                    self.in_flight = None;
                    None
                } else {
                    Some((seq, tries + 1))
                }
            }
            Some(_) => return,
        };
        if self.queue.is_empty() {
            return;
        }
        let (seq, tries) = match resend {
            Some(r) => r,
            None => (self.next_seq(BufferId::D2C_ACK), 0),
        };
        let Some(payload) = self.queue.front() else {
            return;
        };
        let mut bytes = Vec::new();
        if frame::encode_into(
            DataType::WithAck,
            BufferId::D2C_ACK,
            seq,
            payload,
            &mut bytes,
        )
        .is_ok()
        {
            faults.send(socket, &bytes, to).await;
        }
        self.in_flight = Some((seq, now, tries));
    }

    /// One datagram from the controller (each copy of a duplicated one comes here once).
    async fn receive(
        &mut self,
        bytes: &[u8],
        model: &mut AnafiModel,
        socket: &Arc<UdpSocket>,
        faults: &mut Faulty,
    ) {
        self.last_heard = Instant::now();
        let mut replies = Vec::new();
        for f in frame::frames(bytes) {
            let Ok(f) = f else {
                self.ignored += 1;
                break;
            };
            match (f.data_type, f.buffer) {
                (DataType::Ack, _) => {
                    if let Ok((buffer, seq)) = f.acknowledges() {
                        self.acked(buffer, seq);
                    }
                }
                (_, BufferId::PING) => {
                    replies.push((DataType::NoAck, BufferId::PONG, f.payload.to_vec()));
                }
                (_, BufferId::PONG) => {}
                (t, b) => {
                    if t == DataType::WithAck {
                        let ack = b.wrapping_add(BufferId::ACK_OFFSET);
                        replies.push((DataType::Ack, ack, vec![f.seq]));
                    }
                    if frame::is_new(self.last_in[b as usize], f.seq) {
                        self.last_in[b as usize] = Some(f.seq);
                        let events = model.command(f.payload);
                        self.queue.extend(events);
                    }
                }
            }
        }
        for (t, b, p) in replies {
            self.send(socket, faults, t, b, &p).await;
        }
        self.pump(socket, faults).await;
    }

    fn acked(&mut self, buffer: u8, seq: u8) {
        if buffer == BufferId::D2C_ACK && self.in_flight.is_some_and(|(s, _, _)| s == seq) {
            self.in_flight = None;
            self.queue.pop_front();
        }
    }
}

/// One direction of an Anafi's UDP link under the fleet's command or reply fault profile.
pub(crate) struct Faulty {
    impairment: Impairment,
    start: Instant,
}

impl Faulty {
    pub(crate) fn new(impairment: Impairment) -> Faulty {
        Faulty {
            impairment,
            start: Instant::now(),
        }
    }

    /// Whether the link is down now (the radio is gone: no handshake either).
    fn in_outage(&self) -> bool {
        self.impairment
            .profile()
            .in_outage(self.start.elapsed().as_secs_f64())
    }

    /// When each copy of the next datagram arrives, as delays from now (none: lost).
    fn delays(&mut self) -> Vec<Duration> {
        match self.impairment.fate(self.start.elapsed().as_secs_f64()) {
            Fate::Drop => Vec::new(),
            Fate::Deliver(delays) => delays,
        }
    }

    /// Sends a datagram from the drone: at once, or later from a task of its own, so a delayed
    /// frame never holds up the drone.
    async fn send(&mut self, socket: &Arc<UdpSocket>, bytes: &[u8], to: SocketAddr) {
        for d in self.delays() {
            if d.is_zero() {
                let _ = socket.send_to(bytes, to).await;
            } else {
                let (socket, bytes) = (socket.clone(), bytes.to_vec());
                tokio::spawn(async move {
                    tokio::time::sleep(d).await;
                    let _ = socket.send_to(&bytes, to).await;
                });
            }
        }
    }
}

/// Datagrams to the drone held back by the link's delay, earliest first.
#[derive(Default)]
struct Arrivals(VecDeque<(Instant, Vec<u8>)>);

impl Arrivals {
    fn hold(&mut self, at: Instant, bytes: &[u8]) {
        let k = self.0.partition_point(|(t, _)| *t <= at);
        self.0.insert(k, (at, bytes.to_vec()));
    }

    fn next_due(&self) -> Option<Instant> {
        self.0.front().map(|(t, _)| *t)
    }

    fn take_due(&mut self, now: Instant) -> Option<Vec<u8>> {
        if self.next_due()? <= now {
            self.0.pop_front().map(|(_, b)| b)
        } else {
            None
        }
    }
}

/// Runs one simulated Anafi on `ip` until `stop` turns true.
pub(crate) async fn run_anafi(
    ip: IpAddr,
    mut model: AnafiModel,
    truth: watch::Sender<Truth>,
    mut stop: watch::Receiver<bool>,
    listeners: (TcpListener, TcpListener, UdpSocket),
    (mut to_drone, mut from_drone): (Faulty, Faulty),
) {
    let (discovery, handshake, udp) = listeners;
    let udp = Arc::new(udp);
    let mut arrivals = Arrivals::default();
    let far = Instant::now() + Duration::from_secs(86_400 * 365);
    let start = Instant::now();
    let mut link = Link::new();
    let mut held: Vec<TcpStream> = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut next_telemetry = Instant::now();
    let mut next_battery = Instant::now();
    let mut buf = vec![0u8; 65536];
    loop {
        tokio::select! {
            _ = stop.changed() => break,
            Ok((mut s, _)) = discovery.accept() => {
                let json = serde_json::json!({
                    "name": format!("ANAFI-SIM-{ip}"),
                    "model.id": "0914",
                    "serial": format!("PI040416SIM{:08X}", u32::from_be_bytes(match ip {
                        IpAddr::V4(v4) => v4.octets(),
                        IpAddr::V6(_) => [0; 4],
                    })),
                    "port": anafi::handshake::PORT,
                });
                let mut bytes = serde_json::to_vec(&json).unwrap_or_default();
                bytes.push(0);
                if s.write_all(&bytes).await.is_ok() {
                    // The controller keeps the drone while this connection stays open.
                    held.retain(|h| h.peer_addr().is_ok());
                    held.push(s);
                }
            }
            Ok((mut s, peer)) = handshake.accept() => {
                if to_drone.in_outage() || from_drone.in_outage() {
                    continue;
                }
                let mut req = vec![0u8; 4096];
                let n = tokio::time::timeout(Duration::from_secs(2), s.read(&mut req)).await;
                let Ok(Ok(n)) = n else { continue };
                let Ok(r) = ConnectRequest::parse(&req[..n]) else { continue };
                if s.write_all(&ConnectResponse::accept(C2D_PORT).to_bytes()).await.is_ok() {
                    link = Link::new();
                    link.controller = Some(SocketAddr::new(peer.ip(), r.d2c_port));
                    // Published now, not at the next tick: whoever reads the truth after the
                    // handshake sees the controller.
                    truth.send_replace(model.truth(true, link.ignored));
                }
            }
            r = udp.recv_from(&mut buf) => {
                let Ok((n, _)) = r else { continue };
                let now = Instant::now();
                for d in to_drone.delays() {
                    if d.is_zero() {
                        link.receive(&buf[..n], &mut model, &udp, &mut from_drone).await;
                    } else {
                        arrivals.hold(now + d, &buf[..n]);
                    }
                }
            }
            _ = tokio::time::sleep_until(arrivals.next_due().unwrap_or(far)), if arrivals.next_due().is_some() => {
                while let Some(bytes) = arrivals.take_due(Instant::now()) {
                    link.receive(&bytes, &mut model, &udp, &mut from_drone).await;
                }
            }
            _ = tick.tick() => {
                let now = Instant::now();
                let events = model.step(now.duration_since(start).as_secs_f64());
                link.queue.extend(events);
                if link.controller.is_some() && now.duration_since(link.last_heard) > LINK_TIMEOUT {
                    // Lost: hover, forget the controller until it connects again.
                    model.link_lost();
                    link.controller = None;
                    link.queue.clear();
                    link.in_flight = None;
                }
                // Published before anything is sent: whoever hears of a manoeuvre's end and
                // then reads the truth sees it ended.
                truth.send_replace(model.truth(link.controller.is_some(), link.ignored));
                if link.controller.is_some() && now >= next_telemetry {
                    next_telemetry = now + TELEMETRY_PERIOD;
                    for e in model.telemetry() {
                        let (t, b) = (DataType::NoAck, BufferId::D2C_NOACK);
                        link.send(&udp, &mut from_drone, t, b, &e).await;
                    }
                }
                if link.controller.is_some() && now >= next_battery {
                    next_battery = now + Duration::from_secs(5);
                    link.queue.push_back(model.battery_event());
                }
                link.pump(&udp, &mut from_drone).await;
            }
        }
    }
}

/// Binds one Anafi's discovery, handshake and data sockets on `ip`.
pub(crate) async fn bind(
    index: usize,
    ip: IpAddr,
) -> Result<(TcpListener, TcpListener, UdpSocket), SimError> {
    let tcp = |port: u16| async move {
        let addr = SocketAddr::new(ip, port);
        let s = listener(addr).map_err(|source| SimError::Bind {
            index,
            addr,
            source,
        })?;
        Ok::<_, SimError>(s)
    };
    let discovery = tcp(44445).await?;
    let handshake = tcp(anafi::handshake::PORT).await?;
    let addr = SocketAddr::new(ip, C2D_PORT);
    let udp = UdpSocket::bind(addr)
        .await
        .map_err(|source| SimError::Bind {
            index,
            addr,
            source,
        })?;
    Ok((discovery, handshake, udp))
}

/// A listener that can rebind at once after a previous simulator on the same address exits.
pub(crate) fn listener(addr: SocketAddr) -> std::io::Result<TcpListener> {
    let s = match addr {
        SocketAddr::V4(_) => tokio::net::TcpSocket::new_v4()?,
        SocketAddr::V6(_) => tokio::net::TcpSocket::new_v6()?,
    };
    s.set_reuseaddr(true)?;
    s.bind(addr)?;
    s.listen(16)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fly(m: &mut AnafiModel, from_s: f64, to_s: f64) -> Events {
        let mut out = Vec::new();
        let mut t = from_s;
        while t < to_s {
            t += 0.02;
            out.extend(m.step(t));
        }
        out
    }

    fn states(events: &Events) -> Vec<piloting_state::FlyingStateChangedState> {
        events
            .iter()
            .filter_map(|e| piloting_state::FlyingStateChanged::decode(e).ok())
            .map(|e| e.state)
            .collect()
    }

    #[test]
    fn it_takes_off_to_a_hover_moves_by_and_lands() {
        use piloting_state::FlyingStateChangedState as S;
        let mut m = AnafiModel::new(Pose::new(0.0, 0.0, 0.0, 0.0), 90.0);
        // Connecting: the states, then AllStatesChanged last.
        let all = m.command(&common_cmd::AllStates.encode());
        assert_eq!(
            all.last().unwrap(),
            &common_state::AllStatesChanged.encode()
        );
        assert_eq!(
            states(&m.command(&piloting::TakeOff.encode())),
            [S::Takingoff]
        );
        assert_eq!(states(&fly(&mut m, 0.0, 4.0)), [S::Hovering]);
        assert!((m.position_m[2] - 1.0).abs() < 0.1, "{:?}", m.position_m);
        // One metre forward and half a metre to the right, turning 90 degrees clockwise.
        let mv = piloting::MoveBy {
            d_x: 1.0,
            d_y: 0.5,
            d_z: 0.0,
            d_psi: std::f32::consts::FRAC_PI_2,
        };
        assert_eq!(states(&m.command(&mv.encode())), [S::Flying]);
        let events = fly(&mut m, 4.0, 14.0);
        let end = events
            .iter()
            .find_map(|e| piloting_event::MoveByEnd::decode(e).ok())
            .expect("moveByEnd");
        assert_eq!(end.error, piloting_event::MoveByEndError::Ok);
        assert!(
            (end.d_x - 1.0).abs() < 0.05 && (end.d_y - 0.5).abs() < 0.05,
            "{end:?}"
        );
        assert!((m.position_m[0] - 1.0).abs() < 0.05 && (m.position_m[1] + 0.5).abs() < 0.05);
        assert!((m.yaw_rad + std::f64::consts::FRAC_PI_2).abs() < 0.03);
        assert_eq!(states(&events), [S::Hovering]);
        assert_eq!(
            states(&m.command(&piloting::Landing.encode())),
            [S::Landing]
        );
        assert_eq!(states(&fly(&mut m, 14.0, 18.0)), [S::Landed]);
        assert_eq!(m.position_m[2], 0.0);
    }

    #[test]
    fn pcmd_tilts_the_drone_and_released_sticks_brake_it() {
        let mut m = AnafiModel::new(Pose::new(0.0, 0.0, 0.0, 0.0), 90.0);
        m.command(&piloting::TakeOff.encode());
        fly(&mut m, 0.0, 4.0);
        let forward = piloting::Pcmd {
            flag: 1,
            pitch: 50,
            ..Default::default()
        };
        m.command(&forward.encode());
        fly(&mut m, 4.0, 6.0);
        // Half the maximum tilt, nose down: it accelerates forward (world +x).
        assert!(
            (m.pitch_rad - 7.5f64.to_radians()).abs() < 0.01,
            "{}",
            m.pitch_rad
        );
        assert!(m.velocity_m_s[0] > 1.0, "{:?}", m.velocity_m_s);
        m.command(&piloting::Pcmd::default().encode());
        fly(&mut m, 6.0, 10.0);
        assert!(m.velocity_m_s[0].abs() < 0.05, "{:?}", m.velocity_m_s);
        // Yaw stick: clockwise, so the counter-clockwise world yaw falls.
        let turn = piloting::Pcmd {
            yaw: 50,
            ..Default::default()
        };
        m.command(&turn.encode());
        let before = m.yaw_rad;
        fly(&mut m, 10.0, 11.0);
        assert!((before - m.yaw_rad - 45f64.to_radians()).abs() < 0.05);
    }

    #[test]
    fn settings_answer_with_their_changed_event_clamped_and_more_tilt_flies_faster() {
        let top_speed = |tilt: Option<f32>| {
            let mut m = AnafiModel::new(Pose::new(0.0, 0.0, 0.0, 0.0), 90.0);
            if let Some(t) = tilt {
                let ev = m.command(&piloting_settings::MaxTilt { current: t }.encode());
                let got = piloting_settings_state::MaxTiltChanged::decode(&ev[0]).unwrap();
                assert_eq!(got.current, t.clamp(5.0, 40.0));
            }
            m.command(&piloting::TakeOff.encode());
            fly(&mut m, 0.0, 4.0);
            let full = piloting::Pcmd {
                flag: 1,
                pitch: 100,
                ..Default::default()
            };
            m.command(&full.encode());
            fly(&mut m, 4.0, 40.0);
            m.velocity_m_s[0]
        };
        let (v15, v30) = (top_speed(None), top_speed(Some(30.0)));
        assert!((v15 - 10.0).abs() < 0.3, "{v15}");
        // 30 deg would give 21.5 m/s against the drag: Parrot's 15 m/s top speed holds it.
        assert!((v30 - TOP_SPEED_M_S).abs() < 1e-6, "{v30}");
        let v20 = top_speed(Some(20.0));
        assert!(v20 > 1.3 * v15 && v20 < TOP_SPEED_M_S, "{v20}");
        assert!(top_speed(Some(90.0)) <= TOP_SPEED_M_S + 1e-9);
        let mut m = AnafiModel::new(Pose::new(0.0, 0.0, 0.0, 0.0), 90.0);
        let ev = m.command(&speed_settings::MaxVerticalSpeed { current: 9.0 }.encode());
        let v = speed_settings_state::MaxVerticalSpeedChanged::decode(&ev[0]).unwrap();
        assert_eq!((v.current, v.min, v.max), (4.0, 0.1, 4.0));
        let ev = m.command(&speed_settings::MaxRotationSpeed { current: 120.0 }.encode());
        let r = speed_settings_state::MaxRotationSpeedChanged::decode(&ev[0]).unwrap();
        assert_eq!(r.current, 120.0);
        // Not a number: the setting stays, and says so.
        let ev = m.command(&speed_settings::MaxRotationSpeed { current: f32::NAN }.encode());
        let r = speed_settings_state::MaxRotationSpeedChanged::decode(&ev[0]).unwrap();
        assert_eq!(r.current, 120.0);
        assert_eq!(m.max_yaw_deg_s, 120.0);
    }

    #[test]
    fn in_wind_a_hovering_anafi_drifts_a_little_and_its_sensors_are_noisy() {
        let hover = |weather: Option<Disturbance>| {
            let mut m = AnafiModel::in_weather(Pose::new(0.0, 0.0, 0.0, 0.0), 90.0, weather, 3);
            m.command(&piloting::TakeOff.encode());
            fly(&mut m, 0.0, 4.0);
            let start = m.position_m;
            let mut worst: f64 = 0.0;
            let mut altitudes = Vec::new();
            let mut t = 4.0;
            while t < 34.0 {
                t += 0.02;
                m.step(t);
                worst = worst.max((m.position_m[0] - start[0]).hypot(m.position_m[1] - start[1]));
                let alt = piloting_state::AltitudeChanged::decode(&m.telemetry()[2]).unwrap();
                altitudes.push(alt.altitude - m.position_m[2]);
            }
            let n = altitudes.len() as f64;
            let noise = (altitudes.iter().map(|a| a * a).sum::<f64>() / n).sqrt();
            (worst, noise)
        };
        let (calm_drift, calm_noise) = hover(None);
        assert!(
            calm_drift < 1e-9 && calm_noise == 0.0,
            "{calm_drift} {calm_noise}"
        );
        let tello = crate::Dynamics::default().disturbance;
        let (drift, noise) = hover(tello);
        // The wind moves it before its velocity loop leans into it, by centimetres, not metres.
        assert!(drift > 0.002 && drift < 0.1, "{drift}");
        assert!((noise - tello.unwrap().tof_std_m).abs() < 0.003, "{noise}");
    }
}
