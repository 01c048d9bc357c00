//! AirSwarm on the ROS 2 wire protocol, with no ROS installation: a native participant
//! (ros2-client on RustDDS) whose topics and services follow ROS 2's conventions on the wire
//! (`rt/<ns>/<name>`, `rq/<ns>/<name>Request`, type names like
//! `geometry_msgs::msg::dds_::Twist_`, CDR payloads), so any ROS 2 node or DDS peer on the same
//! domain sees each drone under `/<name>/`; and the same messages recorded to MCAP.
//!
//! It owns the ROS side of a flight: which topics exist, their types, QoS and rates, services,
//! and the recording. It knows the flight (drones, their state, links and poses), the camera's
//! calibration and decoded video frames; it knows nothing of the simulator, of H.264 or of
//! Tello datagrams.

#![warn(missing_docs)]

pub mod listen;
pub mod msg;
pub mod record;
pub mod schema;
/// The station's camera_info, for a recording written as `run --record` writes one.
pub use topics::camera_info;
pub mod security;
mod services;
mod topics;

use control::{BodyVelocity, Vec3};
use flight::Flight;
use record::Recorder;
use ros2_client::{ros2, ros2::policy, Context, NodeName, NodeOptions};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::watch;

/// Why the ROS 2 interface could not start.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// DDS or ros2-client failed to create the participant, node, a topic, service or thread.
    #[error("ROS 2 participant: {0}")]
    Create(String),
    /// A drone's name cannot be a ROS 2 namespace.
    #[error("drone name {0:?} is not a valid ROS 2 namespace (letters, digits and underscores, not starting with a digit)")]
    Name(String),
    /// A requested network interface is missing: its name, and the interfaces there are.
    #[error("network interface {0:?} does not exist here (interfaces: {1})")]
    Interface(String, String),
    /// The recording failed.
    #[error(transparent)]
    Record(#[from] record::RecordError),
    /// DDS Security refused the enclave.
    #[error("DDS Security: {0}")]
    Security(String),
}

/// How services are carried over DDS: ROS 2's RMW implementations disagree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceMapping {
    /// rmw_cyclonedds_cpp: a request header (client id, sequence number) inside the payload.
    Cyclone,
    /// rmw_fastrtps_cpp (ROS 2's default RMW): DDS-RPC's enhanced mapping, the request's
    /// identity in the sample's inline QoS.
    FastDds,
}

impl std::str::FromStr for ServiceMapping {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cyclonedds" | "cyclone" => Ok(ServiceMapping::Cyclone),
            "fastdds" | "fastrtps" => Ok(ServiceMapping::FastDds),
            other => Err(format!(
                "unknown service mapping {other:?}: cyclonedds or fastdds"
            )),
        }
    }
}

/// How the ROS 2 interface runs.
#[derive(Clone)]
pub struct RosOptions {
    /// The DDS domain, its interfaces and security.
    pub domain: Domain,
    /// Join ROS 2 over DDS; without it only the recording is written.
    pub dds: bool,
    /// How services are carried, to match the peers' RMW.
    pub services: ServiceMapping,
    /// Payload bytes per RTPS fragment: a 960x720 rgb8 image is 2 MB, and every fragment is a
    /// datagram; larger fragments cost far less CPU but are split by IP on a 1500-byte MTU.
    pub fragment_bytes: usize,
    /// A `cmd_vel` older than this stops the drone (as ROS drivers do).
    pub cmd_vel_timeout: Duration,
    /// Battery and link status period.
    pub status_period: Duration,
    /// Where every published and received message is also recorded, if anywhere.
    pub record: Option<Arc<Recorder>>,
}

impl Default for RosOptions {
    fn default() -> Self {
        RosOptions {
            domain: Domain::default(),
            dds: true,
            services: ServiceMapping::Cyclone,
            fragment_bytes: 16000,
            cmd_vel_timeout: Duration::from_millis(500),
            status_period: Duration::from_secs(1),
            record: None,
        }
    }
}

/// One drone as ROS sees it.
pub struct RosDrone {
    /// The flight's id.
    pub id: String,
    /// Its ROS namespace.
    pub name: String,
    /// Decoded video, published as `image_raw` with `camera_info` from `camera`.
    pub video: Option<watch::Receiver<Option<video::receiver::Frame>>>,
    /// Its camera's calibration, published as `camera_info`.
    pub camera: camera::Camera,
}

/// Messages and requests handled, per topic or service (`/tello1/cmd_vel`, ...).
#[derive(Debug, Default, Clone)]
pub struct RosCounts {
    /// Messages published (and service replies sent), by topic or service.
    pub published: HashMap<String, u64>,
    /// Messages and requests received, by topic or service.
    pub received: HashMap<String, u64>,
    /// Publications and service replies DDS refused (a full reliable queue).
    pub publish_errors: u64,
}

/// A running ROS 2 interface; dropping it stops it.
pub struct RosInterface {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    counts: Arc<Mutex<RosCounts>>,
}

