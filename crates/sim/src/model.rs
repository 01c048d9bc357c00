//! One simulated Tello as a pure state machine: datagrams and time in, datagrams out.
//!
//! Times are seconds since the simulator started, passed in by the caller, so the model is
//! deterministic and tested without sockets. Behaviour follows the protocol spec's simulator
//! checklist; where the real drone is unconfirmed the choice is written next to the code.

use crate::disturbance::{Disturbance, Weather};
use crate::motion::{arc_through, Maneuver, Path, Profile};
use crate::response::RcResponse;
use faults::Rng;
use geometry::{tello_yaw_deg, wrap_rad, Pose, Vec3};
use serde::Serialize;
use std::net::SocketAddr;
use std::ops::{Add, Sub};
use tello::{Command, Direction, MissionPad, ParseError, Query, Reply, Rotation, Sdk, State};

/// How the drone moves. The SDK motions are fitted to the real flight in
/// `shared/data/tello-state`: `forward 50` took 2.24 s with `vgx` peaking at 3 dm/s, take-off
/// 8.7 s to about 0.8 m, landing 4.2 s. The `rc` response and the hover's disturbances are those
/// identified from the real flights in `shared/data/tello-telemetry` (`identify::Response::tello`);
/// [`Dynamics::ideal`] is the exact, undisturbed first-order drone for tests that need exact
/// motion.
#[derive(Debug, Clone, Serialize)]
pub struct Dynamics {
    /// `speed?` at power-on and the cruise speed of moves until `speed x` changes it.
    pub default_speed_cm_s: i32,
    /// Acceleration and braking of straight and curved motions.
    pub move_accel_m_s2: f64,
    /// Peak turn rate of `cw`/`ccw`.
    pub turn_rate_deg_s: f64,
    /// Turn acceleration and braking.
    pub turn_accel_deg_s2: f64,
    /// Height above the take-off point that `takeoff` climbs to.
    pub takeoff_height_m: f64,
    /// Motor spin-up before the take-off climb starts.
    pub takeoff_spinup_s: f64,
    /// Hover after the climb before `takeoff` answers.
    pub takeoff_settle_s: f64,
    /// Peak climb and descent speed (take-off, landing, `up`/`down`).
    pub vertical_speed_m_s: f64,
    /// Time on the ground after the descent before `land` answers.
    pub land_touchdown_s: f64,
    /// The `rc` response (`airswarm calibrate`): dead time, lag, gain and deadband per axis,
    /// tilt while a stick is held.
    pub response: identify::Response,
    /// Wind, gusts and sensor noise; None: a perfectly still hover and clean sensors.
    pub disturbance: Option<Disturbance>,
    /// Seconds of hovering a move waits before it answers.
    pub move_settle_s: f64,
    /// Battery drain, percent per second.
    pub drain_flying_pct_s: f64,
    /// Battery drain on the ground, percent per second.
    pub drain_idle_pct_s: f64,
}

impl Default for Dynamics {
    fn default() -> Self {
        let tello = identify::Response::tello();
        Dynamics {
            default_speed_cm_s: 30,
            move_accel_m_s2: 0.5,
            turn_rate_deg_s: 90.0,
            turn_accel_deg_s2: 180.0,
            takeoff_height_m: 0.8,
            takeoff_spinup_s: 0.8,
            takeoff_settle_s: 3.0,
            vertical_speed_m_s: 0.6,
            land_touchdown_s: 1.0,
            response: tello.clone(),
            disturbance: Some(Disturbance::from_hover(&tello.hover)),
            move_settle_s: 0.2,
            drain_flying_pct_s: 100.0 / 780.0,
            drain_idle_pct_s: 0.01,
        }
    }
}

impl Dynamics {
    /// The drone before identification ([`identify::Response::ideal`]), no wind and no sensor
    /// noise beyond rounding. For tests that need exact motion.
    pub fn ideal() -> Dynamics {
        Dynamics {
            response: identify::Response::ideal(),
            disturbance: None,
            ..Dynamics::default()
        }
    }

    /// The identified response without wind or sensor noise.
    pub fn calm() -> Dynamics {
        Dynamics {
            disturbance: None,
            ..Dynamics::default()
        }
    }
}

/// How the simulated drone handles a command.
enum Family {
    /// Answered at once: the session, the camera, ports, reads and other settings.
    Setting,
    /// Take-off, landing, the motors.
    Flight,
    /// Manoeuvres that answer when they end.
    Motion,
    Rc,
}

impl Family {
    /// Every command in exactly one family (a new command must be placed here to compile).
    fn of(c: &Command) -> Family {
        match c {
            Command::Takeoff
            | Command::Land
            | Command::Emergency
            | Command::Reboot
            | Command::MotorOn
            | Command::MotorOff
            | Command::ThrowFly => Family::Flight,
            Command::Move { .. }
            | Command::Rotate { .. }
            | Command::Flip(_)
            | Command::Go { .. }
            | Command::Curve { .. }
            | Command::Jump { .. } => Family::Motion,
            Command::Rc { .. } => Family::Rc,
            Command::Command
            | Command::Stop
            | Command::StreamOn
            | Command::StreamOff
            | Command::Speed { .. }
            | Command::MissionPadOn
            | Command::MissionPadOff
            | Command::Port { .. }
            | Command::Ext(_)
            | Command::Query(_)
            | Command::Wifi { .. }
            | Command::Ap { .. }
            | Command::MissionPadDirection(_)
            | Command::SetFps(_)
            | Command::SetBitrate(_)
            | Command::SetResolution(_)
            | Command::DownVision(_)
            | Command::Keepalive => Family::Setting,
        }
    }
}

/// What the drone does with a command that arrives while a manoeuvre runs (unconfirmed on real
/// drones; the spec lets a simulator choose).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum BusyPolicy {
    /// Answer `error Not joystick`.
    #[default]
    NotJoystick,
    /// Say nothing.
    Ignore,
}

