//! The encirclement case study: pursuers that know only their own pose and a noisy range to a
//! non-cooperative drone estimate where it is and circle it, evenly spaced.
//!
//! It owns the target's behaviours, the range sensor model, the estimator, the circling
//! controller, the run loop and its scores. It knows poses, ranges, time and the body-frame
//! velocity command; it does not know sockets or the Tello wire format: a [`World`] flies the
//! drones: the swarm library has two, the simulator in virtual time and any real or simulated
//! swarm behind the Drone interface (the `airswarm encircle` command). The target's true
//! position feeds only the range sensor and the scores.
//!
//! # Layout
//! - [`target`]: hover, random walk, evader with dashes through the widest gap.
//! - [`range`]: UWB-like ranges (rate, noise, bias, dropouts).
//! - [`estimator`]: initial multilateration and the range-only Kalman filter.
//! - [`controller`]: the anti-synchronised circling controller with its safety terms.
//! - [`metrics`]: errors and times from the true poses.
//! - this file: [`Scenario`], [`World`] and [`run`].

#![warn(missing_docs)]

pub mod controller;
pub mod estimator;
pub mod metrics;
pub mod range;
pub mod target;

use control::safety::{self, Geofence, SafetyEvent};
use control::BodyVelocity;
use controller::{EncircleConfig, Encircler, PursuerInput};
use estimator::{EstimatorConfig, TargetEstimator};
use geometry::{Pose, Vec3};
use metrics::{EncircledRule, Sample, Scores};
use range::{RangeConfig, RangeSensor};
use serde::Serialize;
use target::{Dash, TargetConfig, TargetPilot};

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum EncircleError {
    /// Encirclement needs two or more pursuers; this many were asked for.
    #[error("need at least 2 pursuers, got {0}")]
    TooFewPursuers(usize),
    /// A drone of the world (its index) failed to take off, and why.
    #[error("drone {0} did not take off: {1}")]
    Takeoff(usize, String),
    /// A scenario setting is out of range (which, in words).
    #[error("bad scenario: {0}")]
    Bad(String),
}

/// Everything one run depends on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// How many pursuers (at least 2).
    pub pursuers: usize,
    /// Length of the run, s.
    pub duration_s: f64,
    /// Seed of the range sensors' and the target's randomness.
    pub seed: u64,
    /// How the target flies.
    pub target: TargetConfig,
    /// The range sensor every pursuer carries.
    pub range: RangeConfig,
    /// The target estimator's settings.
    pub estimator: EstimatorConfig,
    /// The circling controller's settings.
    pub encircle: EncircleConfig,
    /// The room, world frame: bounds the estimator's search, the target and the pursuers'
    /// commands.
    #[serde(skip)]
    pub room: Geofence,
    /// Two pursuers closer than this: the separation failsafe.
    pub min_separation_m: f64,
    /// Rate the pursuers and the target are commanded at, Hz.
    pub control_rate_hz: f64,
    /// Noise of each pursuer's own position (lockstep world; the driver world has its own
    /// pose source).
    pub pose_noise_m: f64,
    /// Wind, gusts and sensor noise on the simulated drones, which answer as
    /// `encircle.drone` does.
    pub wind: bool,
    /// What counts as encircled, for the scores.
    pub rule: EncircledRule,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            pursuers: 2,
            duration_s: 60.0,
            seed: 0,
            target: TargetConfig {
                // The target is a Tello too: its hold is designed as the pursuers' loops are.
                k_hold: controller::designed_gain(
                    &controller::slower_horizontal(&identify::Response::tello()),
                    0.0,
                    controller::CONTROL_RATE_HZ,
                    1.0,
                ),
                ..TargetConfig::default()
            },
            range: RangeConfig::default(),
            estimator: EstimatorConfig::default(),
            encircle: EncircleConfig::default(),
            room: Geofence {
                min_m: [-4.0, -4.0, 0.3],
                max_m: [4.0, 4.0, 2.5],
            },
            min_separation_m: 0.4,
            control_rate_hz: controller::CONTROL_RATE_HZ,
            pose_noise_m: 0.01,
            wind: true,
            rule: EncircledRule::default(),
        }
    }
}