impl Drop for RosInterface {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Whether `n` can be a ROS 2 namespace (letters, digits and underscores, not starting with a
/// digit).
pub fn valid_namespace(n: &str) -> bool {
    let mut c = n.chars();
    c.next()
        .is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && n.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

/// A ROS Twist (body FLU, m/s, rad/s) as the flight's velocity command.
pub fn velocity_of(t: &msg::Twist) -> BodyVelocity {
    BodyVelocity {
        body_m_s: Vec3::new(t.linear.x, t.linear.y, t.linear.z),
        yaw_rate_deg_s: t.angular.z.to_degrees(),
    }
}

pub(crate) fn create(e: impl std::fmt::Debug) -> RosError {
    RosError::Create(format!("{e:?}"))
}

/// Where a participant joins: the DDS domain, the network interfaces, and the SROS2 enclave
/// that secures it (none: an open domain).
#[derive(Debug, Clone, Default)]
pub struct Domain {
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub id: u16,
    /// Network interfaces DDS uses (names, `lo` allowed); `None`: every non-loopback one.
    pub interfaces: Option<Vec<String>>,
    /// DDS Security with this enclave's identity and permissions (`security::resolve`).
    pub enclave: Option<security::Enclave>,
}

impl Domain {
    /// `domain 3 over lo, secured as /airswarm/station`, for the start-up line.
    pub fn describe(&self) -> String {
        let mut s = format!("domain {}", self.id);
        if let Some(i) = &self.interfaces {
            s += &format!(" over {}", i.join(", "));
        }
        match &self.enclave {
            Some(e) => s += &format!(", secured as {} (SROS2)", e.name),
            None => s += ", open (no DDS Security)",
        }
        s
    }
}

/// Joins `domain` as node `/name` (an interface this host lacks is refused; with an enclave,
/// DDS Security's builtin plugins authenticate, check permissions and encrypt as its
/// governance says). With `fragment_bytes`, the process's writers created afterwards fragment
/// samples above that size (RustDDS's settings are process-wide).
pub fn join(
    domain: &Domain,
    fragment_bytes: Option<usize>,
    name: &str,
) -> Result<ros2_client::Node, RosError> {
    if let Some(names) = &domain.interfaces {
        check_interfaces(names)?;
    }
    ros2_client::rustdds::set_only_interfaces(domain.interfaces.clone());
    if let Some(bytes) = fragment_bytes {
        ros2_client::rustdds::set_fragment_size(bytes);
    }
    let mut builder = ros2_client::rustdds::DomainParticipantBuilder::new(domain.id);
    if let Some(e) = &domain.enclave {
        // sros2 writes unencrypted keys: no password.
        builder = builder.builtin_security(
            ros2_client::rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
                &e.dir,
                String::new(),
            ),
        );
    }
    let participant = builder.build().map_err(|e| match &domain.enclave {
        Some(enclave) => RosError::Security(format!("enclave {}: {e:?}", enclave.name)),
        None => create(e),
    })?;
    let context = Context::from_domain_participant(participant).map_err(create)?;
    context
        .new_node(
            NodeName::new("/", name).map_err(create)?,
            NodeOptions::new(),
        )
        .map_err(create)
}

/// A topic of message type `M` under its absolute name (`/tello1/video/h264`).
pub fn topic<M: msg::RosMessage>(
    node: &mut ros2_client::Node,
    name: &str,
    qos: &ros2::QosPolicies,
) -> Result<ros2_client::rustdds::Topic, RosError> {
    let n = ros2_client::Name::parse(name)
        .map_err(|e| RosError::Create(format!("topic {name}: {e:?}")))?;
    node.create_topic(
        &n,
        ros2_client::MessageTypeName::new(M::PACKAGE, M::NAME),
        qos,
    )
    .map_err(create)
}

/// Reliable, keep last `depth`, transient-local: what a late subscriber still receives
/// (tf2's `/tf_static`, a latched map).
pub fn latched(depth: i32) -> ros2::QosPolicies {
    ros2::QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth })
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2::Duration::from_millis(100),
        })
        .durability(policy::Durability::TransientLocal)
        .build()
}

/// ROS 2's default QoS: reliable, keep last `depth`, volatile.
pub fn reliable(depth: i32) -> ros2::QosPolicies {
    ros2::QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth })
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2::Duration::from_millis(100),
        })
        .durability(policy::Durability::Volatile)
        .build()
}

/// rclcpp's `SensorDataQoS`: best effort, keep last 5, volatile.
pub(crate) fn sensor_data() -> ros2::QosPolicies {
    ros2::QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 5 })
        .reliability(policy::Reliability::BestEffort)
        .durability(policy::Durability::Volatile)
        .build()
}

