//! Three simulated Tellos fly a formation you define: here a triangle that turns once round
//! its centre, each drone along its own minimum-jerk path through your waypoints, all at once, on the
//! paper's PD position controller; then they land and each path is scored against the
//! simulator's truth.
//!
//! ```text
//! cargo run --release -p airswarm-harness --example fly_letters
//! ```
//!
//! `fly` only needs an `Arc<Flight>`: open a real swarm with `station::Station::open` and pass
//! its `flight` to fly the same formation on real drones.

use airswarm_harness as harness;
use control::trajectory::ReferencePath;
use flight::Flight;
use geometry::Vec3;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Your formation: one list of waypoints per drone (metres, the room's frame, z up). Here a
/// triangle 1.2 m up in front of the three drones (which take off 1 m apart along y) that turns
/// once round its centre: each drone flies on from corner to corner, all at once and at the
/// same speed, so they keep their distance.
fn formation() -> Vec<Vec<Vec3>> {
    let centre = Vec3::new(0.8, 1.0, 1.2);
    let corner = |deg: f64| {
        let a = deg.to_radians();
        centre + Vec3::new(0.7 * a.cos(), 0.7 * a.sin(), 0.0)
    };
    // Each drone starts at the corner nearest where it took off.
    [-60.0, 180.0, 60.0]
        .iter()
        .map(|start| (0..4).map(|k| corner(start + 120.0 * k as f64)).collect())
        .collect()
}

/// Takes off, flies each drone to its first waypoint, flies every path at once, lands.
async fn fly(flight: &Arc<Flight>, paths: &[Vec<Vec3>], speed_m_s: f64) -> anyhow::Result<()> {
    let ids = flight.ids();
    for (id, r) in flight.connect(&ids).await {
        r.map_err(|e| anyhow::anyhow!("{id}: connect: {e}"))?;
    }
    for (id, r) in flight.takeoff(&ids).await {
        r.map_err(|e| anyhow::anyhow!("{id}: takeoff: {e}"))?;
    }
    for (id, knots) in ids.iter().zip(paths) {
        let path = ReferencePath::through(knots, speed_m_s, 0.0)?;
        let start = path.start();
        flight.upload_trajectory(id, path)?;
        let target = control::Target {
            position_m: start,
            yaw_deg: 0.0,
        };
        flight
            .go_to(id, target, 0.1, Duration::from_secs(20))
            .await?;
    }
    for (id, r) in flight
        .run_trajectories(&ids, Duration::from_millis(500))
        .await
    {
        r.map_err(|e| anyhow::anyhow!("{id}: trajectory: {e}"))?;
    }
    flight.land(&ids).await;
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    // Three simulated Tellos on loopback, flown through the real driver over UDP; each
    // controller sees its drone through a noisy, delayed pose stream, never the truth.
    let rig = harness::rig::SimRig::start(harness::rig::RigOptions {
        fleet: sim::FleetOptions {
            drones: 3,
            bind: "127.0.60.1".parse()?,
            ..Default::default()
        },
        station: "127.0.60.100".parse()?,
        ..Default::default()
    })
    .await?;
    let paths = formation();
    // Record the truth while the formation is flown, to score it afterwards.
    let seen = Arc::new(Mutex::new(vec![Vec::new(); paths.len()]));
    let sampler = {
        let (flight, seen) = (rig.flight.clone(), seen.clone());
        let truths: Vec<_> = (0..paths.len())
            .filter_map(|k| rig.fleet.watch_truth(k))
            .collect();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(33));
            loop {
                tick.tick().await;
                let mut seen = seen.lock().unwrap_or_else(|e| e.into_inner());
                for (k, id) in flight.ids().iter().enumerate() {
                    if flight.reference(id).is_some_and(|r| r.on_trajectory) {
                        seen[k].push(truths[k].borrow().pose().position_m);
                    }
                }
            }
        })
    };
    fly(&rig.flight, &paths, 0.3).await?;
    sampler.abort();
    let seen = seen.lock().unwrap_or_else(|e| e.into_inner()).clone();
    println!(
        "{:<6} {:>8} {:>12} {:>12}",
        "drone", "samples", "rms_error_m", "max_error_m"
    );
    for ((id, flown), knots) in rig.flight.ids().iter().zip(&seen).zip(&paths) {
        let e = eval::ErrorStats::of(&eval::path_errors(flown, knots));
        let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.4}"));
        println!(
            "{id:<6} {:>8} {:>12} {:>12}",
            flown.len(),
            f(e.map(|e| e.rms)),
            f(e.map(|e| e.max))
        );
    }
    rig.shutdown().await;
    Ok(())
}
