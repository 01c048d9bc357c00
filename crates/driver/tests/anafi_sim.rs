//! The Anafi driver against the simulated Anafi over loopback, through the Drone interface:
//! connect, take off to a hover, fly a body-velocity setpoint through the inner loop, hover,
//! land; the simulator's truth checks each step.

use airswarm_driver::{Anafi, AnafiConfig};
use drone::{Connection, Drone, Family};
use geometry::{BodyVelocity, Vec3};
use std::sync::Arc;
use std::time::Duration;

/// The driver for the simulated Anafi at `address`, its data socket on `bind`.
async fn driver_for(address: &str, bind: &str) -> Anafi {
    Anafi::open(AnafiConfig {
        id: "a1".into(),
        name: "anafi1".into(),
        address: address.parse().unwrap(),
        bind: bind.parse().unwrap(),
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_driver_flies_a_simulated_anafi_on_velocity_setpoints() {
    let fleet = sim::Fleet::start(sim::FleetOptions {
        drones: 0,
        anafi: 1,
        bind: "127.0.96.1".parse().unwrap(),
        battery_pct: Some(80.0),
        ..Default::default()
    })
    .await
    .unwrap();
    let truth = fleet.watch_truth(0).unwrap();
    let anafi = driver_for("127.0.96.1", "127.0.96.100").await;
    let d: Arc<dyn Drone> = Arc::new(anafi.clone());
    assert_eq!(d.family(), Family::Anafi);
    assert_eq!(d.connection(), Connection::Disconnected);
    d.connect().await.unwrap();
    assert!(truth.borrow().sdk_mode, "the drone saw no controller");
    d.takeoff().await.unwrap();
    let z = truth.borrow().z_m;
    assert!((z - 1.0).abs() < 0.1, "hovering at {z}");
    // Telemetry flows: attitude, altitude and battery from the drone's own events.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let t = d.telemetry().expect("telemetry");
    assert!((t.telemetry.height_m - z).abs() < 0.1 && t.telemetry.battery_pct >= 79);
    assert_eq!(d.connection(), Connection::Connected);

    // 0.4 m/s forward for 3 s, then a hover: the drone ends about a metre ahead, still.
    d.set_velocity(&BodyVelocity {
        body_m_s: Vec3::new(0.4, 0.0, 0.0),
        yaw_rate_deg_s: 0.0,
    })
    .unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let v = truth.borrow().velocity_m_s;
    assert!(
        (v[0] - 0.4).abs() < 0.1 && v[1].abs() < 0.05,
        "flying at {v:?}"
    );
    d.set_velocity(&BodyVelocity::HOVER).unwrap();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let t = truth.borrow().clone();
    assert!(t.velocity_m_s[0].abs() < 0.05, "{t:?}");
    assert!(t.x_m > 0.8 && t.x_m < 1.6 && t.y_m.abs() < 0.1, "{t:?}");

    d.land().await.unwrap();
    let t = truth.borrow().clone();
    assert_eq!(t.z_m, 0.0);
    assert_eq!(t.motions, ["takeoff", "landing"]);
    let st = d.link_stats();
    assert!(
        st.commands >= 4 && st.timeouts == 0 && st.rc_sent > 50,
        "{st:?}"
    );
    fleet.shutdown().await;
}

/// A fifth of the datagrams lost each way and a tenth duplicated: every acknowledged command is
/// sent again under its number until acknowledged, and still performed once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_a_lossy_link_each_command_is_performed_exactly_once() {
    let bad = faults::FaultProfile {
        loss: 0.2,
        duplicate: 0.1,
        ..Default::default()
    };
    let fleet = sim::Fleet::start(sim::FleetOptions {
        drones: 0,
        anafi: 1,
        bind: "127.0.96.11".parse().unwrap(),
        seed: 7,
        commands: bad.clone(),
        replies: bad,
        ..Default::default()
    })
    .await
    .unwrap();
    let truth = fleet.watch_truth(0).unwrap();
    let anafi = driver_for("127.0.96.11", "127.0.96.110").await;
    let d: Arc<dyn Drone> = Arc::new(anafi.clone());
    d.connect().await.unwrap();
    d.takeoff().await.unwrap();
    // Thirty more acknowledged commands (the clock Olympe sends), so that some are lost for
    // certain: with a fifth lost each way, all 34 getting through at once is a 1-in-4-million
    // chance.
    let clock = anafi::common::common::CurrentDateTime {
        datetime: "20261215T120000+0000".into(),
    };
    for _ in 0..30 {
        anafi.send(&clock).await.unwrap();
    }
    d.land().await.unwrap();
    let t = truth.borrow().clone();
    assert_eq!(t.motions, ["takeoff", "landing"], "{t:?}");
    assert_eq!(t.z_m, 0.0);
    let st = d.link_stats();
    assert!(st.retries > 0 && st.timeouts == 0, "{st:?}");
    fleet.shutdown().await;
}

/// Seven seconds with no radio (UDP and the handshake both cut), on a link that delays every
/// datagram 20 ms +/- 10 ms: after 5 s of silence both sides call the link lost and the drone
/// hovers; once the radio is back the driver handshakes again by itself, and the drone obeys.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_an_outage_past_the_5_s_rule_the_driver_reconnects() {
    let radio = faults::FaultProfile {
        delay_ms: 20.0,
        jitter_ms: 10.0,
        outages: vec![faults::Outage {
            start_s: 5.0,
            duration_s: 7.0,
        }],
        ..Default::default()
    };
    let started = std::time::Instant::now();
    let fleet = sim::Fleet::start(sim::FleetOptions {
        drones: 0,
        anafi: 1,
        bind: "127.0.96.21".parse().unwrap(),
        commands: radio.clone(),
        replies: radio,
        ..Default::default()
    })
    .await
    .unwrap();
    let truth = fleet.watch_truth(0).unwrap();
    let d: Arc<dyn Drone> = Arc::new(driver_for("127.0.96.21", "127.0.96.120").await);
    d.connect().await.unwrap();
    d.takeoff().await.unwrap();
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "took off too late for the test"
    );
    let at = |s: f64| started + Duration::from_secs_f64(s);
    tokio::time::sleep_until(at(9.5).into()).await;
    let (mut driver_lost, mut drone_lost) = (false, false);
    while std::time::Instant::now() < at(11.8) {
        driver_lost |= d.connection() == Connection::Lost;
        drone_lost |= !truth.borrow().sdk_mode;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        driver_lost && drone_lost,
        "driver lost {driver_lost}, drone lost {drone_lost}"
    );
    let t = truth.borrow().clone();
    assert!(
        (t.z_m - 1.0).abs() < 0.2,
        "the drone hovers on a lost link: {t:?}"
    );
    tokio::time::sleep_until(at(12.0).into()).await;
    let back = tokio::time::Instant::now() + Duration::from_secs(6);
    while (d.connection() != Connection::Connected || !truth.borrow().sdk_mode)
        && tokio::time::Instant::now() < back
    {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(d.connection(), Connection::Connected);
    assert!(truth.borrow().sdk_mode, "the drone has no controller again");
    let st = d.link_stats();
    assert!(st.reconnects >= 1, "{st:?}");
    d.land().await.unwrap();
    let t = truth.borrow().clone();
    assert_eq!(t.motions, ["takeoff", "landing"], "{t:?}");
    assert_eq!(t.z_m, 0.0);
    fleet.shutdown().await;
}