/// Everything that makes one simulated drone itself.
#[derive(Debug, Clone)]
pub struct DroneSpec {
    /// The SDK version it speaks (which commands and state fields it has).
    pub sdk: Sdk,
    /// What `sn?` answers.
    pub serial: String,
    /// Where it starts, world frame.
    pub spawn: Pose,
    /// Seed of its own randomness (sensors, wind; in a fleet, its link faults too).
    pub seed: u64,
    /// Battery at power-on, percent.
    pub battery_pct: f64,
    /// Seconds without a command after which a hovering drone lands.
    pub watchdog_s: f64,
    /// What it does with a command that arrives during a manoeuvre.
    pub busy: BusyPolicy,
    /// How it moves.
    pub dynamics: Dynamics,
    /// Reproduce the EDU quirk: reply only to the first client that sent `command`.
    pub latch_first_client: bool,
}

impl DroneSpec {
    /// Drone `index` (0-based) of a fleet seeded with `seed`: its serial, seed and battery
    /// drawn from both, spawned at y = `index` m, the other settings at their defaults.
    pub fn new(index: usize, sdk: Sdk, seed: u64) -> DroneSpec {
        let mut rng = Rng::new(seed ^ (index as u64).wrapping_mul(0xA076_1D64_78BD_642F));
        const ALNUM: &[u8] = b"0123456789ABCDEFGHJKLMNPQRSTUVWXYZ";
        let serial: String = "0TQ"
            .chars()
            .chain((0..11).map(|_| ALNUM[(rng.next_u64() % ALNUM.len() as u64) as usize] as char))
            .collect();
        DroneSpec {
            sdk,
            serial,
            spawn: Pose::new(0.0, index as f64, 0.0, 0.0),
            seed: rng.next_u64(),
            battery_pct: 85.0 + 15.0 * rng.unit(),
            watchdog_s: 15.0,
            busy: BusyPolicy::default(),
            dynamics: Dynamics::default(),
            latch_first_client: false,
        }
    }
}

/// Where a simulated drone is in its flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
pub enum FlightPhase {
    /// On the ground, motors off.
    #[default]
    Landed,
    /// Spinning up or climbing after `takeoff`.
    TakingOff,
    /// In the air (hovering or moving).
    Flying,
    /// Descending after `land` (or an auto-landing).
    Landing,
    /// Motors cut mid-air: falling.
    Falling,
}

/// What the rest of AirSwarm may know of a simulated drone: its true pose and condition.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize)]
pub struct Truth {
    /// Simulator time it is for, s since the simulator started.
    pub t_s: f64,
    /// Position in the world frame, m.
    pub x_m: f64,
    /// See `x_m`.
    pub y_m: f64,
    /// See `x_m` (z up).
    pub z_m: f64,
    /// Heading in the world frame, counter-clockwise positive, rad.
    pub yaw_rad: f64,
    /// The body's pitch and roll (degrees, aerospace signs: nose up, right side down), as the
    /// state reports them before their noise and rounding; the camera, fixed to the body,
    /// tilts with them.
    #[serde(default)]
    pub pitch_deg: f64,
    /// See `pitch_deg`.
    #[serde(default)]
    pub roll_deg: f64,
    /// Velocity in the world frame, m/s.
    pub velocity_m_s: [f64; 3],
    /// Where it is in its flight.
    pub flight: FlightPhase,
    /// Battery, percent.
    pub battery_pct: f64,
    /// Whether a client has it in SDK mode (`command` sent; for an Anafi: connected).
    pub sdk_mode: bool,
    /// Motion commands the drone started, in order (a motion performed twice shows here).
    pub motions: Vec<String>,
    /// Landings it started on its own (watchdog or low battery).
    pub auto_landings: u32,
    /// Datagrams it ignored (not text, before SDK mode, from a second client, `rc` mid-motion).
    pub datagrams_ignored: u64,
}

impl Truth {
    /// The position and heading as a [`Pose`].
    pub fn pose(&self) -> Pose {
        Pose::new(self.x_m, self.y_m, self.z_m, self.yaw_rad)
    }
}

/// A datagram the drone sends.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// Where it goes.
    pub to: SocketAddr,
    /// Its payload.
    pub bytes: Vec<u8>,
    /// A state datagram (not a reply): the fleet applies the state faults to it.
    pub is_state: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum ActiveKind {
    Takeoff,
    Land,
    Other,
}

#[derive(Debug, Clone)]
struct Active {
    kind: ActiveKind,
    maneuver: Maneuver,
    t0: f64,
    reply_to: Option<SocketAddr>,
}

/// One simulated Tello: protocol, flight and sensors, advanced by the caller's times.
pub struct DroneModel {
    spec: DroneSpec,
    rng: Rng,
    sdk_mode: bool,
    client: Option<SocketAddr>,
    state_port: u16,
    video_port: u16,
    streaming: bool,
    pads_on: bool,
    flight: FlightPhase,
    pose: Pose,
    velocity: Vec3,
    yaw_rate: f64,
    accel_body: Vec3,
    response: RcResponse,
    weather: Option<Weather>,
    /// The wind's part of `velocity` in the last step.
    wind_m_s: Vec3,
    active: Option<Active>,
    speed_cm_s: i32,
    battery_pct: f64,
    temp_c: f64,
    motor_time_s: f64,
    baro_zero_m: f64,
    takeoff_z: f64,
    last_command_s: f64,
    last_step_s: f64,
    next_state_s: f64,
    motions: Vec<String>,
    auto_landings: u32,
    ignored: u64,
}

impl DroneModel {
    /// A drone on the ground at its spawn, not yet in SDK mode.
    pub fn new(spec: DroneSpec) -> DroneModel {
        let mut rng = Rng::new(spec.seed);
        let baro_zero_m = -150.0 + 300.0 * rng.unit();
        DroneModel {
            rng,
            sdk_mode: false,
            client: None,
            state_port: 8890,
            video_port: 11111,
            streaming: false,
            pads_on: false,
            flight: FlightPhase::Landed,
            pose: spec.spawn,
            velocity: Vec3::ZERO,
            yaw_rate: 0.0,
            accel_body: Vec3::ZERO,
            response: RcResponse::new(spec.dynamics.response.clone()),
            weather: spec
                .dynamics
                .disturbance
                .map(|d| Weather::new(d, spec.seed)),
            wind_m_s: Vec3::ZERO,
            active: None,
            speed_cm_s: spec.dynamics.default_speed_cm_s,
            battery_pct: spec.battery_pct,
            temp_c: 60.0,
            motor_time_s: 0.0,
            baro_zero_m,
            takeoff_z: spec.spawn.position_m.z,
            last_command_s: 0.0,
            last_step_s: 0.0,
            next_state_s: 0.0,
            motions: Vec::new(),
            auto_landings: 0,
            ignored: 0,
            spec,
        }
    }

