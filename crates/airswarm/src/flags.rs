//! The flags several commands share (as ripgrep's `flags`): recordings, DDS and ROS 2, the
//! dashboard, video links and small parsers. Each command's own flags are in its file.

use anyhow::Result;
use clap::Args;
use dataset::FrameSpec;
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Args, Debug, Clone, Default)]
pub struct BagArgs {
    /// A ROS 2 bag (rosbag2 folder, .mcap or .db3): realsense-ros's topics, else its one stereo
    /// or RGB-D pair, else --left/--right or --rgb/--depth.
    #[arg(long, value_name = "PATH")]
    pub bag: Option<PathBuf>,
    /// The left picture topic (stereo; a bag's or, with --ros, live).
    #[arg(long, value_name = "TOPIC")]
    pub left: Option<String>,
    /// The right picture topic (stereo).
    #[arg(long, value_name = "TOPIC")]
    pub right: Option<String>,
    /// The colour topic (RGB-D).
    #[arg(long, value_name = "TOPIC")]
    pub rgb: Option<String>,
    /// The depth topic, aligned to the colour (RGB-D).
    #[arg(long, value_name = "TOPIC")]
    pub depth: Option<String>,
    /// The sensor_msgs/Imu topic (for gravity).
    #[arg(long, value_name = "TOPIC")]
    pub imu: Option<String>,
    /// The frame whose trajectory is written (default: the IMU's when /tf_static links it to
    /// the camera, else the camera's).
    #[arg(long, value_name = "FRAME")]
    pub body_frame: Option<String>,
}

impl BagArgs {
    /// The topics these flags choose.
    pub fn choice(&self) -> ::bag::TopicChoice {
        ::bag::TopicChoice {
            left: self.left.clone(),
            right: self.right.clone(),
            rgb: self.rgb.clone(),
            depth: self.depth.clone(),
            imu: self.imu.clone(),
            body_frame: self.body_frame.clone(),
        }
    }
}

/// Where a recording comes from (shared by `slam`, `map build`, `reloc eval` and `bench input`).
#[derive(Args, Debug, Clone)]
pub struct SequenceArgs {
    /// A EuRoC MAV folder (the one holding `mav0`; also what `airswarm video stereo` writes).
    #[arg(long, conflicts_with_all = ["tum", "bag", "tello"])]
    pub euroc: Option<PathBuf>,
    /// A TUM RGB-D folder (rgb.txt, depth.txt, groundtruth.txt).
    #[arg(long, conflicts_with_all = ["bag", "tello"])]
    pub tum: Option<PathBuf>,
    /// A Tello flight folder (images/, state.csv, calib.txt) or a recording as `run --video
    /// --record` writes it (MCAP or rosbag2): the drone's own camera, monocular.
    #[arg(long, conflicts_with = "bag")]
    pub tello: Option<PathBuf>,
    #[command(flatten)]
    pub bag: BagArgs,
    /// The camera's calibration (ROS camera_info YAML): needed with --tum; replaces a Tello
    /// folder's calib.txt.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Ground truth of the body (a bag's: of --body-frame), TUM text or EuRoC `.csv`; default:
    /// the folder's own. Only ever used to score.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Frames to use: `all`, `0-47`, `0-94:2`, or a comma-separated list of those.
    #[arg(long, default_value = "all")]
    pub frames: FrameSpec,
}

impl SequenceArgs {
    /// The sequence these flags name.
    pub fn options(&self) -> mapping::sequence::RecordedSequence {
        mapping::sequence::RecordedSequence {
            euroc: self.euroc.clone(),
            tum: self.tum.clone(),
            tello: self.tello.clone(),
            bag: self.bag.bag.clone(),
            topics: self.bag.choice(),
            camera: self.camera.clone(),
            gt: self.gt.clone(),
            frames: self.frames.clone(),
        }
    }
}

/// Which DDS domain and interfaces (shared by `run`, `demo` and `slam` for `--ros`, by their
/// `--workers ros`, and by `worker`).
#[derive(Args, Debug, Clone)]
pub struct DdsArgs {
    /// The DDS domain (`ROS_DOMAIN_ID`), for --ros and --workers ros.
    #[arg(long, default_value_t = 0)]
    pub ros_domain: u16,
    /// Network interface DDS may use (repeat for several; `lo` allowed); default: every
    /// non-loopback interface.
    #[arg(long = "ros-interface")]
    pub ros_interfaces: Vec<String>,
    /// Secure DDS with this SROS2 keystore (`ros keystore create`, or `ros2 security
    /// create_keystore`): only participants with its certificates see or fly the swarm.
    /// Without it, `ROS_SECURITY_ENABLE`, `ROS_SECURITY_KEYSTORE` and `ROS_SECURITY_STRATEGY`
    /// are honoured as rcl honours them.
    #[arg(long, value_name = "DIR")]
    pub ros_keystore: Option<PathBuf>,
    /// The keystore's enclave to use (default: /airswarm/station for run and demo,
    /// /airswarm/worker for worker, /airswarm/mapper for slam); `ROS_SECURITY_ENCLAVE_OVERRIDE`
    /// wins, as in rcl.
    #[arg(long, value_name = "NAME")]
    pub ros_enclave: Option<String>,
}

