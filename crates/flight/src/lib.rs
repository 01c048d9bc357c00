//! Closed-loop swarm flight: one position-control loop per drone, swarm commands, safety.
//!
//! It joins a [`drone::Drone`] (any family, real or simulated), a [`control::PoseSource`] (where
//! the drone is) and a [`control::PdController`]: every tick of the loop reads the pose, samples
//! the drone's reference (hold, waypoint or trajectory) and sends the controller's body velocity as
//! the drone's setpoint. It works the same for real and simulated drones and never knows which pose
//! source it reads.
//!
//! # Layout
//! - [`Flight`]: the swarm: take-off, land, emergency, go-to, trajectories started in sync on
//!   many drones; a drone that fails never blocks the others.
//! - safety monitor: minimum separation (both drones hover, the event is reported), geofence,
//!   low battery (lands), lost link (logged; the drone's own watchdog lands it).
//! - [`pose`]: pose sources.

#![warn(missing_docs)]

pub mod pose;

use control::safety::{self, SafetyConfig, SafetyEvent};
use control::trajectory::{ReferencePath, Waypoint};
use control::{BodyVelocity, ControllerConfig, PdController, PoseSource, Target};
use drone::{Connection, Drone, DroneError};
use geometry::Vec3;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::task::JoinHandle;

/// Why a flight command failed for one drone.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The drone itself failed the call.
    #[error(transparent)]
    Drone(#[from] DroneError),
    /// The drone (this id) has no pose, so position control cannot fly it.
    #[error("drone {0}: no pose, so it cannot be flown to a position")]
    NoPose(String),
    /// A go-to or waypoint timed out before the drone was within its tolerances.
    #[error("drone {id}: did not reach {target:?} within {waited_s:.1} s (still {distance_m:.2} m away)")]
    NotReached {
        /// The drone's id.
        id: String,
        /// The target position, world frame (m).
        target: Vec3,
        /// How long it waited, s.
        waited_s: f64,
        /// Its distance from the target when it gave up, m.
        distance_m: f64,
    },
    /// Trajectories were started on the drone (this id) with none uploaded.
    #[error("drone {0}: no trajectory uploaded")]
    NoTrajectory(String),
    /// No drone with this id is in the flight.
    #[error("no drone {0:?} in this flight")]
    Unknown(String),
    /// The task running the drone's command panicked or was cancelled (id and cause).
    #[error("drone {0}: its command task ended abnormally")]
    Task(String),
}

/// Swarm-wide settings.
#[derive(Debug, Clone, Default)]
pub struct FlightConfig {
    /// Controller settings shared by every drone (each gets its own drone's response).
    pub controller: ControllerConfig,
    /// Separation, geofence and battery limits the safety monitor enforces.
    pub safety: SafetyConfig,
}

/// What a drone is asked to do.
#[derive(Debug, Clone)]
enum Reference {
    /// The control loop is off (on the ground, or an SDK command is flying the drone).
    Off,
    Hold(Target),
    Waypoint(Waypoint),
    Trajectory {
        trajectory: ReferencePath,
        start: Instant,
    },
}

/// Something that happened, for the operator and the report.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightEvent {
    /// When it happened, seconds on the flight's clock ([`Flight::clock_s`]).
    pub t_s: f64,
    /// Ids of the drones concerned.
    pub drones: Vec<String>,
    /// What happened, for people to read.
    pub what: String,
}

struct PilotState {
    reference: Reference,
    uploaded: Option<ReferencePath>,
    controller: PdController,
    landing_for_battery: bool,
    link_lost_logged: bool,
}

