//! `airswarm demo`: its flags mapped to [`harness::demo::DemoOptions`] (and, with `--vision`, a
//! map from [`harness::maps`]), the flight run, its tables printed.

use anyhow::{bail, Context, Result};
use clap::Args;
use flight::pose::StreamOptions;
use flight::FlightConfig;
use harness::demo::DemoVision;
use harness::maps::PriorMap;
use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;

/// The Tello's own stream: what its survey records.
const TELLO_STREAM: &str = "960x720@30";

#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Number of simulated drones (letters repeat past the third).
    #[arg(long, default_value_t = 3)]
    pub drones: usize,
    /// How many of those drones are Parrot Anafis (the last ones; ARSDK, piloted by attitude).
    #[arg(long, default_value_t = 0)]
    pub anafi: usize,
    /// The demo never opens a window; the flag is accepted for scripts that pass it.
    #[arg(long)]
    pub headless: bool,
    /// Folder for summary.json, paths.csv and the plots.
    #[arg(long, default_value = "report")]
    pub report: PathBuf,
    /// Letters to fly, one per drone.
    #[arg(long, default_value = "NTU")]
    pub letters: String,
    /// Peak speed along each stroke.
    #[arg(long, default_value_t = 0.3)]
    pub speed_m_s: f64,
    /// Pose source: noise (standard deviation per axis), rate, latency and dropouts.
    #[arg(long, default_value_t = 0.01)]
    pub pose_noise_m: f64,
    #[arg(long, default_value_t = 30.0)]
    pub pose_rate_hz: f64,
    /// The video path's age (the paper: about 170 ms): the controller is designed for it.
    #[arg(long, default_value_t = 170.0)]
    pub pose_latency_ms: f64,
    #[arg(long, default_value_t = 0.0)]
    pub pose_dropout: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Reference feedforward gain (0: the paper's PD controller exactly).
    #[arg(long, default_value_t = 1.0)]
    pub feedforward: f64,
    /// Carry each pose forward to now by the commanded motion before the controller uses it
    /// (a Smith predictor; off: the pose as it is, against the reference as it was then).
    #[arg(long)]
    pub predict: bool,
    /// Proportional gains x,y,z,yaw (default: designed for the identified Tello; the paper's
    /// are 2.2,2.2,2.0,2.0).
    #[arg(long, value_parser = crate::flags::parse_axes)]
    pub kp: Option<[f64; 4]>,
    /// Derivative gains x,y,z,yaw (the paper's: 0.25,0.25,0.2,0.1).
    #[arg(long, value_parser = crate::flags::parse_axes)]
    pub kd: Option<[f64; 4]>,
    /// No wind, gusts or sensor noise in the simulator.
    #[arg(long)]
    pub calm: bool,
    /// First drone's address; drone k is this + k - 1.
    #[arg(long, default_value = "127.0.1.1")]
    pub bind: Ipv4Addr,
    /// Station address the driver binds (state arrives on its port 8890).
    #[arg(long, default_value = "127.0.0.1")]
    pub station: IpAddr,
    /// Fly on each drone's own video relocalized against a prior map (the paper's loop), not
    /// on the noisy truth: the pose options above are then unused.
    #[arg(long)]
    pub vision: bool,
    /// The prior map for --vision, in the room's frame (default: a stereo sweep of the wall
    /// mapped by `airswarm slam` into REPORT/map).
    #[arg(long, requires = "vision", conflicts_with = "mapper")]
    pub map: Option<PathBuf>,
    /// How --vision maps the room: `stereo` (a D455 carried along the wall) or `tello` (a
    /// simulated Tello's recorded survey through `slam --tello`: no camera but the drones').
    #[arg(long, requires = "vision", value_parser = ["stereo", "tello"])]
    pub mapper: Option<String>,
    /// Each drone's stream for --vision, WIDTHxHEIGHT@FPS (default: the Tello's own); the
    /// newest picture is always solved, those it overtook are counted as skipped.
    #[arg(long, default_value = TELLO_STREAM)]
    pub video: sim::camera::VideoOptions,
    /// The video link for --vision.
    #[arg(long, value_enum, default_value = "tello")]
    pub video_link: crate::flags::LinkKind,
    /// What the station takes as the link's latency when it stamps a vision pose (default:
    /// the link's mean, 174 ms for `tello`, 0 for `ideal`).
    #[arg(long)]
    pub video_latency_ms: Option<f64>,
    /// `tracking` (from the pose the last fixes predict) or `per-frame` (the paper's).
    #[arg(long, default_value = "tracking")]
    pub estimator: reloc::Estimator,
    #[command(flatten)]
    pub workers: crate::flags::WorkersArgs,
    #[command(flatten)]
    pub dashboard: crate::flags::DashboardArgs,
    #[command(flatten)]
    pub ros: crate::flags::RosArgs,
}

