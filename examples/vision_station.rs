//! The paper's loop in your own program: every drone of a configuration file flies on its own
//! video, relocalized against a prior map frame by frame, into the PD position controller. It
//! takes off, flies each drone to a point 0.3 m above where it took off, holds it for five
//! seconds, and lands; the same code flies real Tellos and simulated ones.
//!
//! ```text
//! # a simulated Tello that streams its camera, and a map of the simulated room
//! # (`airswarm demo --vision` leaves one in report/map/room.map):
//! airswarm sim --drones 1 --video 960x720@30 &
//! cargo run --release -p airswarm-station --example vision_station -- \
//!     examples/sim-one.toml report/map/room.map
//! ```

use airswarm_station as station;
use std::time::Duration;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, map] = args.as_slice() else {
        anyhow::bail!("usage: vision_station CONFIG.toml MAP");
    };
    let cfg = config::SwarmConfig::load(config.as_ref())?;
    let opts = station::StationOptions {
        poses: station::PoseInputs {
            map: Some(map.into()),
            ..Default::default()
        },
        video: true,
        dashboard: None,
        ..Default::default()
    };
    let mut say = |line: String| println!("{line}");
    let st = station::Station::open(&cfg, &opts, &mut say).await?;
    st.connect(&mut say).await;
    let flight = st.flight.clone();
    let ids = flight.ids();
    swarm::command::report(&flight.takeoff(&ids).await, &mut say);
    // A Tello hovers on its own after take-off; position control starts once every drone has a
    // vision pose (on the ground its camera may see too little of the map).
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while ids.iter().any(|id| flight.pose(id).is_none()) {
        if tokio::time::Instant::now() > deadline {
            swarm::command::report(&flight.land(&ids).await, &mut say);
            anyhow::bail!("no vision pose for every drone after 20 s: is the map of this room?");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    for id in &ids {
        let Some(here) = flight.pose(id) else {
            continue;
        };
        let target = control::Target {
            position_m: here.pose.position_m + geometry::Vec3::new(0.0, 0.0, 0.3),
            yaw_deg: here.pose.yaw_deg(),
        };
        let r = flight.go_to(id, target, 0.1, Duration::from_secs(15)).await;
        say(format!(
            "{id}: {}",
            r.map_or_else(|e| e.to_string(), |()| "holding".into())
        ));
    }
    tokio::time::sleep(Duration::from_secs(5)).await;
    let mission = st.mission();
    swarm::command::report(&flight.land(&ids).await, &mut say);
    st.finish(&mission, &mut say).await?;
    Ok(())
}
