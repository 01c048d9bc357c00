//! Every drone's topics: what is published (and recorded) when, and what subscriptions do.

use crate::msg::{self, RosMessage, Time};
use crate::record::{self, QosProfile, Recorder};
use crate::{
    count, count_refused, create, reliable, sensor_data, velocity_of, RosCounts, RosDrone, RosError,
};
use control::{BodyVelocity, Target, Vec3};
use flight::Flight;
use futures::StreamExt;
use ros2_client::{ros2::QosPolicies, MessageTypeName, Name, Node};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::watch;

fn now_ns() -> u64 {
    Time::now().unix_ns()
}

fn topic_name(ns: &str, name: &str) -> String {
    if ns == "/" {
        format!("/{name}")
    } else {
        format!("{ns}/{name}")
    }
}

/// One published topic: to DDS, to the recording, or both.
pub(crate) struct Outlet<M: RosMessage> {
    topic: String,
    publisher: Option<ros2_client::Publisher<M>>,
    channel: Recording,
    counts: Arc<Mutex<RosCounts>>,
}

fn ros_topic(
    node: &mut Node,
    ns: &str,
    name: &str,
    pkg: &str,
    ty: &str,
    qos: &QosPolicies,
) -> Result<ros2_client::rustdds::Topic, RosError> {
    node.create_topic(
        &Name::new(ns, name).map_err(create)?,
        MessageTypeName::new(pkg, ty),
        qos,
    )
    .map_err(create)
}

impl<M: RosMessage> Outlet<M> {
    fn new(
        node: Option<&mut Node>,
        ns: &str,
        name: &str,
        qos: (&QosPolicies, QosProfile),
        rec: &Option<Arc<Recorder>>,
        counts: &Arc<Mutex<RosCounts>>,
    ) -> Result<Self, RosError> {
        let topic = topic_name(ns, name);
        let publisher = match node {
            Some(node) => {
                let t = ros_topic(node, ns, name, M::PACKAGE, M::NAME, qos.0)?;
                Some(node.create_publisher::<M>(&t, None).map_err(create)?)
            }
            None => None,
        };
        let channel = rec
            .as_ref()
            .map(|r| (r.clone(), r.channel::<M>(&topic, qos.1)));
        Ok(Outlet {
            topic,
            publisher,
            channel,
            counts: counts.clone(),
        })
    }

    /// Records `m` (stamped `stamp`) and publishes it.
    pub(crate) fn emit(&self, m: M, stamp: Time) {
        record(&self.channel, &m, Some(stamp));
        if let Some(p) = &self.publisher {
            if p.publish(m).is_err() {
                count_refused(&self.counts);
            }
        }
        count(&self.counts, false, &self.topic);
    }
}

/// A topic's channel in the recording, if there is one.
type Recording = Option<(Arc<Recorder>, record::Channel)>;

/// Writes `m` to the recording, logged now; its publish time is `stamp`, or now without one.
fn record<M: RosMessage>(channel: &Recording, m: &M, stamp: Option<Time>) {
    if let Some((r, ch)) = channel {
        let now = now_ns();
        let _ = r.write(*ch, m, now, stamp.map_or(now, |s| s.unix_ns()));
    }
}

/// One subscribed topic: what arrives from DDS, noted in the recording and the counts.
struct Inlet<M: RosMessage + 'static> {
    topic: String,
    subscription: Option<ros2_client::Subscription<M>>,
    channel: Recording,
}

impl<M: RosMessage + serde::de::DeserializeOwned + 'static> Inlet<M> {
    fn new(
        node: Option<&mut Node>,
        ns: &str,
        name: &str,
        rec: &Option<Arc<Recorder>>,
    ) -> Result<Self, RosError> {
        let topic = topic_name(ns, name);
        let subscription = match node {
            Some(node) => {
                let t = ros_topic(node, ns, name, M::PACKAGE, M::NAME, &reliable(10))?;
                Some(node.create_subscription::<M>(&t, None).map_err(create)?)
            }
            None => None,
        };
        let channel = rec
            .as_ref()
            .map(|r| (r.clone(), r.channel::<M>(&topic, DEFAULT)));
        Ok(Inlet {
            topic,
            subscription,
            channel,
        })
    }

    /// Records and counts one message that arrived (its publish time `stamp`, if it has one).
    fn note(&self, m: &M, stamp: Option<Time>, counts: &Mutex<RosCounts>) {
        record(&self.channel, m, stamp);
        count(counts, true, &self.topic);
    }
}