impl DdsArgs {
    /// The domain these flags and rcl's variables ask for, its enclave checked; an enclave
    /// that cannot be used is an error, never an open domain (rcl's permissive strategy, which
    /// runs open, says so here).
    pub fn domain(&self, default_enclave: &str) -> Result<ros::Domain> {
        let args = ros::security::SecurityArgs {
            keystore: self.ros_keystore.clone(),
            enclave: self.ros_enclave.clone(),
        };
        let env = ros::security::SecurityEnv::from_process();
        let enclave = match ros::security::resolve(&args, &env, default_enclave)? {
            ros::security::Secured::Open => None,
            ros::security::Secured::Enclave(e) => Some(e),
            ros::security::Secured::PermissiveOpen(why) => {
                eprintln!("warning: ROS_SECURITY_ENABLE=true but the domain is OPEN (ROS_SECURITY_STRATEGY is not Enforce): {why}");
                None
            }
        };
        Ok(ros::Domain {
            id: self.ros_domain,
            interfaces: (!self.ros_interfaces.is_empty()).then(|| self.ros_interfaces.clone()),
            enclave,
        })
    }
}

/// Where relocalization runs (`run` and `demo --vision`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Workers {
    /// In this process.
    Local,
    /// On `airswarm worker` processes over ROS 2 (docs/workers.md).
    Ros,
}

/// The participant lease of a station or worker relocalizing over ROS 2.
#[derive(Args, Debug, Clone)]
pub struct LeaseArgs {
    /// The participant lease: a peer silent this long is taken as gone, and its drones move.
    #[arg(long, default_value_t = 400)]
    pub lease_ms: u64,
}

impl LeaseArgs {
    /// The workers' DDS setup on `domain`.
    pub fn setup(&self, domain: &ros::Domain) -> livereloc::DdsSetup {
        livereloc::DdsSetup {
            domain: domain.clone(),
            lease: std::time::Duration::from_millis(self.lease_ms),
        }
    }
}

/// `--workers` with its lease (`run` and `demo`; the domain and interfaces are `--ros-domain`
/// and `--ros-interface`).
#[derive(Args, Debug, Clone)]
pub struct WorkersArgs {
    /// Where each drone's video is relocalized: here, or on `airswarm worker` hosts over ROS 2
    /// on `--ros-domain` (the station then relays the H.264 undecoded).
    #[arg(long, value_enum, default_value = "local")]
    pub workers: Workers,
    #[command(flatten)]
    pub lease: LeaseArgs,
}

impl WorkersArgs {
    /// The workers' domain, when relocalizing on them.
    pub fn remote(&self, domain: &ros::Domain) -> Option<livereloc::DdsSetup> {
        (self.workers == Workers::Ros).then(|| self.lease.setup(domain))
    }
}

/// ROS 2 and recording options (shared by `run` and `demo`).
#[derive(Args, Debug, Clone)]
pub struct RosArgs {
    /// Expose every drone on ROS 2 under `/<name>/` (topics, services: docs/ros.md).
    #[arg(long)]
    pub ros: bool,
    #[command(flatten)]
    pub dds: DdsArgs,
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
    /// The station's domain, for `--ros` and `workers`: secured only when DDS is used, so a
    /// flight without DDS does not read a keystore.
    pub fn domain(&self, workers: &WorkersArgs) -> Result<ros::Domain> {
        if self.ros || workers.workers == Workers::Ros {
            self.dds.domain(ros::security::STATION_ENCLAVE)
        } else {
            Ok(ros::Domain::default())
        }
    }

    /// The station's ROS setup these flags ask for, on `domain`.
    pub fn setup(&self, domain: &ros::Domain) -> station::ros::RosSetup {
        station::ros::RosSetup {
            dds: self.ros,
            domain: domain.clone(),
            services: self.ros_services,
            fragment_bytes: self.ros_fragment_bytes,
            record: self.record.clone(),
        }
    }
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
    /// The station's dashboard setup (`None` with --no-dashboard).
    pub fn setup(&self) -> Option<station::dashboard::DashboardSetup> {
        (!self.no_dashboard).then(|| station::dashboard::DashboardSetup {
            listen: self.listen,
            token: self.token.clone(),
            allow_hosts: self.allow_hosts.clone(),
        })
    }
}

/// A simulated video link, by name.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq)]
pub enum LinkKind {
    /// No latency, loss or blur.
    Ideal,
    /// The paper's 99-218 ms (mean 174 ms), one datagram in 500 lost (damaging pictures until
    /// the next IDR), motion blur over a 12 ms exposure.
    Tello,
}

impl LinkKind {
    /// The link, seeded.
    pub fn link(self, seed: u64) -> sim::camera::VideoLink {
        let mut link = match self {
            LinkKind::Ideal => sim::camera::VideoLink::IDEAL,
            LinkKind::Tello => sim::camera::VideoLink::tello(),
        };
        link.seed = seed;
        link
    }
}

/// Four values `x,y,z,yaw` (a gain per axis).
pub fn parse_axes(s: &str) -> Result<[f64; 4]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|v| v.trim().parse())
        .collect::<Result<_, _>>()?;
    v.try_into()
        .map_err(|v: Vec<f64>| anyhow::anyhow!("four values x,y,z,yaw, not {}", v.len()))
}

/// Writes `value` as JSON to `path`, when one is given (the `--json FILE` of the tables).
pub fn write_json(path: Option<&std::path::Path>, value: &impl serde::Serialize) -> Result<()> {
    if let Some(path) = path {
        let text = serde_json::to_string_pretty(value)?;
        std::fs::write(path, text)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    }
    Ok(())
}
