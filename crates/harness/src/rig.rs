//! A simulated swarm flown by the real stack: simulated drones on loopback, the driver over UDP,
//! and one closed-loop controller per drone reading the simulator's truth through a degraded
//! pose stream (rate, noise, latency, dropouts), so the controller never sees the truth itself.
//! The demo and the closed-loop tests start the same rig.

use control::PoseSource;
use flight::pose::{degraded, StreamOptions};
use flight::{Flight, FlightConfig};
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use swarm::SwarmError;
use tokio::task::JoinHandle;

/// What to start.
#[derive(Debug, Clone)]
pub struct RigOptions {
    /// The simulated drones (count, first address, seed, dynamics, faults).
    pub fleet: sim::FleetOptions,
    /// The address the driver binds (state arrives on its port 8890).
    /// The address the driver binds (state arrives on its port 8890).
    pub station: IpAddr,
    /// How each controller sees its drone; drone k's noise is seeded with `seed + 7919 k`.
    pub pose: StreamOptions,
    /// The controller and safety settings every drone flies with.
    pub flight: FlightConfig,
    /// Fly on poses the caller publishes through [`SimRig::feed`] (the vision pipeline), not
    /// the degraded truth. The Tellos are then SDK 3.0 drones and drone k streams to the
    /// station's video port 11111 + k (`port`), so one station receives every stream.
    pub vision: bool,
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions {
            fleet: sim::FleetOptions::default(),
            station: IpAddr::V4(Ipv4Addr::LOCALHOST),
            pose: StreamOptions::default(),
            flight: FlightConfig::default(),
            vision: false,
        }
    }
}

/// The running rig; dropping it stops the pose streams (the fleet and driver stop with theirs).
pub struct SimRig {
    /// The swarm's configuration as the driver opened it (ids, names, addresses).
    pub config: config::SwarmConfig,
    /// The simulated drones.
    pub fleet: sim::Fleet,
    /// The drivers opened on them.
    pub swarm: swarm::mixed::MixedSwarm,
    /// Every drone's control loop.
    pub flight: Arc<Flight>,
    /// Where the poses come from when [`RigOptions::vision`] is set.
    pub feed: Option<Arc<swarm::pose::PoseFeed>>,
    streams: Streams,
}

/// The pose streams' tasks, stopped when dropped.
struct Streams(Vec<JoinHandle<()>>);

impl Drop for Streams {
    fn drop(&mut self) {
        for s in &self.0 {
            s.abort();
        }
    }
}

impl SimRig {
    /// Starts the simulated drones, opens the driver on them and one controller per drone.
    pub async fn start(o: RigOptions) -> Result<SimRig, SwarmError> {
        let IpAddr::V4(base) = o.fleet.bind else {
            return Err(SwarmError::Failed(
                "a simulated swarm needs an IPv4 base address".into(),
            ));
        };
        let (tellos, anafis) = (o.fleet.drones, o.fleet.anafi);
        let sdk = if o.vision {
            tello::Sdk::V3_0
        } else {
            tello::Sdk::V2_0
        };
        let mut fleet_opts = o.fleet;
        fleet_opts.sdks = vec![sdk];
        let fleet = sim::Fleet::start(fleet_opts)
            .await
            .map_err(|e| SwarmError::Failed(e.to_string()))?;
        let mut cfg = config::SwarmConfig::for_simulator(tellos, anafis, base, o.station, sdk);
        if o.vision {
            for (k, d) in cfg.drones.iter_mut().enumerate() {
                d.video_port += k as u16;
            }
        }
        let (feed, fed) = swarm::pose::PoseFeed::new(&cfg.order);
        let swarm = swarm::mixed::MixedSwarm::open(
            &cfg.station,
            &cfg.drones,
            &cfg.anafis,
            &cfg.order,
            driver::LinkOptions::default(),
        )
        .await?;
        let mut pilots: Vec<(Arc<dyn drone::Drone>, Arc<dyn PoseSource>)> = Vec::new();
        let mut streams = Vec::new();
        for (k, (d, fed)) in swarm.drones().iter().zip(fed).enumerate() {
            if o.vision {
                pilots.push((d.clone(), fed));
                continue;
            }
            let truth = fleet
                .watch_truth(k)
                .ok_or_else(|| SwarmError::Failed(format!("no truth for simulated drone {k}")))?;
            let stream = StreamOptions {
                seed: o.pose.seed.wrapping_add(k as u64 * 7919),
                ..o.pose
            };
            let (source, task) = degraded(move || Some(truth.borrow().pose()), stream);
            streams.push(task);
            pilots.push((d.clone(), Arc::new(source)));
        }
        let flight = Arc::new(Flight::new(pilots, o.flight));
        Ok(SimRig {
            config: cfg,
            fleet,
            swarm,
            flight,
            feed: o.vision.then_some(feed),
            streams: Streams(streams),
        })
    }

    /// Stops the pose streams, then the simulated drones, and waits for them.
    pub async fn shutdown(self) {
        drop(self.streams);
        self.fleet.shutdown().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_rig_connects_every_drone_and_its_poses_are_noisy_truth() {
        let rig = SimRig::start(RigOptions {
            // A Tello and an Anafi: one rig for both families.
            fleet: sim::FleetOptions {
                drones: 1,
                anafi: 1,
                bind: IpAddr::V4(Ipv4Addr::new(127, 0, 78, 1)),
                ..Default::default()
            },
            station: IpAddr::V4(Ipv4Addr::new(127, 0, 78, 100)),
            ..Default::default()
        })
        .await
        .unwrap();
        let ids = rig.flight.ids();
        assert_eq!(ids, ["d1", "d2"]);
        let families: Vec<_> = rig.swarm.drones().iter().map(|d| d.family()).collect();
        assert_eq!(families, [drone::Family::Tello, drone::Family::Anafi]);
        for (_, r) in rig.flight.connect(&ids).await {
            r.unwrap();
        }
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        for (k, id) in ids.iter().enumerate() {
            let seen = rig.flight.pose(id).unwrap().pose.position_m;
            let truth = rig.fleet.truth(k).unwrap().pose().position_m;
            let off = (seen - truth).norm();
            // 1 cm noise per axis: off, but not by much.
            assert!(off > 0.0 && off < 0.08, "{id}: {off}");
        }
        let rig = SimRig::start(RigOptions {
            fleet: sim::FleetOptions {
                bind: "::1".parse().unwrap(),
                ..Default::default()
            },
            ..Default::default()
        })
        .await;
        assert!(rig.is_err());
    }
}