    /// Its true pose and condition, stamped `now_s`.
    pub fn truth(&self, now_s: f64) -> Truth {
        let (pitch_deg, roll_deg) = self.tilt_deg();
        Truth {
            t_s: now_s,
            x_m: self.pose.position_m.x,
            y_m: self.pose.position_m.y,
            z_m: self.pose.position_m.z,
            yaw_rad: self.pose.yaw_rad,
            pitch_deg,
            roll_deg,
            velocity_m_s: [self.velocity.x, self.velocity.y, self.velocity.z],
            flight: self.flight,
            battery_pct: self.battery_pct,
            sdk_mode: self.sdk_mode,
            motions: self.motions.clone(),
            auto_landings: self.auto_landings,
            datagrams_ignored: self.ignored,
        }
    }

    /// Whether video is on (`streamon` and no `streamoff` since).
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// The address and port video would go to (the client's, per `port`).
    pub fn video_destination(&self) -> Option<SocketAddr> {
        self.client
            .map(|c| SocketAddr::new(c.ip(), self.video_port))
    }

    fn airborne(&self) -> bool {
        matches!(
            self.flight,
            FlightPhase::TakingOff | FlightPhase::Flying | FlightPhase::Landing
        )
    }

    /// Handles one command datagram from `from`; returns the immediate replies.
    pub fn on_datagram(&mut self, now_s: f64, from: SocketAddr, bytes: &[u8]) -> Vec<Outgoing> {
        self.step(now_s);
        let mut out = Vec::new();
        let reply = |out: &mut Vec<Outgoing>, r: Reply| {
            out.push(Outgoing {
                to: from,
                bytes: r.to_string().into_bytes(),
                is_state: false,
            })
        };
        if self.spec.latch_first_client {
            if let Some(c) = self.client {
                if c != from {
                    self.ignored += 1;
                    return out;
                }
            }
        }
        let command = match Command::parse(bytes, self.spec.sdk) {
            Ok(c) => c,
            Err(ParseError::NotText | ParseError::Empty) => {
                self.ignored += 1;
                return out;
            }
            Err(e) => {
                if !self.sdk_mode {
                    self.ignored += 1;
                    return out;
                }
                self.last_command_s = now_s;
                // Range errors answer `out of range` (seen on real drones for `go`); unknown words
                // `unknown command: <word>`; malformed arguments plain `error`.
                let r = match e {
                    ParseError::Unknown(w) => Reply::UnknownCommand(Some(w)),
                    ParseError::Invalid(
                        tello::CommandError::OutOfRange { .. }
                        | tello::CommandError::TooShort { .. }
                        | tello::CommandError::CurveRadius { .. },
                    ) => Reply::OutOfRange,
                    _ => Reply::Error(tello::ErrorReason::Generic),
                };
                reply(&mut out, r);
                return out;
            }
        };
        if !self.sdk_mode && command != Command::Command {
            // Before `command` the real drone's behaviour is unconfirmed; we stay silent.
            self.ignored += 1;
            return out;
        }
        self.last_command_s = now_s;
        if let Command::Query(q) = command {
            reply(&mut out, self.answer(q));
            return out;
        }
        match (&command, self.active.as_ref().map(|a| a.kind)) {
            (Command::Emergency, _) => {
                self.cut_motors();
                return out;
            }
            (_, Some(ActiveKind::Land))
                if self.active.as_ref().is_some_and(|a| a.reply_to.is_none()) =>
            {
                reply(&mut out, Reply::Error(tello::ErrorReason::AutoLand));
                return out;
            }
            (Command::Stop, Some(_)) => {
                let cancelled = self.active.take();
                let hovering =
                    self.flight == FlightPhase::Flying || self.flight == FlightPhase::TakingOff;
                self.flight = if hovering {
                    FlightPhase::Flying
                } else {
                    self.flight
                };
                reply(&mut out, Reply::Ok);
                if let Some(to) = cancelled.and_then(|a| a.reply_to) {
                    out.push(Outgoing {
                        to,
                        bytes: b"forced stop".to_vec(),
                        is_state: false,
                    });
                }
                return out;
            }
            (Command::Rc { .. }, Some(_)) => {
                self.ignored += 1;
                return out;
            }
            (_, Some(_)) => {
                if self.spec.busy == BusyPolicy::NotJoystick {
                    reply(&mut out, Reply::Error(tello::ErrorReason::NotJoystick));
                }
                return out;
            }
            _ => {}
        }
        if let Some(r) = self.execute(now_s, from, &command) {
            reply(&mut out, r);
        }
        out
    }

    /// Runs a command when no manoeuvre is active, by family. `None`: no reply now (rc, or a
    /// motion that answers when it ends).
    fn execute(&mut self, now_s: f64, from: SocketAddr, command: &Command) -> Option<Reply> {
        match Family::of(command) {
            Family::Flight => self.flight_command(now_s, from, command),
            Family::Motion => match self.maneuver(command) {
                Ok(m) => {
                    self.begin(now_s, ActiveKind::Other, m, Some(from), command);
                    None
                }
                Err(reply) => reply,
            },
            Family::Rc => {
                if let Command::Rc {
                    left_right,
                    forward_back,
                    up_down,
                    yaw,
                } = command
                {
                    // Ignored on the ground (tello_ros notes); the last setpoint persists in the
                    // air.
                    if self.flight == FlightPhase::Flying {
                        self.response
                            .set(now_s, [*left_right, *forward_back, *up_down, *yaw]);
                    }
                }
                None
            }
            Family::Setting => Some(self.setting(from, command)),
        }
    }

    /// The session, the camera, ports and other settings: answered at once.
    fn setting(&mut self, from: SocketAddr, command: &Command) -> Reply {
        match command {
            Command::Command => {
                self.sdk_mode = true;
                self.client = Some(from);
            }
            Command::StreamOn => self.streaming = true,
            Command::StreamOff => self.streaming = false,
            Command::Speed { speed_cm_s } => self.speed_cm_s = *speed_cm_s,
            Command::MissionPadOn => self.pads_on = true,
            Command::MissionPadOff => self.pads_on = false,
            Command::Port {
                state_port,
                video_port,
            } => {
                self.state_port = *state_port as u16;
                self.video_port = *video_port as u16;
            }
            Command::Ext(_) => {
                return Reply::Error(tello::ErrorReason::Other(
                    "no open-source controller".into(),
                ))
            }
            Command::Query(q) => return self.answer(*q),
            // The rest of the settings (stop outside a manoeuvre, Wi-Fi, fps, bitrate, ...):
            // accepted, nothing simulated changes. `execute` sends only settings here.
            _ => {}
        }
        Reply::Ok
    }

