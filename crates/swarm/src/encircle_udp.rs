//! The encirclement case study (`encircle`) flown over real UDP: simulated Tellos behind the
//! driver, the pursuers knowing themselves through degraded pose streams, never the truth, in
//! real time. ([`crate::encircle_lockstep`] is the same in virtual time, without sockets.)

use crate::SwarmError;
use control::{BodyVelocity, PoseSource};
use drone::Drone;
use encircle::{Outcome, Scenario, World};
use flight::pose::{degraded, SharedPose, StreamOptions};
use geometry::Pose;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// The drones behind the driver: pursuers `0..n` and the target last.
struct LinkWorld {
    start: Instant,
    drones: Vec<Arc<dyn Drone>>,
    poses: Vec<SharedPose>,
    truths: Vec<watch::Receiver<sim::Truth>>,
    send_errors: u64,
}

impl LinkWorld {
    fn rc(&mut self, k: usize, cmd: &BodyVelocity) {
        if self.drones[k].set_velocity(cmd).is_err() {
            self.send_errors += 1;
        }
    }
}

impl World for LinkWorld {
    fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn wait_until(&mut self, t_s: f64) {
        let due = self.start + Duration::from_secs_f64(t_s.max(0.0));
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }

    fn own_pose(&mut self, i: usize) -> Option<Pose> {
        // A pose older than half a second is no pose: the pursuer hovers.
        self.poses
            .get(i)?
            .latest()
            .filter(|s| s.measured.elapsed() < Duration::from_millis(500))
            .map(|s| s.pose)
    }

    fn true_pursuer(&self, i: usize) -> Option<Pose> {
        (i < self.poses.len()).then(|| self.truths[i].borrow().pose())
    }

    fn true_target(&self) -> Option<Pose> {
        self.truths.last().map(|t| t.borrow().pose())
    }

    fn fly_pursuer(&mut self, i: usize, cmd: &BodyVelocity) {
        if i < self.poses.len() {
            self.rc(i, cmd);
        }
    }

    fn fly_target(&mut self, cmd: &BodyVelocity) {
        let k = self.drones.len() - 1;
        self.rc(k, cmd);
    }
}

/// Flies `sc` over UDP against a simulated fleet (drone k at `bind + k`, the target last) in
/// real time; `progress` hears the fraction of the scenario done. Returns the outcome and the
/// `rc` datagrams that could not be sent.
pub async fn fly_over_udp(
    sc: &Scenario,
    bind: Ipv4Addr,
    station: IpAddr,
    mut progress: impl FnMut(f64) + Send + 'static,
) -> Result<(Outcome, u64), SwarmError> {
    let n = sc.pursuers;
    let (pursuers, target) = sc.spawns();
    let spawns: Vec<Pose> = pursuers
        .into_iter()
        .chain(std::iter::once(target))
        .collect();
    let opts = sim::FleetOptions {
        drones: n + 1,
        bind: IpAddr::V4(bind),
        seed: sc.seed,
        spawns,
        battery_pct: Some(100.0),
        dynamics: crate::encircle_lockstep::dynamics(sc),
        ..Default::default()
    };
    let fleet = sim::Fleet::start(opts)
        .await
        .map_err(|e| SwarmError::Failed(e.to_string()))?;
    let cfg = config::SwarmConfig::for_simulator(n + 1, 0, bind, station, tello::Sdk::V2_0);
    let swarm =
        driver::Swarm::open(&cfg.station, &cfg.drones, driver::LinkOptions::default()).await?;
    // Setpoints become sticks through the response the controller is designed for.
    let drones: Vec<Arc<dyn Drone>> = swarm
        .drones()
        .iter()
        .map(|d| Arc::new(d.with_response(sc.encircle.drone.clone())) as Arc<dyn Drone>)
        .collect();
    let mut up = Vec::new();
    for d in &drones {
        let d = d.clone();
        up.push(tokio::spawn(async move {
            d.connect().await?;
            d.takeoff().await
        }));
    }
    for (k, t) in up.into_iter().enumerate() {
        let who = format!(
            "drone {} ({})",
            k + 1,
            if k == n { "target" } else { "pursuer" }
        );
        match t.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(SwarmError::Failed(format!("{who}: {e}"))),
            Err(_) => {
                return Err(SwarmError::Failed(format!(
                    "{who}: its take-off task ended"
                )))
            }
        }
    }
    let truths: Vec<watch::Receiver<sim::Truth>> = (0..=n)
        .map(|k| {
            fleet
                .watch_truth(k)
                .ok_or_else(|| SwarmError::Failed(format!("no truth for simulated drone {k}")))
        })
        .collect::<Result<_, _>>()?;
    // Each pursuer knows itself through a pose stream (1 cm noise, 30 Hz), never the truth.
    let mut poses = Vec::new();
    let mut streams = Vec::new();
    for (k, truth) in truths.iter().take(n).enumerate() {
        let truth = truth.clone();
        let opts = StreamOptions {
            seed: sc.seed.wrapping_add(k as u64 * 7919),
            ..Default::default()
        };
        let (source, task) = degraded(move || Some(truth.borrow().pose()), opts);
        poses.push(source);
        streams.push(task);
    }
    let mut world = LinkWorld {
        start: Instant::now(),
        drones: drones.clone(),
        poses,
        truths,
        send_errors: 0,
    };
    let scenario = sc.clone();
    let (outcome, send_errors) = tokio::task::spawn_blocking(move || {
        let out = encircle::run(&mut world, &scenario, &mut progress);
        (out, world.send_errors)
    })
    .await
    .map_err(|_| SwarmError::Failed("the encirclement task ended abnormally".into()))?;
    for s in streams {
        s.abort();
    }
    let mut down = Vec::new();
    for d in &drones {
        let d = d.clone();
        down.push(tokio::spawn(async move {
            let _ = d.set_velocity(&BodyVelocity::HOVER);
            d.land().await
        }));
    }
    for t in down {
        // A drone that does not answer `land` lands on its own watchdog; the report is written
        // anyway.
        let _ = t.await;
    }
    fleet.shutdown().await;
    Ok((outcome, send_errors))
}
