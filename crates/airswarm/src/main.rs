//! `airswarm`: the command line on top of every AirSwarm crate, and the only place that knows
//! them all. It wires configs to drivers, starts the simulator, runs missions and benchmarks.

mod bench;
mod bridge;
mod calibrate;
mod demo;
mod drone;
mod encircle;
mod eval;
mod flags;
mod latency;
mod map;
mod mission;
mod progress;
mod reloc;
mod resilience;
mod run;
mod simulate;
mod slam;
mod sros2;
mod video;
mod worker;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "airswarm",
    version,
    about = "Fly a swarm of Tello and Parrot Anafi drones, real or simulated, on poses from their own video."
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run simulated Tellos (UDP SDK) and Anafis (ARSDK) that speak the real protocols, with video.
    Sim(simulate::SimArgs),
    /// Send one Tello SDK command (e.g. `battery?`) to one drone of the config; print the reply.
    Drone {
        /// Swarm config (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Drone id from the config.
        id: String,
        /// The SDK command, e.g. `forward 50` or `battery?`.
        #[arg(required = true, num_args = 1..)]
        words: Vec<String>,
    },
    /// Run a Tello SDK mission file: a list of commands per drone, all drones at once.
    Mission {
        #[arg(long)]
        config: PathBuf,
        mission: PathBuf,
    },
    /// Fly the config's Tellos and Anafis closed-loop: missions, dashboard, video poses, ROS 2.
    Run(run::RunArgs),
    /// The paper's loop in simulation: map the room, fly N, T and U on vision; write a report.
    Demo(demo::DemoArgs),
    /// The case study: pursuers with range-only sensing encircle a non-cooperative drone.
    Encircle(encircle::EncircleArgs),
    /// H.264 video: decode recordings (checksums as ffmpeg's), time reassembly, write stereo sets.
    Video(video::VideoArgs),
    /// Benchmarks (parsing, drivers, ARSDK, simulator, rendering, ORB, BA); prints a table.
    Bench(bench::BenchArgs),
    /// The paper's latency table for our stack: station, bridge and drone links, bridge forwarding.
    Latency(latency::LatencyArgs),
    /// Fly many seeded missions at once over a lossy, delayed, interrupted link and check each.
    Resilience(resilience::ResilienceArgs),
    /// The prior map: build one at known poses, align it to the lab, inspect it.
    Map(map::MapArgs),
    /// Relocalize recorded images against a map, frame by frame, and score them.
    Reloc(reloc::RelocArgs),
    /// Map a stereo or RGB-D recording from the camera alone (visual SLAM); writes the map.
    Slam(slam::SlamArgs),
    /// Trajectory errors as evo computes them: APE and RPE.
    Eval(eval::EvalArgs),
    /// Relay one drone's UDP between its Wi-Fi and the station network (runs on the Raspberry Pi).
    Bridge(bridge::BridgeArgs),
    /// Identify the drone's response to stick input from telemetry logs; write the model.
    Calibrate(calibrate::CalibrateArgs),
    /// Relocalize drones' video for a station on another host, over ROS 2 (`run --workers ros`).
    Worker(worker::WorkerArgs),
    /// ROS 2 tools: SROS2 keystores for `--ros-keystore`.
    Ros(sros2::RosToolArgs),
}

/// `AIRSWARM_LOG=debug` (or `trace`, `info`, `warn`): the libraries' log lines (RustDDS's
/// discovery and security handshakes among them) on stderr, for diagnosing a peer.
struct StderrLog;

impl log::Log for StderrLog {
    fn enabled(&self, _: &log::Metadata) -> bool {
        true
    }
    fn log(&self, r: &log::Record) {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        eprintln!("{t:.6} [{} {}] {}", r.level(), r.target(), r.args());
    }
    fn flush(&self) {}
}

fn init_log() {
    let Ok(level) = std::env::var("AIRSWARM_LOG") else {
        return;
    };
    if let Ok(level) = level.parse::<log::LevelFilter>() {
        if log::set_logger(&StderrLog).is_ok() {
            log::set_max_level(level);
        }
    }
}

#[tokio::main(worker_threads = 2)]
async fn main() {
    init_log();
    if let Err(e) = run(Cli::parse()).await {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

async fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Sim(args) => simulate::run(args).await,
        Cmd::Drone { config, id, words } => drone::run(&config, &id, &words.join(" ")).await,
        Cmd::Mission { config, mission } => mission::run(&config, &mission).await,
        Cmd::Run(args) => run::run(args).await,
        Cmd::Demo(args) => demo::run(args).await,
        Cmd::Encircle(args) => encircle::run(args).await,
        Cmd::Video(args) => video::run(args),
        Cmd::Bench(args) => bench::run(args).await,
        Cmd::Resilience(args) => resilience::run(args).await,
        Cmd::Latency(args) => latency::run(args).await,
        Cmd::Map(args) => map::run(args),
        Cmd::Reloc(args) => reloc::run(args),
        Cmd::Slam(args) => slam::run(args),
        Cmd::Eval(args) => eval::run(args),
        Cmd::Calibrate(args) => calibrate::run(args),
        Cmd::Bridge(args) => bridge::run(args).await,
        Cmd::Worker(args) => worker::run(args).await,
        Cmd::Ros(args) => sros2::run(args),
    }
}