impl Scenario {
    /// The drone the case study was first tuned on (`--ideal`): one 0.25 s lag, no dead time,
    /// no wind or noise, and the controller and target designed for it. For comparison.
    pub fn ideal() -> Scenario {
        let mut sc = Scenario {
            encircle: EncircleConfig::designed_for(
                identify::Response::ideal(),
                0.05,
                controller::CONTROL_RATE_HZ,
            ),
            wind: false,
            ..Scenario::default()
        };
        sc.target.k_hold = 1.0;
        sc
    }

    /// Checks the settings a run cannot work without: pursuer count, positive rates and
    /// duration, dropout in [0, 1), a radius beyond the safety distance.
    pub fn validate(&self) -> Result<(), EncircleError> {
        if self.pursuers < 2 {
            return Err(EncircleError::TooFewPursuers(self.pursuers));
        }
        let bad = |m: &str| Err(EncircleError::Bad(m.to_string()));
        // Written so that NaN fails too.
        let positive = |v: f64| v > 0.0;
        if !positive(self.duration_s)
            || !positive(self.control_rate_hz)
            || !positive(self.range.rate_hz)
        {
            return bad("duration, control rate and range rate must be positive");
        }
        if !(0.0..1.0).contains(&self.range.dropout) {
            return bad("range dropout must be in [0, 1)");
        }
        if self.encircle.radius_m <= self.encircle.safe_distance_m {
            return bad("the radius must exceed the safety distance");
        }
        Ok(())
    }

    /// Spawn points: the pursuers in a row 1.5 m west of the target, facing east.
    pub fn spawns(&self) -> (Vec<Pose>, Pose) {
        let n = self.pursuers;
        let pursuers = (0..n)
            .map(|k| Pose::new(-1.0, (k as f64 - (n as f64 - 1.0) / 2.0) * 0.8, 0.0, 0.0))
            .collect();
        (pursuers, Pose::new(0.5, 0.3, 0.0, std::f64::consts::PI))
    }
}

/// The drones of one run: pursuers `0..n`, and the target.
pub trait World {
    /// The world's clock, s (virtual or real).
    fn now_s(&self) -> f64;
    /// Returns once `t_s` is reached (virtual time advances; real time sleeps).
    fn wait_until(&mut self, t_s: f64);
    /// What pursuer `i` knows of its own pose.
    fn own_pose(&mut self, i: usize) -> Option<Pose>;
    /// True poses: only for the range sensor and the scores.
    fn true_pursuer(&self, i: usize) -> Option<Pose>;
    /// The target's true pose: only for the range sensor and the scores.
    fn true_target(&self) -> Option<Pose>;
    /// Sends pursuer `i` a body-frame velocity setpoint.
    fn fly_pursuer(&mut self, i: usize, cmd: &BodyVelocity);
    /// Sends the target a body-frame velocity setpoint.
    fn fly_target(&mut self, cmd: &BodyVelocity);
}

fn push_recent<T>(q: &mut std::collections::VecDeque<(f64, T)>, item: (f64, T), keep_from_s: f64) {
    q.push_back(item);
    while q.front().is_some_and(|f| f.0 < keep_from_s) {
        q.pop_front();
    }
}