/// Refuses network interface names this host does not have (saying which it has).
pub fn check_interfaces(names: &[String]) -> Result<(), RosError> {
    let dir = std::fs::read_dir("/sys/class/net");
    let Ok(dir) = dir else { return Ok(()) }; // not Linux: let DDS decide
    let here: Vec<String> = dir
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    for n in names {
        if !here.contains(n) {
            return Err(RosError::Interface(n.clone(), here.join(", ")));
        }
    }
    Ok(())
}

impl RosInterface {
    /// Starts the participant (and/or the recording) for `drones`. Flight commands run on
    /// `runtime` (the flight's tokio runtime); DDS runs on a thread of its own.
    pub fn start(
        flight: Arc<Flight>,
        drones: Vec<RosDrone>,
        options: RosOptions,
        runtime: tokio::runtime::Handle,
    ) -> Result<RosInterface, RosError> {
        for d in &drones {
            if !valid_namespace(&d.name) {
                return Err(RosError::Name(d.name.clone()));
            }
        }
        let mut node = None;
        if options.dds {
            let fragment = Some(options.fragment_bytes);
            node = Some(join(&options.domain, fragment, "airswarm")?);
        }
        let counts = Arc::new(Mutex::new(RosCounts::default()));
        let mut outlets = topics::Outlets::new(
            node.as_mut(),
            &drones,
            options.record.clone(),
            counts.clone(),
        )?;
        let inbound = topics::Inbound::new(node.as_mut(), &drones, options.record.clone())?;
        let servers = match node.as_mut() {
            Some(n) => services::Servers::new(n, &drones, options.services)?,
            None => services::Servers::default(),
        };
        let spinner = match node.as_mut() {
            Some(n) => Some(n.spinner().map_err(create)?),
            None => None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let counts_out = counts.clone();
        let thread = std::thread::Builder::new()
            .name("ros2".into())
            .spawn(move || {
                // The node must live as long as its entities.
                let _node = node;
                smol::block_on(async {
                    let _spin = spinner.map(|s| {
                        smol::spawn(async move {
                            let _ = s.spin().await;
                        })
                    });
                    let images = outlets.take_images();
                    let work = futures::future::join4(
                        inbound.run(
                            flight.clone(),
                            options.cmd_vel_timeout,
                            flag.clone(),
                            counts_out.clone(),
                        ),
                        servers.run(
                            flight.clone(),
                            runtime,
                            outlets.responses(),
                            counts_out.clone(),
                        ),
                        topics::publish_images(images, flag.clone()),
                        outlets.run(flight, options.status_period, flag.clone()),
                    );
                    let stopped = async {
                        while !flag.load(Ordering::Relaxed) {
                            smol::Timer::after(Duration::from_millis(50)).await;
                        }
                    };
                    futures::pin_mut!(work);
                    futures::pin_mut!(stopped);
                    futures::future::select(work, stopped).await;
                });
            })
            .map_err(create)?;
        Ok(RosInterface {
            stop,
            thread: Some(thread),
            counts,
        })
    }

    /// What was handled so far.
    pub fn counts(&self) -> RosCounts {
        self.counts.lock().map(|c| c.clone()).unwrap_or_default()
    }
}

/// Counts a publication or service reply DDS refused.
pub(crate) fn count_refused(counts: &Mutex<RosCounts>) {
    if let Ok(mut c) = counts.lock() {
        c.publish_errors += 1;
    }
}

pub(crate) fn count(counts: &Mutex<RosCounts>, received: bool, topic: &str) {
    if let Ok(mut c) = counts.lock() {
        let m = if received {
            &mut c.received
        } else {
            &mut c.published
        };
        *m.entry(topic.to_string()).or_default() += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_twists() {
        assert!(
            valid_namespace("tello1")
                && valid_namespace("_a")
                && !valid_namespace("1tello")
                && !valid_namespace("te-llo")
                && !valid_namespace("")
        );
        let v = velocity_of(&msg::Twist {
            linear: msg::Vector3 {
                x: 0.3,
                y: -0.1,
                z: 0.2,
            },
            angular: msg::Vector3 {
                x: 0.0,
                y: 0.0,
                z: 1.0,
            },
        });
        assert_eq!((v.body_m_s.x, v.body_m_s.y, v.body_m_s.z), (0.3, -0.1, 0.2));
        assert!((v.yaw_rate_deg_s - 57.29577951308232).abs() < 1e-9);
        let t = msg::Time::from_unix_s(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert_eq!(
            "cyclonedds".parse::<ServiceMapping>(),
            Ok(ServiceMapping::Cyclone)
        );
        assert!("zenoh".parse::<ServiceMapping>().is_err());
    }

    #[test]
    fn a_missing_interface_is_named() {
        if std::path::Path::new("/sys/class/net").exists() {
            let e = check_interfaces(&["no-such-if0".into()])
                .unwrap_err()
                .to_string();
            assert!(e.contains("no-such-if0") && e.contains("lo"), "{e}");
            assert!(check_interfaces(&["lo".into()]).is_ok());
        }
    }
}
