//! The encirclement case study (`encircle`) flown over real UDP: simulated Tellos behind the
//! driver, the pursuers knowing themselves through degraded pose streams, never the truth, in
//! real time. ([`crate::encircle_lockstep`] is the same in virtual time, without sockets.)

use control::{BodyVelocity, PoseSource};
use drone::Drone;
use encircle::{Outcome, Scenario, World};
use flight::pose::{degraded, StreamOptions};
use geometry::Pose;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm::SwarmError;
use tokio::sync::watch;

/// The drones behind the driver: pursuers `0..n` and the target last.
struct LinkWorld {
    start: Instant,
    drones: Vec<Arc<dyn Drone>>,
    poses: Vec<Arc<dyn PoseSource>>,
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
/// real time, the pursuers on degraded true poses; `progress` hears the fraction of the scenario
/// done. Returns the outcome and the `rc` datagrams that could not be sent.
pub async fn fly_over_udp(
    sc: &Scenario,
    bind: Ipv4Addr,
    station: IpAddr,
    progress: impl FnMut(f64) + Send + 'static,
) -> Result<(Outcome, u64), SwarmError> {
    let mut run = UdpEncirclement::start(sc, bind, station, None).await?;
    let out = run.fly(sc, progress).await;
    run.finish().await;
    out
}

/// Where the caller publishes each drone's poses, and the sources the pursuers fly on.
type VisionPoses = (Arc<swarm::pose::PoseFeed>, Vec<Arc<dyn PoseSource>>);

/// A simulated fleet over UDP, airborne: the pursuers `0..n` and the target last.
pub struct UdpEncirclement {
    fleet: sim::Fleet,
    config: config::SwarmConfig,
    drones: Vec<Arc<dyn Drone>>,
    truths: Vec<watch::Receiver<sim::Truth>>,
    /// With video: where the caller publishes each pursuer's poses, and what reads them.
    feed: Option<VisionPoses>,
}

impl UdpEncirclement {
    /// Starts the fleet, connects and takes off every drone. With `video`, the Tellos are SDK
    /// 3.0 drones, drone k streams to the station's port 11111 + k, the pursuers' streams are
    /// on, and the pursuers fly on the poses the caller publishes into [`Self::feed`] (their
    /// relocalized video) instead of the degraded truth.
    pub async fn start(
        sc: &Scenario,
        bind: Ipv4Addr,
        station: IpAddr,
        video: Option<sim::camera::VideoOptions>,
    ) -> Result<UdpEncirclement, SwarmError> {
        let n = sc.pursuers;
        let (pursuers, target) = sc.spawns();
        let spawns: Vec<Pose> = pursuers
            .into_iter()
            .chain(std::iter::once(target))
            .collect();
        let sdk = if video.is_some() {
            tello::Sdk::V3_0
        } else {
            tello::Sdk::V2_0
        };
        let opts = sim::FleetOptions {
            drones: n + 1,
            bind: IpAddr::V4(bind),
            seed: sc.seed,
            spawns,
            battery_pct: Some(100.0),
            dynamics: crate::encircle_lockstep::dynamics(sc),
            sdks: vec![sdk],
            video,
            ..Default::default()
        };
        let fleet = sim::Fleet::start(opts)
            .await
            .map_err(|e| SwarmError::Failed(e.to_string()))?;
        let mut config = config::SwarmConfig::for_simulator(n + 1, 0, bind, station, sdk);
        if video.is_some() {
            for (k, d) in config.drones.iter_mut().enumerate() {
                d.video_port += k as u16;
            }
        }
        let swarm = driver::Swarm::open(
            &config.station,
            &config.drones,
            driver::LinkOptions::default(),
        )
        .await?;
        // Setpoints become sticks through the response the controller is designed for.
        let drones: Vec<Arc<dyn Drone>> = swarm
            .drones()
            .iter()
            .map(|d| Arc::new(d.with_response(sc.encircle.drone.clone())) as Arc<dyn Drone>)
            .collect();
        let streaming = video.is_some();
        let mut up = Vec::new();
        for (k, d) in drones.iter().enumerate() {
            let d = d.clone();
            up.push(tokio::spawn(async move {
                d.connect().await?;
                if streaming && k < n {
                    d.start_video().await?;
                }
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
        let feed = streaming.then(|| swarm::pose::PoseFeed::new(&config.order));
        Ok(UdpEncirclement {
            fleet,
            config,
            drones,
            truths,
            feed,
        })
    }

    /// The simulated drones (their truth scores the run).
    pub fn fleet(&self) -> &sim::Fleet {
        &self.fleet
    }

    /// The station's view of the fleet: addresses, ports (each drone's video port).
    pub fn config(&self) -> &config::SwarmConfig {
        &self.config
    }

    /// With video: where each drone's poses are to be published, by id.
    pub fn feed(&self) -> Option<&swarm::pose::PoseFeed> {
        self.feed.as_ref().map(|(f, _)| &**f)
    }

    /// Flies the scenario from now, in real time.
    pub async fn fly(
        &mut self,
        sc: &Scenario,
        mut progress: impl FnMut(f64) + Send + 'static,
    ) -> Result<(Outcome, u64), SwarmError> {
        let n = sc.pursuers;
        let mut streams = Vec::new();
        let poses: Vec<Arc<dyn PoseSource>> = match &self.feed {
            Some((_, fed)) => fed.iter().take(n).cloned().collect(),
            None => {
                // Each pursuer knows itself through a pose stream (1 cm noise, 30 Hz), never
                // the truth.
                let mut poses: Vec<Arc<dyn PoseSource>> = Vec::new();
                for (k, truth) in self.truths.iter().take(n).enumerate() {
                    let truth = truth.clone();
                    let opts = StreamOptions {
                        seed: sc.seed.wrapping_add(k as u64 * 7919),
                        ..Default::default()
                    };
                    let (source, task) = degraded(move || Some(truth.borrow().pose()), opts);
                    poses.push(Arc::new(source));
                    streams.push(task);
                }
                poses
            }
        };
        let mut world = LinkWorld {
            start: Instant::now(),
            drones: self.drones.clone(),
            poses,
            truths: self.truths.clone(),
            send_errors: 0,
        };
        let scenario = sc.clone();
        let result = tokio::task::spawn_blocking(move || {
            let out = encircle::run(&mut world, &scenario, &mut progress);
            (out, world.send_errors)
        })
        .await
        .map_err(|_| SwarmError::Failed("the encirclement task ended abnormally".into()));
        for s in streams {
            s.abort();
        }
        result
    }

    /// Lands every drone and stops the fleet.
    pub async fn finish(self) {
        let mut down = Vec::new();
        for d in &self.drones {
            let d = d.clone();
            down.push(tokio::spawn(async move {
                let _ = d.set_velocity(&BodyVelocity::HOVER);
                d.land().await
            }));
        }
        for t in down {
            // A drone that does not answer `land` lands on its own watchdog; the report is
            // written anyway.
            let _ = t.await;
        }
        self.fleet.shutdown().await;
    }
}
