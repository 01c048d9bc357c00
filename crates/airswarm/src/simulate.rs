//! `airswarm sim`: a fleet of simulated Tellos and Anafis on loopback (or any address).

use anyhow::{Context, Result};
use clap::Args;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;

#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Number of Tellos.
    #[arg(long, default_value_t = 1)]
    pub drones: usize,
    /// Number of Parrot Anafis after the Tellos (ARSDK: discovery on TCP 44445, handshake on
    /// 44444, data on UDP 54321 of their own address).
    #[arg(long, default_value_t = 0)]
    pub anafi: usize,
    /// Drone k binds ADDR+k-1 on port 8889. `0.0.0.0` with one drone binds every interface.
    #[arg(long, default_value = "127.0.1.1")]
    pub bind: IpAddr,
    /// Seed for serial numbers, batteries, sensor noise and faults.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// SDK version of each drone (1.3, 2.0 or 3.0), comma-separated; the last one repeats.
    #[arg(long, default_value = "2.0", value_delimiter = ',')]
    pub sdk: Vec<tello::Sdk>,
    /// Reply only to the first client that sent `command` (a Tello EDU quirk).
    #[arg(long)]
    pub latch_first_client: bool,
    /// Swarm config whose [sim] table gives the seed and fault profiles.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Answer any datagram on this address with every drone's true pose (JSON).
    #[arg(long)]
    pub truth: Option<SocketAddr>,
    /// Seconds without a command before a flying drone lands itself.
    #[arg(long, default_value_t = 15.0)]
    pub watchdog_s: f64,
    /// Stream rendered H.264 after `streamon`, as WIDTHxHEIGHT@FPS (the Tello's: 960x720@30);
    /// the room's photographs come from scripts/textures.
    #[arg(long)]
    pub video: Option<sim::camera::VideoOptions>,
    /// The video link.
    #[arg(long, value_enum, default_value = "ideal")]
    pub video_link: crate::flags::LinkKind,
    /// Override the link's datagram loss probability.
    #[arg(long)]
    pub video_loss: Option<f64>,
    /// Probability that a command datagram is lost.
    #[arg(long, default_value_t = 0.0)]
    pub command_loss: f64,
    /// Probability that a reply is lost.
    #[arg(long, default_value_t = 0.0)]
    pub reply_loss: f64,
    /// Added one-way delay of replies and state, ms.
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
    /// Jitter on that delay, +/- ms.
    #[arg(long, default_value_t = 0.0)]
    pub jitter_ms: f64,
    /// Probability that a reply arrives twice.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// The drones answer `rc` as this identified model (`airswarm calibrate --out`); default:
    /// the Tello identified from real flights, shipped with the simulator.
    #[arg(long, value_name = "MODEL.toml", conflicts_with = "ideal")]
    pub response: Option<PathBuf>,
    /// No wind, gusts or sensor noise (the identified response stays).
    #[arg(long)]
    pub calm: bool,
    /// The exact, undisturbed drone of tests: `rc` answered by one 0.25 s lag, 1 m/s at full
    /// stick, no wind or noise.
    #[arg(long)]
    pub ideal: bool,
}

impl SimArgs {
    pub fn options(&self) -> Result<sim::FleetOptions> {
        let mut o = sim::FleetOptions {
            drones: self.drones,
            anafi: self.anafi,
            bind: self.bind,
            seed: self.seed,
            sdks: self.sdk.clone(),
            latch_first_client: self.latch_first_client,
            watchdog_s: self.watchdog_s,
            video: self.video,
            ..Default::default()
        };
        if let Some(v) = &mut o.video {
            v.link = self.video_link.link(self.seed);
            if let Some(p) = self.video_loss {
                if !(0.0..=1.0).contains(&p) {
                    anyhow::bail!("--video-loss {p}: a probability, 0 to 1");
                }
                v.link.loss = p;
            }
        }
        if self.ideal {
            o.dynamics = sim::Dynamics::ideal();
        }
        if self.calm {
            o.dynamics.disturbance = None;
        }
        if let Some(path) = &self.response {
            o.dynamics.response = identify::Response::load(path)?;
        }
        if let Some(path) = &self.config {
            let cfg = config::SwarmConfig::load(path)?;
            o.seed = cfg.sim.seed;
            o.commands = cfg.sim.commands;
            o.replies = cfg.sim.replies;
            o.state = cfg.sim.state;
        }
        if self.command_loss > 0.0 {
            o.commands.loss = self.command_loss;
        }
        let link = [
            self.reply_loss,
            self.delay_ms,
            self.jitter_ms,
            self.duplicate,
        ];
        if link.iter().any(|v| *v > 0.0) {
            let delayed = faults::FaultProfile {
                delay_ms: self.delay_ms,
                jitter_ms: self.jitter_ms,
                ..Default::default()
            };
            o.replies = faults::FaultProfile {
                loss: self.reply_loss,
                duplicate: self.duplicate,
                ..delayed.clone()
            };
            o.state = delayed;
        }
        Ok(o)
    }
}

pub async fn run(args: SimArgs) -> Result<()> {
    let mut fleet = sim::Fleet::start(args.options()?).await?;
    print!("{}", fleet.describe());
    if let Some(t) = args.truth {
        let at = fleet.serve_truth(t).await?;
        println!("true poses on {at}");
    }
    use std::io::Write;
    let _ = std::io::stdout().flush();
    match args.duration_s {
        Some(s) => tokio::time::sleep(std::time::Duration::from_secs_f64(s)).await,
        None => tokio::signal::ctrl_c()
            .await
            .context("waiting for Ctrl-C")?,
    }
    fleet.shutdown().await;
    Ok(())
}
