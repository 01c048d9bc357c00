//! `airswarm run --config swarm.toml`: drivers, pose sources and controllers for the configured
//! drones (real or simulated), driven by swarm commands from a mission file or standard input.
//!
//! Commands, one per line: the swarm command language of [`swarm::command`] (`takeoff all`,
//! `goto d1 0.5 0 1`, `letter all NTU`, `start all`, `gains kp_x=0.6`, `status`, ...).
//! Pose sources: `--truth ADDR` polls a simulator's truth endpoint (`airswarm sim --truth`);
//! `--pose-listen ADDR` takes poses from any tracker as JSON datagrams
//! `{"id":"d1","x_m":0,"y_m":0,"z_m":1,"yaw_deg":0}`.

use anyhow::{Context, Result};
use clap::Args;
use control::PoseSource;
use flight::{Flight, FlightConfig};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::io::AsyncBufReadExt;
use tokio::net::UdpSocket;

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
    /// Receive poses as JSON datagrams on this address.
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
    /// Relocalize every drone's video against this prior map (`airswarm map build`) and fly
    /// on those poses (needs --video).
    #[arg(long, requires = "video")]
    pub map: Option<PathBuf>,
    /// How --map turns pictures into poses: `tracking` (from the pose the last fixes predict,
    /// falling back to solving the picture on its own) or `per-frame` (the paper's way).
    #[arg(long, default_value = "tracking", requires = "map")]
    pub estimator: reloc::Estimator,
    /// The drones' camera calibration for --map and ROS `camera_info` (camera_info YAML;
    /// default: the Tello's, scaled to the stream).
    #[arg(long, requires = "video")]
    pub camera: Option<PathBuf>,
    #[command(flatten)]
    pub ros: RosArgs,
    #[command(flatten)]
    pub dashboard: DashboardArgs,
}

/// ROS 2 and recording options (shared by `run` and `demo`).
#[derive(Args, Debug, Clone)]
pub struct RosArgs {
    /// Expose every drone on ROS 2 under `/<name>/` (topics, services: docs/ros.md).
    #[arg(long)]
    pub ros: bool,
    #[arg(long, default_value_t = 0, requires = "ros")]
    pub ros_domain: u16,
    /// Network interface DDS may use (repeat for several; `lo` allowed); default: every
    /// non-loopback interface.
    #[arg(long = "ros-interface", requires = "ros")]
    pub ros_interfaces: Vec<String>,
    /// How services travel on DDS: as rmw_cyclonedds_cpp (`cyclonedds`) or rmw_fastrtps_cpp
    /// (`fastdds`) does; pick the RMW of the nodes that call them.
    #[arg(long, default_value = "cyclonedds", requires = "ros")]
    pub ros_services: ros::ServiceMapping,
    /// Payload bytes per DDS fragment (512-65000): an image is 2 MB and each fragment one
    /// datagram; large fragments save CPU, IP splits them on the wire.
    #[arg(long, default_value_t = 16000, requires = "ros")]
    pub ros_fragment_bytes: usize,
    /// Record every ROS topic to this MCAP file (rosbag2's format), with or without --ros.
    #[arg(long)]
    pub record: Option<PathBuf>,
}

impl RosArgs {
    /// Starts the ROS interface and/or the recording, if asked.
    pub fn start(
        &self,
        flight: Arc<Flight>,
        drones: Vec<ros::RosDrone>,
    ) -> Result<Option<(ros::RosInterface, Option<Arc<ros::record::Recorder>>)>> {
        if !self.ros && self.record.is_none() {
            return Ok(None);
        }
        let recorder = match &self.record {
            Some(path) => Some(Arc::new(ros::record::Recorder::create(path)?)),
            None => None,
        };
        let listing = drones
            .iter()
            .map(|d| format!("/{}", d.name))
            .collect::<Vec<_>>()
            .join(", ");
        let options = ros::RosOptions {
            domain_id: self.ros_domain,
            interfaces: (!self.ros_interfaces.is_empty()).then(|| self.ros_interfaces.clone()),
            dds: self.ros,
            services: self.ros_services,
            fragment_bytes: self.ros_fragment_bytes,
            record: recorder.clone(),
            ..Default::default()
        };
        let r =
            ros::RosInterface::start(flight, drones, options, tokio::runtime::Handle::current())?;
        if self.ros {
            let on = if self.ros_interfaces.is_empty() {
                String::new()
            } else {
                format!(" over {}", self.ros_interfaces.join(", "))
            };
            println!("ROS 2 on domain {}{on}: {listing}", self.ros_domain);
        }
        if let Some(path) = &self.record {
            println!("recording {listing} to {}", path.display());
        }
        Ok(Some((r, recorder)))
    }
}

