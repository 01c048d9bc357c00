//! Pose sources that arrive over the network, one feed per drone: a simulator's truth
//! (`airswarm sim --truth ADDR`, polled with `truth?`) and any tracker's JSON datagrams
//! (`{"id":"d1","x_m":0,"y_m":0,"z_m":1,"yaw_deg":0}`, one or an array per datagram). A
//! datagram that does not parse, or names no drone of the swarm, is counted and dropped.

use control::{PoseSample, PoseSource};
use flight::pose::SharedPose;
use geometry::Pose;
use serde::Deserialize;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::watch;

/// One watch channel per drone id, and what arrived.
pub struct PoseFeed {
    senders: HashMap<String, watch::Sender<Option<PoseSample>>>,
    delivered: AtomicU64,
    dropped: AtomicU64,
}

impl PoseFeed {
    /// A feed for `ids`, and each drone's pose source.
    pub fn new(ids: &[String]) -> (Arc<PoseFeed>, Vec<Arc<dyn PoseSource>>) {
        let mut senders = HashMap::new();
        let mut sources: Vec<Arc<dyn PoseSource>> = Vec::new();
        for id in ids {
            let (tx, source) = SharedPose::channel();
            senders.insert(id.clone(), tx);
            sources.push(Arc::new(source));
        }
        let feed = PoseFeed {
            senders,
            delivered: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        };
        (Arc::new(feed), sources)
    }

    /// Hands `pose` to drone `id`'s source; false if no such drone.
    pub fn publish(&self, id: &str, pose: Pose, measured: Instant) -> bool {
        match self.senders.get(id) {
            Some(tx) => {
                let _ = tx.send(Some(PoseSample { pose, measured }));
                self.delivered.fetch_add(1, Ordering::Relaxed);
                true
            }
            None => false,
        }
    }

    /// Drone `id`'s channel, for a source that publishes by itself (live relocalization).
    pub fn sender(&self, id: &str) -> Option<watch::Sender<Option<PoseSample>>> {
        self.senders.get(id).cloned()
    }

    fn drop_one(&self) {
        self.dropped.fetch_add(1, Ordering::Relaxed);
    }

    /// Poses handed on.
    pub fn delivered(&self) -> u64 {
        self.delivered.load(Ordering::Relaxed)
    }

    /// Datagrams (or entries of one) that did not parse or named no drone.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// One tracker pose.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TrackerPose {
    /// The drone it is for.
    pub id: String,
    /// Position in the world frame, m.
    pub x_m: f64,
    /// Position in the world frame, m.
    pub y_m: f64,
    /// Position in the world frame, m.
    pub z_m: f64,
    /// Heading about the world's z axis, counter-clockwise positive, degrees.
    pub yaw_deg: f64,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(TrackerPose),
    Many(Vec<TrackerPose>),
}

/// A tracker datagram's poses; `None` if it is not one, or holds a non-finite number.
pub fn parse_tracker(datagram: &[u8]) -> Option<Vec<TrackerPose>> {
    let all = match serde_json::from_slice::<OneOrMany>(datagram).ok()? {
        OneOrMany::One(p) => vec![p],
        OneOrMany::Many(v) => v,
    };
    let finite = |p: &TrackerPose| {
        [p.x_m, p.y_m, p.z_m, p.yaw_deg]
            .iter()
            .all(|v| v.is_finite())
    };
    all.iter().all(finite).then_some(all)
}

/// Takes tracker datagrams on `sock` until the task is dropped.
pub async fn listen_tracker(sock: UdpSocket, feed: Arc<PoseFeed>) {
    let mut buf = vec![0u8; 65536];
    loop {
        let Ok((n, _)) = sock.recv_from(&mut buf).await else {
            continue;
        };
        let now = Instant::now();
        let Some(poses) = parse_tracker(&buf[..n]) else {
            feed.drop_one();
            continue;
        };
        for p in poses {
            let pose = Pose::new(p.x_m, p.y_m, p.z_m, p.yaw_deg.to_radians());
            if !feed.publish(&p.id, pose, now) {
                feed.drop_one();
            }
        }
    }
}

/// The part of a simulator's `truth?` answer a pose source reads (the simulator serves more:
/// velocity, battery, motions), so the station reads it without linking the simulator.
#[derive(Deserialize)]
struct TruthDatagram {
    address: String,
    x_m: f64,
    y_m: f64,
    z_m: f64,
    yaw_rad: f64,
}

