//! AirSwarm on the ROS 2 wire protocol, with no ROS installation: a native participant
//! (ros2-client on RustDDS) whose topics follow ROS 2's conventions on the wire (`rt/<ns>/<name>`,
//! type names like `geometry_msgs::msg::dds_::Twist_`, CDR payloads), so any ROS 2 node or DDS
//! peer on the same domain sees each drone under `/<name>/`.
//!
//! Per drone: `battery` (sensor_msgs/BatteryState) and `pose` (geometry_msgs/PoseStamped, world
//! frame, from the flight's pose source) published; `cmd_vel` (geometry_msgs/Twist, body frame
//! FLU, m/s and rad/s) subscribed and flown as stick commands, stopped when it goes quiet.
//!
//! It knows the flight (drones, their state and poses) and ROS 2 message layouts; it knows
//! nothing of the simulator, video decoding or Tello datagrams.

pub mod msg;

use control::{Vec3, VelocityCommand};
use flight::Flight;
use futures::StreamExt;
use ros2_client::{ros2, ros2::policy, Context, MessageTypeName, Name, NodeName, NodeOptions};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum RosError {
    #[error("ROS 2 participant: {0}")]
    Create(String),
    #[error("drone name {0:?} is not a valid ROS 2 namespace (letters, digits and underscores, not starting with a digit)")]
    Name(String),
}

#[derive(Debug, Clone)]
pub struct RosOptions {
    pub domain_id: u16,
    /// Pose publication rate.
    pub rate_hz: f64,
    /// A `cmd_vel` older than this stops the drone (as ROS drivers do).
    pub cmd_vel_timeout: Duration,
}

impl Default for RosOptions {
    fn default() -> Self {
        RosOptions { domain_id: 0, rate_hz: 20.0, cmd_vel_timeout: Duration::from_millis(500) }
    }
}

/// A running ROS 2 interface; dropping it stops it.
pub struct RosInterface {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// `cmd_vel` messages received per drone id.
    pub received: Arc<Mutex<HashMap<String, u64>>>,
}

