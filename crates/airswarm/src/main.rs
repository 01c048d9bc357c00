//! `airswarm`: the command line on top of every AirSwarm crate, and the only place that knows
//! them all. It wires configs to drivers, starts the simulator, runs missions and benchmarks.

mod bag;
mod bench;
mod calibrate;
mod demo;
mod encircle;
mod latency;
mod localize;
mod merge;
mod mission;
mod resilience;
mod run;
mod simulate;
mod slam;
mod video;

use anyhow::{bail, Context, Result};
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
    Map(localize::MapArgs),
    /// Relocalize recorded images against a map, frame by frame, and score them.
    Reloc(localize::RelocArgs),
    /// Map a stereo or RGB-D recording from the camera alone (visual SLAM); writes the map.
    Slam(slam::SlamArgs),
    /// Trajectory errors as evo computes them: APE and RPE.
    Eval(localize::EvalArgs),
    /// Relay one drone's UDP between its Wi-Fi and the station network (runs on the Raspberry Pi).
    Bridge(BridgeArgs),
    /// Identify the drone's response to stick input from telemetry logs; write the model.
    Calibrate(calibrate::CalibrateArgs),
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = false)]
struct BridgeArgs {
    #[command(subcommand)]
    action: Option<BridgeAction>,
    /// Bridge config (TOML): drone side, station side, faults.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
}

#[derive(Subcommand)]
enum BridgeAction {
    /// Print the equivalent iptables NAT rules instead of relaying.
    Rules,
}

fn main() {
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            std::process::exit(1);
        }
    };
    if let Err(e) = runtime.block_on(run(cli)) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

async fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Sim(args) => simulate::run(args).await,
        Cmd::Drone { config, id, words } => one_command(&config, &id, &words.join(" ")).await,
        Cmd::Mission { config, mission } => mission::run(&config, &mission).await,
        Cmd::Run(args) => run::run(args).await,
        Cmd::Demo(args) => demo::run(args).await,
        Cmd::Encircle(args) => encircle::run(args).await,
        Cmd::Video(args) => video::run(args),
        Cmd::Bench(args) => bench::run(args).await,
        Cmd::Resilience(args) => resilience::run(args).await,
        Cmd::Latency(args) => latency::run(args).await,
        Cmd::Map(args) => localize::run_map(args),
        Cmd::Reloc(args) => localize::run_reloc(args),
        Cmd::Slam(args) => slam::run(args),
        Cmd::Eval(args) => localize::run_eval(args),
        Cmd::Calibrate(args) => calibrate::run(args),
        Cmd::Bridge(args) => {
            let path = args.config.context("--config F is required")?;
            let cfg = bridge::BridgeConfig::load(&path)?;
            if let Some(BridgeAction::Rules) = args.action {
                print!("{}", cfg.iptables_rules());
                return Ok(());
            }
            let b = bridge::Bridge::start(cfg.clone()).await?;
            println!("{}", b.describe(&cfg));
            use std::io::Write;
            let _ = std::io::stdout().flush();
            tokio::signal::ctrl_c()
                .await
                .context("waiting for Ctrl-C")?;
            println!("{}", b.stats().forwarded());
            Ok(())
        }
    }
}

async fn one_command(config: &std::path::Path, id: &str, text: &str) -> Result<()> {
    let cfg = config::SwarmConfig::load(config)?;
    let sent = station::sdk_command(&cfg, id, text).await?;
    match sent.reply {
        Some(reply) => {
            println!("{reply}");
            eprintln!("({id}: {} answered in {:.1} ms)", sent.command, sent.ms);
            if !reply.is_success() && !matches!(reply, tello::Reply::Value(_)) {
                bail!("{id} refused {}: {reply}", sent.command);
            }
        }
        None => eprintln!("({id}: {} sent; the drone never answers it)", sent.command),
    }
    Ok(())
}