const DEFAULT: QosProfile = QosProfile {
    reliable: true,
    depth: 10,
};
const SENSOR: QosProfile = QosProfile {
    reliable: false,
    depth: 5,
};

/// A drone's video, for [`publish_images`].
pub(crate) struct ImageFeed {
    name: String,
    frames: watch::Receiver<Option<video::receiver::Frame>>,
    camera: camera::Camera,
    image: Outlet<msg::Image>,
    info: Outlet<msg::CameraInfo>,
}

struct DroneOutlets {
    id: String,
    name: String,
    pose: Outlet<msg::PoseStamped>,
    odom: Outlet<msg::Odometry>,
    battery: Outlet<msg::BatteryState>,
    flight_data: Outlet<msg::FlightData>,
    link: Outlet<msg::DiagnosticStatus>,
    response: Arc<Outlet<msg::TelloResponse>>,
    image: Option<ImageFeed>,
}

pub(crate) struct Outlets {
    drones: Vec<DroneOutlets>,
    tf: Outlet<msg::TfMessage>,
}

impl Outlets {
    pub(crate) fn new(
        mut node: Option<&mut Node>,
        drones: &[RosDrone],
        rec: Option<Arc<Recorder>>,
        counts: Arc<Mutex<RosCounts>>,
    ) -> Result<Outlets, RosError> {
        let (def, sensor) = (reliable(10), sensor_data());
        let mut out = Vec::new();
        for d in drones {
            let ns = format!("/{}", d.name);
            let n = &mut node;
            let image = match &d.video {
                Some(frames) => Some(ImageFeed {
                    name: d.name.clone(),
                    frames: frames.clone(),
                    camera: d.camera.clone(),
                    image: Outlet::new(
                        n.as_deref_mut(),
                        &ns,
                        "image_raw",
                        (&sensor, SENSOR),
                        &rec,
                        &counts,
                    )?,
                    info: Outlet::new(
                        n.as_deref_mut(),
                        &ns,
                        "camera_info",
                        (&sensor, SENSOR),
                        &rec,
                        &counts,
                    )?,
                }),
                None => None,
            };
            out.push(DroneOutlets {
                id: d.id.clone(),
                name: d.name.clone(),
                pose: Outlet::new(
                    n.as_deref_mut(),
                    &ns,
                    "pose",
                    (&def, DEFAULT),
                    &rec,
                    &counts,
                )?,
                odom: Outlet::new(
                    n.as_deref_mut(),
                    &ns,
                    "odom",
                    (&def, DEFAULT),
                    &rec,
                    &counts,
                )?,
                battery: Outlet::new(
                    n.as_deref_mut(),
                    &ns,
                    "battery",
                    (&def, DEFAULT),
                    &rec,
                    &counts,
                )?,
                flight_data: Outlet::new(
                    n.as_deref_mut(),
                    &ns,
                    "flight_data",
                    (&def, DEFAULT),
                    &rec,
                    &counts,
                )?,
                link: Outlet::new(
                    n.as_deref_mut(),
                    &ns,
                    "link_status",
                    (&def, DEFAULT),
                    &rec,
                    &counts,
                )?,
                response: Arc::new(Outlet::new(
                    n.as_deref_mut(),
                    &ns,
                    "tello_response",
                    (&def, DEFAULT),
                    &rec,
                    &counts,
                )?),
                image,
            });
        }
        // tf2's broadcasters: reliable, keep last 100.
        let tf = Outlet::new(
            node,
            "/",
            "tf",
            (
                &reliable(100),
                QosProfile {
                    reliable: true,
                    depth: 100,
                },
            ),
            &rec,
            &counts,
        )?;
        Ok(Outlets { drones: out, tf })
    }

    pub(crate) fn take_images(&mut self) -> Vec<ImageFeed> {
        self.drones
            .iter_mut()
            .filter_map(|d| d.image.take())
            .collect()
    }

    /// Each drone's `tello_response`, by flight id.
    pub(crate) fn responses(&self) -> HashMap<String, Arc<Outlet<msg::TelloResponse>>> {
        self.drones
            .iter()
            .map(|d| (d.id.clone(), d.response.clone()))
            .collect()
    }

