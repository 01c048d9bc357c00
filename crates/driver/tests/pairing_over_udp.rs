//! The driver against a scripted peer on loopback: replies that come late, twice, or not at all.

use airswarm_driver::{DriverError, LinkOptions, Swarm};
use config::{DroneConfig, StationAddress};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;
use tello::{Command, Direction, Query, QueryValue, Sdk};

fn drone_at(addr: SocketAddr) -> DroneConfig {
    DroneConfig {
        id: "d1".into(),
        name: "d1".into(),
        address: addr,
        state_port: 0,
        video_port: 11111,
        sdk: Sdk::V2_0,
        camera: None,
    }
}

/// A fake drone: for each received command, the script gives (delay, replies).
fn scripted_peer(
    ip: &str,
    script: Vec<(&'static str, u64, Vec<&'static str>)>,
) -> (SocketAddr, std::thread::JoinHandle<Vec<String>>) {
    let sock = UdpSocket::bind(format!("{ip}:0")).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let addr = sock.local_addr().unwrap();
    let h = std::thread::spawn(move || {
        let mut seen = Vec::new();
        let mut buf = [0u8; 256];
        for (expect, delay_ms, replies) in script {
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                break;
            };
            let got = String::from_utf8_lossy(&buf[..n]).to_string();
            assert_eq!(got, expect, "peer expected {expect}");
            seen.push(got);
            let s = sock.try_clone().unwrap();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(delay_ms));
                for r in replies {
                    let _ = s.send_to(r.as_bytes(), from);
                }
            });
        }
        seen
    });
    (addr, h)
}

fn station(ip: &str) -> StationAddress {
    StationAddress {
        bind: ip.parse().unwrap(),
        command_port: 0,
    }
}

fn fast() -> LinkOptions {
    LinkOptions {
        reply_timeout: Duration::from_millis(250),
        retries: 0,
        late_window: Duration::from_millis(800),
        ..Default::default()
    }
}

#[tokio::test]
async fn a_late_reply_is_not_taken_for_the_next_command() {
    // battery? is answered after 400 ms (past the 250 ms timeout); speed? at once. A driver that
    // takes the oldest reply (DJITelloPy) would read the battery's 87 as the speed.
    let (addr, peer) = scripted_peer(
        "127.0.3.1",
        vec![("battery?", 400, vec!["87"]), ("speed?", 0, vec!["30.0"])],
    );
    let swarm = Swarm::open(&station("127.0.3.2"), &[drone_at(addr)], fast())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    assert!(matches!(
        d.query(Query::Battery).await,
        Err(DriverError::Timeout { .. })
    ));
    assert_eq!(
        d.query(Query::Speed).await.unwrap(),
        QueryValue::SpeedM_S(0.3)
    );
    let st = d.stats();
    assert_eq!(st.late_replies, 1);
    assert_eq!(st.timeouts, 1);
    assert_eq!(peer.join().unwrap().len(), 2);
}

#[tokio::test]
async fn lost_replies_are_retried_only_for_safe_commands() {
    // `speed?` gets no answer twice, then one; `forward 50` gets none and must not be re-sent.
    let (addr, peer) = scripted_peer(
        "127.0.3.3",
        vec![
            ("speed?", 0, vec![]),
            ("speed?", 0, vec![]),
            ("speed?", 0, vec!["30.0"]),
            ("forward 50", 0, vec![]),
            ("land", 0, vec!["ok"]),
        ],
    );
    let opts = LinkOptions {
        retries: 2,
        ..fast()
    };
    let swarm = Swarm::open(&station("127.0.3.4"), &[drone_at(addr)], opts)
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    assert_eq!(
        d.query(Query::Speed).await.unwrap(),
        QueryValue::SpeedM_S(0.3)
    );
    let t = std::time::Instant::now();
    let r = d.move_by(Direction::Forward, 50).await;
    assert!(
        matches!(r, Err(DriverError::Timeout { attempts: 1, .. })),
        "{r:?}"
    );
    // The motion's timeout fits it: 5 s + twice 50 cm at the assumed 30 cm/s.
    assert!(t.elapsed() > Duration::from_secs(7), "{:?}", t.elapsed());
    d.land().await.unwrap();
    let st = d.stats();
    assert_eq!(st.retries, 2);
    assert_eq!(st.datagrams_sent, 5);
    assert_eq!(
        peer.join().unwrap(),
        vec!["speed?", "speed?", "speed?", "forward 50", "land"]
    );
}