/// Stops ROS and closes the recording, saying what it holds.
pub fn finish_ros(
    ros: Option<(ros::RosInterface, Option<Arc<ros::record::Recorder>>)>,
) -> Result<()> {
    let Some((interface, recorder)) = ros else {
        return Ok(());
    };
    let counts = interface.counts();
    drop(interface);
    let mut topics: Vec<_> = counts
        .published
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    topics.sort();
    println!("ros: published {}", topics.join(", "));
    let mut inbound: Vec<_> = counts
        .received
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    inbound.sort();
    println!(
        "ros: received {}; {} publications refused",
        if inbound.is_empty() {
            "nothing".to_string()
        } else {
            inbound.join(", ")
        },
        counts.publish_errors
    );
    if let Some(r) = recorder {
        let s = r.finish()?;
        let n: u64 = s.messages.values().sum();
        println!(
            "recorded {n} messages on {} topics ({:.1} MB) to {}",
            s.messages.len(),
            s.bytes as f64 / 1e6,
            r.path().display()
        );
    }
    Ok(())
}

/// The web dashboard's address and token (shared by `run` and `demo`).
#[derive(Args, Debug, Clone)]
pub struct DashboardArgs {
    /// Serve the dashboard here; beyond the loopback interface every action needs the token.
    #[arg(long, default_value = "127.0.0.1:8088")]
    pub listen: SocketAddr,
    /// The dashboard's token (default: none on loopback, a random one printed at start-up
    /// elsewhere).
    #[arg(long)]
    pub token: Option<String>,
    /// A further host name the dashboard answers to (repeatable), e.g. the lab PC's name;
    /// requests naming any other host are refused (DNS rebinding).
    #[arg(long = "allow-host", value_name = "NAME")]
    pub allow_hosts: Vec<String>,
    /// Do not serve the dashboard.
    #[arg(long)]
    pub no_dashboard: bool,
}

impl DashboardArgs {
    /// Starts the dashboard and prints where; a port already taken is reported and the flight
    /// goes on without it.
    pub async fn start(
        &self,
        flight: Arc<Flight>,
        pose_source: &str,
        speed_m_s: f64,
        video: Vec<(String, Arc<video::receiver::Receiver>)>,
        pose_stats: Vec<(String, Arc<control::PoseStats>)>,
        truth: Vec<(String, Arc<dyn PoseSource>)>,
    ) -> Option<dashboard::Dashboard> {
        if self.no_dashboard {
            return None;
        }
        let opts = dashboard::DashboardOptions {
            listen: self.listen,
            token: self.token.clone(),
            pose_source: pose_source.into(),
            speed_m_s,
            video,
            pose_stats,
            truth,
            allow_hosts: self.allow_hosts.clone(),
            ..Default::default()
        };
        match dashboard::Dashboard::serve(flight, opts).await {
            Ok(d) => {
                println!("dashboard: {}", d.url());
                if let Some(t) = &d.token {
                    println!("dashboard token: {t}");
                }
                Some(d)
            }
            Err(e) => {
                eprintln!("warning: {e}; going on without the dashboard");
                None
            }
        }
    }
}