/// Polls a simulator's truth server at `rate_hz`; `by_address` maps each drone's command
/// address (as the simulator prints it) to its id. The pose is stamped when it was asked for.
pub async fn poll_truth(
    addr: SocketAddr,
    by_address: HashMap<String, String>,
    feed: Arc<PoseFeed>,
    rate_hz: f64,
) -> std::io::Result<()> {
    let sock = UdpSocket::bind(if addr.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    })
    .await?;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz.max(1.0)));
    let mut buf = vec![0u8; 65536];
    loop {
        tick.tick().await;
        let asked = Instant::now();
        if sock.send_to(b"truth?", addr).await.is_err() {
            continue;
        }
        let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_millis(200), sock.recv_from(&mut buf)).await
        else {
            continue;
        };
        let Ok(all) = serde_json::from_slice::<Vec<TruthDatagram>>(&buf[..n]) else {
            feed.drop_one();
            continue;
        };
        for t in all {
            if let Some(id) = by_address.get(&t.address) {
                feed.publish(id, Pose::new(t.x_m, t.y_m, t.z_m, t.yaw_rad), asked);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{IpAddr, Ipv4Addr};

    #[test]
    fn tracker_datagrams_one_or_many_and_nothing_else() {
        let one = parse_tracker(br#"{"id":"d1","x_m":1,"y_m":2,"z_m":1,"yaw_deg":90}"#).unwrap();
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].yaw_deg, 90.0);
        let two = br#"[{"id":"d1","x_m":0,"y_m":0,"z_m":1,"yaw_deg":0},
                       {"id":"d2","x_m":1,"y_m":0,"z_m":1,"yaw_deg":0}]"#;
        assert_eq!(parse_tracker(two).unwrap().len(), 2);
        for bad in [
            &b"not json"[..],
            br#"{"id":"d1","x_m":1}"#,
            br#"{"id":"d1","x_m":"1","y_m":0,"z_m":1,"yaw_deg":0}"#,
            br#"{"id":"d1","x_m":1e999,"y_m":0,"z_m":1,"yaw_deg":0}"#,
            &[0xff, 0x00][..],
        ] {
            assert_eq!(parse_tracker(bad), None, "{}", String::from_utf8_lossy(bad));
        }
    }

    #[tokio::test]
    async fn a_tracker_and_a_simulator_over_loopback_feed_their_drones() {
        let ids = vec!["d1".to_string(), "d2".to_string()];
        let (feed, sources) = PoseFeed::new(&ids);
        let sock = UdpSocket::bind("127.0.77.1:0").await.unwrap();
        let at = sock.local_addr().unwrap();
        let listener = tokio::spawn(listen_tracker(sock, feed.clone()));
        let tx = UdpSocket::bind("127.0.77.2:0").await.unwrap();
        tx.send_to(br#"{"id":"d2","x_m":1,"y_m":2,"z_m":3,"yaw_deg":180}"#, at)
            .await
            .unwrap();
        tx.send_to(br#"{"id":"d9","x_m":1,"y_m":2,"z_m":3,"yaw_deg":0}"#, at)
            .await
            .unwrap();
        tx.send_to(b"garbage", at).await.unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        while feed.dropped() < 2 && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let p = sources[1].latest().unwrap().pose;
        assert_eq!(p.position_m, geometry::Vec3::new(1.0, 2.0, 3.0));
        assert!((p.yaw_rad - std::f64::consts::PI).abs() < 1e-9);
        assert!(sources[0].latest().is_none());
        assert_eq!((feed.delivered(), feed.dropped()), (1, 2));
        listener.abort();

        // The simulator's truth, by the drones' command addresses.
        let mut fleet = sim::Fleet::start(sim::FleetOptions {
            drones: 2,
            bind: IpAddr::V4(Ipv4Addr::new(127, 0, 77, 11)),
            ..Default::default()
        })
        .await
        .unwrap();
        let served = fleet
            .serve_truth("127.0.77.20:0".parse().unwrap())
            .await
            .unwrap();
        let by_address: HashMap<String, String> = fleet
            .addresses()
            .iter()
            .zip(&ids)
            .map(|(a, id)| (a.to_string(), id.clone()))
            .collect();
        let (feed, sources) = PoseFeed::new(&ids);
        let poller = tokio::spawn(poll_truth(served, by_address, feed.clone(), 20.0));
        let deadline = Instant::now() + Duration::from_secs(5);
        while sources.iter().any(|s| s.latest().is_none()) && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        for (k, s) in sources.iter().enumerate() {
            let truth = fleet.truth(k).unwrap().pose();
            assert_eq!(s.latest().unwrap().pose.position_m, truth.position_m);
        }
        poller.abort();
    }
}
