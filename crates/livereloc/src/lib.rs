//! Live relocalization: every drone's video turned into its pose against the one shared map,
//! in the station's own process ([`live`]) or, when one computer is not enough, on worker
//! hosts over ROS 2 ([`worker`] on each host, [`dispatch`] in the station, speaking
//! [`wire`]'s topics): the station relays each drone's H.264 undecoded, gives drones to live
//! workers by capacity ([`assign`]), and moves a lost worker's drones within a second (DDS's
//! participant lease tells it the worker is gone).
//!
//! It knows the map, the video and ROS 2's messages, and the pose it hands on (a
//! [`control::PoseSample`] per drone); it knows nothing of the drones' links, the controller
//! or the simulator.
#![warn(missing_docs)]

pub mod assign;
pub mod dispatch;
pub mod live;
pub mod wire;
pub mod worker;

pub use live::{Fix, LiveError, LiveReloc};

/// How a worker or the station's dispatcher joins ROS 2.
#[derive(Debug, Clone)]
pub struct DdsSetup {
    /// The DDS domain, its interfaces and security.
    pub domain: ros::Domain,
    /// The participant lease this process announces: a peer that hears nothing from it for
    /// this long takes it as gone (DDS's participant liveliness).
    pub lease: std::time::Duration,
}

impl Default for DdsSetup {
    fn default() -> Self {
        DdsSetup {
            domain: ros::Domain::default(),
            lease: std::time::Duration::from_millis(400),
        }
    }
}

/// Why a worker or dispatcher stopped or could not start.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The map could not be read, received or set up.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The station's map did not arrive whole.
    #[error("the map from the station: {0}")]
    MapMessage(String),
    /// A map file that does not parse.
    #[error("the map: {0}")]
    MapFile(#[from] map::file::MapFileError),
    /// Reading a file.
    #[error("reading {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// DDS or ros2-client failed.
    #[error("ROS 2: {0}")]
    Dds(String),
    /// Joining the domain or making a topic failed (an interface this host lacks, say).
    #[error(transparent)]
    Ros(#[from] ros::RosError),
    /// A video decoder could not start.
    #[error(transparent)]
    Video(#[from] video::VideoError),
    /// A drone's name cannot be a ROS 2 namespace.
    #[error("drone name {0:?} is not a valid ROS 2 namespace")]
    Name(String),
}

pub(crate) fn dds(e: impl std::fmt::Debug) -> WorkerError {
    WorkerError::Dds(format!("{e:?}"))
}

/// Joins the domain as `node_name`, with this process's participant lease set first.
pub(crate) fn join(setup: &DdsSetup, node_name: &str) -> Result<ros2_client::Node, WorkerError> {
    ros2_client::rustdds::set_participant_lease(Some(setup.lease));
    Ok(ros::join(&setup.domain, Some(16000), node_name)?)
}

/// A topic of message type `M` named `name` (absolute).
pub(crate) fn topic<M: ros::msg::RosMessage>(
    node: &mut ros2_client::Node,
    name: &str,
    qos: &ros2_client::ros2::QosPolicies,
) -> Result<ros2_client::rustdds::Topic, WorkerError> {
    Ok(ros::topic::<M>(node, name, qos)?)
}

/// The median of `v` (0 for none).
pub(crate) fn median(v: &[f64]) -> f64 {
    geometry::stats::median(&mut v.to_vec()).unwrap_or(0.0)
}