pub async fn run(args: RunArgs) -> Result<()> {
    let cfg = config::SwarmConfig::load(&args.config)?;
    if args.truth.is_none() && args.pose_listen.is_none() && args.map.is_none() {
        eprintln!("note: no pose source (--truth, --pose-listen or --map): take-off and land work, position control does not");
    }
    let swarm = swarm::mixed::MixedSwarm::open(
        &cfg.station,
        &cfg.drones,
        &cfg.anafis,
        &cfg.order,
        driver::LinkOptions::default(),
    )
    .await?;
    let (feed, sources) = swarm::pose::PoseFeed::new(&cfg.order);
    let pilots: Vec<(Arc<dyn drone::Drone>, Arc<dyn PoseSource>)> =
        swarm.drones().iter().cloned().zip(sources).collect();
    let by_address: HashMap<String, String> = swarm
        .drones()
        .iter()
        .map(|d| (d.address(), d.id().to_string()))
        .collect();
    let mut truth_view = Vec::new();
    if let Some(addr) = args.truth_view {
        let (truth_feed, truths) = swarm::pose::PoseFeed::new(&cfg.order);
        tokio::spawn(swarm::pose::poll_truth(
            addr,
            by_address.clone(),
            truth_feed,
            cfg.control.rate_hz,
        ));
        truth_view = cfg.order.iter().cloned().zip(truths).collect();
    }
    if let Some(addr) = args.truth {
        tokio::spawn(swarm::pose::poll_truth(
            addr,
            by_address,
            feed.clone(),
            cfg.control.rate_hz,
        ));
    }
    if let Some(addr) = args.pose_listen {
        let sock = UdpSocket::bind(addr)
            .await
            .with_context(|| format!("binding the pose listener on {addr}"))?;
        tokio::spawn(swarm::pose::listen_tracker(sock, feed.clone()));
    }
    let flight = Arc::new(Flight::new(
        pilots,
        FlightConfig {
            controller: cfg.control.clone(),
            safety: cfg.safety.clone(),
        },
    ));
    let source = match (&args.truth, &args.pose_listen, &args.map) {
        (Some(_), _, _) => "simulator truth",
        (None, Some(_), _) => "tracker datagrams",
        (None, None, Some(_)) => "relocalization",
        (None, None, None) => "none",
    };
    let mut receivers = Vec::new();
    if args.video {
        for d in &cfg.drones {
            let addr = SocketAddr::new(cfg.station.bind, d.video_port);
            receivers.push((
                d.id.clone(),
                Arc::new(video::receiver::Receiver::start(addr).await?),
            ));
        }
        for a in &cfg.anafis {
            let rx = video::receiver::Receiver::start_rtsp(&a.video_url(), cfg.station.bind)?;
            receivers.push((a.id.clone(), Arc::new(rx)));
        }
    }
    let camera = args
        .camera
        .as_deref()
        .map(camera::Camera::load)
        .transpose()?;
    let mut live_stats = Vec::new();
    if let Some(map) = &args.map {
        let live = live::LiveReloc::load(map, camera.clone(), args.estimator)?;
        for (id, rx) in &receivers {
            if let Some(tx) = feed.sender(id) {
                live_stats.push((id.clone(), live.spawn(rx.watch(), tx)));
            }
        }
        println!(
            "relocalizing {} drones against {}",
            live_stats.len(),
            map.display()
        );
    }
    let _dashboard = args
        .dashboard
        .start(
            flight.clone(),
            source,
            args.speed_m_s,
            receivers.clone(),
            live_stats.clone(),
            truth_view,
        )
        .await;
    let specs = cfg
        .names()
        .into_iter()
        .map(|(id, name)| ros::RosDrone {
            video: receivers
                .iter()
                .find(|(r, _)| *r == id)
                .map(|(_, rx)| rx.watch()),
            id,
            name,
            camera: camera.clone().unwrap_or_else(camera::Camera::tello),
        })
        .collect();
    let ros = args.ros.start(flight.clone(), specs)?;
    let connected = flight.connect(&flight.ids()).await;
    swarm::command::report(&connected, &mut |l| println!("{l}"));
    if args.video {
        for (id, rx) in &receivers {
            let r = match flight.drone(id) {
                Some(d) => d.start_video().await.map_err(|e| e.to_string()),
                None => Err("no such drone".into()),
            };
            match r {
                Ok(drone::VideoSource::Rtsp { url }) => println!("{id}: video on {url}"),
                Ok(_) => println!("{id}: video on {}", rx.addr),
                Err(e) => println!("{id}: streamon FAILED: {e}"),
            }
        }
    }
    let mut runner = swarm::Mission::new(flight.clone(), args.speed_m_s);
    let mut say = |line: String| println!("{line}");
    let result = match &args.mission {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let mut r = Ok(());
            for (n, line) in text.lines().enumerate() {
                if let Err(e) = runner.line(line, &mut say).await {
                    r = Err(anyhow::Error::from(e).context(format!(
                        "{}:{}: {}",
                        path.display(),
                        n + 1,
                        line.trim()
                    )));
                    break;
                }
            }
            r
        }
        None => {
            let mut lines = tokio::io::BufReader::new(tokio::io::stdin()).lines();
            eprintln!("airswarm run: type commands (takeoff all, goto d1 0.5 0 1, letter all NTU, start all, land all, status)");
            while let Some(line) = lines.next_line().await? {
                if line.trim() == "quit" {
                    break;
                }
                if let Err(e) = runner.line(&line, &mut say).await {
                    eprintln!("error: {e}");
                }
            }
            Ok(())
        }
    };
    // Never leave drones hovering when the commands run out or one fails.
    if !runner.airborne().is_empty() {
        let ids = runner.airborne().to_vec();
        eprintln!("landing {}", ids.join(", "));
        swarm::command::report(&flight.land(&ids).await, &mut say);
    }
    for e in flight.events() {
        println!("event {:.2} s {}: {}", e.t_s, e.drones.join(","), e.what);
    }
    finish_ros(ros)?;
    for (id, rx) in &receivers {
        let v = rx.stats();
        println!(
            "{id}: video {} pictures decoded, {} lost, {:.1} fps now, decoding {:.1} ms on average",
            v.frames,
            v.frames_lost(),
            v.fps,
            v.decode_ms_mean
        );
    }
    for (id, st) in &live_stats {
        use std::sync::atomic::Ordering::Relaxed;
        let (n, ok) = (st.frames.load(Relaxed), st.localized.load(Relaxed));
        let mean = st.inliers.load(Relaxed) as f64 / ok.max(1) as f64;
        println!(
            "{id}: relocalized {ok} of {n} frames ({:.1} %), {mean:.0} inliers on average",
            100.0 * ok as f64 / n.max(1) as f64
        );
    }
    result
}
