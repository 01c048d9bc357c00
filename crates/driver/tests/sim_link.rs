//! Our driver against the simulator over real UDP on loopback: black-box, as a user flies.

use airswarm_driver::{DriverError, LinkOptions, Swarm};
use config::{DroneConfig, StationAddress, SwarmConfig};
use drone::Connection;
use sim::{Fleet, FleetOptions, FlightPhase};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::time::Duration;
use tello::{Command, Direction, Query, QueryValue, Rotation, Sdk};

fn ip(s: &str) -> Ipv4Addr {
    s.parse().unwrap()
}

async fn fleet(base: &str, n: usize, tweak: impl FnOnce(&mut FleetOptions)) -> Fleet {
    let mut o = FleetOptions {
        drones: n,
        bind: IpAddr::V4(ip(base)),
        seed: 7,
        ..Default::default()
    };
    tweak(&mut o);
    Fleet::start(o).await.expect("sim binds")
}

fn swarm_cfg(base: &str, n: usize, station: &str) -> SwarmConfig {
    SwarmConfig::for_simulator(n, 0, ip(base), station.parse().unwrap(), Sdk::V2_0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_drone_flies_and_the_true_pose_agrees() {
    let f = fleet("127.0.10.1", 1, |_| {}).await;
    let cfg = swarm_cfg("127.0.10.1", 1, "127.0.20.1");
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    assert_eq!(d.connection(), Connection::Disconnected);
    d.connect().await.unwrap();
    assert_eq!(d.connection(), Connection::Connected);
    assert!(matches!(
        d.query(Query::Battery).await.unwrap(),
        QueryValue::BatteryPct(85..=100)
    ));
    d.takeoff().await.unwrap();
    let z0 = f.truth(0).unwrap().z_m;
    assert!((z0 - 0.8).abs() < 0.01, "take-off to about 0.8 m, got {z0}");
    d.move_by(Direction::Forward, 50).await.unwrap();
    d.rotate(Rotation::Clockwise, 90).await.unwrap();
    d.move_by(Direction::Up, 30).await.unwrap();
    let t = f.truth(0).unwrap();
    assert!(
        (t.x_m - 0.5).abs() < 0.01 && t.y_m.abs() < 0.01 && (t.z_m - 1.1).abs() < 0.01,
        "{t:?}"
    );
    assert!((t.yaw_rad.to_degrees() + 90.0).abs() < 0.5);
    assert_eq!(
        d.query(Query::Height).await.unwrap(),
        QueryValue::Height_m(1.1)
    );
    // The state stream agrees too: height in cm, Tello yaw clockwise.
    let s = d.state().unwrap().state;
    assert_eq!(s.height_m, 1.1);
    assert_eq!(s.yaw_deg, 90);
    let st = d.stats();
    assert!(
        (8.0..=12.0).contains(&st.state_rate_hz),
        "state at {} Hz",
        st.state_rate_hz
    );
    assert!(st.state_age_ms.unwrap() < 300.0);
    assert!(st.rtt_p50_ms.unwrap() < 50.0);
    assert_eq!(st.stale_replies + st.timeouts + st.retries, 0);
    d.land().await.unwrap();
    assert_eq!(f.truth(0).unwrap().flight, FlightPhase::Landed);
    assert_eq!(
        f.truth(0).unwrap().motions,
        vec!["takeoff", "forward 50", "cw 90", "up 30", "land"]
    );
    f.shutdown().await;
    tokio::time::sleep(Duration::from_millis(1200)).await;
    assert_eq!(d.connection(), Connection::Lost, "state silence is noticed");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_drones_share_the_station_sockets() {
    let f = fleet("127.0.11.1", 3, |_| {}).await;
    let cfg = swarm_cfg("127.0.11.1", 3, "127.0.20.2");
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    let moves = [Direction::Forward, Direction::Left, Direction::Back];
    let mut tasks = Vec::new();
    for (d, m) in swarm.drones().iter().cloned().zip(moves) {
        tasks.push(tokio::spawn(async move {
            d.connect().await?;
            d.takeoff().await?;
            d.move_by(m, 40).await?;
            d.land().await?;
            Ok::<_, DriverError>(d.stats())
        }));
    }
    for t in tasks {
        let st = t.await.unwrap().unwrap();
        assert_eq!(st.stale_replies, 0);
        assert!(st.states > 50);
    }
    let d = |k: usize| {
        let t = f.truth(k).unwrap();
        (t.x_m, t.y_m - k as f64)
    };
    let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 0.01 && (a.1 - b.1).abs() < 0.01;
    assert!(close(d(0), (0.4, 0.0)), "{:?}", d(0));
    assert!(close(d(1), (0.0, 0.4)), "{:?}", d(1));
    assert!(close(d(2), (-0.4, 0.0)), "{:?}", d(2));
    assert_eq!(swarm.unrouted(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_real_command_log_gets_the_real_replies() {
    // shared/data/tello-state/commands.txt: a real flight's commands and the drone's replies.
    let path = testdata::shared("tello-state/commands.txt");
    let log = std::fs::read_to_string(path).unwrap();
    let lines: Vec<(String, String)> = log
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let mut p = l.splitn(3, '\t');
            let _t = p.next();
            (p.next().unwrap().to_string(), p.next().unwrap().to_string())
        })
        .collect();
    // No wind: the square must close exactly, which a drifting hover between moves would blur.
    let f = fleet("127.0.12.1", 1, |o| {
        o.sdks = vec![Sdk::V1_3];
        o.dynamics = sim::Dynamics::calm();
    })
    .await;
    let mut cfg = swarm_cfg("127.0.12.1", 1, "127.0.20.3");
    cfg.drones[0].sdk = Sdk::V1_3;
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    let mut replayed = 0;
    for pair in lines.chunks(2) {
        let [(who_c, cmd), (who_r, want)] = pair else {
            panic!("command/reply pairs")
        };
        assert_eq!((who_c.as_str(), who_r.as_str()), ("Station", "Tello"));
        let c = Command::parse(cmd.as_bytes(), Sdk::V1_3).unwrap();
        let got = d.send(&c).await.unwrap().unwrap();
        assert_eq!(&got.to_string(), want, "{cmd}");
        replayed += 1;
    }
    assert_eq!(replayed, 7);
    let t = f.truth(0).unwrap();
    assert!(
        t.x_m.abs() < 0.01 && t.y_m.abs() < 0.01,
        "the square closes: {t:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keepalive_holds_off_the_watchdog() {
    // A 2 s watchdog instead of 15 s keeps the test short; the mechanism is the same.
    let f = fleet("127.0.13.1", 2, |o| o.watchdog_s = 2.0).await;
    let mut with = swarm_cfg("127.0.13.1", 2, "127.0.20.4");
    let mut without = with.clone();
    with.drones.truncate(1);
    without.drones.remove(0);
    without.station.bind = "127.0.20.5".parse().unwrap();
    let keep = LinkOptions {
        keepalive_after: Duration::from_millis(800),
        ..Default::default()
    };
    let lazy = LinkOptions {
        keepalive_after: Duration::from_secs(3600),
        ..Default::default()
    };
    let a = Swarm::open(&with.station, &with.drones, keep)
        .await
        .unwrap();
    let b = Swarm::open(&without.station, &without.drones, lazy)
        .await
        .unwrap();
    let (da, db) = (
        a.drone("d1").unwrap().clone(),
        b.drone("d2").unwrap().clone(),
    );
    let (ra, rb) = tokio::join!(
        async {
            da.connect().await?;
            da.takeoff().await
        },
        async {
            db.connect().await?;
            db.takeoff().await
        }
    );
    ra.unwrap();
    rb.unwrap();
    tokio::time::sleep(Duration::from_secs(5)).await;
    assert_eq!(
        f.truth(0).unwrap().flight,
        FlightPhase::Flying,
        "kept alive"
    );
    assert!(da.stats().keepalives >= 3);
    assert_eq!(
        f.truth(1).unwrap().auto_landings,
        1,
        "left alone, it landed itself"
    );
    assert_eq!(f.truth(1).unwrap().motions, vec!["takeoff", "land"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_driver_reconnects_after_the_drone_reboots() {
    let f = fleet("127.0.21.1", 1, |_| {}).await;
    let cfg = swarm_cfg("127.0.21.1", 1, "127.0.20.13");
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap();
    d.connect().await.unwrap();
    d.execute(&Command::StreamOn).await.unwrap();
    // The drone goes away and comes back out of SDK mode (a reboot): it sends nothing until it
    // hears `command` again.
    f.shutdown().await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(d.connection(), Connection::Lost);
    let _f2 = fleet("127.0.21.1", 1, |_| {}).await;
    let t = std::time::Instant::now();
    while d.connection() != Connection::Connected && t.elapsed() < Duration::from_secs(10) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(
        d.connection(),
        Connection::Connected,
        "state flows again after the driver re-sent `command`"
    );
    assert!(d.stats().reconnects >= 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sdk3_port_moves_the_state_stream() {
    let _f = fleet("127.0.14.1", 1, |o| o.sdks = vec![Sdk::V3_0]).await;
    let cfg = SwarmConfig {
        station: StationAddress {
            bind: "127.0.20.6".parse().unwrap(),
            command_port: 0,
        },
        drones: vec![DroneConfig {
            id: "tt".into(),
            name: "tt".into(),
            address: "127.0.14.1:8889".parse().unwrap(),
            state_port: 9190,
            video_port: 11190,
            sdk: Sdk::V3_0,
            camera: None,
        }],
        anafis: Vec::new(),
        order: vec!["tt".into()],
        sim: Default::default(),
        control: Default::default(),
        safety: Default::default(),
    };
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    let d = swarm.drone("tt").unwrap();
    d.connect().await.unwrap();
    let s = d.state().unwrap().state;
    assert_eq!(s.pad.unwrap().id, -2, "SDK 3.0 sentinel before mon");
    d.execute(&Command::MissionPadOn).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(d.state().unwrap().state.pad.unwrap().id, -1);
    assert_eq!(
        d.query(Query::Sdk).await.unwrap(),
        QueryValue::Text("30".into())
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_cancels_a_running_move() {
    let f = fleet("127.0.15.1", 1, |_| {}).await;
    let cfg = swarm_cfg("127.0.15.1", 1, "127.0.20.7");
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    let d = swarm.drone("d1").unwrap().clone();
    d.connect().await.unwrap();
    d.takeoff().await.unwrap();
    let mover = d.clone();
    let long = tokio::spawn(async move { mover.move_by(Direction::Forward, 300).await });
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(
        d.send(&Command::Stop).await.unwrap(),
        Some(tello::Reply::Ok)
    );
    assert!(matches!(
        long.await.unwrap(),
        Err(DriverError::Cancelled { .. })
    ));
    let x = f.truth(0).unwrap().x_m;
    assert!(x > 0.1 && x < 1.0, "stopped part-way: {x}");
    // The link is still in step: the next command gets its own reply.
    assert!(matches!(
        d.query(Query::Speed).await.unwrap(),
        QueryValue::SpeedM_S(_)
    ));
    d.land().await.unwrap();
    assert_eq!(d.stats().stale_replies, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lossy_link_is_survived_by_safe_retries() {
    // 30 % of replies lost (seeded): reads and set commands still succeed through retries.
    let f = fleet("127.0.16.1", 1, |o| {
        o.replies = faults::FaultProfile {
            loss: 0.3,
            delay_ms: 20.0,
            jitter_ms: 10.0,
            ..Default::default()
        }
    })
    .await;
    let opts = LinkOptions {
        reply_timeout: Duration::from_millis(200),
        retries: 6,
        ..Default::default()
    };
    let cfg = swarm_cfg("127.0.16.1", 1, "127.0.20.8");
    let swarm = Swarm::open(&cfg.station, &cfg.drones, opts).await.unwrap();
    let d = swarm.drone("d1").unwrap();
    d.connect().await.unwrap();
    for k in 0..20 {
        let speed = 10 + 5 * (k % 10);
        d.execute(&Command::Speed { speed_cm_s: speed })
            .await
            .unwrap();
        assert_eq!(
            d.query(Query::Speed).await.unwrap(),
            QueryValue::SpeedM_S(speed as f64 / 100.0),
            "step {k}"
        );
    }
    let st = d.stats();
    assert!(st.retries > 5, "{st:?}");
    assert!(st.reply_loss > 0.1 && st.reply_loss < 0.5, "{st:?}");
    assert_eq!(f.truth(0).unwrap().motions.len(), 0);
}

#[test]
fn each_drone_speaks_its_own_sdk_version() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _f = rt.block_on(fleet("127.0.18.1", 3, |o| {
        o.sdks = vec![Sdk::V1_3, Sdk::V3_0]
    }));
    let sock = UdpSocket::bind("127.0.20.10:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut buf = [0u8; 256];
    let mut ask = |k: usize, text: &str| {
        sock.send_to(text.as_bytes(), format!("127.0.18.{k}:8889"))
            .unwrap();
        let (n, _) = sock.recv_from(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).to_string()
    };
    let sdk: Vec<String> = (1..=3)
        .map(|k| {
            ask(k, "command");
            ask(k, "sdk?")
        })
        .collect();
    assert_eq!(sdk, ["unknown command: sdk?", "30", "30"]);
}

#[test]
fn a_latching_drone_ignores_a_second_client() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _f = rt.block_on(fleet("127.0.19.1", 1, |o| o.latch_first_client = true));
    let first = UdpSocket::bind("127.0.20.11:0").unwrap();
    let second = UdpSocket::bind("127.0.20.12:0").unwrap();
    for s in [&first, &second] {
        s.set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
    }
    let mut buf = [0u8; 64];
    first.send_to(b"command", "127.0.19.1:8889").unwrap();
    let n = first.recv_from(&mut buf).unwrap().0;
    assert_eq!(&buf[..n], b"ok");
    second.send_to(b"command", "127.0.19.1:8889").unwrap();
    assert!(
        second.recv_from(&mut buf).is_err(),
        "the EDU keeps answering its first client only"
    );
}

#[test]
fn the_simulator_answers_raw_datagrams_like_a_drone() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let f = rt.block_on(fleet("127.0.17.1", 1, |_| {}));
    let sock = UdpSocket::bind("127.0.20.9:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let drone: SocketAddr = "127.0.17.1:8889".parse().unwrap();
    let ask = |text: &[u8]| -> Option<String> {
        sock.send_to(text, drone).unwrap();
        let mut buf = [0u8; 256];
        match sock.recv_from(&mut buf) {
            Ok((n, from)) => {
                assert_eq!(from, drone, "replies come from the drone's port 8889");
                Some(String::from_utf8_lossy(&buf[..n]).to_string())
            }
            Err(_) => None,
        }
    };
    assert_eq!(ask(b"battery?"), None, "silent before SDK mode");
    assert_eq!(ask(b"command").as_deref(), Some("ok"));
    assert_eq!(ask(b"forward 5").as_deref(), Some("out of range"));
    assert_eq!(ask(b"go 10 10 10 20").as_deref(), Some("out of range"));
    assert_eq!(ask(b"forward 50").as_deref(), Some("error Motor stop"));
    assert_eq!(ask(b"flip x").as_deref(), Some("error"));
    assert_eq!(ask(b"fly away").as_deref(), Some("unknown command: fly"));
    // Garbage: dropped, never a crash; the drone still answers afterwards.
    let mut rng = faults::Rng::new(99);
    for _ in 0..2000 {
        let n = (rng.next_u64() % 64) as usize;
        let junk: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
        sock.send_to(&junk, drone).unwrap();
    }
    std::thread::sleep(Duration::from_millis(300));
    let mut buf = [0u8; 256];
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    while sock.recv_from(&mut buf).is_ok() {}
    sock.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    assert_eq!(ask(b"emergency"), None, "emergency is never answered");
    assert_eq!(ask(b"sdk?").as_deref(), Some("20"));
    assert!(f.truth(0).unwrap().datagrams_ignored > 0);
    drop(f);
}
