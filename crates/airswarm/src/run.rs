//! `airswarm run --config swarm.toml`: the flags mapped to [`station::StationOptions`], then swarm
//! commands ([`swarm::command`]: `takeoff all`, `goto d1 0.5 0 1`, `letter all NTU`, ...) from a
//! mission file or standard input.

use anyhow::{Context, Result};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RunArgs {
    #[arg(long)]
    pub config: PathBuf,
    /// A file of commands; without it, commands are read from standard input.
    #[arg(long)]
    pub mission: Option<PathBuf>,
    /// Poll a simulator's truth endpoint for poses.
    #[arg(long)]
    pub truth: Option<SocketAddr>,
    /// Receive poses as JSON datagrams on this address, each
    /// `{"id":"d1","x_m":0,"y_m":0,"z_m":1,"yaw_deg":0}`.
    #[arg(long)]
    pub pose_listen: Option<SocketAddr>,
    /// Poll a simulator's truth endpoint only to show it in the dashboard, beside the pose
    /// each drone flies on (`--map` or `--pose-listen`), with the distance between them.
    #[arg(long, conflicts_with = "truth")]
    pub truth_view: Option<SocketAddr>,
    /// Peak speed of letters and trajectories.
    #[arg(long, default_value_t = 0.3)]
    pub speed_m_s: f64,
    /// Receive and decode every drone's video (its `video_port` on the station address) and
    /// send `streamon`; the dashboard shows thumbnails.
    #[arg(long)]
    pub video: bool,
    /// Fly on every drone's video relocalized against this prior map (needs --video).
    #[arg(long, requires = "video")]
    pub map: Option<PathBuf>,
    /// `tracking` (from the pose the last fixes predict) or `per-frame` (the paper's way).
    #[arg(long, default_value = "tracking", requires = "map")]
    pub estimator: reloc::Estimator,
    /// The drones' camera calibration for --map and ROS `camera_info` (camera_info YAML;
    /// default: the Tello's, scaled to the stream).
    #[arg(long, requires = "video")]
    pub camera: Option<PathBuf>,
    #[command(flatten)]
    pub workers: crate::flags::WorkersArgs,
    #[command(flatten)]
    pub ros: crate::flags::RosArgs,
    #[command(flatten)]
    pub dashboard: crate::flags::DashboardArgs,
}

pub async fn run(args: RunArgs) -> Result<()> {
    let cfg = config::SwarmConfig::load(&args.config)?;
    let domain = args.ros.domain(&args.workers)?;
    let opts = station::StationOptions {
        poses: station::PoseInputs {
            truth: args.truth,
            tracker: args.pose_listen,
            map: args.map.clone(),
            estimator: args.estimator,
            workers: args.workers.remote(&domain),
            truth_view: args.truth_view,
        },
        video: args.video,
        camera: args.camera.clone(),
        speed_m_s: args.speed_m_s,
        ros: args.ros.setup(&domain),
        dashboard: args.dashboard.setup(),
    };
    let mut say = |line: String| println!("{line}");
    let st = station::Station::open(&cfg, &opts, &mut say).await?;
    st.connect(&mut say).await;
    let mut runner = st.mission();
    let result = match &args.mission {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let r = runner.script(&text, &mut say).await;
            r.with_context(|| path.display().to_string())
        }
        None => {
            eprintln!("airswarm run: type commands (takeoff all, goto d1 0.5 0 1, letter all NTU, start all, land all, status)");
            let stdin = tokio::io::BufReader::new(tokio::io::stdin());
            let mut failed = |e| eprintln!("error: {e}");
            let r = runner.interactive(stdin, &mut say, &mut failed).await;
            r.context("reading commands")
        }
    };
    st.finish(&runner, &mut say).await?;
    result
}