#[tokio::test]
async fn duplicate_and_stray_replies_are_dropped() {
    let (addr, peer) = scripted_peer(
        "127.0.3.5",
        vec![
            ("battery?", 0, vec!["87", "87"]),
            ("streamon", 0, vec!["forced stop", "12", "ok"]),
            ("sn?", 0, vec!["\u{1}\u{2}", "0TQ123"]),
        ],
    );
    let swarm = Swarm::open(&station("127.0.3.6"), &[drone_at(addr)], fast())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    assert_eq!(
        d.query(Query::Battery).await.unwrap(),
        QueryValue::BatteryPct(87)
    );
    d.execute(&Command::StreamOn).await.unwrap();
    assert_eq!(
        d.query(Query::Sn).await.unwrap(),
        QueryValue::Text("0TQ123".into())
    );
    let st = d.stats();
    assert_eq!(
        st.stale_replies, 2,
        "the duplicate 87 and the value during streamon"
    );
    assert_eq!(st.forced_stops, 1);
    assert_eq!(st.replies, 3);
    assert!(st.rtt_p50_ms.is_some());
    peer.join().unwrap();
}

#[tokio::test]
async fn bad_arguments_are_refused_before_sending() {
    let (addr, _peer) = scripted_peer("127.0.3.7", vec![]);
    let swarm = Swarm::open(&station("127.0.3.8"), &[drone_at(addr)], fast())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    for c in [
        Command::Move {
            direction: Direction::Forward,
            distance_cm: 600,
        },
        Command::Go {
            x_cm: 10,
            y_cm: 10,
            z_cm: 10,
            speed_cm_s: 20,
            pad: None,
        },
        Command::Port {
            state_port: 9000,
            video_port: 9001,
        },
    ] {
        assert!(
            matches!(d.send(&c).await, Err(DriverError::Invalid { .. })),
            "{c}"
        );
    }
    assert!(matches!(
        d.rc(0, 0, 0, 101),
        Err(DriverError::Invalid { .. })
    ));
    assert_eq!(d.stats().datagrams_sent, 0);
}

#[tokio::test]
async fn an_unreachable_drone_times_out_cleanly() {
    // Nobody listens there: no reply, no panic, no hang beyond the timeout.
    let dead: SocketAddr = "127.0.3.9:9".parse().unwrap();
    let swarm = Swarm::open(&station("127.0.3.10"), &[drone_at(dead)], fast())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    assert!(matches!(
        d.connect().await,
        Err(DriverError::Timeout { .. })
    ));
    assert_eq!(d.connection(), drone::Connection::Disconnected);
}

#[tokio::test]
async fn commands_get_through_while_rc_streams() {
    // A position controller sends `rc` every 20-50 ms without end; a query asked meanwhile must
    // still go out (the pause between commands counts commands and replies, not sticks).
    let sock = UdpSocket::bind("127.0.3.20:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let addr = sock.local_addr().unwrap();
    let peer = std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        let mut rc = 0;
        while let Ok((n, from)) = sock.recv_from(&mut buf) {
            match &buf[..n] {
                b"battery?" => {
                    let _ = sock.send_to(b"87", from);
                    return rc;
                }
                t if t.starts_with(b"rc ") => rc += 1,
                _ => {}
            }
        }
        rc
    });
    let swarm = Swarm::open(&station("127.0.3.21"), &[drone_at(addr)], fast())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap().clone();
    let sticks = d.clone();
    let streaming = tokio::spawn(async move {
        for k in 0..200 {
            let _ = sticks.rc(k % 3, 0, 0, 0);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    tokio::time::sleep(Duration::from_millis(200)).await;
    let answer = tokio::time::timeout(Duration::from_secs(3), d.query(Query::Battery)).await;
    streaming.abort();
    assert_eq!(
        answer
            .expect("the query went out while rc streamed")
            .unwrap(),
        QueryValue::BatteryPct(87)
    );
    assert!(peer.join().unwrap() > 3, "rc was streaming");
}