    /// Pose, odometry and tf for each new pose sample; flight data for each state datagram;
    /// battery and link status every `status_period`.
    pub(crate) async fn run(
        self,
        flight: Arc<Flight>,
        status_period: Duration,
        stop: Arc<AtomicBool>,
    ) {
        let mut tracks = vec![Track::default(); self.drones.len()];
        let mut next_status = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let status_due = Instant::now() >= next_status;
            if status_due {
                next_status += status_period;
            }
            for (d, track) in self.drones.iter().zip(&mut tracks) {
                if let Some(sample) = flight.pose(&d.id) {
                    if let Some((v, yaw_rate)) = track.pose(&sample) {
                        publish_pose(
                            d,
                            &self.tf,
                            &sample.pose,
                            Time::of_instant(sample.measured),
                            v,
                            yaw_rate,
                        );
                    }
                }
                let Some(drone) = flight.drone(&d.id) else {
                    continue;
                };
                if let Some(st) = drone.telemetry() {
                    let stamp = Time::from_unix_s(st.unix_s);
                    if track.state_seq != Some(st.seq) {
                        track.state_seq = Some(st.seq);
                        // flight_data is tello_msgs' message: the Tello's own state string.
                        let tello = drone.tello_sdk();
                        if let Some(((raw, _), sdk)) =
                            tello.and_then(|t| Some((t.state_string()?, t.sdk())))
                        {
                            d.flight_data
                                .emit(flight_data(&raw, Some(sdk), stamp, &d.name), stamp);
                        }
                    }
                    if status_due {
                        d.battery
                            .emit(battery(&st.telemetry, stamp, &d.name), stamp);
                    }
                }
                if status_due {
                    d.link.emit(
                        link_status(
                            &d.name,
                            &drone.link_stats(),
                            flight.mode(&d.id).unwrap_or("off"),
                        ),
                        Time::now(),
                    );
                }
            }
            smol::Timer::after(Duration::from_millis(5)).await;
        }
    }
}

/// What the publisher remembers of one drone between ticks.
#[derive(Debug, Clone, Default)]
struct Track {
    /// The last pose published: when it was measured, where, which heading.
    pose: Option<(Instant, Vec3, f64)>,
    /// Smoothed world-frame velocity and yaw rate.
    velocity: Option<(Vec3, f64)>,
    state_seq: Option<u64>,
}

impl Track {
    /// For a pose not seen before, the velocity and yaw rate to publish with it (from
    /// successive poses, smoothed: odom's twist); `None` for the one already published.
    fn pose(&mut self, sample: &control::PoseSample) -> Option<(Vec3, f64)> {
        let p = sample.pose;
        let (v, w) = match self.pose {
            Some((t, _, _)) if t == sample.measured => return None,
            Some((t, pos, yaw)) if sample.measured > t => {
                let dt = sample.measured.duration_since(t).as_secs_f64();
                let v = (p.position_m - pos) * (1.0 / dt);
                let w = geometry::wrap_rad(p.yaw_rad - yaw) / dt;
                let (pv, pw) = self.velocity.unwrap_or((v, w));
                (pv * 0.5 + v * 0.5, 0.5 * pw + 0.5 * w)
            }
            _ => (Vec3::ZERO, 0.0),
        };
        self.pose = Some((sample.measured, p.position_m, p.yaw_rad));
        self.velocity = Some((v, w));
        Some((v, w))
    }
}

fn publish_pose(
    d: &DroneOutlets,
    tf: &Outlet<msg::TfMessage>,
    p: &geometry::Pose,
    stamp: Time,
    v_world: Vec3,
    yaw_rate: f64,
) {
    let pose = msg::Pose {
        position: p.position_m.into(),
        orientation: msg::Quaternion::from_yaw(p.yaw_rad),
    };
    let header = msg::Header {
        stamp,
        frame_id: "world".into(),
    };
    let child = format!("{}/base_link", d.name);
    d.pose.emit(
        msg::PoseStamped {
            header: header.clone(),
            pose,
        },
        stamp,
    );
    // Odometry's twist is in the child (body) frame.
    let twist = msg::Twist {
        linear: p.world_to_body(v_world).into(),
        angular: msg::Vector3 {
            x: 0.0,
            y: 0.0,
            z: yaw_rate,
        },
    };
    d.odom.emit(
        msg::Odometry {
            header: header.clone(),
            child_frame_id: child.clone(),
            pose: msg::PoseWithCovariance {
                pose,
                covariance: msg::Covariance([0.0; 36]),
            },
            twist: msg::TwistWithCovariance {
                twist,
                covariance: msg::Covariance([0.0; 36]),
            },
        },
        stamp,
    );
    let t = msg::TransformStamped {
        header,
        child_frame_id: child,
        transform: msg::Transform {
            translation: pose.position,
            rotation: pose.orientation,
        },
    };
    tf.emit(
        msg::TfMessage {
            transforms: vec![t],
        },
        stamp,
    );
}