impl Drop for RosInterface {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn valid_name(n: &str) -> bool {
    let mut c = n.chars();
    c.next().is_some_and(|f| f.is_ascii_alphabetic() || f == '_') && n.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

/// A ROS Twist (body FLU, m/s, rad/s) as the flight's velocity command.
pub fn velocity_of(t: &msg::Twist) -> VelocityCommand {
    VelocityCommand { body_m_s: Vec3::new(t.linear.x, t.linear.y, t.linear.z), yaw_rate_deg_s: t.angular.z.to_degrees() }
}

fn create(e: impl std::fmt::Debug) -> RosError {
    RosError::Create(format!("{e:?}"))
}

impl RosInterface {
    /// Starts the participant for `drones` (`(flight id, ROS name)`).
    pub fn start(flight: Arc<Flight>, drones: Vec<(String, String)>, options: RosOptions) -> Result<RosInterface, RosError> {
        for (_, name) in &drones {
            if !valid_name(name) {
                return Err(RosError::Name(name.clone()));
            }
        }
        let participant = ros2_client::rustdds::DomainParticipant::new(options.domain_id).map_err(create)?;
        let context = Context::from_domain_participant(participant).map_err(create)?;
        let mut node = context.new_node(NodeName::new("/", "airswarm").map_err(create)?, NodeOptions::new()).map_err(create)?;
        let qos = ros2::QosPolicyBuilder::new()
            .history(policy::History::KeepLast { depth: 10 })
            .reliability(policy::Reliability::Reliable { max_blocking_time: ros2::Duration::from_millis(100) })
            .durability(policy::Durability::Volatile)
            .build();
        let mut publishers = Vec::new();
        let mut subscriptions = Vec::new();
        for (id, name) in &drones {
            let ns = format!("/{name}");
            let topic = |node: &mut ros2_client::Node, t: &str, pkg: &str, ty: &str| {
                node.create_topic(&Name::new(&ns, t).map_err(create)?, MessageTypeName::new(pkg, ty), &qos).map_err(create)
            };
            let battery = topic(&mut node, "battery", "sensor_msgs", "BatteryState")?;
            let pose = topic(&mut node, "pose", "geometry_msgs", "PoseStamped")?;
            let cmd_vel = topic(&mut node, "cmd_vel", "geometry_msgs", "Twist")?;
            publishers.push((
                id.clone(),
                node.create_publisher::<msg::BatteryState>(&battery, None).map_err(create)?,
                node.create_publisher::<msg::PoseStamped>(&pose, None).map_err(create)?,
            ));
            subscriptions.push((id.clone(), node.create_subscription::<msg::Twist>(&cmd_vel, None).map_err(create)?));
        }
        let spinner = node.spinner().map_err(create)?;
        let stop = Arc::new(AtomicBool::new(false));
        let received: Arc<Mutex<HashMap<String, u64>>> = Arc::new(Mutex::new(HashMap::new()));
        let (flag, counts) = (stop.clone(), received.clone());
        let thread = std::thread::Builder::new()
            .name("ros2".into())
            .spawn(move || {
                // The node must live as long as its entities.
                let _node = node;
                let last_cmd: Arc<Mutex<HashMap<String, Instant>>> = Arc::new(Mutex::new(HashMap::new()));
                smol::block_on(async {
                    let spin = smol::spawn(async move {
                        let _ = spinner.spin().await;
                    });
                    let listeners = subscriptions.into_iter().map(|(id, sub)| {
                        let (flight, last_cmd, counts) = (flight.clone(), last_cmd.clone(), counts.clone());
                        async move {
                            let stream = sub.async_stream();
                            futures::pin_mut!(stream);
                            while let Some(r) = stream.next().await {
                                let Ok((twist, _)) = r else { continue };
                                if flight.velocity(&id, &velocity_of(&twist)).is_ok() {
                                    if let Ok(mut m) = last_cmd.lock() {
                                        m.insert(id.clone(), Instant::now());
                                    }
                                }
                                if let Ok(mut c) = counts.lock() {
                                    *c.entry(id.clone()).or_default() += 1;
                                }
                            }
                        }
                    });
                    let listen = futures::future::join_all(listeners);
                    let publish = async {
                        let period = Duration::from_secs_f64(1.0 / options.rate_hz.max(1.0));
                        let mut tick: u64 = 0;
                        while !flag.load(Ordering::Relaxed) {
                            publish_once(&flight, &publishers, tick.is_multiple_of((options.rate_hz.max(1.0) as u64).max(1)));
                            tick += 1;
                            // cmd_vel gone quiet: stop the drone once.
                            let stale: Vec<String> = match last_cmd.lock() {
                                Ok(mut m) => {
                                    let old: Vec<String> = m.iter().filter(|(_, t)| t.elapsed() > options.cmd_vel_timeout).map(|(k, _)| k.clone()).collect();
                                    for k in &old {
                                        m.remove(k);
                                    }
                                    old
                                }
                                Err(_) => Vec::new(),
                            };
                            for id in stale {
                                let _ = flight.velocity(&id, &VelocityCommand::HOVER);
                            }
                            smol::Timer::after(period).await;
                        }
                    };
                    futures::pin_mut!(listen);
                    futures::pin_mut!(publish);
                    futures::future::select(listen, publish).await;
                    drop(spin);
                });
            })
            .map_err(create)?;
        Ok(RosInterface { stop, thread: Some(thread), received })
    }
}

type Publishers = Vec<(String, ros2_client::Publisher<msg::BatteryState>, ros2_client::Publisher<msg::PoseStamped>)>;

fn publish_once(flight: &Flight, publishers: &Publishers, with_battery: bool) {
    let stamp = msg::Time::now();
    for (id, battery, pose) in publishers {
        if let Some(sample) = flight.pose(id) {
            let p = sample.pose;
            // The pose's stamp is when it was measured, not when it is sent.
            let age = sample.measured.elapsed().as_secs_f64();
            let measured = msg::Time::from_unix_s(stamp.sec as f64 + stamp.nanosec as f64 * 1e-9 - age);
            let m = msg::PoseStamped {
                header: msg::Header { stamp: measured, frame_id: "world".into() },
                pose: msg::Pose {
                    position: msg::Vector3 { x: p.position_m.x, y: p.position_m.y, z: p.position_m.z },
                    orientation: msg::Quaternion::from_yaw(p.yaw_rad),
                },
            };
            let _ = pose.publish(m);
        }
        if with_battery {
            if let Some(st) = flight.drone(id).and_then(|d| d.state()) {
                let m = msg::BatteryState {
                    header: msg::Header { stamp, frame_id: format!("{id}/base_link") },
                    voltage: f32::NAN,
                    temperature: ((st.state.temp_low_c + st.state.temp_high_c) as f32) / 2.0,
                    current: f32::NAN,
                    charge: f32::NAN,
                    capacity: f32::NAN,
                    design_capacity: 1.1,
                    percentage: st.state.battery_pct as f32 / 100.0,
                    power_supply_status: msg::POWER_SUPPLY_STATUS_DISCHARGING,
                    power_supply_health: msg::POWER_SUPPLY_HEALTH_UNKNOWN,
                    power_supply_technology: msg::POWER_SUPPLY_TECHNOLOGY_LIPO,
                    present: true,
                    cell_voltage: Vec::new(),
                    cell_temperature: Vec::new(),
                    location: String::new(),
                    serial_number: String::new(),
                };
                let _ = battery.publish(m);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_twists() {
        assert!(valid_name("tello1") && valid_name("_a") && !valid_name("1tello") && !valid_name("te-llo") && !valid_name(""));
        let v = velocity_of(&msg::Twist { linear: msg::Vector3 { x: 0.3, y: -0.1, z: 0.2 }, angular: msg::Vector3 { x: 0.0, y: 0.0, z: 1.0 } });
        assert_eq!((v.body_m_s.x, v.body_m_s.y, v.body_m_s.z), (0.3, -0.1, 0.2));
        assert!((v.yaw_rate_deg_s - 57.29577951308232).abs() < 1e-9);
        let t = msg::Time::from_unix_s(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
    }
}
