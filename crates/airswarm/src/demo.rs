//! `airswarm demo`: the main job. Starts a simulated swarm on loopback and flies a scripted
//! mission on every drone at once through the real driver and real UDP, then checks each
//! drone's true pose against what the commands should have done.

use crate::mission;
use anyhow::{bail, Result};
use clap::Args;
use std::net::{IpAddr, Ipv4Addr};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Number of simulated drones.
    #[arg(long, default_value_t = 3)]
    pub drones: usize,
    /// First drone's address; drone k is this + k - 1.
    #[arg(long, default_value = "127.0.1.1")]
    pub bind: Ipv4Addr,
    /// Station address the driver binds (state arrives on its port 8890).
    #[arg(long, default_value = "127.0.0.1")]
    pub station: IpAddr,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The scripted mission and what it should do to a drone's pose: +0.5 m forward (world x),
/// a clockwise quarter turn, then land where it is.
const MISSION: &[&str] = &["battery?", "takeoff", "forward 50", "cw 90", "up 30", "height?", "land"];

pub async fn run(args: DemoArgs) -> Result<()> {
    let opts = sim::FleetOptions { drones: args.drones, bind: IpAddr::V4(args.bind), seed: args.seed, ..Default::default() };
    let fleet = sim::Fleet::start(opts).await?;
    let mut cfg = config::SwarmConfig::for_simulator(args.drones, args.bind, args.station, tello::Sdk::V2_0);
    // An ephemeral command port, so the demo runs beside anything else on 8889.
    cfg.station.command_port = 0;
    println!("simulating {} drones at {}..; flying: {}", args.drones, args.bind, MISSION.join(", "));
    let start: Vec<_> = (0..fleet.len()).filter_map(|k| fleet.truth(k)).collect();
    let reports = mission::run(&cfg, &mission::Mission::for_all(MISSION), driver::LinkOptions::default()).await?;
    mission::print(&reports);
    println!();
    println!("{:<6} {:>9} {:>9} {:>9} {:>9} {:>10}  result", "drone", "dx_m", "dy_m", "z_m", "yaw_deg", "error_m");
    let mut all_ok = true;
    for (k, r) in reports.iter().enumerate() {
        let (Some(t0), Some(t1)) = (start.get(k), fleet.truth(k)) else { continue };
        let (dx, dy) = (t1.x_m - t0.x_m, t1.y_m - t0.y_m);
        let err = ((dx - 0.5).powi(2) + dy.powi(2) + t1.z_m.powi(2)).sqrt();
        let yaw = t1.yaw_rad.to_degrees();
        let ok = r.completed && err < 0.02 && (yaw + 90.0).abs() < 1.0 && t1.flight == sim::Flight::Landed;
        all_ok &= ok;
        println!(
            "{:<6} {dx:>9.3} {dy:>9.3} {:>9.3} {yaw:>9.1} {err:>10.4}  {}",
            r.id,
            t1.z_m,
            if ok { "ok" } else { "FAILED" }
        );
    }
    fleet.shutdown().await;
    if !all_ok {
        bail!("a drone did not end where its commands should have put it");
    }
    println!("all {} drones flew the mission and landed where expected", reports.len());
    Ok(())
}