pub(crate) fn flight_data(
    s: &tello::State,
    sdk: Option<tello::Sdk>,
    stamp: Time,
    name: &str,
) -> msg::FlightData {
    use tello::units;
    let pad = s.pad.as_ref();
    let i = |v: f64| v.round() as i32;
    let v = s.velocity_m_s.map(units::m_s_to_dm_s);
    let a = s.accel_m_s2.map(|x| units::m_s2_to_milli_g(x) as f32);
    let o = pad.map_or([0.0; 3], |p| p.offset_m.map(units::m_to_cm));
    msg::FlightData {
        header: msg::Header {
            stamp,
            frame_id: format!("{name}/base_link"),
        },
        raw: s.to_string(),
        sdk: match sdk {
            Some(tello::Sdk::V1_3) => 1,
            Some(_) => 2,
            None => 0,
        },
        pitch: s.pitch_deg,
        roll: s.roll_deg,
        yaw: s.yaw_deg,
        vgx: i(v[0]),
        vgy: i(v[1]),
        vgz: i(v[2]),
        templ: s.temp_low_c,
        temph: s.temp_high_c,
        tof: i(units::m_to_cm(s.tof_m)),
        h: i(units::m_to_cm(s.height_m)),
        bat: s.battery_pct,
        baro: s.baro_m as f32,
        time: s.motor_time_s,
        agx: a[0],
        agy: a[1],
        agz: a[2],
        mid: pad.map_or(-1, |p| p.id),
        x: i(o[0]),
        y: i(o[1]),
        z: i(o[2]),
    }
}

fn battery(s: &drone::Telemetry, stamp: Time, name: &str) -> msg::BatteryState {
    msg::BatteryState {
        header: msg::Header {
            stamp,
            frame_id: format!("{name}/base_link"),
        },
        voltage: f32::NAN,
        temperature: s
            .temperature_c
            .map_or(f32::NAN, |[low, high]| ((low + high) / 2.0) as f32),
        current: f32::NAN,
        charge: f32::NAN,
        capacity: f32::NAN,
        design_capacity: 1.1,
        percentage: s.battery_pct as f32 / 100.0,
        power_supply_status: msg::POWER_SUPPLY_STATUS_DISCHARGING,
        power_supply_health: msg::POWER_SUPPLY_HEALTH_UNKNOWN,
        power_supply_technology: msg::POWER_SUPPLY_TECHNOLOGY_LIPO,
        present: true,
        cell_voltage: Vec::new(),
        cell_temperature: Vec::new(),
        location: String::new(),
        serial_number: String::new(),
    }
}

fn link_status(name: &str, st: &drone::LinkStats, mode: &str) -> msg::DiagnosticStatus {
    let (level, message) = match st.connection {
        drone::Connection::Connected if st.reply_loss > 0.2 => (
            msg::DIAGNOSTIC_WARN,
            format!("connected, {:.0} % of replies lost", st.reply_loss * 100.0),
        ),
        drone::Connection::Connected => (msg::DIAGNOSTIC_OK, "connected".to_string()),
        drone::Connection::Lost => (msg::DIAGNOSTIC_ERROR, "link lost: no state".to_string()),
        drone::Connection::Disconnected => (msg::DIAGNOSTIC_STALE, "not connected".to_string()),
    };
    let ms = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.1}"));
    let kv = |k: &str, v: String| msg::KeyValue {
        key: k.into(),
        value: v,
    };
    msg::DiagnosticStatus {
        level,
        name: format!("{name}/link"),
        message,
        hardware_id: name.into(),
        values: vec![
            kv("connection", format!("{:?}", st.connection)),
            kv("control_mode", mode.into()),
            kv("commands", st.commands.to_string()),
            kv("datagrams_sent", st.datagrams_sent.to_string()),
            kv("retries", st.retries.to_string()),
            kv("timeouts", st.timeouts.to_string()),
            kv("replies", st.replies.to_string()),
            kv("reply_loss", format!("{:.3}", st.reply_loss)),
            kv("rtt_last_ms", ms(st.rtt_last_ms)),
            kv("rtt_p50_ms", ms(st.rtt_p50_ms)),
            kv("rtt_max_ms", ms(st.rtt_max_ms)),
            kv("rc_sent", st.rc_sent.to_string()),
            kv("keepalives", st.keepalives.to_string()),
            kv("reconnects", st.reconnects.to_string()),
            kv("states", st.states.to_string()),
            kv("malformed_states", st.malformed_states.to_string()),
            kv("state_rate_hz", format!("{:.1}", st.state_rate_hz)),
            kv("state_age_ms", ms(st.state_age_ms)),
        ],
    }
}