struct Pilot {
    drone: Arc<dyn Drone>,
    source: Arc<dyn PoseSource>,
    state: Mutex<PilotState>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Pilot {
    fn pose(&self) -> Option<(Vec3, f64, f64)> {
        self.source.latest().map(|s| {
            (
                s.pose.position_m,
                s.pose.yaw_deg(),
                s.measured.elapsed().as_secs_f64(),
            )
        })
    }
}

struct Inner {
    pilots: Vec<Arc<Pilot>>,
    config: Mutex<FlightConfig>,
    events: Mutex<Vec<FlightEvent>>,
    epoch: Instant,
}

impl Inner {
    fn event(&self, drones: Vec<String>, what: String) {
        let t_s = self.epoch.elapsed().as_secs_f64();
        lock(&self.events).push(FlightEvent { t_s, drones, what });
    }
}

/// The drones of one flight.
pub struct Flight {
    inner: Arc<Inner>,
    tasks: Vec<JoinHandle<()>>,
}

impl Drop for Flight {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// The reference of one drone now, for recorders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceNow {
    /// Where the drone is asked to be (world frame) and its heading.
    pub target: Target,
    /// True while a trajectory is being flown (not before its start, not after its end).
    pub on_trajectory: bool,
}

impl Flight {
    /// Starts one control loop per drone and the safety monitor. Nothing is sent until a drone is
    /// taken off or its reference set.
    pub fn new(drones: Vec<(Arc<dyn Drone>, Arc<dyn PoseSource>)>, config: FlightConfig) -> Flight {
        let pilots: Vec<Arc<Pilot>> = drones
            .into_iter()
            .map(|(drone, source)| {
                let controller = PdController::new(config_for(&*drone, &config.controller));
                Arc::new(Pilot {
                    drone,
                    source,
                    state: Mutex::new(PilotState {
                        reference: Reference::Off,
                        uploaded: None,
                        controller,
                        landing_for_battery: false,
                        link_lost_logged: false,
                    }),
                })
            })
            .collect();
        let inner = Arc::new(Inner {
            pilots,
            config: Mutex::new(config),
            events: Mutex::new(Vec::new()),
            epoch: Instant::now(),
        });
        let mut tasks: Vec<JoinHandle<()>> = (0..inner.pilots.len())
            .map(|i| tokio::spawn(control_loop(inner.clone(), i)))
            .collect();
        tasks.push(tokio::spawn(safety_loop(inner.clone())));
        Flight { inner, tasks }
    }

    /// The drones' ids, in the order they were given to [`Flight::new`].
    pub fn ids(&self) -> Vec<String> {
        self.inner
            .pilots
            .iter()
            .map(|p| p.drone.id().to_string())
            .collect()
    }

    fn index(&self, id: &str) -> Result<usize, FlightError> {
        self.inner
            .pilots
            .iter()
            .position(|p| p.drone.id() == id)
            .ok_or_else(|| FlightError::Unknown(id.to_string()))
    }

    /// Seconds since the flight was set up (the clock of events and recordings).
    pub fn clock_s(&self) -> f64 {
        self.inner.epoch.elapsed().as_secs_f64()
    }

    /// Every event so far, oldest first.
    pub fn events(&self) -> Vec<FlightEvent> {
        lock(&self.inner.events).clone()
    }

    /// Changes gains, limits or rate while flying; each controller keeps its drone's response.
    pub fn set_controller(&self, c: ControllerConfig) {
        lock(&self.inner.config).controller = c.clone();
        for p in &self.inner.pilots {
            lock(&p.state).controller.config = config_for(&*p.drone, &c);
        }
    }

    /// The swarm-wide settings now.
    pub fn config(&self) -> FlightConfig {
        lock(&self.inner.config).clone()
    }

    /// Runs `f` on each selected drone at once and collects every result: one failure never
    /// blocks the others.
    async fn each<F, Fut>(&self, ids: &[String], f: F) -> Vec<(String, Result<(), FlightError>)>
    where
        F: Fn(Arc<Pilot>, Arc<Inner>) -> Fut,
        Fut: std::future::Future<Output = Result<(), FlightError>> + Send + 'static,
    {
        let mut tasks = Vec::new();
        for id in ids {
            match self.index(id) {
                Ok(i) => tasks.push((
                    id.clone(),
                    Some(tokio::spawn(f(
                        self.inner.pilots[i].clone(),
                        self.inner.clone(),
                    ))),
                )),
                Err(_) => tasks.push((id.clone(), None)),
            }
        }
        let mut out = Vec::new();
        for (id, t) in tasks {
            let r = match t {
                None => Err(FlightError::Unknown(id.clone())),
                Some(t) => t
                    .await
                    .unwrap_or_else(|e| Err(FlightError::Task(format!("{id}: {e}")))),
            };
            out.push((id, r));
        }
        out
    }

    /// Connects each drone of `ids` (see [`Drone::connect`]); one result per id.
    pub async fn connect(&self, ids: &[String]) -> Vec<(String, Result<(), FlightError>)> {
        self.each(ids, |p, _| async move { Ok(p.drone.connect().await?) })
            .await
    }

