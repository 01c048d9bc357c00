//! `airswarm latency`: the flags of [`harness::latency`]'s two tables (with `--config`, drones
//! behind bridges whose stats port is `--stats-port`), with a progress bar.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct LatencyArgs {
    /// Swarm config of drones behind bridges; without it, a loopback chain is built and measured.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Commands per drone.
    #[arg(long, default_value_t = 500)]
    pub commands: usize,
    /// The bridges' stats port.
    #[arg(long, default_value_t = 8899)]
    pub stats_port: u16,
    /// Also write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Instead: the video table (the paper's Table II), capture to decoded picture.
    #[arg(long)]
    pub video: bool,
    #[arg(long, default_value = "960x720", value_parser = sim::camera::parse_size)]
    pub video_size: (u32, u32),
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// Pictures measured (after 15 to warm up).
    #[arg(long, default_value_t = 150)]
    pub frames: usize,
    /// The simulated video link (`tello`: the paper's latency, loss and blur; see `airswarm sim`).
    #[arg(long, value_enum, default_value = "ideal")]
    pub video_link: crate::flags::LinkKind,
}

pub async fn run(args: LatencyArgs) -> Result<()> {
    if args.video {
        let (w, h) = args.video_size;
        let opts = harness::latency::VideoLatencyOptions {
            width: w,
            height: h,
            fps: args.fps,
            frames: args.frames,
            link: args.video_link.link(0),
        };
        let bar = crate::progress::counter((args.frames + 15) as u64, "pictures");
        let t = harness::latency::video_table(&opts, &|| bar.inc(1)).await?;
        bar.finish_and_clear();
        print!("{}", t.table());
        return crate::flags::write_json(args.json.as_deref(), &t);
    }
    let config = args
        .config
        .as_deref()
        .map(config::SwarmConfig::load)
        .transpose()?;
    let drones = config.as_ref().map_or(1, |c| c.drones.len());
    let opts = harness::latency::LinkLatencyOptions {
        config,
        commands: args.commands,
        stats_port: args.stats_port,
    };
    let bar = crate::progress::counter((drones * args.commands) as u64, "commands");
    let t = harness::latency::link_table(&opts, &|| bar.inc(1)).await?;
    bar.finish_and_clear();
    print!("{}", t.table());
    crate::flags::write_json(args.json.as_deref(), &t)
}