/// `camera` as sensor_msgs/CameraInfo for `width` x `height` pictures (scaled if it was
/// calibrated at another size).
pub fn camera_info(
    camera: &camera::Camera,
    width: u32,
    height: u32,
    header: msg::Header,
) -> msg::CameraInfo {
    let c = camera.at_size(width, height);
    msg::CameraInfo {
        header,
        height,
        width,
        distortion_model: "plumb_bob".into(),
        d: c.distortion.to_vec(),
        k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: msg::RegionOfInterest::default(),
    }
}

/// Each drone's newest decoded picture as `image_raw` (rgb8, stamped with its first
/// datagram's arrival) and `camera_info` with the same stamp. Pictures that arrive while one
/// is being published are skipped, never queued: a viewer wants the newest.
pub(crate) async fn publish_images(feeds: Vec<ImageFeed>, stop: Arc<AtomicBool>) {
    let each = feeds.into_iter().map(|mut f| {
        let stop = stop.clone();
        async move {
            while !stop.load(Ordering::Relaxed) && f.frames.changed().await.is_ok() {
                let Some(frame) = f.frames.borrow_and_update().clone() else {
                    continue;
                };
                let stamp = Time::of_instant(frame.arrival);
                let (w, h) = (frame.picture.width as u32, frame.picture.height as u32);
                let header = msg::Header {
                    stamp,
                    frame_id: format!("{}/camera", f.name),
                };
                let image = msg::Image {
                    header: header.clone(),
                    height: h,
                    width: w,
                    encoding: "rgb8".into(),
                    is_bigendian: 0,
                    step: w * 3,
                    data: frame.picture.to_rgb(),
                };
                f.image.emit(image, stamp);
                f.info.emit(camera_info(&f.camera, w, h, header), stamp);
            }
        }
    });
    futures::future::join_all(each).await;
}

struct DroneInbound {
    id: String,
    cmd_vel: Inlet<msg::Twist>,
    goal_pose: Inlet<msg::PoseStamped>,
}

/// The subscriptions: `cmd_vel` and `goal_pose` of every drone.
pub(crate) struct Inbound {
    drones: Vec<DroneInbound>,
}

impl Inbound {
    pub(crate) fn new(
        mut node: Option<&mut Node>,
        drones: &[RosDrone],
        rec: Option<Arc<Recorder>>,
    ) -> Result<Inbound, RosError> {
        let mut out = Vec::new();
        for d in drones {
            let ns = format!("/{}", d.name);
            out.push(DroneInbound {
                id: d.id.clone(),
                cmd_vel: Inlet::new(node.as_deref_mut(), &ns, "cmd_vel", &rec)?,
                goal_pose: Inlet::new(node.as_deref_mut(), &ns, "goal_pose", &rec)?,
            });
        }
        Ok(Inbound { drones: out })
    }

