//! Closed-loop flight in the simulator: the PD controller on the driver's `rc`, over real UDP.

use airswarm_harness::rig::{RigOptions, SimRig};
use control::{PoseSource, Target, Vec3};
use driver::{LinkOptions, Swarm};
use flight::pose::SharedPose;
use flight::{Flight, FlightConfig, FlightError};
use sim::{Fleet, FleetOptions};
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `n` simulated drones (the identified drone without wind or sensor noise) flown by a Flight
/// that reads each true pose with 1 cm noise at 30 Hz, connected and airborne.
async fn calm_rig(base: &str, station: &str, n: usize) -> SimRig {
    let calm = |o: &mut FleetOptions| o.dynamics = sim::Dynamics::calm();
    rig_with(base, station, n, calm, FlightConfig::default()).await
}

async fn rig_with(
    base: &str,
    station: &str,
    n: usize,
    tweak: impl FnOnce(&mut FleetOptions),
    fc: FlightConfig,
) -> SimRig {
    let mut fleet = FleetOptions {
        drones: n,
        bind: IpAddr::V4(base.parse().unwrap()),
        seed: 3,
        ..Default::default()
    };
    tweak(&mut fleet);
    let rig = SimRig::start(RigOptions {
        fleet,
        station: station.parse().unwrap(),
        flight: fc,
        ..Default::default()
    })
    .await
    .unwrap();
    let ids = rig.flight.ids();
    for (_, r) in rig.flight.connect(&ids).await {
        r.unwrap();
    }
    for (_, r) in rig.flight.takeoff(&ids).await {
        r.unwrap();
    }
    rig
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn go_to_arrives_within_tolerance_and_holds() {
    // Calm air: the tolerance checked is the controller's; wind would add its few cm at random.
    let r = calm_rig("127.0.30.1", "127.0.31.1", 1).await;
    let target = Target {
        position_m: Vec3::new(0.8, 0.4, 1.3),
        yaw_deg: 45.0,
    };
    r.flight
        .go_to("d1", target, 0.05, Duration::from_secs(20))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let t = r.fleet.truth(0).unwrap();
    let err = (t.pose().position_m - target.position_m).norm();
    assert!(err < 0.05, "holding {err:.3} m from the target");
    assert!(
        (t.yaw_rad.to_degrees() - 45.0).abs() < 3.0,
        "yaw {}",
        t.yaw_rad.to_degrees()
    );
    // Across +/-180 degrees the short way round.
    let back = Target {
        position_m: target.position_m,
        yaw_deg: -170.0,
    };
    r.flight
        .go_to("d1", back, 0.05, Duration::from_secs(20))
        .await
        .unwrap();
    for (_, res) in r.flight.land(&r.flight.ids()).await {
        res.unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drones_that_come_too_close_both_hover() {
    // The identified drone (1.2 s from stick to speed) without wind, which would move the
    // hovering pair at the end by a few cm/s of its own.
    let r = rig_with(
        "127.0.30.11",
        "127.0.31.2",
        2,
        |o| o.dynamics = sim::Dynamics::calm(),
        FlightConfig::default(),
    )
    .await;
    // d1 is sent straight at d2 (spawned 1 m away along y).
    let d2 = r.fleet.truth(1).unwrap().pose().position_m;
    let watcher = {
        let fleet_truths: Vec<_> = (0..2).map(|k| r.fleet.watch_truth(k).unwrap()).collect();
        tokio::spawn(async move {
            let mut min = f64::MAX;
            let end = Instant::now() + Duration::from_secs(6);
            while Instant::now() < end {
                let a = fleet_truths[0].borrow().pose().position_m;
                let b = fleet_truths[1].borrow().pose().position_m;
                min = min.min((a - b).norm());
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            min
        })
    };
    let res = r
        .flight
        .go_to(
            "d1",
            Target {
                position_m: d2,
                yaw_deg: 0.0,
            },
            0.05,
            Duration::from_secs(6),
        )
        .await;
    assert!(
        matches!(res, Err(FlightError::NotReached { .. })),
        "{res:?}"
    );
    let min = watcher.await.unwrap();
    let events = r.flight.events();
    assert!(
        events
            .iter()
            .any(|e| e.drones == ["d1", "d2"] && e.what.contains("separation")),
        "{events:?}"
    );
    // The failsafe fires when they would come within 0.4 m before they could stop (1.25 s from
    // stick to a standstill): the braking eats into that, but they never meet.
    assert!(min > 0.2, "closest approach {min:.2} m");
    println!("closest approach {min:.2} m");
    // Each holds where the failsafe found it; its overshoot is flown back, then it hovers.
    tokio::time::sleep(Duration::from_secs(4)).await;
    for k in 0..2 {
        let v = r.fleet.truth(k).unwrap().velocity_m_s;
        assert!(
            v.iter().map(|c| c * c).sum::<f64>().sqrt() < 0.05,
            "drone {k} hovers: {v:?}"
        );
    }
    r.flight.land(&r.flight.ids()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_waypoint_list_is_flown_in_order() {
    // Calm air: the tolerance checked is the controller's; wind would add its few cm at random.
    let r = calm_rig("127.0.30.31", "127.0.31.4", 1).await;
    let pts = [
        Vec3::new(0.4, 0.0, 1.0),
        Vec3::new(0.4, 0.4, 1.0),
        Vec3::new(0.0, 0.4, 1.2),
    ];
    let list: Vec<_> = pts
        .iter()
        .map(|p| control::trajectory::Waypoint {
            target: Target {
                position_m: *p,
                yaw_deg: 0.0,
            },
            tolerance_m: 0.05,
            tolerance_deg: 5.0,
        })
        .collect();
    r.flight
        .follow("d1", &list, Duration::from_secs(15))
        .await
        .unwrap();
    // "Reached" is the noisy pose within 5 cm, possibly still moving: a drone 1.1 s from stick
    // to speed overshoots and comes back. It then holds the last point.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let off = (r.fleet.truth(0).unwrap().pose().position_m - pts[2]).norm();
    assert!(off < 0.06, "{off}");
    r.flight.land(&r.flight.ids()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn low_battery_lands_and_a_lost_link_is_reported() {
    let mut fc = FlightConfig::default();
    fc.safety.low_battery_pct = 12;
    // Starts at 12.2 % and drains about 0.13 %/s with the motors on; the state string reports
    // whole percent rounded up, so it reads 11 % about 3 s after the take-off.
    let r = rig_with(
        "127.0.30.41",
        "127.0.31.5",
        2,
        |o| o.battery_pct = Some(12.2),
        fc,
    )
    .await;
    tokio::time::sleep(Duration::from_secs(5)).await;
    let events = r.flight.events();
    assert!(
        events
            .iter()
            .any(|e| e.what.contains("battery") && e.what.contains("landing")),
        "{events:?}"
    );
    tokio::time::sleep(Duration::from_secs(5)).await;
    assert_eq!(r.fleet.truth(0).unwrap().flight, sim::FlightPhase::Landed);
    // Now the link goes: the simulator stops answering and streaming.
    let flight = r.flight.clone();
    r.shutdown().await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let events = flight.events();
    assert!(
        events.iter().any(|e| e.what.contains("link lost")),
        "{events:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pose_that_goes_stale_means_hover() {
    let base: Ipv4Addr = "127.0.30.21".parse().unwrap();
    let fleet = Fleet::start(FleetOptions {
        drones: 1,
        bind: IpAddr::V4(base),
        seed: 4,
        // What is checked is that the sticks go to zero; the wind would still move it.
        dynamics: sim::Dynamics::calm(),
        ..Default::default()
    })
    .await
    .unwrap();
    let cfg = config::SwarmConfig::for_simulator(
        1,
        0,
        base,
        "127.0.31.3".parse().unwrap(),
        tello::Sdk::V2_0,
    );
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .unwrap();
    // A pose source we can silence.
    let (tx, src) = SharedPose::channel();
    let truth = fleet.watch_truth(0).unwrap();
    let feeding = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let feeder = {
        let feeding = feeding.clone();
        tokio::spawn(async move {
            loop {
                if feeding.load(std::sync::atomic::Ordering::Relaxed) {
                    let _ = tx.send(Some(control::PoseSample {
                        pose: truth.borrow().pose(),
                        measured: Instant::now(),
                    }));
                }
                tokio::time::sleep(Duration::from_millis(33)).await;
            }
        })
    };
    let flight = Flight::new(
        vec![(
            Arc::new(swarm.drones()[0].clone()) as Arc<dyn drone::Drone>,
            Arc::new(src) as Arc<dyn PoseSource>,
        )],
        FlightConfig::default(),
    );
    flight.connect(&flight.ids()).await[0].1.as_ref().unwrap();
    flight.takeoff(&flight.ids()).await[0].1.as_ref().unwrap();
    let far = Target {
        position_m: Vec3::new(3.0, 0.0, 0.8),
        yaw_deg: 0.0,
    };
    let go = flight.go_to("d1", far, 0.05, Duration::from_millis(800));
    assert!(go.await.is_err());
    feeding.store(false, std::sync::atomic::Ordering::Relaxed);
    // The sticks go to zero once the pose is 1 s old; the drone then needs its dead time and a
    // few time constants (0.5 s + 4 x 0.55 s) to come to rest.
    tokio::time::sleep(Duration::from_secs(4)).await;
    let t = fleet.truth(0).unwrap();
    let speed = t.velocity_m_s.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!(
        speed < 0.02,
        "no pose for 4 s: hovering, not flying on ({speed} m/s)"
    );
    assert!(t.x_m < 1.5, "it stopped short of the target: x = {}", t.x_m);
    feeder.abort();
}

/// Flies the demo as `o` says into `dir`; checks that every drone completed its letter within
/// 5 cm rms, and returns the summary.
async fn demo_within_5_cm(
    dir: &std::path::Path,
    o: airswarm_harness::demo::DemoOptions,
) -> serde_json::Value {
    let o = airswarm_harness::demo::DemoOptions {
        report: dir.to_path_buf(),
        ..o
    };
    airswarm_harness::demo::run(&o, None, &mut |l| println!("{l}"))
        .await
        .expect("the demo");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for d in summary["drones"].as_array().unwrap() {
        assert_eq!(d["completed"], true, "{d}");
        let rms = d["rms_error_m"].as_f64().unwrap();
        assert!(rms <= 0.05, "{}: rms {rms}", d["id"]);
        assert!(d["max_error_m"].as_f64().unwrap() < 0.15, "{d}");
        assert!(d["samples"].as_u64().unwrap() > 100, "{d}");
    }
    summary
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_demo_flies_its_letters_within_5_cm() {
    let dir = testdata::scratch("harness-demo");
    let mut o = airswarm_harness::demo::DemoOptions {
        bind: Ipv4Addr::new(127, 0, 32, 1),
        station: IpAddr::from([127, 0, 32, 100]),
        ..Default::default()
    };
    o.ros.record = Some(dir.join("demo.mcap"));
    let summary = demo_within_5_cm(&dir, o).await;
    let letters: Vec<&str> = summary["drones"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["letter"].as_str().unwrap())
        .collect();
    assert_eq!(letters, ["N", "T", "U"]);
    assert!(summary["wall_s"].as_f64().unwrap() < 120.0);
    // Upright letters: a front view, and no top view of flat lines.
    assert!(!dir.join("top_view.svg").exists());
    for f in ["paths.csv", "front_view.svg", "view_3d.svg"] {
        let text = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(text.len() > 1000, "{f}");
    }
    let csv = std::fs::read_to_string(dir.join("paths.csv")).unwrap();
    assert!(csv.starts_with("t_s,id,letter,on_trajectory,ref_x_m"));
    // The flight recorded to MCAP without joining DDS, read back by Foxglove's mcap and rosbags.
    let check = std::process::Command::new(testdata::peer_python())
        .arg(testdata::project_root().join("tests/peers/mcap_check.py"))
        .arg(dir.join("demo.mcap"))
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    let mut poses = 0;
    for name in ["sim1", "sim2", "sim3"] {
        let p = &m[format!("/{name}/pose")];
        assert_eq!(p["schema"], "geometry_msgs/msg/PoseStamped", "{m}");
        assert!(p["count"].as_u64().unwrap() > 300, "{name}: {p}");
        poses += p["count"].as_u64().unwrap();
        assert!(m[format!("/{name}/flight_data")]["count"].as_u64().unwrap() > 50);
        // Landed at the end.
        assert!(
            p["last"]["pose"]["position"]["z"].as_f64().unwrap() < 0.1,
            "{p}"
        );
    }
    assert_eq!(
        m["/tf"]["count"].as_u64(),
        Some(poses),
        "one transform per pose"
    );
    assert!(m["/sim1/image_raw"].is_null(), "no video in the demo");
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mixed_demo_flies_a_letter_with_an_anafi_within_5_cm() {
    let dir = testdata::scratch("harness-mixed-demo");
    let o = airswarm_harness::demo::DemoOptions {
        anafi: 1,
        bind: Ipv4Addr::new(127, 0, 33, 1),
        station: IpAddr::from([127, 0, 33, 100]),
        ..Default::default()
    };
    let summary = demo_within_5_cm(&dir, o).await;
    let flown: Vec<(&str, &str)> = summary["drones"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| (d["family"].as_str().unwrap(), d["letter"].as_str().unwrap()))
        .collect();
    assert_eq!(flown, [("tello", "N"), ("tello", "T"), ("anafi", "U")]);
    let _ = std::fs::remove_dir_all(&dir);
}
