//! The encirclement case study in the simulator's virtual time: its drones as an
//! [`encircle::World`], the same drone model as the UDP simulator flown with the same `rc`
//! command, faster than real time and exactly repeatable.

use control::BodyVelocity;
use encircle::{EncircleError, Scenario, World};
use faults::Rng;
use geometry::{Pose, Vec3};
use sim::lockstep::Lockstep;
use sim::DroneSpec;
use tello::{Command, Reply, Sdk};

/// The scenario's drones in the simulator's virtual time: pursuers `0..n`, the target last.
pub struct LockstepWorld {
    fleet: Lockstep,
    pursuers: usize,
    rng: Rng,
    pose_noise_m: f64,
    /// How the drones answer their sticks (the controller's model of them): setpoints become
    /// sticks through its inverse.
    sticks: identify::Response,
}

/// The scenario's drones as the simulator flies them: the response the controller is designed
/// for (the identified Tello unless told otherwise), with wind and sensor noise unless calm.
pub fn dynamics(sc: &Scenario) -> sim::Dynamics {
    let response = sc.encircle.drone.clone();
    sim::Dynamics {
        disturbance: sc
            .wind
            .then(|| sim::disturbance::Disturbance::from_hover(&response.hover)),
        response,
        ..sim::Dynamics::default()
    }
}

impl LockstepWorld {
    /// Spawns the scenario's drones and takes them all off.
    pub fn new(sc: &Scenario) -> Result<LockstepWorld, EncircleError> {
        sc.validate()?;
        let (pursuers, target) = sc.spawns();
        let specs: Vec<DroneSpec> = pursuers
            .iter()
            .chain(std::iter::once(&target))
            .enumerate()
            .map(|(k, spawn)| DroneSpec {
                spawn: *spawn,
                battery_pct: 100.0,
                dynamics: dynamics(sc),
                ..DroneSpec::new(k, Sdk::V2_0, sc.seed)
            })
            .collect();
        let mut fleet = Lockstep::new(specs);
        let all: Vec<usize> = (0..=sc.pursuers).collect();
        for (k, r) in fleet.take_off(&all, 20.0).into_iter().enumerate() {
            if r != Some(Reply::Ok) {
                return Err(EncircleError::Takeoff(
                    k + 1,
                    r.map_or_else(|| "no answer".into(), |r| r.to_string()),
                ));
            }
        }
        Ok(LockstepWorld {
            fleet,
            pursuers: sc.pursuers,
            rng: Rng::new(sc.seed ^ 0x905E),
            pose_noise_m: sc.pose_noise_m,
            sticks: sc.encircle.drone.clone(),
        })
    }

    fn rc(&mut self, k: usize, cmd: &BodyVelocity) {
        let [a, b, c, d] = self.sticks.sticks_for(cmd);
        let rc = Command::Rc {
            left_right: a,
            forward_back: b,
            up_down: c,
            yaw: d,
        };
        self.fleet.send(k, &rc);
    }
}

impl World for LockstepWorld {
    fn now_s(&self) -> f64 {
        self.fleet.now_s()
    }

    fn wait_until(&mut self, t_s: f64) {
        let dt = t_s - self.fleet.now_s();
        if dt > 0.0 {
            self.fleet.advance(dt);
        }
    }

    fn own_pose(&mut self, i: usize) -> Option<Pose> {
        let p = self.true_pursuer(i)?;
        let s = self.pose_noise_m;
        let noise = Vec3::new(
            s * self.rng.gaussian(),
            s * self.rng.gaussian(),
            s * self.rng.gaussian(),
        );
        Some(Pose {
            position_m: p.position_m + noise,
            yaw_rad: p.yaw_rad,
        })
    }

    fn true_pursuer(&self, i: usize) -> Option<Pose> {
        (i < self.pursuers)
            .then(|| self.fleet.truth(i).map(|t| t.pose()))
            .flatten()
    }

    fn true_target(&self) -> Option<Pose> {
        self.fleet.truth(self.pursuers).map(|t| t.pose())
    }

    fn fly_pursuer(&mut self, i: usize, cmd: &BodyVelocity) {
        if i < self.pursuers {
            self.rc(i, cmd);
        }
    }

    fn fly_target(&mut self, cmd: &BodyVelocity) {
        self.rc(self.pursuers, cmd);
    }
}

/// Flies `sc` once in virtual time.
pub fn fly(sc: &Scenario) -> Result<encircle::Outcome, EncircleError> {
    let mut world = LockstepWorld::new(sc)?;
    Ok(encircle::run(&mut world, sc, &mut |_| {}))
}

/// Flies each of `seeds` with the scenario `scenario` gives for it; `tick` after each.
pub fn sweep(
    seeds: std::ops::Range<u64>,
    scenario: &dyn Fn(u64) -> Scenario,
    tick: &dyn Fn(),
) -> Result<Vec<(u64, encircle::Outcome)>, EncircleError> {
    let mut runs = Vec::new();
    for seed in seeds {
        runs.push((seed, fly(&scenario(seed))?));
        tick();
    }
    Ok(runs)
}