    /// Take-off, landing, the motors.
    fn flight_command(&mut self, now_s: f64, from: SocketAddr, command: &Command) -> Option<Reply> {
        let generic = Some(Reply::Error(tello::ErrorReason::Generic));
        match command {
            Command::Takeoff => {
                if self.flight != FlightPhase::Landed || self.battery_pct < 10.0 {
                    return generic;
                }
                let d = &self.spec.dynamics;
                let here = self.pose.position_m;
                self.takeoff_z = here.z;
                let to = here.add(Vec3::new(0.0, 0.0, d.takeoff_height_m));
                let mut m = self.line(to, d.vertical_speed_m_s);
                m.lead_s = d.takeoff_spinup_s;
                m.settle_s = d.takeoff_settle_s;
                self.flight = FlightPhase::TakingOff;
                self.begin(now_s, ActiveKind::Takeoff, m, Some(from), command);
                None
            }
            Command::Land => {
                if self.flight != FlightPhase::Flying {
                    return generic;
                }
                self.start_landing(now_s, Some(from), command);
                None
            }
            Command::Emergency | Command::Reboot => {
                self.cut_motors();
                if *command == Command::Reboot {
                    self.sdk_mode = false;
                    self.client = None;
                }
                None
            }
            Command::MotorOn | Command::MotorOff if self.flight == FlightPhase::Landed => {
                Some(Reply::Ok)
            }
            _ => generic,
        }
    }

    /// A straight flight from here to `to` at `speed_m_s`.
    fn line(&self, to: Vec3, speed_m_s: f64) -> Maneuver {
        let d = &self.spec.dynamics;
        let here = self.pose.position_m;
        Maneuver {
            path: Path::Line { from: here, to },
            profile: Profile::new(to.sub(here).norm(), speed_m_s, d.move_accel_m_s2),
            yaw_rad: self.pose.yaw_rad,
            settle_s: d.move_settle_s,
            lead_s: 0.0,
        }
    }