/// Least-squares slope of `(t, value)` pairs (at least 4).
fn slope(q: &std::collections::VecDeque<(f64, f64)>) -> Option<f64> {
    if q.len() < 4 {
        return None;
    }
    let n = q.len() as f64;
    let (mt, mv) = (
        q.iter().map(|p| p.0).sum::<f64>() / n,
        q.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let (num, den) = q.iter().fold((0.0, 0.0), |(a, b), (t, v)| {
        (a + (t - mt) * (v - mv), b + (t - mt).powi(2))
    });
    (den > 1e-9).then(|| num / den)
}

/// Velocity from the oldest and newest positions kept.
fn velocity(q: &std::collections::VecDeque<(f64, Vec3)>) -> Option<Vec3> {
    let (a, b) = (q.front()?, q.back()?);
    (b.0 - a.0 > 0.1).then(|| (b.1 - a.1).scale(1.0 / (b.0 - a.0)))
}

/// What a run produced.
pub struct Outcome {
    /// True positions, estimate and radius at every control tick.
    pub samples: Vec<Sample>,
    /// Every estimate with its time (s), while the target was tracked.
    pub estimates: Vec<(f64, estimator::TargetEstimate)>,
    /// The target's dashes.
    pub dashes: Vec<Dash>,
    /// The run's scores, from the true poses.
    pub scores: Scores,
    /// What happened, for people to read, each starting with its time.
    pub events: Vec<String>,
    /// Range samples that fell due, over all pursuers.
    pub ranges_taken: u64,
    /// Of those, the ones lost (dropout or beyond the sensor's range).
    pub ranges_dropped: u64,
    /// Ranges the estimator down-weighted as outliers.
    pub ranges_capped: u64,
    /// What the estimator went through: manoeuvres detected, mirror images taken, tracks lost.
    pub maneuvers: u64,
    /// Times the mirror image through two pursuers' line was taken.
    pub mirror_flips: u64,
    /// Times the track was lost and searched for again.
    pub losses: u64,
}

/// Runs one encirclement for `scenario.duration_s` from now. The drones must be airborne.
/// `progress` is called with the elapsed fraction about once a second.
pub fn run(world: &mut dyn World, sc: &Scenario, progress: &mut dyn FnMut(f64)) -> Outcome {
    let n = sc.pursuers;
    let mut sensors: Vec<RangeSensor> = (0..n)
        .map(|i| RangeSensor::new(sc.range.clone(), sc.seed ^ (0x5EED + i as u64 * 7919)))
        .collect();
    let mut estimator = TargetEstimator::new(sc.estimator.clone(), sc.room, n);
    let mut encircler = Encircler::new(sc.encircle.clone(), n);
    let mut target = TargetPilot::new(
        TargetConfig {
            last_dash_s: sc.target.last_dash_s.min(sc.duration_s - 12.0),
            ..sc.target.clone()
        },
        sc.room,
        sc.seed ^ 0x7A26,
    );
    let mut last_range: Vec<Option<(f64, f64)>> = vec![None; n];
    // Recent ranges and own positions per pursuer, for the range rate and own velocity.
    let mut recent_ranges: Vec<std::collections::VecDeque<(f64, f64)>> =
        vec![Default::default(); n];
    let mut recent_poses: Vec<std::collections::VecDeque<(f64, Vec3)>> =
        vec![Default::default(); n];
    let mut samples = Vec::new();
    let mut estimates = Vec::new();
    let mut events = Vec::new();
    let mut too_close: Vec<(usize, usize)> = Vec::new();
    let t0 = world.now_s();
    let tick = 0.01;
    let control_dt = 1.0 / sc.control_rate_hz;
    let (mut next_control, mut next_progress) = (0.0, 1.0);
    let mut k: u64 = 0;
    let mut started = false;
    loop {
        let t = k as f64 * tick;
        if t > sc.duration_s + 1e-9 {
            break;
        }
        world.wait_until(t0 + t);
        k += 1;
        let Some(target_true) = world.true_target() else {
            continue;
        };
        let truths: Vec<Option<Pose>> = (0..n).map(|i| world.true_pursuer(i)).collect();
        let own: Vec<Option<Pose>> = (0..n).map(|i| world.own_pose(i)).collect();
        for i in 0..n {
            let (Some(truth), Some(me)) = (truths[i], own[i]) else {
                continue;
            };
            if let Some(r) = sensors[i].poll(t, truth.position_m, target_true.position_m) {
                estimator.add_range(t, i, me.position_m, r);
                last_range[i] = Some((t, r));
                push_recent(&mut recent_ranges[i], (t, r), t - 0.5);
            }
        }
        if t + 1e-9 < next_control {
            continue;
        }
        next_control += control_dt;
        let est = estimator.estimate(t);
        match (&est, started) {
            (Some(_), false) => events.push(format!("{t:.1} s: target found by multilateration")),
            (None, true) => events.push(format!("{t:.1} s: target lost: searching again")),
            _ => {}
        }
        started = est.is_some();
        for (i, p) in own.iter().enumerate() {
            if let Some(p) = p {
                push_recent(&mut recent_poses[i], (t, p.position_m), t - 0.3);
            }
        }
        let inputs: Vec<PursuerInput> = (0..n)
            .map(|i| PursuerInput {
                pose: own[i],
                range: last_range[i].map(|(ts, r)| (t - ts, r)),
                range_rate_m_s: slope(&recent_ranges[i]),
                velocity_m_s: velocity(&recent_poses[i]),
            })
            .collect();
        let mut cmds = encircler.commands(t, est.as_ref(), &inputs, Some(&sc.room));
        // The separation failsafe: a pair too close stops closing in and is pushed apart.
        let positions: Vec<Option<Vec3>> = own.iter().map(|p| p.map(|p| p.position_m)).collect();
        let motions: Vec<Option<safety::Motion>> = positions
            .iter()
            .zip(&inputs)
            .map(|(p, i)| {
                p.map(|position_m| safety::Motion {
                    position_m,
                    velocity_m_s: i.velocity_m_s.unwrap_or(Vec3::ZERO),
                })
            })
            .collect();
        let mut now_close = Vec::new();
        // Looking ahead by the response lag: a pursuer cannot stop where it stands.
        let horizon_s = sc.encircle.response_time_s();
        for ev in safety::check(&motions, sc.min_separation_m, horizon_s, None) {
            if let SafetyEvent::TooClose {
                a, b, distance_m, ..
            } = ev
            {
                now_close.push((a, b));
                if !too_close.contains(&(a, b)) {
                    events.push(format!(
                        "{t:.1} s: pursuers {} and {} {distance_m:.2} m apart: separating",
                        a + 1,
                        b + 1
                    ));
                }
                if let (Some(pa), Some(pb)) = (positions[a], positions[b]) {
                    let d = (pa - pb).scale(1.0 / (pa - pb).norm().max(1e-6));
                    for (i, sign, pose) in [(a, 1.0, own[a]), (b, -1.0, own[b])] {
                        let Some(pose) = pose else { continue };
                        let v = cmds[i].world_m_s;
                        let along = v.x * d.x + v.y * d.y + v.z * d.z;
                        let closing = if sign * along < 0.0 {
                            d.scale(along)
                        } else {
                            Vec3::ZERO
                        };
                        let v = v - closing + d.scale(sign * 0.3);
                        cmds[i] = controller::PursuerCommand {
                            world_m_s: v,
                            command: controller::to_body(&pose, v, cmds[i].command.yaw_rate_deg_s),
                        };
                    }
                }
            }
        }
        too_close = now_close;
        for (i, c) in cmds.iter().enumerate() {
            world.fly_pursuer(i, &c.command);
        }
        let seen: Vec<Vec3> = truths.iter().flatten().map(|p| p.position_m).collect();
        let v = target.velocity(t, target_true.position_m, &seen);
        world.fly_target(&controller::to_body(&target_true, v, 0.0));
        if let Some(e) = est {
            estimates.push((t, e));
        }
        samples.push(Sample {
            t_s: t,
            target_m: target_true.position_m,
            estimate_m: est.map(|e| e.position_m),
            pursuers_m: truths
                .iter()
                .map(|p| p.map_or(Vec3::ZERO, |p| p.position_m))
                .collect(),
            radius_m: est.map_or(sc.encircle.radius_m, |e| encircler.radius_m(&e)),
        });
        if t >= next_progress {
            next_progress += 1.0;
            progress(t / sc.duration_s);
        }
    }
    for d in &target.dashes {
        events.push(format!(
            "{:.1} s: the target dashed toward {:.0} deg through a {:.0} deg gap",
            d.start_s, d.direction_deg, d.gap_deg
        ));
    }
    let scores = metrics::score(&samples, &target.dashes, sc.encircle.radius_m, sc.rule);
    Outcome {
        samples,
        estimates,
        dashes: target.dashes.clone(),
        scores,
        events,
        ranges_taken: sensors.iter().map(|s| s.taken).sum(),
        ranges_dropped: sensors.iter().map(|s| s.dropped).sum(),
        ranges_capped: estimator.capped,
        maneuvers: estimator.maneuvers,
        mirror_flips: estimator.flips,
        losses: estimator.losses,
    }
}