pub async fn run(args: DemoArgs) -> Result<()> {
    let letters = swarm::letters::parse(&args.letters)?;
    let domain = args.ros.domain(&args.workers)?;
    std::fs::create_dir_all(&args.report)
        .with_context(|| format!("creating {}", args.report.display()))?;
    let how = match (&args.map, args.mapper.as_deref()) {
        (Some(m), _) => PriorMap::File(m.clone()),
        (None, Some("tello")) => PriorMap::Tello(harness::maps::SurveyOptions {
            video: over_link(TELLO_STREAM.parse()?, &args),
            seed: args.seed,
            calm: args.calm,
            bind: IpAddr::V4(args.bind),
            station: args.station,
        }),
        (None, _) => PriorMap::Stereo,
    };
    let (mut vision, mut survey) = (None, None);
    if args.vision {
        let bar = crate::progress::Bar::new("slam");
        let (m, s) = harness::maps::prior_map(how, &args.report.join("map"), &bar).await?;
        let link = format!("{:?}", args.video_link).to_lowercase();
        let video = over_link(args.video, &args);
        let latency = args.video_latency_ms;
        let mut v = DemoVision::new(&m, video, latency, args.estimator, &link);
        v.workers = args.workers.remote(&domain);
        vision = Some(v);
        survey = s.map(serde_json::to_value).transpose()?;
    }
    let flight = flight_config(&args);
    let opts = harness::demo::DemoOptions {
        drones: args.drones,
        anafi: args.anafi,
        letters,
        speed_m_s: args.speed_m_s,
        pose: StreamOptions {
            rate_hz: args.pose_rate_hz,
            noise_m: args.pose_noise_m,
            latency_s: args.pose_latency_ms / 1000.0,
            dropout: args.pose_dropout,
            seed: args.seed,
            ..Default::default()
        },
        seed: args.seed,
        flight,
        calm: args.calm,
        bind: args.bind,
        station: args.station,
        vision,
        report: args.report.clone(),
        dashboard: args.dashboard.setup(),
        ros: args.ros.setup(&domain),
    };
    let summary = harness::demo::run(&opts, survey, &mut |l| println!("{l}")).await?;
    print!("{}", summary.tables());
    println!(
        "report in {} ({:.1} s)",
        args.report.display(),
        summary.wall_s
    );
    if summary.drones.iter().any(|d| !d.completed) {
        bail!("not every drone completed its letter");
    }
    Ok(())
}

/// The controller these flags ask for: feedforward, prediction, gains.
fn flight_config(args: &DemoArgs) -> FlightConfig {
    let mut flight = FlightConfig::default();
    let c = &mut flight.controller;
    (c.velocity_feedforward, c.predict_latency) = (args.feedforward, args.predict);
    c.gains.kp = args.kp.unwrap_or(c.gains.kp);
    c.gains.kd = args.kd.unwrap_or(c.gains.kd);
    flight
}

/// Camera `v` streaming over `--video-link`, seeded.
fn over_link(v: sim::camera::VideoOptions, args: &DemoArgs) -> sim::camera::VideoOptions {
    let link = args.video_link.link(args.seed);
    sim::camera::VideoOptions { link, ..v }
}