    /// Takes off, then holds where the pose says the drone is. A drone with no pose yet (no pose
    /// source, or no picture localized so far) has still taken off: it hovers on its own, not
    /// under position control, until a command gives it a target, and the event says so.
    pub async fn takeoff(&self, ids: &[String]) -> Vec<(String, Result<(), FlightError>)> {
        self.each(ids, |p, inner| async move {
            lock(&p.state).reference = Reference::Off;
            p.drone.takeoff().await?;
            match hold_here(&p) {
                Err(FlightError::NoPose(id)) => {
                    inner.event(
                        vec![id],
                        "took off with no pose: hovering on its own, not under position control"
                            .into(),
                    );
                    Ok(())
                }
                held => held,
            }
        })
        .await
    }

    /// Turns the control loop off, hovers and lands each drone of `ids`.
    pub async fn land(&self, ids: &[String]) -> Vec<(String, Result<(), FlightError>)> {
        self.each(ids, |p, _| async move {
            lock(&p.state).reference = Reference::Off;
            p.drone.set_velocity(&BodyVelocity::HOVER)?;
            Ok(p.drone.land().await?)
        })
        .await
    }

    /// Turns the control loop off and stops each drone's motors at once, wherever it is.
    pub async fn emergency(&self, ids: &[String]) -> Vec<(String, Result<(), FlightError>)> {
        self.each(ids, |p, _| async move {
            lock(&p.state).reference = Reference::Off;
            Ok(p.drone.emergency().await?)
        })
        .await
    }

    /// Flies to `target` and returns once within `tolerance_m` (and 5 degrees), or errs after
    /// `timeout`. The drone keeps holding the target afterwards.
    pub async fn go_to(
        &self,
        id: &str,
        target: Target,
        tolerance_m: f64,
        timeout: Duration,
    ) -> Result<(), FlightError> {
        self.reach(
            id,
            Waypoint {
                target,
                tolerance_m,
                tolerance_deg: 5.0,
            },
            timeout,
        )
        .await
    }

    /// Flies to `target` and holds it, without waiting (a ROS `goal_pose`): the next command
    /// or target replaces it.
    pub fn set_target(&self, id: &str, target: Target) -> Result<(), FlightError> {
        let p = &self.inner.pilots[self.index(id)?];
        let mut s = lock(&p.state);
        s.controller.reset();
        s.reference = Reference::Hold(target);
        Ok(())
    }