    /// The manoeuvre a motion command flies from here, or the reply that refuses it.
    fn maneuver(&self, command: &Command) -> Result<Maneuver, Option<Reply>> {
        let d = &self.spec.dynamics;
        let motor_stop = Some(Reply::Error(tello::ErrorReason::MotorStop));
        let no_pad = || {
            Some(Reply::Error(tello::ErrorReason::Other(
                "Not valid marker".into(),
            )))
        };
        let here = self.pose.position_m;
        let yaw = self.pose.yaw_rad;
        // Body frame of `go`/`curve` coordinates: x forward, y left, z up (cm).
        let to_world = |p: [i32; 3]| {
            here.add(
                self.pose
                    .body_to_world(Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64).scale(0.01)),
            )
        };
        let floor = self.takeoff_z + 0.2;
        match command {
            // No mission pads in the simulated arena.
            Command::Jump { .. } => return Err(no_pad()),
            Command::Go { pad: Some(_), .. } | Command::Curve { pad: Some(_), .. } => {
                return Err(no_pad())
            }
            _ if self.flight != FlightPhase::Flying => return Err(motor_stop),
            _ => {}
        }
        let speed = self.speed_cm_s as f64 / 100.0;
        let m = match command {
            Command::Move {
                direction,
                distance_cm,
            } => {
                let dist = *distance_cm as f64 / 100.0;
                let body = match direction {
                    Direction::Up => Vec3::new(0.0, 0.0, dist),
                    Direction::Down => Vec3::new(0.0, 0.0, -dist),
                    Direction::Left => Vec3::new(0.0, dist, 0.0),
                    Direction::Right => Vec3::new(0.0, -dist, 0.0),
                    Direction::Forward => Vec3::new(dist, 0.0, 0.0),
                    Direction::Back => Vec3::new(-dist, 0.0, 0.0),
                };
                let mut to = here.add(self.pose.body_to_world(body));
                to.z = to.z.max(floor);
                let v = if matches!(direction, Direction::Up | Direction::Down) {
                    speed.min(d.vertical_speed_m_s)
                } else {
                    speed
                };
                self.line(to, v)
            }
            Command::Rotate {
                rotation,
                angle_deg,
            } => {
                let sign = if *rotation == Rotation::Clockwise {
                    -1.0
                } else {
                    1.0
                };
                let delta = sign * (*angle_deg as f64).to_radians();
                Maneuver {
                    path: Path::Turn {
                        at: here,
                        from_yaw: yaw,
                        delta_rad: delta,
                    },
                    profile: Profile::new(
                        delta.abs(),
                        d.turn_rate_deg_s.to_radians(),
                        d.turn_accel_deg_s2.to_radians(),
                    ),
                    yaw_rad: yaw,
                    settle_s: d.move_settle_s,
                    lead_s: 0.0,
                }
            }
            Command::Flip(_) => {
                if self.battery_pct < 50.0 {
                    return Err(Some(Reply::Error(tello::ErrorReason::Generic)));
                }
                Maneuver {
                    path: Path::Flip { at: here },
                    profile: Profile::new(1.0, 1.0, 4.0),
                    yaw_rad: yaw,
                    settle_s: 0.5,
                    lead_s: 0.0,
                }
            }
            Command::Go {
                x_cm,
                y_cm,
                z_cm,
                speed_cm_s,
                ..
            } => {
                let mut to = to_world([*x_cm, *y_cm, *z_cm]);
                to.z = to.z.max(floor);
                self.line(to, *speed_cm_s as f64 / 100.0)
            }
            Command::Curve {
                p1_cm,
                p2_cm,
                speed_cm_s,
                ..
            } => {
                // Radius and collinearity were checked by the parser.
                let (path, len) =
                    arc_through(here, to_world(*p1_cm), to_world(*p2_cm)).ok_or(None)?;
                Maneuver {
                    path,
                    profile: Profile::new(len, *speed_cm_s as f64 / 100.0, d.move_accel_m_s2),
                    yaw_rad: yaw,
                    settle_s: d.move_settle_s,
                    lead_s: 0.0,
                }
            }
            // Only motion commands reach here.
            _ => return Err(Some(Reply::Error(tello::ErrorReason::Generic))),
        };
        Ok(m)
    }

    fn begin(
        &mut self,
        now_s: f64,
        kind: ActiveKind,
        maneuver: Maneuver,
        reply_to: Option<SocketAddr>,
        c: &Command,
    ) {
        self.motions.push(c.to_string());
        self.response.reset(now_s);
        self.active = Some(Active {
            kind,
            maneuver,
            t0: now_s,
            reply_to,
        });
    }

    fn start_landing(&mut self, now_s: f64, reply_to: Option<SocketAddr>, c: &Command) {
        let d = &self.spec.dynamics;
        let here = self.pose.position_m;
        let to = Vec3::new(here.x, here.y, self.takeoff_z);
        let m = Maneuver {
            path: Path::Line { from: here, to },
            profile: Profile::new(here.z - to.z, d.vertical_speed_m_s, d.move_accel_m_s2),
            yaw_rad: self.pose.yaw_rad,
            settle_s: d.land_touchdown_s,
            lead_s: 0.0,
        };
        self.flight = FlightPhase::Landing;
        self.begin(now_s, ActiveKind::Land, m, reply_to, c);
    }

    fn cut_motors(&mut self) {
        self.active = None;
        self.response.reset(self.last_step_s);
        self.flight = if self.pose.position_m.z > self.takeoff_z + 0.01 {
            FlightPhase::Falling
        } else {
            FlightPhase::Landed
        };
    }

    fn answer(&mut self, q: Query) -> Reply {
        let v = |s: String| Reply::Value(s);
        let st = self.state_now();
        match q {
            Query::Speed => v(format!("{:.1}", self.speed_cm_s as f64)),
            Query::Battery => v(format!("{}", st.battery_pct)),
            Query::Time => v(format!("{}s", st.motor_time_s)),
            Query::Wifi => v("90".into()),
            Query::Sdk => v(self.spec.sdk.sdk_reply().unwrap_or("unknown").into()),
            Query::Sn => v(self.spec.serial.clone()),
            Query::Hardware => v("TELLO".into()),
            Query::Ssid => v(format!(
                "TELLO-{}",
                &self.spec.serial[self.spec.serial.len() - 6..]
            )),
            Query::WifiVersion | Query::Ap => Reply::Error(tello::ErrorReason::Generic),
            Query::Height => v(format!("{}dm", (st.height_m * 10.0).round() as i64)),
            Query::Tof => v(format!("{}mm", (st.tof_m * 1000.0).round() as i64)),
            Query::Temp => v(format!("{}~{}C", st.temp_low_c, st.temp_high_c)),
            Query::Attitude => v(format!(
                "pitch:{};roll:{};yaw:{};",
                st.pitch_deg, st.roll_deg, st.yaw_deg
            )),
            Query::Baro => v(format!("{:.2}", st.baro_m)),
            Query::Acceleration => {
                let a = st.accel_m_s2.map(tello::units::m_s2_to_milli_g);
                v(format!("agx:{:.2};agy:{:.2};agz:{:.2};", a[0], a[1], a[2]))
            }
            Query::Active => v(if self.airborne() { "1" } else { "0" }.into()),
        }
    }

    /// Advances the physics to `now_s`; returns replies of manoeuvres that ended.
    pub fn step(&mut self, now_s: f64) -> Vec<Outgoing> {
        let dt = now_s - self.last_step_s;
        if dt <= 0.0 {
            return Vec::new();
        }
        self.last_step_s = now_s;
        let mut out = Vec::new();
        let d = self.spec.dynamics.clone();
        let before = self.pose;
        let v_before = self.velocity;
        if let Some(a) = &self.active {
            let t = now_s - a.t0;
            self.pose = a.maneuver.pose_at(t);
            if t >= a.maneuver.total_s() {
                let done = self.active.take().expect("active manoeuvre");
                match done.kind {
                    ActiveKind::Takeoff => self.flight = FlightPhase::Flying,
                    ActiveKind::Land => self.flight = FlightPhase::Landed,
                    ActiveKind::Other => {}
                }
                self.last_command_s = now_s;
                if let Some(to) = done.reply_to {
                    out.push(Outgoing {
                        to,
                        bytes: b"ok".to_vec(),
                        is_state: false,
                    });
                }
            }
        } else if self.flight == FlightPhase::Flying {
            // Each axis answers its stick after its dead time, with its own lag.
            let body = self.response.step(now_s, dt);
            self.yaw_rate = body.yaw_rate_deg_s.to_radians();
            let v = self.pose.body_to_world(body.body_m_s);
            // The drone's own response above, the air's motion on top.
            self.wind_m_s = self.weather.as_mut().map_or(Vec3::ZERO, |w| w.step(dt));
            let v = v.add(self.wind_m_s);
            let mut p = self.pose.position_m.add(v.scale(dt));
            p.z = p.z.max(self.takeoff_z + 0.2);
            self.pose = Pose {
                position_m: p,
                yaw_rad: wrap_rad(self.pose.yaw_rad + self.yaw_rate * dt),
            };
        } else if self.flight == FlightPhase::Falling {
            let mut p = self.pose.position_m.add(self.velocity.scale(dt));
            p.z -= 0.5 * 9.81 * dt * dt;
            if p.z <= self.takeoff_z {
                p.z = self.takeoff_z;
                self.flight = FlightPhase::Landed;
            }
            self.pose.position_m = p;
        }
        if self.flight == FlightPhase::Falling {
            self.velocity.z -= 9.81 * dt;
        } else {
            self.velocity = self.pose.position_m.sub(before.position_m).scale(1.0 / dt);
        }
        if self.flight == FlightPhase::Landed {
            self.velocity = Vec3::ZERO;
            self.yaw_rate = 0.0;
        } else if self.active.is_some() {
            self.yaw_rate = wrap_rad(self.pose.yaw_rad - before.yaw_rad) / dt;
        }
        let a_world = self.velocity.sub(v_before).scale(1.0 / dt);
        let a_body = self.pose.world_to_body(a_world);
        // Low-pass the finite-difference acceleration, as the IMU's filtered output would be.
        self.accel_body = self
            .accel_body
            .add(a_body.sub(self.accel_body).scale((dt / 0.1).min(1.0)));

        let motors = self.flight != FlightPhase::Landed;
        self.battery_pct = (self.battery_pct
            - dt * if motors {
                d.drain_flying_pct_s
            } else {
                d.drain_idle_pct_s
            })
        .max(0.0);
        if motors {
            self.motor_time_s += dt;
        }
        // Boards heat up on the ground (84-88 C in captures) and cool under the propellers.
        let target = if motors { 65.0 } else { 86.0 };
        self.temp_c += (target - self.temp_c) * (1.0 - (-dt / 120.0).exp());

        // The 15 s watchdog counts from the end of the last command; low battery lands too.
        let idle = self.active.is_none() && self.flight == FlightPhase::Flying;
        if idle && (now_s - self.last_command_s >= self.spec.watchdog_s || self.battery_pct < 5.0) {
            self.auto_landings += 1;
            self.start_landing(now_s, None, &Command::Land);
        }
        out
    }

    /// The state datagram due at `now_s` (10 Hz after `command`), if any.
    pub fn state_due(&mut self, now_s: f64) -> Option<Outgoing> {
        if !self.sdk_mode || now_s < self.next_state_s {
            return None;
        }
        let client = self.client?;
        self.next_state_s = (self.next_state_s + 0.1).max(now_s);
        let bytes = format!("{}\r\n", self.state_now()).into_bytes();
        Some(Outgoing {
            to: SocketAddr::new(client.ip(), self.state_port),
            bytes,
            is_state: true,
        })
    }

    /// The body's pitch and roll now (degrees, aerospace signs). In rc flight a response with
    /// an identified tilt tilts with the held stick; otherwise (manoeuvres, the ideal drone)
    /// the tilt follows the acceleration.
    fn tilt_deg(&self) -> (f64, f64) {
        let g = tello::units::G_M_S2;
        let a = self.accel_body;
        let rc_flight = self.flight == FlightPhase::Flying && self.active.is_none();
        match &self.response {
            r if rc_flight && r.tilts() => r.tilt_deg(self.last_step_s),
            _ => (
                -(a.x / g).atan().to_degrees(),
                (-a.y / g).atan().to_degrees(),
            ),
        }
    }

    /// The state string's view of the drone now.
    pub fn state_now(&mut self) -> State {
        let g = tello::units::G_M_S2;
        let a = self.accel_body;
        let noise = |rng: &mut Rng, k: f64| rng.signed() * k;
        // Tello axes: velocity in the power-on frame as x forward, y right, z down (the real
        // flight's `vgz` is negative while climbing, `vgy` negative while moving left).
        let spawn = Pose {
            position_m: Vec3::ZERO,
            yaw_rad: self.spec.spawn.yaw_rad,
        };
        let v = spawn.world_to_body(self.velocity);
        let height = self.pose.position_m.z - self.takeoff_z;
        let pad = match self.spec.sdk {
            Sdk::V1_3 => None,
            Sdk::V2_0 => Some(MissionPad {
                id: -1,
                offset_m: [0.0; 3],
                attitude_deg: [0; 3],
            }),
            Sdk::V3_0 if self.pads_on => Some(MissionPad {
                id: -1,
                offset_m: [-1.0; 3],
                attitude_deg: [0; 3],
            }),
            Sdk::V3_0 => Some(MissionPad {
                id: -2,
                offset_m: [-2.0; 3],
                attitude_deg: [0; 3],
            }),
        };
        let airborne = self.flight != FlightPhase::Landed;
        let tilt = self.tilt_deg();
        // Sensor noise only in the air: on the ground the ToF reads its floor and the IMU is still.
        let (tof_noise, pitch_noise, roll_noise) = match &mut self.weather {
            Some(w) if airborne => (
                w.tof_noise_m(),
                w.attitude_noise_deg(),
                w.attitude_noise_deg(),
            ),
            _ => (0.0, 0.0, 0.0),
        };
        let rng = &mut self.rng;
        State {
            pad,
            pitch_deg: (tilt.0 + pitch_noise).round() as i32,
            roll_deg: (tilt.1 + roll_noise).round() as i32,
            yaw_deg: tello_yaw_deg(self.pose.yaw_rad - self.spec.spawn.yaw_rad).round() as i32,
            velocity_m_s: [v.x, -v.y, -v.z].map(|c| (c * 10.0).round() / 10.0),
            temp_low_c: self.temp_c.round() as i32,
            temp_high_c: self.temp_c.round() as i32 + 2,
            // Downward range: 10 cm minimum on the ground.
            tof_m: ((height + 0.1 + tof_noise).max(0.1) * 100.0).round() / 100.0,
            height_m: (height * 10.0).round() / 10.0,
            battery_pct: self.battery_pct.ceil() as i32,
            baro_m: self.baro_zero_m + height + noise(rng, 0.15),
            motor_time_s: self.motor_time_s as i32,
            accel_m_s2: [
                a.x + if airborne {
                    noise(rng, 0.2)
                } else {
                    noise(rng, 0.05)
                },
                -a.y + if airborne {
                    noise(rng, 0.2)
                } else {
                    noise(rng, 0.05)
                },
                -(g + a.z)
                    + if airborne {
                        noise(rng, 0.4)
                    } else {
                        noise(rng, 0.05)
                    },
            ]
            .map(|c| (c / g * 1000.0).round() * g / 1000.0),
            extra: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CLIENT: &str = "127.0.0.1:40000";

    struct Harness {
        m: DroneModel,
        t: f64,
        from: SocketAddr,
    }

    impl Harness {
        fn new(sdk: Sdk) -> Harness {
            Harness::with(sdk, Dynamics::default())
        }
        fn with(sdk: Sdk, dynamics: Dynamics) -> Harness {
            let mut spec = DroneSpec::new(0, sdk, 42);
            spec.battery_pct = 90.0;
            spec.dynamics = dynamics;
            Harness {
                m: DroneModel::new(spec),
                t: 0.0,
                from: CLIENT.parse().unwrap(),
            }
        }
        fn send(&mut self, cmd: &str) -> Vec<String> {
            let out = self.m.on_datagram(self.t, self.from, cmd.as_bytes());
            out.into_iter()
                .filter(|o| !o.is_state)
                .map(|o| String::from_utf8(o.bytes).unwrap())
                .collect()
        }
        /// Advances time in 20 ms steps until a reply comes or `limit_s` passes.
        fn wait_reply(&mut self, limit_s: f64) -> Option<(String, f64)> {
            let t0 = self.t;
            while self.t - t0 < limit_s {
                self.t += 0.02;
                let out = self.m.step(self.t);
                if let Some(o) = out.into_iter().find(|o| !o.is_state) {
                    return Some((String::from_utf8(o.bytes).unwrap(), self.t - t0));
                }
            }
            None
        }
        fn run(&mut self, cmd: &str) -> (String, f64) {
            let now = self.send(cmd);
            if let Some(r) = now.into_iter().next() {
                return (r, 0.0);
            }
            self.wait_reply(120.0).expect("a reply")
        }
        fn pose(&self) -> Pose {
            self.m.truth(self.t).pose()
        }
    }

    #[test]
    fn flies_the_real_logged_mission_with_the_real_replies_and_timing() {
        let mut h = Harness::new(Sdk::V1_3);
        assert_eq!(h.run("command").0, "ok");
        let (r, t) = h.run("takeoff");
        assert_eq!(r, "ok");
        assert!((4.0..10.0).contains(&t), "takeoff took {t}");
        assert!((h.pose().position_m.z - 0.8).abs() < 0.01);
        let (r, t) = h.run("forward 50");
        assert_eq!(r, "ok");
        // The real drone took 2.24 s.
        assert!((1.8..2.8).contains(&t), "forward 50 took {t}");
        assert!((h.pose().position_m.x - 0.5).abs() < 0.01);
        for (c, x, y) in [
            ("left 50", 0.5, 0.5),
            ("back 50", 0.0, 0.5),
            ("right 50", 0.0, 0.0),
        ] {
            assert_eq!(h.run(c).0, "ok");
            let p = h.pose().position_m;
            assert!(
                (p.x - x).abs() < 0.01 && (p.y - y).abs() < 0.01,
                "{c}: {p:?}"
            );
        }
        let (r, t) = h.run("land");
        assert_eq!(r, "ok");
        assert!((2.0..6.0).contains(&t), "land took {t}");
        assert!(h.pose().position_m.z.abs() < 1e-9);
        assert_eq!(h.m.truth(h.t).motions.len(), 6);
    }

    #[test]
    fn rotates_and_reports_clockwise_yaw() {
        let mut h = Harness::new(Sdk::V2_0);
        h.run("command");
        h.run("takeoff");
        assert_eq!(h.run("cw 90").0, "ok");
        assert!((h.pose().yaw_deg() + 90.0).abs() < 0.01);
        assert_eq!(h.m.state_now().yaw_deg, 90);
        // Forward is now world -y (the drone faces right of its spawn heading).
        h.run("forward 100");
        let p = h.pose().position_m;
        assert!((p.y + 1.0).abs() < 0.01 && p.x.abs() < 0.01, "{p:?}");
        assert_eq!(h.run("ccw 180").0, "ok");
        assert_eq!(h.m.state_now().yaw_deg, -90);
    }

    #[test]
    fn go_and_curve_fly_in_the_body_frame() {
        let mut h = Harness::new(Sdk::V2_0);
        h.run("command");
        h.run("takeoff");
        assert_eq!(h.run("go 100 50 30 50").0, "ok");
        let p = h.pose().position_m;
        assert!(
            (p.x - 1.0).abs() < 0.01 && (p.y - 0.5).abs() < 0.01 && (p.z - 1.1).abs() < 0.01,
            "{p:?}"
        );
        assert_eq!(h.run("curve 100 100 0 200 0 0 30").0, "ok");
        let p = h.pose().position_m;
        assert!(
            (p.x - 3.0).abs() < 0.01 && (p.y - 0.5).abs() < 0.01,
            "{p:?}"
        );
        assert_eq!(h.run("go 10 10 10 20").0, "out of range");
        assert_eq!(h.run("curve 100 0 0 200 0 0 30").0, "out of range");
    }

    #[test]
    fn answers_errors_like_a_real_drone() {
        let mut h = Harness::new(Sdk::V2_0);
        assert!(h.send("takeoff").is_empty(), "silent before SDK mode");
        h.run("command");
        assert_eq!(h.run("forward 50").0, "error Motor stop");
        assert_eq!(h.run("land").0, "error");
        assert_eq!(h.run("forward 5").0, "out of range");
        assert_eq!(h.run("dance").0, "unknown command: dance");
        assert_eq!(h.run("port 9000 9001").0, "unknown command: port");
        assert_eq!(h.run("forward x").0, "error");
        assert!(h.send("\u{0}\u{0}").is_empty());
        assert!(h.send("rc 10 0 0 0").is_empty());
        assert_eq!(h.run("height?").0, "0dm");
        assert_eq!(h.run("tof?").0, "100mm");
        assert_eq!(h.run("sdk?").0, "20");
        assert_eq!(h.run("battery?").0, "90");
        assert_eq!(h.run("speed?").0, "30.0");
        assert!(h.run("sn?").0.starts_with("0TQ"));
        let mut old = Harness::new(Sdk::V1_3);
        old.run("command");
        assert_eq!(old.run("sdk?").0, "unknown command: sdk?");
    }

    #[test]
    fn stop_cancels_a_move_with_forced_stop() {
        let mut h = Harness::new(Sdk::V2_0);
        h.run("command");
        h.run("takeoff");
        assert!(h.send("forward 200").is_empty());
        h.t += 1.0;
        h.m.step(h.t);
        assert_eq!(h.send("battery?"), vec!["90"]);
        assert_eq!(h.send("speed 50"), vec!["error Not joystick"]);
        assert_eq!(h.send("stop"), vec!["ok", "forced stop"]);
        let x = h.pose().position_m.x;
        assert!(x > 0.05 && x < 1.0, "{x}");
        assert!(
            h.wait_reply(10.0).is_none(),
            "the cancelled move never answers"
        );
        // It brakes from cruise speed within a few rc time constants and then holds still.
        assert!(
            (h.pose().position_m.x - x).abs() < 0.15,
            "hovering near the stop point"
        );
        assert!(h.m.truth(h.t).velocity_m_s[0].abs() < 0.01);
    }

    #[test]
    fn emergency_cuts_motors_without_reply() {
        let mut h = Harness::new(Sdk::V2_0);
        h.run("command");
        h.run("takeoff");
        assert!(h.send("emergency").is_empty());
        h.wait_reply(2.0);
        assert_eq!(h.m.truth(h.t).flight, FlightPhase::Landed);
        assert!(h.pose().position_m.z.abs() < 1e-9);
    }

    #[test]
    fn watchdog_lands_after_15_s_without_commands() {
        let mut h = Harness::new(Sdk::V2_0);
        h.run("command");
        h.run("takeoff");
        h.t += 14.0;
        h.m.step(h.t);
        assert_eq!(h.m.truth(h.t).flight, FlightPhase::Flying);
        h.send("rc 0 0 0 0");
        h.t += 14.0;
        h.m.step(h.t);
        assert_eq!(
            h.m.truth(h.t).flight,
            FlightPhase::Flying,
            "rc resets the watchdog"
        );
        h.t += 1.1;
        h.m.step(h.t);
        assert_eq!(h.m.truth(h.t).flight, FlightPhase::Landing);
        assert_eq!(h.send("forward 50"), vec!["error Auto land"]);
        h.wait_reply(10.0);
        assert_eq!(h.m.truth(h.t).flight, FlightPhase::Landed);
        assert_eq!(h.m.truth(h.t).auto_landings, 1);
    }

    #[test]
    fn by_default_rc_answers_as_the_identified_tello_late_and_slow() {
        let tello = identify::Response::tello();
        let mut h = Harness::with(Sdk::V2_0, Dynamics::calm());
        h.run("command");
        h.run("takeoff");
        h.send("rc 0 50 0 0");
        let t0 = h.t;
        let mut moved_at = None;
        while h.t - t0 < 6.0 {
            h.t += 0.02;
            h.m.step(h.t);
            if moved_at.is_none() && h.m.truth(h.t).velocity_m_s[0] > 0.01 {
                moved_at = Some(h.t - t0);
            }
        }
        // Nothing for the dead time (0.5 s), then the identified gain at stick 50.
        let moved_at = moved_at.unwrap();
        assert!((moved_at - tello.forward.delay_s).abs() < 0.1, "{moved_at}");
        let v = h.m.truth(h.t).velocity_m_s[0];
        assert!((v - tello.forward.steady(50.0)).abs() < 0.01, "{v}");
        // A tilt while the stick is held: the forward stick pitches the nose down.
        assert!(
            h.m.state_now().pitch_deg < -2,
            "{}",
            h.m.state_now().pitch_deg
        );
        // A stick inside the deadband moves nothing.
        h.send("rc 0 5 0 0");
        for _ in 0..300 {
            h.t += 0.02;
            h.m.step(h.t);
        }
        assert!(h.m.truth(h.t).velocity_m_s[0].abs() < 1e-3);
    }

    #[test]
    fn a_hover_drifts_in_the_wind_by_default_and_not_when_calm() {
        let drift = |dynamics: Dynamics| {
            let mut h = Harness::with(Sdk::V2_0, dynamics);
            h.run("command");
            h.run("takeoff");
            let p0 = h.m.truth(h.t);
            let mut tofs = Vec::new();
            for k in 0..500 {
                h.t += 0.02;
                h.m.step(h.t);
                // The watchdog would land it after 15 s of silence.
                if k % 100 == 0 {
                    h.send("rc 0 0 0 0");
                }
                tofs.push(h.m.state_now().tof_m);
            }
            let p1 = h.m.truth(h.t);
            let moved = (p1.x_m - p0.x_m).hypot(p1.y_m - p0.y_m);
            tofs.sort_by(f64::total_cmp);
            (moved, tofs[tofs.len() - 1] - tofs[0])
        };
        let (windy, tof_spread) = drift(Dynamics::default());
        // 10 s at about 1-2 cm/s: a few centimetres, as a real Tello drifts with no correction.
        assert!((0.01..0.5).contains(&windy), "{windy}");
        assert!(tof_spread >= 0.02, "ToF noise: {tof_spread}");
        let (calm, tof_spread) = drift(Dynamics::calm());
        assert!(calm < 1e-9 && tof_spread == 0.0, "{calm} {tof_spread}");
    }

    #[test]
    fn rc_is_a_velocity_setpoint_with_first_order_response() {
        let mut h = Harness::with(Sdk::V2_0, Dynamics::ideal());
        h.run("command");
        h.run("takeoff");
        h.send("rc 0 50 0 0");
        h.t += 0.25;
        h.m.step(h.t);
        let v = h.m.truth(h.t).velocity_m_s[0];
        // One time constant: 63 % of the 0.5 m/s setpoint.
        assert!((v - 0.5 * (1.0 - (-1.0f64).exp())).abs() < 0.03, "{v}");
        for _ in 0..100 {
            h.t += 0.02;
            h.m.step(h.t);
        }
        let v = h.m.truth(h.t).velocity_m_s[0];
        assert!((v - 0.5).abs() < 0.01, "{v}");
        let st = h.m.state_now();
        assert_eq!(st.velocity_m_s[0], 0.5);
    }

    #[test]
    fn state_strings_follow_the_sdk_field_sets() {
        for (sdk, prefix) in [
            (Sdk::V1_3, "pitch:"),
            (Sdk::V2_0, "mid:-1;x:0;y:0;z:0;"),
            (Sdk::V3_0, "mid:-2;x:-200;"),
        ] {
            let mut h = Harness::new(sdk);
            assert!(h.m.state_due(0.0).is_none(), "no state before command");
            h.run("command");
            let s = h.m.state_due(h.t).unwrap();
            assert_eq!(s.to, "127.0.0.1:8890".parse().unwrap());
            let text = String::from_utf8(s.bytes).unwrap();
            assert!(text.starts_with(prefix), "{text}");
            assert!(text.ends_with(";\r\n"));
            let st = State::parse(text.as_bytes()).unwrap();
            assert_eq!(st.tof_m, 0.1);
            assert!((st.accel_m_s2[2] / tello::units::G_M_S2 + 1.0).abs() < 0.01);
            assert!(h.m.state_due(h.t + 0.05).is_none(), "10 Hz");
            assert!(h.m.state_due(h.t + 0.1).is_some());
        }
    }
}