    /// Flies what arrives: `cmd_vel` as stick commands (the drone stops when they go quiet for
    /// `timeout`), `goal_pose` as a position to fly to and hold.
    pub(crate) async fn run(
        self,
        flight: Arc<Flight>,
        timeout: Duration,
        stop: Arc<AtomicBool>,
        counts: Arc<Mutex<RosCounts>>,
    ) {
        let last_cmd: Arc<Mutex<HashMap<String, Instant>>> = Arc::new(Mutex::new(HashMap::new()));
        let mut listeners: Vec<futures::future::LocalBoxFuture<'_, ()>> = Vec::new();
        for d in &self.drones {
            if let Some(sub) = &d.cmd_vel.subscription {
                let (flight, last_cmd, counts) = (flight.clone(), last_cmd.clone(), counts.clone());
                listeners.push(Box::pin(async move {
                    let stream = sub.async_stream();
                    futures::pin_mut!(stream);
                    while let Some(r) = stream.next().await {
                        let Ok((twist, _)) = r else { continue };
                        d.cmd_vel.note(&twist, None, &counts);
                        if flight.velocity(&d.id, &velocity_of(&twist)).is_ok() {
                            if let Ok(mut m) = last_cmd.lock() {
                                m.insert(d.id.clone(), Instant::now());
                            }
                        }
                    }
                }));
            }
            if let Some(sub) = &d.goal_pose.subscription {
                let (flight, last_cmd, counts) = (flight.clone(), last_cmd.clone(), counts.clone());
                listeners.push(Box::pin(async move {
                    let stream = sub.async_stream();
                    futures::pin_mut!(stream);
                    while let Some(r) = stream.next().await {
                        let Ok((goal, _)) = r else { continue };
                        d.goal_pose.note(&goal, Some(goal.header.stamp), &counts);
                        // Poses are in the world frame; anything else cannot be flown without tf.
                        if !matches!(goal.header.frame_id.as_str(), "" | "world" | "map") {
                            count(
                                &counts,
                                true,
                                &format!(
                                    "{} (refused: frame {:?})",
                                    d.goal_pose.topic, goal.header.frame_id
                                ),
                            );
                            continue;
                        }
                        let target = Target {
                            position_m: goal.pose.position.into(),
                            yaw_deg: goal.pose.orientation.yaw_rad().to_degrees(),
                        };
                        if let Ok(mut m) = last_cmd.lock() {
                            m.remove(&d.id);
                        }
                        let _ = flight.set_target(&d.id, target);
                    }
                }));
            }
        }
        let watchdog = async {
            while !stop.load(Ordering::Relaxed) {
                let stale: Vec<String> = match last_cmd.lock() {
                    Ok(mut m) => {
                        let old: Vec<String> = m
                            .iter()
                            .filter(|(_, t)| t.elapsed() > timeout)
                            .map(|(k, _)| k.clone())
                            .collect();
                        for k in &old {
                            m.remove(k);
                        }
                        old
                    }
                    Err(_) => Vec::new(),
                };
                for id in stale {
                    let _ = flight.velocity(&id, &BodyVelocity::HOVER);
                }
                smol::Timer::after(Duration::from_millis(50)).await;
            }
        };
        futures::future::join(futures::future::join_all(listeners), watchdog).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_info_carries_the_calibration_scaled_to_the_picture() {
        let cam = camera::Camera::tello();
        let info = camera_info(&cam, 960, 720, msg::Header::default());
        assert_eq!(
            (info.k[0], info.k[2], info.k[4], info.k[5], info.k[8]),
            (cam.fx, cam.cx, cam.fy, cam.cy, 1.0)
        );
        assert_eq!(info.p[3], 0.0);
        assert_eq!(info.d.len(), 5);
        let half = camera_info(&cam, 480, 360, msg::Header::default());
        assert!((half.k[0] - cam.fx / 2.0).abs() < 1e-9);
    }

    #[test]
    fn flight_data_keeps_the_sdk_units() {
        let s = tello::State::parse(b"mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:1;roll:-2;yaw:30;vgx:5;vgy:0;vgz:-1;templ:60;temph:62;tof:80;h:75;bat:87;baro:12.34;time:9;agx:-4.00;agy:2.00;agz:-999.00;\r\n").unwrap();
        let f = flight_data(&s, Some(tello::Sdk::V2_0), Time::default(), "tello1");
        assert_eq!(
            (f.sdk, f.pitch, f.roll, f.yaw, f.vgx, f.vgz, f.tof, f.h, f.bat, f.time, f.mid),
            (2, 1, -2, 30, 5, -1, 80, 75, 87, 9, -1)
        );
        assert!(
            (f.agz + 999.0).abs() < 0.01 && (f.baro - 12.34).abs() < 1e-4,
            "{f:?}"
        );
        assert!(f.raw.contains("bat:87"));
    }
}