    async fn reach(&self, id: &str, w: Waypoint, timeout: Duration) -> Result<(), FlightError> {
        let target = w.target;
        let p = self.inner.pilots[self.index(id)?].clone();
        {
            let mut s = lock(&p.state);
            s.controller.reset();
            s.reference = Reference::Waypoint(w);
        }
        let start = Instant::now();
        loop {
            // A pose counts as long as the controller still flies on it: a vision pose is its
            // picture's age when it lands (0.17 s of link, then decoding and solving), which
            // passed 0.5 s on a busy machine and left a drone hovering on its target unarrived.
            let fresh_s = lock(&self.inner.config).controller.pose_timeout_s;
            if let Some((pos, yaw, age)) = p.pose() {
                if age < fresh_s && w.reached(pos, yaw) {
                    return Ok(());
                }
            }
            if start.elapsed() > timeout {
                // Never had a pose: say that, not "NaN m away".
                let Some((pos, _, _)) = p.pose() else {
                    return Err(FlightError::NoPose(id.to_string()));
                };
                return Err(FlightError::NotReached {
                    id: id.to_string(),
                    target: target.position_m,
                    waited_s: start.elapsed().as_secs_f64(),
                    distance_m: (pos - target.position_m).norm(),
                });
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Flies a waypoint list in order, each reached within its own tolerances (how the paper flies
    /// its letters), then holds the last one.
    pub async fn follow(
        &self,
        id: &str,
        waypoints: &[Waypoint],
        timeout_each: Duration,
    ) -> Result<(), FlightError> {
        for w in waypoints {
            self.reach(id, *w, timeout_each).await?;
        }
        Ok(())
    }

    /// Stores a trajectory on a drone, to be started later (Crazyswarm2's uploadTrajectory).
    pub fn upload_trajectory(
        &self,
        id: &str,
        trajectory: ReferencePath,
    ) -> Result<(), FlightError> {
        let p = &self.inner.pilots[self.index(id)?];
        lock(&p.state).uploaded = Some(trajectory);
        Ok(())
    }

    /// Starts the uploaded trajectories of `ids` at the same instant, `delay` from now; returns
    /// when the last one ends. Drones without an upload are reported and left holding.
    pub async fn run_trajectories(
        &self,
        ids: &[String],
        delay: Duration,
    ) -> Vec<(String, Result<(), FlightError>)> {
        let start = Instant::now() + delay;
        let mut longest = 0.0f64;
        let mut results = Vec::new();
        for id in ids {
            let r = self.index(id).and_then(|i| {
                let p = &self.inner.pilots[i];
                let mut s = lock(&p.state);
                let t = s
                    .uploaded
                    .clone()
                    .ok_or_else(|| FlightError::NoTrajectory(id.clone()))?;
                longest = longest.max(t.duration_s());
                s.reference = Reference::Trajectory {
                    trajectory: t,
                    start,
                };
                Ok(())
            });
            results.push((id.clone(), r));
        }
        tokio::time::sleep_until((start + Duration::from_secs_f64(longest)).into()).await;
        results
    }

    /// Flies drone `id` at a body-frame velocity instead of a position reference, until the
    /// next position command or velocity.
    pub fn velocity(&self, id: &str, cmd: &BodyVelocity) -> Result<(), FlightError> {
        let p = &self.inner.pilots[self.index(id)?];
        lock(&p.state).reference = Reference::Off;
        p.drone.set_velocity(cmd)?;
        Ok(())
    }

    /// Stops any trajectory and holds where each drone is.
    pub fn stop(&self, ids: &[String]) -> Vec<(String, Result<(), FlightError>)> {
        ids.iter()
            .map(|id| {
                (
                    id.clone(),
                    self.index(id)
                        .and_then(|i| hold_here(&self.inner.pilots[i])),
                )
            })
            .collect()
    }

    /// What drone `id` is asked to be at now.
    pub fn reference(&self, id: &str) -> Option<ReferenceNow> {
        let p = &self.inner.pilots[self.index(id).ok()?];
        let s = lock(&p.state);
        match &s.reference {
            Reference::Off => None,
            Reference::Hold(t) => Some(ReferenceNow {
                target: *t,
                on_trajectory: false,
            }),
            Reference::Waypoint(w) => Some(ReferenceNow {
                target: w.target,
                on_trajectory: false,
            }),
            Reference::Trajectory { trajectory, start } => {
                let now = Instant::now();
                let t = now
                    .checked_duration_since(*start)
                    .map_or(-1.0, |d| d.as_secs_f64());
                let on = t >= 0.0 && t <= trajectory.duration_s();
                Some(ReferenceNow {
                    target: trajectory.sample(t.max(0.0)).0,
                    on_trajectory: on,
                })
            }
        }
    }

    /// What drone `id`'s control loop does: `off`, `hold`, `waypoint` or `trajectory`.
    pub fn mode(&self, id: &str) -> Option<&'static str> {
        let p = &self.inner.pilots[self.index(id).ok()?];
        let s = lock(&p.state);
        Some(match &s.reference {
            Reference::Off => "off",
            Reference::Hold(_) => "hold",
            Reference::Waypoint(_) => "waypoint",
            Reference::Trajectory { .. } => "trajectory",
        })
    }

    /// The knots of the trajectory uploaded to drone `id`, if any (for displays).
    pub fn uploaded_path(&self, id: &str) -> Option<Vec<Vec3>> {
        let p = &self.inner.pilots[self.index(id).ok()?];
        let s = lock(&p.state);
        s.uploaded.as_ref().map(|t| t.knots().to_vec())
    }

    /// Drone `id`'s newest pose from its pose source.
    pub fn pose(&self, id: &str) -> Option<control::PoseSample> {
        self.inner.pilots[self.index(id).ok()?].source.latest()
    }

    /// Drone `id`'s handle, for calls the flight does not wrap.
    pub fn drone(&self, id: &str) -> Option<&Arc<dyn Drone>> {
        self.index(id).ok().map(|i| &self.inner.pilots[i].drone)
    }
}

/// The swarm's controller settings for one drone: its feedforward is designed on the drone it
/// flies.
fn config_for(drone: &dyn Drone, c: &ControllerConfig) -> ControllerConfig {
    ControllerConfig {
        drone: drone.response().clone(),
        ..c.clone()
    }
}

fn hold_here(p: &Pilot) -> Result<(), FlightError> {
    let (pos, yaw, _) = p
        .pose()
        .ok_or_else(|| FlightError::NoPose(p.drone.id().to_string()))?;
    let mut s = lock(&p.state);
    s.controller.reset();
    let target = Target {
        position_m: pos,
        yaw_deg: yaw,
    };
    s.reference = Reference::Hold(target);
    Ok(())
}

async fn control_loop(inner: Arc<Inner>, index: usize) {
    let pilot = inner.pilots[index].clone();
    let mut rate = lock(&inner.config).controller.rate_hz;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tick.tick().await;
        let pose = pilot.pose();
        let cmd = {
            let mut s = lock(&pilot.state);
            let t_s = inner.epoch.elapsed().as_secs_f64();
            // Borrow the reference and the controller apart, through the guard once.
            let s = &mut *s;
            let controller = &mut s.controller;
            match &s.reference {
                Reference::Off => None,
                Reference::Hold(t) => Some(controller.update(t_s, pose, t)),
                Reference::Waypoint(w) => Some(controller.update(t_s, pose, &w.target)),
                Reference::Trajectory { trajectory, start } => {
                    let since = Instant::now()
                        .checked_duration_since(*start)
                        .map_or(0.0, |d| d.as_secs_f64());
                    Some(controller.follow(t_s, pose, &|offset_s: f64| {
                        trajectory.sample(since + offset_s)
                    }))
                }
            }
        };
        if let Some(cmd) = cmd {
            // A send error is the link's business (counted there); the loop goes on.
            let _ = pilot.drone.set_velocity(&cmd);
        }
        let want = lock(&inner.config).controller.rate_hz;
        if (want - rate).abs() > 1e-9 && want > 0.0 {
            rate = want;
            tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
        }
    }
}

/// How far back the safety loop looks to estimate a drone's velocity.
const VELOCITY_WINDOW: Duration = Duration::from_millis(500);

/// A drone's motion from its newest pose and the poses of the last [`VELOCITY_WINDOW`]
/// (`history`, oldest first, kept here): the velocity over the window, zero until it spans
/// 0.1 s. A pose seen before is not added twice.
fn motion_of(
    history: &mut VecDeque<control::PoseSample>,
    latest: control::PoseSample,
) -> safety::Motion {
    if history.back().is_none_or(|b| b.measured < latest.measured) {
        history.push_back(latest);
    }
    while history.len() > 2
        && latest.measured.duration_since(history[1].measured) >= VELOCITY_WINDOW
    {
        history.pop_front();
    }
    let first = history.front().copied().unwrap_or(latest);
    let dt = latest.measured.duration_since(first.measured).as_secs_f64();
    let velocity_m_s = if dt > 0.1 {
        (latest.pose.position_m - first.pose.position_m) * (1.0 / dt)
    } else {
        Vec3::ZERO
    };
    safety::Motion {
        position_m: latest.pose.position_m,
        velocity_m_s,
    }
}

async fn safety_loop(inner: Arc<Inner>) {
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut violating: Vec<(usize, usize)> = Vec::new();
    let mut history: Vec<VecDeque<control::PoseSample>> = vec![VecDeque::new(); inner.pilots.len()];
    loop {
        tick.tick().await;
        let cfg = lock(&inner.config).clone();
        let airborne: Vec<bool> = inner
            .pilots
            .iter()
            .map(|p| !matches!(lock(&p.state).reference, Reference::Off))
            .collect();
        // Each drone's motion from its poses over the last half second (a velocity from two
        // poses 50 ms apart would be mostly their noise).
        let now = Instant::now();
        let mut oldest_age_s: f64 = 0.0;
        let motions: Vec<Option<safety::Motion>> = inner
            .pilots
            .iter()
            .zip(&airborne)
            .zip(history.iter_mut())
            .map(|((p, a), h)| {
                let latest = p.source.latest().filter(|_| *a);
                let Some(latest) = latest else {
                    h.clear();
                    return None;
                };
                let m = motion_of(h, latest);
                let age = now.saturating_duration_since(latest.measured).as_secs_f64();
                oldest_age_s = oldest_age_s.max(age);
                Some(m)
            })
            .collect();
        let horizon_s = safety::stopping_time_s(&cfg.controller.drone) + oldest_age_s.min(1.0);
        let mut now_violating = Vec::new();
        for ev in safety::check(
            &motions,
            cfg.safety.min_separation_m,
            horizon_s,
            cfg.safety.geofence.as_ref(),
        ) {
            match ev {
                SafetyEvent::TooClose {
                    a,
                    b,
                    distance_m,
                    closest_m,
                } => {
                    now_violating.push((a, b));
                    if !violating.contains(&(a, b)) {
                        for i in [a, b] {
                            let _ = hold_here(&inner.pilots[i]);
                        }
                        let ids = vec![
                            inner.pilots[a].drone.id().to_string(),
                            inner.pilots[b].drone.id().to_string(),
                        ];
                        inner.event(
                            ids,
                            format!(
                                "separation {distance_m:.2} m, {closest_m:.2} m before they could stop, < {:.2} m: both hover",
                                cfg.safety.min_separation_m
                            ),
                        );
                    }
                }
                SafetyEvent::OutsideFence { drone, position_m } => {
                    let p = &inner.pilots[drone];
                    let inside = cfg
                        .safety
                        .geofence
                        .map_or(position_m, |f| f.clamp(position_m));
                    let mut s = lock(&p.state);
                    let already = matches!(&s.reference,
                        Reference::Hold(t) if (t.position_m - inside).norm() < 1e-6);
                    if !already {
                        let yaw = p.source.latest().map_or(0.0, |s| s.pose.yaw_deg());
                        s.reference = Reference::Hold(Target {
                            position_m: inside,
                            yaw_deg: yaw,
                        });
                        drop(s);
                        inner.event(
                            vec![p.drone.id().to_string()],
                            format!("outside the geofence at {position_m:?}: back inside"),
                        );
                    }
                }
            }
        }
        violating = now_violating;
        for (i, p) in inner.pilots.iter().enumerate() {
            let lost = p.drone.connection() == Connection::Lost;
            let newly_lost = {
                let mut s = lock(&p.state);
                let newly = lost && !s.link_lost_logged;
                s.link_lost_logged = lost;
                newly
            };
            if newly_lost {
                let what = if airborne[i] {
                    "link lost: the drone's watchdog will land it"
                } else {
                    "link lost"
                };
                inner.event(vec![p.drone.id().to_string()], what.into());
            }
            if !airborne[i] {
                continue;
            }
            let battery = p.drone.telemetry().map(|s| s.telemetry.battery_pct);
            let mut s = lock(&p.state);
            if battery.is_some_and(|b| b < cfg.safety.low_battery_pct) && !s.landing_for_battery {
                s.landing_for_battery = true;
                s.reference = Reference::Off;
                drop(s);
                inner.event(
                    vec![p.drone.id().to_string()],
                    format!(
                        "battery {}% < {}%: landing",
                        battery.unwrap_or(0),
                        cfg.safety.low_battery_pct
                    ),
                );
                let d = p.drone.clone();
                tokio::spawn(async move {
                    let _ = d.land().await;
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use control::PoseSample;
    use geometry::Pose;

    #[test]
    fn the_safety_velocity_spans_half_a_second_of_poses() {
        let t0 = Instant::now();
        let at = |k: u32, x: f64| PoseSample {
            pose: Pose::new(x, 0.0, 1.0, 0.0),
            measured: t0 + Duration::from_millis(33 * u64::from(k)),
        };
        let mut h = VecDeque::new();
        // One pose, and the same pose again: no velocity yet, nothing added twice.
        assert_eq!(motion_of(&mut h, at(0, 0.0)).velocity_m_s, Vec3::ZERO);
        assert_eq!(motion_of(&mut h, at(0, 0.0)).velocity_m_s, Vec3::ZERO);
        assert_eq!(h.len(), 1);
        // 0.3 m/s along x, with +-1 cm of alternating noise that a 33 ms difference would
        // turn into +-0.6 m/s.
        let mut m = motion_of(&mut h, at(1, 0.01));
        for k in 2..60 {
            let noise = if k % 2 == 0 { 0.01 } else { -0.01 };
            m = motion_of(&mut h, at(k, 0.3 * 0.033 * f64::from(k) + noise));
        }
        assert!((m.velocity_m_s.x - 0.3).abs() < 0.05, "{m:?}");
        assert!((m.position_m.x - 0.3 * 0.033 * 59.0).abs() < 0.02);
        // The window holds about half a second of poses, not the whole history.
        assert!((15..=17).contains(&h.len()), "{}", h.len());
    }
}
